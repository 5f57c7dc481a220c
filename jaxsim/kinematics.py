"""Forward kinematics, Jacobians, centre of mass.

Forward kinematics computes every node's pose relative to its parent in one vectorised
block per joint type over the whole tree, composes them down the tree level by level (all
nodes of a depth at once), then derives every dof's *motion vector* ``s_k`` in world
Plücker coordinates (see :mod:`jaxsim.spatial`) from the world poses in one block.
Everything else here and in :mod:`jaxsim.dynamics` is dense algebra on those vectors with
static ancestor masks: the velocity of body ``b`` is ``Σ_k A[b,k] s_k q̇_k`` and its
Jacobian is ``A[b] ⊙ S``.

Motion vectors by joint type (``R_pre``, ``p_pre``: the frame before the joint; ``a``: the
joint axis in world; ``o``: the anchor in world):
hinge ``[a; o × a]``; slide ``[0; a]``; ball (local angular velocity) ``[R e_j; o × R e_j]``;
free: translation ``[0; e_j]`` (world linear velocity), rotation ``[R e_j; p × R e_j]``.
"""

from __future__ import annotations


import jax
import jax.numpy as jnp
import numpy as np
from jax.ad_checkpoint import checkpoint_name

from jaxsim import indexing, spatial
from jaxsim.pytree import PyTreeNode
from jaxsim.types import JointType, Model

KINEMATICS_NAME = "kinematics"
"""``jax.ad_checkpoint.checkpoint_name`` of :func:`forward_kinematics`' world node poses
(for checkpoint policies that keep them: the rest of :class:`Kinematics` is a cheap
function of them)."""


class Kinematics(PyTreeNode):
    """World poses and dof motion vectors at one configuration (all world frame, SI).

    ``node_rot``/``node_pos`` (nnode, 3, 3)/(nnode, 3); ``body_rot``/``body_pos``
    (nbody, ...) with the world at index 0; ``body_com`` (nbody, 3) each body's CoM;
    ``dof_motion`` (nv, 6) the motion vectors ``s_k`` ``[angular; linear at origin]``."""

    node_rot: jax.Array
    node_pos: jax.Array
    body_rot: jax.Array
    body_pos: jax.Array
    body_com: jax.Array
    dof_motion: jax.Array


def _mul33(A, B):
    """Batched 3x3 matrix product ``A @ B`` (..., 3, 3), written as three broadcast
    multiply-adds so that it fuses with its neighbours (no dot or reduction op)."""
    return (A[..., :, 0, None] * B[..., None, 0, :] + A[..., :, 1, None] * B[..., None, 1, :]
            + A[..., :, 2, None] * B[..., None, 2, :])


def _mul3(A, v):
    """Batched matrix-vector product ``A @ v``: (..., 3, 3) x (..., 3) -> (..., 3)."""
    return (A[..., :, 0] * v[..., 0, None] + A[..., :, 1] * v[..., 1, None]
            + A[..., :, 2] * v[..., 2, None])


def _local_transforms(model: Model, qpos: jax.Array):
    """Pose ``(R_loc, p_loc)`` ((nnode, 3, 3), (nnode, 3)) of every node in the frame of its
    parent node (body offset for a body's first node, then the joint), in node order.

    One vectorised block per joint type over the whole tree; these depend on ``qpos`` and
    the model only. With ``R_o``/``p_o`` the body offset (identity for a body's later
    nodes) and ``r`` the joint anchor in the frame before the joint:
    hinge ``R_o Rod(a, q - q0)``, ``p_o + R_o (r - Rod r)``; slide ``R_o``,
    ``p_o + R_o a (q - q0)``; ball ``R_o R(quat)``, ``p_o + R_o (r - R(quat) r)``; weld the
    offset. A free joint's pose is its ``qpos`` in the world (offset and parent unused)."""
    topo = model.topo
    dtype = model.body_pos.dtype
    ntype = np.array([topo.joint_type[j] if j >= 0 else JointType.WELD for j in topo.node_joint])
    Rs, ps, order = [], [], []
    for jtype in JointType:
        nodes = np.flatnonzero(ntype == jtype)
        if not len(nodes):
            continue
        order.append(nodes)
        if jtype == JointType.FREE:
            qadr = np.array([topo.joint_qadr[topo.node_joint[n]] for n in nodes])
            Rs.append(spatial.quat_to_mat(indexing.take(qpos, qadr[:, None] + np.arange(3, 7))))
            ps.append(indexing.take(qpos, qadr[:, None] + np.arange(3)))
            continue
        body = np.array([topo.node_body[n] for n in nodes])
        first = np.array([topo.node_first[n] for n in nodes])
        R_o = jnp.where(first[:, None, None], spatial.quat_to_mat(model.body_quat[body]),
                        jnp.eye(3, dtype=dtype))
        p_o = jnp.where(first[:, None], model.body_pos[body], 0.0)
        if jtype == JointType.WELD:
            Rs.append(R_o)
            ps.append(p_o)
            continue
        joint = np.array([topo.node_joint[n] for n in nodes])
        qadr = np.array([topo.joint_qadr[j] for j in joint])
        axis, r = model.jnt_axis[joint], model.jnt_pos[joint]
        if jtype == JointType.SLIDE:
            disp = indexing.take(qpos, qadr) - model.qpos0[qadr]
            Rs.append(R_o)
            ps.append(p_o + _mul3(R_o, axis) * disp[:, None])
        elif jtype == JointType.HINGE:
            # Rodrigues I + s K + (1 - c) K^2 with K = [a]x, premultiplied by R_o (model only)
            angle = indexing.take(qpos, qadr) - model.qpos0[qadr]
            s, c1 = jnp.sin(angle), 1 - jnp.cos(angle)
            K = spatial.skew(axis)
            A1 = _mul33(R_o, K)
            A2 = _mul33(A1, K)
            Rs.append(R_o + s[:, None, None] * A1 + c1[:, None, None] * A2)
            # p_o + R_o r - R_o Rod r = p_o - s R_o K r - (1 - c) R_o K^2 r
            ps.append(p_o - s[:, None] * _mul3(A1, r) - c1[:, None] * _mul3(A2, r))
        else:  # BALL
            R = _mul33(R_o, spatial.quat_to_mat(indexing.take(qpos, qadr[:, None] + np.arange(4))))
            Rs.append(R)
            ps.append(p_o + _mul3(R_o, r) - _mul3(R, r))
    inv = np.argsort(np.concatenate(order))
    R_loc = jnp.concatenate([jnp.broadcast_to(R, (len(n), 3, 3)) for R, n in zip(Rs, order)])
    p_loc = jnp.concatenate([jnp.broadcast_to(p, (len(n), 3)) for p, n in zip(ps, order)])
    return indexing.take(R_loc, inv), indexing.take(p_loc, inv)


def _dof_motion(model: Model, node_rot, node_pos) -> jax.Array:
    """Motion vectors (nv, 6) of all dofs, in dof order, from the world poses of the nodes.

    A joint's axis and anchor are fixed in the frame after it as well as before it, so with
    ``R``, ``p`` the pose of dof ``k``'s node, ``w_k`` its angular axis and ``r_k`` its
    anchor in that frame: ``ang = R w_k``, ``o = p + R r_k``, ``lin = o × ang + R l_k +
    t_k`` (``l_k`` a slide axis, ``t_k`` a free joint's world translation direction)."""
    topo = model.topo
    dtype = model.body_pos.dtype
    if not topo.nv:
        return jnp.zeros((0, 6), dtype)
    jt = np.array([topo.joint_type[j] for j in topo.dof_joint])
    sub = np.arange(topo.nv) - np.array([topo.joint_dadr[j] for j in topo.dof_joint])
    joint = np.array(topo.dof_joint)
    eye = np.eye(3)[sub % 3]  # e_j of a ball dof / free dof (translation or rotation)
    free_rot = (jt == JointType.FREE) & (sub >= 3)
    hinge, slide = jt == JointType.HINGE, jt == JointType.SLIDE
    axis, anchor = model.jnt_axis[joint], model.jnt_pos[joint]
    ball = jt == JointType.BALL
    w = jnp.where(hinge[:, None], axis, jnp.asarray((ball | free_rot)[:, None] * eye, dtype))
    r = jnp.where((hinge | ball)[:, None], anchor, 0.0)
    R, p = indexing.take(node_rot, topo.dof_node), indexing.take(node_pos, topo.dof_node)
    ang = _mul3(R, w)
    lin = jnp.cross(p + _mul3(R, r), ang)
    if slide.any():
        lin = lin + _mul3(R, jnp.where(slide[:, None], axis, 0.0))
    free_trans = (jt == JointType.FREE) & (sub < 3)
    if free_trans.any():
        lin = lin + jnp.asarray(free_trans[:, None] * eye, dtype)
    return jnp.concatenate([ang, lin], -1)


def forward_kinematics(model: Model, qpos: jax.Array) -> Kinematics:
    """World poses of all nodes and bodies, body CoMs and dof motion vectors at ``qpos``
    (MuJoCo layout; quaternions are normalised here).

    Local transforms of all nodes first (:func:`_local_transforms`), then one composition
    per tree level with the parents' world poses, ``R = R_parent R_loc``,
    ``p = p_parent + R_parent p_loc``. Levels are depths, so a node's parent is in the
    previous level, and the roots (among them every free joint: MuJoCo allows those only
    on top-level bodies, alone) make up level 0 and keep their local pose."""
    topo = model.topo
    dtype = model.body_pos.dtype
    # The barrier makes XLA compute the local transforms once, in one kernel; without it
    # their sines and quaternion normalisations are recomputed inside every fusion that
    # reads them (on the GPU this made the function 1.5-2x slower).
    R_loc, p_loc = jax.lax.optimization_barrier(_local_transforms(model, qpos))
    Rs, ps = [], []
    for i, level in enumerate(topo.levels):
        R, p = R_loc[level.start:level.end], p_loc[level.start:level.end]
        if i:
            prev = topo.levels[i - 1]
            parent = np.array(topo.node_parent[level.start:level.end]) - prev.start
            Rp, pp = indexing.take(Rs[-1], parent), indexing.take(ps[-1], parent)
            R, p = _mul33(Rp, R), pp + _mul3(Rp, p)
        Rs.append(R)
        ps.append(p)
    node_rot, node_pos = checkpoint_name((jnp.concatenate(Rs), jnp.concatenate(ps)),
                                         KINEMATICS_NAME)
    bn = np.array(topo.body_node[1:])
    body_rot = jnp.concatenate([jnp.eye(3, dtype=dtype)[None], indexing.take(node_rot, bn)])
    body_pos = jnp.concatenate([jnp.zeros((1, 3), dtype), indexing.take(node_pos, bn)])
    body_com = body_pos + _mul3(body_rot, model.body_com)
    return Kinematics(node_rot, node_pos, body_rot, body_pos, body_com,
                      _dof_motion(model, node_rot, node_pos))


def body_quat(kin: Kinematics) -> jax.Array:
    """World orientation of every body as wxyz quaternions (nbody, 4)."""
    return spatial.mat_to_quat(kin.body_rot)


def point_position(kin: Kinematics, body, point_local: jax.Array) -> jax.Array:
    """World position (m) of ``point_local`` (m, in the body frame) on ``body``."""
    return kin.body_pos[body] + jnp.einsum("...ij,...j->...i", kin.body_rot[body], point_local)


def point_jacobian(model: Model, kin: Kinematics, body, point_world: jax.Array) -> jax.Array:
    """Jacobian (..., 6, nv) of the world point ``point_world`` fixed to ``body``:
    rows 0:3 linear velocity (m/s, world), rows 3:6 angular velocity (rad/s, world).

    ``body`` may be an int or an int array (then ``point_world`` has a matching leading
    shape). MuJoCo's ``mj_jac`` returns the same two blocks (``jacp``, ``jacr``)."""
    mask = jnp.asarray(model.topo.body_dof_mask, kin.dof_motion.dtype)[body]  # (..., nv)
    S = kin.dof_motion
    ang = S[:, :3]  # (nv, 3)
    lin = S[:, 3:] - jnp.cross(point_world[..., None, :], ang)  # (..., nv, 3)
    jl = jnp.swapaxes(lin, -1, -2) * mask[..., None, :]
    ja = jnp.swapaxes(jnp.broadcast_to(ang, lin.shape), -1, -2) * mask[..., None, :]
    return jnp.concatenate([jl, ja], -2)


def body_com_jacobians(model: Model, kin: Kinematics) -> jax.Array:
    """Jacobians (nbody, 6, nv) at every body's CoM ([linear; angular], world)."""
    return point_jacobian(model, kin, np.arange(model.topo.nbody), kin.body_com)


def center_of_mass(model: Model, kin: Kinematics) -> jax.Array:
    """Whole-model centre of mass (m, world), MuJoCo's ``subtree_com[0]``."""
    m = model.body_mass
    return jnp.einsum("b,bi->i", m, kin.body_com) / jnp.sum(m)


def body_velocities(model: Model, kin: Kinematics, qvel: jax.Array) -> jax.Array:
    """Spatial velocity (nbody, 6) of every body, ``[angular; linear at origin]``, world:
    ``A (q̇ ⊙ S)`` with the static body-dof mask ``A`` (the mask is never scaled per
    environment, so neither pass forms an (nbody, nv) array per environment)."""
    A = jnp.asarray(model.topo.body_dof_mask, qvel.dtype)
    return spatial.mm(A, qvel[:, None] * kin.dof_motion)


def point_velocity(body_velocity: jax.Array, point_world: jax.Array) -> jax.Array:
    """Linear velocity (m/s, world) of a world point moving with a body of spatial velocity
    ``body_velocity`` ([w; v_O])."""
    return body_velocity[..., 3:] + jnp.cross(body_velocity[..., :3], point_world)


def point_acceleration(body_velocity: jax.Array, body_acceleration: jax.Array,
                       point_world: jax.Array) -> jax.Array:
    """Classical linear acceleration (m/s², world) of a point fixed to a body, from the
    body's spatial velocity ``[ω; v_O]`` and spatial acceleration ``[α; a_O]``:
    ``a_O + α × p + ω × v_p`` with ``v_p = v_O + ω × p`` (this is ``J q̈ + J̇ q̇``)."""
    w = body_velocity[..., :3]
    v_p = body_velocity[..., 3:] + jnp.cross(w, point_world)
    return (body_acceleration[..., 3:] + jnp.cross(body_acceleration[..., :3], point_world)
            + jnp.cross(w, v_p))
