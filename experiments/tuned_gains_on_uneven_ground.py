"""Do gains tuned by gradient over perturbed walks walk better on conditions they never saw?

    python -m experiments.tuned_gains_on_uneven_ground --out DIR [-- TUNE-GAINS-FLAGS ...]

Runs ``jaxsim tune gains`` with its defaults and the flags after ``--`` (e.g. ``--seeds 3
--horizon-steps 1``; ``DIR/tune``: every tuning's held-out loss and fall rate, their mean ±
sd over the tunings, and the chosen tuning's gains), then ``jaxsim walk --terrain uneven`` (scenario (b): 10 steps over the
paper's fixed blocks, no shove, nominal masses, a walk no tuning condition was) with the
default gains (``DIR/walk-default``) and with the tuned ones (``DIR/walk-tuned``), and
writes ``DIR/tuned-gains-on-uneven-ground.json``: the commands, the tuning summary's key
figures, both walks' metrics, wall times, versions and machine (the whole tuning summary, every seed included).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

WALK_KEYS = ("fell", "steps_completed", "distance", "zmp_in_support_fraction",
             "zmp_margin_min", "zmp_tracking_rms", "com_tracking_rms",
             "yaw_moment_rms")


def _run(cmd: list[str]) -> float:
    print("$", " ".join(cmd), flush=True)
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, cwd=ROOT)
    return time.perf_counter() - t0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", required=True)
    ap.add_argument("tune_flags", nargs="*", help="flags of jaxsim tune gains (after --)")
    args = ap.parse_args(argv)
    out = Path(args.out).resolve()
    py = [sys.executable, "-m", "jaxsim"]
    tune_cmd = py + ["tune", "gains", *args.tune_flags, "--quiet", "--out", str(out / "tune")]
    walk = py + ["walk", "--terrain", "uneven", "--quiet"]
    commands = {"tune": tune_cmd, "walk_default": walk + ["--out", str(out / "walk-default")],
                "walk_tuned": walk + ["--params", str(out / "tune" / "params.json"), "--out",
                                      str(out / "walk-tuned")]}
    wall = {k: _run(c) for k, c in commands.items()}
    tuning = json.loads((out / "tune" / "summary.json").read_text())
    walks = {k: json.loads((out / d / "summary.json").read_text())
             for k, d in (("default", "walk-default"), ("tuned", "walk-tuned"))}
    from jaxsim.bench import environment

    result = {
        "question": "do gradient-tuned gains walk better on conditions they never saw?",
        "commands": {k: " ".join(c) for k, c in commands.items()}, "command_wall_s": wall,
        "tuning": tuning,
        "heldout_change": tuning["heldout_change"],
        "walk_uneven": {k: {m: w[m] for m in WALK_KEYS} for k, w in walks.items()},
        "environment": environment(" ".join(["python", "-m",
                                             "experiments.tuned_gains_on_uneven_ground",
                                             *sys.argv[1:]])),
    }
    path = out / "tuned-gains-on-uneven-ground.json"
    path.write_text(json.dumps(result, indent=2) + "\n")
    print(json.dumps({k: result[k] for k in ("heldout_change", "walk_uneven")},
                     indent=2))
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
