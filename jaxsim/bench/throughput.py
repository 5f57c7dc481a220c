"""Throughput tables: our rollouts, MJX's and the walking controller's, steps per second and
simulated seconds per wall second at each batch."""

from __future__ import annotations

import numpy as np

from jaxsim.bench.timing import compile_aot, cost_of, platform_kind, time_calls
from jaxsim.bench.workloads import (DEFAULT_D, DEFAULT_K, DEFAULT_SIGMA, default_steps,
                                    mjx_batch, mjx_rollout_fn, mjx_setup, ours_batch,
                                    ours_rollout_fn, ours_setup, ours_source)

GPU_BATCHES = (1, 1024, 4096, 16384, 65536)
CPU_BATCHES = (1, 1024)
THROUGHPUT_CONFIGS = (("implicit", 5.0e-3), ("euler", 1.0e-3))  # (integrator, dt s) of ours


def _throughput_row(compiled, args, batch, n_steps, dt, compile_s, budget_s, extra=None):
    t = time_calls(compiled, args, budget_s=budget_s)
    out = compiled(*args)
    sps = batch * n_steps / t["median_s"]
    row = {"batch": batch, "steps_per_call": n_steps, "dt": dt, "call_s": t["median_s"],
           "call_min_s": t["min_s"], "repeats": t["repeats"], "times_s": t["times_s"],
           "steps_per_s": sps,
           "sim_s_per_wall_s": sps * dt, "compile_s": compile_s, "cost": cost_of(compiled)}
    row.update(extra(out) if extra else {})
    return row


def table_throughput_ours(batches=None, steps=None, *, configs=THROUGHPUT_CONFIGS,
                          stiffness=DEFAULT_K, damping=DEFAULT_D,
                          models=("humanoid", "mjx-humanoid"), threads: int = 1,
                          budget_s: float = 2.0, sigma=DEFAULT_SIGMA) -> dict:
    """Batched step throughput of ours (float32): built-in humanoid with its 8 sole points,
    and MJX's humanoid with its 8 foot-capsule points, for each ``(integrator, dt)`` of
    ``configs`` (default: linearly implicit Euler at MJX's 5 ms, semi-implicit Euler at
    1 ms, below its stable bound)."""
    import jax.numpy as jnp

    from jaxsim import sim

    plat = platform_kind()
    batches = tuple(batches or (GPU_BATCHES if plat == "gpu" else CPU_BATCHES))
    rows, config = [], {}
    for name in models:
        source, points = ours_source(name)
        _, model, scene, st0 = ours_setup(source, dtype=jnp.float32, stiffness=stiffness,
                                               damping=damping, points=points)
        for integrator, dt in configs:
            variant = f"{integrator} {dt * 1e3:g} ms"
            bound = sim.stable_timestep(model, scene, st0.qpos, integrator)
            config[f"{name} {variant}"] = {
                "points": scene.points.num, "point_names": list(scene.points.names),
                "stiffness": stiffness, "damping": damping, "dt": dt,
                "integrator": integrator,
                "stable_dt_bound": bound if np.isfinite(bound) else None,
                "mass_kg": float(np.sum(np.asarray(model.body_mass))),
                "nv": model.topo.nv, "dtype": "float32", "sigma": sigma,
                "contact_mode": scene.contact.mode}
            jobs, metas = [], []
            for b in batches:
                n = (steps or {}).get(b) or default_steps(b, plat, "ours")
                states = ours_batch(model, st0, b, sigma, seed=b)
                jobs.append((ours_rollout_fn(n, dt, integrator), (model, scene, states)))
                metas.append((b, n))
            compiled = compile_aot(jobs, threads)
            for (b, n), (c, cs), (_, args) in zip(metas, compiled, jobs):
                def extra(out):
                    st, div = out
                    return {"diverged_fraction": float(np.mean(np.asarray(div))),
                            "final_base_z_mean": float(np.mean(np.asarray(st.qpos[:, 2])))}

                row = _throughput_row(c, args, b, n, dt, cs, budget_s, extra)
                row.update({"sim": "ours", "model": name, "variant": variant,
                            "integrator": integrator})
                rows.append(row)
                print(f"ours {name} {variant} batch {b}: {row['steps_per_s']:.4g} steps/s "
                      f"({row['sim_s_per_wall_s']:.4g} sim-s/s), compile {cs:.1f} s",
                      flush=True)
                del c
    return {"table": "throughput-ours", "config": config, "rows": rows,
            "compile_threads": threads}


MJX_VARIANTS = ("default", "no-constraints")


def table_throughput_mjx(batches=None, steps=None, *, threads: int = 1, budget_s: float = 2.0,
                         sigma=DEFAULT_SIGMA, variants=MJX_VARIANTS,
                         source=None) -> dict:
    """Batched ``mjx.step`` throughput of MJX's humanoid: the file's solver settings, and with
    ``mjDSBL_CONSTRAINT`` (no contacts or limits)."""
    plat = platform_kind()
    batches = tuple(batches or (GPU_BATCHES if plat == "gpu" else CPU_BATCHES))
    rows, config = [], {}
    for variant in variants:
        mjm, m, q0, v0 = mjx_setup(constraints=variant == "default", source=source)
        dt = float(mjm.opt.timestep)
        config[variant] = {"dt": dt, "solver": int(mjm.opt.solver),
                           "iterations": int(mjm.opt.iterations),
                           "ls_iterations": int(mjm.opt.ls_iterations),
                           "integrator": int(mjm.opt.integrator), "cone": int(mjm.opt.cone),
                           "disableflags": int(mjm.opt.disableflags), "npair": int(mjm.npair),
                           "nv": int(mjm.nv), "keyframe": 0, "sigma": sigma,
                           "mass_kg": float(mjm.body_mass.sum())}
        jobs, metas = [], []
        for b in batches:
            n = (steps or {}).get(b) or default_steps(b, plat, "mjx")
            d = mjx_batch(mjm, m, q0, v0, b, sigma, seed=b)
            jobs.append((mjx_rollout_fn(n), (m, d)))
            metas.append((b, n))
        compiled = compile_aot(jobs, threads)
        for (b, n), (c, cs), (_, args) in zip(metas, compiled, jobs):
            def extra(out):
                q, v = out
                q = np.asarray(q)
                return {"diverged_fraction": float(np.mean(~np.isfinite(q).all(axis=1))),
                        "final_base_z_mean": float(np.nanmean(q[:, 2]))}

            row = _throughput_row(c, args, b, n, dt, cs, budget_s, extra)
            row.update({"sim": "mjx", "model": "mjx-humanoid", "variant": variant})
            rows.append(row)
            print(f"mjx {variant} batch {b}: {row['steps_per_s']:.4g} steps/s "
                  f"({row['sim_s_per_wall_s']:.4g} sim-s/s), compile {cs:.1f} s", flush=True)
            del c
    return {"table": "throughput-mjx", "config": config, "rows": rows,
            "compile_threads": threads}


def table_walking(batches=None, steps=None, *, threads: int = 1, budget_s: float = 2.0,
                  sigma: float = 1e-3, iterations: int | None = None,
                  walk_steps: int = 4) -> dict:
    """Physics + the walking controller (:mod:`jaxsim.control.closed_loop`: reference sampling
    and the whole-body QP every control period) per physics step, next to the same scene
    with zero torque; flat ground, built-in humanoid, the walking set-up's contact points."""
    import jax

    from jaxsim.control import closed_loop, wbc
    from jaxsim.control.plan import make_plan
    from jaxsim.control.run import build_walk
    from jaxsim.integrate import rollout
    from jaxsim.load import load_mjmodel

    plat = platform_kind()
    batches = tuple(batches or ((1, 1024, 4096, 16384) if plat == "gpu" else (1, 128)))
    if iterations is None:
        iterations = wbc.QP_ITERATIONS
    loaded = load_mjmodel("humanoid")
    walk = build_walk(loaded, "flat", walk_steps)
    setup, gait, gains = walk.setup, walk.gait, walk.gains
    plan = make_plan(setup, gait)
    controller = closed_loop.wbc_controller(setup.model, setup.rmap, iterations)
    sensors = closed_loop.walking_sensors(setup.rmap)
    cs0 = wbc.cold_start_state(setup.model, setup.rmap)
    every = closed_loop.CONTROL_EVERY
    dt = closed_loop.DT

    def make(n_steps, walking):
        n_control = n_steps // every

        def one(model, scene, params, cs, st):
            kw = {}
            if walking:
                kw = dict(controller=controller, controller_params=params,
                          controller_state=cs, reference=lambda t: t, sensors=sensors)
            out = rollout(model, scene, st, n_control, dt=dt, control_every=every,
                          save_every=n_control, log=lambda m, s, x, info: x.qpos[2], **kw)
            return out[0].qpos, out[2].diverged

        return jax.jit(jax.vmap(one, in_axes=(None, None, None, None, 0)))

    jobs, metas = [], []
    for walking in (True, False):
        for b in batches:
            n = (steps or {}).get(b) or (500 if plat == "gpu" else 100)
            n = max(every, n // every * every)
            states = ours_batch(setup.model, setup.state0, b, sigma, seed=b)
            jobs.append((make(n, walking), (setup.model, setup.scene, (gains, plan), cs0,
                                            states)))
            metas.append((b, n, walking))
    compiled = compile_aot(jobs, threads)
    rows = []
    for (b, n, walking), (c, cs), (_, args) in zip(metas, compiled, jobs):
        def extra(out):
            q, div = out
            return {"diverged_fraction": float(np.mean(np.asarray(div))),
                    "final_base_z_mean": float(np.mean(np.asarray(q)[:, 2]))}

        row = _throughput_row(c, args, b, n, dt, cs, budget_s, extra)
        row.update({"sim": "ours", "model": "humanoid",
                    "controller": "walking (WBC QP, %d iterations)" % iterations if walking
                    else "zero torque"})
        rows.append(row)
        print(f"walking={walking} batch {b}: {row['steps_per_s']:.4g} physics steps/s, "
              f"compile {cs:.1f} s", flush=True)
    return {"table": "walking", "rows": rows, "compile_threads": threads,
            "config": {"points": setup.scene.points.num, "dt": dt, "control_every": every,
                       "qp_iterations": iterations, "sigma": sigma, "terrain": "flat",
                       "walk_steps": walk_steps, "contact": {
                           "stiffness": float(np.max(np.asarray(setup.scene.contact.stiffness))),
                           "damping": float(np.max(np.asarray(setup.scene.contact.damping))),
                           "mode": setup.scene.contact.mode}}}
