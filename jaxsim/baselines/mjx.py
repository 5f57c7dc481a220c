"""Baseline dynamics from MJX (``mujoco.mjx``): the smooth quantities of one state and the
actuation, each a program jit-compiled once per model object (keys as
:func:`jaxsim.baselines.mujoco_c.mujoco_baseline`)."""

from __future__ import annotations

import copy
import weakref

import mujoco
import numpy as np

from jaxsim.baselines.mujoco_c import with_gravity


MJX_COMPILER_OPTIONS = {
    "xla_llvm_disable_expensive_passes": True,
}
"""The XLA CPU options the MJX baseline programs are compiled with. A baseline is evaluated
a few dozen times, so compile time matters more than run time, but not at any price: XLA's
backend optimisation level 0 makes some models' MJX pipeline run 100x slower
(example-robot-data's panda, a 9-body chain: 63 s per state instead of 0.65 s, while
compiling no faster), so only LLVM's expensive passes are skipped."""


def import_mjx():
    """``mujoco.mjx``, imported with whatever it prints while importing sent to stderr (its
    optional warp backend reports a missing package on stdout), so that a command's stdout
    holds only its own output (``--json``)."""
    import contextlib
    import sys

    with contextlib.redirect_stdout(sys.stderr):
        from mujoco import mjx
    return mjx


_mjx_functions: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()
_mjx_actuation_functions: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def mjx_baseline_program(mjm: mujoco.MjModel, compiler_options: dict | None = None):
    """The compiled MJX program ``(qpos (nq,), qvel (nv,)) -> dict`` of :func:`mjx_baseline`'s
    quantities of ``mjm`` at the current x64 setting, compiled with the XLA CPU
    ``compiler_options`` (default :data:`MJX_COMPILER_OPTIONS`); cached per model object, x64
    setting and options."""
    import jax
    import jax.numpy as jnp

    mjx = import_mjx()
    x64 = bool(jax.config.jax_enable_x64)
    options = MJX_COMPILER_OPTIONS if compiler_options is None else compiler_options
    key = (x64, tuple(sorted(options.items())))
    per_model = _mjx_functions.setdefault(mjm, {})
    if key not in per_model:
        smooth_model = copy.deepcopy(with_gravity(mjm))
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
        per_model[key] = (
            jax.jit(smooth)
            .lower(jax.ShapeDtypeStruct((mjm.nq,), dtype), jax.ShapeDtypeStruct((mjm.nv,), dtype))
            .compile(compiler_options=dict(options))
        )
    return per_model[key]


def mjx_baseline(mjm: mujoco.MjModel, qpos: np.ndarray, qvel: np.ndarray) -> dict:
    """Baseline quantities (keys as :func:`jaxsim.baselines.mujoco_c.mujoco_baseline`) from MJX
    (``mujoco.mjx``).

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
    out = mjx_baseline_program(mjm)(jnp.asarray(qpos, dtype), jnp.asarray(qvel, dtype))
    return {k: np.asarray(v, dtype=np.float64) for k, v in out.items()}


def mjx_actuation_baseline(mjm: mujoco.MjModel, qpos: np.ndarray, qvel: np.ndarray,
                            ctrl: np.ndarray, act: np.ndarray) -> dict:
    """MJX's ``actuator_force`` and ``qfrc_actuator`` (``mjx.fwd_position``,
    ``fwd_velocity``, ``fwd_actuation``; collisions off), jit-compiled once per model object
    and x64 setting as :func:`mjx_baseline`. MJX does not implement ``actearly``: a model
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
                          .compile(compiler_options=MJX_COMPILER_OPTIONS))
    dtype = jnp.zeros(0).dtype
    out = per_model[x64](*(jnp.asarray(x, dtype) for x in (qpos, qvel, ctrl, act)))
    return {k: np.asarray(v, dtype=np.float64) for k, v in out.items()}
