"""Fixed tendons (MuJoCo ``<tendon><fixed>``): lengths, Jacobians and passive forces.

A fixed tendon is a linear combination of hinge and slide coordinates,

    L = Σ_j c_j q_j        (qpos itself, not measured from qpos0, as MuJoCo's ``ten_length``)

with ``c_j`` = ``Model.tendon_coef``; its units are those of ``c q`` (rad or m times the
coefficient's unit; "m" below). Its Jacobian ``J = ∂L/∂q`` (ntendon, nv) is constant
(MuJoCo's ``ten_J``), its velocity ``L̇ = J q̇`` (``ten_velocity``). A tendon force ``f``
(N, along the tendon, positive lengthening) acts on the joints as ``Jᵀ f``.

Passive tendon force (MuJoCo's tendon spring and damper, part of ``qfrc_passive``):

    f = −k (L − clip(L, lo, hi)) − b L̇

with ``k`` = ``tendon_stiffness`` (N/m), ``b`` = ``tendon_damping`` (N s/m) and
``[lo, hi]`` = ``tendon_lengthspring``: a dead band in which the spring is slack (``lo ==
hi``: an ordinary spring of rest length ``lo``). The compiler resolves the file's default
``springlength="-1"`` to the tendon's length at ``qpos_spring`` (the joints' ``springref``
configuration), which is what ``tendon_lengthspring`` holds.

Every number is a leaf of :class:`~jaxsim.types.Model`; the tendons' joints are static
(``Topology.tendon_joint``). This module reads only :mod:`jaxsim.types`.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from jaxsim.types import Model

__all__ = [
    "couples_branches",
    "dead_band_slopes",
    "passive_forces",
    "spring_energy",
    "tendon_forces",
    "tendon_jacobian",
    "tendon_lengths",
    "tendon_velocities",
]


def _terms(model: Model) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Static per joint term of every tendon, in ``tendon_coef`` order: (tendon index,
    qpos address, dof address) of the term's hinge or slide joint."""
    topo = model.topo
    rows, qadr, dadr = [], [], []
    for t, joints in enumerate(topo.tendon_joint):
        for j in joints:
            rows.append(t)
            qadr.append(topo.joint_qadr[j])
            dadr.append(topo.joint_dadr[j])
    as_int = lambda x: np.asarray(x, dtype=np.int32)
    return as_int(rows), as_int(qadr), as_int(dadr)


def tendon_jacobian(model: Model) -> jax.Array:
    """Tendon Jacobian ``J = ∂L/∂q`` (ntendon, nv), m/rad or m/m: each tendon's joint
    coefficients at its joints' dofs (terms on one joint add up); MuJoCo's ``ten_J``."""
    rows, _, dadr = _terms(model)
    coef = jnp.asarray(model.tendon_coef)
    J = jnp.zeros((model.topo.ntendon, model.topo.nv), coef.dtype)
    return J if rows.size == 0 else J.at[rows, dadr].add(coef)


def tendon_lengths(model: Model, qpos: jax.Array) -> jax.Array:
    """Tendon lengths ``L = Σ_j c_j qpos_j`` (..., ntendon), m, of ``qpos`` (..., nq) (any
    leading batch axes); MuJoCo's ``ten_length``."""
    rows, qadr, _ = _terms(model)
    qpos = jnp.asarray(qpos)
    L = jnp.zeros(qpos.shape[:-1] + (model.topo.ntendon,), qpos.dtype)
    return L if rows.size == 0 else L.at[..., rows].add(model.tendon_coef * qpos[..., qadr])


def tendon_velocities(model: Model, qvel: jax.Array) -> jax.Array:
    """Tendon velocities ``L̇ = J q̇`` (ntendon,), m/s; MuJoCo's ``ten_velocity``."""
    rows, _, dadr = _terms(model)
    v = jnp.zeros(model.topo.ntendon, qvel.dtype)
    return v if rows.size == 0 else v.at[rows].add(model.tendon_coef * qvel[dadr])


def _stretch(model: Model, length: jax.Array) -> jax.Array:
    """How far each length lies outside its spring's dead band (ntendon,), m: ``L − hi``
    above it, ``L − lo`` below it, 0 inside."""
    lo, hi = model.tendon_lengthspring[:, 0], model.tendon_lengthspring[:, 1]
    return length - jnp.clip(length, lo, hi)


def tendon_forces(model: Model, qpos: jax.Array, qvel: jax.Array) -> jax.Array:
    """Passive tendon forces (ntendon,), N along each tendon (positive lengthens it):
    ``−k (L − clip(L, lo, hi)) − b L̇`` (module docstring)."""
    stretch = _stretch(model, tendon_lengths(model, qpos))
    return (-model.tendon_stiffness * stretch
            - model.tendon_damping * tendon_velocities(model, qvel))


def passive_forces(model: Model, qpos: jax.Array, qvel: jax.Array) -> jax.Array:
    """Generalised force (nv,) of the tendon springs and dampers, ``Jᵀ f`` with ``f`` of
    :func:`tendon_forces` (N m or N per dof): MuJoCo's tendon part of ``qfrc_passive``."""
    rows, _, dadr = _terms(model)
    out = jnp.zeros(model.topo.nv, qvel.dtype)
    if rows.size == 0:
        return out
    f = tendon_forces(model, qpos, qvel)
    return out.at[dadr].add(model.tendon_coef * f[rows])


def dead_band_slopes(model: Model, qpos: jax.Array) -> jax.Array:
    """Local stiffness of each tendon spring (ntendon,), N/m: ``k`` where the length lies
    outside the dead band (the spring pulls), 0 inside it. The damper's slope is
    ``tendon_damping`` everywhere. With :func:`tendon_jacobian`, ``Jᵀ diag(·) J`` is the
    tendons' part of ``−∂qfrc/∂q``."""
    outside = _stretch(model, tendon_lengths(model, qpos)) != 0
    return jnp.where(outside, model.tendon_stiffness, 0.0)


def couples_branches(model: Model) -> bool:
    """Whether a tendon spans two dofs neither of which is an ancestor of the other (its
    ``Jᵀ k J`` then has entries outside the tree pattern of the mass matrix)."""
    anc = np.asarray(model.topo.dof_ancestor_mask, dtype=bool)
    rows, _, dadr = _terms(model)
    for t in range(model.topo.ntendon):
        dofs = dadr[rows == t]
        if not np.all((anc | anc.T)[np.ix_(dofs, dofs)]):
            return True
    return False


def spring_energy(model: Model, qpos) -> jax.Array:
    """Energy (J) stored in the tendon springs at ``qpos`` (..., nq) (numpy or traced, any
    leading batch axes): ``Σ ½ k (L − clip(L, lo, hi))²``."""
    L = tendon_lengths(model, qpos)
    band = np.asarray(model.tendon_lengthspring, float)
    stretch = L - jnp.clip(L, band[:, 0], band[:, 1])
    return jnp.sum(0.5 * np.asarray(model.tendon_stiffness, float) * stretch ** 2, axis=-1)
