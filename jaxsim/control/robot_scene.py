"""A robot set up for walking: its parts by name, the scene it walks in, its start state.

:func:`make_setup` turns a loaded model into a :class:`WalkSetup` (model, scene with the
contact points and terrain of the MJCF, the controller's robot map, the start state);
:func:`add_blocks` and :func:`add_box` edit the MJCF itself (terrain blocks, a free box)
so that a run file holds the complete scene; :func:`measured_feet` and
:func:`start_kinematics` are what the planners read from the start state.

What a model needs (``parts=``, defaults :data:`DEFAULT_PARTS`)
----------------------------------------------------------------
A floating base (a free joint on the first body) whose subtree is the robot; two foot
bodies with the same number (≥ 3, corners of a flat sole) of contact points each —
``contact*`` sites, named by ``sole_prefixes``, or box geoms whose bottom corners become
points; two hand bodies (a contact geom or site on each: the hand point, needed for the
push); an actuator on every leg joint (motors, or position / velocity / affine servos,
which the controller commands through their gain and bias: :func:`jaxsim.control.wbc.robot_map`); the
joint names of the arm, wave and arm-swing joints; ``fall*`` sites for the fall check
(without them only the base height is checked); a first keyframe standing on flat ground
(or the reference pose); a ground (a static plane, box or height field). A model without
the built-in names has them found
(:func:`jaxsim.control.parts.find_parts`), a start pose that does not stand is replaced by
a computed standing pose (:func:`jaxsim.control.parts.standing_pose`), and the gait and
gains are sized to the robot (:func:`jaxsim.control.parts.scaled_gait`,
:func:`~jaxsim.control.parts.scaled_gains`; the built-in robot's values at scale 1).
"""

from __future__ import annotations

import dataclasses
import itertools

import jax.numpy as jnp
import mujoco
import numpy as np

from jaxsim import integrate, kinematics, sim
from jaxsim import params as params_lib
from jaxsim import terrain as terrain_lib
from jaxsim.control import parts as parts_lib
from jaxsim.control import wbc
from jaxsim.errors import InputError
from jaxsim.load import LoadedModel, keyframe_qpos, load_mjmodel_from_xml_string
from jaxsim.model import from_mjmodel
from jaxsim.types import Model, Scene, State

# --------------------------------------------------------------------------------------
# Robot description for walking (a small, user-overridable name mapping)
# --------------------------------------------------------------------------------------

DEFAULT_PARTS = {
    "feet": ("l_foot", "r_foot"),
    "hands": ("l_hand", "r_hand"),
    "sole_prefixes": ("contact_l", "contact_r"),
    "wave_joints": {"r_shoulder_pitch": -2.7, "r_shoulder_roll": -0.4, "r_elbow": -0.4},
    "wave_joint": "r_shoulder_roll",
    "arm_joints": ("l_shoulder_pitch", "l_shoulder_roll", "l_shoulder_yaw", "l_elbow",
                   "l_wrist_yaw", "r_shoulder_pitch", "r_shoulder_roll", "r_shoulder_yaw",
                   "r_elbow", "r_wrist_yaw", "neck_yaw"),
    "swing_arm_joints": ("l_shoulder_pitch", "r_shoulder_pitch", "l_elbow", "r_elbow"),
}
"""What the walking layer needs from a humanoid, by name: foot and hand bodies, the sole
contact-point name prefixes (4 corner sites per sole in the built-in model; without them
all points on a foot body are its sole), the arm pose of the wave and the joint that
waves, the arm joints (held / waved / swung), and the joints that swing for yaw
compensation. Pass a dict with any of these keys to override (``parts=``)."""


@dataclasses.dataclass(frozen=True, eq=False)
class WalkSetup:
    """Static set-up of one robot in one environment (Python object, not a pytree).

    ``loaded`` (:class:`jaxsim.load.LoadedModel` of the scene that runs: robot plus any
    terrain blocks or box added to its MJCF), ``model``, ``scene``, ``rmap``
    (:class:`~jaxsim.control.wbc.RobotMap`), ``parts`` (:data:`DEFAULT_PARTS` merged),
    ``state0`` (the start state), ``box_body`` (index of a free box body, or -1),
    ``dims`` (:class:`jaxsim.control.parts.RobotDimensions` of the robot, which size its
    gait and gains; None where its parts were named and could not be found), ``start_rule``
    (which start pose was taken, and why)."""

    loaded: LoadedModel
    model: Model
    scene: Scene
    rmap: wbc.RobotMap
    parts: dict
    state0: State
    box_body: int = -1
    dims: parts_lib.RobotDimensions | None = None
    start_rule: str = ""


def free_box_qadr(model, body: int) -> int:
    """Index in ``qpos`` of the free joint of ``body`` (its position x, y, z, then the
    quaternion); ``InputError`` when the body has none."""
    topo = model.topo
    for j, b in enumerate(topo.joint_body):
        if b == body:
            return int(topo.joint_qadr[j])
    raise InputError("box body has no free joint")


def make_setup(loaded: LoadedModel, params: dict | None = None, parts: dict | None = None,
               dtype=jnp.float32, box_body_name: str | None = None) -> WalkSetup:
    """Model (``dtype``), scene (contact points, terrain and actuator limits from the MJCF,
    with a parameter file's ``contact`` / ``actuator`` overrides), robot map and start state
    (the first keyframe, else the reference pose; a free box keeps its MJCF pose)."""
    params = params or {}
    mjm = loaded.mjmodel
    model = from_mjmodel(mjm).astype(dtype)
    scene = sim.build_scene(loaded, model, params.get("contact"), params.get("actuator"))
    if scene.points is None:
        raise InputError("cannot walk: the model has no contact points")
    p = dict(DEFAULT_PARTS)
    if parts_lib.has_parts(mjm, p, scene.points):
        try:
            found = parts_lib.find_parts(mjm, scene.points)
        except InputError:  # named parts walk without the found ones (and their size)
            found = None
    else:
        found = parts_lib.find_parts(mjm, scene.points)
        p = dict(found.parts)
    parts = dict(parts or {})
    if ("feet" in parts or "sole_prefixes" in parts) and "sole_points" not in parts:
        p.pop("sole_points", None)
    p.update(parts)
    box = -1
    if box_body_name is not None:
        box = model.topo.body_id(box_body_name)
        scene = scene.replace(contact=_box_friction(scene, box, loaded))
    rmap = wbc.robot_map(model, scene.points, p["feet"], p["hands"],
                         sole_prefixes=p.get("sole_prefixes"), dtype=dtype)
    if p.get("sole_points") is not None:
        sp = np.asarray(p["sole_points"], np.float64)
        rmap = rmap.replace(sole_points=jnp.asarray(sp, dtype),
                            sole_centre=jnp.asarray(sp.mean(1), dtype))
    if not any(int(mjm.body_weldid[mjm.geom_bodyid[g]]) == 0
               for g in terrain_lib.terrain_geoms(mjm)):
        raise InputError("cannot walk: the model has no ground to stand on (no static "
                         "plane, box or height field that collides with the robot; a URDF "
                         "has none): add a floor plane")
    qpos = keyframe_qpos(mjm)
    if box >= 0 and mjm.nkey:
        qa = free_box_qadr(model, box)
        qpos[qa:qa + 7] = mjm.qpos0[qa:qa + 7]
    qpos, start_rule = _standing_qpos(mjm, model, scene, rmap, found, params, qpos)
    # start in the soft contact's static sink (m g / (n K) over the sole points) rather than
    # just touching: no free fall and bounce in the first milliseconds
    n_sole = int(np.prod(np.shape(rmap.sole_points)[:2]))
    weight = float(np.sum(np.asarray(model.body_mass)[list(rmap.robot_bodies)])) * float(
        -np.asarray(model.gravity)[2])
    K = float(np.mean(np.asarray(scene.contact.stiffness)))
    if K > 0:
        qpos[2] -= weight / (n_sole * K)
    state0 = integrate.initial_state(model, scene, qpos)
    dims = parts_lib.robot_dimensions(mjm, found) if found is not None else None
    return WalkSetup(loaded, model, scene, rmap, p, state0, box, dims, start_rule)


def _standing_qpos(mjm, model, scene, rmap, found, params, qpos) -> tuple[np.ndarray, str]:
    """The start pose: ``qpos`` (the first keyframe, else the reference pose) when it stands
    (:func:`jaxsim.control.parts.pose_stands`), else a standing pose computed at the walking
    CoM height (the parameter file's ``controller.com_height``, else
    :func:`jaxsim.control.parts.scaled_gait`'s) by
    :func:`jaxsim.control.parts.standing_pose`; ``InputError`` with both reasons when
    neither stands. Returns ``(qpos, the rule that picked it)``."""
    start = "first keyframe" if mjm.nkey else "reference pose"
    # the ground under the soles: the terrain less the robot's own boxes (terrain to others)
    ter = scene.terrain
    own = np.isin(np.asarray(ter.box_body, int), np.asarray(rmap.robot_bodies))[:, None]
    ter = ter.replace(box_half=jnp.where(own, 0.0, ter.box_half))
    ground = lambda xy, kin: terrain_lib.height(
        ter, jnp.asarray(xy, model.body_pos.dtype), kin.body_pos, kin.body_rot)[0]
    args = (model, rmap.foot_bodies, rmap.sole_points, rmap.robot_bodies)
    ok, why = parts_lib.pose_stands(*args, qpos, ground)
    if ok:
        return qpos, (f"the {start}: soles on the ground within "
                      f"{parts_lib.STAND_HEIGHT_TOL * 1e3:g} mm, CoM over the support polygon")
    found = found or parts_lib.find_parts(mjm, scene.points)
    h = (params.get("controller") or {}).get("com_height")
    if h is None:
        h = parts_lib.scaled_gait(parts_lib.robot_dimensions(mjm, found), 1).com_height
    q = parts_lib.standing_pose(*args, parts_lib.leg_qpos_indices(mjm, found),
                                parts_lib.bent_knees(mjm, found, qpos), float(h), q_feet=qpos)
    ok2, why2 = parts_lib.pose_stands(*args, q, ground)
    if not ok2:
        raise InputError(f"cannot walk: the {start} does not stand ({why}) and no standing "
                         f"pose was found at CoM height {float(h):.3f} m ({why2})")
    return q, (f"computed (the {start} does not stand: {why}): soles flat on the ground "
               f"under the hips, CoM over their midpoint at {float(h):.3f} m")


def _box_friction(scene, box: int, loaded):
    """Per-point friction: the box's points get the box geom's μ (MJCF friction[0])."""
    mjm = loaded.mjmodel
    g = next(i for i in range(mjm.ngeom) if mjm.geom_bodyid[i] == box)
    mu = float(mjm.geom_friction[g, 0])
    cp = scene.contact
    P = scene.points.num
    on_box = np.array([b == box for b in scene.points.body])
    ms = np.where(on_box, mu, np.broadcast_to(np.asarray(cp.mu_static), (P,)))
    md = np.where(on_box, mu, np.broadcast_to(np.asarray(cp.mu_dynamic), (P,)))
    dt = jnp.asarray(cp.stiffness).dtype
    return cp.replace(mu_static=jnp.asarray(ms, dt), mu_dynamic=jnp.asarray(md, dt))


# --------------------------------------------------------------------------------------
# Scenes: terrain blocks and a free box, added to the MJCF (so run files are complete)
# --------------------------------------------------------------------------------------


def add_blocks(loaded: LoadedModel, blocks) -> LoadedModel:
    """The model with static box geoms ``blocks`` = [(x0, x1, y0, y1, height), ...] (m; a
    block spans z ∈ [−:data:`jaxsim.params.BLOCK_BASE`, height]) added to the world body,
    as terrain (:func:`jaxsim.params.block_terrain` moves their tops)."""
    spec = mujoco.MjSpec.from_string(loaded.xml)
    base = params_lib.BLOCK_BASE
    for i, (x0, x1, y0, y1, hgt) in enumerate(blocks):
        spec.worldbody.add_geom(
            name=f"block{i}", type=mujoco.mjtGeom.mjGEOM_BOX,
            size=[(x1 - x0) / 2, (y1 - y0) / 2, (hgt + base) / 2],
            pos=[(x0 + x1) / 2, (y0 + y1) / 2, (hgt - base) / 2],
            contype=1, conaffinity=1, rgba=[0.55, 0.5, 0.42, 1])
    return load_mjmodel_from_xml_string(spec.to_xml())


def add_box(loaded: LoadedModel, pos=(0.9, -0.1, 0.2), size=0.4, mass=5.0,
            mu=0.5) -> LoadedModel:
    """The model with a free box body ``box`` (cube of edge ``size`` m, ``mass`` kg, friction
    ``mu`` against the floor) at ``pos`` (centre, m)."""
    spec = mujoco.MjSpec.from_string(loaded.xml)
    b = spec.worldbody.add_body(name="box", pos=list(pos))
    b.add_freejoint(name="box_free")
    hs = size / 2
    b.add_geom(name="box_geom", type=mujoco.mjtGeom.mjGEOM_BOX, size=[hs, hs, hs],
               mass=mass, contype=1, conaffinity=1, friction=[mu, 0.005, 0.0001],
               rgba=[0.8, 0.45, 0.2, 1])
    return load_mjmodel_from_xml_string(spec.to_xml())


def uneven_blocks(steps: int, step_length: float, x_start: float,
                  heights_left=(0.02, 0.04, 0.02, 0.03, 0.01, 0.03),
                  heights_right=(0.01, 0.03, 0.04, 0.02, 0.0, 0.02)):
    """Blocks of a few centimetres for a straight walk: one lane per foot (|y| ≤ 0.2,
    split at y = 0), one block per foothold, its edges halfway between footprints (a
    foot never straddles an edge); the first half stride and the closing step stay on
    the block they start. Returns ``[(x0, x1, y0, y1, h), ...]``."""
    L = step_length
    blocks = []
    for side, hs in ((1, heights_left), (-1, heights_right)):
        # footholds of this foot: left (first) at x_start + L (1, 3, 5, ...), right at 2, 4, ...
        first = 1 if side > 0 else 2
        xs = [x_start + k * L for k in range(first, steps + 1, 2)]
        edges = [x + L for x in xs[:-1]]  # halfway between consecutive same-foot footholds
        # the block of the first foothold continues back to the start area only if flat
        j = 0
        for e0, e1 in itertools.pairwise(edges):
            blocks.append((e0, e1, 0.0 if side > 0 else -0.2, 0.2 if side > 0 else 0.0,
                           hs[j % len(hs)]))
            j += 1
        if edges:
            blocks.append((edges[-1], edges[-1] + 0.6, 0.0 if side > 0 else -0.2,
                           0.2 if side > 0 else 0.0, hs[j % len(hs)]))
    return blocks


def start_kinematics(setup: WalkSetup) -> kinematics.Kinematics:
    """Forward kinematics (world frame) of the set-up's start state, as one compiled
    program (called op by op, each of its hundreds of operations would be compiled on its
    own at first use)."""
    return parts_lib.world_kinematics(setup.model, setup.state0.qpos)


def measured_feet(setup: WalkSetup):
    """Sole-centre poses (2, 4) of the feet at the start state: world x, y, z (m) and yaw
    (rad)."""
    rm = setup.rmap
    kin = start_kinematics(setup)
    fb = np.asarray(rm.foot_bodies)
    Rf = np.asarray(kin.body_rot[fb], np.float64)
    pc = np.asarray(kin.body_pos[fb], np.float64) + np.einsum(
        "fij,fj->fi", Rf, np.asarray(rm.sole_centre, np.float64))
    yaw = np.arctan2(Rf[:, 1, 0], Rf[:, 0, 0])
    return np.concatenate([pc, yaw[:, None]], 1)


def hand_arm_mask(setup: WalkSetup) -> np.ndarray:
    """(2, nj) 0/1: the joints of each hand's arm (the dofs moving that hand body, base
    excluded)."""
    rm = setup.rmap
    mask = np.asarray(setup.model.topo.body_dof_mask)
    out = np.zeros((2, rm.num_joints))
    for h, b in enumerate(rm.hand_bodies):
        for i, d in enumerate(rm.joint_dofs):
            out[h, i] = mask[b, d]
    return out
