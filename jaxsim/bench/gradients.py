"""Compile times and rollout gradients: ours (w.r.t. K, under each checkpoint policy) and
MJX's."""

from __future__ import annotations


import numpy as np

from jaxsim.bench.timing import cost_of, device_memory, platform_kind, time_compiled
from jaxsim.bench.workloads import (DEFAULT_D, DEFAULT_K, DEFAULT_SIGMA, final_heights,
                                    mjx_batch, mjx_setup, ours_batch, ours_setup,
                                    ours_source)
from jaxsim.bench.throughput import THROUGHPUT_CONFIGS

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


GRADIENT_CHECKPOINTS = (("step", 1), ("block", 10), ("none", 1))


def _gradient_label(checkpoint: str, every: int) -> str:
    return {"step": "checkpoint each step", "none": "no checkpoint"}.get(
        checkpoint, f"checkpoint every {every} steps")


def table_compile_grad_ours(batch=None, n_steps: int = 100, *,
                            integrator: str = THROUGHPUT_CONFIGS[0][0],
                            dt: float = THROUGHPUT_CONFIGS[0][1], stiffness=DEFAULT_K,
                            damping=DEFAULT_D, sigma=DEFAULT_SIGMA,
                            checkpoints=GRADIENT_CHECKPOINTS, mode: str = "hard",
                            budget_s: float = 2.0, source: str = "mjx-humanoid",
                            gradients=("K", "qvel"), forward_mode: bool = True) -> dict:
    """Compile times (first call - steady call) of one step, a rollout of ``n_steps`` and its
    reverse-mode gradient; gradient cost = gradient call / forward rollout call; memory.

    The loss is the mean final base height; gradients w.r.t. each environment's contact
    stiffness K (a batched leaf) for each ``(checkpoint, save_every)`` of ``checkpoints``
    (``integrate.rollout``'s modes: each step rematerialised, blocks of ``save_every``
    steps rematerialised, or the full tape), and w.r.t. the initial qvel (the quantity of
    :func:`table_compile_grad_mjx`) with each step rematerialised and with the full tape,
    the two policies MJX's table has too. The default model is MJX's humanoid at the
    implicit 5 ms step: MJX's own model and step. With ``forward_mode`` also the same
    K-gradient by one forward-mode pass (``jax.jvp``; exact here because each
    environment's loss term depends on its own K alone), with its differences to the
    reverse-mode one."""
    import jax
    import jax.numpy as jnp

    from jaxsim.integrate import step

    plat = platform_kind()
    batch = batch or (4096 if plat == "gpu" else 64)
    src, points = ours_source(source)
    loaded, model, scene, st0 = ours_setup(src, dtype=jnp.float32, stiffness=stiffness,
                                           damping=damping, mode=mode, points=points)
    states = ours_batch(model, st0, batch, sigma, seed=1)
    K = jnp.asarray(stiffness * (1.0 + 0.1 * np.random.default_rng(2).uniform(size=batch)),
                    jnp.float32)
    ctrl = jnp.zeros((batch, model.topo.nu), jnp.float32)
    rows = []
    mem0 = device_memory()

    def record(name, fn, args, **extra):
        return _record_compiled(rows, "ours", name, fn, args, batch, budget_s, **extra)

    def one_step(model, scene, st, u):
        return step(model, scene, st, u, dt, integrator)[0]

    record("step", jax.jit(jax.vmap(one_step, in_axes=(None, None, 0, 0))),
           (model, scene, states, ctrl), n_steps=1)

    def heights(m, s, st, k, checkpoint="none", every=n_steps):
        return final_heights(m, s, st, k, n_steps, dt=dt, integrator=integrator,
                             checkpoint=checkpoint, save_every=every)

    def check(r, g):
        """Add the gradient's cost ratio and sanity figures to row ``r``."""
        r["ratio_to_forward"] = r["call_s"] / f["call_s"]
        r["grad_finite"] = bool(np.all(np.isfinite(g)))
        r["grad_abs_mean"] = float(np.mean(np.abs(g)))

    fwd = jax.jit(lambda m, s, st, k: jnp.mean(heights(m, s, st, k)))
    f, _ = record("rollout", fwd, (model, scene, states, K), n_steps=n_steps)
    reverse_k = None  # the first reverse-mode gradient w.r.t. K, to check forward mode
    for i, (ckpt, every) in enumerate(checkpoints if gradients else ()):
        label = _gradient_label(ckpt, every)
        if "K" in gradients:
            gk = jax.jit(jax.grad(lambda k, st, m, s, ckpt=ckpt, every=every: jnp.mean(
                heights(m, s, st, k, ckpt, every))))
            r, c = record(f"rollout gradient wrt K ({label})", gk, (K, states, model, scene),
                          n_steps=n_steps, checkpoint=ckpt, save_every=every)
            g = np.asarray(c(K, states, model, scene))
            check(r, g)
            reverse_k = g if reverse_k is None else reverse_k
            del c
        if "qvel" not in gradients or (ckpt, every) not in (("step", 1), ("none", 1)):
            continue  # the initial-qvel gradient under MJX's table's two policies

        def loss_v(qvel, st, k, m, s, ckpt=ckpt, every=every):
            return jnp.mean(heights(m, s, st.replace(qvel=qvel), k, ckpt, every))

        gv = jax.jit(jax.grad(loss_v))
        r, c = record(f"rollout gradient wrt initial qvel ({label})",
                      gv, (states.qvel, states, K, model, scene),
                      n_steps=n_steps, checkpoint=ckpt, save_every=every)
        check(r, np.asarray(c(states.qvel, states, K, model, scene)))
        del c
    if "K" in gradients and forward_mode:
        # Each environment's final height depends on its own K only, so one jvp with the
        # tangent 1/batch everywhere gives every component of d(mean)/dK at once.
        def k_jvp(k, st, m, s):
            return jax.jvp(lambda kk: heights(m, s, st, kk), (k,),
                           (jnp.full_like(k, 1.0 / batch),))[1]

        r, c = record("rollout derivative wrt K (forward mode, jvp)", jax.jit(k_jvp),
                      (K, states, model, scene), n_steps=n_steps)
        g_fwd = np.asarray(c(K, states, model, scene))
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
                       "n_steps": n_steps, "integrator": integrator,
                       "dt": dt, "stiffness": stiffness, "damping": damping,
                       "contact_mode": mode, "dtype": "float32", "loss": "mean final base z",
                       "device_memory_before": mem0},
            "rows": rows}


def table_compile_grad_mjx(batch=None, n_steps: int = 100, *, sigma=DEFAULT_SIGMA,
                           budget_s: float = 2.0, gradient: bool = True,
                           checkpoints=("none", "step")) -> dict:
    """MJX's humanoid (file settings): compile times of ``mjx.step``, a rollout of
    ``n_steps`` and its reverse-mode gradient (mean final base height w.r.t. the initial
    qvel) with the full tape (``"none"``) and with each step rematerialised (``"step"``:
    ``jax.checkpoint`` around the step in the scan, as our per-step policy), gradient /
    forward time, memory."""
    import jax
    import jax.numpy as jnp
    from mujoco import mjx

    plat = platform_kind()
    batch = batch or (4096 if plat == "gpu" else 64)
    mjm, m, q0, v0 = mjx_setup(constraints=True)
    d = mjx_batch(mjm, m, q0, v0, batch, sigma, seed=1)
    rows = []
    mem0 = device_memory()

    def record(name, fn, args, **extra):
        return _record_compiled(rows, "mjx", name, fn, args, batch, budget_s, **extra)

    record("step", jax.jit(jax.vmap(mjx.step, in_axes=(None, 0))), (m, d), n_steps=1)
    # (each record keeps only its row: compiled executables are dropped as it returns)

    def run(m, d, checkpoint="none"):
        advance = mjx.step if checkpoint == "none" else jax.checkpoint(mjx.step)

        def body(d, _):
            return advance(m, d), None

        d, _ = jax.lax.scan(body, d, None, length=n_steps)
        return d.qpos[2]

    fwd = jax.jit(lambda m, d: jnp.mean(jax.vmap(run, in_axes=(None, 0))(m, d)))
    f, _ = record("rollout", fwd, (m, d), n_steps=n_steps)
    for ckpt in checkpoints if gradient else ():
        def loss(qvel, m, d, ckpt=ckpt):
            return jnp.mean(jax.vmap(lambda mm, dd: run(mm, dd, ckpt), in_axes=(None, 0))(
                m, d.replace(qvel=qvel)))

        label = _gradient_label(ckpt, 1)
        g = jax.jit(jax.grad(loss))
        r, c = record(f"rollout gradient wrt initial qvel ({label})", g, (d.qvel, m, d),
                      n_steps=n_steps, checkpoint=ckpt)
        r["ratio_to_forward"] = r["call_s"] / f["call_s"]
        r["grad_finite"] = bool(np.all(np.isfinite(np.asarray(c(d.qvel, m, d)))))
        del c
    return {"table": "compile-grad-mjx",
            "config": {"model": "mjx humanoid.xml as shipped", "batch": batch,
                       "n_steps": n_steps, "dt": float(mjm.opt.timestep),
                       "loss": "mean final base z", "device_memory_before": mem0},
            "rows": rows}
