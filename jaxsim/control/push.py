"""Scenario (c) of the paper (Fig. 8): walk to a free box, bend over, touch its rear
face with the right hand and push it, let go and stand up.

The box is a free body added to the MJCF (:func:`jaxsim.control.robot_scene.add_box`)
ahead of where the walk ends; the plan (:func:`push_plan`) adds CoM-offset, torso, hand
and arm schedules to a plain walk's, and the hand's push axis switches to force control
while it pushes. :func:`run_push` runs it like a walk (:func:`jaxsim.control.run.
simulate_walk`) and adds the box's displacement and the hand's contact force to the
walk's metrics.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from jaxsim import settings
from jaxsim.control import closed_loop, reference
from jaxsim.control.metrics import push_metrics, summary_values, walk_run_arrays, walk_summary
from jaxsim.control.parts import builtin_dimensions
from jaxsim.control.plan import WalkPlan, make_plan, schedule
from jaxsim.control.robot_scene import (WalkSetup, add_box, free_box_qadr, make_setup,
                                        measured_feet, start_kinematics)
from jaxsim.control.run import load_params, simulate_walk, walk_gains, walk_gait, walk_record


@dataclasses.dataclass(frozen=True)
class PushParams:
    """Scenario (c) settings (plain numbers; SI).

    The robot walks ``steps`` steps (CoM ``com_height`` above the feet: straighter knees
    than the plain walk), then (times after the walk's last DS) crouches by
    ``crouch`` (m of CoM height) and pitches its torso forward to ``pitch`` (rad) over
    ``t_crouch``, brings the right hand to ``standoff`` behind the box's rear face at
    height ``hand_z`` by ``t_reach`` (rising to ``hand_z_end`` — still below the box's
    top — while pushing, which lengthens the reach), then switches the push axis (x) to force control with
    ``push_force`` (N on the box) and pushes for ``t_push`` while the hand's reference
    advances ``push_travel`` (m), the torso pitches to ``pitch_end`` and the CoM shifts
    forward by ``com_shift`` (keeping the ZMP centred against the push reaction); then it
    lets go, straightens up and stands for ``t_rest``. Box: ``box_size`` (m, cube edge),
    ``box_mass`` (kg), ``box_mu``, its rear face ``box_gap`` ahead of the toes, centred at
    ``box_y`` (m): beside the right leg's lane, so that the bent knees (which stick out
    ahead of the toes while walking) cannot touch it and the hand can meet it right at
    the toes; the right hand pushes at ``hand_y``."""

    steps: int = 4
    com_height: float = 0.77
    crouch: float = 0.15
    pitch: float = 1.0
    pitch_end: float = 1.2
    hand_z: float = 0.36
    hand_z_end: float = 0.39
    standoff: float = 0.05
    push_force: float = 35.0
    push_travel: float = 0.40
    com_shift: float = 0.08
    t_crouch: float = 1.5
    t_reach: float = 2.0
    t_contact: float = 0.8
    t_push: float = 4.5
    t_release: float = 1.0
    t_rest: float = 1.5
    box_size: float = 0.4
    box_mass: float = 5.0
    box_mu: float = 0.5
    box_gap: float = 0.0
    box_y: float = -0.37
    hand_y: float = -0.30


PUSH_LENGTHS = ("crouch", "hand_z", "hand_z_end", "standoff", "push_travel", "com_shift",
                "box_y", "hand_y", "box_size", "box_gap")
"""The :class:`PushParams` lengths (m) that :func:`sized_push` scales with the robot."""

PUSH_TIMES = ("t_crouch", "t_reach", "t_contact", "t_push", "t_release", "t_rest")
"""The :class:`PushParams` phase times (s) that :func:`sized_push` scales with the robot."""


def sized_push(pp: PushParams, dims) -> PushParams:
    """``pp`` (the built-in robot's push) sized to a robot of ``dims``
    (:class:`~jaxsim.control.parts.RobotDimensions`) like its gait
    (:func:`~jaxsim.control.parts.scaled_gait`): with ``s`` = leg length / the built-in
    one's, the CoM height from the robot's straight-leg CoM height less the built-in drop ×
    s, the lengths of :data:`PUSH_LENGTHS` × s (the box's size too: the hand pushes at the
    same fraction of its height), the phase times × √s, the push force and the box's mass ×
    the robot's mass ratio (the friction to overcome ∝ the robot's weight). Angles and μ
    stay; the built-in robot gets ``pp`` unchanged."""
    ref = builtin_dimensions()
    s = dims.leg_length / ref.leg_length
    kw = {n: getattr(pp, n) * s for n in PUSH_LENGTHS}
    kw.update({n: getattr(pp, n) * s ** 0.5 for n in PUSH_TIMES})
    kw.update(com_height=pp.com_height * s + (dims.com_straight - ref.com_straight * s),
              push_force=pp.push_force * dims.mass / ref.mass,
              box_mass=pp.box_mass * dims.mass / ref.mass)
    return dataclasses.replace(pp, **kw)


def push_setup(loaded, pp: PushParams, params=None, parts=None, gait=None):
    """Set-up with the free box added ahead of where the walk ends, and the gait (sized to
    the robot: :func:`~jaxsim.control.run.walk_gait`; ``pp`` already sized)."""
    params = load_params(params)
    base = make_setup(loaded, params, parts)
    gait = gait or walk_gait(pp.steps, {"controller": {
        "final_hold": push_hold(pp), "com_height": pp.com_height,
        **(params.get("controller") or {})}}, base.dims)
    feet = measured_feet(base)
    x_end = float(feet[:, 0].mean()) + int(gait.n_steps) * float(gait.step_length)
    toes = x_end + 0.5 * float(np.ptp(np.asarray(base.rmap.sole_points)[0, :, 0]))
    centre = (toes + pp.box_gap + pp.box_size / 2, pp.box_y, pp.box_size / 2)
    setup = make_setup(add_box(loaded, centre, pp.box_size, pp.box_mass, pp.box_mu), params,
                       parts, box_body_name="box")
    return setup, gait, x_end, toes + pp.box_gap


def push_hold(pp: PushParams) -> float:
    """Standing time after the walk that the push phases need, s."""
    return (pp.t_crouch + pp.t_reach + pp.t_contact + pp.t_push + pp.t_release + 1.5
            + pp.t_rest)


def push_plan(setup: WalkSetup, gait: reference.GaitParams, pp: PushParams, face_x: float,
              dtype=jnp.float32) -> WalkPlan:
    """The :class:`~jaxsim.control.plan.WalkPlan` of scenario (c): walk, crouch and lean, reach, push, let go,
    stand up (see :class:`PushParams`). Right hand (index 1)."""
    rm = setup.rmap
    S = reference.num_swings(gait)
    tw = float(gait.init_hold) + S * (float(gait.ss_duration) + float(gait.ds_duration)) + float(
        gait.ds_duration)
    walked = int(gait.n_steps) * float(gait.step_length)
    kin = start_kinematics(setup)
    hb = rm.hand_bodies[1]
    h_start = np.asarray(kin.body_pos[hb] + kin.body_rot[hb] @ rm.hand_point[1], np.float64)
    h0 = h_start + np.array([walked, 0.0, 0.0])  # the hanging hand after the walk (estimate)
    r_hand = float(np.asarray(setup.scene.points.radius)[
        closed_loop.hand_point_indices(setup.scene.points, rm)[1][0]]) if closed_loop.hand_point_indices(
            setup.scene.points, rm)[1] else 0.0
    y_h = float(pp.hand_y)
    contact_x = face_x - r_hand
    pre = np.array([contact_x - pp.standoff, y_h, pp.hand_z])
    t1 = tw + pp.t_crouch
    t2 = tw + pp.t_reach
    t3 = t2 + pp.t_contact
    t4 = t3 + pp.t_push
    t5 = t4 + pp.t_release
    t6 = t5 + 1.5
    end = pre + np.array([pp.standoff + pp.push_travel, 0.0, pp.hand_z_end - pp.hand_z])
    back = end - np.array([0.12, 0.0, 0.0])
    z3 = np.zeros(3)
    cx0 = -0.04
    com_offset = schedule([tw, t1, t3, t4, t5, t6],
                          [z3, [cx0, 0, -pp.crouch], [cx0, 0, -pp.crouch],
                           [cx0 + pp.com_shift, 0, -pp.crouch], [cx0, 0, -pp.crouch], z3],
                          dtype)
    torso = schedule([tw, t1, t3, t4, t5, t6],
                     [z3, [0, pp.pitch, 0], [0, pp.pitch, 0], [0, pp.pitch_end, 0],
                      [0, pp.pitch, 0], z3], dtype)
    pad = np.zeros(3)
    hand_pos = schedule([tw, tw + 0.5, t2, t3, t4, t5, t6],
                        [np.r_[pad, h0], np.r_[pad, h0], np.r_[pad, pre], np.r_[pad, pre],
                         np.r_[pad, end], np.r_[pad, back], np.r_[pad, h0]], dtype)
    hand_weight = schedule([tw + 0.5, tw + 1.5, t5, t6], [[0, 0], [0, 1], [0, 1], [0, 0]],
                           dtype)
    fd = np.r_[pad, pp.push_force, 0.0, 0.0]
    sx = np.r_[pad, 1.0, 0.0, 0.0]
    hand_force = schedule([t2, t2 + 0.3, t4, t4 + 0.3], [np.zeros(6), fd, fd, np.zeros(6)],
                          dtype)
    # x stays force-controlled (zero force, reference velocity backwards) until the hand
    # has let go and handed back to the arm's joint task: a position target on x after
    # the push would drag the hand (and the box) to wherever the plan guessed it to be
    hand_select = schedule([t2, t2 + 0.3, t6 - 0.3, t6], [np.zeros(6), sx, sx, np.zeros(6)],
                           dtype)
    # the free arm (left) moves out and back, away from the box
    nj = rm.num_joints
    qo = np.zeros(nj)
    for n, v in (("l_shoulder_roll", 0.35), ("l_shoulder_pitch", 0.3)):
        if n in rm.joint_names:
            qo[rm.joint_index(n)] = v
    q_offset = schedule([tw, t1, t5, t6], [np.zeros(nj), qo, qo, np.zeros(nj)], dtype)
    return make_plan(setup, gait, com_offset=com_offset, torso=torso, hand_pos=hand_pos,
                     hand_weight=hand_weight, hand_force=hand_force, hand_select=hand_select,
                     q_offset=q_offset, dtype=dtype)


_push_summary = jax.jit(push_metrics, static_argnums=(3,))


def run_push(loaded, params=None, progress: bool = True, push: PushParams | None = None,
             parts: dict | None = None):
    """Scenario (c): walk ``push.steps`` steps to a free box (5 kg, 0.4 m cube, μ 0.5),
    touch its rear face with the right hand and push it (force control along the walking
    direction, impedance on the other axes), let go and stand up.

    ``push`` (default :class:`PushParams`, the built-in robot's) is sized to the robot
    (:func:`sized_push`). Returns ``(arrays, summary)``; the summary adds
    :func:`~jaxsim.control.metrics.push_metrics`' ``box_displacement``,
    ``peak_hand_force``, ``mean_push_force`` and ``hand_contact_time`` to
    :func:`~jaxsim.control.metrics.walk_summary`'s keys, and the box's ``box_mass``,
    ``box_size`` and ``box_mu``. In the fall
    check the pushing hand touching the box does not count (only near-horizontal contact
    surfaces are "ground")."""
    pp = push or PushParams()
    # sized to the robot (the built-in one keeps pp): sized_push
    pp_setup = make_setup(loaded, load_params(params), parts)
    if pp_setup.dims is not None:
        pp = sized_push(pp, pp_setup.dims)
    setup, gait, _, face_x = push_setup(loaded, pp, params, parts)
    gains = walk_gains(params, dims=setup.dims)
    plan = push_plan(setup, gait, pp, face_x)
    duration = float(reference.walk_duration(gait))
    logs, health, timing = simulate_walk(setup, gains, plan, duration, progress=progress,
                                         desc="push")
    arrays = walk_run_arrays(setup, plan, logs, health)
    arrays[settings.RECORD_KEY] = settings.record_json(walk_record(setup, load_params(params),
                                                                   "push"))
    summary = walk_summary(setup, plan, gait, logs, arrays, timing, False)
    summary.update(summary_values(_push_summary(
        {"hand_force": jnp.asarray(logs["hand_force"])}, jnp.asarray(logs["qpos"]),
        setup.state0.qpos, free_box_qadr(setup.model, setup.box_body))))
    summary.update(scenario="push", box_mass=pp.box_mass, box_size=pp.box_size,
                   box_mu=pp.box_mu)
    return arrays, summary
