"""A humanoid's parts, size and standing start, found from its model (no names needed).

The walking layer needs to know which bodies are the feet and hands, where the soles are,
which joints are the arms' and which of them swing or wave
(:data:`jaxsim.control.robot_scene.DEFAULT_PARTS`, by name for the built-in humanoid).
:func:`find_parts` reads them from the kinematic tree and the contact geometry of any
floating-base humanoid at its reference pose (the first keyframe, else ``qpos0``); names
only break ties. :func:`read_parts_file` takes them from a TOML file instead.
:func:`robot_dimensions` measures the robot (leg length, foot size, hip spacing, mass,
CoM height) and :func:`scaled_gait` / :func:`scaled_gains` size the built-in robot's gait
and controller gains to it; :func:`standing_pose` finds a start pose that stands.

Frames: world z up (gravity −z); the *base frame* is the floating base's body frame
(x forward, y left for a humanoid built the usual way); "left" is the +y side of the base
frame. Lengths m, angles rad, masses kg.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import tomllib

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from jaxsim import kinematics
from jaxsim.control import reference
from jaxsim.errors import InputError
from jaxsim.load import keyframe_qpos

FOOT_LEVEL_TOL = 0.05
"""Both feet's lowest contact points lie within this height (m) of each other at the
reference pose (a humanoid stands on two feet)."""

SOLE_TOL = 0.003
"""A foot's sole points: its corner contact points (else its sphere bottoms) within this
height (m) of its lowest."""

SOLE_MIN_WIDTH = 0.001
"""The sole points' RMS spread (m) across their narrowest ground direction must reach
this: points on a line (one capsule's two ends) span no support area."""

AXIS_TOL = 0.9
"""A joint is a pitch (roll) joint when its world axis has |cos| ≥ this with world y (x)."""

OBLIQUE_AXIS_TOL = 0.5
"""An arm without a hinge along world y (x) takes the hinge most along it as its shoulder
pitch (roll) or elbow when |cos| ≥ this (shoulders with oblique axes)."""

MIN_LEG_JOINTS = 6
"""Hinges a leg needs from the base to the foot (3 hip, knee, 2 ankle)."""

PART_KEYS = ("feet", "hands", "sole_prefixes", "sole_points", "wave_joints", "wave_joint",
             "arm_joints", "swing_arm_joints")
"""The keys of a parts dict (:data:`~jaxsim.control.robot_scene.DEFAULT_PARTS` and
``sole_points``: (2, C, 3) sole corner points in each foot's frame, m)."""

# the built-in humanoid's wave pose (rad), as rotations about world axes of the right arm
WAVE_PITCH, WAVE_ROLL, WAVE_ELBOW = -2.7, -0.4, -0.4


@dataclasses.dataclass(frozen=True)
class FoundParts:
    """What :func:`find_parts` found.

    ``parts``: a dict in the shape of :data:`~jaxsim.control.robot_scene.DEFAULT_PARTS`
    (plus ``sole_points`` (2, C, 3), foot frames, m); ``rules``: ``{part: the rule that
    picked it}`` (one line each, for ``jaxsim walk --show-parts``); ``leg_joints``: the hinge
    joint names of each leg chain from the base to the foot ([left, right]); ``hip_joints``
    ([left, right]): the first joint of each leg."""

    parts: dict
    rules: dict
    leg_joints: tuple
    hip_joints: tuple


def _world_frames(mjm, qpos):
    """MuJoCo body positions (nbody, 3) and rotations (nbody, 3, 3), world frame, at ``qpos``."""
    d = mujoco.MjData(mjm)
    d.qpos[:] = qpos
    mujoco.mj_kinematics(mjm, d)
    return d.xpos.copy(), d.xmat.reshape(-1, 3, 3).copy(), d.xanchor.copy(), d.xaxis.copy()


def _path_to(mjm, body: int) -> list[int]:
    """Bodies from the base's child down to ``body`` (the base, body 1, left out)."""
    path = []
    b = body
    while b > 1:
        path.append(b)
        b = int(mjm.body_parentid[b])
    if b != 1:
        return []
    return path[::-1]


def _hinges_on(mjm, bodies) -> list[int]:
    return [j for b in bodies for j in range(mjm.njnt)
            if mjm.jnt_bodyid[j] == b and mjm.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE]


def _name(mjm, obj, i) -> str:
    return mujoco.mj_id2name(mjm, obj, i) or f"#{i}"


def _side(y: float, name: str) -> int:
    """+1 left, −1 right: the sign of the base-frame y; a name breaks a tie at y ≈ 0."""
    if abs(y) > 1e-6:
        return 1 if y > 0 else -1
    n = name.lower()
    return 1 if ("left" in n or n.startswith("l_") or n.endswith("_l")) else -1


def find_parts(mjm, points, qpos=None) -> FoundParts:
    """The walking parts of a floating-base humanoid from its tree and contact geometry.

    ``mjm``: compiled ``mujoco.MjModel``; ``points``: its
    :class:`~jaxsim.types.ContactPoints` (body-frame centres and radii); ``qpos``: the pose
    to read it at (default :func:`jaxsim.load.keyframe_qpos`). Rules, in the world frame at
    that pose:

    * torso: the floating base (body 1, a free joint);
    * feet: the body carrying the lowest contact point of the robot, and the lowest body on
      the other side of the base's x–z plane (left = +y in the base frame); their lowest
      points within :data:`FOOT_LEVEL_TOL` of each other;
    * sole points: each foot's corner points (radius 0: sites, box corners, mesh hull
      vertices) within :data:`SOLE_TOL` of its lowest; a foot with none (spheres and
      capsules only) gets its spheres' and capsule ends' bottoms (centre − r along world
      down at that pose, in the foot frame) within :data:`SOLE_TOL` of its lowest; ≥ 3, as
      many on both feet, spread ≥ :data:`SOLE_MIN_WIDTH` across (not on a line);
    * legs: the hinges from the base to each foot, less those on bodies both legs hang from
      (a waist: held by the joint task like the arms); ≥ :data:`MIN_LEG_JOINTS`, each
      driven by an actuator;
    * hands: the leaf bodies off the legs farthest to the left and to the right (base y);
    * arm joints: every actuated hinge off the legs (arms, neck, waist: held by the joint
      task); shoulder pitch / roll: the first hinge of each arm chain whose world axis is
      along y / x (|cos| ≥ :data:`AXIS_TOL`; without one, the hinge most along it when
      |cos| ≥ :data:`OBLIQUE_AXIS_TOL`), elbow: the next y hinge after the shoulder pitch
      (likewise); they swing (yaw compensation) and the right arm waves (the built-in pose
      −2.7 / −0.4 / −0.4 rad about world y / x / y, signed by the joint axes, clipped to
      the ranges).

    ``InputError`` names the first thing missing (no free base, not two feet, no
    actuators, a short or unactuated leg, no flat sole, no arms)."""
    if mjm.njnt == 0 or mjm.jnt_type[0] != mujoco.mjtJoint.mjJNT_FREE or mjm.jnt_bodyid[0] != 1:
        raise InputError("cannot walk: the model has no floating base (a free joint on its "
                         "first body)")
    qpos = keyframe_qpos(mjm) if qpos is None else np.asarray(qpos, np.float64)
    xpos, xmat, xanchor, xaxis = _world_frames(mjm, qpos)
    R0, p0 = xmat[1], xpos[1]
    body = np.asarray(points.body)
    robot = {b for b in range(2, mjm.nbody) if _path_to(mjm, b)}
    if points.num == 0:
        raise InputError("cannot walk: the robot has no contact points (no collision geoms "
                         "or contact sites)")
    local = np.asarray(points.pos, np.float64)
    world = xpos[body] + np.einsum("kij,kj->ki", xmat[body], local)
    low = world[:, 2] - np.asarray(points.radius, np.float64)
    side_y = (world - p0) @ R0[:, 1]

    def lowest_of(b):
        idx = [k for k in range(points.num) if body[k] == b]
        return min(low[k] for k in idx)

    cand = sorted({int(b) for b in body if int(b) in robot}, key=lowest_of)
    if not cand:
        raise InputError("cannot walk: no contact points on the robot's limbs")
    first = cand[0]
    k_first = min((k for k in range(points.num) if body[k] == first), key=lambda k: low[k])
    s_first = _side(side_y[k_first], _name(mjm, mujoco.mjtObj.mjOBJ_BODY, first))
    other = None
    for b in cand[1:]:
        ks = [k for k in range(points.num) if body[k] == b]
        k = min(ks, key=lambda k: low[k])
        on_path = first in _path_to(mjm, b) or b in _path_to(mjm, first)
        if not on_path and _side(side_y[k], _name(mjm, mujoco.mjtObj.mjOBJ_BODY, b)) != s_first:
            other = b
            break
    if other is None or lowest_of(other) - lowest_of(first) > FOOT_LEVEL_TOL:
        raise InputError("cannot walk: no two feet (the lowest contact points of the robot "
                         f"are not on two bodies left and right within {FOOT_LEVEL_TOL} m "
                         "of each other)")
    feet = (first, other) if s_first > 0 else (other, first)
    bname = lambda b: _name(mjm, mujoco.mjtObj.mjOBJ_BODY, b)
    jname = lambda j: _name(mjm, mujoco.mjtObj.mjOBJ_JOINT, j)
    actuated = {int(mjm.actuator_trnid[a, 0]) for a in range(mjm.nu)
                if mjm.actuator_trntype[a] == mujoco.mjtTrn.mjTRN_JOINT}
    if mjm.nu == 0:
        raise InputError("cannot walk: the model has no actuators (a URDF describes none: "
                         "add <motor> actuators on its joints in an MJCF)")
    legs, leg_bodies = [], set()
    paths = [_path_to(mjm, f) for f in feet]
    waist = set(paths[0]) & set(paths[1])  # bodies both legs hang from (a waist, a pelvis)
    for f, path in zip(feet, paths):
        path = [b for b in path if b not in waist]
        hinges = _hinges_on(mjm, path)
        if len(hinges) < MIN_LEG_JOINTS:
            raise InputError(f"cannot walk: the leg to foot {bname(f)!r} has {len(hinges)} "
                             f"hinge joint(s), fewer than {MIN_LEG_JOINTS}")
        bare = [jname(j) for j in hinges if j not in actuated]
        if bare:
            raise InputError(f"cannot walk: leg joint {bare[0]!r} (to foot {bname(f)!r}) has "
                             "no actuator")
        legs.append(hinges)
        leg_bodies |= {b for b in robot if path[0] in _path_to(mjm, b) + [b]}
    sole_pts, sole_local, rounded = [], [], False
    for f in feet:
        on_foot = [k for k in range(points.num) if body[k] == f]
        ks = [k for k in on_foot if points.radius[k] == 0]
        if not ks:  # spheres and capsule ends only: their bottoms (centre - r down) touch
            ks, rounded = on_foot, True
        zmin = min(low[k] for k in ks)
        ks = [k for k in ks if low[k] <= zmin + SOLE_TOL]
        down = xmat[f].T @ np.array([0.0, 0.0, -1.0])  # world down in the foot frame
        sole_local.append(local[ks] + np.asarray(points.radius, np.float64)[ks, None] * down)
        sole_pts.append(ks)
    what = "sphere bottoms" if rounded else "corner points"
    if min(map(len, sole_pts)) < 3 or len(sole_pts[0]) != len(sole_pts[1]):
        raise InputError(f"cannot walk: the soles need >= 3 {what} each, as many on "
                         f"both feet (found {len(sole_pts[0])} and {len(sole_pts[1])})")
    for f, ks in zip(feet, sole_pts):
        xy = world[ks, :2] - world[ks, :2].mean(0)
        width = float(np.linalg.svd(xy, compute_uv=False)[-1]) / math.sqrt(len(ks))
        if width < SOLE_MIN_WIDTH:
            raise InputError(f"cannot walk: the sole {what} of foot {bname(f)!r} lie on a "
                             f"line (spread {width * 1e3:.1f} mm across, needs "
                             f"{SOLE_MIN_WIDTH * 1e3:g} mm): no support area")
    upper = [b for b in robot if b not in leg_bodies]
    leaves = [b for b in upper if not any(mjm.body_parentid[c] == b for c in upper)]
    y_of = lambda b: float((xpos[b] - p0) @ R0[:, 1])
    if len(leaves) < 2 or max(map(y_of, leaves)) <= 0 or min(map(y_of, leaves)) >= 0:
        raise InputError("cannot walk: no two arms (leaf bodies off the legs, left and right "
                         "of the base)")
    hands = (max(leaves, key=y_of), min(leaves, key=y_of))
    arm_paths = [_hinges_on(mjm, _path_to(mjm, h)) for h in hands]
    shared = set(arm_paths[0]) & set(arm_paths[1])
    arm_paths = [[j for j in p if j not in shared] for p in arm_paths]
    leg_j = {j for leg in legs for j in leg}
    upper_j = [j for j in range(1, mjm.njnt)
               if j not in leg_j and j in actuated and int(mjm.jnt_type[j]) in (
                   int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE))]

    def along(j, axis):
        return float(xaxis[j] @ np.eye(3)[axis])

    def most_along(joints, axis):
        """The first joint along ``axis`` (|cos| ≥ AXIS_TOL), else the one most along it
        when |cos| ≥ OBLIQUE_AXIS_TOL (shoulders with oblique axes), else None."""
        first = next((j for j in joints if abs(along(j, axis)) >= AXIS_TOL), None)
        if first is not None or not joints:
            return first
        best = max(joints, key=lambda j: abs(along(j, axis)))
        return best if abs(along(best, axis)) >= OBLIQUE_AXIS_TOL else None

    arm_roles = []
    for path in arm_paths:
        pitch = most_along(path, 1)
        roll = most_along([j for j in path if j != pitch], 0)
        elbow = None
        if pitch is not None:
            elbow = most_along([j for j in path[path.index(pitch) + 1:] if j != roll], 1)
        arm_roles.append((pitch, roll, elbow))
    for h, path, roles in zip(hands, arm_paths, arm_roles):
        if roles[0] is None or roles[1] is None:
            axes = ", ".join(f"{jname(j)} ({', '.join(f'{c:.2f}' for c in xaxis[j])})"
                             for j in path) or "none"
            raise InputError(f"cannot walk: the arm to {bname(h)!r} has no shoulder pitch "
                             f"(world y) or roll (world x) joint (|cos| >= "
                             f"{OBLIQUE_AXIS_TOL:g}); its hinges' world axes: {axes}")
    rng = np.asarray(mjm.jnt_range, np.float64)

    def wave_value(j, angle, axis):
        v = angle * math.copysign(1.0, along(j, axis))
        return float(np.clip(v, rng[j, 0], rng[j, 1])) if mjm.jnt_limited[j] else v

    rp, rr, re = arm_roles[1]
    wave = {jname(rp): wave_value(rp, WAVE_PITCH, 1), jname(rr): wave_value(rr, WAVE_ROLL, 0)}
    if re is not None:
        wave[jname(re)] = wave_value(re, WAVE_ELBOW, 1)
    swing = tuple(jname(r[0]) for r in arm_roles) + tuple(
        jname(r[2]) for r in arm_roles if r[2] is not None)
    soles = np.stack(sole_local)
    parts = {
        "feet": tuple(map(bname, feet)), "hands": tuple(map(bname, hands)),
        "sole_prefixes": None, "sole_points": soles, "wave_joints": wave,
        "wave_joint": jname(rr), "arm_joints": tuple(map(jname, upper_j)),
        "swing_arm_joints": swing,
    }
    names = lambda ks: ", ".join(points.names[k] for k in ks)
    rules = {
        "torso": f"{bname(1)}: the floating base (free joint {jname(0)!r})",
        "feet": f"{bname(feet[0])} / {bname(feet[1])}: the lowest contact geometry left / "
                "right of the base",
        "soles": f"{len(sole_pts[0])} {what} per foot within {SOLE_TOL * 1e3:g} mm of "
                 f"the foot's lowest: [{names(sole_pts[0])}] / [{names(sole_pts[1])}]"
                 + (" (no corner points on the feet: each sphere's or capsule end's lowest "
                    "point, centre - radius along world down)" if rounded else ""),
        "legs": f"[{', '.join(map(jname, legs[0]))}] / [{', '.join(map(jname, legs[1]))}]: "
                "the actuated hinges from the base to each foot",
        "hands": f"{bname(hands[0])} / {bname(hands[1])}: the leaf bodies off the legs "
                 "farthest left / right",
        "arm_joints": f"[{', '.join(parts['arm_joints'])}]: every actuated joint off the legs",
        "swing_arm_joints": f"[{', '.join(swing)}]: shoulder pitch (axis along world y) and "
                            "the elbow (next y axis) of each arm",
        "wave": f"{', '.join(f'{k}={v:.2f}' for k, v in wave.items())} rad, waving "
                f"{jname(rr)} (right shoulder roll: axis along world x)",
    }
    return FoundParts(parts, rules, tuple(tuple(map(jname, leg)) for leg in legs),
                      (jname(legs[0][0]), jname(legs[1][0])))


def has_parts(mjm, parts: dict, points=None) -> bool:
    """Whether every body and joint named by ``parts`` exists in ``mjm`` and, given the
    model's contact ``points`` and ``parts["sole_prefixes"]``, each foot carries points
    named with its prefix (a model that shares the names but not the sole sites, such as
    iCub's ``l_foot``, has its parts found instead)."""
    bodies = {_name(mjm, mujoco.mjtObj.mjOBJ_BODY, b) for b in range(mjm.nbody)}
    joints = {_name(mjm, mujoco.mjtObj.mjOBJ_JOINT, j) for j in range(mjm.njnt)}
    named_j = set(parts["arm_joints"]) | set(parts["swing_arm_joints"]) | set(
        parts["wave_joints"]) | {parts["wave_joint"]}
    if not (set(parts["feet"]) | set(parts["hands"]) <= bodies and named_j <= joints):
        return False
    if points is None or parts.get("sole_prefixes") is None:
        return True
    return all(any(points.names[k].startswith(pre) and points.body[k] == mujoco.mj_name2id(
        mjm, mujoco.mjtObj.mjOBJ_BODY, foot) for k in range(points.num))
        for foot, pre in zip(parts["feet"], parts["sole_prefixes"]))


def read_parts_file(path, mjm) -> dict:
    """The parts named in TOML file ``path``: keys of :data:`PART_KEYS` (``feet``,
    ``hands``: two body names [left, right]; ``sole_prefixes``: two contact-point name
    prefixes; ``wave_joints``: a table joint = angle (rad); ``wave_joint``; ``arm_joints``,
    ``swing_arm_joints``: joint names). ``InputError`` for an unreadable file, an unknown
    key, a name the model lacks, or a malformed value."""
    try:
        with open(path, "rb") as fh:
            raw = tomllib.load(fh)
    except (OSError, tomllib.TOMLDecodeError) as e:
        raise InputError(f"parts file {path}: {e}") from None
    bad = [k for k in raw if k not in PART_KEYS or k == "sole_points"]
    if bad:
        raise InputError(f"parts file {path}: unknown key(s) {', '.join(map(repr, bad))} "
                         f"(known: {', '.join(k for k in PART_KEYS if k != 'sole_points')})")
    bodies = {_name(mjm, mujoco.mjtObj.mjOBJ_BODY, b) for b in range(mjm.nbody)}
    joints = {_name(mjm, mujoco.mjtObj.mjOBJ_JOINT, j) for j in range(mjm.njnt)}
    out = {}
    for k, v in raw.items():
        if k in ("feet", "hands", "sole_prefixes"):
            if not (isinstance(v, list) and len(v) == 2 and all(isinstance(s, str) for s in v)):
                raise InputError(f"parts file {path}: {k} must be two names [left, right]")
            if k != "sole_prefixes":
                missing = [s for s in v if s not in bodies]
                if missing:
                    raise InputError(f"parts file {path}: {k}: the model has no body "
                                     f"{missing[0]!r}")
            out[k] = tuple(v)
        elif k == "wave_joints":
            if not (isinstance(v, dict) and all(isinstance(x, (int, float)) for x in v.values())):
                raise InputError(f"parts file {path}: wave_joints must be a table joint = rad")
            names = list(v)
            out[k] = {n: float(x) for n, x in v.items()}
        else:
            names = [v] if k == "wave_joint" else v
            if not (isinstance(names, list) and all(isinstance(s, str) for s in names)):
                raise InputError(f"parts file {path}: {k} must be joint name(s)")
            out[k] = v if k == "wave_joint" else tuple(v)
        if k in ("wave_joints", "wave_joint", "arm_joints", "swing_arm_joints"):
            missing = [s for s in names if s not in joints]
            if missing:
                raise InputError(f"parts file {path}: {k}: the model has no joint "
                                 f"{missing[0]!r}")
    return out


# --------------------------------------------------------------------------------------
# The robot's size, and the gait and gains sized to it
# --------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class RobotDimensions:
    """A humanoid's size at its reference pose with all joints at zero (legs straight).

    ``leg_length``: height of the hip joints (first leg joints) above the soles, mean of
    both legs (m); ``hip_spacing``: lateral distance of the hip joints (m);
    ``foot_length``, ``foot_width``: extent of the sole points in the foot frame (m);
    ``com_straight``: CoM height above the soles (m); ``mass``: the robot's mass (kg)."""

    leg_length: float
    hip_spacing: float
    foot_length: float
    foot_width: float
    com_straight: float
    mass: float


def robot_dimensions(mjm, found: FoundParts) -> RobotDimensions:
    """Measure the robot of ``mjm`` (parts ``found``) with its joints at zero and the base
    upright (the base frame = world), relative to the base."""
    q = np.array(mjm.qpos0, np.float64)
    q[3:7] = (1.0, 0.0, 0.0, 0.0)
    d = mujoco.MjData(mjm)
    d.qpos[:] = q
    mujoco.mj_kinematics(mjm, d)
    mujoco.mj_comPos(mjm, d)
    jid = lambda n: mujoco.mj_name2id(mjm, mujoco.mjtObj.mjOBJ_JOINT, n)
    bid = lambda n: mujoco.mj_name2id(mjm, mujoco.mjtObj.mjOBJ_BODY, n)
    hips = np.stack([d.xanchor[jid(n)] for n in found.hip_joints])
    soles = found.parts["sole_points"]
    sole_w = [d.xpos[bid(f)][:, None] + d.xmat[bid(f)].reshape(3, 3) @ soles[i].T
              for i, f in enumerate(found.parts["feet"])]
    sole_z = float(np.mean([s[2].mean() for s in sole_w]))
    return RobotDimensions(
        leg_length=float(hips[:, 2].mean()) - sole_z,
        hip_spacing=float(abs(hips[0, 1] - hips[1, 1])),
        foot_length=float(np.ptp(soles[0][:, 0])), foot_width=float(np.ptp(soles[0][:, 1])),
        com_straight=float(d.subtree_com[1, 2]) - sole_z,
        mass=float(mjm.body_subtreemass[1]))


@functools.lru_cache(maxsize=1)
def builtin_dimensions() -> RobotDimensions:
    """:func:`robot_dimensions` of the built-in humanoid (the scale 1 of
    :func:`scaled_gait` / :func:`scaled_gains`), measured the same way."""
    from jaxsim.contact import contact_points_from_mjmodel
    from jaxsim.load import load_mjmodel

    mjm = load_mjmodel("humanoid").mjmodel
    return robot_dimensions(mjm, find_parts(mjm, contact_points_from_mjmodel(mjm)))


BUILTIN_GAIT = {"step_length": 0.14, "step_width": 0.18, "ss_duration": 0.7,
                "ds_duration": 0.15, "com_height": 0.74, "swing_clearance": 0.05,
                "init_hold": 1.6, "final_hold": 1.0}
"""The built-in humanoid's gait (:func:`jaxsim.control.plan.default_gait`)."""


def scaled_gait(dims: RobotDimensions, steps: int, **overrides) -> reference.GaitParams:
    """The built-in gait (:data:`BUILTIN_GAIT`) sized to a robot of ``dims``.

    With ``s = leg_length / built-in leg_length``: step length and swing clearance × s,
    step width × the hip-spacing ratio, the CoM height = the robot's straight-leg CoM height
    less the built-in robot's knee-bend drop × s, and every duration × √s (Froude scaling:
    the pendulum time √(l/g) and a step ∝ l keep v²/(g l)). The built-in robot gets exactly
    :data:`BUILTIN_GAIT`. ``overrides`` (a parameter file's gait values) win."""
    ref = builtin_dimensions()
    s = dims.leg_length / ref.leg_length
    ts = math.sqrt(s)
    g = BUILTIN_GAIT
    kw = {"step_length": g["step_length"] * s,
          "step_width": g["step_width"] * (dims.hip_spacing / ref.hip_spacing),
          "ss_duration": g["ss_duration"] * ts, "ds_duration": g["ds_duration"] * ts,
          "com_height": g["com_height"] * s + (dims.com_straight - ref.com_straight * s),
          "swing_clearance": g["swing_clearance"] * s,
          "init_hold": g["init_hold"] * ts, "final_hold": g["final_hold"] * ts}
    kw.update(overrides)
    return reference.GaitParams(n_steps=int(steps), **kw)


GAIN_SCALING = {
    "stiffness": ("com_kp", "swing_kp", "swing_kp_rot", "stance_kp", "stance_kp_rot",
                  "torso_kp", "joint_kp", "hand_kp"),
    "damping": ("com_kd", "swing_kd", "swing_kd_rot", "stance_kd", "stance_kd_rot",
                "torso_kd", "joint_kd", "hand_kd", "momentum_kd"),
}
"""Gains by unit: stiffness 1/s² (× 1/s), damping 1/s (× 1/√s) — see :func:`scaled_gains`."""


def scaled_gains(gains, dims: RobotDimensions):
    """The controller's gains (a :class:`~jaxsim.control.wbc.WBCGains`) sized to a robot of
    ``dims`` by dynamic similarity with the built-in one.

    The gains are acceleration gains: a stiffness (1/s²) times an error (m or rad) is an
    acceleration, so the mass and inertias cancel out of them (the QP turns accelerations
    into torques through the robot's own mass matrix); what changes is the time scale
    √(l/g). With ``s = leg_length / built-in leg_length`` and ``m = mass / built-in mass``:
    stiffnesses × 1/s, dampings × 1/√s, the limit horizon × √s, the joint-acceleration
    regularisation ``r_qacc`` × s² (joint accelerations ∝ 1/s), the force regularisations
    ``r_force``, ``r_beta`` × 1/m² (forces ∝ m g) and the hand admittance ``hand_kf`` × 1/m
    (m/s² per N). Weights of acceleration tasks, ``mu``, ``dcm_k``, ``zmp_k`` and the limit
    margin are dimensionless and stay. The built-in robot's gains come back unchanged."""
    ref = builtin_dimensions()
    s = dims.leg_length / ref.leg_length
    m = dims.mass / ref.mass
    kw = {n: getattr(gains, n) / s for n in GAIN_SCALING["stiffness"]}
    kw.update({n: getattr(gains, n) / math.sqrt(s) for n in GAIN_SCALING["damping"]})
    kw.update(limit_horizon=gains.limit_horizon * math.sqrt(s), r_qacc=gains.r_qacc * s ** 2,
              r_force=gains.r_force / m ** 2, r_beta=gains.r_beta / m ** 2,
              hand_kf=gains.hand_kf / m)
    return gains.replace(**kw)


# --------------------------------------------------------------------------------------
# A standing start
# --------------------------------------------------------------------------------------

STAND_HEIGHT_TOL = 0.005
"""A sole point stands on the floor when it is within this height (m) of the terrain."""

STAND_MARGIN = 0.01
"""The CoM's ground projection must lie this far (m) inside the support polygon."""


def support_margin(xy: np.ndarray, polygon_pts: np.ndarray) -> float:
    """Signed distance (m) of the point ``xy`` (2,) inside the convex hull of
    ``polygon_pts`` (N, 2): > 0 inside, < 0 outside (the least distance to a hull edge)."""
    from scipy.spatial import ConvexHull

    hull = ConvexHull(polygon_pts)
    # hull.equations: n·x + c <= 0 inside, n unit
    return float(-np.max(hull.equations[:, :2] @ xy + hull.equations[:, 2]))


def standing_check(sole_world: np.ndarray, ground_z: np.ndarray, com: np.ndarray):
    """Whether a pose stands: ``(ok, reason)``. ``sole_world`` (2, C, 3) sole points,
    ``ground_z`` (2, C) the terrain height under them, ``com`` (3,) the CoM (world, m). Both
    soles within :data:`STAND_HEIGHT_TOL` of the ground at every point, and the CoM's
    ground projection :data:`STAND_MARGIN` inside the support polygon (the hull of the
    sole points)."""
    gap = np.abs(sole_world[..., 2] - ground_z)
    if np.max(gap) > STAND_HEIGHT_TOL:
        return False, (f"a sole point is {np.max(gap) * 1e3:.1f} mm off the ground "
                       f"(tolerance {STAND_HEIGHT_TOL * 1e3:g} mm)")
    margin = support_margin(com[:2], sole_world.reshape(-1, 3)[:, :2])
    if margin < STAND_MARGIN:
        return False, (f"the CoM's ground projection is {margin * 1e3:.1f} mm inside the "
                       f"support polygon (needs {STAND_MARGIN * 1e3:g} mm)")
    return True, "stands"


world_kinematics = jax.jit(kinematics.forward_kinematics)
"""Forward kinematics (world frame, :func:`jaxsim.kinematics.forward_kinematics`) as one
compiled program per model structure."""


def _sole_world_fn(model, foot_bodies, sole_points, robot_bodies):
    fb = np.asarray(foot_bodies)
    sp = jnp.asarray(sole_points)
    rb = np.asarray(robot_bodies)

    def f(qpos):
        kin = kinematics.forward_kinematics(model, qpos)
        pts = kin.body_pos[fb][:, None, :] + jnp.einsum("fij,fcj->fci", kin.body_rot[fb], sp)
        m = model.body_mass[rb]
        com = jnp.sum(m[:, None] * kin.body_com[rb], 0) / jnp.sum(m)
        return pts, kin.body_rot[fb], com
    return f


def pose_stands(model, foot_bodies, sole_points, robot_bodies, qpos, terrain_height=None):
    """:func:`standing_check` of ``qpos`` for the jaxsim ``model`` (our kinematics,
    :data:`world_kinematics`; the CoM of ``robot_bodies``; ``sole_points`` (2, C, 3) in the
    frames of ``foot_bodies``), the ground at z = 0 or ``terrain_height(xy (N, 2), kin) -> z
    (N,)`` (``kin``: the pose's :class:`~jaxsim.kinematics.Kinematics`, for terrain on
    moving bodies)."""
    kin = world_kinematics(model, jnp.asarray(qpos, model.body_pos.dtype))
    fb, rb = np.asarray(foot_bodies), np.asarray(robot_bodies)
    R = np.asarray(kin.body_rot, np.float64)[fb]
    pts = np.asarray(kin.body_pos, np.float64)[fb][:, None, :] + np.einsum(
        "fij,fcj->fci", R, np.asarray(sole_points, np.float64))
    m = np.asarray(model.body_mass, np.float64)[rb]
    com = m @ np.asarray(kin.body_com, np.float64)[rb] / m.sum()
    gz = (np.zeros(pts.shape[:2]) if terrain_height is None
          else np.asarray(terrain_height(pts[..., :2].reshape(-1, 2), kin)).reshape(
              pts.shape[:2]))
    return standing_check(pts, gz, com)


def standing_pose(model, foot_bodies, sole_points, robot_bodies, leg_qadr, q_start,
                  com_height: float, q_feet=None, iterations: int = 60,
                  damping: float = 1e-2) -> np.ndarray:
    """A standing ``qpos`` by damped least squares on our kinematics (model ``model``, the
    CoM of ``robot_bodies``,
    world z = 0 the floor): the base keeps its orientation from ``q_start`` and moves; the
    leg joints (``qpos`` indices ``leg_qadr``) move, inside their ranges; targets: each
    foot's sole centre on the floor under its position at ``q_feet`` (x, y; default
    ``q_start``: pass the pose before the knees were bent, feet under the hips), the
    foot's orientation as at ``q_start``, the CoM's x, y over the midpoint of the soles and
    its height ``com_height`` (m) above the floor. ``q_start`` should bend the knees the way
    they bend (from straight legs the CoM height has no gradient). Returns the pose (nq,);
    check it with :func:`pose_stands`."""
    f = _sole_world_fn(model, foot_bodies, sole_points, robot_bodies)
    q_start = np.asarray(q_start, np.float64)
    pts0, R0, _ = f(jnp.asarray(q_start if q_feet is None else q_feet))
    target_xy = np.asarray(pts0, np.float64).mean(1)[:, :2]
    R0 = jnp.asarray(R0)
    idx = np.concatenate([[0, 1, 2], np.asarray(leg_qadr)])
    jr = np.asarray(model.jnt_range, np.float64)
    topo = model.topo
    qadr_joint = {int(topo.joint_qadr[j]): j for j in range(len(topo.joint_names))}
    lo = np.array([-np.inf] * 3 + [jr[qadr_joint[a], 0] if topo.joint_limited[qadr_joint[a]]
                                   else -np.inf for a in leg_qadr])
    hi = np.array([np.inf] * 3 + [jr[qadr_joint[a], 1] if topo.joint_limited[qadr_joint[a]]
                                  else np.inf for a in leg_qadr])
    tz = jnp.asarray(target_xy)

    def residual(x, q):
        q = q.at[idx].set(x)
        pts, R, com = f(q)
        centre = pts.mean(1)
        r_pos = jnp.concatenate([centre[:, :2] - tz, pts[..., 2]], 1).ravel()
        E = jnp.einsum("fji,fjk->fik", R0, R)
        r_rot = jnp.stack([E[:, 2, 1] - E[:, 1, 2], E[:, 0, 2] - E[:, 2, 0],
                           E[:, 1, 0] - E[:, 0, 1]], 1).ravel() * 0.5
        mid = centre[:, :2].mean(0)
        r_com = jnp.concatenate([com[:2] - mid, com[2:] - com_height])
        return jnp.concatenate([r_pos, 0.1 * r_rot, r_com])

    step = jax.jit(lambda x, q: (residual(x, q), jax.jacfwd(residual)(x, q)))
    q = jnp.asarray(q_start)
    x = q_start[idx].copy()
    for _ in range(iterations):
        r, J = (np.asarray(a, np.float64) for a in step(jnp.asarray(x), q))
        dx = -J.T @ np.linalg.solve(J @ J.T + damping ** 2 * np.eye(len(r)), r)
        x = np.clip(x + dx, lo, hi)
    out = q_start.copy()
    out[idx] = x
    return out


def knee_joints(mjm, found: FoundParts) -> tuple[int, int]:
    """The knee of each leg ([left, right] joint ids): the leg's pitch hinge (world y axis at
    the reference pose) whose anchor is farthest from both the hip joint and the foot."""
    _, _, xanchor, xaxis = _world_frames(mjm, keyframe_qpos(mjm))
    jid = lambda n: mujoco.mj_name2id(mjm, mujoco.mjtObj.mjOBJ_JOINT, n)
    bid = lambda n: mujoco.mj_name2id(mjm, mujoco.mjtObj.mjOBJ_BODY, n)
    d = mujoco.MjData(mjm)
    d.qpos[:] = keyframe_qpos(mjm)
    mujoco.mj_kinematics(mjm, d)
    knees = []
    for leg, foot in zip(found.leg_joints, found.parts["feet"]):
        js = [jid(n) for n in leg]
        hip, ft = xanchor[js[0]], d.xpos[bid(foot)]
        pitch = [j for j in js if abs(xaxis[j][1]) >= AXIS_TOL]
        if not pitch:
            raise InputError(f"cannot walk: the leg [{', '.join(leg)}] has no pitch (world y) "
                             "joint for a knee")
        knees.append(max(pitch, key=lambda j: min(np.linalg.norm(xanchor[j] - hip),
                                                   np.linalg.norm(xanchor[j] - ft))))
    return tuple(knees)


def bent_knees(mjm, found: FoundParts, qpos, bend: float = 0.3) -> np.ndarray:
    """``qpos`` with each knee (:func:`knee_joints`) bent by ``bend`` rad towards the wider
    side of its range (a knee's range is mostly on the side it bends to): the start of
    :func:`standing_pose`."""
    q = np.array(qpos, np.float64)
    for j in knee_joints(mjm, found):
        lo, hi = mjm.jnt_range[j] if mjm.jnt_limited[j] else (-np.inf, np.inf)
        q[mjm.jnt_qposadr[j]] = bend if abs(hi) >= abs(lo) else -bend
    return q


def leg_qpos_indices(mjm, found: FoundParts) -> np.ndarray:
    """``qpos`` indices of the leg joints (left leg, then right)."""
    jid = lambda n: mujoco.mj_name2id(mjm, mujoco.mjtObj.mjOBJ_JOINT, n)
    return np.asarray([mjm.jnt_qposadr[jid(n)] for leg in found.leg_joints for n in leg])
