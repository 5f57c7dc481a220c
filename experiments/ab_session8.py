"""Paired A/B in one process (session 8): the code before session 8 (per-environment masks,
plain many-run gathers) | static masks with plain gathers | HEAD (static masks, unique gathers). Forward rollout and its reverse-mode gradient w.r.t. K, built-in humanoid,
implicit 5 ms, float32. 

    python experiments/ab_session8.py SRC BATCH STEPS ROUNDS OUT.json

SRC: the checkout to import jaxsim from. Each variant is traced with module functions
replaced (the old code is in this file); all six programs are compiled, then called in turn
for ROUNDS rounds; per-round ratios to HEAD (quartiles), XLA cost-model bytes and scatter
counts are written to OUT.json."""
import sys, time, json
sys.path.insert(0, sys.argv[1])
from jaxsim import xla_flags
xla_flags.apply()
import jax, jax.numpy as jnp, numpy as np
from jaxsim import bench, dynamics, kinematics, contact, spatial, indexing
from jaxsim.integrate import rollout

batch, n, rounds, out = int(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4]), sys.argv[5]
dt = 5e-3
source, points = bench._ours_source("humanoid")
_, model, scene, st0 = bench.ours_setup(source, dtype=jnp.float32, points=points)
states = bench.ours_batch(model, st0, batch, bench.DEFAULT_SIGMA, seed=1)
K = bench.DEFAULT_K * (1.0 + 0.1 * jnp.linspace(0.0, 1.0, batch, dtype=jnp.float32))

def old_bv(model, kin, qvel):
    A = jnp.asarray(model.topo.body_dof_mask, qvel.dtype)
    return (A * qvel) @ kin.dof_motion

def old_ba(model, kin, qvel):
    P = jnp.asarray(model.topo.dof_pre_velocity_mask, qvel.dtype)
    S = kin.dof_motion
    return spatial.cross_motion(spatial.mm(P * qvel, S), S) * qvel[:, None]

plain_gather = lambda x, flat: x[flat]
head = (kinematics.body_velocities, dynamics.dof_bias_accelerations, indexing._unique_gather)
def patch(bv, ba, ug):
    kinematics.body_velocities = dynamics.body_velocities = contact.body_velocities = bv
    dynamics.dof_bias_accelerations = ba
    indexing._unique_gather = ug
variants = {"session7": (old_bv, old_ba, plain_gather),
            "static-masks": (head[0], head[1], plain_gather), "head": head}

def with_k(k):
    return scene.replace(contact=scene.contact.replace(stiffness=k))
def final_height(st, k, checkpoint):
    o = rollout(model, with_k(k), st, n, dt=dt, save_every=n, checkpoint=checkpoint,
                log=lambda m, s, x, info: x.qpos[2], integrator="implicit")
    return o[0].qpos[2]
def make():
    loss = lambda k, st, c: jnp.mean(jax.vmap(lambda x, kk: final_height(x, kk, c))(st, k))
    return {"forward": jax.jit(lambda k, st: loss(k, st, "none")),
            "gradient": jax.jit(jax.grad(lambda k, st: loss(k, st, "step")))}
progs, info = {}, {}
for name, fns in variants.items():
    patch(*fns)
    for p, f in make().items():
        t = time.perf_counter()
        c = f.lower(K, states).compile()
        progs[(name, p)] = c
        hlo = c.as_text()
        ca = c.cost_analysis(); ca = ca[0] if isinstance(ca, list) else ca
        info[f"{name}/{p}"] = {"compile_s": time.perf_counter() - t, "bytes": ca.get("bytes accessed"),
                               "scatters": hlo.count(" scatter("), "fusions": hlo.count(" fusion(")}
        print(name, p, info[f"{name}/{p}"], flush=True)
patch(*head)
vals = {k: np.asarray(c(K, states)) for k, c in progs.items()}
times = {k: [] for k in progs}
for _ in range(rounds):
    for k, c in progs.items():
        t = time.perf_counter(); jax.block_until_ready(c(K, states)); times[k].append(time.perf_counter() - t)
res = {"device": str(jax.devices()[0]), "jax": jax.__version__, "batch": batch, "steps": n,
       "rounds": rounds, "programs": info, "median_ms": {}, "ratio_vs_head": {}, "max_rel_diff_vs_head": {}}
for k, t in times.items():
    res["median_ms"][f"{k[0]}/{k[1]}"] = 1e3 * float(np.median(t))
for name in variants:
    for p in ("forward", "gradient"):
        r = np.array(times[(name, p)]) / np.array(times[("head", p)])
        res["ratio_vs_head"][f"{name}/{p}"] = [float(np.quantile(r, q)) for q in (.25, .5, .75)]
        d = np.abs(vals[(name, p)] - vals[("head", p)])
        res["max_rel_diff_vs_head"][f"{name}/{p}"] = float(np.max(d) / np.max(np.abs(vals[("head", p)])))
    res["median_ms"][f"{name}/gradient_over_forward"] = (res["median_ms"][f"{name}/gradient"]
                                                        / res["median_ms"][f"{name}/forward"])
print(json.dumps(res, indent=1))
open(out, "w").write(json.dumps(res, indent=1))
