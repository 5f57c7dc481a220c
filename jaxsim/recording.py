"""Recorded motions to fit: run files, a user's own npz or CSV, and how a run was made.

A :class:`Recording` is a recorded motion of a model (MuJoCo's state layout, SI units).
:func:`read_recording` reads one from a file:

* ``.npz``: ``time`` (T,) s, ``qpos`` (T, nq), optional ``qvel`` (T, nv), optional
  ``ctrl`` (T, nu) (the actuator commands applied from each sample to the next, zero-order
  hold), optional ``model_xml`` (the MJCF text of the model; a jaxsim run file has it),
  optional ``contact_force`` (T, P, 3) N and optional ``settings`` (below). A jaxsim run
  file (:mod:`jaxsim.runfile`) is such a file; a batched one (``jaxsim simulate
  --batch``: ``time`` (B, T), the other arrays with the same leading B) is B recordings
  (:func:`read_recordings`).
* ``.csv``: a header ``time,qpos_0,...,qpos_{nq-1}[,qvel_0,...,qvel_{nv-1}]
  [,ctrl_0,...,ctrl_{nu-1}]`` (columns in any order, each index once) and one row of
  numbers per sample.

Without ``model_xml`` the model comes from the caller (``--model``); with both, the
caller's model is used and must have the file's nq, nv and nu. ``time`` must be
increasing and uniformly spaced up to :data:`TIME_JITTER` of a step (plus the rounding of
its own float type): float32 time stamps (whose spacing jitters by ~1e-5 of a step) are
read onto the exact uniform grid; a recording with gaps or a varying rate is refused,
naming its largest deviation. Missing ``qvel`` is finite-differenced from ``qpos``
(:func:`finite_difference_qvel`).

``settings`` (a 0-d string of JSON, :func:`jaxsim.settings.record`, written by ``jaxsim
simulate`` and the other commands) records how a run was made::

    {"integrator": "implicit", "dt": 0.01, "save_dt": 0.01, "precision": "float32",
     "params": {"contact": {...}, "actuator": {...}, "model": {...}},
     "gravity": [0, 0, -9.81], "floor": null, "fixed_base": false,
     "model_source": "path/to/model.xml", "jaxsim_version": "0.1.0", "command": "simulate"}

``dt`` is the physics step (s), ``save_dt`` the time between saved samples (s), ``params``
the parameter-file sections (:func:`jaxsim.params.load_file`) with the values the run
used. Every key is optional (:func:`parse_settings`: an absent key was not recorded).

Every malformed input is a :class:`jaxsim.tune.TuneInputError` naming the file and the
problem, raised before any compilation.
"""

from __future__ import annotations

import csv
import dataclasses
import math
import re
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from jaxsim import dynamics, integrate, kinematics, runfile
from jaxsim import params as params_lib
from jaxsim.errors import InputError
from jaxsim.load import LoadedModel, load_mjmodel_from_xml_string
from jaxsim.settings import RECORD_KEY, record_json
from jaxsim.model import from_mjmodel
from jaxsim.tune import TuneInputError

TIME_JITTER = 1e-3
"""Largest deviation of a sample time from the uniform grid, as a fraction of the step,
beyond the rounding of the time's own float type (float32 stamps jitter by ~1e-5)."""
FORMATS = (".npz", ".csv")


@dataclasses.dataclass(frozen=True)
class RecordedSettings:
    """How a run was made (the ``settings`` of a run file; ``None``: not recorded).

    Attributes:
      integrator: :data:`jaxsim.integrate.INTEGRATORS` name.
      dt: physics step (s); save_dt: time between saved samples (s).
      precision: ``"float32"`` or ``"float64"``.
      params: parameter-file sections (``contact``, ``actuator``, ``model``, ...) with the
        values the run used ({} when none recorded).
      gravity: (3,) m/s², world, or ``None``.
      floor, fixed_base, model_source, jaxsim_version, command: as recorded.
      raw: the parsed JSON object as written.
    """

    integrator: str | None = None
    dt: float | None = None
    save_dt: float | None = None
    precision: str | None = None
    params: dict = dataclasses.field(default_factory=dict)
    gravity: tuple | None = None
    floor: float | None = None
    fixed_base: bool | None = None
    model_source: str | None = None
    jaxsim_version: str | None = None
    command: str | None = None
    raw: dict = dataclasses.field(default_factory=dict)

    def physics(self) -> dict:
        """The parts that decide the simulated motion (integrator, dt, params, gravity)."""
        return {"integrator": self.integrator, "dt": self.dt, "params": self.params,
                "gravity": self.gravity}


def _positive_number(value, what: str, source: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not (
            math.isfinite(value) and value > 0):
        raise TuneInputError(f"{source}: settings: {what!r} must be a number > 0, got "
                             f"{value!r}")
    return float(value)


def parse_settings(arrays: dict, source: str) -> RecordedSettings | None:
    """The :class:`RecordedSettings` of the ``settings`` entry of a recording's arrays
    (module docstring), or ``None`` when it has none (not recorded). The JSON is decoded
    by :func:`jaxsim.runfile.settings_of`; here the fields are checked. Tolerant: every
    key is optional and unknown keys are ignored; a value that is not a 0-d string of a
    JSON object, or a recorded key of the wrong kind (an unknown integrator, a
    non-positive step, unknown parameter names, a gravity that is not 3 numbers), is a
    :class:`TuneInputError` naming ``source`` and the key."""
    try:
        data = runfile.settings_of(arrays, source)
    except runfile.RunFileError as e:
        raise TuneInputError(str(e)) from None
    if data is None:
        return None
    get = lambda k: data.get(k)
    integrator = get("integrator")
    if integrator is not None and integrator not in integrate.INTEGRATORS:
        raise TuneInputError(f"{source}: settings: unknown integrator {integrator!r} "
                             f"(known: {', '.join(integrate.INTEGRATORS)})")
    dt = None if get("dt") is None else _positive_number(get("dt"), "dt", source)
    save_dt = (None if get("save_dt") is None
               else _positive_number(get("save_dt"), "save_dt", source))
    params = get("params") or {}
    try:
        params_lib.check_sections(params, f"{source}: settings 'params'")
    except InputError as e:
        raise TuneInputError(str(e)) from None
    params = {k: dict(v) for k, v in params.items() if v}
    gravity = get("gravity")
    if gravity is not None:
        ok = (isinstance(gravity, list) and len(gravity) == 3 and all(
            isinstance(g, (int, float)) and not isinstance(g, bool) and math.isfinite(g)
            for g in gravity))
        if not ok:
            raise TuneInputError(f"{source}: settings: 'gravity' must be 3 numbers (m/s^2), "
                                 f"got {gravity!r}")
        gravity = tuple(float(g) for g in gravity)
    text_of = lambda k: None if get(k) is None else str(get(k))
    return RecordedSettings(
        integrator=integrator, dt=dt, save_dt=save_dt, precision=text_of("precision"),
        params=params, gravity=gravity,
        floor=get("floor") if isinstance(get("floor"), (int, float)) else None,
        fixed_base=get("fixed_base") if isinstance(get("fixed_base"), bool) else None,
        model_source=text_of("model_source"), jaxsim_version=text_of("jaxsim_version"),
        command=text_of("command"), raw=data)


@dataclasses.dataclass(frozen=True, eq=False)
class Recording:
    """A recorded motion to fit (numpy arrays, MuJoCo layout, SI units).

    Attributes:
      loaded: the model that moved (:class:`jaxsim.load.LoadedModel`).
      time: (T,) s, uniformly spaced.
      qpos: (T, nq); qvel: (T, nv).
      ctrl: (T, nu) actuator commands applied from each sample to the next, or ``None``
        (no actuation).
      contact_force: (T, P, 3) N, world, on the model's contact points, or ``None``.
      source: where it came from (a path, ``"synthetic:<case>"``, ``"mjx:<model>"``).
      settings: how the recording was made (:class:`RecordedSettings`), or ``None``.
    """

    loaded: LoadedModel
    time: np.ndarray
    qpos: np.ndarray
    qvel: np.ndarray
    ctrl: np.ndarray | None = None
    contact_force: np.ndarray | None = None
    source: str = "<reference>"
    settings: RecordedSettings | None = None

    @property
    def sample_dt(self) -> float:
        """The time between samples (s)."""
        return float(self.time[1] - self.time[0])

    def run_arrays(self) -> dict:
        """The recording as run-file arrays (:mod:`jaxsim.runfile`), with its recorded
        ``settings`` when it has them."""
        model = from_mjmodel(self.loaded.mjmodel)
        kin = jax.vmap(lambda q: kinematics.forward_kinematics(model, q))(
            jnp.asarray(self.qpos))
        energy = jax.vmap(lambda k, v: dynamics.kinetic_energy(model, k, v)
                          + dynamics.potential_energy(model, k))(kin, jnp.asarray(self.qvel))
        out = {"model_xml": np.asarray(self.loaded.xml), "time": self.time,
               "qpos": self.qpos, "qvel": self.qvel,
               "com": np.asarray(jax.vmap(lambda k: kinematics.center_of_mass(model, k))(kin)),
               "momentum": np.asarray(jax.vmap(lambda k, v: dynamics.momentum(model, k, v))(
                   kin, jnp.asarray(self.qvel))),
               "energy": np.asarray(energy), "diverged": np.asarray(False),
               "first_bad_step": np.asarray(-1)}
        P = 0 if self.contact_force is None else self.contact_force.shape[1]
        out["contact_force"] = (np.zeros((len(self.time), 0, 3)) if self.contact_force is None
                                else self.contact_force)
        out["contact_pos"] = np.zeros((len(self.time), P, 3))
        if self.ctrl is not None:
            out["ctrl"] = self.ctrl
        if self.settings is not None:
            out[RECORD_KEY] = record_json(self.settings.raw)
        return out


def uniform_step(time: np.ndarray, source: str, nominal: float | None = None) -> float:
    """The sample interval (s) of increasing, uniformly spaced sample times ``time`` (T,):
    ``nominal`` (a recorded save_dt) when it agrees with the spacing, else
    ``(t[-1] - t[0]) / (T - 1)``. Every time must lie within :data:`TIME_JITTER` of a step
    (plus 4 units of rounding of its float type at the largest |t|) of the uniform grid
    ``t[0] + k step``; otherwise :class:`TuneInputError` naming the largest deviation."""
    t = np.asarray(time)
    eps = np.finfo(t.dtype).eps if t.dtype.kind == "f" else 0.0
    t64 = t.astype(np.float64)
    T = len(t64)
    bad = np.flatnonzero(np.diff(t64) <= 0)
    if bad.size:
        k = int(bad[0]) + 1
        raise TuneInputError(f"{source}: 'time' must increase: sample {k} (t={t64[k]:.9g} s) "
                             f"follows t={t64[k - 1]:.9g} s")
    step = (t64[-1] - t64[0]) / (T - 1)
    rounding = 4.0 * eps * float(np.max(np.abs(t64)))
    tol = TIME_JITTER * step + rounding
    if nominal is not None:
        if abs(nominal - step) * (T - 1) > tol:
            raise TuneInputError(f"{source}: 'time' has a step of {step:.9g} s, the recorded "
                                 f"save_dt is {nominal:.9g} s")
        step = nominal
    dev = np.abs(t64 - (t64[0] + np.arange(T) * step))
    k = int(np.argmax(dev))
    if dev[k] > tol:
        raise TuneInputError(
            f"{source}: 'time' is not uniformly spaced: sample {k} (t={t64[k]:.9g} s) is "
            f"{dev[k] / step:.3g} of a step off the uniform grid of step {step:.6g} s "
            f"(tolerance {TIME_JITTER:g} of a step); resample the recording onto a uniform "
            f"time grid")
    return float(step)


def finite_difference_qvel(mjmodel, qpos: np.ndarray, dt: float) -> np.ndarray:
    """Velocities (T, nv) from positions ``qpos`` (T, nq), T >= 3, sampled every ``dt`` s,
    in MuJoCo's ``qvel`` layout: ``mujoco.mj_differentiatePos`` takes the difference
    ``q_b ⊖ q_a`` of two configurations on the joints' own manifolds (free and ball
    joints' quaternions give the angular velocity in the joint's local frame, as ``qvel``
    holds it). Central differences ``(q[k+1] ⊖ q[k-1]) / 2dt`` inside, and the three-point
    one-sided differences ``(4 (q[1] ⊖ q[0]) - (q[2] ⊖ q[0])) / 2dt`` (and its mirror at
    the end) at the two ends: error ``dt² q⃛ / 6`` inside and ``dt² q⃛ / 3`` at the ends,
    for a motion whose acceleration is smooth over the three samples."""
    import mujoco

    q = np.ascontiguousarray(qpos, np.float64)
    T, nv = len(q), mjmodel.nv

    def diff(a, b, h):
        out = np.zeros(nv)
        mujoco.mj_differentiatePos(mjmodel, out, h, q[a], q[b])
        return out

    vel = np.zeros((T, nv))
    for k in range(1, T - 1):
        vel[k] = diff(k - 1, k + 1, 2 * dt)
    vel[0] = 2.0 * diff(0, 1, dt) - 0.5 * diff(0, 2, dt)
    vel[-1] = 2.0 * diff(T - 2, T - 1, dt) - 0.5 * diff(T - 3, T - 1, dt)
    return vel


def _numeric(arrays: dict, key: str, source: str) -> np.ndarray | None:
    if key not in arrays:
        return None
    a = np.asarray(arrays[key])
    if a.dtype.kind not in "fiu":
        raise TuneInputError(f"{source}: '{key}' is not numeric ({a.dtype})")
    return a


def _same_sizes(loaded: LoadedModel, own: LoadedModel, source: str, model_name: str) -> None:
    a, b = own.mjmodel, loaded.mjmodel
    for n in ("nq", "nv", "nu"):
        if getattr(a, n) != getattr(b, n):
            raise TuneInputError(f"{source}: its model_xml has {n}={getattr(a, n)}, "
                                 f"{model_name} has {n}={getattr(b, n)}")


def _read_npz(path: Path, loaded: LoadedModel | None) -> list[Recording]:
    source = str(path)
    try:
        arrays = runfile.read_arrays(path)
        if "schema" in arrays:  # a jaxsim run file; a user's own recording has none
            runfile.check_schema(arrays["schema"], source)
    except runfile.RunFileError as e:
        raise TuneInputError(f"reference: {e}") from None
    missing = [k for k in ("time", "qpos") if k not in arrays]
    if missing:
        raise TuneInputError(f"{source}: the reference has no {', '.join(missing)}")
    time = _numeric(arrays, "time", source)
    if time.ndim not in (1, 2):
        raise TuneInputError(f"{source}: 'time' must be (T,) or, in a batched run file, "
                             f"(B, T), got {time.shape}")
    settings = parse_settings(arrays, source)
    own = None
    if "model_xml" in arrays:
        try:
            own = load_mjmodel_from_xml_string(str(arrays["model_xml"]))
        except ValueError as e:
            raise TuneInputError(f"{source}: its model_xml does not load ({e})") from None
    if loaded is None:
        if own is None:
            raise TuneInputError(f"{source}: the reference has no model_xml: give --model "
                                 f"MODEL")
        loaded = own
    elif own is not None:
        _same_sizes(loaded, own, source, f"--model {loaded.source}")
    per_step = {k: _numeric(arrays, k, source) for k in ("qpos", "qvel", "ctrl",
                                                           "contact_force")}
    force = per_step["contact_force"]
    if force is not None and (force.ndim != time.ndim + 2 or force.shape[-2] == 0):
        per_step["contact_force"] = None
    diverged = np.atleast_1d(np.asarray(arrays.get("diverged", False)))
    first_bad = np.atleast_1d(np.asarray(arrays.get("first_bad_step", -1)))
    if time.ndim == 1:
        rollouts = [(source, time, per_step)]
    else:
        B = time.shape[0]
        for k, a in per_step.items():
            if a is not None and a.shape[:1] != (B,):
                raise TuneInputError(f"{source}: '{k}' has shape {a.shape}, a batch of {B} "
                                     f"rollouts needs a leading axis of {B}")
        rollouts = [(f"{source}[rollout {i}]", time[i],
                     {k: None if a is None else a[i] for k, a in per_step.items()})
                    for i in range(B)]
    recs = []
    for i, (name, t, a) in enumerate(rollouts):
        if diverged.size == len(rollouts) and bool(diverged[i]):
            step = int(first_bad[i]) if first_bad.size == len(rollouts) else -1
            raise TuneInputError(f"{name}: the run diverged (physics step {step}): not a "
                                 f"motion to fit")
        recs.append(assemble(loaded, t, a["qpos"], a["qvel"], a["ctrl"], a["contact_force"],
                             name, settings))
    return recs


_COLUMN = re.compile(r"^(qpos|qvel|ctrl)_(\d+)$")


def _read_csv(path: Path, loaded: LoadedModel | None) -> Recording:
    source = str(path)
    if loaded is None:
        raise TuneInputError(f"{source}: a CSV recording has no model: give --model MODEL")
    try:
        with open(path, newline="") as f:
            rows = [(i + 1, r) for i, r in enumerate(csv.reader(f)) if any(c.strip() for c in r)]
    except (OSError, UnicodeDecodeError, csv.Error) as e:
        raise TuneInputError(f"{source}: not a readable CSV file ({e})") from None
    if not rows:
        raise TuneInputError(f"{source}: empty CSV file (expected a header time,qpos_0,...)")
    _, header = rows[0]
    names = [h.strip() for h in header]
    if names[0] != "time":
        raise TuneInputError(f"{source}: the first column must be 'time', got {names[0]!r}")
    groups: dict = {"qpos": {}, "qvel": {}, "ctrl": {}}
    for col, name in enumerate(names[1:], start=1):
        m = _COLUMN.match(name)
        if not m:
            raise TuneInputError(f"{source}: unknown column {name!r} (expected time, "
                                 f"qpos_I, qvel_I, ctrl_I)")
        idx = groups[m.group(1)]
        if int(m.group(2)) in idx:
            raise TuneInputError(f"{source}: column {name!r} appears twice")
        idx[int(m.group(2))] = col
    mjm = loaded.mjmodel
    sizes = {"qpos": mjm.nq, "qvel": mjm.nv, "ctrl": mjm.nu}
    if not groups["qpos"]:
        raise TuneInputError(f"{source}: no qpos columns (expected qpos_0..qpos_{mjm.nq - 1})")
    for g, idx in groups.items():
        if not idx:
            continue
        gap = [i for i in range(max(idx) + 1) if i not in idx]
        if gap:
            raise TuneInputError(f"{source}: column {g}_{gap[0]} is missing (the header has "
                                 f"{g}_0..{g}_{max(idx)} with a gap)")
        if len(idx) != sizes[g]:
            n = {"qpos": "nq", "qvel": "nv", "ctrl": "nu"}[g]
            raise TuneInputError(f"{source}: {len(idx)} {g} columns, the model "
                                 f"{loaded.source} has {n}={sizes[g]}")
    data = np.empty((len(rows) - 1, len(names)))
    for r, (line, cells) in enumerate(rows[1:]):
        if len(cells) != len(names):
            raise TuneInputError(f"{source}: line {line} has {len(cells)} cells, the header "
                                 f"has {len(names)}")
        for c, cell in enumerate(cells):
            try:
                data[r, c] = float(cell)
            except ValueError:
                raise TuneInputError(f"{source}: line {line}, column {names[c]!r}: "
                                     f"{cell.strip()!r} is not a number") from None
    bad = np.argwhere(~np.isfinite(data))
    if bad.size:
        r, c = bad[0]
        raise TuneInputError(f"{source}: line {rows[1 + r][0]}, column {names[c]!r}: "
                             f"{data[r, c]} is not finite")
    pick = lambda g: None if not groups[g] else data[:, [groups[g][i] for i in
                                                          range(len(groups[g]))]]
    return assemble(loaded, data[:, 0], pick("qpos"), pick("qvel"), pick("ctrl"), None,
                    source, None)


def assemble(loaded: LoadedModel, time, qpos, qvel, ctrl, contact_force, source: str,
             settings: RecordedSettings | None = None) -> Recording:
    """A checked :class:`Recording` from arrays read from a file (see
    :func:`read_recording`): time onto its exact uniform grid (:func:`uniform_step`, the
    recorded ``save_dt`` when it has one), missing ``qvel`` finite-differenced
    (:func:`finite_difference_qvel`), everything float64. :class:`TuneInputError` naming
    what is malformed."""
    time = np.asarray(time)
    T = len(time)
    if T < 3:
        raise TuneInputError(f"{source}: a reference needs at least 3 samples, got {T}")
    if not np.all(np.isfinite(time)):
        raise TuneInputError(f"{source}: 'time' has non-finite values")
    step = uniform_step(time, source, None if settings is None else settings.save_dt)
    exact = float(time[0]) + np.arange(T) * step
    mjm = loaded.mjmodel
    qpos = np.asarray(qpos, np.float64)
    if qpos.shape != (T, mjm.nq):
        raise TuneInputError(f"{source}: 'qpos' has shape {qpos.shape}, the model "
                             f"{loaded.source} needs {(T, mjm.nq)}")
    if not np.all(np.isfinite(qpos)):
        raise TuneInputError(f"{source}: 'qpos' has non-finite values")
    if qvel is None:
        qvel = finite_difference_qvel(mjm, qpos, step)
    rec = Recording(loaded, exact, qpos, np.asarray(qvel, np.float64),
                    None if ctrl is None else np.asarray(ctrl, np.float64),
                    None if contact_force is None else np.asarray(contact_force, np.float64),
                    source, settings)
    check_recording(rec)
    return rec


def check_recording(rec: Recording) -> None:
    """:class:`TuneInputError` naming the problem of a malformed :class:`Recording`:
    fewer than 3 samples, a non-uniform or decreasing ``time`` (:func:`uniform_step`),
    non-finite values, or shapes that do not match its model."""
    T = len(rec.time)
    if T < 3:
        raise TuneInputError(f"{rec.source}: a reference needs at least 3 samples, got {T}")
    uniform_step(rec.time, rec.source)
    for name, arr in (("qpos", rec.qpos), ("qvel", rec.qvel), ("ctrl", rec.ctrl),
                      ("contact_force", rec.contact_force)):
        if arr is not None and not np.all(np.isfinite(arr)):
            raise TuneInputError(f"{rec.source}: '{name}' has non-finite values")
    mjm = rec.loaded.mjmodel
    if rec.qpos.shape != (T, mjm.nq) or rec.qvel.shape != (T, mjm.nv):
        raise TuneInputError(f"{rec.source}: qpos/qvel shapes {rec.qpos.shape}/"
                             f"{rec.qvel.shape} do not match the model (nq={mjm.nq}, "
                             f"nv={mjm.nv}) over {T} samples")
    if rec.ctrl is not None and rec.ctrl.shape != (T, mjm.nu):
        raise TuneInputError(f"{rec.source}: 'ctrl' has shape {rec.ctrl.shape}, the model "
                             f"needs {(T, mjm.nu)}")


def read_recordings(path, loaded: LoadedModel | None = None) -> list[Recording]:
    """The recordings (:class:`Recording`) in ``path`` (``.npz`` or ``.csv``, module
    docstring): one, or one per rollout of a batched run file (``jaxsim simulate --batch``;
    sources ``"PATH[rollout i]"``). ``loaded``: the model that moved (``--model``);
    ``None`` takes the file's ``model_xml``. :class:`TuneInputError` naming the file and
    the problem (a diverged rollout is refused)."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in FORMATS:
        raise TuneInputError(f"{path}: unknown recording format {path.suffix or '(none)'!r} "
                             f"(use .npz or .csv)")
    if not path.is_file():
        raise TuneInputError(f"reference not found: {path}")
    if suffix == ".csv":
        return [_read_csv(path, loaded)]
    return _read_npz(path, loaded)


def read_recording(path, loaded: LoadedModel | None = None) -> Recording:
    """The one :class:`Recording` recorded in ``path`` (:func:`read_recordings`);
    :class:`TuneInputError` for a batched run file of several rollouts."""
    recs = read_recordings(path, loaded)
    if len(recs) != 1:
        raise TuneInputError(f"{path}: a batched run file of {len(recs)} rollouts (read "
                             f"them with read_recordings)")
    return recs[0]
