"""``jaxsim walk``: whole-body walking on flat or uneven ground (paper scenarios a and b)."""

from __future__ import annotations

from jaxsim.cli.options import add_settings_options, load_model, positive_int, scenario_params
from jaxsim.cli.outputs import check_out_dir, write_scenario_outputs


def add_parser(sub) -> None:
    """Add ``jaxsim walk`` and its flags to the subcommands ``sub``."""
    s = sub.add_parser("walk", help="whole-body walking (paper scenarios a and b)")
    s.add_argument("--model", default="humanoid", help="humanoid model (default: built-in)")
    s.add_argument("--terrain", choices=("flat", "uneven"), default="flat")
    s.add_argument("--steps", type=positive_int, default=10)
    s.add_argument("--wave-hand", action="store_true", help="wave the right hand (a)")
    s.add_argument("--no-arm-compensation", action="store_true",
                   help="keep the arms still instead of cancelling the legs' yaw moment")
    s.add_argument("--quiet", action="store_true", help="no progress bar")
    s.add_argument("--out", default="runs/walk", metavar="DIR")
    add_settings_options(s, physics=False, start_pose=False, fixed_base=False)
    s.set_defaults(func=cmd_walk)


def cmd_walk(args) -> int:
    """``jaxsim walk``: run the walking scenario and write its trajectory, summary and plots
    into ``--out``."""
    from jaxsim.control.plots import plot_walk
    from jaxsim.control.run import run_walk

    check_out_dir(args.out)
    params = scenario_params(args)
    loaded = load_model(args.model, args)
    arrays, summary = run_walk(loaded, terrain=args.terrain, steps=args.steps,
                               wave_hand=args.wave_hand,
                               arm_compensation=not args.no_arm_compensation,
                               params=params, progress=not args.quiet)
    write_scenario_outputs(args.out, arrays, summary, plot_walk)
    return 0
