"""Synthetic recordings: motions we simulate with known contact parameters, to check that a
fit recovers them (``jaxsim tune impedance --synthetic``), and noisy copies of a recording.

The box and slide models are ``assets/box_drop.xml`` and ``assets/box_slope.xml``; the
humanoid case uses the built-in humanoid."""

from __future__ import annotations

import dataclasses
import functools
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from jaxsim import integrate, spatial
from jaxsim.identify.residual import ANGLE_LENGTH
from jaxsim.identify.setup import base_scene, coordinate_groups
from jaxsim.load import LoadedModel, load_mjmodel
from jaxsim.model import from_mjmodel
from jaxsim.recording import Recording
from jaxsim.tune import TuneInputError

ASSETS = Path(__file__).resolve().parents[2] / "assets"
BOX_MODELS = {"box": ASSETS / "box_drop.xml", "slide": ASSETS / "box_slope.xml"}
"""The MJCF files of the box cases: a 1 kg box on a flat floor, and on a 30° slope."""

SYNTHETIC_CASES = ("box", "humanoid", "slide")
"""The ``--synthetic`` cases: a box dropped 5–10 cm that bounces and settles; the
built-in humanoid dropped 3 cm onto its feet, its joints held by a PD controller; a box
set 1 mm above a 30° slope and launched down it at 0.3 m/s, sliding on μd all the way
(this reveals μd; μs is held at 1.1, above every start of μd up to 3x the truth); its
held-out motion is launched up the slope at 0.4 m/s, stops within 0.06 s and sticks."""

SYNTHETIC_TRUTH = {
    "box": {"stiffness": 1.5e4, "damping": 20.0},
    "humanoid": {"stiffness": 6.0e4, "damping": 700.0},
    "slide": {"stiffness": 2.0e4, "damping": 60.0, "mu_dynamic": 0.35},
}
"""Parameter values the synthetic recordings are generated with (per contact point)."""
SYNTHETIC_FIXED = {"slide": {"mu_static": 1.1}, "box": {"mu_static": 0.8, "mu_dynamic": 0.6},
                   "humanoid": {"mu_static": 1.0, "mu_dynamic": 0.8}}
"""Contact values the synthetic cases hold fixed (not fitted)."""

RECORDING_INTEGRATOR = "rk4"
RECORDING_DT = 1e-4
"""The synthetic recordings are simulated with RK4 at 0.1 ms and sampled every 1 ms: not
the step of the fit (RK4 at 0.25 ms by default). The fit's own discretisation error shows
as a bias of the fitted values; ``experiments/identification_step_bias.py`` measures it
per step and integrator."""
SAMPLE_DT = 1e-3
HOLD_KP, HOLD_KD = 400.0, 8.0
"""The humanoid case's joint PD (N m/rad, N m s/rad) holding the keyframe pose."""


def synthetic_model(case: str) -> LoadedModel:
    """The model of a synthetic case: the box on a floor or on a 30° slope
    (:data:`BOX_MODELS`), or the built-in humanoid."""
    if case == "humanoid":
        return load_mjmodel("humanoid")
    return load_mjmodel(str(BOX_MODELS[case]))


def synthetic_start(case: str, loaded: LoadedModel, variant: int = 0):
    """Start state ``(qpos (nq,), qvel (nv,))`` of a synthetic case's recording (variant 0)
    or held-out motion (variant 1); the box and the slide start 1 mm or more above the
    ground, the box on the slope with its bottom parallel to it."""
    mjm = loaded.mjmodel
    if case == "humanoid":
        q = np.array(mjm.key_qpos[0], np.float64)
        q[2] += (0.03, 0.05)[variant]
        v = np.zeros(mjm.nv)
        v[3:6] = ((0.0, 0.0, 0.0), (0.1, -0.15, 0.05))[variant]
        return q, v
    q = np.array(mjm.qpos0, np.float64)
    if case == "box":
        height, tilt = ((0.06, 0.0), (0.1, 0.25))[variant]
        q[2] = 0.05 + height
        q[3:7] = [np.cos(tilt / 2), np.sin(tilt / 2) * 0.6, np.sin(tilt / 2) * 0.8, 0.0]
        v = np.zeros(mjm.nv)
        v[0] = (0.0, 0.3)[variant]
        return q, v
    # slide: on the 30° plane (normal (sin θ, 0, cos θ)), 1 mm above it, moving along it
    # (down-slope direction (cos θ, 0, -sin θ))
    th = np.pi / 6
    n = np.array([np.sin(th), 0.0, np.cos(th)])
    x = (0.0, 0.2)[variant]
    on_plane = np.array([x, 0.0, -np.tan(th) * x])
    q[:3] = on_plane + (0.05 + 1e-3) * n
    q[3:7] = [np.cos(th / 2), 0.0, np.sin(th / 2), 0.0]
    v = np.zeros(mjm.nv)
    v[:3] = (0.3, -0.4)[variant] * np.array([np.cos(th), 0.0, -np.sin(th)])
    return q, v


def _hold_commands(model, q_hold, qpos, qvel):
    """The humanoid case's joint PD commands (T, nu) at states (T, nq)/(T, nv)."""
    topo = model.topo
    qa = np.array([topo.joint_qadr[j] for j in topo.actuator_joint])
    da = np.array([topo.joint_dadr[j] for j in topo.actuator_joint])
    tau = HOLD_KP * (q_hold[qa] - qpos[..., qa]) - HOLD_KD * qvel[..., da]
    return tau / model.actuator_gear


def _record_log(model, scene, state, info):
    return state.qpos, state.qvel, info.contact.force


def _hold_sensors(model, scene, state, info, key):
    return state.qpos, state.qvel


@functools.partial(jax.jit, static_argnames=("n", "dt", "integrator", "control_every"))
def _record(model, scene, state, q_hold, *, n: int, dt: float, integrator: str,
            control_every: int):
    """``(health, (qpos (n, nq), qvel (n, nv), contact force (n, P, 3) N))`` of ``n``
    samples of ``control_every`` steps of ``dt`` (s) from ``state``; ``q_hold`` (nq,): the
    pose the joints' PD holds (:func:`_hold_commands`, once per sample), ``None``: no
    commands. One program per model structure and shape: the model's values are
    arguments."""
    kw = {}
    if q_hold is not None:
        def hold(params, ref, sensed, cs):
            qpos, qvel = sensed
            return _hold_commands(model, params, qpos, qvel), cs

        kw = dict(controller=hold, controller_params=q_hold, sensors=_hold_sensors)
    _, _, health, logs = integrate.rollout(model, scene, state, n, dt=dt,
                                           integrator=integrator, control_every=control_every,
                                           log=_record_log, **kw)
    return health, logs


def synthetic_recording(case: str, duration: float | None = None, variant: int = 0, *,
                        integrator: str = RECORDING_INTEGRATOR, dt: float = RECORDING_DT
                        ) -> Recording:
    """The recording of a synthetic ``case`` (:data:`SYNTHETIC_CASES`) with the contact law
    :data:`SYNTHETIC_TRUTH`, simulated by ``integrator`` at step ``dt`` (s; default
    :data:`RECORDING_INTEGRATOR` at :data:`RECORDING_DT`, ``dt`` dividing
    :data:`SAMPLE_DT`) and sampled every :data:`SAMPLE_DT`. ``variant`` 1 is a held-out
    start (higher drop, tilt, spin, initial speed) for checking a fit on a motion it did
    not see."""
    if case not in SYNTHETIC_CASES:
        raise TuneInputError(f"unknown synthetic case {case!r}: use one of "
                             f"{', '.join(SYNTHETIC_CASES)}")
    loaded = synthetic_model(case)
    duration = duration or {"box": 0.8, "humanoid": 0.6, "slide": 0.5}[case]
    params = {"contact": {**SYNTHETIC_TRUTH[case], **SYNTHETIC_FIXED[case]}}
    model, scene = base_scene(loaded, params)
    q0, v0 = synthetic_start(case, loaded, variant)
    sub = round(SAMPLE_DT / dt)
    if sub < 1 or abs(sub * dt - SAMPLE_DT) > 1e-9 * SAMPLE_DT:
        raise TuneInputError(f"a synthetic reference's step {dt:g} s must divide its sample "
                             f"interval {SAMPLE_DT:g} s")
    n = round(duration / SAMPLE_DT)
    st = integrate.initial_state(model, scene, q0, v0)
    q_hold = (jnp.asarray(loaded.mjmodel.key_qpos[0], jnp.float64) if case == "humanoid"
              else None)
    health, (q, v, f) = _record(model, scene, st, q_hold, n=n, dt=dt, integrator=integrator,
                                control_every=sub)
    if bool(health.diverged):
        raise RuntimeError(f"the synthetic {case} reference diverged")
    qpos = np.concatenate([q0[None], np.asarray(q)], 0)
    qvel = np.concatenate([v0[None], np.asarray(v)], 0)
    f = np.asarray(f)
    force = np.concatenate([f[:1], f], 0)
    ctrl = None
    if case == "humanoid":
        ctrl = np.asarray(_hold_commands(model, np.asarray(loaded.mjmodel.key_qpos[0]),
                                         qpos, qvel))
    return Recording(loaded, np.arange(n + 1) * SAMPLE_DT, qpos, qvel, ctrl, force,
                     f"synthetic:{case}" + (f":variant{variant}" if variant else ""))


def noisy_recording(rec: Recording, sigma: float, seed: int) -> Recording:
    """``rec`` with independent Gaussian noise on every ``qpos`` sample, of the residual's
    scale: ``sigma`` (m) on free-body positions, ``sigma / ANGLE_LENGTH`` (rad) on every
    axis of the rotation of free/ball joints (the quaternion turned by it) and on
    hinge/slide coordinates; ``qvel`` and the rest unchanged. ``seed``: the noise draw."""
    rng = np.random.default_rng(seed)
    lin, rot, hinge = coordinate_groups(from_mjmodel(rec.loaded.mjmodel))
    q = np.array(rec.qpos, np.float64)
    T = len(q)
    if lin.size:
        q[:, lin.reshape(-1)] += sigma * rng.standard_normal((T, lin.size))
    for idx in rot:
        turn = jax.vmap(spatial.so3_exp_quat)(jnp.asarray(
            (sigma / ANGLE_LENGTH) * rng.standard_normal((T, 3))))
        q[:, idx] = np.asarray(jax.vmap(spatial.quat_mul)(jnp.asarray(q[:, idx]), turn))
    if hinge.size:
        q[:, hinge] += (sigma / ANGLE_LENGTH) * rng.standard_normal((T, hinge.size))
    return dataclasses.replace(rec, qpos=q, source=f"{rec.source}+noise({sigma:g} m, "
                                                   f"seed {seed})")

