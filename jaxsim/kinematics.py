"""Forward kinematics, Jacobians, centre of mass.

One pass down the tree, level by level (all nodes of a depth at once, one vectorised
block per joint type), gives every node's world pose and every dof's *motion vector*
``s_k`` in world Plücker coordinates (see :mod:`jaxsim.spatial`). Everything else here and
in :mod:`jaxsim.dynamics` is dense algebra on those vectors with static ancestor masks:
the velocity of body ``b`` is ``Σ_k A[b,k] s_k q̇_k`` and its Jacobian is ``A[b] ⊙ S``.

Motion vectors by joint type (``R_pre``, ``p_pre``: the frame before the joint; ``a``: the
joint axis in world; ``o``: the anchor in world):
hinge ``[a; o × a]``; slide ``[0; a]``; ball (local angular velocity) ``[R e_j; o × R e_j]``;
free: translation ``[0; e_j]`` (world linear velocity), rotation ``[R e_j; p × R e_j]``.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from jaxsim import spatial
from jaxsim.types import JointType, Model


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Kinematics:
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


def _joint_group(model: Model, jtype: int, nodes: np.ndarray, R_pre, p_pre, qpos):
    """Pose after the joints of one type-homogeneous group of nodes, and their dof motion
    vectors (rows ordered as the nodes, each node's dofs consecutive)."""
    topo = model.topo
    dtype = R_pre.dtype
    if jtype == JointType.WELD:
        return R_pre, p_pre, jnp.zeros((0, 6), dtype)
    joints = np.array([topo.node_joint[n] for n in nodes])
    qadr = np.array([topo.joint_qadr[j] for j in joints])
    if jtype == JointType.FREE:
        pos = qpos[qadr[:, None] + np.arange(3)]
        R = spatial.quat_to_mat(qpos[qadr[:, None] + np.arange(3, 7)])
        eye = jnp.broadcast_to(jnp.eye(3, dtype=dtype), R.shape)
        trans = jnp.concatenate([jnp.zeros_like(eye), eye], -1)  # rows [0; e_j]
        axes = jnp.swapaxes(R, -1, -2)  # rows R e_j
        rot = jnp.concatenate([axes, jnp.cross(pos[:, None, :], axes)], -1)
        motion = jnp.concatenate([trans, rot], 1).reshape(-1, 6)
        return R, pos, motion
    anchor = p_pre + jnp.einsum("nij,nj->ni", R_pre, model.jnt_pos[joints])
    axis = jnp.einsum("nij,nj->ni", R_pre, model.jnt_axis[joints])
    if jtype == JointType.SLIDE:
        disp = qpos[qadr] - model.qpos0[qadr]
        motion = jnp.concatenate([jnp.zeros_like(axis), axis], -1)
        return R_pre, p_pre + axis * disp[:, None], motion
    if jtype == JointType.HINGE:
        angle = qpos[qadr] - model.qpos0[qadr]
        R = R_pre @ spatial.axis_angle_to_mat(model.jnt_axis[joints], angle)
        motion = jnp.concatenate([axis, jnp.cross(anchor, axis)], -1)
    else:  # BALL
        R = R_pre @ spatial.quat_to_mat(qpos[qadr[:, None] + np.arange(4)])
        axes = jnp.swapaxes(R, -1, -2)
        motion = jnp.concatenate([axes, jnp.cross(anchor[:, None, :], axes)], -1).reshape(-1, 6)
    pos = anchor - jnp.einsum("nij,nj->ni", R, model.jnt_pos[joints])
    return R, pos, motion


def forward_kinematics(model: Model, qpos: jax.Array) -> Kinematics:
    """World poses of all nodes and bodies, body CoMs and dof motion vectors at ``qpos``
    (MuJoCo layout; quaternions are normalised here)."""
    topo = model.topo
    dtype = model.body_pos.dtype
    nn = topo.nnode
    node_rot = jnp.zeros((nn, 3, 3), dtype)
    node_pos = jnp.zeros((nn, 3), dtype)
    parts, part_dofs = [], []
    body_rot_off = spatial.quat_to_mat(model.body_quat)
    for level in topo.levels:
        nodes = np.arange(level.start, level.end)
        parent = np.array([topo.node_parent[n] for n in nodes])
        body = np.array([topo.node_body[n] for n in nodes])
        first = np.array([topo.node_first[n] for n in nodes])
        has_parent = (parent >= 0)[:, None, None]
        Rp = jnp.where(has_parent, node_rot[np.maximum(parent, 0)], jnp.eye(3, dtype=dtype))
        pp = jnp.where(has_parent[:, :, 0], node_pos[np.maximum(parent, 0)], 0.0)
        off_R = jnp.where(first[:, None, None], body_rot_off[body], jnp.eye(3, dtype=dtype))
        off_p = jnp.where(first[:, None], model.body_pos[body], 0.0)
        R_pre = Rp @ off_R
        p_pre = pp + jnp.einsum("nij,nj->ni", Rp, off_p)
        Rs, ps = [], []
        for jtype, gs, ge in level.groups:
            sl = slice(gs - level.start, ge - level.start)
            R, p, motion = _joint_group(model, jtype, nodes[sl], R_pre[sl], p_pre[sl], qpos)
            Rs.append(R)
            ps.append(p)
            parts.append(motion)
            for n in nodes[sl]:
                j = topo.node_joint[n]
                if j >= 0:
                    d0 = topo.joint_dadr[j]
                    part_dofs.extend(range(d0, d0 + JointType(topo.joint_type[j]).nv))
        node_rot = node_rot.at[level.start:level.end].set(jnp.concatenate(Rs))
        node_pos = node_pos.at[level.start:level.end].set(jnp.concatenate(ps))
    if topo.nv:
        order = np.argsort(np.array(part_dofs))
        dof_motion = jnp.concatenate(parts)[order]
    else:
        dof_motion = jnp.zeros((0, 6), dtype)
    bn = np.array(topo.body_node[1:])
    body_rot = jnp.concatenate([jnp.eye(3, dtype=dtype)[None], node_rot[bn]])
    body_pos = jnp.concatenate([jnp.zeros((1, 3), dtype), node_pos[bn]])
    body_com = body_pos + jnp.einsum("bij,bj->bi", body_rot, model.body_com)
    return Kinematics(node_rot, node_pos, body_rot, body_pos, body_com, dof_motion)


def body_quat(kin: Kinematics) -> jax.Array:
    """World orientation of every body as wxyz quaternions (nbody, 4)."""
    return spatial.mat_to_quat(kin.body_rot)


def site_poses(model: Model, kin: Kinematics):
    """World position (nsite, 3) and rotation (nsite, 3, 3) of every site."""
    b = np.array(model.topo.site_body, dtype=int)
    R = kin.body_rot[b]
    pos = kin.body_pos[b] + jnp.einsum("sij,sj->si", R, model.site_pos)
    return pos, R @ spatial.quat_to_mat(model.site_quat)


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


def com_jacobian(model: Model, kin: Kinematics) -> jax.Array:
    """Jacobian (3, nv) of the whole-model CoM: ``Σ m_b J_b / M`` (eq. 36 summed)."""
    J = body_com_jacobians(model, kin)[:, :3]
    return jnp.einsum("b,bij->ij", model.body_mass, J) / jnp.sum(model.body_mass)


def body_velocities(model: Model, kin: Kinematics, qvel: jax.Array) -> jax.Array:
    """Spatial velocity (nbody, 6) of every body, ``[angular; linear at origin]``, world."""
    A = jnp.asarray(model.topo.body_dof_mask, qvel.dtype)
    return (A * qvel) @ kin.dof_motion


def point_velocity(body_velocity: jax.Array, point_world: jax.Array) -> jax.Array:
    """Linear velocity (m/s, world) of a world point moving with a body of spatial velocity
    ``body_velocity`` ([w; v_O])."""
    return body_velocity[..., 3:] + jnp.cross(body_velocity[..., :3], point_world)
