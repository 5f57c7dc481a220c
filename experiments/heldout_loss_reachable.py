"""How far can the walking gains lower the held-out loss of ``jaxsim tune gains`` at all?

    python -m experiments.heldout_loss_reachable --out DIR [--optimizer adam|lbfgs]
        [--iterations 60] [--lr 0.05] [--chunk 8] [--seed 0] [--heldout 16]
        [--calibration 32] [--horizon-steps 2]

An upper bound on what any tuning of the job's gains can report: the held-out conditions
of ``jaxsim tune gains --seed SEED`` (the same set and the same loss scales from the same
calibration set as the job; :mod:`jaxsim.control.gain_tuning_job`) are themselves the
training set, with the full-batch gradient (the mean over all of them, taken ``--chunk``
conditions at a time), for ``--iterations`` iterations, and the iterate of the lowest loss
kept. ``adam``: Adam from ``--lr`` cosine-decayed, the gradient norm clipped at 1, as the job
tunes. ``lbfgs``: L-BFGS whose zoom line search (``--lr`` its largest step) accepts only a
lower loss, so that the descent cannot leave a basin over a cliff of the walk. No tuning that
never sees these conditions should do better, up to the optimiser's local reach: a bound
below −30 % says that the job's −30 % target is out of reach of these gains on this loss,
whatever the tuner. Writes ``DIR/heldout-loss-reachable-OPTIMIZER.json``: every iteration's loss and
gradient norm, the default and best gains, both points' loss terms and every condition's
loss, the loss scales, times, the command, versions and machine.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", required=True)
    ap.add_argument("--optimizer", choices=("adam", "lbfgs"), default="adam")
    ap.add_argument("--iterations", type=int, default=60)
    ap.add_argument("--lr", type=float, default=0.05)
    ap.add_argument("--chunk", type=int, default=8)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--heldout", type=int, default=16)
    ap.add_argument("--calibration", type=int, default=32)
    ap.add_argument("--horizon-steps", type=int, default=2)
    args = ap.parse_args(argv)
    if args.heldout % args.chunk:
        ap.error("--heldout must be a multiple of --chunk")

    from jaxsim import xla_flags

    xla_flags.apply()
    import jax
    import jax.numpy as jnp
    import numpy as np

    from jaxsim import tune
    from jaxsim.bench import environment
    from jaxsim.control import gain_tuning as G
    from jaxsim.control import gain_tuning_job as J
    from jaxsim.control.run import walk_gains
    from jaxsim.load import load_mjmodel

    out = Path(args.out).resolve()
    out.mkdir(parents=True, exist_ok=True)
    t_start = time.perf_counter()
    loaded = load_mjmodel("humanoid")
    task = G.make_task(loaded, horizon_steps=args.horizon_steps, train=args.calibration,
                       heldout=args.heldout, seed=J.set_seed(args.seed, "calibration"),
                       heldout_seed=J.set_seed(args.seed, "heldout"))
    defaults = walk_gains(dims=task.setup.dims)
    names = G.DEFAULT_GAINS
    to_gains, x0, log_scaled = G.gain_parameters(names, defaults)
    dtype = jnp.asarray(defaults.w_com).dtype
    scales = J.loss_scales(J.chunked_terms(task, defaults, task.train, args.chunk)[0])
    build_s = time.perf_counter() - t_start

    host = jax.tree_util.tree_map(np.asarray, task.heldout)
    chunks = [jax.tree_util.tree_map(jnp.asarray, J.take(host, np.arange(i, i + args.chunk)))
              for i in range(0, args.heldout, args.chunk)]

    def chunk_loss(x, prepared):
        terms, _ = G.batch_terms(task, to_gains(x), prepared)
        return G.total_loss(terms, scales)

    chunk_value_and_grad = jax.jit(jax.value_and_grad(chunk_loss))

    def value_and_grad(x):
        parts = [chunk_value_and_grad(jnp.asarray(x, dtype), c) for c in chunks]
        return (sum(float(v) for v, _ in parts) / len(parts),
                sum(np.asarray(g, np.float64) for _, g in parts) / len(parts))

    def report(x):
        terms, falls = J.chunked_terms(task, to_gains(jnp.asarray(x, dtype)), task.heldout,
                                       args.chunk)
        per = np.asarray(G.per_condition_loss(terms, scales), np.float64)
        return {"loss": float(per.mean()), "condition_losses": per.tolist(),
                "terms": {k: float(np.mean(v) / scales.get(k, 1.0)) for k, v in terms.items()},
                "fall_rate": float(np.mean(falls))}

    problem = tune.Problem(tuple(names), np.asarray(x0), value_and_grad,
                           lambda x: sum(chunk_loss(x, c) for c in chunks) / len(chunks),
                           lambda x: {}, stochastic=False)
    definition = {"experiment": "heldout_loss_reachable", **vars(args), "out": None}
    adam = {"schedule": "cosine", "clip": 1.0} if args.optimizer == "adam" else {}
    history = tune.optimise(problem, optimizer=args.optimizer, iterations=args.iterations,
                            lr=args.lr, out_dir=out / "tuning", definition=definition,
                            progress=True, desc="tuning on the held-out set", **adam)
    best = history.best
    gains = lambda x: J.gain_values(to_gains(jnp.asarray(x, dtype)), names)
    before, after = report(x0), report(history.xs[best])
    result = {
        "question": "how far can the walking gains lower the held-out loss of jaxsim tune "
                    "gains at all (tuned on the held-out conditions themselves)?",
        "job_seed": args.seed, "set_seeds": {"calibration": J.set_seed(args.seed, "calibration"),
                                             "heldout": J.set_seed(args.seed, "heldout")},
        "horizon_steps": args.horizon_steps, "heldout": args.heldout,
        "calibration": args.calibration, "optimizer": args.optimizer, "lr": args.lr, **adam,
        "iterations": int(history.iterations), "best_iteration": best,
        "loss_scales": scales, "loss_weights": G.LOSS_WEIGHTS,
        "log_scaled": dict(zip(names, log_scaled)),
        "params_initial": gains(x0), "params_best": gains(history.xs[best]),
        "heldout_initial": before, "heldout_best": after,
        "heldout_change": J.relative_change(before["loss"], after["loss"]),
        "losses": history.losses.tolist(), "grad_norms": history.grad_norms.tolist(),
        "task_build_s": build_s, "tuning_wall_s": float(history.wall_time_s),
        "environment": environment(" ".join(["python", "-m", "experiments.heldout_loss_reachable",
                                             *(sys.argv[1:] if argv is None else argv)])),
    }
    path = out / f"heldout-loss-reachable-{args.optimizer}.json"
    path.write_text(json.dumps(result, indent=2) + "\n")
    print(json.dumps({k: result[k] for k in ("heldout_change", "best_iteration")}, indent=2))
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
