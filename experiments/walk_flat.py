"""Scenario (a) of the paper's section V (Figs. 4-5): walk on flat ground while waving the
right hand. Writes trajectory.npz, summary.json and the ZMP/CoM plots to --out.

    python experiments/walk_flat.py [--steps 10] [--no-wave] [--out runs/walk_flat]
"""

from _common import load, parser, report


def main(argv=None):
    p = parser(__doc__.splitlines()[0], "runs/walk_flat")
    p.add_argument("--steps", type=int, default=10)
    p.add_argument("--no-wave", action="store_true", help="keep the right arm down")
    p.add_argument("--no-arm-compensation", action="store_true")
    a = p.parse_args(argv)
    from jaxsim.control.plots import save_run
    from jaxsim.control.run import run_walk

    arrays, summary = run_walk(load(a.model), "flat", a.steps, wave_hand=not a.no_wave,
                               arm_compensation=not a.no_arm_compensation,
                               params=a.params, progress=not a.no_progress)
    report(save_run(a.out, arrays, summary), summary)
    return 1 if summary["fell"] else 0


if __name__ == "__main__":
    raise SystemExit(main())
