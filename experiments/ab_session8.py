"""Paired A/B, in one process, of session 8's two changes to the step.

    python experiments/ab_session8.py --out DIR [--batch 4096] [--steps 100] [--rounds 10]
                                      [--model humanoid]

Three versions of the step: ``session7`` (body velocities and dof bias accelerations as a
per-environment masked matrix times the motion vectors; many-run gathers as one plain XLA
gather), ``static-masks`` (the static mask times ``q̇ ⊙ S``, plain gathers) and ``head``
(static masks; many-run gathers of distinct rows declared unique, ``indexing._unique_gather``).
The two older versions are traced with the module functions replaced by the code kept
here. Built-in humanoid (or ``--model``: a model path or ``mjx-humanoid``), float32, its
sole points, implicit 5 ms step, each environment with its own contact stiffness K; loss =
mean final base height. Two programs per version, each ``jit`` of a ``vmap`` over the
batch: the forward rollout and its reverse-mode gradient w.r.t. K (default per-step
checkpointing). All six are compiled first, then called in turn for ``--rounds`` rounds;
the medians, per-round ratios to ``head`` (quartiles), the largest difference from
``head``'s values (relative to its largest value), XLA's cost-model bytes and the number
of scatters are printed and written to ``DIR/ab-session8.json``.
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

    from jaxsim import bench, contact, dynamics, indexing, kinematics, spatial

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    dt, n, batch = 5.0e-3, args.steps, args.batch
    model, scene, states, K = bench.gradient_problem(args.model, batch)

    def masked_body_velocities(model, kin, qvel):  # session 7
        A = jnp.asarray(model.topo.body_dof_mask, qvel.dtype)
        return (A * qvel) @ kin.dof_motion

    def masked_bias_accelerations(model, kin, qvel):  # session 7
        P = jnp.asarray(model.topo.dof_pre_velocity_mask, qvel.dtype)
        S = kin.dof_motion
        return spatial.cross_motion(spatial.mm(P * qvel, S), S) * qvel[:, None]

    def plain_gather(x, flat):  # session 7
        return x[flat]

    head = (kinematics.body_velocities, dynamics.dof_bias_accelerations,
            indexing._unique_gather)
    versions = {"session7": (masked_body_velocities, masked_bias_accelerations, plain_gather),
                "static-masks": (head[0], head[1], plain_gather), "head": head}

    def use(body_velocities, bias_accelerations, unique_gather):
        kinematics.body_velocities = dynamics.body_velocities = body_velocities
        contact.body_velocities = body_velocities
        dynamics.dof_bias_accelerations = bias_accelerations
        indexing._unique_gather = unique_gather

    def loss(k, st, checkpoint):
        return jnp.mean(bench.final_heights(model, scene, st, k, n, dt=dt,
                                            checkpoint=checkpoint))

    programs, rows = {}, {}
    for name, functions in versions.items():
        use(*functions)
        fns = {"forward": jax.jit(lambda k, st: loss(k, st, "none")),  # fresh per version
               "gradient": jax.jit(jax.grad(lambda k, st: loss(k, st, "step")))}
        for kind, fn in fns.items():
            start = time.perf_counter()
            compiled = fn.lower(K, states).compile()
            hlo = compiled.as_text()
            programs[name, kind] = compiled
            rows[f"{name}/{kind}"] = {"compile_s": time.perf_counter() - start,
                                      "bytes_accessed": bench.cost_of(compiled).get(
                                          "bytes_accessed"),
                                      "scatters": hlo.count(" scatter("),
                                      "fusions": bench.hlo_kernel_counts(compiled).get("fusion")}
            print(f"{name} {kind}: {rows[f'{name}/{kind}']}", flush=True)
    use(*head)
    values = {key: np.asarray(c(K, states)) for key, c in programs.items()}
    times = {key: [] for key in programs}
    for _ in range(args.rounds):
        for key, compiled in programs.items():
            start = time.perf_counter()
            jax.block_until_ready(compiled(K, states))
            times[key].append(time.perf_counter() - start)
    for (name, kind), t in times.items():
        row = rows[f"{name}/{kind}"]
        ratio = np.array(t) / np.array(times["head", kind])
        ref = values["head", kind]
        row.update(median_ms=1e3 * float(np.median(t)),
                   ratio_to_head_quartiles=[float(np.quantile(ratio, q)) for q in (.25, .5, .75)],
                   max_diff_to_head=float(np.max(np.abs(values[name, kind] - ref))
                                          / (np.max(np.abs(ref)) or 1.0)))
        print(f"{name} {kind}: {row['median_ms']:.4g} ms, / head "
              f"{row['ratio_to_head_quartiles'][1]:.3f} (quartiles "
              f"{row['ratio_to_head_quartiles'][0]:.3f}-{row['ratio_to_head_quartiles'][2]:.3f})")
    for name in versions:
        print(f"{name} gradient / forward: "
              f"{rows[f'{name}/gradient']['median_ms'] / rows[f'{name}/forward']['median_ms']:.3f}")
    report = {"table": "ab-session8", "environment": bench.environment(" ".join(sys.argv)),
              "config": {"model": args.model, "points": scene.points.num, "batch": batch,
                         "steps": n, "rounds": args.rounds, "dt": dt, "integrator": "implicit",
                         "dtype": "float32"}, "rows": rows}
    (out / "ab-session8.json").write_text(json.dumps(report, indent=1, default=str))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
