"""The ``jaxsim`` command (also ``python -m jaxsim``): the subcommands, their flags and outputs.

Every user error (missing or malformed model, unsupported element, bad flag value, an
output path that cannot be written) is a :class:`jaxsim.errors.InputError`, found before
the work starts: one line on stderr, exit status 2, no traceback, and nothing written.
Any other exception is a bug and propagates (a traceback, exit status 1).
"""

from __future__ import annotations

import argparse
import json
import math
import re
import sys

from jaxsim.errors import InputError


class UsageError(InputError):
    """A bad command line or input: reported as one line, exit status 2."""


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit 2 (argparse would print the usage too)
        raise UsageError(f"{self.prog}: {message}")


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}")
    if value <= 0:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {value}")
    return value


def _port(text: str) -> int:
    """A TCP port number, 1-65535."""
    value = _positive_int(text)
    if value > 65535:
        raise argparse.ArgumentTypeError(f"expected a port number 1-65535, got {value}")
    return value


def _finite_float(text: str, where: str = "", accept=lambda v: True) -> float:
    """A finite number (``where`` names the extra condition ``accept`` checks, e.g. "> 0")."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}")
    if not (math.isfinite(value) and accept(value)):
        raise argparse.ArgumentTypeError(f"expected a finite number{where}, got {text}")
    return value


def _nonneg_float(text: str) -> float:
    return _finite_float(text, " >= 0", lambda v: v >= 0)


def _positive_float(text: str) -> float:
    return _finite_float(text, " > 0", lambda v: v > 0)


def _window_length(text: str) -> float:
    """A window length (s): a number > 0, or ``inf`` for one window over everything."""
    if text.strip().lower() in ("inf", "infinity"):
        return float("inf")
    return _positive_float(text)


def _load(source: str, args=None):
    """The model ``source`` with the loading options of ``args`` (:func:`_model_options`,
    :func:`jaxsim.settings.load`)."""
    from jaxsim import settings

    return settings.load(_settings(args), source)


def _settings(args):
    """The :class:`jaxsim.settings.RunSettings` of the parsed command line ``args``."""
    from jaxsim import settings

    return settings.from_args(args if args is not None else argparse.Namespace())


def _model_options(s, *, fixed_base: bool = True, floor: bool = False) -> None:
    """The loading options a command that reads a robot model takes."""
    s.add_argument("--package-path", action="append", metavar="DIR",
                   help="folder holding package://NAME/... URDF assets as DIR/NAME/... "
                        "(repeatable; searched before ROS_PACKAGE_PATH)")
    s.add_argument("--no-inertia-repair", action="store_true",
                   help="refuse degenerate inertias instead of repairing them")
    s.add_argument("--require-contact", action="store_true",
                   help="refuse a model whose collision mesh file is missing (default: a "
                        "warning naming the bodies that lose contact)")
    s.add_argument("--mesh-points", type=_positive_int, default=None, metavar="N",
                   help="contact points per collision mesh: its convex hull's vertices, "
                        "farthest-point subsampled to N (16)")
    if fixed_base:
        s.add_argument("--fixed-base", action="store_true",
                       help="weld the model's base to the world (arms)")
    if floor:
        s.add_argument("--floor", type=_finite_float, nargs="?", const=0.0, default=None,
                       metavar="HEIGHT", help="add a ground plane at this height (m; 0); "
                       "simulate starts a floating model standing on it")


def _settings_options(s, *, physics: bool, start_pose: bool, fixed_base: bool) -> None:
    """The flags of :class:`jaxsim.settings.RunSettings` (one set, shared by every command
    that simulates): the parameter file and contact values always; with ``physics`` the
    integrator, step, saved-frame interval, precision and gravity; with ``start_pose`` the
    floor and the start-pose options; with ``fixed_base`` the base weld; and the model's
    loading options (:func:`_model_options`)."""
    from jaxsim import settings

    s.add_argument("--params", metavar="FILE", help="parameter file (JSON) from jaxsim tune")
    s.add_argument("--stiffness", type=_nonneg_float, help="contact K (N/m per point)")
    s.add_argument("--damping", type=_nonneg_float, help="contact D (N s/m per point)")
    s.add_argument("--mu-static", type=_nonneg_float, help="static friction coefficient")
    s.add_argument("--mu-dynamic", type=_nonneg_float, help="dynamic friction coefficient")
    if physics:
        s.add_argument("--integrator", choices=INTEGRATOR_CHOICES, default=None,
                       help=f"{settings.DEFAULT_INTEGRATOR} (default: stiff contact stays stable at "
                            "a model's own step), euler, rk4 or rk4-mjx")
        s.add_argument("--dt", type=_positive_float, default=None,
                       help="physics step (s; default: the model's timestep)")
        s.add_argument("--save-dt", type=_positive_float, default=None,
                       help="time between saved frames (s; default every step)")
        s.add_argument("--x64", action="store_true", help="run in float64")
        s.add_argument("--no-gravity", action="store_true")
    if start_pose:
        s.add_argument("--clamp-initial-pose", action="store_true",
                       help="move joints that start outside their range onto it")
        s.add_argument("--keep-initial-pose", action="store_true",
                       help="start a floating base whose contact points are in the ground "
                            "where it is (default: lifted onto the ground, with a warning)")
    _model_options(s, fixed_base=fixed_base, floor=start_pose)


INTEGRATOR_CHOICES = ("euler", "implicit", "rk4", "rk4-mjx")
"""The ``--integrator`` choices (:data:`jaxsim.integrate.INTEGRATORS`, listed here so that
building the parser imports no JAX)."""


def cmd_info(args) -> int:
    from jaxsim.model import from_mjmodel

    loaded = _load(args.model, args)
    model = from_mjmodel(loaded.mjmodel, loaded.source)
    topo = model.topo
    info = {
        "model": loaded.source,
        "kind": loaded.kind,
        "nq": topo.nq,
        "nv": topo.nv,
        "nu": topo.nu,
        "bodies": topo.nbody - 1,
        "joints": topo.njnt,
        "coupled_joints": topo.ncoupling,
        "loop_closures": topo.nequality,
        "tendons": topo.ntendon,
        "floating_base": topo.floating_base,
        "total_mass_kg": float(model.body_mass.sum()),
        "timestep_s": float(model.timestep),
        "tree_levels": len(topo.levels),
    }
    info.update(_scene_info(loaded, model))
    if args.json:
        print(json.dumps(info, indent=2))
    else:
        width = max(len(k) for k in info)
        for k, v in info.items():
            print(f"{k:<{width}}  {v}")
    return 0


def _scene_info(loaded, model) -> dict:
    """Contact points (in all and per body) and terrain of the model, and the moving bodies
    without any contact point."""
    from jaxsim import contact, terrain

    points = contact.contact_points_from_mjmodel(
        loaded.mjmodel, model, mesh_points=loaded.mesh_points or contact.MESH_POINTS)
    topo = model.topo
    bodies = points.body
    per_body = {}
    for b in bodies:
        per_body[topo.body_names[b]] = per_body.get(topo.body_names[b], 0) + 1
    weld = loaded.mjmodel.body_weldid
    without = [topo.body_names[b] for b in range(1, topo.nbody)
               if weld[b] != 0 and b not in set(bodies)]
    return {"contact_points": len(bodies), "contact_points_per_body": per_body,
            "bodies_without_contact": without,
            "terrain": terrain.describe(terrain.terrain_from_mjmodel(loaded.mjmodel))}


def cmd_check(args) -> int:
    import jax

    jax.config.update("jax_enable_x64", True)
    from jaxsim.check import check_model

    loaded = _load(args.model, args)
    say = None if args.json else (lambda s: print(f"... {s}", file=sys.stderr))
    report = check_model(loaded, n_states=args.states, seed=args.seed,
                         trajectory_seconds=args.trajectory, tolerance=args.tol, progress=say)
    if args.json:
        print(json.dumps(report.to_json(), indent=2))
    else:
        refs = list(report.by_reference)
        print(f"jaxsim check {loaded.source}: {report.states} random states, float64, "
              f"references: {', '.join(report.references)}")
        print(f"{'quantity':<20}" + "".join(f"{r:>12}" for r in refs) + f"{'tolerance':>12}  ok")
        for q, worst in report.errors.items():
            row = "".join(f"{report.by_reference[r].get(q, float('nan')):>12.2e}" for r in refs)
            ok = "yes" if worst <= report.tolerance_for(q) else "NO"
            print(f"{q:<20}{row}{report.tolerance_for(q):>12.0e}  {ok}")
        for ref, note in report.notes.items():
            print(f"note ({ref}): {note}")
        if report.inertia_repaired:
            print(f"inertias repaired on {len(report.inertia_repaired)} body(ies), compared "
                  f"as repaired: {', '.join(report.inertia_repaired)}")
        print("PASS" if report.passed else "FAIL")
    return 0 if report.passed else 1


def cmd_simulate(args) -> int:
    import warnings

    import jax

    if args.x64:
        jax.config.update("jax_enable_x64", True)
    import numpy as np

    from jaxsim import compile_cache, runfile, settings, sim

    out = _check_out_file(args.out, ".npz")
    run = _settings(args)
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


def cmd_view(args) -> int:
    from jaxsim.viewer import view_command

    return view_command(args.run, model=args.model, port=args.port, export_path=args.export,
                        html_path=args.html)


def cmd_bench(args) -> int:
    from jaxsim.bench import bench_command

    return bench_command(args)


def _check_out_file(path: str, suffix: str):
    """``--out FILE``: refused (one line) unless it names a ``suffix`` file that is not a
    directory, in a writable folder (:func:`_check_writable_folder`), and is writable when
    it exists; checked before any work starts."""
    import os
    from pathlib import Path

    p = Path(path)
    if p.suffix != suffix:
        raise UsageError(f"--out must name a {suffix} file, got {path!r}")
    if p.exists() and p.is_dir():
        raise UsageError(f"--out {path!r} is a directory")
    _check_writable_folder(p.parent, path)
    if p.exists() and not os.access(p, os.W_OK):
        raise UsageError(f"--out {path!r} cannot be written (no write permission)")
    return p


def _check_writable_folder(folder, path: str) -> None:
    """Refuse ``--out path`` (one line) unless ``folder`` (or, while it does not exist, its
    nearest existing parent) is a writable directory; creates nothing."""
    import os

    probe = folder
    while not probe.exists():
        probe = probe.parent
    if not probe.is_dir() or not os.access(probe, os.W_OK | os.X_OK):
        raise UsageError(f"--out {path!r} cannot be written ({probe} is not a writable "
                         f"directory)")


def _scenario_outputs(out_dir, arrays: dict, summary: dict, plot) -> None:
    """Write trajectory.npz, summary.json and the plots into ``out_dir``
    (:func:`jaxsim.control.plots.save_run`); print the summary and where everything is."""
    from jaxsim import compile_cache
    from jaxsim.control.plots import save_run

    summary = {**summary, **compile_cache.timings()}
    paths = save_run(out_dir, arrays, summary, plot)
    print(json.dumps(summary, indent=2))
    print(f"trajectory: {paths['trajectory']}")
    print(f"summary:    {paths['summary']}")
    for p in paths["plots"]:
        print(f"plot:       {p}")
    print(f"view it: jaxsim view {paths['trajectory']}")


def _scenario_params(args) -> dict:
    """The parameter-file sections of a scenario command, the contact flags merged in."""
    return _settings(args).params


def cmd_walk(args) -> int:
    from jaxsim.control.plots import plot_walk
    from jaxsim.control.run import run_walk

    _check_out_dir(args.out)
    params = _scenario_params(args)
    loaded = _load(args.model, args)
    arrays, summary = run_walk(loaded, terrain=args.terrain, steps=args.steps,
                               wave_hand=args.wave_hand,
                               arm_compensation=not args.no_arm_compensation,
                               params=params, progress=not args.quiet)
    _scenario_outputs(args.out, arrays, summary, plot_walk)
    return 0


def cmd_push(args) -> int:
    from jaxsim.control.plots import plot_push
    from jaxsim.control.push import run_push

    _check_out_dir(args.out)
    params = _scenario_params(args)
    loaded = _load(args.model, args)
    arrays, summary = run_push(loaded, params=params, progress=not args.quiet)
    _scenario_outputs(args.out, arrays, summary, plot_push)
    return 0


def _check_out_dir(path: str):
    """``--out DIR``: refused (one line) when it is a file, or when it (or, while it does
    not exist, its nearest existing parent) is not a writable directory; checked before
    any work starts and creates nothing (the job creates the directory when it writes)."""
    from pathlib import Path

    p = Path(path)
    if p.exists() and not p.is_dir():
        raise UsageError(f"--out {path!r} exists and is not a directory")
    _check_writable_folder(p, path)
    return p


def _name_values(items, flag: str) -> dict:
    """``NAME=VALUE`` flags as {name: float}."""
    out = {}
    for item in items or ():
        name, sep, value = item.partition("=")
        if not sep or not name.strip():
            raise UsageError(f"{flag} expects NAME=VALUE, got {item!r}")
        try:
            out[name.strip()] = float(value)
        except ValueError:
            raise UsageError(f"{flag} {name.strip()}: {value!r} is not a number") from None
    return out


def cmd_tune_impedance(args) -> int:
    import jax

    jax.config.update("jax_enable_x64", True)
    from jaxsim import compile_cache, identify, recording
    from jaxsim import params as params_lib

    if args.optimizer == "lm" and args.gradient != "forward":
        raise UsageError("--gradient reverse goes with --optimizer lbfgs "
                         "(Levenberg-Marquardt uses the forward-mode Jacobian)")
    if args.heldout and not args.reference:
        raise UsageError("--heldout goes with --reference (the synthetic cases and the MJX "
                         "drop bring their own)")
    settings = identify.FitSettings(integrator=args.integrator or "rk4",
                                    max_dt=args.dt or identify.DEFAULT_MAX_DT,
                                    window=args.window, gradient=args.gradient,
                                    use_force=args.use_force)
    params = params_lib.load_file(args.params) if args.params else {}
    init = _name_values(args.init, "--init")
    fit = identify.parse_fit(args.fit) if args.fit else None
    names = fit or identify.FIT_DEFAULT
    if args.synthetic:
        if args.model or init or args.params:
            raise UsageError("--synthetic takes no --model, --init or --params (its starts "
                             "are --start factors of the truth)")
        cases = identify.SYNTHETIC_CASES if args.case == "all" else (args.case,)
        starts = _starts(args.start)
        out = _check_out_dir(args.out)
        summary = identify.run_synthetic(cases, starts, out, settings=settings, fit=fit,
                                         iterations=args.iterations, lr=args.lr,
                                         duration=args.duration, progress=not args.quiet,
                                         optimizer=args.optimizer)
    elif args.against:
        if not args.model:
            raise UsageError("--against mjx needs --model MODEL")
        loaded = _load(args.model, args)
        out = _check_out_dir(args.out)
        identify.check_job(loaded, names, settings, init, params)
        ref = identify.mjx_drop_reference(loaded, args.duration or 1.0, args.drop_height)
        summary = identify.run_fit(ref, names, settings=settings, out_dir=out, init=init,
                                   params=params, iterations=args.iterations, lr=args.lr,
                                   progress=not args.quiet, optimizer=args.optimizer)
    else:
        loaded = _load(args.model, args) if args.model else None
        # a batched run file gives one reference per rollout
        refs = [r for path in args.reference for r in recording.read_references(path, loaded)]
        loaded = loaded or refs[0].loaded
        # held-out motions replay the fit's model (their own model_xml must match its sizes)
        heldout = [r for path in args.heldout or ()
                   for r in recording.read_references(path, loaded)]
        replay = identify.plan_replay(refs, names, settings, args.integrator, args.dt)
        # the fitted parameters start from the model's values (or --init), never from a
        # recorded value: the start is taken before the recorded params are applied
        start = identify.check_job(loaded, names, replay.settings, init, params)
        fit_params = identify.merge_params(replay.params, params)
        identify.check_job(loaded, names, replay.settings, start, fit_params)
        for r in refs + heldout:
            identify.setup_fit(r, names, replay.settings, fit_params)
        out = _check_out_dir(args.out)
        print(f"jaxsim: {replay.note}", file=sys.stderr)
        if replay.warning:
            print(f"jaxsim: warning: {replay.warning}", file=sys.stderr)
        summary = identify.run_fit(refs, names, settings=replay.settings, out_dir=out,
                                   init=start, params=fit_params,
                                   iterations=args.iterations, lr=args.lr, heldout=heldout,
                                   progress=not args.quiet, optimizer=args.optimizer,
                                   replay=replay)
    summary = compile_cache.add_timings(out / "summary.json")
    print(json.dumps(summary, indent=2))
    print(f"summary: {out / 'summary.json'}")
    return 0


def _starts(text: str) -> tuple[float, ...]:
    try:
        starts = tuple(float(s) for s in text.split(",") if s.strip())
    except ValueError:
        raise UsageError(f"--start expects comma-separated factors, got {text!r}") from None
    if not starts or any(not (s > 0 and s != float("inf")) for s in starts):
        raise UsageError(f"--start factors must be > 0, got {text!r}")
    return starts


def cmd_tune_gains(args) -> int:
    from jaxsim.control import gain_tuning

    params = _scenario_params(args)
    names = tuple(n.strip() for n in args.gains.split(",") if n.strip()) if args.gains else (
        gain_tuning.DEFAULT_GAINS)
    loaded = _load(args.model, args)
    out = _check_out_dir(args.out)
    summary = gain_tuning.run_tuning(loaded, names, out_dir=out, train=args.train,
                                     heldout=args.heldout, horizon_steps=args.horizon_steps,
                                     iterations=args.iterations, lr=args.lr, seed=args.seed,
                                     window=args.window, params=params,
                                     progress=not args.quiet)
    print(json.dumps(summary, indent=2))
    print(f"summary: {out / 'summary.json'}")
    print(f"walk with it: jaxsim walk --terrain uneven --params {out / 'params.json'}")
    return 0


def cmd_sweep(args) -> int:
    import mujoco

    from jaxsim import sweep

    if args.list_params:
        print(sweep.list_params())
        return 0
    from jaxsim import settings

    loaded = {}

    def body_names_of(model: str, run) -> list[str]:
        if model not in loaded:
            loaded[model] = settings.load(run, model)
        mjm = loaded[model].mjmodel
        return [mujoco.mj_id2name(mjm, mujoco.mjtObj.mjOBJ_BODY, i) for i in range(mjm.nbody)]

    defn, opts = sweep.definition_from_args(args, body_names_of)
    if opts["settings"].x64:
        import jax

        jax.config.update("jax_enable_x64", True)
    out = _check_out_dir(opts["out"])
    sweep.check_out_dir_holds(out, defn, args.overwrite)
    sweep.initialize_processes(args)
    summary = sweep.run_sweep(loaded[defn["model"]], defn, out, overwrite=args.overwrite,
                              progress=not args.quiet, chunk=opts["chunk_size"])
    if summary is not None:
        print(json.dumps({k: summary[k] for k in ("rollouts", "counts", "fall_rate",
                                                   "divergence_rate", "rollouts_per_s",
                                                   "simulated_s_per_wall_s")}, indent=2))
        print(f"results: {out / 'results.csv'}")
        print(f"summary: {out / 'summary.json'}")
        for p in summary["plots"] + summary["trajectories"]:
            print(f"wrote:   {p}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="jaxsim", description="JAX floating-base robot simulator")
    p.add_argument("--no-compile-cache", action="store_true",
                   help="compile every program afresh and store none (the persistent "
                   "compilation cache, by default in ~/.cache/jaxsim/xla or "
                   "$JAXSIM_COMPILE_CACHE, is otherwise on)")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)

    s = sub.add_parser("info", help="DoF, bodies, mass, contact points, terrain of a model")
    s.add_argument("model", help="MJCF .xml, URDF .urdf, or 'humanoid'")
    s.add_argument("--json", action="store_true")
    _model_options(s, floor=True)
    s.set_defaults(func=cmd_info)

    s = sub.add_parser("check", help="compare our dynamics with MuJoCo C, MJX and Pinocchio")
    s.add_argument("model", help="MJCF .xml, URDF .urdf, or 'humanoid'")
    s.add_argument("--states", type=_positive_int, default=20, help="random states (20)")
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--trajectory", type=_positive_float, default=None, metavar="SECONDS",
                   help="also compare a contact-free rollout of this length")
    s.add_argument("--tol", type=_positive_float, default=1e-9,
                   help="relative tolerance for the kinematics/dynamics quantities")
    s.add_argument("--json", action="store_true", help="print one JSON object")
    _model_options(s)
    s.set_defaults(func=cmd_check)

    s = sub.add_parser("simulate", help="zero-torque simulation with soft contact")
    s.add_argument("model", help="MJCF .xml, URDF .urdf, or 'humanoid'")
    s.add_argument("--duration", type=_positive_float, required=True, metavar="T",
                   help="simulated time (s)")
    s.add_argument("--batch", type=_positive_int, default=1, help="rollouts (1)")
    s.add_argument("--noise", type=_nonneg_float, default=0.0, metavar="SIGMA",
                   help="Gaussian initial-state noise (rad, m, rad/s, m/s)")
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--quiet", action="store_true", help="no progress bar")
    s.add_argument("--out", required=True, metavar="RUN.npz")
    _settings_options(s, physics=True, start_pose=True, fixed_base=True)
    s.set_defaults(func=cmd_simulate)

    s = sub.add_parser("walk", help="whole-body walking (paper scenarios a and b)")
    s.add_argument("--model", default="humanoid", help="humanoid model (default: built-in)")
    s.add_argument("--terrain", choices=("flat", "uneven"), default="flat")
    s.add_argument("--steps", type=_positive_int, default=10)
    s.add_argument("--wave-hand", action="store_true", help="wave the right hand (a)")
    s.add_argument("--no-arm-compensation", action="store_true",
                   help="keep the arms still instead of cancelling the legs' yaw moment")
    s.add_argument("--quiet", action="store_true", help="no progress bar")
    s.add_argument("--out", default="runs/walk", metavar="DIR")
    _settings_options(s, physics=False, start_pose=False, fixed_base=False)
    s.set_defaults(func=cmd_walk)

    s = sub.add_parser("push", help="walk to a free box and push it (paper scenario c)")
    s.add_argument("--model", default="humanoid", help="humanoid model (default: built-in)")
    s.add_argument("--quiet", action="store_true", help="no progress bar")
    s.add_argument("--out", default="runs/push", metavar="DIR")
    _settings_options(s, physics=False, start_pose=False, fixed_base=False)
    s.set_defaults(func=cmd_push)

    s = sub.add_parser("tune", help="identify contact/model parameters, tune walking gains")
    tsub = s.add_subparsers(dest="job", required=True, parser_class=_Parser)
    t = tsub.add_parser("impedance", help="fit contact K, D, mu (and joint/mass parameters) "
                        "to a trajectory")
    src = t.add_mutually_exclusive_group(required=True)
    src.add_argument("--synthetic", action="store_true",
                     help="our own references with known parameters (box, humanoid, slide)")
    src.add_argument("--reference", metavar="FILE", action="append",
                     help="a recording to fit: a run file (a batched one: each rollout), "
                     "or an .npz (time, qpos[, qvel, ctrl]) or .csv (time,qpos_0,...[,qvel_0,"
                     "...][,ctrl_0,...]) in MuJoCo's layout with --model (repeatable: one "
                     "fit of all)")
    src.add_argument("--against", choices=("mjx",), help="fit to MJX's drop of --model")
    t.add_argument("--model", help="MJCF/URDF or 'humanoid': the model of --against mjx, or "
                   "of --reference files (default: the run file's model_xml)")
    t.add_argument("--heldout", metavar="FILE", action="append",
                   help="with --reference: a recording of the same model the fit does not "
                   "see, its replay error reported before and after (repeatable)")
    t.add_argument("--duration", type=_positive_float,
                   help="duration of the MJX drop (s, 1) or of the synthetic references "
                   "(s; box 0.8, humanoid 0.6, slide 0.5)")
    t.add_argument("--drop-height", type=_nonneg_float, default=0.05,
                   help="MJX drop: free bodies raised by this (m, 0.05)")
    t.add_argument("--case", choices=("all",) + ("box", "humanoid", "slide"), default="all",
                   help="synthetic case (all)")
    t.add_argument("--start", default="0.3,3",
                   help="synthetic starts as factors of the truth (0.3,3)")
    t.add_argument("--fit", help="parameters, comma-separated (stiffness,damping; also "
                   "mu_static, mu_dynamic, armature[:JOINT], joint_damping[:JOINT], "
                   "frictionloss[:JOINT], mass:BODY)")
    t.add_argument("--init", action="append", metavar="NAME=VALUE",
                   help="starting value of a fitted parameter (repeatable)")
    t.add_argument("--optimizer", choices=("lm", "lbfgs"), default="lm",
                   help="lm: Levenberg-Marquardt on the residual with its exact Jacobian; "
                   "lbfgs: optax L-BFGS on the loss (lm)")
    t.add_argument("--iterations", type=_positive_int, default=20,
                   help="most iterations (20; lm stops early once no step lowers the loss)")
    t.add_argument("--lr", type=_window_length, default=None,
                   help="lm: the largest change of a log-parameter per step (default inf: "
                   "no limit); lbfgs: the largest line-search step, a multiple of its "
                   "direction, the first of which is the gradient in log-parameters "
                   "(default 1)")
    t.add_argument("--params", metavar="FILE", help="parameter file (JSON) of the model")
    t.add_argument("--integrator", choices=("euler", "implicit", "rk4", "rk4-mjx"),
                   default=None, help="our integrator for the fit (default: the one the "
                   "reference records, else rk4)")
    t.add_argument("--dt", type=_positive_float, default=None,
                   help="largest physics step of the fit (s; default: the step the "
                   "reference records, else 2.5e-4)")
    t.add_argument("--window", type=_window_length, default=0.05,
                   help="multiple-shooting window (s, 0.05; inf: single shooting)")
    t.add_argument("--gradient", choices=("forward", "reverse"), default="forward",
                   help="with --optimizer lbfgs: how its gradient is taken (forward; lm "
                   "always uses the forward-mode Jacobian)")
    t.add_argument("--use-force", action="store_true",
                   help="also fit the reference's contact_force")
    t.add_argument("--quiet", action="store_true", help="no progress bar")
    t.add_argument("--out", required=True, metavar="DIR")
    _model_options(t, fixed_base=False)
    t.set_defaults(func=cmd_tune_impedance)

    t = tsub.add_parser("gains", help="tune the walking controller's gains over perturbed walks")
    t.add_argument("--model", default="humanoid", help="humanoid model (default: built-in)")
    t.add_argument("--gains", help="gains to tune, comma-separated (default: com_kp,com_kd,"
                   "dcm_k,zmp_k,swing_kp,swing_kd,torso_kp,torso_kd,joint_kp,joint_kd,w_com,"
                   "w_torso)")
    t.add_argument("--train", type=_positive_int, default=8, help="training conditions (8)")
    t.add_argument("--heldout", type=_positive_int, default=16,
                   help="held-out conditions, another seed, never trained on (16)")
    t.add_argument("--horizon-steps", type=_positive_int, default=2,
                   help="walking steps per rollout (2)")
    t.add_argument("--window", type=_window_length, default=float("inf"),
                   help="truncation window of the gradient (s; inf, the default: the whole "
                   "horizon)")
    t.add_argument("--iterations", type=_positive_int, default=40, help="Adam iterations (40)")
    t.add_argument("--lr", type=_positive_float, default=0.1,
                   help="Adam step (log-gains; 0.1)")
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--quiet", action="store_true", help="no progress bar")
    t.add_argument("--out", required=True, metavar="DIR")
    _settings_options(t, physics=False, start_pose=False, fixed_base=False)
    t.set_defaults(func=cmd_tune_gains)

    s = sub.add_parser("sweep", help="batched parameter sweeps of drop, walk and push "
                       "(sharded over devices and processes, resumable)")
    s.add_argument("--list-params", action="store_true",
                   help="list the sweepable parameters (name, unit, default, scenarios)")
    s.add_argument("--scenario", choices=("drop", "walk", "push"))
    s.add_argument("--model", help="MJCF/URDF or 'humanoid' (default: built-in)")
    s.add_argument("--grid", action="append", metavar="NAME=LO:HI:N",
                   help="N values from LO to HI (repeatable: full product)")
    s.add_argument("--log", action="append", metavar="NAME", help="log-spaced grid NAME")
    s.add_argument("--random", type=_positive_int, metavar="N",
                   help="N random points in the grids' LO:HI boxes instead of the product")
    s.add_argument("--lhs", action="store_true", help="Latin hypercube with --random")
    s.add_argument("--seed", type=int, help="seed of --random and of the noise draws (0)")
    s.add_argument("--set", action="append", metavar="NAME=VALUE",
                   help="a fixed value for every rollout (repeatable)")
    s.add_argument("--config", metavar="FILE.toml",
                   help="the same settings in TOML (the command line wins)")
    h = s.add_mutually_exclusive_group()
    h.add_argument("--duration", type=_positive_float, metavar="T", help="horizon (s)")
    h.add_argument("--steps", type=_positive_int, metavar="S",
                   help="walking steps (walk, push; the horizon is the whole walk)")
    s.add_argument("--terrain", choices=("flat", "uneven"), help="walk terrain (flat)")
    s.add_argument("--save-trajectories", type=int, metavar="K",
                   help="run files of K rollouts (best, worst, random)")
    s.add_argument("--chunk-size", type=_positive_int, metavar="N",
                   help="rollouts per chunk (default: from the memory estimate)")
    s.add_argument("--overwrite", action="store_true",
                   help="replace another sweep's results in --out")
    s.add_argument("--coordinator", metavar="HOST:PORT",
                   help="jax.distributed coordinator (or JAXSIM_COORDINATOR)")
    s.add_argument("--num-processes", type=_positive_int,
                   help="processes of a multi-process sweep (or JAXSIM_NUM_PROCESSES)")
    s.add_argument("--process-id", type=int, help="this process (or JAXSIM_PROCESS_ID)")
    s.add_argument("--quiet", action="store_true", help="no progress bar")
    s.add_argument("--out", metavar="DIR")
    _settings_options(s, physics=True, start_pose=True, fixed_base=True)
    s.set_defaults(func=cmd_sweep)

    s = sub.add_parser("view", help="play a run file in the browser (viser), or export it")
    s.add_argument("run", metavar="RUN.npz", help="run file (or a .viser recording to play)")
    s.add_argument("--model", help="model overriding the run's model_xml")
    s.add_argument("--port", type=_port, default=8080, help="HTTP port (8080)")
    s.add_argument("--export", metavar="FILE.viser", help="write a viser recording and exit")
    s.add_argument("--html", metavar="FILE.html", help="write an offline HTML player and exit")
    s.set_defaults(func=cmd_view)

    s = sub.add_parser("bench", help="benchmarks against MJX, MuJoCo C and Pinocchio")
    s.add_argument("--table", action="append", metavar="NAME",
                   help="table to run (repeatable; default all, each in its own process)")
    s.add_argument("--out", default="runs/bench", metavar="DIR",
                   help="results directory, one JSON per table (runs/bench)")
    s.add_argument("--batches", help="comma-separated batch sizes (default per table)")
    s.add_argument("--steps", type=_positive_int, help="physics steps per timed call")
    s.add_argument("--seconds", type=_positive_float,
                   help="standing: simulated seconds per timed call, the same at every "
                   "batch (1)")
    s.add_argument("--threads", type=_positive_int, default=1,
                   help="threads compiling batch sizes at once (contended compile times)")
    s.add_argument("--budget", type=_positive_float, default=2.0,
                   help="seconds of repeated calls per measurement (2)")
    s.add_argument("--timeout", type=_positive_float, help="per-table time limit (s)")
    s.add_argument("--total", type=_positive_float, help="time limit of all tables (s)")
    s.add_argument("--models", help="throughput-ours and standing models, comma-separated: "
                   "humanoid, mjx-humanoid or model paths (default humanoid,mjx-humanoid)")
    s.add_argument("--mjx-variants", help="throughput-mjx variants, comma-separated: "
                   "default, no-constraints (default both)")
    s.add_argument("--no-mjx-gradient", action="store_true", help="skip MJX's gradient")
    s.add_argument("--quick", action="store_true", help="tiny smoke run")
    s.add_argument("--report", nargs="?", const=True, default=None, metavar="FILE.md",
                   help="print the markdown of --out's JSON; with a markdown file (e.g. "
                   "BENCHMARKS.md), re-render its marked tables in place from the JSON "
                   "they name (paths relative to the current folder)")
    s.set_defaults(func=cmd_bench)
    return p


_NUMBER = re.compile(r"^-(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?$|^-(inf|infinity|nan)$", re.I)


def _negative_values(argv: list) -> list:
    """``--flag -1e5`` as ``--flag=-1e5``: argparse takes a token that starts with ``-`` and
    is not a plain decimal (``-1e5``, ``-inf``) for an option, so a negative number given
    as a flag's value would be refused as a missing argument instead of by the flag's own
    check (which names the flag and the value)."""
    out = []
    for tok in argv:
        if (out and _NUMBER.match(tok) and out[-1].startswith("--") and "=" not in out[-1]):
            out[-1] = f"{out[-1]}={tok}"
        else:
            out.append(tok)
    return out


def main(argv=None) -> int:
    from jaxsim import compile_cache, xla_flags

    xla_flags.apply()
    from jaxsim.tune import TuneDiverged

    try:
        args = build_parser().parse_args(_negative_values(
            sys.argv[1:] if argv is None else list(argv)))
        if args.func is not cmd_bench:  # benchmarks time the compilation itself
            if not args.no_compile_cache:
                compile_cache.enable()
            compile_cache.start_clock()
        return args.func(args)
    except (InputError, TuneDiverged) as e:
        msg = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        print(f"jaxsim: error: {msg}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
