"""When a run counts as diverged, and why.

A rollout is flagged in the loop when its state turns non-finite
(:func:`jaxsim.integrate.rollout`, which freezes it there). A blow-up can also stay finite:
a passive system (:func:`is_passive`) whose energy grows past its early envelope
(:data:`ENERGY_GROWTH`, with the springs' energy of :func:`spring_energy`) or whose
velocity passes :data:`VELOCITY_BOUND`, and any run whose contact points sink deeper than
:data:`SINK_DEPTH`. :func:`blowup_check` finds these in a run's saved logs after the run,
:func:`divergence_reason` from a rollout's reductions inside a traced program (a sweep's
metrics), both with the reasons of :data:`DIVERGED_REASONS`;
:func:`freeze_after_divergence` stops a flagged rollout's saved trajectory where it was
flagged.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from jaxsim import actuator, tendon
from jaxsim.integrate import Health, Scene
from jaxsim.types import JointType, Model

DIVERGED_REASONS = ("", "nonfinite", "energy_growth", "velocity_bound", "sank")
"""Why a rollout counts as diverged (``diverged_reason`` of a run file; "" healthy):
``nonfinite``: a state component became non-finite or exceeded
:data:`jaxsim.integrate.DIVERGENCE_LIMIT` (found in the loop, which freezes the state);
``energy_growth``: a passive system's energy grew past its early envelope
(:data:`ENERGY_GROWTH`);
``velocity_bound``: a passive system's velocity exceeded :data:`VELOCITY_BOUND`;
``sank``: a contact point went deeper than :data:`SINK_DEPTH` into the terrain (any run)."""
SINK_DEPTH = 0.05
"""Penetration (m) of a contact point beyond which a run has sunk into the ground: a
soft-contact point this deep pushes K · 5 cm (5 kN at the default K = 1e5 N/m, ten times
the weight of a 50 kg robot on one point), far beyond a resting contact (m g / (n K): the
built-in humanoid walks within about a millimetre); a landing this deep means the contact
is too soft for the body's mass and speed (raise the stiffness), and geometry that passes
through the terrain (soft springs, an explicit step past its bound) goes deeper still.
5 cm is also less than the size of a typical foot or link, so a body cannot pass wholly
under the surface unflagged. Contact spheres count by their surface."""
ENERGY_GROWTH = (0.02, 0.01)
"""``(fraction, J)``: a passive system (no controller, no shoves, no disturbance torques)
cannot gain energy; an explicit step beyond its stable bound makes the energy (kinetic +
gravitational + joint, tendon and limit springs) grow without bound. A run counts as
growing when its energy above the run's minimum exceeds twice its largest value over the
first tenth of the run plus ``fraction · M g · 1 m + J`` (M the total mass): a stable
semi-implicit Euler run, whose energy oscillates within a fixed envelope (wide near the
bound), is not flagged; a drop, whose energy only falls, is not either."""
VELOCITY_BOUND = 200.0
"""A passive system with a generalised velocity above this (m/s or rad/s) diverged."""


def is_passive(model: Model, scene: Scene) -> bool:
    """Whether ``model`` in ``scene`` run at zero ctrl without a controller is a passive
    system (no shoves, no disturbance torques, no actuator with a bias or activation: a
    servo pushes at zero ctrl), whose energy cannot grow (:data:`ENERGY_GROWTH`)."""
    servos = any(model.topo.actuator_biased) or model.topo.na > 0
    return scene.shoves is None and _undisturbed(scene.actuator) and not servos


def energy_growth_limit(early_rise, mass, gravity_norm):
    """The energy rise (J) above a run's minimum past which a passive system's energy grew
    (:data:`ENERGY_GROWTH`): twice ``early_rise`` (J, the largest rise over the first
    tenth of the run) plus ``fraction · mass · gravity_norm · 1 m + J`` (kg, m/s²).
    Traceable (numpy or JAX values)."""
    frac, joules = ENERGY_GROWTH
    return 2 * early_rise + frac * mass * gravity_norm + joules


def divergence_reason(nonfinite, energy_rise, early_rise, speed_max, depth_max, mass,
                      gravity_norm, passive):
    """Index into :data:`DIVERGED_REASONS` of a run from its reductions (traceable, any
    shapes that broadcast): ``nonfinite`` the integrator's own flag; ``energy_rise`` (J)
    the largest energy above the run's minimum and ``early_rise`` (J) the largest over its
    first tenth (:func:`energy_growth_limit`, with the total ``mass`` kg and
    ``gravity_norm`` m/s²); ``speed_max`` the largest |qvel| (m/s, rad/s) against
    :data:`VELOCITY_BOUND`; ``depth_max`` (m) the deepest contact point against
    :data:`SINK_DEPTH`. Energy and velocity count only for a ``passive`` system
    (:func:`is_passive`); the first reason in :data:`DIVERGED_REASONS`' order wins."""
    grew = passive & (energy_rise > energy_growth_limit(early_rise, mass, gravity_norm))
    fast = passive & (speed_max > VELOCITY_BOUND)
    sank = depth_max > SINK_DEPTH
    return jnp.select([nonfinite, grew, fast, sank], [1, 2, 3, 4], 0)


def _undisturbed(params) -> bool:
    """Whether actuator parameters apply no disturbance torque."""
    if params is None:
        return True
    return all(not np.any(np.asarray(getattr(params, k)))
               for k in ("dist_const", "dist_amp"))


def blowup_check(model: Model, logs: dict, health: Health, steps_per_save: int,
                 passive: bool, actuator_params=None) -> tuple[Health, np.ndarray]:
    """The divergence record of :func:`jaxsim.sim.simulate`'s logs with the blow-ups that stay finite
    added (energy growth and velocity for a ``passive`` system, sinking for any;
    :data:`DIVERGED_REASONS`).

    ``logs`` hold ``qpos``, ``qvel`` and ``energy`` (J), and ``max_penetration`` (m, the
    deepest contact point; checked against :data:`SINK_DEPTH` where present), saved every
    ``steps_per_save`` physics steps, time after any batch axis. Returns the updated
    :class:`Health` (``first_bad_step``: the physics step of the first saved state past
    the bound) and the reasons, shaped like ``health.diverged``. The energy counts the joint and tendon springs
    and, with ``actuator_params``, the joint- and tendon-limit springs."""
    diverged = np.asarray(health.diverged)
    first = np.asarray(health.first_bad_step).copy()
    checks = {}  # reason -> per-sample flag (..., T), for the step it first holds
    passive = bool(passive and all(k in logs for k in ("qpos", "qvel", "energy"))
                   and np.size(logs["energy"]))
    energy_rise = early_rise = speed_max = depth_max = np.zeros(diverged.shape)
    mass = float(np.sum(np.asarray(model.body_mass)))
    g = float(np.linalg.norm(np.asarray(model.gravity)))
    if passive:
        qpos, qvel = np.asarray(logs["qpos"], float), np.asarray(logs["qvel"], float)
        energy = np.asarray(logs["energy"], float) + np.asarray(
            spring_energy(model, qpos, actuator_params), float)
        above = energy - np.min(energy, axis=-1, keepdims=True)
        n_early = max(1, above.shape[-1] // 10)
        early = np.max(above[..., :n_early], axis=-1, keepdims=True)
        energy_rise, early_rise = np.max(above, axis=-1), early[..., 0]
        speed = np.max(np.abs(qvel), axis=-1)
        speed_max = np.max(speed, axis=-1)
        checks["energy_growth"] = above > energy_growth_limit(early, mass, g)
        checks["velocity_bound"] = speed > VELOCITY_BOUND
    if "max_penetration" in logs and np.size(logs["max_penetration"]):
        depth = np.asarray(logs["max_penetration"], float)
        depth_max = np.max(depth, axis=-1)
        checks["sank"] = depth > SINK_DEPTH
    code = np.asarray(divergence_reason(diverged, energy_rise, early_rise, speed_max,
                                        depth_max, mass, g, passive))
    reasons = np.asarray(DIVERGED_REASONS, dtype=object)[code]
    for why, flag in checks.items():
        hit = reasons == why
        first = np.where(hit, (np.argmax(flag, axis=-1) + 1) * steps_per_save, first)
    flagged = reasons != ""
    return (Health(jnp.asarray(flagged), jnp.asarray(first, jnp.int32)),
            np.asarray(reasons, dtype=str))


def freeze_after_divergence(logs: dict, health: Health, reasons, steps_per_save: int,
                            batched: bool) -> dict:
    """``logs`` with every rollout flagged after the run stopped where it was flagged: each
    saved sample after the one that holds physics step ``health.first_bad_step`` repeats
    that sample (every key with a time axis: the state, energy, contact forces, time).

    ``reasons`` (:data:`DIVERGED_REASONS`, shaped like ``health.diverged``) says which
    rollouts: a blow-up that stays finite (:func:`blowup_check`) is found after the run,
    and without this its saved trajectory would go on past the flag; a ``nonfinite`` one is
    left as it is (the loop has frozen it at its last finite state,
    :func:`jaxsim.integrate.rollout`). ``logs`` hold samples every ``steps_per_save``
    physics steps, time after the batch axis when ``batched``. Returns a new dict (numpy)."""
    first = np.atleast_1d(np.asarray(health.first_bad_step))
    why = np.atleast_1d(np.asarray(reasons, dtype=str))
    diverged = (why != "") & (why != "nonfinite")
    if not np.any(diverged):
        return logs
    lengths = [np.shape(v)[1 if batched else 0] for v in logs.values()
               if np.ndim(v) > int(batched)]
    if not lengths:
        return logs
    T = max(lengths)
    stop = np.where(diverged, np.clip(first // steps_per_save - 1, 0, T - 1), T - 1)
    out = {}
    for key, value in logs.items():
        v = np.asarray(value)
        axis = 1 if batched else 0
        if v.ndim <= axis or v.shape[axis] != T:
            out[key] = value
            continue
        t = np.minimum(np.arange(T)[None, :], stop[:, None])  # (B, T) sample to show
        if batched:
            out[key] = np.take_along_axis(
                v, t.reshape(t.shape + (1,) * (v.ndim - 2)), axis=1)
        else:
            out[key] = v[t[0]]
    return out


def spring_energy(model: Model, qpos, actuator_params=None):
    """Energy (J) per saved state of the hinge and slide joint springs, ½ k (q − q_spring)²,
    of the tendon springs (:func:`jaxsim.tendon.spring_energy`), and with
    ``actuator_params`` of the joint- and tendon-limit springs, ½ k_limit (past the
    limit)². ``qpos`` (..., nq): numpy, or traced inside a JAX program (``model`` and
    ``actuator_params`` concrete); the result is a JAX array."""
    topo = model.topo
    k = np.asarray(model.jnt_stiffness, float)
    spring = np.asarray(model.qpos_spring, float)
    total = tendon.spring_energy(model, qpos)
    for j, jt in enumerate(topo.joint_type):
        if jt in (JointType.HINGE, JointType.SLIDE) and k[j]:
            a = topo.joint_qadr[j]
            total = total + 0.5 * k[j] * (qpos[..., a] - spring[a]) ** 2
    if actuator_params is not None:
        rng = np.asarray(model.jnt_range, float)
        k_lim = np.asarray(actuator_params.limit_stiffness, float)
        for j in actuator.limited_joints(model)[0]:
            q = qpos[..., topo.joint_qadr[j]]
            past = jnp.maximum(rng[j, 0] - q, 0.0) + jnp.maximum(q - rng[j, 1], 0.0)
            total = total + 0.5 * k_lim[j] * past ** 2
        ts = actuator.limited_tendons(model)
        if ts.size:
            L = tendon.tendon_lengths(model, qpos)[..., ts]
            rng = np.asarray(model.tendon_range, float)[ts]
            past = jnp.maximum(rng[:, 0] - L, 0.0) + jnp.maximum(L - rng[:, 1], 0.0)
            k_ten = np.asarray(actuator_params.tendon_limit_stiffness, float)[ts]
            total = total + jnp.sum(0.5 * k_ten * past ** 2, axis=-1)
    return total
