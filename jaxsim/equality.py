"""Loop-closing equalities held exactly: MuJoCo's ``<equality><connect>``, ``<weld>`` and
``<tendon>`` (closed chains: four-bar knees, parallel ankles, coupled tendons).

Each equality is a residual ``r(q) = 0`` (MuJoCo's ``efc_pos`` rows, from ``eq_data`` as
MuJoCo's compiler fills it, ``Model.equality_data``):

* connect (3 rows, m): ``r = p₁ − p₂``, the world positions of an anchor on body 1
  (``eq_data[0:3]``, body-1 frame) and of the point of body 2 it is pinned to
  (``eq_data[3:6]``, body-2 frame); with sites, the two sites' positions.
* weld (6 rows): ``r = [p₁ − p₂; s·v]`` with ``p₁`` the point ``eq_data[3:6]`` of body 1,
  ``p₂`` the anchor ``eq_data[0:3]`` of body 2, ``s`` = ``torquescale`` (``eq_data[10]``)
  and ``v`` the vector part of the relative rotation ``q_rel = (q₂ f₂)⁻¹ q₁ f₁``
  (``f₁`` = ``relpose`` (``eq_data[6:10]``) and ``f₂`` = 1, or the two sites' frames),
  taken with ``w ≥ 0``: ``v = sin(θ/2) n``. MuJoCo composes ``q_rel`` from its body
  quaternions, whose sign is arbitrary, so its rows are ours times ``sign(w)`` of its
  own ``q_rel`` (:func:`jaxsim.baselines.mujoco_coupling_baseline` compares them so).
* tendon (1 row, m): ``r = x₁ − p(x₂)`` with ``x = L − L(qpos0)`` the fixed tendons'
  lengths (:mod:`jaxsim.tendon`) from the reference configuration and ``p`` the quartic
  ``eq_data[0:5]`` (:func:`jaxsim.coupling.polynomial`); without tendon 2, ``x₂ = 0``.

``G = ∂r/∂q`` in velocity coordinates (MuJoCo's ``efc_J``): point Jacobians for
positions, ``½ s (w E − [v]×) R₂ᵀ (J_ω₁ − J_ω₂)`` for the weld's rotation (``R₂`` the
world rotation of body 2's frame ``q₂ f₂``), ``J₁ − p'(x₂) J₂`` for tendons. The bias
``b = −Ġ q̇`` that keeps ``r̈ = 0`` under ``G q̈ = b`` is the directional derivative of
``G(q) q̇`` along the motion (one forward-mode pass over the kinematics).

Held exactly, as the joint couplings (:mod:`jaxsim.coupling`), in two parts:

* the dynamics: :func:`rows` stacks the couplings' rows and these into one
  :class:`~jaxsim.types.CouplingRows`, which :func:`jaxsim.dynamics.forward_dynamics`
  solves with ``M`` (saddle point, implicit derivatives). Loop closures may give
  dependent rows (a planar four-bar's connect has a zero out-of-plane row, a weld on it
  three more): the solve takes the pseudo-inverse of ``G M⁻¹ Gᵀ`` (:func:`row_solver`),
  which leaves ``q̈`` the exact (unique) solution;
* the state: :func:`project` after every step takes :data:`PROJECTION_ITERATIONS`
  Gauss–Newton steps ``q ← q ⊕ −Gᵀ (G Gᵀ)⁻¹ r`` (minimum-norm in velocity coordinates,
  on the manifold through :func:`jaxsim.configuration.integrate_positions`) on all rows,
  projects ``q̇`` onto the nullspace of ``G`` (``q̇ − Gᵀ (G Gᵀ)⁻¹ G q̇``), then sets the
  coupled joints from their leaders in closed form (:func:`jaxsim.coupling.project`).

Units: m for positions and tendons, the rotation rows dimensionless times ``torquescale``.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from jaxsim import coupling, kinematics, spatial, tendon
from jaxsim.configuration import integrate_positions, position_rate
from jaxsim.types import CouplingRows, EqualityType, Model

PROJECTION_ITERATIONS = 2
"""Gauss–Newton iterations of :func:`project` per step, from
``experiments/closed_chain_projection.py`` (1 s Euler rollouts from unit random
velocities of tests/test_closed_chains.py's leg and four-bar; largest residual of a step
before projection -> after 1 -> after 2 iterations): leg 2.1e-6 -> 7.9e-13 -> 4.4e-16
(2 ms steps), 1.0e-5 -> 1.7e-11 -> 6.7e-16 (5 ms); four-bar 8.0e-5 -> 6.5e-9 -> 3.1e-16
(2 ms), 5.2e-4 -> 2.7e-7 -> 3.8e-14 (5 ms; a third iteration reaches 1.4e-16). Two reach
rounding, or 4e-14 at the four-bar's largest steps."""

VELOCITY_PASSES = 2
"""Passes of the velocity projection: one leaves ``G q̇`` at the regularisation's
relative ``ε / σ`` of its size (~1e-11 on a unit velocity), two at rounding."""

START_ITERATIONS = 8
"""Gauss–Newton iterations for a start (:func:`jaxsim.integrate.initial_state`,
:func:`jaxsim.sim.perturbed_states`), which may lie far from the constraint: on
tests/test_closed_chains.py's models, from coordinates perturbed by N(0, 0.1²) (residuals
up to 0.15) rounding is reached after 5 iterations, from N(0, 0.3²) (0.47) after 6
(``experiments/closed_chain_projection.py``)."""


def rank_tolerance(dtype) -> float:
    """Relative size below which a Gram matrix's eigenvalue counts as a dependent row's:
    ``eps^(3/4)`` of ``dtype`` (1.8e-12 in float64, 6.4e-6 in float32), well above the
    rounding of a product ``G Y`` or ``G Gᵀ`` of a few rows."""
    return float(np.finfo(dtype).eps) ** 0.75


def row_solver(S: jax.Array, redundant: bool):
    """A function ``c ↦ λ`` solving ``S λ = c`` for the Gram matrix of constraint rows
    ``S = G M⁻¹ Gᵀ`` (nrows, nrows, symmetric PSD), factored once.

    ``redundant`` (static): the rows may be dependent (``S`` singular). Then ``λ = S⁺ c``
    from the eigendecomposition of ``S``, eigenvalues below :func:`rank_tolerance` of the
    largest dropped: the components of ``λ`` along the nullspace of ``Gᵀ`` would change
    nothing (``Gᵀ λ`` is what acts), and a ``c`` off the row space (rows of a state off
    the constraint) gets its least-squares projection instead of a blow-up. Else
    Cholesky. The primal and the derivative rule of
    :func:`jaxsim.dynamics.forward_dynamics` apply this map; it is never differentiated
    itself (an eigendecomposition with repeated eigenvalues has no derivative)."""
    if not redundant:
        factor = jax.scipy.linalg.cho_factor(S, lower=True)
        return lambda c: jax.scipy.linalg.cho_solve(factor, c)
    w, V = jnp.linalg.eigh(0.5 * (S + S.T))
    keep = w > rank_tolerance(S.dtype) * jnp.max(w)
    inv = jnp.where(keep, 1.0 / jnp.where(keep, w, 1.0), 0.0)
    return lambda c: V @ (inv * (V.T @ c))


def _indices(model: Model, kind: EqualityType) -> np.ndarray:
    return np.flatnonzero(np.asarray(model.topo.equality_type, dtype=int) == int(kind))


def _objects(model: Model, idx: np.ndarray):
    """Static body ids of the two objects of equalities ``idx`` (a site's body for sites),
    site ids (0 where none) and a mask of the site equalities."""
    topo = model.topo
    s1 = np.asarray(topo.equality_site1, dtype=int)[idx]
    s2 = np.asarray(topo.equality_site2, dtype=int)[idx]
    site = s1 >= 0
    site_body = np.asarray(topo.site_body, dtype=int)
    b1 = np.where(site, site_body[np.maximum(s1, 0)] if topo.nsite else 0,
                  np.asarray(topo.equality_obj1, dtype=int)[idx])
    b2 = np.where(site, site_body[np.maximum(s2, 0)] if topo.nsite else 0,
                  np.asarray(topo.equality_obj2, dtype=int)[idx])
    return b1, b2, np.maximum(s1, 0), np.maximum(s2, 0), site


def _local(site, leaf, sid, data_part):
    """Per equality, the site's entry of ``leaf`` (``site_pos`` or ``site_quat``) where
    ``site``, else ``data_part`` (from ``eq_data``)."""
    if not site.any():
        return data_part
    return jnp.where(site[:, None], leaf[sid], data_part)


def _connect(model: Model, kin, idx):
    b1, b2, s1, s2, site = _objects(model, idx)
    data = model.equality_data[idx]
    p1 = kinematics.point_position(kin, b1, _local(site, model.site_pos, s1, data[:, 0:3]))
    p2 = kinematics.point_position(kin, b2, _local(site, model.site_pos, s2, data[:, 3:6]))
    G = (kinematics.point_jacobian(model, kin, b1, p1)[:, :3]
         - kinematics.point_jacobian(model, kin, b2, p2)[:, :3])
    return p1 - p2, G


def _weld(model: Model, kin, idx):
    b1, b2, s1, s2, site = _objects(model, idx)
    data = model.equality_data[idx]
    p1 = kinematics.point_position(kin, b1, _local(site, model.site_pos, s1, data[:, 3:6]))
    p2 = kinematics.point_position(kin, b2, _local(site, model.site_pos, s2, data[:, 0:3]))
    J1 = kinematics.point_jacobian(model, kin, b1, p1)
    J2 = kinematics.point_jacobian(model, kin, b2, p2)
    identity = jnp.zeros_like(data[:, 6:10]).at[:, 0].set(1.0)
    f1 = _local(site, model.site_quat, s1, data[:, 6:10])
    f2 = _local(site, model.site_quat, s2, identity)
    R1 = kin.body_rot[b1] @ spatial.quat_to_mat(f1)
    R2 = kin.body_rot[b2] @ spatial.quat_to_mat(f2)
    q_rel = spatial.mat_to_quat(jnp.swapaxes(R2, -1, -2) @ R1)  # w ≥ 0
    w, v = q_rel[:, :1], q_rel[:, 1:]
    scale = data[:, 10]
    u = jnp.swapaxes(R2, -1, -2) @ (J1[:, 3:] - J2[:, 3:])  # (n, 3, nv), body-2 frame
    G_rot = 0.5 * scale[:, None, None] * (w[:, :, None] * u - jnp.cross(
        v[:, :, None], u, axis=1))
    r = jnp.concatenate([p1 - p2, scale[:, None] * v], -1)
    return r, jnp.concatenate([J1[:, :3] - J2[:, :3], G_rot], 1)


def _tendon(model: Model, qpos, idx):
    topo = model.topo
    t1 = np.asarray(topo.equality_obj1, dtype=int)[idx]
    t2 = np.asarray(topo.equality_obj2, dtype=int)[idx]
    has = t2 >= 0
    x = tendon.tendon_lengths(model, qpos) - tendon.tendon_lengths(model, model.qpos0)
    x2 = jnp.where(has, x[np.maximum(t2, 0)], 0.0)
    p, dp, _ = coupling.polynomial(model.equality_data[idx, 0:5], x2)
    J = tendon.tendon_jacobian(model).astype(qpos.dtype)
    G = J[t1] - jnp.where(has, dp, 0.0)[:, None] * J[np.maximum(t2, 0)]
    return x[t1] - p, G


def _closure(model: Model, qpos: jax.Array):
    """``(r, G)`` of the loop-closing equalities, rows in the model's equality order."""
    kin = None
    parts, order = [], []  # per type (residual rows, Jacobian rows); equality ids
    for kind in (EqualityType.CONNECT, EqualityType.WELD, EqualityType.TENDON):
        idx = _indices(model, kind)
        if not idx.size:
            continue
        if kind == EqualityType.TENDON:
            r, G = _tendon(model, qpos, idx)
            r, G = r[:, None], G[:, None]
        else:
            kin = kinematics.forward_kinematics(model, qpos) if kin is None else kin
            r, G = (_connect if kind == EqualityType.CONNECT else _weld)(model, kin, idx)
        parts.append((r.reshape(-1), G.reshape(-1, model.topo.nv)))
        order += [(i, k) for i in idx for k in range(kind.nrows)]
    r = jnp.concatenate([p[0] for p in parts])
    G = jnp.concatenate([p[1] for p in parts])
    perm = np.array(sorted(range(len(order)), key=lambda n: order[n]))
    return r[perm], G[perm]


def closure_residual(model: Model, qpos: jax.Array) -> jax.Array:
    """Residuals (nrows,) of the loop-closing equalities at ``qpos``, equality after
    equality (MuJoCo's ``efc_pos`` rows, the weld's rotation with ``w ≥ 0``)."""
    return _closure(model, qpos)[0]


def closure_jacobian(model: Model, qpos: jax.Array) -> jax.Array:
    """``G = ∂r/∂q`` (nrows, nv) of :func:`closure_residual` (MuJoCo's ``efc_J`` rows)."""
    return _closure(model, qpos)[1]


def _stacked(model: Model, qpos: jax.Array) -> tuple[jax.Array, jax.Array]:
    """``(r, G)`` of every equality: the joint couplings, then the loop closures (one
    forward kinematics for the closures)."""
    r = [coupling.residual(model, qpos)] if model.topo.ncoupling else []
    G = [coupling.jacobian(model, qpos)] if model.topo.ncoupling else []
    if model.topo.nequality:
        rc, Gc = _closure(model, qpos)
        r, G = r + [rc], G + [Gc]
    if not r:
        return jnp.zeros(0, qpos.dtype), jnp.zeros((0, model.topo.nv), qpos.dtype)
    return jnp.concatenate(r), jnp.concatenate(G)


def residual(model: Model, qpos: jax.Array) -> jax.Array:
    """All equality residuals (ncoupling + nrows,): the joint couplings
    (:func:`jaxsim.coupling.residual`) then the loop closures."""
    return _stacked(model, qpos)[0]


def jacobian(model: Model, qpos: jax.Array) -> jax.Array:
    """``∂r/∂q`` (ncoupling + nrows, nv) of :func:`residual`, velocity coordinates."""
    return _stacked(model, qpos)[1]


def rows(model: Model, qpos: jax.Array, qvel: jax.Array) -> CouplingRows | None:
    """Every equality at ``(qpos, qvel)`` as ``G q̈ = b`` (:class:`CouplingRows`; what
    :func:`jaxsim.dynamics.forward_dynamics` takes as ``coupling``), or ``None`` without
    equalities: the joint couplings' rows (:func:`jaxsim.coupling.rows`), then the loop
    closures' with ``b = −Ġ q̇`` (``redundant``: pseudo-inverse solve)."""
    joint = coupling.rows(model, qpos, qvel)
    if not model.topo.nequality:
        return joint
    G, G_dot = jax.jvp(lambda q: closure_jacobian(model, q), (qpos,),
                       (position_rate(model, qpos, qvel),))
    bias = -G_dot @ qvel
    if joint is not None:
        G = jnp.concatenate([joint.jacobian, G])
        bias = jnp.concatenate([joint.bias, bias])
    return CouplingRows(G, bias, redundant=True)


def _min_norm(G: jax.Array, x: jax.Array) -> jax.Array:
    """``Gᵀ (G Gᵀ + ε I)⁻¹ x`` (nv,): the least-norm ``y`` with ``G y = x``, ``ε`` =
    :func:`rank_tolerance` times the mean diagonal of ``G Gᵀ`` so that dependent rows
    (a planar linkage's zero out-of-plane rows) factor; differentiable (Cholesky). On
    the row space the step is off by a relative ``ε / σ`` (``σ`` the eigenvalues of
    ``G Gᵀ`` there), which only slows Newton's convergence by that factor."""
    S = G @ G.T
    n = S.shape[-1]
    eps = rank_tolerance(S.dtype) * jnp.trace(S) / n
    factor = jax.scipy.linalg.cho_factor(S + eps * jnp.eye(n, dtype=S.dtype), lower=True)
    return G.T @ jax.scipy.linalg.cho_solve(factor, x)


def project(model: Model, qpos: jax.Array, qvel: jax.Array,
            iterations: int = PROJECTION_ITERATIONS) -> tuple[jax.Array, jax.Array]:
    """``(qpos, qvel)`` on every equality: ``iterations`` (static) Gauss–Newton steps
    ``q ← q ⊕ −Gᵀ (G Gᵀ)⁻¹ r`` on all rows (couplings and loop closures), ``q̇`` made
    ``q̇ − Gᵀ (G Gᵀ)⁻¹ G q̇`` at the final ``q`` (:data:`VELOCITY_PASSES` times), then the coupled joints set from their
    leaders (:func:`jaxsim.coupling.project`). Without loop closures only the last."""
    if model.topo.nequality:
        for _ in range(iterations):
            r, G = _stacked(model, qpos)
            qpos = integrate_positions(model, qpos, -_min_norm(G, r), 1.0)
        G = jacobian(model, qpos)
        for _ in range(VELOCITY_PASSES):
            qvel = qvel - _min_norm(G, G @ qvel)
    return coupling.project(model, qpos, qvel)


@functools.partial(jax.jit, static_argnames=("iterations",))
def project_starts(model: Model, qpos: jax.Array, qvel: jax.Array,
                   iterations: int = START_ITERATIONS) -> tuple[jax.Array, jax.Array]:
    """:func:`project` of a batch of starts ``qpos`` (n, nq) / ``qvel`` (n, nv) as one
    compiled program (per model structure and batch shape), for starts projected outside a
    trace (:func:`jaxsim.integrate.initial_state`, :func:`jaxsim.sim.perturbed_states`):
    run op by op, the ``iterations`` Gauss–Newton steps of a model with loop closures are
    hundreds of small dispatched operations, each compiled on its own at first use (tens of
    seconds on a small CPU), where the compiled program takes about one."""
    return jax.vmap(lambda q, v: project(model, q, v, iterations))(qpos, qvel)

