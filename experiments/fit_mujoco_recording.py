"""Record a motion with MuJoCo C and fit our model's joint damping and armature to it.

    PYTHONPATH=. python experiments/fit_mujoco_recording.py --out runs/mujoco-fit
        [--duration 1.0] [--iterations 15] [--dt 2.5e-4]

A two-link arm (hinges about y, hanging under gravity, no contact) with joint damping
and armature, driven by two motors whose commands change every sample, is stepped by
``mujoco.mj_step`` (RK4, 1 ms, as the MJCF's ``<option>`` says) and sampled every 5 ms.
The recording is written as ``DIR/arm.xml`` (the model), ``DIR/recording.npz`` (``time``,
``qpos``, ``qvel``, ``ctrl``: MuJoCo's layout) and ``DIR/recording.csv`` (the same columns,
``time,qpos_0,qpos_1,qvel_0,qvel_1,ctrl_0,ctrl_1``), plus ``DIR/heldout.npz``, another
motion. Then, as a user would::

    jaxsim tune impedance --reference DIR/recording.csv --model DIR/arm.xml \\
        --fit joint_damping:shoulder,joint_damping:elbow,armature:shoulder,armature:elbow \\
        --init joint_damping:shoulder=1 --init joint_damping:elbow=0.02 \\
        --init armature:shoulder=0.005 --init armature:elbow=0.04 \\
        --heldout DIR/heldout.npz --out DIR/fit

(the fit's step is ``--dt``; the recording records no jaxsim settings, so the fit uses
RK4). Prints the fitted values against MuJoCo's and writes ``DIR/fit/summary.json``.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

ARM_XML = """
<mujoco model="arm2">
  <option timestep="0.001" integrator="RK4" gravity="0 0 -9.81"/>
  <worldbody>
    <body name="upper" pos="0 0 1">
      <joint name="shoulder" type="hinge" axis="0 1 0" damping="0.3" armature="0.02"/>
      <geom type="capsule" fromto="0 0 0 0.3 0 0" size="0.03" mass="1.0" contype="0"
            conaffinity="0"/>
      <body name="fore" pos="0.3 0 0">
        <joint name="elbow" type="hinge" axis="0 1 0" damping="0.1" armature="0.01"/>
        <geom type="capsule" fromto="0 0 0 0.25 0 0" size="0.025" mass="0.6" contype="0"
              conaffinity="0"/>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor name="m_shoulder" joint="shoulder" gear="1"/>
    <motor name="m_elbow" joint="elbow" gear="1"/>
  </actuator>
</mujoco>
"""
TRUTH = {"joint_damping:shoulder": 0.3, "joint_damping:elbow": 0.1,
         "armature:shoulder": 0.02, "armature:elbow": 0.01}
START = {"joint_damping:shoulder": 1.0, "joint_damping:elbow": 0.02,
         "armature:shoulder": 0.005, "armature:elbow": 0.04}
STEPS_PER_SAMPLE = 5


def record(xml: str, duration: float, seed: int):
    """MuJoCo C's motion of ``xml`` for ``duration`` s: ``(time, qpos, qvel, ctrl)``
    sampled every ``STEPS_PER_SAMPLE`` steps, ``ctrl[k]`` (N m) held from sample k to
    k + 1 (a sum of three sines per motor with phases from ``seed``); ``ctrl[-1]`` repeats
    the last command."""
    import mujoco

    m = mujoco.MjModel.from_xml_string(xml)
    d = mujoco.MjData(m)
    rng = np.random.default_rng(seed)
    d.qpos[:] = rng.uniform(-0.5, 0.5, m.nq)
    n = round(duration / (m.opt.timestep * STEPS_PER_SAMPLE))
    t = np.arange(n + 1) * m.opt.timestep * STEPS_PER_SAMPLE
    phase = rng.uniform(0, 2 * np.pi, (3, m.nu))
    freq = np.array([1.3, 3.1, 7.0])[:, None]
    amp = np.array([[3.0, 1.0]])
    ctrl = amp * np.mean(np.sin(2 * np.pi * freq[None] * t[:, None, None] + phase[None]),
                         axis=1)
    qpos, qvel = [d.qpos.copy()], [d.qvel.copy()]
    for k in range(n):
        d.ctrl[:] = ctrl[k]
        for _ in range(STEPS_PER_SAMPLE):
            mujoco.mj_step(m, d)
        qpos.append(d.qpos.copy())
        qvel.append(d.qvel.copy())
    return t, np.asarray(qpos), np.asarray(qvel), ctrl


def write_recording(folder: Path, name: str, t, qpos, qvel, ctrl, csv: bool = False):
    """``folder/name.npz`` (and ``.csv`` with ``csv``) in the recording format."""
    np.savez(folder / f"{name}.npz", time=t, qpos=qpos, qvel=qvel, ctrl=ctrl)
    if csv:
        cols = ([f"qpos_{i}" for i in range(qpos.shape[1])]
                + [f"qvel_{i}" for i in range(qvel.shape[1])]
                + [f"ctrl_{i}" for i in range(ctrl.shape[1])])
        np.savetxt(folder / f"{name}.csv", np.column_stack([t, qpos, qvel, ctrl]),
                   delimiter=",", header=",".join(["time"] + cols), comments="", fmt="%.17g")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", default="runs/mujoco-fit")
    ap.add_argument("--duration", type=float, default=1.0)
    ap.add_argument("--iterations", type=int, default=15)
    ap.add_argument("--dt", type=float, default=2.5e-4)
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "arm.xml").write_text(ARM_XML)
    write_recording(out, "recording", *record(ARM_XML, args.duration, seed=0), csv=True)
    write_recording(out, "heldout", *record(ARM_XML, args.duration, seed=1))

    from jaxsim.cli import main as jaxsim

    argv = ["tune", "impedance", "--reference", str(out / "recording.csv"), "--model",
            str(out / "arm.xml"), "--fit", ",".join(TRUTH),
            *[a for n, v in START.items() for a in ("--init", f"{n}={v}")],
            "--heldout", str(out / "heldout.npz"), "--iterations", str(args.iterations),
            "--dt", str(args.dt), "--quiet", "--out", str(out / "fit")]
    print("jaxsim " + " ".join(argv), flush=True)
    code = jaxsim(argv)
    if code:
        return code
    summary = json.loads((out / "fit" / "summary.json").read_text())
    for n, truth in TRUTH.items():
        found = summary["params_final"][n]
        print(f"{n:24s} MuJoCo {truth:8.4g}  start {START[n]:8.4g}  fitted {found:10.6g}  "
              f"({100 * (found / truth - 1):+.3f} %)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
