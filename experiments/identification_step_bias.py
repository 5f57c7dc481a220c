"""How far from the truth does the fit's own discretisation put the fitted contact law?

    python experiments/identification_step_bias.py --out DIR [--case humanoid]
        [--steps rk4:5e-4,rk4:2.5e-4,euler:5e-4] [--iterations 8]

Fits the synthetic case (:func:`jaxsim.identify.synthetic_reference`: RK4 at 0.1 ms,
sampled every 1 ms) starting *at* the truth, so the L-BFGS iterations only move to where
the fit's rollout (each ``integrator:max_dt``) matches the reference best: the distance of
that optimum from the truth is the bias the step causes. Writes
``DIR/identification-step-bias-<case>.json`` (every fit's values, relative errors, losses,
wall time; command, versions, machine).
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", required=True)
    ap.add_argument("--case", default="humanoid")
    ap.add_argument("--steps", default="rk4:5e-4,rk4:2.5e-4,euler:5e-4")
    ap.add_argument("--iterations", type=int, default=8)
    args = ap.parse_args(argv)

    import jax

    jax.config.update("jax_enable_x64", True)
    import numpy as np

    from jaxsim import identify, tune
    from jaxsim.bench import environment

    ref = identify.synthetic_reference(args.case)
    truth = identify.SYNTHETIC_TRUTH[args.case]
    names = tuple(truth)
    fixed = {"contact": identify.SYNTHETIC_FIXED[args.case]}
    fits = []
    for item in args.steps.split(","):
        integrator, dt = item.split(":")
        settings = identify.FitSettings(integrator=integrator, max_dt=float(dt))
        setup = identify.setup_fit(ref, names, settings, fixed)
        prob = identify.make_problem(setup, ref, np.log([truth[n] for n in names]))
        with tempfile.TemporaryDirectory() as tmp:
            h = tune.optimise(prob, optimizer="lbfgs", iterations=args.iterations, lr=1.0,
                              out_dir=tmp, definition={"step": item}, progress=False)
        final = prob.to_values(h.x)
        rel = {n: final[n] / truth[n] - 1.0 for n in names}
        fits.append({"integrator": integrator, "max_dt": float(dt), "final": final,
                     "rel_error": rel, "losses": h.losses.tolist(),
                     "wall_time_s": h.wall_time_s})
        print(f"{item}: " + ", ".join(f"{n} {100 * e:+.3f} %" for n, e in rel.items()),
              flush=True)
    result = {"question": "bias of the fitted contact law from the fit's own step",
              "case": args.case, "truth": truth, "reference": {
                  "integrator": identify.REFERENCE_INTEGRATOR, "dt": identify.REFERENCE_DT,
                  "sample_dt": identify.SAMPLE_DT}, "fits": fits,
              "environment": environment(" ".join(["python"] + sys.argv))}
    path = Path(args.out) / f"identification-step-bias-{args.case}.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(result, indent=2) + "\n")
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
