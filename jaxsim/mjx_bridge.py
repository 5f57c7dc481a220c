"""Reference dynamics from MuJoCo C, MJX and Pinocchio, layout converters, and comparisons.

Every function here takes one state in MuJoCo's layout and returns float64 numpy arrays:

* ``qpos`` (nq,): per free joint [position (world, m), quaternion wxyz], per ball joint a
  quaternion wxyz, per hinge / slide joint the angle (rad) / displacement (m).
* ``qvel`` (nv,): per free joint [linear velocity of the body origin (world, m/s), angular velocity
  (body frame, rad/s)], per ball joint the angular velocity (body frame), hinge / slide rates.

The reference dictionaries share these keys (MuJoCo layout, SI units, world frame):

* ``mass_matrix`` (nv, nv): joint-space inertia, armature included (kg m², kg m, kg).
* ``bias_forces`` (nv,): Coriolis + centrifugal + gravity generalized forces, no passive forces.
* ``gravity_forces`` (nv,): the bias forces at ``qvel = 0``.
* ``com`` (3,): whole-model centre of mass (world, m).
* ``fk_pos`` (nbody, 3), ``fk_quat`` (nbody, 4, wxyz): body frames in the world (body 0 = world).
* ``jacobian`` (nbody - 1, 6, nv): for bodies 1..nbody-1, [linear; angular] Jacobian of the
  body's centre of mass (MuJoCo's ``xipos``), both rows in world coordinates.

Models with tendons get more keys from MuJoCo C and MJX (:data:`TENDON_KEYS`; Pinocchio has
no tendons): ``tendon_length`` (ntendon,) ``ten_length``, ``tendon_jacobian`` (ntendon, nv)
``ten_J`` dense, ``tendon_velocity`` (ntendon,) ``ten_velocity``, ``passive_forces`` (nv,)
``qfrc_passive`` (joint and tendon springs and dampers) and, with actuators,
``actuator_moment`` (nu, nv) dense.

The actuation references (:func:`mujoco_actuation_reference`,
:func:`mjx_actuation_reference`) take a control ``ctrl`` (nu,) and activations ``act`` (na,)
too and return :data:`ACTUATION_KEYS`: ``actuator_force`` (nu,) (N m or N before the gear)
and ``qfrc_actuator`` (nv,).

Gravity always comes from ``opt.gravity``: a ``disableflags`` gravity bit in the model does not
change these references (they are then computed on a copy of the model with gravity on).

Pinocchio's free-flyer layout differs: configuration [position, quaternion xyzw], velocity
[linear (body frame), angular (body frame)]; its joint order may differ too (matched by name), and
hinge / slide coordinates are measured from MuJoCo's ``qpos0``. With ``v_mj = T v_pin``:
``M_pin = Tᵀ M_mj T``, ``J_pin = J_mj T`` and ``c_pin = Tᵀ (c_mj + M_mj Ṫ v_pin)``.
"""

from __future__ import annotations

import copy
import dataclasses
import weakref

import mujoco
import numpy as np
from jaxsim.errors import InputError
from jaxsim.model import inertial_frames, joint_couplings, loop_closures

_GRAVITY_BIT = int(mujoco.mjtDisableBit.mjDSBL_GRAVITY)
_FREE, _BALL = int(mujoco.mjtJoint.mjJNT_FREE), int(mujoco.mjtJoint.mjJNT_BALL)
_SLIDE, _HINGE = int(mujoco.mjtJoint.mjJNT_SLIDE), int(mujoco.mjtJoint.mjJNT_HINGE)

_mjx_functions: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()
_mjx_actuation_functions: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()
_pinocchio_models: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _with_gravity(mjm: mujoco.MjModel) -> mujoco.MjModel:
    """``mjm`` itself, or a copy with gravity enabled when its ``disableflags`` turn it off."""
    if not mjm.opt.disableflags & _GRAVITY_BIT:
        return mjm
    m = copy.deepcopy(mjm)
    m.opt.disableflags &= ~_GRAVITY_BIT
    return m


def _quat_wxyz(rotation: np.ndarray) -> np.ndarray:
    """Unit quaternion wxyz of a rotation matrix (3, 3)."""
    q = np.empty(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(rotation).ravel())
    return q


def _rotation(quat_wxyz: np.ndarray) -> np.ndarray:
    """Rotation matrix (3, 3) of a quaternion wxyz (normalized first, as MuJoCo does)."""
    mat = np.empty(9)
    mujoco.mju_quat2Mat(mat, np.asarray(quat_wxyz, float) / np.linalg.norm(quat_wxyz))
    return mat.reshape(3, 3)


def _skew(w: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


# ---------------------------------------------------------------------------------------------
# MuJoCo C and MJX
# ---------------------------------------------------------------------------------------------


TENDON_KEYS = ("tendon_length", "tendon_jacobian", "tendon_velocity", "passive_forces",
               "actuator_moment")
"""The reference keys of a model with tendons (``actuator_moment`` only with actuators)."""


def _sparse_rows(values, rownnz, rowadr, colind, shape) -> np.ndarray:
    """A dense (rows, nv) array from MuJoCo's compressed-row storage."""
    out = np.zeros(shape)
    if out.size:
        mujoco.mju_sparse2dense(out, np.asarray(values, float), rownnz, rowadr, colind)
    return out


def mujoco_reference(mjm: mujoco.MjModel, qpos: np.ndarray, qvel: np.ndarray) -> dict:
    """Reference quantities (see the module docstring for keys, units and frames) from MuJoCo C.

    ``mass_matrix`` is ``mj_fullM``, ``bias_forces`` is ``qfrc_bias`` after ``mj_forward``,
    ``jacobian`` stacks ``mj_jac`` at each body's ``xipos``. The model is not modified (if its
    ``disableflags`` turn gravity off, a copy with gravity on is used).
    """
    m = _with_gravity(mjm)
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


def mujoco_coupling_reference(mjm: mujoco.MjModel, qpos: np.ndarray, qvel: np.ndarray) -> dict:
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
    m, free = _coupling_models(_with_gravity(mjm))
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
:func:`mujoco_coupling_reference` (truncation ~``h⁴``, rounding ~``eps / h``: ~1e-12)."""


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
    """:func:`mujoco_coupling_reference`'s quantities at ``d``'s state: ``m`` with dense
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
    ``q̇ += h q̈`` with :func:`mujoco_coupling_reference`'s ``coupled_qacc``, ``q ⊕= h q̇``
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


# A reference is evaluated a few dozen times, so compile time matters more than run time,
# but not at any price: XLA's backend optimisation level 0 makes some models' MJX pipeline
# run 100x slower (example-robot-data's panda, a 9-body chain: 63 s per state instead of
# 0.65 s, while compiling no faster), so only LLVM's expensive passes are skipped.
_MJX_COMPILER_OPTIONS = {
    "xla_llvm_disable_expensive_passes": True,
}


def import_mjx():
    """``mujoco.mjx``, imported with whatever it prints while importing sent to stderr (its
    optional warp backend reports a missing package on stdout), so that a command's stdout
    holds only its own output (``--json``)."""
    import contextlib
    import sys

    with contextlib.redirect_stdout(sys.stderr):
        from mujoco import mjx
    return mjx


def _mjx_function(mjm: mujoco.MjModel):
    """The compiled MJX reference function of ``mjm`` for the current x64 setting (cached)."""
    import jax
    import jax.numpy as jnp

    mjx = import_mjx()
    x64 = bool(jax.config.jax_enable_x64)
    per_model = _mjx_functions.setdefault(mjm, {})
    if x64 not in per_model:
        smooth_model = copy.deepcopy(_with_gravity(mjm))
        smooth_model.geom_contype[:] = 0  # no collisions: spares MJX's mesh preprocessing
        smooth_model.geom_conaffinity[:] = 0
        m = mjx.put_model(smooth_model)
        bodies = jnp.arange(1, mjm.nbody)

        def smooth(qpos, qvel):
            d = mjx.make_data(m).replace(qpos=qpos, qvel=qvel)
            d = mjx.crb(m, mjx.com_pos(m, mjx.kinematics(m, d)))
            bias = mjx.rne(m, mjx.com_vel(m, d)).qfrc_bias
            gravity = mjx.rne(m, mjx.com_vel(m, d.replace(qvel=jnp.zeros_like(qvel)))).qfrc_bias

            def body_jacobian(b):
                jacp, jacr = mjx.jac(m, d, d.xipos[b], b)
                return jnp.concatenate([jacp, jacr], axis=1).T

            out = {
                "mass_matrix": mjx.full_m(m, d),
                "bias_forces": bias,
                "gravity_forces": gravity,
                "com": d.subtree_com[0],
                "fk_pos": d.xpos,
                "fk_quat": d.xquat,
                "jacobian": jax.vmap(body_jacobian)(bodies),
            }
            if mjm.ntendon:
                t = mjx.transmission(m, mjx.tendon(m, d))
                ten_J = t._impl.ten_J
                t = t.tree_replace({"_impl.ten_velocity": ten_J @ qvel})
                out["tendon_length"] = t.ten_length
                out["tendon_jacobian"] = ten_J
                out["tendon_velocity"] = t._impl.ten_velocity
                out["passive_forces"] = mjx.passive(m, mjx.com_vel(m, t)).qfrc_passive
                if mjm.nu:
                    out["actuator_moment"] = t._impl.actuator_moment
            return out

        dtype = jnp.zeros(0).dtype
        per_model[x64] = (
            jax.jit(smooth)
            .lower(jax.ShapeDtypeStruct((mjm.nq,), dtype), jax.ShapeDtypeStruct((mjm.nv,), dtype))
            .compile(compiler_options=_MJX_COMPILER_OPTIONS)
        )
    return per_model[x64]


def mjx_reference(mjm: mujoco.MjModel, qpos: np.ndarray, qvel: np.ndarray) -> dict:
    """Reference quantities (keys as :func:`mujoco_reference`) from MJX (``mujoco.mjx``).

    Uses ``mjx.kinematics``, ``com_pos``, ``crb``, ``com_vel``, ``rne``, ``full_m`` and ``jac``
    (with tendons also ``tendon``, ``transmission`` and ``passive``),
    jit-compiled once per model object (compiling takes seconds to tens of seconds; the model's
    numbers are baked in, so a model changed after the first call needs a new object, e.g.
    ``copy.deepcopy``). For float64 results the caller must enable x64 *before* the first call, with
    ``jax.config.update('jax_enable_x64', True)``; otherwise MJX runs in float32 (results are
    still returned as float64 numpy arrays, with float32 accuracy).
    """
    import jax.numpy as jnp

    dtype = jnp.zeros(0).dtype
    out = _mjx_function(mjm)(jnp.asarray(qpos, dtype), jnp.asarray(qvel, dtype))
    return {k: np.asarray(v, dtype=np.float64) for k, v in out.items()}


ACTUATION_KEYS = ("actuator_force", "qfrc_actuator")
"""The keys of the actuation references."""


def mujoco_actuation_reference(mjm: mujoco.MjModel, qpos: np.ndarray, qvel: np.ndarray,
                               ctrl: np.ndarray, act: np.ndarray) -> dict:
    """MuJoCo C's ``actuator_force`` and ``qfrc_actuator`` after ``mj_forward`` at
    (``qpos``, ``qvel``, ``ctrl``, ``act``)."""
    d = mujoco.MjData(mjm)
    d.qpos[:], d.qvel[:], d.ctrl[:], d.act[:] = qpos, qvel, ctrl, act
    mujoco.mj_forward(mjm, d)
    return {"actuator_force": d.actuator_force.copy(), "qfrc_actuator": d.qfrc_actuator.copy()}


def mjx_actuation_reference(mjm: mujoco.MjModel, qpos: np.ndarray, qvel: np.ndarray,
                            ctrl: np.ndarray, act: np.ndarray) -> dict:
    """MJX's ``actuator_force`` and ``qfrc_actuator`` (``mjx.fwd_position``,
    ``fwd_velocity``, ``fwd_actuation``; collisions off), jit-compiled once per model object
    and x64 setting as :func:`mjx_reference`. MJX does not implement ``actearly``: a model
    with it raises ``NotImplementedError``."""
    import jax
    import jax.numpy as jnp

    if np.any(mjm.actuator_actearly):
        raise NotImplementedError("MJX does not implement actuator actearly")
    mjx = import_mjx()
    x64 = bool(jax.config.jax_enable_x64)
    per_model = _mjx_actuation_functions.setdefault(mjm, {})
    if x64 not in per_model:
        m_copy = copy.deepcopy(mjm)
        m_copy.geom_contype[:] = 0
        m_copy.geom_conaffinity[:] = 0
        m = mjx.put_model(m_copy)

        def forces(qpos, qvel, ctrl, act):
            d = mjx.make_data(m).replace(qpos=qpos, qvel=qvel, ctrl=ctrl, act=act)
            d = mjx.fwd_actuation(m, mjx.fwd_velocity(m, mjx.fwd_position(m, d)))
            return {"actuator_force": d.actuator_force, "qfrc_actuator": d.qfrc_actuator}

        dtype = jnp.zeros(0).dtype
        shapes = [jax.ShapeDtypeStruct((n,), dtype) for n in (mjm.nq, mjm.nv, mjm.nu, mjm.na)]
        per_model[x64] = (jax.jit(forces).lower(*shapes)
                          .compile(compiler_options=_MJX_COMPILER_OPTIONS))
    dtype = jnp.zeros(0).dtype
    out = per_model[x64](*(jnp.asarray(x, dtype) for x in (qpos, qvel, ctrl, act)))
    return {k: np.asarray(v, dtype=np.float64) for k, v in out.items()}


# ---------------------------------------------------------------------------------------------
# Pinocchio
# ---------------------------------------------------------------------------------------------


def _joint_name(mjm: mujoco.MjModel, j: int) -> str:
    return mjm.joint(j).name or f"joint{j}"


def pinocchio_model_from_mjmodel(mjm: mujoco.MjModel):
    """Build a ``pinocchio.Model`` equal to a compiled MuJoCo model, from its arrays.

    Bodies are taken in MuJoCo order. Each MuJoCo joint becomes one Pinocchio joint, named as in
    MuJoCo (unnamed joint ``j``: ``"joint{j}"``): free -> FreeFlyer, ball -> Spherical, hinge ->
    RevoluteUnaligned, slide -> PrismaticUnaligned, with its frame at the joint anchor
    ``jnt_pos`` and the body frame at ``-jnt_pos`` from it, reproducing MuJoCo's rotation about
    the anchor. Several joints of one body are chained; the intermediate joints carry no inertia.
    Hinge and slide coordinates are ``q_mj - qpos0`` (MuJoCo rotates / translates by that).
    The body inertia (``body_mass``, ``body_ipos``, ``body_inertia`` in the ``body_iquat``
    frame) goes on the body's last joint (on the parent's for jointless bodies), armature into
    ``model.armature``, gravity from ``opt.gravity``. Every MuJoCo body ``b > 0`` gets a BODY
    frame with its name (``"body{b}"`` if unnamed) at its MuJoCo body frame.
    """
    import pinocchio as pin

    model = pin.Model()
    ipos, iquat = inertial_frames(mjm)
    model.gravity = pin.Motion(np.concatenate([mjm.opt.gravity, np.zeros(3)]))
    # per MuJoCo body: the Pinocchio joint it moves with, the body frame in that joint, its frame
    body_joint, body_placement, body_frame = [0], [pin.SE3.Identity()], [0]
    for b in range(1, mjm.nbody):
        parent = mjm.body_parentid[b]
        placement = body_placement[parent] * pin.SE3(
            _rotation(mjm.body_quat[b]), mjm.body_pos[b].copy()
        )
        joint = body_joint[parent]
        for j in range(mjm.body_jntadr[b], mjm.body_jntadr[b] + mjm.body_jntnum[b]):
            jtype, anchor = int(mjm.jnt_type[j]), mjm.jnt_pos[j].copy()
            if jtype == _FREE:
                jmodel, anchor = pin.JointModelFreeFlyer(), np.zeros(3)
                placement = pin.SE3.Identity()  # MuJoCo ignores the body pose of free bodies
            elif jtype == _BALL:
                jmodel = pin.JointModelSpherical()
            elif jtype == _HINGE:
                jmodel = pin.JointModelRevoluteUnaligned(mjm.jnt_axis[j].copy())
            else:
                jmodel = pin.JointModelPrismaticUnaligned(mjm.jnt_axis[j].copy())
            joint = model.addJoint(
                joint, jmodel, placement * pin.SE3(np.eye(3), anchor), _joint_name(mjm, j)
            )
            placement = pin.SE3(np.eye(3), -anchor)
        principal = _rotation(iquat[b])
        inertia_at_com = principal @ np.diag(mjm.body_inertia[b]) @ principal.T
        model.appendBodyToJoint(
            joint, pin.Inertia(float(mjm.body_mass[b]), ipos[b].copy(), inertia_at_com),
            placement,
        )
        name = mjm.body(b).name or f"body{b}"
        frame = model.addBodyFrame(name, joint, placement, body_frame[parent])
        body_joint.append(joint)
        body_placement.append(placement)
        body_frame.append(frame)
    model.armature = mjm.dof_armature.copy()  # joints were added in MuJoCo's dof order
    return model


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
            pid = pin_model.getJointId(_joint_name(mjm, j))
            if pid >= pin_model.njoints:
                raise InputError(f"joint '{_joint_name(mjm, j)}' is not in the Pinocchio model")
        pin_nq, pin_nv = pin_model.nqs[pid], pin_model.nvs[pid]
        expect = {_FREE: (7, 6), _BALL: (4, 3)}.get(kind, (1, 1))
        unbounded = kind == _HINGE and (pin_nq, pin_nv) == (2, 1)
        if (pin_nq, pin_nv) != expect and not unbounded:
            raise InputError(
                f"joint '{_joint_name(mjm, j)}': Pinocchio joint {pin_model.names[pid]} has "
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
            v[pb : pb + 3] = _rotation(qpos[a + 3 : a + 7]).T @ qvel[b : b + 3]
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
            qvel[b : b + 3] = _rotation(qpos[a + 3 : a + 7]) @ v[pb : pb + 3]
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
            t[b : b + 3, pb : pb + 3] = _rotation(qpos[a + 3 : a + 7])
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
            t_dot[b : b + 3, pb : pb + 3] = _rotation(qpos[a + 3 : a + 7]) @ _skew(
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


def urdf_with_inertias(urdf: str, mjm: mujoco.MjModel, links) -> str:
    """The URDF text of the file ``urdf`` with the ``<inertial>`` of each link in ``links``
    replaced by the compiled model's body of that name (mass kg, CoM and tensor in the link
    frame, kg m²): the URDF of a model whose inertias :func:`jaxsim.load.load_mjmodel`
    repaired, for a reference that parses URDF itself."""
    import xml.etree.ElementTree as ET

    tree = ET.parse(urdf)
    by_name = {link.get("name"): link for link in tree.getroot().iter("link")}
    ipos, iquat = inertial_frames(mjm)
    for name in links:
        b = mjm.body(name).id
        rot = np.zeros(9)
        mujoco.mju_quat2Mat(rot, iquat[b])
        rot = rot.reshape(3, 3)
        tensor = rot @ np.diag(mjm.body_inertia[b]) @ rot.T
        link = by_name[name]
        for old in link.findall("inertial"):
            link.remove(old)
        inertial = ET.SubElement(link, "inertial")
        ET.SubElement(inertial, "origin", xyz=" ".join(repr(float(x)) for x in ipos[b]),
                      rpy="0 0 0")
        ET.SubElement(inertial, "mass", value=repr(float(mjm.body_mass[b])))
        ET.SubElement(inertial, "inertia", **{
            k: repr(float(tensor[i, j])) for k, (i, j) in (
                ("ixx", (0, 0)), ("ixy", (0, 1)), ("ixz", (0, 2)), ("iyy", (1, 1)),
                ("iyz", (1, 2)), ("izz", (2, 2)))})
    return ET.tostring(tree.getroot(), encoding="unicode")


def _pinocchio_setup(mjm: mujoco.MjModel, urdf: str | None, repaired=()):
    """Cached (model, data, layout, body frame ids) for ``mjm`` and its optional URDF source
    (with the inertias of the ``repaired`` links taken from ``mjm``)."""
    import pinocchio as pin

    per_model = _pinocchio_models.setdefault(mjm, {})
    key = (urdf, tuple(repaired))
    if key not in per_model:
        if urdf is None:
            model = pinocchio_model_from_mjmodel(mjm)
        else:
            free = any(int(t) == _FREE for t in mjm.jnt_type)
            text = urdf_with_inertias(urdf, mjm, repaired) if repaired else None
            build = (lambda *a: pin.buildModelFromXML(text, *a)) if text else (
                lambda *a: pin.buildModelFromUrdf(urdf, *a))
            model = build(pin.JointModelFreeFlyer()) if free else build()
            model.gravity = pin.Motion(np.concatenate([mjm.opt.gravity, np.zeros(3)]))
        frames = []
        for b in range(1, mjm.nbody):
            name = mjm.body(b).name or f"body{b}"
            if not model.existFrame(name, pin.FrameType.BODY):
                raise InputError(f"body '{name}' has no Pinocchio body frame")
            frames.append(model.getFrameId(name, pin.FrameType.BODY))
        per_model[key] = (model, model.createData(), pinocchio_layout(mjm, model), frames)
    return per_model[key]


def pinocchio_reference(
    mjm: mujoco.MjModel, qpos: np.ndarray, qvel: np.ndarray, urdf: str | None = None,
    repaired=(),
) -> dict:
    """Reference quantities (keys as :func:`mujoco_reference`) from Pinocchio, in MuJoCo's layout.

    Args:
      mjm: the compiled model; its bodies and joints are matched to Pinocchio's by name.
      qpos, qvel: the state, MuJoCo layout.
      urdf: path of the URDF ``mjm`` was loaded from. Given, Pinocchio parses the URDF itself
        (``buildModelFromUrdf``, with a free-flyer root when ``mjm`` has a free joint), an
        independent reference; else the Pinocchio model is :func:`pinocchio_model_from_mjmodel`.
      repaired: links of the URDF whose inertias the loader repaired
        (:attr:`jaxsim.load.LoadedModel.repaired`): Pinocchio parses the URDF with those
        links' inertials replaced by ``mjm``'s (:func:`urdf_with_inertias`), so that both
        sides model the same bodies.

    The Pinocchio model is built once per ``mjm`` object and ``urdf`` (cached, like the MJX
    functions). Uses ``crba`` (symmetrized), ``nonLinearEffects``, ``computeGeneralizedGravity``,
    ``centerOfMass`` (plus any mass fixed to the universe, which MuJoCo's ``subtree_com[0]``
    counts), body frame placements and ``LOCAL_WORLD_ALIGNED`` frame Jacobians moved to each
    body's centre of mass as MuJoCo places it (:func:`jaxsim.model.inertial_frames`).
    """
    import pinocchio as pin

    model, data, layout, frames = _pinocchio_setup(mjm, urdf, repaired)
    ipos, _ = inertial_frames(mjm)
    qpos, qvel = np.asarray(qpos, float), np.asarray(qvel, float)
    q, v = mujoco_to_pinocchio_state(layout, qpos, qvel)
    t = velocity_map(layout, qpos)
    mass_matrix_pin = pin.crba(model, data, q)
    mass_matrix_pin = np.triu(mass_matrix_pin) + np.triu(mass_matrix_pin, 1).T
    bias_pin = pin.nonLinearEffects(model, data, q, v).copy()
    gravity_pin = pin.computeGeneralizedGravity(model, data, q).copy()

    com_moving = pin.centerOfMass(model, data, q).copy()
    mass_moving, fixed = data.mass[0], model.inertias[0]
    com = (mass_moving * com_moving + fixed.mass * fixed.lever) / (mass_moving + fixed.mass)

    pin.computeJointJacobians(model, data, q)
    pin.updateFramePlacements(model, data)
    fk_pos, fk_quat = np.zeros((mjm.nbody, 3)), np.zeros((mjm.nbody, 4))
    fk_quat[0, 0] = 1.0
    jacobian = np.zeros((mjm.nbody - 1, 6, mjm.nv))
    for b, fid in enumerate(frames, start=1):
        placement = data.oMf[fid]
        fk_pos[b] = placement.translation
        fk_quat[b] = _quat_wxyz(placement.rotation)
        # (6, nv); Pinocchio's Python binding returns a one-dof model's Jacobian as (6,)
        j_frame = pin.getFrameJacobian(model, data, fid, pin.LOCAL_WORLD_ALIGNED).reshape(6, -1)
        offset = placement.rotation @ ipos[b]
        j_com = np.vstack([j_frame[:3] - _skew(offset) @ j_frame[3:], j_frame[3:]])
        jacobian[b - 1] = j_com @ t.T
    return {
        "mass_matrix": t @ mass_matrix_pin @ t.T,
        "bias_forces": bias_pinocchio_to_mujoco(layout, qpos, qvel, bias_pin, mass_matrix_pin),
        "gravity_forces": t @ gravity_pin,
        "com": com,
        "fk_pos": fk_pos,
        "fk_quat": fk_quat,
        "jacobian": jacobian,
    }


# ---------------------------------------------------------------------------------------------
# Comparison
# ---------------------------------------------------------------------------------------------


def compare(ours: dict, theirs: dict) -> dict[str, float]:
    """Relative error per common key: ‖ours − theirs‖_F / max(‖theirs‖_F, 1e-9).

    Keys ending in ``quat`` hold quaternions (..., 4), compared up to sign: per row the nearer of
    ``q`` and ``-q`` is used.
    """
    errors = {}
    for key in ours.keys() & theirs.keys():
        a, b = np.asarray(ours[key], float), np.asarray(theirs[key], float)
        if key.endswith("quat"):
            flip = np.linalg.norm(a - b, axis=-1) > np.linalg.norm(a + b, axis=-1)
            a = np.where(flip[..., None], -a, a)
        errors[key] = float(np.linalg.norm(a - b) / max(np.linalg.norm(b), 1e-9))
    return errors
