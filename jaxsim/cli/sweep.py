"""``jaxsim sweep``: batched parameter sweeps of drop, walk and push (sharded, resumable)."""

from __future__ import annotations

import json

from jaxsim.cli.options import add_settings_options, positive_float, positive_int
from jaxsim.cli.outputs import check_out_dir


def add_parser(sub) -> None:
    """Add ``jaxsim sweep`` and its flags to the subcommands ``sub``."""
    s = sub.add_parser("sweep", help="batched parameter sweeps of drop, walk and push "
                       "(sharded over devices and processes, resumable)")
    s.add_argument("--list-params", action="store_true",
                   help="list the sweepable parameters (name, unit, default, scenarios)")
    s.add_argument("--scenario", choices=("drop", "walk", "push"))
    s.add_argument("--model", help="MJCF/URDF or 'humanoid' (default: built-in)")
    s.add_argument("--grid", action="append", metavar="NAME=LO:HI:N",
                   help="N values from LO to HI (repeatable: full product)")
    s.add_argument("--log", action="append", metavar="NAME", help="log-spaced grid NAME")
    s.add_argument("--random", type=positive_int, metavar="N",
                   help="N random points in the grids' LO:HI boxes instead of the product")
    s.add_argument("--lhs", action="store_true", help="Latin hypercube with --random")
    s.add_argument("--seed", type=int, help="seed of --random and of the noise draws (0)")
    s.add_argument("--set", action="append", metavar="NAME=VALUE",
                   help="a fixed value for every rollout (repeatable)")
    s.add_argument("--config", metavar="FILE.toml",
                   help="the same settings in TOML (the command line wins)")
    h = s.add_mutually_exclusive_group()
    h.add_argument("--duration", type=positive_float, metavar="T", help="horizon (s)")
    h.add_argument("--steps", type=positive_int, metavar="S",
                   help="walking steps (walk, push; the horizon is the whole walk)")
    s.add_argument("--terrain", choices=("flat", "uneven"), help="walk terrain (flat)")
    s.add_argument("--save-trajectories", type=int, metavar="K",
                   help="run files of K rollouts (best, worst, random)")
    s.add_argument("--chunk-size", type=positive_int, metavar="N",
                   help="rollouts per chunk (default: from the memory estimate)")
    s.add_argument("--overwrite", action="store_true",
                   help="replace another sweep's results in --out")
    s.add_argument("--coordinator", metavar="HOST:PORT",
                   help="jax.distributed coordinator (or JAXSIM_COORDINATOR)")
    s.add_argument("--num-processes", type=positive_int,
                   help="processes of a multi-process sweep (or JAXSIM_NUM_PROCESSES)")
    s.add_argument("--process-id", type=int, help="this process (or JAXSIM_PROCESS_ID)")
    s.add_argument("--quiet", action="store_true", help="no progress bar")
    s.add_argument("--out", metavar="DIR")
    add_settings_options(s, physics=True, start_pose=True, fixed_base=True)
    s.set_defaults(func=cmd_sweep)


def cmd_sweep(args) -> int:
    """``jaxsim sweep``: run the sweep the flags (and ``--config``) define into ``--out``, or
    list the sweepable parameters; print its counts and rates."""
    import mujoco

    from jaxsim import sweep, xla_flags

    xla_flags.apply_host_devices()  # before the first JAX computation: one device per core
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
    out = check_out_dir(opts["out"])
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
