"""Does the identification loss lead L-BFGS to the true contact law from far away, with one
long rollout (single shooting) and with restarted windows (multiple shooting)?

    python experiments/identification_well_posed.py --out DIR [--case box] [--starts 0.3,3]
        [--windows 0.02,0.05,0.2,inf] [--iterations 30]

For each window length and start (a factor on every true parameter), ``jaxsim tune
impedance``'s fit of the synthetic case (:func:`jaxsim.identify.synthetic_recording`: RK4 at
0.1 ms, sampled every 1 ms; the fit: RK4 at 0.25 ms) runs ``--iterations`` L-BFGS
iterations; ``inf`` is one window over the whole reference (single shooting). Also the
loss along K with D at its true value (the landscape L-BFGS sees). Writes
``DIR/identification-well-posed-<case>.json`` with every fit's loss curve, final values,
relative errors and wall time, and the command, versions and machine.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import tempfile
from pathlib import Path



def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", required=True)
    ap.add_argument("--case", default="box")
    ap.add_argument("--starts", default="0.3,3")
    ap.add_argument("--windows", default="0.02,0.05,0.2,inf")
    ap.add_argument("--iterations", type=int, default=30)
    ap.add_argument("--landscape", type=int, default=25, help="points of the K scan")
    args = ap.parse_args(argv)

    import jax

    jax.config.update("jax_enable_x64", True)
    import numpy as np

    from jaxsim import identify, tune
    from jaxsim.bench import environment

    ref = identify.synthetic_recording(args.case)
    truth = identify.SYNTHETIC_TRUTH[args.case]
    names = tuple(truth)
    fixed = {"contact": identify.SYNTHETIC_FIXED[args.case]}
    starts = [float(s) for s in args.starts.split(",")]
    windows = [math.inf if w.strip() == "inf" else float(w) for w in args.windows.split(",")]
    fits, landscapes = [], {}
    for w in windows:
        settings = identify.FitSettings(window=w)
        setup = identify.setup_fit(ref, names, settings, fixed)
        x_true = np.log([truth[n] for n in names])
        prob = identify.make_problem(setup, ref, x_true)
        ks = np.linspace(np.log(0.2), np.log(5.0), args.landscape)
        value = jax.jit(prob.value)
        xt = jax.numpy.asarray(x_true)
        landscapes[str(w)] = {"log_k_over_truth": ks.tolist(),
                              "loss": [float(value(xt.at[0].add(dk))) for dk in ks]}
        for s in starts:
            x0 = np.log([s * truth[n] for n in names])
            prob = identify.make_problem(setup, ref, x0)
            with tempfile.TemporaryDirectory() as tmp:
                h = tune.optimise(prob, optimizer="lbfgs", iterations=args.iterations,
                                  lr=1.0, out_dir=tmp, definition={"w": str(w), "s": s},
                                  progress=False)
            final = prob.to_values(h.x)
            rel = {n: final[n] / truth[n] - 1.0 for n in names}
            fits.append({"window_s": None if math.isinf(w) else w, "start": s,
                         "losses": h.losses.tolist(), "final": final, "rel_error": rel,
                         "wall_time_s": h.wall_time_s})
            print(f"window {w} start {s}x: " + ", ".join(f"{n} {100 * e:+.2f} %"
                                                         for n, e in rel.items()), flush=True)
    result = {"question": "does the loss lead L-BFGS to the truth from 0.3x and 3x?",
              "case": args.case, "truth": truth, "fits": fits, "landscape_k": landscapes,
              "environment": environment(" ".join(["python"] + sys.argv))}
    path = Path(args.out) / f"identification-well-posed-{args.case}.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(result, indent=2) + "\n")
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
