"""The simulator's shared types: the model, the scene, the state and what a step reports.

Every type here is plain data (:class:`jaxsim.pytree.PyTreeNode`, fields documented under
"Attributes:"); the physics that reads them lives in the stage modules
(:mod:`jaxsim.kinematics`, :mod:`jaxsim.dynamics`, :mod:`jaxsim.contact`,
:mod:`jaxsim.terrain`, :mod:`jaxsim.actuator`, :mod:`jaxsim.integrate`), which import this
module and nothing here imports them.

The model: static topology plus array parameters.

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
from collections.abc import Sequence

import jax
import jax.numpy as jnp
import numpy as np

from jaxsim.errors import InputError, UnknownNameError
from jaxsim.pytree import PyTreeNode, static_field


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


class ActuatorDynamics(enum.IntEnum):
    """Activation dynamics of an actuator; values match ``mujoco.mjtDyn``
    (:mod:`jaxsim.actuator`): ``NONE`` is stateless (the force reads ``ctrl``), the others
    carry one activation ``act`` whose rate is ``ctrl`` (``INTEGRATOR``) or
    ``(ctrl − act) / τ`` (``FILTER``: integrated like the positions; ``FILTEREXACT``:
    integrated exactly over the step for constant ``ctrl``)."""

    NONE = 0
    INTEGRATOR = 1
    FILTER = 2
    FILTEREXACT = 3


class EqualityType(enum.IntEnum):
    """Loop-closing equality types; values match ``mujoco.mjtEq``."""

    CONNECT = 0
    WELD = 1
    TENDON = 3

    @property
    def nrows(self) -> int:
        return {0: 3, 1: 6, 3: 1}[int(self)]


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
    actuator_joint: tuple[int, ...]  # -1: the actuator drives a tendon
    actuator_tendon: tuple[int, ...]  # -1: the actuator drives a joint
    tendon_names: tuple[str, ...]
    tendon_joint: tuple[tuple[int, ...], ...]  # per fixed tendon, the joints of its terms
    tendon_limited: tuple[bool, ...]
    # joint couplings (:mod:`jaxsim.coupling`), each follower after its leader's own coupling
    coupling_names: tuple[str, ...] = ()
    coupling_follower: tuple[int, ...] = ()  # joint whose coordinate is determined
    coupling_leader: tuple[int, ...] = ()  # joint it follows (-1: held at a constant)
    # actuator dynamics (:mod:`jaxsim.actuator`): ActuatorDynamics value per actuator, and
    # MuJoCo's ``actearly`` (the force reads the activation at the end of the step)
    actuator_dyntype: tuple[int, ...] = ()
    actuator_actearly: tuple[bool, ...] = ()
    actuator_biased: tuple[bool, ...] = ()  # MuJoCo biastype affine (else none)
    # what each actuator is as the file declares it: "motor", "position", "velocity",
    # "intvelocity" or "general" (:func:`jaxsim.model.actuator_kind`); names kp/kv params
    actuator_kind: tuple[str, ...] = ()
    # loop-closing equalities (:mod:`jaxsim.equality`), in the model file's order
    equality_names: tuple[str, ...] = ()
    equality_type: tuple[int, ...] = ()  # EqualityType: CONNECT, WELD or TENDON
    equality_obj1: tuple[int, ...] = ()  # body (a site's body) or tendon
    equality_obj2: tuple[int, ...] = ()  # body (0: the world) or tendon (-1: none)
    equality_site1: tuple[int, ...] = ()  # site on obj1 (-1: the equality names bodies)
    equality_site2: tuple[int, ...] = ()  # site on obj2 (-1: the equality names bodies)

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
    def na(self) -> int:
        """Number of activations (one per actuator with activation dynamics)."""
        return sum(1 for d in self.actuator_dyntype if d != ActuatorDynamics.NONE)

    @property
    def actuator_actadr(self) -> tuple[int, ...]:
        """Per actuator, the index of its activation in ``State.act`` (-1: stateless)."""
        out, k = [], 0
        for d in self.actuator_dyntype:
            out.append(k if d != ActuatorDynamics.NONE else -1)
            k += d != ActuatorDynamics.NONE
        return tuple(out)

    @property
    def ncoupling(self) -> int:
        return len(self.coupling_follower)

    @property
    def ntendon(self) -> int:
        return len(self.tendon_joint)

    @property
    def nequality(self) -> int:
        """Number of loop-closing equalities (connect, weld, tendon)."""
        return len(self.equality_type)

    @property
    def equality_nrows(self) -> tuple[int, ...]:
        """Constraint rows of each loop-closing equality: 3 (connect), 6 (weld), 1 (tendon)."""
        return tuple(EqualityType(t).nrows for t in self.equality_type)

    def actuator_drives_tendon(self, a: int) -> bool:
        """Whether actuator ``a`` acts through a tendon (else it drives ``actuator_joint[a]``)."""
        return self.actuator_tendon[a] >= 0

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


class Model(PyTreeNode):
    """Robot (or scene) model: :class:`Topology` plus array parameters (SI units).

    Frames: ``body_pos``/``body_quat`` place each body frame in its parent's frame;
    ``body_com`` and ``body_inertia`` (full 3x3 tensor about the CoM) are in the body frame;
    ``jnt_pos`` (anchor) and ``jnt_axis`` are in the frame before the joint (the body frame
    for the body's first joint). ``qpos0`` is the reference configuration of hinges and
    slides (MuJoCo rotates by ``q - qpos0``) and ``qpos_spring`` the spring rest position.
    ``actuator_gear`` maps actuator force to joint torque (torque = gear · force) and
    joint coordinate to actuator length (L = gear · q, or gear · tendon length).
    MuJoCo's actuator law (:func:`jaxsim.actuator.actuator_forces`): force =
    ``actuator_gain`` · (ctrl, or the activation) + ``actuator_bias`` · (1, L, L̇), ctrl
    clamped to ``actuator_ctrlrange``, the force to ``actuator_forcerange``, activations to
    ``actuator_actrange`` (all (nu, 2), ``±inf`` where the file sets no limit), the
    generalized actuator force of each joint to ``jnt_actfrcrange`` (njnt, 2);
    ``actuator_timeconst`` (nu,) s is a filter's time constant. ``actuator_force_range``
    (nu, 2) is the bound of the actuator force before the gear that the file's ranges
    imply (N m or N, ``±inf`` when unlimited): ``forcerange``, intersected with
    ``gain × ctrlrange`` for a motor (stateless, no bias: force = gain · ctrl); it is the
    default motor saturation :attr:`ActuatorParams.torque_limit`.
    ``coupling_polycoef`` (ncoupling, 5) holds each joint coupling's polynomial
    ``q_f − q0_f = Σ_k c_k (q_l − q0_l)^k`` (:mod:`jaxsim.coupling`; rad or m).
    An actuator on a tendon (``Topology.actuator_tendon``) pulls with ``gear · force``
    along it. Fixed tendons (:mod:`jaxsim.tendon`): ``tendon_coef`` holds each tendon's
    joint coefficients, tendon after tendon in ``Topology.tendon_joint`` order (length
    ``L = Σ coef q``, "m"); ``tendon_stiffness`` (N/m) pulls outside the dead band
    ``tendon_lengthspring`` (ntendon, 2) m, ``tendon_damping`` (N s/m) damps ``L̇``
    everywhere; ``tendon_range`` (ntendon, 2) m bounds the length of a limited tendon.
    ``equality_data`` (nequality, 11) holds each loop-closing equality's numbers as
    MuJoCo's ``eq_data`` (anchors m, relative pose, torque scale; a tendon equality's
    polynomial; :mod:`jaxsim.equality`).
    """

    topo: Topology = static_field()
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
    coupling_polycoef: jax.Array  # (ncoupling, 5)
    tendon_coef: jax.Array  # (nterm,) m/rad or m/m, the terms of every tendon in turn
    tendon_stiffness: jax.Array  # (ntendon,) N/m
    tendon_damping: jax.Array  # (ntendon,) N s/m
    tendon_lengthspring: jax.Array  # (ntendon, 2) m, the spring's dead band [lo, hi]
    tendon_range: jax.Array  # (ntendon, 2) m, limits of a limited tendon
    actuator_gain: jax.Array  # (nu,) N m (N) per unit ctrl or activation (gainprm[0])
    actuator_bias: jax.Array  # (nu, 3) biasprm[0:3]: N m, N m per unit L, per unit L̇
    actuator_timeconst: jax.Array  # (nu,) s, filter time constant (dynprm[0])
    actuator_ctrlrange: jax.Array  # (nu, 2) units of ctrl, ±inf unlimited
    actuator_forcerange: jax.Array  # (nu, 2) N m or N, ±inf unlimited
    actuator_actrange: jax.Array  # (nu, 2) units of act, ±inf unlimited (stateless: unused)
    jnt_actfrcrange: jax.Array  # (njnt, 2) N m or N, bound of the joint's actuator force
    equality_data: jax.Array  # (nequality, 11) MuJoCo's eq_data (jaxsim.equality)

    def astype(self, dtype) -> Model:
        """A copy with every floating leaf cast to ``dtype`` (float32 or float64)."""
        return jax.tree_util.tree_map(lambda x: jnp.asarray(x, dtype=dtype), self)

    @property
    def total_mass(self):
        return self.body_mass.sum()


# --------------------------------------------------------------------------------------
# Contact (the laws are :mod:`jaxsim.contact`)
# --------------------------------------------------------------------------------------


class ContactPoints(PyTreeNode):
    """P contact points fixed to bodies.

    Attributes:
      pos: (P, 3) m, each point's centre in the body frame of ``body[i]``.
      radius: (P,) m; 0 for a corner point, r for a sphere centred at ``pos`` (a sphere geom,
        a capsule's axis spheres, a cylinder's or an ellipsoid's inscribed spheres).
      body: (static) body index of each point.
      names: (static) one name per point.
      fall: (static) indices of the points that stand for the fall-check sites
        ``fall_sites`` (a fallen robot lands on them; their contact means a fall).
      fall_sites: (static) the site names of ``fall``.
    """

    pos: jax.Array
    radius: jax.Array
    body: tuple[int, ...] = static_field(default=())
    names: tuple[str, ...] = static_field(default=())
    fall: tuple[int, ...] = static_field(default=())
    fall_sites: tuple[str, ...] = static_field(default=())

    @property
    def num(self) -> int:
        """Number of points P."""
        return len(self.body)

    def indices(self, prefix: str) -> tuple[int, ...]:
        """Indices of the points whose name starts with ``prefix`` (e.g. ``"contact_l"``)."""
        return tuple(i for i, n in enumerate(self.names) if n.startswith(prefix))

    def on_bodies(self, bodies: Sequence[int]) -> tuple[int, ...]:
        """Indices of the points on any of ``bodies``."""
        s = {int(b) for b in bodies}
        return tuple(i for i, b in enumerate(self.body) if b in s)

    def mask(self, indices: Sequence[int]) -> np.ndarray:
        """(P,) bool mask of ``indices`` (static numpy)."""
        m = np.zeros(self.num, dtype=bool)
        m[list(indices)] = True
        return m

    def subset(self, indices: Sequence[int]) -> ContactPoints:
        """The points ``indices`` only (fall indices are remapped; dropped ones vanish)."""
        idx = [int(i) for i in indices]
        where = {old: new for new, old in enumerate(idx)}
        keep = [(where[f], s) for f, s in zip(self.fall, self.fall_sites) if f in where]
        return ContactPoints(np.asarray(self.pos)[idx], np.asarray(self.radius)[idx],
                             tuple(self.body[i] for i in idx), tuple(self.names[i] for i in idx),
                             tuple(k[0] for k in keep), tuple(k[1] for k in keep))


class ContactParams(PyTreeNode):
    """Contact impedance and friction; each leaf a scalar or per point (P,) (broadcast), or
    batched under ``vmap``.

    Attributes:
      stiffness: K, N/m, normal and tangential spring.
      damping: D, N s/m.
      mu_static: μs, static friction coefficient (-).
      mu_dynamic: μd, dynamic friction coefficient (-), ≤ μs.
      smoothing: w, m, the smooth law's softplus width of the penetration (keep it well
        below the static penetration m g / (n K)).
      slip_smoothing: ε (-), the smooth law's stick/slip blend width as a fraction of the
        friction limit μs F_n + K w.
      mode: (static) ``"hard"`` or ``"smooth"``.
    """

    stiffness: jax.Array
    damping: jax.Array
    mu_static: jax.Array
    mu_dynamic: jax.Array
    smoothing: jax.Array
    slip_smoothing: jax.Array
    mode: str = static_field(default="hard")


class ContactState(PyTreeNode):
    """Per-point contact memory carried between steps (updated once per physics step,
    never integrated).

    Attributes:
      anchor: (P, 3) m, the tangential spring's anchor in the frame of the surface the point
        touches (world for static terrain, the box body's frame for a box on a body).
      active: (P,) bool, in contact at the last step.
      surface: (P,) int32, the terrain element touched (-1: none).
      material: (P, 3) m, the material point of the point's body (body frame) that was at
        the contact location (``pos`` for corner points).
    """

    anchor: jax.Array
    active: jax.Array
    surface: jax.Array
    material: jax.Array


class ContactOutput(PyTreeNode):
    """Per-point results of one contact evaluation (world frame).

    Attributes:
      force: (P, 3) N, on the point's body (the surface gets the opposite).
      position: (P, 3) m, contact location p = centre − r n.
      depth: (P,) m, penetration (> 0 in contact).
      active: (P,) bool, depth > 0.
      normal: (P, 3) outward unit surface normal.
      normal_gain: (P,) ∂F_n/∂(K δ + D δ̇): 1 in contact, 0 where F_n is clamped.
      stick_gain: (P,) share of the tangential spring-damper acting (1 stick, 0 slip).
      surface_body: (P,) int32, body whose surface the point touches (-1: world).
    """

    force: jax.Array
    position: jax.Array
    depth: jax.Array
    active: jax.Array
    normal: jax.Array
    normal_gain: jax.Array
    stick_gain: jax.Array
    surface_body: jax.Array


# --------------------------------------------------------------------------------------
# Terrain (queries are :mod:`jaxsim.terrain`)
# --------------------------------------------------------------------------------------


class Terrain(PyTreeNode):
    """Planes, boxes and an optional heightfield (SI units; world frame, z up, unless a box
    is on a body). See :mod:`jaxsim.terrain` for the surfaces' rules.

    Attributes:
      normal: (NP, 3) unit outward plane normals, world.
      offset: (NP,) m, ``n·x = offset`` on each plane; the solid is ``n·x < offset``.
      box_center: (NB, 3) m, in the frame of ``box_body``.
      box_quat: (NB, 4) wxyz, in the frame of ``box_body``.
      box_half: (NB, 3) m, half-sizes along the box axes (all zero: an absent box).
      hf_origin: (2,) m, world xy of heightfield node [0, 0] ((0,) when absent).
      hf_cell: (2,) m, node spacing (dx, dy) ((0,) when absent).
      hf_heights: (H, W) m, world z of the nodes, rows along y ((0, 0) when absent).
      box_body: (static) body index of each box, -1 for the world.
      has_hfield: (static) whether the heightfield is present.
    """

    normal: jax.Array
    offset: jax.Array
    box_center: jax.Array
    box_quat: jax.Array
    box_half: jax.Array
    hf_origin: jax.Array
    hf_cell: jax.Array
    hf_heights: jax.Array
    box_body: tuple[int, ...] = static_field(default=())
    has_hfield: bool = static_field(default=False)

    @property
    def num_planes(self) -> int:
        """Number of planes NP."""
        return self.normal.shape[-2]

    @property
    def num_boxes(self) -> int:
        """Number of boxes NB."""
        return len(self.box_body)

    @property
    def num_elements(self) -> int:
        """Planes, then boxes, then the heightfield (the ``element`` index of queries)."""
        return self.num_planes + self.num_boxes + int(self.has_hfield)

    @property
    def has_body_boxes(self) -> bool:
        """Whether any box is fixed to a body (a moving obstacle)."""
        return any(b >= 0 for b in self.box_body)

    def astype(self, dtype) -> Terrain:
        """A copy with every leaf cast to ``dtype``."""
        return jax.tree_util.tree_map(lambda x: jnp.asarray(x, dtype), self)

    def describe(self) -> str:
        """One line: counts of each element kind (for ``jaxsim info``)."""
        nw = sum(b < 0 for b in self.box_body)
        parts = [f"{self.num_planes} plane(s)", f"{nw} box(es)"]
        if self.has_body_boxes:
            parts.append(f"{self.num_boxes - nw} box(es) on bodies "
                         f"{sorted({b for b in self.box_body if b >= 0})}")
        if self.has_hfield:
            h, w = np.shape(self.hf_heights)[-2:]
            parts.append(f"heightfield {h}x{w}")
        return ", ".join(parts)


class SurfaceHit(PyTreeNode):
    """The surface under P world points (one surface per point: the deepest).

    Attributes:
      depth: (P,) m, > 0 inside the solid (penetration), < 0 outside (clearance).
      normal: (P, 3) outward unit normal of the chosen surface, world.
      body: (P,) int32, body the surface belongs to (-1: world, static terrain).
      element: (P,) int32, element index: planes, then boxes, then the heightfield.
    """

    depth: jax.Array
    normal: jax.Array
    body: jax.Array
    element: jax.Array


# --------------------------------------------------------------------------------------
# Actuation (the laws are :mod:`jaxsim.actuator`)
# --------------------------------------------------------------------------------------

ACTUATOR_FIELDS = (
    "coulomb", "viscous", "friction_width", "torque_limit",
    "limit_stiffness", "limit_damping", "tendon_limit_stiffness", "tendon_limit_damping",
    "dist_const", "dist_amp", "dist_freq", "dist_phase",
)
"""The fields of :class:`ActuatorParams`, in order (the names a parameter file may set)."""


class ActuatorParams(PyTreeNode):
    """Motor, friction, limit and disturbance parameters (array leaves, SI units).

    Attributes:
      coulomb: (nv,) Coulomb friction magnitude per dof, N m (N for slides), ≥ 0; the free
        joint's dofs may carry friction too (acting on the base, MuJoCo's qvel layout).
      viscous: (nv,) extra viscous friction, N m s/rad, ≥ 0, on top of
        ``Model.dof_damping``.
      friction_width: (nv,) velocity scale of the smooth Coulomb law ``tanh(q̇ / width)``,
        rad/s or m/s; 0 selects the hard law ``sign(q̇)`` (a leaf: both laws share one
        compilation).
      torque_limit: (nu, 2) ``[lo, hi]`` saturation of the motor: bounds of each actuator's
        force (actuator side, before the gear, N m or N; ±inf for none), applied after
        MuJoCo's actuator law and its ``forcerange``. For a unit-gain motor this is a bound
        on ``ctrl``.
      limit_stiffness: (njnt,) joint-limit spring, N m/rad or N/m, ≥ 0 (limited hinge and
        slide joints only).
      limit_damping: (njnt,) joint-limit damper, N m s/rad or N s/m, ≥ 0.
      tendon_limit_stiffness: (ntendon,) tendon-limit spring, N/m, ≥ 0 (limited fixed
        tendons only).
      tendon_limit_damping: (ntendon,) tendon-limit damper, N s/m, ≥ 0.
      dist_const: (nv,) constant disturbance torque τ_dis, N m (enters with a minus sign).
      dist_amp: (nv,) amplitude of the sinusoidal part of τ_dis, N m.
      dist_freq: (nv,) its frequency, Hz.
      dist_phase: (nv,) its phase, rad.
    """

    coulomb: jax.Array
    viscous: jax.Array
    friction_width: jax.Array
    torque_limit: jax.Array
    limit_stiffness: jax.Array
    limit_damping: jax.Array
    tendon_limit_stiffness: jax.Array
    tendon_limit_damping: jax.Array
    dist_const: jax.Array
    dist_amp: jax.Array
    dist_freq: jax.Array
    dist_phase: jax.Array

    def replace(self, **changes) -> ActuatorParams:
        """A copy with some leaves replaced; a scalar or smaller array is broadcast to the
        leaf's shape (``InputError`` where it does not broadcast, ``TypeError`` for a name
        that is not a field)."""
        unknown = set(changes) - set(ACTUATOR_FIELDS)
        if unknown:
            raise TypeError(f"unknown actuator parameter(s) {sorted(unknown)}; "
                            f"known: {', '.join(ACTUATOR_FIELDS)}")
        new = {}
        for name, value in changes.items():
            old = getattr(self, name)
            value = jnp.asarray(value, dtype=jnp.result_type(old))
            if value.shape != old.shape:
                try:
                    value = jnp.broadcast_to(value, old.shape)
                except ValueError:
                    raise InputError(f"actuator parameter {name!r}: shape {value.shape} "
                                     f"does not broadcast to {old.shape}") from None
            new[name] = value
        return dataclasses.replace(self, **new)


class Shove(PyTreeNode):
    """External pushes: a constant world-frame force on a point of a body for a window,
    active on ``start ≤ t < start + duration``. One shove, or S shoves stacked along a
    leading axis (:func:`jaxsim.actuator.make_shoves`).

    Attributes:
      body: () or (S,) int, body index (a leaf: a batch may push different bodies without
        recompiling; take gradients with respect to the other leaves, or use
        ``allow_int``).
      force: (..., 3) N, world frame.
      point: (..., 3) m, application point in the body frame.
      start: (...) s.
      duration: (...) s.
    """

    body: jax.Array
    force: jax.Array
    point: jax.Array
    start: jax.Array
    duration: jax.Array


# --------------------------------------------------------------------------------------
# Simulation (the step is :mod:`jaxsim.integrate`)
# --------------------------------------------------------------------------------------


class Scene(PyTreeNode):
    """Everything around the rigid bodies; every number a leaf (vmappable,
    differentiable).

    Attributes:
      points: the contact points, or None for no contact.
      contact: their law's parameters (None with ``points``).
      terrain: the environment the points touch (None with ``points``).
      actuator: motor saturation and joint friction / limit parameters; None: MuJoCo's
        actuator law alone (:mod:`jaxsim.actuator`) through ``Model.actuator_gear``.
      shoves: external pushes on links, or None.
    """

    points: ContactPoints | None = None
    contact: ContactParams | None = None
    terrain: Terrain | None = None
    actuator: ActuatorParams | None = None
    shoves: Shove | None = None


class State(PyTreeNode):
    """Simulation state.

    Attributes:
      qpos: (nq,) generalised positions in MuJoCo's layout and conventions (m, rad; a
        free joint's world position and wxyz quaternion).
      qvel: (nv,) generalised velocities in MuJoCo's layout and conventions (m/s, rad/s).
      time: () s.
      contact: the tangential-spring anchors, or None without contact points.
      act: (na,) actuator activations (MuJoCo's ``act``, in actuator order of the actuators
        with activation dynamics, :attr:`Topology.actuator_actadr`), or None when na = 0.
    """

    qpos: jax.Array
    qvel: jax.Array
    time: jax.Array
    contact: ContactState | None = None
    act: jax.Array | None = None


class StepInfo(PyTreeNode):
    """What a step computed on the way.

    Attributes:
      qacc: (nv,) generalised accelerations.
      qfrc: (nv,) the applied generalised force, N m or N: actuation, joint friction,
        limits, springs and dampers, and the contact forces (Jᵀ F); shoves act as body
        wrenches besides it.
      contact: the contact output, or None without contact points.
      ctrl: (nu,) the motor commands applied (set by the step), or None.
    """

    qacc: jax.Array
    qfrc: jax.Array
    contact: ContactOutput | None = None
    ctrl: jax.Array | None = None


class CouplingRows(PyTreeNode):
    """Equality constraints at one state, as rows of ``G q̈ = b``: the joint couplings
    (:mod:`jaxsim.coupling`), then the loop-closing equalities (:mod:`jaxsim.equality`).

    Attributes:
      jacobian: (nrows, nv) ``G = ∂r/∂q`` of the residuals ``r`` in velocity coordinates
        (a coupling: 1 at the follower's dof, ``−p'`` at the leader's).
      bias: (nrows,) ``b = −Ġ q̇`` (a coupling: ``p'' q̇_l²``; rad/s², m/s²): what
        ``G q̈`` must equal for the residuals to keep ``r̈ = 0``.
      redundant: (static) the rows may be linearly dependent (a loop closure's, e.g. a
        planar linkage's out-of-plane rows): the solve takes the pseudo-inverse of
        ``G Y`` (:func:`jaxsim.equality.row_solver`). Joint couplings alone are independent.
    """

    jacobian: jax.Array
    bias: jax.Array
    redundant: bool = static_field(default=False)


class Health(PyTreeNode):
    """Per-rollout divergence record.

    Attributes:
      diverged: () bool, the state left the finite, bounded region.
      first_bad_step: () int32, physics steps from the rollout's start to the first
        diverged state; -1 while healthy.
    """

    diverged: jax.Array
    first_bad_step: jax.Array
