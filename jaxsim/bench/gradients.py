"""Compile times and rollout gradients on the standing workload (:mod:`jaxsim.bench.standing`):
ours (w.r.t. the initial qvel and the contact stiffness K) and MJX's (w.r.t. the initial
qvel), each with the full tape and with each step rematerialised."""

from __future__ import annotations


import numpy as np

from jaxsim import baselines
from jaxsim.bench.standing import (DEFAULT_KD, DEFAULT_KP, mjx_standing, ours_standing,
                                   pd_controller, standing_status, start_states)
from jaxsim.bench.timing import cost_of, device_memory, platform_kind, time_compiled
from jaxsim.bench.workloads import DEFAULT_D, DEFAULT_K, DEFAULT_SIGMA, ours_setup, ours_source

def _record_compiled(rows: list, sim_name: str, name: str, fn, args, batch: int,
                     budget_s: float, **extra):
    """Compile ``fn`` for ``args``, time it (:func:`time_compiled`), append a row of the
    compile/gradient tables to ``rows`` and return ``(row, compiled)``."""
    c, t = time_compiled(fn, args, budget_s=budget_s)
    row = {"what": name, "batch": batch, "first_s": t["first_s"], "call_s": t["median_s"],
           "compile_s": t["compile_s"], "lower_compile_s": t["lower_compile_s"],
           "repeats": t["repeats"], "times_s": t["times_s"],
           "device_memory_after": device_memory(), "cost": cost_of(c)}
    row.update(extra)
    rows.append(row)
    print(f"{sim_name} {name}: call {t['median_s'] * 1e3:.3g} ms, compile "
          f"{t['compile_s']:.2f} s", flush=True)
    return row, c


GRADIENT_CHECKPOINTS = ("step", "none")
"""The checkpoint policies of both tables: each step rematerialised, the full tape."""


def _gradient_label(checkpoint: str) -> str:
    return {"step": "checkpoint each step", "none": "no checkpoint"}[checkpoint]


def table_compile_grad_ours(batch=None, n_steps: int = 100, *, integrator: str = "implicit",
                            dt: float = 5.0e-3, stiffness=DEFAULT_K, damping=DEFAULT_D,
                            sigma=DEFAULT_SIGMA, kp: float = DEFAULT_KP,
                            kd: float = DEFAULT_KD, checkpoints=GRADIENT_CHECKPOINTS,
                            budget_s: float = 2.0, source: str = "mjx-humanoid",
                            gradients=("qvel", "K"), forward_mode: bool = True) -> dict:
    """Compile times (first call − steady call) of one step, a standing rollout of
    ``n_steps`` (the standing benchmark's PD hold from its perturbed start states; default:
    MJX's humanoid at the implicit 5 ms step, MJX's model and step) and its reverse-mode
    gradients; gradient cost = gradient call / forward rollout call; memory.

    The loss is the mean final base height (m); gradients w.r.t. the initial qvel (the
    quantity of :func:`table_compile_grad_mjx`) and w.r.t. each environment's contact
    stiffness K (a batched leaf, N/m), each under every policy of ``checkpoints``
    (:func:`jaxsim.integrate.rollout`'s ``"step"`` and ``"none"``). With ``forward_mode``
    also the K-gradient by one forward-mode pass (``jax.jvp``; exact here because each
    environment's loss term depends on its own K alone), with its differences to the
    reverse-mode one. The forward rollout's final state is checked against the standing
    criterion (``config["standing"]``)."""
    import jax
    import jax.numpy as jnp

    from jaxsim.integrate import step
    from jaxsim.load import load_mjmodel

    plat = platform_kind()
    batch = batch or (4096 if plat == "gpu" else 64)
    src, points = ours_source(source)
    mjm = load_mjmodel(src).mjmodel
    pd = pd_controller(mjm, kp, kd)
    _, model, scene, _ = ours_setup(src, dtype=jnp.float32, stiffness=stiffness,
                                    damping=damping, points=points)
    qpos0, qvel0 = start_states(mjm, batch, sigma, seed=batch)
    qpos, qvel = jnp.asarray(qpos0, jnp.float32), jnp.asarray(qvel0, jnp.float32)
    K = jnp.asarray(stiffness * (1.0 + 0.1 * np.random.default_rng(2).uniform(size=batch)),
                    jnp.float32)
    rows = []
    mem0 = device_memory()

    def record(name, fn, args, **extra):
        return _record_compiled(rows, "ours", name, fn, args, batch, budget_s, **extra)

    def run(q, v, k, checkpoint="step"):
        """(B,) final base heights and the (B, nq) final positions, (B,) divergence."""
        one = ours_standing(model, scene, pd, n_steps, dt, integrator, checkpoint)
        qf, div = jax.vmap(one)(q, v, k)
        return qf[:, 2], qf, div

    def one_step(st, u):
        return step(model, scene, st, u, dt, integrator)[0]

    from jaxsim import integrate
    states = jax.vmap(lambda q, v: integrate.initial_state(model, scene, q, v))(qpos, qvel)
    record("step", jax.jit(jax.vmap(one_step)), (states, jax.vmap(pd)(qpos, qvel)), n_steps=1)

    def check(r, g):
        """Add the gradient's cost ratio and sanity figures to row ``r``."""
        r["ratio_to_forward"] = r["call_s"] / f["call_s"]
        r["grad_finite"] = bool(np.all(np.isfinite(g)))
        r["grad_abs_mean"] = float(np.mean(np.abs(g)))

    f, c = record("rollout", jax.jit(lambda q, v, k: run(q, v, k)[1:]), (qpos, qvel, K),
                  n_steps=n_steps)
    standing = standing_status(qpos0, *c(qpos, qvel, K))
    del c
    reverse_k = None  # the first reverse-mode gradient w.r.t. K, to check forward mode
    for ckpt in checkpoints if gradients else ():
        label = _gradient_label(ckpt)
        if "qvel" in gradients:
            gv = jax.jit(jax.grad(lambda v, q, k, ckpt=ckpt: jnp.mean(run(q, v, k, ckpt)[0])))
            r, c = record(f"rollout gradient wrt initial qvel ({label})", gv, (qvel, qpos, K),
                          n_steps=n_steps, checkpoint=ckpt)
            check(r, np.asarray(c(qvel, qpos, K)))
            del c
        if "K" in gradients:
            gk = jax.jit(jax.grad(lambda k, q, v, ckpt=ckpt: jnp.mean(run(q, v, k, ckpt)[0])))
            r, c = record(f"rollout gradient wrt K ({label})", gk, (K, qpos, qvel),
                          n_steps=n_steps, checkpoint=ckpt)
            g = np.asarray(c(K, qpos, qvel))
            check(r, g)
            reverse_k = g if reverse_k is None else reverse_k
            del c
    if "K" in gradients and forward_mode:
        # Each environment's final height depends on its own K only, so one jvp with the
        # tangent 1/batch everywhere gives every component of d(mean)/dK at once.
        def k_jvp(k, q, v):
            return jax.jvp(lambda kk: run(q, v, kk)[0], (k,),
                           (jnp.full_like(k, 1.0 / batch),))[1]

        r, c = record("rollout derivative wrt K (forward mode, jvp)", jax.jit(k_jvp),
                      (K, qpos, qvel), n_steps=n_steps)
        g_fwd = np.asarray(c(K, qpos, qvel))
        check(r, g_fwd)
        if reverse_k is not None:  # the same numbers as the reverse-mode gradient, up to
            # float32 rounding (which the rollout's sensitivities can amplify)
            diff = np.abs(g_fwd - reverse_k)
            r["max_rel_diff_to_reverse"] = float(
                np.max(diff) / max(np.max(np.abs(reverse_k)), 1e-30))
            r["median_rel_diff_to_reverse"] = float(
                np.median(diff / np.maximum(np.abs(reverse_k), 1e-30)))
        del c
    return {"table": "compile-grad-ours",
            "config": {"model": source, "points": scene.points.num, "batch": batch,
                       "n_steps": n_steps, "integrator": integrator, "dt": dt,
                       "stiffness": stiffness, "damping": damping, "kp": kp, "kd": kd,
                       "sigma": sigma, "contact_mode": "hard", "dtype": "float32",
                       "workload": "standing (PD hold of the first keyframe)",
                       "loss": "mean final base z", "standing": standing,
                       "device_memory_before": mem0},
            "rows": rows}


def table_compile_grad_mjx(batch=None, n_steps: int = 100, *, sigma=DEFAULT_SIGMA,
                           kp: float = DEFAULT_KP, kd: float = DEFAULT_KD,
                           budget_s: float = 2.0, gradient: bool = True,
                           checkpoints=GRADIENT_CHECKPOINTS) -> dict:
    """MJX's humanoid (file settings: Euler at 5 ms): compile times of ``mjx.step``, a
    standing rollout of ``n_steps`` (the standing benchmark's PD hold from its perturbed
    start states, as :func:`table_compile_grad_ours`) and its reverse-mode gradient (mean
    final base height, m, w.r.t. the initial qvel) with each policy of ``checkpoints``:
    the full tape (``"none"``) and each step rematerialised (``"step"``: ``jax.checkpoint``
    around the step in the scan, as our per-step policy); gradient / forward time, memory.
    """
    import jax
    import jax.numpy as jnp
    mjx = baselines.import_mjx()

    from jaxsim.bench.workloads import ours_source
    from jaxsim.load import load_mjmodel

    plat = platform_kind()
    batch = batch or (4096 if plat == "gpu" else 64)
    mjm = load_mjmodel(ours_source("mjx-humanoid")[0]).mjmodel
    mx = mjx.put_model(mjm)
    pd = pd_controller(mjm, kp, kd)
    qpos0, qvel0 = start_states(mjm, batch, sigma, seed=batch)
    qpos, qvel = jnp.asarray(qpos0, jnp.float32), jnp.asarray(qvel0, jnp.float32)
    rows = []
    mem0 = device_memory()

    def record(name, fn, args, **extra):
        return _record_compiled(rows, "mjx", name, fn, args, batch, budget_s, **extra)

    def data(q, v):
        d = mjx.make_data(mx)
        return d.replace(qpos=q, qvel=v, ctrl=pd(q, v))

    d = jax.vmap(data)(qpos, qvel)
    record("step", jax.jit(jax.vmap(mjx.step, in_axes=(None, 0))), (mx, d), n_steps=1)

    def run(q, v, checkpoint="none"):
        return jax.vmap(mjx_standing(mx, pd, n_steps, checkpoint))(q, v)

    f, c = record("rollout", jax.jit(run), (qpos, qvel), n_steps=n_steps)
    standing = standing_status(qpos0, *c(qpos, qvel))
    del c
    for ckpt in checkpoints if gradient else ():
        g = jax.jit(jax.grad(lambda v, q, ckpt=ckpt: jnp.mean(run(q, v, ckpt)[0][:, 2])))
        r, c = record(f"rollout gradient wrt initial qvel ({_gradient_label(ckpt)})", g,
                      (qvel, qpos), n_steps=n_steps, checkpoint=ckpt)
        r["ratio_to_forward"] = r["call_s"] / f["call_s"]
        gv = np.asarray(c(qvel, qpos))
        r["grad_finite"] = bool(np.all(np.isfinite(gv)))
        r["grad_abs_mean"] = float(np.mean(np.abs(gv)))
        del c
    return {"table": "compile-grad-mjx",
            "config": {"model": "mjx humanoid.xml as shipped", "batch": batch,
                       "n_steps": n_steps, "dt": float(mjm.opt.timestep), "kp": kp, "kd": kd,
                       "sigma": sigma, "dtype": "float32",
                       "workload": "standing (PD hold of the first keyframe)",
                       "loss": "mean final base z", "standing": standing,
                       "device_memory_before": mem0},
            "rows": rows}
