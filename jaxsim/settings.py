"""How a run is made: one settings object for every command that simulates a model.

:class:`RunSettings` holds what decides a run besides the model file: the integrator, the
physics step, the saved-frame interval, the float precision, the contact and actuator
values (a parameter file's sections with the command line's contact flags on top), the
floor, the base and how the start pose is treated, and the model's loading options.
``jaxsim simulate`` and ``jaxsim sweep`` take every flag of it (the CLI registers them);
``walk``, ``push`` and ``tune gains`` take the parameter, contact and loading flags, and
their physics step is the walking controller's (1 ms semi-implicit Euler,
:data:`jaxsim.control.closed_loop.DT`). One parser (:func:`from_args`), one set of
defaults (:data:`DEFAULT_INTEGRATOR`, the model's own timestep) and one set of checks
serve them all.

A run file records its settings (:func:`record`, the run file's ``settings`` key, JSON):
what a replay of it needs, so that ``jaxsim tune impedance --reference RUN.npz``
simulates the way the run did::

    {"integrator": "implicit", "dt": 0.01, "save_dt": 0.01, "precision": "float32",
     "params": {"contact": {...}, "actuator": {...}, "model": {...}},
     "gravity": [0.0, 0.0, -9.81], "floor": null, "fixed_base": false,
     "model_source": "robot.xml", "jaxsim_version": "0.1.0", "command": "simulate"}

``dt`` is the physics step (s), ``save_dt`` the interval of the saved samples (s), and
``params`` the parameter-file sections the run applied (:func:`jaxsim.params.load_file`
format).
"""

from __future__ import annotations

import dataclasses
import json
import math
import warnings
from importlib import metadata
from pathlib import Path

import numpy as np

from jaxsim.errors import InputError
from jaxsim.integrate import INTEGRATORS

DEFAULT_INTEGRATOR = "implicit"
"""The integrator of ``simulate`` and of the sweep's drop when none is given: it keeps
stiff contact springs and servos stable at a model's own timestep (:mod:`jaxsim.integrate`;
contacts that open and close within a step are not linear, and light links at a coarse
step can still diverge, which the health check flags)."""
CONTACT_FLAGS = ("stiffness", "damping", "mu_static", "mu_dynamic")
"""Contact-law values the command line sets (``--stiffness`` ...), over the parameter
file's ``contact`` section."""
RECORD_KEY = "settings"
"""The run-file key holding :func:`record`'s JSON."""


@dataclasses.dataclass(frozen=True)
class RunSettings:
    """Everything besides the model file that decides a run.

    Attributes:
      integrator: one of :data:`jaxsim.integrate.INTEGRATORS`.
      dt: physics step (s), or ``None``: the model's timestep.
      save_dt: time between saved frames (s), or ``None``: every step.
      x64: run in float64 (else float32).
      params: parameter-file sections (``contact``, ``actuator``, ``controller``,
        ``model``) with the contact flags merged into ``contact``.
      params_file: the parameter file they came from, or ``None``.
      floor: height (m) of a ground plane added to the model, or ``None``.
      fixed_base: the model's base welded to the world.
      clamp_initial_pose: joints that start outside their range moved onto it.
      keep_initial_pose: a floating base starting in the ground kept where it is.
      no_gravity: gravity switched off.
      package_path: folders of ``package://`` URDF assets.
      repair_inertia, require_contact, mesh_points: loading options
        (:func:`jaxsim.load.load_mjmodel`).
    """

    integrator: str = DEFAULT_INTEGRATOR
    dt: float | None = None
    save_dt: float | None = None
    x64: bool = False
    params: dict = dataclasses.field(default_factory=dict)
    params_file: str | None = None
    floor: float | None = None
    fixed_base: bool = False
    clamp_initial_pose: bool = False
    keep_initial_pose: bool = False
    no_gravity: bool = False
    package_path: tuple = ()
    repair_inertia: bool = True
    require_contact: bool = False
    mesh_points: int | None = None

    def timestep(self, loaded) -> float:
        """The physics step (s): ``dt``, else the timestep of the model file ``loaded``
        (:class:`jaxsim.load.LoadedModel`; float64, as MuJoCo compiled it)."""
        return float(self.dt) if self.dt is not None else float(loaded.mjmodel.opt.timestep)

    def steps_per_save(self, dt: float) -> int:
        """Physics steps between saved frames (≥ 1) at step ``dt`` (s)."""
        return max(1, round(self.save_dt / dt)) if self.save_dt else 1


def _finite_positive(name: str, value) -> None:
    if value is not None and not (isinstance(value, (int, float)) and math.isfinite(value)
                                  and value > 0):
        raise InputError(f"--{name.replace('_', '-')} must be a finite number > 0, got "
                         f"{value!r}")


def from_args(args) -> RunSettings:
    """The :class:`RunSettings` of a parsed command line (flags that a command does not
    take keep their defaults); the parameter file is read and every value checked here,
    before any work (:class:`jaxsim.errors.InputError` naming the problem)."""
    from jaxsim import params as params_lib

    params_file = getattr(args, "params", None)
    params = params_lib.load_file(params_file) if params_file else {}
    contact = dict(params.get("contact", {}))
    for name in CONTACT_FLAGS:
        value = getattr(args, name, None)
        if value is not None:
            contact[name] = value
    if contact:
        params = {**params, "contact": contact}
    integrator = getattr(args, "integrator", None) or DEFAULT_INTEGRATOR
    if integrator not in INTEGRATORS:
        raise InputError(f"unknown integrator {integrator!r}: use one of "
                         f"{', '.join(INTEGRATORS)}")
    dt, save_dt = getattr(args, "dt", None), getattr(args, "save_dt", None)
    _finite_positive("dt", dt)
    _finite_positive("save_dt", save_dt)
    if dt is not None and save_dt is not None and save_dt < dt:
        raise InputError(f"--save-dt {save_dt:g} is shorter than the physics step --dt {dt:g}")
    return RunSettings(
        integrator=integrator, dt=dt, save_dt=save_dt, x64=bool(getattr(args, "x64", False)),
        params=params, params_file=params_file, floor=getattr(args, "floor", None),
        fixed_base=bool(getattr(args, "fixed_base", False)),
        clamp_initial_pose=bool(getattr(args, "clamp_initial_pose", False)),
        keep_initial_pose=bool(getattr(args, "keep_initial_pose", False)),
        no_gravity=bool(getattr(args, "no_gravity", False)),
        package_path=tuple(getattr(args, "package_path", None) or ()),
        repair_inertia=not getattr(args, "no_inertia_repair", False),
        require_contact=bool(getattr(args, "require_contact", False)),
        mesh_points=getattr(args, "mesh_points", None))


def load(settings: RunSettings, source: str):
    """The model ``source`` (a path or ``humanoid``) loaded with the settings' loading
    options (:func:`jaxsim.load.load_mjmodel`)."""
    from jaxsim.load import load_mjmodel

    return load_mjmodel(source, fixed_base=settings.fixed_base,
                        package_dirs=settings.package_path,
                        repair_inertia=settings.repair_inertia, floor=settings.floor,
                        require_contact=settings.require_contact,
                        mesh_points=settings.mesh_points)


def model_and_scene(settings: RunSettings, loaded):
    """The model in the settings' precision (gravity off with ``no_gravity``) and its scene
    with the parameter file's ``contact``, ``actuator`` and ``model`` sections applied
    (:func:`jaxsim.sim.build_scene`, :func:`jaxsim.params.apply`); ValueError naming a
    bad value."""
    import jax.numpy as jnp

    from jaxsim import params as params_lib
    from jaxsim import sim
    from jaxsim.model import from_mjmodel

    model = from_mjmodel(loaded.mjmodel, loaded.source)
    model = model.astype(jnp.float64 if settings.x64 else jnp.float32)
    if settings.no_gravity:
        model = model.replace(gravity=jnp.zeros_like(model.gravity))
    params = settings.params
    scene = sim.build_scene(loaded, model, params.get("contact"), params.get("actuator"))
    if params.get("model"):
        params_lib.check_model_names(model, scene, params["model"])
        model, scene = params_lib.apply(model, scene, params["model"])
    return model, scene


def start(settings: RunSettings, loaded, model, scene):
    """The start state (:func:`jaxsim.sim.start_state`: the first keyframe or the rest
    pose; clamped, kept or lifted as the settings say; stood on the floor when one is
    added) after checking it is finite (InputError). Warns (``warnings``) about a pose in
    the ground."""
    from jaxsim import sim

    state = sim.start_state(loaded, model, scene, clamp_to_range=settings.clamp_initial_pose,
                            keep_pose=settings.keep_initial_pose or settings.floor is not None)
    if settings.floor is not None:
        state = sim.place_on_floor(model, scene, state, settings.floor)
    if not (np.all(np.isfinite(np.asarray(state.qpos)))
            and np.all(np.isfinite(np.asarray(state.qvel)))):
        raise InputError(f"{loaded.source}: the initial state (keyframe 0) is not finite")
    sim.warn_if_penetrating(loaded.source, model, scene, state)
    return state


def version() -> str:
    """jaxsim's version: the installed package's, else ``pyproject.toml``'s."""
    try:
        return metadata.version("jaxsim")
    except metadata.PackageNotFoundError:
        import tomllib

        pyproject = Path(__file__).resolve().parents[1] / "pyproject.toml"
        return tomllib.loads(pyproject.read_text())["project"]["version"]


def record(command: str, loaded, *, integrator: str, dt: float, save_dt: float,
           precision: str, gravity, params: dict | None = None, floor: float | None = None,
           fixed_base: bool = False) -> dict:
    """The run file's ``settings`` (module docstring) of a run of ``command`` on ``loaded``:
    ``integrator``, physics step ``dt`` (s), saved-frame interval ``save_dt`` (s), float
    ``precision`` (``"float32"``/``"float64"``), ``gravity`` (3,) m/s², the parameter-file
    sections ``params`` it applied, the added ``floor`` (m) and ``fixed_base``. JSON-ready."""
    return {"integrator": integrator, "dt": float(dt), "save_dt": float(save_dt),
            "precision": str(precision), "params": json.loads(json.dumps(params or {})),
            "gravity": [float(g) for g in np.asarray(gravity)],
            "floor": None if floor is None else float(floor), "fixed_base": bool(fixed_base),
            "model_source": str(loaded.source), "jaxsim_version": version(),
            "command": command}


def record_of(settings: RunSettings, command: str, loaded, model, dt: float) -> dict:
    """:func:`record` of a run made with ``settings`` on ``model`` (its precision) at
    physics step ``dt`` (s)."""
    return record(command, loaded, integrator=settings.integrator, dt=dt,
                  save_dt=dt * settings.steps_per_save(dt),
                  precision=str(np.asarray(model.body_mass).dtype),
                  gravity=np.zeros(3) if settings.no_gravity else loaded.mjmodel.opt.gravity,
                  params=settings.params, floor=settings.floor,
                  fixed_base=settings.fixed_base)


def record_json(record_dict: dict) -> np.ndarray:
    """A :func:`record` as the run file's ``settings`` array (0-d string of its JSON)."""
    return np.asarray(json.dumps(record_dict))


def exact_time(t0: float, n: int, dt: float, every: int = 1) -> np.ndarray:
    """(n,) float64 sample times ``t0 + k·every·dt`` (s), k = 1..n: a run's saved frames
    after its start, computed from the step index rather than accumulated in the run's
    precision."""
    return float(t0) + np.arange(1, n + 1, dtype=np.float64) * (every * float(dt))


def warnings_to_stderr(caught) -> None:
    """Print caught ``warnings`` as ``jaxsim: warning: ...`` lines on stderr."""
    import sys

    for w in caught:
        print(f"jaxsim: warning: {w.message}", file=sys.stderr)


def checked_start(settings: RunSettings, loaded, model, scene, dt: float):
    """:func:`start` plus the stable-step check (:func:`jaxsim.sim.warn_if_unstable`) at
    step ``dt`` (s) with the settings' integrator; warnings go to stderr. Returns
    ``(state, stable_dt_bound)`` (s, ``inf`` when no bound applies)."""
    from jaxsim import sim

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        state = start(settings, loaded, model, scene)
        bound = sim.warn_if_unstable(model, scene, state.qpos, dt, settings.integrator)
    warnings_to_stderr(caught)
    return state, bound
