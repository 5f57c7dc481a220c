"""What the walking controller follows: smooth schedules, the walk plan, the command.

A :class:`WalkPlan` is one pytree of array leaves: the walking reference
(:mod:`jaxsim.control.reference`: footsteps, ZMP, preview-control CoM, swing feet) plus
the joint, torso, CoM-offset and hand schedules. :func:`command` samples it at a time into
the :class:`~jaxsim.control.wbc.WBCCommand` of one control tick. Plans are built from a
robot's set-up by :func:`make_plan` (a walk) and :func:`standing_plan` (standing still);
:func:`default_gait` is the built-in humanoid's gait.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from jaxsim import terrain as terrain_lib
from jaxsim.control import reference, wbc
from jaxsim.control.robot_scene import WalkSetup, hand_arm_mask, measured_feet, start_kinematics
from jaxsim.pytree import PyTreeNode

# --------------------------------------------------------------------------------------
# Smooth schedules (piecewise minimum-jerk between knots)
# --------------------------------------------------------------------------------------


class Schedule(PyTreeNode):
    """Values ``v (K, D)`` at knot times ``t (K,)`` (s, increasing); in between a
    minimum-jerk blend (C², zero rate at every knot), constant outside."""

    t: jax.Array
    v: jax.Array


def constant_schedule(value, dtype=jnp.float32) -> Schedule:
    v = jnp.asarray(value, dtype).reshape(1, -1)
    return Schedule(jnp.asarray([0.0, 1.0], dtype), jnp.concatenate([v, v], 0))


def schedule(times, values, dtype=jnp.float32) -> Schedule:
    v = jnp.asarray(values, dtype)
    return Schedule(jnp.asarray(times, dtype), v.reshape(v.shape[0], -1))


def evaluate(s: Schedule, t):
    """``(value (D,), rate (D,), acceleration (D,))`` at time ``t`` (s)."""
    K = s.t.shape[0]
    t = jnp.asarray(t, s.v.dtype)
    k = jnp.clip(jnp.sum(t >= s.t) - 1, 0, K - 2)
    t0, t1 = s.t[k], s.t[k + 1]
    T = jnp.maximum(t1 - t0, 1e-6)
    u = jnp.clip((t - t0) / T, 0.0, 1.0)
    q, dq, ddq = reference.min_jerk(u)
    d = s.v[k + 1] - s.v[k]
    inside = (t > t0) & (t < t1)
    return s.v[k] + d * q, jnp.where(inside, d * dq / T, 0.0), jnp.where(inside, d * ddq / T ** 2,
                                                                        0.0)


# --------------------------------------------------------------------------------------
# The plan: everything the controller follows (one pytree of leaves)
# --------------------------------------------------------------------------------------


class WalkPlan(PyTreeNode):
    """The walking reference and the upper-body references (all leaves, world frame, SI).

    ``ref``: :class:`~jaxsim.control.reference.WalkingReference` (its CoM starts over the
    start feet's midpoint at the walking height). ``com_start`` (3,): the robot's measured
    CoM at t = 0; ``com_blend`` (s): the offset ``com_start − ref.com[0]`` is blended out
    over this time (minimum jerk), so the command starts where the robot is. (Starting the
    preview controller itself at the measured CoM instead — ``walking_reference(com0=)`` —
    makes it correct the CoM/ZMP offset at once: a 9 mm offset gave a 3 m/s² CoM
    acceleration spike in the first samples.) ``com_offset``: :class:`Schedule` (3,)
    added to the CoM reference (e.g. crouching to push). ``q_nominal`` (nj,) posture;
    ``joint_weight`` (nj,) per-joint weights of the joint task. Wave: ``wave_pose`` (nj,)
    offset of the raised-arm pose, ``wave_dir`` (nj,) the waving joint (one-hot),
    ``wave_amp`` (rad), ``wave_freq`` (Hz), ``wave_on`` (0/1), ``wave_t0`` (s, raise
    starts), ``wave_rise`` (s). ``yaw_compensation`` (0/1). ``torso``: :class:`Schedule` (3,)
    torso roll/pitch offsets and yaw offset. Hands: ``hand_pos`` :class:`Schedule` (6,)
    targets of both hand points, ``hand_weight`` :class:`Schedule` (2,), ``hand_force``
    :class:`Schedule` (6,) force on the environment."""

    ref: reference.WalkingReference
    com_start: jax.Array
    com_blend: jax.Array
    com_offset: Schedule
    q_nominal: jax.Array
    joint_weight: jax.Array
    wave_pose: jax.Array
    wave_dir: jax.Array
    wave_amp: jax.Array
    wave_freq: jax.Array
    wave_on: jax.Array
    wave_t0: jax.Array
    wave_rise: jax.Array
    yaw_compensation: jax.Array
    torso: Schedule
    hand_pos: Schedule
    hand_weight: Schedule
    hand_force: Schedule
    hand_select: Schedule
    q_offset: Schedule
    hand_arm_mask: jax.Array


def _joint_reference(plan: WalkPlan, t):
    """Joint references q(t) (nj,): posture plus the raised, waving right arm."""
    rise, _, _ = reference.min_jerk(jnp.clip((t - plan.wave_t0) / plan.wave_rise, 0.0, 1.0))
    t1 = plan.wave_t0 + plan.wave_rise
    amp_ramp, _, _ = reference.min_jerk(jnp.clip((t - t1) / 0.5, 0.0, 1.0))
    osc = plan.wave_amp * amp_ramp * jnp.sin(2 * jnp.pi * plan.wave_freq * (t - t1))
    qo, _, _ = evaluate(plan.q_offset, t)
    return plan.q_nominal + qo + plan.wave_on * (rise * plan.wave_pose + osc * plan.wave_dir)


def command(rmap: wbc.RobotMap, plan: WalkPlan, t) -> wbc.WBCCommand:
    """The :class:`~jaxsim.control.wbc.WBCCommand` at time ``t`` (s)."""
    r = reference.sample(plan.ref, t)
    dt = r.com.dtype
    t = jnp.asarray(t, dt)
    # CoM height: blend from the start height to the reference
    s = jnp.clip(t / plan.com_blend, 0.0, 1.0)
    q, dq, ddq = reference.min_jerk(s)
    dc = plan.com_start - plan.ref.com[0]
    inside = s < 1.0
    co, cov, coa = evaluate(plan.com_offset, t)
    com = r.com + dc * (1.0 - q) + co
    com_vel = r.com_vel - jnp.where(inside, dq / plan.com_blend, 0.0) * dc + cov
    com_acc = r.com_acc - jnp.where(inside, ddq / plan.com_blend ** 2, 0.0) * dc + coa
    feet = jnp.stack([r.left, r.right])
    fv = jnp.stack([r.left_vel, r.right_vel])
    fa = jnp.stack([r.left_acc, r.right_acc])
    yaw = jnp.arctan2(jnp.sin(feet[:, 3]).sum(), jnp.cos(feet[:, 3]).sum())
    to, tov, _ = evaluate(plan.torso, t)
    torso = jnp.stack([to[0], to[1], yaw + to[2]])
    torso_w = jnp.stack([0.0 * yaw, 0.0 * yaw, 0.5 * (fv[0, 3] + fv[1, 3])]) + tov
    qf = lambda tt: _joint_reference(plan, tt)
    q_ref, qd_ref = jax.jvp(qf, (t,), (jnp.ones((), dt),))
    qdd_ref = jax.jvp(lambda tt: jax.jvp(qf, (tt,), (jnp.ones((), dt),))[1], (t,),
                      (jnp.ones((), dt),))[1]
    hp, hv, ha = evaluate(plan.hand_pos, t)
    hw, _, _ = evaluate(plan.hand_weight, t)
    hf, _, _ = evaluate(plan.hand_force, t)
    hs, _, _ = evaluate(plan.hand_select, t)
    # an arm whose hand has a task gives up its joint task (hand weight 1: 5 % left)
    jw = plan.joint_weight * (1.0 - 0.95 * jnp.clip(hw @ plan.hand_arm_mask, 0.0, 1.0))
    return wbc.WBCCommand(
        com=com, com_vel=com_vel, com_acc=com_acc, dcm_ref=r.dcm, zmp_ref=r.zmp,
        omega=plan.ref.omega,
        foot_pos=feet[:, :3], foot_vel=fv[:, :3], foot_acc=fa[:, :3], foot_yaw=feet[:, 3],
        foot_yaw_vel=fv[:, 3], foot_yaw_acc=fa[:, 3], contact=r.contact, torso_rpy=torso,
        torso_omega=torso_w, q_ref=q_ref, qd_ref=qd_ref, qdd_ref=qdd_ref,
        joint_weight=jw, yaw_compensation=plan.yaw_compensation,
        hand_pos=hp.reshape(2, 3), hand_vel=hv.reshape(2, 3), hand_acc=ha.reshape(2, 3),
        hand_weight=hw, hand_force=hf.reshape(2, 3), hand_select=hs.reshape(2, 3))


# --------------------------------------------------------------------------------------
# Building plans from a robot's set-up
# --------------------------------------------------------------------------------------

REF_DT = 0.005
"""Sample period of the walking reference grid (s)."""

GAIT_KEYS = ("step_length", "step_width", "ss_duration", "ds_duration", "com_height",
             "swing_clearance", "final_hold")


def split_controller_params(values: dict | None):
    """A parameter file's ``controller`` section split into (gain overrides, gait
    overrides): gait names are :data:`GAIT_KEYS`, the rest must be
    :class:`~jaxsim.control.wbc.WBCGains` names."""
    values = dict(values or {})
    gait = {k: values.pop(k) for k in list(values) if k in GAIT_KEYS}
    return values, gait


@jax.jit
def foothold_heights(terrain, xy):
    """Terrain height (S,) m, world z, under the footholds ``xy`` (S, 2) m (vertical rays,
    :func:`jaxsim.terrain.height`)."""
    return jax.vmap(lambda p: terrain_lib.height(terrain, p)[0])(xy)


def make_plan(setup: WalkSetup, gait: reference.GaitParams, *, wave_hand=False,
              arm_compensation=False, num_samples: int | None = None, terrain=None,
              torso=None, com_offset=None, hand_pos=None, hand_weight=None,
              hand_force=None, hand_select=None, q_offset=None,
              dtype=jnp.float32) -> WalkPlan:
    """The :class:`WalkPlan` of a walk from the robot's measured start feet and CoM.

    Footholds lie on ``terrain`` (a :class:`~jaxsim.types.Terrain`, traceable: plans of many
    terrains of one layout share one compilation; :func:`foothold_heights`), or without it
    at the start feet's mean height."""
    m, rm = setup.model, setup.rmap
    feet = measured_feet(setup)
    ground = feet[:, 2].copy()
    kin = start_kinematics(setup)
    com = np.asarray(wbc.robot_com(m, rm, kin)[0], np.float64)
    sl = jnp.asarray(np.concatenate([feet[0, :2], [ground[0], feet[0, 3]]]), dtype)
    sr = jnp.asarray(np.concatenate([feet[1, :2], [ground[1], feet[1, 3]]]), dtype)
    fs = reference.footstep_plan(gait, sl, sr)
    if terrain is not None:
        fs = fs.replace(footholds=fs.footholds.at[:, 2].set(
            foothold_heights(terrain, fs.footholds[:, :2]).astype(fs.footholds.dtype)))
    ref = reference.walking_reference(gait, fs, REF_DT, num_samples=num_samples)
    topo = m.topo
    qa = np.asarray([topo.dof_qpos_index(d) for d in rm.joint_dofs])
    q0 = np.asarray(setup.state0.qpos, np.float64)[qa]
    nj = rm.num_joints
    parts = setup.parts
    arm = set(parts["arm_joints"])
    swing = set(parts["swing_arm_joints"])
    wj = np.full(nj, 0.02)
    for i, n in enumerate(rm.joint_names):
        if n in arm:
            wj[i] = 0.05 if (arm_compensation and n in swing) else 1.0
    pose = np.zeros(nj)
    wdir = np.zeros(nj)
    if wave_hand:
        for n, v in parts["wave_joints"].items():
            i = rm.joint_index(n)
            pose[i] = v - q0[i]
            wj[i] = 1.0
        wdir[rm.joint_index(parts["wave_joint"])] = 1.0
    f = lambda x: jnp.asarray(x, dtype)
    z6 = np.zeros(6)
    return WalkPlan(
        ref=ref, com_start=f(com), com_blend=f(1.0),
        com_offset=com_offset if com_offset is not None else constant_schedule(np.zeros(3),
                                                                                dtype),
        q_nominal=f(q0), joint_weight=f(wj), wave_pose=f(pose), wave_dir=f(wdir),
        wave_amp=f(0.35), wave_freq=f(1.0), wave_on=f(1.0 if wave_hand else 0.0),
        wave_t0=f(0.2), wave_rise=f(1.2), yaw_compensation=f(1.0 if arm_compensation else 0.0),
        torso=torso if torso is not None else constant_schedule(np.zeros(3), dtype),
        hand_pos=hand_pos if hand_pos is not None else constant_schedule(z6, dtype),
        hand_weight=hand_weight if hand_weight is not None else constant_schedule(
            np.zeros(2), dtype),
        hand_force=hand_force if hand_force is not None else constant_schedule(z6, dtype),
        hand_select=hand_select if hand_select is not None else constant_schedule(z6, dtype),
        q_offset=q_offset if q_offset is not None else constant_schedule(np.zeros(nj), dtype),
        hand_arm_mask=f(hand_arm_mask(setup)))


def standing_plan(setup: WalkSetup, like: WalkPlan) -> WalkPlan:
    """A plan with the shapes of ``like`` that holds the start pose: CoM at its measured
    position, both feet at their measured sole centres in contact, zero commanded velocity
    and acceleration everywhere (no height blend, no wave, no hand task)."""
    m, rm = setup.model, setup.rmap
    ref = like.ref
    T = ref.num_samples
    dt = ref.com.dtype
    kin = start_kinematics(setup)
    com = wbc.robot_com(m, rm, kin)[0].astype(dt)
    feet = jnp.asarray(measured_feet(setup), dt)
    rep = lambda x: jnp.broadcast_to(jnp.asarray(x, dt), (T,) + jnp.shape(x))
    zero = lambda n: jnp.zeros((T, n), dt)
    mid = 0.5 * (feet[0, :2] + feet[1, :2])
    ref = ref.replace(zmp=rep(mid), zmp_z=rep(0.5 * (feet[0, 2] + feet[1, 2])), com=rep(com),
                      com_vel=zero(3), com_acc=zero(3), zmp_cart=rep(com[:2]),
                      dcm=rep(com[:2]), left=rep(feet[0]), right=rep(feet[1]),
                      left_vel=zero(4), right_vel=zero(4), left_acc=zero(4),
                      right_acc=zero(4), contact=jnp.ones((T, 2), dt),
                      phase=jnp.zeros_like(ref.phase), cycle=jnp.zeros_like(ref.cycle))
    return like.replace(ref=ref, com_start=com, wave_on=jnp.zeros((), dt),
                        yaw_compensation=jnp.zeros((), dt),
                        hand_weight=constant_schedule(np.zeros(2), dt),
                        hand_select=constant_schedule(np.zeros(6), dt))


def default_gait(steps: int, **overrides) -> reference.GaitParams:
    """The walking gait of the built-in humanoid: 0.14 m steps, SS 0.7 s, DS 0.15 s, feet
    0.18 m apart (the hips' spacing), CoM 0.74 m above the support."""
    kw = {"step_length": 0.14, "step_width": 0.18, "ss_duration": 0.7, "ds_duration": 0.15,
          "com_height": 0.74, "swing_clearance": 0.05, "init_hold": 1.6, "final_hold": 1.0}
    kw.update(overrides)
    return reference.GaitParams(n_steps=int(steps), **kw)
