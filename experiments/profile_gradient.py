"""Profile the reverse-mode rollout gradient against the forward rollout, by kernel.

    python experiments/profile_gradient.py --out DIR [--batch 4096] [--steps 20] [--hlo]
                                           [--model humanoid] [--step-saves NAMES ...]

Built-in humanoid (or ``--model``: a model path or ``mjx-humanoid``), float32, 8 sole
points, implicit 5 ms step, each environment with its own contact stiffness K (≈ 1e5 N/m);
loss = mean final base height. Four programs, each
``jit`` of a ``vmap`` over the batch, compiled ahead of time and timed after warm-up
(median, ``jaxsim.bench.time_calls``):

- ``forward``: the rollout of ``--steps`` steps (no checkpointing: nothing is saved);
- ``gradient``: its gradient w.r.t. K with ``integrate.rollout``'s default checkpointing
  (each step rematerialised in the backward pass, less what ``integrate.STEP_SAVES``
  keeps); with ``--step-saves`` one gradient program per given set of saved names
  (``--step-saves '' --step-saves qacc,inertia_factor``: recompute everything, then keep
  the accelerations and the factor), for A/B runs in one process;
- ``step`` and ``step vjp``: one step, and one step with its pullback applied.

For each, a ``jax.profiler`` trace gives device time and launches per call by kernel
(``jaxsim.bench.kernel_profile``; GPU only), and XLA's HLO gives the number of fusions.
``--interleave R`` then calls the programs round-robin R times and adds each one's median
(``interleaved_s``), the fair comparison on a shared machine. Writes
``DIR/profile-gradient.json`` (``--hlo``: also the optimised HLO of the step vjp and the
gradient) and prints one line per program.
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
    ap.add_argument("--batch", type=int, default=4096)
    ap.add_argument("--steps", type=int, default=20)
    ap.add_argument("--hlo", action="store_true", help="also save the optimised HLO")
    ap.add_argument("--step-saves", action="append", default=None, metavar="NAMES",
                    help="comma-separated checkpoint names the per-step checkpoint saves "
                         "(integrate.STEP_SAVES; '' saves nothing); repeat for one gradient "
                         "program each (default: integrate.STEP_SAVES)")
    ap.add_argument("--interleave", type=int, default=0, metavar="ROUNDS",
                    help="after the per-program timings, call every program once per round "
                         "for ROUNDS rounds and report each one's median (A/B on a noisy "
                         "machine: all programs see the same load)")
    ap.add_argument("--model", default="humanoid",
                    help="built-in name, model path or mjx-humanoid (default: humanoid)")
    args = ap.parse_args(argv)
    if args.batch < 1 or args.steps < 1 or args.interleave < 0:
        ap.error("--batch and --steps must be positive, --interleave not negative")

    from jaxsim import xla_flags

    xla_flags.apply()
    import jax
    import jax.numpy as jnp
    import numpy as np

    from jaxsim import bench, dynamics, integrate, kinematics
    from jaxsim.integrate import step

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    dt, n, batch = 5.0e-3, args.steps, args.batch
    model, scene, states, K = bench.gradient_problem(args.model, batch)
    ctrl = jnp.zeros((batch, model.topo.nu), jnp.float32)

    def with_k(k):
        return scene.replace(contact=scene.contact.replace(stiffness=k))

    def loss(k, st, checkpoint, step_saves=None):
        return jnp.mean(bench.final_heights(model, scene, st, k, n, dt=dt,
                                            checkpoint=checkpoint, step_saves=step_saves))

    step_batch = jax.vmap(lambda st, u, k: step(model, with_k(k), st, u, dt, "implicit")[0])

    def step_vjp(k, st):
        y, pullback = jax.vjp(lambda x: step_batch(x, ctrl, k), st)
        return pullback(y)

    saves = ([tuple(n for n in v.split(",") if n) for v in args.step_saves]
             if args.step_saves else [integrate.STEP_SAVES])
    known = (dynamics.QACC_NAME, dynamics.FACTOR_NAME, kinematics.KINEMATICS_NAME,
             integrate.CONTACT_JACOBIAN_NAME)
    unknown = sorted({n for names in saves for n in names} - set(known))
    if unknown:
        ap.error(f"--step-saves: unknown name(s) {', '.join(unknown)}; known: {', '.join(known)}")
    programs = {"forward": jax.jit(lambda k, st: loss(k, st, "none"))}
    for names in saves:
        label = "gradient" if len(saves) == 1 else f"gradient [{','.join(names) or '-'}]"
        programs[label] = jax.jit(jax.grad(
            lambda k, st, names=names: loss(k, st, "step", names)))
    programs["step"] = jax.jit(lambda k, st: step_batch(st, ctrl, k))
    programs["step vjp"] = jax.jit(step_vjp)
    rows, compiled_programs = [], []
    for name, fn in programs.items():
        compiled = fn.lower(K, states).compile()
        compiled_programs.append(compiled)
        t = bench.time_calls(compiled, (K, states), budget_s=0.5)
        prof = bench.kernel_profile(compiled, (K, states), calls=3, top=25)
        device = next(iter(prof.values()), {})
        row = {"program": name, "batch": batch,
               "steps": 1 if name.startswith("step") else n, "call_s": t["median_s"], "repeats": t["repeats"],
               "device_s": device.get("total_ns_per_call", float("nan")) / 1e9,
               "launches": device.get("events_per_call"),
               "fusions": bench.hlo_kernel_counts(compiled).get("fusion"),
               "cost": bench.cost_of(compiled), "profile": prof}
        rows.append(row)
        trace = (f"device {row['device_s'] * 1e3:.3g} ms, {row['launches']:.0f} launches"
                 if device else "no device trace")
        print(f"{name}: {row['call_s'] * 1e3:.3g} ms per call, {trace}, "
              f"{row['fusions']} fusions", flush=True)
        if args.hlo and name.startswith(("step vjp", "gradient")):
            (out / f"hlo-{name.replace(' ', '-')}.txt").write_text(compiled.as_text())
    if args.interleave:
        times = [[] for _ in rows]
        for _ in range(args.interleave):
            for i, compiled in enumerate(compiled_programs):
                start = time.perf_counter()
                jax.block_until_ready(compiled(K, states))
                times[i].append(time.perf_counter() - start)
        for row, t in zip(rows, times):
            row["interleaved_s"] = float(np.median(t))
            row["interleaved_repeats"] = len(t)
            print(f"{row['program']}: {row['interleaved_s'] * 1e3:.3g} ms per call "
                  f"(median of {len(t)} interleaved)", flush=True)
    report = {"table": "profile-gradient", "environment": bench.environment(" ".join(sys.argv)),
              "config": {"model": args.model, "points": scene.points.num, "dt": dt,
                         "integrator": "implicit", "dtype": "float32"}, "rows": rows}
    (out / "profile-gradient.json").write_text(json.dumps(report, indent=1, default=str))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
