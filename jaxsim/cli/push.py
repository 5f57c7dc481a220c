"""``jaxsim push``: walk to a free box and push it (paper scenario c)."""

from __future__ import annotations

from jaxsim.cli.options import add_settings_options, load_model, scenario_params
from jaxsim.cli.outputs import check_out_dir, write_scenario_outputs


def add_parser(sub) -> None:
    """Add ``jaxsim push`` and its flags to the subcommands ``sub``."""
    s = sub.add_parser("push", help="walk to a free box and push it (paper scenario c)")
    s.add_argument("--model", default="humanoid", help="humanoid model (default: built-in)")
    s.add_argument("--parts", metavar="FILE.toml",
                   help="name the robot's parts instead of finding them (as jaxsim walk)")
    s.add_argument("--quiet", action="store_true", help="no progress bar")
    s.add_argument("--out", default="runs/push", metavar="DIR")
    add_settings_options(s, physics=False, start_pose=False, fixed_base=False)
    s.set_defaults(func=cmd_push)


def cmd_push(args) -> int:
    """``jaxsim push``: run the box-pushing scenario and write its trajectory, summary and
    plots into ``--out``."""
    from jaxsim.cli.walk import read_parts
    from jaxsim.control.plots import plot_push
    from jaxsim.control.push import run_push

    check_out_dir(args.out)
    params = scenario_params(args)
    loaded = load_model(args.model, args)
    arrays, summary = run_push(loaded, params=params, progress=not args.quiet,
                               parts=read_parts(args, loaded))
    write_scenario_outputs(args.out, arrays, summary, plot_push)
    return 0
