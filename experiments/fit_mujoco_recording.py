"""Does a fit of a MuJoCo C recording give back MuJoCo's joint damping and armature?

    python -m experiments.fit_mujoco_recording [--out runs/mujoco-fit] [--iterations 10]

The README's example of fitting one's own recording. A two-link arm (hinges about y,
hanging under gravity, no contact, joint damping and armature, two motors) is stepped by
``mujoco.mj_step`` (RK4 at 1 ms, as its MJCF says) with motor commands held for each 5 ms
sample, and saved as ``DIR/rec.npz`` (``time`` (T,), ``qpos`` (T, nq), ``qvel`` (T, nv),
``ctrl`` (T, nu): MuJoCo's layout) next to ``DIR/arm.xml``; a second motion is
``DIR/heldout.npz``. Then, as a user would::

    python -m jaxsim tune impedance --reference DIR/rec.npz --model DIR/arm.xml \\
        --fit joint_damping:shoulder,joint_damping:elbow,armature:shoulder,armature:elbow \\
        --init joint_damping:shoulder=1 ... --heldout DIR/heldout.npz --out DIR/fit

(the recording records no jaxsim settings, so the fit replays RK4 at 0.25 ms and says so).
Prints the fitted values against MuJoCo's; the fit writes ``DIR/fit/summary.json``.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import mujoco
import numpy as np

ARM_XML = """
<mujoco model="arm2">
  <option timestep="0.001" integrator="RK4"/>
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
    <motor joint="shoulder"/>
    <motor joint="elbow"/>
  </actuator>
</mujoco>
"""
START = {"joint_damping:shoulder": 1.0, "joint_damping:elbow": 0.02,
         "armature:shoulder": 0.005, "armature:elbow": 0.04}


def record(path: Path, seed: int, duration: float = 1.0, every: int = 5) -> None:
    """Step :data:`ARM_XML` with ``mj_step`` for ``duration`` s from a random pose and save
    every ``every``-th state as a recording npz; ``ctrl[k]`` (N m, random sines) is held
    from sample k to k + 1."""
    m = mujoco.MjModel.from_xml_string(ARM_XML)
    d = mujoco.MjData(m)
    rng = np.random.default_rng(seed)
    d.qpos[:] = rng.uniform(-0.5, 0.5, m.nq)
    t = np.arange(round(duration / (every * m.opt.timestep)) + 1) * every * m.opt.timestep
    phase = rng.uniform(0, 2 * np.pi, (3, m.nu))
    ctrl = np.array([3.0, 1.0]) * np.mean(
        np.sin(2 * np.pi * np.array([1.3, 3.1, 7.0])[:, None] * t[:, None, None] + phase),
        axis=1)
    qpos, qvel = [d.qpos.copy()], [d.qvel.copy()]
    for u in ctrl[:-1]:
        d.ctrl[:] = u
        for _ in range(every):
            mujoco.mj_step(m, d)
        qpos.append(d.qpos.copy())
        qvel.append(d.qvel.copy())
    np.savez(path, time=t, qpos=np.array(qpos), qvel=np.array(qvel), ctrl=ctrl)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", default="runs/mujoco-fit")
    ap.add_argument("--iterations", type=int, default=10)
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "arm.xml").write_text(ARM_XML)
    record(out / "rec.npz", seed=0)
    record(out / "heldout.npz", seed=1)

    from jaxsim.cli import main as jaxsim

    argv = ["tune", "impedance", "--reference", str(out / "rec.npz"), "--model",
            str(out / "arm.xml"), "--fit", ",".join(START),
            *[a for n, v in START.items() for a in ("--init", f"{n}={v}")],
            "--heldout", str(out / "heldout.npz"), "--iterations", str(args.iterations),
            "--quiet", "--out", str(out / "fit")]
    print("python -m jaxsim " + " ".join(argv), flush=True)
    code = jaxsim(argv)
    if code:
        return code
    summary = json.loads((out / "fit" / "summary.json").read_text())
    m = mujoco.MjModel.from_xml_string(ARM_XML)
    for name, found in summary["params_final"].items():
        kind, joint = name.split(":")
        truth = float((m.dof_damping if kind == "joint_damping" else m.dof_armature)[
            m.jnt_dofadr[m.joint(joint).id]])
        print(f"{name:24s} MuJoCo {truth:8.4g}  start {START[name]:8.4g}  fitted "
              f"{found:10.6g}  ({100 * (found / truth - 1):+.4f} %)")
    held = str(out / "heldout.npz")
    print(f"held-out motion: joint rms "
          f"{summary['heldout_mismatch_initial'][held]['joint_rms_rad']:.3g} rad at the start, "
          f"{summary['heldout_mismatch_final'][held]['joint_rms_rad']:.3g} rad fitted")
    return 0


if __name__ == "__main__":
    sys.exit(main())
