"""``jaxsim simulate MODEL``: a zero-torque run (single or batched) into a run file."""

from __future__ import annotations

import json

from jaxsim.cli.options import (add_settings_options, nonneg_float, positive_float, positive_int,
                                run_settings)
from jaxsim.cli.outputs import check_out_file


def add_parser(sub) -> None:
    """Add ``jaxsim simulate`` and its flags to the subcommands ``sub``."""
    s = sub.add_parser("simulate", help="zero-torque simulation with soft contact")
    s.add_argument("model", help="MJCF .xml, URDF .urdf, or 'humanoid'")
    s.add_argument("--duration", type=positive_float, required=True, metavar="T",
                   help="simulated time (s)")
    s.add_argument("--batch", type=positive_int, default=1, help="rollouts (1)")
    s.add_argument("--noise", type=nonneg_float, default=0.0, metavar="SIGMA",
                   help="Gaussian initial-state noise (rad, m, rad/s, m/s)")
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--quiet", action="store_true", help="no progress bar")
    s.add_argument("--out", required=True, metavar="RUN.npz")
    add_settings_options(s, physics=True, start_pose=True, fixed_base=True)
    s.set_defaults(func=cmd_simulate)


def cmd_simulate(args) -> int:
    """``jaxsim simulate``: run the model with zero joint torque and write the run file
    ``--out``; print one JSON line of its rollouts, divergences and speed."""
    import warnings

    import jax

    if args.x64:
        jax.config.update("jax_enable_x64", True)
    import numpy as np

    from jaxsim import compile_cache, runfile, settings, sim

    out = check_out_file(args.out, ".npz")
    run = run_settings(args)
    loaded = settings.load(run, args.model)
    model, scene = settings.model_and_scene(run, loaded)
    dt = run.timestep(loaded)
    state, bound = settings.checked_start(run, loaded, model, scene, dt)
    save_every = run.steps_per_save(dt)
    sim.check_run_fits(model, scene, args.batch, max(1, round(args.duration / dt)) // save_every,
                       8 if args.x64 else 4)
    if args.batch > 1 or args.noise > 0:
        state = sim.perturbed_states(model, state, args.batch, args.noise, args.seed)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        logs, health, _, timing = sim.simulate(
            model, scene, state, args.duration, dt, integrator=run.integrator,
            save_every=save_every, batched=args.batch > 1 or args.noise > 0,
            progress=not args.quiet)
    settings.warnings_to_stderr(caught)
    arrays = sim.run_arrays(loaded, logs, health)
    arrays["time"] = np.broadcast_to(settings.exact_time(
        float(np.asarray(state.time).reshape(-1)[0]), arrays["time"].shape[-1], dt,
        save_every), arrays["time"].shape)
    arrays[settings.RECORD_KEY] = settings.record_json(settings.record_of(
        run, "simulate", loaded, model, dt))
    runfile.write_run(out, arrays)
    diverged = np.atleast_1d(np.asarray(health.diverged))
    steps = round(args.duration / dt) * max(1, args.batch)
    print(json.dumps({"out": str(out), "rollouts": int(diverged.size),
                      "diverged": int(diverged.sum()), "dt": dt,
                      "stable_dt_bound": bound if np.isfinite(bound) else None,
                      "integrator": run.integrator, "steps_per_s":
                      steps / timing["run_s"] if timing["run_s"] else None,
                      "wall_time_s": timing["run_s"], **compile_cache.timings()}))
    print(f"view it: jaxsim view {out}")
    return 0
