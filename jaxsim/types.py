"""The Model pytree: static topology plus array parameters.

Everything jit must specialise on (tree structure, joint types, name tables) lives in
:class:`Topology`, a frozen, hashable dataclass stored as pytree *metadata*. Every number
(masses, inertias, offsets, axes, armature, damping, springs, limits, gravity, actuator
gains) is an array *leaf* of :class:`Model`, so ``jax.grad`` and ``jax.vmap`` reach it and a
new value never recompiles.

Kinematic tree representation. MuJoCo bodies may carry several joints; jaxsim splits each
body into a chain of *nodes*, one per joint (a jointless body gets one ``WELD`` node). The
first node of a body carries the body's offset from its parent (``body_pos``/``body_quat``);
the last node's frame is the body frame and carries the body's inertia. Nodes are numbered
level by level (depth in the node tree; inside a level by joint type), so that forward
kinematics composes one level at a time after computing every joint's local transform in
one block per joint type.

Indexing follows MuJoCo: body 0 is the world, ``qpos``/``qvel`` are in MuJoCo's layout.
"""

from __future__ import annotations

import dataclasses
import enum
import functools

import jax
import numpy as np
from jaxsim.errors import UnknownNameError


class JointType(enum.IntEnum):
    """Joint types; values match ``mujoco.mjtJoint`` (WELD = a jointless body)."""

    FREE = 0
    BALL = 1
    SLIDE = 2
    HINGE = 3
    WELD = -1

    @property
    def nq(self) -> int:
        return {0: 7, 1: 4, 2: 1, 3: 1, -1: 0}[int(self)]

    @property
    def nv(self) -> int:
        return {0: 6, 1: 3, 2: 1, 3: 1, -1: 0}[int(self)]


@dataclasses.dataclass(frozen=True)
class Level:
    """Nodes ``start:end`` share a depth in the node tree."""

    start: int
    end: int


@dataclasses.dataclass(frozen=True)
class Topology:
    """Static, hashable description of the kinematic tree (see module docstring)."""

    nq: int
    nv: int
    nbody: int
    body_names: tuple[str, ...]
    body_parent: tuple[int, ...]
    body_node: tuple[int, ...]  # node whose frame is the body frame (-1 for the world)
    joint_names: tuple[str, ...]
    joint_type: tuple[int, ...]
    joint_body: tuple[int, ...]
    joint_qadr: tuple[int, ...]
    joint_dadr: tuple[int, ...]
    joint_limited: tuple[bool, ...]
    node_parent: tuple[int, ...]  # -1: the world
    node_body: tuple[int, ...]
    node_joint: tuple[int, ...]  # -1: WELD node
    node_first: tuple[bool, ...]  # first node of its body: carries the body offset
    levels: tuple[Level, ...]
    dof_node: tuple[int, ...]
    dof_joint: tuple[int, ...]
    site_names: tuple[str, ...]
    site_body: tuple[int, ...]
    actuator_names: tuple[str, ...]
    actuator_joint: tuple[int, ...]

    @property
    def nnode(self) -> int:
        return len(self.node_parent)

    @property
    def njnt(self) -> int:
        return len(self.joint_type)

    @property
    def nsite(self) -> int:
        return len(self.site_body)

    @property
    def nu(self) -> int:
        return len(self.actuator_joint)

    @property
    def floating_base(self) -> bool:
        """True when joint 0 is a free joint on body 1 (dofs 0:6 are the base's)."""
        return self.njnt > 0 and self.joint_type[0] == JointType.FREE and self.joint_body[0] == 1

    def body_id(self, name: str) -> int:
        """Index of the body called ``name`` (KeyError naming the known bodies otherwise)."""
        try:
            return self.body_names.index(name)
        except ValueError:
            raise UnknownNameError(f"no body named {name!r}; bodies: {', '.join(self.body_names)}")

    def joint_id(self, name: str) -> int:
        try:
            return self.joint_names.index(name)
        except ValueError:
            raise UnknownNameError(f"no joint named {name!r}; joints: {', '.join(self.joint_names)}")

    def site_id(self, name: str) -> int:
        try:
            return self.site_names.index(name)
        except ValueError:
            raise UnknownNameError(f"no site named {name!r}; sites: {', '.join(self.site_names)}")

    # ---- static masks (numpy, cached per topology) -------------------------------------
    @functools.cached_property
    def node_ancestors(self) -> np.ndarray:
        """(nnode, nnode) bool: ``[n, a]`` true when node ``a`` is ``n`` or an ancestor of it."""
        anc = np.zeros((self.nnode, self.nnode), dtype=bool)
        for n in range(self.nnode):
            a = n
            while a >= 0:
                anc[n, a] = True
                a = self.node_parent[a]
        return anc

    @functools.cached_property
    def body_dof_mask(self) -> np.ndarray:
        """(nbody, nv) float: 1 where dof ``k`` moves body ``b`` (k on the path root -> b)."""
        mask = np.zeros((self.nbody, self.nv))
        dof_node = np.asarray(self.dof_node, dtype=int)
        for b in range(1, self.nbody):
            mask[b] = self.node_ancestors[self.body_node[b], dof_node]
        return mask

    @functools.cached_property
    def node_dof_mask(self) -> np.ndarray:
        """(nnode, nv) float: 1 where dof ``k`` moves node ``n``."""
        dof_node = np.asarray(self.dof_node, dtype=int)
        return self.node_ancestors[:, dof_node].astype(float) if self.nv else np.zeros(
            (self.nnode, 0))

    @functools.cached_property
    def dof_ancestor_mask(self) -> np.ndarray:
        """(nv, nv) bool: ``[k, l]`` true when dof ``k``'s node is ``l``'s node or an ancestor."""
        dof_node = np.asarray(self.dof_node, dtype=int)
        return self.node_ancestors[dof_node][:, dof_node].T

    @functools.cached_property
    def dof_pre_velocity_mask(self) -> np.ndarray:
        """(nv, nv) float: ``[k, l]`` = 1 when dof ``l`` contributes to the velocity of the
        frame *before* dof ``k``'s joint (strict ancestors; for a free joint's rotational
        dofs also its own translational dofs). Used for the ``Ṡ q̇`` bias term."""
        pre = np.zeros((self.nv, self.nv))
        for k in range(self.nv):
            n = self.dof_node[k]
            parent = self.node_parent[n]
            for l in range(self.nv):
                if parent >= 0 and self.node_ancestors[parent, self.dof_node[l]]:
                    pre[k, l] = 1.0
            j = self.dof_joint[k]
            if self.joint_type[j] == JointType.FREE and k - self.joint_dadr[j] >= 3:
                d0 = self.joint_dadr[j]
                pre[k, d0:d0 + 3] = 1.0
        return pre

    @functools.cached_property
    def subtree_roots(self) -> tuple[int, ...]:
        """Children of the floating base body (body 1): the roots of the limbs."""
        return tuple(b for b in range(2, self.nbody) if self.body_parent[b] == 1)

    def limb_dofs(self) -> tuple[tuple[str, tuple[int, ...]], ...]:
        """Dofs of each limb (subtree hanging off the base body), named by its first body.

        A limb is the subtree rooted at a child of body 1; eq. (1) of the paper orders
        ``x_L`` as these groups (in MuJoCo's dof order each group is contiguous here)."""
        mask = self.body_dof_mask
        limbs = []
        for root in self.subtree_roots:
            bodies = [b for b in range(self.nbody) if self.is_in_subtree(b, root)]
            dofs = sorted({int(k) for b in bodies for k in np.flatnonzero(mask[b])} -
                          set(range(6 if self.floating_base else 0)))
            if dofs:
                limbs.append((self.body_names[root], tuple(dofs)))
        return tuple(limbs)

    def is_in_subtree(self, b: int, root: int) -> bool:
        """Whether body ``b`` is ``root`` or one of its descendants."""
        while b > 0:
            if b == root:
                return True
            b = self.body_parent[b]
        return False

    def dof_qpos_index(self, d: int) -> int:
        """Index in ``qpos`` of the coordinate that velocity dof ``d`` moves (a hinge or
        slide joint's only one; for a free or ball joint, the position / quaternion slot
        at the same offset from the joint's first address)."""
        j = self.dof_joint[d]
        return int(self.joint_qadr[j] + (d - self.joint_dadr[j]))


def pytree_dataclass(cls=None, *, meta=()):
    """Frozen dataclass registered as a pytree; fields named in ``meta`` are static."""

    def wrap(c):
        c = dataclasses.dataclass(frozen=True)(c)
        names = [f.name for f in dataclasses.fields(c)]
        c = jax.tree_util.register_dataclass(
            c, data_fields=[n for n in names if n not in meta], meta_fields=list(meta))
        c.replace = lambda self, **kw: dataclasses.replace(self, **kw)
        return c

    return wrap if cls is None else wrap(cls)


_LEAVES = (
    "gravity", "timestep",
    "body_pos", "body_quat", "body_mass", "body_com", "body_inertia",
    "jnt_pos", "jnt_axis", "jnt_stiffness", "jnt_range",
    "qpos0", "qpos_spring",
    "dof_armature", "dof_damping", "dof_frictionloss",
    "site_pos", "site_quat",
    "actuator_gear", "actuator_force_range",
)


@functools.partial(jax.tree_util.register_dataclass, data_fields=list(_LEAVES),
                   meta_fields=["topo"])
@dataclasses.dataclass(frozen=True)
class Model:
    """Robot (or scene) model: :class:`Topology` plus array parameters (SI units).

    Frames: ``body_pos``/``body_quat`` place each body frame in its parent's frame;
    ``body_com`` and ``body_inertia`` (full 3x3 tensor about the CoM) are in the body frame;
    ``jnt_pos`` (anchor) and ``jnt_axis`` are in the frame before the joint (the body frame
    for the body's first joint). ``qpos0`` is the reference configuration of hinges and
    slides (MuJoCo rotates by ``q - qpos0``) and ``qpos_spring`` the spring rest position.
    ``actuator_gear`` maps actuator force to joint torque (torque = gear · force);
    ``actuator_force_range`` (nu, 2) bounds the actuator force before the gear (N m or N,
    ``±inf`` when unlimited). Motor commands ``ctrl`` are actuator forces (unit gain).
    """

    topo: Topology
    gravity: jax.Array  # (3,) m/s^2, world
    timestep: jax.Array  # () s, the model file's default step
    body_pos: jax.Array  # (nbody, 3) m
    body_quat: jax.Array  # (nbody, 4) wxyz
    body_mass: jax.Array  # (nbody,) kg
    body_com: jax.Array  # (nbody, 3) m, body frame
    body_inertia: jax.Array  # (nbody, 3, 3) kg m^2, about the CoM, body axes
    jnt_pos: jax.Array  # (njnt, 3) m
    jnt_axis: jax.Array  # (njnt, 3) unit
    jnt_stiffness: jax.Array  # (njnt,) N m/rad or N/m
    jnt_range: jax.Array  # (njnt, 2) rad or m
    qpos0: jax.Array  # (nq,)
    qpos_spring: jax.Array  # (nq,)
    dof_armature: jax.Array  # (nv,) kg m^2 (reflected rotor inertia)
    dof_damping: jax.Array  # (nv,) N m s/rad
    dof_frictionloss: jax.Array  # (nv,) N m (Coulomb joint friction)
    site_pos: jax.Array  # (nsite, 3) m, body frame
    site_quat: jax.Array  # (nsite, 4) wxyz, body frame
    actuator_gear: jax.Array  # (nu,)
    actuator_force_range: jax.Array  # (nu, 2)

    def replace(self, **changes) -> Model:
        """A copy with some leaves replaced (e.g. ``model.replace(body_mass=...)``)."""
        return dataclasses.replace(self, **changes)

    def astype(self, dtype) -> Model:
        """A copy with every floating leaf cast to ``dtype`` (float32 or float64)."""
        import jax.numpy as jnp

        return jax.tree_util.tree_map(lambda x: jnp.asarray(x, dtype=dtype), self)

    @property
    def total_mass(self):
        return self.body_mass.sum()
