"""Sweep definitions: the sweepable parameters, grids and random samples, checks, TOML
configs (``jaxsim sweep``'s arguments), and the metric columns of each scenario."""

from __future__ import annotations

import dataclasses
import itertools
from pathlib import Path

import numpy as np
from jaxsim.errors import InputError
from jaxsim.sim import available_host_bytes

SCENARIOS = ("drop", "walk", "push")
SHOVE_DURATION = 0.1
"""Length of the torso shove (s)."""
SETTLE_SPEED = 0.05
"""A drop has settled once every velocity component stays below this (m/s, rad/s)."""
DEFINITION_FILE = "sweep.json"
CHUNK_DIR = "chunks"
CHUNKING_FILE = "chunks.json"

METRIC_COLUMNS = ("fell", "fall_time", "diverged", "distance", "zmp_in_support_fraction",
                  "zmp_margin_min", "zmp_tracking_rms", "com_tracking_rms", "yaw_moment_rms",
                  "peak_contact_force", "max_penetration")
"""The metric columns of a walking scenario's (walk, push) ``results.csv``, in this order
(the columns other tools read)."""
DROP_COLUMNS = ("fell", "fall_time", "diverged", "distance", "peak_contact_force",
                "max_penetration", "settle_time", "rebound_height", "energy_change")
"""The metric columns of a drop (:func:`jaxsim.sweep.scenarios.drop_program`): no gait, so
no ZMP, tracking or yaw moment; ``distance`` is the CoM's horizontal displacement."""
METRICS = {
    "drop": DROP_COLUMNS,
    "walk": METRIC_COLUMNS,
    "push": METRIC_COLUMNS + ("box_displacement", "peak_hand_force"),
}
"""Columns of ``results.csv`` per scenario (after the swept parameters, ``status`` and
``diverged_reason``). Units: :data:`UNITS`; ``fell``/``diverged`` 0/1; an undefined value
(no fall time, never settled) is an empty cell."""
REASON_COLUMN = "diverged_reason"
"""The ``results.csv`` column saying why a rollout diverged
(:data:`jaxsim.divergence.DIVERGED_REASONS`; empty when it did not)."""
REASON_CODE = "diverged_code"
"""The chunk files' key of :data:`REASON_COLUMN`: an index into
:data:`jaxsim.divergence.DIVERGED_REASONS`."""
UNITS = {"fall_time": "s", "distance": "m", "zmp_in_support_fraction": "-",
         "zmp_margin_min": "m", "zmp_tracking_rms": "m", "com_tracking_rms": "m",
         "yaw_moment_rms": "N m", "peak_contact_force": "N", "max_penetration": "m",
         "settle_time": "s", "rebound_height": "m", "box_displacement": "m",
         "peak_hand_force": "N", "fell": "0/1", "diverged": "0/1", "energy_change": "J",
         "fall_rate": "share of rollouts"}


PATTERNS = {"mass_scale": "mass_scale:BODY", "kp": "kp:ACTUATOR", "kv": "kv:ACTUATOR"}
"""The parameter patterns of :func:`parameters` by the part of a name before its ``:``."""


def _table_key(name: str) -> str:
    """The :func:`parameters` key of parameter ``name`` (``kp:arm`` -> ``kp:ACTUATOR``)."""
    head, sep, _ = name.partition(":")
    return PATTERNS[head] if head in PATTERNS and sep else name


def param_unit(name: str) -> str:
    """The unit of sweep parameter ``name`` (``mass_scale:BODY``, ``kp:ACTUATOR`` and
    ``kv:ACTUATOR`` by their pattern; "" for an unknown name)."""
    p = parameters().get(_table_key(name))
    return p.unit if p is not None else ""


HIGHER_IS_BETTER = {"walk": ("distance", "zmp_in_support_fraction", "zmp_margin_min"),
                    "push": ("distance", "zmp_in_support_fraction", "zmp_margin_min",
                             "box_displacement"),
                    "drop": ()}
"""Per scenario, the metrics whose best rollout is the highest (the others': the lowest;
a drop's best slides least, rebounds least, penetrates least)."""


class SweepInputError(InputError):
    """A bad sweep definition: one line, exit status 2, found before anything runs."""


# ------------------------------------------------------------------------------------------
# run settings (jaxsim.settings)
# ------------------------------------------------------------------------------------------

SETTINGS_FLAGS = ("integrator", "dt", "save_dt", "x64", "no_gravity", "floor", "fixed_base",
                  "clamp_initial_pose", "keep_initial_pose", "stiffness", "damping",
                  "mu_static", "mu_dynamic", "package_path", "no_inertia_repair",
                  "require_contact", "mesh_points")
"""The :class:`jaxsim.settings.RunSettings` flags ``jaxsim sweep`` takes (as ``jaxsim
simulate``), by their ``argparse`` names; a ``--config`` TOML may hold each as a key."""
WALKING_PHYSICS_ONLY = ("integrator", "dt", "save_dt", "x64", "no_gravity", "floor",
                        "fixed_base", "clamp_initial_pose", "keep_initial_pose")
"""Settings that the walk and push scenarios refuse: they run the walking controller's
physics and start (1 ms semi-implicit Euler, float32, its standing pose on its terrain)."""
RECORDED_SETTINGS = ("integrator", "dt", "save_dt", "x64", "no_gravity", "floor",
                     "fixed_base", "clamp_initial_pose", "keep_initial_pose", "package_path",
                     "repair_inertia", "require_contact", "mesh_points")
"""The :class:`~jaxsim.settings.RunSettings` fields a definition records (``settings``;
the parameter file's sections with the contact flags are its ``params``)."""


def _flag(name: str) -> str:
    return "--" + name.replace("_", "-")


def _walking_physics_refused(scenario: str, name: str) -> SweepInputError:
    from jaxsim.control.closed_loop import DT

    return SweepInputError(
        f"{_flag(name)}: the {scenario} scenario runs the walking controller's physics "
        f"({DT * 1e3:g} ms semi-implicit Euler, float32, jaxsim.control.closed_loop.DT, from "
        f"its standing pose); {_flag(name)} applies to the drop scenario only")


def _check_walking_settings(scenario: str, run) -> None:
    """Refuse, for walk and push, a :class:`~jaxsim.settings.RunSettings` that asks for
    other physics or another start than the walking controller's."""
    from jaxsim.settings import RunSettings

    if scenario == "drop":
        return
    default = RunSettings()
    for name in WALKING_PHYSICS_ONLY:
        if getattr(run, name) != getattr(default, name):
            raise _walking_physics_refused(scenario, name)


def settings_record(scenario: str, run) -> dict:
    """The ``settings`` a definition records (JSON-able): :data:`RECORDED_SETTINGS` of
    ``run``; for walk and push the integrator and step are the walking controller's
    (``euler``, :data:`jaxsim.control.closed_loop.DT`)."""
    out = {k: getattr(run, k) for k in RECORDED_SETTINGS}
    out["package_path"] = list(out["package_path"])
    if scenario != "drop":
        from jaxsim.control.closed_loop import DT

        out.update(integrator="euler", dt=DT)
    return out


def run_settings(defn: dict):
    """The :class:`jaxsim.settings.RunSettings` of a definition (its ``settings`` and
    ``params``)."""
    from jaxsim.settings import RunSettings

    rec = dict(defn["settings"])
    rec["package_path"] = tuple(rec["package_path"])
    if defn["scenario"] != "drop":
        rec.update(integrator=RunSettings.integrator, dt=None)
    return RunSettings(params=defn["params"], **rec)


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
    """``{name: Param}`` of every sweepable parameter (``mass_scale:BODY``,
    ``kp:ACTUATOR`` and ``kv:ACTUATOR`` are patterns: a servo's gains,
    :data:`jaxsim.params.ACTUATOR_GAINS`, checked against the model when the scenario is
    built)."""
    from jaxsim.control import wbc
    from jaxsim.control.plan import GAIT_KEYS, default_gait

    allsc, legged = SCENARIOS, ("walk", "push")
    out = [Param("stiffness", "N/m", "1e5", allsc), Param("damping", "N s/m", "500", allsc),
           Param("mu_static", "-", "1.0", allsc), Param("mu_dynamic", "-", "0.8", allsc),
           Param("mass_scale", "-", "1", allsc, 0.0, True),
           Param("mass_scale:BODY", "-", "1", allsc, 0.0, True),
           Param("slope", "rad", "0", ("drop", "walk"), -0.3),
           Param("block_height", "m", "0.04 (--terrain uneven)", ("walk",)),
           Param("shove_force", "N", "0", allsc), Param("shove_time", "s", "2.1", allsc),
           Param("shove_direction", "rad", "1.5708 (+y)", allsc, None),
           Param("noise", "rad/s, m/s", "0", allsc), Param("drop_height", "m", "0.05", ("drop",)),
           Param("kp:ACTUATOR", "N m/rad", "the model's", ("drop",)),
           Param("kv:ACTUATOR", "N m s/rad", "the model's", ("drop",))]
    gait = default_gait(1)
    for k in GAIT_KEYS:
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
    key = _table_key(name)
    if key not in table:
        raise SweepInputError(f"unknown parameter {name!r} (jaxsim sweep --list-params "
                              f"lists them)")
    p = table[key]
    if scenario not in p.scenarios:
        raise SweepInputError(f"parameter {name!r} does not apply to the {scenario} scenario "
                              f"(it applies to: {', '.join(p.scenarios)})")
    if head == "mass_scale" and sep and body_names is not None and body not in body_names:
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
                    save_trajectories: int = 0, body_names=None, settings=None) -> dict:
    """The checked, JSON-able definition of a sweep (what ``DIR/sweep.json`` stores).

    ``grids``: ``[(name, lo, hi, n), ...]``; ``log``: names gridded or sampled in log
    space; ``random``: draw this many points in the grids' boxes instead (``lhs``: Latin
    hypercube; ``seed``); ``fixed``: ``{name: value}`` for every rollout; ``params``: a
    parameter file's dict; ``duration`` (s) or ``steps`` (walking steps) the horizon;
    ``body_names``: the model's bodies (checks ``mass_scale:BODY``); ``settings``: the
    :class:`jaxsim.settings.RunSettings` (default: ``jaxsim simulate``'s defaults with
    ``params``; its ``params`` replace ``params``; walk and push refuse other physics,
    :data:`WALKING_PHYSICS_ONLY`). Raises :class:`SweepInputError` naming the first
    problem."""
    from jaxsim.settings import RunSettings

    if settings is None:
        settings = RunSettings(params=params or {})
    params = settings.params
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
    _check_walking_settings(scenario, settings)
    if terrain not in ("flat", "uneven"):
        raise SweepInputError(f"--terrain must be flat or uneven, got {terrain!r}")
    if terrain == "uneven" and scenario != "walk":
        raise SweepInputError(f"--terrain uneven is a walk terrain (not {scenario})")
    if ("block_height" in seen or "block_height" in fixed) and terrain != "uneven":
        raise SweepInputError("block_height needs --terrain uneven")
    if save_trajectories < 0:
        raise SweepInputError("--save-trajectories must be >= 0")
    n_rollouts = int(random) if random is not None else int(np.prod([g[3] for g in grids],
                                                                     dtype=object))
    need = host_bytes_estimate(n_rollouts, len(grids) + len(fixed), len(METRICS[scenario]))
    have = available_host_bytes()
    if need > have // 2:
        raise SweepInputError(
            f"a sweep of {n_rollouts:.3g} rollouts needs ~{need / 1e9:.3g} GB of host memory "
            f"for its tables (points, program rows, results, results.csv); half of the "
            f"{have / 1e9:.3g} GB available here is the limit: use fewer grid points or "
            f"--random N")
    defn = {"scenario": scenario, "model": model, "grid": [list(g) for g in grids],
            "log": sorted(log), "random": random, "lhs": bool(lhs), "seed": int(seed),
            "set": {k: float(v) for k, v in sorted(fixed.items())}, "params": params or {},
            "duration": duration, "steps": steps, "terrain": terrain,
            "save_trajectories": int(save_trajectories),
            "settings": settings_record(scenario, settings)}
    names, values = sweep_points(defn)
    _check_friction(defn, names, values)
    return defn


def host_bytes_estimate(n_rollouts: int, n_params: int, n_metrics: int) -> int:
    """Bytes of host memory a sweep's tables take at once (float64): the points table and
    the program's rows (each N × parameters), the results (N × metrics), the status, and
    ``results.csv`` (~24 characters a cell, built as text), for ``n_rollouts`` N."""
    cells = n_params + n_metrics + 1
    return int(n_rollouts) * (8 * (2 * n_params + n_metrics + 1) + 24 * cells)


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
        strata = np.stack([rng.permutation(n) for _ in grids], 1)
        u = (strata + rng.uniform(size=(n, len(grids)))) / n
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
    law = defn["params"].get("contact", {})
    ms = column_values(names, values, defn["set"], "mu_static", float(law.get("mu_static", 1.0)))
    md = column_values(names, values, defn["set"], "mu_dynamic",
                       float(law.get("mu_dynamic", 0.8)))
    bad = np.flatnonzero(md > ms)
    if bad.size:
        i = int(bad[0])
        raise SweepInputError(f"rollout {i}: mu_dynamic {md[i]:g} exceeds mu_static {ms[i]:g} "
                              f"(sweep or --set mu_dynamic too)")


def column_values(names, values, fixed, name, default) -> np.ndarray:
    """(N,) values of parameter ``name``: its column of ``values`` (N, P) by ``names``, else
    its ``fixed`` value, else ``default``."""
    if name in names:
        return values[:, names.index(name)]
    return np.full(len(values), float(fixed.get(name, default)))


# ------------------------------------------------------------------------------------------
# the command line and its TOML config
# ------------------------------------------------------------------------------------------


def _number(value, where: str) -> float:
    """A number of the ``--config`` file (``where`` names its key)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise SweepInputError(f"--config {where}: {value!r} is not a number")
    return float(value)


def _read_config(path) -> dict:
    import tomllib

    p = Path(path)
    if not p.is_file():
        raise SweepInputError(f"--config {path}: no such file")
    try:
        data = tomllib.loads(p.read_text())
    except tomllib.TOMLDecodeError as e:
        raise SweepInputError(f"--config {path}: malformed TOML ({e})") from None
    bad = sorted(set(data) - set(CONFIG_TYPES))
    if bad:
        raise SweepInputError(f"--config {path}: unknown key {bad[0]!r} (known: "
                              f"{', '.join(sorted(CONFIG_TYPES))})")
    for key, value in data.items():
        types, what = CONFIG_TYPES[key]
        if not isinstance(value, types) or (isinstance(value, bool) and bool not in types):
            raise SweepInputError(f"--config {path}: {key} must be {what}, got "
                                  f"{type(value).__name__} {value!r}")
    for key, what in (("log", "a list of names"), ("package_path", "a list of folder paths")):
        if key in data and not all(isinstance(v, str) for v in data[key]):
            raise SweepInputError(f"--config {path}: {key} must be {what}")
    return data


def _given(value) -> bool:
    """Whether a flag's parsed value says it was given (``None``/``False``: not)."""
    return value is not None and value is not False


def _settings_from(args, cfg: dict, scenario: str):
    """The :class:`jaxsim.settings.RunSettings` of the command line over the ``--config``
    keys (a flag given wins; an on/off flag is on when either turns it on), checked
    (:func:`jaxsim.settings.from_args`); walk and push refuse :data:`WALKING_PHYSICS_ONLY`
    by the flag or key that asked."""
    import argparse

    from jaxsim import settings

    merged = {}
    for name in SETTINGS_FLAGS + ("params",):
        given = getattr(args, name, None)
        merged[name] = given if _given(given) else cfg.get(name, given)
    if scenario != "drop":
        for name in WALKING_PHYSICS_ONLY:
            if _given(merged[name]):
                raise _walking_physics_refused(scenario, name)
    for name in ("stiffness", "damping", "mu_static", "mu_dynamic", "floor"):
        value = merged[name]
        if value is not None and not (np.isfinite(value) and (name == "floor" or value >= 0)):
            raise SweepInputError(f"{_flag(name)} must be a finite number"
                                  f"{'' if name == 'floor' else ' >= 0'}, got {value!r}")
    if merged["mesh_points"] is not None and merged["mesh_points"] < 1:
        raise SweepInputError(f"--mesh-points must be >= 1, got {merged['mesh_points']}")
    if merged["integrator"] is not None and not isinstance(merged["integrator"], str):
        raise SweepInputError(f"--integrator must be a name, got {merged['integrator']!r}")
    try:
        return settings.from_args(argparse.Namespace(**merged))
    except InputError as e:  # a bad value of the --config file or of the parameter file
        raise SweepInputError(str(e)) from None


CONFIG_TYPES = {
    "scenario": ((str,), "a string"), "model": ((str,), "a string"),
    "grid": ((dict, list), "a table NAME = [LO, HI, N] or a list of \"NAME=LO:HI:N\""),
    "log": ((list,), "a list of names"), "random": ((int,), "an integer"),
    "lhs": ((bool,), "true or false"), "seed": ((int,), "an integer"),
    "set": ((dict,), "a table NAME = VALUE"), "params": ((str,), "a file path"),
    "duration": ((int, float), "a number (s)"), "steps": ((int,), "an integer"),
    "terrain": ((str,), "a string"), "save_trajectories": ((int,), "an integer"),
    "out": ((str,), "a folder path"), "chunk_size": ((int,), "an integer"),
    "integrator": ((str,), "a string"), "dt": ((int, float), "a number (s)"),
    "save_dt": ((int, float), "a number (s)"), "x64": ((bool,), "true or false"),
    "no_gravity": ((bool,), "true or false"), "floor": ((int, float), "a number (m)"),
    "fixed_base": ((bool,), "true or false"),
    "clamp_initial_pose": ((bool,), "true or false"),
    "keep_initial_pose": ((bool,), "true or false"),
    "stiffness": ((int, float), "a number (N/m)"), "damping": ((int, float), "a number (N s/m)"),
    "mu_static": ((int, float), "a number"), "mu_dynamic": ((int, float), "a number"),
    "package_path": ((list,), "a list of folder paths"),
    "no_inertia_repair": ((bool,), "true or false"),
    "require_contact": ((bool,), "true or false"), "mesh_points": ((int,), "an integer"),
}
"""The keys a ``--config`` TOML may hold: ``(accepted Python types, what to write)``
(TOML integers are accepted where a number is; booleans only where true/false is)."""


def _unique_grids(grids, where: str) -> list:
    """``grids`` as a list, refusing a name given twice in one place (the command line
    overrides a ``--config`` grid of the same name, but two ``--grid NAME`` are a mistake)."""
    grids, seen = list(grids), set()
    for g in grids:
        if g[0] in seen:
            raise SweepInputError(f"{where} {g[0]}: given twice")
        seen.add(g[0])
    return grids


def definition_from_args(args, body_names_of=None) -> tuple[dict, dict]:
    """``(definition, options)`` from ``jaxsim sweep``'s arguments merged over its
    ``--config`` TOML (the command line wins; grids and ``set`` values by name).
    ``options``: ``out``, ``chunk_size`` and ``settings`` (the
    :class:`jaxsim.settings.RunSettings`, as ``jaxsim simulate`` reads the same flags).
    ``body_names_of(model, settings)`` lists the bodies of a model loaded with those
    settings (checks ``mass_scale:BODY``)."""
    cfg = _read_config(args.config) if args.config else {}
    pick = lambda key, default=None: (getattr(args, key) if getattr(args, key) is not None
                                      else cfg.get(key, default))
    grids = {}
    cg = cfg.get("grid", {})
    if isinstance(cg, dict):  # [grid] NAME = [LO, HI, N]
        for name, spec in cg.items():
            if not (isinstance(spec, list) and len(spec) == 3):
                raise SweepInputError(f"--config grid.{name}: expected [LO, HI, N]")
            grids[name] = (name, _number(spec[0], f"grid.{name}"),
                           _number(spec[1], f"grid.{name}"), int(_number(spec[2],
                                                                         f"grid.{name}")))
    else:  # grid = ["NAME=LO:HI:N", ...]
        grids.update((g[0], g) for g in _unique_grids(map(parse_grid, cg), "--config grid"))
    grids.update((g[0], g) for g in _unique_grids(map(parse_grid, args.grid or ()), "--grid"))
    fixed = {k: _number(v, f"set.{k}") for k, v in cfg.get("set", {}).items()}
    for item in args.set or ():
        name, sep, value = item.partition("=")
        if not sep or not name.strip():
            raise SweepInputError(f"--set expects NAME=VALUE, got {item!r}")
        try:
            fixed[name.strip()] = float(value)
        except ValueError:
            raise SweepInputError(f"--set {name.strip()}: {value!r} is not a number") from None
    scenario = pick("scenario")
    if scenario is None:
        raise SweepInputError("--scenario drop|walk|push is required")
    if scenario not in SCENARIOS:
        raise SweepInputError(f"unknown scenario {scenario!r} (known: {', '.join(SCENARIOS)})")
    run = _settings_from(args, cfg, scenario)
    model = pick("model", "humanoid")
    out = pick("out")
    if out is None:
        raise SweepInputError("--out DIR is required")
    defn = make_definition(
        scenario, list(grids.values()), model=model, log=tuple(args.log or cfg.get("log", ())),
        random=pick("random"), lhs=bool(args.lhs or cfg.get("lhs", False)),
        seed=int(pick("seed", 0)), fixed=fixed, duration=pick("duration"),
        steps=pick("steps"), terrain=pick("terrain", "flat"),
        save_trajectories=int(pick("save_trajectories", 0)), settings=run,
        body_names=None if body_names_of is None else
        body_names_of(model, run) + (["box"] if scenario == "push" else []))  # push adds "box"
    return defn, {"out": out, "chunk_size": pick("chunk_size"), "settings": run}
