"""The optimisation loop shared by ``jaxsim tune impedance`` and ``jaxsim tune gains``.

A tuning job is a :class:`Problem`: named parameters, a starting point ``x0`` in
*optimisation coordinates* (the jobs use logarithms, so that every parameter stays
positive), a jitted ``value_and_grad(x) -> (loss, gradient)``, the map back to parameter
values and, for a least-squares loss, its residual and exact Jacobian
(:class:`LeastSquares`). :func:`optimise` runs one of three optimisers on it:

* ``"lm"`` (Levenberg–Marquardt, :func:`levenberg_marquardt_step`): for least-squares
  losses of a few parameters (identification). Each step solves the damped Gauss–Newton
  system with the exact Jacobian, so its length and direction follow the residual's
  curvature from the first iteration; it stops early once no step lowers the loss. Optax
  has no least-squares solver, so this one is ours (Nielsen's damping update, Marquardt's
  diagonal scaling).
* ``"lbfgs"`` (:func:`optax.lbfgs`, zoom line search): for smooth, deterministic losses
  that are not sums of squares. On the identification losses it needs a good first step:
  its first direction is the bare gradient, and where that is short (the slide case's
  0.3x start) the line search, capped at ``lr``, cannot meet its curvature condition and
  the curvature pairs it stores mislead the later steps;
* ``"adam"`` (:func:`optax.adam`): for losses averaged over sampled conditions (gain
  tuning), whose gradients are noisy, whose scale changes over the run and whose curvature
  a few dozen iterations cannot estimate. Its rate is constant or, with ``schedule=
  "cosine"``, decays from ``lr`` to ``lr`` · :data:`COSINE_FLOOR` over the iterations, and
  ``clip`` caps the gradient's global norm before Adam sees it (a chaotic walk's rare
  exploding gradient then cannot set Adam's second moment for many iterations).

A **stochastic** problem (``Problem.stochastic``) takes the iteration number with the
point, ``value_and_grad(x, k)``, so that iteration ``k`` sees its own minibatch (a pure
function of ``k``: a resumed run sees the same ones). A :class:`Validation` evaluates
another loss every few iterations; the run stops once ``patience`` validations in a row
have not improved on the best, and :attr:`History.best` is the iterate of the lowest
validation loss.

After every iteration the loop writes ``checkpoint.npz`` in the output directory
atomically (parameters, optimiser state, the loss and gradient-norm history and the job's
definition). Rerunning the same command resumes from it and, since each iteration is a
deterministic function of the checkpoint, ends with the same result as an uninterrupted
run; a checkpoint written by a different definition is refused (:class:`TuneInputError`).
A non-finite loss or gradient stops the loop with :class:`TuneDiverged` naming the
iteration and the parameter; the last good checkpoint stays and no non-finite parameter
is ever written.
"""

from __future__ import annotations

import dataclasses
import json
import math
import time as _time
import weakref
import zipfile
import zlib
from collections.abc import Callable
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import optax
from jaxsim import runfile
from jaxsim.errors import InputError

OPTIMIZERS = ("lm", "lbfgs", "adam")
CHECKPOINT = "checkpoint.npz"


class TuneInputError(InputError):
    """Bad input to a tuning job (one line naming the problem; exit status 2)."""


class TuneDiverged(RuntimeError):
    """A non-finite loss or gradient (the message names the iteration and parameter)."""


@dataclasses.dataclass(frozen=True)
class LeastSquares:
    """A loss that is a scaled mean of squared residuals, ``loss(x) = scale · mean_i
    r_i(x)²``.

    Attributes:
      residual: ``x (n,) -> r (m,)``, jitted (the Levenberg–Marquardt trial steps).
      residual_and_jacobian: ``x (n,) -> (r (m,), J (m, n))``, jitted, ``J = ∂r/∂x``
        exact.
      scale: the factor on the mean square (1 / residual unit²).
    """

    residual: Callable
    residual_and_jacobian: Callable
    scale: float


@dataclasses.dataclass(frozen=True)
class Problem:
    """A tuning job's parameters and loss.

    Attributes:
      names: parameter names, one per entry of ``x0``.
      x0: (n,) starting point in optimisation coordinates.
      value_and_grad: ``x (n,) -> (loss (), gradient (n,))``, jitted; ``loss`` is the
        job's objective (dimensionless).
      value: ``x -> loss`` (the L-BFGS line search evaluates it; same function as the
        first output of ``value_and_grad``), traceable.
      to_values: ``x (n,) numpy -> {name: value}`` in the parameters' own units.
      least_squares: the loss as residuals (:class:`LeastSquares`; needed by ``"lm"``),
        or ``None``.
    """

    names: tuple[str, ...]
    x0: np.ndarray
    value_and_grad: Callable
    value: Callable
    to_values: Callable
    least_squares: LeastSquares | None = None
    stochastic: bool = False
    """``value_and_grad`` takes ``(x, k)``: iteration ``k``'s loss (its minibatch)."""


@dataclasses.dataclass(frozen=True)
class Validation:
    """A loss watched during the run (not optimised): ``loss(x (n,)) -> float`` evaluated
    at the start, every ``every`` iterations and at the final point; the run stops after
    ``patience`` evaluations in a row above the best one (``0``: never early)."""

    loss: Callable
    every: int
    patience: int = 0


@dataclasses.dataclass
class History:
    """What :func:`optimise` returns.

    Attributes:
      x: (n,) the final point (optimisation coordinates).
      losses: (k + 1,) loss at the start of each iteration and at the final point.
      grad_norms: (k + 1,) gradient norm at the same points.
      xs: (k + 1, n) the points.
      iterations: k, the iterations run.
      wall_time_s: seconds spent in iterations (this process and the resumed ones).
      resumed_from: the iteration a checkpoint resumed from (0 for a fresh start).
      converged: ``"lm"`` stopped before ``iterations`` because no step lowered the loss
        further (:func:`levenberg_marquardt_step`), or the validation loss stopped
        improving (:class:`Validation`'s patience).
      val_iterations, val_losses: (v,) the iterations at which the validation loss was
        evaluated and its values (empty without a :class:`Validation`).
    """

    x: np.ndarray
    losses: np.ndarray
    grad_norms: np.ndarray
    xs: np.ndarray
    iterations: int
    wall_time_s: float
    resumed_from: int = 0
    converged: bool = False
    val_iterations: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(0, int))
    val_losses: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(0))

    @property
    def best(self) -> int:
        """The iteration of the lowest validation loss, or without validation that of
        the lowest loss."""
        if len(self.val_losses):
            return int(self.val_iterations[int(np.argmin(self.val_losses))])
        return int(np.argmin(self.losses))


LM_INITIAL_DAMPING = 1e-3
"""Levenberg–Marquardt's starting damping λ, relative to diag(JᵀJ)."""
LM_MAX_DAMPING = 1e16
"""Damping at which Levenberg–Marquardt gives up: no step of any length lowers the loss."""
LM_STEP_TOL = 1e-10
"""An accepted step that changes no coordinate by more than this ends the run (converged)."""


def levenberg_marquardt_step(residual: Callable, x, r, J, damping: float, factor: float,
                             max_step: float = np.inf):
    """One Levenberg–Marquardt iteration on ``0.5 ‖r(x)‖²``.

    Solves ``(JᵀJ + λ D) δ = −Jᵀr`` (``D = diag(JᵀJ)``, floored so that a parameter the
    residual does not see cannot make the system singular), shortens δ to ``max_step`` in
    its largest coordinate, evaluates ``r(x + δ)`` and accepts the step when the loss
    falls; the gain ratio ρ of actual to predicted (Gauss–Newton model) decrease then
    sets ``λ ← λ max(1/3, 1 − (2ρ − 1)³)`` (Nielsen). A rejected step (a rise, or a
    non-finite residual) multiplies λ by ``factor`` and doubles ``factor`` and is tried
    again, until a step is accepted or λ exceeds :data:`LM_MAX_DAMPING`.

    Args:
      residual: ``x (n,) -> r (m,)``.
      x: (n,) current point; ``r`` (m,) and ``J`` (m, n) the residual and Jacobian there.
      damping, factor: λ and its growth factor from the previous iteration (start:
        :data:`LM_INITIAL_DAMPING`, 2).
      max_step: the largest change of any coordinate in one step (``inf``: no limit).

    Returns:
      ``(x_new, damping, factor, converged)``: ``converged`` when no step lowered the loss
      (``x_new = x``) or the accepted step is below :data:`LM_STEP_TOL`.
    """
    x, r, J = (np.asarray(a, np.float64) for a in (x, r, J))
    A, g = J.T @ J, J.T @ r
    d = np.diag(A)
    d = np.maximum(d, 1e-12 * max(float(np.max(d, initial=0.0)), 1e-300))
    cost = 0.5 * float(r @ r)
    while damping <= LM_MAX_DAMPING:
        step = np.linalg.solve(A + damping * np.diag(d), -g)
        step *= min(1.0, max_step / max(float(np.max(np.abs(step))), 1e-300))
        predicted = -float(step @ g) - 0.5 * float(step @ A @ step)
        r_new = np.asarray(residual(jnp.asarray(x + step)), np.float64)
        actual = cost - 0.5 * float(r_new @ r_new) if np.all(np.isfinite(r_new)) else -np.inf
        if actual > 0.0 and predicted > 0.0:
            rho = actual / predicted
            damping *= max(1.0 / 3.0, 1.0 - (2.0 * rho - 1.0) ** 3)
            return x + step, damping, 2.0, bool(np.max(np.abs(step)) < LM_STEP_TOL)
        damping *= factor
        factor *= 2.0
    return x, damping, factor, True


SCHEDULES = ("constant", "cosine")
COSINE_FLOOR = 0.1
"""The cosine schedule's last rate, relative to ``lr``."""


def make_optimizer(name: str, lr: float, *, schedule: str = "constant",
                   iterations: int = 1, clip: float = math.inf
                   ) -> optax.GradientTransformationExtraArgs:
    """The optax optimiser ``name`` (``"lbfgs"`` or ``"adam"``) with step ``lr``: Adam's
    learning rate, or L-BFGS's largest line-search step (its first trial step is 1 in the
    scaled quasi-Newton direction). Adam only: ``schedule`` (:data:`SCHEDULES`; ``"cosine"``
    decays the rate to ``lr · COSINE_FLOOR`` over ``iterations``) and ``clip``, the largest
    global norm of the gradient it is given (``inf``: none). ``"lm"`` is not an optax
    optimiser (:func:`levenberg_marquardt_step`)."""
    if schedule not in SCHEDULES:
        raise TuneInputError(f"unknown schedule {schedule!r}: use one of {', '.join(SCHEDULES)}")
    if name == "adam":
        rate = (optax.cosine_decay_schedule(lr, max(int(iterations), 1), COSINE_FLOOR)
                if schedule == "cosine" else lr)
        adam = optax.adam(rate)
        return adam if math.isinf(clip) else optax.chain(optax.clip_by_global_norm(clip), adam)
    if name == "lbfgs":
        return optax.lbfgs(linesearch=optax.scale_by_zoom_linesearch(
            max_linesearch_steps=20, max_learning_rate=lr))
    raise TuneInputError(f"unknown optimizer {name!r}: use one of {', '.join(OPTIMIZERS)}")


def _atomic_savez(path: Path, **arrays) -> None:
    runfile.atomic_write(path, lambda tmp: np.savez(tmp, **arrays))


def write_json(path, data) -> Path:
    """Write ``data`` as indented JSON to ``path`` atomically; returns the path."""
    return runfile.atomic_write(
        path, lambda tmp: Path(tmp).write_text(json.dumps(data, indent=2) + "\n"))


def _canonical(definition: dict) -> str:
    return json.dumps(definition, sort_keys=True, default=str)


def load_checkpoint(out_dir, definition: dict) -> dict | None:
    """The checkpoint in ``out_dir`` as a dict of arrays, or ``None`` if there is none.
    Raises :class:`TuneInputError` when it was written by a different ``definition``."""
    path = Path(out_dir) / CHECKPOINT
    if not path.is_file():
        return None
    try:
        with np.load(path, allow_pickle=False) as f:
            data = {k: f[k] for k in f.files}
    except (OSError, ValueError, EOFError, zipfile.BadZipFile, zlib.error) as e:
        raise TuneInputError(f"{path}: the checkpoint is damaged or truncated "
                             f"({type(e).__name__}); delete it to start again") from None
    if "definition" not in data:
        raise TuneInputError(f"{path}: not a jaxsim tuning checkpoint (no 'definition'); "
                             f"delete it to start again")
    if str(data["definition"]) != _canonical(definition):
        raise TuneInputError(
            f"{path} belongs to a different tuning run; use another --out directory "
            f"(or delete it) to start a new one")
    return data


_UPDATES: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _strong(tree):
    """``tree`` with every leaf a committed, strongly typed array (as a checkpoint reads
    back), so the update compiles once for a fresh start, its later iterations and a
    resume alike."""
    return jax.tree_util.tree_map(lambda a: jnp.asarray(np.asarray(a)), tree)


def _compiled_update(optimizer: str, lr: float, value: Callable, **options):
    """``(opt, update)``: the optimiser and its jitted step ``(x, state, loss, grad) ->
    (x, state)`` for the loss ``value``, built once per (loss, optimiser, rate, options of
    :func:`make_optimizer`) so that a resumed or repeated run reuses the compilation
    (L-BFGS's line search evaluates the loss inside the step, so the step's program
    contains the rollout)."""
    per_loss = _UPDATES.setdefault(value, {})
    key = (optimizer, float(lr), tuple(sorted(options.items())))
    if key not in per_loss:
        opt = make_optimizer(optimizer, lr, **options)
        value_ref = weakref.ref(value)  # the cache must not keep the loss alive

        @jax.jit
        def update(z, st, loss, grad):
            if optimizer == "lbfgs":
                upd, st = opt.update(grad, st, z, value=loss, grad=grad,
                                     value_fn=value_ref())
            else:
                upd, st = opt.update(grad, st, z)
            return optax.apply_updates(z, upd), st

        per_loss[key] = (opt, update)
    return per_loss[key]


def optimise(problem: Problem, *, optimizer: str, iterations: int, lr: float, out_dir,
             definition: dict, progress: bool = True, desc: str = "tuning",
             schedule: str = "constant", clip: float = math.inf,
             validation: Validation | None = None) -> History:
    """Run up to ``iterations`` steps of ``optimizer`` (:data:`OPTIMIZERS`) on ``problem``,
    checkpointing into ``out_dir`` after each one and resuming from a checkpoint of the
    same ``definition`` (a JSON-able dict of everything that defines the job). ``lr``:
    Adam's rate, L-BFGS's largest line-search step, or Levenberg–Marquardt's largest change
    of a coordinate per step (``inf``: none; its damping sets the step). ``schedule``,
    ``clip``: Adam's rate schedule and gradient clipping (:func:`make_optimizer`).
    ``validation``: a watched loss, early stopping and the best iterate (:class:`Validation`).
    See the module docstring.

    Raises :class:`TuneInputError` for an unknown optimiser or ``"lm"`` on a problem
    without residuals, and :class:`TuneDiverged` on a non-finite loss or gradient (the
    checkpoint of the last good iteration stays in ``out_dir``)."""
    ls = problem.least_squares
    if optimizer == "lm":
        if ls is None:
            raise TuneInputError("the Levenberg-Marquardt optimizer needs a least-squares "
                                 "loss; use lbfgs or adam")
        state = (np.asarray(LM_INITIAL_DAMPING), np.asarray(2.0))
    else:
        options = ({"schedule": schedule, "iterations": iterations, "clip": clip}
                   if optimizer == "adam" else {})
        opt, update = _compiled_update(optimizer, lr, problem.value, **options)
        state = _strong(opt.init(jnp.asarray(problem.x0)))
    x = jnp.asarray(problem.x0)
    treedef = jax.tree_util.tree_structure(state)
    losses, gnorms, xs, wall, start, converged = [], [], [], 0.0, 0, False
    val_its, val_losses = [], []
    ck = load_checkpoint(out_dir, definition)
    if ck is not None:
        start = int(ck["iteration"])
        x = jnp.asarray(ck["x"], x.dtype)
        leaves = [(np.asarray if optimizer == "lm" else jnp.asarray)(ck[f"opt_{i}"])
                  for i in range(treedef.num_leaves)]
        state = jax.tree_util.tree_unflatten(treedef, leaves)
        losses, gnorms = list(ck["losses"]), list(ck["grad_norms"])
        xs, wall = list(ck["xs"]), float(ck["wall_time_s"])
        converged = bool(ck["converged"])
        val_its = list(ck.get("val_iterations", []))
        val_losses = list(ck.get("val_losses", []))

    def evaluate(z, k):
        """Loss, gradient and (for ``"lm"``) the residual and Jacobian at ``z``."""
        aux = None
        if optimizer == "lm":
            r, J = (np.asarray(a, np.float64) for a in ls.residual_and_jacobian(z))
            value = ls.scale * float(np.mean(r * r))
            grad = 2.0 * ls.scale * (J.T @ r) / r.shape[0]
            aux = (r, J)
        else:
            value, grad = (problem.value_and_grad(z, k) if problem.stochastic
                           else problem.value_and_grad(z))
            value, grad = float(value), np.asarray(grad, np.float64)
        if not np.isfinite(value):
            raise TuneDiverged(f"non-finite loss at iteration {k}; the last good "
                               f"parameters are in {Path(out_dir) / CHECKPOINT}")
        bad = np.flatnonzero(~np.isfinite(grad))
        if len(bad):
            raise TuneDiverged(f"non-finite gradient at iteration {k} for parameter "
                               f"{problem.names[bad[0]]!r}; the last good parameters are "
                               f"in {Path(out_dir) / CHECKPOINT}")
        return value, grad, aux

    def step(z, st, value, grad, aux):
        if optimizer == "lm":
            z_new, damping, factor, done = levenberg_marquardt_step(
                ls.residual, z, *aux, float(st[0]), float(st[1]), lr)
            return jnp.asarray(z_new, z.dtype), (np.asarray(damping), np.asarray(factor)), done
        z_new, st_new = update(z, st, jnp.asarray(value, z.dtype), jnp.asarray(grad, z.dtype))
        return z_new, st_new, False

    def save(k):
        _atomic_savez(Path(out_dir) / CHECKPOINT, iteration=np.asarray(k), x=np.asarray(x),
                      losses=np.asarray(losses), grad_norms=np.asarray(gnorms),
                      xs=np.asarray(xs).reshape(len(xs), -1), wall_time_s=np.asarray(wall),
                      converged=np.asarray(converged),
                      val_iterations=np.asarray(val_its, int),
                      val_losses=np.asarray(val_losses, np.float64),
                      definition=np.asarray(_canonical(definition)),
                      **{f"opt_{i}": np.asarray(leaf)
                         for i, leaf in enumerate(jax.tree_util.tree_leaves(state))})

    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=iterations, initial=start, desc=desc, unit="it")
    def validate(z, k):
        """The validation loss at iteration ``k`` (once per iteration); whether the run
        has now had ``patience`` validations in a row above the best."""
        if validation is None or (val_its and val_its[-1] == k):
            return False
        if k % validation.every:
            return False
        value = float(validation.loss(z))
        if not np.isfinite(value):
            raise TuneDiverged(f"non-finite validation loss at iteration {k}")
        val_its.append(k)
        val_losses.append(value)
        best = int(np.argmin(val_losses))
        return bool(validation.patience) and len(val_losses) - 1 - best >= validation.patience

    t_last = _time.perf_counter()
    done = start
    try:
        for k in range(start, iterations):
            if converged:
                break
            t0 = _time.perf_counter()
            if validate(x, k):
                converged = True
                wall += _time.perf_counter() - t0
                save(k)
                break
            value, grad, aux = evaluate(x, k)
            if len(losses) == k:  # not yet recorded by a resumed run
                losses.append(value)
                gnorms.append(float(np.linalg.norm(grad)))
                xs.append(np.asarray(x, np.float64))
            x_new, state_new, converged = step(x, state, value, grad, aux)
            x_np = np.asarray(x_new)
            if not np.all(np.isfinite(x_np)):
                i = int(np.flatnonzero(~np.isfinite(x_np))[0])
                raise TuneDiverged(f"the update at iteration {k} made parameter "
                                   f"{problem.names[i]!r} non-finite")
            x, state, done = x_new, state_new, k + 1
            wall += _time.perf_counter() - t0
            save(k + 1)
            if bar is not None:
                now = _time.perf_counter()
                bar.set_postfix(loss=f"{value:.4g}", grad=f"{gnorms[k]:.3g}",
                                its=f"{1.0 / max(now - t_last, 1e-9):.2f}")
                t_last = now
                bar.update(1)
        if len(losses) == done:  # the final point's loss
            t0 = _time.perf_counter()
            value, grad, _ = evaluate(x, done)
            losses.append(value)
            gnorms.append(float(np.linalg.norm(grad)))
            xs.append(np.asarray(x, np.float64))
            if validation is not None and not (val_its and val_its[-1] == done):
                val_its.append(done)
                val_losses.append(float(validation.loss(x)))
            wall += _time.perf_counter() - t0
            save(done)
    finally:
        if bar is not None:
            bar.close()
    return History(np.asarray(x, np.float64), np.asarray(losses), np.asarray(gnorms),
                   np.asarray(xs).reshape(len(xs), -1), done, wall, start, converged,
                   np.asarray(val_its, int), np.asarray(val_losses, np.float64))


def plot_losses(path, curves: dict, title: str, ylabel: str = "loss") -> Path:
    """A loss-curve PNG: ``curves`` = {label: (iterations (k,), values (k,))}, log scale."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    for label, (it, val) in curves.items():
        ax.semilogy(it, val, marker="o", ms=3, label=label)
    ax.set_xlabel("iteration")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
