"""Batched parameter sweeps (``jaxsim sweep``): drop, walk and push over many rollouts.

A sweep is a **definition** (:func:`make_definition`: scenario, model, grids or random
samples over named parameters, fixed values, horizon, terrain) that expands into N
parameter **points** (:func:`sweep_points`, the order of ``results.csv``). Every point is
one rollout of one compiled program: the parameter values enter as an array leaf (one row
per rollout), so a new value never recompiles (:data:`TRACES` counts the traces).

Parameters (:func:`parameters`, ``jaxsim sweep --list-params``): the contact law
(``stiffness`` N/m, ``damping`` N s/m, ``mu_static``, ``mu_dynamic``: the value on every
point, as ``jaxsim simulate``'s flags), every :class:`~jaxsim.control.wbc.WBCGains` field
by name (walk, push; a vector gain gets the value on every axis), the gait
(:data:`jaxsim.control.walking.GAIT_KEYS`, walk), ``mass_scale`` (every robot link's mass
and inertia, physics only: the controller plans with the nominal model) and
``mass_scale:BODY`` (one body), ``block_height`` (m, the highest of the uneven blocks; the
others keep their ratios), ``slope`` (rad, the floor plane tilted about world y, rising
along +x), a shove on the torso (``shove_force`` N, horizontal, for
:data:`SHOVE_DURATION` s from ``shove_time`` s, towards ``shove_direction`` rad from +x),
initial-velocity ``noise`` (rad/s, m/s: σ of a per-rollout standard normal draw seeded by
the sweep's seed and the rollout's index), and for ``drop`` the release ``drop_height`` (m).

Scenarios: ``drop`` (the model at rest released ``drop_height`` above its start, zero
torque, its own timestep; logged every physics step), ``walk`` (the walking controller of
:mod:`jaxsim.control.walking`, ``jaxsim walk``'s gait and gains, flat or uneven terrain,
200 Hz logs) and ``push`` (``jaxsim push``'s walk to a free box and push). Metrics per
rollout (:data:`METRICS`) are computed inside the program from the logs, so only scalars
leave the device; a rollout whose state turns non-finite or huge is ``diverged``
(:func:`jaxsim.integrate.rollout` freezes it at its last good state).

Execution: rollouts run in chunks (``vmap``), the batch axis of each chunk sharded over
the local devices (a 1-D ``Mesh``, ``NamedSharding``); every finished chunk is written to
``DIR/chunks/`` atomically, so a rerun skips it; with several processes
(``jax.distributed``) each takes every ``process_count``-th chunk and process 0 merges.
"""

from __future__ import annotations

import collections
import csv
import dataclasses
import io
import itertools
import json
import math
import os
import sys
import tempfile
import time as _time
from pathlib import Path

import numpy as np

SCENARIOS = ("drop", "walk", "push")
SHOVE_DURATION = 0.1
"""Length of the torso shove (s)."""
SETTLE_SPEED = 0.05
"""A drop has settled once every velocity component stays below this (m/s, rad/s)."""
DEFINITION_FILE = "sweep.json"
CHUNK_DIR = "chunks"
TRACES = collections.Counter()
"""Times each scenario's rollout program was traced (a Python side effect of tracing):
sweeps of new values through the same program leave it unchanged."""

WALK_METRICS = ("fell", "fall_time", "diverged", "distance", "zmp_in_support_fraction",
                "zmp_margin_min", "zmp_tracking_rms", "com_tracking_rms", "yaw_moment_rms",
                "peak_contact_force", "max_penetration")
METRICS = {
    "drop": ("diverged", "settle_time", "rebound_height", "peak_contact_force",
             "max_penetration"),
    "walk": WALK_METRICS,
    "push": WALK_METRICS + ("box_displacement", "peak_hand_force"),
}
"""Columns of ``results.csv`` per scenario (after the swept parameters and ``status``).
Units: s, m, N, N m; ``fell``/``diverged`` 0/1; an undefined value (no fall time, never
settled) is an empty cell."""
UNITS = {"fall_time": "s", "distance": "m", "zmp_in_support_fraction": "-",
         "zmp_margin_min": "m", "zmp_tracking_rms": "m", "com_tracking_rms": "m",
         "yaw_moment_rms": "N m", "peak_contact_force": "N", "max_penetration": "m",
         "settle_time": "s", "rebound_height": "m", "box_displacement": "m",
         "peak_hand_force": "N", "fell": "0/1", "diverged": "0/1"}
HIGHER_IS_BETTER = ("distance", "zmp_in_support_fraction", "zmp_margin_min",
                    "box_displacement")


class SweepInputError(ValueError):
    """A bad sweep definition: one line, exit status 2, found before anything runs."""


# ------------------------------------------------------------------------------------------
# parameters
# ------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class Param:
    """A sweepable parameter: ``unit``, ``default`` (its value when neither swept nor set;
    text), the ``scenarios`` it applies to, the smallest allowed value ``minimum``
    (``None``: any) and whether it must be strictly above it (``strict``)."""

    name: str
    unit: str
    default: str
    scenarios: tuple
    minimum: float | None = 0.0
    strict: bool = False


def parameters() -> dict:
    """``{name: Param}`` of every sweepable parameter (``mass_scale:BODY`` is a pattern)."""
    from jaxsim.control import walking, wbc

    allsc, legged = SCENARIOS, ("walk", "push")
    out = [Param("stiffness", "N/m", "1e5", allsc), Param("damping", "N s/m", "500", allsc),
           Param("mu_static", "-", "1.0", allsc), Param("mu_dynamic", "-", "0.8", allsc),
           Param("mass_scale", "-", "1", allsc, 0.0, True),
           Param("mass_scale:BODY", "-", "1", allsc, 0.0, True),
           Param("slope", "rad", "0", ("drop", "walk"), -0.3),
           Param("block_height", "m", "0.04 (--terrain uneven)", ("walk",)),
           Param("shove_force", "N", "0", allsc), Param("shove_time", "s", "2.1", allsc),
           Param("shove_direction", "rad", "1.5708 (+y)", allsc, None),
           Param("noise", "rad/s, m/s", "0", allsc), Param("drop_height", "m", "0.05", ("drop",))]
    gait = walking.default_gait(1)
    for k in walking.GAIT_KEYS:
        unit = "s" if k.endswith(("duration", "hold")) else "m"
        out.append(Param(k, unit, f"{float(getattr(gait, k)):g}", ("walk",), 0.0,
                         k in ("ss_duration", "ds_duration", "com_height")))
    g = wbc.WBCGains()
    for k in wbc.GAIN_NAMES:
        v = np.atleast_1d(np.asarray(getattr(g, k), float))
        out.append(Param(k, "gain", ",".join(f"{x:g}" for x in v), legged))
    return {p.name: p for p in out}


def list_params() -> str:
    """The table of ``jaxsim sweep --list-params``: name, unit, default, scenarios."""
    rows = [(p.name, p.unit, p.default, ",".join(p.scenarios)) for p in parameters().values()]
    w = [max(len(r[i]) for r in rows + [("name", "unit", "default", "scenarios")])
         for i in range(4)]
    lines = ["  ".join(h.ljust(w[i]) for i, h in enumerate(("name", "unit", "default",
                                                           "scenarios")))]
    lines += ["  ".join(c.ljust(w[i]) for i, c in enumerate(r)) for r in rows]
    return "\n".join(lines)


def _param_spec(name: str, scenario: str, body_names=None) -> Param:
    table = parameters()
    head, sep, body = name.partition(":")
    key = "mass_scale:BODY" if head == "mass_scale" and sep else name
    if key not in table:
        raise SweepInputError(f"unknown parameter {name!r} (jaxsim sweep --list-params "
                              f"lists them)")
    p = table[key]
    if scenario not in p.scenarios:
        raise SweepInputError(f"parameter {name!r} does not apply to the {scenario} scenario "
                              f"(it applies to: {', '.join(p.scenarios)})")
    if sep and body_names is not None and body not in body_names:
        raise SweepInputError(f"parameter {name!r}: the model has no body {body!r}")
    return p


def _check_value(p: Param, name: str, value: float, what: str) -> None:
    if not np.isfinite(value):
        raise SweepInputError(f"{what} {name}: {value} is not a finite number")
    if p.minimum is not None and (value < p.minimum or (p.strict and value == p.minimum)):
        rel = ">" if p.strict else ">="
        raise SweepInputError(f"{what} {name}: {value:g} is not allowed ({name} must be "
                              f"{rel} {p.minimum:g} {p.unit})")


# ------------------------------------------------------------------------------------------
# definitions and points
# ------------------------------------------------------------------------------------------


def parse_grid(text: str) -> tuple[str, float, float, int]:
    """``NAME=LO:HI:N`` -> ``(name, lo, hi, n)``."""
    name, sep, rng = text.partition("=")
    parts = rng.split(":")
    if not sep or not name.strip() or len(parts) != 3:
        raise SweepInputError(f"--grid expects NAME=LO:HI:N, got {text!r}")
    try:
        lo, hi, n = float(parts[0]), float(parts[1]), int(parts[2])
    except ValueError:
        raise SweepInputError(f"--grid {name.strip()}: {rng!r} is not LO:HI:N (numbers, N "
                              f"an integer)") from None
    return name.strip(), lo, hi, n


def make_definition(scenario: str, grids, *, model: str = "humanoid", log=(), random=None,
                    lhs: bool = False, seed: int = 0, fixed=None, params=None,
                    duration=None, steps=None, terrain: str = "flat",
                    save_trajectories: int = 0, body_names=None) -> dict:
    """The checked, JSON-able definition of a sweep (what ``DIR/sweep.json`` stores).

    ``grids``: ``[(name, lo, hi, n), ...]``; ``log``: names gridded or sampled in log
    space; ``random``: draw this many points in the grids' boxes instead (``lhs``: Latin
    hypercube; ``seed``); ``fixed``: ``{name: value}`` for every rollout; ``params``: a
    parameter file's dict; ``duration`` (s) or ``steps`` (walking steps) the horizon;
    ``body_names``: the model's bodies (checks ``mass_scale:BODY``). Raises
    :class:`SweepInputError` naming the first problem."""
    if scenario not in SCENARIOS:
        raise SweepInputError(f"unknown scenario {scenario!r} (known: {', '.join(SCENARIOS)})")
    grids = [tuple(g) for g in grids]
    if not grids:
        raise SweepInputError("a sweep needs at least one --grid NAME=LO:HI:N")
    fixed = dict(fixed or {})
    seen = set()
    for name, lo, hi, n in grids:
        p = _param_spec(name, scenario, body_names)
        if name in seen or name in fixed:
            raise SweepInputError(f"parameter {name!r} is given twice")
        seen.add(name)
        if n < 1:
            raise SweepInputError(f"--grid {name}: N must be >= 1, got {n}")
        if lo > hi:
            raise SweepInputError(f"--grid {name}: reversed range {lo:g}:{hi:g} (LO > HI)")
        if lo == hi and (n > 1 or random):
            raise SweepInputError(f"--grid {name}: empty range {lo:g}:{hi:g} (use --set "
                                  f"{name}={lo:g} for one value)")
        for v in (lo, hi):
            _check_value(p, name, v, "--grid")
        if name in log and lo <= 0:
            raise SweepInputError(f"--log {name}: a log grid needs LO > 0, got {lo:g}:{hi:g}")
    for name in log:
        if name not in seen:
            raise SweepInputError(f"--log {name}: {name!r} is not a --grid parameter")
    for name, v in fixed.items():
        _check_value(_param_spec(name, scenario, body_names), name, float(v), "--set")
    if random is not None and random < 1:
        raise SweepInputError(f"--random N must be >= 1, got {random}")
    if lhs and random is None:
        raise SweepInputError("--lhs needs --random N")
    if duration is not None and steps is not None:
        raise SweepInputError("give --duration or --steps, not both")
    if duration is not None and not (duration > 0 and np.isfinite(duration)):
        raise SweepInputError(f"--duration must be > 0, got {duration}")
    if steps is not None and (steps < 1 or scenario == "drop"):
        raise SweepInputError("--steps counts walking steps (walk, push; >= 1)"
                              if scenario != "drop" else "drop has no walking steps: use "
                              "--duration")
    if terrain not in ("flat", "uneven"):
        raise SweepInputError(f"--terrain must be flat or uneven, got {terrain!r}")
    if terrain == "uneven" and scenario != "walk":
        raise SweepInputError(f"--terrain uneven is a walk terrain (not {scenario})")
    if ("block_height" in seen or "block_height" in fixed) and terrain != "uneven":
        raise SweepInputError("block_height needs --terrain uneven")
    if save_trajectories < 0:
        raise SweepInputError("--save-trajectories must be >= 0")
    defn = {"scenario": scenario, "model": model, "grid": [list(g) for g in grids],
            "log": sorted(log), "random": random, "lhs": bool(lhs), "seed": int(seed),
            "set": {k: float(v) for k, v in sorted(fixed.items())}, "params": params or {},
            "duration": duration, "steps": steps, "terrain": terrain,
            "save_trajectories": int(save_trajectories)}
    names, values = sweep_points(defn)
    _check_friction(defn, names, values)
    return defn


def sweep_points(defn: dict) -> tuple[tuple[str, ...], np.ndarray]:
    """The swept names and their values (N, P) float64 in the sweep's order: the grids'
    full product (the first grid outermost), or ``random`` draws in their boxes (uniform
    or Latin hypercube, log-uniform for ``log`` names; ``numpy.random.default_rng(seed)``)."""
    grids, log = defn["grid"], set(defn["log"])
    names = tuple(g[0] for g in grids)
    if defn["random"] is None:
        axes = []
        for name, lo, hi, n in grids:
            axes.append(np.geomspace(lo, hi, n) if name in log else np.linspace(lo, hi, n))
        values = np.array(list(itertools.product(*axes)), np.float64).reshape(-1, len(names))
        return names, values
    n = int(defn["random"])
    rng = np.random.default_rng(defn["seed"])
    if defn["lhs"]:
        u = (np.stack([rng.permutation(n) for _ in grids], 1) + rng.uniform(size=(n, len(grids)))) / n
    else:
        u = rng.uniform(size=(n, len(grids)))
    cols = []
    for j, (name, lo, hi, _) in enumerate(grids):
        if name in log:
            cols.append(np.exp(np.log(lo) + u[:, j] * (np.log(hi) - np.log(lo))))
        else:
            cols.append(lo + u[:, j] * (hi - lo))
    return names, np.stack(cols, 1)


def _check_friction(defn, names, values) -> None:
    """μd ≤ μs in every rollout (the contact law's rule)."""
    contact = defn["params"].get("contact", {})
    ms = _column(names, values, defn["set"], "mu_static", float(contact.get("mu_static", 1.0)))
    md = _column(names, values, defn["set"], "mu_dynamic", float(contact.get("mu_dynamic", 0.8)))
    bad = np.flatnonzero(md > ms)
    if bad.size:
        i = int(bad[0])
        raise SweepInputError(f"rollout {i}: mu_dynamic {md[i]:g} exceeds mu_static {ms[i]:g} "
                              f"(sweep or --set mu_dynamic too)")


def _column(names, values, fixed, name, default) -> np.ndarray:
    if name in names:
        return values[:, names.index(name)]
    return np.full(len(values), float(fixed.get(name, default)))


# ------------------------------------------------------------------------------------------
# scenarios: one traced rollout from a row of parameter values
# ------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True, eq=False)
class Program:
    """A scenario ready to run: ``base`` (array leaves shared by every rollout),
    ``rollout(base, values, eps) -> metrics`` (one rollout, traceable; ``values`` (P,)
    in the order of ``names``, ``eps`` (nv,) the rollout's standard normal draw),
    ``trajectory(values, eps) -> run-file arrays``, the horizon ``sim_seconds``, the
    estimated ``bytes_per_rollout`` and the chunk-size cap ``max_chunk`` (None: none)."""

    scenario: str
    names: tuple
    base: object
    rollout: object
    trajectory: object
    nv: int
    sim_seconds: float
    bytes_per_rollout: int
    max_chunk: int | None
    compiled: dict = dataclasses.field(default_factory=dict)


def _robot_mass_scale(model, robot_bodies, names, v):
    """(nbody,) mass factor: ``mass_scale`` on the robot's bodies, ``mass_scale:BODY``."""
    import jax.numpy as jnp

    dt = model.body_mass.dtype
    scale = jnp.ones(model.topo.nbody, dt)
    if "mass_scale" in names:
        robot = np.zeros(model.topo.nbody, bool)
        robot[list(robot_bodies)] = True
        scale = jnp.where(robot, v["mass_scale"], scale)
    for n in names:
        if n.startswith("mass_scale:"):
            scale = scale.at[model.topo.body_id(n.partition(":")[2])].multiply(v[n])
    return scale


def _physics(model, scene, names, v, robot_bodies):
    """``(model, scene)`` with the contact law, link masses, floor slope and shove of one
    rollout's values ``v`` ({name: traced scalar})."""
    import jax.numpy as jnp

    s = _robot_mass_scale(model, robot_bodies, names, v)
    model = model.replace(body_mass=model.body_mass * s,
                          body_inertia=model.body_inertia * s[:, None, None])
    c = scene.contact
    changes = {k: jnp.broadcast_to(v[k], jnp.shape(getattr(c, k))).astype(c.stiffness.dtype)
               for k in ("stiffness", "damping", "mu_static", "mu_dynamic") if k in v}
    scene = scene.replace(contact=c.replace(**changes))
    if "slope" in v:
        t = scene.terrain
        n0 = jnp.stack([-jnp.sin(v["slope"]), 0.0 * v["slope"], jnp.cos(v["slope"])])
        scene = scene.replace(terrain=t.replace(normal=t.normal.at[0].set(n0.astype(
            t.normal.dtype))))
    sh = scene.shoves
    mag, ang = v["shove_force"], v["shove_direction"]
    force = jnp.stack([mag * jnp.cos(ang), mag * jnp.sin(ang), 0.0 * mag])
    sh = dataclasses.replace(sh, force=force[None].astype(sh.force.dtype),
                             start=jnp.reshape(v["shove_time"], (1,)).astype(sh.start.dtype))
    return model, scene.replace(shoves=sh)


def _with_defaults(names, values, defaults: dict):
    """{name: value}: one rollout's ``values`` (P,) by ``names``, and ``defaults`` for the
    other names the scenario always reads."""
    v = dict(defaults)
    v.update({n: values[i] for i, n in enumerate(names)})
    return v


def _one_shove(model, body: int, dtype):
    import jax.numpy as jnp

    from jaxsim import actuator

    return actuator.Shove(body=jnp.asarray([body], jnp.int32), force=jnp.zeros((1, 3), dtype),
                          point=jnp.zeros((1, 3), dtype), start=jnp.zeros((1,), dtype),
                          duration=jnp.full((1,), SHOVE_DURATION, dtype))


def drop_program(loaded, defn: dict, names: tuple, values: np.ndarray) -> Program:
    """The ``drop`` scenario (module docstring): zero torque from the model's start state
    (first keyframe, else its reference pose) with every free body raised by
    ``drop_height``, for ``duration`` s (default 1) at the model's timestep, float32."""
    import jax
    import jax.numpy as jnp

    from jaxsim import integrate, kinematics, runfile, sim
    from jaxsim.model import from_mjmodel
    from jaxsim.types import JointType

    dtype = jnp.float32
    params = defn["params"]
    model = from_mjmodel(loaded.mjmodel, loaded.source).astype(dtype)
    scene = sim.build_scene(loaded, model, params.get("contact"), params.get("actuator"))
    if scene.points is None:
        raise SweepInputError(f"{loaded.source}: the model has no contact points to drop on")
    scene = scene.replace(shoves=_one_shove(model, 1, dtype))
    state0 = sim.start_state(loaded, model, scene)
    topo = model.topo
    lift = np.zeros(topo.nq)
    for j, t in enumerate(topo.joint_type):
        if t == JointType.FREE:
            lift[topo.joint_qadr[j] + 2] = 1.0
    dt = float(model.timestep)
    duration = float(defn["duration"] or 1.0)
    n_steps = max(2, round(duration / dt))
    defaults = {"drop_height": 0.05, "shove_force": 0.0, "shove_time": 0.0,
                "shove_direction": 0.5 * np.pi, "noise": 0.0}
    robot = tuple(range(1, topo.nbody))
    lift_j = jnp.asarray(lift, dtype)

    def log(m, s, st, info):
        kin = kinematics.forward_kinematics(m, st.qpos)
        c = info.contact
        return {"com_z": kinematics.center_of_mass(m, kin)[2],
                "speed": jnp.max(jnp.abs(st.qvel)),
                "force": jnp.linalg.norm(jnp.sum(c.force, 0)), "depth": jnp.max(c.depth)}

    def inputs(base, values, eps):
        v = _with_defaults(names, values, defaults)
        m, s = _physics(base["model"], base["scene"], names, v, robot)
        st = base["state"]
        st = st.replace(qpos=st.qpos + v["drop_height"] * lift_j,
                        qvel=st.qvel + v["noise"] * eps)
        return m, s, st

    def rollout(base, values, eps):
        TRACES["drop"] += 1
        m, s, st = inputs(base, values, eps)
        _, _, health, lg = integrate.rollout(m, s, st, n_steps, dt=dt, log=log)
        t = (jnp.arange(n_steps, dtype=dtype) + 1) * jnp.asarray(dt, dtype)
        touched = lg["force"] > 0
        first = jnp.where(jnp.any(touched), jnp.argmax(touched), n_steps - 1)
        k = jnp.arange(n_steps)
        vz = jnp.diff(lg["com_z"], prepend=lg["com_z"][:1])
        up = (vz > 0) & (k > first)
        low = jnp.where(jnp.any(up), jnp.argmax(up) - 1, n_steps - 1)
        rebound = jnp.max(jnp.where(k >= low, lg["com_z"], -jnp.inf)) - lg["com_z"][low]
        moving = lg["speed"] >= SETTLE_SPEED
        last = jnp.max(jnp.where(moving, k, -1))
        settle = jnp.where(last < n_steps - 1, jnp.where(last < 0, 0.0, t[last]), jnp.nan)
        out = {"diverged": health.diverged, "settle_time": settle, "rebound_height": rebound,
               "peak_contact_force": jnp.max(lg["force"]),
               "max_penetration": jnp.maximum(jnp.max(lg["depth"]), 0.0)}
        return {k: jnp.asarray(x, dtype) for k, x in out.items()}

    base = {"model": model, "scene": scene, "state": state0}

    @jax.jit
    def full_run(base, values, eps):
        m, s, st = inputs(base, values, eps)
        _, _, health, lg = integrate.rollout(m, s, st, n_steps, dt=dt, log=sim.standard_log)
        return lg, health

    def trajectory(values, eps):
        lg, health = full_run(base, jnp.asarray(values, dtype), jnp.asarray(eps, dtype))
        lg = jax.tree_util.tree_map(np.asarray, lg)
        arrays = sim.run_arrays(loaded, lg, health)
        runfile.validate(dict(arrays, schema=np.asarray(runfile.SCHEMA)))
        return arrays

    per = 4 * n_steps * 8 + 4 * 40 * (topo.nq + topo.nv + 10 * scene.points.num)
    return Program("drop", names, base, rollout, trajectory, topo.nv, n_steps * dt, per, None)


def walk_program(loaded, defn: dict, names: tuple, values: np.ndarray) -> Program:
    """The ``walk`` and ``push`` scenarios (module docstring): ``jaxsim walk``'s set-up
    (gains and gait from the parameter file, arm yaw compensation on) or ``jaxsim push``'s,
    from t = 0 (the standing phase included) for ``duration`` s or the whole walk of
    ``steps`` steps (walk default 2; push: :class:`~jaxsim.control.walking.PushParams`'
    steps); the physics sees the swept values, the controller plans with the nominal
    model; each rollout's plan is built in the program from its gait values and the
    terrain under its footholds."""
    import jax
    import jax.numpy as jnp

    from jaxsim import contact, runfile
    from jaxsim.control import closed_loop, gain_tuning, walking, wbc
    from jaxsim.control import reference as R
    from jaxsim.control.plan import command

    dtype = jnp.float32
    scenario = defn["scenario"]
    params = defn["params"]
    _, gait_kw = walking.split_controller_params(params.get("controller"))
    push = scenario == "push"
    period = closed_loop.DT * closed_loop.CONTROL_EVERY
    if push:
        pp = walking.PushParams(steps=defn["steps"] or walking.PushParams.steps)
        setup, gait, _, face_x = walking.push_setup(loaded, pp, params)
        plan_push = walking.push_plan(setup, gait, pp, face_x)
        blocks = []
    else:
        steps = defn["steps"] or 2
        gait = walking.default_gait(steps, **gait_kw)
        if defn["duration"] is not None:
            fit = (defn["duration"] - float(gait.init_hold) - float(gait.ds_duration)) / (
                float(gait.ss_duration) + float(gait.ds_duration))
            gait = gait.replace(n_steps=max(1, math.floor(fit)))
        setup, gait, _ = walking.walk_setup(loaded, defn["terrain"], int(gait.n_steps), params,
                                            gait=gait)
        blocks = []
        if defn["terrain"] == "uneven":
            base_setup = walking.make_setup(loaded, params)
            x0 = float(walking.measured_feet(base_setup)[:, 0].mean())
            blocks = walking.uneven_blocks(int(gait.n_steps), float(gait.step_length), x0)
            if setup.scene.terrain.num_boxes != len(blocks):
                raise SweepInputError("--terrain uneven needs a model without world boxes of "
                                      "its own (they would be moved as blocks)")
    gains0 = walking.walk_gains(params)
    gait0 = gait.replace(**{k: jnp.asarray(getattr(gait, k), dtype) for k in walking.GAIT_KEYS})
    rmap = setup.rmap
    scene0 = setup.scene.replace(shoves=_one_shove(setup.model, rmap.torso_body, dtype))
    gait_max = gait
    for k in ("ss_duration", "ds_duration", "final_hold"):
        col = _column(names, values, {}, k, float(getattr(gait, k)))
        gait_max = gait_max.replace(**{k: float(col.max())})
    horizon = (defn["duration"] if defn["duration"] is not None
               else float(R.walk_duration(gait_max)))
    n_control = max(1, round(horizon / period))
    num_samples = max(R.reference_length(gait_max, walking.REF_DT),
                      math.floor(horizon / walking.REF_DT) + 2)
    if push:
        num_samples = plan_push.ref.num_samples
    t_first = float(gait.init_hold) + float(gait.ds_duration) + 0.5 * float(gait.ss_duration)
    defaults = {"shove_force": 0.0, "shove_time": t_first, "shove_direction": 0.5 * np.pi,
                "noise": 0.0, "block_height": 0.04}
    pattern = np.asarray([b[4] for b in blocks], np.float64)
    pattern = pattern / max(pattern.max(), 1e-9) if len(blocks) else pattern
    feet0 = walking.measured_feet(setup)
    heading = np.arctan2(np.sin(feet0[:, 3]).sum(), np.cos(feet0[:, 3]).sum())
    fwd = jnp.asarray([np.cos(heading), np.sin(heading)], dtype)
    mid0 = jnp.asarray(feet0[:, :2].mean(0), dtype)
    feet_start = (jnp.asarray(np.r_[feet0[0, :3], feet0[0, 3]], dtype),
                  jnp.asarray(np.r_[feet0[1, :3], feet0[1, 3]], dtype))

    def plan_on(gait_v, terrain):
        """The walk's plan for the gait ``gait_v`` on ``terrain`` (footholds at its height)."""
        fs = R.footstep_plan(gait_v, *feet_start, None)
        h = gain_tuning.foothold_heights(terrain, fs.footholds[:, :2])
        with jax.ensure_compile_time_eval():  # the set-up's own numbers stay concrete
            return walking.make_plan(setup, gait_v, arm_compensation=True, foothold_heights=h,
                                     num_samples=num_samples)

    plan0 = plan_push if push else plan_on(gait0, scene0.terrain)
    # the plan is built per rollout only where a swept value changes it
    plan_varies = not push and any(k in names for k in (*walking.GAIT_KEYS, "block_height",
                                                        "slope"))
    cs0 = walking.initial_controller_state(setup, gains0, plan0)
    box_q = walking.free_box_qadr(setup.model, setup.box_body) if push else None
    hands = closed_loop.hand_point_indices(setup.scene.points, rmap)
    sole = np.asarray(closed_loop.sole_indices(setup.scene.points, rmap), int)
    tuning_log = gain_tuning.tuning_log(rmap)
    walk_end = float(gait.init_hold) + (int(gait.n_steps) + int(gait.close_feet)) * (
        float(gait.ss_duration) + float(gait.ds_duration)) + float(gait.ds_duration)

    def log(m, s, st, info):
        out = tuning_log(m, s, st, info)
        c = info.contact
        f, p = c.force[sole], c.position[sole]
        loaded_pts = (f[:, 2] > 0) & c.active[sole]
        margin = contact.zmp_margin(out["zmp"], contact.support_polygon(p, loaded_pts))
        arm = p[:, :2] - out["zmp"][None]
        kin_feet = p[:, :2].mean(0)
        keep = {k: out[k] for k in ("time", "zmp", "support", "com", "base_height",
                                    "fall_ground", "qpos")}
        keep.update(margin=margin, loaded=jnp.any(loaded_pts), feet_mid=kin_feet,
                    yaw=jnp.sum(arm[:, 0] * f[:, 1] - arm[:, 1] * f[:, 0]),
                    force=jnp.linalg.norm(jnp.sum(c.force, 0)), depth=jnp.max(c.depth),
                    hand=jnp.linalg.norm(jnp.sum(c.force[np.asarray(hands[1], int)], 0))
                    if hands[1] else jnp.zeros((), dtype))
        return keep

    def inputs(base, values, eps):
        v = _with_defaults(names, values, defaults)
        m, s = _physics(base["model"], base["scene"], names, v, rmap.robot_bodies)
        gains = base["gains"].replace(**{
            k: jnp.broadcast_to(v[k], jnp.shape(getattr(base["gains"], k))).astype(dtype)
            for k in wbc.GAIN_NAMES if k in v})
        if len(blocks):
            s = s.replace(terrain=gain_tuning.block_terrain(
                s.terrain, (v["block_height"] * jnp.asarray(pattern)).astype(dtype)))
        plan = base["plan"]
        if plan_varies:
            plan = plan_on(base["gait"].replace(**{k: jnp.asarray(v[k], dtype)
                                                   for k in walking.GAIT_KEYS if k in v}),
                           s.terrain)
        st = base["state"]
        st = st.replace(qvel=st.qvel + (v["noise"] * eps).astype(dtype))
        return m, s, gains, plan, st

    def rollout(base, values, eps):
        TRACES[scenario] += 1
        m, s, gains, plan, st = inputs(base, values, eps)
        _, _, health, lg = closed_loop.walk_rollout(m, s, rmap, gains, plan, st, base["cs"],
                                                    n_control, controller_model=setup.model,
                                                    log=log)
        fell = gain_tuning.fell(lg, health)
        bad = (lg["base_height"] < walking.FALL_BASE_HEIGHT) | lg["fall_ground"]
        t = lg["time"]
        t_fall = jnp.where(jnp.any(bad), t[jnp.argmax(bad)],
                           jnp.where(health.diverged, 0.0, jnp.inf))
        up_to = t <= t_fall
        zref, cref = jax.vmap(lambda tt: (R.sample(plan.ref, tt).zmp,
                                          command(rmap, plan, tt).com))(t)
        sup = lg["loaded"] & up_to
        nsup = jnp.maximum(jnp.sum(sup), 1)
        margin = lg["margin"]
        walk = (t >= float(gait.init_hold)) & (t <= walk_end) & up_to
        rms = lambda e, w: jnp.sqrt(jnp.sum(jnp.where(w, e, 0.0)) / jnp.maximum(jnp.sum(w), 1))
        nan = jnp.asarray(jnp.nan, dtype)
        out = {
            "fell": fell.astype(dtype),
            "fall_time": jnp.where(jnp.isfinite(t_fall), t_fall, nan),
            "diverged": health.diverged.astype(dtype),
            "distance": (lg["feet_mid"][-1] - mid0) @ fwd,
            "zmp_in_support_fraction": jnp.where(
                jnp.any(sup), jnp.sum(sup & (margin >= walking.MARGIN_INSIDE)) / nsup, 0.0),
            "zmp_margin_min": jnp.where(jnp.any(sup), jnp.min(jnp.where(sup, margin, jnp.inf)),
                                        nan),
            "zmp_tracking_rms": rms(jnp.sum((lg["zmp"] - zref) ** 2, -1), up_to),
            "com_tracking_rms": rms(jnp.sum((lg["com"] - cref) ** 2, -1), up_to),
            "yaw_moment_rms": jnp.where(jnp.any(walk), rms(lg["yaw"] ** 2, walk), nan),
            "peak_contact_force": jnp.max(lg["force"]),
            "max_penetration": jnp.maximum(jnp.max(lg["depth"]), 0.0),
        }
        if push:
            box = lg["qpos"][:, box_q:box_q + 2]
            out["box_displacement"] = jnp.linalg.norm(box[-1] - base["state"].qpos[
                box_q:box_q + 2])
            out["peak_hand_force"] = jnp.max(lg["hand"])
        return {k: jnp.asarray(x, dtype) for k, x in out.items()}

    base = {"model": setup.model, "scene": scene0, "gains": gains0, "gait": gait0,
            "state": setup.state0, "cs": cs0, "plan": plan0}

    @jax.jit
    def full_run(base, values, eps):
        m, s, gains, plan, st = inputs(base, values, eps)
        _, _, health, lg = closed_loop.walk_rollout(m, s, rmap, gains, plan, st, base["cs"],
                                                    n_control, controller_model=setup.model)
        return lg, health, plan, m, s

    def trajectory(values, eps):
        lg, health, plan, m, s = full_run(base, jnp.asarray(values, dtype),
                                          jnp.asarray(eps, dtype))
        lg = jax.tree_util.tree_map(np.asarray, lg)
        shown = dataclasses.replace(setup, model=m, scene=s)
        if len(blocks):
            heights = np.asarray(s.terrain.box_center[:, 2] + s.terrain.box_half[:, 2])
            shown = dataclasses.replace(shown, loaded=walking.add_blocks(
                loaded, [b[:4] + (float(h),) for b, h in zip(blocks, heights)]))
        arrays = walking.run_arrays(shown, plan, lg, health)
        runfile.validate(dict(arrays, schema=np.asarray(runfile.SCHEMA)))
        return arrays

    P = setup.scene.points.num
    nq, nv = setup.model.topo.nq, setup.model.topo.nv
    per_period = 4 * (nq + 3 * 2 + 12 + 2)
    per = n_control * per_period + 4 * (40 * (nq + nv + 10 * P) + 4 * num_samples * 60)
    return Program(scenario, names, base, rollout, trajectory, nv, n_control * period, per,
                   walking.MAX_VMAP)


_PROGRAMS: dict = {}


def program_values(defn: dict) -> tuple[tuple[str, ...], np.ndarray]:
    """The names and values (N, P) a program reads per rollout: the swept parameters,
    then the ``set`` ones (every value a leaf: neither recompiles)."""
    names, values = sweep_points(defn)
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
                                      "terrain")}
    key_parts["names"] = names
    key_parts["longest"] = {k: float(values[:, names.index(k)].max()) for k in
                            ("ss_duration", "ds_duration", "final_hold") if k in names}
    key = json.dumps(key_parts, sort_keys=True)
    if key not in _PROGRAMS:
        build = drop_program if defn["scenario"] == "drop" else walk_program
        _PROGRAMS[key] = build(loaded, dict(defn, set={}), names, values)
    return _PROGRAMS[key]


# ------------------------------------------------------------------------------------------
# execution: chunks, devices, processes
# ------------------------------------------------------------------------------------------


def device_mesh():
    """A 1-D ``Mesh`` named ``"batch"`` over this process's devices."""
    import jax
    from jax.sharding import Mesh

    return Mesh(np.asarray(jax.local_devices()), ("batch",))


def chunk_size(program: Program, n_rollouts: int, n_devices: int, backend: str,
               memory_bytes: int, requested: int | None = None) -> tuple[int, str]:
    """Rollouts per chunk and why: ``requested``, else as many as a quarter of
    ``memory_bytes`` holds at the program's estimate per rollout, at most ``n_rollouts``
    and (CPU) the program's cap; a multiple of ``n_devices`` (the shards are equal)."""
    if requested is not None:
        n, why = requested, "--chunk-size"
    else:
        fit = max(1, memory_bytes // 4 // max(program.bytes_per_rollout, 1))
        n, why = min(fit, n_rollouts), (f"~{program.bytes_per_rollout / 1e6:.2f} MB per "
                                        f"rollout, a quarter of {memory_bytes / 1e9:.1f} GB")
        if n == n_rollouts and n < fit:
            why += f"; all {n_rollouts} rollouts fit"
        if backend == "cpu" and program.max_chunk is not None and n > program.max_chunk:
            n, why = program.max_chunk, (f"the CPU cap of the walking program "
                                         f"(walking.MAX_VMAP = {program.max_chunk})")
    n = max(n_devices, -(-n // n_devices) * n_devices)
    return n, why


def _memory_bytes(device) -> int:
    stats = device.memory_stats() if hasattr(device, "memory_stats") else None
    if stats and stats.get("bytes_limit"):
        return int(stats["bytes_limit"])
    try:
        return int(os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))
    except (ValueError, OSError, AttributeError):
        return 4 << 30


def chunks_of(todo: list[int], size: int) -> list[tuple[int, int]]:
    """Consecutive ``(start, stop)`` ranges of at most ``size`` over the sorted rollout
    indices ``todo`` (a range never spans a finished rollout)."""
    out = []
    for _, grp in itertools.groupby(enumerate(todo), key=lambda p: p[1] - p[0]):
        idx = [i for _, i in grp]
        for a in range(0, len(idx), size):
            out.append((idx[a], idx[min(a + size, len(idx)) - 1] + 1))
    return out


def process_share(chunks: list, process_index: int, process_count: int) -> list:
    """The chunks process ``process_index`` of ``process_count`` runs: every
    ``process_count``-th, starting at its index (together they cover every chunk once)."""
    return chunks[process_index::process_count]


def _compiled(program: Program, mesh):
    """The chunk program: ``vmap`` of the rollout, the batch axis sharded over ``mesh``
    (one per program and mesh)."""
    import jax
    from jax.sharding import NamedSharding, PartitionSpec

    key = tuple(d.id for d in mesh.devices.ravel())
    if key not in program.compiled:
        batch = NamedSharding(mesh, PartitionSpec("batch"))
        whole = NamedSharding(mesh, PartitionSpec())
        program.compiled[key] = jax.jit(jax.vmap(program.rollout, in_axes=(None, 0, 0)),
                                        in_shardings=(whole, batch, batch),
                                        out_shardings=batch)
    return program.compiled[key]


def rollout_noise(seed: int, start: int, stop: int, nv: int) -> np.ndarray:
    """Standard normal draws (stop − start, nv) of rollouts ``start..stop-1``, each from
    ``default_rng([seed, index])`` (independent of how rollouts are chunked)."""
    return np.stack([np.random.default_rng([seed, i]).normal(size=nv)
                     for i in range(start, stop)])


def _chunk_path(out: Path, start: int, stop: int) -> Path:
    return out / CHUNK_DIR / f"rollouts-{start:07d}-{stop:07d}.npz"


def _atomic_write(path: Path, write) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name + ".", suffix=".tmp")
    os.close(fd)
    try:
        write(tmp)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def _done(out: Path, n: int) -> np.ndarray:
    """(n,) bool: rollouts whose chunk file exists."""
    done = np.zeros(n, bool)
    for p in (out / CHUNK_DIR).glob("rollouts-*-*.npz"):
        a, b = (int(x) for x in p.stem.split("-")[1:3])
        done[a:b] = True
    return done


def _load_results(out: Path, n: int, metrics) -> dict:
    res = {k: np.full(n, np.nan) for k in metrics}
    for p in sorted((out / CHUNK_DIR).glob("rollouts-*-*.npz")):
        a, b = (int(x) for x in p.stem.split("-")[1:3])
        with np.load(p) as f:
            for k in metrics:
                res[k][a:b] = f[k]
    return res


def prepare_out_dir(out: Path, defn: dict, overwrite: bool) -> None:
    """Store the definition in ``out`` (``sweep.json``); refuse another sweep's directory
    unless ``overwrite`` (which removes its chunks and results)."""
    path = out / DEFINITION_FILE
    text = json.dumps(defn, indent=2, sort_keys=True) + "\n"
    if path.exists():
        if path.read_text() == text:
            return
        if not overwrite:
            raise SweepInputError(f"{out} holds another sweep (its {DEFINITION_FILE} differs "
                                  f"from these arguments): use another --out or --overwrite")
        for p in (out / CHUNK_DIR).glob("*"):
            p.unlink()
        for name in ("results.csv", "summary.json"):
            if (out / name).exists():
                (out / name).unlink()
    out.mkdir(parents=True, exist_ok=True)
    _atomic_write(path, lambda tmp: Path(tmp).write_text(text))


def run_sweep(loaded, defn: dict, out_dir, *, overwrite: bool = False, progress: bool = True,
              chunk: int | None = None, after_chunk=None, say=None) -> dict | None:
    """Run a checked definition into ``out_dir``: the chunks not yet there (this process's
    share), then (process 0) ``results.csv``, ``summary.json``, plots and the saved
    trajectories. ``chunk``: rollouts per chunk (default :func:`chunk_size`);
    ``after_chunk(start, stop)`` is called after each chunk is written; ``say`` prints a
    line (default stderr). Returns the summary (``None`` on processes other than 0)."""
    import jax
    import jax.numpy as jnp

    say = say or (lambda s: print(s, file=sys.stderr))
    out = Path(out_dir)
    pid, pcount = jax.process_index(), jax.process_count()
    if pid == 0:
        prepare_out_dir(out, defn, overwrite)
    else:
        _wait_for(lambda: (out / DEFINITION_FILE).exists(), "the definition")
    names, values = sweep_points(defn)
    _, program_rows = program_values(defn)
    n = len(values)
    program = build_program(loaded, defn)
    metrics = METRICS[defn["scenario"]]
    mesh = device_mesh()
    ndev = mesh.devices.size
    size, why = chunk_size(program, n, ndev, jax.default_backend(),
                           _memory_bytes(jax.local_devices()[0]), chunk)
    todo = [int(i) for i in np.flatnonzero(~_done(out, n))]
    mine = process_share(chunks_of(todo, size), pid, pcount)
    say(f"sweep: {n} rollouts of {defn['scenario']}, {n - len(todo)} done before; chunks of "
        f"{size} ({why}) over {ndev} device(s), process {pid} of {pcount} runs "
        f"{len(mine)} chunk(s)")
    fn = _compiled(program, mesh)
    base = jax.device_put(program.base, jax.sharding.NamedSharding(
        mesh, jax.sharding.PartitionSpec()))
    bar = None
    if progress and mine:
        from tqdm import tqdm

        bar = tqdm(total=sum(b - a for a, b in mine), unit="rollout", desc="sweep",
                   file=sys.stderr)
    t_start = _time.perf_counter()
    ran, first_chunk_s = 0, None
    for a, b in mine:
        t0 = _time.perf_counter()
        pad = size - (b - a)
        vals = np.concatenate([program_rows[a:b], np.repeat(program_rows[b - 1:b], pad, 0)])
        eps = rollout_noise(defn["seed"], a, b, program.nv)
        eps = np.concatenate([eps, np.repeat(eps[-1:], pad, 0)])
        res = fn(base, jnp.asarray(vals, jnp.float32), jnp.asarray(eps, jnp.float32))
        res = {k: np.asarray(v, np.float32)[:b - a] for k, v in res.items()}
        _atomic_write(_chunk_path(out, a, b), lambda tmp: np.savez(open(tmp, "wb"), **res))
        ran += b - a
        if first_chunk_s is None:
            first_chunk_s = _time.perf_counter() - t0
        if bar is not None:
            bar.update(b - a)
        if after_chunk is not None:
            after_chunk(a, b)
    if bar is not None:
        bar.close()
    wall = _time.perf_counter() - t_start
    if pid != 0:
        return None
    _wait_for(lambda: _done(out, n).all(), "the other processes' chunks")
    results = _load_results(out, n, metrics)
    status = rollout_status(results)
    _atomic_write(out / "results.csv",
                  lambda tmp: Path(tmp).write_text(results_csv(names, values, results, status)))
    timing = {"wall_time_s": wall, "rollouts_run": ran, "first_chunk_s": first_chunk_s,
              "chunk_size": size, "chunk_size_reason": why, "sim_seconds": program.sim_seconds,
              "devices": [str(d) for d in jax.devices()], "device_count": jax.device_count(),
              "processes": pcount}
    summary = summarize(defn, names, values, results, status, timing)
    saved = save_trajectories(program, defn, program_rows, results, status, out)
    summary["trajectories"] = [str(p) for p in saved]
    summary["plots"] = [str(p) for p in plot_sweep(names, values, results, status, out,
                                                   defn["scenario"])]
    _atomic_write(out / "summary.json",
                  lambda tmp: Path(tmp).write_text(json.dumps(summary, indent=2) + "\n"))
    return summary


def _wait_for(ready, what: str, poll_s: float = 1.0) -> None:
    while not ready():
        _time.sleep(poll_s)


# ------------------------------------------------------------------------------------------
# outputs
# ------------------------------------------------------------------------------------------


def rollout_status(results: dict) -> np.ndarray:
    """``diverged``, else ``fell`` (walk, push), else ``ok``, per rollout."""
    n = len(next(iter(results.values())))
    status = np.full(n, "ok", dtype=object)
    if "fell" in results:
        status[results["fell"] > 0.5] = "fell"
    status[results["diverged"] > 0.5] = "diverged"
    return status


def _fmt(x: float) -> str:
    return "" if not np.isfinite(x) else f"{float(np.float32(x)):.9g}"


def results_csv(names, values, results: dict, status) -> str:
    """``results.csv``: ``rollout``, the swept parameters, ``status``, the metrics; one
    row per rollout in the sweep's order (floats with 9 significant digits; an undefined
    value is empty)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["rollout", *names, "status", *results])
    for i in range(len(values)):
        w.writerow([i, *(f"{v:.10g}" for v in values[i]), status[i],
                    *(_fmt(results[k][i]) for k in results)])
    return buf.getvalue()


def summarize(defn, names, values, results, status, timing) -> dict:
    """``summary.json``: counts, fall and divergence rates, the best rollout per metric
    (lowest, or highest for :data:`HIGHER_IS_BETTER`; among rollouts that neither fell nor
    diverged), timing (this run's wall time, rollouts/s and simulated s per wall s over
    the rollouts it ran), devices and processes."""
    n = len(values)
    counts = {s: int(np.sum(status == s)) for s in ("ok", "fell", "diverged")}
    best = {}
    good = status == "ok"
    for k, v in results.items():
        if k in ("fell", "diverged", "fall_time"):
            continue
        ok = good & np.isfinite(v)
        if not ok.any():
            continue
        idx = np.flatnonzero(ok)
        i = int(idx[np.argmax(v[ok]) if k in HIGHER_IS_BETTER else np.argmin(v[ok])])
        best[k] = {"value": float(v[i]), "rollout": i,
                   "params": {nm: float(values[i, j]) for j, nm in enumerate(names)}}
    wall, ran = timing["wall_time_s"], timing["rollouts_run"]
    return {"scenario": defn["scenario"], "model": defn["model"], "rollouts": n,
            "swept": list(names), "set": defn["set"], "counts": counts,
            "fall_rate": counts["fell"] / n, "divergence_rate": counts["diverged"] / n,
            "best": best, **timing,
            "rollouts_per_s": ran / wall if ran and wall > 0 else None,
            "simulated_s_per_wall_s": ran * timing["sim_seconds"] / wall if ran and wall > 0
            else None}


def _ranked(results, status, scenario) -> np.ndarray:
    """Rollout indices best first: ok before fell before diverged, then by
    ``com_tracking_rms`` (walk, push) or ``max_penetration`` (drop)."""
    key = results["max_penetration" if scenario == "drop" else "com_tracking_rms"]
    rank = np.select([status == "ok", status == "fell"], [0, 1], 2)
    return np.lexsort((np.nan_to_num(key, nan=np.inf), rank))


def save_trajectories(program, defn, rows, results, status, out: Path) -> list:
    """Run files of ``save_trajectories`` rollouts, rerun with full logs: the best, the
    worst and (beyond two) random others, as ``trajectories/rollout-NNNNNNN.npz``
    (``jaxsim view`` opens each)."""
    from jaxsim import runfile

    k = min(defn["save_trajectories"], len(rows))
    if k == 0:
        return []
    order = _ranked(results, status, defn["scenario"])
    picks = [int(order[0])] + ([int(order[-1])] if k > 1 else [])
    rest = [i for i in order if i not in picks]
    rng = np.random.default_rng(defn["seed"])
    picks += [int(i) for i in rng.choice(rest, size=k - len(picks), replace=False)] if k > 2 \
        else []
    paths = []
    for i in picks:
        eps = rollout_noise(defn["seed"], i, i + 1, program.nv)[0]
        arrays = program.trajectory(rows[i], eps)
        paths.append(runfile.write_run(out / "trajectories" / f"rollout-{i:07d}.npz", arrays))
    return paths


def plot_sweep(names, values, results, status, out: Path, scenario: str) -> list:
    """PNG plots: one swept parameter: every metric against it (``metrics.png``); two:
    heatmaps (grid) or scatter maps (random) of the fall rate (walk, push; the divergence
    rate for drop) and of a tracking metric (``map_<metric>.png``); more: each metric's
    mean in bins of each parameter (``marginals.png``)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paths = []
    shown = [k for k in results if k not in ("diverged",)]
    x = values
    if len(names) == 1:
        order = np.argsort(x[:, 0], kind="stable")
        cols = 3
        rows = -(-len(shown) // cols)
        fig, axs = plt.subplots(rows, cols, figsize=(4 * cols, 2.6 * rows), squeeze=False)
        for ax, k in zip(axs.ravel(), shown):
            ax.plot(x[order, 0], results[k][order], "o-", ms=3)
            ax.set_xlabel(names[0])
            ax.set_ylabel(f"{k} [{UNITS.get(k, '')}]")
        for ax in axs.ravel()[len(shown):]:
            ax.axis("off")
        fig.tight_layout()
        paths.append(out / "metrics.png")
        fig.savefig(paths[-1], dpi=110)
        plt.close(fig)
        return paths
    if len(names) == 2:
        rate = (status == "diverged") if scenario == "drop" else (status != "ok")
        track = "max_penetration" if scenario == "drop" else "com_tracking_rms"
        for label, z in (("fall_rate" if scenario != "drop" else "divergence_rate",
                          rate.astype(float)), (track, results[track])):
            fig, ax = plt.subplots(figsize=(5.5, 4.5))
            ux, uy = np.unique(x[:, 0]), np.unique(x[:, 1])
            if len(ux) * len(uy) <= len(x) and len(ux) > 1 and len(uy) > 1:
                grid = np.full((len(uy), len(ux)), np.nan)
                for a in range(len(ux)):
                    for b in range(len(uy)):
                        sel = (x[:, 0] == ux[a]) & (x[:, 1] == uy[b])
                        if sel.any():
                            grid[b, a] = np.nanmean(z[sel])
                im = ax.pcolormesh(ux, uy, grid, shading="nearest")
            else:
                im = ax.scatter(x[:, 0], x[:, 1], c=z, s=18)
            fig.colorbar(im, ax=ax, label=label)
            ax.set_xlabel(names[0])
            ax.set_ylabel(names[1])
            ax.set_title(label)
            fig.tight_layout()
            paths.append(out / f"map_{label}.png")
            fig.savefig(paths[-1], dpi=110)
            plt.close(fig)
        return paths
    fig, axs = plt.subplots(len(shown), len(names), figsize=(3.2 * len(names),
                                                             2.2 * len(shown)), squeeze=False)
    for j, nm in enumerate(names):
        edges = np.unique(np.quantile(x[:, j], np.linspace(0, 1, 9)))
        which = np.clip(np.searchsorted(edges, x[:, j], side="right") - 1, 0,
                        max(len(edges) - 2, 0))
        centres = [x[which == b, j].mean() for b in range(max(len(edges) - 1, 1))
                   if (which == b).any()]
        for r, k in enumerate(shown):
            means = [np.nanmean(results[k][which == b]) for b in range(max(len(edges) - 1, 1))
                     if (which == b).any()]
            axs[r, j].plot(centres, means, "o-", ms=3)
            axs[r, j].set_xlabel(nm)
            if j == 0:
                axs[r, j].set_ylabel(k)
    fig.tight_layout()
    paths.append(out / "marginals.png")
    fig.savefig(paths[-1], dpi=100)
    plt.close(fig)
    return paths


# ------------------------------------------------------------------------------------------
# the command
# ------------------------------------------------------------------------------------------


def _read_config(path) -> dict:
    import tomllib

    p = Path(path)
    if not p.is_file():
        raise SweepInputError(f"--config {path}: no such file")
    try:
        data = tomllib.loads(p.read_text())
    except tomllib.TOMLDecodeError as e:
        raise SweepInputError(f"--config {path}: malformed TOML ({e})") from None
    known = {"scenario", "model", "grid", "log", "random", "lhs", "seed", "set", "params",
             "duration", "steps", "terrain", "save_trajectories", "out", "chunk_size"}
    bad = sorted(set(data) - known)
    if bad:
        raise SweepInputError(f"--config {path}: unknown key {bad[0]!r} (known: "
                              f"{', '.join(sorted(known))})")
    return data


def definition_from_args(args, body_names_of=None) -> tuple[dict, dict]:
    """``(definition, options)`` from ``jaxsim sweep``'s arguments merged over its
    ``--config`` TOML (the command line wins; grids and ``set`` values by name).
    ``options``: ``out``, ``chunk_size``. ``body_names_of(model)`` lists a model's bodies
    (checks ``mass_scale:BODY``)."""
    from jaxsim import sim

    cfg = _read_config(args.config) if args.config else {}
    pick = lambda key, default=None: (getattr(args, key) if getattr(args, key) is not None
                                      else cfg.get(key, default))
    grids = {}
    cg = cfg.get("grid", {})
    if isinstance(cg, dict):  # [grid] NAME = [LO, HI, N]
        for name, spec in cg.items():
            if not (isinstance(spec, list) and len(spec) == 3):
                raise SweepInputError(f"--config grid.{name}: expected [LO, HI, N]")
            grids[name] = (name, float(spec[0]), float(spec[1]), int(spec[2]))
    else:  # grid = ["NAME=LO:HI:N", ...]
        grids.update((g[0], g) for g in map(parse_grid, cg))
    grids.update((g[0], g) for g in map(parse_grid, args.grid or ()))
    fixed = {k: float(v) for k, v in cfg.get("set", {}).items()}
    for item in args.set or ():
        name, sep, value = item.partition("=")
        if not sep or not name.strip():
            raise SweepInputError(f"--set expects NAME=VALUE, got {item!r}")
        try:
            fixed[name.strip()] = float(value)
        except ValueError:
            raise SweepInputError(f"--set {name.strip()}: {value!r} is not a number") from None
    params_path = pick("params")
    params = sim.load_params_file(params_path) if params_path else {}
    scenario = pick("scenario")
    if scenario is None:
        raise SweepInputError("--scenario drop|walk|push is required")
    model = pick("model", "humanoid")
    out = pick("out")
    if out is None:
        raise SweepInputError("--out DIR is required")
    defn = make_definition(
        scenario, list(grids.values()), model=model, log=tuple(args.log or cfg.get("log", ())),
        random=pick("random"), lhs=bool(args.lhs or cfg.get("lhs", False)),
        seed=int(pick("seed", 0)), fixed=fixed, params=params, duration=pick("duration"),
        steps=pick("steps"), terrain=pick("terrain", "flat"),
        save_trajectories=int(pick("save_trajectories", 0)),
        body_names=body_names_of(model) if body_names_of else None)
    return defn, {"out": out, "chunk_size": pick("chunk_size")}


def initialize_processes(args) -> None:
    """``jax.distributed.initialize`` when a coordinator is given (``--coordinator`` /
    ``JAXSIM_COORDINATOR``, ``--num-processes`` / ``JAXSIM_NUM_PROCESSES``,
    ``--process-id`` / ``JAXSIM_PROCESS_ID``); nothing for one process."""
    addr = args.coordinator or os.environ.get("JAXSIM_COORDINATOR")
    if not addr:
        return
    import jax

    count = args.num_processes or int(os.environ.get("JAXSIM_NUM_PROCESSES", "0"))
    pid = args.process_id if args.process_id is not None else int(
        os.environ.get("JAXSIM_PROCESS_ID", "-1"))
    if count < 1 or not 0 <= pid < count:
        raise SweepInputError("--coordinator needs --num-processes N >= 1 and --process-id "
                              "in 0..N-1")
    jax.distributed.initialize(coordinator_address=addr, num_processes=count, process_id=pid)


def sweep_command(args) -> int:
    """``jaxsim sweep``: check everything, then run (see :func:`run_sweep`); prints the
    summary and where the outputs are."""
    if args.list_params:
        print(list_params())
        return 0
    from jaxsim.cli import _check_out_dir
    from jaxsim.load import load_mjmodel

    loaded_models = {}

    def body_names_of(model):
        if model not in loaded_models:
            loaded_models[model] = load_mjmodel(model)
        mjm = loaded_models[model].mjmodel
        import mujoco

        return [mujoco.mj_id2name(mjm, mujoco.mjtObj.mjOBJ_BODY, i) for i in range(mjm.nbody)]

    defn, opts = definition_from_args(args, body_names_of)
    out = _check_out_dir(opts["out"])
    path = out / DEFINITION_FILE
    text = json.dumps(defn, indent=2, sort_keys=True) + "\n"
    if path.exists() and path.read_text() != text and not args.overwrite:
        raise SweepInputError(f"{out} holds another sweep (its {DEFINITION_FILE} differs "
                              f"from these arguments): use another --out or --overwrite")
    initialize_processes(args)
    summary = run_sweep(loaded_models[defn["model"]], defn, out, overwrite=args.overwrite,
                        progress=not args.quiet, chunk=opts["chunk_size"])
    if summary is not None:
        print(json.dumps({k: summary[k] for k in ("rollouts", "counts", "fall_rate",
                                                   "divergence_rate", "rollouts_per_s",
                                                   "simulated_s_per_wall_s")}, indent=2))
        print(f"results: {out / 'results.csv'}")
        print(f"summary: {out / 'summary.json'}")
        for p in summary["plots"] + summary["trajectories"]:
            print(f"wrote:   {p}")
    return 0

