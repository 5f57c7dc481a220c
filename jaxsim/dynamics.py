"""Floating-base rigid-body dynamics: eq. (1) of the paper,

    M(q) q̈ + c(q, q̇) + g(q) = [0; τ_L] + passive(q, q̇) + Jᵀ F.

All quantities are in MuJoCo's layout (qvel = [base linear velocity in world, base angular
velocity in the base frame, joint velocities]) and computed densely from the dof motion
vectors of :func:`jaxsim.kinematics.forward_kinematics` with the static ancestor masks of
the :class:`~jaxsim.types.Topology` (a handful of batched matrix products, no per-body
Python loop):

* RNEA (inverse dynamics) in world Plücker coordinates: body velocities ``V = (A ⊙ q̇) S``,
  accelerations ``a = a_g + A (S q̈ + Ṡ q̇)``, body forces ``f = I a + V ×* I V - f_ext``,
  joint forces ``τ_k = s_k · Σ_{b below k} f_b``.
* CRBA (mass matrix): composite inertias ``Ic_k = Σ_{b below k} I_b`` (one product with
  the mask), ``M_kl = s_k · Ic_l s_l`` for ``k`` above ``l``; armature on the diagonal.

``Ṡ q̇`` uses the velocity of the frame before each joint (the free joint's rotation is
after its translation), as MuJoCo's ``cdof_dot`` does. Armature (reflected rotor
inertia, the motor equation's ``J_m`` through the gear ratio) is part of ``M`` and of
:func:`inverse_dynamics`, as in MuJoCo.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from jaxsim import spatial
from jaxsim.kinematics import Kinematics, body_velocities
from jaxsim.types import JointType, Model


def world_inertias(model: Model, kin: Kinematics):
    """Per-body mass (nbody,), world CoM (nbody, 3) and world-axes inertia about the CoM
    (nbody, 3, 3)."""
    Ic = kin.body_rot @ model.body_inertia @ jnp.swapaxes(kin.body_rot, -1, -2)
    return model.body_mass, kin.body_com, Ic


def _bias_accelerations(model: Model, kin: Kinematics, qvel: jax.Array) -> jax.Array:
    """``ṡ_k q̇_k`` per dof (nv, 6): the velocity-product acceleration each dof adds."""
    P = jnp.asarray(model.topo.dof_pre_velocity_mask, qvel.dtype)
    S = kin.dof_motion
    V_pre = (P * qvel) @ S
    return spatial.cross_motion(V_pre, S) * qvel[:, None]


def inverse_dynamics(model: Model, kin: Kinematics, qvel: jax.Array, qacc: jax.Array,
                     external_forces: jax.Array | None = None,
                     gravity: bool = True) -> jax.Array:
    """Generalised forces (nv,) that produce ``qacc``: ``M q̈ + c + g - Σ J_bᵀ f_b`` (RNEA).

    ``external_forces`` (nbody, 6): spatial forces ``[moment about world origin; force]``
    (N m, N; world) acting on each body (:func:`jaxsim.spatial.force_at_point` builds them).
    ``gravity=False`` drops the gravity term (the paper's eq. 19 with g = 0)."""
    topo = model.topo
    dtype = qvel.dtype
    A = jnp.asarray(topo.body_dof_mask, dtype)
    S = kin.dof_motion
    V = body_velocities(model, kin, qvel)
    acc = A @ (S * qacc[:, None] + _bias_accelerations(model, kin, qvel))
    if gravity:
        acc = acc + jnp.concatenate([jnp.zeros(3, dtype), -model.gravity])
    m, c, Ic = world_inertias(model, kin)
    f = spatial.apply_inertia(m, c, Ic, acc) + spatial.cross_force(
        V, spatial.apply_inertia(m, c, Ic, V))
    if external_forces is not None:
        f = f - external_forces
    tau = jnp.sum(S * (A.T @ f), axis=-1)
    return tau + model.dof_armature * qacc


def coriolis_forces(model: Model, kin: Kinematics, qvel: jax.Array) -> jax.Array:
    """Coriolis and centrifugal forces ``c(q, q̇)`` (nv,), gravity excluded."""
    return inverse_dynamics(model, kin, qvel, jnp.zeros_like(qvel), gravity=False)


def gravity_forces(model: Model, kin: Kinematics) -> jax.Array:
    """Gravity forces ``g(q)`` (nv,) (the generalised force gravity must be balanced by)."""
    z = jnp.zeros(model.topo.nv, kin.dof_motion.dtype)
    return inverse_dynamics(model, kin, z, z, gravity=True)


def bias_forces(model: Model, kin: Kinematics, qvel: jax.Array) -> jax.Array:
    """``c(q, q̇) + g(q)`` (nv,): MuJoCo's ``qfrc_bias``."""
    return inverse_dynamics(model, kin, qvel, jnp.zeros_like(qvel), gravity=True)


def composite_inertias(model: Model, kin: Kinematics) -> jax.Array:
    """(nv, 6, 6): spatial inertia (world origin) of everything each dof moves."""
    m, c, Ic = world_inertias(model, kin)
    I6 = spatial.spatial_inertia(m, c, Ic)
    A = jnp.asarray(model.topo.body_dof_mask, I6.dtype)
    return jnp.einsum("bk,bij->kij", A, I6)


def mass_matrix(model: Model, kin: Kinematics) -> jax.Array:
    """Joint-space inertia matrix ``M(q)`` (nv, nv), armature included (CRBA, dense)."""
    S = kin.dof_motion
    F = jnp.einsum("kij,kj->ki", composite_inertias(model, kin), S)
    X = S @ F.T  # X[k, l] = s_k · Ic_l s_l
    U = model.topo.dof_ancestor_mask
    M = jnp.where(U, X, jnp.where(U.T, X.T, 0.0))
    return M + jnp.diag(model.dof_armature)


def passive_forces(model: Model, qpos: jax.Array, qvel: jax.Array) -> jax.Array:
    """Joint spring and damper forces (nv,): ``-k (q - q_spring) - d q̇``.

    Hinge/slide springs act on the coordinate; ball and free-joint rotational springs on
    the rotation vector ``log(q_spring⁻¹ q)`` (MuJoCo's ``qfrc_spring``); a free joint's
    translation spring on its position. Joint limits and friction are not here (they are
    contact-like forces of the simulation stage)."""
    topo = model.topo
    spring = jnp.zeros(topo.nv, qvel.dtype)
    for j, jt in enumerate(topo.joint_type):
        qa, da = topo.joint_qadr[j], topo.joint_dadr[j]
        k = model.jnt_stiffness[j]
        if jt in (JointType.HINGE, JointType.SLIDE):
            spring = spring.at[da].set(-k * (qpos[qa] - model.qpos_spring[qa]))
        elif jt == JointType.BALL:
            dq = spatial.quat_difference_local(qpos[qa:qa + 4], model.qpos_spring[qa:qa + 4])
            spring = spring.at[da:da + 3].set(-k * dq)
        elif jt == JointType.FREE:
            spring = spring.at[da:da + 3].set(-k * (qpos[qa:qa + 3] - model.qpos_spring[qa:qa + 3]))
            dq = spatial.quat_difference_local(qpos[qa + 3:qa + 7],
                                               model.qpos_spring[qa + 3:qa + 7])
            spring = spring.at[da + 3:da + 6].set(-k * dq)
    return spring - model.dof_damping * qvel


def forward_dynamics(model: Model, kin: Kinematics, qvel: jax.Array, qfrc: jax.Array,
                     external_forces: jax.Array | None = None) -> jax.Array:
    """Accelerations ``q̈`` (nv,) under generalised forces ``qfrc`` (nv,; actuation plus
    passive) and optional body ``external_forces`` (see :func:`inverse_dynamics`):
    ``M q̈ = qfrc + Σ J_bᵀ f_b - c - g``, solved by Cholesky."""
    rhs = qfrc - inverse_dynamics(model, kin, qvel, jnp.zeros_like(qvel), external_forces)
    L = jnp.linalg.cholesky(mass_matrix(model, kin))
    return jax.scipy.linalg.cho_solve((L, True), rhs)


def momentum(model: Model, kin: Kinematics, qvel: jax.Array) -> jax.Array:
    """Total spatial momentum (6,): linear (kg m/s) then angular about the world origin
    (kg m^2/s), world frame — the run-file ``momentum`` layout."""
    m, c, Ic = world_inertias(model, kin)
    h = jnp.sum(spatial.apply_inertia(m, c, Ic, body_velocities(model, kin, qvel)), axis=0)
    return jnp.concatenate([h[3:], h[:3]])


def centroidal_momentum_matrix(model: Model, kin: Kinematics) -> jax.Array:
    """Centroidal momentum matrix ``A_G`` (6, nv): ``A_G q̇`` = [linear momentum; angular
    momentum about the whole-body CoM] (world axes)."""
    S = kin.dof_motion
    F = jnp.einsum("kij,kj->ki", composite_inertias(model, kin), S)  # momentum per unit q̇_k
    m = model.body_mass
    com = jnp.einsum("b,bi->i", m, kin.body_com) / jnp.sum(m)
    lin = F[:, 3:]
    ang = F[:, :3] - jnp.cross(com, lin)
    return jnp.concatenate([lin, ang], -1).T


def kinetic_energy(model: Model, kin: Kinematics, qvel: jax.Array) -> jax.Array:
    """Kinetic energy (J): ``½ q̇ᵀ M q̇`` (armature included)."""
    m, c, Ic = world_inertias(model, kin)
    V = body_velocities(model, kin, qvel)
    body = 0.5 * jnp.sum(V * spatial.apply_inertia(m, c, Ic, V))
    return body + 0.5 * jnp.sum(model.dof_armature * qvel ** 2)


def potential_energy(model: Model, kin: Kinematics) -> jax.Array:
    """Gravitational potential energy (J), zero at the world origin: ``-Σ m_b g·c_b``."""
    return -jnp.sum(model.body_mass * (kin.body_com @ model.gravity))


def eq1_blocks(model: Model, M: jax.Array, c: jax.Array, g: jax.Array) -> dict:
    """The block structure of the paper's eq. (1) for a floating-base model:
    ``B_M_B`` (6, 6), ``B_M_L`` (6, nL), ``L_M_B``, ``L_M_L`` (nL, nL), ``c_B``, ``c_L``,
    ``g_B``, ``g_L``, and ``limbs``: (name, dof indices into x_L) per limb. Base rows are
    [linear (world), angular (base frame)], MuJoCo's layout."""
    if not model.topo.floating_base:
        raise ValueError("eq. (1) blocks need a floating base (a free joint on body 1)")
    b, l = slice(0, 6), slice(6, None)
    limbs = tuple((name, tuple(int(k) - 6 for k in dofs))
                  for name, dofs in model.topo.limb_dofs())
    return {"B_M_B": M[b, b], "B_M_L": M[b, l], "L_M_B": M[l, b], "L_M_L": M[l, l],
            "c_B": c[b], "c_L": c[l], "g_B": g[b], "g_L": g[l], "limbs": limbs}

