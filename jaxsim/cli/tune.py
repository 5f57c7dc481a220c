"""``jaxsim tune``: ``impedance`` fits contact (and joint/mass) parameters to a trajectory,
``gains`` tunes the walking controller's gains over perturbed walks."""

from __future__ import annotations

import json
import sys

from jaxsim.cli.options import (Parser, UsageError, add_model_options, add_settings_options,
                                load_model, nonneg_float, positive_float, positive_int,
                                scenario_params, window_length)
from jaxsim.cli.outputs import check_out_dir


def add_parser(sub) -> None:
    """Add ``jaxsim tune`` and its jobs (impedance, gains) to the subcommands ``sub``."""
    s = sub.add_parser("tune", help="identify contact/model parameters, tune walking gains")
    tsub = s.add_subparsers(dest="job", required=True, parser_class=Parser)
    add_impedance_parser(tsub)
    add_gains_parser(tsub)


def add_impedance_parser(tsub) -> None:
    """Add ``jaxsim tune impedance`` and its flags to the jobs ``tsub``."""
    t = tsub.add_parser("impedance", help="fit contact K, D, mu (and joint/mass parameters) "
                        "to a trajectory")
    src = t.add_mutually_exclusive_group(required=True)
    src.add_argument("--synthetic", action="store_true",
                     help="our own recordings, simulated with known parameters (box, humanoid, "
                     "slide)")
    src.add_argument("--reference", metavar="FILE", action="append",
                     help="the reference recording to fit: a run file (a batched one: each "
                     "rollout), or an .npz (time, qpos[, qvel, ctrl]) or .csv (time,qpos_0,"
                     "...[,qvel_0,...][,ctrl_0,...]) in MuJoCo's layout with --model "
                     "(repeatable: one fit of all)")
    src.add_argument("--against", choices=("mjx",), help="fit to MJX's drop of --model")
    t.add_argument("--model", help="MJCF/URDF or 'humanoid': the model of --against mjx, or "
                   "of --reference files (default: the run file's model_xml)")
    t.add_argument("--heldout", metavar="FILE", action="append",
                   help="with --reference: a recording of the same model the fit does not "
                   "see, its replay error reported before and after (repeatable)")
    t.add_argument("--duration", type=positive_float,
                   help="duration of the MJX drop (s, 1) or of the synthetic recordings "
                   "(s; box 0.8, humanoid 0.6, slide 0.5)")
    t.add_argument("--drop-height", type=nonneg_float, default=0.05,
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
    t.add_argument("--iterations", type=positive_int, default=20,
                   help="most iterations (20; lm stops early once no step lowers the loss)")
    t.add_argument("--lr", type=window_length, default=None,
                   help="lm: the largest change of a log-parameter per step (default inf: "
                   "no limit); lbfgs: the largest line-search step, a multiple of its "
                   "direction, the first of which is the gradient in log-parameters "
                   "(default 1)")
    t.add_argument("--params", metavar="FILE", help="parameter file (JSON) of the model")
    t.add_argument("--integrator", choices=("euler", "implicit", "rk4", "rk4-mjx"),
                   default=None, help="our integrator for the fit (default: the one the "
                   "--reference file records, else rk4)")
    t.add_argument("--dt", type=positive_float, default=None,
                   help="largest physics step of the fit (s; default: the step the "
                   "--reference file records, else 2.5e-4)")
    t.add_argument("--window", type=window_length, default=0.05,
                   help="multiple-shooting window (s, 0.05; inf: single shooting)")
    t.add_argument("--gradient", choices=("forward", "reverse"), default="forward",
                   help="with --optimizer lbfgs: how its gradient is taken (forward; lm "
                   "always uses the forward-mode Jacobian)")
    t.add_argument("--use-force", action="store_true",
                   help="also fit the reference's contact_force")
    t.add_argument("--quiet", action="store_true", help="no progress bar")
    t.add_argument("--out", required=True, metavar="DIR")
    add_model_options(t, fixed_base=False)
    t.set_defaults(func=cmd_tune_impedance)


def cmd_tune_impedance(args) -> int:
    """``jaxsim tune impedance``: fit the named parameters to the synthetic cases, an MJX
    drop or the user's recordings; write and print the fit's summary."""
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
        out = check_out_dir(args.out)
        summary = identify.run_synthetic(cases, starts, out, settings=settings, fit=fit,
                                         iterations=args.iterations, lr=args.lr,
                                         duration=args.duration, progress=not args.quiet,
                                         optimizer=args.optimizer)
    elif args.against:
        if not args.model:
            raise UsageError("--against mjx needs --model MODEL")
        loaded = load_model(args.model, args)
        out = check_out_dir(args.out)
        identify.check_job(loaded, names, settings, init, params)
        rec = identify.mjx_drop_recording(loaded, args.duration or 1.0, args.drop_height)
        summary = identify.run_fit(rec, names, settings=settings, out_dir=out, init=init,
                                   params=params, iterations=args.iterations, lr=args.lr,
                                   progress=not args.quiet, optimizer=args.optimizer)
    else:
        loaded = load_model(args.model, args) if args.model else None
        # a batched run file gives one recording per rollout
        recs = [r for path in args.reference for r in recording.read_recordings(path, loaded)]
        loaded = loaded or recs[0].loaded
        # held-out motions replay the fit's model (their own model_xml must match its sizes)
        heldout = [r for path in args.heldout or ()
                   for r in recording.read_recordings(path, loaded)]
        replay = identify.plan_replay(recs, names, settings, args.integrator, args.dt)
        # the fitted parameters start from the model's values (or --init), never from a
        # recorded value: the start is taken before the recorded params are applied
        start = identify.check_job(loaded, names, replay.settings, init, params)
        fit_params = identify.merge_params(replay.params, params)
        identify.check_job(loaded, names, replay.settings, start, fit_params)
        for r in recs + heldout:
            identify.setup_fit(r, names, replay.settings, fit_params)
        out = check_out_dir(args.out)
        print(f"jaxsim: {replay.note}", file=sys.stderr)
        if replay.warning:
            print(f"jaxsim: warning: {replay.warning}", file=sys.stderr)
        summary = identify.run_fit(recs, names, settings=replay.settings, out_dir=out,
                                   init=start, params=fit_params,
                                   iterations=args.iterations, lr=args.lr, heldout=heldout,
                                   progress=not args.quiet, optimizer=args.optimizer,
                                   replay=replay)
    summary = compile_cache.add_timings(out / "summary.json")
    print(json.dumps(summary, indent=2))
    print(f"summary: {out / 'summary.json'}")
    return 0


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


def _starts(text: str) -> tuple[float, ...]:
    try:
        starts = tuple(float(s) for s in text.split(",") if s.strip())
    except ValueError:
        raise UsageError(f"--start expects comma-separated factors, got {text!r}") from None
    if not starts or any(not (s > 0 and s != float("inf")) for s in starts):
        raise UsageError(f"--start factors must be > 0, got {text!r}")
    return starts


def add_gains_parser(tsub) -> None:
    """Add ``jaxsim tune gains`` and its flags to the jobs ``tsub``."""
    t = tsub.add_parser("gains", help="tune the walking controller's gains over perturbed walks")
    t.add_argument("--model", default="humanoid", help="humanoid model (default: built-in)")
    t.add_argument("--gains", help="gains to tune, comma-separated (default: com_kp,com_kd,"
                   "dcm_k,zmp_k,swing_kp,swing_kd,torso_kp,torso_kd,joint_kp,joint_kd,w_com,"
                   "w_torso)")
    t.add_argument("--train", type=positive_int, default=32,
                   help="training conditions per tuning, the pool of its minibatches (32)")
    t.add_argument("--minibatch", type=positive_int,
                   help="training conditions per iteration, drawn afresh from the pool "
                   "(4, or --train when fewer)")
    t.add_argument("--calibration", type=positive_int, default=32,
                   help="conditions whose default-gain terms fix the loss scales (32)")
    t.add_argument("--validation", type=positive_int, default=8,
                   help="conditions that choose the iterate and stop early (8)")
    t.add_argument("--heldout", type=positive_int, default=16,
                   help="held-out conditions, never trained or validated on (16)")
    t.add_argument("--horizon-steps", type=positive_int, default=2,
                   help="walking steps per rollout (2)")
    t.add_argument("--window", type=window_length, default=float("inf"),
                   help="truncation window of the gradient (s; inf, the default: the whole "
                   "horizon)")
    t.add_argument("--iterations", type=positive_int, default=40,
                   help="most Adam iterations per tuning (40)")
    t.add_argument("--lr", type=positive_float, default=0.05,
                   help="Adam's first step (log-gains), cosine-decayed to a tenth (0.05)")
    t.add_argument("--clip", type=positive_float, default=1.0,
                   help="largest global norm of the gradient Adam is given (1.0)")
    t.add_argument("--validate-every", type=positive_int, default=5,
                   help="iterations between validations (5)")
    t.add_argument("--patience", type=int, default=3,
                   help="validations in a row without improvement that stop a tuning "
                   "(3; 0: never early)")
    t.add_argument("--tail", type=positive_float, default=1.0,
                   help="train the mean loss of each minibatch's worst fraction of "
                   "conditions (1.0: the mean of all)")
    t.add_argument("--seed", type=int, default=0,
                   help="the job's seed: every condition set derives its own (0)")
    t.add_argument("--seeds", type=positive_int, default=1,
                   help="independent tunings; the summary gives the held-out change as "
                   "mean ± sd (1)")
    t.add_argument("--quiet", action="store_true", help="no progress bar")
    t.add_argument("--out", required=True, metavar="DIR")
    add_settings_options(t, physics=False, start_pose=False, fixed_base=False)
    t.set_defaults(func=cmd_tune_gains)


def cmd_tune_gains(args) -> int:
    """``jaxsim tune gains``: ``--seeds`` tunings of the walking gains over minibatches of
    perturbed training walks, each iterate chosen on validation walks, scored on
    held-out ones (:func:`jaxsim.control.gain_tuning_job.run_job`); write and print the
    summary."""
    from jaxsim.control import gain_tuning, gain_tuning_job

    params = scenario_params(args)
    names = tuple(n.strip() for n in args.gains.split(",") if n.strip()) if args.gains else (
        gain_tuning.DEFAULT_GAINS)
    options = gain_tuning_job.JobOptions(
        calibration=args.calibration, validation=args.validation, heldout=args.heldout,
        train=args.train, minibatch=args.minibatch or min(4, args.train),
        horizon_steps=args.horizon_steps, window=args.window, iterations=args.iterations,
        lr=args.lr, clip=args.clip, validate_every=args.validate_every,
        patience=args.patience, tail=args.tail, seed=args.seed, seeds=args.seeds)
    options.check()
    gain_tuning.check_gain_names(names)
    loaded = load_model(args.model, args)
    out = check_out_dir(args.out)
    # run_job refuses a model that cannot walk before any work
    summary = gain_tuning_job.run_job(loaded, names, out_dir=out, options=options,
                                      params=params, progress=not args.quiet)
    change = summary["heldout_change"]
    print(json.dumps({k: v for k, v in summary.items() if k != "tunings"}, indent=2))
    print(f"held-out loss change over {options.seeds} tuning(s): "
          f"{100 * change['mean']:+.1f} ± {100 * change['sd']:.1f} %")
    print(f"summary: {out / 'summary.json'}")
    print(f"walk with it: jaxsim walk --terrain uneven --params {out / 'params.json'}")
    return 0
