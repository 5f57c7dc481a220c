"""``jaxsim walk``: whole-body walking on flat or uneven ground (paper scenarios a and b)."""

from __future__ import annotations

from jaxsim.cli.options import add_settings_options, load_model, positive_int, scenario_params
from jaxsim.cli.outputs import check_out_dir, write_scenario_outputs
from jaxsim.errors import InputError


def add_parser(sub) -> None:
    """Add ``jaxsim walk`` and its flags to the subcommands ``sub``."""
    s = sub.add_parser("walk", help="whole-body walking (paper scenarios a and b)")
    s.add_argument("--model", default="humanoid", help="humanoid model (default: built-in)")
    s.add_argument("--terrain", choices=("flat", "uneven"), default="flat")
    s.add_argument("--steps", type=positive_int, default=10)
    s.add_argument("--wave-hand", action="store_true", help="wave the right hand (a)")
    s.add_argument("--no-arm-compensation", action="store_true",
                   help="keep the arms still instead of cancelling the legs' yaw moment")
    s.add_argument("--parts", metavar="FILE.toml",
                   help="name the robot's parts (feet, hands, sole_prefixes, arm_joints, "
                        "swing_arm_joints, wave_joints, wave_joint) instead of finding them")
    s.add_argument("--show-parts", action="store_true",
                   help="print the parts, size, gait and start pose found, and exit")
    s.add_argument("--quiet", action="store_true", help="no progress bar")
    s.add_argument("--out", default="runs/walk", metavar="DIR")
    add_settings_options(s, physics=False, start_pose=False, fixed_base=False)
    s.set_defaults(func=cmd_walk)


def read_parts(args, loaded) -> dict | None:
    """The parts named by ``--parts FILE.toml`` (:func:`jaxsim.control.parts.read_parts_file`),
    or None (found from the model)."""
    from jaxsim.control.parts import read_parts_file

    return read_parts_file(args.parts, loaded.mjmodel) if args.parts else None


def describe_walker(loaded, params: dict, parts: dict | None, steps: int,
                    name: str | None = None) -> list[str]:
    """Lines saying what the walk of ``loaded`` (called ``name``, default its source) uses:
    each part and the rule that picked it
    (:func:`jaxsim.control.parts.find_parts`), the robot's size, the gait and gains' scale
    and the start pose (:func:`jaxsim.control.robot_scene.make_setup`)."""
    from jaxsim.control.parts import builtin_dimensions, find_parts
    from jaxsim.control.robot_scene import make_setup
    from jaxsim.control.run import walk_gait

    setup = make_setup(loaded, params, parts)
    named = setup.dims is None or parts or setup.parts.get("sole_points") is None
    lines = [f"parts of {name or loaded.source} ({'named' if named else 'found'}):"]
    try:
        rules = find_parts(loaded.mjmodel, setup.scene.points).rules
    except InputError as e:  # the named parts walk without the found ones
        rules = {"found": f"none ({e})"}
    p = setup.parts
    if named:
        rules = {**rules, "used": f"feet {p['feet']}, hands {p['hands']}, arm joints "
                                  f"{list(p['arm_joints'])} (by name)"}
    lines += [f"  {k:<17} {v}" for k, v in rules.items()]
    if setup.dims is not None:
        d, ref = setup.dims, builtin_dimensions()
        lines.append(f"  {'size':<17} leg {d.leg_length:.3f} m, hips {d.hip_spacing:.3f} m "
                     f"apart, foot {d.foot_length:.3f} x {d.foot_width:.3f} m, "
                     f"{d.mass:.1f} kg (scale {d.leg_length / ref.leg_length:.3f} of the "
                     f"built-in leg, {d.mass / ref.mass:.3f} of its mass)")
    g = walk_gait(steps, params, setup.dims)
    lines.append(f"  {'gait':<17} step {float(g.step_length):.3f} m, width "
                 f"{float(g.step_width):.3f} m, CoM {float(g.com_height):.3f} m, swing "
                 f"{float(g.swing_clearance):.3f} m, SS {float(g.ss_duration):.3f} s, "
                 f"DS {float(g.ds_duration):.3f} s")
    lines.append(f"  {'start':<17} {setup.start_rule}")
    return lines


def cmd_walk(args) -> int:
    """``jaxsim walk``: run the walking scenario and write its trajectory, summary and plots
    into ``--out``."""
    from jaxsim.control.plots import plot_walk
    from jaxsim.control.run import run_walk

    params = scenario_params(args)
    loaded = load_model(args.model, args)
    parts = read_parts(args, loaded)
    if args.show_parts:
        print("\n".join(describe_walker(loaded, params, parts, args.steps, args.model)))
        return 0
    check_out_dir(args.out)
    arrays, summary = run_walk(loaded, terrain=args.terrain, steps=args.steps,
                               wave_hand=args.wave_hand,
                               arm_compensation=not args.no_arm_compensation,
                               params=params, progress=not args.quiet, parts=parts)
    write_scenario_outputs(args.out, arrays, summary, plot_walk)
    return 0
