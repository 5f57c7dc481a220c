"""Time integration: one physics step, and rollouts over ``lax.scan``.

The paper's block diagram (Fig. 3a) is three pure functions wired by :func:`rollout`:

    reference(t) -> ref            any pytree (e.g. ZMP/CoM references)
    controller(params, ref, sensors, ctrl_state) -> (torques (nu,), ctrl_state)
    robot step                     :func:`step` (this module)

The controller runs every ``control_every`` physics steps and its torques are held in
between (zero-order hold, as on a real robot). Integrators:

* ``"euler"``: semi-implicit (symplectic) Euler, ``q̇ += h q̈`` then ``q ⊕= h q̇``; MuJoCo's
  ``Euler`` with ``eulerdamp`` disabled is the same scheme.
* ``"implicit"``: linearly implicit Euler (:func:`implicit_velocity_step`): the
  velocity update solves with ``M + h B + h² K``, the stiffness ``K`` and damping ``B`` of
  the contact, joint-limit, tendon-limit, friction, joint and tendon spring-dampers, then
  positions advance with the new velocity as in ``"euler"``. One factorisation per step,
  as ``"euler"``; stable for the stiff contact springs at steps (e.g. 5 ms) where explicit
  schemes diverge; first order, numerically damping oscillations whose period is not much
  longer than ``h``.
* ``"rk4"``: classic Runge-Kutta 4 on ``(q, q̇)`` with positions advanced in the embedding
  (quaternion rate ``½ q ⊗ ω``, renormalised after each stage), fourth order also in the
  rotations — energy and momentum drift fall 16x per halving of dt.
* ``"rk4-mjx"``: Runge-Kutta 4 with MJX's stage rule (each stage position is ``q0 ⊕ (a h
  v)``, quaternions advanced by the exponential map), which matches ``mjx`` RK4 step for
  step; mixing body-frame angular velocities of different stages makes it second order in
  the rotations (drift falls 4x per halving of dt).

Actuator activations (``State.act``, :mod:`jaxsim.actuator`) are part of the state and
advance in every integrator as MuJoCo advances them (:func:`step`).

Positions live on the manifold: free and ball joints' quaternions are advanced by
``q ⊗ exp(ω h)`` with the body-frame angular velocity. Joint couplings
(:mod:`jaxsim.coupling`) and loop-closing equalities (:mod:`jaxsim.equality`: connect,
weld, tendon) hold in every integrator: the accelerations are solved with them and each
step ends by projecting the state onto them (:func:`jaxsim.equality.project`: Gauss–Newton
steps for the loop closures, the followers set from their leaders; RK4's inner stages use
the accelerations only).

Divergence is detected per rollout (per batch element under ``vmap``): the first step whose
state is non-finite or exceeds :data:`DIVERGENCE_LIMIT` sets ``diverged`` and
``first_bad_step``, and the state is frozen at its last good value, so a NaN never spreads
(through the batch, a loss, or a plot).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jax.ad_checkpoint import checkpoint_name

from jaxsim import (actuator, contact, dynamics, equality, indexing, kinematics, spatial,
                    tendon)
from jaxsim.configuration import integrate_positions, normalize_quaternions, position_rate
from jaxsim import sensors as sensor_lib
from jaxsim.errors import InputError
from jaxsim.pytree import PyTreeNode
from jaxsim.types import Health, Model, Scene, State, StepInfo

DIVERGENCE_LIMIT = 1e4
"""A state component (m, rad, m/s, rad/s) larger than this in magnitude counts as diverged."""


def initial_state(model: Model, scene: Scene, qpos, qvel=None, time=0.0, act=None) -> State:
    """A :class:`State` at ``qpos``/``qvel`` (qvel zero when omitted) with fresh contacts
    and activations ``act`` (na,) (zero when omitted; None when the model has none),
    projected onto the equalities (:func:`jaxsim.equality.project`: loop closures closed,
    coupled joints set from their leaders)."""
    dtype = model.body_pos.dtype
    qpos = jnp.asarray(qpos, dtype)
    qvel = jnp.zeros(model.topo.nv, dtype) if qvel is None else jnp.asarray(qvel, dtype)
    if model.topo.nequality:
        q, v = equality.project_starts(model, qpos[None], qvel[None])
        qpos, qvel = q[0], v[0]
    else:
        qpos, qvel = equality.project(model, qpos, qvel, equality.START_ITERATIONS)
    cstate = None
    if scene.points is not None:
        cstate = contact.initial_contact_state(scene.points, dtype=dtype)
    na = model.topo.na
    act = (None if not na else jnp.zeros(na, dtype) if act is None
           else jnp.asarray(act, dtype).reshape(na))
    return State(qpos, qvel, jnp.asarray(time, dtype), cstate, act)


def applied_forces(model: Model, scene: Scene, state: State, ctrl: jax.Array, kin, dt=None):
    """Every force on the robot at ``state`` except the rigid-body bias ``c + g``.

    Returns ``(qfrc (nv,) generalised force, ext (nbody, 6) body spatial forces or None,
    new contact state, ContactOutput or None)``: actuators (MuJoCo's gain/bias law on
    ``ctrl`` or ``state.act``, saturated, geared, through their joints or tendons,
    :func:`jaxsim.actuator.actuator_generalized_forces`; ``dt`` (s, default the model's
    timestep) is the step an ``actearly`` actuator looks ahead by; with the motor
    saturation, joint friction, disturbance and joint-limit forces when
    ``scene.actuator`` is set), joint and tendon springs and dampers
    (:func:`jaxsim.dynamics.passive_forces`) and contact forces (``Jᵀ F``) in ``qfrc``,
    shoves in ``ext``."""
    qpos, qvel = state.qpos, state.qvel
    if scene.actuator is not None:
        qfrc = actuator.joint_forces(model, scene.actuator, qpos, qvel, ctrl, state.time,
                                     act=state.act, dt=dt)
    else:
        qfrc = actuator.actuator_generalized_forces(model, None, qpos, qvel, ctrl, state.act,
                                                    dt)
    qfrc = qfrc + dynamics.passive_forces(model, qpos, qvel)
    cstate, cout = state.contact, None
    if scene.points is not None:
        qc, cstate, cout = contact.contact_step(model, scene.points, scene.contact,
                                                scene.terrain, kin, qvel, state.contact)
        qfrc = qfrc + qc
    ext = None
    if scene.shoves is not None:
        ext = actuator.shove_forces(model, kin, scene.shoves, state.time)
    return qfrc, ext, cstate, cout


def accelerations(model: Model, scene: Scene, state: State, ctrl: jax.Array, dt=None):
    """Generalised accelerations at ``state`` under actuator commands ``ctrl`` (nu,).

    Returns ``(qacc, new_contact_state, StepInfo)``; the forces are those of
    :func:`applied_forces` (``dt``: the step, for ``actearly`` actuators)."""
    kin = kinematics.forward_kinematics(model, state.qpos)
    qfrc, ext, cstate, cout = applied_forces(model, scene, state, ctrl, kin, dt)
    qacc = dynamics.forward_dynamics(model, kin, state.qvel, qfrc, ext,
                                     coupling=equality.rows(model, state.qpos, state.qvel))
    return qacc, cstate, StepInfo(qacc, qfrc, cout)


class InertiaShift(PyTreeNode):
    """A symmetric PSD matrix ``diag(joint) + Σ_i J_iᵀ W_i J_i + Tᵀ diag(w) T`` (nv, nv)
    added to ``M``, kept factored: ``joint`` (nv,); the contact points' ``jacobian``
    (P, 3, nv) and ``weight`` (P, 3, 3), or ``None`` for no contact part; the tendons'
    ``tendon_jacobian`` T (ntendon, nv) and ``tendon_weight`` w (ntendon,), or ``None``.
    :func:`jaxsim.dynamics.forward_dynamics` forms :meth:`dense` for the solve and
    differentiates :meth:`times` (products with vectors, so the reverse pass forms no
    (nv, nv) cotangent)."""

    joint: jax.Array
    jacobian: jax.Array | None = None
    weight: jax.Array | None = None
    tendon_jacobian: jax.Array | None = None
    tendon_weight: jax.Array | None = None

    def dense(self) -> jax.Array:
        """The matrix (nv, nv), with one (3P, nv)ᵀ (3P, nv) contact contraction."""
        S = jnp.diag(self.joint)
        if self.jacobian is not None:
            J = self.jacobian
            nv = J.shape[-1]
            WJ = spatial.mm(self.weight, J).reshape(-1, nv)
            S = S + spatial.mm(J.reshape(-1, nv).T, WJ)
        if self.tendon_jacobian is not None:
            T = self.tendon_jacobian
            S = S + T.T @ (self.tendon_weight[:, None] * T)
        return S

    def times(self, x: jax.Array) -> jax.Array:
        """The matrix times ``x`` (nv,), without forming it."""
        out = self.joint * x
        if self.jacobian is not None:
            J = self.jacobian
            f = spatial.mv(self.weight, spatial.mv(J, x))  # (P, 3)
            out = out + jnp.sum(jnp.swapaxes(J, -1, -2) * f[:, None, :], axis=(0, 2))
        if self.tendon_jacobian is not None:
            T = self.tendon_jacobian
            out = out + T.T @ (self.tendon_weight * (T @ x))
        return out


class ForceSlopes(PyTreeNode):
    """Stiffness ``K ≈ −∂qfrc/∂q`` and damping ``B ≈ −∂qfrc/∂q̇`` of the applied forces
    (N m/rad, N m s/rad per dof pair; symmetric positive semi-definite), kept factored:
    the joints' slopes on the diagonal, ``joint_stiffness``/``joint_damping`` (nv,), plus
    ``Σ_i J_iᵀ K_i J_i`` and ``Σ_i J_iᵀ D_i J_i`` over the contact points with
    ``jacobian`` (P, 3, nv) and ``contact_stiffness``/``contact_damping`` (P, 3, 3)
    (``None`` without contact points), plus ``Tᵀ diag(k) T`` and ``Tᵀ diag(b) T`` over the
    tendons with ``tendon_jacobian`` T (ntendon, nv) and ``tendon_stiffness``/
    ``tendon_damping`` (ntendon,) (``None`` without tendons)."""

    joint_stiffness: jax.Array
    joint_damping: jax.Array
    jacobian: jax.Array | None = None
    contact_stiffness: jax.Array | None = None
    contact_damping: jax.Array | None = None
    tendon_jacobian: jax.Array | None = None
    tendon_stiffness: jax.Array | None = None
    tendon_damping: jax.Array | None = None

    def _stiffness_shift(self) -> InertiaShift:
        return InertiaShift(self.joint_stiffness, self.jacobian, self.contact_stiffness,
                            self.tendon_jacobian, self.tendon_stiffness)

    def stiffness(self) -> jax.Array:
        """``K`` (nv, nv)."""
        return self._stiffness_shift().dense()

    def damping(self) -> jax.Array:
        """``B`` (nv, nv)."""
        return InertiaShift(self.joint_damping, self.jacobian, self.contact_damping,
                            self.tendon_jacobian, self.tendon_damping).dense()

    def inertia_shift(self, h) -> InertiaShift:
        """``h B + h² K`` for step ``h`` (s), factored (:class:`InertiaShift`)."""
        w = wt = None
        if self.jacobian is not None:
            w = h * self.contact_damping + h * h * self.contact_stiffness
        if self.tendon_jacobian is not None:
            wt = h * self.tendon_damping + h * h * self.tendon_stiffness
        return InertiaShift(h * self.joint_damping + h * h * self.joint_stiffness,
                            self.jacobian, w, self.tendon_jacobian, wt)

    def stiffness_times(self, v: jax.Array) -> jax.Array:
        """``K v`` (nv,) without forming ``K``."""
        return self._stiffness_shift().times(v)


CONTACT_JACOBIAN_NAME = "contact_jacobian"
"""``checkpoint_name`` of the contact points' Jacobians (P, 3, nv) in :func:`force_slopes`."""


def force_slopes(model: Model, scene: Scene, state: State, kin, cout, ctrl=None,
                 dt=None) -> ForceSlopes:
    """Stiffness and damping of the applied forces about ``state`` (:class:`ForceSlopes`).

    Contacts give ``Σ J_iᵀ K_i J_i`` and ``Σ J_iᵀ D_i J_i``
    (:func:`jaxsim.contact.contact_impedance`; geometric terms of the Jacobians' own
    change are left out), tendons ``Tᵀ diag(k) T`` and ``Tᵀ diag(b) T`` (their springs
    where stretched outside the dead band, :func:`jaxsim.tendon.dead_band_slopes`, their
    dampers and active limit spring-dampers), joints their springs, ``dof_damping``,
    friction slopes and active joint-limit spring-dampers on the diagonal. Affine-bias
    actuators under ``ctrl`` (nu,, default zero; ``dt`` the step for ``actearly``) add
    their position and velocity slopes ``gear² (−b1, −b2)``
    (:func:`jaxsim.actuator.actuator_force_slopes`: restoring, unclamped ones) on their
    dof's diagonal, or along their tendon (``gear² Tᵀ diag(·) T``)."""
    topo = model.topo
    dtype = state.qvel.dtype
    k_diag = model.jnt_stiffness[np.asarray(topo.dof_joint, dtype=int)].astype(dtype)
    b_diag = model.dof_damping.astype(dtype)
    if scene.actuator is not None:
        ka, ba = actuator.joint_force_slopes(model, scene.actuator, state.qpos, state.qvel)
        k_diag, b_diag = k_diag + ka, b_diag + ba
    servo = None
    if any(topo.actuator_biased):
        ctrl = jnp.zeros(topo.nu, dtype) if ctrl is None else ctrl
        k_act, b_act = actuator.actuator_force_slopes(model, scene.actuator, state.qpos,
                                                      state.qvel, ctrl, state.act, dt)
        g2 = model.actuator_gear.astype(dtype) ** 2
        servo = (g2 * k_act, g2 * b_act)
        ja, dofs = actuator.joint_actuators(model)
        if ja.size:
            k_diag = indexing.put(k_diag, dofs, indexing.take(servo[0], ja), add=True)
            b_diag = indexing.put(b_diag, dofs, indexing.take(servo[1], ja), add=True)
    tendons = {}
    if topo.ntendon:
        k_ten = tendon.dead_band_slopes(model, state.qpos).astype(dtype)
        b_ten = model.tendon_damping.astype(dtype)
        if scene.actuator is not None:
            kl, bl = actuator.tendon_limit_slopes(model, scene.actuator, state.qpos, state.qvel)
            k_ten, b_ten = k_ten + kl, b_ten + bl
        ta, pulled = actuator.tendon_actuators(model)
        if servo is not None and ta.size:
            k_ten = jnp.asarray(k_ten).at[pulled].add(indexing.take(servo[0], ta))
            b_ten = jnp.asarray(b_ten).at[pulled].add(indexing.take(servo[1], ta))
        tendons = {"tendon_jacobian": tendon.tendon_jacobian(model).astype(dtype),
                   "tendon_stiffness": k_ten, "tendon_damping": b_ten}
    if cout is None:
        return ForceSlopes(k_diag, b_diag, **tendons)
    # materialised once: every entry of the (nv, nv) contact sums reads all of it
    J = checkpoint_name(jax.lax.optimization_barrier(
        contact.contact_jacobians(model, scene.points, scene.terrain, kin, cout)),
        CONTACT_JACOBIAN_NAME)
    Kc, Dc = contact.contact_impedance(scene.contact, cout)
    return ForceSlopes(k_diag, b_diag, J, Kc, Dc, **tendons)


def implicit_velocity_step(model: Model, scene: Scene, state: State, ctrl: jax.Array, dt):
    """Velocity update of the linearly implicit Euler step (integrator ``"implicit"``).

    Solves ``(M + h B + h² K) Δq̇ = h (f − c − g − h K q̇)``, the first-order expansion of
    ``M Δq̇ = h f(q + h q̇⁺, q̇⁺)`` with ``K``, ``B`` from :func:`force_slopes`: the stiff
    spring-dampers (contacts, joint and tendon limits, friction, joint and tendon springs
    and dampers) act at the end of the step, which keeps a linear spring-damper stable at
    any ``h``; the fixed points (rest under load) are those of the explicit law.

    Actuators: an affine-bias actuator's velocity term ``b2 L̇`` enters ``B`` as
    ``gear² (−b2)`` through its moment arm (a joint's diagonal, or ``Tᵀ T`` of its
    tendon), as MuJoCo's ``implicitfast`` does (which also skips an actuator whose force
    is clamped by ``forcerange``). Its position term ``b1 L`` (a position servo's
    ``−kp``) enters ``K`` as ``gear² (−b1)`` too, as the joint springs do: the servo then
    acts at the end of the step, stable for any ``kp`` at any ``h``, where MuJoCo's
    ``implicitfast`` takes velocity derivatives only (a stiff servo's explicit spring
    bounds its step). The step therefore equals MuJoCo's ``implicitfast`` with each
    servo's ``b2`` replaced by ``b2 + h b1`` (and without joint springs, which both
    schemes treat differently). Returns ``(Δq̇ (nv,), new contact state, StepInfo)``; ``StepInfo.contact.force`` is the
    linearised force the step applied, ``F_i − K_i (h J_i q̇⁺) − D_i J_i Δq̇``."""
    kin = kinematics.forward_kinematics(model, state.qpos)
    qfrc, ext, cstate, cout = applied_forces(model, scene, state, ctrl, kin, dt)
    slopes = force_slopes(model, scene, state, kin, cout, ctrl, dt)
    h = jnp.asarray(dt, state.qvel.dtype)
    qvel = state.qvel
    # Δq̇ / h: tends to the explicit M⁻¹ (f − c − g) as h → 0 (the info of a zero step)
    qacc = dynamics.forward_dynamics(model, kin, qvel, qfrc - h * slopes.stiffness_times(qvel),
                                     ext, inertia_shift=slopes.inertia_shift(h),
                                     coupling=equality.rows(model, state.qpos, qvel))
    dv = h * qacc
    if cout is not None:
        J, Kc, Dc = slopes.jacobian, slopes.contact_stiffness, slopes.contact_damping
        # J q̇ is the product stiffness_times formed (one after XLA's CSE); J Δq̇ is new
        dv_pt = spatial.mv(J, dv)
        v_new = spatial.mv(J, qvel) + dv_pt
        force = cout.force - spatial.mv(Kc, h * v_new) - spatial.mv(Dc, dv_pt)
        cout = cout.replace(force=force)
    return dv, cstate, StepInfo(qacc, qfrc, cout)


INTEGRATORS = ("euler", "implicit", "rk4", "rk4-mjx")

_RK4_A = (0.5, 0.5, 1.0)
_RK4_B = (1 / 6, 1 / 3, 1 / 3, 1 / 6)


def _advance_activations(model: Model, state: State, act_dot, dt):
    """The activations after the step (:func:`jaxsim.actuator.next_activations`), None
    without any."""
    if state.act is None:
        return None
    return actuator.next_activations(model, state.act, act_dot, dt)


def _activation_rates(model: Model, state: State, ctrl):
    return None if state.act is None else actuator.activation_rates(model, ctrl, state.act)


def step(model: Model, scene: Scene, state: State, ctrl: jax.Array, dt,
         integrator: str = "euler") -> tuple[State, StepInfo]:
    """Advance ``state`` by ``dt`` seconds under actuator commands ``ctrl`` (nu,; N m for a
    unit-gain motor).

    ``integrator`` (static) is one of :data:`INTEGRATORS` (see the module docstring). Contact anchors
    are updated once per step from the first force evaluation (for RK4 the intermediate
    stages see the anchors of the step's start). Activations (``state.act``) advance as
    MuJoCo advances them: by :func:`jaxsim.actuator.next_activations` at the rate of the
    step's start (``"euler"``, ``"implicit"``) or at RK4's combined rate (the stages see
    ``act + a h act_dot`` of the previous stage, unclamped)."""
    act_dot = _activation_rates(model, state, ctrl)
    if integrator == "implicit":
        dv, cstate, info = implicit_velocity_step(model, scene, state, ctrl, dt)
        qvel = state.qvel + dv
        qpos, qvel = equality.project(model, integrate_positions(model, state.qpos, qvel, dt),
                                      qvel)
        return (State(qpos, qvel, state.time + dt, cstate,
                      _advance_activations(model, state, act_dot, dt)),
                dataclasses.replace(info, ctrl=ctrl))
    qacc, cstate, info = accelerations(model, scene, state, ctrl, dt)
    info = dataclasses.replace(info, ctrl=ctrl)
    if integrator == "euler":
        qvel = state.qvel + dt * qacc
        qpos = integrate_positions(model, state.qpos, qvel, dt)
    elif integrator in ("rk4", "rk4-mjx"):
        # Stage positions: "rk4" takes classic RK4 steps of q̇ = G(q) v in the embedding
        # (quaternion rate ½ q ⊗ ω, renormalised), which keeps fourth order on the rotation
        # group; "rk4-mjx" takes q0 ⊕ (a h v) by the exponential map, MJX's rule, which
        # mixes body-frame velocities of different stages and is second order in rotation.
        embed = integrator == "rk4"
        rate = (lambda q, v: position_rate(model, q, v)) if embed else (lambda q, v: v)
        advance = ((lambda d, h: normalize_quaternions(model, state.qpos + h * d)) if embed
                   else (lambda d, h: integrate_positions(model, state.qpos, d, h)))
        krate = rate(state.qpos, state.qvel)
        rate_sum, acc_sum = _RK4_B[0] * krate, _RK4_B[0] * qacc
        kacc, kact = qacc, act_dot
        act_sum = None if act_dot is None else _RK4_B[0] * act_dot
        for a, b in zip(_RK4_A, _RK4_B[1:]):
            stage = state.replace(qpos=advance(a * krate, dt), qvel=state.qvel + a * dt * kacc,
                                  time=state.time + a * dt)
            if kact is not None:
                stage = stage.replace(act=state.act + a * dt * kact)
                kact = _activation_rates(model, stage, ctrl)
                act_sum = act_sum + b * kact
            krate = rate(stage.qpos, stage.qvel)
            kacc, _, _ = accelerations(model, scene, stage, ctrl, dt)
            rate_sum, acc_sum = rate_sum + b * krate, acc_sum + b * kacc
        qvel = state.qvel + dt * acc_sum
        qpos = advance(rate_sum, dt)
        act_dot = act_sum
    else:
        raise InputError(f"unknown integrator {integrator!r}: use one of {INTEGRATORS}")
    qpos, qvel = equality.project(model, qpos, qvel)
    return (State(qpos, qvel, state.time + dt, cstate,
                  _advance_activations(model, state, act_dot, dt)), info)


def _is_bad(state: State) -> jax.Array:
    """Whether any coordinate of ``state`` is non-finite or above :data:`DIVERGENCE_LIMIT`
    in magnitude: one reduction per array (``jnp.max`` propagates NaN, and ``NaN <= x`` is
    false), so the check every step costs two small kernels."""
    largest = jnp.maximum(jnp.max(jnp.abs(state.qpos), initial=0.0),
                          jnp.max(jnp.abs(state.qvel), initial=0.0))
    return ~(largest <= DIVERGENCE_LIMIT)


def healthy() -> Health:
    return Health(jnp.asarray(False), jnp.asarray(-1, jnp.int32))


CHECKPOINTS = ("step", "block", "none")

STEP_SAVES = (dynamics.QACC_NAME, dynamics.FACTOR_NAME)
"""What the ``"step"`` checkpoint saves of each step besides its input state (names of
``jax.ad_checkpoint.checkpoint_name``): the accelerations and the factor of the implicit
step's matrix, which spare the backward pass the mass matrix, the bias forces and the
factorisation. Other sets (the forward kinematics' node poses,
:data:`jaxsim.kinematics.KINEMATICS_NAME`, too) are compared by
``experiments/profile_gradient.py --step-saves``."""


def zero_controller(params, ref, sensors, ctrl_state):
    """The passive robot: zero torque on every actuator."""
    return jnp.zeros_like(params), ctrl_state


def rollout(model: Model, scene: Scene, state: State, n_control: int, *, dt,
            integrator: str = "euler", control_every: int = 1, save_every: int = 1,
            controller: Callable = zero_controller, controller_params: Any = None,
            controller_state: Any = None, reference: Callable | None = None,
            sensors: Callable | None = None, sensor_delay: int = 0, key=None,
            log: Callable | None = None, health: Health | None = None, step_offset=0,
            checkpoint: str = "step", step_saves: tuple = STEP_SAVES):
    """Simulate ``n_control`` control periods of ``control_every`` physics steps each.

    ``controller(controller_params, ref, sensed, controller_state) -> (ctrl, state)`` is
    called once per control period with ``ref = reference(t)`` and ``sensed =
    sensors(model, scene, state, info, key)`` (``None`` when not given; ``info`` is the
    :class:`StepInfo` of the last physics step, ``key`` a fresh ``jax.random`` key per
    period split from ``key``, or ``None``), delayed by ``sensor_delay`` whole control
    periods (a ring buffer in the carry, filled with the first reading); the default controller
    applies zero torque (then ``controller_params`` must be a zero (nu,) array or ``None``).
    Every ``save_every`` control periods ``log(model, scene, state, info)`` (default: the
    state itself) is recorded. ``n_control`` must be a multiple of ``save_every``.

    Returns ``(state, controller_state, health, logs)`` with ``logs`` stacked along a
    leading time axis of ``n_control // save_every``.

    ``checkpoint`` (static) sets what reverse-mode gradients store, one of
    :data:`CHECKPOINTS`: ``"step"`` (default) rematerialises each physics step
    (``jax.checkpoint``), so the tape is the state before each step plus
    ``step_saves`` (static; default :data:`STEP_SAVES`), and the backward pass recomputes
    one step at a time (measured faster than storing every intermediate, and tens of times
    less memory); ``"block"`` rematerialises each block of ``save_every`` control periods
    (the tape is the saved states; one more forward pass); ``"none"`` stores every
    intermediate of every step."""
    if checkpoint not in CHECKPOINTS:
        raise ValueError(f"unknown checkpoint {checkpoint!r}: use one of {CHECKPOINTS}")
    if n_control % save_every:
        raise ValueError(f"n_control={n_control} is not a multiple of save_every={save_every}")
    if controller_params is None:
        controller_params = jnp.zeros(model.topo.nu, state.qvel.dtype)
    health = healthy() if health is None else health
    log = log or (lambda m, s, st, info: st)

    one_step = lambda m, s, st, ctrl: step(m, s, st, ctrl, dt, integrator)
    if checkpoint == "step":
        one_step = jax.checkpoint(  # (scan already prevents CSE)
            one_step, prevent_cse=False,
            policy=jax.checkpoint_policies.save_only_these_names(*step_saves))

    def physics(carry, _):
        st, hl, ctrl, k = carry
        new, info = one_step(model, scene, st, ctrl)
        bad = _is_bad(new) & ~hl.diverged
        hl = Health(hl.diverged | bad, jnp.where(bad, k, hl.first_bad_step))
        new = jax.tree_util.tree_map(lambda a, b: jnp.where(hl.diverged, a, b), st, new)
        return (new, hl, ctrl, k + 1), info

    def read(st, info, rng):
        if sensors is None:
            return None, rng
        if rng is None:
            return sensors(model, scene, st, info, None), None
        rng, sub = jax.random.split(rng)
        return sensors(model, scene, st, info, sub), rng

    def control_period(carry, _):
        st, cs, hl, k, last_info, buf, rng = carry
        ref = reference(st.time) if reference is not None else None
        sensed, rng = read(st, last_info, rng)
        if sensor_delay:
            buf = sensor_lib.push(buf, sensed)
            sensed = sensor_lib.read(buf, sensor_delay)
        ctrl, cs = controller(controller_params, ref, sensed, cs)
        (st, hl, _, k), infos = jax.lax.scan(physics, (st, hl, ctrl, k), None,
                                             length=control_every)
        info = jax.tree_util.tree_map(lambda x: x[-1], infos)
        return (st, cs, hl, k, info, buf, rng), None

    def block(carry, _):
        if save_every == 1:  # no length-1 scan: each nested scan adds to tracing and AD
            carry, _ = control_period(carry, None)
        else:
            carry, _ = jax.lax.scan(control_period, carry, None, length=save_every)
        st, info = carry[0], carry[4]
        return carry, log(model, scene, st, info)

    if checkpoint == "block":
        block = jax.checkpoint(block)
    _, info0 = step(model, scene, state, jnp.zeros(model.topo.nu, state.qvel.dtype), 0.0 * dt,
                    integrator)
    k0 = jnp.asarray(step_offset, jnp.int32)
    buf = None
    if sensor_delay:
        first, _ = read(state, info0, key)
        buf = sensor_lib.delay_line(first, sensor_delay)
    carry = (state, controller_state, health, k0, info0, buf, key)
    carry, logs = jax.lax.scan(block, carry, None, length=n_control // save_every)
    return carry[0], carry[1], carry[2], logs
