"""Conversion of a compiled ``mujoco.MjModel`` into the jaxsim :class:`~jaxsim.types.Model`."""

from __future__ import annotations

import mujoco
import numpy as np

from jaxsim.types import JointType, Level, Model, Topology
from jaxsim.errors import InputError


def _name(mjm, objtype, i: int, prefix: str) -> str:
    return mujoco.mj_id2name(mjm, objtype, i) or f"{prefix}{i}"


def _build_nodes(mjm):
    """Split bodies into one node per joint (WELD node for jointless bodies) and order the
    nodes by (depth, joint type, MuJoCo order). Returns per-node lists in the new order."""
    raw = []  # (body, joint, first, parent_raw_index)
    body_last = {0: -1}
    for b in range(1, mjm.nbody):
        parent_node = body_last[int(mjm.body_parentid[b])]
        jnts = list(range(mjm.body_jntadr[b], mjm.body_jntadr[b] + mjm.body_jntnum[b]))
        for i, j in enumerate(jnts or [-1]):
            raw.append((b, j, i == 0, parent_node))
            parent_node = len(raw) - 1
        body_last[b] = parent_node
    depth = []
    for _, _, _, p in raw:
        depth.append(0 if p < 0 else depth[p] + 1)
    jtype = [int(mjm.jnt_type[j]) if j >= 0 else int(JointType.WELD) for _, j, _, _ in raw]
    order = sorted(range(len(raw)), key=lambda n: (depth[n], jtype[n], n))
    new_index = {old: new for new, old in enumerate(order)}
    node_parent = tuple(new_index[raw[o][3]] if raw[o][3] >= 0 else -1 for o in order)
    node_body = tuple(raw[o][0] for o in order)
    node_joint = tuple(raw[o][1] for o in order)
    node_first = tuple(raw[o][2] for o in order)
    body_node = tuple([-1] + [new_index[body_last[b]] for b in range(1, mjm.nbody)])

    levels = []
    n = 0
    while n < len(order):
        d, start = depth[order[n]], n
        while n < len(order) and depth[order[n]] == d:
            n += 1
        levels.append(Level(start, n))
    return node_parent, node_body, node_joint, node_first, body_node, tuple(levels)


def _actuator_transmissions(mjm, source: str) -> tuple[tuple[int, ...], tuple[int, ...]]:
    """Per actuator, ``(joint, tendon)``: the joint it drives and -1, or -1 and the fixed
    tendon it pulls. Other transmissions are refused."""
    joints, tendons = [], []
    for a in range(mjm.nu):
        trn, target = int(mjm.actuator_trntype[a]), int(mjm.actuator_trnid[a, 0])
        if trn == mujoco.mjtTrn.mjTRN_JOINT:
            joints.append(target)
            tendons.append(-1)
        elif trn == mujoco.mjtTrn.mjTRN_TENDON and _is_fixed_tendon(mjm, target):
            joints.append(-1)
            tendons.append(target)
        else:
            name = _name(mjm, mujoco.mjtObj.mjOBJ_ACTUATOR, a, "actuator")
            raise InputError(f"{source}: actuator {name!r} drives neither a joint nor a fixed "
                             f"tendon (transmission {mujoco.mjtTrn(trn).name}); only joint "
                             "and fixed-tendon actuators are supported")
    return tuple(joints), tuple(tendons)


def _is_fixed_tendon(mjm, t: int) -> bool:
    adr, num = mjm.tendon_adr[t], mjm.tendon_num[t]
    return bool(np.all(mjm.wrap_type[adr:adr + num] == mujoco.mjtWrap.mjWRAP_JOINT))


def _fixed_tendons(mjm, source: str) -> tuple[tuple[int, ...], ...]:
    """The joints of each tendon's terms (in ``wrap`` order); a spatial tendon is refused."""
    out = []
    for t in range(mjm.ntendon):
        if not _is_fixed_tendon(mjm, t):
            name = _name(mjm, mujoco.mjtObj.mjOBJ_TENDON, t, "tendon")
            raise InputError(f"{source}: tendon {name!r} is spatial; only fixed tendons are "
                             "supported")
        adr, num = mjm.tendon_adr[t], mjm.tendon_num[t]
        out.append(tuple(int(j) for j in mjm.wrap_objid[adr:adr + num]))
    return tuple(out)


def _limited_range(limited, rng) -> np.ndarray:
    """``rng`` (n, 2) where ``limited``, else ``[-inf, inf]``."""
    rng = np.array(rng, dtype=np.float64).reshape(-1, 2)
    rng[~np.asarray(limited, bool)] = (-np.inf, np.inf)
    return rng


def actuator_ctrlrange(mjm) -> np.ndarray:
    """The bounds (nu, 2) MuJoCo clamps ``ctrl`` to: ``ctrlrange`` where ``ctrllimited``
    and the model does not disable clamping (``<flag clampctrl="disable"/>``), else
    unbounded."""
    if mjm.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_CLAMPCTRL:
        return _limited_range(np.zeros(mjm.nu, bool), mjm.actuator_ctrlrange)
    return _limited_range(mjm.actuator_ctrllimited, mjm.actuator_ctrlrange)


def _actuator_bias(mjm) -> np.ndarray:
    """``biasprm[:, 0:3]`` (nu, 3) of the affine-bias actuators, 0 for the others (MuJoCo
    ignores ``biasprm`` without a bias type)."""
    affine = np.asarray(mjm.actuator_biastype) == mujoco.mjtBias.mjBIAS_AFFINE
    return np.array(mjm.actuator_biasprm[:, :3], np.float64).reshape(mjm.nu, 3) * affine[:, None]


def actuator_kind(mjm, a: int) -> str:
    """What actuator ``a`` of ``mjm`` is, read from its compiled gain, bias and dynamics
    (MuJoCo compiles its shortcuts into these): ``"position"`` (gain kp, bias
    ``(0, −kp, −kv)``; any dynamics but an integrator), ``"intvelocity"`` (the same on an
    integrator's activation), ``"velocity"`` (gain kv, bias ``(0, 0, −kv)``), ``"motor"``
    (no bias, no dynamics), else ``"general"``."""
    gain, (b0, b1, b2) = float(mjm.actuator_gainprm[a, 0]), _actuator_bias(mjm)[a]
    dyn = int(mjm.actuator_dyntype[a])
    if b0 == 0 and b1 != 0 and gain == -b1:
        return "intvelocity" if dyn == mujoco.mjtDyn.mjDYN_INTEGRATOR else "position"
    if dyn == mujoco.mjtDyn.mjDYN_NONE and b0 == 0 and b1 == 0 and b2 != 0 and gain == -b2:
        return "velocity"
    if dyn == mujoco.mjtDyn.mjDYN_NONE and b0 == b1 == b2 == 0:
        return "motor"
    return "general"


def _actuator_force_range(mjm) -> np.ndarray:
    """Bounds (nu, 2) of each actuator's force before the gear (N m or N) that its ranges
    imply: ``forcerange`` (where force-limited), intersected, for a motor (no activation
    dynamics, no bias: force = gain · ctrl), with ``gain × ctrlrange`` (where
    ctrl-limited); else unbounded."""
    rng = _limited_range(mjm.actuator_forcelimited, mjm.actuator_forcerange)
    ctrl = actuator_ctrlrange(mjm)
    for a in range(mjm.nu):
        motor = (mjm.actuator_dyntype[a] == mujoco.mjtDyn.mjDYN_NONE
                 and not np.any(_actuator_bias(mjm)[a]))
        if motor and np.all(np.isfinite(ctrl[a])):
            c_lo, c_hi = sorted(ctrl[a] * mjm.actuator_gainprm[a, 0])
            rng[a] = max(rng[a, 0], c_lo), min(rng[a, 1], c_hi)
    return rng


def joint_couplings(mjm) -> list[int]:
    """MuJoCo ids of the active joint equalities (``<equality><joint>``, a URDF's
    ``<mimic>``) in the order of :attr:`Topology.coupling_follower`: each one after the
    coupling that sets its leader joint (if any).
    :mod:`jaxsim.load` has refused cycles and joints following two others."""
    eqs = [i for i in range(mjm.neq)
           if mjm.eq_type[i] == mujoco.mjtEq.mjEQ_JOINT and mjm.eq_active0[i]]
    sets = {int(mjm.eq_obj1id[i]): i for i in eqs}
    depth = {}

    def depth_of(i):
        if i not in depth:
            leader = int(mjm.eq_obj2id[i])
            depth[i] = 1 + depth_of(sets[leader]) if leader in sets else 0
        return depth[i]

    return sorted(eqs, key=lambda i: (depth_of(i), i))


CLOSURE_TYPES = tuple(int(t) for t in (mujoco.mjtEq.mjEQ_CONNECT, mujoco.mjtEq.mjEQ_WELD,
                                      mujoco.mjtEq.mjEQ_TENDON))
"""The equality types :mod:`jaxsim.equality` holds (loop closures)."""


def loop_closures(mjm) -> list[int]:
    """MuJoCo ids of the active connect, weld and tendon equalities, in the file's order
    (:attr:`Topology.equality_type`; :mod:`jaxsim.equality`)."""
    return [i for i in range(mjm.neq) if int(mjm.eq_type[i]) in CLOSURE_TYPES and mjm.eq_active0[i]]


def _equality_objects(mjm, ids):
    """Per loop closure ``(obj1, obj2, site1, site2)``: bodies (a site's body) or tendons,
    and the site ids (-1 where the equality names bodies or tendons)."""
    out = []
    for i in ids:
        o1, o2 = int(mjm.eq_obj1id[i]), int(mjm.eq_obj2id[i])
        if mjm.eq_objtype[i] == mujoco.mjtObj.mjOBJ_SITE:
            out.append((int(mjm.site_bodyid[o1]), int(mjm.site_bodyid[o2]), o1, o2))
        else:
            out.append((o1, o2, -1, -1))
    return out


def from_mjmodel(mjm: mujoco.MjModel, source: str = "<model>") -> Model:
    """Build a jaxsim :class:`Model` (float64 numpy leaves) from a compiled ``MjModel``.

    ``source`` names the file in error messages. The leaves are numpy arrays; cast with
    ``model.astype(jnp.float32)`` for fast runs (x64 needs ``jax_enable_x64``)."""
    node_parent, node_body, node_joint, node_first, body_node, levels = _build_nodes(mjm)
    couplings = joint_couplings(mjm)
    closures = loop_closures(mjm)
    objects = _equality_objects(mjm, closures)
    dof_node = [0] * mjm.nv
    for n, j in enumerate(node_joint):
        if j >= 0:
            for k in range(JointType(int(mjm.jnt_type[j])).nv):
                dof_node[mjm.jnt_dofadr[j] + k] = n
    actuator_joint, actuator_tendon = _actuator_transmissions(mjm, source)
    tendon_joint = _fixed_tendons(mjm, source)
    terms = np.concatenate([np.arange(mjm.tendon_adr[t], mjm.tendon_adr[t] + mjm.tendon_num[t])
                            for t in range(mjm.ntendon)] or [np.zeros(0, int)])
    topo = Topology(
        nq=int(mjm.nq),
        nv=int(mjm.nv),
        nbody=int(mjm.nbody),
        body_names=tuple(_name(mjm, mujoco.mjtObj.mjOBJ_BODY, b, "body") for b in range(mjm.nbody)),
        body_parent=tuple(int(p) for p in mjm.body_parentid),
        body_node=body_node,
        joint_names=tuple(_name(mjm, mujoco.mjtObj.mjOBJ_JOINT, j, "joint")
                          for j in range(mjm.njnt)),
        joint_type=tuple(int(t) for t in mjm.jnt_type),
        joint_body=tuple(int(b) for b in mjm.jnt_bodyid),
        joint_qadr=tuple(int(a) for a in mjm.jnt_qposadr),
        joint_dadr=tuple(int(a) for a in mjm.jnt_dofadr),
        joint_limited=tuple(bool(x) for x in mjm.jnt_limited),
        node_parent=node_parent,
        node_body=node_body,
        node_joint=node_joint,
        node_first=node_first,
        levels=levels,
        dof_node=tuple(dof_node),
        dof_joint=tuple(int(j) for j in mjm.dof_jntid),
        site_names=tuple(_name(mjm, mujoco.mjtObj.mjOBJ_SITE, s, "site") for s in range(mjm.nsite)),
        site_body=tuple(int(b) for b in mjm.site_bodyid),
        actuator_names=tuple(_name(mjm, mujoco.mjtObj.mjOBJ_ACTUATOR, a, "actuator")
                             for a in range(mjm.nu)),
        actuator_joint=actuator_joint,
        actuator_tendon=actuator_tendon,
        tendon_names=tuple(_name(mjm, mujoco.mjtObj.mjOBJ_TENDON, t, "tendon")
                           for t in range(mjm.ntendon)),
        tendon_joint=tendon_joint,
        tendon_limited=tuple(bool(x) for x in mjm.tendon_limited),
        coupling_names=tuple(_name(mjm, mujoco.mjtObj.mjOBJ_EQUALITY, i, "equality")
                             for i in couplings),
        coupling_follower=tuple(int(mjm.eq_obj1id[i]) for i in couplings),
        coupling_leader=tuple(int(mjm.eq_obj2id[i]) for i in couplings),
        actuator_dyntype=tuple(int(d) for d in mjm.actuator_dyntype),
        actuator_actearly=tuple(bool(x) for x in mjm.actuator_actearly),
        actuator_biased=tuple(int(b) == mujoco.mjtBias.mjBIAS_AFFINE
                              for b in mjm.actuator_biastype),
        actuator_kind=tuple(actuator_kind(mjm, a) for a in range(mjm.nu)),
        equality_names=tuple(_name(mjm, mujoco.mjtObj.mjOBJ_EQUALITY, i, "equality")
                             for i in closures),
        equality_type=tuple(int(mjm.eq_type[i]) for i in closures),
        equality_obj1=tuple(o[0] for o in objects),
        equality_obj2=tuple(o[1] for o in objects),
        equality_site1=tuple(o[2] for o in objects),
        equality_site2=tuple(o[3] for o in objects),
    )
    ipos, iquat = inertial_frames(mjm)
    rot = np.zeros((mjm.nbody, 3, 3))
    for b in range(mjm.nbody):
        mujoco.mju_quat2Mat(rot[b].reshape(9), iquat[b])
    inertia = np.einsum("bij,bj,bkj->bik", rot, mjm.body_inertia, rot)
    f64 = lambda x: np.array(x, dtype=np.float64)
    return Model(
        topo=topo,
        gravity=f64(mjm.opt.gravity),
        timestep=f64(mjm.opt.timestep),
        body_pos=f64(mjm.body_pos),
        body_quat=f64(mjm.body_quat),
        body_mass=f64(mjm.body_mass),
        body_com=f64(ipos),
        body_inertia=inertia,
        jnt_pos=f64(mjm.jnt_pos).reshape(mjm.njnt, 3),
        jnt_axis=f64(mjm.jnt_axis).reshape(mjm.njnt, 3),
        jnt_stiffness=f64(mjm.jnt_stiffness),
        jnt_range=f64(mjm.jnt_range).reshape(mjm.njnt, 2),
        qpos0=f64(mjm.qpos0),
        qpos_spring=f64(mjm.qpos_spring),
        dof_armature=f64(mjm.dof_armature),
        dof_damping=f64(mjm.dof_damping),
        dof_frictionloss=f64(mjm.dof_frictionloss),
        site_pos=f64(mjm.site_pos).reshape(mjm.nsite, 3),
        site_quat=f64(mjm.site_quat).reshape(mjm.nsite, 4),
        actuator_gear=f64(mjm.actuator_gear[:, 0]),
        actuator_force_range=_actuator_force_range(mjm),
        tendon_coef=f64(mjm.wrap_prm[terms]),
        tendon_stiffness=f64(mjm.tendon_stiffness),
        tendon_damping=f64(mjm.tendon_damping),
        tendon_lengthspring=f64(mjm.tendon_lengthspring).reshape(mjm.ntendon, 2),
        tendon_range=f64(mjm.tendon_range).reshape(mjm.ntendon, 2),
        coupling_polycoef=f64(mjm.eq_data[couplings, :5]).reshape(len(couplings), 5),
        actuator_gain=f64(mjm.actuator_gainprm[:, 0]),
        actuator_bias=_actuator_bias(mjm),
        actuator_timeconst=f64(mjm.actuator_dynprm[:, 0]),
        actuator_ctrlrange=actuator_ctrlrange(mjm),
        actuator_forcerange=_limited_range(mjm.actuator_forcelimited, mjm.actuator_forcerange),
        actuator_actrange=_limited_range(mjm.actuator_actlimited, mjm.actuator_actrange),
        jnt_actfrcrange=_limited_range(mjm.jnt_actfrclimited, mjm.jnt_actfrcrange),
        equality_data=f64(mjm.eq_data[closures, :11]).reshape(len(closures), 11),
    )


def inertial_frames(mjm: mujoco.MjModel) -> tuple[np.ndarray, np.ndarray]:
    """Each body's inertial frame in its body frame as MuJoCo's dynamics use it: ``ipos``
    (nbody, 3) m and ``iquat`` (nbody, 4) wxyz, with the compiler's ``body_sameframe``
    applied (a body whose inertial frame the compiler found to coincide with its frame,
    within its tolerance, is computed with exactly the body frame: ``ipos`` 0 and
    ``iquat`` identity; one with the same axes only gets the identity ``iquat``). A mesh
    body's CoM can sit 1e-9 m off its frame in ``body_ipos`` and still be "the same"."""
    ipos, iquat = np.array(mjm.body_ipos, np.float64), np.array(mjm.body_iquat, np.float64)
    same = np.asarray(mjm.body_sameframe)
    body = same == int(mujoco.mjtSameFrame.mjSAMEFRAME_BODY)
    axes = body | (same == int(mujoco.mjtSameFrame.mjSAMEFRAME_BODYROT))
    ipos[body] = 0.0
    iquat[axes] = (1.0, 0.0, 0.0, 0.0)
    return ipos, iquat
