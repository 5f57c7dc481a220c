"""The paper's two derivations of eq. (1), as code paths independent of CRBA/RNEA.

Eq. (1) of the paper (section II), in jaxsim's (MuJoCo's) velocity layout
``q̇ = [v_B (base linear velocity, world, m/s); ω_B (base angular velocity, BASE frame,
rad/s); x_L (joint velocities)]``::

    [ᴮM_B ᴮM_L] [ẍ_B]   [c_B]   [g_B]   [0  ]
    [ᴸM_B ᴸM_L] [ẍ_L] + [c_L] + [g_L] = [τ_L] + Jᵀ F

Everything here returns the same ``M`` (kg, kg m, kg m²), ``c`` and ``g`` (N, N m) and
point Jacobians (m/s and rad/s per unit q̇, world frame) as
:func:`jaxsim.dynamics.mass_matrix`, :func:`~jaxsim.dynamics.coriolis_forces`,
:func:`~jaxsim.dynamics.gravity_forces` and :func:`jaxsim.kinematics.point_jacobian`, but
computed the way the paper does. All functions are pure JAX (jit/vmap/grad-able) except
:func:`limb_coupling` (a diagnostic on a concrete matrix) and the static topology helpers.

(a) Numerical method, eqs. (2–26) — :func:`numerical_dynamics`, :func:`numerical_jacobian`
-----------------------------------------------------------------------------------------
The Newton–Euler routine ``NE()`` is :func:`jaxsim.dynamics.inverse_dynamics` (RNEA over the
*whole* tree, base link included, so the paper's separate ``+ m_B E3`` and ``+ I_B`` of
eq. (12) and the sums over limbs of eqs. (6), (11), (18), (21), (26) are already inside its
base rows). One unit input per column, the columns batched with ``jax.vmap`` (no Python
loop):

* column ``j`` of ``M``: ``NE(q, q̇ = 0, q̈ = e_j, g = 0)`` (eqs. 2–18; armature included,
  as in CRBA);
* ``c = NE(q, q̇, q̈ = 0, g = 0)`` (eqs. 19–21); ``g = NE(q, 0, 0, g on)`` (eq. 22);
* ``Jᵀ`` of a point: with ``q̇ = q̈ = 0`` and ``g = 0`` a unit wrench ``F = e_j`` (unit force
  at the point for ``j < 3``, unit moment for ``j ≥ 3``) gives ``NE = −Jᵀ e_j``: our
  ``inverse_dynamics`` *subtracts* external forces (it returns the generalized force
  that must be supplied in addition to them), so eq. (26) carries a minus sign here.

(b) Analytical method, eqs. (27–45) — :func:`analytical_mass_matrix`, :func:`analytical_gravity`,
:func:`limb_tip_jacobian`, :func:`analytical_coriolis`
-----------------------------------------------------------------------------------------------
Sums run over all bodies ``i`` of the robot (the base's subtree): mass ``m_i``, world CoM
``p_i``, world-axes inertia about the CoM ``R_i I_i R_iᵀ``, CoM Jacobians ``J_vᵢ``, ``J_ωᵢ``
(:func:`jaxsim.kinematics.body_com_jacobians`); ``p_B``, ``R_B`` the base frame's position
and rotation; ``r_i = p_i − p_B``; ``r_c`` the whole-robot CoM minus ``p_B``; ``m`` the
total mass.

* eq. (28): ``m_v = m E3``.
* eq. (30): ``m_ω = R_Bᵀ [Σ_i R_i I_i R_iᵀ + m_i(|r_i|² E3 − r_i r_iᵀ)] R_B`` — the base
  link is one of the ``i`` (the paper's ``I_B`` must be the base inertia about the base
  *frame origin*, not about its CoM, or the base's own CoM offset is lost), and the
  ``R_Bᵀ … R_B`` appears because ω_B is in the base frame.
* eq. (33), corrected: ``m_vω = −m [r_c]× R_B`` (i.e. ``F = m ω̇ × r_c``). As printed,
  ``+m (p_B,CoM)× ω̇`` has the wrong sign for the standard skew ``[a]× b = a × b`` and no
  ``R_B`` for the base-frame angular velocity.
* eqs. (36–37): ``m_vL = Σ_i m_i J_vᵢ,L``; ``m_ωL = R_Bᵀ Σ_i (R_i I_i R_iᵀ J_ωᵢ,L +
  m_i [r_i]× J_vᵢ,L)`` — the moment is about the base origin in world axes, then rotated
  into the base frame for our layout.
* eq. (31): ``ᴸM_L = Σ_i (m_i J_vᵢᵀ J_vᵢ + J_ωᵢᵀ R_i I_i R_iᵀ J_ωᵢ)`` restricted to the limb
  columns, plus the armature (the paper's motor inertia ``J_m`` reflected to the joints,
  which CRBA and MuJoCo put on the diagonal of ``M``). :func:`eq31_mass_matrix` is the
  same contraction over *all* columns (one batched ``einsum``), which gives the whole ``M``.
* ``m_ij = 0`` for ``i ≠ j`` ("the accelerations of a limb do not directly influence the
  other limbs") holds only when the limbs share no link, e.g. every limb hangs directly
  off the base. The exact rule (CRBA's sparsity): ``M_kl`` is structurally zero iff
  neither dof is an ancestor of the other. Limbs defined as chains base → tip that share
  links (the MJX humanoid's two legs share its abdomen joints) are coupled;
  :func:`limb_coupling` reports which pairs are, numerically and structurally.
* eqs. (38–40), corrected: ``g_L = −Σ_i m_i J_vᵢ,Lᵀ g⃗`` (eq. 39; ``g⃗`` the gravity
  vector, e.g. ``[0, 0, −9.81]``) and ``g_B = [−m g⃗ ; R_Bᵀ (m r_c × (−g⃗))]``. Eq. (38) as
  printed sums the moment only over the limbs (it omits the base link's own CoM offset
  ``m_B (p_CoM,B − p_B)``) and does not say in which frame the moment is written: it is
  the moment about the base origin, world axes, and must be rotated by ``R_Bᵀ`` in our
  layout. :func:`gravity_base_as_printed` evaluates the printed form for comparison.
* eqs. (41–45): see :func:`limb_tip_jacobian`.
* Coriolis/centrifugal ``c``: the paper's analytical method gives none.
  :func:`analytical_coriolis` takes it from the Christoffel symbols of ``∂M/∂q``,
  computed by automatic differentiation (``jax.jacfwd``) of the analytical ``M`` of eq.
  (31) — see :func:`christoffel_symbols` for the quasi-velocity (structure-constant)
  term that the floating base's local angular velocity requires.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from jaxsim import dynamics, spatial
from jaxsim.kinematics import Kinematics, body_com_jacobians, forward_kinematics
from jaxsim.types import JointType, Model, Topology
from jaxsim.errors import InputError

__all__ = [
    "analytical_blocks",
    "analytical_coriolis",
    "analytical_dynamics",
    "analytical_gravity",
    "analytical_mass_matrix",
    "christoffel_symbols",
    "eq31_mass_matrix",
    "gravity_base_as_printed",
    "limb_chains",
    "limb_coupling",
    "limb_tip_jacobian",
    "numerical_coriolis",
    "numerical_dynamics",
    "numerical_gravity",
    "numerical_jacobian",
    "numerical_mass_matrix",
    "structure_constants",
    "tangent_retract",
    "total_mass",
]


# ============================================================================================
# (a) Numerical method, eqs. (2-26)
# ============================================================================================

def numerical_mass_matrix(model: Model, kin: Kinematics) -> jax.Array:
    """``M(q)`` (nv, nv) by eqs. (2–18): column ``j`` is Newton–Euler with ``q̇ = 0``,
    ``q̈ = e_j``, gravity off, no external force; all columns in one ``vmap``."""
    nv = model.topo.nv
    dtype = kin.dof_motion.dtype
    zero = jnp.zeros(nv, dtype)
    col = lambda e: dynamics.inverse_dynamics(model, kin, zero, e, gravity=False)
    return jax.vmap(col, out_axes=1)(jnp.eye(nv, dtype=dtype))


def numerical_coriolis(model: Model, kin: Kinematics, qvel: jax.Array) -> jax.Array:
    """``c(q, q̇)`` (nv,) by eqs. (19–21): Newton–Euler with ``q̈ = 0``, gravity off."""
    return dynamics.inverse_dynamics(model, kin, qvel, jnp.zeros_like(qvel), gravity=False)


def numerical_gravity(model: Model, kin: Kinematics) -> jax.Array:
    """``g(q)`` (nv,) by eq. (22): Newton–Euler with ``q̇ = q̈ = 0``, gravity on."""
    zero = jnp.zeros(model.topo.nv, kin.dof_motion.dtype)
    return dynamics.inverse_dynamics(model, kin, zero, zero, gravity=True)


def numerical_dynamics(model: Model, qpos: jax.Array, qvel: jax.Array,
                       kin: Kinematics | None = None) -> dict:
    """Eq. (1) by the numerical method at ``(qpos, qvel)`` (MuJoCo layout); ``kin``: the
    forward kinematics at ``qpos`` if already at hand.

    Returns ``M`` (nv, nv), ``c`` (nv,), ``g`` (nv,) and, for a floating-base model, the
    blocks of :func:`jaxsim.dynamics.eq1_blocks` (``B_M_B``, ``B_M_L``, ``L_M_B``,
    ``L_M_L``, ``c_B``, ``c_L``, ``g_B``, ``g_L``, ``limbs``)."""
    kin = forward_kinematics(model, qpos) if kin is None else kin
    M = numerical_mass_matrix(model, kin)
    c = numerical_coriolis(model, kin, qvel)
    g = numerical_gravity(model, kin)
    out = {"M": M, "c": c, "g": g}
    if model.topo.floating_base:
        out.update(dynamics.eq1_blocks(model, M, c, g))
    return out


def _unit_wrenches(point_world: jax.Array) -> jax.Array:
    """(6, 6) spatial forces ``[moment about world origin; force]`` of a unit force along
    each world axis applied at ``point_world`` (rows 0:3), then a unit moment about each
    world axis (rows 3:6) — the eq. (24) inputs ``F = e_j`` for ``F = [force; moment]``."""
    eye = jnp.eye(3, dtype=point_world.dtype)
    forces = spatial.force_at_point(eye, jnp.broadcast_to(point_world, (3, 3)))
    moments = jnp.concatenate([eye, jnp.zeros_like(eye)], -1)
    return jnp.concatenate([forces, moments], 0)


def numerical_jacobian(model: Model, qpos: jax.Array, body, point_local: jax.Array,
                       kin: Kinematics | None = None) -> jax.Array:
    """Jacobian (6, nv) of ``point_local`` (m, ``body`` frame) on ``body`` by eqs. (23–26).

    Rows 0:3 linear velocity (m/s), rows 3:6 angular velocity (rad/s), world frame, as
    :func:`jaxsim.kinematics.point_jacobian`. Row ``j`` is ``−NE(q̇ = 0, q̈ = 0, g = 0,
    F = e_j)``: a unit force (``j < 3``) or moment (``j ≥ 3``) at the point; the minus sign
    because :func:`~jaxsim.dynamics.inverse_dynamics` subtracts external forces. For
    several points (the paper's ``6 × p``) ``vmap`` over ``body`` and ``point_local``.
    ``kin``: the forward kinematics at ``qpos`` if already at hand."""
    kin = forward_kinematics(model, qpos) if kin is None else kin
    nv = model.topo.nv
    dtype = kin.dof_motion.dtype
    p = kin.body_pos[body] + kin.body_rot[body] @ point_local
    zero = jnp.zeros(nv, dtype)

    def row(w):
        ext = jnp.zeros((model.topo.nbody, 6), dtype).at[body].set(w)
        return -dynamics.inverse_dynamics(model, kin, zero, zero, ext, gravity=False)

    return jax.vmap(row)(_unit_wrenches(p))


# ============================================================================================
# (b) Analytical method, eqs. (27-45)
# ============================================================================================

def _require_floating(topo: Topology) -> None:
    if not topo.floating_base:
        raise InputError("the paper's base blocks need a floating base (a free joint on body 1)")


def _robot_weights(model: Model, dtype) -> jax.Array:
    """(nbody,) 1 for bodies moved by the base (the robot), 0 for others (free objects)."""
    return jnp.asarray(model.topo.body_dof_mask[:, 0], dtype)


def total_mass(model: Model) -> jax.Array:
    """Eq. (28): ``m_B + Σ_i m_i`` (kg) of the floating-base robot (the base's subtree; a
    second free body in the scene is not part of it). ``m_v = total_mass · E3``."""
    _require_floating(model.topo)
    return jnp.sum(model.body_mass * _robot_weights(model, model.body_mass.dtype))


def _com_parts(model: Model, kin: Kinematics):
    """Masses, CoM Jacobians (linear, angular) and world inertias about the CoM of all
    bodies."""
    J = body_com_jacobians(model, kin)
    m, _, Ic = dynamics.world_inertias(model, kin)
    return m, J[:, :3], J[:, 3:], Ic


def _eq31(model: Model, kin: Kinematics) -> jax.Array:
    """Eq. (31) over all columns, without armature: one batched contraction over bodies."""
    m, Jv, Jw, Ic = _com_parts(model, kin)
    return (jnp.einsum("b,bki,bkj->ij", m, Jv, Jv)
            + jnp.einsum("bki,bkl,blj->ij", Jw, Ic, Jw))


def eq31_mass_matrix(model: Model, kin: Kinematics) -> jax.Array:
    """``M`` (nv, nv) from eq. (31) over all generalized velocities:
    ``Σ_i m_i J_vᵢᵀ J_vᵢ + J_ωᵢᵀ R_i I_i R_iᵀ J_ωᵢ`` (world-frame CoM Jacobians, so the
    base columns come out in the model's own layout) plus the armature diagonal."""
    return _eq31(model, kin) + jnp.diag(model.dof_armature)


def analytical_blocks(model: Model, kin: Kinematics) -> dict:
    """The inertia blocks of eq. (1) from the analytical formulas (see the module docstring
    for the corrections): ``m_v`` (3, 3) eq. (28); ``m_w`` (3, 3) eq. (30); ``m_vw`` (3, 3)
    eq. (33) corrected; ``B_M_B`` (6, 6); ``m_vL``, ``m_wL`` (3, nL) eqs. (36–37);
    ``B_M_L`` (6, nL); ``L_M_L`` (nL, nL) eq. (31). Base rows/columns: [linear (world);
    angular (base frame)]; kg, kg m, kg m²."""
    topo = model.topo
    _require_floating(topo)
    m, Jv, Jw, Ic = _com_parts(model, kin)
    dtype = Jv.dtype
    w = _robot_weights(model, dtype)
    mr = m * w
    RB, pB = kin.body_rot[1], kin.body_pos[1]
    r = kin.body_com - pB  # (nbody, 3) base origin -> body CoM, world
    mtot = jnp.sum(mr)
    rc = jnp.einsum("b,bi->i", mr, r) / mtot
    E3 = jnp.eye(3, dtype=dtype)
    arm = model.dof_armature

    # eq. (28)
    m_v = mtot * E3
    # eq. (30), every body (base included) about the base origin, world axes -> base frame
    par = (jnp.einsum("b,bi,bi->b", mr, r, r)[:, None, None] * E3
           - mr[:, None, None] * jnp.einsum("bi,bj->bij", r, r))
    m_w_world = jnp.einsum("b,bij->ij", w, Ic) + jnp.sum(par, 0)
    m_w = RB.T @ m_w_world @ RB
    # eq. (33), corrected: F = m (ω̇ × r_c) = -m [r_c]x ω̇_world, ω̇_world = R_B ω̇_B
    m_vw = -mtot * spatial.skew(rc) @ RB
    B_M_B = jnp.block([[m_v, m_vw], [m_vw.T, m_w]]) + jnp.diag(arm[:6])

    # eqs. (36-37): limb columns of the CoM Jacobians
    JvL, JwL = Jv[:, :, 6:], Jw[:, :, 6:]
    m_vL = jnp.einsum("b,bij->ij", mr, JvL)
    m_wL_world = (jnp.einsum("b,bij,bjk->ik", w, Ic, JwL)
                  + jnp.einsum("b,bij,bjk->ik", mr, spatial.skew(r), JvL))
    m_wL = RB.T @ m_wL_world
    B_M_L = jnp.concatenate([m_vL, m_wL], 0)

    # eq. (31) on the limb columns
    L_M_L = (jnp.einsum("b,bki,bkj->ij", m, JvL, JvL)
             + jnp.einsum("bki,bkl,blj->ij", JwL, Ic, JwL)) + jnp.diag(arm[6:])
    return {"m_v": m_v, "m_w": m_w, "m_vw": m_vw, "B_M_B": B_M_B, "m_vL": m_vL,
            "m_wL": m_wL, "B_M_L": B_M_L, "L_M_L": L_M_L}


def analytical_mass_matrix(model: Model, kin: Kinematics) -> jax.Array:
    """``M`` (nv, nv) assembled from the analytical blocks of eq. (1): ``ᴮM_B`` from eqs.
    (28), (30), (33) (corrected), ``ᴮM_L = ᴸM_Bᵀ`` from eqs. (36–37), ``ᴸM_L`` from
    eq. (31). Requires a floating base; see :func:`eq31_mass_matrix` for the dense form."""
    blk = analytical_blocks(model, kin)
    return jnp.block([[blk["B_M_B"], blk["B_M_L"]], [blk["B_M_L"].T, blk["L_M_L"]]])


def analytical_gravity(model: Model, kin: Kinematics) -> jax.Array:
    """``g(q)`` (nv,) from CoM Jacobians, eqs. (38–40), corrected (N, N m).

    ``g_L = −Σ_i m_i J_vᵢ,Lᵀ g⃗`` (eq. 39; ``g⃗ = model.gravity``, world, m/s²) and, for a
    floating base, ``g_B = [−m g⃗ ; R_Bᵀ (m (p_CoM − p_B) × (−g⃗))]``: the whole robot's
    CoM (base link included) and the moment rotated into the base frame — eq. (38) as
    printed omits the base link's own CoM and names no frame. Without a floating base every
    entry comes from eq. (39)."""
    m, Jv, _, _ = _com_parts(model, kin)
    g_vec = model.gravity.astype(Jv.dtype)
    g = -jnp.einsum("b,bki,k->i", m, Jv, g_vec)  # eqs. (39-40), all columns
    if not model.topo.floating_base:
        return g
    w = _robot_weights(model, Jv.dtype)
    mr = m * w
    mtot = jnp.sum(mr)
    RB, pB = kin.body_rot[1], kin.body_pos[1]
    rc = jnp.einsum("b,bi->i", mr, kin.body_com - pB) / mtot
    g_B = jnp.concatenate([-mtot * g_vec, RB.T @ jnp.cross(mtot * rc, -g_vec)])
    return jnp.concatenate([g_B, g[6:]])


def gravity_base_as_printed(model: Model, kin: Kinematics) -> jax.Array:
    """Eq. (38) exactly as printed (for comparison only; it is wrong in general):
    ``[ (m_B + Σ m_i) (−g⃗) ; Σ_i m_i (p_Li,CoM − p_B) × (−g⃗) ]`` with the sum over the
    limbs only (all robot bodies except the base) and the moment left in world axes. It
    equals the true ``g_B`` only when the base CoM lies at the base origin and ``R_B = E``."""
    _require_floating(model.topo)
    m = model.body_mass * _robot_weights(model, model.body_mass.dtype)
    mtot = jnp.sum(m)
    limbs = m.at[1].set(0.0)
    g_vec = model.gravity.astype(kin.body_com.dtype)
    moment = jnp.einsum("b,bi->i", limbs, jnp.cross(kin.body_com - kin.body_pos[1], -g_vec))
    return jnp.concatenate([-mtot * g_vec, moment])


def limb_tip_jacobian(model: Model, kin: Kinematics, body, point_local: jax.Array
                      ) -> jax.Array:
    """Jacobian (6, nv) of a limb tip point with the structure of eqs. (41–45), built from
    joint axes and anchors only (no dof motion vectors). Rows [linear (m/s); angular
    (rad/s)], world frame, like :func:`jaxsim.kinematics.point_jacobian`.

    ``p`` = world position of ``point_local`` (m, ``body`` frame); ``R_B``, ``p_B`` the
    base pose. Columns:

    * base linear (eqs. 41, 43): ``[E3; 0]``;
    * base angular: ``[(R_B e_i) × (p − p_B); R_B e_i]`` — eq. (41)'s ``e_i × p_B,rL``
      with the axes rotated by ``R_B`` because the base angular velocity is in the base
      frame, and eq. (43)'s ``J_W2 = E3`` becomes ``R_B``;
    * hinge ``k`` on the path to ``body`` (eqs. 42, 44): ``[w_k × (p − o_k); w_k]`` with
      world axis ``w_k`` and anchor ``o_k``; slide: ``[w_k; 0]``; ball: three hinges about
      the joint's local axes; any other free joint like the base;
    * zero for joints not on the path base → ``body`` (the other limbs; where limbs share
      links, the shared joints are on the path of both — the "r = k" case of eq. 42
      becomes "joint is an ancestor of the tip")."""
    topo = model.topo
    dtype = kin.body_rot.dtype
    p = kin.body_pos[body] + kin.body_rot[body] @ point_local
    lin = [None] * topo.nv
    ang = [None] * topo.nv
    E3 = jnp.eye(3, dtype=dtype)
    for jtype in (JointType.FREE, JointType.BALL, JointType.SLIDE, JointType.HINGE):
        joints = np.array([j for j in range(topo.njnt) if topo.joint_type[j] == jtype], int)
        if joints.size == 0:
            continue
        dadr = np.array([topo.joint_dadr[j] for j in joints])
        nodes = np.array([topo.dof_node[d] for d in dadr])
        R = kin.node_rot[nodes]  # frame after the joint
        o = kin.node_pos[nodes] + jnp.einsum("nij,nj->ni", R, model.jnt_pos[joints])
        if jtype == JointType.FREE:
            axes = jnp.swapaxes(R, -1, -2)  # (n, 3, 3) rows R e_i
            lv = jnp.concatenate([jnp.broadcast_to(E3, axes.shape),
                                  jnp.cross(axes, (p - kin.node_pos[nodes])[:, None, :])], 1)
            av = jnp.concatenate([jnp.zeros_like(axes), axes], 1)
        elif jtype == JointType.BALL:
            axes = jnp.swapaxes(R, -1, -2)
            lv = jnp.cross(axes, (p - o)[:, None, :])
            av = axes
        else:
            w = jnp.einsum("nij,nj->ni", R, model.jnt_axis[joints])[:, None, :]
            if jtype == JointType.SLIDE:
                lv, av = w, jnp.zeros_like(w)
            else:
                lv, av = jnp.cross(w, (p - o)[:, None, :]), w
        for i, d0 in enumerate(dadr):
            for k in range(lv.shape[1]):
                lin[d0 + k] = lv[i, k]
                ang[d0 + k] = av[i, k]
    mask = jnp.asarray(topo.body_dof_mask, dtype)[body]
    return jnp.concatenate([jnp.stack(lin, 1), jnp.stack(ang, 1)], 0) * mask


# ---- Coriolis from Christoffel symbols ------------------------------------------------------

def tangent_retract(model: Model, qpos: jax.Array, delta: jax.Array) -> jax.Array:
    """``q ⊕ δ`` (nq,) for ``δ`` (nv,) in the velocity layout: free-joint position
    ``+= δ_lin`` (world), quaternions ``⊗= exp(δ_ang)`` (local: free-joint and ball
    rotations), hinges/slides ``+= δ``. So ``∂f(q ⊕ δ)/∂δ`` at ``δ = 0`` is the derivative
    of ``f`` along the generalized velocity directions ``X_a`` of the layout."""
    topo = model.topo
    sq, sd, pq, pd, rq, rd = [], [], [], [], [], []
    for j, jt in enumerate(topo.joint_type):
        qa, da = topo.joint_qadr[j], topo.joint_dadr[j]
        if jt in (JointType.HINGE, JointType.SLIDE):
            sq.append(qa)
            sd.append(da)
        elif jt == JointType.FREE:
            pq.extend(range(qa, qa + 3))
            pd.extend(range(da, da + 3))
            rq.append(qa + 3)
            rd.append(da + 3)
        elif jt == JointType.BALL:
            rq.append(qa)
            rd.append(da)
    out = qpos
    lin_q, lin_d = np.array(sq + pq, int), np.array(sd + pd, int)
    if lin_q.size:
        out = out.at[lin_q].add(delta[lin_d])
    if rq:
        rq, rd = np.array(rq), np.array(rd)
        quats = qpos[rq[:, None] + np.arange(4)]
        dq = spatial.so3_exp_quat(delta[rd[:, None] + np.arange(3)])
        out = out.at[rq[:, None] + np.arange(4)].set(spatial.quat_mul(quats, dq))
    return out


@functools.cache
def _structure_constants(topo: Topology) -> np.ndarray:
    nv = topo.nv
    C = np.zeros((nv, nv, nv))
    eps = np.zeros((3, 3, 3))
    eps[0, 1, 2] = eps[1, 2, 0] = eps[2, 0, 1] = 1.0
    eps[0, 2, 1] = eps[2, 1, 0] = eps[1, 0, 2] = -1.0
    for j, jt in enumerate(topo.joint_type):
        d0 = topo.joint_dadr[j] + (3 if jt == JointType.FREE else 0)
        if jt in (JointType.FREE, JointType.BALL):
            C[d0:d0 + 3, d0:d0 + 3, d0:d0 + 3] = eps
    return C


def structure_constants(model: Model) -> np.ndarray:
    """(nv, nv, nv) ``C[a, b, c]``: ``[X_a, X_b] = Σ_c C[a, b, c] X_c`` for the velocity
    basis ``X_a`` of the layout. Nonzero only inside local-angular-velocity triples (free
    joint rotation, ball joints), where ``X_a: R ↦ R [e_a]×`` are left-invariant fields on
    SO(3) and ``C = ε_abc``; translations (world) and hinge/slide coordinates commute."""
    return _structure_constants(model.topo)


def _body_mass_matrix_at(model: Model, qpos: jax.Array):
    """``δ ↦ eq. (31) M(q ⊕ δ)`` without armature."""
    return lambda delta: _eq31(model, forward_kinematics(model, tangent_retract(model, qpos,
                                                                               delta)))


def christoffel_symbols(model: Model, qpos: jax.Array) -> jax.Array:
    """Christoffel symbols of the first kind ``Γ[k, i, j]`` (nv, nv, nv) such that
    ``c_k = Σ_ij Γ[k, i, j] q̇_i q̇_j`` (MuJoCo velocity layout), by autodiff of the
    analytical mass matrix (eq. 31).

    ``D[i, j, a] = ∂M_ij(q ⊕ δ)/∂δ_a`` at ``δ = 0`` (``jax.jacfwd`` through
    :func:`tangent_retract`). The base angular velocity is a *quasi-velocity* (base
    frame), so the Lagrange equations become the Boltzmann–Hamel equations
    ``d/dt(∂T/∂v_b) − X_b(T) − Σ_ac C[a, b, c] v_a ∂T/∂v_c = Q_b`` (``C`` from
    :func:`structure_constants`; for a lone rigid body this is Euler's
    ``I ω̇ + ω × Iω = τ``). With ``T = ½ vᵀ M v`` that gives ``c = Ṁ v − ½ ∂(vᵀMv)/∂δ −
    Σ C v (M v)``, symmetrised::

        Γ[k, i, j] = ½ (D[k, j, i] + D[k, i, j] − D[i, j, k])
                     − ½ Σ_c (C[i, k, c] M[c, j] + C[j, k, c] M[c, i]).

    The first line is the classical holonomic formula; the second is the structure-constant
    (commutator) term of the non-holonomic velocity basis. Armature is left out of ``M``
    here: it is constant in ``q`` (no ``D`` term) and, as in MuJoCo and RNEA, adds no
    gyroscopic term."""
    delta0 = jnp.zeros(model.topo.nv, qpos.dtype)
    f = _body_mass_matrix_at(model, qpos)
    # (nv, nv, nv): D[i, j, a] = dM_ij / dδ_a; M as the auxiliary output (one trace of FK)
    D, M = jax.jacfwd(lambda d: (f(d), f(d)), has_aux=True)(delta0)
    C = jnp.asarray(structure_constants(model), M.dtype)
    holo = 0.5 * (jnp.einsum("kja->kaj", D) + D - jnp.einsum("ijk->kij", D))
    CM = jnp.einsum("ikc,cj->kij", C, M)
    return holo - 0.5 * (CM + jnp.swapaxes(CM, 1, 2))


def analytical_coriolis(model: Model, qpos: jax.Array, qvel: jax.Array,
                        method: str = "christoffel") -> jax.Array:
    """Coriolis and centrifugal forces ``c(q, q̇)`` (nv,; N, N m) from the analytical mass
    matrix of eq. (31) by automatic differentiation — the paper's analytical method has
    no Coriolis term.

    ``method="christoffel"``: ``c_k = Σ_ij Γ[k, i, j] q̇_i q̇_j`` with the symbols of
    :func:`christoffel_symbols` (``jax.jacfwd`` of ``M(q ⊕ δ)``, nv forward passes).
    ``method="lagrange"``: the same equation evaluated without forming ``Γ``:
    ``c = Ṁ q̇ − ½ ∂(q̇ᵀ M q̇)/∂δ − Σ_ac C[a, ·, c] q̇_a (M q̇)_c`` (``jax.linearize`` of
    ``M(q ⊕ δ)``: its tangent map applied to ``q̇`` gives ``Ṁ q̇``, its transpose applied to
    ``½ q̇ q̇ᵀ`` the gradient), exact as well. Both include the structure-constant term."""
    if method == "christoffel":
        return jnp.einsum("kij,i,j->k", christoffel_symbols(model, qpos), qvel, qvel)
    if method != "lagrange":
        raise ValueError(f"method must be 'christoffel' or 'lagrange', not {method!r}")
    f = _body_mass_matrix_at(model, qpos)
    delta0 = jnp.zeros_like(qvel)
    M, dM = jax.linearize(f, delta0)  # dM: δ ↦ Σ_a δ_a ∂M/∂δ_a
    Mdot = dM(qvel)
    (dT,) = jax.linear_transpose(dM, delta0)(0.5 * jnp.outer(qvel, qvel))  # ½ ∂(vᵀMv)/∂δ
    C = jnp.asarray(structure_constants(model), M.dtype)
    return Mdot @ qvel - dT - jnp.einsum("abc,a,c->b", C, qvel, M @ qvel)


def analytical_dynamics(model: Model, qpos: jax.Array, qvel: jax.Array,
                        coriolis: str = "christoffel") -> dict:
    """Eq. (1) by the analytical method at ``(qpos, qvel)``: ``M`` (assembled blocks),
    ``c`` (:func:`analytical_coriolis`), ``g`` (:func:`analytical_gravity`) and the blocks
    of :func:`jaxsim.dynamics.eq1_blocks`. Needs a floating base."""
    kin = forward_kinematics(model, qpos)
    M = analytical_mass_matrix(model, kin)
    c = analytical_coriolis(model, qpos, qvel, coriolis)
    g = analytical_gravity(model, kin)
    out = {"M": M, "c": c, "g": g}
    out.update(dynamics.eq1_blocks(model, M, c, g))
    return out


# ---- limbs and their coupling -------------------------------------------------------------

def limb_chains(model: Model) -> tuple[tuple[str, tuple[int, ...]], ...]:
    """The paper's limbs as kinematic chains: for every leaf body of the robot, the dofs
    (indices into ``qvel``, base excluded) of the joints on the path base → leaf, named by
    the leaf. Unlike :meth:`Topology.limb_dofs` (subtrees hanging off the base) chains may
    share dofs: the MJX humanoid's two legs both contain its abdomen joints."""
    topo = model.topo
    _require_floating(topo)
    has_child = {topo.body_parent[b] for b in range(1, topo.nbody)}
    nbase = 6
    chains = []
    for b in range(2, topo.nbody):
        if b in has_child or not topo.body_dof_mask[b, 0]:
            continue
        dofs = tuple(int(k) for k in np.flatnonzero(topo.body_dof_mask[b]) if k >= nbase)
        if dofs:
            chains.append((topo.body_names[b], dofs))
    return tuple(chains)


def limb_coupling(model: Model, M, limbs=None, rtol: float = 1e-12) -> dict:
    """Which limbs are inertially coupled (``m_ij ≠ 0``, the paper's claim being that none
    are). Diagnostic on a concrete ``M`` (nv, nv); not jittable.

    ``limbs``: sequence of ``(name, dofs)`` with dofs indices into ``qvel``; default
    :meth:`Topology.limb_dofs` (subtrees off the base); :func:`limb_chains` gives the
    paper's four-limb reading where chains may share links. Returns ``names``, ``norm``
    ((n, n) Frobenius norms ``‖m_ij‖`` of the blocks ``M[dofs_i, dofs_j]``), ``coupled``
    ((n, n) bool, ``norm > rtol ‖M‖``, diagonal False), ``shares_links`` ((n, n) bool, the
    structural prediction: some dof of one limb is the same as or an ancestor of some dof
    of the other, so the limbs share a link) and ``pairs`` (the coupled pairs by name)."""
    topo = model.topo
    if limbs is None:
        limbs = topo.limb_dofs()
    M = np.asarray(M)
    names = tuple(n for n, _ in limbs)
    n = len(limbs)
    norm = np.zeros((n, n))
    shares = np.zeros((n, n), bool)
    anc = topo.dof_ancestor_mask
    for i, (_, di) in enumerate(limbs):
        for j, (_, dj) in enumerate(limbs):
            di_, dj_ = np.asarray(di, int), np.asarray(dj, int)
            norm[i, j] = np.linalg.norm(M[np.ix_(di_, dj_)])
            shares[i, j] = i != j and bool(anc[np.ix_(di_, dj_)].any()
                                           or anc[np.ix_(dj_, di_)].any())
    coupled = (norm > rtol * np.linalg.norm(M)) & ~np.eye(n, dtype=bool)
    pairs = tuple((names[i], names[j]) for i in range(n) for j in range(i + 1, n)
                  if coupled[i, j])
    return {"names": names, "norm": norm, "coupled": coupled, "shares_links": shares,
            "pairs": pairs}
