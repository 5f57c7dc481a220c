"""Identification: fit contact and model parameters so that our trajectory matches a reference.

A :class:`Reference` is a recorded motion of a model: sample times, ``qpos``/``qvel`` in
MuJoCo's layout, optionally the actuator commands ``ctrl`` applied between samples
(zero-order hold) and the contact forces. It comes from a run file
(:func:`reference_from_run`: ours, a user's measured data in the same layout, or MJX's
through :func:`mjx_drop_reference`), or from :func:`synthetic_reference`.

The fit (:func:`make_problem`, run by :func:`jaxsim.tune.optimise`) minimises

    loss(x) = mean_i r_i(x)² / σ²,   σ = 1 mm,   parameters θ = exp(x) (positive)

with the residual ``r`` of **multiple shooting**: the reference is cut into windows of
``window`` seconds; each window is simulated from the reference's own state at its start
(fresh contact anchors) with the window's recorded commands, and compared with the
reference's samples in it: base/free-body positions (m), orientations (rotation vector,
rad, times :data:`ANGLE_LENGTH`), joint positions (rad or m, times :data:`ANGLE_LENGTH`),
and optionally the total contact force (N, divided by the model's weight, times
:data:`FORCE_LENGTH`). Short windows keep an impact trajectory's loss well posed: a
wrong stiffness shifts the bounce times of a single long rollout, so later bounces
compare out of phase and the loss has minima at wrong values; restarted windows compare
each impact from its own start (``experiments/identification_well_posed.py`` measures
both). All windows run as one ``vmap``.

Gradients are exact: forward mode (``jax.jacfwd`` of the residual, one batched pass for a
few parameters) gives the residual Jacobian ``J`` and ``∇loss = 2 Jᵀ r / (m σ²)``;
``gradient="reverse"`` takes ``jax.grad`` through the rollouts instead
(``experiments/tuning_gradient_cost.py --job drop --mode forward|reverse`` times both).
The default optimiser is Levenberg–Marquardt on ``r`` with that ``J``
(:func:`jaxsim.tune.levenberg_marquardt_step`): the problem is a small nonlinear least
squares, and the damped Gauss–Newton step is scaled right from the first iteration, where
L-BFGS's first step is the bare gradient (``optimizer="lbfgs"`` keeps it, with
``gradient`` choosing how its gradient is taken).
At the optimum (:func:`uncertainty`) three intervals are taken, each a 95 % half-width in
the parameter's unit: ``ci95_gauss_newton`` from the Gauss–Newton covariance ``s² (JᵀJ)⁻¹``
(independent measurement noise on an exact model), ``ci95_bootstrap`` from a block
bootstrap over the windows (errors correlated within a window, windows that want
different values), and ``ci95_total``, the larger of the two widened by ``step_bias``, the
change of the fitted values when the fit's step is halved, extrapolated to step zero
(:func:`half_step_bias`). ``determined`` marks a parameter the motion pins
(:data:`DETERMINED_RULE`): a parameter the motion does not see (μs on a drop) has an
infinite interval or a correlation near ±1. ``experiments/identification_interval_coverage.py``
measures how often each interval contains the truth.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from jaxsim import baselines, integrate, kinematics, recording, runfile, sim, spatial
from jaxsim import terrain as terrain_lib
from jaxsim.recording import RecordedSettings, Reference, check_reference
from jaxsim.load import LoadedModel, load_mjmodel, load_mjmodel_from_xml_string
from jaxsim.model import from_mjmodel
from jaxsim.tune import (LM_INITIAL_DAMPING, LeastSquares, Problem, TuneInputError,
                          levenberg_marquardt_step)
from jaxsim.types import JointType

SIGMA = 1e-3
"""Residual scale of the loss (m): the loss is the mean squared residual in units of σ²."""
ANGLE_LENGTH = 0.1
"""Lever arm (m per rad) turning orientation and joint-angle errors into lengths."""
FORCE_LENGTH = 0.01
"""Length (m) of a contact-force error equal to the model's weight."""
DEFAULT_WINDOW = 0.05
"""Multiple-shooting window (s)."""
DEFAULT_MAX_DT = 2.5e-4
"""Largest physics step of the fit (s): the sample interval is divided into equal steps."""
FIT_DEFAULT = ("stiffness", "damping")


def reference_from_run(path, loaded: LoadedModel | None = None) -> Reference:
    """A :class:`Reference` from a recording file: a run file (:mod:`jaxsim.runfile`
    layout), or a user's ``.npz`` / ``.csv`` (:func:`jaxsim.recording.read_reference`).
    ``loaded``: the model (``--model``); ``None`` takes the file's ``model_xml``.
    :class:`TuneInputError` naming what is missing or malformed."""
    return recording.read_reference(path, loaded)


# ------------------------------------------------------------------------------------------
# the fit
# ------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class FitSettings:
    """How the fit simulates and compares.

    Attributes:
      integrator: our integrator (:data:`jaxsim.integrate.INTEGRATORS`).
      max_dt: largest physics step (s); the step is the sample interval divided into
        ``ceil(sample_dt / max_dt)`` equal steps.
      window: multiple-shooting window (s); ``inf``: one window (single shooting).
      gradient: ``"forward"`` (Jacobian by ``jax.jacfwd``) or ``"reverse"``.
      use_force: also fit the reference's total contact force.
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

    def window_samples(self, ref: Reference) -> int:
        n = len(ref.time) - 1
        if not np.isfinite(self.window):
            return n
        return int(min(n, max(1, round(self.window / ref.sample_dt))))


@dataclasses.dataclass(frozen=True, eq=False)
class Setup:
    """The fit's model, scene and what the residual compares (built by :func:`setup_fit`).

    Attributes:
      model, scene: float64 model and scene the parameters are applied to.
      names: fitted parameter names.
      settings: :class:`FitSettings`.
      dt: physics step (s); ``substeps``: steps per reference sample.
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


def _coordinate_groups(model):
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
        sim.parameter_names_valid(model, scene, params["model"])
        model, scene = sim.apply_params(model, scene, params["model"])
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
        sim.parameter_names_valid(model, scene, names)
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


def setup_fit(ref: Reference, names, settings: FitSettings, params: dict | None = None
              ) -> Setup:
    """The :class:`Setup` of fitting ``names`` to ``ref`` (validated:
    :class:`TuneInputError` naming the problem)."""
    check_reference(ref)
    model, scene = fit_model(ref.loaded, names, settings, params)
    if settings.use_force and ref.contact_force is None:
        raise TuneInputError(f"{ref.source}: --use-force needs the reference's contact_force")
    if settings.use_force and ref.contact_force.shape[1] != scene.points.num:
        raise TuneInputError(f"{ref.source}: contact_force has {ref.contact_force.shape[1]} "
                             f"points, the model {scene.points.num}")
    sub = settings.steps_per_sample(ref.sample_dt)
    W = settings.window_samples(ref)
    lin, rot, hinge = _coordinate_groups(model)
    weight = float(np.sum(np.asarray(model.body_mass)) * np.linalg.norm(
        np.asarray(model.gravity)))
    dt = settings.max_dt if settings.exact_dt else ref.sample_dt / sub
    return Setup(model, scene, tuple(names), settings, dt, sub, W,
                 lin, rot, hinge, max(weight, 1e-9))


# ------------------------------------------------------------------------------------------
# replaying a recording's settings
# ------------------------------------------------------------------------------------------

OTHER_SETTINGS_BIAS = ("the fitted values absorb the difference of the two discretisations "
                       "(measured on a box in python -m experiments.identification_step_bias:"
                       " experiments/results/cpu/identification-step-bias.json)")
"""What the warning of a replay with other settings than the recorded ones says. The bias
depends on the model and the motion, so it is stated, not quantified; the experiment
measures it for a bouncing, sliding box."""


@dataclasses.dataclass(frozen=True)
class Replay:
    """How a fit replays its references (:func:`plan_replay`).

    Attributes:
      settings: the fit's :class:`FitSettings` (integrator, physics step, gravity).
      params: the recorded parameter sections applied to what is not fitted (the
        fitted names removed), {} when none recorded.
      source: ``"recorded"`` (the references' own integrator and physics step) or
        ``"chosen"`` (the defaults or the user's ``--integrator``/``--dt``).
      recorded: the references' :class:`RecordedSettings`, or ``None``.
      note: the line saying how the fit replays; warning: a line when the fit replays
        other settings than the recorded ones, else ``None``.
    """

    settings: FitSettings
    params: dict
    source: str
    recorded: RecordedSettings | None
    note: str
    warning: str | None

    def summary(self, setup: Setup) -> dict:
        """The ``replay`` entry of ``summary.json``."""
        return {"source": self.source, "integrator": setup.settings.integrator,
                "dt": setup.dt, "substeps": setup.substeps,
                "gravity": np.asarray(setup.model.gravity).tolist(),
                "recorded_params_applied": self.params,
                "recorded": None if self.recorded is None else self.recorded.raw}


def recorded_settings(refs) -> RecordedSettings | None:
    """The recorded settings shared by ``refs`` (``None`` when none records them);
    :class:`TuneInputError` when two references record different physics (integrator,
    dt, params, gravity) or only some record it."""
    refs = _references(refs)
    first = refs[0].settings
    for r in refs[1:]:
        a = None if first is None else first.physics()
        b = None if r.settings is None else r.settings.physics()
        if a != b:
            raise TuneInputError(f"{r.source}: records other settings than {refs[0].source} "
                                 f"({b} vs {a}); fit them separately")
    return first


def _without_fitted(params: dict, names) -> dict:
    return {section: {k: v for k, v in values.items() if k not in names}
            for section, values in params.items() if section in ("contact", "actuator",
                                                                  "model")}


def plan_replay(refs, names, base: FitSettings, integrator: str | None = None,
                dt: float | None = None) -> Replay:
    """How the fit of ``names`` replays ``refs``: when they record their settings
    (:func:`recorded_settings`) the fit uses the recorded integrator, the recorded physics
    step exactly (``exact_dt``), the recorded gravity, and the recorded ``params`` for
    every parameter it does not fit; ``integrator``/``dt`` (the user's ``--integrator``,
    ``--dt`` as the largest physics step; ``None``: not given) override the record, and a
    warning names both. Without a record: ``integrator`` or ``"rk4"``, ``dt`` or
    :data:`DEFAULT_MAX_DT`. ``base`` gives the rest (window, gradient, ...).
    :class:`TuneInputError` when the recorded save_dt is not an integer multiple of the
    recorded dt."""
    refs = _references(refs)
    rec = recorded_settings(refs)
    sample_dt = refs[0].sample_dt
    if rec is None or (rec.integrator is None and rec.dt is None):
        settings = dataclasses.replace(base, integrator=integrator or "rk4",
                                       max_dt=dt or DEFAULT_MAX_DT, exact_dt=False,
                                       gravity=None if rec is None else rec.gravity)
        step = sample_dt / settings.steps_per_sample(sample_dt)
        note = (f"the reference does not record its integrator and step: fitting with "
                f"{settings.integrator}, dt {step:.6g} s")
        return Replay(settings, {} if rec is None else _without_fitted(rec.params, names),
                      "chosen", rec, note, None)
    if rec.dt is not None and rec.save_dt is not None:
        n = round(rec.save_dt / rec.dt)
        if n < 1 or abs(n * rec.dt - rec.save_dt) > 1e-6 * rec.save_dt:
            raise TuneInputError(f"{refs[0].source}: the recorded save_dt {rec.save_dt:g} s is "
                                 f"not an integer multiple of its dt {rec.dt:g} s: pass --dt "
                                 f"to choose the fit's step")
    chosen_integrator = integrator or rec.integrator or "rk4"
    if dt is not None:
        settings = dataclasses.replace(base, integrator=chosen_integrator, max_dt=dt,
                                       exact_dt=False, gravity=rec.gravity)
    elif rec.dt is not None:
        settings = dataclasses.replace(base, integrator=chosen_integrator, max_dt=rec.dt,
                                       exact_dt=True, gravity=rec.gravity)
    else:
        settings = dataclasses.replace(base, integrator=chosen_integrator,
                                       max_dt=DEFAULT_MAX_DT, exact_dt=False,
                                       gravity=rec.gravity)
    step = (settings.max_dt if settings.exact_dt
            else sample_dt / settings.steps_per_sample(sample_dt))
    same_step = rec.dt is not None and abs(step - rec.dt) <= 1e-9 * rec.dt
    same = chosen_integrator == rec.integrator and same_step
    made = (f"{rec.integrator or 'an unrecorded integrator'}, dt "
            + (f"{rec.dt:g} s" if rec.dt is not None else "unrecorded"))
    precision = f", {rec.precision} run (fit in float64)" if rec.precision else ""
    warning = None
    if same:
        note = f"replaying the reference's settings: {made}{precision}"
    else:
        note = f"fitting with {chosen_integrator}, dt {step:.6g} s (the reference: {made})"
        warning = (f"fitting with {chosen_integrator} at dt {step:.6g} s a reference made "
                   f"by {made}: {OTHER_SETTINGS_BIAS}"
                   + ("; leave out --integrator/--dt to replay the recorded settings"
                      if integrator is not None or dt is not None else ""))
    return Replay(settings, _without_fitted(rec.params, names),
                  "recorded" if same else "chosen", rec, note, warning)


def merge_params(recorded: dict, user: dict | None) -> dict:
    """Parameter sections: ``recorded`` with the user's (``--params``) on top, by name."""
    out = {k: dict(v) for k, v in recorded.items()}
    for section, values in (user or {}).items():
        out.setdefault(section, {}).update(values)
    return {k: v for k, v in out.items() if v}


def _replay_controller(params, ref, sensed, k):
    """Open-loop commands: ``params`` (n, nu) per control period, ``k`` the period."""
    return params[k], k + 1


def _window_rollout(setup: Setup, model, scene, qpos0, qvel0, ctrl, n_samples: int):
    """Positions (n, nq) and total contact force (n, 3) at the ``n_samples`` samples after
    a start state, the recorded commands held per sample."""
    st = integrate.initial_state(model, scene, qpos0, qvel0)

    def log(m, s, state, info):
        if info.contact is None:
            return state.qpos, jnp.zeros(3, state.qpos.dtype)
        return state.qpos, jnp.sum(info.contact.force, axis=0)

    kw = {}
    if ctrl is not None:
        kw = dict(controller=_replay_controller, controller_params=ctrl,
                  controller_state=jnp.zeros((), jnp.int32))
    _, _, _, (q, f) = integrate.rollout(model, scene, st, n_samples, dt=setup.dt,
                                        integrator=setup.settings.integrator,
                                        control_every=setup.substeps, log=log, **kw)
    return q, f


def _pose_residual(setup: Setup, q, q_ref):
    """Residual (…, n_res) m of positions ``q`` against ``q_ref`` (…, nq)."""
    parts = []
    if setup.lin_q.size:
        parts.append((q[..., setup.lin_q] - q_ref[..., setup.lin_q]).reshape(*q.shape[:-1], -1))
    for idx in setup.rot_q:
        dq = spatial.quat_mul(spatial.quat_conj(q_ref[..., idx]), q[..., idx])
        parts.append(ANGLE_LENGTH * spatial.so3_log_quat(dq))
    if setup.hinge_q.size:
        parts.append(ANGLE_LENGTH * (q[..., setup.hinge_q] - q_ref[..., setup.hinge_q]))
    return jnp.concatenate(parts, axis=-1)


def _references(refs) -> list[Reference]:
    refs = [refs] if isinstance(refs, Reference) else list(refs)
    if not refs:
        raise TuneInputError("no reference to fit")
    first = refs[0]
    for r in refs[1:]:
        if r.loaded.xml != first.loaded.xml or abs(r.sample_dt - first.sample_dt) > 1e-12:
            raise TuneInputError(f"{r.source}: every reference must have the same model and "
                                 f"sample interval as {first.source}")
        if (r.ctrl is None) != (first.ctrl is None):
            raise TuneInputError(f"{r.source}: either every reference has 'ctrl' or none")
    return refs


def _windows(setup: Setup, refs):
    """Start states, commands and compared samples of the windows of every reference
    (numpy, windows stacked along the first axis)."""
    W = setup.length
    parts = []
    for ref in _references(refs):
        s = np.arange(0, len(ref.time) - W, W)
        idx = s[:, None] + np.arange(1, W + 1)[None, :]
        ctrl = None if ref.ctrl is None else ref.ctrl[s[:, None] + np.arange(W)[None, :]]
        force = None
        if ref.contact_force is not None and setup.settings.use_force:
            force = ref.contact_force.sum(axis=1)[idx]
        parts.append((ref.qpos[s], ref.qvel[s], ctrl, ref.qpos[idx], force))
    return tuple(None if parts[0][i] is None else np.concatenate([p[i] for p in parts])
                 for i in range(5))


def window_data(setup: Setup, refs) -> tuple:
    """The windows of ``refs`` (a :class:`Reference` or a list of them) as the arrays the
    residual compares, stacked along the first axis (one row per window): start ``qpos``
    (n, nq) and ``qvel`` (n, nv), commands (n, W, nu) or ``None``, compared ``qpos``
    (n, W, nq) and total contact force (n, W, 3) N or ``None``. Indexing every array with
    the same window indices gives another valid window set (:func:`window_residual`)."""
    return tuple(None if a is None else jnp.asarray(a) for a in _windows(setup, refs))


def window_residual(setup: Setup):
    """``(x (p,), data) -> r (m,)``: the multiple-shooting residual (module docstring), in
    m, at log-parameters ``x`` over the windows ``data`` (:func:`window_data`), one
    ``vmap`` over them. ``data`` is an argument, so one compiled program serves every
    window set of the same shape (a noisy copy, a bootstrap resample)."""
    W = setup.length

    def residual(x, data):
        q0, v0, ctrl, q_ref, f_ref = data
        values = dict(zip(setup.names, jnp.exp(x)))
        model, scene = sim.apply_params(setup.model, setup.scene, values)
        run = lambda q, v, u: _window_rollout(setup, model, scene, q, v, u, W)
        if ctrl is None:
            q, f = jax.vmap(lambda q, v: run(q, v, None))(q0, v0)
        else:
            q, f = jax.vmap(run)(q0, v0, ctrl)
        r = [_pose_residual(setup, q, q_ref).reshape(-1)]
        if f_ref is not None:
            r.append((FORCE_LENGTH / setup.weight) * (f - f_ref).reshape(-1))
        return jnp.concatenate(r)

    return residual


def residual_fn(setup: Setup, refs):
    """``x (p,) -> r (m,)``: :func:`window_residual` over the windows of ``refs`` (a
    :class:`Reference` or a list of them); jit- and differentiation-ready."""
    data = window_data(setup, refs)
    residual = window_residual(setup)
    return lambda x: residual(x, data)


def residual_and_jacobian_fn(residual):
    """``x (p,) -> (r (m,), J (m, p))`` of a residual function: one forward-mode program,
    a tangent per parameter (``vmap`` of ``jax.jvp``), the residual computed once."""

    def residual_and_jacobian(x):
        jvp = lambda t: jax.jvp(residual, (x,), (t,))
        return jax.vmap(jvp, out_axes=(None, 1))(jnp.eye(x.shape[0], dtype=x.dtype))

    return residual_and_jacobian


def window_least_squares(setup: Setup):
    """``data -> LeastSquares``: the fit's jitted residual and Jacobian over window data
    ``data`` (:func:`window_data` of any reference of ``setup``'s model, sample interval
    and window count), compiled once for every window set of the same shape (noisy copies
    of a reference, bootstrap resamples)."""
    residual = window_residual(setup)
    r = jax.jit(residual)
    rj = jax.jit(lambda x, data: residual_and_jacobian_fn(lambda y: residual(y, data))(x))
    return lambda data: LeastSquares(lambda x: r(x, data), lambda x: rj(x, data),
                                     1.0 / SIGMA ** 2)


def make_problem(setup: Setup, refs, x0) -> Problem:
    """The :class:`jaxsim.tune.Problem` of fitting ``refs`` (one :class:`Reference` or a
    list) from log-parameters ``x0``, with its residual and exact Jacobian
    (:class:`jaxsim.tune.LeastSquares`) for Levenberg–Marquardt and the gradient of
    ``settings.gradient`` for L-BFGS."""
    residual = residual_fn(setup, refs)
    residual_and_jacobian = residual_and_jacobian_fn(residual)
    scale = 1.0 / SIGMA ** 2

    def loss_of(r):
        return scale * jnp.mean(r * r)

    if setup.settings.gradient == "forward":
        @jax.custom_vjp
        def loss(x):
            return loss_of(residual(x))

        def fwd(x):
            r, J = residual_and_jacobian(x)
            return loss_of(r), 2.0 * scale * (J.T @ r) / r.shape[0]

        loss.defvjp(fwd, lambda g, ct: (ct * g,))
    else:
        def loss(x):
            return loss_of(residual(x))

    value_and_grad = jax.jit(jax.value_and_grad(loss))
    least_squares = LeastSquares(jax.jit(residual), jax.jit(residual_and_jacobian), scale)
    return Problem(setup.names, np.asarray(x0, np.float64), value_and_grad, loss,
                   lambda x: dict(zip(setup.names, np.exp(np.asarray(x, np.float64)).tolist())),
                   least_squares)


BOOTSTRAP_REPLICATES = 200
"""Window-bootstrap replicates of :func:`uncertainty`."""
STEP_BIAS_ITERATIONS = 8
"""Largest number of Levenberg–Marquardt iterations of the half-step refit
(:func:`half_step_bias`), started from the fit's optimum."""
DETERMINED_FRACTION = 0.1
"""A determined parameter's ``ci95_total`` is below this fraction of its value. The
intervals are first order in the noise and the model error; a bias of second order (noise
on the windows' start states through the one-sided contact law, a curved loss) grows
with the square of the interval's relative width and reaches its size at a few tens of
percent (the slide's K with 0.1 mm noise: ±24 %, off by +29 %,
``experiments/identification_interval_coverage.py``), so only a narrow interval counts."""
COLLINEAR = 0.99
"""A determined parameter's largest |correlation| with another fitted parameter."""
UNCERTAINTY_KEYS = ("units", "ci95_gauss_newton", "ci95_bootstrap", "step_bias", "ci95_total")
"""The per-parameter interval entries of a fit's ``summary.json`` (:func:`uncertainty`)."""
DETERMINED_RULE = (f"converged, and the fit replays the reference's recorded integrator and "
                   f"step (when it records them), and ci95_total < {DETERMINED_FRACTION:g} x "
                   f"the value, and |correlation| with every other fitted parameter <= "
                   f"{COLLINEAR:g}")
"""The rule of :func:`uncertainty`'s ``determined``, as ``summary.json`` states it."""


def parameter_unit(name: str) -> str:
    """The unit of fitted parameter ``name`` (:func:`jaxsim.sim.apply_params`' names) and
    so of its intervals and ``step_bias``."""
    head = name.partition(":")[0]
    return {"stiffness": "N/m", "damping": "N s/m", "mu_static": "-", "mu_dynamic": "-",
            "mass": "kg", "armature": "kg m^2 (hinge) or kg (slide)",
            "joint_damping": "N m s/rad (hinge) or N s/m (slide)",
            "frictionloss": "N m (hinge) or N (slide)",
            "kp": "N m/rad (hinge) or N/m (slide)",
            "kv": "N m s/rad (hinge) or N s/m (slide)"}.get(head, "?")


def residual_windows(setup: Setup, n_windows: int, with_force: bool) -> np.ndarray:
    """(m,) int: the window (row of :func:`window_data`) of every entry of
    :func:`window_residual`'s residual over ``n_windows`` windows: the pose block, then
    the contact-force block when ``with_force``."""
    width = 3 * setup.lin_q.shape[0] + 3 * setup.rot_q.shape[0] + setup.hinge_q.size
    rows = [np.repeat(np.arange(n_windows), setup.length * width)]
    if with_force:
        rows.append(np.repeat(np.arange(n_windows), setup.length * 3))
    return np.concatenate(rows)


def noisy_reference(ref: Reference, sigma: float, seed: int) -> Reference:
    """``ref`` with independent Gaussian noise on every ``qpos`` sample, of the residual's
    scale: ``sigma`` (m) on free-body positions, ``sigma / ANGLE_LENGTH`` (rad) on every
    axis of the rotation of free/ball joints (the quaternion turned by it) and on
    hinge/slide coordinates; ``qvel`` and the rest unchanged. ``seed``: the noise draw."""
    rng = np.random.default_rng(seed)
    lin, rot, hinge = _coordinate_groups(from_mjmodel(ref.loaded.mjmodel))
    q = np.array(ref.qpos, np.float64)
    T = len(q)
    if lin.size:
        q[:, lin.reshape(-1)] += sigma * rng.standard_normal((T, lin.size))
    for idx in rot:
        turn = jax.vmap(spatial.so3_exp_quat)(jnp.asarray(
            (sigma / ANGLE_LENGTH) * rng.standard_normal((T, 3))))
        q[:, idx] = np.asarray(jax.vmap(spatial.quat_mul)(jnp.asarray(q[:, idx]), turn))
    if hinge.size:
        q[:, hinge] += (sigma / ANGLE_LENGTH) * rng.standard_normal((T, hinge.size))
    return dataclasses.replace(ref, qpos=q, source=f"{ref.source}+noise({sigma:g} m, "
                                                   f"seed {seed})")


def bootstrap_counts(n_windows: int, replicates: int, seed: int) -> np.ndarray:
    """(replicates, n_windows) int: how often each window is drawn in each replicate of a
    block bootstrap (``n_windows`` draws with replacement)."""
    rng = np.random.default_rng(seed)
    return rng.multinomial(n_windows, np.full(n_windows, 1.0 / n_windows), size=replicates)


def window_sums(r, J, windows, n_windows: int) -> tuple[np.ndarray, np.ndarray]:
    """Each window's share of the Gauss–Newton system at residual ``r`` (m,) and Jacobian
    ``J`` (m, p): ``A_k = J_kᵀ J_k`` (n, p, p) and ``g_k = J_kᵀ r_k`` (n, p), ``J_k``, ``r_k``
    the entries of window ``k`` (``windows`` (m,), :func:`residual_windows`)."""
    r, J = np.asarray(r, np.float64), np.asarray(J, np.float64)
    p = J.shape[1]
    A = np.zeros((n_windows, p, p))
    g = np.zeros((n_windows, p))
    np.add.at(A, windows, J[:, :, None] * J[:, None, :])
    np.add.at(g, windows, J * r[:, None])
    return A, g


def bootstrap_refits(A, g, counts) -> np.ndarray:
    """(B, p) change of the log-parameters in each replicate of a block bootstrap over the
    windows: one Gauss–Newton step from the optimum on the replicate's residual. A
    replicate's residual is the optimum's with every entry of window ``k`` weighted by
    the times it is drawn, ``counts[b, k]`` (:func:`bootstrap_counts`), so from the
    windows' shares ``A``, ``g`` (:func:`window_sums`) ``δ_b = −(Σ_k c_bk A_k)⁻¹ Σ_k c_bk
    g_k``. ``nan`` for a parameter no window sees, and in a replicate whose drawn windows
    leave the others undetermined (singular after scaling by the whole fit's curvature)."""
    A_b = np.einsum("bk,kij->bij", counts, A)
    g_b = np.einsum("bk,ki->bi", counts, g)
    full = np.einsum("kii->i", A)
    seen = full > 1e-12 * max(float(np.max(full)), 1e-300)
    out = np.full((counts.shape[0], A.shape[1]), np.nan)
    if not seen.any():
        return out
    scale = 1.0 / np.sqrt(full[seen])
    A_s = A_b[:, seen][:, :, seen] * scale[None, :, None] * scale[None, None, :]
    g_s = g_b[:, seen] * scale[None]
    eig = np.linalg.eigvalsh(A_s)
    ok = eig[:, 0] > 1e-10 * np.maximum(eig[:, -1], 1e-300)
    step = np.linalg.solve(np.where(ok[:, None, None], A_s, np.eye(A_s.shape[1])),
                           g_s[..., None])[..., 0]
    out[np.ix_(ok, seen)] = -(step * scale[None])[ok]
    return out


def refit(least_squares: LeastSquares, x, iterations: int) -> tuple[np.ndarray, bool]:
    """Up to ``iterations`` Levenberg–Marquardt steps (:func:`jaxsim.tune.
    levenberg_marquardt_step`) of ``least_squares`` from log-parameters ``x``: the final
    log-parameters and whether it converged."""
    x = np.asarray(x, np.float64)
    damping, factor = LM_INITIAL_DAMPING, 2.0
    for _ in range(iterations):
        r, J = least_squares.residual_and_jacobian(jnp.asarray(x))
        x, damping, factor, done = levenberg_marquardt_step(
            least_squares.residual, x, r, J, damping, factor)
        if done:
            return x, True
    return x, False


def half_step_setup(setup: Setup) -> Setup:
    """``setup`` with half its physics step (twice the steps per sample), same integrator."""
    return dataclasses.replace(
        setup, settings=dataclasses.replace(setup.settings, max_dt=setup.dt / 2,
                                            exact_dt=True),
        dt=setup.dt / 2, substeps=2 * setup.substeps)


def half_step_least_squares(setup: Setup, refs) -> LeastSquares:
    """The jitted residual and Jacobian of ``refs`` at half ``setup``'s step
    (:func:`half_step_setup`), for :func:`half_step_bias`."""
    residual = residual_fn(half_step_setup(setup), refs)
    return LeastSquares(jax.jit(residual), jax.jit(residual_and_jacobian_fn(residual)),
                        1.0 / SIGMA ** 2)


def half_step_bias(setup: Setup, refs, x, least_squares: LeastSquares | None = None,
                   iterations: int = STEP_BIAS_ITERATIONS) -> dict:
    """The discretisation bias of the fitted values at log-parameters ``x`` (the fit's
    optimum): refit from ``x`` at half the physics step, same integrator
    (``least_squares``: :func:`half_step_least_squares` if compiled already), and
    extrapolate to step zero assuming the fitted values converge at first order in the
    step (Richardson: ``θ(h) − θ(0) ≈ 2 (θ(h) − θ(h/2))``; a higher order makes this an
    over-estimate, and contact events keep even RK4 near first order). It measures how
    far the fit's own discretisation moves the values, not how far the reference's does:
    a reference made at a coarse step by another integrator is a model error it does not
    see. Returns ``step_bias`` {name: θ(h) − θ(0) in the parameter's unit},
    ``half_step_values`` {name: θ(h/2)} and ``half_step_converged``."""
    least_squares = least_squares or half_step_least_squares(setup, refs)
    x_half, done = refit(least_squares, x, iterations)
    theta, half = np.exp(np.asarray(x, np.float64)), np.exp(x_half)
    return {"step_bias": {n: float(2.0 * (t - h)) for n, t, h in zip(setup.names, theta, half)},
            "half_step_values": {n: float(h) for n, h in zip(setup.names, half)},
            "half_step_converged": bool(done)}


def uncertainty(setup: Setup, refs, x, residual_and_jacobian=None, *, converged: bool = True,
                step_bias: dict | None = None, replays_recorded: bool = True,
                replicates: int = BOOTSTRAP_REPLICATES, seed: int = 0) -> dict:
    """Intervals of the fitted values at log-parameters ``x`` (the fit's optimum), every
    half-width and bias in the parameter's unit (``units``, :func:`parameter_unit`):

    * ``ci95_gauss_newton``: ``1.96 θ √Cov_ii`` with ``Cov = s² (JᵀJ)⁻¹``, ``s² =
      ‖r‖²/(m − p)`` (delta method in the log-parameter): the interval of independent
      measurement noise on an exact model. A model error (other integrator or step than
      the reference's) moves the optimum by far more than this.
    * ``ci95_bootstrap``: a block bootstrap over the multiple-shooting windows
      (``replicates`` resamples of the windows with replacement, ``seed``), each replicate
      refitted by one Gauss–Newton step from the optimum (:func:`bootstrap_refits`); the
      half-width is the larger distance from θ to the replicates' 2.5 % or 97.5 % point.
      Errors correlated within a window and a model error that makes different windows
      want different values widen it; a bias every window shares does not. ``inf`` when
      more than 2.5 % of the replicates draw no window that sees the parameter.
    * ``step_bias`` (when given, :func:`half_step_bias`'s): the fitted value's
      discretisation bias, θ(h) − θ(0).
    * ``ci95_total``: ``max(ci95_gauss_newton, ci95_bootstrap) + |step_bias|`` (a bias
      widens a symmetric interval by its size).
    * ``determined`` {name: bool}: the motion pins the parameter
      (:data:`DETERMINED_RULE`): the fit ``converged``, ``replays_recorded`` (the fit
      simulates with the integrator and step the reference records; ``False`` when it
      records them and the fit uses others, a bias none of these intervals measures),
      ``ci95_total`` below :data:`DETERMINED_FRACTION` of the value, and no |correlation|
      with another parameter above :data:`COLLINEAR` (``correlation``: (p, p) nested
      lists from ``Cov``). A parameter no residual entry sees (μs on a vertical drop) has
      infinite intervals and is never determined.

    Also ``residual_rms_m``, ``windows`` (the number resampled), ``bootstrap_replicates``
    and ``determined_rule``. ``residual_and_jacobian``: the jitted ``x -> (r, J)`` of
    these ``refs`` if compiled already (a problem's :class:`jaxsim.tune.LeastSquares`)."""
    if residual_and_jacobian is None:
        residual_and_jacobian = jax.jit(residual_and_jacobian_fn(residual_fn(setup, refs)))
    r, J = residual_and_jacobian(jnp.asarray(x))
    r, J = np.asarray(r, np.float64), np.asarray(J, np.float64)
    m, p = J.shape
    s2 = float(r @ r) / max(m - p, 1)
    JtJ = J.T @ J
    cov = s2 * np.linalg.pinv(JtJ, rcond=1e-12)
    sd = np.sqrt(np.maximum(np.diag(cov), 0.0))
    theta = np.exp(np.asarray(x, np.float64))
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov / np.outer(sd, sd)
    corr = np.where(np.isfinite(corr), corr, 0.0)
    unseen = np.diag(JtJ) <= 1e-12 * max(float(np.max(np.diag(JtJ))), 1e-300)
    gauss_newton = np.where(unseen, np.inf, 1.96 * sd * theta)

    q0, _, _, _, f_ref = _windows(setup, refs)
    n_windows = q0.shape[0]
    A, g = window_sums(r, J, residual_windows(setup, n_windows, f_ref is not None), n_windows)
    delta = bootstrap_refits(A, g, bootstrap_counts(n_windows, replicates, seed))
    # a replicate that cannot refit (nan) lies beyond both percentile points
    low = np.quantile(np.where(np.isnan(delta), -np.inf, delta), 0.025, axis=0,
                      method="lower")
    high = np.quantile(np.where(np.isnan(delta), np.inf, delta), 0.975, axis=0,
                       method="higher")
    with np.errstate(over="ignore"):
        bootstrap = theta * np.maximum(np.exp(high) - 1.0, 1.0 - np.exp(low))
    bootstrap = np.where(unseen, np.inf, bootstrap)

    bias = np.array([abs(step_bias[n]) for n in setup.names]) if step_bias else np.zeros(p)
    total = np.maximum(gauss_newton, bootstrap) + bias
    off = np.abs(corr - np.diag(np.diag(corr)))
    collinear = np.max(off, axis=1) > COLLINEAR
    determined = ((total < DETERMINED_FRACTION * theta) & ~collinear & bool(converged)
                  & bool(replays_recorded))
    named = lambda a: {n: float(v) for n, v in zip(setup.names, a)}
    out = {"units": {n: parameter_unit(n) for n in setup.names},
           "ci95_gauss_newton": named(gauss_newton), "ci95_bootstrap": named(bootstrap)}
    if step_bias:
        out["step_bias"] = {n: float(step_bias[n]) for n in setup.names}
    out.update({"ci95_total": named(total), "correlation": corr.round(6).tolist(),
                "residual_rms_m": float(np.sqrt(np.mean(r * r))),
                "windows": int(n_windows), "bootstrap_replicates": int(replicates),
                "determined": {n: bool(d) for n, d in zip(setup.names, determined)},
                "determined_rule": DETERMINED_RULE})
    return out


# ------------------------------------------------------------------------------------------
# whole-trajectory comparison (for reports and run files)
# ------------------------------------------------------------------------------------------


def _log_with_depth(model, scene, state, info):
    out = sim.standard_log(model, scene, state, info)
    out["depth"] = (jnp.zeros((0,), state.qpos.dtype) if info.contact is None
                    else info.contact.depth)
    return out


@functools.partial(jax.jit, static_argnames=("n", "dt", "integrator", "control_every"))
def _single_shooting(model, scene, state, ctrl, *, n: int, dt: float, integrator: str,
                     control_every: int):
    """The log at ``state`` and ``(health, logs)`` of ``n`` samples of ``control_every``
    steps from it, the commands ``ctrl`` (n, nu) held per sample (``None``: none). One
    program per shape: the parameters are the model's and scene's leaves."""
    kw = {}
    if ctrl is not None:
        kw = dict(controller=_replay_controller, controller_params=ctrl,
                  controller_state=jnp.zeros((), jnp.int32))
    _, info = integrate.step(model, scene, state, jnp.zeros(model.topo.nu), 0.0, integrator)
    first = _log_with_depth(model, scene, state, info)
    _, _, health, logs = integrate.rollout(model, scene, state, n, dt=dt,
                                           integrator=integrator,
                                           control_every=control_every,
                                           log=_log_with_depth, **kw)
    return first, health, logs


def simulate_reference(setup: Setup, ref: Reference, values: dict) -> dict:
    """Our whole trajectory (single shooting) from the reference's first sample with the
    parameters ``values``: run-file arrays (:func:`jaxsim.sim.run_arrays`) at the
    reference's sample times, plus ``depth`` (T, P) m, the contact points' penetration."""
    model, scene = sim.apply_params(setup.model, setup.scene,
                                    {k: jnp.asarray(v) for k, v in values.items()})
    st = integrate.initial_state(model, scene, ref.qpos[0], ref.qvel[0], ref.time[0])
    ctrl = None if ref.ctrl is None else jnp.asarray(ref.ctrl[:-1])
    first, health, logs = _single_shooting(model, scene, st, ctrl, n=len(ref.time) - 1,
                                           dt=setup.dt, integrator=setup.settings.integrator,
                                           control_every=setup.substeps)
    first = {k: np.asarray(v) for k, v in first.items()}
    logs = {k: np.asarray(v) for k, v in logs.items()}
    logs = {k: np.concatenate([first[k][None], logs[k]], 0) for k in logs}
    depth = logs.pop("depth")
    arrays = sim.run_arrays(ref.loaded, logs, health)
    arrays["depth"] = depth
    if ref.ctrl is not None:
        arrays["ctrl"] = ref.ctrl
    return arrays


def reference_depth(setup: Setup, ref: Reference) -> np.ndarray:
    """Penetration (T, P) m of our contact points at the reference's configurations."""
    model, scene = setup.model, setup.scene
    pts = scene.points

    def depth(q):
        kin = kinematics.forward_kinematics(model, q)
        b = np.asarray(pts.body, int)
        centre = kin.body_pos[b] + spatial.mv(kin.body_rot[b], jnp.asarray(pts.pos))
        hit = terrain_lib.query(scene.terrain, kin.body_pos, kin.body_rot, centre)
        return hit.depth + jnp.asarray(pts.radius)

    return np.asarray(jax.jit(jax.vmap(depth))(jnp.asarray(ref.qpos)))


def settle_time(time, height, tol: float = 1e-3) -> float:
    """First time after which ``height`` stays within ``tol`` (m) of its final value (s)."""
    off = np.flatnonzero(np.abs(height - height[-1]) > tol)
    return float(time[0] if not len(off) else time[min(off[-1] + 1, len(time) - 1)])


def mismatch(setup: Setup, ref: Reference, ours: dict) -> dict:
    """Whole-trajectory differences of ``ours`` (:func:`simulate_reference`) from the
    reference: base height RMS (m), base orientation RMS (rad), joint RMS (rad), peak
    penetration of each (m) and settle time of the base height of each (s)."""
    q, qr = ours["qpos"], ref.qpos
    out = {}
    if setup.lin_q.size:
        z = setup.lin_q[0, 2]
        out["base_height_rms_m"] = float(np.sqrt(np.mean((q[:, z] - qr[:, z]) ** 2)))
        out["settle_time_s"] = settle_time(ref.time, q[:, z])
        out["settle_time_reference_s"] = settle_time(ref.time, qr[:, z])
    if setup.rot_q.size:
        i = setup.rot_q[0]
        dq = spatial.quat_mul(spatial.quat_conj(jnp.asarray(qr[:, i])), jnp.asarray(q[:, i]))
        ang = np.linalg.norm(np.asarray(jax.vmap(spatial.so3_log_quat)(dq)), axis=-1)
        out["base_orientation_rms_rad"] = float(np.sqrt(np.mean(ang ** 2)))
    if setup.hinge_q.size:
        h = setup.hinge_q
        out["joint_rms_rad"] = float(np.sqrt(np.mean((q[:, h] - qr[:, h]) ** 2)))
    if setup.scene.points is not None:
        out["peak_penetration_m"] = float(np.max(ours["depth"]))
        out["peak_penetration_reference_m"] = float(np.max(reference_depth(setup, ref)))
    return out


def window_mismatch(setup: Setup, r, contact_free=None) -> dict:
    """The fit's own measure of the difference, from its residual ``r`` (m,)
    (:func:`residual_fn`): RMS over every window sample of the base height (m), base
    orientation (rad) and joints (rad), each window simulated from the reference's state at
    its start. Unlike :func:`mismatch`, errors do not compound over the whole motion (a
    falling humanoid amplifies a small early difference into a different fall).

    ``contact_free``: (windows, samples per window) bool, the compared samples reached
    without any contact point of the reference touching since their window's start
    (:func:`contact_free_samples`); adds the same figures over those samples alone
    (``contact_free``, with their count ``samples``): the part of the mismatch that no
    contact law can explain."""
    k, nr, nh = setup.lin_q.shape[0], setup.rot_q.shape[0], setup.hinge_q.size
    width = 3 * k + 3 * nr + nh
    r = np.asarray(r, np.float64)
    samples = r.size // (width + 3 * setup.settings.use_force)  # force (3 each) follows
    pose = r[: samples * width].reshape(samples, width)
    rms = lambda a: float(np.sqrt(np.mean(a ** 2)))

    def figures(rows):
        out = {}
        if k:
            out["base_height_rms_m"] = rms(rows[:, 2])
        if nr:
            out["base_orientation_rms_rad"] = rms(np.linalg.norm(
                rows[:, 3 * k:3 * k + 3], axis=1) / ANGLE_LENGTH)
        if nh:
            out["joint_rms_rad"] = rms(rows[:, 3 * k + 3 * nr:] / ANGLE_LENGTH)
        return out

    out = figures(pose)
    if contact_free is not None:
        free = np.asarray(contact_free, bool).reshape(-1)
        out["contact_free"] = {"samples": int(free.sum()),
                               **(figures(pose[free]) if free.any() else {})}
    return out


def contact_free_samples(setup: Setup, refs) -> np.ndarray:
    """(windows, W) bool for the fit's windows of ``refs`` (a :class:`Reference` or a
    list, windows in :func:`residual_fn`'s order; W samples compared per window): whether
    no contact point of the reference has penetrated from the window's start up to and
    including that sample (all ``True`` for a model without contact points)."""
    W = setup.length
    parts = []
    for ref in _references(refs):
        starts = np.arange(0, len(ref.time) - W, W)
        if setup.scene.points is None:
            parts.append(np.ones((len(starts), W), bool))
            continue
        touching = np.max(reference_depth(setup, ref), axis=1) > 0.0
        parts.append(np.stack([~np.cumsum(touching[s:s + W + 1])[1:].astype(bool)
                               for s in starts]))
    return np.concatenate(parts)


# ------------------------------------------------------------------------------------------
# synthetic references
# ------------------------------------------------------------------------------------------

_BOX_XML = """
<mujoco model="box_drop">
  <option timestep="0.001" gravity="0 0 -9.81"/>
  <worldbody>
    <geom name="floor" type="plane" size="3 3 0.1" {floor}/>
    <body name="box" pos="0 0 0.2">
      <freejoint name="box_free"/>
      <geom name="box_geom" type="box" size="0.1 0.08 0.05" mass="1"/>
    </body>
  </worldbody>
</mujoco>
"""

SYNTHETIC_CASES = ("box", "humanoid", "slide")
"""The ``--synthetic`` cases: a box dropped 5–10 cm that bounces and settles; the
built-in humanoid dropped 3 cm onto its feet, its joints held by a PD controller; a box
set 1 mm above a 30° slope and launched down it at 0.3 m/s, sliding on μd all the way
(this reveals μd; μs is held at 1.1, above every start of μd up to 3x the truth); its
held-out motion is launched up the slope at 0.4 m/s, stops within 0.06 s and sticks."""

SYNTHETIC_TRUTH = {
    "box": {"stiffness": 1.5e4, "damping": 20.0},
    "humanoid": {"stiffness": 6.0e4, "damping": 700.0},
    "slide": {"stiffness": 2.0e4, "damping": 60.0, "mu_dynamic": 0.35},
}
"""Parameter values the synthetic references are generated with (per contact point)."""
SYNTHETIC_FIXED = {"slide": {"mu_static": 1.1}, "box": {"mu_static": 0.8, "mu_dynamic": 0.6},
                   "humanoid": {"mu_static": 1.0, "mu_dynamic": 0.8}}
"""Contact values the synthetic cases hold fixed (not fitted)."""

REFERENCE_INTEGRATOR = "rk4"
REFERENCE_DT = 1e-4
"""The synthetic references are simulated with RK4 at 0.1 ms and sampled every 1 ms: not
the step of the fit (RK4 at 0.25 ms by default). The fit's own discretisation error shows
as a bias of the fitted values; ``experiments/identification_step_bias.py`` measures it
per step and integrator."""
SAMPLE_DT = 1e-3
HOLD_KP, HOLD_KD = 400.0, 8.0
"""The humanoid case's joint PD (N m/rad, N m s/rad) holding the keyframe pose."""


def synthetic_model(case: str) -> LoadedModel:
    """The model of a synthetic case (the box on a floor or on a 30° slope, or the built-in
    humanoid)."""
    if case == "humanoid":
        return load_mjmodel("humanoid")
    floor = 'euler="0 30 0"' if case == "slide" else ""
    return load_mjmodel_from_xml_string(_BOX_XML.format(floor=floor))


def synthetic_start(case: str, loaded: LoadedModel, variant: int = 0):
    """Start state ``(qpos (nq,), qvel (nv,))`` of a synthetic case's reference (variant 0)
    or held-out motion (variant 1); the box and the slide start 1 mm or more above the
    ground, the box on the slope with its bottom parallel to it."""
    mjm = loaded.mjmodel
    if case == "humanoid":
        q = np.array(mjm.key_qpos[0], np.float64)
        q[2] += (0.03, 0.05)[variant]
        v = np.zeros(mjm.nv)
        v[3:6] = ((0.0, 0.0, 0.0), (0.1, -0.15, 0.05))[variant]
        return q, v
    q = np.array(mjm.qpos0, np.float64)
    if case == "box":
        height, tilt = ((0.06, 0.0), (0.1, 0.25))[variant]
        q[2] = 0.05 + height
        q[3:7] = [np.cos(tilt / 2), np.sin(tilt / 2) * 0.6, np.sin(tilt / 2) * 0.8, 0.0]
        v = np.zeros(mjm.nv)
        v[0] = (0.0, 0.3)[variant]
        return q, v
    # slide: on the 30° plane (normal (sin θ, 0, cos θ)), 1 mm above it, moving along it
    # (down-slope direction (cos θ, 0, -sin θ))
    th = np.pi / 6
    n = np.array([np.sin(th), 0.0, np.cos(th)])
    x = (0.0, 0.2)[variant]
    on_plane = np.array([x, 0.0, -np.tan(th) * x])
    q[:3] = on_plane + (0.05 + 1e-3) * n
    q[3:7] = [np.cos(th / 2), 0.0, np.sin(th / 2), 0.0]
    v = np.zeros(mjm.nv)
    v[:3] = (0.3, -0.4)[variant] * np.array([np.cos(th), 0.0, -np.sin(th)])
    return q, v


def _hold_commands(model, q_hold, qpos, qvel):
    """The humanoid case's joint PD commands (T, nu) at states (T, nq)/(T, nv)."""
    topo = model.topo
    qa = np.array([topo.joint_qadr[j] for j in topo.actuator_joint])
    da = np.array([topo.joint_dadr[j] for j in topo.actuator_joint])
    tau = HOLD_KP * (q_hold[qa] - qpos[..., qa]) - HOLD_KD * qvel[..., da]
    return tau / np.asarray(model.actuator_gear)


def synthetic_reference(case: str, duration: float | None = None, variant: int = 0, *,
                        integrator: str = REFERENCE_INTEGRATOR, dt: float = REFERENCE_DT
                        ) -> Reference:
    """The reference of a synthetic ``case`` (:data:`SYNTHETIC_CASES`) with the contact law
    :data:`SYNTHETIC_TRUTH`, simulated by ``integrator`` at step ``dt`` (s; default
    :data:`REFERENCE_INTEGRATOR` at :data:`REFERENCE_DT`, ``dt`` dividing
    :data:`SAMPLE_DT`) and sampled every :data:`SAMPLE_DT`. ``variant`` 1 is a held-out
    start (higher drop, tilt, spin, initial speed) for checking a fit on a motion it did
    not see."""
    if case not in SYNTHETIC_CASES:
        raise TuneInputError(f"unknown synthetic case {case!r}: use one of "
                             f"{', '.join(SYNTHETIC_CASES)}")
    loaded = synthetic_model(case)
    duration = duration or {"box": 0.8, "humanoid": 0.6, "slide": 0.5}[case]
    params = {"contact": {**SYNTHETIC_TRUTH[case], **SYNTHETIC_FIXED[case]}}
    model, scene = base_scene(loaded, params)
    q0, v0 = synthetic_start(case, loaded, variant)
    sub = round(SAMPLE_DT / dt)
    if sub < 1 or abs(sub * dt - SAMPLE_DT) > 1e-9 * SAMPLE_DT:
        raise TuneInputError(f"a synthetic reference's step {dt:g} s must divide its sample "
                             f"interval {SAMPLE_DT:g} s")
    n = round(duration / SAMPLE_DT)
    st = integrate.initial_state(model, scene, q0, v0)
    kw = {}
    if case == "humanoid":
        q_hold = np.asarray(loaded.mjmodel.key_qpos[0], np.float64)

        def hold(params, ref, sensed, cs):
            qpos, qvel = sensed
            return jnp.asarray(_hold_commands(model, q_hold, qpos, qvel)), cs

        kw = dict(controller=hold, sensors=lambda m, s, state, info, key: (state.qpos,
                                                                          state.qvel))

    def log(m, s, state, info):
        return state.qpos, state.qvel, info.contact.force

    run = jax.jit(lambda s: integrate.rollout(model, scene, s, n, dt=dt,
                                              integrator=integrator,
                                              control_every=sub, log=log, **kw))
    _, _, health, (q, v, f) = run(st)
    if bool(health.diverged):
        raise RuntimeError(f"the synthetic {case} reference diverged")
    qpos = np.concatenate([q0[None], np.asarray(q)], 0)
    qvel = np.concatenate([v0[None], np.asarray(v)], 0)
    f = np.asarray(f)
    force = np.concatenate([f[:1], f], 0)
    ctrl = None
    if case == "humanoid":
        ctrl = np.asarray(_hold_commands(model, np.asarray(loaded.mjmodel.key_qpos[0]),
                                         qpos, qvel))
    return Reference(loaded, np.arange(n + 1) * SAMPLE_DT, qpos, qvel, ctrl, force,
                     f"synthetic:{case}" + (f":variant{variant}" if variant else ""))


# ------------------------------------------------------------------------------------------
# MJX references
# ------------------------------------------------------------------------------------------


def mjx_drop_reference(loaded: LoadedModel, duration: float = 1.0, drop_height: float = 0.05
                       ) -> Reference:
    """MJX's passive drop of ``loaded`` (its soft-constraint contact as the model sets it,
    its own integrator and timestep): from the first keyframe (else ``qpos0``) with every
    free body raised by ``drop_height`` (m), at rest, for ``duration`` s, sampled every
    step."""
    import mujoco
    mjx = baselines.import_mjx()

    mjm = loaded.mjmodel
    q0 = np.array(mjm.key_qpos[0] if mjm.nkey else mjm.qpos0, np.float64)
    for j in range(mjm.njnt):
        if mjm.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE:
            q0[mjm.jnt_qposadr[j] + 2] += drop_height
    v0 = np.zeros(mjm.nv)
    dt = float(mjm.opt.timestep)
    n = max(2, round(duration / dt))
    mx = mjx.put_model(mjm)
    dx = mjx.make_data(mx).replace(qpos=jnp.asarray(q0), qvel=jnp.asarray(v0))

    def body(d, _):
        d = mjx.step(mx, d)
        return d, (d.qpos, d.qvel)

    _, (q, v) = jax.jit(lambda d: jax.lax.scan(body, d, None, length=n))(dx)
    qpos = np.concatenate([q0[None], np.asarray(q, np.float64)], 0)
    qvel = np.concatenate([v0[None], np.asarray(v, np.float64)], 0)
    if not (np.all(np.isfinite(qpos)) and np.all(np.isfinite(qvel))):
        raise RuntimeError("MJX's reference drop diverged")
    return Reference(loaded, np.arange(n + 1) * dt, qpos, qvel, None, None,
                     f"mjx:{loaded.source}")


# ------------------------------------------------------------------------------------------
# the job: fit, statistics, outputs
# ------------------------------------------------------------------------------------------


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
        v = float(init[n]) if n in init else sim.parameter_value(model, scene, n)
        if not (np.isfinite(v) and v > 0):
            raise TuneInputError(f"parameter {n!r} starts at {v:g}: fitted parameters must "
                                 f"start > 0 (give --init {n}=VALUE)")
        out[n] = v
    return out


def _plot_fit(path, ref: Reference, runs: dict, setup: Setup):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = (int(setup.lin_q.size > 0) + int(setup.rot_q.size > 0)
            + int(setup.hinge_q.size > 0))
    fig, axs = plt.subplots(max(rows, 1), 1, figsize=(8, 2.6 * max(rows, 1)), sharex=True,
                            squeeze=False)
    axs = axs[:, 0]
    t = ref.time
    k = 0
    if setup.lin_q.size:
        z = setup.lin_q[0, 2]
        axs[k].plot(t, ref.qpos[:, z], "k", lw=1.6, label="reference")
        for (label, arr), style in zip(runs.items(), ("C3--", "C0")):
            axs[k].plot(t, arr["qpos"][:, z], style, lw=1.0, label=label)
        axs[k].set_ylabel("base height [m]")
        k += 1
    if setup.rot_q.size:
        i = setup.rot_q[0]
        for (label, arr), style in zip(runs.items(), ("C3--", "C0")):
            dq = spatial.quat_mul(spatial.quat_conj(jnp.asarray(ref.qpos[:, i])),
                                  jnp.asarray(arr["qpos"][:, i]))
            axs[k].plot(t, np.degrees(np.linalg.norm(np.asarray(
                jax.vmap(spatial.so3_log_quat)(dq)), axis=-1)), style, lw=1.0, label=label)
        axs[k].set_ylabel("orientation error [deg]")
        k += 1
    if setup.hinge_q.size:
        h = setup.hinge_q
        for (label, arr), style in zip(runs.items(), ("C3--", "C0")):
            axs[k].plot(t, np.degrees(np.sqrt(np.mean((arr["qpos"][:, h] - ref.qpos[:, h]) ** 2,
                                                      axis=1))), style, lw=1.0, label=label)
        axs[k].set_ylabel("joint RMS error [deg]")
    axs[0].legend(fontsize=8)
    axs[-1].set_xlabel("time [s]")
    axs[0].set_title(f"reference vs fit: {ref.source}")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return Path(path)


def _by_source(refs, values) -> dict:
    """{source: value} (a repeated source gets ``#2``, ``#3``... appended)."""
    out = {}
    for r, v in zip(refs, values):
        key, k = r.source, 2
        while key in out:
            key, k = f"{r.source}#{k}", k + 1
        out[key] = v
    return out


def heldout_report(heldout, names, settings: FitSettings, params: dict | None,
                   start: dict, final: dict) -> dict:
    """How well the start and the fitted values ``final`` replay motions the fit did not
    see (``heldout``: :class:`Reference` list): per file (by source) the whole-trajectory
    :func:`mismatch`, the windowed mismatch (:func:`window_mismatch`) and the windowed loss
    (the fit's own loss, mean r²/σ², on that file's windows), each before and after."""
    out = {k: [] for k in ("heldout_mismatch_initial", "heldout_mismatch_final",
                           "heldout_window_mismatch_initial", "heldout_window_mismatch_final",
                           "heldout_loss_initial", "heldout_loss_final")}
    x0 = np.log([start[n] for n in names])
    x1 = np.log([final[n] for n in names])
    for h in heldout:
        hs = setup_fit(h, names, settings, params)
        res = jax.jit(residual_fn(hs, h))
        free = contact_free_samples(hs, h)
        for tag, x, values in (("initial", x0, start), ("final", x1, final)):
            r = np.asarray(res(jnp.asarray(x)))
            out[f"heldout_mismatch_{tag}"].append(
                mismatch(hs, h, simulate_reference(hs, h, values)))
            out[f"heldout_window_mismatch_{tag}"].append(window_mismatch(hs, r, free))
            out[f"heldout_loss_{tag}"].append(float(np.mean(r * r)) / SIGMA ** 2)
    return {"heldout": [h.source for h in heldout],
            **{k: _by_source(heldout, v) for k, v in out.items()}}


def run_fit(refs, names, *, settings: FitSettings, out_dir, init: dict | None = None,
            params: dict | None = None, iterations: int = 30, lr: float | None = None,
            truth: dict | None = None, heldout=None,
            progress: bool = True, desc: str = "identifying",
            prepared: tuple[Setup, Problem] | None = None, optimizer: str = "lm",
            replay: Replay | None = None, half_step: LeastSquares | None = None) -> dict:
    """Fit ``names`` to ``refs`` (a :class:`Reference` or a list of them: same model and
    sample interval, all their windows in one residual) and write the job's outputs into
    ``out_dir``: ``summary.json``, ``params.json`` (the ``--params`` format: the given
    ``params`` with the fitted values), ``loss.png``, ``fit.png`` (reference, start and
    fit), ``trajectory.npz`` (our fitted trajectory), ``reference.npz`` (these two and
    the plot of the first reference) and ``checkpoint.npz`` (resumed by a rerun).
    ``truth`` (synthetic references) adds ``rel_error``; ``heldout`` (a
    :class:`Reference` or a list: motions the fit does not see) adds
    :func:`heldout_report`'s entries; ``replay`` (:func:`plan_replay`) adds ``replay``.
    With one reference ``reference``, ``mismatch_*`` and ``window_mismatch_*`` are its
    own; with several ``reference`` is the list of sources and each ``mismatch_*`` a
    {source: mismatch}. ``prepared``: the ``(setup, problem)`` of these ``refs``,
    ``names``, ``settings`` and ``params`` built earlier (fits from several starts then
    share their compiled programs; ``half_step``: their :func:`half_step_least_squares`).
    The intervals (:data:`UNCERTAINTY_KEYS`, ``determined`` and its rule) are
    :func:`uncertainty`'s at the fit's end, with the step bias of a refit at half the step
    (:func:`half_step_bias`; also ``half_step_values``, ``half_step_converged``); a
    ``replay`` with a warning (other settings than the recorded ones) makes nothing
    ``determined``. ``optimizer``: ``"lm"`` (Levenberg–Marquardt on the
    residual, ``lr`` its largest change of a log-parameter per step, default ``inf``:
    none) or ``"lbfgs"`` (``lr`` its largest line-search step, default 1),
    :mod:`jaxsim.tune`. Returns the summary."""
    from jaxsim import tune

    refs = _references(refs)
    ref = refs[0]
    heldout = [] if heldout is None else ([heldout] if isinstance(heldout, Reference)
                                          else list(heldout))
    out = Path(out_dir)
    if lr is None:
        lr = math.inf if optimizer == "lm" else 1.0
    init = dict(init or {})
    setup = prepared[0] if prepared else setup_fit(ref, names, settings, params)
    start = starting_values(setup, init)
    x0 = np.log([start[n] for n in setup.names])
    sources = [r.source for r in refs]
    definition = {"job": "impedance", "reference": ref.source if len(refs) == 1 else sources,
                  "fit": list(setup.names),
                  "start": start, "settings": dataclasses.asdict(settings),
                  "params": params or {}, "iterations": iterations, "optimizer": optimizer,
                  "lr": lr,
                  "samples": sum(len(r.time) for r in refs),
                  "qpos_sum": float(sum(np.sum(r.qpos) for r in refs))}
    problem = (dataclasses.replace(prepared[1], x0=np.asarray(x0, np.float64)) if prepared
               else make_problem(setup, refs, x0))
    history = tune.optimise(problem, optimizer=optimizer, iterations=iterations, lr=lr,
                            out_dir=out, definition=definition, progress=progress, desc=desc)
    final = problem.to_values(history.x)
    residual = problem.least_squares.residual
    free = contact_free_samples(setup, refs)
    bias = half_step_bias(setup, refs, history.x, half_step)
    stats = uncertainty(setup, refs, history.x, problem.least_squares.residual_and_jacobian,
                        converged=bool(history.converged), step_bias=bias["step_bias"],
                        replays_recorded=replay is None or replay.warning is None)
    runs = [{"start": simulate_reference(setup, r, start),
             "fit": simulate_reference(setup, r, final)} for r in refs]
    one = lambda v: v[0] if len(refs) == 1 else _by_source(refs, v)
    summary = {
        "job": "impedance", "reference": ref.source if len(refs) == 1 else sources,
        "fit": list(setup.names),
        "optimizer": optimizer, "gradient": "forward" if optimizer == "lm" else settings.gradient,
        "settings": {**dataclasses.asdict(settings), "dt": setup.dt,
                     "window_samples": setup.length},
        "loss_initial": float(history.losses[0]), "loss_final": float(history.losses[-1]),
        "params_initial": start, "params_final": final,
        "iterations": int(history.iterations), "converged": bool(history.converged),
        "wall_time_s": float(history.wall_time_s),
        **{k: stats[k] for k in UNCERTAINTY_KEYS},
        "half_step_values": bias["half_step_values"],
        "half_step_converged": bias["half_step_converged"],
        "determined": stats["determined"], "determined_rule": stats["determined_rule"],
        "correlation": {"names": list(setup.names), "matrix": stats["correlation"]},
        "residual_rms_m": stats["residual_rms_m"],
        "mismatch_initial": one([mismatch(setup, r, x["start"]) for r, x in zip(refs, runs)]),
        "mismatch_final": one([mismatch(setup, r, x["fit"]) for r, x in zip(refs, runs)]),
        "window_mismatch_initial": window_mismatch(setup, residual(x0), free),
        "window_mismatch_final": window_mismatch(setup, residual(history.x), free),
    }
    if replay is not None:
        summary["replay"] = replay.summary(setup)
    if truth is not None:
        summary["truth"] = {n: float(truth[n]) for n in setup.names}
        summary["rel_error"] = {n: float(final[n] / truth[n] - 1.0) for n in setup.names}
    if heldout:
        summary.update(heldout_report(heldout, setup.names, settings, params, start, final))
    fitted = {k: dict(v) for k, v in (params or {}).items()}
    for n, v in final.items():
        fitted.setdefault("contact" if n in sim.CONTACT_LAW_PARAMS else "model", {})[n] = v
    tune.write_json(out / "params.json", fitted)
    tune.plot_losses(out / "loss.png", {"training loss": (np.arange(len(history.losses)),
                                                          history.losses)},
                     f"identification of {', '.join(setup.names)}", "loss (mean r² / 1 mm²)")
    _plot_fit(out / "fit.png", ref, runs[0], setup)
    arrays = dict(runs[0]["fit"])
    arrays.pop("depth")
    runfile.write_run(out / "trajectory.npz", arrays)
    runfile.write_run(out / "reference.npz", ref.run_arrays())
    tune.write_json(out / "summary.json", summary)
    return summary


def run_synthetic(cases, starts, out_dir, *, settings: FitSettings, fit=None,
                  iterations: int = 30, lr: float | None = None,
                  duration: float | None = None,
                  progress: bool = True, optimizer: str = "lm") -> dict:
    """``jaxsim tune impedance --synthetic``: for every case (:data:`SYNTHETIC_CASES`) and
    start (a factor on every true value), fit the case's parameters (default: those of
    :data:`SYNTHETIC_TRUTH`; ``fit`` names a subset) to its reference and check the fit on
    the case's held-out motion (variant 1). One fit writes :func:`run_fit`'s outputs into
    ``out_dir``; several write them into ``out_dir/<case>-<start>x/`` and a summary of all
    into ``out_dir/summary.json`` (``max_abs_rel_error``, per fit ``rel_error``,
    the intervals and ``determined``, losses, iterations, times, held-out mismatch). ``duration``: the references'
    length (s; ``None``: each case's own, :func:`synthetic_reference`); ``optimizer`` as
    in :func:`run_fit`."""
    from jaxsim import tune

    jobs = [(c, s) for c in cases for s in starts]
    for case in cases:
        truth = SYNTHETIC_TRUTH[case]
        bad = [n for n in (fit or ()) if n not in truth]
        if bad:
            raise TuneInputError(f"--fit {bad[0]}: the synthetic {case} case fits "
                                 f"{', '.join(truth)}")
    fits, prepared = {}, {}
    for case, factor in jobs:
        truth = SYNTHETIC_TRUTH[case]
        names = tuple(fit) if fit else tuple(truth)
        label = f"{case}-{factor:g}x"
        sub = Path(out_dir) if len(jobs) == 1 else Path(out_dir) / label
        fixed = {n: v for n, v in {**truth, **SYNTHETIC_FIXED[case]}.items() if n not in names}
        if case not in prepared:  # one reference and one compiled problem per case
            ref = synthetic_reference(case, duration)
            setup = setup_fit(ref, names, settings, {"contact": fixed})
            prepared[case] = (ref, synthetic_reference(case, duration, variant=1),
                              (setup, make_problem(setup, ref, np.zeros(len(names)))),
                              half_step_least_squares(setup, ref))
        ref, held, setup_problem, half_step = prepared[case]
        s = run_fit(ref, names, settings=settings, out_dir=sub,
                    init={n: factor * truth[n] for n in names}, params={"contact": fixed},
                    iterations=iterations, lr=lr, truth=truth, heldout=held,
                    progress=progress, desc=label, prepared=setup_problem,
                    optimizer=optimizer, half_step=half_step)
        if len(jobs) == 1:
            return s
        fits[label] = {k: s[k] for k in ("rel_error", "params_initial", "params_final",
                                         "truth", *UNCERTAINTY_KEYS, "determined",
                                         "loss_initial", "loss_final", "iterations",
                                         "converged", "wall_time_s", "mismatch_final")}
        for k in ("heldout_mismatch_initial", "heldout_mismatch_final"):
            fits[label][k] = s[k][held.source]
    worst = max(abs(e) for f in fits.values() for e in f["rel_error"].values())
    summary = {"job": "impedance", "reference": "synthetic", "cases": list(cases),
               "starts": list(starts), "optimizer": optimizer, "max_abs_rel_error": worst,
               "settings": dataclasses.asdict(settings), "fits": fits}
    tune.write_json(Path(out_dir) / "summary.json", summary)
    return summary
