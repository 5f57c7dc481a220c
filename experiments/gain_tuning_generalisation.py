"""Why does a gain tuning's held-out gain depend on the platform and shrink with more
conditions: how far do loss scales taken from a few conditions miss those of many, and how
noisy is a small batch's gradient for Adam?

    python -m experiments.gain_tuning_generalisation --out DIR [--conditions 32]
        [--horizon-steps 2] [--subset 8] [--resamples 2000] [--tuned JSON --heldout 16]

1. **Loss scales.** ``tune gains`` normalises each loss term by the default gains' mean
   term. The experiment rolls out ``--conditions`` conditions (the job's calibration
   stream of seed 0) at the default gains, keeps every condition's unnormalised terms
   (ZMP, CoM, effort, fall penalty) and fall flag, and resamples disjoint pairs of sets:
   a "training" set of ``--subset`` conditions whose mean terms are the scales (what the
   earlier job did) and a "held-out" set of the rest; it reports the default gains' loss
   on both under those scales (on the training set it is the weights' sum plus the fall
   penalty by construction), and the same with the scales of all conditions. The spread
   of the held-out figure is how much of a "held-out change" a different draw of 8
   training conditions makes before any tuning; the terms' spread across conditions
   (max / median) shows the heavy tails a mean of a few draws misses.
2. **A tuning's held-out change under other scales.** With ``--tuned`` (a
   ``tuned_gains_on_uneven_ground`` JSON), its tuned gains and the default gains roll out
   on ``--heldout`` conditions of the job's held-out stream; the held-out loss change is
   computed with the scales of all ``--conditions`` conditions and with those of every
   resampled ``--subset``: how much of a reported change is the draw of the scales.
3. **Gradient noise.** From ``experiments/results/cpu/gain-gradient-variance.json`` (every
   condition's gradient at the default gains, 8 conditions, 2-step horizons): per gain,
   the signal-to-noise ratio |mean| / (sd / √B) of a B-condition batch mean for B = 1 … 256,
   and the fraction of conditions whose gradient has the mean's sign. Adam divides by the
   gradient's root mean square, so each step moves every log-gain by about ``lr`` whatever
   the gradient's size: with a fixed batch whose mean is off the population mean by
   sd / √B, the steps follow that batch's error every iteration (overfitting the batch);
   with a fresh minibatch each iteration the error changes and averages out.

Writes ``DIR/gain-tuning-generalisation.json`` (every condition's terms, every resample's
figures summarised, the SNR table, the exact command, versions and machine).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", required=True)
    ap.add_argument("--conditions", type=int, default=32)
    ap.add_argument("--horizon-steps", type=int, default=2)
    ap.add_argument("--subset", type=int, default=8)
    ap.add_argument("--resamples", type=int, default=2000)
    ap.add_argument("--chunk", type=int, default=4, help="conditions per rollout batch")
    ap.add_argument("--tuned", help="a tuned_gains_on_uneven_ground JSON whose gains to judge")
    ap.add_argument("--heldout", type=int, default=16)
    args = ap.parse_args(argv)

    import numpy as np

    from jaxsim.bench import environment
    from jaxsim.control import gain_tuning as G
    from jaxsim.control import gain_tuning_job as J
    from jaxsim.control.run import walk_gains
    from jaxsim.load import load_mjmodel

    t0 = time.perf_counter()
    defaults = walk_gains()
    task = G.make_task(load_mjmodel("humanoid"), horizon_steps=args.horizon_steps,
                       train=args.conditions, heldout=args.heldout if args.tuned else 1,
                       seed=J.set_seed(0, "calibration"), heldout_seed=J.set_seed(0, "heldout"))
    build_s = time.perf_counter() - t0
    terms, falls = J.chunked_terms(task, defaults, task.train, args.chunk)
    rollout_s = time.perf_counter() - t0 - build_s
    terms = {k: np.asarray(v, np.float64) for k, v in terms.items()}
    N = args.conditions

    def loss(idx, scales):
        return float(sum(w * np.mean(terms[k][idx]) / scales.get(k, 1.0)
                         for k, w in G.LOSS_WEIGHTS.items()))

    rng = np.random.default_rng(0)
    train_loss, heldout_loss, ratio = [], [], []
    for _ in range(args.resamples):
        perm = rng.permutation(N)
        tr, ho = perm[:args.subset], perm[args.subset:]
        scales = J.loss_scales({k: v[tr] for k, v in terms.items()})
        train_loss.append(loss(tr, scales))
        heldout_loss.append(loss(ho, scales))
        ratio.append(heldout_loss[-1] / train_loss[-1])
    everything = J.loss_scales(terms)
    stat = lambda v: {"mean": float(np.mean(v)), "sd": float(np.std(v, ddof=1)),
                      "p5": float(np.percentile(v, 5)), "p95": float(np.percentile(v, 95)),
                      "min": float(np.min(v)), "max": float(np.max(v))}
    spread = {k: {"median": float(np.median(v)), "max_over_median":
                  float(np.max(v) / max(np.median(v), 1e-300)),
                  "cv": float(np.std(v, ddof=1) / max(np.mean(v), 1e-300))}
              for k, v in terms.items()}
    scales_part = {
        "conditions": N, "subset": args.subset, "resamples": args.resamples,
        "per_condition_terms": {k: v.tolist() for k, v in terms.items()},
        "per_condition_fell": np.asarray(falls).tolist(),
        "term_spread": spread,
        "scales_all_conditions": everything,
        "default_loss_all_conditions": loss(np.arange(N), everything),
        "default_loss_training_subset_own_scales": stat(train_loss),
        "default_loss_heldout_rest_training_scales": stat(heldout_loss),
        "heldout_over_training_ratio": stat(ratio),
        "build_s": build_s, "rollout_s": rollout_s}

    grad = json.loads((ROOT / "experiments/results/cpu/gain-gradient-variance.json").read_text())
    whole = grad["results"]["inf"]
    g = np.asarray(whole["per_condition"], np.float64)
    mean, sd = g.mean(0), g.std(0, ddof=1)
    batches = (1, 4, 8, 16, 32, 64, 128, 256)
    tuned_part = None
    if args.tuned:
        from jaxsim.control.run import walk_gains as gains_of

        doc = json.loads((ROOT / args.tuned).read_text())
        tuned = gains_of({"controller": doc["tuning"]["params_final"]})
        h0, _ = J.chunked_terms(task, defaults, task.heldout, args.chunk)
        h1, falls1 = J.chunked_terms(task, tuned, task.heldout, args.chunk)
        h0, h1 = ({k: np.asarray(v, np.float64) for k, v in h.items()} for h in (h0, h1))

        def change(scales):
            lo = lambda h: sum(w * np.mean(h[k]) / scales.get(k, 1.0)
                               for k, w in G.LOSS_WEIGHTS.items())
            return float(lo(h1) / lo(h0) - 1.0)

        draws = []
        rng = np.random.default_rng(1)
        for _ in range(args.resamples):
            tr = rng.permutation(N)[:args.subset]
            draws.append(change(J.loss_scales({k: v[tr] for k, v in terms.items()})))
        tuned_part = {
            "source": args.tuned, "params_final": doc["tuning"]["params_final"],
            "reported_change": doc["tuning"]["heldout_loss_final"]
            / doc["tuning"]["heldout_loss_initial"] - 1.0,
            "heldout": args.heldout,
            "heldout_terms_default": {k: v.tolist() for k, v in h0.items()},
            "heldout_terms_tuned": {k: v.tolist() for k, v in h1.items()},
            "heldout_fell_tuned": np.asarray(falls1).tolist(),
            "change_scales_all_conditions": change(everything),
            "change_scales_from_subsets": stat(draws)}
    noise_part = {
        "source": "experiments/results/cpu/gain-gradient-variance.json",
        "gains": grad["gains"], "conditions": int(g.shape[0]),
        "sd_over_abs_mean": (sd / np.maximum(np.abs(mean), 1e-300)).tolist(),
        "sign_agreement": (np.mean(np.sign(g) == np.sign(mean), 0)).tolist(),
        "snr_by_batch": {str(b): (np.abs(mean) / (sd / np.sqrt(b))).tolist() for b in batches},
        "batch_for_snr_3": np.ceil((3.0 * sd / np.maximum(np.abs(mean), 1e-300)) ** 2
                                   ).astype(int).tolist()}

    out = {"question": "how far do loss scales from a few conditions miss those of many, "
                       "and how noisy is a small batch's gain gradient?",
           "horizon_steps": args.horizon_steps, "scales": scales_part, "tuned": tuned_part,
           "gradient_noise": noise_part,
           "environment": environment(" ".join(["python", "-m",
                                                "experiments.gain_tuning_generalisation",
                                                *sys.argv[1:]]))}
    path = Path(args.out) / "gain-tuning-generalisation.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(out, indent=2) + "\n")
    h = scales_part["default_loss_heldout_rest_training_scales"]
    print(f"default gains, scales from {args.subset} conditions: training "
          f"{np.mean(train_loss):.3f}, the other {N - args.subset}: {h['mean']:.3f} ± "
          f"{h['sd']:.3f} (5-95 %: {h['p5']:.3f}-{h['p95']:.3f}); all {N} with their own "
          f"scales: {scales_part['default_loss_all_conditions']:.3f}")
    print("terms max/median:", {k: round(v["max_over_median"], 2) for k, v in spread.items()})
    if tuned_part:
        c = tuned_part["change_scales_from_subsets"]
        print(f"{args.tuned}: reported {100 * tuned_part['reported_change']:+.1f} %; on "
              f"{args.heldout} other held-out conditions with the scales of all {N}: "
              f"{100 * tuned_part['change_scales_all_conditions']:+.1f} %, with those of "
              f"{args.subset}: {100 * c['mean']:+.1f} ± {100 * c['sd']:.1f} % (5-95 %: "
              f"{100 * c['p5']:+.1f} to {100 * c['p95']:+.1f} %)")
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
