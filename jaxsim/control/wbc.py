"""Whole-body controller: task-space inverse dynamics on the floating-base model (the
paper's "Controller" block, section V).

One weighted least-squares problem per control tick, in the joint accelerations and the
contact forces at the stance-foot corner points::

    min_{q̈, β}  Σ_tasks w_i ‖J_i q̈ + J̇_i q̇ − a_i*‖² + r_q ‖q̈‖² + r_f ‖G β‖² + r_β ‖β‖²
    s.t.        M_B q̈ + h_B = J_Bᵀ (G β) + J_hBᵀ f_hand        (eq. (1), base rows: hard)
                β ≥ 0  (stance feet),  β = 0  (swing foot)       (friction pyramid)
                q̈_lo(q, q̇) ≤ q̈_L ≤ q̈_hi(q, q̇)                  (joint position limits)

then ``τ = M_L q̈ + h_L − J_Lᵀ (G β) − J_hLᵀ f_hand`` for the actuated rows, clipped to the
motor limits (``h`` = Coriolis + gravity − joint springs/dampers).

Actuators. A torque motor's ctrl is ``τ / gear``. A servo (position, velocity, or any
stateless actuator whose force is ``gain · ctrl + b0 + b1 L + b2 L̇``) is commanded by
inverting that law at the joint's state (:func:`actuator_controls`), and its torque bounds
``gear · (gain · ctrlrange + bias(q, q̇))`` ∩ ``gear · forcerange`` move with the state:
they enter the QP as linear rows in ``(q̈_L, β)`` (:func:`actuator_torque_rows`, solved by
a penalty on the rows that the plan without them, or a penalised plan, violates,
:func:`~jaxsim.control.box_qp.pdas_rows_qp`), so the planned
motion and contact forces are ones the saturated actuators can produce. The ctrl is held
for the control period while the servo's bias follows the moving joint; the controller
inverts the law at the state predicted ``lookahead`` s ahead under the planned
accelerations (the closed loop passes the period's mean,
:data:`jaxsim.control.closed_loop.SERVO_LOOKAHEAD`), which cancels the bias drift to
first order over the period.

Tasks (all world frame; PD laws of the form ``a* = a_ref + K_D (v_ref − v) + K_P (x_ref − x)``):

* **CoM** (3 rows): the paper's eq. (54) on each axis, plus optional DCM feedback and
  measured-ZMP feedback on the horizontal rows (``dcm_k``, ``zmp_k``).
* **Feet** (6 rows each, sole centre): a *swing* foot tracks its reference pose (position
  PD + orientation PD to ``R_z(yaw)``, i.e. a flat sole); a *stance* foot gets zero
  acceleration plus feedback on its **measured** drift — velocity damping and an
  orientation PD back to flat — so the sinking / sliding of the soft contact is damped
  rather than fought against a planned pose. Its weight switches with the contact flag.
* **Torso** (3 rows): the base link's orientation (roll/pitch/yaw target, world).
* **Joints** (one row per actuated joint): joint-space PD to a joint reference with a
  per-joint weight: the arm references (waving, arm swing) and the whole-body posture
  are this task with different weights.
* **Centroidal angular momentum** (3 rows): ``L̇_G* = −K_L L_G``; the vertical row (weight
  ``w_yaw_momentum``, switched by the command's ``yaw_compensation``) makes the arms swing
  against the legs' yaw moment; the horizontal rows are weak damping.
* **Hands** (3 rows each, optional): an impedance in acceleration form around a target
  point; with a measured hand contact force (wrist F/T), an admittance term
  ``K_F (F_des − F_meas)`` turns it into a force controller, and the measured force enters
  eq. (1) as a known external force.

Hard equality. The base acceleration is *eliminated* exactly: ``M_BB`` (6x6, SPD) gives
``q̈_B = M_BB⁻¹ (J_Bᵀ G β + J_hBᵀ f_hand − h_B − M_BL q̈_L)``, so every candidate
``x = (q̈_L, β)`` satisfies the base rows to round-off and the problem left is a QP with
simple bounds on β only.

Joint limits. A limited joint's acceleration is bounded so that holding it for
``limit_horizon`` keeps the joint ``limit_margin`` inside its range (simple bounds on
``q̈_L``, handled by the same QP; the bound interval is never empty).

Friction. Each corner point's force is ``f = Σ_e β_e (n + μ t_e)`` over the four edges of
an inscribed friction pyramid (``n``: the sole normal, ``t_e``: ± the sole's x / y axes;
``μ = gains.mu``, below the true μs for margin); ``β ≥ 0`` is unilaterality *and* the
friction cone at once. The swing foot's β have upper bound 0.

Solver. The bound-constrained QP ``min ½ xᵀHx + gᵀx, l ≤ x ≤ u`` (55 variables for the
built-in humanoid: 23 joint accelerations, 2 feet x 4 corners x 4 edges) is solved by a
**fixed number** (:data:`QP_ITERATIONS` = 8) of proximal primal-dual active-set
iterations (:func:`~jaxsim.control.box_qp.pdas_box_qp`, a semismooth Newton method: each iteration one
Cholesky factorisation of the masked, Jacobi-scaled ``H + εI``), warm-started from the
previous tick's solution and active set (the controller state). No data-dependent stop
and no ``while_loop``: it jits, vmaps and is differentiable (an unrolled ``fori_loop``)
w.r.t. every gain and the state; each iteration's solve is differentiated implicitly
(:func:`jaxsim.spd.implicit_step_solve`: one more solve with that iteration's factor), not
through the factorisation. Vmapped on the CPU, every solve of a tick is a library call of
at most :data:`jaxsim.spd.LAPACK_CHUNK` matrices, or none (the base's 6 x 6 block,
:func:`jaxsim.spd.unrolled_cholesky_solve`), so that a batch of any size runs. The
returned x is projected onto the bounds, so unilaterality, friction and the swing foot's
zero force hold exactly, and the base rows hold exactly by
elimination. From a cold start 8 iterations give the accelerations to a few per cent
and the net contact force to a few newtons of the float64 optimum (tests); warm-started
in a rollout they are closer. What the motion leaves undetermined — in double support
the inter-foot "squeeze" wrench and, per foot, how its wrench spreads over the corners —
is fixed only by the small force regularisation; those flat directions converge slowly
(they keep their warm-started values) and change the joint torques, not the motion.
(An ADMM/OSQP splitting with 40 iterations is 40–60 % off the optimum on cold starts and
leans entirely on the warm start.)

``J̇ q̇`` terms come from the RNEA pieces, not from ``jax.jvp``: the spatial bias
acceleration of each body ``a_b = Σ_k A[b,k] ṡ_k q̇_k`` (:func:`jaxsim.dynamics.
body_accelerations` with ``q̈ = 0``), and for a point ``a_O + α × p + ω × v_p``; the CoM's
is the mass-weighted sum over the bodies' CoMs. The momentum bias ``Ȧ_G q̇`` is the
total rate of momentum at ``q̈ = 0`` without gravity, read off the base rows of the
Coriolis forces (the base dofs move every body): ``f = c_B[0:3]``, moment about the base
origin ``R c_B[3:6]``, shifted to the CoM.

State estimation. The controller reads the true ``qpos``/``qvel`` (a perfect state
estimator) and, for the hands, the measured contact forces; nothing else of the physics.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import jax
import jax.numpy as jnp
import numpy as np

from jaxsim import dynamics, kinematics, spatial, spd
from jaxsim.control.box_qp import pdas_box_qp, pdas_rows_qp
from jaxsim.dynamics import body_accelerations
from jaxsim.kinematics import point_acceleration
from jaxsim.pytree import PyTreeNode, static_field
from jaxsim.types import ActuatorDynamics, JointType, Model
from jaxsim.errors import InputError, UnknownNameError

# --------------------------------------------------------------------------------------
# Gains (one pytree: every number a leaf)
# --------------------------------------------------------------------------------------


class WBCGains(PyTreeNode):
    """All controller numbers (leaves: ``grad``/``vmap`` reach them, new values never
    recompile). Units: stiffness 1/s², damping 1/s (they multiply errors in m or rad and
    give accelerations), weights dimensionless per (m/s²)² or (rad/s²)².

    CoM (eq. 54): ``com_kp``, ``com_kd`` (3,) per axis.
    DCM feedback on the CoM reference: ``dcm_k`` (-) adds ``dcm_k ω (ξ_ref − ξ)`` to the
    horizontal CoM acceleration, ``ξ = c + ċ/ω`` the measured DCM (0: off).
    ZMP feedback: ``zmp_k`` (-) adds ``zmp_k ω² (p − p_ref)`` to it, ``p`` the measured
    ZMP of the sole forces (eq. 51) and ``p_ref`` the reference ZMP: in the cart-table
    model ``p = c − c̈/ω²``, so a ZMP behind its reference means the CoM accelerates less
    than commanded, and the command is raised by that deficit (0: off; the term fades out
    as the sole force drops below the robot's weight).
    Swing foot: ``swing_kp``/``swing_kd`` (position), ``swing_kp_rot``/``swing_kd_rot``.
    Stance foot: ``stance_kd`` (damping of the measured sole velocity), ``stance_kp_rot``/
    ``stance_kd_rot`` (orientation back to flat), ``stance_kp`` (position pull towards the
    commanded foothold; 0 by default: only the drift *rate* is fought).
    Torso: ``torso_kp``, ``torso_kd``. Joints: ``joint_kp``, ``joint_kd`` (scalars; the
    per-joint weights come with the command). Momentum: ``momentum_kd`` (1/s).
    Hands: ``hand_kp``, ``hand_kd``, ``hand_kf`` (m/s² per N: admittance of the force loop).
    Weights: ``w_com``, ``w_swing``, ``w_stance``, ``w_torso``, ``w_joint`` (multiplies
    the command's per-joint weights), ``w_momentum`` (horizontal angular momentum rows),
    ``w_yaw_momentum`` (vertical row), ``w_hand``; regularisation ``r_qacc`` on ‖q̈‖²,
    ``r_force`` on ‖f‖² (N⁻², keeps the distribution even).
    Friction: ``mu`` of the controller's pyramid. Joint limits: ``limit_horizon`` (s) and
    ``limit_margin`` (rad) of the acceleration bounds that keep each limited joint inside
    its range. Solver: ``qp_prox`` (proximal weight ε of the active-set iterations, in
    Jacobi-scaled units).
    """

    com_kp: jax.Array = (60.0, 60.0, 100.0)
    com_kd: jax.Array = (15.0, 15.0, 20.0)
    dcm_k: float = 0.0
    zmp_k: float = 0.0
    swing_kp: float = 600.0
    swing_kd: float = 50.0
    swing_kp_rot: float = 400.0
    swing_kd_rot: float = 40.0
    stance_kp: float = 0.0
    stance_kd: float = 30.0
    stance_kp_rot: float = 100.0
    stance_kd_rot: float = 20.0
    torso_kp: float = 200.0
    torso_kd: float = 30.0
    joint_kp: float = 100.0
    joint_kd: float = 20.0
    momentum_kd: float = 5.0
    hand_kp: float = 100.0
    hand_kd: float = 20.0
    hand_kf: float = 0.03
    w_com: float = 100.0
    w_swing: float = 30.0
    w_stance: float = 1000.0
    w_torso: float = 10.0
    w_joint: float = 1.0
    w_momentum: float = 0.0
    w_yaw_momentum: float = 10.0
    w_hand: float = 10.0
    r_qacc: float = 1e-4
    r_force: float = 1e-6
    r_beta: float = 1e-5
    mu: float = 0.6
    limit_horizon: float = 0.2
    limit_margin: float = 0.03
    qp_prox: float = 1e-3

    def astype(self, dtype) -> WBCGains:
        """A copy with every field an array of ``dtype`` (tuples become vectors)."""
        return dataclasses.replace(self, **{
            f.name: jnp.asarray(getattr(self, f.name), dtype) for f in dataclasses.fields(self)})


def default_gains(dtype=jnp.float32, **overrides) -> WBCGains:
    """:class:`WBCGains` with array leaves of ``dtype`` (keyword overrides by name)."""
    g = WBCGains(**overrides)
    return g.astype(dtype)


GAIN_NAMES = tuple(f.name for f in dataclasses.fields(WBCGains))


def gains_from_dict(values: dict, dtype=jnp.float32) -> WBCGains:
    """:class:`WBCGains` from ``{name: value}`` (a parameter file's ``controller``
    section). Unknown names raise ``InputError`` naming them."""
    bad = [k for k in values if k not in GAIN_NAMES]
    if bad:
        raise InputError(f"unknown controller gain(s) {', '.join(map(repr, bad))} "
                         f"(known: {', '.join(GAIN_NAMES)})")
    return default_gains(dtype, **values)


# --------------------------------------------------------------------------------------
# The robot as the controller sees it (static indices + geometry leaves)
# --------------------------------------------------------------------------------------


class RobotMap(PyTreeNode):
    """Which bodies are feet, hands and torso, where the sole corners are, and how each
    actuator turns a command into joint torque.

    Leaves: ``sole_points`` (2, C, 3) sole corner points (foot frame, m; the force points);
    ``sole_centre`` (2, 3) their mean (foot frame, m); ``hand_point`` (2, 3) the hands'
    contact points (hand frame, m); ``tau_limit`` (nu, 2) state-independent joint-torque
    bounds (N m or N: ``gear · forcerange`` ∩ the joint's ``actuatorfrcrange``, and for a
    motor ∩ ``gear · gain · ctrlrange``); ``gear`` (nu,). The actuators' law as joint
    torque, ``τ = ctrl_gain · ctrl + bias_torque · (1, q, q̇)`` (MuJoCo's ``gear ·
    (gain · ctrl + b0 + b1 L + b2 L̇)`` with ``L = gear · q``): ``ctrl_gain`` (nu,)
    ``gear · gain`` (N m per unit of ctrl), ``bias_torque`` (nu, 3) ``gear · (b0,
    gear b1, gear b2)`` (N m, N m/rad, N m s/rad); ``ctrl_range`` (nu, 2) the ctrl
    bounds (±1e9 where unlimited). Static: body indices ``foot_bodies`` ([left, right]),
    ``hand_bodies``, ``torso_body`` (the floating base), ``act_dofs`` (dof of each
    actuator), ``act_qadr`` (qpos address of each actuator's joint), ``joint_dofs`` (the
    actuated, non-base dofs in qvel order = the joint task's rows), ``joint_names``,
    ``robot_bodies`` (the floating base's subtree: the robot's CoM and momentum leave out
    other free bodies of the scene, e.g. a box to push), ``servo`` (some actuator is not
    a unit-gain torque motor: its ctrl is found by inverting its law at the state, and
    its torque bounds depend on the state, :func:`actuator_torque_rows`)."""

    sole_points: jax.Array
    sole_centre: jax.Array
    hand_point: jax.Array
    tau_limit: jax.Array
    gear: jax.Array
    ctrl_gain: jax.Array
    bias_torque: jax.Array
    ctrl_range: jax.Array
    foot_bodies: tuple[int, int] = static_field(default=(0, 0))
    hand_bodies: tuple[int, int] = static_field(default=(0, 0))
    torso_body: int = static_field(default=1)
    act_dofs: tuple[int, ...] = static_field(default=())
    act_qadr: tuple[int, ...] = static_field(default=())
    joint_dofs: tuple[int, ...] = static_field(default=())
    joint_names: tuple[str, ...] = static_field(default=())
    robot_bodies: tuple[int, ...] = static_field(default=())
    servo: bool = static_field(default=False)

    @property
    def num_joints(self) -> int:
        return len(self.joint_dofs)

    def joint_index(self, name: str) -> int:
        """Row of joint ``name`` in the joint task / command arrays."""
        try:
            return self.joint_names.index(name)
        except ValueError:
            raise UnknownNameError(f"no actuated joint {name!r}; joints: {', '.join(self.joint_names)}")


def robot_map(model: Model, points, feet: Sequence[str] = ("l_foot", "r_foot"),
              hands: Sequence[str] = ("l_hand", "r_hand"),
              hand_points: Sequence[Sequence[float]] | None = None,
              sole_prefixes: Sequence[str] | None = None, dtype=None) -> RobotMap:
    """Build the :class:`RobotMap` of a floating-base model.

    ``points``: the scene's :class:`jaxsim.types.ContactPoints`; a foot's sole corners
    are its points (those whose name starts with ``sole_prefixes[i]`` when given, e.g.
    ``("contact_l", "contact_r")``, else all points on the foot body), which must be the
    same number per foot. ``hand_points`` (2, 3): contact point on each hand body (hand
    frame, m); default: the centre of the contact point (sphere) on each hand body, else
    the body origin.

    Every actuator must drive one hinge or slide joint with a force affine in ctrl and in
    the joint's state, ``gear · (gain · ctrl + b0 + b1 L + b2 L̇)`` (MuJoCo's motor,
    position and velocity actuators, and general ones with fixed gain, no or affine bias
    and no activation dynamics): the controller's joint torques are commanded through it
    (:func:`actuator_controls`). ``InputError`` naming a missing part, or the first
    actuator that pulls a tendon, has activation dynamics, drives another joint type,
    shares its joint with another actuator, or has zero gain."""
    topo = model.topo
    if not topo.floating_base:
        raise InputError("the whole-body controller needs a floating base (free joint on "
                         "body 1)")
    pulling = [a for a in range(topo.nu) if topo.actuator_drives_tendon(a)]
    if pulling:
        raise InputError(f"actuator {topo.actuator_names[pulling[0]]!r} pulls a tendon; the "
                         "whole-body controller allocates torques to joint actuators only")
    gain = np.asarray(model.actuator_gain, np.float64)
    bias = np.asarray(model.actuator_bias, np.float64)
    gear = np.asarray(model.actuator_gear, np.float64)
    driven = {}
    for a in range(topo.nu):
        name, j = topo.actuator_names[a], topo.actuator_joint[a]
        dyn = topo.actuator_dyntype[a]
        if dyn != ActuatorDynamics.NONE:
            raise InputError(f"actuator {name!r} has activation dynamics "
                             f"({ActuatorDynamics(dyn).name.lower()}, "
                             f"{topo.actuator_kind[a] if topo.actuator_kind else 'general'}); "
                             "the whole-body controller commands stateless actuators only")
        if topo.joint_type[j] not in (JointType.HINGE, JointType.SLIDE):
            raise InputError(f"actuator {name!r} drives joint {topo.joint_names[j]!r} of type "
                             f"{JointType(topo.joint_type[j]).name}; the whole-body controller "
                             "commands hinge and slide joint actuators only")
        if j in driven:
            raise InputError(f"actuators {driven[j]!r} and {name!r} both drive joint "
                             f"{topo.joint_names[j]!r}; the whole-body controller needs one "
                             "actuator per joint")
        driven[j] = name
        if gain[a] == 0.0 or gear[a] == 0.0:
            raise InputError(f"actuator {name!r} has zero gain or gear (gain {gain[a]:g}, "
                             f"gear {gear[a]:g}): no ctrl gives it a torque")
    bias = np.where(np.asarray(topo.actuator_biased, bool)[:, None], bias, 0.0)
    servo = bool(np.any(bias) or np.any(gain != 1.0))
    dtype = dtype or model.body_pos.dtype

    def bid(name, what):
        try:
            return topo.body_id(name)
        except KeyError:
            raise InputError(f"model has no {what} body {name!r}; bodies: "
                             f"{', '.join(topo.body_names[1:])}") from None

    fb = tuple(bid(n, "foot") for n in feet)
    hb = tuple(bid(n, "hand") for n in hands)
    pos = np.asarray(points.pos, np.float64)
    sole = []
    for i, b in enumerate(fb):
        if sole_prefixes is not None:
            idx = [k for k in points.indices(sole_prefixes[i]) if points.body[k] == b]
        else:
            idx = [k for k, pb in enumerate(points.body) if pb == b]
        if not idx:
            raise InputError(f"foot body {feet[i]!r} has no contact points")
        sole.append(pos[idx])
    if len({len(s) for s in sole}) != 1:
        raise InputError("both feet need the same number of sole contact points")
    sole = np.stack(sole)
    if hand_points is None:
        hp = []
        for b in hb:
            idx = [k for k, pb in enumerate(points.body) if pb == b]
            hp.append(pos[idx[0]] if idx else np.zeros(3))
        hand_points = np.stack(hp)
    act_dofs = tuple(int(topo.joint_dadr[j]) for j in topo.actuator_joint)
    joint_dofs = tuple(sorted(d for d in act_dofs if d >= 6))
    dof_name = {}
    for j, jt in enumerate(topo.joint_type):
        if jt in (JointType.HINGE, JointType.SLIDE):
            dof_name[int(topo.joint_dadr[j])] = topo.joint_names[j]
    lim = np.asarray(model.actuator_force_range, np.float64) * gear[:, None]
    lim = np.sort(lim, axis=1)
    jrange = np.asarray(model.jnt_actfrcrange, np.float64)[np.asarray(topo.actuator_joint)]
    lim = np.stack([np.maximum(lim[:, 0], jrange[:, 0]), np.minimum(lim[:, 1], jrange[:, 1])], 1)
    lim = np.where(np.isfinite(lim), lim, np.sign(lim) * 1e6)
    ctrl_range = np.asarray(model.actuator_ctrlrange, np.float64)
    ctrl_range = np.where(np.isfinite(ctrl_range), ctrl_range, np.sign(ctrl_range) * 1e9)
    bias_torque = gear[:, None] * bias * np.stack([np.ones_like(gear), gear, gear], 1)
    act_qadr = tuple(int(topo.joint_qadr[j]) for j in topo.actuator_joint)
    robot = tuple(b for b in range(1, topo.nbody) if topo.is_in_subtree(b, 1))
    f = lambda a: jnp.asarray(a, dtype)
    return RobotMap(f(sole), f(sole.mean(1)), f(np.asarray(hand_points, np.float64)), f(lim),
                    f(gear), f(gear * gain), f(bias_torque), f(ctrl_range), fb, hb, 1,
                    act_dofs, act_qadr, joint_dofs,
                    tuple(dof_name.get(d, f"dof{d}") for d in joint_dofs), robot, servo)


# --------------------------------------------------------------------------------------
# Commands (what the walking layer asks for at one tick)
# --------------------------------------------------------------------------------------


class WBCCommand(PyTreeNode):
    """Desired motion at one control tick (world frame, SI).

    ``com``/``com_vel``/``com_acc`` (3,); ``dcm_ref`` (2,) reference DCM, ``zmp_ref`` (2,)
    reference ZMP and ``omega`` () the LIPM ω (for the DCM and ZMP terms). Feet [left,
    right]: ``foot_pos``/``foot_vel``/``foot_acc`` (2, 3) sole centre;
    ``foot_yaw``/``foot_yaw_vel``/``foot_yaw_acc`` (2,); ``contact`` (2,) 1 = stance (forces
    allowed), 0 = swing. Torso: ``torso_rpy`` (3,) roll, pitch, yaw (rad; R = Rz Ry Rx) and
    ``torso_omega`` (3,) world rad/s. Joints: ``q_ref``/``qd_ref``/``qdd_ref`` (nj,) and
    ``joint_weight`` (nj,) per joint. ``yaw_compensation`` () in [0, 1] scales the vertical
    momentum row. Hands: ``hand_pos``/``hand_vel``/``hand_acc`` (2, 3) targets of the hand
    points, ``hand_weight`` (2,) (0: no hand task), ``hand_force`` (2, 3) desired force *on
    the environment* by each hand (N), ``hand_select`` (2, 3) in [0, 1] per world axis: 1
    makes that axis force-controlled (no position stiffness; admittance on the force error),
    0 position-controlled.
    """

    com: jax.Array
    com_vel: jax.Array
    com_acc: jax.Array
    dcm_ref: jax.Array
    zmp_ref: jax.Array
    omega: jax.Array
    foot_pos: jax.Array
    foot_vel: jax.Array
    foot_acc: jax.Array
    foot_yaw: jax.Array
    foot_yaw_vel: jax.Array
    foot_yaw_acc: jax.Array
    contact: jax.Array
    torso_rpy: jax.Array
    torso_omega: jax.Array
    q_ref: jax.Array
    qd_ref: jax.Array
    qdd_ref: jax.Array
    joint_weight: jax.Array
    yaw_compensation: jax.Array
    hand_pos: jax.Array
    hand_vel: jax.Array
    hand_acc: jax.Array
    hand_weight: jax.Array
    hand_force: jax.Array
    hand_select: jax.Array


class WBCState(PyTreeNode):
    """Controller memory: the previous tick's QP solution ``x`` and bound multipliers
    ``mu`` (the warm start: its active set is the first guess)."""

    x: jax.Array
    mu: jax.Array


class WBCOutput(PyTreeNode):
    """One tick's result: ``ctrl`` (nu,) motor commands (actuator force), ``tau`` (nj,)
    joint torques before clipping, ``qacc`` (nv,) planned accelerations, ``force`` (2, C, 3)
    planned corner forces (N, world), ``base_residual`` () ‖M_B q̈ + h_B − J_Bᵀ f‖ of
    the planned solution (≈ 0 by construction), ``qp_residual`` () the size of the last
    active-set step (scaled units; small when converged)."""

    ctrl: jax.Array
    tau: jax.Array
    qacc: jax.Array
    force: jax.Array
    base_residual: jax.Array
    qp_residual: jax.Array


def num_edges(rmap: RobotMap) -> int:
    return 2 * rmap.sole_points.shape[1] * 4


QP_ITERATIONS = 8
"""Fixed number of active-set iterations per tick."""


def cold_start_state(model: Model, rmap: RobotMap, dtype=None) -> WBCState:
    """Cold start (no active bound)."""
    dtype = dtype or model.body_pos.dtype
    n = rmap.num_joints + num_edges(rmap)
    return WBCState(jnp.zeros(n, dtype), jnp.zeros(n, dtype))


def robot_com(model: Model, rmap: RobotMap, kin) -> tuple[jax.Array, jax.Array]:
    """The robot's CoM (3,) m and its Jacobian (3, nv) (bodies of ``rmap.robot_bodies``
    only: other free bodies of the scene are not part of the robot)."""
    rb = np.asarray(rmap.robot_bodies)
    m = model.body_mass[rb]
    M = jnp.sum(m)
    com = jnp.einsum("b,bi->i", m, kin.body_com[rb]) / M
    J = kinematics.point_jacobian(model, kin, rb, kin.body_com[rb])[:, :3]
    return com, jnp.einsum("b,bij->ij", m, J) / M


def rpy_to_mat(rpy):
    """R = Rz(yaw) Ry(pitch) Rx(roll) (3, 3) from ``rpy`` (3,) rad."""
    r, p, y = rpy[0], rpy[1], rpy[2]
    ex = jnp.array([1.0, 0.0, 0.0], rpy.dtype)
    ey = jnp.array([0.0, 1.0, 0.0], rpy.dtype)
    ez = jnp.array([0.0, 0.0, 1.0], rpy.dtype)
    return (spatial.axis_angle_to_mat(ez, y) @ spatial.axis_angle_to_mat(ey, p)
            @ spatial.axis_angle_to_mat(ex, r))


def rotation_error(R_des, R):
    """World-frame rotation vector (rad) taking ``R`` to ``R_des``: ``log(R_des Rᵀ)``."""
    q = spatial.quat_mul(spatial.mat_to_quat(R_des), spatial.quat_conj(spatial.mat_to_quat(R)))
    return spatial.so3_log_quat(q)


# --------------------------------------------------------------------------------------
# The QP
# --------------------------------------------------------------------------------------


class TickQP(PyTreeNode):
    """The QP of one tick and what maps its solution back: ``min ½ xᵀHx + gᵀx``,
    ``lo ≤ x ≤ hi``, ``x = (q̈_L, β)``; ``q̈ = E x + e0``; generalised contact force
    ``JG β + JhT_f``; ``M``, ``h`` of eq. (1); ``Fmap`` x → corner forces (2·C·3)."""

    H: jax.Array
    g: jax.Array
    lo: jax.Array
    hi: jax.Array
    E: jax.Array
    e0: jax.Array
    M: jax.Array
    h: jax.Array
    JG: jax.Array
    JhT_f: jax.Array
    Fmap: jax.Array
    prox: jax.Array


SATURATION_PASSES = 2
"""Penalised passes over the actuator torque bounds of a servo-driven robot after the QP
without them (:func:`~jaxsim.control.box_qp.pdas_rows_qp`), each of ``iterations`` active-set iterations."""
SATURATION_PENALTY = 1000.0
"""Penalty weight ρ of the torque-bound rows in Jacobi-scaled units (each row normalised,
:func:`~jaxsim.control.box_qp.pdas_rows_qp`)."""


def solve(model: Model, rmap: RobotMap, gains: WBCGains, cmd: WBCCommand, qpos, qvel,
          state: WBCState, hand_force_measured=None, iterations: int = QP_ITERATIONS,
          zmp_measured=None, lookahead=0.0):
    """One control tick: the task-space inverse dynamics QP (module docstring).

    ``qpos`` (nq,), ``qvel`` (nv,): the measured (true) state, MuJoCo layout.
    ``hand_force_measured`` (2, 3) N: contact force *on* each hand from the environment
    (world; ``None``: zero) — enters eq. (1) as a known external force and closes the hand
    force loop. ``zmp_measured``: ``(p (2,) m, F_z () N)``, the measured ZMP of the sole
    forces and their total vertical force (``None``: no ZMP feedback). ``iterations``
    (static): fixed number of QP iterations. ``lookahead`` (s): for a servo-driven robot
    (``rmap.servo``), how far ahead of the measured state the servos' state-dependent
    force is predicted (:func:`actuator_controls`; the mean of the control period over
    which the command is held); motors ignore it. Returns ``(WBCOutput, WBCState)``.

    Motors (``not rmap.servo``): the QP, then the torques clipped to ``rmap.tau_limit``,
    ``ctrl = τ / gear``. Servos: the QP with the actuators' torque bounds at the predicted
    state as constraints (:func:`actuator_torque_rows`, :func:`solve_qp_saturated`), then
    ``ctrl`` from inverting each actuator's law (:func:`actuator_controls`)."""
    qp = build_qp(model, rmap, gains, cmd, qpos, qvel, hand_force_measured, zmp_measured)
    if not rmap.servo:
        x, new_state, res = solve_qp(qp, state, iterations)
        return finish(model, rmap, qp, x, res), new_state
    rows = actuator_torque_rows(rmap, qp, qpos, qvel, lookahead)
    x, new_state, res = solve_qp_saturated(qp, rows, state, iterations)
    return finish(model, rmap, qp, x, res, qpos, qvel, lookahead), new_state


def solve_qp(qp: TickQP, state: WBCState, iterations: int = QP_ITERATIONS):
    """The tick's QP by :func:`~jaxsim.control.box_qp.pdas_box_qp`, warm-started from ``state``. Returns
    ``(x, new_state, residual)``."""
    x, mu, res = pdas_box_qp(qp.H, qp.g, qp.lo, qp.hi, state.x, state.mu, iterations,
                              qp.prox)
    return x, WBCState(x, mu), res


def predicted_actuator_state(rmap: RobotMap, qpos, qvel, qacc, lookahead):
    """Each actuator's joint position (rad or m) and velocity (nu,) ``lookahead`` s ahead
    at constant acceleration ``qacc`` (nv,): ``q + s q̇ + ½ s² q̈``, ``q̇ + s q̈``."""
    q, v = qpos[np.asarray(rmap.act_qadr)], qvel[np.asarray(rmap.act_dofs)]
    a = qacc[np.asarray(rmap.act_dofs)]
    s = jnp.asarray(lookahead, qvel.dtype)
    return q + s * v + 0.5 * s ** 2 * a, v + s * a


def actuator_torque_bounds(rmap: RobotMap, q, v):
    """Joint-torque bounds (nu, 2) N m or N of each actuator at joint positions ``q`` and
    velocities ``v`` (nu,): ``ctrl_gain · ctrl_range + bias_torque · (1, q, v)`` (ordered
    by the gain's sign) intersected with ``tau_limit`` (forcerange, actuatorfrcrange)."""
    bias = rmap.bias_torque[:, 0] + rmap.bias_torque[:, 1] * q + rmap.bias_torque[:, 2] * v
    span = rmap.ctrl_gain[:, None] * rmap.ctrl_range
    lo = jnp.maximum(jnp.min(span, 1) + bias, rmap.tau_limit[:, 0])
    hi = jnp.minimum(jnp.max(span, 1) + bias, rmap.tau_limit[:, 1])
    return jnp.stack([lo, jnp.maximum(lo, hi)], 1)


def actuator_controls(rmap: RobotMap, tau, q, v):
    """The ctrl (nu,) that makes each actuator give joint torque ``tau`` (nu,) N m at
    joint positions ``q`` and velocities ``v`` (nu,): ``τ`` clipped to
    :func:`actuator_torque_bounds`, then MuJoCo's law ``τ = gear (gain ctrl + b0 + b1 L +
    b2 L̇)``, ``L = gear q``, solved for ctrl (``ctrl_gain``, ``bias_torque``), clipped to
    ``ctrl_range`` (round-off). A motor's is ``τ / gear``; a position servo's (gain
    kp, bias ``(0, −kp, −kv)``) the set-point ``L + (τ / gear + kv L̇) / kp``."""
    b = actuator_torque_bounds(rmap, q, v)
    tau = jnp.clip(tau, b[:, 0], b[:, 1])
    bias = rmap.bias_torque[:, 0] + rmap.bias_torque[:, 1] * q + rmap.bias_torque[:, 2] * v
    ctrl = (tau - bias) / rmap.ctrl_gain
    return jnp.clip(ctrl, rmap.ctrl_range[:, 0], rmap.ctrl_range[:, 1])


def actuator_torques(rmap: RobotMap, ctrl, q, v):
    """The joint torque (nu,) N m or N each actuator gives for ``ctrl`` (nu,) at joint
    positions ``q`` and velocities ``v`` (nu,): MuJoCo's law ``ctrl_gain · ctrl +
    bias_torque · (1, q, v)`` within ``tau_limit`` (the inverse of
    :func:`actuator_controls` inside the bounds)."""
    b = rmap.bias_torque
    tau = rmap.ctrl_gain * ctrl + b[:, 0] + b[:, 1] * q + b[:, 2] * v
    return jnp.clip(tau, rmap.tau_limit[:, 0], rmap.tau_limit[:, 1])


def actuator_torque_rows(rmap: RobotMap, qp: TickQP, qpos, qvel, lookahead=0.0):
    """The actuators' torque bounds as linear rows in the QP's ``x = (q̈_L, β)``:
    ``lo ≤ A x + c ≤ hi`` (2 nu rows, N m). First the joint torques
    ``τ(x) = (M q̈ + h − Jᵀ G β − J_hᵀ f_hand)`` on the actuated dofs within ``tau_limit``
    (forcerange, actuatorfrcrange); then the part the ctrl must supply,
    ``τ(x) − bias_torque · (1, q̄, v̄)`` within ``ctrl_gain · ctrl_range``, with the servo
    bias at the state ``lookahead`` s ahead under the planned acceleration
    (:func:`predicted_actuator_state`: affine in ``q̈``, so the rows stay linear).
    Returns ``(A (2nu, n), c, lo, hi)``."""
    nj = rmap.num_joints
    ad = np.asarray(rmap.act_dofs)
    MEa = (qp.M @ qp.E)[ad]
    T = MEa.at[:, nj:].add(-qp.JG[ad])
    t0 = (qp.M @ qp.e0 + qp.h - qp.JhT_f)[ad]
    q, v = qpos[np.asarray(rmap.act_qadr)], qvel[ad]
    s = jnp.asarray(lookahead, qvel.dtype)
    c0, c1, c2 = rmap.bias_torque[:, 0], rmap.bias_torque[:, 1], rmap.bias_torque[:, 2]
    per_acc = 0.5 * s ** 2 * c1 + s * c2  # bias torque per unit planned acceleration
    b_const = c0 + c1 * (q + s * v) + c2 * v
    U = T - per_acc[:, None] * qp.E[ad]
    u0 = t0 - b_const - per_acc * qp.e0[ad]
    span = rmap.ctrl_gain[:, None] * rmap.ctrl_range
    A = jnp.concatenate([T, U], 0)
    c = jnp.concatenate([t0, u0])
    lo = jnp.concatenate([rmap.tau_limit[:, 0], jnp.min(span, 1)])
    hi = jnp.concatenate([rmap.tau_limit[:, 1], jnp.max(span, 1)])
    return A, c, lo, hi


def solve_qp_saturated(qp: TickQP, rows, state: WBCState, iterations: int = QP_ITERATIONS,
                       passes: int = SATURATION_PASSES, penalty: float = SATURATION_PENALTY):
    """The tick's QP with the general linear rows ``lo ≤ A x + c ≤ hi`` (the actuator
    torque bounds, :func:`actuator_torque_rows`) by :func:`~jaxsim.control.box_qp.pdas_rows_qp`, warm-started
    from ``state``. Returns ``(x, new_state, residual)``."""
    A, c, lo, hi = rows
    x, mu, res = pdas_rows_qp(qp.H, qp.g, qp.lo, qp.hi, A, c, lo, hi, state.x, state.mu,
                              iterations, passes, qp.prox, penalty)
    return x, WBCState(x, mu), res


def finish(model: Model, rmap: RobotMap, qp: TickQP, x, res, qpos=None, qvel=None,
           lookahead=0.0) -> WBCOutput:
    """Torques from a QP solution ``x``: ``τ = M q̈ + h − Jᵀ f`` on the actuated rows;
    motors: clipped to the motor limits, ``ctrl = τ / gear``; servos (``rmap.servo``,
    state ``qpos``/``qvel`` given): ``ctrl`` from :func:`actuator_controls` at the
    state ``lookahead`` s ahead under the planned accelerations."""
    nj = rmap.num_joints
    C = rmap.sole_points.shape[1]
    qacc = qp.E @ x + qp.e0
    beta = x[nj:]
    fcorner = (qp.Fmap @ x).reshape(2, C, 3)
    tau_full = qp.M @ qacc + qp.h - (qp.JG @ beta + qp.JhT_f)
    base_res = jnp.linalg.norm(tau_full[:6])
    tau_j = tau_full[np.asarray(rmap.joint_dofs)]
    tau_act = tau_full[np.asarray(rmap.act_dofs)]
    if rmap.servo:
        q, v = predicted_actuator_state(rmap, qpos, qvel, qacc, lookahead)
        ctrl = actuator_controls(rmap, tau_act, q, v)
    else:
        ctrl = jnp.clip(tau_act, rmap.tau_limit[:, 0], rmap.tau_limit[:, 1]) / rmap.gear
    return WBCOutput(ctrl, tau_j, qacc, fcorner, base_res, res)


def build_qp(model: Model, rmap: RobotMap, gains: WBCGains, cmd: WBCCommand, qpos, qvel,
             hand_force_measured=None, zmp_measured=None) -> TickQP:
    """Assemble the tick's QP (tasks, eliminated base rows, bounds): :class:`TickQP`."""
    topo = model.topo
    dt = qvel.dtype
    nv = topo.nv
    jd = np.asarray(rmap.joint_dofs)
    nj = len(jd)
    C = rmap.sole_points.shape[1]
    g_ = lambda x: jnp.asarray(x, dt)

    kin = kinematics.forward_kinematics(model, qpos)
    M = dynamics.mass_matrix(model, kin)
    cor = dynamics.coriolis_forces(model, kin, qvel)
    com, Jcom = robot_com(model, rmap, kin)
    rb = np.asarray(rmap.robot_bodies)
    m_robot = jnp.sum(model.body_mass[rb])
    # gravity acts at the body CoMs: g(q) = -Σ m_b J_bᵀ g = -m Jcomᵀ g (no second RNEA;
    # rows of other free bodies are never used)
    grav = -m_robot * (Jcom.T @ model.gravity)
    h = cor + grav - dynamics.passive_forces(model, qpos, qvel)
    V = kinematics.body_velocities(model, kin, qvel)
    A0 = body_accelerations(model, kin, qvel, jnp.zeros_like(qvel))  # J̇q̇ pieces

    rows_J, rows_b, rows_w = [], [], []

    def task(J, a_star, bias, w):
        rows_J.append(J)
        rows_b.append(a_star - bias)
        rows_w.append(jnp.broadcast_to(g_(w), (J.shape[0],)))

    # ---- CoM (eq. 54, + optional DCM term)
    vcom = Jcom @ qvel
    mb = model.body_mass[rb]
    acc_bodies = point_acceleration(V[rb], A0[rb], kin.body_com[rb])  # (nrobot, 3)
    com_bias = jnp.einsum("b,bi->i", mb, acc_bodies) / m_robot
    kp, kd = g_(gains.com_kp), g_(gains.com_kd)
    a_com = cmd.com_acc + kd * (cmd.com_vel - vcom) + kp * (cmd.com - com)
    xi = com[:2] + vcom[:2] / cmd.omega
    a_com = a_com.at[:2].add(gains.dcm_k * cmd.omega * (cmd.dcm_ref - xi))
    if zmp_measured is not None:
        p, fz = zmp_measured
        load = jnp.clip(fz / (m_robot * jnp.linalg.norm(model.gravity)), 0.0, 1.0)
        a_com = a_com.at[:2].add(gains.zmp_k * load * cmd.omega ** 2 * (p - cmd.zmp_ref))
    task(Jcom, a_com, com_bias, gains.w_com)

    # ---- feet
    fb = np.asarray(rmap.foot_bodies)
    Rf = kin.body_rot[fb]  # (2, 3, 3)
    pc = kin.body_pos[fb] + jnp.einsum("fij,fj->fi", Rf, rmap.sole_centre)  # (2, 3)
    Jf = kinematics.point_jacobian(model, kin, fb, pc)  # (2, 6, nv)
    vf = jnp.einsum("fij,j->fi", Jf, qvel)  # (2, 6) [lin; ang]
    bias_lin = point_acceleration(V[fb], A0[fb], pc)
    bias_ang = A0[fb][:, :3]
    ez = jnp.array([0.0, 0.0, 1.0], dt)
    R_des = jax.vmap(lambda y: rpy_to_mat(jnp.stack([0.0 * y, 0.0 * y, y])))(cmd.foot_yaw)
    e_rot = jax.vmap(rotation_error)(R_des, Rf)  # (2, 3)
    w_des = cmd.foot_yaw_vel[:, None] * ez
    al_des = cmd.foot_yaw_acc[:, None] * ez
    a_sw_lin = (cmd.foot_acc + gains.swing_kd * (cmd.foot_vel - vf[:, :3])
                + gains.swing_kp * (cmd.foot_pos - pc))
    a_sw_ang = al_des + gains.swing_kd_rot * (w_des - vf[:, 3:]) + gains.swing_kp_rot * e_rot
    a_st_lin = -gains.stance_kd * vf[:, :3] + gains.stance_kp * (cmd.foot_pos - pc)
    a_st_ang = -gains.stance_kd_rot * vf[:, 3:] + gains.stance_kp_rot * e_rot
    c = cmd.contact[:, None]
    a_lin = c * a_st_lin + (1 - c) * a_sw_lin
    a_ang = c * a_st_ang + (1 - c) * a_sw_ang
    w_foot = cmd.contact * gains.w_stance + (1 - cmd.contact) * gains.w_swing
    for i in range(2):
        task(Jf[i], jnp.concatenate([a_lin[i], a_ang[i]]),
             jnp.concatenate([bias_lin[i], bias_ang[i]]), w_foot[i])

    # ---- torso orientation
    tb = rmap.torso_body
    Jt = kinematics.point_jacobian(model, kin, tb, kin.body_pos[tb])[3:]
    wt = Jt @ qvel
    e_t = rotation_error(rpy_to_mat(cmd.torso_rpy), kin.body_rot[tb])
    task(Jt, gains.torso_kp * e_t + gains.torso_kd * (cmd.torso_omega - wt), A0[tb][:3],
         gains.w_torso)

    # ---- joints (arms, posture)
    qa = np.asarray([topo.dof_qpos_index(d) for d in jd])
    Jq = jnp.zeros((nj, nv), dt).at[np.arange(nj), jd].set(1.0)
    a_q = cmd.qdd_ref + gains.joint_kd * (cmd.qd_ref - qvel[jd]) + gains.joint_kp * (
        cmd.q_ref - qpos[qa])
    rows_J.append(Jq)
    rows_b.append(a_q)
    rows_w.append(gains.w_joint * cmd.joint_weight)

    # ---- centroidal angular momentum
    AGfull = dynamics.centroidal_momentum_matrix(model, kin)
    # about the robot's CoM (the scene's CoM differs when other free bodies exist); the
    # columns of other bodies' dofs never enter (E has no rows for them)
    c_all = kinematics.center_of_mass(model, kin)
    AG = AGfull[3:] + jnp.cross(c_all - com, AGfull[:3].T).T
    AG = AG * jnp.asarray(_robot_dof_mask(topo, rmap), dt)
    LG = AG @ qvel
    Rb = kin.body_rot[tb]
    lin_rate, ang_rate_base = cor[0:3], Rb @ cor[3:6]
    am_bias = ang_rate_base + jnp.cross(kin.body_pos[tb] - com, lin_rate)
    w_am = jnp.stack([gains.w_momentum, gains.w_momentum,
                      gains.w_yaw_momentum * cmd.yaw_compensation])
    rows_J.append(AG)
    rows_b.append(-gains.momentum_kd * LG - am_bias)
    rows_w.append(w_am)

    # ---- hands
    hb = np.asarray(rmap.hand_bodies)
    Rh = kin.body_rot[hb]
    ph = kin.body_pos[hb] + jnp.einsum("hij,hj->hi", Rh, rmap.hand_point)
    Jh = kinematics.point_jacobian(model, kin, hb, ph)[:, :3]  # (2, 3, nv)
    vh = jnp.einsum("hij,j->hi", Jh, qvel)
    hbias = point_acceleration(V[hb], A0[hb], ph)
    f_meas = (jnp.zeros((2, 3), dt) if hand_force_measured is None
              else jnp.asarray(hand_force_measured, dt))
    # hybrid impedance / force law per world axis: position PD on the unselected axes,
    # admittance K_F (F_des - F_env) on the selected ones (F_env = -f_meas: f_meas is the
    # force ON the hand), damping towards the reference velocity on all.
    sel = cmd.hand_select
    a_h = (cmd.hand_acc + gains.hand_kd * (cmd.hand_vel - vh)
           + (1.0 - sel) * gains.hand_kp * (cmd.hand_pos - ph)
           + sel * gains.hand_kf * (cmd.hand_force + f_meas))
    for i in range(2):
        task(Jh[i], a_h[i], hbias[i], gains.w_hand * cmd.hand_weight[i])

    J = jnp.concatenate(rows_J, 0)
    b = jnp.concatenate(rows_b, 0)
    w = jnp.concatenate(rows_w, 0)

    # ---- contact forces: corner points, pyramid edges
    pts = kin.body_pos[fb][:, None, :] + jnp.einsum("fij,fcj->fci", Rf, rmap.sole_points)
    Jp = _corner_jacobians(model, kin, fb, pts).reshape(2 * C * 3, nv)
    n_f = Rf[:, :, 2]  # sole normals (2, 3)
    tx, ty = Rf[:, :, 0], Rf[:, :, 1]
    mu = g_(gains.mu)
    edges = jnp.stack([n_f + mu * tx, n_f - mu * tx, n_f + mu * ty, n_f - mu * ty], 1)  # (2,4,3)
    ne = 2 * C * 4
    B = _force_map(edges, C)  # (2·C·3, ne): β -> corner forces
    JG = Jp.T @ B  # (nv, ne): generalised force per unit β
    JhT_f = jnp.einsum("hin,hi->n", Jh, f_meas)  # measured hand forces (known external)

    # ---- eliminate the base: q̈ = E x + e0, x = (q̈_L, β)
    MBB, MBL = M[:6, :6], M[:6, jd]
    # (one 6 x 6 solve written out: no LAPACK call, whatever the vmapped batch)
    base = spd.unrolled_cholesky_solve(
        MBB, jnp.concatenate([-MBL, JG[:6], (JhT_f[:6] - h[:6])[:, None]], 1))
    E = jnp.zeros((nv, nj + ne), dt)
    E = E.at[:6].set(base[:, :-1])
    E = E.at[jd, np.arange(nj)].set(1.0)
    e0 = jnp.zeros(nv, dt).at[:6].set(base[:, -1])

    JE = J @ E
    r = J @ e0 - b
    Wsq = w[:, None] * JE
    H = JE.T @ Wsq
    g = Wsq.T @ r
    # regularisation: ‖q̈‖² (all dofs) and ‖f‖² (the corner forces)
    H = H + gains.r_qacc * (E.T @ E)
    g = g + gains.r_qacc * (E.T @ e0)
    Fmap = jnp.concatenate([jnp.zeros((2 * C * 3, nj), dt), B], 1)
    H = H + gains.r_force * (Fmap.T @ Fmap)
    # β itself: the 4 edges of a corner span 3-D, so one combination per corner gives no
    # force; this makes H positive definite (and keeps forces inside the cone)
    H = H.at[nj:, nj:].add(gains.r_beta * jnp.eye(ne, dtype=dt))
    H = 0.5 * (H + H.T)

    big = g_(1e9)
    # joint position limits as acceleration bounds: a constant q̈ over the horizon h keeps
    # q inside [lo + m, hi - m] (hi_b - lo_b = 2 (range - 2m)/h² > 0: always feasible)
    hzn, mrg = gains.limit_horizon, gains.limit_margin
    jl = np.asarray([topo.dof_joint[d] for d in jd])
    limited = np.asarray([topo.joint_limited[j] for j in jl])
    rng = model.jnt_range[jl]
    qj, vj = qpos[qa], qvel[jd]
    qlo_b = 2.0 * (rng[:, 0] + mrg - qj - vj * hzn) / hzn ** 2
    qhi_b = 2.0 * (rng[:, 1] - mrg - qj - vj * hzn) / hzn ** 2
    qlo_b = jnp.where(limited, jnp.maximum(qlo_b, -big), -big)
    qhi_b = jnp.where(limited, jnp.minimum(qhi_b, big), big)
    lo = jnp.concatenate([qlo_b, jnp.zeros(ne, dt)])
    stance = jnp.repeat(cmd.contact, C * 4)
    hi = jnp.concatenate([qhi_b, jnp.where(stance > 0.5, big, 0.0)])
    return TickQP(H, g, lo, hi, E, e0, M, h, JG, JhT_f, Fmap, g_(gains.qp_prox))


def _corner_jacobians(model, kin, fb, pts):
    """Linear Jacobians (2, C, 3, nv) of the sole corner points."""
    C = pts.shape[1]
    bodies = np.repeat(np.asarray(fb), C)
    J = kinematics.point_jacobian(model, kin, bodies, pts.reshape(-1, 3))[:, :3]
    return J.reshape(2, C, 3, -1)


def _force_map(edges, C: int):
    """(2·C·3, 2·C·4) block-diagonal map from edge coefficients β (foot, corner, edge) to
    corner forces (foot, corner, xyz): every corner of foot f uses that foot's 4 edges."""
    I2 = jnp.eye(2, dtype=edges.dtype)
    IC = jnp.eye(C, dtype=edges.dtype)
    return jnp.einsum("fg,cd,fei->fcigde", I2, IC, edges).reshape(2 * C * 3, 2 * C * 4)


def _robot_dof_mask(topo, rmap: RobotMap) -> np.ndarray:
    """(nv,) 1 for the dofs that move robot bodies."""
    mask = np.asarray(topo.body_dof_mask)[np.asarray(rmap.robot_bodies)]
    return (mask.sum(0) > 0).astype(np.float64)

