"""The physics step unrolled over the static topology: scalar arithmetic on lanes of
environments.

:func:`jaxsim.integrate.step` works on per-environment arrays (bodies × 3 × 3, nv × nv)
and is vmapped over a batch; on a CPU each of its ~140 kernels then costs a launch, and
at batch 1 those launches are most of the step. Here the same step is written once per
*scalar*: the topology (parents, joint types, which dofs each body carries, which points
each body holds) is unrolled in Python at trace time, and every quantity of the step —
a rotation entry, a motion vector component, one entry of ``M + h B + h² K``, one
contact force component — is one array over the batch's **lanes** (shape ``(L,)``, the
batch as the innermost axis: structure of arrays). A humanoid's step is then about 27 k
elementwise operations on lanes, with no per-environment array, gather or matrix call:
the form a kernel compiler can run with one environment per thread and the whole state
in registers (:mod:`jaxsim.lane_kernel`).

XLA is not that compiler: its fusion copies each unrolled chain into every consumer
(the kinematics alone compiled in 14 s to 63 k lines of optimised HLO on the CPU, and the
whole step ran out of 12 GB while compiling), so the rollouts users run stay on
:func:`jaxsim.integrate.step`, and the lane step runs eagerly (op by op) in the tests.

What the unrolling exploits, beyond removing the per-environment arrays:

* structural zeros: a free joint's translation axes, the zero blocks of a rigid body's
  spatial inertia, absent terms are Python ``0.0`` at trace time and fold away
  (:func:`_mul`, :func:`_add`);
* the implicit step's contact term ``Σ_i J_iᵀ W_i J_i`` over the points of a body is
  ``Bᵀ Q_b B`` with one 6 × 6 ``Q_b`` per body, taken about the body's origin, and ``B``
  the dofs' motion vectors moved to that origin (the points' lever arms stay short: about
  the world origin the same sum lost up to 30x more to cancellation in float32 in the hip
  entries);
* the mass matrix is factored as ``Lᵀ D L`` along the dof tree (Featherstone's LTDL,
  *Rigid Body Dynamics Algorithms* §6.5): no fill-in, about ``Σ_k depth_k²`` operations
  instead of a dense Cholesky's ``nv³/6``.

Covered (:func:`unsupported` names what is not): one free joint on the root body or a
fixed root, hinge and slide joints; motors (gain, no bias, no activation) on hinge and
slide joints with ctrl, force and joint actuator-force ranges; joint springs, dampers and
armature; the scene's motor saturation, joint friction, disturbance and joint-limit
spring-dampers; the hard contact law (:mod:`jaxsim.contact`) of points and spheres
against one plane; the ``"euler"`` and ``"implicit"`` integrators. In float64 the step
agrees with :func:`jaxsim.integrate.step` to rounding (``tests/test_lane_step.py``: accelerations to
1e-10 relative on MJX's humanoid, the built-in one and a small biped). In float32 its
accelerations on MJX's humanoid pressed into the floor differ from float64 by 7.2e-6 of
the largest (the test asserts 1e-5; the float32 reference step: 4.0e-6).

Layout (:class:`LaneState`): ``qpos`` (nq, L), ``qvel`` (nv, L), the contact memory
``anchor`` and ``material`` (P, 3, L), ``active`` (P, L) and ``time`` (L,): MuJoCo's
coordinates, lanes last. :func:`to_lanes` and :func:`from_lanes` convert a batched
:class:`~jaxsim.types.State` (leading batch axis)."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp

from jaxsim.dynamics import dof_tree
from jaxsim.pytree import PyTreeNode
from jaxsim.types import ContactState, JointType, Model, Scene, State

INTEGRATORS = ("euler", "implicit")
"""The integrators :func:`step` has (the names of :func:`jaxsim.integrate.step`)."""


class LaneState(PyTreeNode):
    """A batch of states with the batch as the last axis of every array (module docstring):
    ``qpos`` (nq, L), ``qvel`` (nv, L), ``time`` (L,) s; contact memory ``anchor`` (P, 3,
    L) world m, ``material`` (P, 3, L) body-frame m, ``active`` (P, L) bool."""

    qpos: jax.Array
    qvel: jax.Array
    time: jax.Array
    anchor: jax.Array
    material: jax.Array
    active: jax.Array


class JointPD(PyTreeNode):
    """A joint PD through the motors, evaluated at every step: ``ctrl_a = kp_a (target_a −
    q_a) − kd_a q̇_a`` (actuator units: for a motor of gear g, ``kp = K/g`` gives the joint
    torque ``K (target − q)`` before the ctrl range clamps it), ``q_a``, ``q̇_a`` the
    coordinate and rate of the actuator's joint. Arrays (nu,); ``kp = kd = 0`` holds
    ``ctrl = 0``."""

    target: jax.Array
    kp: jax.Array
    kd: jax.Array


def unsupported(model: Model, scene: Scene, integrator: str) -> str | None:
    """Why :func:`step` cannot run ``model`` in ``scene`` with ``integrator`` (one line
    naming the feature), or ``None`` when it can."""
    topo = model.topo
    if integrator not in INTEGRATORS:
        return f"integrator {integrator!r} (the lane step has {', '.join(INTEGRATORS)})"
    for j, jt in enumerate(topo.joint_type):
        if jt == JointType.FREE:
            if j or topo.joint_body[j] != 1:
                return f"free joint {topo.joint_names[j]!r} not on the root body"
            k = model.jnt_stiffness[j]
            if not isinstance(k, jax.core.Tracer) and float(k) != 0.0:
                return f"free joint {topo.joint_names[j]!r} with a spring"
        elif jt not in (JointType.HINGE, JointType.SLIDE):
            return f"{JointType(jt).name.lower()} joint {topo.joint_names[j]!r}"
    if sum(p == -1 for p in topo.node_parent) > 1:
        return "several root bodies"
    if topo.ntendon:
        return "tendons"
    if topo.nequality or topo.ncoupling:
        return "equality constraints or joint couplings"
    if topo.na or any(topo.actuator_biased):
        return "actuators with activation dynamics or a bias (only motors)"
    if any(topo.actuator_drives_tendon(a) for a in range(topo.nu)):
        return "actuators on tendons"
    if scene.shoves is not None:
        return "shoves"
    if scene.points is not None:
        if scene.contact.mode != "hard":
            return f"the {scene.contact.mode} contact law (the lane step has the hard law)"
        t = scene.terrain
        if t.num_boxes or t.has_hfield or t.num_planes != 1:
            return "terrain other than one plane"
    return None


def to_lanes(state: State) -> LaneState:
    """A batched :class:`~jaxsim.types.State` (leading batch axis B) as a :class:`LaneState`
    (lanes last). Without contact points the contact arrays have P = 0."""
    qpos, qvel = state.qpos, state.qvel
    B = qpos.shape[0]
    c = state.contact
    if c is None:
        z = jnp.zeros((0, 3, B), qpos.dtype)
        return LaneState(qpos.T, qvel.T, jnp.broadcast_to(state.time, (B,)), z, z,
                         jnp.zeros((0, B), bool))
    return LaneState(qpos.T, qvel.T, jnp.broadcast_to(state.time, (B,)),
                     jnp.moveaxis(c.anchor, 0, -1), jnp.moveaxis(c.material, 0, -1),
                     c.active.T)


def from_lanes(lanes: LaneState, contact: bool = True) -> State:
    """The inverse of :func:`to_lanes`: a batched State (leading batch axis); ``contact``
    False leaves ``State.contact`` None. The surface of an active point is the plane (0)."""
    cs = None
    if contact:
        active = lanes.active.T
        cs = ContactState(jnp.moveaxis(lanes.anchor, -1, 0), active,
                          jnp.where(active, 0, -1).astype(jnp.int32),
                          jnp.moveaxis(lanes.material, -1, 0))
    return State(lanes.qpos.T, lanes.qvel.T, lanes.time, cs, None)


# ------------------------------------------------------------------------------------------
# scalar algebra with structural zeros: Python 0.0 / 1.0 fold at trace time
# ------------------------------------------------------------------------------------------
def _lit(x, value):
    return isinstance(x, (int, float)) and x == value


def _mul(a, b):
    if _lit(a, 0) or _lit(b, 0):
        return 0.0
    if _lit(a, 1):
        return b
    if _lit(b, 1):
        return a
    return a * b


def _add(*xs):
    terms = [x for x in xs if not _lit(x, 0)]
    if not terms:
        return 0.0
    out = terms[0]
    for x in terms[1:]:
        out = out + x
    return out


def _neg(a):
    return 0.0 if _lit(a, 0) else -a


def _sub(a, b):
    return _add(a, _neg(b))


def _dot(a, b):
    return _add(*(_mul(x, y) for x, y in zip(a, b)))


def _vadd(*vs):
    return tuple(_add(*xs) for xs in zip(*vs))


def _vsub(a, b):
    return tuple(_sub(x, y) for x, y in zip(a, b))


def _scale(s, v):
    return tuple(_mul(s, x) for x in v)


def _cross(a, b):
    return (_sub(_mul(a[1], b[2]), _mul(a[2], b[1])),
            _sub(_mul(a[2], b[0]), _mul(a[0], b[2])),
            _sub(_mul(a[0], b[1]), _mul(a[1], b[0])))


def _mv(R, v):
    """``R v`` with ``R`` a tuple of rows."""
    return tuple(_dot(row, v) for row in R)


def _mtv(R, v):
    """``Rᵀ v``."""
    return tuple(_dot(col, v) for col in zip(*R))


def _mm(A, B):
    cols = tuple(zip(*B))
    return tuple(tuple(_dot(row, col) for col in cols) for row in A)


def _rows(a, shape):
    """A model array as nested tuples of its 0-d entries."""
    if len(shape) == 1:
        return tuple(a[i] for i in range(shape[0]))
    return tuple(_rows(a[i], shape[1:]) for i in range(shape[0]))


_EYE = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))


def _quat_rows(q):
    """Rotation matrix (rows) of the wxyz quaternion ``q`` (normalised first, as
    :func:`jaxsim.spatial.quat_to_mat`)."""
    n2 = _dot(q, q)
    pos = n2 > 0
    inv = jnp.where(pos, 1.0 / jnp.sqrt(jnp.where(pos, n2, 1.0)), 0.0)
    w = jnp.where(pos, q[0] * inv, 1.0)
    x, y, z = (qi * inv for qi in q[1:])
    return ((1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)),
            (2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)),
            (2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)))


def _skew(v):
    return ((0.0, _neg(v[2]), v[1]), (v[2], 0.0, _neg(v[0])), (_neg(v[1]), v[0], 0.0))


def _sym6_apply(C, s):
    """``C s`` for a symmetric 6 × 6 ``C`` given as rows (literal zeros fold)."""
    return tuple(_dot(row, s) for row in C)


def _block6(A, B, D):
    """The symmetric 6 × 6 ``[[A, B], [Bᵀ, D]]`` as rows."""
    Bt = tuple(zip(*B))
    return tuple(tuple(A[i]) + tuple(B[i]) for i in range(3)) + tuple(
        tuple(Bt[i]) + tuple(D[i]) for i in range(3))


def _add6(A, B):
    return tuple(tuple(_add(a, b) for a, b in zip(ra, rb)) for ra, rb in zip(A, B))


# ------------------------------------------------------------------------------------------
# the step
# ------------------------------------------------------------------------------------------
def _local_pose(model: Model, n: int, q):
    """Pose ``(R_loc rows, p_loc)`` of node ``n`` in its parent's frame (as
    :func:`jaxsim.kinematics.forward_kinematics`), ``q`` the list of qpos rows."""
    topo = model.topo
    j = topo.node_joint[n]
    jt = topo.joint_type[j] if j >= 0 else JointType.WELD
    if jt == JointType.FREE:
        qa = topo.joint_qadr[j]
        return _quat_rows(tuple(q[qa + 3:qa + 7])), tuple(q[qa:qa + 3])
    b = topo.node_body[n]
    if topo.node_first[n]:
        R_o = _quat_rows(_rows(model.body_quat[b], (4,)))
        p_o = _rows(model.body_pos[b], (3,))
    else:
        R_o, p_o = _EYE, (0.0, 0.0, 0.0)
    if jt == JointType.WELD:
        return R_o, p_o
    qa = topo.joint_qadr[j]
    axis = _rows(model.jnt_axis[j], (3,))
    disp = q[qa] - model.qpos0[qa]
    if jt == JointType.SLIDE:
        return R_o, _vadd(p_o, _scale(disp, _mv(R_o, axis)))
    # hinge: R_o Rod(a, θ) = R_o + s R_o K + (1 - c) R_o K², anchor r held fixed
    K = _skew(axis)
    A1 = _mm(R_o, K)
    A2 = _mm(A1, K)
    r = _rows(model.jnt_pos[j], (3,))
    s, c1 = jnp.sin(disp), 1.0 - jnp.cos(disp)
    R = tuple(tuple(_add(R_o[i][k], _mul(s, A1[i][k]), _mul(c1, A2[i][k])) for k in range(3))
              for i in range(3))
    p = _vsub(p_o, _vadd(_scale(s, _mv(A1, r)), _scale(c1, _mv(A2, r))))
    return R, p


def _dof_motion(model: Model, k: int, R, p):
    """Motion vector ``(angular, linear at the world origin)`` of dof ``k`` whose node has
    world pose ``(R, p)``."""
    topo = model.topo
    j = topo.dof_joint[k]
    jt = topo.joint_type[j]
    sub = k - topo.joint_dadr[j]
    if jt == JointType.FREE:
        e = tuple(1.0 if i == sub % 3 else 0.0 for i in range(3))
        if sub < 3:
            return (0.0, 0.0, 0.0), e
        ang = tuple(R[i][sub - 3] for i in range(3))
        return ang, _cross(p, ang)
    axis = _rows(model.jnt_axis[j], (3,))
    if jt == JointType.SLIDE:
        return (0.0, 0.0, 0.0), _mv(R, axis)
    ang = _mv(R, axis)
    o = _vadd(p, _mv(R, _rows(model.jnt_pos[j], (3,))))
    return ang, _cross(o, ang)


def _cross_motion(V, S):
    """``V ×ₘ S`` of 6-vectors ``(w, u)``."""
    return (_cross(V[0], S[0]), _vadd(_cross(V[0], S[1]), _cross(V[1], S[0])))


def _body_inertia(model: Model, b: int, R, p):
    """Body ``b``'s spatial inertia about the world origin (6 × 6 rows) at pose ``(R, p)``:
    ``[[Ī, [h]×], [[h]×ᵀ, m E]]`` with ``h = m c`` and
    ``Ī = R I Rᵀ + m (|c|² E − c cᵀ)``."""
    m = model.body_mass[b]
    c = _vadd(p, _mv(R, _rows(model.body_com[b], (3,))))
    Ic = _mm(_mm(R, _rows(model.body_inertia[b], (3, 3))), tuple(zip(*R)))
    cc = _dot(c, c)
    Ibar = tuple(tuple(_add(Ic[i][k], _mul(m, _sub(cc if i == k else 0.0, _mul(c[i], c[k]))))
                       for k in range(3)) for i in range(3))
    h = _scale(m, c)
    mE = tuple(tuple(m if i == k else 0.0 for k in range(3)) for i in range(3))
    return _block6(Ibar, _skew(h), mE)


def _apply_inertia_to_velocity(C, V):
    """``C V`` and the velocity product ``V ×* (C V)`` of a body's inertia ``C``."""
    h = _sym6_apply(C, V[0] + V[1])
    n, f = h[:3], h[3:]
    w, v = V
    return h, (_vadd(_cross(w, n), _cross(v, f)), _cross(w, f))


def _contact_point(point, K, D, ms, md, n, offset, R, pb, V, h, implicit):
    """A point's hard-law force (:func:`jaxsim.contact.contact_forces`) on the plane
    ``n · x = offset`` against its body at pose ``(R, pb)`` moving at ``V``; returns the
    wrench it applies about the world origin, the implicit step's 6 × 6 term ``Q`` about
    the body origin ``pb`` (acting on ``[ω; velocity of pb]``; or
    None), and the point's new memory ``(anchor, material, active)``."""
    pos, radius, anchor_old, material_old, active_old = point
    centre = _vadd(pb, _mv(R, pos))
    depth = offset - _dot(n, centre) + radius
    p = _vsub(centre, _scale(radius, n))
    w, v0 = V
    v_rel = _vadd(v0, _cross(w, p))
    material_w = _vadd(pb, _mv(R, material_old))
    anchor_eff = _vadd(anchor_old, _vsub(p, material_w))
    in_contact = depth > 0
    cont = active_old & in_contact
    anchor = tuple(jnp.where(cont, a, x) for a, x in zip(anchor_eff, p))
    dx = _vsub(p, anchor)
    dxn = _dot(dx, n)
    dx_t = _vsub(dx, _scale(dxn, n))
    vn = _dot(v_rel, n)
    v_t = _vsub(v_rel, _scale(vn, n))
    f_trial = tuple(-K * a - D * b for a, b in zip(dx_t, v_t))
    fn = jnp.where(in_contact, jnp.maximum(0.0, K * depth - D * vn), 0.0)
    s2 = _dot(f_trial, f_trial)
    pos2 = s2 > 0
    ft_norm = jnp.where(pos2, jnp.sqrt(jnp.where(pos2, s2, 1.0)), 0.0)
    stick = ft_norm <= ms * fn
    slip_scale = md * fn / jnp.where(ft_norm > 0, ft_norm, 1.0)
    ft = tuple(jnp.where(in_contact, jnp.where(stick, f, slip_scale * f), 0.0) for f in f_trial)
    Ksafe = jnp.where(K > 0, K, 1.0)
    new_anchor = tuple(jnp.where(stick, a, x + f / Ksafe) for a, x, f in zip(anchor, p, ft))
    force = _vadd(_scale(fn, n), ft)
    material = _mtv(R, _vsub(p, pb))
    Q = None
    if implicit:
        gn = (fn > 0).astype(fn.dtype)
        gt = (in_contact & stick & (fn > 0)).astype(fn.dtype)
        # the step applies F − h K_i v_rel; W = h D_i + h² K_i = a E + b n nᵀ
        kt, kn = K * gt, K * gn
        kv = _vadd(_scale(kt, v_rel), _scale((kn - kt) * vn, n))  # K_i v_rel
        force = _vsub(force, _scale(h, kv))
        wscale = h * D + h * h * K
        a, bb = wscale * gt, wscale * (gn - gt)
        W = tuple(tuple(_add(a if r == c else 0.0, _mul(bb, _mul(n[r], n[c])))
                        for c in range(3)) for r in range(3))
        P = _skew(_vsub(p, pb))
        PW = _mm(P, W)
        Q = _block6(_mm(PW, tuple(tuple(_neg(x) for x in row) for row in P)), PW, W)
    wrench = (_cross(p, force), force)
    return wrench, Q, (new_anchor, material, in_contact)


def _ltdl_solve(parent, H, b):
    """Solve ``H x = b`` for the tree-sparse symmetric ``H`` (dict ``(k, a) -> entry`` for
    ``a`` = ``k`` or an ancestor of ``k`` in the dof tree ``parent``) by its ``Lᵀ D L``
    factorisation (Featherstone's LTDL: no fill-in)."""
    nv = len(b)
    H = dict(H)
    inv_d = [None] * nv
    for k in reversed(range(nv)):
        inv_d[k] = 1.0 / H[k, k]
        i = parent[k]
        while i >= 0:
            a = H[k, i] * inv_d[k]
            j = i
            while j >= 0:
                H[i, j] = H[i, j] - a * H[k, j]
                j = parent[j]
            H[k, i] = a
            i = parent[i]
    x = list(b)
    for k in reversed(range(nv)):
        i = parent[k]
        while i >= 0:
            x[i] = x[i] - H[k, i] * x[k]
            i = parent[i]
    x = [x[k] * inv_d[k] for k in range(nv)]
    for k in range(nv):
        i = parent[k]
        while i >= 0:
            x[k] = x[k] - H[k, i] * x[i]
            i = parent[i]
    return x


class Rows(PyTreeNode):
    """One lane state as separate rows (tuples of ``(L,)`` arrays): what :func:`step_rows`
    advances (a GPU kernel holds these in registers): ``qpos`` (nq rows), ``qvel`` (nv),
    ``time``, per contact point ``anchor`` and ``material`` (3 rows each) and ``active``."""

    qpos: tuple
    qvel: tuple
    time: jax.Array
    anchor: tuple
    material: tuple
    active: tuple


def rows_of(lanes: LaneState) -> Rows:
    """The :class:`Rows` of a :class:`LaneState`."""
    P = lanes.active.shape[0]
    return Rows(tuple(lanes.qpos), tuple(lanes.qvel), lanes.time,
                tuple(tuple(lanes.anchor[i]) for i in range(P)),
                tuple(tuple(lanes.material[i]) for i in range(P)), tuple(lanes.active))


def step(model: Model, scene: Scene, lanes: LaneState, ctrl, dt, integrator: str = "implicit"):
    """Advance every lane of ``lanes`` by ``dt`` s under actuator commands ``ctrl`` (nu, L)
    (or a :class:`JointPD`, evaluated at the step's start), as
    :func:`jaxsim.integrate.step` with ``integrator`` ``"euler"`` or ``"implicit"`` would.

    ``model`` and ``scene`` are shared by the lanes (:func:`unsupported` says which ones
    this covers); the contact parameters may be per point. Returns ``(new LaneState,
    qacc (nv, L))`` with ``qacc`` the generalised acceleration of the step (for
    ``"implicit"``, ``Δq̇ / dt``)."""
    new, qacc = step_rows(model, scene, rows_of(lanes), ctrl, dt, integrator)
    shape = lanes.qvel.shape[1:]
    full = lambda x: jnp.broadcast_to(jnp.asarray(x, lanes.qvel.dtype), shape)
    stack3 = lambda rows, like: jnp.stack([jnp.stack(r) for r in rows]) if rows else like
    return (LaneState(jnp.stack([full(x) for x in new.qpos]), jnp.stack(new.qvel), new.time,
                      stack3(new.anchor, lanes.anchor), stack3(new.material, lanes.material),
                      jnp.stack(new.active) if new.active else lanes.active),
            jnp.stack([full(x) for x in qacc]))


def step_rows(model: Model, scene: Scene, rows: Rows, ctrl, dt, integrator: str = "implicit"):
    """:func:`step` on :class:`Rows`: returns ``(new Rows, qacc rows)``. ``ctrl`` is a
    :class:`JointPD` or nu rows. Model and scene leaves are only indexed by constant
    indices (``x[i]``, ``x[i, j]``, ``x[()]``), so they may be any array-like view."""
    topo = model.topo
    implicit = integrator == "implicit"
    q, qd = list(rows.qpos), list(rows.qvel)
    dtype = qd[0].dtype
    h = jnp.asarray(dt, dtype)

    # forward kinematics: node poses, dof motion vectors, body velocities and bias accelerations
    node_R, node_p = {}, {}
    for n in range(topo.nnode):
        R_loc, p_loc = _local_pose(model, n, q)
        par = topo.node_parent[n]
        if par < 0:
            node_R[n], node_p[n] = R_loc, p_loc
        else:
            Rp = node_R[par]
            node_R[n], node_p[n] = _mm(Rp, R_loc), _vadd(node_p[par], _mv(Rp, p_loc))
    dofs_of_node = {}
    for k in range(topo.nv):
        dofs_of_node.setdefault(topo.dof_node[k], []).append(k)
    S, node_V, node_A = {}, {}, {}
    zero3 = (0.0, 0.0, 0.0)
    g = _rows(model.gravity, (3,))
    for n in range(topo.nnode):
        par = topo.node_parent[n]
        V = node_V[par] if par >= 0 else (zero3, zero3)
        A = node_A[par] if par >= 0 else (zero3, _scale(-1.0, g))
        # Ṡ q̇ with the velocity of the frame before the joint (a free joint's rotations
        # also see its translations: topo.dof_pre_velocity_mask)
        V_pre = V
        for k in dofs_of_node.get(n, []):
            S[k] = _dof_motion(model, k, node_R[n], node_p[n])
            sq = (_scale(qd[k], S[k][0]), _scale(qd[k], S[k][1]))
            j = topo.dof_joint[k]
            if topo.joint_type[j] == JointType.FREE and k - topo.joint_dadr[j] == 3:
                V_pre = V
            dA = _cross_motion(V_pre, sq)
            V = (_vadd(V[0], sq[0]), _vadd(V[1], sq[1]))
            A = (_vadd(A[0], dA[0]), _vadd(A[1], dA[1]))
        node_V[n], node_A[n] = V, A
    body_node = topo.body_node

    # contacts: wrenches and implicit terms per body, new contact memory
    ext = {}
    Qb = {}
    new_anchor, new_material, new_active = [], [], []
    if scene.points is not None and scene.points.num:
        pts, cp, terrain = scene.points, scene.contact, scene.terrain
        P = pts.num
        per = lambda x, i: x[i] if jnp.ndim(x) else x[()]
        n_plane = _rows(terrain.normal[0], (3,))
        offset = terrain.offset[0]
        for i in range(P):
            b = pts.body[i]
            nd = body_node[b]
            R, pb = node_R[nd], node_p[nd]
            mem = (_rows(pts.pos[i], (3,)), pts.radius[i],
                   rows.anchor[i], rows.material[i], rows.active[i])
            wrench, Q, (an, ma, ac) = _contact_point(
                mem, per(cp.stiffness, i), per(cp.damping, i), per(cp.mu_static, i),
                per(cp.mu_dynamic, i), n_plane, offset, R, pb, node_V[nd], h, implicit)
            ext[b] = wrench if b not in ext else (_vadd(ext[b][0], wrench[0]),
                                                  _vadd(ext[b][1], wrench[1]))
            if Q is not None:
                Qb[b] = Q if b not in Qb else _add6(Qb[b], Q)
            new_anchor.append(an)
            new_material.append(ma)
            new_active.append(ac)

    # recursive Newton-Euler (bias c + g minus contact wrenches) and composite inertias
    body_F, comp = {}, {}
    children = {}
    for b in range(1, topo.nbody):
        children.setdefault(topo.body_parent[b], []).append(b)
    for b in reversed(range(1, topo.nbody)):
        nd = body_node[b]
        C = _body_inertia(model, b, node_R[nd], node_p[nd])
        V, A = node_V[nd], node_A[nd]
        Ia = _sym6_apply(C, A[0] + A[1])
        _, vxIv = _apply_inertia_to_velocity(C, V)
        F = (_vadd(Ia[:3], vxIv[0]), _vadd(Ia[3:], vxIv[1]))
        if b in ext:
            F = (_vsub(F[0], ext[b][0]), _vsub(F[1], ext[b][1]))
        for c in children.get(b, []):
            F = (_vadd(F[0], body_F[c][0]), _vadd(F[1], body_F[c][1]))
            C = _add6(C, comp[c])
        body_F[b], comp[b] = F, C

    # generalised forces: actuators, the scene's joint terms, passive springs and dampers
    qfrc = [0.0] * topo.nv
    k_diag = [0.0] * topo.nv
    b_diag = [0.0] * topo.nv
    time = rows.time
    if topo.nu:
        if isinstance(ctrl, JointPD):
            u = []
            for a in range(topo.nu):
                j = topo.actuator_joint[a]
                u.append(ctrl.kp[a] * (ctrl.target[a] - q[topo.joint_qadr[j]])
                         - ctrl.kd[a] * qd[topo.joint_dadr[j]])
        else:
            u = [ctrl[a] for a in range(topo.nu)]
        act_frc = {}
        params = scene.actuator
        for a in range(topo.nu):
            ua = jnp.clip(u[a], model.actuator_ctrlrange[a, 0], model.actuator_ctrlrange[a, 1])
            f = jnp.clip(model.actuator_gain[a] * ua, model.actuator_forcerange[a, 0],
                         model.actuator_forcerange[a, 1])
            if params is not None:
                f = jnp.clip(f, params.torque_limit[a, 0], params.torque_limit[a, 1])
            d = topo.joint_dadr[topo.actuator_joint[a]]
            act_frc[d] = _add(act_frc.get(d, 0.0), f * model.actuator_gear[a])
        for d, f in act_frc.items():
            rng = model.jnt_actfrcrange[topo.dof_joint[d]]
            qfrc[d] = jnp.clip(f, rng[0], rng[1])
    if scene.actuator is not None:
        params = scene.actuator
        for k in range(topo.nv):
            w = params.friction_width[k]
            smooth = w > 0
            ws = jnp.where(smooth, w, 1.0)
            th = jnp.tanh(qd[k] / ws)
            phi = jnp.where(smooth, th, jnp.sign(qd[k]))
            dist = params.dist_const[k] + params.dist_amp[k] * jnp.sin(
                2.0 * math.pi * params.dist_freq[k] * time + params.dist_phase[k])
            qfrc[k] = _sub(qfrc[k], params.coulomb[k] * phi + params.viscous[k] * qd[k] + dist)
            if implicit:
                b_diag[k] = params.viscous[k] + jnp.where(
                    smooth, params.coulomb[k] / ws * (1.0 - th * th), 0.0)
        for j in range(topo.njnt):
            if not topo.joint_limited[j] or topo.joint_type[j] not in (JointType.HINGE,
                                                                       JointType.SLIDE):
                continue
            qa, da = topo.joint_qadr[j], topo.joint_dadr[j]
            lo, hi = model.jnt_range[j, 0], model.jnt_range[j, 1]
            kl, dl = params.limit_stiffness[j], params.limit_damping[j]
            trial_lo = kl * (lo - q[qa]) - dl * qd[da]
            trial_hi = -kl * (q[qa] - hi) - dl * qd[da]
            act_lo = (lo - q[qa] > 0) & (trial_lo > 0)
            act_hi = (q[qa] - hi > 0) & (trial_hi < 0)
            qfrc[da] = _add(qfrc[da], jnp.where(act_lo, trial_lo, 0.0)
                            + jnp.where(act_hi, trial_hi, 0.0))
            if implicit:
                on = (act_lo | act_hi).astype(dtype)
                k_diag[da] = _add(k_diag[da], on * kl)
                b_diag[da] = _add(b_diag[da], on * dl)
    for j in range(topo.njnt):
        if topo.joint_type[j] == JointType.FREE:
            continue
        qa, da = topo.joint_qadr[j], topo.joint_dadr[j]
        kj = model.jnt_stiffness[j]
        qfrc[da] = _sub(qfrc[da], kj * (q[qa] - model.qpos_spring[qa])
                        + model.dof_damping[da] * qd[da])
        if implicit:
            k_diag[da] = _add(k_diag[da], kj)
            b_diag[da] = _add(b_diag[da], model.dof_damping[da])

    # the velocity step: (M [+ h B + h² K]) qacc = qfrc - (c + g - Jᵀ F) [- h K q̇]
    parent, _, _ = dof_tree(topo)
    body_of_dof = [topo.node_body[topo.dof_node[k]] for k in range(topo.nv)]
    H, rhs = {}, []
    for k in range(topo.nv):
        b = body_of_dof[k]
        Fk = _sym6_apply(comp[b], S[k][0] + S[k][1])
        a = k
        while a >= 0:
            H[k, a] = _dot(S[a][0] + S[a][1], Fk)
            a = parent[a]
        diag = model.dof_armature[k]
        if implicit:
            diag = _add(diag, _mul(h, b_diag[k]), _mul(h * h, k_diag[k]))
        H[k, k] = _add(H[k, k], diag)
        tau = _dot(S[k][0] + S[k][1], body_F[b][0] + body_F[b][1])
        f = _sub(qfrc[k], tau)
        if implicit:
            f = _sub(f, _mul(h, _mul(k_diag[k], qd[k])))
        rhs.append(f)
    for b, Q in Qb.items():  # Σ J_iᵀ W_i J_i: the chain's motion vectors at the body origin
        pb = node_p[body_node[b]]
        chain, c = [], b
        while c > 0 and c not in body_of_dof:
            c = topo.body_parent[c]
        k = max((d for d in range(topo.nv) if body_of_dof[d] == c), default=-1)
        while k >= 0:
            chain.append(k)
            k = parent[k]
        B = {k: S[k][0] + _vadd(S[k][1], _cross(S[k][0], pb)) for k in chain}
        for k in chain:
            QB = _sym6_apply(Q, B[k])
            a = k
            while a >= 0:
                H[k, a] = _add(H[k, a], _dot(B[a], QB))
                a = parent[a]
    qacc = _ltdl_solve(parent, H, rhs)

    # positions on the manifold with the new velocity (jaxsim.configuration.integrate_positions)
    qd_new = [qd[k] + h * qacc[k] for k in range(topo.nv)]
    q_new = list(q)
    for j, jt in enumerate(topo.joint_type):
        qa, da = topo.joint_qadr[j], topo.joint_dadr[j]
        if jt == JointType.FREE:
            for i in range(3):
                q_new[qa + i] = q[qa + i] + h * qd_new[da + i]
            q_new[qa + 3:qa + 7] = _quat_advance(q[qa + 3:qa + 7], qd_new[da + 3:da + 6], h)
        else:
            q_new[qa] = q[qa] + h * qd_new[da]
    new = Rows(tuple(q_new), tuple(qd_new), rows.time + h,
               tuple(new_anchor) if new_anchor else rows.anchor,
               tuple(new_material) if new_material else rows.material,
               tuple(new_active) if new_active else rows.active)
    return new, tuple(qacc)


def _quat_advance(quat, w, h):
    """``q ⊗ exp(ω h)`` normalised (:func:`jaxsim.spatial.quat_integrate_local`)."""
    r = [wi * h for wi in w]
    theta2 = r[0] * r[0] + r[1] * r[1] + r[2] * r[2]
    small = theta2 < 1e-12
    theta = jnp.sqrt(jnp.where(small, 1.0, theta2))
    half = 0.5 * theta
    sinc = jnp.where(small, 0.5 - theta2 / 48.0, jnp.sin(half) / theta)
    e = (jnp.where(small, 1.0 - theta2 / 8.0, jnp.cos(half)), sinc * r[0], sinc * r[1],
         sinc * r[2])
    aw, ax, ay, az = quat
    bw, bx, by, bz = e
    out = (aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
           aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw)
    n2 = out[0] * out[0] + out[1] * out[1] + out[2] * out[2] + out[3] * out[3]
    pos = n2 > 0
    inv = jnp.where(pos, 1.0 / jnp.sqrt(jnp.where(pos, n2, 1.0)), 0.0)
    return [jnp.where(pos, out[0] * inv, 1.0)] + [x * inv for x in out[1:]]
