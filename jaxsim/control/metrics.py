"""What a walk did: run-file arrays from the logged samples, and the walk's metrics.

Metrics (:func:`walk_metrics`; all from the logged 200 Hz samples)
-------------------------------------------------------------------
* ``fell``: the base origin comes within :data:`FALL_BASE_HEIGHT` of the feet's mean
  height, or any fall-check point (knees, hands, pelvis, head: the model's ``fall*``
  sites) is in loaded contact with a near-horizontal surface (normal n_z >
  :data:`GROUND_NORMAL_Z`: floor or block top; the pushing hand on the box's side does
  not count), or the state diverged. ``fall_time_s`` is the first such sample.
* ``steps_completed``: forward steps whose foot, at the end of the double support after
  its touchdown and before any fall, is within 5 cm of its planned foothold (counted up
  to the first miss). ``distance_m``: displacement of the measured feet's midpoint from
  start to end along the start heading (expected ``steps × step_length``).
* ``zmp_in_support_fraction``: share of the samples with a loaded sole point (stance
  time) at which the measured ZMP (eq. 51 over the sole points) is at least
  :data:`MARGIN_INSIDE` (1 cm) inside the convex hull of the loaded sole points;
  ``zmp_margin_min_m`` its minimum (signed; :func:`jaxsim.contact.zmp_margin`).
* ``zmp_tracking_rms_m`` (xy), ``com_tracking_rms_m`` (xyz, the robot's CoM against the
  commanded CoM reference): RMS up to any fall.
* ``yaw_moment_rms_nm``: RMS over the walking phase (first DS to last DS) of the
  vertical moment of the sole contact forces about the measured ZMP,
  ``Σ ((p_i − p_zmp) × F_i)_z``.
* ``hand_wave_amplitude_rad``: half the 2–98 % range of the waving joint once the wave is
  under way. ``sim_time_s``, ``wall_time_s`` (steady run time, compilation excluded),
  ``compile_time_s`` (first chunk minus a steady one), ``realtime_factor``.
* push: ``object_displacement_m`` (box xy), ``peak_hand_force_n`` and
  ``mean_push_force_n`` (norm of the contact force on the pushing hand; mean over the
  samples above 1 N), ``hand_contact_time_s``.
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


@jax.jit
def _derived(model, rmap, qpos, qvel):
    """Robot CoM (T, 3), momentum (T, 6) and energy (T,) of logged states (momentum and
    energy of the whole scene)."""
    def one(q, v):
        kin = kinematics.forward_kinematics(model, q)
        e = dynamics.kinetic_energy(model, kin, v) + dynamics.potential_energy(model, kin)
        return (wbc.robot_com(model, rmap, kin)[0], dynamics.momentum(model, kin, v), e)

    return jax.vmap(one)(qpos, qvel)


@jax.jit
def _references(rmap, plan, times):
    """ZMP reference (T, 2), CoM reference (T, 3) (as commanded, height blend and offsets
    included) at the log times."""

    def one(t):
        c = command(rmap, plan, t)
        return reference.sample(plan.ref, t).zmp, c.com

    return jax.vmap(one)(times)


_zmp_series = jax.jit(jax.vmap(contact.zmp))


@jax.jit
def _margin_series(zmp, pos, active):
    return jax.vmap(lambda z, p, a: contact.zmp_margin(z, contact.support_polygon(p, a)))(
        zmp, pos, active)


def _margins(zmp, pos, active):
    """Signed distance (T,) m of the ZMP (T, 2) to the convex hull of the active points
    (T, P, 3) (:func:`jaxsim.contact.zmp_margin`): > 0 inside, -inf with no active point."""
    active = np.asarray(active, bool)
    m = np.asarray(_margin_series(jnp.asarray(zmp), jnp.asarray(pos), jnp.asarray(active)),
                   np.float64)
    return np.where(active.any(axis=1), m, -np.inf)


def walk_run_arrays(setup: WalkSetup, plan: WalkPlan, logs: dict, health: Health) -> dict:
    """Run-file arrays (:mod:`jaxsim.runfile`'s keys plus the walking keys) from
    :func:`jaxsim.control.run.simulate_walk`'s logs.

    Extra keys: ``zmp_margin`` (T,) m, ``yaw_moment`` (T,) N m (vertical moment of the
    sole contact forces about the measured ZMP), ``support`` (T,) bool (some sole point
    carries load), ``fall_ground`` (T, F) bool, ``hand_force`` (T, 2, 3) N (environment
    on each hand), ``start_feet`` (2, 4), ``footprint`` (2,) sole length and width (m);
    ``ctrl`` (T, nu) is the command applied from each sample to the next (the last row
    repeats), as a replay (:mod:`jaxsim.identify`) reads it."""
    m, rm, pts = setup.model, setup.rmap, setup.scene.points
    qpos, qvel = logs["qpos"], logs["qvel"]
    com, mom, energy = (np.asarray(a) for a in _derived(m, rm, jnp.asarray(qpos),
                                                        jnp.asarray(qvel)))
    F, P = logs["contact_force"], logs["contact_pos"]
    sole = np.asarray(closed_loop.sole_indices(pts, rm), int)
    loaded = (F[:, sole, 2] > 0) & logs["contact_active"][:, sole]
    support = loaded.any(1)
    zmp = np.asarray(_zmp_series(jnp.asarray(F[:, sole]), jnp.asarray(P[:, sole])))[:, :2]
    margin = _margins(zmp, P[:, sole], loaded)
    arm = P[:, sole, :2] - zmp[:, None, :]
    yaw = np.sum(arm[..., 0] * F[:, sole, 1] - arm[..., 1] * F[:, sole, 0], 1)
    zref, cref = (np.asarray(a) for a in _references(rm, plan, jnp.asarray(logs["time"])))
    fall = np.asarray(pts.fall, int)
    fall_ground = (logs["contact_active"][:, fall] & (logs["contact_normal_z"][:, fall]
                                                      > GROUND_NORMAL_Z)
                   & (F[:, fall, 2] > 0))
    hands = np.stack([F[:, list(ix)].sum(1) if ix else np.zeros((len(F), 3))
                      for ix in closed_loop.hand_point_indices(pts, rm)], 1)
    sp = np.asarray(rm.sole_points, np.float64)
    footprint = np.array([np.ptp(sp[0, :, 0]), np.ptp(sp[0, :, 1])])
    fs = plan.ref.footsteps
    start = np.stack([np.asarray(fs.start_left), np.asarray(fs.start_right)])
    return {
        "model_xml": np.asarray(setup.loaded.xml), "time": logs["time"], "qpos": qpos,
        "qvel": qvel, "com": com, "momentum": mom, "energy": energy, "contact_force": F,
        "contact_pos": P, "diverged": np.asarray(health.diverged),
        "first_bad_step": np.asarray(health.first_bad_step),
        "ctrl": np.concatenate([logs["ctrl"][1:], logs["ctrl"][-1:]]), "zmp": zmp,
        "zmp_ref": zref, "com_ref": cref, "footsteps": np.asarray(fs.footholds),
        "zmp_margin": margin, "yaw_moment": yaw, "support": support,
        "fall_ground": fall_ground, "hand_force": hands, "start_feet": start,
        "footprint": footprint}


@jax.jit
def _sole_centres(model, rmap, qpos):
    def f(q):
        kin = kinematics.forward_kinematics(model, q)
        fb = np.asarray(rmap.foot_bodies)
        return kin.body_pos[fb] + jnp.einsum("fij,fj->fi", kin.body_rot[fb], rmap.sole_centre)

    return jax.vmap(f)(qpos)


def _feet_track(setup: WalkSetup, qpos: np.ndarray) -> np.ndarray:
    """Measured sole centres (T, 2, 3)."""
    return np.asarray(_sole_centres(setup.model, setup.rmap, jnp.asarray(qpos)))


def walk_metrics(setup: WalkSetup, plan: WalkPlan, gait: reference.GaitParams, arrays: dict,
                 timing: dict, wave_hand: bool) -> dict:
    """A walk's summary: the metrics of this module's docstring, from the run-file
    ``arrays`` of :func:`walk_run_arrays` and ``timing`` of
    :func:`jaxsim.control.run.simulate_walk`."""
    t = arrays["time"]
    qpos = arrays["qpos"]
    feet = _feet_track(setup, qpos)
    base_h = qpos[:, 2] - feet[:, :, 2].mean(1)
    fall_t = np.flatnonzero((base_h < FALL_BASE_HEIGHT) | arrays["fall_ground"].any(1)
                            | ~np.isfinite(base_h))
    diverged = bool(arrays["diverged"])
    fell = bool(len(fall_t)) or diverged
    t_fall = t[fall_t[0]] if len(fall_t) else np.inf
    ih, ds, ss = float(gait.init_hold), float(gait.ds_duration), float(gait.ss_duration)
    fs = np.asarray(arrays["footsteps"])
    n = int(gait.n_steps)
    lf = bool(gait.left_first)
    done = 0
    for k in range(n):
        t_check = ih + (k + 1) * (ds + ss) + ds  # end of the DS after touchdown k
        if t_check > t_fall:
            break
        i = min(np.searchsorted(t, t_check), len(t) - 1)
        foot = 0 if ((k % 2 == 0) == lf) else 1
        if np.linalg.norm(feet[i, foot, :2] - fs[k, :2]) < 0.05:
            done += 1
        else:
            break
    start = arrays["start_feet"]
    h0 = np.arctan2(np.sin(start[:, 3]).sum(), np.cos(start[:, 3]).sum())
    dmid = feet[-1, :, :2].mean(0) - start[:, :2].mean(0)
    distance = float(dmid @ np.array([np.cos(h0), np.sin(h0)]))
    up_to = t <= t_fall
    sup = arrays["support"] & up_to
    margin = arrays["zmp_margin"]
    frac = float(np.mean(margin[sup] >= MARGIN_INSIDE)) if sup.any() else 0.0
    t_walk0, t_walk1 = ih, ih + (n + int(gait.close_feet)) * (ds + ss) + ds
    walk = (t >= t_walk0) & (t <= t_walk1) & up_to
    ez = arrays["zmp"] - arrays["zmp_ref"]
    ec = arrays["com"] - arrays["com_ref"]
    out = {
        "fell": fell,
        "fall_time_s": float(t_fall) if np.isfinite(t_fall) else None,
        "steps_requested": n,
        "steps_completed": int(done),
        "step_length_m": float(gait.step_length),
        "distance_m": distance,
        "distance_expected_m": n * float(gait.step_length),
        "zmp_in_support_fraction": frac,
        "zmp_margin_min_m": float(margin[sup].min()) if sup.any() else None,
        "zmp_tracking_rms_m": float(np.sqrt(np.mean(np.sum(ez[up_to] ** 2, -1)))),
        "com_tracking_rms_m": float(np.sqrt(np.mean(np.sum(ec[up_to] ** 2, -1)))),
        "yaw_moment_rms_nm": float(np.sqrt(np.mean(arrays["yaw_moment"][walk] ** 2)))
        if walk.any() else None,
        "hand_wave_amplitude_rad": None,
        "sim_time_s": float(t[-1] + DT * CONTROL_EVERY) if len(t) else 0.0,
        "wall_time_s": float(timing["steady_s"]),
        "compile_time_s": timing["compile_s"],
    }
    # simulated time of the chunks that ran (the last is padded to 1 s) per wall second
    out["realtime_factor"] = timing.get("simulated_s", out["sim_time_s"]) / max(
        out["wall_time_s"], 1e-9)
    if wave_hand:
        j = setup.rmap.joint_index(setup.parts["wave_joint"])
        qa = setup.model.topo.dof_qpos_index(setup.rmap.joint_dofs[j])
        w0 = float(plan.wave_t0 + plan.wave_rise) + 0.5
        sel = (t >= w0) & up_to
        if sel.any():
            a = qpos[sel, qa]
            out["hand_wave_amplitude_rad"] = float((np.percentile(a, 98) - np.percentile(a, 2))
                                                   / 2)
    return out
