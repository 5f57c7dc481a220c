"""Joint couplings: hinges and slides whose coordinate is a polynomial of another joint's.

MuJoCo's joint equality (``<equality><joint joint1="f" joint2="l" polycoef="c0 … c4"/>``)
and a URDF's ``<mimic>`` (which MuJoCo's compiler turns into one with ``c0`` = offset,
``c1`` = multiplier) tie a *follower* joint ``f`` to a *leader* ``l``:

    r = (q_f − q0_f) − p(x) = 0,   x = q_l − q0_l,   p(x) = c0 + c1 x + c2 x² + c3 x³ + c4 x⁴

(without ``joint2``: ``q_f − q0_f = c0``), with ``q0`` the model's reference configuration.
MuJoCo enforces this as a soft constraint of its solver (``solref``/``solimp``); jaxsim
holds it exactly, in two parts:

* the dynamics: :func:`jaxsim.dynamics.forward_dynamics` given :func:`rows` solves
  ``M q̈ = f + Gᵀ λ``, ``G q̈ = b`` with the factorisation of ``M`` it already has
  (``λ`` the coupling forces, ``G = ∂r/∂q``, ``b = p''(x) q̇_l²``);
* the state: :func:`project` sets each follower's coordinate and velocity from its leader's
  after every step, so a rollout stays on the coupling manifold to rounding, without
  drift or stabilisation terms. For a linear coupling (every ``<mimic>``) the step
  already keeps ``G q̇ = 0`` and the projection only removes rounding.

Followers of followers are allowed (the topology orders each coupling after the one that
sets its leader); a joint following two joints and cycles are refused when loading.
Units: rad for hinges, m for slides.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from jaxsim.types import CouplingRows, Model


def _addresses(model: Model):
    """Static index arrays: follower qpos/dof, leader qpos/dof (0 where there is none) and
    a mask of the couplings that have a leader."""
    topo = model.topo
    fol = np.asarray(topo.coupling_follower, dtype=int)
    lead = np.asarray(topo.coupling_leader, dtype=int)
    has = lead >= 0
    safe = np.where(has, lead, 0)
    qadr, dadr = np.asarray(topo.joint_qadr, dtype=int), np.asarray(topo.joint_dadr, dtype=int)
    return qadr[fol], dadr[fol], np.where(has, qadr[safe], 0), np.where(has, dadr[safe], 0), has


def polynomial(coef: jax.Array, x: jax.Array):
    """``(p(x), p'(x), p''(x))`` of the quartics ``coef`` (..., 5) (``c0 … c4``) at ``x``."""
    c0, c1, c2, c3, c4 = (coef[..., k] for k in range(5))
    p = c0 + x * (c1 + x * (c2 + x * (c3 + x * c4)))
    dp = c1 + x * (2 * c2 + x * (3 * c3 + x * 4 * c4))
    ddp = 2 * c2 + x * (6 * c3 + x * 12 * c4)
    return p, dp, ddp


def _leader_offsets(model: Model, qpos: jax.Array) -> jax.Array:
    _, _, lq, _, has = _addresses(model)
    return jnp.where(has, qpos[lq] - model.qpos0[lq], 0.0)


def residual(model: Model, qpos: jax.Array) -> jax.Array:
    """Coupling residuals ``r`` (ncoupling,) at ``qpos`` (MuJoCo's ``efc_pos`` of the
    joint-equality rows; rad or m)."""
    fq = _addresses(model)[0]
    p, _, _ = polynomial(model.coupling_polycoef, _leader_offsets(model, qpos))
    return qpos[fq] - model.qpos0[fq] - p


def _jacobian(model: Model, dp: jax.Array, dtype) -> jax.Array:
    _, fd, _, ld, has = _addresses(model)
    rows = np.arange(model.topo.ncoupling)
    G = jnp.zeros((model.topo.ncoupling, model.topo.nv), dtype).at[rows, fd].set(1.0)
    return G.at[rows, ld].add(jnp.where(has, -dp, 0.0))


def jacobian(model: Model, qpos: jax.Array) -> jax.Array:
    """``G = ∂r/∂q`` (ncoupling, nv) in velocity coordinates (MuJoCo's ``efc_J`` rows of the
    joint equalities): 1 at the follower's dof, ``−p'(x)`` at the leader's."""
    _, dp, _ = polynomial(model.coupling_polycoef, _leader_offsets(model, qpos))
    return _jacobian(model, dp, qpos.dtype)


def rows(model: Model, qpos: jax.Array, qvel: jax.Array) -> CouplingRows | None:
    """The couplings at ``(qpos, qvel)`` as ``G q̈ = b`` (:class:`CouplingRows`), or
    ``None`` for a model without couplings (what :func:`jaxsim.dynamics.forward_dynamics`
    takes as ``coupling``)."""
    if not model.topo.ncoupling:
        return None
    _, _, _, ld, has = _addresses(model)
    _, dp, ddp = polynomial(model.coupling_polycoef, _leader_offsets(model, qpos))
    bias = jnp.where(has, ddp * qvel[ld] ** 2, 0.0)
    return CouplingRows(_jacobian(model, dp, qpos.dtype), bias)


def project(model: Model, qpos: jax.Array, qvel: jax.Array) -> tuple[jax.Array, jax.Array]:
    """``(qpos, qvel)`` with every follower set from its leader: ``q_f = q0_f + p(x)``,
    ``q̇_f = p'(x) q̇_l``, in the topology's order (a leader that follows another joint is
    set first). Leaders and uncoupled joints are unchanged."""
    fq, fd, lq, ld, has = _addresses(model)
    coef = model.coupling_polycoef
    for i in range(model.topo.ncoupling):
        x = qpos[lq[i]] - model.qpos0[lq[i]] if has[i] else jnp.zeros((), qpos.dtype)
        p, dp, _ = polynomial(coef[i], x)
        qpos = qpos.at[fq[i]].set(model.qpos0[fq[i]] + p)
        qvel = qvel.at[fd[i]].set(dp * qvel[ld[i]] if has[i] else jnp.zeros((), qvel.dtype))
    return qpos, qvel
