"""Sweep scenarios: one traced rollout (``drop``, ``walk``, ``push``) from a row of parameter
values, its metrics computed in the program, and the programs shared between sweeps."""

from __future__ import annotations

import collections
import dataclasses
import json
import math

import numpy as np

from jaxsim.sweep import definition
from jaxsim.sweep.definition import SHOVE_DURATION, SETTLE_SPEED, SweepInputError

TRACES = collections.Counter()
"""Times each scenario's rollout program was traced (a Python side effect of tracing):
sweeps of new values through the same program leave it unchanged."""



@dataclasses.dataclass(frozen=True, eq=False)
class Program:
    """A scenario ready to run: ``base`` (array leaves shared by every rollout),
    ``rollout(base, values, eps) -> metrics`` (one rollout, traceable; ``values`` (P,)
    in the order of ``names``, ``eps`` (nv,) the rollout's standard normal draw),
    ``trajectory(values, eps) -> run-file arrays``, the horizon ``sim_seconds``, the
    estimated ``bytes_per_rollout``, the float ``dtype`` of its values and metrics, and ``notes``: warnings about the
    set-up (the stable-step warning of :func:`jaxsim.sim.warn_if_unstable`, a start in
    the ground), which every sweep through it prints before it starts; ``record``: the
    settings record of its physics (:func:`jaxsim.settings.record`: integrator, step,
    precision, parameter file, gravity, ...), which the chunks, ``chunks.json`` and
    ``summary.json`` carry; ``trajectory_bytes``: the host memory of one saved trajectory
    (:func:`trajectory_bytes`)."""

    scenario: str
    names: tuple
    base: object
    rollout: object
    trajectory: object
    nv: int
    sim_seconds: float
    bytes_per_rollout: int
    dtype: np.dtype = np.dtype(np.float32)
    notes: tuple = ()
    record: dict = dataclasses.field(default_factory=dict)
    trajectory_bytes: int = 0
    compiled: dict = dataclasses.field(default_factory=dict)


def _servo_gains(names) -> tuple:
    """The servo-gain names (``kp:ACTUATOR``, ``kv:ACTUATOR``) among ``names``."""
    from jaxsim import params as params_lib

    return tuple(n for n in names if n.partition(":")[0] in params_lib.ACTUATOR_GAINS)


def _physics(model, scene, v, robot_bodies):
    """``(model, scene)`` with the physical values among one rollout's values ``v``
    ({name: traced value}: contact law, servo gains, link-mass factors with
    ``mass_scale`` on ``robot_bodies``, floor slope, block heights, the shove) set by
    :func:`jaxsim.params.apply`."""
    from jaxsim import params as params_lib

    return params_lib.apply(model, scene, {n: x for n, x in v.items() if params_lib.known(n)},
                            robot_bodies)


def _with_defaults(names, values, defaults: dict):
    """{name: value}: one rollout's ``values`` (P,) by ``names``, and ``defaults`` for the
    other names the scenario always reads."""
    v = dict(defaults)
    v.update({n: values[i] for i, n in enumerate(names)})
    return v


def rollout_params(params: dict, model, robot_bodies, v: dict) -> dict:
    """The parameter-file sections (:func:`jaxsim.params.load_file` format) of one
    rollout: the sweep's ``params`` with its contact values, servo gains and link masses
    (``mass:BODY`` in kg: ``model``'s nominal mass times ``mass_scale`` on
    ``robot_bodies`` and ``mass_scale:BODY``) from the rollout's values ``v``
    ({name: number}); for a run file's settings record."""
    from jaxsim import params as params_lib

    out = json.loads(json.dumps(params))
    contact = dict(out.get("contact", {}))
    contact.update({k: float(v[k]) for k in params_lib.CONTACT_LAW_PARAMS if k in v})
    if contact:
        out["contact"] = contact
    section = dict(out.get("model", {}))
    section.update({n: float(v[n]) for n in _servo_gains(tuple(v))})
    topo = model.topo
    mass = np.asarray(model.body_mass, np.float64)
    scale = np.ones(topo.nbody)
    if "mass_scale" in v:
        scale[list(robot_bodies)] = float(v["mass_scale"])
    for n in v:
        if n.startswith("mass_scale:"):
            scale[topo.body_id(n.partition(":")[2])] *= float(v[n])
    for b in np.flatnonzero((scale != 1.0) & (mass > 0)):
        section[f"mass:{topo.body_names[b]}"] = float(mass[b] * scale[b])
    if section:
        out["model"] = section
    return out


def drop_program(loaded, defn: dict, names: tuple, values: np.ndarray) -> Program:
    """The ``drop`` scenario (module docstring): zero torque from the start state of
    ``jaxsim simulate`` (:func:`jaxsim.settings.start`: the first keyframe, else the
    reference pose; clamped, kept or stood on an added floor as the definition's
    settings say) with every free body raised by ``drop_height``, for ``duration`` s
    (default 1) with the settings' integrator (default ``implicit``), step (default the
    model's timestep) and precision (default float32).

    Metrics over every physics step: ``fell`` a fall-check point (the model's ``fall*``
    sites) in loaded contact with a near-horizontal surface, or divergence; ``fall_time``
    its first step (s); ``settle_time`` the last step with a velocity component at or
    above :data:`~jaxsim.sweep.definition.SETTLE_SPEED` (empty: still moving at the end);
    ``rebound_height`` the CoM's rise after its first low point past the first touch (m);
    ``distance`` the CoM's horizontal displacement from the start to the end (m: a slide
    down a slope, a shove's push); ``peak_contact_force`` (N) and ``max_penetration`` (m);
    ``energy_change`` the mechanical energy (kinetic + gravitational + springs, J) at the
    end less at the start (negative: dissipated; a passive drop cannot gain energy). No
    gait, so no ZMP, tracking or yaw-moment metrics. ``diverged``: the health test
    of :func:`jaxsim.divergence.blowup_check` from the rollout's reductions
    (:func:`jaxsim.divergence.divergence_reason`: non-finite; for a passive drop, no shove
    and no servo (:func:`jaxsim.divergence.is_passive`), energy growth (kinetic +
    gravitational + spring) and the velocity bound; a contact point sunk past the sink depth), its
    reason under :data:`~jaxsim.sweep.definition.REASON_CODE`."""
    import warnings

    import jax
    import jax.numpy as jnp

    from jaxsim import divergence, dynamics, integrate, kinematics, runfile, settings, sim
    from jaxsim import params as params_lib
    from jaxsim.control.metrics import GROUND_NORMAL_Z
    from jaxsim.types import JointType

    run = definition.run_settings(defn)
    try:
        model, scene = settings.model_and_scene(run, loaded)
    except ValueError as e:
        raise SweepInputError(f"{loaded.source}: {e}") from None
    dtype = model.body_mass.dtype
    if scene.points is None:
        raise SweepInputError(f"{loaded.source}: the model has no contact points to drop on")
    try:
        params_lib.check_model_names(model, scene, _servo_gains(names))
    except ValueError as e:
        raise SweepInputError(f"{loaded.source}: {e}") from None
    dt = run.timestep(loaded)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        state0 = settings.start(run, loaded, model, scene)
        sim.warn_if_unstable(model, scene, state0.qpos, dt, run.integrator)
    notes = tuple(str(w.message) for w in caught)
    passive_at_rest = divergence.is_passive(model, scene)  # the drop's own shove is a parameter
    actuator0 = scene.actuator
    scene = scene.replace(shoves=params_lib.one_shove(1, SHOVE_DURATION, dtype))
    topo = model.topo
    lift = np.zeros(topo.nq)
    for j, t in enumerate(topo.joint_type):
        if t == JointType.FREE:
            lift[topo.joint_qadr[j] + 2] = 1.0
    duration = float(defn["duration"] or 1.0)
    n_steps = max(2, round(duration / dt))
    n_early = max(1, n_steps // 10)  # blowup_check's early envelope: a tenth of the run
    defaults = {"drop_height": 0.05, "shove_force": 0.0, "shove_time": 0.0,
                "shove_direction": 0.5 * np.pi, "noise": 0.0}
    robot = tuple(range(1, topo.nbody))
    lift_j = jnp.asarray(lift, dtype)
    fall_pts = np.asarray(scene.points.fall, int)

    def energy(m, kin, st):
        """Mechanical energy (J): kinetic + gravitational + joint, tendon and limit springs."""
        return (dynamics.kinetic_energy(m, kin, st.qvel) + dynamics.potential_energy(m, kin)
                + divergence.spring_energy(model, st.qpos, actuator0))

    def log(m, s, st, info):
        kin = kinematics.forward_kinematics(m, st.qpos)
        c = info.contact
        grounded = (c.active[fall_pts] & (c.normal[fall_pts, 2] > GROUND_NORMAL_Z)
                    & (c.force[fall_pts, 2] > 0))
        return {"com": kinematics.center_of_mass(m, kin), "speed": jnp.max(jnp.abs(st.qvel)),
                "force": jnp.linalg.norm(jnp.sum(c.force, 0)), "depth": jnp.max(c.depth),
                "energy": energy(m, kin, st), "fall_ground": jnp.any(grounded)}

    def inputs(base, values, eps):
        v = _with_defaults(names, values, defaults)
        m, s = _physics(base["model"], base["scene"], v, robot)
        st = base["state"]
        st = st.replace(qpos=st.qpos + v["drop_height"] * lift_j,
                        qvel=st.qvel + v["noise"] * eps)
        return m, s, st, passive_at_rest & (v["shove_force"] == 0)

    def rollout(base, values, eps):
        TRACES["drop"] += 1
        m, s, st, passive = inputs(base, values, eps)
        _, _, health, lg = integrate.rollout(m, s, st, n_steps, dt=dt,
                                             integrator=run.integrator, log=log)
        t = (jnp.arange(n_steps, dtype=dtype) + 1) * jnp.asarray(dt, dtype)
        com_z = lg["com"][:, 2]
        touched = lg["force"] > 0
        first = jnp.where(jnp.any(touched), jnp.argmax(touched), n_steps - 1)
        k = jnp.arange(n_steps)
        vz = jnp.diff(com_z, prepend=com_z[:1])
        up = (vz > 0) & (k > first)
        low = jnp.where(jnp.any(up), jnp.argmax(up) - 1, n_steps - 1)
        rebound = jnp.max(jnp.where(k >= low, com_z, -jnp.inf)) - com_z[low]
        moving = lg["speed"] >= SETTLE_SPEED
        last = jnp.max(jnp.where(moving, k, -1))
        settle = jnp.where(last < n_steps - 1, jnp.where(last < 0, 0.0, t[last]), jnp.nan)
        nan = jnp.asarray(jnp.nan, dtype)
        fall_t = jnp.where(jnp.any(lg["fall_ground"]), t[jnp.argmax(lg["fall_ground"])], nan)
        above = lg["energy"] - jnp.min(lg["energy"])
        depth = jnp.maximum(jnp.max(lg["depth"]), 0.0)
        code = divergence.divergence_reason(health.diverged, jnp.max(above),
                                            jnp.max(above[:n_early]), jnp.max(lg["speed"]),
                                            depth, jnp.sum(m.body_mass),
                                            jnp.linalg.norm(m.gravity), passive)
        diverged = code > 0
        kin0 = kinematics.forward_kinematics(m, st.qpos)
        com0 = kinematics.center_of_mass(m, kin0)
        out = {"fell": jnp.any(lg["fall_ground"]) | diverged,
               "fall_time": fall_t, "diverged": diverged,
               "distance": jnp.linalg.norm(lg["com"][-1, :2] - com0[:2]),
               "peak_contact_force": jnp.max(lg["force"]), "max_penetration": depth,
               "settle_time": settle, "rebound_height": rebound,
               "energy_change": lg["energy"][-1] - energy(m, kin0, st),
               definition.REASON_CODE: code}
        return {k: jnp.asarray(x, dtype) for k, x in out.items()}

    base = {"model": model, "scene": scene, "state": state0}
    save_every = run.steps_per_save(dt)
    record = settings.record_of(run, "sweep", loaded, model, dt)
    n_saved = max(1, n_steps // save_every)

    @jax.jit
    def full_run(base, values, eps):
        m, s, st, _ = inputs(base, values, eps)
        _, _, health, lg = integrate.rollout(m, s, st, n_saved * save_every, dt=dt,
                                             integrator=run.integrator, save_every=save_every,
                                             log=sim.standard_log)
        return lg, health, m

    def trajectory(values, eps):
        lg, health, m = full_run(base, jnp.asarray(values, dtype), jnp.asarray(eps, dtype))
        lg = jax.tree_util.tree_map(np.asarray, lg)
        v = {n: float(x) for n, x in zip(names, np.asarray(values, np.float64))}
        passive = passive_at_rest and _with_defaults(names, values, defaults)[
            "shove_force"] == 0
        health, reasons = divergence.blowup_check(m, lg, health, save_every, bool(passive),
                                                  actuator0)
        lg = divergence.freeze_after_divergence(lg, health, reasons, save_every, False)
        lg["diverged_reason"] = reasons
        arrays = sim.run_arrays(loaded, lg, health)
        arrays["time"] = settings.exact_time(float(state0.time), len(arrays["time"]), dt,
                                             save_every)
        arrays[settings.RECORD_KEY] = settings.record_json(dict(
            record, params=rollout_params(run.params, model, robot, v), sweep_values=v))
        runfile.validate(dict(arrays, schema=np.asarray(runfile.SCHEMA)))
        return arrays

    item = np.dtype(dtype).itemsize
    per = item * n_steps * 20 + item * 40 * (topo.nq + topo.nv + 10 * scene.points.num)
    return Program("drop", names, base, rollout, trajectory, topo.nv, n_steps * dt, per,
                   dtype=np.dtype(dtype), notes=notes, record=record,
                   trajectory_bytes=trajectory_bytes(loaded, n_saved, topo.nq, topo.nv,
                                                     scene.points.num))


def walk_program(loaded, defn: dict, names: tuple, values: np.ndarray) -> Program:
    """The ``walk`` and ``push`` scenarios (module docstring): ``jaxsim walk``'s set-up
    (:func:`jaxsim.control.run.build_walk`: gains and gait from the parameter file; arm yaw
    compensation on) or ``jaxsim push``'s,
    from t = 0 (the standing phase included) for ``duration`` s or the whole walk of
    ``steps`` steps (walk default 2; push: :class:`~jaxsim.control.push.PushParams`'
    steps); the physics sees the swept values, the controller plans with the nominal
    model; each rollout's plan is built in the program from its gait values and the
    terrain under its footholds. Metrics: :func:`jaxsim.control.metrics.walk_metrics` (and
    :func:`~jaxsim.control.metrics.push_metrics`) of the samples the rollout logs
    (:func:`~jaxsim.control.metrics.walk_samples`), the columns of
    :data:`~jaxsim.sweep.definition.METRICS`."""
    import jax
    import jax.numpy as jnp

    from jaxsim import divergence, runfile, settings
    from jaxsim import params as params_lib
    from jaxsim.control import closed_loop, reference, wbc
    from jaxsim.control.metrics import (push_metrics, walk_log, walk_metrics,
                                        walk_references, walk_run_arrays)
    from jaxsim.control.plan import GAIT_KEYS, REF_DT, make_plan
    from jaxsim.control.push import PushParams, push_plan, push_setup
    from jaxsim.control.robot_scene import add_blocks, free_box_qadr, uneven_blocks
    from jaxsim.control.run import (build_walk, controller_warm_start, walk_gains, walk_gait,
                                    walk_record)

    dtype = jnp.float32
    scenario = defn["scenario"]
    params = defn["params"]
    push = scenario == "push"
    period = closed_loop.DT * closed_loop.CONTROL_EVERY
    if push:
        pp = PushParams(steps=defn["steps"] or PushParams.steps)
        setup, gait, _, face_x = push_setup(loaded, pp, params)
        plan_push = push_plan(setup, gait, pp, face_x)
        blocks = ()
        gains0 = walk_gains(params)
    else:
        steps = defn["steps"] or 2
        gait = walk_gait(steps, params)
        if defn["duration"] is not None:
            fit = (defn["duration"] - float(gait.init_hold) - float(gait.ds_duration)) / (
                float(gait.ss_duration) + float(gait.ds_duration))
            gait = gait.replace(n_steps=max(1, math.floor(fit)))
        n = int(gait.n_steps)
        if ("block_height" in names and defn["terrain"] == "uneven"
                and not uneven_blocks(n, float(gait.step_length), 0.0)):
            raise SweepInputError(f"block_height: the uneven terrain of a {n}-step walk has "
                                  f"no blocks (the first is under the third step): use "
                                  f"--steps 3 or more")
        walk = build_walk(loaded, defn["terrain"], params=params, gait=gait)
        if defn["terrain"] == "uneven" and not walk.blocks_are_the_boxes:
            raise SweepInputError("--terrain uneven needs a model without world boxes of "
                                  "its own (they would be moved as blocks)")
        setup, gait, gains0, blocks = walk.setup, walk.gait, walk.gains, walk.blocks
    gait0 = gait.replace(**{k: jnp.asarray(getattr(gait, k), dtype) for k in GAIT_KEYS})
    rmap = setup.rmap
    scene0 = setup.scene.replace(shoves=params_lib.one_shove(rmap.torso_body, SHOVE_DURATION,
                                                             dtype))
    gait_max = gait
    for k in ("ss_duration", "ds_duration", "final_hold"):
        col = definition.column_values(names, values, {}, k, float(getattr(gait, k)))
        gait_max = gait_max.replace(**{k: float(col.max())})
    horizon = (defn["duration"] if defn["duration"] is not None
               else float(reference.walk_duration(gait_max)))
    n_control = max(1, round(horizon / period))
    num_samples = max(reference.reference_length(gait_max, REF_DT),
                      math.floor(horizon / REF_DT) + 2)
    if push:
        num_samples = plan_push.ref.num_samples
    t_first = float(gait.init_hold) + float(gait.ds_duration) + 0.5 * float(gait.ss_duration)
    defaults = {"shove_force": 0.0, "shove_time": t_first, "shove_direction": 0.5 * np.pi,
                "noise": 0.0, "block_height": 0.04}
    pattern = np.asarray([b[4] for b in blocks], np.float64)
    pattern = pattern / max(pattern.max(), 1e-9) if len(blocks) else pattern

    def plan_on(gait_v, terrain):
        """The walk's plan for the gait ``gait_v`` on ``terrain`` (footholds at its height)."""
        with jax.ensure_compile_time_eval():  # the set-up's own numbers stay concrete
            return make_plan(setup, gait_v, arm_compensation=True, terrain=terrain,
                             num_samples=num_samples)

    plan0 = plan_push if push else plan_on(gait0, scene0.terrain)
    # the plan is built per rollout only where a swept value changes it
    plan_varies = not push and any(k in names for k in (*GAIT_KEYS, "block_height",
                                                        "slope"))
    cs0 = controller_warm_start(setup, gains0, plan0)
    box_q = free_box_qadr(setup.model, setup.box_body) if push else None
    samples = walk_log(rmap, record=False)

    def log(m, s, st, info):
        out = samples(m, s, st, info)
        if push:
            out["qpos"] = st.qpos
        return out

    def inputs(base, values, eps):
        v = _with_defaults(names, values, defaults)
        if len(blocks):
            v["block_heights"] = (v["block_height"] * jnp.asarray(pattern)).astype(dtype)
        m, s = _physics(base["model"], base["scene"], v, rmap.robot_bodies)
        gains = base["gains"].replace(**{
            k: jnp.broadcast_to(v[k], jnp.shape(getattr(base["gains"], k))).astype(dtype)
            for k in wbc.GAIN_NAMES if k in v})
        plan = base["plan"]
        gait_v = base["gait"].replace(**{k: jnp.asarray(v[k], dtype) for k in GAIT_KEYS
                                         if k in v})
        if plan_varies:
            plan = plan_on(gait_v, s.terrain)
        st = base["state"]
        st = st.replace(qvel=st.qvel + (v["noise"] * eps).astype(dtype))
        return m, s, gains, plan, st, gait_v

    def rollout(base, values, eps):
        TRACES[scenario] += 1
        m, s, gains, plan, st, gait_v = inputs(base, values, eps)
        _, _, health, lg = closed_loop.walk_rollout(m, s, rmap, gains, plan, st, base["cs"],
                                                    n_control, controller_model=setup.model,
                                                    log=log)
        # the walk is driven: only the integrator's flag and sinking are tests of health
        zero = jnp.zeros((), dtype)
        code = divergence.divergence_reason(health.diverged, zero, zero, zero,
                                            jnp.maximum(jnp.max(lg["penetration"]), 0.0), zero,
                                            zero, False)
        diverged = code > 0
        zref, cref = walk_references(rmap, plan, lg["time"])
        metrics = walk_metrics(lg, zref, cref, gait_v, plan.ref.footsteps, diverged,
                               health.diverged)
        out = {k: metrics[k] for k in definition.METRIC_COLUMNS}
        out[definition.REASON_CODE] = code
        if push:
            pm = push_metrics(lg, lg["qpos"], base["state"].qpos, box_q)
            out.update({k: pm[k] for k in definition.METRICS["push"]
                        if k not in definition.METRIC_COLUMNS})
        return {k: jnp.asarray(x, dtype) for k, x in out.items()}

    base = {"model": setup.model, "scene": scene0, "gains": gains0, "gait": gait0,
            "state": setup.state0, "cs": cs0, "plan": plan0}

    @jax.jit
    def full_run(base, values, eps):
        m, s, gains, plan, st, _ = inputs(base, values, eps)
        _, _, health, lg = closed_loop.walk_rollout(m, s, rmap, gains, plan, st, base["cs"],
                                                    n_control, controller_model=setup.model,
                                                    log=walk_log(rmap))
        return lg, health, plan, m, s

    def trajectory(values, eps):
        lg, health, plan, m, s = full_run(base, jnp.asarray(values, dtype),
                                          jnp.asarray(eps, dtype))
        lg = jax.tree_util.tree_map(np.asarray, lg)
        shown = dataclasses.replace(setup, model=m, scene=s)
        if len(blocks):
            heights = np.asarray(s.terrain.box_center[:, 2] + s.terrain.box_half[:, 2])
            shown = dataclasses.replace(shown, loaded=add_blocks(
                loaded, [b[:4] + (float(h),) for b, h in zip(blocks, heights)]))
        arrays = walk_run_arrays(shown, plan, lg, health)
        arrays["time"] = settings.exact_time(float(setup.state0.time), len(arrays["time"]),
                                             closed_loop.DT, closed_loop.CONTROL_EVERY)
        v = {n: float(x) for n, x in zip(names, np.asarray(values, np.float64))}
        record = walk_record(shown, rollout_params(params, setup.model, rmap.robot_bodies, v),
                             "sweep")
        record["sweep_values"] = v
        arrays[settings.RECORD_KEY] = settings.record_json(record)
        runfile.validate(dict(arrays, schema=np.asarray(runfile.SCHEMA)))
        return arrays

    P = setup.scene.points.num
    nq, nv = setup.model.topo.nq, setup.model.topo.nv
    # the logged samples (walk_samples, float32) per control period, and the push's qpos
    per_period = 4 * (25 + len(setup.scene.points.fall) + (nq if push else 0))
    per = n_control * per_period + 4 * (40 * (nq + nv + 10 * P) + 4 * num_samples * 60)
    return Program(scenario, names, base, rollout, trajectory, nv, n_control * period, per,
                   record=walk_record(setup, params, "sweep"),
                   trajectory_bytes=trajectory_bytes(setup.loaded, n_control, nq, nv, P))


def trajectory_bytes(loaded, n_saved: int, nq: int, nv: int, n_points: int) -> int:
    """Host bytes (estimate, float64) of one saved trajectory's run-file arrays: ``n_saved``
    frames of qpos (nq), qvel (nv), CoM, momentum, energy, time, the ZMP and CoM
    references (walks) and every contact point's force and position (``n_points``), and
    the model text of ``loaded``."""
    per_frame = nq + nv + 3 + 6 + 2 + 2 + 2 + 3 + 6 * n_points
    return 8 * int(n_saved) * per_frame + len(loaded.xml)


def rollout_noise(seed: int, start: int, stop: int, nv: int) -> np.ndarray:
    """Standard normal draws (stop − start, nv) of rollouts ``start..stop-1``, each from
    ``default_rng([seed, index])`` (independent of how rollouts are chunked)."""
    return np.stack([np.random.default_rng([seed, i]).normal(size=nv)
                     for i in range(start, stop)])


_PROGRAMS: dict = {}


def program_values(defn: dict) -> tuple[tuple[str, ...], np.ndarray]:
    """The names and values (N, P) a program reads per rollout: the swept parameters,
    then the ``set`` ones (every value a leaf: neither recompiles)."""
    names, values = definition.sweep_points(defn)
    fixed = sorted(defn["set"])
    cols = np.concatenate([values, np.tile([defn["set"][k] for k in fixed], (len(values), 1))],
                          1)
    return names + tuple(fixed), cols


def build_program(loaded, defn: dict) -> Program:
    """The :class:`Program` of a checked definition, shared by every sweep of the same
    scenario, model, parameter file, horizon, terrain and parameter names (and, for the
    walk, the same longest gait phases, which size the reference): new values reuse it."""
    names, values = program_values(defn)
    key_parts = {k: defn[k] for k in ("scenario", "model", "params", "duration", "steps",
                                      "terrain", "settings")}
    key_parts["names"] = names
    key_parts["longest"] = {k: float(values[:, names.index(k)].max()) for k in
                            ("ss_duration", "ds_duration", "final_hold") if k in names}
    key = json.dumps(key_parts, sort_keys=True)
    if key not in _PROGRAMS:
        build = drop_program if defn["scenario"] == "drop" else walk_program
        _PROGRAMS[key] = build(loaded, dict(defn, set={}), names, values)
    return _PROGRAMS[key]

