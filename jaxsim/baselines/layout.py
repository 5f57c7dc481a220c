"""MuJoCo's and Pinocchio's coordinates of one model: the joint map
(:func:`pinocchio_layout`) and the converters of states, velocities and bias forces between
the two layouts (see :mod:`jaxsim.baselines` for both)."""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np

from jaxsim.errors import InputError

_FREE, _BALL = int(mujoco.mjtJoint.mjJNT_FREE), int(mujoco.mjtJoint.mjJNT_BALL)
_SLIDE, _HINGE = int(mujoco.mjtJoint.mjJNT_SLIDE), int(mujoco.mjtJoint.mjJNT_HINGE)


def rotation_matrix(quat_wxyz: np.ndarray) -> np.ndarray:
    """Rotation matrix (3, 3) of a quaternion wxyz (normalized first, as MuJoCo does)."""
    mat = np.empty(9)
    mujoco.mju_quat2Mat(mat, np.asarray(quat_wxyz, float) / np.linalg.norm(quat_wxyz))
    return mat.reshape(3, 3)


def skew(w: np.ndarray) -> np.ndarray:
    """The cross-product matrix (3, 3) of a 3-vector: ``skew(w) @ x == np.cross(w, x)``."""
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


def joint_name(mjm: mujoco.MjModel, j: int) -> str:
    """MuJoCo joint ``j``'s name, ``"joint{j}"`` when it has none: the name of its Pinocchio
    joint."""
    return mjm.joint(j).name or f"joint{j}"


@dataclasses.dataclass(frozen=True)
class _JointMap:
    kind: int  # MuJoCo joint type
    mj_q: int  # qpos address (MuJoCo)
    mj_v: int  # qvel address (MuJoCo)
    pin_q: int  # configuration address (Pinocchio)
    pin_v: int  # velocity address (Pinocchio)
    qpos0: float  # MuJoCo reference position of a hinge / slide
    unbounded: bool  # Pinocchio stores the hinge angle as (cos, sin)


@dataclasses.dataclass(frozen=True)
class PinocchioLayout:
    """How a MuJoCo model's coordinates map onto a Pinocchio model's (build with
    :func:`pinocchio_layout`). ``nq``/``nv`` are MuJoCo's, ``pin_nq``/``pin_nv`` Pinocchio's."""

    nq: int
    nv: int
    pin_nq: int
    pin_nv: int
    joints: tuple[_JointMap, ...]


def pinocchio_layout(mjm: mujoco.MjModel, pin_model) -> PinocchioLayout:
    """Match the joints of ``mjm`` and ``pin_model``.

    Free joints are matched through the body they move (Pinocchio's URDF root joint is
    ``root_joint``, MuJoCo's may be named otherwise), every other joint by name.

    Raises:
      ValueError: a MuJoCo joint has no Pinocchio counterpart of the same kind.
    """
    import pinocchio as pin

    joints = []
    for j in range(mjm.njnt):
        kind = int(mjm.jnt_type[j])
        if kind == _FREE:
            body = mjm.body(mjm.jnt_bodyid[j]).name
            if not pin_model.existFrame(body, pin.FrameType.BODY):
                raise InputError(f"free body '{body}' has no Pinocchio body frame")
            pid = pin_model.frames[pin_model.getFrameId(body, pin.FrameType.BODY)].parentJoint
        else:
            pid = pin_model.getJointId(joint_name(mjm, j))
            if pid >= pin_model.njoints:
                raise InputError(f"joint '{joint_name(mjm, j)}' is not in the Pinocchio model")
        pin_nq, pin_nv = pin_model.nqs[pid], pin_model.nvs[pid]
        expect = {_FREE: (7, 6), _BALL: (4, 3)}.get(kind, (1, 1))
        unbounded = kind == _HINGE and (pin_nq, pin_nv) == (2, 1)
        if (pin_nq, pin_nv) != expect and not unbounded:
            raise InputError(
                f"joint '{joint_name(mjm, j)}': Pinocchio joint {pin_model.names[pid]} has "
                f"nq={pin_nq}, nv={pin_nv}, MuJoCo type {mujoco.mjtJoint(kind).name}"
            )
        qadr = mjm.jnt_qposadr[j]
        joints.append(
            _JointMap(
                kind=kind,
                mj_q=int(qadr),
                mj_v=int(mjm.jnt_dofadr[j]),
                pin_q=int(pin_model.idx_qs[pid]),
                pin_v=int(pin_model.idx_vs[pid]),
                qpos0=float(mjm.qpos0[qadr]) if kind in (_HINGE, _SLIDE) else 0.0,
                unbounded=unbounded,
            )
        )
    if mjm.nv != pin_model.nv:
        raise InputError(f"MuJoCo nv={mjm.nv} but Pinocchio nv={pin_model.nv}")
    return PinocchioLayout(mjm.nq, mjm.nv, pin_model.nq, pin_model.nv, tuple(joints))


def mujoco_to_pinocchio_state(
    layout: PinocchioLayout, qpos: np.ndarray, qvel: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """MuJoCo (qpos, qvel) -> Pinocchio (q, v).

    Free joints: quaternion wxyz -> xyzw, linear velocity world -> body frame. Ball: quaternion
    wxyz -> xyzw. Hinge / slide: ``q - qpos0`` (as (cos, sin) for unbounded Pinocchio hinges).
    """
    q, v = np.zeros(layout.pin_nq), np.zeros(layout.pin_nv)
    for jm in layout.joints:
        a, b, pa, pb = jm.mj_q, jm.mj_v, jm.pin_q, jm.pin_v
        if jm.kind == _FREE:
            q[pa : pa + 3] = qpos[a : a + 3]
            q[pa + 3 : pa + 7] = np.roll(qpos[a + 3 : a + 7], -1)
            v[pb : pb + 3] = rotation_matrix(qpos[a + 3 : a + 7]).T @ qvel[b : b + 3]
            v[pb + 3 : pb + 6] = qvel[b + 3 : b + 6]
        elif jm.kind == _BALL:
            q[pa : pa + 4] = np.roll(qpos[a : a + 4], -1)
            v[pb : pb + 3] = qvel[b : b + 3]
        else:
            angle = qpos[a] - jm.qpos0
            if jm.unbounded:
                q[pa : pa + 2] = np.cos(angle), np.sin(angle)
            else:
                q[pa] = angle
            v[pb] = qvel[b]
    return q, v


def pinocchio_to_mujoco_state(
    layout: PinocchioLayout, q: np.ndarray, v: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Pinocchio (q, v) -> MuJoCo (qpos, qvel); the inverse of :func:`mujoco_to_pinocchio_state`."""
    qpos, qvel = np.zeros(layout.nq), np.zeros(layout.nv)
    for jm in layout.joints:
        a, b, pa, pb = jm.mj_q, jm.mj_v, jm.pin_q, jm.pin_v
        if jm.kind == _FREE:
            qpos[a : a + 3] = q[pa : pa + 3]
            qpos[a + 3 : a + 7] = np.roll(q[pa + 3 : pa + 7], 1)
            qvel[b : b + 3] = rotation_matrix(qpos[a + 3 : a + 7]) @ v[pb : pb + 3]
            qvel[b + 3 : b + 6] = v[pb + 3 : pb + 6]
        elif jm.kind == _BALL:
            qpos[a : a + 4] = np.roll(q[pa : pa + 4], 1)
            qvel[b : b + 3] = v[pb : pb + 3]
        else:
            angle = np.arctan2(q[pa + 1], q[pa]) if jm.unbounded else q[pa]
            qpos[a] = angle + jm.qpos0
            qvel[b] = v[pb]
    return qpos, qvel


def velocity_map(layout: PinocchioLayout, qpos: np.ndarray) -> np.ndarray:
    """T (nv, nv) with ``qvel = T v_pin`` at MuJoCo configuration ``qpos``.

    T is a permutation with the base rotation R (body -> world) on each free joint's linear block,
    hence orthogonal: ``v_pin = Tᵀ qvel``.
    """
    t = np.zeros((layout.nv, layout.pin_nv))
    for jm in layout.joints:
        a, b, pb = jm.mj_q, jm.mj_v, jm.pin_v
        if jm.kind == _FREE:
            t[b : b + 3, pb : pb + 3] = rotation_matrix(qpos[a + 3 : a + 7])
            t[b + 3 : b + 6, pb + 3 : pb + 6] = np.eye(3)
        else:
            n = 3 if jm.kind == _BALL else 1
            t[b : b + n, pb : pb + n] = np.eye(n)
    return t


def velocity_map_dot(layout: PinocchioLayout, qpos: np.ndarray, qvel: np.ndarray) -> np.ndarray:
    """Ṫ (nv, nv), the time derivative of :func:`velocity_map`: ``R [ω]×`` on each free joint's
    linear block (ω = the joint's angular velocity, body frame), zero elsewhere."""
    t_dot = np.zeros((layout.nv, layout.pin_nv))
    for jm in layout.joints:
        if jm.kind == _FREE:
            a, b, pb = jm.mj_q, jm.mj_v, jm.pin_v
            t_dot[b : b + 3, pb : pb + 3] = rotation_matrix(qpos[a + 3 : a + 7]) @ skew(
                qvel[b + 3 : b + 6]
            )
    return t_dot


def bias_mujoco_to_pinocchio(
    layout: PinocchioLayout,
    qpos: np.ndarray,
    qvel: np.ndarray,
    bias_mj: np.ndarray,
    mass_matrix_mj: np.ndarray,
) -> np.ndarray:
    """Bias forces (nv,) in MuJoCo's layout -> Pinocchio's: ``c_pin = Tᵀ (c_mj + M_mj Ṫ v_pin)``.

    The Ṫ term is the base's linear acceleration ``R (ω × v_body)`` that the change of velocity
    coordinates adds; the naive ``Tᵀ c_mj`` misses it. State (qpos, qvel) in MuJoCo's layout.
    """
    t = velocity_map(layout, qpos)
    v_pin = t.T @ qvel
    return t.T @ (bias_mj + mass_matrix_mj @ velocity_map_dot(layout, qpos, qvel) @ v_pin)


def bias_pinocchio_to_mujoco(
    layout: PinocchioLayout,
    qpos: np.ndarray,
    qvel: np.ndarray,
    bias_pin: np.ndarray,
    mass_matrix_pin: np.ndarray,
) -> np.ndarray:
    """Bias forces (nv,) in Pinocchio's layout -> MuJoCo's: ``c_mj = T c_pin - M_mj Ṫ v_pin``
    with ``M_mj = T M_pin Tᵀ``; the inverse of :func:`bias_mujoco_to_pinocchio`.
    State (qpos, qvel) in MuJoCo's layout."""
    t = velocity_map(layout, qpos)
    v_pin = t.T @ qvel
    mass_matrix_mj = t @ mass_matrix_pin @ t.T
    return t @ bias_pin - mass_matrix_mj @ velocity_map_dot(layout, qpos, qvel) @ v_pin
