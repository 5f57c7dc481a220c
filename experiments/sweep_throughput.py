"""How many rollouts per second, and how many simulated seconds per wall second, does
``jaxsim sweep`` reach on this device for a 1024-rollout walk sweep and a 4096-rollout drop
sweep?

    python experiments/sweep_throughput.py --out DIR [--walk-rollouts 1024]
        [--drop-rollouts 4096] [--walk-steps 2] [--drop-duration 1.0] [--repeats 3]
        [--chunk-size N] [--only walk|drop] [--host-devices N]

Each workload is one sweep definition (:func:`jaxsim.sweep.make_definition`) of random
points (``--random N``, seed 0) run ``1 + --repeats`` times through
:func:`jaxsim.sweep.run_sweep`, each time into an emptied directory under ``DIR/work/``:
the first run compiles, the others reuse its compiled program (checked: the trace count
stays put) and measure the steady throughput. walk: the built-in humanoid's walk of
``--walk-steps`` steps on flat ground (the whole walk, standing phase included) over a
sideways shove of 0-150 N and the swing foot gain ``swing_kp`` 300-900; drop: a drop of
``--drop-duration`` s over contact stiffness 1e4-1e6 N/m (log) and damping 100-2000
N s/m. Chunk sizes are the sweep's own estimate unless ``--chunk-size``. On a CPU the
chunk is sharded over one XLA device per core, as ``jaxsim sweep`` does
(:func:`jaxsim.xla_flags.apply_host_devices`), or over ``--host-devices N``. Writes
``DIR/sweep-throughput.json`` (with ``--only NAME``: ``sweep-throughput-NAME.json``):
every run's wall time, rollouts/s and simulated s per wall s (its ``summary.json``
timing), the medians of the warm runs, the definitions, the command, versions and
device.
"""

from __future__ import annotations

import argparse
import json
import shutil
import statistics
import sys
from pathlib import Path


TIMING_KEYS = ("wall_time_s", "rollouts_run", "rollouts_per_s", "simulated_s_per_wall_s",
               "first_chunk_s", "process0_rollouts_per_s_after_first_chunk", "chunk_size",
               "chunk_size_reason", "sim_seconds", "counts", "device_count", "processes")


def workloads(args) -> dict:
    """``{scenario: definition}`` of the benchmark's sweeps."""
    from jaxsim import sweep

    out = {}
    if args.only in (None, "walk"):
        out["walk"] = sweep.make_definition(
            "walk", [("shove_force", 0.0, 150.0, 2), ("swing_kp", 300.0, 900.0, 2)],
            random=args.walk_rollouts, seed=0, steps=args.walk_steps)
    if args.only in (None, "drop"):
        out["drop"] = sweep.make_definition(
            "drop", [("stiffness", 1e4, 1e6, 2), ("damping", 100.0, 2000.0, 2)],
            log=("stiffness",), random=args.drop_rollouts, seed=0,
            duration=args.drop_duration)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", required=True)
    ap.add_argument("--walk-rollouts", type=int, default=1024)
    ap.add_argument("--drop-rollouts", type=int, default=4096)
    ap.add_argument("--walk-steps", type=int, default=2)
    ap.add_argument("--drop-duration", type=float, default=1.0)
    ap.add_argument("--repeats", type=int, default=3, help="warm runs after the first")
    ap.add_argument("--chunk-size", type=int, default=None)
    ap.add_argument("--only", choices=("walk", "drop"))
    ap.add_argument("--host-devices", type=int, default=None,
                    help="CPU devices to shard over (default: one per core)")
    args = ap.parse_args(argv)

    from jaxsim import sweep, xla_flags

    xla_flags.apply()
    xla_flags.apply_host_devices(args.host_devices)
    from jaxsim.bench import environment
    from jaxsim.load import load_mjmodel

    loaded = load_mjmodel("humanoid")
    out_dir = Path(args.out)
    results = {}
    for scenario, defn in workloads(args).items():
        runs = []
        traces = None
        for rep in range(1 + args.repeats):
            work = out_dir / "work" / f"{scenario}-{rep}"
            shutil.rmtree(work, ignore_errors=True)  # a run of its own, not a resumed one
            summary = sweep.run_sweep(loaded, defn, work, progress=False,
                                      chunk=args.chunk_size)
            run = {k: summary[k] for k in TIMING_KEYS}
            run["compiled_in_this_run"] = traces is None or sweep.TRACES[scenario] != traces
            traces = sweep.TRACES[scenario]
            runs.append(run)
            print(f"{scenario} run {rep}: {run['rollouts_per_s']:.3g} rollouts/s, "
                  f"{run['simulated_s_per_wall_s']:.3g} simulated s per wall s "
                  f"({run['wall_time_s']:.1f} s, chunks of {run['chunk_size']})", flush=True)
        warm = [r for r in runs[1:] if not r["compiled_in_this_run"]]
        med = lambda k: statistics.median(r[k] for r in warm) if warm else None
        results[scenario] = {
            "rollouts": len(sweep.sweep_points(defn)[1]), "definition": defn,
            "sim_seconds_per_rollout": runs[0]["sim_seconds"], "runs": runs,
            "warm_runs": len(warm), "median_warm_rollouts_per_s": med("rollouts_per_s"),
            "median_warm_simulated_s_per_wall_s": med("simulated_s_per_wall_s"),
            "median_warm_wall_time_s": med("wall_time_s")}
    report = {"question": "rollouts/s and simulated s per wall s of jaxsim sweep (walk, drop)",
              "results": results,
              "environment": environment(" ".join(["python"] + sys.argv))}
    path = out_dir / (f"sweep-throughput-{args.only}.json" if args.only else
                      "sweep-throughput.json")
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(report, indent=2) + "\n")
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
