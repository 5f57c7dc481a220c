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
  the mask, summed as 10 inertia moments per body), ``M_kl = s_k · Ic_l s_l`` for ``k``
  above ``l``; armature on the diagonal.

``Ṡ q̇`` uses the velocity of the frame before each joint (the free joint's rotation is
after its translation), as MuJoCo's ``cdof_dot`` does. Armature (reflected rotor
inertia, the motor equation's ``J_m`` through the gear ratio) is part of ``M`` and of
:func:`inverse_dynamics`, as in MuJoCo.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
from jax.ad_checkpoint import checkpoint_name
from jax.custom_derivatives import SymbolicZero

from jaxsim import equality, indexing, spatial, spd, tendon
from jaxsim.kinematics import Kinematics, body_velocities
from jaxsim.types import CouplingRows, JointType, Model
from jaxsim.errors import InputError


def world_inertias(model: Model, kin: Kinematics):
    """Per-body mass (nbody,), world CoM (nbody, 3) and world-axes inertia about the CoM
    (nbody, 3, 3)."""
    R = kin.body_rot
    Ic = spatial.mm(spatial.mm(R, model.body_inertia), jnp.swapaxes(R, -1, -2))
    return model.body_mass, kin.body_com, Ic


def dof_bias_accelerations(model: Model, kin: Kinematics, qvel: jax.Array) -> jax.Array:
    """``ṡ_k q̇_k`` per dof (nv, 6): the velocity-product acceleration each dof adds, with
    ``V_pre = P (q̇ ⊙ S)`` the velocity of the frame before each dof (static mask ``P``:
    no (nv, nv) array per environment in either pass)."""
    P = jnp.asarray(model.topo.dof_pre_velocity_mask, qvel.dtype)
    S = kin.dof_motion
    V_pre = spatial.mm(P, qvel[:, None] * S)
    return spatial.cross_motion(V_pre, S) * qvel[:, None]


def body_accelerations(model: Model, kin: Kinematics, qvel: jax.Array, qacc: jax.Array
                       ) -> jax.Array:
    """Spatial accelerations (nbody, 6) ``[α; a_O]`` of every body (world Plücker
    coordinates at the world origin; rad/s², m/s²), gravity *not* included:
    ``a_b = Σ_k A[b,k] (s_k q̈_k + ṡ_k q̇_k)``, the acceleration pass of the RNEA."""
    A = jnp.asarray(model.topo.body_dof_mask, qvel.dtype)
    S = kin.dof_motion
    return spatial.mm(A, S * qacc[:, None] + dof_bias_accelerations(model, kin, qvel))


def inverse_dynamics(model: Model, kin: Kinematics, qvel: jax.Array, qacc: jax.Array,
                     external_forces: jax.Array | None = None,
                     gravity: bool = True) -> jax.Array:
    """Generalised forces (nv,) that produce ``qacc``: ``M q̈ + c + g - Σ J_bᵀ f_b`` (RNEA).

    ``external_forces`` (nbody, 6): spatial forces ``[moment about world origin; force]``
    (N m, N; world) acting on each body (:func:`jaxsim.spatial.force_at_point` builds them).
    ``gravity=False`` drops the gravity term (the paper's eq. 19 with g = 0)."""
    dtype = qvel.dtype
    A = jnp.asarray(model.topo.body_dof_mask, dtype)
    S = kin.dof_motion
    V = body_velocities(model, kin, qvel)
    acc = body_accelerations(model, kin, qvel, qacc)
    if gravity:
        acc = acc + jnp.concatenate([jnp.zeros(3, dtype), -model.gravity])
    m, c, Ic = world_inertias(model, kin)
    f = spatial.apply_inertia(m, c, Ic, acc) + spatial.cross_force(
        V, spatial.apply_inertia(m, c, Ic, V))
    if external_forces is not None:
        f = f - external_forces
    tau = jnp.sum(S * spatial.mm(A.T, f), axis=-1)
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


def _inertia_moments(model: Model, kin: Kinematics) -> jax.Array:
    """Each body's inertia about the world origin as 10 moments (nbody, 10): mass ``m``
    (kg), first moment ``h = m c`` (kg m, world), and the second moment
    ``Ī = I_c + m (|c|² E − c cᵀ)`` (kg m², world axes) as ``xx, yy, zz, xy, xz, yz``.

    The spatial inertia about the origin, ``[[Ī, [h]×], [[h]×ᵀ, m E]]``, is linear in these
    moments, so a subtree's inertia is the sum of its bodies' moments (10 numbers per body
    instead of a 6 x 6 matrix)."""
    m, c, Ic = world_inertias(model, kin)
    h = m[:, None] * c
    cc = jnp.sum(c * c, -1)
    diag = jnp.diagonal(Ic, axis1=-2, axis2=-1) + m[:, None] * (cc[:, None] - c * c)
    off = jnp.stack([Ic[:, 0, 1], Ic[:, 0, 2], Ic[:, 1, 2]], -1) - m[:, None] * jnp.stack(
        [c[:, 0] * c[:, 1], c[:, 0] * c[:, 2], c[:, 1] * c[:, 2]], -1)
    return jnp.concatenate([m[:, None], h, diag, off], -1)


def composite_momenta(model: Model, kin: Kinematics) -> jax.Array:
    """(nv, 6): ``Ic_k s_k``, the spatial momentum ``[angular about the world origin;
    linear]`` (world) of everything dof ``k`` moves, per unit ``q̇_k`` — the CRBA's
    composite inertia applied to the dof's motion vector.

    The composite inertias are summed as inertia moments (:func:`_inertia_moments`), one
    masked sum over bodies per dof, then applied to ``s_k = [w; u]``:
    ``[Ī w + h × u; m u − h × w]``."""
    p = _inertia_moments(model, kin)
    # materialised once: otherwise XLA recomputes every body's moments inside the masked
    # sum for each dof that reads them
    p = jax.lax.optimization_barrier(p)
    A = jnp.asarray(model.topo.body_dof_mask, p.dtype)
    P = spatial.mm(A.T, p)  # (nv, 10): composite moments of each dof's subtree
    m, h = P[:, 0:1], P[:, 1:4]
    xx, yy, zz, xy, xz, yz = (P[:, i] for i in range(4, 10))
    S = kin.dof_motion
    w, u = S[:, :3], S[:, 3:]
    Iw = jnp.stack([xx * w[:, 0] + xy * w[:, 1] + xz * w[:, 2],
                    xy * w[:, 0] + yy * w[:, 1] + yz * w[:, 2],
                    xz * w[:, 0] + yz * w[:, 1] + zz * w[:, 2]], -1)
    return jnp.concatenate([Iw + jnp.cross(h, u), m * u - jnp.cross(h, w)], -1)


def mass_matrix(model: Model, kin: Kinematics) -> jax.Array:
    """Joint-space inertia matrix ``M(q)`` (nv, nv), armature included (CRBA, dense):
    ``M_kl = s_k · Ic_l s_l`` for dof ``k`` an ancestor of (or on the node of) dof ``l``,
    symmetric."""
    S = kin.dof_motion
    X = spatial.mm(S, composite_momenta(model, kin).T)  # X[k, l] = s_k · Ic_l s_l
    U = model.topo.dof_ancestor_mask
    M = jnp.where(U, X, jnp.where(U.T, X.T, 0.0))
    return M + jnp.diag(model.dof_armature)


def passive_forces(model: Model, qpos: jax.Array, qvel: jax.Array) -> jax.Array:
    """Spring and damper forces (nv,) of the joints, ``-k (q - q_spring) - d q̇``, and of
    the fixed tendons, ``Jᵀ f`` (:func:`jaxsim.tendon.passive_forces`): MuJoCo's
    ``qfrc_passive``.

    Hinge/slide springs act on the coordinate; ball and free-joint rotational springs on
    the rotation vector ``log(q_spring⁻¹ q)`` (MuJoCo's ``qfrc_spring``); a free joint's
    translation spring on its position. Joint limits and friction are not here (they are
    contact-like forces of the simulation stage)."""
    topo = model.topo
    rows, values = [], []  # dof rows and their spring forces, one block per joint kind
    jt = np.asarray(topo.joint_type, dtype=int)
    qadr, dadr = np.asarray(topo.joint_qadr, dtype=int), np.asarray(topo.joint_dadr, dtype=int)
    lin = np.flatnonzero((jt == JointType.HINGE) | (jt == JointType.SLIDE))
    if lin.size:  # one block for all hinges and slides
        qa = qadr[lin]
        rows.append(dadr[lin])
        values.append(-model.jnt_stiffness[lin]
                      * (indexing.take(qpos, qa) - model.qpos_spring[qa]))
    free = np.flatnonzero(jt == JointType.FREE)
    if free.size:  # free-joint translation springs
        qa = qadr[free][:, None] + np.arange(3)
        rows.append((dadr[free][:, None] + np.arange(3)).ravel())
        values.append((-model.jnt_stiffness[free][:, None]
                       * (indexing.take(qpos, qa) - model.qpos_spring[qa])).ravel())
    rot = np.flatnonzero((jt == JointType.FREE) | (jt == JointType.BALL))
    if rot.size:  # ball and free-joint rotation springs, on the rotation vector
        off = np.where(jt[rot] == JointType.FREE, 3, 0)
        qa = (qadr[rot] + off)[:, None] + np.arange(4)
        dq = spatial.quat_difference_local(indexing.take(qpos, qa), model.qpos_spring[qa])
        rows.append(((dadr[rot] + off)[:, None] + np.arange(3)).ravel())
        values.append((-model.jnt_stiffness[rot][:, None] * dq).ravel())
    spring = jnp.zeros(topo.nv, qvel.dtype)
    if rows:
        spring = indexing.put(spring, np.concatenate(rows), jnp.concatenate(values))
    return spring - model.dof_damping * qvel + tendon.passive_forces(model, qpos, qvel)


def forward_dynamics(model: Model, kin: Kinematics, qvel: jax.Array, qfrc: jax.Array,
                     external_forces: jax.Array | None = None,
                     method: str = "step", inertia_shift=None,
                     coupling: CouplingRows | None = None) -> jax.Array:
    """Accelerations ``q̈`` (nv,) under generalised forces ``qfrc`` (nv,; actuation plus
    passive) and optional body ``external_forces`` (see :func:`inverse_dynamics`):
    ``M q̈ = qfrc + Σ J_bᵀ f_b - c - g``, solved by :func:`solve_mass_matrix` with
    ``method`` (default ``"step"``: the fastest Cholesky for the platform and the batch,
    :mod:`jaxsim.spd`). ``inertia_shift`` (nv, nv,
    symmetric PSD), or a factored one with ``dense()`` and ``times(x)`` (such as
    :class:`jaxsim.integrate.InertiaShift`, the implicit step's ``h B + h² K``), is added
    to ``M``.

    Derivatives (forward and reverse mode) come from the implicit function theorem on the
    inverse dynamics instead of differentiating the CRBA and the factorisation: ``q̈``
    solves ``ID(q̈) + S q̈ − qfrc = 0`` with ``ID`` = :func:`inverse_dynamics` (whose
    ``∂/∂q̈`` is ``M``), so ``dq̈ = (M + S)⁻¹ (dqfrc − dS q̈ − ∂ID|_{q̈ fixed})``: one RNEA
    linearisation and one more solve with the same matrix (the classical identity
    ``∂FD = −M⁻¹ ∂ID``, e.g. Carpentier and Mansard 2018). Exact; it avoids
    differentiating the nv² entries of ``M`` and its factorisation. The second solve
    reuses the primal's Cholesky factor (:func:`jaxsim.spd.factor_solve`), named
    :data:`FACTOR_NAME` with ``q̈`` as :data:`QACC_NAME` for checkpoint policies.

    ``coupling`` (:func:`jaxsim.equality.rows`) adds the equalities (joint couplings, loop
    closures) ``G q̈ = b`` as exact constraints: ``A q̈ = rhs + Gᵀ λ`` with ``A = M + S``,
    solved with the same factor (``Y = A⁻¹ Gᵀ``, ``λ = (G Y)⁻¹ (b − G A⁻¹ rhs)``,
    ``q̈ = A⁻¹ rhs + Y λ``; the (nrows, nrows) ``G Y`` by Cholesky, or its pseudo-inverse
    where the rows may be dependent, :func:`jaxsim.equality.row_solver`); the derivative
    rule differentiates the same saddle-point system implicitly.

    ``method="tree"`` reads only M's tree pattern: a factored shift with a tendon part
    (``tendon_jacobian``) on a model whose tendons couple dofs of different branches
    (:func:`jaxsim.tendon.couples_branches`) is refused (``InputError``)."""
    if (method == "tree" and getattr(inertia_shift, "tendon_jacobian", None) is not None
            and tendon.couples_branches(model)):
        raise InputError("method 'tree' cannot solve with this model's tendon slopes: a "
                         "tendon couples dofs of different branches, outside M's tree "
                         "pattern; use a dense method")
    return _forward_dynamics(method, model, kin, qvel, qfrc, external_forces, inertia_shift,
                             coupling)


def _shift_times(shift, x):
    return shift.times(x) if hasattr(shift, "dense") else shift @ x


QACC_NAME = "qacc"
FACTOR_NAME = "inertia_factor"
"""``jax.ad_checkpoint.checkpoint_name`` names of the two values of
:func:`forward_dynamics` that its derivative rule reuses: the accelerations and the
factor of ``M + S``. A ``jax.checkpoint`` policy that saves them
(:func:`jaxsim.integrate.rollout`'s default) spares a rematerialising backward pass the
mass matrix, the bias forces and the factorisation."""


def _factor_solve(model, A, b, method):
    """``(A⁻¹ b, factor)``: the Cholesky factor for the dense methods, ``A`` for "tree"."""
    if method == "tree":
        return solve_mass_matrix(model, A, b, method), A
    if method not in spd.METHODS:
        raise ValueError(f"unknown method {method!r}; use one of {spd.METHODS + ('tree',)}")
    return spd.factor_solve(A, b, method)


def _factored_solve(model, factor, b, method):
    if method == "tree":
        return solve_mass_matrix(model, factor, b, method)
    return spd.factored_solve(factor, b, method)


def _factor_times(factor, x, method):
    """``A x`` from :func:`_factor_solve`'s factor."""
    return factor @ x if method == "tree" else factor @ (factor.T @ x)


def _inertia_and_rhs(model, kin, qvel, qfrc, ext, shift):
    """``(M + S, qfrc + Σ J_bᵀ f_b − c − g)``: the system :func:`forward_dynamics` solves."""
    A = mass_matrix(model, kin)
    if shift is not None:
        A = A + (shift.dense() if hasattr(shift, "dense") else shift)
    return A, qfrc - inverse_dynamics(model, kin, qvel, jnp.zeros_like(qvel), ext)


def _coupled(model, factor, qacc_free, coupling, method):
    """``(q̈, λ, Y, solve)``: the unconstrained ``q̈`` corrected so that ``G q̈ = b``;
    ``solve(c)`` solves ``G Y λ = c`` (:func:`jaxsim.equality.row_solver`)."""
    G = coupling.jacobian
    Y = jax.vmap(lambda g: _factored_solve(model, factor, g, method), out_axes=1)(G)
    solve = equality.row_solver(G @ Y, coupling.redundant)
    lam = solve(coupling.bias - G @ qacc_free)
    return qacc_free + Y @ lam, lam, Y, solve


@functools.partial(jax.custom_jvp, nondiff_argnums=(0,))
def _forward_dynamics(method, model, kin, qvel, qfrc, ext, shift, coupling):
    A, rhs = _inertia_and_rhs(model, kin, qvel, qfrc, ext, shift)
    if coupling is None:
        return solve_mass_matrix(model, A, rhs, method)
    qacc, factor = _factor_solve(model, A, rhs, method)
    return _coupled(model, factor, qacc, coupling, method)[0]


def _instantiated(tangent):
    """A tangent pytree with symbolic zeros made arrays, or ``None`` if all are zero."""
    leaves = jax.tree_util.tree_leaves(tangent)
    if all(isinstance(t, SymbolicZero) for t in leaves):
        return None
    return jax.tree_util.tree_map(
        lambda t: jnp.zeros(t.aval.shape, t.aval.dtype) if isinstance(t, SymbolicZero) else t,
        tangent, is_leaf=lambda t: isinstance(t, SymbolicZero))


@functools.partial(_forward_dynamics.defjvp, symbolic_zeros=True)
def _forward_dynamics_jvp(method, primals, tangents):
    model, kin, qvel, qfrc, ext, shift, coupling = primals
    qacc, factor = _factor_solve(model, *_inertia_and_rhs(*primals[:6]), method)
    if method == "tree":
        factor = checkpoint_name(factor, FACTOR_NAME)
    else:  # saved as its lower triangle
        factor = spd.unpack_lower(checkpoint_name(spd.pack_lower(factor), FACTOR_NAME),
                                  factor.shape[-1])
    if coupling is not None:
        qacc, lam, Y, solve_rows = _coupled(model, factor, qacc, coupling, method)
    qacc = checkpoint_name(qacc, QACC_NAME)

    # tangent of the residual ID(model, kin, q̇, q̈, f_ext) + S q̈ − qfrc at q̈ held fixed
    args = [model, kin, qvel, ext]
    tans = [_instantiated(t) for t in (tangents[0], tangents[1], tangents[2], tangents[4])]
    live = [i for i, t in enumerate(tans) if t is not None]
    d_res = jnp.zeros_like(qacc)
    if live:
        def rnea_at_qacc(*xs):
            full = list(args)
            for i, x in zip(live, xs):
                full[i] = x
            return inverse_dynamics(full[0], full[1], full[2], qacc, full[3])

        _, d_res = jax.jvp(rnea_at_qacc, [args[i] for i in live], [tans[i] for i in live])
    d_qfrc, d_shift = _instantiated(tangents[3]), _instantiated(tangents[5])
    if d_qfrc is not None:
        d_res = d_res - d_qfrc
    if d_shift is not None:  # d(S) q̈, through the factors of a factored S
        d_res = d_res + jax.jvp(lambda s: _shift_times(s, qacc), (shift,), (d_shift,))[1]
    d_coupling = None if coupling is None else _instantiated(tangents[6])
    if d_coupling is not None:  # the constraint force Gᵀ λ moves with G
        d_res = d_res - d_coupling.jacobian.T @ lam
    d_qacc = jax.lax.custom_linear_solve(
        lambda x: _factor_times(factor, x, method), -d_res,
        lambda _, b: _factored_solve(model, factor, b, method), symmetric=True)
    if coupling is not None:
        # saddle point [A −Gᵀ; G 0] [dq̈; dλ] = [−d_res; db − dG q̈]: dq̈ = A⁻¹(−d_res) + Y dλ
        d_rows = -coupling.jacobian @ d_qacc
        if d_coupling is not None:
            d_rows = d_rows + d_coupling.bias - d_coupling.jacobian @ qacc
        d_qacc = d_qacc + Y @ solve_rows(d_rows)
    return qacc, d_qacc


def momentum(model: Model, kin: Kinematics, qvel: jax.Array) -> jax.Array:
    """Total spatial momentum (6,): linear (kg m/s) then angular about the world origin
    (kg m^2/s), world frame — the run-file ``momentum`` layout."""
    m, c, Ic = world_inertias(model, kin)
    h = jnp.sum(spatial.apply_inertia(m, c, Ic, body_velocities(model, kin, qvel)), axis=0)
    return jnp.concatenate([h[3:], h[:3]])


def centroidal_momentum_matrix(model: Model, kin: Kinematics) -> jax.Array:
    """Centroidal momentum matrix ``A_G`` (6, nv): ``A_G q̇`` = [linear momentum; angular
    momentum about the whole-body CoM] (world axes)."""
    F = composite_momenta(model, kin)  # momentum per unit q̇_k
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
        raise InputError("eq. (1) blocks need a floating base (a free joint on body 1)")
    b, l = slice(0, 6), slice(6, None)
    limbs = tuple((name, tuple(int(k) - 6 for k in dofs))
                  for name, dofs in model.topo.limb_dofs())
    return {"B_M_B": M[b, b], "B_M_L": M[b, l], "L_M_B": M[l, b], "L_M_L": M[l, l],
            "c_B": c[b], "c_L": c[l], "g_B": g[b], "g_L": g[l], "limbs": limbs}


# ---- tree-sparse LᵀDL factorisation of M ----------------------------------------------
#
# M of a kinematic tree has M[i, j] = 0 unless dof i is an ancestor of dof j or vice versa
# (in the *dof tree*: a multi-dof joint such as the free joint is a chain of its dofs, and
# the first dof of a joint hangs off the last dof of the nearest ancestor joint). Its LᵀDL
# factorisation (Featherstone, RBDA §6.5) has no fill-in. Dofs of equal depth in the dof
# tree are independent (a dof's row is modified only by its descendants), so the
# factorisation and both triangular solves run one depth at a time: a handful of dense
# masked element-wise / small-reduction ops per depth, no cuSOLVER, fixed shapes.


@functools.cache
def dof_tree(topo) -> tuple[np.ndarray, np.ndarray, tuple[np.ndarray, ...]]:
    """Static dof tree of a :class:`~jaxsim.types.Topology`: ``(parent, strict, levels)``.

    ``parent`` (nv,) int: each dof's parent dof (-1: the root); for a multi-dof joint dof
    ``i > 0`` of the joint hangs off dof ``i - 1``, dof 0 off the last dof of the nearest
    ancestor node that has dofs. ``strict`` (nv, nv) bool: ``[k, a]`` true when ``a`` is a
    strict ancestor of ``k`` (so ``strict | strict.T | I`` is M's sparsity pattern, which
    is checked against ``topo.dof_ancestor_mask``). ``levels``: the dof indices of each
    depth, root depth first. MuJoCo's dof order puts parents first, so ``strict`` is lower
    triangular."""
    nv = topo.nv
    # last dof of each node (-1: a WELD node) and the first dof of each joint
    node_last = {}
    for k in range(nv):
        node_last[topo.dof_node[k]] = k
    parent = np.full(nv, -1, dtype=int)
    for k in range(nv):
        j = topo.dof_joint[k]
        if k > topo.joint_dadr[j]:
            parent[k] = k - 1
        else:
            n = topo.node_parent[topo.dof_node[k]]
            while n >= 0 and n not in node_last:
                n = topo.node_parent[n]
            parent[k] = node_last[n] if n >= 0 else -1
    if np.any(parent >= np.arange(nv)):
        raise ValueError("dof order does not put parents first")
    strict = np.zeros((nv, nv), dtype=bool)
    depth = np.zeros(nv, dtype=int)
    for k in range(nv):  # parents first: parent rows are complete
        p = parent[k]
        if p >= 0:
            strict[k] = strict[p]
            strict[k, p] = True
            depth[k] = depth[p] + 1
    pattern = strict | strict.T | np.eye(nv, dtype=bool)
    mask = np.asarray(topo.dof_ancestor_mask, dtype=bool)
    if nv and not np.array_equal(pattern, mask | mask.T):
        raise ValueError("dof tree disagrees with topo.dof_ancestor_mask")
    levels = tuple(np.flatnonzero(depth == t) for t in range(depth.max() + 1 if nv else 0))
    return parent, strict, levels


def _tree_factor(model: Model, M: jax.Array, b: jax.Array | None = None):
    """The level-parallel LTDL sweep (deepest depth first) on the pattern-masked,
    symmetrised ``M``. With ``b`` (nv,) the same sweep also solves ``Lᵀ y = b`` (the
    ``y_k`` of a depth are final when it is processed; ``y[a] -= L[k, a] y_k``). Returns
    ``(W, y)``: ``diag(W) = d`` and ``W[k, a] = d_k L[k, a]`` for ``a`` a strict ancestor
    of ``k``; ``y`` is None without ``b``."""
    _, strict, levels = dof_tree(model.topo)
    pattern = strict | strict.T | np.eye(model.topo.nv, dtype=bool)
    W = jnp.where(pattern, 0.5 * (M + jnp.swapaxes(M, -1, -2)), 0.0)
    S = jnp.asarray(strict, W.dtype)
    for K in levels[:0:-1]:  # the root depth updates nothing
        rows = W[K] * S[K]  # (|K|, nv): d_k L[k, ancestors(k)]
        lk = rows / W[K, K][:, None]  # L[k, ancestors(k)]
        # W[a, b] -= Σ_k d_k L[k, a] L[k, b]: element-wise products and a |K|-term sum,
        # full width (static shapes; cheaper here than slicing to the ancestors' block)
        W = W - jnp.sum(lk[:, :, None] * rows[:, None, :], axis=0)
        if b is not None:
            b = b - jnp.sum(lk * b[K][:, None], axis=0)
    return W, b


def _tree_forward(model: Model, Ls: jax.Array, x: jax.Array) -> jax.Array:
    """Solve ``L x_out = x`` (x (nv,)) root depth first, given the strict part ``Ls``:
    each depth pushes ``x[j] -= Σ_{k in K} L[j, k] x_k`` to its descendants ``j``."""
    _, _, levels = dof_tree(model.topo)
    for K in levels[:-1]:
        x = x - jnp.sum(Ls[:, K] * x[K], axis=1)
    return x


def tree_ldl(model: Model, M: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Tree-sparse LᵀDL factorisation ``M = Lᵀ diag(d) L`` of the joint-space inertia.

    ``L`` (nv, nv): unit lower triangular, ``L[k, a] != 0`` only for ``a`` a strict
    ancestor of dof ``k`` in the dof tree (:func:`dof_tree`), i.e. exactly M's sparsity
    below the diagonal (no fill-in). ``d`` (nv,): positive for SPD ``M``. The product is
    ``M[i, j] = Σ_k d_k L[k, i] L[k, j]``. ``M`` is symmetrised, ``(M + Mᵀ)/2``, as
    ``jnp.linalg.cholesky`` does, and its entries outside the tree pattern are ignored.

    RBDA §6.5's LTDL run one dof depth at a time, deepest first: for the dofs ``K`` of a
    depth (mutually independent), ``d_k = W[k, k]``, ``L[k, anc] = W[k, anc] / d_k`` and
    ``W[a, b] -= Σ_{k in K} d_k L[k, a] L[k, b]`` for ancestors ``a, b`` — element-wise ops
    and small sums only (no cuSOLVER, no loop primitive, fixed shapes; vmap/grad work).
    Use :func:`tree_ldl_solve` to solve ``M x = b``."""
    _, strict, _ = dof_tree(model.topo)
    W, _ = _tree_factor(model, M)
    d = jnp.diagonal(W)
    L = jnp.where(strict, W / d[:, None], 0.0) + jnp.eye(model.topo.nv, dtype=M.dtype)
    return L, d


def tree_ldl_solve(model: Model, L: jax.Array, d: jax.Array, b: jax.Array) -> jax.Array:
    """Solve ``Lᵀ diag(d) L x = b`` for ``x`` (nv,) given :func:`tree_ldl`'s ``(L, d)``.

    Level by level: ``Lᵀ y = b`` deepest depth first (each depth pushes ``L[K]ᵀ y_K`` to
    its ancestors), ``z = y / d``, then ``L x = z`` root first (each depth pushes
    ``L[:, K] x_K`` to its descendants). Only the strict lower part of ``L`` is read."""
    _, strict, levels = dof_tree(model.topo)
    Ls = jnp.where(strict, L, 0.0)
    y = b
    for K in levels[:0:-1]:
        y = y - jnp.sum(Ls[K] * y[K][:, None], axis=0)
    return _tree_forward(model, Ls, y / d)


def solve_mass_matrix(model: Model, M: jax.Array, b: jax.Array,
                      method: str = "auto") -> jax.Array:
    """``M⁻¹ b`` for the joint-space inertia ``M`` (nv, nv) (or any SPD matrix with its
    pattern) and ``b`` (nv,).

    ``method``: ``"auto"`` (the fused Pallas Cholesky kernel on CUDA GPUs, dense Cholesky
    elsewhere), ``"cholesky"`` (``jnp.linalg``: LAPACK / cuSOLVER), ``"fused"`` (see
    :mod:`jaxsim.spd`), or ``"tree"``: the tree-sparse LᵀDL of :func:`tree_ldl` with the
    ``Lᵀ`` solve done in the factorisation sweep, then ``D`` and the ``L`` solve
    (:func:`tree_ldl_solve`'s algebra); element-wise ops only, exploiting the tree
    sparsity that :func:`mass_matrix` has."""
    if method == "tree":
        _, strict, _ = dof_tree(model.topo)
        W, y = _tree_factor(model, M, b)
        d = jnp.diagonal(W)
        Ls = jnp.where(strict, W / d[:, None], 0.0)
        return _tree_forward(model, Ls, y / d)
    if method not in spd.METHODS:
        raise ValueError(f"unknown method {method!r}; use one of {spd.METHODS + ('tree',)}")
    return spd.solve(M, b, method)
