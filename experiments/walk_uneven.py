"""Scenario (b) of the paper's section V (Figs. 6-7): walk over blocks of 1-4 cm with the
arms swinging against the legs' yaw moment, and (unless --only-one) the same walk with the
arms held, to compare the yaw moment. Writes DIR/arm_compensation and DIR/no_arm_compensation.

    python experiments/walk_uneven.py [--steps 10] [--no-arm-compensation] [--only-one]
"""

import json
from pathlib import Path

from _common import load, parser, report


def main(argv=None):
    p = parser(__doc__.splitlines()[0], "runs/walk_uneven")
    p.add_argument("--steps", type=int, default=10)
    p.add_argument("--no-arm-compensation", action="store_true")
    p.add_argument("--only-one", action="store_true",
                   help="run only the selected arm mode (no comparison run)")
    a = p.parse_args(argv)
    from jaxsim.control.plots import save_run
    from jaxsim.control.run import run_walk

    loaded = load(a.model)
    modes = [not a.no_arm_compensation] if a.only_one else [True, False]
    results = {}
    for comp in modes:
        arrays, summary = run_walk(loaded, "uneven", a.steps, arm_compensation=comp,
                                   params=a.params, progress=not a.no_progress)
        name = "arm_compensation" if comp else "no_arm_compensation"
        report(save_run(Path(a.out) / name, arrays, summary), summary)
        results[name] = summary
    if len(results) == 2:
        on, off = results["arm_compensation"], results["no_arm_compensation"]
        cmp = {"yaw_moment_rms_nm": {"arm_compensation": on["yaw_moment_rms_nm"],
                                     "no_arm_compensation": off["yaw_moment_rms_nm"]},
               "reduction": 1.0 - on["yaw_moment_rms_nm"] / off["yaw_moment_rms_nm"]}
        (Path(a.out) / "comparison.json").write_text(json.dumps(cmp, indent=2) + "\n")
        print(json.dumps(cmp, indent=2))
    return 1 if any(r["fell"] for r in results.values()) else 0


if __name__ == "__main__":
    raise SystemExit(main())
