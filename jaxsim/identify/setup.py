"""What a fit runs on: its settings, the float64 model and scene, the fitted names and
their starting values, every input checked before any compilation.

:class:`FitSettings` says how the fit simulates and compares; :func:`setup_fit` turns a
recorded motion, the fitted names and a parameter file into the :class:`Setup` the
residual (:mod:`jaxsim.identify.residual`) is built from; :func:`check_job` checks a whole
job (names, settings, starting values) before a recording is read. Every bad input is a
:class:`jaxsim.tune.TuneInputError` naming the problem.
"""

from __future__ import annotations

import dataclasses
import math

import jax.numpy as jnp
import numpy as np

from jaxsim import integrate, sim
from jaxsim import params as params_lib
from jaxsim.load import LoadedModel
from jaxsim.model import from_mjmodel
from jaxsim.recording import Recording, check_recording
from jaxsim.tune import TuneInputError
from jaxsim.types import JointType

DEFAULT_WINDOW = 0.05
"""Multiple-shooting window (s)."""
DEFAULT_MAX_DT = 2.5e-4
"""Largest physics step of the fit (s): the sample interval is divided into equal steps."""
FIT_DEFAULT = ("stiffness", "damping")


@dataclasses.dataclass(frozen=True)
class FitSettings:
    """How the fit simulates and compares.

    Attributes:
      integrator: our integrator (:data:`jaxsim.integrate.INTEGRATORS`).
      max_dt: largest physics step (s); the step is the sample interval divided into
        ``ceil(sample_dt / max_dt)`` equal steps.
      window: multiple-shooting window (s); ``inf``: one window (single shooting).
      gradient: ``"forward"`` (Jacobian by ``jax.jacfwd``) or ``"reverse"``.
      use_force: also fit the recording's total contact force.
      contact_mode: ``"hard"`` or ``"smooth"`` contact law for the fit.
      exact_dt: ``max_dt`` is the physics step itself (a replay of a recorded step): the
        sample interval must be an integer multiple of it.
      gravity: (3,) m/s², world, of the fit's model; ``None``: the model's own.
    """

    integrator: str = "rk4"
    max_dt: float = DEFAULT_MAX_DT
    window: float = DEFAULT_WINDOW
    gradient: str = "forward"
    use_force: bool = False
    contact_mode: str = "hard"
    exact_dt: bool = False
    gravity: tuple | None = None

    def steps_per_sample(self, sample_dt: float) -> int:
        """Physics steps per sample interval ``sample_dt`` (s); with ``exact_dt``
        :class:`TuneInputError` when ``sample_dt`` is not an integer multiple of
        ``max_dt``."""
        if self.exact_dt:
            n = round(sample_dt / self.max_dt)
            if n < 1 or abs(n * self.max_dt - sample_dt) > 1e-6 * sample_dt:
                raise TuneInputError(
                    f"the reference's sample interval {sample_dt:.9g} s is not an integer "
                    f"multiple of its recorded physics step {self.max_dt:.9g} s: pass --dt "
                    f"to choose the fit's step")
            return n
        return max(1, math.ceil(sample_dt / self.max_dt - 1e-9))

    def window_samples(self, rec: Recording) -> int:
        """Samples per multiple-shooting window of ``rec``: ``window`` in samples (at least
        1, at most the whole motion); every sample after the first for ``window = inf``."""
        n = len(rec.time) - 1
        if not np.isfinite(self.window):
            return n
        return int(min(n, max(1, round(self.window / rec.sample_dt))))


@dataclasses.dataclass(frozen=True, eq=False)
class Setup:
    """The fit's model, scene and what the residual compares (built by :func:`setup_fit`).

    Attributes:
      model, scene: float64 model and scene the parameters are applied to.
      names: fitted parameter names.
      settings: :class:`FitSettings`.
      dt: physics step (s); ``substeps``: steps per recorded sample.
      length: samples per window (windows start every ``length`` samples).
      lin_q, rot_q, hinge_q: qpos indices of free-body positions (k, 3), free/ball
        quaternions (r, 4) and hinge/slide coordinates (h,).
      weight: the model's weight (N), the contact-force scale.
    """

    model: object
    scene: object
    names: tuple[str, ...]
    settings: FitSettings
    dt: float
    substeps: int
    length: int
    lin_q: np.ndarray
    rot_q: np.ndarray
    hinge_q: np.ndarray
    weight: float


def coordinate_groups(model) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The qpos indices the residual compares, by kind: free-body positions (k, 3) m,
    free/ball quaternions (r, 4) and hinge/slide coordinates (h,) rad or m."""
    topo = model.topo
    lin, rot, hinge = [], [], []
    for j, jt in enumerate(topo.joint_type):
        qa = topo.joint_qadr[j]
        if jt == JointType.FREE:
            lin.append(list(range(qa, qa + 3)))
            rot.append(list(range(qa + 3, qa + 7)))
        elif jt == JointType.BALL:
            rot.append(list(range(qa, qa + 4)))
        else:
            hinge.append(qa)
    return (np.asarray(lin, int).reshape(-1, 3), np.asarray(rot, int).reshape(-1, 4),
            np.asarray(hinge, int))


def parse_fit(text: str) -> tuple[str, ...]:
    """Parameter names from ``--fit`` (comma separated, no repeats)."""
    names = tuple(n.strip() for n in text.split(",") if n.strip())
    if not names:
        raise TuneInputError("--fit names no parameter")
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise TuneInputError(f"--fit names {dup[0]!r} twice")
    return names


def base_scene(loaded: LoadedModel, params: dict | None = None, contact_mode: str = "hard"):
    """Float64 model and scene of ``loaded`` with a parameter file's ``contact``,
    ``actuator`` and ``model`` sections applied."""
    params = params or {}
    model = from_mjmodel(loaded.mjmodel, loaded.source).astype(jnp.float64)
    overrides = dict(params.get("contact", {}))
    overrides.setdefault("mode", contact_mode)
    scene = sim.build_scene(loaded, model, overrides, params.get("actuator"))
    if params.get("model"):
        params_lib.check_model_names(model, scene, params["model"])
        model, scene = params_lib.apply(model, scene, params["model"])
    return model, scene


def fit_model(loaded: LoadedModel, names, settings: FitSettings, params: dict | None = None):
    """The float64 ``(model, scene)`` a fit of ``names`` runs on, after checking the names
    and settings (:class:`TuneInputError` naming the problem)."""
    if settings.integrator not in integrate.INTEGRATORS:
        raise TuneInputError(f"unknown integrator {settings.integrator!r}: use one of "
                             f"{', '.join(integrate.INTEGRATORS)}")
    if settings.gradient not in ("forward", "reverse"):
        raise TuneInputError(f"unknown gradient mode {settings.gradient!r}: use forward or "
                             f"reverse")
    if not settings.max_dt > 0 or not settings.window > 0:
        raise TuneInputError("the physics step and the window must be > 0")
    try:
        model, scene = base_scene(loaded, params, settings.contact_mode)
        params_lib.check_model_names(model, scene, names)
    except ValueError as e:
        raise TuneInputError(f"{loaded.source}: {e}") from None
    if settings.gravity is not None:
        model = model.replace(gravity=jnp.asarray(settings.gravity, jnp.float64))
    return model, scene


def check_job(loaded: LoadedModel, names, settings: FitSettings, init: dict | None = None,
              params: dict | None = None) -> dict:
    """Check a fit before any work (names, settings, starting values); returns the
    starting values (:func:`starting_values`)."""
    model, scene = fit_model(loaded, names, settings, params)
    return _starting_values(model, scene, tuple(names), init or {})


def setup_fit(rec: Recording, names, settings: FitSettings, params: dict | None = None
              ) -> Setup:
    """The :class:`Setup` of fitting ``names`` to ``rec`` (validated:
    :class:`TuneInputError` naming the problem)."""
    check_recording(rec)
    model, scene = fit_model(rec.loaded, names, settings, params)
    if settings.use_force and rec.contact_force is None:
        raise TuneInputError(f"{rec.source}: --use-force needs the reference's contact_force")
    if settings.use_force and rec.contact_force.shape[1] != scene.points.num:
        raise TuneInputError(f"{rec.source}: contact_force has {rec.contact_force.shape[1]} "
                             f"points, the model {scene.points.num}")
    sub = settings.steps_per_sample(rec.sample_dt)
    W = settings.window_samples(rec)
    lin, rot, hinge = coordinate_groups(model)
    weight = float(np.sum(np.asarray(model.body_mass)) * np.linalg.norm(
        np.asarray(model.gravity)))
    dt = settings.max_dt if settings.exact_dt else rec.sample_dt / sub
    return Setup(model, scene, tuple(names), settings, dt, sub, W,
                 lin, rot, hinge, max(weight, 1e-9))


def recording_list(recs) -> list[Recording]:
    """``recs`` (a :class:`Recording` or a list of them) as a list of motions one fit can
    compare together: :class:`TuneInputError` when it is empty, when two have a different
    model or sample interval, or when only some have ``ctrl``."""
    recs = [recs] if isinstance(recs, Recording) else list(recs)
    if not recs:
        raise TuneInputError("no reference to fit")
    first = recs[0]
    for r in recs[1:]:
        if r.loaded.xml != first.loaded.xml or abs(r.sample_dt - first.sample_dt) > 1e-12:
            raise TuneInputError(f"{r.source}: every reference must have the same model and "
                                 f"sample interval as {first.source}")
        if (r.ctrl is None) != (first.ctrl is None):
            raise TuneInputError(f"{r.source}: either every reference has 'ctrl' or none")
    return recs


def starting_values(setup: Setup, init: dict) -> dict:
    """Each fitted parameter's starting value: ``init`` where given, else the model's or
    scene's current value. :class:`TuneInputError` for a non-positive (or non-finite)
    start (log-space parameters) or an ``init`` name that is not fitted."""
    return _starting_values(setup.model, setup.scene, setup.names, init)


def _starting_values(model, scene, names, init: dict) -> dict:
    extra = sorted(set(init) - set(names))
    if extra:
        raise TuneInputError(f"--init {extra[0]}: not a fitted parameter (--fit "
                             f"{','.join(names)})")
    out = {}
    for n in names:
        v = float(init[n]) if n in init else params_lib.value_of(model, scene, n)
        if not (np.isfinite(v) and v > 0):
            raise TuneInputError(f"parameter {n!r} starts at {v:g}: fitted parameters must "
                                 f"start > 0 (give --init {n}=VALUE)")
        out[n] = v
    return out

