"""A/B of ``indexing.take``'s permutation (session 7): the many-run index sets of the step
taken as sorted runs plus a permutation whose transpose is a gather, against one XLA
gather (transposed to a ``scatter-add``), in one process.

    python experiments/ab_gather_transpose.py --out DIR [--batch 4096] [--steps 100]
                                              [--rounds 10] [--model humanoid]

Built-in humanoid (or ``--model``: a model path or ``mjx-humanoid``), float32, 8 sole points, implicit 5 ms step, each environment with its
own contact stiffness K; loss = mean final base height. Three programs per variant, each
``jit`` of a ``vmap`` over the batch: the forward rollout, its reverse-mode gradient w.r.t.
K (default per-step checkpointing) and one step's vjp. The ``gather`` variant is traced
with ``indexing._permute`` replaced by plain indexing (same values, same derivatives).
All six programs are compiled first, then called in turn for ``--rounds`` rounds; the
medians, the per-round ratio permute / gather (median and quartiles) and the number of
``scatter`` instructions in each optimised program are printed and written to
``DIR/ab-gather-transpose.json``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", required=True)
    ap.add_argument("--batch", type=int, default=4096)
    ap.add_argument("--steps", type=int, default=100)
    ap.add_argument("--rounds", type=int, default=10)
    ap.add_argument("--model", default="humanoid",
                    help="built-in name, model path or mjx-humanoid (default: humanoid)")
    args = ap.parse_args(argv)
    if min(args.batch, args.steps, args.rounds) < 1:
        ap.error("--batch, --steps and --rounds must be positive")

    from jaxsim import xla_flags

    xla_flags.apply()
    import jax
    import jax.numpy as jnp
    import numpy as np

    from jaxsim import bench, indexing
    from jaxsim.integrate import rollout, step

    dt, n, batch = 5.0e-3, args.steps, args.batch
    source, points = bench._ours_source(args.model)
    _, model, scene, st0 = bench.ours_setup(source, dtype=jnp.float32, points=points)
    states = bench.ours_batch(model, st0, batch, bench.DEFAULT_SIGMA, seed=1)
    K = bench.DEFAULT_K * (1.0 + 0.1 * jnp.linspace(0.0, 1.0, batch, dtype=jnp.float32))
    ctrl = jnp.zeros((batch, model.topo.nu), jnp.float32)

    def with_k(k):
        return scene.replace(contact=scene.contact.replace(stiffness=k))

    def loss(k, st, checkpoint):
        def height(x, kk):
            o = rollout(model, with_k(kk), x, n, dt=dt, save_every=n, checkpoint=checkpoint,
                        log=lambda m, s, y, info: y.qpos[2], integrator="implicit")
            return o[0].qpos[2]
        return jnp.mean(jax.vmap(height)(st, k))

    step_batch = jax.vmap(lambda st, u, k: step(model, with_k(k), st, u, dt, "implicit")[0])

    def step_vjp(k, st):
        y, pullback = jax.vjp(lambda x: step_batch(x, ctrl, k), st)
        return pullback(y)

    programs = {"forward": lambda k, st: loss(k, st, "none"),
                "gradient": jax.grad(lambda k, st: loss(k, st, "step")),
                "step vjp": step_vjp}
    permute = indexing._permute
    compiled, scatters = {}, {}
    for variant in ("gather", "permute"):
        indexing._permute = permute if variant == "permute" else (lambda x, perm: x[perm])
        try:
            for name, fn in programs.items():
                # a fresh function object per variant: jit would reuse the first trace
                c = jax.jit(lambda k, st, fn=fn: fn(k, st)).lower(K, states).compile()
                compiled[variant, name] = c
                scatters[variant, name] = c.as_text().count(" scatter(")
        finally:
            indexing._permute = permute
    for c in compiled.values():
        jax.block_until_ready(c(K, states))
    times = {key: [] for key in compiled}
    for _ in range(args.rounds):
        for key, c in compiled.items():
            start = time.perf_counter()
            jax.block_until_ready(c(K, states))
            times[key].append(time.perf_counter() - start)
    rows = []
    for name in programs:
        ratio = np.array(times["permute", name]) / np.array(times["gather", name])
        row = {"program": name, "batch": batch, "steps": 1 if name == "step vjp" else n,
               "gather_s": float(np.median(times["gather", name])),
               "permute_s": float(np.median(times["permute", name])),
               "ratio_median": float(np.median(ratio)),
               "ratio_quartiles": np.percentile(ratio, [25, 75]).tolist(),
               "scatters_gather": scatters["gather", name],
               "scatters_permute": scatters["permute", name], "rounds": args.rounds}
        rows.append(row)
        print(f"{name}: gather {row['gather_s'] * 1e3:.3g} ms ({row['scatters_gather']} "
              f"scatters), permute {row['permute_s'] * 1e3:.3g} ms "
              f"({row['scatters_permute']}), per-round ratio {row['ratio_median']:.3f} "
              f"[{row['ratio_quartiles'][0]:.3f}, {row['ratio_quartiles'][1]:.3f}]",
              flush=True)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    report = {"table": "ab-gather-transpose",
              "environment": bench.environment(" ".join(sys.argv)),
              "config": {"model": args.model, "points": scene.points.num, "dt": dt,
                         "integrator": "implicit", "dtype": "float32"}, "rows": rows}
    (out / "ab-gather-transpose.json").write_text(json.dumps(report, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
