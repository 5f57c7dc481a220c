"""Do published humanoid models walk from the command line, and are the others refused by name?

    python -m experiments.public_humanoids_walk [--steps 4]

Every humanoid (and biped) description installed on this machine: MJX's test humanoid (in
the ``mujoco`` package: capsule feet, a waist, oblique shoulders), the iCub URDFs of
``icub_models`` and the humanoid / biped URDFs of ``example-robot-data`` (its ``share``
folder as ``--package-path``, for ``package://`` meshes). Each is shown to ``jaxsim walk
--model MODEL --show-parts``; an accepted one then walks ``--steps`` steps on flat ground
(``jaxsim walk --model MODEL --steps N --quiet``), one walk at a time. Writes
``experiments/results/cpu/public-humanoids-walk.json``: per model its source, whether it
was accepted, the ``--show-parts`` lines or the one-line refusal (exit 2), the loader's
warnings (missing meshes, repaired inertias), and for a walk the exact command, wall time
and the summary's figures (fell, steps completed, distance, ZMP in the support polygon and
its least margin, CoM tracking) with a diagnosis from the run file (:func:`diagnosis`: the
ZMP inside the soles at all, the sole footprint, motors at their limits), with the machine
and versions. No model gets its own code:
what the CLI does with the file as published is what is reported. A URDF refused for having
no actuators (a URDF describes none) is also shown, as ``motor_variants``, with a torque
motor on every hinge and a floor plane (:func:`with_motors`, the URDF's effort limits as
force ranges):
whether its parts would be found; ``--walk-motor-variants`` walks those too.
"""

from __future__ import annotations

import argparse
import importlib.metadata
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "experiments" / "results" / "cpu" / "public-humanoids-walk.json"
ERD_HUMANOIDS = (
    "talos_data/robots/talos_reduced.urdf", "talos_data/robots/talos_reduced_box.urdf",
    "talos_data/robots/talos_full_v2.urdf", "romeo_description/urdf/romeo.urdf",
    "romeo_description/urdf/romeo_small.urdf", "g1_description/urdf/g1_29dof_rev_1_0.urdf",
    "icub_description/robots/icub.urdf", "icub_description/robots/icub_reduced.urdf",
    "human_description/robots/human.urdf",
    "simple_humanoid_description/urdf/simple_humanoid.urdf",
    "alexander_description/urdf/alexander_v1.lowerBodyOnly.urdf",
    "bolt_description/robots/bolt.urdf")
"""example-robot-data's humanoids and bipeds (its quadrupeds, arms and drones left out)."""
ICUB = ("iCubGazeboV2_5", "iCubGazeboV2_7")
KEYS = ("fell", "fall_time", "diverged", "steps_completed", "steps_requested", "distance",
        "distance_expected", "zmp_in_support_fraction", "zmp_margin_min", "zmp_tracking_rms",
        "com_tracking_rms", "max_penetration")


def models() -> list[dict]:
    """``[{source, model, package_path}]``: the installed public humanoids."""
    import icub_models
    import mujoco

    mjx = Path(mujoco.__file__).parent / "mjx" / "test_data" / "humanoid" / "humanoid.xml"
    rows = [{"source": f"mujoco {mujoco.__version__} (mjx/test_data)", "model": str(mjx),
             "package_path": None}]
    rows += [{"source": f"icub_models {importlib.metadata.version('icub_models')}",
              "model": str(icub_models.get_model_file(n)), "package_path": None} for n in ICUB]
    share = Path(importlib.metadata.distribution("example-robot-data").locate_file(
        "cmeel.prefix/share"))
    erd = f"example-robot-data {importlib.metadata.version('example-robot-data')}"
    rows += [{"source": erd, "model": str(share / "example-robot-data" / "robots" / m),
              "package_path": str(share)} for m in ERD_HUMANOIDS]
    return rows


def with_motors(m: dict, folder: str) -> dict:
    """The model ``m`` as an MJCF with a torque motor (gear 1) on every hinge, its control
    range the URDF's effort limit (the joint's force range from MuJoCo's URDF import), and
    a floor plane at z = 0 (a URDF has no ground). Written into ``folder``; the
    row's ``model`` is that file."""
    import warnings

    import mujoco

    from jaxsim.load import load_mjmodel

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        loaded = load_mjmodel(m["model"], package_dirs=[m["package_path"]] if m[
            "package_path"] else [])
    spec = mujoco.MjSpec.from_string(loaded.xml)
    for j in spec.joints:
        if j.type == mujoco.mjtJoint.mjJNT_HINGE:
            a = spec.add_actuator()
            a.name, a.target, a.trntype = f"motor_{j.name}", j.name, mujoco.mjtTrn.mjTRN_JOINT
            if (j.actfrclimited != mujoco.mjtLimited.mjLIMITED_FALSE
                    and j.actfrcrange[1] > j.actfrcrange[0]):
                # the effort limit as the motor's control range: the controller's torque
                # bounds (it reads actuator ranges, not the joint's force range)
                a.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
                a.ctrlrange = list(j.actfrcrange)
    spec.worldbody.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0, 0, 1])
    path = Path(folder, Path(m["model"]).stem + "+motors.xml")
    path.write_text(spec.to_xml())
    return {"source": m["source"], "model": str(path), "package_path": None,
            "variant": f"{Path(m['model']).name} with a motor on every hinge (gear 1, the "
                       "URDF's effort limit as its control range) and a floor plane, written as "
                       "an MJCF by "
                       "experiments.public_humanoids_walk.with_motors"}


def jaxsim_cmd(m: dict, *extra: str) -> list[str]:
    pp = ["--package-path", m["package_path"]] if m["package_path"] else []
    return [sys.executable, "-m", "jaxsim", "walk", "--model", m["model"], *pp, *extra]


def shown(cmd: list[str]) -> str:
    """The command as a user types it (``jaxsim ...``)."""
    return " ".join(["jaxsim"] + cmd[3:])


def survey(m: dict, steps: int, tmp: str, walk: bool = True) -> dict:
    """One model: ``--show-parts``, then (``walk``) a walk when accepted."""
    row = dict(m)
    cmd = jaxsim_cmd(m, "--show-parts")
    r = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
    row["show_parts_command"] = shown(cmd)
    row["warnings"] = [ln.split("UserWarning: ", 1)[1][:400] for ln in r.stderr.splitlines()
                       if "UserWarning: " in ln]
    errors = [ln for ln in r.stderr.splitlines() if ln.startswith("jaxsim: error: ")]
    row["exit_status"] = r.returncode
    if r.returncode == 2 and errors:
        row.update(accepted=False, refusal=errors[-1][len("jaxsim: error: "):])
        return row
    if r.returncode != 0:  # neither accepted nor refused: an internal error, kept in full
        row.update(accepted=False, internal_error=r.stderr[-3000:])
        return row
    row.update(accepted=True, show_parts=r.stdout.splitlines())
    if not walk:
        return row
    out = os.path.join(tmp, Path(m["model"]).stem)
    cmd = jaxsim_cmd(m, "--steps", str(steps), "--terrain", "flat", "--quiet", "--out", out)
    t0 = time.perf_counter()
    w = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
    row["walk_command"] = shown(cmd[:-1] + [f"runs/{Path(out).name}"])
    row["walk_wall_s"] = time.perf_counter() - t0
    row["walk_exit_status"] = w.returncode
    if w.returncode != 0:
        row["walk_error"] = w.stderr[-3000:]
        return row
    summary = json.loads(Path(out, "summary.json").read_text())
    row["walk"] = {k: summary.get(k) for k in KEYS}
    row["walk_diagnosis"] = diagnosis(Path(out, "trajectory.npz"))
    return row


def diagnosis(run_file: Path) -> dict:
    """What the run file says about a walk's ZMP and motors: the share of stance samples
    with the ZMP inside the sole polygon at all (margin ≥ 0; the summary's fraction counts
    only ≥ ``MARGIN_INSIDE``), the sole footprint (length, width, m), and per actuator the
    share of samples its command is at or beyond its limit, overall and while the ZMP is
    less than ``MARGIN_INSIDE`` inside (those above 5 %): at its control range, or its
    force (ctrl × gear, motors) at its actuator's or its joint's force range."""
    import mujoco
    import numpy as np

    from jaxsim.control.metrics import MARGIN_INSIDE

    d = np.load(run_file, allow_pickle=True)
    sup, margin, ctrl = d["support"], d["zmp_margin"], d["ctrl"]
    mjm = mujoco.MjModel.from_xml_string(str(d["model_xml"]))
    def at(x, rng, limited):
        lo, hi = rng[:, 0], rng[:, 1]
        tol = 1e-3 * (hi - lo)
        return limited & ((x <= lo + tol) | (x >= hi - tol))

    # the command at its control range, or the motor's force (ctrl x gear) at its actuator's
    # or its joint's force range (a URDF's effort limit)
    force = ctrl * mjm.actuator_gear[:, 0]
    jnt = mjm.actuator_trnid[:, 0]
    at_limit = (at(ctrl, mjm.actuator_ctrlrange, mjm.actuator_ctrllimited.astype(bool))
                | at(force, mjm.actuator_forcerange, mjm.actuator_forcelimited.astype(bool))
                | at(force, mjm.jnt_actfrcrange[jnt], mjm.jnt_actfrclimited[jnt].astype(bool)))
    thin = sup & (margin < MARGIN_INSIDE)
    name = lambda a: mujoco.mj_id2name(mjm, mujoco.mjtObj.mjOBJ_ACTUATOR, a) or f"#{a}"
    share = lambda mask: {name(a): round(float(at_limit[mask, a].mean()), 3)
                          for a in range(mjm.nu) if mask.any() and at_limit[mask, a].mean() > 0.05}
    return {"zmp_inside_fraction": float(np.mean(margin[sup] >= 0)) if sup.any() else None,
            "margin_inside_m": MARGIN_INSIDE,
            "sole_footprint_m": [float(x) for x in d["footprint"]],
            "at_or_beyond_limit": share(np.ones(len(ctrl), bool)),
            "at_or_beyond_limit_while_zmp_within_margin_of_edge": share(thin)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--steps", type=int, default=4)
    ap.add_argument("--walk-motor-variants", action="store_true",
                    help="also walk the URDFs given motors (default: --show-parts only)")
    args = ap.parse_args(argv)
    rows, variants = [], []
    with tempfile.TemporaryDirectory() as tmp:
        for m in models():
            row = survey(m, args.steps, tmp)
            rows.append(row)
            if "no actuators" in row.get("refusal", ""):
                variants.append(survey(with_motors(m, tmp), args.steps, tmp,
                                       walk=args.walk_motor_variants))
        for row in rows + variants:
            what = (f"walk {row.get('walk')}" if row["accepted"]
                    else row.get("refusal") or "INTERNAL ERROR")
            print(f"{Path(row['model']).name:<40} {what}", flush=True)
    import jax
    import mujoco

    res = {"question": __doc__.split("\n")[0],
           "command": f"python -m experiments.public_humanoids_walk --steps {args.steps}"
                      + (" --walk-motor-variants" if args.walk_motor_variants else ""),
           "summary": {"models": len(rows), "accepted": sum(r["accepted"] for r in rows),
                       "refused": sum("refusal" in r for r in rows),
                       "internal_errors": sum("internal_error" in r for r in rows),
                       "walked_without_falling": sum(
                           bool(r.get("walk")) and not r["walk"]["fell"] for r in rows)},
           "models": rows,
           "motor_variants": {
               "what": "each URDF refused for having no actuators, given a torque motor on "
                       "every hinge and a floor plane (a user's first edits; no per-robot code), "
                       "shown to "
                       "--show-parts" + (" and walked" if args.walk_motor_variants else
                                         " (not walked)"),
               "accepted": sum(r["accepted"] for r in variants), "models": variants},
           "machine": {"cpu_count": os.cpu_count(), "platform": platform.platform(),
                       "python": platform.python_version(), "jax": jax.__version__,
                       "mujoco": mujoco.__version__,
                       "note": "one walk at a time on a shared 2-core machine; wall times "
                               "include compilation"}}
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps(res, indent=1) + "\n")
    print(json.dumps(res["summary"]))
    return 0 if res["summary"]["internal_errors"] == 0 else 1


if __name__ == "__main__":
    raise SystemExit(main())
