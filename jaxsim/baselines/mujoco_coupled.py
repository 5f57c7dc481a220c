"""Baseline of the equalities jaxsim holds exactly (joint couplings, loop closures) from
MuJoCo C's equality rows: residuals, Jacobians, the accelerations with every row held, and a
passive rollout with them held (:func:`mujoco_coupled_euler`)."""

from __future__ import annotations

import copy

import mujoco
import numpy as np

from jaxsim.baselines.mujoco_c import with_gravity
from jaxsim.model import joint_couplings, loop_closures


def mujoco_coupling_baseline(mjm: mujoco.MjModel, qpos: np.ndarray, qvel: np.ndarray) -> dict:
    """The equalities jaxsim holds exactly, from MuJoCo C (empty for a model without them):
    the joint couplings (:mod:`jaxsim.coupling`, in the order of
    :func:`jaxsim.model.joint_couplings`) and the loop closures (:mod:`jaxsim.equality`:
    connect, weld, tendon, in :func:`jaxsim.model.loop_closures` order).

    * ``coupling_residual`` (ncoupling,), ``coupling_jacobian`` (ncoupling, nv): MuJoCo's
      ``efc_pos`` and ``efc_J`` (dense) of the joint-equality rows;
    * ``equality_residual`` (nrows,), ``equality_jacobian`` (nrows, nv): the same of the
      loop closures' rows (3 per connect, 6 per weld, 1 per tendon equality); a weld's
      rotation rows times ``sign(w)`` of the relative quaternion MuJoCo composes from its
      body quaternions (``xquat``, whose sign is arbitrary; jaxsim takes ``w ≥ 0``);
    * ``coupled_qacc`` (nv,): the accelerations with every one of these rows held exactly,
      from MuJoCo's ``M``, ``qfrc_bias`` and ``qfrc_passive`` (constraints off): the
      saddle-point system ``M q̈ − Gᵀ λ = qfrc_passive − qfrc_bias``, ``G q̈ = b``,
      solved by ``numpy.linalg.solve`` on the independent combinations of the rows (an
      SVD of ``G``: dependent rows, e.g. a planar linkage's, are dropped). ``b`` is
      ``p''(x) q̇_l²`` for a coupling (from ``eq_data``) and ``−d/dt (efc_J q̇)`` for a
      loop closure, by a five-point central difference of MuJoCo's ``efc_J q̇`` along
      ``mj_integratePos(q, q̇, t)``.

    MuJoCo's own equality constraint is soft (``solref``/``solimp``) and leaves out ``b``, so
    its ``qacc`` is not this; it tends to it as the impedance tends to 1."""
    ids = joint_couplings(mjm)
    closures = loop_closures(mjm)
    if not ids and not closures:
        return {}
    m, free = _coupling_models(with_gravity(mjm))
    d = mujoco.MjData(m)
    d.qpos[:], d.qvel[:] = qpos, qvel
    return _coupled_dynamics(m, free, d, ids, closures)


def _coupling_models(mjm: mujoco.MjModel):
    """Copies of ``mjm``: with constraints on and dense constraint Jacobians (for the
    equality rows), and the same with constraints off (for ``M`` and the forces)."""
    m = copy.deepcopy(mjm)
    m.opt.jacobian = mujoco.mjtJacobian.mjJAC_DENSE
    m.opt.disableflags &= ~int(mujoco.mjtDisableBit.mjDSBL_CONSTRAINT)
    free = copy.deepcopy(m)
    free.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONSTRAINT)
    return m, free


def _equality_polynomial(m: mujoco.MjModel, i: int, qpos: np.ndarray):
    """``(p, p', p'')`` of joint equality ``i``'s quartic at its leader's ``x = q − q0``
    (all 0 but ``p = c0`` without a leader), by ``numpy.polynomial``."""
    c, j2 = np.asarray(m.eq_data[i, :5], float), int(m.eq_obj2id[i])
    if j2 < 0:
        return c[0], 0.0, 0.0
    x = qpos[m.jnt_qposadr[j2]] - m.qpos0[m.jnt_qposadr[j2]]
    P = np.polynomial.Polynomial(c)
    return P(x), P.deriv(1)(x), P.deriv(2)(x)


def _weld_sign(m: mujoco.MjModel, d: mujoco.MjData, i: int) -> float:
    """``sign(w)`` of the relative quaternion MuJoCo's weld ``i`` composes,
    ``(q₂ f₂)⁻¹ q₁ f₁`` from ``xquat`` (``f`` = ``relpose`` or the sites' frames)."""
    o1, o2 = int(m.eq_obj1id[i]), int(m.eq_obj2id[i])
    if m.eq_objtype[i] == mujoco.mjtObj.mjOBJ_SITE:
        b1, b2 = m.site_bodyid[o1], m.site_bodyid[o2]
        f1, f2 = m.site_quat[o1], m.site_quat[o2]
    else:
        b1, b2, f1, f2 = o1, o2, m.eq_data[i, 6:10], np.array([1.0, 0, 0, 0])
    q1, q2, q2inv, rel = np.zeros(4), np.zeros(4), np.zeros(4), np.zeros(4)
    mujoco.mju_mulQuat(q1, d.xquat[b1], np.asarray(f1, float))
    mujoco.mju_mulQuat(q2, d.xquat[b2], np.asarray(f2, float))
    mujoco.mju_negQuat(q2inv, q2)
    mujoco.mju_mulQuat(rel, q2inv, q1)
    return -1.0 if rel[0] < 0 else 1.0


def _equality_rows(m: mujoco.MjModel, d: mujoco.MjData, ids) -> tuple[np.ndarray, np.ndarray]:
    """MuJoCo's ``(efc_pos, efc_J)`` rows of equalities ``ids`` in that order, after
    ``mj_forward`` of ``m`` (dense Jacobians); weld rotation rows with ``w ≥ 0``."""
    rows, signs = [], []
    for i in ids:
        mine = [r for r in range(d.nefc) if d.efc_type[r] == mujoco.mjtConstraint.mjCNSTR_EQUALITY
                and d.efc_id[r] == i]
        rows += mine
        sign = np.ones(len(mine))
        if m.eq_type[i] == mujoco.mjtEq.mjEQ_WELD:
            sign[3:] = _weld_sign(m, d, i)
        signs.append(sign)
    sign = np.concatenate(signs) if signs else np.zeros(0)
    G = d.efc_J.reshape(d.nefc, m.nv)[rows] * sign[:, None]
    return d.efc_pos[rows] * sign, G


FD_STEP = 1e-3
"""Time step (s, per unit ``|q̇|``) of the five-point difference of ``efc_J q̇`` in
:func:`mujoco_coupling_baseline` (truncation ~``h⁴``, rounding ~``eps / h``: ~1e-12)."""


def _closure_bias(m: mujoco.MjModel, d: mujoco.MjData, closures) -> np.ndarray:
    """``b = −d/dt (G q̇)`` of the loop-closure rows at ``d``'s state, with ``q̇`` held and
    ``q`` moving as ``mj_integratePos(q, q̇, t)``: a five-point central difference."""
    qpos, qvel = d.qpos.copy(), d.qvel.copy()
    h = FD_STEP / max(1.0, float(np.max(np.abs(qvel))))
    vals = {}
    for k in (-2, -1, 1, 2):
        d.qpos[:] = qpos
        mujoco.mj_integratePos(m, d.qpos, qvel, k * h)
        mujoco.mj_forward(m, d)
        vals[k] = _equality_rows(m, d, closures)[1] @ qvel
    d.qpos[:] = qpos
    return -(vals[-2] - 8 * vals[-1] + 8 * vals[1] - vals[2]) / (12 * h)


def _coupled_dynamics(m, free, d, ids, closures) -> dict:
    """:func:`mujoco_coupling_baseline`'s quantities at ``d``'s state: ``m`` with dense
    constraint Jacobians, ``free`` the same with constraints off."""
    mujoco.mj_forward(m, d)
    out = {}
    r, G = _equality_rows(m, d, ids)
    if ids:
        out["coupling_residual"], out["coupling_jacobian"] = r, G
    b = np.zeros(len(ids))
    for k, i in enumerate(ids):
        j2 = int(m.eq_obj2id[i])
        if j2 >= 0:
            b[k] = _equality_polynomial(m, i, d.qpos)[2] * d.qvel[m.jnt_dofadr[j2]] ** 2
    if closures:
        rc, Gc = _equality_rows(m, d, closures)
        out["equality_residual"], out["equality_jacobian"] = rc, Gc
        G, b = np.concatenate([G, Gc]), np.concatenate([b, _closure_bias(m, d, closures)])
        mujoco.mj_forward(m, d)
    G, b = _independent_rows(G, b)
    mujoco.mj_forward(free, d)
    M = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(free, d, M)
    n = len(b)
    kkt = np.block([[M, -G.T], [G, np.zeros((n, n))]])
    sol = np.linalg.solve(kkt, np.concatenate([d.qfrc_passive - d.qfrc_bias, b]))
    out["coupled_qacc"] = sol[:m.nv]
    return out


def _independent_rows(G: np.ndarray, b: np.ndarray):
    """``(Σ Vᵀ, Uᵀ b)`` over the singular values of ``G = U Σ Vᵀ`` above 1e-9 of the
    largest: the same constraint ``G x = b`` (for a consistent ``b``) with independent rows."""
    if not len(b):
        return G, b
    U, sv, Vt = np.linalg.svd(G, full_matrices=False)
    keep = sv > 1e-9 * sv[0]
    return sv[keep, None] * Vt[keep], U[:, keep].T @ b


def _min_norm(G: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``G⁺ x``: the least-norm ``y`` with ``G y = x`` (least squares if inconsistent)."""
    return np.linalg.lstsq(G, x, rcond=1e-12)[0]


def mujoco_coupled_euler(mjm: mujoco.MjModel, qpos: np.ndarray, qvel: np.ndarray,
                         steps: int) -> np.ndarray:
    """A passive semi-implicit Euler rollout of ``mjm`` (as given: the caller turns off what
    it does not want, e.g. actuation) with its equalities held exactly: each step
    ``q̇ += h q̈`` with :func:`mujoco_coupling_baseline`'s ``coupled_qacc``, ``q ⊕= h q̇``
    (``mj_integratePos``); with loop closures, Gauss–Newton steps ``q ⊕= −G⁺ r`` on all
    equality rows (MuJoCo's ``efc_pos``, ``efc_J``) until ``|r| < 1e-14`` (at most 20),
    then ``q̇ −= G⁺ G q̇``; then every follower set from its leader (``q_f = q0_f + p(x)``,
    ``q̇_f = p'(x) q̇_l``). Returns the states (steps, nq + nv) after each step."""
    ids = joint_couplings(mjm)
    closures = loop_closures(mjm)
    m, free = _coupling_models(mjm)
    d = mujoco.MjData(m)
    d.qpos[:], d.qvel[:] = qpos, qvel
    h = float(m.opt.timestep)
    out = np.zeros((steps, m.nq + m.nv))
    for s in range(steps):
        d.qvel[:] += h * _coupled_dynamics(m, free, d, ids, closures)["coupled_qacc"]
        mujoco.mj_integratePos(m, d.qpos, d.qvel, h)
        if closures:
            for _ in range(20):
                mujoco.mj_forward(m, d)
                r, G = _equality_rows(m, d, ids + closures)
                if np.max(np.abs(r)) < 1e-14:
                    break
                mujoco.mj_integratePos(m, d.qpos, -_min_norm(G, r), 1.0)
            mujoco.mj_forward(m, d)
            G = _equality_rows(m, d, ids + closures)[1]
            d.qvel[:] -= _min_norm(G, G @ d.qvel)
        for i in ids:
            f, j2 = int(m.eq_obj1id[i]), int(m.eq_obj2id[i])
            p, dp, _ = _equality_polynomial(m, i, d.qpos)
            d.qpos[m.jnt_qposadr[f]] = m.qpos0[m.jnt_qposadr[f]] + p
            d.qvel[m.jnt_dofadr[f]] = dp * d.qvel[m.jnt_dofadr[j2]] if j2 >= 0 else 0.0
        out[s] = np.concatenate([d.qpos, d.qvel])
    return out
