"""The largest stable step of the joints' and tendons' spring-dampers, from the inertia each
one moves, and spring-damper gains from a time constant.

A dof's or tendon's springs and dampers (joint-limit springs, joint damping and stiffness,
the restoring gains of affine-bias actuators such as position and velocity servos, the
tendon's own and its limit's) act on its *effective inertia*, the inertia it feels with
every other dof free (:func:`effective_joint_inertia`,
:func:`effective_tendon_inertia`: ``1 / (M⁻¹)_kk`` and ``1 / (J M⁻¹ Jᵀ)_tt``).
Semi-implicit Euler integrates ``I ẍ = −k x − b ẋ`` stably only below a step set by
``k / I`` and ``b / I`` (:func:`joint_stable_timestep`, :func:`tendon_stable_timestep`);
:mod:`jaxsim.sim` checks a run's step against them before it starts.
:func:`limit_gains_from_timeconst` gives the limit spring-damper of a time constant and a
damping ratio.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from jaxsim import tendon
from jaxsim.actuator import joint_actuators, limited_joints, limited_tendons, tendon_actuators
from jaxsim.kinematics import Kinematics
from jaxsim.types import ActuatorParams, JointType, Model


def effective_joint_inertia(model: Model, kin: Kinematics) -> jax.Array:
    """Effective inertia (nv,) each dof feels with all other dofs free: ``1 / (M⁻¹)_kk``
    (kg m² or kg; armature included). Always ≥ the dof's armature and ≤ ``M_kk``."""
    from jaxsim.dynamics import mass_matrix

    M = mass_matrix(model, kin)
    L = jnp.linalg.cholesky(M)
    Minv = jax.scipy.linalg.cho_solve((L, True), jnp.eye(M.shape[0], dtype=M.dtype))
    return 1.0 / jnp.diagonal(Minv)


def limit_gains_from_timeconst(model: Model, inertia: jax.Array, timeconst=0.02,
                               dampratio=1.0):
    """Joint-limit ``(stiffness, damping)`` (njnt,) from a time constant (s) and damping
    ratio, MuJoCo ``solref``-like: ``k = I / tc²``, ``d = 2 ζ I / tc`` with ``I`` the dof
    ``inertia`` (nv,) of each joint's first dof (e.g. :func:`effective_joint_inertia`).
    Pass the result to :func:`jaxsim.actuator.actuator_params_from_model` as
    ``limit_stiffness`` and ``limit_damping``. Non-hinge/slide joints get 0 (they have no
    limit force here)."""
    topo = model.topo
    inertia = jnp.asarray(inertia)
    dadr = np.asarray(topo.joint_dadr, np.int32)
    use = np.asarray([t in (JointType.HINGE, JointType.SLIDE) for t in topo.joint_type])
    I = jnp.where(use, inertia[dadr], 0.0)
    tc = jnp.asarray(timeconst, I.dtype)
    return I / tc ** 2, 2.0 * jnp.asarray(dampratio, I.dtype) * I / tc


def joint_stable_timestep(model: Model, params: ActuatorParams, inertia: jax.Array
                          ) -> jax.Array:
    """Largest stable semi-implicit-Euler step (s) of the joint-space spring-dampers, the
    minimum over dofs of the bound for ``I ẍ = −k x − b ẋ``:

        dt < (−β + √(β² + 4α)) / α,  α = k/I, β = b/I   (2/β when k = 0)

    with ``k`` the joint-limit stiffness (limited hinge/slide joints, active outside the
    range), ``b = limit_damping + dof_damping + viscous + coulomb/width`` (the smooth
    Coulomb law's slope at rest), both plus the servo gains ``gear² (−b1, −b2)`` of the
    affine-bias joint actuators (:func:`jaxsim.actuator.actuator_force_slopes`,
    unclamped), and ``I`` the dof ``inertia`` (nv,), e.g. :func:`effective_joint_inertia`
    or, as a conservative floor, ``model.dof_armature``. Returns +inf when nothing bounds
    the step. The hard Coulomb law (width 0) is not bounded by this (it chatters instead:
    :mod:`jaxsim.actuator`)."""
    topo = model.topo
    inertia = jnp.asarray(inertia)
    dtype = inertia.dtype
    k = jnp.zeros(topo.nv, dtype)
    b = jnp.asarray(model.dof_damping, dtype) + params.viscous
    w = params.friction_width
    b = b + jnp.where(w > 0, params.coulomb / jnp.where(w > 0, w, 1.0), 0.0)
    js, _, da = limited_joints(model)
    if js.size:
        k = k.at[da].set(params.limit_stiffness[js])
        b = b.at[da].add(params.limit_damping[js])
    k, b = _plus_servo_gains(model, *joint_actuators(model), k, b)
    return _euler_stable_timestep(k, b, inertia)


def _plus_servo_gains(model: Model, actuators: np.ndarray, targets: np.ndarray, k, b):
    """``(k, b)`` with the restoring stiffness and damping ``gear² (max(−b1, 0),
    max(−b2, 0))`` of the affine-bias ones among ``actuators`` added at the dof or tendon
    each drives (``targets``)."""
    servo = np.asarray([model.topo.actuator_biased[a] for a in actuators], bool)
    if not servo.any():
        return k, b
    ids, at = actuators[servo], targets[servo]
    g2 = jnp.asarray(model.actuator_gear, k.dtype)[ids] ** 2
    bias = jnp.asarray(model.actuator_bias, k.dtype)[ids]
    return (k.at[at].add(g2 * jnp.maximum(-bias[:, 1], 0.0)),
            b.at[at].add(g2 * jnp.maximum(-bias[:, 2], 0.0)))


def _euler_stable_timestep(k, b, inertia):
    """Semi-implicit Euler's stable step (s) of ``I ẍ = −k x − b ẋ``, the minimum over the
    entries of ``(−β + √(β² + 4α)) / α`` (``2/β`` where ``k = 0``), ``α = k/I``,
    ``β = b/I``; +inf where nothing bounds it."""
    alpha, beta = k / inertia, b / inertia
    safe_a = jnp.where(alpha > 0, alpha, 1.0)
    dt_spring = (-beta + jnp.sqrt(beta ** 2 + 4.0 * alpha)) / safe_a
    dt_damper = 2.0 / jnp.where(beta > 0, beta, 1.0)
    dt = jnp.where(alpha > 0, dt_spring, jnp.where(beta > 0, dt_damper, jnp.inf))
    return jnp.min(dt) if dt.size else jnp.asarray(jnp.inf, inertia.dtype)


def effective_tendon_inertia(model: Model, kin: Kinematics) -> jax.Array:
    """Effective inertia (ntendon,) along each tendon with every dof free:
    ``1 / (J M⁻¹ Jᵀ)_tt`` (kg, for a tendon length in m), the mass its force accelerates."""
    from jaxsim.dynamics import mass_matrix

    M = mass_matrix(model, kin)
    J = tendon.tendon_jacobian(model).astype(M.dtype)
    MinvJt = jax.scipy.linalg.cho_solve((jnp.linalg.cholesky(M), True), J.T)
    return 1.0 / jnp.sum(J * MinvJt.T, axis=-1)


def tendon_stable_timestep(model: Model, params: ActuatorParams, inertia: jax.Array
                           ) -> jax.Array:
    """Largest stable semi-implicit-Euler step (s) of the tendon spring-dampers, the bound
    of :func:`joint_stable_timestep` per tendon with ``k = tendon_stiffness`` (plus
    ``tendon_limit_stiffness`` on a limited tendon: both may pull at once),
    ``b = tendon_damping`` (plus ``tendon_limit_damping``), both plus the servo gains of
    the affine-bias actuators pulling it, and ``I`` the tendon's ``inertia`` (ntendon,)
    (:func:`effective_tendon_inertia`). +inf without tendons."""
    inertia = jnp.asarray(inertia)
    k = jnp.asarray(model.tendon_stiffness, inertia.dtype)
    b = jnp.asarray(model.tendon_damping, inertia.dtype)
    ts = limited_tendons(model)
    if ts.size:
        k = k.at[ts].add(params.tendon_limit_stiffness[ts])
        b = b.at[ts].add(params.tendon_limit_damping[ts])
    k, b = _plus_servo_gains(model, *tendon_actuators(model), k, b)
    return _euler_stable_timestep(k, b, inertia)
