"""What a walk did: its per-sample signals, its metrics, and its run-file arrays.

One definition serves every caller, as brax fills ``State.metrics`` once in ``step`` and
training and evaluation read the same dict: :func:`walk_samples` is the per-sample record
(logged inside the rollout by ``jaxsim walk`` / ``push``, the sweep's walk and push rows
and the gain tuning), :func:`walk_metrics` (JAX, traceable: ``vmap`` runs it inside a
sweep's program) reduces it to the metrics below, and :func:`fell` is the one fall test.
Units are the README's metrics table; the keys carry none.

Metrics (:func:`walk_metrics`; over the logged samples, one per 5 ms control period)
-------------------------------------------------------------------------------------
* ``fell``: some sample is a fall (:func:`fall_samples`: the base origin within
  :data:`FALL_BASE_HEIGHT` of the feet's mean height, or a fall-check point — knees,
  hands, pelvis, head: the model's ``fall*`` sites — in loaded contact with a
  near-horizontal surface (normal n_z > :data:`GROUND_NORMAL_Z`: floor or block top; the
  pushing hand on the box's side does not count), or a non-finite state), or the rollout
  diverged. ``fall_time``: the first such sample (s; NaN when none; the first sample
  when the integrator stopped a diverging state, which it freezes at its last good
  value). ``diverged``: the flag the caller passes. Every later metric is taken up to the
  fall.
* ``steps_completed``: forward steps whose foot, at the end of the double support after
  its touchdown and before any fall, is within :data:`STEP_TOLERANCE` of its planned
  foothold (counted up to the first miss); ``steps_requested``. ``distance``:
  displacement of the measured sole centres' midpoint from the start feet to the last
  sample, along the start heading (expected ``steps × step_length``).
* ``zmp_in_support_fraction``: share of the samples with a loaded sole point (stance
  time) at which the measured ZMP (:func:`jaxsim.contact.zmp` over the sole points) is
  at least :data:`MARGIN_INSIDE` inside the convex hull of the loaded sole points;
  ``zmp_margin_min`` its minimum (signed; :func:`jaxsim.contact.zmp_margin`; NaN with no
  loaded sample).
* ``zmp_tracking_rms`` (xy), ``com_tracking_rms`` (xyz, the robot's CoM against the
  commanded CoM reference).
* ``yaw_moment_rms``: RMS over the walking phase (first DS to last DS) of the vertical
  moment of the sole contact forces about the measured ZMP, ``Σ ((p_i − p_zmp) × F_i)_z``
  (NaN when no sample is in it).
* ``peak_contact_force``: the largest norm of the total contact force on the scene;
  ``max_penetration``: the deepest contact point (≥ 0).
* push (:func:`push_metrics`): ``box_displacement`` (box xy from the start state to the
  last sample), ``peak_hand_force`` and ``mean_push_force`` (norm of the contact force on
  the pushing hand; mean over the samples above :data:`TOUCH_FORCE`),
  ``hand_contact_time``.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from jaxsim import contact, dynamics, kinematics
from jaxsim.control import closed_loop, reference, wbc
from jaxsim.control.closed_loop import CONTROL_EVERY, DT
from jaxsim.control.plan import WalkPlan, command
from jaxsim.control.robot_scene import WalkSetup
from jaxsim.integrate import Health

FALL_BASE_HEIGHT = 0.45
"""A base (pelvis) origin lower than this above the ground under it counts as a fall, m."""
GROUND_NORMAL_Z = 0.7
"""A fall-check point touches *the ground* where its contact normal has n_z above this
(a near-vertical normal: floor, step top); contacts on the side of an obstacle (the pushing
hand on the box) do not count."""
MARGIN_INSIDE = 0.01
"""ZMP must be this far inside the support polygon to count as inside, m."""
STEP_TOLERANCE = 0.05
"""A step counts as completed when its foot lands within this of the planned foothold, m."""
TOUCH_FORCE = 1.0
"""The pushing hand touches the box while its contact force exceeds this, N."""


def sole_centres(model, rmap: wbc.RobotMap, kin) -> jax.Array:
    """World positions (2, 3) m of the two sole centres (left, right) from the kinematics
    ``kin`` of a state."""
    fb = np.asarray(rmap.foot_bodies)
    return kin.body_pos[fb] + jnp.einsum("fij,fj->fi", kin.body_rot[fb], rmap.sole_centre)


def walk_samples(model, scene, rmap: wbc.RobotMap, state, c) -> dict:
    """The per-sample signals of a walk at ``state`` with its contact evaluation ``c``
    (:class:`~jaxsim.types.ContactOutput`), traceable. World frame, SI:

    ``time`` (s); ``zmp`` (2,) m, the sole points' :func:`jaxsim.contact.zmp`;
    ``support_force`` () N, their vertical force clipped at zero; ``support`` () bool,
    some sole point loaded (F_z > 0 and in contact); ``zmp_margin`` () m, the ZMP's
    signed distance to the loaded sole points' hull (-inf with none loaded);
    ``yaw_moment`` () N m, ``Σ ((p_i − p_zmp) × F_i)_z`` over the sole points; ``com``
    (3,) m, the robot's CoM; ``feet`` (2, 3) m, the sole centres; ``base_height`` () m,
    the base origin above the sole centres' mean height; ``fall_ground`` (F,) bool, each
    fall-check point in loaded contact with a near-horizontal surface; ``hand_force``
    (2, 3) N, the environment on each hand (summed over its points);
    ``contact_force_total`` () N, the norm of the total contact force; ``penetration``
    () m, the deepest point's depth."""
    pts = scene.points
    sole = np.asarray(closed_loop.sole_indices(pts, rmap), int)
    f, p = c.force[sole], c.position[sole]
    zmp = contact.zmp(f, p)[:2]
    loaded = (f[:, 2] > 0) & c.active[sole]
    support = jnp.any(loaded)
    margin = contact.zmp_margin(zmp, contact.support_polygon(p, loaded))
    arm = p[:, :2] - zmp[None]
    kin = kinematics.forward_kinematics(model, state.qpos)
    feet = sole_centres(model, rmap, kin)
    fall = np.asarray(pts.fall, int)
    hands = jnp.stack([jnp.sum(c.force[np.asarray(ix, int)], 0) if ix
                       else jnp.zeros(3, c.force.dtype)
                       for ix in closed_loop.hand_point_indices(pts, rmap)])
    return {
        "time": state.time, "zmp": zmp,
        "support_force": jnp.sum(jnp.maximum(f[:, 2], 0.0)), "support": support,
        "zmp_margin": jnp.where(support, margin, -jnp.inf),
        "yaw_moment": jnp.sum(arm[:, 0] * f[:, 1] - arm[:, 1] * f[:, 0]),
        "com": wbc.robot_com(model, rmap, kin)[0], "feet": feet,
        "base_height": state.qpos[2] - jnp.mean(feet[:, 2]),
        "fall_ground": (c.active[fall] & (c.normal[fall, 2] > GROUND_NORMAL_Z)
                        & (c.force[fall, 2] > 0)),
        "hand_force": hands,
        "contact_force_total": jnp.linalg.norm(jnp.sum(c.force, 0)),
        "penetration": jnp.max(c.depth)}


def walk_log(rmap: wbc.RobotMap, record: bool = True):
    """A per-period ``log`` for :func:`jaxsim.control.closed_loop.walk_rollout`:
    :func:`walk_samples`, and with ``record`` also
    :func:`~jaxsim.control.closed_loop.contact_log`'s state and contact record (for run
    files)."""
    def log(model, scene, state, info):
        out = closed_loop.contact_log(model, scene, state, info) if record else {}
        out.update(walk_samples(model, scene, rmap, state, info.contact))
        return out
    return log


def walk_references(rmap: wbc.RobotMap, plan: WalkPlan, times) -> tuple[jax.Array, jax.Array]:
    """ZMP reference (T, 2) and CoM reference (T, 3) m (as commanded: height blend and
    offsets included) at the sample times ``times`` (T,) s; traceable."""
    def one(t):
        return reference.sample(plan.ref, t).zmp, command(rmap, plan, t).com

    return jax.vmap(one)(times)


def fall_samples(samples: dict) -> jax.Array:
    """(T,) bool: the samples (of :func:`walk_samples`, stacked) that are a fall — base
    origin within :data:`FALL_BASE_HEIGHT` of the feet, a fall-check point on the ground,
    or a non-finite state."""
    h = samples["base_height"]
    return (h < FALL_BASE_HEIGHT) | jnp.any(samples["fall_ground"], -1) | ~jnp.isfinite(h)


def fell(samples: dict, diverged) -> jax.Array:
    """The walking fall test: some sample is a fall (:func:`fall_samples`) or the rollout
    ``diverged`` (bool)."""
    return jnp.any(fall_samples(samples)) | diverged


def _rms(x, w):
    """sqrt of the mean of ``x`` over the samples ``w`` (0 with none)."""
    return jnp.sqrt(jnp.sum(jnp.where(w, x, 0.0)) / jnp.maximum(jnp.sum(w), 1))


def walk_metrics(samples: dict, zmp_ref, com_ref, gait: reference.GaitParams, footsteps,
                 diverged, frozen) -> dict:
    """The walk's metrics (module docstring) as a dict of scalars, traceable.

    ``samples``: :func:`walk_samples` stacked over T samples; ``zmp_ref`` (T, 2),
    ``com_ref`` (T, 3): :func:`walk_references`; ``gait``: the walk's
    :class:`~jaxsim.control.reference.GaitParams` (its phase durations may be traced);
    ``footsteps``: the plan's footsteps (``plan.ref.footsteps``: the planned footholds and
    the start sole centres, x, y, z, yaw); ``diverged``: the caller's divergence flag;
    ``frozen``: the integrator stopped a diverging state (:class:`jaxsim.types.Health`'s
    ``diverged``), so that samples from it on show the last good state."""
    t = samples["time"]
    dtype = t.dtype
    bad = fall_samples(samples)
    t_fall = jnp.where(jnp.any(bad), t[jnp.argmax(bad)], jnp.where(frozen, t[0], jnp.inf))
    up_to = t <= t_fall
    ih, ds, ss = gait.init_hold, gait.ds_duration, gait.ss_duration
    n = int(gait.n_steps)
    k = np.arange(n)
    t_check = ih + (k + 1) * (ds + ss) + ds  # end of the DS after touchdown k
    i = jnp.clip(jnp.searchsorted(t, t_check), 0, t.shape[0] - 1)
    foot = np.where((k % 2 == 0) == bool(gait.left_first), 0, 1)
    feet = samples["feet"]
    landed = (jnp.linalg.norm(feet[i, foot, :2] - footsteps.footholds[:n, :2], axis=-1)
              < STEP_TOLERANCE) & (t_check <= t_fall)
    start = jnp.stack([footsteps.start_left, footsteps.start_right])
    h0 = jnp.arctan2(jnp.sum(jnp.sin(start[:, 3])), jnp.sum(jnp.cos(start[:, 3])))
    moved = jnp.mean(feet[-1, :, :2], 0) - jnp.mean(start[:, :2], 0)
    sup = samples["support"] & up_to
    margin = samples["zmp_margin"]
    nan = jnp.asarray(jnp.nan, dtype)
    walk_end = ih + (n + int(gait.close_feet)) * (ss + ds) + ds
    walking = (t >= ih) & (t <= walk_end) & up_to
    out = {
        "fell": jnp.any(bad) | diverged,
        "fall_time": jnp.where(jnp.isfinite(t_fall), t_fall, nan),
        "diverged": jnp.asarray(diverged),
        "steps_requested": jnp.asarray(n),
        "steps_completed": jnp.sum(jnp.cumprod(landed.astype(jnp.int32))),
        "distance": moved[0] * jnp.cos(h0) + moved[1] * jnp.sin(h0),
        "zmp_in_support_fraction": jnp.where(
            jnp.any(sup), jnp.sum(sup & (margin >= MARGIN_INSIDE)) / jnp.maximum(
                jnp.sum(sup), 1), 0.0),
        "zmp_margin_min": jnp.where(jnp.any(sup), jnp.min(jnp.where(sup, margin, jnp.inf)),
                                    nan),
        "zmp_tracking_rms": _rms(jnp.sum((samples["zmp"] - zmp_ref) ** 2, -1), up_to),
        "com_tracking_rms": _rms(jnp.sum((samples["com"] - com_ref) ** 2, -1), up_to),
        "yaw_moment_rms": jnp.where(jnp.any(walking), _rms(samples["yaw_moment"] ** 2,
                                                           walking), nan),
        "peak_contact_force": jnp.max(samples["contact_force_total"]),
        "max_penetration": jnp.maximum(jnp.max(samples["penetration"]), 0.0),
    }
    return out


def push_metrics(samples: dict, qpos, qpos0, box_qadr: int, hand: int = 1) -> dict:
    """A push's metrics (module docstring), traceable: ``qpos`` (T, nq) the sampled states,
    ``qpos0`` (nq,) the start, ``box_qadr`` (static) the box's free joint in ``qpos``,
    ``hand`` the pushing hand (index into ``samples["hand_force"]``)."""
    box = qpos[:, box_qadr:box_qadr + 2]
    f = jnp.linalg.norm(samples["hand_force"][:, hand], axis=-1)
    touching = f > TOUCH_FORCE
    n_touch = jnp.sum(touching)
    return {"box_displacement": jnp.linalg.norm(box[-1] - qpos0[box_qadr:box_qadr + 2]),
            "peak_hand_force": jnp.max(f),
            "mean_push_force": jnp.where(n_touch > 0, jnp.sum(jnp.where(touching, f, 0.0))
                                         / jnp.maximum(n_touch, 1), 0.0),
            "hand_contact_time": n_touch * (DT * CONTROL_EVERY)}


@jax.jit
def _walk_summary(samples, zmp_ref, com_ref, gait, footsteps, diverged):
    return walk_metrics(samples, zmp_ref, com_ref, gait, footsteps, diverged, diverged)


def summary_values(metrics: dict) -> dict:
    """JSON values of a metrics dict: bools, ints and floats, NaN as None."""
    out = {}
    for k, v in metrics.items():
        a = np.asarray(v)
        if a.dtype == bool:
            out[k] = bool(a)
        elif np.issubdtype(a.dtype, np.integer):
            out[k] = int(a)
        else:
            out[k] = float(a) if np.isfinite(a) else None
    return out


@jax.jit
def _momentum_energy(model, qpos, qvel):
    """Momentum (T, 6) and energy (T,) of the whole scene at logged states."""
    def one(q, v):
        kin = kinematics.forward_kinematics(model, q)
        e = dynamics.kinetic_energy(model, kin, v) + dynamics.potential_energy(model, kin)
        return dynamics.momentum(model, kin, v), e

    return jax.vmap(one)(qpos, qvel)


_references = jax.jit(walk_references)


def walk_run_arrays(setup: WalkSetup, plan: WalkPlan, logs: dict, health: Health) -> dict:
    """Run-file arrays (:mod:`jaxsim.runfile`'s keys plus the walking keys) from the logs
    of a walk logged with :func:`walk_log` (numpy arrays (T, ...)).

    Extra keys: ``zmp_margin`` (T,) m, ``yaw_moment`` (T,) N m, ``support`` (T,) bool,
    ``fall_ground`` (T, F) bool, ``hand_force`` (T, 2, 3) N (:func:`walk_samples`),
    ``start_feet`` (2, 4), ``footprint`` (2,) sole length and width (m); ``ctrl`` (T, nu)
    is the command applied from each sample to the next (the last row repeats), as a
    replay (:mod:`jaxsim.identify`) reads it."""
    m, rm = setup.model, setup.rmap
    qpos, qvel = logs["qpos"], logs["qvel"]
    mom, energy = (np.asarray(a) for a in _momentum_energy(m, jnp.asarray(qpos),
                                                           jnp.asarray(qvel)))
    zref, cref = (np.asarray(a) for a in _references(rm, plan, jnp.asarray(logs["time"])))
    sp = np.asarray(rm.sole_points, np.float64)
    footprint = np.array([np.ptp(sp[0, :, 0]), np.ptp(sp[0, :, 1])])
    fs = plan.ref.footsteps
    start = np.stack([np.asarray(fs.start_left), np.asarray(fs.start_right)])
    return {
        "model_xml": np.asarray(setup.loaded.xml), "time": logs["time"], "qpos": qpos,
        "qvel": qvel, "com": logs["com"], "momentum": mom, "energy": energy,
        "contact_force": logs["contact_force"], "contact_pos": logs["contact_pos"],
        "diverged": np.asarray(health.diverged),
        "first_bad_step": np.asarray(health.first_bad_step),
        "ctrl": np.concatenate([logs["ctrl"][1:], logs["ctrl"][-1:]]), "zmp": logs["zmp"],
        "zmp_ref": zref, "com_ref": cref, "footsteps": np.asarray(fs.footholds),
        "zmp_margin": logs["zmp_margin"], "yaw_moment": logs["yaw_moment"],
        "support": logs["support"], "fall_ground": logs["fall_ground"],
        "hand_force": logs["hand_force"], "start_feet": start, "footprint": footprint}


SAMPLE_KEYS = ("time", "zmp", "support_force", "support", "zmp_margin", "yaw_moment", "com",
               "feet", "base_height", "fall_ground", "hand_force", "contact_force_total",
               "penetration")
"""The keys of :func:`walk_samples`."""


def walk_summary(setup: WalkSetup, plan: WalkPlan, gait: reference.GaitParams, logs: dict,
                 arrays: dict, timing: dict, wave_hand: bool) -> dict:
    """A walk's ``summary.json``: :func:`walk_metrics` of the logs of a walk logged with
    :func:`walk_log` (the time taken from the run-file ``arrays`` of
    :func:`walk_run_arrays`), plus ``step_length`` (m), ``distance_expected`` (m),
    ``hand_wave_amplitude`` (rad: half the 2–98 % range of the waving joint once the wave
    is under way; None without ``wave_hand``) and the run's timing of
    :func:`jaxsim.control.run.simulate_walk`: ``sim_time_s``, ``wall_time_s`` (steady run
    time, compilation excluded; the compile time is ``compile_s`` of every summary,
    :func:`jaxsim.compile_cache.timings`),
    ``realtime_factor`` (simulated time of the chunks that ran — the last is padded to
    1 s — per wall second)."""
    t = np.asarray(arrays["time"])
    samples = {k: jnp.asarray(logs[k]) for k in SAMPLE_KEYS}
    samples["time"] = jnp.asarray(t, samples["zmp"].dtype)
    diverged = bool(arrays["diverged"])
    out = summary_values(_walk_summary(
        samples, jnp.asarray(arrays["zmp_ref"]), jnp.asarray(arrays["com_ref"]), gait,
        plan.ref.footsteps, jnp.asarray(diverged)))
    n = int(gait.n_steps)
    out.update(step_length=float(gait.step_length),
               distance_expected=n * float(gait.step_length), hand_wave_amplitude=None)
    if wave_hand:
        j = setup.rmap.joint_index(setup.parts["wave_joint"])
        qa = setup.model.topo.dof_qpos_index(setup.rmap.joint_dofs[j])
        w0 = float(plan.wave_t0 + plan.wave_rise) + 0.5
        t_fall = out["fall_time"] if out["fall_time"] is not None else np.inf
        sel = (t >= w0) & (t <= t_fall)
        if sel.any():
            a = np.asarray(arrays["qpos"])[sel, qa]
            out["hand_wave_amplitude"] = float((np.percentile(a, 98) - np.percentile(a, 2))
                                               / 2)
    out["sim_time_s"] = float(t[-1] + DT * CONTROL_EVERY) if len(t) else 0.0
    out["wall_time_s"] = float(timing["steady_s"])
    out["realtime_factor"] = timing.get("simulated_s", out["sim_time_s"]) / max(
        out["wall_time_s"], 1e-9)
    return out
