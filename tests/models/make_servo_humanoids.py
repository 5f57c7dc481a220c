"""Write the built-in humanoid (``assets/humanoid.xml``) with its torque motors replaced by
servos: ``humanoid_position_servos.xml`` (MuJoCo ``position`` actuators) and
``humanoid_velocity_servos.xml`` (``velocity`` actuators), next to this file; and the 30 kg
test biped (``biped_small_boxsoles.xml``) with position servos sized by its own torque
limits, ``biped_small_position_servos.xml`` (kp = :data:`BIPED_KP_PER_LIMIT` × limit per
rad, kv = :data:`BIPED_KV_PER_LIMIT` × limit per rad/s).

Each actuator keeps its joint and its motor's torque limit, now as ``forcerange``. Position
servos: ``ctrlrange`` = the joint's range (a set-point outside it is refused, as published
models do with ``inheritrange``), stiffness ``kp`` and damping ``kv`` by joint group (legs
and ankles, arms, wrists and neck). Velocity servos: ``kv`` by joint group, ``ctrlrange``
±8 rad/s. Run from the repository root: ``python -m tests.models.make_servo_humanoids``.
"""

from pathlib import Path

import mujoco

HERE = Path(__file__).resolve().parent
SOURCE = HERE.parents[1] / "assets" / "humanoid.xml"
KP = {"leg": 300.0, "arm": 100.0, "small": 20.0}  # N m/rad
KV = {"leg": 10.0, "arm": 3.0, "small": 0.5}  # N m s/rad
VELOCITY_KV = {"leg": 40.0, "arm": 15.0, "small": 2.0}  # N m s/rad
VELOCITY_RANGE = 8.0  # rad/s
BIPED = HERE / "biped_small_boxsoles.xml"
BIPED_KP_PER_LIMIT = 2.0  # kp (N m/rad) per N m of the motor's torque limit
BIPED_KV_PER_LIMIT = 0.05  # kv (N m s/rad) per N m of the motor's torque limit


def group(joint_name: str) -> str:
    """The joint group of a built-in humanoid joint: legs and ankles, arms, or small."""
    if any(k in joint_name for k in ("hip", "knee", "ankle")):
        return "leg"
    if any(k in joint_name for k in ("shoulder", "elbow")):
        return "arm"
    return "small"


def servo_spec(kind: str) -> mujoco.MjSpec:
    """The built-in humanoid's spec with every motor replaced by a ``kind`` servo
    (``"position"`` or ``"velocity"``)."""
    spec = mujoco.MjSpec.from_file(str(SOURCE))
    for act in spec.actuators:
        joint = spec.joint(act.target)
        limit = float(act.ctrlrange[1])
        g = group(act.target)
        if kind == "position":
            act.set_to_position(kp=KP[g], kv=KV[g])
            act.ctrlrange = list(joint.range)
        else:
            act.set_to_velocity(kv=VELOCITY_KV[g])
            act.ctrlrange = [-VELOCITY_RANGE, VELOCITY_RANGE]
        act.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
        act.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
        act.forcerange = [-limit, limit]
    spec.modelname = f"humanoid_{kind}_servos"
    return spec


def biped_position_servo_spec() -> mujoco.MjSpec:
    """The 30 kg test biped's spec with every motor replaced by a position servo of gains
    proportional to that motor's torque limit (gear × ctrl range), ctrl range = the joint
    range, the torque limit as force range (gear 1)."""
    spec = mujoco.MjSpec.from_file(str(BIPED))
    for act in spec.actuators:
        joint = spec.joint(act.target)
        limit = float(act.gear[0]) * float(act.ctrlrange[1])
        act.gear[0] = 1.0
        act.set_to_position(kp=BIPED_KP_PER_LIMIT * limit, kv=BIPED_KV_PER_LIMIT * limit)
        act.ctrlrange = list(joint.range)
        act.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
        act.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
        act.forcerange = [-limit, limit]
    spec.modelname = "biped_small_position_servos"
    return spec


def main():
    specs = {f"humanoid_{kind}_servos.xml": servo_spec(kind) for kind in ("position", "velocity")}
    specs["biped_small_position_servos.xml"] = biped_position_servo_spec()
    for name, spec in specs.items():
        spec.compile()
        out = HERE / name
        out.write_text(spec.to_xml())
        print(f"wrote {out}")


if __name__ == "__main__":
    main()
