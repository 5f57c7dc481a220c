"""The fit's residual: multiple shooting over a recorded motion, its exact Jacobian, and
the least-squares problem the optimiser runs.

The fit (:func:`make_problem`, run by :func:`jaxsim.tune.optimise`) minimises

    loss(x) = mean_i r_i(x)² / σ²,   σ = 1 mm,   parameters θ = exp(x) (positive)

with the residual ``r`` of **multiple shooting**: the recording is cut into windows of
``window`` seconds; each window is simulated from the recording's own state at its start
(fresh contact anchors) with the window's recorded commands, and compared with the
recording's samples in it: base/free-body positions (m), orientations (rotation vector,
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
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np

from jaxsim import integrate, spatial
from jaxsim import params as params_lib
from jaxsim.identify.setup import Setup, recording_list
from jaxsim.tune import LeastSquares, Problem

SIGMA = 1e-3
"""Residual scale of the loss (m): the loss is the mean squared residual in units of σ²."""
ANGLE_LENGTH = 0.1
"""Lever arm (m per rad) turning orientation and joint-angle errors into lengths."""
FORCE_LENGTH = 0.01
"""Length (m) of a contact-force error equal to the model's weight."""


def replay_controller(params, ref, sensed, k):
    """The controller of a replay (:func:`jaxsim.integrate.rollout`'s controller
    signature): the recorded commands ``params`` (n, nu) played open loop, row ``k`` in
    control period ``k`` (its state), whatever is sensed."""
    return params[k], k + 1


@dataclasses.dataclass(frozen=True)
class _Layout:
    """What a residual program is specialised on (hashable, a static ``jit`` argument):
    the fitted names, the integrator, physics step ``dt`` (s), steps per sample, samples
    per window, and the compared qpos indices (:class:`Setup`'s ``lin_q``, ``rot_q``,
    ``hinge_q`` as tuples). The model, scene, weight and window data are the programs'
    arguments, so fits of one layout share their compiled programs."""

    names: tuple[str, ...]
    integrator: str
    dt: float
    substeps: int
    length: int
    lin_q: tuple
    rot_q: tuple
    hinge_q: tuple


def _layout(setup: Setup) -> _Layout:
    """The :class:`_Layout` of ``setup``."""
    return _Layout(tuple(setup.names), setup.settings.integrator, float(setup.dt),
                   int(setup.substeps), int(setup.length),
                   tuple(map(tuple, setup.lin_q.tolist())),
                   tuple(map(tuple, setup.rot_q.tolist())), tuple(setup.hinge_q.tolist()))


def _window_rollout(layout: _Layout, model, scene, qpos0, qvel0, ctrl):
    """Positions (W, nq) and total contact force (W, 3) N at the ``layout.length``
    samples after a start state, the recorded commands ``ctrl`` (W, nu) held per sample
    (``None``: none)."""
    st = integrate.initial_state(model, scene, qpos0, qvel0)

    def log(m, s, state, info):
        if info.contact is None:
            return state.qpos, jnp.zeros(3, state.qpos.dtype)
        return state.qpos, jnp.sum(info.contact.force, axis=0)

    kw = {}
    if ctrl is not None:
        kw = dict(controller=replay_controller, controller_params=ctrl,
                  controller_state=jnp.zeros((), jnp.int32))
    _, _, _, (q, f) = integrate.rollout(model, scene, st, layout.length, dt=layout.dt,
                                        integrator=layout.integrator,
                                        control_every=layout.substeps, log=log, **kw)
    return q, f


def _pose_residual(layout: _Layout, q, q_rec):
    """Residual (…, n_res) m of positions ``q`` against ``q_rec`` (…, nq)."""
    lin_q = np.asarray(layout.lin_q, int).reshape(-1, 3)
    hinge_q = np.asarray(layout.hinge_q, int)
    parts = []
    if lin_q.size:
        parts.append((q[..., lin_q] - q_rec[..., lin_q]).reshape(*q.shape[:-1], -1))
    for idx in layout.rot_q:
        idx = np.asarray(idx, int)
        dq = spatial.quat_mul(spatial.quat_conj(q_rec[..., idx]), q[..., idx])
        parts.append(ANGLE_LENGTH * spatial.so3_log_quat(dq))
    if hinge_q.size:
        parts.append(ANGLE_LENGTH * (q[..., hinge_q] - q_rec[..., hinge_q]))
    return jnp.concatenate(parts, axis=-1)


def _windows(setup: Setup, recs):
    """Start states, commands and compared samples of the windows of every recording
    (numpy, windows stacked along the first axis)."""
    W = setup.length
    parts = []
    for rec in recording_list(recs):
        s = np.arange(0, len(rec.time) - W, W)
        idx = s[:, None] + np.arange(1, W + 1)[None, :]
        ctrl = None if rec.ctrl is None else rec.ctrl[s[:, None] + np.arange(W)[None, :]]
        force = None
        if rec.contact_force is not None and setup.settings.use_force:
            force = rec.contact_force.sum(axis=1)[idx]
        parts.append((rec.qpos[s], rec.qvel[s], ctrl, rec.qpos[idx], force))
    return tuple(None if parts[0][i] is None else np.concatenate([p[i] for p in parts])
                 for i in range(5))


def window_data(setup: Setup, recs) -> tuple:
    """The windows of ``recs`` (a :class:`Recording` or a list of them) as the arrays the
    residual compares, stacked along the first axis (one row per window): start ``qpos``
    (n, nq) and ``qvel`` (n, nv), commands (n, W, nu) or ``None``, compared ``qpos``
    (n, W, nq) and total contact force (n, W, 3) N or ``None``. Indexing every array with
    the same window indices gives another valid window set (:func:`window_residual`)."""
    return tuple(None if a is None else jnp.asarray(a) for a in _windows(setup, recs))


def _residual(layout: _Layout, model, scene, weight, x, data):
    """The multiple-shooting residual (m,) m (module docstring) at log-parameters ``x``
    (p,) over the windows ``data`` (:func:`window_data`), the parameters applied to
    ``model`` and ``scene``; ``weight`` (N) scales the contact-force block."""
    q0, v0, ctrl, q_rec, f_rec = data
    values = dict(zip(layout.names, jnp.exp(x)))
    model, scene = params_lib.apply(model, scene, values)
    run = lambda q, v, u: _window_rollout(layout, model, scene, q, v, u)
    if ctrl is None:
        q, f = jax.vmap(lambda q, v: run(q, v, None))(q0, v0)
    else:
        q, f = jax.vmap(run)(q0, v0, ctrl)
    r = [_pose_residual(layout, q, q_rec).reshape(-1)]
    if f_rec is not None:
        r.append((FORCE_LENGTH / weight) * (f - f_rec).reshape(-1))
    return jnp.concatenate(r)


@functools.partial(jax.jit, static_argnums=0)
def _residual_program(layout: _Layout, model, scene, weight, x, data):
    """:func:`_residual`, one compiled program per layout and shape."""
    return _residual(layout, model, scene, weight, x, data)


@functools.partial(jax.jit, static_argnums=0)
def _residual_and_jacobian_program(layout: _Layout, model, scene, weight, x, data):
    """``(r (m,), J (m, p))`` of :func:`_residual` (:func:`residual_and_jacobian_fn`), one
    compiled program per layout and shape."""
    residual = lambda y: _residual(layout, model, scene, weight, y, data)
    return residual_and_jacobian_fn(residual)(x)


def _loss(layout: _Layout, gradient: str, model, scene, weight, x, data):
    """The fit's loss ``mean(r²) / σ²`` (module docstring) of :func:`_residual`; its
    gradient by forward mode (``gradient="forward"``: ``2 Jᵀ r / (m σ²)`` from
    :func:`residual_and_jacobian_fn`) or by reverse mode through the rollouts."""
    scale = 1.0 / SIGMA ** 2
    residual = lambda y: _residual(layout, model, scene, weight, y, data)
    loss_of = lambda r: scale * jnp.mean(r * r)
    if gradient != "forward":
        return loss_of(residual(x))

    @jax.custom_vjp
    def loss(y):
        return loss_of(residual(y))

    def fwd(y):
        r, J = residual_and_jacobian_fn(residual)(y)
        return loss_of(r), 2.0 * scale * (J.T @ r) / r.shape[0]

    loss.defvjp(fwd, lambda g, ct: (ct * g,))
    return loss(x)


@functools.partial(jax.jit, static_argnums=(0, 1))
def _value_and_grad_program(layout: _Layout, gradient: str, model, scene, weight, x, data):
    """``(loss, ∂loss/∂x)`` of :func:`_loss`, one compiled program per layout, gradient
    mode and shape."""
    return jax.value_and_grad(
        lambda y: _loss(layout, gradient, model, scene, weight, y, data))(x)


def window_residual(setup: Setup):
    """``(x (p,), data) -> r (m,)``: the multiple-shooting residual (module docstring), in
    m, at log-parameters ``x`` over the windows ``data`` (:func:`window_data`), one
    ``vmap`` over them; jitted and differentiation-ready. The model, scene and ``data``
    are the program's arguments, so one compiled program serves every window set of the
    same shape (a noisy copy, a bootstrap resample) and every setup of the same model
    structure, fitted names, integrator, step and window."""
    layout = _layout(setup)
    return lambda x, data: _residual_program(layout, setup.model, setup.scene, setup.weight,
                                             x, data)


def residual_fn(setup: Setup, recs):
    """``x (p,) -> r (m,)``: :func:`window_residual` over the windows of ``recs`` (a
    :class:`Recording` or a list of them); jitted and differentiation-ready."""
    data = window_data(setup, recs)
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
    ``data`` (:func:`window_data` of any recording of ``setup``'s model, sample interval
    and window count), compiled once for every window set of the same shape (noisy copies
    of a recording, bootstrap resamples) and every setup of the same model structure,
    fitted names, integrator, step and window."""
    layout = _layout(setup)
    args = (setup.model, setup.scene, setup.weight)
    return lambda data: LeastSquares(
        lambda x: _residual_program(layout, *args, x, data),
        lambda x: _residual_and_jacobian_program(layout, *args, x, data), 1.0 / SIGMA ** 2)


def make_problem(setup: Setup, recs, x0) -> Problem:
    """The :class:`jaxsim.tune.Problem` of fitting ``recs`` (one :class:`Recording` or a
    list) from log-parameters ``x0``, with its residual and exact Jacobian
    (:class:`jaxsim.tune.LeastSquares`) for Levenberg–Marquardt and the gradient of
    ``settings.gradient`` for L-BFGS. Its programs take the model, scene and window data
    as arguments, so problems of the same model structure, fitted names, integrator, step
    and window shape share them."""
    data = window_data(setup, recs)
    layout, gradient = _layout(setup), setup.settings.gradient
    args = (setup.model, setup.scene, setup.weight)
    return Problem(setup.names, np.asarray(x0, np.float64),
                   lambda x: _value_and_grad_program(layout, gradient, *args, x, data),
                   lambda x: _loss(layout, gradient, *args, x, data),
                   lambda x: dict(zip(setup.names, np.exp(np.asarray(x, np.float64)).tolist())),
                   window_least_squares(setup)(data))


def residual_windows(setup: Setup, n_windows: int, with_force: bool) -> np.ndarray:
    """(m,) int: the window (row of :func:`window_data`) of every entry of
    :func:`window_residual`'s residual over ``n_windows`` windows: the pose block, then
    the contact-force block when ``with_force``."""
    width = 3 * setup.lin_q.shape[0] + 3 * setup.rot_q.shape[0] + setup.hinge_q.size
    rows = [np.repeat(np.arange(n_windows), setup.length * width)]
    if with_force:
        rows.append(np.repeat(np.arange(n_windows), setup.length * 3))
    return np.concatenate(rows)

