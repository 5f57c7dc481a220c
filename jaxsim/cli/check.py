"""``jaxsim check MODEL``: our kinematics and dynamics of a model against the baselines
(MuJoCo C, MJX, Pinocchio), as a table or one JSON object; exit status 1 on a failure."""

from __future__ import annotations

import json
import sys

from jaxsim.cli.options import add_model_options, load_model, positive_float, positive_int


def add_parser(sub) -> None:
    """Add ``jaxsim check`` and its flags to the subcommands ``sub``."""
    s = sub.add_parser("check", help="compare our dynamics with MuJoCo C, MJX and Pinocchio")
    s.add_argument("model", help="MJCF .xml, URDF .urdf, or 'humanoid'")
    s.add_argument("--states", type=positive_int, default=20, help="random states (20)")
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--trajectory", type=positive_float, default=None, metavar="SECONDS",
                   help="also compare a contact-free rollout of this length")
    s.add_argument("--tol", type=positive_float, default=1e-9,
                   help="relative tolerance for the kinematics/dynamics quantities")
    s.add_argument("--json", action="store_true", help="print one JSON object")
    add_model_options(s)
    s.set_defaults(func=cmd_check)


def cmd_check(args) -> int:
    """``jaxsim check``: compare our dynamics of the model with every installed baseline in
    float64; print the table or JSON; exit status 1 when a quantity exceeds its tolerance."""
    import jax

    jax.config.update("jax_enable_x64", True)
    from jaxsim.check import check_model

    loaded = load_model(args.model, args)
    say = None if args.json else (lambda s: print(f"... {s}", file=sys.stderr))
    report = check_model(loaded, n_states=args.states, seed=args.seed,
                         trajectory_seconds=args.trajectory, tolerance=args.tol, progress=say)
    if args.json:
        print(json.dumps(report.to_json(), indent=2))
    else:
        names = list(report.by_baseline)
        print(f"jaxsim check {loaded.source}: {report.states} random states, float64, "
              f"references: {', '.join(report.baselines)}")
        print(f"{'quantity':<20}" + "".join(f"{b:>12}" for b in names) + f"{'tolerance':>12}  ok")
        for q, worst in report.errors.items():
            row = "".join(f"{report.by_baseline[b].get(q, float('nan')):>12.2e}" for b in names)
            ok = "yes" if worst <= report.tolerance_for(q) else "NO"
            print(f"{q:<20}{row}{report.tolerance_for(q):>12.0e}  {ok}")
        for name, note in report.notes.items():
            print(f"note ({name}): {note}")
        if report.inertia_repaired:
            print(f"inertias repaired on {len(report.inertia_repaired)} body(ies), compared "
                  f"as repaired: {', '.join(report.inertia_repaired)}")
        print("PASS" if report.passed else "FAIL")
    return 0 if report.passed else 1
