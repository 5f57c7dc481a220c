"""Whole-trajectory comparison of a fit with its recorded motion, for reports and run
files: our single-shooting trajectory at given parameter values
(:func:`simulate_recording`), the contact points' penetration, the whole-motion
:func:`mismatch`, and the windowed :func:`window_mismatch` read from the fit's residual."""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from jaxsim import integrate, kinematics, sim, spatial
from jaxsim import params as params_lib
from jaxsim import terrain as terrain_lib
from jaxsim.identify.residual import ANGLE_LENGTH, replay_controller
from jaxsim.identify.setup import Setup, recording_list
from jaxsim.recording import Recording


def _log_with_depth(model, scene, state, info):
    out = sim.standard_log(model, scene, state, info)
    out["depth"] = (jnp.zeros((0,), state.qpos.dtype) if info.contact is None
                    else info.contact.depth)
    return out


@functools.partial(jax.jit, static_argnames=("n", "dt", "integrator", "control_every"))
def _single_shooting(model, scene, state, ctrl, *, n: int, dt: float, integrator: str,
                     control_every: int):
    """The log at ``state`` and ``(health, logs)`` of ``n`` samples of ``control_every``
    steps from it, the commands ``ctrl`` (n, nu) held per sample (``None``: none). One
    program per shape: the parameters are the model's and scene's leaves."""
    kw = {}
    if ctrl is not None:
        kw = dict(controller=replay_controller, controller_params=ctrl,
                  controller_state=jnp.zeros((), jnp.int32))
    _, info = integrate.step(model, scene, state, jnp.zeros(model.topo.nu), 0.0, integrator)
    first = _log_with_depth(model, scene, state, info)
    _, _, health, logs = integrate.rollout(model, scene, state, n, dt=dt,
                                           integrator=integrator,
                                           control_every=control_every,
                                           log=_log_with_depth, **kw)
    return first, health, logs


def simulate_recording(setup: Setup, rec: Recording, values: dict) -> dict:
    """Our whole trajectory (single shooting) from the recording's first sample with the
    parameters ``values``: run-file arrays (:func:`jaxsim.sim.run_arrays`) at the
    recording's sample times, plus ``depth`` (T, P) m, the contact points' penetration."""
    model, scene = params_lib.apply(setup.model, setup.scene,
                                    {k: jnp.asarray(v) for k, v in values.items()})
    st = integrate.initial_state(model, scene, rec.qpos[0], rec.qvel[0], rec.time[0])
    ctrl = None if rec.ctrl is None else jnp.asarray(rec.ctrl[:-1])
    first, health, logs = _single_shooting(model, scene, st, ctrl, n=len(rec.time) - 1,
                                           dt=setup.dt, integrator=setup.settings.integrator,
                                           control_every=setup.substeps)
    first = {k: np.asarray(v) for k, v in first.items()}
    logs = {k: np.asarray(v) for k, v in logs.items()}
    logs = {k: np.concatenate([first[k][None], logs[k]], 0) for k in logs}
    depth = logs.pop("depth")
    arrays = sim.run_arrays(rec.loaded, logs, health)
    arrays["depth"] = depth
    if rec.ctrl is not None:
        arrays["ctrl"] = rec.ctrl
    return arrays


@jax.jit
def _contact_depth(model, scene, qpos):
    """Penetration (T, P) m of the contact points of ``scene`` at each configuration of
    ``qpos`` (T, nq); one program per model structure and shape."""
    pts = scene.points
    b = np.asarray(pts.body, int)

    def depth(q):
        kin = kinematics.forward_kinematics(model, q)
        centre = kin.body_pos[b] + spatial.mv(kin.body_rot[b], pts.pos)
        hit = terrain_lib.query(scene.terrain, kin.body_pos, kin.body_rot, centre)
        return hit.depth + pts.radius

    return jax.vmap(depth)(qpos)


def recording_depth(setup: Setup, rec: Recording) -> np.ndarray:
    """Penetration (T, P) m of our contact points at the recording's configurations."""
    return np.asarray(_contact_depth(setup.model, setup.scene, jnp.asarray(rec.qpos)))


def settle_time(time, height, tol: float = 1e-3) -> float:
    """First time after which ``height`` stays within ``tol`` (m) of its final value (s)."""
    off = np.flatnonzero(np.abs(height - height[-1]) > tol)
    return float(time[0] if not len(off) else time[min(off[-1] + 1, len(time) - 1)])


def mismatch(setup: Setup, rec: Recording, ours: dict) -> dict:
    """Whole-trajectory differences of ``ours`` (:func:`simulate_recording`) from the
    recording: base height RMS (m), base orientation RMS (rad), joint RMS (rad), peak
    penetration of each (m) and settle time of the base height of each (s)."""
    q, qr = ours["qpos"], rec.qpos
    out = {}
    if setup.lin_q.size:
        z = setup.lin_q[0, 2]
        out["base_height_rms_m"] = float(np.sqrt(np.mean((q[:, z] - qr[:, z]) ** 2)))
        out["settle_time_s"] = settle_time(rec.time, q[:, z])
        out["settle_time_reference_s"] = settle_time(rec.time, qr[:, z])
    if setup.rot_q.size:
        i = setup.rot_q[0]
        dq = spatial.quat_mul(spatial.quat_conj(jnp.asarray(qr[:, i])), jnp.asarray(q[:, i]))
        ang = np.linalg.norm(np.asarray(jax.vmap(spatial.so3_log_quat)(dq)), axis=-1)
        out["base_orientation_rms_rad"] = float(np.sqrt(np.mean(ang ** 2)))
    if setup.hinge_q.size:
        h = setup.hinge_q
        out["joint_rms_rad"] = float(np.sqrt(np.mean((q[:, h] - qr[:, h]) ** 2)))
    if setup.scene.points is not None:
        out["peak_penetration_m"] = float(np.max(ours["depth"]))
        out["peak_penetration_reference_m"] = float(np.max(recording_depth(setup, rec)))
    return out


def window_mismatch(setup: Setup, r, contact_free=None) -> dict:
    """The fit's own measure of the difference, from its residual ``r`` (m,)
    (:func:`residual_fn`): RMS over every window sample of the base height (m), base
    orientation (rad) and joints (rad), each window simulated from the recording's state at
    its start. Unlike :func:`mismatch`, errors do not compound over the whole motion (a
    falling humanoid amplifies a small early difference into a different fall).

    ``contact_free``: (windows, samples per window) bool, the compared samples reached
    without any contact point of the recording touching since their window's start
    (:func:`contact_free_samples`); adds the same figures over those samples alone
    (``contact_free``, with their count ``samples``): the part of the mismatch that no
    contact law can explain."""
    k, nr, nh = setup.lin_q.shape[0], setup.rot_q.shape[0], setup.hinge_q.size
    width = 3 * k + 3 * nr + nh
    r = np.asarray(r, np.float64)
    samples = r.size // (width + 3 * setup.settings.use_force)  # force (3 each) follows
    pose = r[: samples * width].reshape(samples, width)
    rms = lambda a: float(np.sqrt(np.mean(a ** 2)))

    def figures(rows):
        out = {}
        if k:
            out["base_height_rms_m"] = rms(rows[:, 2])
        if nr:
            out["base_orientation_rms_rad"] = rms(np.linalg.norm(
                rows[:, 3 * k:3 * k + 3], axis=1) / ANGLE_LENGTH)
        if nh:
            out["joint_rms_rad"] = rms(rows[:, 3 * k + 3 * nr:] / ANGLE_LENGTH)
        return out

    out = figures(pose)
    if contact_free is not None:
        free = np.asarray(contact_free, bool).reshape(-1)
        out["contact_free"] = {"samples": int(free.sum()),
                               **(figures(pose[free]) if free.any() else {})}
    return out


def contact_free_samples(setup: Setup, recs) -> np.ndarray:
    """(windows, W) bool for the fit's windows of ``recs`` (a :class:`Recording` or a
    list, windows in :func:`residual_fn`'s order; W samples compared per window): whether
    no contact point of the recording has penetrated from the window's start up to and
    including that sample (all ``True`` for a model without contact points)."""
    W = setup.length
    parts = []
    for rec in recording_list(recs):
        starts = np.arange(0, len(rec.time) - W, W)
        if setup.scene.points is None:
            parts.append(np.ones((len(starts), W), bool))
            continue
        touching = np.max(recording_depth(setup, rec), axis=1) > 0.0
        parts.append(np.stack([~np.cumsum(touching[s:s + W + 1])[1:].astype(bool)
                               for s in starts]))
    return np.concatenate(parts)

