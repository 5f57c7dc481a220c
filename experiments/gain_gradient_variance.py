"""How noisy is the gain-tuning gradient across conditions, over the whole horizon and with
truncation windows, and does it agree with finite differences?

    python experiments/gain_gradient_variance.py --out DIR [--conditions 8]
        [--horizon-steps 2] [--windows inf,0.5] [--fd-step 0.02]

Builds ``jaxsim tune gains``' task (:func:`jaxsim.control.gain_tuning.make_task`) and, at
the default gains, takes each training condition's loss gradient alone (one compiled
program per window length, called once per condition): the mean over conditions is the
tuning gradient, the standard deviation its spread, and ``|mean| / (std / √B)`` the
signal-to-noise ratio of the batch mean per gain. For the full horizon it also compares
the batch gradient with central differences of the batch loss (step ``--fd-step`` in each
log-gain) for the three gains with the largest mean gradient. Writes
``DIR/gain-gradient-variance.json`` (every condition's gradient, the statistics, the
finite differences, times, command, versions, machine).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path



def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", required=True)
    ap.add_argument("--conditions", type=int, default=8)
    ap.add_argument("--horizon-steps", type=int, default=2)
    ap.add_argument("--windows", default="inf,0.5")
    ap.add_argument("--fd-step", type=float, default=0.02)
    args = ap.parse_args(argv)

    import jax
    import jax.numpy as jnp
    import numpy as np

    from jaxsim.bench import environment
    from jaxsim.control import gain_tuning as G
    from jaxsim.control.run import walk_gains
    from jaxsim.load import load_mjmodel

    loaded = load_mjmodel("humanoid")
    defaults = walk_gains()
    names = G.DEFAULT_GAINS
    to_gains, x0, _ = G.gain_parameters(names, defaults)
    x0 = jnp.asarray(x0, jnp.float32)
    results = {}
    for w in [math.inf if s.strip() == "inf" else float(s) for s in args.windows.split(",")]:
        task = G.make_task(loaded, horizon_steps=args.horizon_steps, train=args.conditions,
                           heldout=1, window=w)
        base, _ = G.evaluate(task, defaults, task.train, False)
        scales = {k: float(jnp.mean(base[k])) for k in ("zmp", "com", "effort")}
        one = lambda tree, i: jax.tree_util.tree_map(lambda x: x[i:i + 1], tree)

        def loss(x, prepared):
            terms, _ = G.batch_terms(task, to_gains(x), prepared)
            return G.total_loss(terms, scales)

        grad = jax.jit(jax.grad(loss))
        t0 = time.perf_counter()
        grads = np.stack([np.asarray(grad(x0, one(task.train, i)))
                          for i in range(args.conditions)])
        elapsed = time.perf_counter() - t0
        mean, std = grads.mean(0), grads.std(0, ddof=1)
        snr = np.abs(mean) / np.maximum(std / np.sqrt(len(grads)), 1e-30)
        entry = {"window_s": None if math.isinf(w) else w, "n_control": task.n_control,
                 "per_condition": grads.tolist(), "mean": mean.tolist(), "std": std.tolist(),
                 "snr_of_batch_mean": snr.tolist(), "seconds": elapsed}
        if math.isinf(w):
            value = jax.jit(loss)
            top = np.argsort(-np.abs(mean))[:3]
            fd = {}
            for i in top:
                e = jnp.zeros_like(x0).at[i].set(args.fd_step)
                fd[names[i]] = {"central_difference": float(
                    (value(x0 + e, task.train) - value(x0 - e, task.train)) / (2 * args.fd_step)),
                    "gradient": float(mean[i])}
            entry["finite_differences"] = fd
        results["inf" if math.isinf(w) else str(w)] = entry
        print(f"window {w}: " + ", ".join(f"{n} {m:+.3g}±{s:.2g} (snr {r:.1f})" for n, m, s, r
                                         in zip(names, mean, std, snr)), flush=True)
    out = {"question": "spread of the gain-tuning gradient across conditions",
           "gains": list(names), "conditions": args.conditions,
           "horizon_steps": args.horizon_steps, "results": results,
           "environment": environment(" ".join(["python"] + sys.argv))}
    path = Path(args.out) / "gain-gradient-variance.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(out, indent=2) + "\n")
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
