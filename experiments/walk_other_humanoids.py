"""Do humanoids unlike the built-in one walk 10 steps and push a box from the command line, with no per-robot code?

    python -m experiments.walk_other_humanoids [--steps 10] [--jobs 2]

Runs ``jaxsim walk --model MODEL --steps N --terrain T --quiet`` for the test humanoids
(``tests/models/biped_small_boxsoles.xml``: 30 kg, box soles, no keyframe;
``tests/models/biped_large_geared.xml``: 70 kg, geared motors, other joint order;
``tests/models/biped_small_position_servos.xml``: the 30 kg one driven by position servos,
written by ``python -m tests.models.make_servo_humanoids``) and the built-in one, on flat ground and over the uneven blocks; parts, start pose, gait and gains
come from the model (:mod:`jaxsim.control.parts`). Writes
``experiments/results/cpu/walk-other-humanoids.json``: per run the exact command, wall
time, what ``--show-parts`` printed, and the walk summary's figures (fell, distance, speed
= distance over the stepping time, steps completed, ZMP-in-support fraction and least
margin, tracking errors), and of ``jaxsim push --model MODEL --quiet`` (the push sized to
the robot, :func:`jaxsim.control.push.sized_push`: the box's displacement, the hand's
force and contact time), with the machine and versions.
"""

from __future__ import annotations

import argparse
import concurrent.futures
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "experiments" / "results" / "cpu" / "walk-other-humanoids.json"
MODELS = ("tests/models/biped_small_boxsoles.xml", "tests/models/biped_large_geared.xml",
          "tests/models/biped_small_position_servos.xml", "humanoid")
TERRAINS = ("flat", "uneven")
PUSH_KEYS = ("box_displacement", "peak_hand_force", "mean_push_force", "hand_contact_time",
             "box_mass", "box_size")
KEYS = ("fell", "diverged", "steps_completed", "steps_requested", "distance",
        "zmp_in_support_fraction", "zmp_margin_min", "zmp_tracking_rms", "com_tracking_rms",
        "yaw_moment_rms")


def walk(model: str, terrain: str, steps: int, tmp: str) -> dict:
    """One CLI walk (``terrain`` "push": the push scenario): its command, wall time and
    summary figures."""
    out = os.path.join(tmp, f"{Path(model).stem}-{terrain}")
    if terrain == "push":
        cmd = [sys.executable, "-m", "jaxsim", "push", "--model", model, "--quiet", "--out", out]
    else:
        cmd = [sys.executable, "-m", "jaxsim", "walk", "--model", model, "--steps", str(steps),
               "--terrain", terrain, "--quiet", "--out", out]
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, cwd=ROOT, stdout=subprocess.DEVNULL)
    wall = time.perf_counter() - t0
    summary = json.loads(Path(out, "summary.json").read_text())
    row = {"model": model, "terrain": terrain,
           "command": " ".join(["jaxsim"] + cmd[3:-2] + ["--out", f"runs/{Path(out).name}"]),
           "wall_s": wall}
    row.update({k: summary.get(k) for k in KEYS + (PUSH_KEYS if terrain == "push" else ())})
    return row


def stepping_time(model: str, steps: int) -> float:
    """Seconds of stepping of the robot's sized gait (steps × (SS + DS))."""
    from jaxsim.control.robot_scene import make_setup
    from jaxsim.control.run import walk_gait
    from jaxsim.load import load_mjmodel

    g = walk_gait(steps, None, make_setup(load_mjmodel(model)).dims)
    return steps * (float(g.ss_duration) + float(g.ds_duration))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--steps", type=int, default=10)
    ap.add_argument("--jobs", type=int, default=2, help="walks run at once")
    args = ap.parse_args(argv)
    shown = {}
    for m in MODELS:
        shown[m] = subprocess.run(
            [sys.executable, "-m", "jaxsim", "walk", "--model", m, "--show-parts"], cwd=ROOT,
            check=True, capture_output=True, text=True).stdout.splitlines()
    with tempfile.TemporaryDirectory() as tmp, concurrent.futures.ThreadPoolExecutor(
            args.jobs) as ex:
        futs = [ex.submit(walk, m, t, args.steps, tmp) for m in MODELS
                for t in TERRAINS + ("push",)]
        rows = [f.result() for f in futs]
    for r in rows:
        if r["terrain"] != "push":
            r["speed_m_per_s"] = r["distance"] / stepping_time(r["model"], args.steps)
    import jax
    import mujoco

    res = {"question": __doc__.split("\n")[0],
           "command": f"python -m experiments.walk_other_humanoids --steps {args.steps} "
                      f"--jobs {args.jobs}",
           "show_parts": shown, "runs": rows,
           "machine": {"cpu_count": os.cpu_count(), "platform": platform.platform(),
                       "python": platform.python_version(), "jax": jax.__version__,
                       "mujoco": mujoco.__version__,
                       "note": f"{args.jobs} walks at once on a shared machine; wall times "
                               "include compilation"}}
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps(res, indent=2) + "\n")
    for r in rows:
        extra = (f"box={r['box_displacement']:.3f} m" if r["terrain"] == "push"
                 else f"speed={r['speed_m_per_s']:.3f}")
        print(f"{r['model']:<42} {r['terrain']:<7} fell={r['fell']} dist={r['distance']:.3f} "
              f"{extra} zmp_in={r['zmp_in_support_fraction']:.3f} "
              f"margin_min={r['zmp_margin_min']:.4f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
