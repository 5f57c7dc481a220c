"""Walking scenarios: reference + whole-body controller + simulation, and their metrics.

The paper's block diagram (Fig. 3a) wired for its three section-V scenarios:

* (a) :func:`run_walk` ``terrain="flat"``, ``wave_hand=True``: walk on even ground while
  waving the right hand (Figs. 4–5);
* (b) :func:`run_walk` ``terrain="uneven"``: blocks of 1–4 cm, one per foothold, added to
  the MJCF (footholds follow the terrain height; the double-support polygon is the
  virtual one of Fig. 1), with the arms moving to suppress the yaw moment
  (``arm_compensation``) or held (Figs. 6–7);
* (c) :func:`run_push`: walk to a free box (added to the MJCF through ``mujoco.MjSpec``),
  bend over, touch its rear face with the right hand and push it (Fig. 8).

Pieces: the reference is :mod:`jaxsim.control.reference` (footsteps from the robot's
measured sole centres, ZMP, preview-control CoM, swing feet) plus the joint, torso, CoM
offset and hand schedules of :class:`WalkPlan`; every control period (5 ms) :func:`command`
samples them into a :class:`~jaxsim.control.wbc.WBCCommand` and
:func:`jaxsim.control.wbc.solve` turns it into motor torques; the physics runs at 1 ms
(semi-implicit Euler), torques held between control ticks. Long runs are a Python loop
over one jitted chunk (1 s of simulation) that is a *module-level* jit taking model,
scene and plan as arguments, so it compiles once per model/scene structure and reference
length and every later call reuses it; a tqdm bar runs between chunks.

Everything the controller follows is ``(gains, plan)``, one pytree of array leaves: a
batch over gains, gait or initial states is one ``vmap`` (the walk sweeps of
:mod:`jaxsim.sweep.scenarios`).

Metrics (:func:`walk_metrics`; all from the logged 200 Hz samples)
-------------------------------------------------------------------
* ``fell``: the base origin comes within :data:`FALL_BASE_HEIGHT` of the feet's mean
  height, or any fall-check point (knees, hands, pelvis, head: the model's ``fall*``
  sites) is in loaded contact with a near-horizontal surface (normal n_z >
  :data:`GROUND_NORMAL_Z`: floor or block top; the pushing hand on the box's side does
  not count), or the state diverged. ``fall_time_s`` is the first such sample.
* ``steps_completed``: forward steps whose foot, at the end of the double support after
  its touchdown and before any fall, is within 5 cm of its planned foothold (counted up
  to the first miss). ``distance_m``: displacement of the measured feet's midpoint from
  start to end along the start heading (expected ``steps × step_length``).
* ``zmp_in_support_fraction``: share of the samples with a loaded sole point (stance
  time) at which the measured ZMP (eq. 51 over the sole points) is at least
  :data:`MARGIN_INSIDE` (1 cm) inside the convex hull of the loaded sole points;
  ``zmp_margin_min_m`` its minimum (signed; :func:`jaxsim.contact.zmp_margin`).
* ``zmp_tracking_rms_m`` (xy), ``com_tracking_rms_m`` (xyz, the robot's CoM against the
  commanded CoM reference): RMS up to any fall.
* ``yaw_moment_rms_nm``: RMS over the walking phase (first DS to last DS) of the
  vertical moment of the sole contact forces about the measured ZMP,
  ``Σ ((p_i − p_zmp) × F_i)_z``.
* ``hand_wave_amplitude_rad``: half the 2–98 % range of the waving joint once the wave is
  under way. ``sim_time_s``, ``wall_time_s`` (steady run time, compilation excluded),
  ``compile_time_s`` (first chunk minus a steady one), ``realtime_factor``.
* push: ``object_displacement_m`` (box xy), ``peak_hand_force_n`` and
  ``mean_push_force_n`` (norm of the contact force on the pushing hand; mean over the
  samples above 1 N), ``hand_contact_time_s``.

What a model needs (``parts=``, defaults :data:`DEFAULT_PARTS`)
----------------------------------------------------------------
A floating base (a free joint on the first body) whose subtree is the robot; two foot
bodies with the same number (≥ 3, corners of a flat sole) of contact points each —
``contact*`` sites, named by ``sole_prefixes``, or box geoms whose bottom corners become
points; two hand bodies (a contact geom or site on each: the hand point, needed for the
push); a motor on every non-base joint (torque-controlled: ``motor`` actuators); the
joint names of the arm, wave and arm-swing joints; ``fall*`` sites for the fall check
(without them only the base height is checked); a first keyframe standing on flat ground
(or the reference pose). The gait (:func:`default_gait`: step length, width, CoM
height) and the gains suit the built-in 45 kg, 1.47 m humanoid; another robot needs its
own ``controller`` values in the parameter file.
"""

from __future__ import annotations

import dataclasses
import functools
import itertools
import json
import math
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from jaxsim import contact, integrate, kinematics, sim
from jaxsim.control import closed_loop, wbc
from jaxsim.control import reference as R
from jaxsim.control.closed_loop import CONTROL_EVERY, DT
from jaxsim.control.plan import WalkPlan, command, constant_schedule, schedule
from jaxsim.integrate import Health, healthy
from jaxsim.errors import InputError

CHUNK_STEPS = 1000
"""Physics steps per jitted chunk (1 s)."""
REF_DT = 0.005
"""Sample period of the walking reference grid (s)."""
FALL_BASE_HEIGHT = 0.45
"""A base (pelvis) origin lower than this above the ground under it counts as a fall, m."""
GROUND_NORMAL_Z = 0.7
"""A fall-check point touches *the ground* where its contact normal has n_z above this
(a near-vertical normal: floor, step top); contacts on the side of an obstacle (the pushing
hand on the box) do not count."""
MARGIN_INSIDE = 0.01
"""ZMP must be this far inside the support polygon to count as inside, m (issue 4)."""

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
    ``state0`` (the start state), ``box_body`` (index of a free box body, or -1)."""

    loaded: object
    model: object
    scene: object
    rmap: wbc.RobotMap
    parts: dict
    state0: integrate.State
    box_body: int = -1


def free_box_qadr(model, body: int) -> int:
    """Index in ``qpos`` of the free joint of ``body`` (its position x, y, z, then the
    quaternion); ``InputError`` when the body has none."""
    topo = model.topo
    for j, b in enumerate(topo.joint_body):
        if b == body:
            return int(topo.joint_qadr[j])
    raise InputError("box body has no free joint")


def make_setup(loaded, params: dict | None = None, parts: dict | None = None,
               dtype=jnp.float32, box_body_name: str | None = None) -> WalkSetup:
    """Model (``dtype``), scene (contact points, terrain and actuator limits from the MJCF,
    with a parameter file's ``contact`` / ``actuator`` overrides), robot map and start state
    (the first keyframe, else the reference pose; a free box keeps its MJCF pose)."""
    from jaxsim import sim
    from jaxsim.model import from_mjmodel

    params = params or {}
    p = dict(DEFAULT_PARTS)
    p.update(parts or {})
    model = from_mjmodel(loaded.mjmodel).astype(dtype)
    scene = sim.build_scene(loaded, model, params.get("contact"), params.get("actuator"))
    box = -1
    if box_body_name is not None:
        box = model.topo.body_id(box_body_name)
        scene = scene.replace(contact=_box_friction(scene, box, loaded))
    rmap = wbc.robot_map(model, scene.points, p["feet"], p["hands"],
                         sole_prefixes=p.get("sole_prefixes"), dtype=dtype)
    mjm = loaded.mjmodel
    qpos = np.array(mjm.key_qpos[0] if mjm.nkey else mjm.qpos0, np.float64)
    if box >= 0 and mjm.nkey:
        qa = free_box_qadr(model, box)
        qpos[qa:qa + 7] = mjm.qpos0[qa:qa + 7]
    # start in the soft contact's static sink (m g / (n K) over the sole points) rather than
    # just touching: no free fall and bounce in the first milliseconds
    n_sole = int(np.prod(np.shape(rmap.sole_points)[:2]))
    weight = float(np.sum(np.asarray(model.body_mass)[list(rmap.robot_bodies)])) * float(
        -np.asarray(model.gravity)[2])
    K = float(np.mean(np.asarray(scene.contact.stiffness)))
    if K > 0:
        qpos[2] -= weight / (n_sole * K)
    state0 = integrate.initial_state(model, scene, qpos)
    return WalkSetup(loaded, model, scene, rmap, p, state0, box)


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


def add_blocks(loaded, blocks) -> object:
    """The model with static box geoms ``blocks`` = [(x0, x1, y0, y1, height), ...] (m; a
    block spans z ∈ [-0.05, height]) added to the world body, as terrain."""
    import mujoco

    from jaxsim.load import load_mjmodel_from_xml_string

    spec = mujoco.MjSpec.from_string(loaded.xml)
    for i, (x0, x1, y0, y1, hgt) in enumerate(blocks):
        base = 0.05
        spec.worldbody.add_geom(
            name=f"block{i}", type=mujoco.mjtGeom.mjGEOM_BOX,
            size=[(x1 - x0) / 2, (y1 - y0) / 2, (hgt + base) / 2],
            pos=[(x0 + x1) / 2, (y0 + y1) / 2, (hgt - base) / 2],
            contype=1, conaffinity=1, rgba=[0.55, 0.5, 0.42, 1])
    return load_mjmodel_from_xml_string(spec.to_xml())


def add_box(loaded, pos=(0.9, -0.1, 0.2), size=0.4, mass=5.0, mu=0.5) -> object:
    """The model with a free box body ``box`` (cube of edge ``size`` m, ``mass`` kg, friction
    ``mu`` against the floor) at ``pos`` (centre, m)."""
    import mujoco

    from jaxsim.load import load_mjmodel_from_xml_string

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


# --------------------------------------------------------------------------------------
# Runs (module-level jits: compiled chunks are shared between calls)
# --------------------------------------------------------------------------------------


@functools.partial(jax.jit, static_argnames=("n_control", "iterations"))
def _chunk(model, scene, rmap, gains, plan, state, cstate, health, offset, n_control: int,
           iterations: int):
    return closed_loop.walk_rollout(model, scene, rmap, gains, plan, state, cstate, n_control,
                                    health=health, step_offset=offset, iterations=iterations)


_initial_qp_state = jax.jit(closed_loop.initial_controller_state,
                            static_argnames=("iterations",))


def initial_controller_state(setup: WalkSetup, gains: wbc.WBCGains, plan: WalkPlan,
                             iterations: int = 60) -> wbc.WBCState:
    """The controller's warm start for t = 0 at the set-up's start state
    (:func:`jaxsim.control.closed_loop.initial_controller_state`)."""
    st = setup.state0
    return _initial_qp_state(setup.model, setup.rmap, gains, plan, st.qpos, st.qvel,
                             iterations=iterations)


def simulate_walk(setup: WalkSetup, gains: wbc.WBCGains, plan: WalkPlan, duration: float,
                  progress: bool = True, iterations: int = wbc.QP_ITERATIONS,
                  desc: str = "walking"):
    """Run the closed-loop walk for ``duration`` s in jitted 1 s chunks
    (:func:`jaxsim.sim.run_chunks`). Returns ``(logs: dict of numpy arrays (T, ...),
    health, timing)``, timing as :func:`jaxsim.sim.run_chunks`'."""
    n_chunks = max(1, math.ceil(duration / (CHUNK_STEPS * DT) - 1e-9))
    n_control = CHUNK_STEPS // CONTROL_EVERY

    def chunk(carry, c):
        state, cstate, health = carry
        state, cstate, health, lg = _chunk(setup.model, setup.scene, setup.rmap, gains, plan,
                                           state, cstate, health, c * CHUNK_STEPS,
                                           n_control=n_control, iterations=iterations)
        return (state, cstate, health), lg

    carry = (setup.state0, initial_controller_state(setup, gains, plan), healthy())
    (_, _, health), logs, timing = sim.run_chunks(
        chunk, carry, n_chunks, CHUNK_STEPS * DT, progress=progress, desc=desc)
    keep = round(duration / (DT * CONTROL_EVERY))
    return {k: v[:keep] for k, v in logs.items()}, health, timing


MAX_VMAP = 128
"""Widest ``vmap`` of the walking chunk run at once on the CPU (the walk and push sweeps); larger batches run as consecutive sub-batches, and other backends
take the whole batch. Above a batch of 128, jaxlib's (0.10) LAPACK kernel of a batched
triangular solve (``lapack_strsm_ffi``, of :mod:`jaxsim.spd`'s Cholesky solves on the
CPU) splits the batch into tasks on XLA's CPU thread pool and blocks the pool thread
running it until they finish. The controller's QP has several independent solves in
flight at once, so every pool thread can block so, and the program never returns
(``experiments/cpu_vmap_hang_batched_solve.py`` reproduces it in a dozen lines); the
physics alone solves one at a time, and a drop chunk of 512 returns."""


# --------------------------------------------------------------------------------------
# Building plans
# --------------------------------------------------------------------------------------


GAIT_KEYS = ("step_length", "step_width", "ss_duration", "ds_duration", "com_height",
             "swing_clearance", "final_hold")


def split_controller_params(values: dict | None):
    """A parameter file's ``controller`` section split into (gain overrides, gait
    overrides): gait names are :data:`GAIT_KEYS`, the rest must be
    :class:`~jaxsim.control.wbc.WBCGains` names."""
    values = dict(values or {})
    gait = {k: values.pop(k) for k in list(values) if k in GAIT_KEYS}
    return values, gait


_start_kinematics = jax.jit(kinematics.forward_kinematics)
"""Forward kinematics of a set-up's start state as one compiled program (called op by op,
each of its hundreds of operations would be compiled on its own at first use)."""


def measured_feet(setup: WalkSetup):
    """Sole-centre poses (2, 4) (x, y, z, yaw) of the feet at the start state."""
    m, rm = setup.model, setup.rmap
    kin = _start_kinematics(m, setup.state0.qpos)
    fb = np.asarray(rm.foot_bodies)
    Rf = np.asarray(kin.body_rot[fb], np.float64)
    pc = np.asarray(kin.body_pos[fb], np.float64) + np.einsum(
        "fij,fj->fi", Rf, np.asarray(rm.sole_centre, np.float64))
    yaw = np.arctan2(Rf[:, 1, 0], Rf[:, 0, 0])
    return np.concatenate([pc, yaw[:, None]], 1)


def make_plan(setup: WalkSetup, gait: R.GaitParams, *, wave_hand=False,
              arm_compensation=False, num_samples: int | None = None, terrain_fn=None,
              foothold_heights=None, torso=None, com_offset=None, hand_pos=None,
              hand_weight=None, hand_force=None, hand_select=None, q_offset=None,
              dtype=jnp.float32) -> WalkPlan:
    """The :class:`WalkPlan` of a walk from the robot's measured start feet and CoM.

    Footholds follow ``terrain_fn(x, y) -> z`` (a Python callable: each new one compiles
    the footstep planner once) or, given instead, ``foothold_heights`` (S,) m (an array:
    plans of many terrains of one layout share one compilation)."""
    m, rm = setup.model, setup.rmap
    feet = measured_feet(setup)
    ground = feet[:, 2].copy()
    kin = _start_kinematics(m, setup.state0.qpos)
    com = np.asarray(wbc.robot_com(m, rm, kin)[0], np.float64)
    sl = jnp.asarray(np.concatenate([feet[0, :2], [ground[0], feet[0, 3]]]), dtype)
    sr = jnp.asarray(np.concatenate([feet[1, :2], [ground[1], feet[1, 3]]]), dtype)
    fs = R.footstep_plan(gait, sl, sr, terrain_fn)
    if foothold_heights is not None:
        fs = fs.replace(footholds=fs.footholds.at[:, 2].set(
            jnp.asarray(foothold_heights, fs.footholds.dtype)))
    ref = R.walking_reference(gait, fs, REF_DT, num_samples=num_samples)
    topo = m.topo
    qa = np.asarray([wbc._qadr_of_dof(topo, d) for d in rm.joint_dofs])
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


def standing_plan(setup: WalkSetup, like: WalkPlan) -> WalkPlan:
    """A plan with the shapes of ``like`` that holds the start pose: CoM at its measured
    position, both feet at their measured sole centres in contact, zero commanded velocity
    and acceleration everywhere (no height blend, no wave, no hand task)."""
    m, rm = setup.model, setup.rmap
    ref = like.ref
    T = ref.num_samples
    dt = ref.com.dtype
    kin = _start_kinematics(m, setup.state0.qpos)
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


def default_gait(steps: int, **overrides) -> R.GaitParams:
    """The walking gait of the built-in humanoid: 0.14 m steps, SS 0.7 s, DS 0.15 s, feet
    0.18 m apart (the hips' spacing), CoM 0.74 m above the support."""
    kw = {"step_length": 0.14, "step_width": 0.18, "ss_duration": 0.7, "ds_duration": 0.15,
          "com_height": 0.74, "swing_clearance": 0.05, "init_hold": 1.6, "final_hold": 1.0}
    kw.update(overrides)
    return R.GaitParams(n_steps=int(steps), **kw)


# --------------------------------------------------------------------------------------
# After the run: run-file arrays and metrics
# --------------------------------------------------------------------------------------


@jax.jit
def _derived(model, rmap, qpos, qvel):
    """Robot CoM (T, 3), momentum (T, 6) and energy (T,) of logged states (momentum and
    energy of the whole scene)."""
    from jaxsim import dynamics

    def one(q, v):
        kin = kinematics.forward_kinematics(model, q)
        e = dynamics.kinetic_energy(model, kin, v) + dynamics.potential_energy(model, kin)
        return (wbc.robot_com(model, rmap, kin)[0], dynamics.momentum(model, kin, v), e)

    return jax.vmap(one)(qpos, qvel)


@jax.jit
def _references(rmap, plan, times):
    """ZMP reference (T, 2), CoM reference (T, 3) (as commanded, height blend and offsets
    included) at the log times."""

    def one(t):
        c = command(rmap, plan, t)
        return R.sample(plan.ref, t).zmp, c.com

    return jax.vmap(one)(times)


@jax.jit
def _margin_series(zmp, pos, active):
    return jax.vmap(lambda z, p, a: contact.zmp_margin(z, contact.support_polygon(p, a)))(
        zmp, pos, active)


def _margins(zmp, pos, active):
    """Signed distance (T,) m of the ZMP (T, 2) to the convex hull of the active points
    (T, P, 3) (:func:`jaxsim.contact.zmp_margin`): > 0 inside, -inf with no active point."""
    active = np.asarray(active, bool)
    m = np.asarray(_margin_series(jnp.asarray(zmp), jnp.asarray(pos), jnp.asarray(active)),
                   np.float64)
    return np.where(active.any(axis=1), m, -np.inf)


def walk_run_arrays(setup: WalkSetup, plan: WalkPlan, logs: dict, health: Health) -> dict:
    """Run-file arrays (DESIGN.md keys plus the walking keys) from :func:`simulate_walk` logs.

    Extra keys: ``zmp_margin`` (T,) m, ``yaw_moment`` (T,) N m (vertical moment of the
    sole contact forces about the measured ZMP), ``support`` (T,) bool (some sole point
    carries load), ``fall_ground`` (T, F) bool, ``hand_force`` (T, 2, 3) N (environment
    on each hand), ``start_feet`` (2, 4), ``footprint`` (2,) sole length and width (m)."""
    m, rm, pts = setup.model, setup.rmap, setup.scene.points
    qpos, qvel = logs["qpos"], logs["qvel"]
    com, mom, energy = (np.asarray(a) for a in _derived(m, rm, jnp.asarray(qpos),
                                                        jnp.asarray(qvel)))
    F, P = logs["contact_force"], logs["contact_pos"]
    sole = np.asarray(closed_loop.sole_indices(pts, rm), int)
    fz = np.abs(F[:, sole, 2])
    loaded = (fz > 0) & logs["contact_active"][:, sole]
    tot = fz.sum(1)
    zmp = np.where(tot[:, None] > 0, np.einsum("tp,tpi->ti", fz, P[:, sole, :2])
                   / np.maximum(tot, 1e-12)[:, None], np.nan)
    support = loaded.any(1)
    zmp_fill = np.where(np.isnan(zmp), P[:, sole, :2].mean(1), zmp)
    margin = _margins(zmp_fill, P[:, sole], loaded)
    arm = P[:, sole, :2] - zmp_fill[:, None, :]
    yaw = np.sum(arm[..., 0] * F[:, sole, 1] - arm[..., 1] * F[:, sole, 0], 1)
    zref, cref = (np.asarray(a) for a in _references(rm, plan, jnp.asarray(logs["time"])))
    fall = np.asarray(pts.fall, int)
    fall_ground = (logs["contact_active"][:, fall] & (logs["contact_normal_z"][:, fall]
                                                      > GROUND_NORMAL_Z)
                   & (F[:, fall, 2] > 0))
    hands = np.stack([F[:, list(ix)].sum(1) if ix else np.zeros((len(F), 3))
                      for ix in closed_loop.hand_point_indices(pts, rm)], 1)
    sp = np.asarray(rm.sole_points, np.float64)
    footprint = np.array([np.ptp(sp[0, :, 0]), np.ptp(sp[0, :, 1])])
    fs = plan.ref.footsteps
    start = np.stack([np.asarray(fs.start_left), np.asarray(fs.start_right)])
    return {
        "model_xml": np.asarray(setup.loaded.xml), "time": logs["time"], "qpos": qpos,
        "qvel": qvel, "com": com, "momentum": mom, "energy": energy, "contact_force": F,
        "contact_pos": P, "diverged": np.asarray(health.diverged),
        "first_bad_step": np.asarray(health.first_bad_step), "zmp": zmp_fill,
        "zmp_ref": zref, "com_ref": cref, "footsteps": np.asarray(fs.footholds),
        "zmp_margin": margin, "yaw_moment": yaw, "support": support,
        "fall_ground": fall_ground, "hand_force": hands, "start_feet": start,
        "footprint": footprint}


@jax.jit
def _sole_centres(model, rmap, qpos):
    def f(q):
        kin = kinematics.forward_kinematics(model, q)
        fb = np.asarray(rmap.foot_bodies)
        return kin.body_pos[fb] + jnp.einsum("fij,fj->fi", kin.body_rot[fb], rmap.sole_centre)

    return jax.vmap(f)(qpos)


def _feet_track(setup: WalkSetup, qpos: np.ndarray) -> np.ndarray:
    """Measured sole centres (T, 2, 3)."""
    return np.asarray(_sole_centres(setup.model, setup.rmap, jnp.asarray(qpos)))


def walk_metrics(setup: WalkSetup, plan: WalkPlan, gait: R.GaitParams, arrays: dict,
                 timing: dict, wave_hand: bool) -> dict:
    """The summary of issue 4 (see the module's README section for definitions)."""
    t = arrays["time"]
    qpos = arrays["qpos"]
    feet = _feet_track(setup, qpos)
    base_h = qpos[:, 2] - feet[:, :, 2].mean(1)
    fall_t = np.flatnonzero((base_h < FALL_BASE_HEIGHT) | arrays["fall_ground"].any(1)
                            | ~np.isfinite(base_h))
    diverged = bool(arrays["diverged"])
    fell = bool(len(fall_t)) or diverged
    t_fall = t[fall_t[0]] if len(fall_t) else np.inf
    ih, ds, ss = float(gait.init_hold), float(gait.ds_duration), float(gait.ss_duration)
    fs = np.asarray(arrays["footsteps"])
    n = int(gait.n_steps)
    lf = bool(gait.left_first)
    done = 0
    for k in range(n):
        t_check = ih + (k + 1) * (ds + ss) + ds  # end of the DS after touchdown k
        if t_check > t_fall:
            break
        i = min(np.searchsorted(t, t_check), len(t) - 1)
        foot = 0 if ((k % 2 == 0) == lf) else 1
        if np.linalg.norm(feet[i, foot, :2] - fs[k, :2]) < 0.05:
            done += 1
        else:
            break
    start = arrays["start_feet"]
    h0 = np.arctan2(np.sin(start[:, 3]).sum(), np.cos(start[:, 3]).sum())
    dmid = feet[-1, :, :2].mean(0) - start[:, :2].mean(0)
    distance = float(dmid @ np.array([np.cos(h0), np.sin(h0)]))
    up_to = t <= t_fall
    sup = arrays["support"] & up_to
    margin = arrays["zmp_margin"]
    frac = float(np.mean(margin[sup] >= MARGIN_INSIDE)) if sup.any() else 0.0
    t_walk0, t_walk1 = ih, ih + (n + int(gait.close_feet)) * (ds + ss) + ds
    walk = (t >= t_walk0) & (t <= t_walk1) & up_to
    ez = arrays["zmp"] - arrays["zmp_ref"]
    ec = arrays["com"] - arrays["com_ref"]
    out = {
        "fell": fell,
        "fall_time_s": float(t_fall) if np.isfinite(t_fall) else None,
        "steps_requested": n,
        "steps_completed": int(done),
        "step_length_m": float(gait.step_length),
        "distance_m": distance,
        "distance_expected_m": n * float(gait.step_length),
        "zmp_in_support_fraction": frac,
        "zmp_margin_min_m": float(margin[sup].min()) if sup.any() else None,
        "zmp_tracking_rms_m": float(np.sqrt(np.mean(np.sum(ez[up_to] ** 2, -1)))),
        "com_tracking_rms_m": float(np.sqrt(np.mean(np.sum(ec[up_to] ** 2, -1)))),
        "yaw_moment_rms_nm": float(np.sqrt(np.mean(arrays["yaw_moment"][walk] ** 2)))
        if walk.any() else None,
        "hand_wave_amplitude_rad": None,
        "sim_time_s": float(t[-1] + DT * CONTROL_EVERY) if len(t) else 0.0,
        "wall_time_s": float(timing["steady_s"]),
        "compile_time_s": timing["compile_s"],
    }
    # simulated time of the chunks that ran (the last is padded to 1 s) per wall second
    out["realtime_factor"] = timing.get("simulated_s", out["sim_time_s"]) / max(
        out["wall_time_s"], 1e-9)
    if wave_hand:
        j = setup.rmap.joint_index(setup.parts["wave_joint"])
        qa = wbc._qadr_of_dof(setup.model.topo, setup.rmap.joint_dofs[j])
        w0 = float(plan.wave_t0 + plan.wave_rise) + 0.5
        sel = (t >= w0) & up_to
        if sel.any():
            a = qpos[sel, qa]
            out["hand_wave_amplitude_rad"] = float((np.percentile(a, 98) - np.percentile(a, 2))
                                                   / 2)
    return out


# --------------------------------------------------------------------------------------
# Scenario runners
# --------------------------------------------------------------------------------------


def _params_dict(params) -> dict:
    if params is None:
        return {}
    if isinstance(params, (str, Path)):
        from jaxsim import sim

        return sim.load_params_file(params)
    return dict(params)


def _terrain_height_fn(scene):
    from jaxsim import terrain as terrain_lib

    ter = scene.terrain

    def fn(x, y):
        z, _ = terrain_lib.height(ter, jnp.stack([x, y]))
        return z

    return fn


def walk_setup(loaded, terrain: str = "flat", steps: int = 10, params=None, parts=None,
               gait: R.GaitParams | None = None):
    """Set-up, gait and terrain function of a walk (``terrain`` ``"flat"`` or
    ``"uneven"``: blocks of 1–4 cm added to the MJCF, one per foothold)."""
    params = _params_dict(params)
    _, gait_kw = split_controller_params(params.get("controller"))
    gait = gait or default_gait(steps, **gait_kw)
    if terrain not in ("flat", "uneven"):
        raise InputError(f"terrain must be 'flat' or 'uneven', got {terrain!r}")
    setup = make_setup(loaded, params, parts)
    terrain_fn = None
    if terrain == "uneven":
        feet = measured_feet(setup)
        x0 = float(feet[:, 0].mean())
        blocks = uneven_blocks(int(gait.n_steps), float(gait.step_length), x0)
        setup = make_setup(add_blocks(loaded, blocks), params, parts)
        terrain_fn = _terrain_height_fn(setup.scene)
        gait = gait.replace(swing_clearance=max(float(gait.swing_clearance), 0.07))
    return setup, gait, terrain_fn


def walk_gains(params=None, dtype=jnp.float32) -> wbc.WBCGains:
    g, _ = split_controller_params(_params_dict(params).get("controller"))
    return wbc.gains_from_dict(g, dtype)


def run_walk(loaded, terrain: str = "flat", steps: int = 10, wave_hand: bool = False,
             arm_compensation: bool = True, params=None, progress: bool = True,
             parts: dict | None = None, num_samples: int | None = None):
    """Scenario (a)/(b): walk ``steps`` steps on ``terrain`` (``"flat"`` / ``"uneven"``),
    optionally waving the right hand, with or without yaw-compensating arm motion.

    ``loaded``: :class:`jaxsim.load.LoadedModel` (the built-in humanoid or another with
    the parts of :data:`DEFAULT_PARTS`, overridable by ``parts``). ``params``: a parameter
    file's dict (or its path): ``contact`` / ``actuator`` overrides, and ``controller``
    gains (:class:`~jaxsim.control.wbc.WBCGains` names) and gait values
    (:data:`GAIT_KEYS`). ``num_samples``: pad the reference to this many samples (shares
    one compilation between walks of different lengths).

    Returns ``(arrays, summary)``: run-file arrays (:func:`walk_run_arrays`) and the metrics
    (:func:`walk_metrics`)."""
    setup, gait, terrain_fn = walk_setup(loaded, terrain, steps, params, parts)
    gains = walk_gains(params)
    plan = make_plan(setup, gait, wave_hand=wave_hand, arm_compensation=arm_compensation,
                     terrain_fn=terrain_fn, num_samples=num_samples)
    duration = float(R.walk_duration(gait))
    logs, health, timing = simulate_walk(setup, gains, plan, duration, progress=progress,
                                    desc=f"walk {terrain}")
    arrays = walk_run_arrays(setup, plan, logs, health)
    summary = walk_metrics(setup, plan, gait, arrays, timing, wave_hand)
    summary.update(terrain=terrain, wave_hand=bool(wave_hand),
                   arm_compensation=bool(arm_compensation))
    return arrays, summary


# --------------------------------------------------------------------------------------
# Plots (matplotlib, Agg) and output directories
# --------------------------------------------------------------------------------------


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _footprints(ax, arrays):
    from matplotlib.patches import Polygon

    L, Wd = np.asarray(arrays.get("footprint", (0.22, 0.12)), float)
    feet = np.concatenate([np.asarray(arrays["start_feet"]), np.asarray(arrays["footsteps"])])
    for k, (x, y, _, yaw) in enumerate(feet):
        c, s = np.cos(yaw), np.sin(yaw)
        corners = np.array([[L / 2, Wd / 2], [L / 2, -Wd / 2], [-L / 2, -Wd / 2],
                            [-L / 2, Wd / 2]])
        pts = corners @ np.array([[c, s], [-s, c]]) + [x, y]
        ax.add_patch(Polygon(pts, closed=True, fill=False, lw=0.8,
                             ec="0.5" if k < 2 else "0.25"))


def plot_walk(arrays: dict, out_dir) -> list[Path]:
    """PNG plots of a walk: ``zmp_plane.png`` (the paper's Fig. 5: ZMP reference and
    measurement in the horizontal plane over the footprints), ``com.png`` (Fig. 7: CoM
    reference vs measured, x/y/z over time), ``zmp_time.png`` (ZMP x/y over time).
    Returns the paths."""
    plt = _plt()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    t = np.asarray(arrays["time"])
    zmp, zref = np.asarray(arrays["zmp"]), np.asarray(arrays["zmp_ref"])
    com, cref = np.asarray(arrays["com"]), np.asarray(arrays["com_ref"])
    sup = np.asarray(arrays.get("support", np.ones(len(t), bool)))
    paths = []

    fig, ax = plt.subplots(figsize=(9, 4.2))
    _footprints(ax, arrays)
    ax.plot(zref[:, 0], zref[:, 1], "k--", lw=1.2, label="ZMP reference")
    zm = np.where(sup[:, None], zmp, np.nan)
    ax.plot(zm[:, 0], zm[:, 1], "C3", lw=0.9, label="ZMP measured (eq. 51)")
    ax.plot(com[:, 0], com[:, 1], "C0", lw=0.9, alpha=0.7, label="CoM")
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title("ZMP in the horizontal plane (cf. paper Fig. 5)")
    ax.legend(loc="upper left", fontsize=8)
    fig.tight_layout()
    paths.append(out / "zmp_plane.png")
    fig.savefig(paths[-1], dpi=130)
    plt.close(fig)

    fig, axs = plt.subplots(3, 1, figsize=(8, 6.5), sharex=True)
    for i, lab in enumerate("xyz"):
        axs[i].plot(t, cref[:, i], "k--", lw=1.2, label="reference")
        axs[i].plot(t, com[:, i], "C0", lw=1.0, label="measured")
        axs[i].set_ylabel(f"CoM {lab} [m]")
    axs[0].legend(fontsize=8)
    axs[0].set_title("CoM reference vs measured (cf. paper Fig. 7)")
    axs[-1].set_xlabel("time [s]")
    fig.tight_layout()
    paths.append(out / "com.png")
    fig.savefig(paths[-1], dpi=130)
    plt.close(fig)

    fig, axs = plt.subplots(2, 1, figsize=(8, 4.8), sharex=True)
    for i, lab in enumerate("xy"):
        axs[i].plot(t, zref[:, i], "k--", lw=1.2, label="reference")
        axs[i].plot(t, np.where(sup, zmp[:, i], np.nan), "C3", lw=0.9, label="measured")
        axs[i].set_ylabel(f"ZMP {lab} [m]")
    axs[0].legend(fontsize=8)
    axs[-1].set_xlabel("time [s]")
    fig.tight_layout()
    paths.append(out / "zmp_time.png")
    fig.savefig(paths[-1], dpi=130)
    plt.close(fig)
    return paths


def save_run(out_dir, arrays: dict, summary: dict, plot=plot_walk) -> dict:
    """Write ``trajectory.npz`` (:func:`jaxsim.runfile.write_run`), ``summary.json`` and the
    plots to ``out_dir``. Returns ``{"trajectory": path, "summary": path, "plots": [...]}``."""
    from jaxsim import runfile

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    traj = runfile.write_run(out / "trajectory.npz", arrays)
    plots = plot(arrays, out)
    sp = out / "summary.json"
    tmp = sp.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(summary, indent=2) + "\n")
    tmp.replace(sp)
    return {"trajectory": traj, "summary": sp, "plots": plots}


# --------------------------------------------------------------------------------------
# Scenario (c): walk to a box and push it with the right hand
# --------------------------------------------------------------------------------------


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


def push_setup(loaded, pp: PushParams, params=None, parts=None, gait=None):
    """Set-up with the free box added ahead of where the walk ends, and the gait."""
    params = _params_dict(params)
    _, gait_kw = split_controller_params(params.get("controller"))
    gait = gait or default_gait(pp.steps, **{"final_hold": push_hold(pp),
                                              "com_height": pp.com_height, **gait_kw})
    base = make_setup(loaded, params, parts)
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


def push_plan(setup: WalkSetup, gait: R.GaitParams, pp: PushParams, face_x: float,
              dtype=jnp.float32) -> WalkPlan:
    """The :class:`WalkPlan` of scenario (c): walk, crouch and lean, reach, push, let go,
    stand up (see :class:`PushParams`). Right hand (index 1)."""
    m, rm = setup.model, setup.rmap
    S = R.num_swings(gait)
    tw = float(gait.init_hold) + S * (float(gait.ss_duration) + float(gait.ds_duration)) + float(
        gait.ds_duration)
    walked = int(gait.n_steps) * float(gait.step_length)
    kin = _start_kinematics(m, setup.state0.qpos)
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


def push_metrics(setup: WalkSetup, arrays: dict) -> dict:
    """Box displacement and right-hand contact force statistics of a push run."""
    qa = free_box_qadr(setup.model, setup.box_body)
    box = arrays["qpos"][:, qa:qa + 3]
    disp = float(np.linalg.norm(box[-1, :2] - box[0, :2]))
    f = np.linalg.norm(arrays["hand_force"][:, 1], axis=-1)
    touching = f > 1.0
    return {"object_displacement_m": disp, "peak_hand_force_n": float(f.max()),
            "mean_push_force_n": float(f[touching].mean()) if touching.any() else 0.0,
            "hand_contact_time_s": float(touching.sum() * DT * CONTROL_EVERY)}


def run_push(loaded, params=None, progress: bool = True, push: PushParams | None = None,
             parts: dict | None = None):
    """Scenario (c): walk ``push.steps`` steps to a free box (5 kg, 0.4 m cube, μ 0.5),
    touch its rear face with the right hand and push it (force control along the walking
    direction, impedance on the other axes), let go and stand up.

    Returns ``(arrays, summary)``; the summary adds ``object_displacement_m``,
    ``peak_hand_force_n``, ``mean_push_force_n`` to :func:`walk_metrics`' keys. In the fall
    check the pushing hand touching the box does not count (only near-horizontal contact
    surfaces are "ground")."""
    pp = push or PushParams()
    setup, gait, _, face_x = push_setup(loaded, pp, params, parts)
    gains = walk_gains(params)
    plan = push_plan(setup, gait, pp, face_x)
    duration = float(R.walk_duration(gait))
    logs, health, timing = simulate_walk(setup, gains, plan, duration, progress=progress,
                                    desc="push")
    arrays = walk_run_arrays(setup, plan, logs, health)
    summary = walk_metrics(setup, plan, gait, arrays, timing, False)
    summary.update(push_metrics(setup, arrays))
    summary.update(scenario="push", box_mass_kg=pp.box_mass, box_size_m=pp.box_size,
                   box_mu=pp.box_mu)
    return arrays, summary


def plot_push(arrays: dict, out_dir) -> list[Path]:
    """The walk plots plus ``hand_force.png``: right-hand contact force (norm and x) and the
    box's displacement over time (cf. paper Fig. 8)."""
    paths = plot_walk(arrays, out_dir)
    plt = _plt()
    t = np.asarray(arrays["time"])
    f = np.asarray(arrays["hand_force"])[:, 1]
    box = np.asarray(arrays["qpos"])[:, -7:-4]
    fig, axs = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
    axs[0].plot(t, np.linalg.norm(f, axis=-1), "C3", label="|F| on the hand")
    axs[0].plot(t, -f[:, 0], "C0", lw=0.9, label="push force on the box (x)")
    axs[0].set_ylabel("hand force [N]")
    axs[0].legend(fontsize=8)
    axs[0].set_title("Hand contact force while pushing the box (cf. paper Fig. 8)")
    axs[1].plot(t, box[:, 0] - box[0, 0], "C2")
    axs[1].set_ylabel("box x displacement [m]")
    axs[1].set_xlabel("time [s]")
    fig.tight_layout()
    p = Path(out_dir) / "hand_force.png"
    fig.savefig(p, dpi=130)
    plt.close(fig)
    return paths + [p]
