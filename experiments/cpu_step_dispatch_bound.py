"""What bounds our physics step on a CPU at batch 1 and 64: XLA's cost per kernel launch
or the arithmetic in the kernels, and do XLA's CPU compiler options change it?

    python experiments/cpu_step_dispatch_bound.py [--batches 1,64] [--rounds 15]
        [--steps 200] [--out DIR]

Three measurements, all in one process on the CPU:

1. **Launch cost.** A ``fori_loop`` whose body is a chain of ``k`` dependent kernels that
   XLA cannot merge (each a sine of 27 floats behind an ``optimization_barrier``), for
   ``k`` in 1, 25, 100: microseconds per kernel from the slope between 25 and 100, the
   floor any kernel pays on XLA's CPU thunk runtime however little it computes.
2. **The step's kernels.** The standing benchmark's workload (``jaxsim bench --table
   standing``: MJX's humanoid, the joint PD, our semi-implicit step at 5 ms, float32,
   one XLA device) compiled as one rollout of ``--steps`` steps: the kernels in its
   optimised HLO (fusions, dots, library calls), microseconds per step, and the launch
   floor ``kernels x cost per kernel`` beside it.
3. **Compiler options.** The same lowered program compiled under each of a list of XLA
   CPU options (``compile(compiler_options=...)``; an option the installed XLA does not
   take is recorded as refused) and timed round-robin (one call of each per round, so a
   change in this shared machine's speed hits every variant alike): per variant the
   median microseconds per step, the per-round ratio to the default (median, min, max),
   the kernel counts and the largest difference of its final joint positions from the
   default's.

4. **Where the time goes.** The default program traced (``jax.profiler``; XLA's CPU
   runtime records one event per kernel launch, named by its HLO instruction): the
   kernels taking most time per step, with their output shapes, and their share of the
   traced total (a loop's event, such as the batched solve's loop over chunks, holds the
   launches inside it, which are listed too: shares add up to more than 1). Tracing adds
   about 2 us to every launch, so the shares mean little at batch 1, where most launches
   cost less than that.

Writes ``DIR/cpu-step-dispatch.json`` (every round's seconds, the exact command,
versions, machine) and prints a summary.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
import time
from pathlib import Path

import numpy as np

OPTIONS = {
    "default": {},
    "no fusion emitters": {"xla_cpu_use_fusion_emitters": False},
    "no YNNPACK fusions": {"xla_cpu_experimental_ynn_fusion_type": ""},
    "YNNPACK dot fusions only": {
        "xla_cpu_experimental_ynn_fusion_type": "LIBRARY_FUSION_TYPE_DOT"},
    "no XNNPACK": {"xla_cpu_use_xnnpack": False},
    "concurrency-optimised scheduler": {"xla_cpu_enable_concurrency_optimized_scheduler": True},
    "no concurrency-optimised scheduler": {
        "xla_cpu_enable_concurrency_optimized_scheduler": False},
    "fast math": {"xla_cpu_enable_fast_math": True},
    "vector width 512": {"xla_cpu_prefer_vector_width": 512},
    "optimisation level 1": {"xla_backend_optimization_level": 1},
}
"""XLA CPU compiler options tried, by name (the debug options' field names and values)."""

CHAIN_LENGTHS = (1, 25, 100)
CHAIN_ITERATIONS = 2000


def launch_cost_us(repeats: int = 7) -> dict:
    """Microseconds per loop iteration of a chain of ``k`` dependent unmergeable kernels
    (:data:`CHAIN_LENGTHS`), and the per-kernel slope between the two longest chains."""
    import jax
    import jax.numpy as jnp
    from jax import lax

    def chain(k):
        def body(_, x):
            for _ in range(k):
                x = lax.optimization_barrier(jnp.sin(x) * 1.0001)
            return x
        return jax.jit(lambda x: lax.fori_loop(0, CHAIN_ITERATIONS, body, x))

    x = jnp.ones((1, 27), jnp.float32)
    per_iteration = {}
    for k in CHAIN_LENGTHS:
        f = chain(k)
        f(x).block_until_ready()
        ts = []
        for _ in range(repeats):
            t = time.perf_counter()
            f(x).block_until_ready()
            ts.append(time.perf_counter() - t)
        per_iteration[k] = {"seconds": ts,
                            "us_per_iteration": float(np.median(ts)) / CHAIN_ITERATIONS * 1e6}
    a, b = CHAIN_LENGTHS[-2], CHAIN_LENGTHS[-1]
    slope = ((per_iteration[b]["us_per_iteration"] - per_iteration[a]["us_per_iteration"])
             / (b - a))
    return {"chain_lengths": {str(k): v for k, v in per_iteration.items()},
            "iterations_per_call": CHAIN_ITERATIONS, "us_per_kernel": slope}


FREE_OPS = ("parameter", "get-tuple-element", "tuple", "bitcast", "constant")
"""HLO instructions that launch nothing on XLA's CPU runtime."""


def kernel_counts(compiled) -> dict:
    """Kernels that one iteration of a compiled CPU program's outermost loop (one physics
    step) launches, from its optimised HLO: the loop body's fusions, dots (XLA's CPU dots
    run outside fusions), custom calls (LAPACK) and other unfused instructions, and the
    loops nested in it."""
    text = compiled.as_text()
    bodies = dict(re.findall(r"^(?:ENTRY )?%([\w.\-]+) .*?\{\n(.*?)\n\}", text, re.M | re.S))
    entry = next(v for k, v in bodies.items() if re.search(rf"^ENTRY %{re.escape(k)} ", text,
                                                            re.M))
    loop = re.search(r" while\(.*?body=%([\w.\-]+)", entry)
    counts = {"fusion": 0, "dot": 0, "custom_call": 0, "while": 0, "other": 0}
    for line in bodies[loop.group(1)].splitlines() if loop else ():
        m = re.match(r"\s*(?:ROOT )?%\S+ = .*? ([a-z][\w\-]*)\(", line)
        if not m or m.group(1) in FREE_OPS:
            continue
        op = m.group(1).replace("-", "_")
        counts[op if op in counts else "other"] += 1
    counts["total"] = sum(counts.values())
    return counts


def standing_program(batch: int, steps: int):
    """``(jitted fn, args)``: the standing workload's rollout on MJX's humanoid (the
    bench's PD gains, perturbed start states), ``steps`` steps of 5 ms, ``batch``
    environments on one device."""
    import jax.numpy as jnp

    from jaxsim.bench.standing import (DEFAULT_KD, DEFAULT_KP, MODEL_GAINS,
                                       ours_standing_fn, pd_controller, start_states)
    from jaxsim.bench.workloads import DEFAULT_D, DEFAULT_K, ours_setup, ours_source
    from jaxsim.load import load_mjmodel

    source, points = ours_source("mjx-humanoid")
    mjm = load_mjmodel(source).mjmodel
    pd = pd_controller(mjm, *MODEL_GAINS.get("mjx-humanoid", (DEFAULT_KP, DEFAULT_KD)))
    _, model, scene, _ = ours_setup(source, dtype=jnp.float32, stiffness=DEFAULT_K,
                                    damping=DEFAULT_D, points=points)
    qpos0, qvel0 = start_states(mjm, batch, seed=batch)
    args = (jnp.asarray(qpos0, jnp.float32), jnp.asarray(qvel0, jnp.float32))
    return ours_standing_fn(model, scene, pd, steps, float(mjm.opt.timestep), "implicit"), args


def compare_options(batch: int, steps: int, rounds: int) -> tuple[dict, dict]:
    """:data:`OPTIONS` on the standing program at ``batch`` (module docstring, part 3), and
    the default program's :func:`kernel_times` (part 4)."""
    fn, args = standing_program(batch, steps)
    lowered = fn.lower(*args)
    compiled, out = {}, {}
    times = None
    for name, opts in OPTIONS.items():
        t = time.perf_counter()
        try:
            c = lowered.compile(compiler_options=opts)
        except Exception as e:  # noqa: BLE001 (an option this XLA does not take: recorded)
            out[name] = {"options": opts, "refused": str(e).splitlines()[0][:200]}
            continue
        compile_s = time.perf_counter() - t
        final = np.asarray(c(*args)[0])
        out[name] = {"options": opts, "compile_s": compile_s,
                     "kernels": kernel_counts(c), "final_qpos": final}
        compiled[name] = c
        if name == "default":
            times = kernel_times(c, args, steps)
    reference = out["default"]["final_qpos"]
    for name in compiled:
        out[name]["final_qpos_max_abs_diff_from_default"] = float(
            np.abs(out[name].pop("final_qpos") - reference).max())
        out[name]["seconds"] = []
    for _ in range(rounds):
        for name, c in compiled.items():
            t = time.perf_counter()
            c(*args)[0].block_until_ready()
            out[name]["seconds"].append(time.perf_counter() - t)
    base = np.array(out["default"]["seconds"])
    for name in compiled:
        s = np.array(out[name]["seconds"])
        ratio = s / base
        out[name].update({"us_per_step": float(np.median(s)) / steps * 1e6,
                          "steps_per_s": batch * steps / float(np.median(s)),
                          "ratio_to_default": {"median": float(np.median(ratio)),
                                               "min": float(ratio.min()),
                                               "max": float(ratio.max())}})
    return out, times


def kernel_times(compiled, args, steps: int, calls: int = 3, top: int = 15) -> dict:
    """The ``top`` kernels of ``compiled`` by traced time per physics step (module docstring,
    part 4): name, output shape, microseconds per step, launches per step, share."""
    import glob
    import gzip
    import os
    import tempfile
    from collections import Counter

    import jax

    text = compiled.as_text()
    shapes = dict(re.findall(r"^\s*(?:ROOT )?%([\w.\-]+) = (.+?) [a-z][\w\-]*\(", text, re.M))
    entry = re.search(r"^ENTRY .*?\{\n(.*?)\n\}", text, re.M | re.S).group(1)
    for name in re.findall(r"^\s*(?:ROOT )?%([\w.\-]+) = ", entry, re.M):
        shapes.pop(name, None)  # the rollout's own loop: the whole call, not a kernel
    directory = tempfile.mkdtemp(prefix="jaxsim-cpu-trace-")
    compiled(*args)[0].block_until_ready()
    with jax.profiler.trace(directory):
        for _ in range(calls):
            compiled(*args)[0].block_until_ready()
    trace = max(glob.glob(f"{directory}/**/*.trace.json.gz", recursive=True),
                key=os.path.getmtime)
    total, count = Counter(), Counter()
    for event in json.load(gzip.open(trace))["traceEvents"]:
        name = event.get("name", "")
        if event.get("ph") == "X" and name in shapes:
            total[name] += event["dur"]
            count[name] += 1
    per_step = {k: v / calls / steps for k, v in total.items()}
    whole = sum(per_step.values())
    return {"traced_us_per_step": whole,
            "top": [{"kernel": k, "shape": shapes[k][:120], "us_per_step": t,
                     "launches_per_step": count[k] / calls / steps, "share": t / whole}
                    for k, t in sorted(per_step.items(), key=lambda kv: -kv[1])[:top]]}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--batches", default="1,64")
    ap.add_argument("--rounds", type=int, default=15)
    ap.add_argument("--steps", type=int, default=200, help="physics steps per call (5 ms)")
    ap.add_argument("--out", default=None)
    args = ap.parse_args(argv)
    import jax

    if jax.default_backend() != "cpu":
        print("this experiment measures XLA's CPU back-end: run it with JAX_PLATFORMS=cpu",
              file=sys.stderr)
        return 2
    launch = launch_cost_us()
    print(f"launch cost: {launch['us_per_kernel']:.3f} us per kernel", flush=True)
    batches = {}
    for batch in (int(b) for b in args.batches.split(",")):
        res, times = compare_options(batch, args.steps, args.rounds)
        kernels = res["default"]["kernels"]["total"]
        floor = kernels * launch["us_per_kernel"]
        batches[str(batch)] = {"variants": res, "default_kernels": kernels,
                               "launch_floor_us_per_step": floor, "kernel_times": times}
        print(f"batch {batch}: {kernels} kernels, launch floor {floor:.1f} us per step",
              flush=True)
        for name, r in res.items():
            if "refused" in r:
                print(f"  {name:36s} refused: {r['refused']}")
                continue
            q = r["ratio_to_default"]
            print(f"  {name:36s} {r['us_per_step']:7.1f} us/step  x{q['median']:.3f} "
                  f"({q['min']:.2f}-{q['max']:.2f})  kernels {r['kernels']}  "
                  f"diff {r['final_qpos_max_abs_diff_from_default']:.1e}", flush=True)
        for k in times["top"][:8]:
            print(f"    {k['us_per_step']:8.1f} us/step {100 * k['share']:5.1f} %  {k['kernel']} "
                  f"{k['shape']}")
    if args.out:
        from jaxsim.bench import environment

        path = Path(args.out) / "cpu-step-dispatch.json"
        path.parent.mkdir(parents=True, exist_ok=True)
        question = ("what bounds our step on a CPU at batch 1 and 64 (XLA's cost per kernel "
                    "or the kernels' arithmetic), and whether XLA's CPU compiler options "
                    "change it")
        path.write_text(json.dumps({"question": question, "launch_cost": launch,
                                    "steps_per_call": args.steps, "rounds": args.rounds,
                                    "workload": "standing: mjx-humanoid, joint PD, implicit "
                                                "5 ms, float32, one XLA device",
                                    "batches": batches,
                                    "environment": environment(" ".join(["python"] + sys.argv))},
                                   indent=2) + "\n")
        print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
