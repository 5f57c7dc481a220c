"""Running simulations: scenes from model files, start states and their checks, stable
steps, long runs in chunks (their divergence checks are :mod:`jaxsim.divergence`).

A long run is a Python loop over one jitted chunk of :func:`jaxsim.integrate.rollout`
(same shapes every chunk, so it compiles once); the progress bar, divergence checks and the
hand-over of state between chunks happen between chunks, never inside a step.
"""

from __future__ import annotations

import functools
import time as _time
import warnings

import jax
import jax.numpy as jnp
import numpy as np

from jaxsim import (actuator, contact, divergence, dynamics, equality, kinematics,
                    stable_step, tendon, terrain)
from jaxsim.integrate import INTEGRATORS, Health, Scene, State, healthy, initial_state, rollout
from jaxsim.load import keyframe_qpos
from jaxsim.types import Model
from jaxsim.errors import InputError


def build_scene(loaded, model: Model, contact_overrides: dict | None = None,
                actuator_overrides: dict | None = None,
                mesh_points: int | None = None) -> Scene:
    """The model's own contact points and terrain
    (:func:`jaxsim.contact.contact_points_from_mjmodel`, with ``mesh_points`` points per
    collision mesh: default ``loaded.mesh_points``, else
    :data:`jaxsim.contact.MESH_POINTS`; :func:`jaxsim.terrain.terrain_from_mjmodel`), the
    contact law with ``contact_overrides`` (stiffness, damping, mu_static, mu_dynamic, mode,
    ...) and motor / joint-limit parameters with ``actuator_overrides``. Validates every
    value (ValueError naming the bad one)."""
    if mesh_points is None:
        mesh_points = getattr(loaded, "mesh_points", None) or contact.MESH_POINTS
    points = contact.contact_points_from_mjmodel(loaded.mjmodel, model,
                                                 mesh_points=mesh_points)
    ter = terrain.terrain_from_mjmodel(loaded.mjmodel)
    cparams = contact.contact_params(**(contact_overrides or {}))
    contact.validate_contact_params(cparams, points.num)
    aparams = actuator.actuator_params_from_model(model, **(actuator_overrides or {}))
    actuator.validate_actuator_params(aparams, model)
    dtype = model.body_pos.dtype
    cast = lambda tree: jax.tree_util.tree_map(lambda x: jnp.asarray(x, dtype), tree)
    return Scene(points=cast(points) if points.num else None,
                 contact=cast(cparams) if points.num else None,
                 terrain=cast(ter) if points.num else None,
                 actuator=cast(aparams))


def start_state(loaded, model: Model, scene: Scene, clamp_to_range: bool = False,
                keep_pose: bool = False) -> State:
    """The model's first keyframe (qpos, qvel, act) when it has one, else its reference pose
    at rest (activations zero). A limited joint outside its range there (its limit spring would throw it back at
    the first step) is warned about, naming the joints (:func:`joints_out_of_range`), and
    with ``clamp_to_range`` moved onto the range; so is a limited tendon outside its range
    (:func:`tendons_out_of_range`; not clamped: its joints' share is not defined). A
    floating base whose contact points start more than :data:`START_PENETRATION` in the
    ground is lifted onto it (:func:`lift_out_of_ground`, one warning saying by how much)
    unless ``keep_pose``."""
    mjm = loaded.mjmodel
    qpos = keyframe_qpos(mjm)
    qvel = np.array(mjm.key_qvel[0]) if mjm.nkey else None
    act = np.array(mjm.key_act[0]) if mjm.nkey and mjm.na else None
    outside = joints_out_of_range(model, qpos)
    if outside:
        listed = "; ".join(f"'{n}' at {q:.3g} outside [{lo:.3g}, {hi:.3g}]"
                           for n, q, lo, hi in outside[:5])
        more = f" and {len(outside) - 5} more" if len(outside) > 5 else ""
        what = "clamped onto the range" if clamp_to_range else (
            "its limit spring acts at the first step; clamp it with --clamp-initial-pose")
        warnings.warn(f"{loaded.source}: the initial pose has {len(outside)} joint(s) outside "
                      f"their range ({listed}{more}): {what}", stacklevel=2)
        if clamp_to_range:
            topo = model.topo
            rng = np.asarray(model.jnt_range, float)
            for j in actuator.limited_joints(model)[0]:
                a = topo.joint_qadr[j]
                qpos[a] = np.clip(qpos[a], rng[j, 0], rng[j, 1])
    long = tendons_out_of_range(model, qpos)
    if long:
        listed = "; ".join(f"'{n}' at {x:.3g} outside [{lo:.3g}, {hi:.3g}]"
                           for n, x, lo, hi in long[:5])
        warnings.warn(f"{loaded.source}: the initial pose has {len(long)} limited tendon(s) "
                      f"outside their range ({listed}): the tendon-limit spring acts at the "
                      "first step", stacklevel=2)
    state = initial_state(model, scene, qpos, qvel, act=act)
    if not keep_pose:
        deepest = float(np.max(contact_depths(model, scene, state.qpos), initial=0.0))
        state, lift = lift_out_of_ground(model, scene, state)
        if lift > 0:
            warnings.warn(f"{loaded.source}: the initial pose has contact points up to "
                          f"{1e3 * deepest:.1f} mm in the ground: the floating base is lifted "
                          f"by {1e3 * lift:.1f} mm onto it (--keep-initial-pose keeps the "
                          "pose)", stacklevel=2)
    return state


START_PENETRATION = 1e-3
"""Depth (m) of a contact point in the ground at the start beyond which
:func:`start_state` lifts a floating base out (and :func:`penetrating_points` names the
point): a resting soft contact holds a fraction of a millimetre (``m g / (n K)``: 0.6 mm for
the built-in humanoid on 8 points at K = 1e5 N/m)."""


@jax.jit
def _penetration(model: Model, points, terrain_, qpos):
    """:func:`jaxsim.contact.penetration_depths` at ``qpos``: one program per model,
    points and terrain (the start's checks call it several times)."""
    kin = kinematics.forward_kinematics(model, qpos)
    return contact.penetration_depths(model, points, terrain_, kin)


def contact_depths(model: Model, scene: Scene, qpos, with_normals: bool = False):
    """Penetration depth (P,) m of each contact point into the terrain at ``qpos``
    (:func:`jaxsim.contact.penetration_depths`; empty without contact points), and with
    ``with_normals`` the surface normals (P, 3) too."""
    if scene.points is None or scene.terrain is None:
        return (np.zeros(0), np.zeros((0, 3))) if with_normals else np.zeros(0)
    depth, normal = _penetration(model, scene.points, scene.terrain, jnp.asarray(qpos))
    depth = np.asarray(depth, float)
    return (depth, np.asarray(normal, float)) if with_normals else depth


def lift_out_of_ground(model: Model, scene: Scene, state: State,
                       tolerance: float = START_PENETRATION) -> tuple[State, float]:
    """``state`` with its floating base moved straight up until no contact point is deeper
    than ``tolerance`` (m) in the terrain, and the lift (m; 0 when nothing was that deep,
    for a fixed base, or without contact points). Each move lifts the deepest point by
    ``depth / n_z`` (n its surface's normal): onto a plane exactly; repeated (at most 8
    moves) while another point is still deeper than 1e-9 m (a box edge, a heightfield)."""
    if not model.topo.floating_base:
        return state, 0.0
    depth, normal = contact_depths(model, scene, state.qpos, with_normals=True)
    if not depth.size or depth.max() <= tolerance:
        return state, 0.0
    qpos, total = state.qpos, 0.0
    for _ in range(8):
        i = int(np.argmax(depth))
        if depth[i] <= 1e-9:
            break
        up = float(depth[i] / max(normal[i, 2], 0.1))
        total += up
        qpos = qpos.at[2].add(up)
        depth, normal = contact_depths(model, scene, qpos, with_normals=True)
    return state.replace(qpos=qpos), total


def tendons_out_of_range(model: Model, qpos) -> list[tuple[str, float, float, float]]:
    """``(name, L, lo, hi)`` of each limited fixed tendon whose length at ``qpos`` (m)
    lies outside its range by more than 1e-9."""
    ts = actuator.limited_tendons(model)
    if not ts.size:
        return []
    L = np.asarray(tendon.tendon_lengths(model, jnp.asarray(qpos)), float)
    rng = np.asarray(model.tendon_range, float)
    return [(model.topo.tendon_names[t], float(L[t]), float(rng[t, 0]), float(rng[t, 1]))
            for t in ts if L[t] < rng[t, 0] - 1e-9 or L[t] > rng[t, 1] + 1e-9]


def place_on_floor(model: Model, scene: Scene, state: State, height: float = 0.0) -> State:
    """``state`` with the floating base moved vertically so that its lowest contact point
    (sphere or capsule points by their surface) is at world height ``height`` (m): a
    standing start for a model whose pose is given in its own frame (a URDF). Unchanged
    for a fixed-base model or one without contact points."""
    if not model.topo.floating_base or scene.points is None or not scene.points.num:
        return state
    kin = kinematics.forward_kinematics(model, state.qpos)
    p = kinematics.point_position(kin, np.array(scene.points.body), scene.points.pos)
    lowest = float(np.min(np.asarray(p)[:, 2] - np.asarray(scene.points.radius)))
    return state.replace(qpos=state.qpos.at[2].add(height - lowest))


def penetrating_points(model: Model, scene: Scene, state: State) -> list[tuple[str, float]]:
    """``(name, depth)`` (m) of each contact point that ``state`` puts more than
    :data:`START_PENETRATION` into the terrain: its contact spring holds ``½ K d²`` that the
    first steps release."""
    depth = contact_depths(model, scene, state.qpos)
    if not depth.size:
        return []
    names = scene.points.names or tuple(f"point {i}" for i in range(depth.size))
    return [(names[i], float(depth[i])) for i in np.flatnonzero(depth > START_PENETRATION)]


def warn_if_penetrating(source: str, model: Model, scene: Scene, state: State) -> None:
    """Warn, naming the deepest points, when the start has contact points in the terrain
    (:func:`penetrating_points`): the robot is thrown out by its contact springs."""
    deep = sorted(penetrating_points(model, scene, state), key=lambda p: -p[1])
    if deep:
        listed = "; ".join(f"{n} {1e3 * d:.1f} mm" for n, d in deep[:3])
        more = f" and {len(deep) - 3} more" if len(deep) > 3 else ""
        warnings.warn(f"{source}: the initial pose has {len(deep)} contact point(s) in the "
                      f"ground ({listed}{more}): their contact springs push the robot out at "
                      "the first steps", stacklevel=2)


def joints_out_of_range(model: Model, qpos) -> list[tuple[str, float, float, float]]:
    """``(name, q, lo, hi)`` of each limited hinge or slide joint whose coordinate in
    ``qpos`` (rad or m) lies outside its range by more than 1e-9."""
    topo = model.topo
    rng = np.asarray(model.jnt_range, float)
    q = np.asarray(qpos, float)
    out = []
    for j in actuator.limited_joints(model)[0]:
        v = float(q[topo.joint_qadr[j]])
        if v < rng[j, 0] - 1e-9 or v > rng[j, 1] + 1e-9:
            out.append((topo.joint_names[j], v, float(rng[j, 0]), float(rng[j, 1])))
    return out


def perturbed_states(model: Model, state: State, n: int, sigma: float, seed: int) -> State:
    """``n`` copies of ``state`` with N(0, sigma²) noise on every position coordinate (in the
    tangent space: quaternions are rotated by exp of the noise) and every velocity, then
    projected onto the equalities (:func:`jaxsim.equality.project` with
    :data:`jaxsim.equality.START_ITERATIONS`: loop closures closed, coupled joints set
    from their leaders)."""
    from jaxsim.configuration import integrate_positions

    rng = np.random.default_rng(seed)
    dq = sigma * rng.normal(size=(n, model.topo.nv))
    dv = sigma * rng.normal(size=(n, model.topo.nv))
    dtype = state.qvel.dtype
    qpos = jax.vmap(lambda d: integrate_positions(model, state.qpos, d, 1.0))(
        jnp.asarray(dq, dtype))
    qpos, qvel = equality.project_starts(model, qpos, state.qvel + jnp.asarray(dv, dtype))
    batched = jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x, (n,) + x.shape), state)
    return batched.replace(qpos=qpos, qvel=qvel)


def standard_log(model: Model, scene: Scene, state: State, info) -> dict:
    """The run-file signals of one saved step (see :mod:`jaxsim.runfile`)."""
    kin = kinematics.forward_kinematics(model, state.qpos)
    energy = (dynamics.kinetic_energy(model, kin, state.qvel) +
              dynamics.potential_energy(model, kin))
    out = {"time": state.time, "qpos": state.qpos, "qvel": state.qvel,
           "com": kinematics.center_of_mass(model, kin),
           "momentum": dynamics.momentum(model, kin, state.qvel), "energy": energy}
    if state.act is not None:
        out["act"] = state.act
    if info.contact is not None:
        out["contact_force"] = info.contact.force
        out["contact_pos"] = info.contact.position
        out["max_penetration"] = jnp.max(info.contact.depth, initial=0.0)
    else:
        out["contact_force"] = jnp.zeros((0, 3), state.qvel.dtype)
        out["contact_pos"] = jnp.zeros((0, 3), state.qvel.dtype)
        out["max_penetration"] = jnp.zeros((), state.qvel.dtype)
    return out


def stable_timestep(model: Model, scene: Scene, qpos, integrator: str = "euler") -> float:
    """Largest stable step (s) of an explicit ``integrator`` at configuration ``qpos``: the
    smaller of :func:`contact_stable_timestep` and, with actuator parameters, the joints'
    (:func:`jaxsim.stable_step.joint_stable_timestep`: joint-limit springs, joint damping,
    viscous and smooth Coulomb friction, servo gains, each dof with its effective inertia; tendon
    springs, dampers and limits along each tendon; Euler's
    bound, conservative for RK4). ``"implicit"``: +inf (it takes these springs and dampers
    at the end of the step). These are the bounds of the linear (two-sided) springs: a
    one-sided spring (a joint limit, a contact) run at more than about half of its bound
    can gain energy at every impact, which :func:`jaxsim.divergence.blowup_check` flags."""
    if integrator == "implicit":
        return float("inf")
    return min(contact_stable_timestep(model, scene, qpos, integrator),
               joint_and_tendon_stable_timestep(model, scene, qpos))


def joint_and_tendon_stable_timestep(model: Model, scene: Scene, qpos) -> float:
    """Semi-implicit Euler's stable step (s) of the joint-space spring-dampers of
    ``scene.actuator`` at ``qpos``, and of the tendon springs, dampers and limits
    (:func:`jaxsim.stable_step.tendon_stable_timestep`) (+inf without actuator parameters)."""
    if scene.actuator is None or not model.topo.nv:
        return float("inf")
    inertia, along = _effective_inertias(model, jnp.asarray(qpos, model.body_pos.dtype))
    dt = float(stable_step.joint_stable_timestep(model, scene.actuator, inertia))
    if model.topo.ntendon:
        dt = min(dt, float(stable_step.tendon_stable_timestep(model, scene.actuator, along)))
    return dt


@jax.jit
def _effective_inertias(model: Model, qpos):
    """The effective inertia (nv,) of each dof and (with tendons) along each tendon at
    ``qpos`` (:func:`jaxsim.stable_step.effective_joint_inertia`,
    :func:`jaxsim.stable_step.effective_tendon_inertia`; ``None`` without tendons)."""
    kin = kinematics.forward_kinematics(model, qpos)
    along = stable_step.effective_tendon_inertia(model, kin) if model.topo.ntendon else None
    return stable_step.effective_joint_inertia(model, kin), along


@jax.jit
def _points_jacobian_and_mass(model: Model, points, qpos):
    """The linear Jacobians (P, 3, nv) of the contact ``points`` and the mass matrix at
    ``qpos``."""
    kin = kinematics.forward_kinematics(model, qpos)
    body = np.array(points.body)
    p = kinematics.point_position(kin, body, points.pos)
    return kinematics.point_jacobian(model, kin, body, p)[:, :3], dynamics.mass_matrix(model, kin)


def contact_stable_timestep(model: Model, scene: Scene, qpos,
                            integrator: str = "euler") -> float:
    """Largest stable step (s) of the contact springs at configuration ``qpos``.

    Linearising the contact forces of all points at once (as if all touched) gives
    ``ẍ = -G (K x + D ẋ)`` with ``G = J M⁻¹ Jᵀ`` (3P x 3P, the inverse operational-space
    inertia of the points; ``J`` stacks their Jacobians). Each eigenvalue λ of ``G`` is a
    mode ``ω² = K λ``, ``ζ = D √λ / (2 √K)``; the step is stable when the spectral radius of
    the integrator's one-step map of that mode is ≤ 1 — semi-implicit Euler:
    ``h ω < 2(√(1+ζ²) − ζ)``; RK4: found by bisection on ``|R(h μ)| ≤ 1``. The stiffest mode
    (largest λ: the lightest, least-constrained point set, e.g. a foot) sets the bound.
    ``"implicit"`` (linearly implicit Euler) is stable for these linear modes at any step:
    +inf."""
    if (scene.points is None or integrator == "implicit" or scene.terrain is None
            or scene.terrain.num_elements == 0):
        return float("inf")  # no contact possible without terrain
    P = scene.points.num
    J, M = _points_jacobian_and_mass(model, scene.points,
                                     jnp.asarray(qpos, model.body_pos.dtype))
    J = np.asarray(J, float).reshape(3 * P, model.topo.nv)
    M = np.asarray(M, float)
    lam = float(np.linalg.eigvalsh(J @ np.linalg.solve(M, J.T)).max())
    K = float(np.max(np.asarray(scene.contact.stiffness)))
    D = float(np.max(np.asarray(scene.contact.damping)))
    omega, zeta = np.sqrt(K * lam), D * np.sqrt(lam) / (2 * np.sqrt(K))
    if integrator == "euler":
        return float(2 * (np.sqrt(1 + zeta ** 2) - zeta) / omega)
    mu = np.roots([1.0, 2 * zeta * omega, omega ** 2])  # eigenvalues of the mode

    def stable(h):
        z = h * mu
        return np.all(np.abs(1 + z + z ** 2 / 2 + z ** 3 / 6 + z ** 4 / 24) <= 1 + 1e-12)

    lo, hi = 0.0, 10.0 / omega
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if stable(mid) else (lo, mid)
    return lo


def warn_if_unstable(model, scene, qpos, dt, integrator) -> float:
    """Warn (UserWarning naming the bound and what sets it) when ``dt`` exceeds
    :func:`stable_timestep`; returns the bound."""
    if integrator == "implicit":
        return float("inf")
    by_contact = contact_stable_timestep(model, scene, qpos, integrator)
    by_joints = joint_and_tendon_stable_timestep(model, scene, qpos)
    bound = min(by_contact, by_joints)
    if dt > bound:
        what = (f"the contact springs (K = {np.max(scene.contact.stiffness):g} N/m, "
                f"D = {np.max(scene.contact.damping):g} N s/m)" if by_contact <= by_joints
                else "the joint-limit springs and joint dampers")
        warnings.warn(f"dt = {dt:g} s exceeds the stable step {bound:.3g} s of {what} for "
                      f"{integrator}: the run may diverge (--integrator implicit has no such "
                      f"bound)", stacklevel=2)
    return bound


_TRACED_ROLLOUT_ARGS = ("controller_params", "key")
"""Arguments of :func:`jaxsim.integrate.rollout` that are arrays (traced); the others
(callables, delays, flags) are static and part of the compilation cache's key."""


@functools.partial(jax.jit, static_argnames=("n_control", "dt", "integrator", "control_every",
                                             "save_every", "log", "batched", "options"))
def _run_chunk(model, scene, state, health, cstate, offset, arrays, *, n_control, dt,
               integrator, control_every, save_every, log, batched, options):
    """One chunk of :func:`simulate` (module level, so repeated runs of the same shapes and
    options reuse the compiled program)."""
    def one(st, hl, cs):
        return rollout(model, scene, st, n_control, dt=dt, integrator=integrator,
                       control_every=control_every, save_every=save_every, log=log,
                       health=hl, step_offset=offset, controller_state=cs, **arrays,
                       **dict(options))

    if batched:
        return jax.vmap(one)(state, health, cstate)
    return one(state, health, cstate)


def simulate(model: Model, scene: Scene, state: State, duration: float, dt: float,
             integrator: str = "euler", save_every: int = 1, chunk_steps: int = 2000,
             batched: bool = False, progress: bool = True, log=standard_log,
             **rollout_kwargs):
    """Simulate ``duration`` seconds in jitted chunks of ``chunk_steps`` physics steps.

    A passive run (no controller, no shoves, no disturbance torques, no actuator with a
    bias or activation: a servo pushes at zero ctrl) whose energy grows or whose velocities
    pass a physical bound, and any run whose contact points sink deeper than
    :data:`jaxsim.divergence.SINK_DEPTH`, is marked diverged like a non-finite one
    (:func:`jaxsim.divergence.blowup_check`), with a warning; ``logs["diverged_reason"]``
    (shaped like ``health.diverged``) says why (:data:`jaxsim.divergence.DIVERGED_REASONS`).

    ``batched``: ``state`` (and nothing else) has a leading batch axis and rollouts run
    under ``vmap``. Further keyword arguments go to :func:`jaxsim.integrate.rollout`
    (controller, reference, sensors, control_every, ...). Returns ``(logs, health,
    final_state, timing)`` with ``logs`` a dict of numpy arrays stacked along time (after
    the batch axis) and ``timing`` :func:`run_chunks`'; stops early once every rollout has
    diverged."""
    if integrator not in INTEGRATORS:
        raise InputError(f"unknown integrator {integrator!r}: use one of {INTEGRATORS}")
    if not dt > 0:
        raise InputError(f"dt must be > 0, got {dt}")
    control_every = rollout_kwargs.pop("control_every", 1)
    n_total = max(1, round(duration / dt))
    period = control_every * save_every
    chunk = max(period, (min(chunk_steps, n_total) // period) * period)
    n_chunks = -(-n_total // chunk)

    cstate = rollout_kwargs.pop("controller_state", None)
    arrays = {k: rollout_kwargs.pop(k) for k in _TRACED_ROLLOUT_ARGS if k in rollout_kwargs}
    static = {"n_control": chunk // control_every, "dt": float(dt), "integrator": integrator,
              "control_every": control_every, "save_every": save_every, "log": log,
              "batched": batched, "options": tuple(sorted(rollout_kwargs.items()))}
    if batched:
        batch = jax.tree_util.tree_leaves(state)[0].shape[0]
        health = jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x, (batch,)), healthy())
    else:
        health = healthy()

    def chunk_fn(carry, c):
        st, hl, cs = carry
        st, cs, hl, lg = _run_chunk(model, scene, st, hl, cs, c * chunk, arrays, **static)
        return (st, hl, cs), lg

    (state, health, cstate), logs, timing = run_chunks(
        chunk_fn, (state, health, cstate), n_chunks, chunk * dt, progress=progress,
        desc="simulating", time_axis=1 if batched else 0,
        stop=lambda carry: bool(np.all(np.asarray(carry[1].diverged))),
        status=lambda carry: _diverged_status(carry[1]))
    keep = n_total // save_every
    logs = {k: (v[:, :keep] if batched else v[:keep]) for k, v in logs.items()}
    passive = "controller" not in rollout_kwargs and divergence.is_passive(model, scene)
    health, reasons = divergence.blowup_check(model, logs, health, save_every, passive,
                                              scene.actuator)
    logs = divergence.freeze_after_divergence(logs, health, reasons, save_every, batched)
    logs["diverged_reason"] = reasons
    bad = np.atleast_1d(reasons)
    if np.any(bad != ""):
        kinds = ", ".join(f"{int(np.sum(bad == r))} {r}" for r in divergence.DIVERGED_REASONS[1:]
                          if np.any(bad == r))
        warnings.warn(f"{int(np.sum(bad != ''))} of {bad.size} rollout(s) diverged ({kinds}; "
                      f"see jaxsim.divergence.blowup_check)", stacklevel=2)
    return logs, health, state, timing


def available_host_bytes() -> int:
    """Physical memory available now (bytes; 4 GiB when the system does not say)."""
    import os

    try:
        return int(os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))
    except (ValueError, OSError, AttributeError):
        return 4 << 30


def check_run_fits(model: Model, scene: Scene, batch: int, n_saved: int, itemsize: int) -> None:
    """Refuse (``InputError``, naming the estimate and the limit) a run whose logs cannot fit
    in half the host memory available: ``batch`` rollouts × ``n_saved`` saved samples of
    :func:`standard_log`'s signals (qpos, qvel, act, CoM, momentum, energy, time, the
    deepest penetration, and each contact point's force and position), ``itemsize`` bytes
    a number, held three times over (the device's logs, their host copy, the run file's
    arrays)."""
    topo = model.topo
    points = 0 if scene.points is None else scene.points.num
    per_sample = topo.nq + topo.nv + topo.na + 3 + 6 + 3 + 6 * points
    need = 3 * int(batch) * int(n_saved) * per_sample * int(itemsize)
    have = available_host_bytes()
    if need > have // 2:
        raise InputError(f"a run of {batch} rollout(s) x {n_saved} saved steps needs ~"
                         f"{need / 1e9:.3g} GB of host memory for its logs; half of the "
                         f"{have / 1e9:.3g} GB available here is the limit: use a smaller "
                         f"--batch, a shorter --duration or a larger --save-dt")


def _diverged_status(health: Health) -> str:
    n = int(np.sum(np.asarray(health.diverged)))
    return f"diverged: {n}" if n else ""


def run_chunks(chunk_fn, carry, n_chunks: int, sim_s_per_chunk: float, *,
               progress: bool = True, desc: str = "simulating", time_axis: int = 0,
               stop=None, status=None):
    """The long-run loop every simulation shares: ``n_chunks`` calls of a jitted chunk
    ``chunk_fn(carry, c) -> (carry, logs)`` (``c`` the chunk's index, ``logs`` a dict of
    arrays with time along ``time_axis``), each finished (``block_until_ready``) and timed,
    with a tqdm bar in simulated seconds when ``progress`` and there is more than one chunk
    (``status(carry)`` its postfix); ends early once ``stop(carry)`` is true.

    Returns ``(carry, logs, timing)``: the logs as numpy arrays concatenated along
    ``time_axis``; timing = ``compile_s`` (the first chunk minus a steady one; ``None``
    with one chunk), ``run_s`` (all chunks), ``chunk_s`` (the median later chunk, the
    first when alone), ``steady_s`` (``chunk_s`` × chunks run), ``chunks`` (run) and
    ``simulated_s`` (chunks run × ``sim_s_per_chunk``)."""
    bar = None
    if progress and n_chunks > 1:
        from tqdm import tqdm

        bar = tqdm(total=n_chunks * sim_s_per_chunk, unit="sim-s", desc=desc,
                   bar_format="{l_bar}{bar}| {n:.2f}/{total:.2f} sim-s [{elapsed}<{remaining}]")
    logs, times = [], []
    for c in range(n_chunks):
        t0 = _time.perf_counter()
        carry, chunk_logs = chunk_fn(carry, c)
        jax.block_until_ready(chunk_logs)
        times.append(_time.perf_counter() - t0)
        logs.append(jax.tree_util.tree_map(np.asarray, chunk_logs))
        if bar is not None:
            bar.update(sim_s_per_chunk)
            if status is not None and status(carry):
                bar.set_postfix_str(status(carry))
        if stop is not None and stop(carry):
            break
    if bar is not None:
        bar.close()
    logs = {k: np.concatenate([lg[k] for lg in logs], axis=time_axis) for k in logs[0]}
    steady = float(np.median(times[1:])) if len(times) > 1 else times[0]
    timing = {"compile_s": max(times[0] - steady, 0.0) if len(times) > 1 else None,
              "run_s": float(sum(times)), "chunk_s": steady, "steady_s": steady * len(times),
              "chunks": len(times), "simulated_s": len(times) * sim_s_per_chunk}
    return carry, logs, timing


def run_arrays(loaded, logs: dict, health: Health) -> dict:
    """Run-file arrays (:mod:`jaxsim.runfile`) from :func:`simulate` output."""
    out = dict(logs)
    out["model_xml"] = np.asarray(loaded.xml)
    out["diverged"] = np.asarray(health.diverged)
    out["first_bad_step"] = np.asarray(health.first_bad_step)
    return out


def sensor_readout(params):
    """A ``sensors`` callable for :func:`jaxsim.integrate.rollout` reading encoders, the base
    IMU and the sole F/T sensors (:func:`jaxsim.sensors.read_sensors`) with ``params``
    (:class:`jaxsim.sensors.SensorParams`). The IMU acceleration uses the accelerations of
    the last physics step (one physics step, e.g. 1 ms, behind the state)."""
    from jaxsim import sensors

    def read(model, scene, state, info, key):
        kin = kinematics.forward_kinematics(model, state.qpos)
        return sensors.read_sensors(model, params, kin, state.qpos, state.qvel, info.qacc,
                                    info.contact, key)

    return read
