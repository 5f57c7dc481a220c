"""Do the MuJoCo models people have load, are their dynamics right, and does a passive drop
with the defaults stay plausible?

Every MJCF under the given folders (default: the models MJX ships for its own tests, in
the installed ``mujoco.mjx`` package): loaded as ``jaxsim check`` loads it, checked against
MuJoCo C and Pinocchio (and MJX with ``--mjx``) at ``--states`` random states (with
actuators also their forces under random controls and activations, with couplings and
loop closures also their rows and the constrained accelerations), and, for a
floating-base model with a ground plane, simulated passively for 1 s with the command
line's defaults (``jaxsim simulate MODEL --duration 1``: implicit integrator, the model's
own step, its keyframe or reference pose, lifted out of the ground where it starts in
it). A drop is *plausible* when no contact point (every collision geom has some) goes more
than 5 cm into the ground (the run file's ``max_penetration``), the base stays
between the floor (less 5 cm) and its start height (plus 5 cm, plus the lift ``E_s / (M g)``
that the start's stored spring energy ``E_s`` allows) and, for a model without servos, the
mechanical energy never exceeds what the start holds by more than 2 % of ``M g · 1 m``
(a position servo at ctrl 0 is a spring towards its target, not a passive part): kinetic +
gravitational + the springs the simulation stores energy in (joint, tendon and limit
springs, :func:`jaxsim.divergence.spring_energy`), with the contact springs' ``½ K d²`` of a
start that penetrates the ground added to the start. A run the simulator marked diverged is
*flagged*; anything else is *implausible*. Writes one JSON row per file.

Other folders of models: the MJCFs of two widely used projects come as wheels from the
package registry, ``pip download gymnasium==1.4.0 dm_control==1.0.54 --no-deps``; unzip
``gymnasium/envs/mujoco/assets`` and ``dm_control/suite`` (with its ``common``) and pass
the folders::

    python experiments/public_mjcfs_load_and_check.py --out experiments/results/cpu/public-mjcfs.json \\
        --dir mjx --dir /tmp/mjcf/gymnasium --dir /tmp/mjcf/dm_control_suite
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import sys
import tempfile
import warnings
from pathlib import Path

import numpy as np


PLAUSIBLE_MARGIN = 0.05  # m, above the start and below the floor
ENERGY_MARGIN = 0.02  # of M g · 1 m


def _mjx_test_data() -> Path:
    import mujoco.mjx

    return Path(mujoco.mjx.__file__).parent / "test_data"


def _drop(path: Path, loaded, model) -> dict | None:
    """The passive 1 s ``jaxsim simulate`` with the defaults, or None when the model has
    no floating base or no ground plane."""
    import mujoco

    from jaxsim import cli, divergence, dynamics, kinematics, sim

    mjm = loaded.mjmodel
    planes = [g for g in range(mjm.ngeom)
              if mjm.geom_type[g] == mujoco.mjtGeom.mjGEOM_PLANE and mjm.geom_bodyid[g] == 0]
    if not model.topo.floating_base or not planes:
        return None
    floor = float(min(mjm.geom_pos[g, 2] for g in planes))
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "run.npz"
        with contextlib.redirect_stdout(io.StringIO()), warnings.catch_warnings():
            warnings.simplefilter("ignore")
            rc = cli.main(["simulate", str(path), "--duration", "1", "--out", str(out)])
        if rc != 0:
            return {"verdict": "refused", "exit_status": rc}
        run = np.load(out)
        qpos, z = np.asarray(run["qpos"], float), run["qpos"][:, 2]
        deepest = float(np.max(run["max_penetration"], initial=0.0))
        diverged, reason = bool(np.any(run["diverged"])), str(run["diverged_reason"])
    scene = sim.build_scene(loaded, model)
    energy = run["energy"] + divergence.spring_energy(model, qpos, scene.actuator)
    start = sim.start_state(loaded, model, scene)
    depth = np.array([d for _, d in sim.penetrating_points(model, scene, start)] or [0.0])
    contact0 = float(np.sum(0.5 * np.asarray(scene.contact.stiffness) * depth ** 2))
    kin = kinematics.forward_kinematics(model, start.qpos)
    z0 = float(start.qpos[2])
    stored = (float(divergence.spring_energy(model, np.asarray(start.qpos), scene.actuator))
              + contact0)
    e0 = float(dynamics.kinetic_energy(model, kin, start.qvel)
               + dynamics.potential_energy(model, kin)) + stored
    scale = float(model.body_mass.sum() * np.linalg.norm(model.gravity))
    # servos (affine-bias actuators) push at ctrl 0 like springs towards their targets:
    # they are no passive system, and their stored energy is not in ``energy``
    servos = any(model.topo.actuator_biased)
    energy_ok = servos or float(np.max(energy)) <= e0 + ENERGY_MARGIN * scale
    plausible = (deepest <= PLAUSIBLE_MARGIN and float(np.min(z)) >= floor - PLAUSIBLE_MARGIN
                 and float(np.max(z)) <= z0 + PLAUSIBLE_MARGIN + stored / scale and energy_ok)
    verdict = "flagged" if diverged else ("plausible" if plausible else "implausible")
    return {"verdict": verdict, "diverged_reason": reason, "floor": floor,
            "base_start": z0, "base_min": float(np.min(z)), "base_max": float(np.max(z)),
            "base_end": float(z[-1]), "start_depth": float(np.max(depth)),
            "max_penetration": deepest,
            "energy_check": "skipped: servos act at ctrl 0" if servos else "passive",
            "contact_points": 0 if scene.points is None else scene.points.num,
            "contact_energy_start": contact0, "energy_start": e0,
            "energy_max": float(np.max(energy)),
            "energy_end": float(energy[-1]), "timestep": float(model.timestep)}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", required=True, help="JSON file to write")
    p.add_argument("--dir", action="append", default=None,
                   help="folder of MJCFs, searched recursively ('mjx': MJX's test models; "
                        "repeatable; default: mjx)")
    p.add_argument("--states", type=int, default=3, help="random states per model (3)")
    p.add_argument("--mjx", action="store_true", help="also compare with MJX (slow)")
    a = p.parse_args(argv)
    import jax

    jax.config.update("jax_enable_x64", True)
    from jaxsim.bench.timing import environment
    from jaxsim.check import check_model
    from jaxsim.load import ModelError, load_mjmodel
    from jaxsim.model import from_mjmodel

    rows = []
    for folder in a.dir or ["mjx"]:
        root = _mjx_test_data() if folder == "mjx" else Path(folder)
        for path in sorted(root.rglob("*.xml")):
            row = {"source": folder, "mjcf": str(path.relative_to(root))}
            try:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    loaded = load_mjmodel(str(path))
            except ModelError as e:
                why = str(e).split(": ", 1)[1]
                row.update(status="mujoco refuses" if "MuJoCo cannot compile" in why
                           else "refused", why=why)
                rows.append(row)
                print(row["mjcf"], row["status"], why[:100], flush=True)
                continue
            model = from_mjmodel(loaded.mjmodel, loaded.source)
            row.update(nv=int(loaded.mjmodel.nv), couplings=model.topo.ncoupling,
                       closures=model.topo.nequality, actuators=int(loaded.mjmodel.nu),
                       activations=int(loaded.mjmodel.na), repaired=list(loaded.repaired))
            if loaded.mjmodel.nv == 0:
                row["status"] = "no joints"
            else:
                report = check_model(loaded, n_states=a.states, use_mjx=a.mjx)
                row.update(status="pass" if report.passed else "fail",
                           max_error=max(report.errors.values()), errors=report.errors,
                           notes=report.notes)
                row["drop"] = _drop(path, loaded, model)
            rows.append(row)
            drop = (row.get("drop") or {}).get("verdict", "")
            print(row["mjcf"], row["status"], row.get("max_error"), drop, flush=True)
    drops = [r["drop"]["verdict"] for r in rows if r.get("drop")]
    summary = {"files": len(rows),
               "mujoco_refuses": sum(r["status"] == "mujoco refuses" for r in rows),
               "loaded": sum(r["status"] not in ("refused", "mujoco refuses") for r in rows),
               "pass": sum(r["status"] == "pass" for r in rows),
               "pass_with_actuation": sum(r["status"] == "pass" and "actuator_force" in
                                          r["errors"] for r in rows),
               "pass_with_closures": sum(r["status"] == "pass" and r.get("closures", 0) > 0
                                         for r in rows),
               "fail": sum(r["status"] == "fail" for r in rows),
               "refused": sum(r["status"] == "refused" for r in rows),
               "drops": len(drops),
               **{f"drops_{v}": drops.count(v) for v in ("plausible", "flagged", "implausible")}}
    out = {"experiment": "public_mjcfs_load_and_check", "summary": summary, "rows": rows,
           "env": environment("python experiments/public_mjcfs_load_and_check.py "
                              + " ".join(argv if argv is not None else sys.argv[1:]))}
    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    Path(a.out).write_text(json.dumps(out, indent=1) + "\n")
    print(json.dumps(summary))
    return 0 if summary["fail"] == 0 and summary["drops_implausible"] == 0 else 1


if __name__ == "__main__":
    raise SystemExit(main())
