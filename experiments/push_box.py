"""Scenario (c) of the paper's section V (Fig. 8): walk to a free box (5 kg, 0.4 m cube,
mu 0.5), touch it with the right hand and push it. Writes trajectory.npz, summary.json, the
ZMP/CoM plots and hand_force.png to --out.

    python experiments/push_box.py [--steps 4] [--mass 5] [--force 35] [--out runs/push_box]
"""

from _common import load, parser, report


def main(argv=None):
    p = parser(__doc__.splitlines()[0], "runs/push_box")
    p.add_argument("--steps", type=int, default=4, help="steps before reaching the box")
    p.add_argument("--mass", type=float, default=5.0, help="box mass, kg")
    p.add_argument("--size", type=float, default=0.4, help="box edge, m")
    p.add_argument("--mu", type=float, default=0.5, help="box-floor friction")
    p.add_argument("--force", type=float, default=35.0, help="commanded push force, N")
    a = p.parse_args(argv)
    from jaxsim.control.plots import plot_push, save_run
    from jaxsim.control.push import PushParams, run_push

    push = PushParams(steps=a.steps, box_mass=a.mass, box_size=a.size, box_mu=a.mu,
                      push_force=a.force)
    arrays, summary = run_push(load(a.model), params=a.params,
                               progress=not a.no_progress, push=push)
    report(save_run(a.out, arrays, summary, plot_push), summary)
    return 1 if summary["fell"] else 0


if __name__ == "__main__":
    raise SystemExit(main())
