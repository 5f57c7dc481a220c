"""Actuators (MuJoCo's gain/bias law), motor dynamics, joint friction, joint limits,
disturbances and external shoves.

**MuJoCo's actuator model** computes every actuator's force, always (with or without
:class:`ActuatorParams`): for actuator ``a`` with length ``L = gear · q`` (a joint's hinge
or slide coordinate, or ``gear ·`` its fixed tendon's length) and velocity ``L̇``,

    force = clip(gain · u + b0 + b1 · L + b2 · L̇, forcerange)   (:func:`actuator_forces`)
    qfrc_actuator = clip(Σ_a m_a force_a, jnt_actfrcrange)        (:func:`actuator_generalized_forces`)

with ``u`` the control clamped to ``ctrlrange``, or, for an actuator with activation
dynamics, its activation ``act`` (``State.act``; with ``actearly`` the activation at the
end of the step, :func:`next_activations`). The activation's rate is ``ctrl``
(``integrator``) or ``(ctrl − act) / τ`` (``filter``, ``filterexact``;
:func:`activation_rates`); every integrator advances it as MuJoCo does (clamped to
``actrange``; ``filterexact`` by the exact exponential step). ``motor`` (gain 1, no
bias), ``position`` (gain kp, bias ``(0, −kp, −kv)``), ``velocity``
(gain kv, bias ``(0, 0, −kv)``), ``intvelocity`` (a position servo on an integrator's
activation) and ``general`` actuators with fixed gain and no or affine bias are this law;
:mod:`jaxsim.load` refuses muscles and user dynamics, gains and biases by name. All its
numbers are array leaves of :class:`~jaxsim.types.Model` (``actuator_gain``,
``actuator_bias``, ``actuator_timeconst``, ``actuator_ctrlrange``,
``actuator_forcerange``, ``actuator_actrange``, ``jnt_actfrcrange``); the servo gains are
named parameters of :func:`jaxsim.params.apply` (``kp:ACTUATOR``, ``kv:ACTUATOR``).

**The paper's motor model** adds to it, when a scene has :class:`ActuatorParams`: its
saturation ``torque_limit`` clamps each actuator's force after ``forcerange`` (default
:attr:`~jaxsim.types.Model.actuator_force_range`, which for a motor is
``forcerange ∩ gain × ctrlrange``: for a unit-gain motor the old bound on ``ctrl``, so
nothing changes there), and the friction, disturbance and limit forces below are added
to ``qfrc_actuator``. Without :class:`ActuatorParams` MuJoCo's law alone applies.

The paper's motor equation (under eq. 1), ``J_m q̈_m = τ_m − τ_fric − τ_dis``, is folded into
the joint space of eq. (1) through the gear ratio ``N`` (``q_m = N q``, joint torque
``N τ_m``):

    (M(q) + diag(N² J_m)) q̈ + c + g = N sat(τ_m) − τ_fric − τ_dis + τ_limit + passive + Jᵀ F

* The rotor inertia reflected through the gear is the joint **armature** ``N² J_m``
  (:func:`reflected_armature`, :func:`set_rotor_inertia`); it lives in
  ``Model.dof_armature`` and so is already on the diagonal of
  :func:`jaxsim.dynamics.mass_matrix` (as in MuJoCo). Nothing here adds inertia.
* Everything else is a generalized force (nv,) returned by :func:`joint_forces`, to be
  added to the right-hand side of ``M q̈ + c + g = qfrc + ...``, i.e. passed (together with
  :func:`jaxsim.dynamics.passive_forces`) as ``qfrc`` to
  :func:`jaxsim.dynamics.forward_dynamics`. A positive entry accelerates its dof in the
  positive direction.

Sign conventions of :func:`joint_forces` (all joint-side, per dof, SI: N m for hinges, N for
slides; rad/s or m/s for velocities):

    qfrc = qfrc_actuator (with sat = torque_limit)        # MuJoCo's law: dofs, or tendons
           − (coulomb ⊙ φ(q̇ / width) + viscous ⊙ q̇)      # friction, opposes q̇
           − τ_dis(t)                                     # disturbance, as in the motor eq.
           + τ_limit(q, q̇)                                # joint/tendon-limit spring-damper

with ``m`` the actuators' moment arms (:func:`actuator_moments`: a joint actuator's dof, a
tendon actuator's tendon Jacobian row, :mod:`jaxsim.tendon`), where ``φ = tanh`` when
``width > 0`` (smooth) and ``φ = sign`` when ``width == 0`` (hard),
and ``τ_dis(t) = dist_const + dist_amp sin(2π dist_freq t + dist_phase)`` (+ an optional
array passed in). Friction and disturbance parameters are **joint-side** values; a motor-side
friction torque ``τ_fric,m`` maps to ``N τ_fric,m`` at the joint.

Viscous friction defaults to 0 because MuJoCo's joint ``damping`` (``Model.dof_damping``)
is already applied by :func:`jaxsim.dynamics.passive_forces`; Coulomb friction defaults to
MuJoCo's ``frictionloss`` (which :mod:`jaxsim.dynamics` does not apply). Note the difference:
MuJoCo imposes ``frictionloss`` as a velocity-level constraint that can hold a joint at rest
(true stiction); here it is a force law of the velocity only, so a joint at rest under a
small load creeps (smooth) or chatters at the step scale around ``q̇ = 0`` (hard:
``sign(0) = 0``, the friction switches sign every step while ``|q̇|`` stays at the level of
``dt · coulomb / inertia``). Prefer the smooth law for gradients and stiff contact; keep
``width`` large enough for the explicit step (see
:func:`jaxsim.stable_step.joint_stable_timestep`: near zero
velocity the smooth law acts as a damper of ``coulomb / width``).

Joint limits are one-sided spring-dampers on limited hinge and slide joints only, active
outside ``Model.jnt_range`` (compared with ``qpos`` directly, as MuJoCo does): below the lower
limit ``τ = max(0, k (lo − q) − d q̇)``, above the upper limit ``τ = min(0, k (hi − q) − d q̇)``:
the force only ever pushes back towards the range, and the damper never pulls the joint
further out while it returns (the same clamp as the contact normal force). A limited fixed
tendon gets the same law on its length ``L`` against ``Model.tendon_range`` (gains
``tendon_limit_stiffness``/``tendon_limit_damping``), a force ``f`` along the tendon applied
as ``Jᵀ f`` (:mod:`jaxsim.tendon`); MuJoCo makes both limits constraints.

External shoves (:class:`Shove`, :func:`shove_forces`) are world-frame forces on a point of a
body for a time window, returned as per-body spatial forces for the ``external_forces``
argument of :mod:`jaxsim.dynamics`.

All parameters are array leaves: ``jit`` specialises only on the model topology, ``vmap`` and
``grad`` reach every number.
"""

from __future__ import annotations


import jax
import jax.numpy as jnp
import numpy as np

from jaxsim import indexing, spatial, tendon
from jaxsim.kinematics import Kinematics, point_jacobian, point_position
from jaxsim.errors import InputError
from jaxsim.types import (ACTUATOR_FIELDS, ActuatorDynamics, ActuatorParams, JointType, Model,
                          Shove)

__all__ = [
    "ActuatorParams",
    "Shove",
    "activation_rates",
    "actuator_force_slopes",
    "actuator_forces",
    "actuator_generalized_forces",
    "actuator_lengths",
    "actuator_moments",
    "actuator_params_from_model",
    "actuator_velocities",
    "clamped_controls",
    "disturbance_torques",
    "friction_forces",
    "joint_actuator_forces",
    "joint_actuators",
    "joint_force_slopes",
    "joint_forces",
    "joint_limit_forces",
    "limited_joints",
    "limited_tendons",
    "make_shoves",
    "next_activations",
    "reflected_armature",
    "saturated_actuator_forces",
    "set_rotor_inertia",
    "shove_forces",
    "shove_generalized_forces",
    "tendon_actuators",
    "tendon_limit_forces",
    "tendon_limit_slopes",
    "transmitted_forces",
    "validate_actuator_params",
]


# --------------------------------------------------------------------------------------
# Parameters
# --------------------------------------------------------------------------------------
DEFAULT_FRICTION_WIDTH = 0.01  # rad/s
DEFAULT_LIMIT_STIFFNESS = 1.0e3  # N m/rad (N/m for slides)
DEFAULT_LIMIT_DAMPING = 10.0  # N m s/rad (N s/m for slides)


def actuator_params_from_model(model: Model, **overrides) -> ActuatorParams:
    """Default :class:`ActuatorParams` of ``model``, with keyword ``overrides`` by field name
    (scalars broadcast, e.g. ``friction_width=0.0`` for the hard Coulomb law).

    Defaults: ``coulomb = model.dof_frictionloss``; ``viscous = 0`` (MuJoCo damping is in
    :func:`jaxsim.dynamics.passive_forces`); ``friction_width = 0.01`` rad/s;
    ``torque_limit = model.actuator_force_range``; ``limit_stiffness = 1e3`` N m/rad and
    ``limit_damping = 10`` N m s/rad per joint (stable with semi-implicit Euler down to an
    effective joint inertia of ~0.01 kg m² at dt = 1 ms; see :func:`limit_gains_from_timeconst`
    for gains scaled to each joint's inertia) and the same numbers (N/m, N s/m) per tendon
    in ``tendon_limit_stiffness``/``tendon_limit_damping``; no disturbance. Leaves take the
    dtype of ``model.dof_damping``."""
    topo = model.topo
    dt = jnp.asarray(model.dof_damping).dtype
    nv, nu, nj = topo.nv, topo.nu, topo.njnt
    full = lambda n, v: jnp.full((n,), v, dt)
    params = ActuatorParams(
        coulomb=jnp.asarray(model.dof_frictionloss, dt),
        viscous=full(nv, 0.0),
        friction_width=full(nv, DEFAULT_FRICTION_WIDTH),
        torque_limit=jnp.asarray(model.actuator_force_range, dt).reshape(nu, 2),
        limit_stiffness=full(nj, DEFAULT_LIMIT_STIFFNESS),
        limit_damping=full(nj, DEFAULT_LIMIT_DAMPING),
        tendon_limit_stiffness=full(topo.ntendon, DEFAULT_LIMIT_STIFFNESS),
        tendon_limit_damping=full(topo.ntendon, DEFAULT_LIMIT_DAMPING),
        dist_const=full(nv, 0.0),
        dist_amp=full(nv, 0.0),
        dist_freq=full(nv, 0.0),
        dist_phase=full(nv, 0.0),
    )
    return params.replace(**overrides)


def validate_actuator_params(params: ActuatorParams, model: Model | None = None) -> None:
    """Raise ``InputError`` naming the first bad value of ``params`` (concrete arrays only;
    call outside ``jit``): non-finite entries (``torque_limit`` may be ±inf), negative
    friction, width, limit stiffness or damping, a torque limit with ``lo > hi``, or, with
    ``model``, wrong shapes and a limited joint (tendon) whose ``jnt_range``
    (``tendon_range``) has ``lo > hi``."""
    names = {}
    if model is not None:
        topo = model.topo
        names = {"dof": [f"dof {k} (joint {topo.joint_names[topo.dof_joint[k]]!r})"
                         for k in range(topo.nv)],
                 "act": [f"actuator {n!r}" for n in topo.actuator_names],
                 "jnt": [f"joint {n!r}" for n in topo.joint_names],
                 "ten": [f"tendon {n!r}" for n in topo.tendon_names]}
        shapes = {"coulomb": (topo.nv,), "viscous": (topo.nv,), "friction_width": (topo.nv,),
                  "dist_const": (topo.nv,), "dist_amp": (topo.nv,), "dist_freq": (topo.nv,),
                  "dist_phase": (topo.nv,), "torque_limit": (topo.nu, 2),
                  "limit_stiffness": (topo.njnt,), "limit_damping": (topo.njnt,),
                  "tendon_limit_stiffness": (topo.ntendon,),
                  "tendon_limit_damping": (topo.ntendon,)}
        for f, shape in shapes.items():
            s = np.shape(getattr(params, f))
            if s != shape:
                raise InputError(f"actuator parameter {f!r} has shape {s}, expected {shape}")
    kind = {"coulomb": "dof", "viscous": "dof", "friction_width": "dof", "dist_const": "dof",
            "dist_amp": "dof", "dist_freq": "dof", "dist_phase": "dof",
            "limit_stiffness": "jnt", "limit_damping": "jnt", "torque_limit": "act",
            "tendon_limit_stiffness": "ten", "tendon_limit_damping": "ten"}

    def where(f, i):
        lst = names.get(kind[f])
        return lst[i] if lst is not None and i < len(lst) else f"index {i}"

    for f in ACTUATOR_FIELDS:
        x = np.asarray(getattr(params, f), dtype=np.float64)
        bad = np.isnan(x) if f == "torque_limit" else ~np.isfinite(x)
        if bad.any():
            i = np.argwhere(bad)[0]
            raise InputError(f"actuator parameter {f!r} is not finite at {where(f, int(i[0]))}: "
                             f"{x[tuple(i)]}")
    for f in ("coulomb", "viscous", "friction_width", "limit_stiffness", "limit_damping",
              "tendon_limit_stiffness", "tendon_limit_damping"):
        x = np.asarray(getattr(params, f), dtype=np.float64).reshape(-1)
        if (x < 0).any():
            i = int(np.argmax(x < 0))
            raise InputError(f"actuator parameter {f!r} must be >= 0; got {x[i]} at "
                             f"{where(f, i)}")
    lim = np.asarray(params.torque_limit, dtype=np.float64).reshape(-1, 2)
    if (lim[:, 0] > lim[:, 1]).any():
        i = int(np.argmax(lim[:, 0] > lim[:, 1]))
        raise InputError(f"actuator parameter 'torque_limit': lower {lim[i, 0]} > upper "
                         f"{lim[i, 1]} at {where('torque_limit', i)}")
    if model is not None:
        rng = np.asarray(model.jnt_range, dtype=np.float64).reshape(-1, 2)
        for j, limited in enumerate(model.topo.joint_limited):
            if limited and rng[j, 0] > rng[j, 1]:
                raise InputError(f"joint {model.topo.joint_names[j]!r}: range lower "
                                 f"{rng[j, 0]} > upper {rng[j, 1]}")
        rng = np.asarray(model.tendon_range, dtype=np.float64).reshape(-1, 2)
        for t, limited in enumerate(model.topo.tendon_limited):
            if limited and rng[t, 0] > rng[t, 1]:
                raise InputError(f"tendon {model.topo.tendon_names[t]!r}: range lower "
                                 f"{rng[t, 0]} > upper {rng[t, 1]}")


# --------------------------------------------------------------------------------------
# Rotor inertia as armature
# --------------------------------------------------------------------------------------
def reflected_armature(rotor_inertia, gear_ratio):
    """Rotor inertia seen at the joint through a gear: ``J_m N²`` (kg m²; ``rotor_inertia``
    kg m² on the motor shaft, ``gear_ratio`` N = motor turns per joint turn). For a slide
    driven through a ratio in rad/m the result is in kg."""
    return jnp.asarray(rotor_inertia) * jnp.asarray(gear_ratio) ** 2


def set_rotor_inertia(model: Model, rotor_inertia, gear_ratio=None, *, add: bool = False
                      ) -> Model:
    """``model`` with the actuated dofs' armature set to the reflected rotor inertia.

    ``rotor_inertia`` (nu,) or scalar, kg m², on the motor side, per actuator; ``gear_ratio``
    (nu,) defaults to ``model.actuator_gear``. The value ``J_m N²`` replaces the armature of
    each actuated dof (``add=True``: is added to it; several actuators on one dof add up).
    Unactuated dofs keep theirs; a model with tendon actuators is refused (``InputError``).
    Use the returned model everywhere (mass matrix, dynamics): the armature is how the
    motor equation's ``J_m q̈_m`` enters eq. (1)."""
    topo = model.topo
    ta, tendons = tendon_actuators(model)
    if ta.size:
        raise InputError(f"actuator {topo.actuator_names[ta[0]]!r} pulls tendon "
                         f"{topo.tendon_names[tendons[0]]!r}: a rotor behind a tendon is tendon "
                         "armature, which jaxsim does not model")
    dt = jnp.asarray(model.dof_armature).dtype
    gear = model.actuator_gear if gear_ratio is None else gear_ratio
    arm = jnp.broadcast_to(reflected_armature(jnp.asarray(rotor_inertia, dt),
                                              jnp.asarray(gear, dt)), (topo.nu,))
    _, dofs = joint_actuators(model)
    base = jnp.asarray(model.dof_armature, dt)
    if not add:
        base = base.at[dofs].set(0.0)
    return model.replace(dof_armature=base.at[dofs].add(arm))


# --------------------------------------------------------------------------------------
# Joint-space forces
# --------------------------------------------------------------------------------------
def joint_actuators(model: Model) -> tuple[np.ndarray, np.ndarray]:
    """Static (actuator ids, dof addresses) of the actuators that drive a joint."""
    topo = model.topo
    ids, dofs = [], []
    for a, j in enumerate(topo.actuator_joint):
        if topo.actuator_drives_tendon(a):
            continue
        if topo.joint_type[j] not in (JointType.HINGE, JointType.SLIDE):
            raise InputError(f"actuator {topo.actuator_names[a]!r} drives joint "
                             f"{topo.joint_names[j]!r} of type {JointType(topo.joint_type[j]).name}; "
                             "only hinge and slide joints can be actuated")
        ids.append(a)
        dofs.append(topo.joint_dadr[j])
    return np.asarray(ids, dtype=np.int32), np.asarray(dofs, dtype=np.int32)


def tendon_actuators(model: Model) -> tuple[np.ndarray, np.ndarray]:
    """Static (actuator ids, tendon ids) of the actuators that pull a tendon."""
    topo = model.topo
    ids = [a for a in range(topo.nu) if topo.actuator_drives_tendon(a)]
    return (np.asarray(ids, dtype=np.int32),
            np.asarray([topo.actuator_tendon[a] for a in ids], dtype=np.int32))


def transmitted_forces(model: Model, force: jax.Array) -> jax.Array:
    """Generalized force (nv,) of actuator forces ``force`` (nu,) (after saturation, before
    the gear; N m or N): ``Σ_a gear_a force_a m_a`` with ``m_a`` the unit vector of a joint
    actuator's dof or the Jacobian row of a tendon actuator's tendon
    (:func:`jaxsim.tendon.tendon_jacobian`); MuJoCo's ``actuator_momentᵀ force``."""
    tau = force * model.actuator_gear
    qfrc = jnp.zeros(model.topo.nv, tau.dtype)
    ja, dofs = joint_actuators(model)
    if ja.size:
        qfrc = indexing.put(qfrc, dofs, indexing.take(tau, ja), add=True)
    ta, tendons = tendon_actuators(model)
    if ta.size:
        pull = jnp.zeros(model.topo.ntendon, tau.dtype).at[tendons].add(tau[ta])
        qfrc = qfrc + tendon.tendon_jacobian(model).T @ pull
    return qfrc


def actuator_moments(model: Model) -> jax.Array:
    """Actuator moment arms (nu, nv): row ``a`` is the generalized force of a unit force of
    actuator ``a`` (:func:`transmitted_forces`), MuJoCo's ``actuator_moment``."""
    dtype = jnp.asarray(model.actuator_gear).dtype
    return jax.vmap(lambda f: transmitted_forces(model, f))(jnp.eye(model.topo.nu, dtype=dtype))


def limited_joints(model: Model):
    """Static (joint ids, qpos addresses, dof addresses) of limited hinge/slide joints."""
    topo = model.topo
    js = [j for j in range(topo.njnt) if topo.joint_limited[j]
          and topo.joint_type[j] in (JointType.HINGE, JointType.SLIDE)]
    return (np.asarray(js, np.int32), np.asarray([topo.joint_qadr[j] for j in js], np.int32),
            np.asarray([topo.joint_dadr[j] for j in js], np.int32))


MIN_TIMECONST = 1e-15
"""Least filter time constant (s) the activation rate divides by (MuJoCo's ``mjMINVAL``)."""


def _joint_actuator_qadr(model: Model) -> np.ndarray:
    """Static qpos addresses of the joints that the joint actuators (in
    :func:`joint_actuators` order) drive."""
    topo = model.topo
    ja, _ = joint_actuators(model)
    return np.asarray([topo.joint_qadr[topo.actuator_joint[a]] for a in ja], np.int32)


def _along_actuators(model: Model, joint_values: jax.Array, tendon_values) -> jax.Array:
    """Per actuator (nu,): ``gear ·`` the joint coordinate it drives (``joint_values``,
    one per joint actuator) or its tendon's value (``tendon_values()``, (ntendon,))."""
    topo = model.topo
    out = jnp.zeros(topo.nu, joint_values.dtype)
    ja, _ = joint_actuators(model)
    if ja.size:
        out = indexing.put(out, ja, joint_values)
    ta, tendons = tendon_actuators(model)
    if ta.size:
        out = indexing.put(out, ta, indexing.take(tendon_values(), tendons))
    return out * model.actuator_gear


def actuator_lengths(model: Model, qpos: jax.Array) -> jax.Array:
    """MuJoCo's ``actuator_length`` (nu,): ``gear · q`` of a joint actuator's hinge or
    slide coordinate (rad or m; ``qpos`` itself, not ``qpos − qpos0``), ``gear · L`` of a
    tendon actuator's tendon length (:func:`jaxsim.tendon.tendon_lengths`)."""
    return _along_actuators(model, indexing.take(qpos, _joint_actuator_qadr(model)),
                            lambda: tendon.tendon_lengths(model, qpos))


def actuator_velocities(model: Model, qvel: jax.Array) -> jax.Array:
    """MuJoCo's ``actuator_velocity`` (nu,): the rate of :func:`actuator_lengths`,
    ``actuator_moments(model) @ qvel`` (rad/s or m/s times the gear)."""
    _, dofs = joint_actuators(model)
    return _along_actuators(model, indexing.take(qvel, dofs),
                            lambda: tendon.tendon_velocities(model, qvel))


def clamped_controls(model: Model, ctrl: jax.Array) -> jax.Array:
    """``ctrl`` (nu,) clamped to ``model.actuator_ctrlrange`` (MuJoCo's ``ctrlrange`` where
    ``ctrllimited``; unbounded elsewhere)."""
    return jnp.clip(ctrl, model.actuator_ctrlrange[:, 0], model.actuator_ctrlrange[:, 1])


def _stateful(model: Model) -> tuple[np.ndarray, tuple[int, ...]]:
    """Static (ids, dynamics types) of the actuators with an activation, in ``act`` order."""
    ids = [a for a, d in enumerate(model.topo.actuator_dyntype) if d != ActuatorDynamics.NONE]
    return np.asarray(ids, np.int32), tuple(model.topo.actuator_dyntype[a] for a in ids)


def activation_rates(model: Model, ctrl: jax.Array, act: jax.Array) -> jax.Array:
    """MuJoCo's ``act_dot`` (na,) at activations ``act`` (na,) under ``ctrl`` (nu,, clamped
    to the ctrl range here): ``ctrl`` for an integrator, ``(ctrl − act) / τ`` for a filter
    (``τ = actuator_timeconst``, at least :data:`MIN_TIMECONST`)."""
    ids, dyn = _stateful(model)
    if not ids.size:
        return jnp.zeros(0, ctrl.dtype)
    c = indexing.take(clamped_controls(model, ctrl), ids)
    tau = jnp.maximum(indexing.take(model.actuator_timeconst, ids), MIN_TIMECONST)
    integrator = np.asarray([d == ActuatorDynamics.INTEGRATOR for d in dyn])
    return jnp.where(integrator, c, (c - act) / tau)


def next_activations(model: Model, act: jax.Array, act_dot: jax.Array, dt) -> jax.Array:
    """The activations (na,) after a step of ``dt`` (s) at rate ``act_dot`` (na,), MuJoCo's
    ``mj_nextActivation``: ``act + dt · act_dot``, for ``filterexact`` the exact step of
    the filter at constant ctrl ``act + τ (1 − exp(−dt/τ)) act_dot``; then clamped to
    ``actuator_actrange``."""
    ids, dyn = _stateful(model)
    if not ids.size:
        return act
    dt = jnp.asarray(dt, act.dtype)
    tau = jnp.maximum(indexing.take(model.actuator_timeconst, ids), MIN_TIMECONST)
    exact = np.asarray([d == ActuatorDynamics.FILTEREXACT for d in dyn])
    h = jnp.where(exact, tau * -jnp.expm1(-dt / tau), dt)
    rng = indexing.take(model.actuator_actrange, ids)
    return jnp.clip(act + h * act_dot, rng[:, 0], rng[:, 1])


def _actuator_inputs(model: Model, ctrl: jax.Array, act, dt) -> jax.Array:
    """What each actuator's gain multiplies (nu,): the clamped ctrl, or its activation
    (with ``actearly`` the activation at the end of a step of ``dt``)."""
    u = clamped_controls(model, ctrl)
    ids, _ = _stateful(model)
    if not ids.size:
        return u
    if act is None:
        raise ValueError("the model has activation dynamics: pass the activations `act`")
    early = np.asarray([model.topo.actuator_actearly[a] for a in ids])
    if early.any():
        dt = model.timestep if dt is None else dt
        act = jnp.where(early, next_activations(model, act, activation_rates(model, ctrl, act),
                                                dt), act)
    return indexing.put(u, ids, act)


def actuator_forces(model: Model, qpos: jax.Array, qvel: jax.Array, ctrl: jax.Array,
                    act: jax.Array | None = None, dt=None) -> jax.Array:
    """MuJoCo's ``actuator_force`` (nu,), N m or N before the gear:

        force = clip(gain · u + b0 + b1 · L + b2 · L̇, forcerange)

    with ``u`` the ctrl clamped to its range, or the actuator's activation (``act``
    (na,); with ``actearly``, :func:`next_activations` over ``dt`` s, default
    ``model.timestep``), ``L``/``L̇`` from :func:`actuator_lengths` and
    :func:`actuator_velocities`, gain and bias ``model.actuator_gain`` and
    ``model.actuator_bias`` (affine-bias actuators only)."""
    force = model.actuator_gain * _actuator_inputs(model, ctrl, act, dt)
    biased = np.flatnonzero(np.asarray(model.topo.actuator_biased, bool))
    if biased.size:
        b = indexing.take(model.actuator_bias, biased)
        L = indexing.take(actuator_lengths(model, qpos), biased)
        V = indexing.take(actuator_velocities(model, qvel), biased)
        force = indexing.put(force, biased, b[:, 0] + b[:, 1] * L + b[:, 2] * V, add=True)
    return jnp.clip(force, model.actuator_forcerange[:, 0], model.actuator_forcerange[:, 1])


def saturated_actuator_forces(params: ActuatorParams, force: jax.Array) -> jax.Array:
    """The motor saturation (nu,): actuator forces ``clip(force, lo, hi)`` with
    ``torque_limit`` (actuator side, before the gear; N m for torque motors; for a
    unit-gain motor, bounds on ``ctrl``). The gradient is 1 inside the limits and 0
    outside."""
    lo, hi = params.torque_limit[..., 0], params.torque_limit[..., 1]
    return jnp.clip(force, lo, hi)


def joint_actuator_forces(model: Model, force: jax.Array) -> jax.Array:
    """MuJoCo's ``qfrc_actuator`` (nv,) of actuator forces ``force`` (nu,):
    :func:`transmitted_forces`, clamped per dof to its joint's ``jnt_actfrcrange``
    (``actuatorfrcrange``, unbounded where the joint sets none)."""
    qfrc = transmitted_forces(model, force)
    _, dofs = joint_actuators(model)
    dofs = np.unique(np.concatenate([dofs] + [
        np.asarray([model.topo.joint_dadr[j] for j in js], np.int32)
        for js in model.topo.tendon_joint]).astype(np.int32))
    if not dofs.size:
        return qfrc
    rng = indexing.take(model.jnt_actfrcrange,
                        np.asarray([model.topo.dof_joint[d] for d in dofs], np.int32))
    return indexing.put(qfrc, dofs, jnp.clip(indexing.take(qfrc, dofs), rng[:, 0], rng[:, 1]))


def actuator_generalized_forces(model: Model, params: ActuatorParams | None, qpos: jax.Array,
                                qvel: jax.Array, ctrl: jax.Array, act: jax.Array | None = None,
                                dt=None) -> jax.Array:
    """Generalized actuator forces (nv,), MuJoCo's ``qfrc_actuator``: the forces of
    :func:`actuator_forces` (saturated by ``params.torque_limit`` when ``params`` is
    given) through each actuator's transmission (onto its dof, or along its tendon),
    clamped by the joints' actuator force ranges (:func:`joint_actuator_forces`)."""
    force = actuator_forces(model, qpos, qvel, ctrl, act, dt)
    if params is not None:
        force = saturated_actuator_forces(params, force)
    return joint_actuator_forces(model, force)


def actuator_force_slopes(model: Model, params: ActuatorParams | None, qpos: jax.Array,
                          qvel: jax.Array, ctrl: jax.Array, act: jax.Array | None = None,
                          dt=None) -> tuple[jax.Array, jax.Array]:
    """Stiffness and damping (nu,) of each actuator along its length:
    ``(max(−b1, 0), max(−b2, 0))`` (N m per unit length, per unit length rate) of the
    affine-bias actuators whose force is not clamped (by ``forcerange`` or the torque
    limit, or, for a joint actuator, by its joint's ``actuatorfrcrange``: a clamped force
    has no slope, as in MuJoCo's ``implicitfast``), 0 elsewhere. With the actuators' moment arms ``m``
    (:func:`actuator_moments`), ``mᵀ diag(·) m`` is their part of ``(−∂qfrc/∂q,
    −∂qfrc/∂q̇)``; only restoring (non-negative) slopes are kept, so the implicit step's
    matrix stays positive definite."""
    dtype = qvel.dtype
    zero = jnp.zeros(model.topo.nu, dtype)
    biased = np.flatnonzero(np.asarray(model.topo.actuator_biased, bool))
    if not biased.size:
        return zero, zero
    limit = None if params is None else params.torque_limit
    raw = actuator_forces(model, qpos, qvel, ctrl, act, dt)
    lo, hi = model.actuator_forcerange[:, 0], model.actuator_forcerange[:, 1]
    if limit is not None:
        lo, hi = jnp.maximum(lo, limit[..., 0]), jnp.minimum(hi, limit[..., 1])
    free = (raw > lo) & (raw < hi)
    ja, dofs = joint_actuators(model)
    if ja.size:  # a joint whose actuator force its actuatorfrcrange clamps
        qfrc = indexing.take(transmitted_forces(model, jnp.clip(raw, lo, hi)), dofs)
        rng = indexing.take(model.jnt_actfrcrange,
                            np.asarray([model.topo.dof_joint[d] for d in dofs], np.int32))
        inside = (qfrc > rng[:, 0]) & (qfrc < rng[:, 1])
        free = indexing.put(free, ja, indexing.take(free, ja) & inside)
    b = model.actuator_bias
    on = lambda x: jnp.where(free, jnp.maximum(x, 0.0), 0.0)
    mask = np.zeros(model.topo.nu, bool)
    mask[biased] = True
    return jnp.where(mask, on(-b[:, 1]), 0.0), jnp.where(mask, on(-b[:, 2]), 0.0)


def friction_forces(params: ActuatorParams, qvel: jax.Array) -> jax.Array:
    """Joint friction torque ``τ_fric`` (nv,), N m, with the sign of ``q̇`` (it enters
    :func:`joint_forces` with a minus sign, so it opposes motion):
    ``coulomb ⊙ φ(q̇/width) + viscous ⊙ q̇``; ``φ = tanh`` where ``width > 0``, ``sign`` where
    ``width == 0`` (``sign(0) = 0``: no friction at exactly zero velocity). Its magnitude
    never exceeds ``coulomb + viscous |q̇|``."""
    w = params.friction_width
    smooth = w > 0
    phi = jnp.where(smooth, jnp.tanh(qvel / jnp.where(smooth, w, 1.0)), jnp.sign(qvel))
    return params.coulomb * phi + params.viscous * qvel


def disturbance_torques(params: ActuatorParams, t) -> jax.Array:
    """Disturbance torque ``τ_dis(t)`` (nv,), N m, at time ``t`` (s):
    ``dist_const + dist_amp sin(2π dist_freq t + dist_phase)``. It enters
    :func:`joint_forces` with a minus sign, as in the motor equation."""
    t = jnp.asarray(t, params.dist_const.dtype)
    return params.dist_const + params.dist_amp * jnp.sin(
        2.0 * jnp.pi * params.dist_freq * t + params.dist_phase)


def limited_tendons(model: Model) -> np.ndarray:
    """Static ids of the limited fixed tendons."""
    return np.asarray([t for t, on in enumerate(model.topo.tendon_limited) if on], np.int32)


def _one_sided(lo, hi, x, v, k, d):
    """The one-sided limit spring-damper on a coordinate ``x`` (velocity ``v``) with range
    ``[lo, hi]``: ``(force, active)`` (module docstring)."""
    trial_lo, trial_hi = k * (lo - x) - d * v, -k * (x - hi) - d * v
    act_lo, act_hi = (lo - x > 0) & (trial_lo > 0), (x - hi > 0) & (trial_hi < 0)
    force = jnp.where(act_lo, trial_lo, 0.0) + jnp.where(act_hi, trial_hi, 0.0)
    return force, act_lo | act_hi


def _tendon_limit_terms(model: Model, params: ActuatorParams, qpos: jax.Array,
                        qvel: jax.Array):
    """Per limited tendon: ``(tendon ids, force (N), active, k, d)`` of its one-sided
    spring-damper on the tendon length (None entries without limited tendons)."""
    ts = limited_tendons(model)
    if ts.size == 0:
        return ts, None, None, None, None
    L = indexing.take(tendon.tendon_lengths(model, qpos), ts)
    v = indexing.take(tendon.tendon_velocities(model, qvel), ts)
    lo, hi = model.tendon_range[ts, 0], model.tendon_range[ts, 1]
    k, d = params.tendon_limit_stiffness[ts], params.tendon_limit_damping[ts]
    force, active = _one_sided(lo, hi, L, v, k, d)
    return ts, force, active, k, d


def tendon_limit_forces(model: Model, params: ActuatorParams, qpos: jax.Array,
                        qvel: jax.Array) -> jax.Array:
    """One-sided tendon-limit spring-damper forces (nv,), N m or N: the joint-limit law of
    :func:`joint_limit_forces` on the length ``L`` of each limited fixed tendon against
    ``model.tendon_range`` (N along the tendon), applied as ``Jᵀ f``
    (:mod:`jaxsim.tendon`)."""
    out = jnp.zeros(model.topo.nv, qvel.dtype)
    ts, force, _, _, _ = _tendon_limit_terms(model, params, qpos, qvel)
    if ts.size == 0:
        return out
    f = jnp.zeros(model.topo.ntendon, qvel.dtype).at[ts].set(force)
    return out + tendon.tendon_jacobian(model).T @ f


def tendon_limit_slopes(model: Model, params: ActuatorParams, qpos: jax.Array,
                        qvel: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Local stiffness and damping (ntendon,) of :func:`tendon_limit_forces` along each
    tendon, N/m and N s/m: the limit gains where the one-sided spring-damper pushes, else
    0. ``Jᵀ diag(·) J`` is their part of ``(−∂qfrc/∂q, −∂qfrc/∂q̇)``."""
    k_out = jnp.zeros(model.topo.ntendon, qvel.dtype)
    d_out = jnp.zeros(model.topo.ntendon, qvel.dtype)
    ts, _, active, k, d = _tendon_limit_terms(model, params, qpos, qvel)
    if ts.size == 0:
        return k_out, d_out
    on = active.astype(qvel.dtype)
    return k_out.at[ts].set(on * k), d_out.at[ts].set(on * d)


def joint_limit_forces(model: Model, params: ActuatorParams, qpos: jax.Array,
                       qvel: jax.Array) -> jax.Array:
    """One-sided joint-limit spring-damper forces (nv,), N m or N.

    Only limited hinge/slide joints, only outside ``model.jnt_range``: below ``lo`` the
    force is ``max(0, k (lo − q) − d q̇)`` (pushes up), above ``hi`` it is
    ``min(0, −k (q − hi) − d q̇)`` (pushes down); zero inside the range and zero when the
    damper would pull the joint further out."""
    out = jnp.zeros(model.topo.nv, qvel.dtype)
    da, force, _, _, _ = _limit_terms(model, params, qpos, qvel)
    return out if da.size == 0 else indexing.put(out, da, force, add=True)


def _limit_terms(model: Model, params: ActuatorParams, qpos: jax.Array, qvel: jax.Array):
    """Per limited hinge/slide joint: ``(dof addresses, force, active, k, d)``; ``active``
    where the one-sided spring-damper pushes (outside the range, not clamped)."""
    js, qa, da = limited_joints(model)
    if js.size == 0:
        return da, None, None, None, None
    q, v = indexing.take(qpos, qa), indexing.take(qvel, da)
    lo, hi = model.jnt_range[js, 0], model.jnt_range[js, 1]
    k, d = params.limit_stiffness[js], params.limit_damping[js]
    force, active = _one_sided(lo, hi, q, v, k, d)
    return da, force, active, k, d


def joint_forces(model: Model, params: ActuatorParams, qpos: jax.Array, qvel: jax.Array,
                 ctrl: jax.Array | None, t, disturbance: jax.Array | None = None,
                 act: jax.Array | None = None, dt=None) -> jax.Array:
    """Generalized actuator-side forces (nv,) for the right-hand side of eq. (1),
    ``M q̈ + c + g = qfrc + passive + Jᵀ F``, in MuJoCo's qvel layout (N m / N):

    ``qfrc = qfrc_actuator − τ_fric(q̇) − τ_dis(t) − disturbance + τ_limit(q, q̇)``
    with MuJoCo's actuator law saturated by ``torque_limit`` in ``qfrc_actuator``
    (:func:`actuator_generalized_forces`; ``act`` (na,) the activations, ``dt`` (s) the
    step for ``actearly``) and the joint and tendon limits (:func:`joint_limit_forces`,
    :func:`tendon_limit_forces`) in ``τ_limit``.

    ``ctrl`` (nu,): actuator commands in actuator order (None: zero; N m for a unit-gain
    motor, the target position for a position servo); ``t`` (s): time for the
    disturbance profile; ``disturbance`` (nv,): an optional extra disturbance torque (any
    time profile computed by the caller), same sign as ``τ_dis``. Springs and MuJoCo damping
    are not included (:func:`jaxsim.dynamics.passive_forces`); rotor inertia is the model's
    armature. See the module docstring for the sign conventions."""
    qfrc = -friction_forces(params, qvel) - disturbance_torques(params, t)
    qfrc = qfrc + joint_limit_forces(model, params, qpos, qvel)
    qfrc = qfrc + tendon_limit_forces(model, params, qpos, qvel)
    if ctrl is None:
        ctrl = jnp.zeros(model.topo.nu, qvel.dtype)
    qfrc = qfrc + actuator_generalized_forces(model, params, qpos, qvel, ctrl, act, dt)
    if disturbance is not None:
        qfrc = qfrc - disturbance
    return qfrc


def joint_force_slopes(model: Model, params: ActuatorParams, qpos: jax.Array,
                       qvel: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Local stiffness and damping (nv,) of :func:`joint_forces` per dof:
    ``(−∂qfrc/∂q, −∂qfrc/∂q̇)`` of the joint-limit spring-dampers (where active and not
    clamped) and of friction (viscous, plus the smooth Coulomb law's slope
    ``coulomb / width · (1 − tanh²(q̇/width))``; the hard law has none). N m/rad and
    N m s/rad (N/m, N s/m for slides). For the implicit integrator."""
    w = params.friction_width
    smooth = w > 0
    ws = jnp.where(smooth, w, 1.0)
    damping = params.viscous + jnp.where(
        smooth, params.coulomb / ws * (1.0 - jnp.tanh(qvel / ws) ** 2), 0.0)
    stiffness = jnp.zeros(model.topo.nv, qvel.dtype)
    da, _, active, k, d = _limit_terms(model, params, qpos, qvel)
    if da.size:
        on = active.astype(qvel.dtype)
        stiffness = indexing.put(stiffness, da, on * k, add=True)
        damping = indexing.put(damping, da, on * d, add=True)
    return stiffness, damping


# --------------------------------------------------------------------------------------
# External shoves
# --------------------------------------------------------------------------------------
def make_shoves(model: Model, *shoves, dtype=None) -> Shove:
    """Stack shoves given as dicts ``{"body": name|index, "force": (3,), "point": (3,)
    (default 0), "start": s, "duration": s}`` into one :class:`Shove` with a leading axis
    (S,). With no shoves, returns S = 0 (no force)."""
    dtype = dtype or jnp.asarray(model.body_mass).dtype
    bodies, forces, points, starts, durs = [], [], [], [], []
    for s in shoves:
        b = s["body"]
        bodies.append(model.topo.body_id(b) if isinstance(b, str) else int(b))
        forces.append(np.broadcast_to(np.asarray(s["force"], float), (3,)))
        points.append(np.broadcast_to(np.asarray(s.get("point", 0.0), float), (3,)))
        starts.append(float(s["start"]))
        durs.append(float(s["duration"]))
        if durs[-1] < 0:
            raise InputError(f"shove on body {b!r}: negative duration {durs[-1]}")
        if not 0 <= bodies[-1] < model.topo.nbody:
            raise InputError(f"shove body index {bodies[-1]} out of range 0..{model.topo.nbody - 1}")
    n = len(bodies)
    return Shove(body=jnp.asarray(np.asarray(bodies, np.int32).reshape(n)),
                 force=jnp.asarray(np.asarray(forces).reshape(n, 3), dtype),
                 point=jnp.asarray(np.asarray(points).reshape(n, 3), dtype),
                 start=jnp.asarray(np.asarray(starts).reshape(n), dtype),
                 duration=jnp.asarray(np.asarray(durs).reshape(n), dtype))


def _shove_world(kin: Kinematics, shoves: Shove, t):
    body = jnp.atleast_1d(shoves.body)
    force = shoves.force.reshape(-1, 3)
    point = point_position(kin, body, shoves.point.reshape(-1, 3))
    start = jnp.atleast_1d(shoves.start)
    t = jnp.asarray(t, force.dtype)
    on = (t >= start) & (t < start + jnp.atleast_1d(shoves.duration))
    return body, jnp.where(on[:, None], force, 0.0), point


def shove_forces(model: Model, kin: Kinematics, shoves: Shove, t) -> jax.Array:
    """Spatial forces (nbody, 6) ``[moment about the world origin; force]`` (N m, N; world)
    of the shoves active at time ``t`` (s), summed per body; zero outside every window.
    Pass as ``external_forces`` to :mod:`jaxsim.dynamics` (their generalized force is
    ``Σ J_pᵀ f``, :func:`shove_generalized_forces`)."""
    body, force, point = _shove_world(kin, shoves, t)
    f6 = spatial.force_at_point(force, point)
    out = jnp.zeros((model.topo.nbody, 6), f6.dtype)
    return out.at[body].add(f6)


def shove_generalized_forces(model: Model, kin: Kinematics, shoves: Shove, t) -> jax.Array:
    """Generalized force (nv,) of the shoves active at ``t``: ``Σ_s J_{p_s}ᵀ f_s`` with the
    point Jacobians of :func:`jaxsim.kinematics.point_jacobian` (MuJoCo qvel layout)."""
    body, force, point = _shove_world(kin, shoves, t)
    J = point_jacobian(model, kin, body, point)[:, :3]  # (S, 3, nv)
    return jnp.einsum("sin,si->n", J, force)
