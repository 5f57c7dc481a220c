"""Baseline dynamics from MuJoCo C (``mj_forward``, ``mj_fullM``, ``mj_jac``): the smooth
quantities of one state and the actuation (keys, units and frames: :mod:`jaxsim.baselines`)."""

from __future__ import annotations

import copy

import mujoco
import numpy as np


_GRAVITY_BIT = int(mujoco.mjtDisableBit.mjDSBL_GRAVITY)


def with_gravity(mjm: mujoco.MjModel) -> mujoco.MjModel:
    """``mjm`` itself, or a copy with gravity enabled when its ``disableflags`` turn it off."""
    if not mjm.opt.disableflags & _GRAVITY_BIT:
        return mjm
    m = copy.deepcopy(mjm)
    m.opt.disableflags &= ~_GRAVITY_BIT
    return m


TENDON_KEYS = ("tendon_length", "tendon_jacobian", "tendon_velocity", "passive_forces",
               "actuator_moment")
"""The baseline keys of a model with tendons (``actuator_moment`` only with actuators)."""


def _sparse_rows(values, rownnz, rowadr, colind, shape) -> np.ndarray:
    """A dense (rows, nv) array from MuJoCo's compressed-row storage."""
    out = np.zeros(shape)
    if out.size:
        mujoco.mju_sparse2dense(out, np.asarray(values, float), rownnz, rowadr, colind)
    return out


def mujoco_baseline(mjm: mujoco.MjModel, qpos: np.ndarray, qvel: np.ndarray) -> dict:
    """Baseline quantities (keys, units and frames: :mod:`jaxsim.baselines`) from MuJoCo C.

    ``mass_matrix`` is ``mj_fullM``, ``bias_forces`` is ``qfrc_bias`` after ``mj_forward``,
    ``jacobian`` stacks ``mj_jac`` at each body's ``xipos``. The model is not modified (if its
    ``disableflags`` turn gravity off, a copy with gravity on is used).
    """
    m = with_gravity(mjm)
    d = mujoco.MjData(m)
    d.qpos[:], d.qvel[:] = qpos, qvel
    mujoco.mj_forward(m, d)
    mass_matrix = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, mass_matrix)
    jacobian = np.zeros((m.nbody - 1, 6, m.nv))
    for b in range(1, m.nbody):
        jacp, jacr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
        mujoco.mj_jac(m, d, jacp, jacr, d.xipos[b], b)
        jacobian[b - 1] = np.vstack([jacp, jacr])
    out = {
        "mass_matrix": mass_matrix,
        "bias_forces": d.qfrc_bias.copy(),
        "com": d.subtree_com[0].copy(),
        "fk_pos": d.xpos.copy(),
        "fk_quat": d.xquat.copy(),
        "jacobian": jacobian,
    }
    if m.ntendon:
        out["tendon_length"] = d.ten_length.copy()
        out["tendon_jacobian"] = _sparse_rows(d.ten_J, m.ten_J_rownnz, m.ten_J_rowadr,
                                              m.ten_J_colind, (m.ntendon, m.nv))
        out["tendon_velocity"] = d.ten_velocity.copy()
        out["passive_forces"] = d.qfrc_passive.copy()
        if m.nu:
            out["actuator_moment"] = _sparse_rows(d.actuator_moment, d.moment_rownnz,
                                                  d.moment_rowadr, d.moment_colind,
                                                  (m.nu, m.nv))
    d.qvel[:] = 0.0
    mujoco.mj_forward(m, d)
    out["gravity_forces"] = d.qfrc_bias.copy()
    return out


ACTUATION_KEYS = ("actuator_force", "qfrc_actuator")
"""The keys of the actuation baselines."""


def mujoco_actuation_baseline(mjm: mujoco.MjModel, qpos: np.ndarray, qvel: np.ndarray,
                               ctrl: np.ndarray, act: np.ndarray) -> dict:
    """MuJoCo C's ``actuator_force`` and ``qfrc_actuator`` after ``mj_forward`` at
    (``qpos``, ``qvel``, ``ctrl``, ``act``)."""
    d = mujoco.MjData(mjm)
    d.qpos[:], d.qvel[:], d.ctrl[:], d.act[:] = qpos, qvel, ctrl, act
    mujoco.mj_forward(mjm, d)
    return {"actuator_force": d.actuator_force.copy(), "qfrc_actuator": d.qfrc_actuator.copy()}
