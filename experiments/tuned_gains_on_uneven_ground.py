"""Do gains tuned by gradient over perturbed walks walk better on conditions they never saw?

    python experiments/tuned_gains_on_uneven_ground.py --out DIR [--iterations 40]
                                                       [--train 8] [--heldout 16]

Runs ``jaxsim tune gains`` with its defaults (``DIR/tune``: held-out loss and fall rate
before and after), then ``jaxsim walk --terrain uneven`` (scenario (b): 10 steps over the
paper's fixed blocks, no shove, nominal masses, a walk no tuning condition was) with the
default gains (``DIR/walk-default``) and with the tuned ones (``DIR/walk-tuned``), and
writes ``DIR/tuned-gains-on-uneven-ground.json``: the commands, the tuning summary's key
figures, both walks' metrics, wall times, versions and machine.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

KEYS = ("loss_initial", "loss_final", "heldout_loss_initial", "heldout_loss_final",
        "heldout_terms_initial", "heldout_terms_final", "fall_rate_initial",
        "fall_rate_final", "params_initial", "params_final", "iterations", "wall_time_s",
        "task_build_s", "train", "heldout", "horizon_steps", "horizon_s", "losses")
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
    ap.add_argument("--iterations", type=int, default=40)
    ap.add_argument("--train", type=int, default=8)
    ap.add_argument("--heldout", type=int, default=16)
    args = ap.parse_args(argv)
    out = Path(args.out).resolve()
    py = [sys.executable, "-m", "jaxsim"]
    tune_cmd = py + ["tune", "gains", "--iterations", str(args.iterations), "--train",
                     str(args.train), "--heldout", str(args.heldout), "--quiet", "--out",
                     str(out / "tune")]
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
        "tuning": {k: tuning[k] for k in KEYS},
        "heldout_loss_reduction": 1.0 - tuning["heldout_loss_final"]
        / tuning["heldout_loss_initial"],
        "walk_uneven": {k: {m: w[m] for m in WALK_KEYS} for k, w in walks.items()},
        "environment": environment(" ".join(["python"] + sys.argv)),
    }
    path = out / "tuned-gains-on-uneven-ground.json"
    path.write_text(json.dumps(result, indent=2) + "\n")
    print(json.dumps({k: result[k] for k in ("heldout_loss_reduction", "walk_uneven")},
                     indent=2))
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
