"""How long does the one-kernel rollout (jaxsim.lane_kernel) take to compile, does it agree
with our XLA rollout on the standing workload, and how fast is it for each kernel shape?

The standing table's workload (``--model``, default MJX's humanoid; the joint PD toward
its first keyframe or ``qpos0``, none for a model without motors; the semi-implicit step
at 5 ms, float32, 200 steps per call, the same perturbed starts) run by our XLA rollout
(``jaxsim.bench.standing.ours_standing_fn``) and by the fused kernel
at every (lanes per program, warps) of ``--configs``, at every batch of ``--batches``.
Per row: compile time, every timed call, the standing check, and the largest final
``qpos`` difference from the XLA rollout of the same starts.

    python experiments/fused_rollout.py --batches 4096,16384 --out DIR     (GPU)
    python experiments/fused_rollout.py --model assets/box_drop.xml --out DIR
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from pathlib import Path

import numpy as np


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default="mjx-humanoid",
                    help="mjx-humanoid, humanoid or a model file (every contact point)")
    ap.add_argument("--batches", default="4096,16384")
    ap.add_argument("--configs", default="64x2,32x1,128x4",
                    help="lanes per program x warps, comma-separated")
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--budget", type=float, default=3.0, help="timing budget per row (s)")
    ap.add_argument("--out", required=True)
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)

    import jax
    import jax.numpy as jnp

    from jaxsim.bench import standing
    from jaxsim.bench.timing import time_compiled
    from jaxsim.bench.workloads import ours_setup, ours_source
    from jaxsim.load import load_mjmodel

    src, pts = (ours_source(args.model) if args.model in ("mjx-humanoid", "humanoid")
                else (args.model, "all"))
    mjm = load_mjmodel(src).mjmodel
    _, model, scene, _ = ours_setup(src, dtype=jnp.float32, points=pts)
    kp, kd = standing.MODEL_GAINS.get(args.model, (standing.DEFAULT_KP, standing.DEFAULT_KD))
    dt = 5e-3
    rows = []
    info = {"experiment": "fused_rollout", "command": " ".join(sys.argv),
            "device": str(jax.devices()[0].device_kind), "jax": jax.__version__,
            "python": platform.python_version(), "rows": rows}

    def save():  # after every row: a run cut short keeps what it measured
        (out / "fused-rollout.json").write_text(json.dumps(info, indent=1))

    for batch in (int(b) for b in args.batches.split(",")):
        q0, v0 = standing.start_states(mjm, batch, seed=batch)
        a = (jnp.asarray(q0, jnp.float32), jnp.asarray(v0, jnp.float32))
        ref_fn = standing.ours_standing_fn(model, scene, standing.pd_controller(mjm, kp, kd),
                                           args.steps, dt, "implicit")
        compiled, timing = time_compiled(ref_fn, a, budget_s=args.budget)
        ref = compiled(*a)
        row = standing.result_row("jaxsim", args.model, "implicit", dt, batch,
                                  args.steps * dt, timing, q0, ref)
        rows.append(row)
        save()
        print(standing.row_line(row), flush=True)
        for cfg in args.configs.split(","):
            block, warps = (int(x) for x in cfg.split("x"))
            fn = standing.ours_fused_standing_fn(model, scene, mjm, kp, kd, args.steps, dt,
                                                 "implicit", block, warps)
            t0 = time.perf_counter()
            compiled, timing = time_compiled(fn, a, budget_s=args.budget)
            res = compiled(*a)
            row = standing.result_row("jaxsim-fused", args.model, "implicit", dt, batch,
                                      args.steps * dt, timing, q0, res)
            diff = np.abs(np.asarray(res[0]) - np.asarray(ref[0]))
            row.update(block=block, num_warps=warps,
                       wall_with_compile_s=time.perf_counter() - t0,
                       max_qpos_diff_vs_xla=float(np.nanmax(diff)),
                       median_qpos_diff_vs_xla=float(np.nanmedian(diff)))
            rows.append(row)
            save()
            print(standing.row_line(row), f"| vs XLA: max {row['max_qpos_diff_vs_xla']:.2e}, "
                  f"median {row['median_qpos_diff_vs_xla']:.2e}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
