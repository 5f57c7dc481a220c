"""``jaxsim tune gains``: tunings of the walking gains judged on conditions they never saw.

The job (:func:`run_job`) tunes the gains of :mod:`jaxsim.control.gain_tuning`'s task
(the walk, the perturbed conditions and the loss are that module's) with condition sets
drawn from separate seed streams (:func:`set_seed`):

* a **calibration** set: the default gains' mean loss terms over it are the loss scales
  of the whole job (so that the default gains score the weights' sum plus their fall
  penalty on any large set), fixed before any tuning and reported in the summary;
* a **validation** set, watched every ``validate_every`` iterations: each tuning keeps the
  iterate of the lowest validation loss and stops after ``patience`` validations in a row
  without improvement;
* a **held-out** set, common to the tunings, evaluated only at the default gains and at
  each tuning's chosen gains: never trained on and never used to choose anything;
* per tuning, a **training pool**, from which every iteration draws a fresh minibatch of
  ``minibatch`` conditions (the same shape every iteration: one compiled gradient
  program). The gradient of a few conditions is noisy (the per-condition spread of the
  ``com_kp`` gradient is about twice its mean), so Adam's rate decays (cosine) and the
  gradient's global norm is clipped (:func:`jaxsim.tune.optimise`).

The training objective of a minibatch is the mean of its worst ``tail`` fraction of
condition losses (:func:`jaxsim.control.gain_tuning.tail_mean`, a CVaR; ``tail = 1``, the
default: the plain mean), which weights the conditions the current gains walk worst on.
Validation (the choice of iterate and early stopping) uses the plain mean, the statistic
the held-out report gives.

``seeds`` independent tunings differ by their pools and minibatch order (the same start,
the default gains). The summary reports every tuning's held-out loss change and fall rate
and their mean ± sd; DESIGN's keys (``loss_initial`` … ``fall_rate_final``) are those of
the tuning with the lowest validation loss (the one whose gains go to ``params.json``);
``loss_initial`` / ``loss_final`` are its training loss over its whole pool at the default
and at the chosen gains. Each tuning checkpoints into ``DIR/seed-I/``; rerunning the same
command resumes them.
"""

from __future__ import annotations

import dataclasses
import math
import time as _time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from jaxsim.control import closed_loop
from jaxsim.control import gain_tuning as G
from jaxsim.control.robot_scene import make_setup
from jaxsim.control.run import walk_gains
from jaxsim.errors import InputError
from jaxsim.tune import TuneInputError

SET_ROLES = ("calibration", "heldout", "validation", "train", "minibatch")
"""The seed streams of :func:`set_seed`, one per use of conditions."""


@dataclasses.dataclass(frozen=True)
class JobOptions:
    """What defines a tuning job besides the model, gains and parameter file.

    Attributes:
      calibration, validation, heldout: conditions in those sets (module docstring).
      train: training conditions per tuning (the pool its minibatches are drawn from);
        minibatch: conditions per iteration (also
        the batch of every forward evaluation, so one compiled program serves them).
      horizon_steps: walking steps per rollout; window: truncation window (s, ``inf``).
      iterations: the most Adam iterations per tuning; lr: Adam's first rate (log-gains),
        decaying to ``lr · jaxsim.tune.COSINE_FLOOR``; clip: the largest global gradient
        norm Adam is given.
      validate_every: iterations between validations; patience: validations in a row
        without improvement that stop a tuning (0: never early).
      tail: the fraction of each minibatch's worst conditions whose mean loss is
        trained (1: the mean of all).
      seed: the job's seed (every set derives its own from it); seeds: tunings.
    """

    calibration: int = 32
    validation: int = 8
    heldout: int = 16
    train: int = 32
    minibatch: int = 4
    horizon_steps: int = 2
    window: float = math.inf
    iterations: int = 40
    lr: float = 0.05
    clip: float = 1.0
    validate_every: int = 5
    patience: int = 3
    tail: float = 1.0
    seed: int = 0
    seeds: int = 1

    def check(self) -> None:
        """:class:`~jaxsim.tune.TuneInputError` naming the first bad option."""
        for name in ("calibration", "validation", "heldout", "train", "minibatch",
                     "horizon_steps", "iterations", "validate_every", "seeds"):
            if int(getattr(self, name)) < 1:
                raise TuneInputError(f"--{name.replace('_', '-')} must be >= 1")
        if self.minibatch > self.train:
            raise TuneInputError(f"--minibatch ({self.minibatch}) must not exceed --train "
                                 f"({self.train})")
        if self.patience < 0 or self.seed < 0:
            raise TuneInputError("--patience and --seed must be >= 0")
        if not (self.lr > 0 and self.clip > 0):
            raise TuneInputError("--lr and --clip must be > 0")
        if not 0.0 < self.tail <= 1.0:
            raise TuneInputError(f"--tail ({self.tail}) must be in (0, 1]")


def set_seed(seed: int, role: str, *index: int) -> int:
    """The seed of one condition set: ``role`` (:data:`SET_ROLES`) of job ``seed``, with
    ``index`` (tuning, iteration) for the per-tuning sets; distinct streams for distinct
    arguments (numpy ``SeedSequence``; the index's length is part of the entropy, since
    trailing zeros alone would not change it)."""
    entropy = [int(seed), SET_ROLES.index(role), len(index), *map(int, index)]
    return int(np.random.SeedSequence(entropy).generate_state(1)[0])


def check_walking_model(loaded, params: dict | None = None) -> None:
    """Raise :class:`~jaxsim.errors.InputError` (one line, the reason) when ``loaded``
    cannot run the walking controller (:func:`jaxsim.control.robot_scene.make_setup`'s
    reason: no floating base, no two feet or arms found, feet without sole points, …):
    checked before any condition is simulated."""
    try:
        make_setup(loaded, params or {})
    except InputError as e:
        reason = str(e).removeprefix("cannot walk: ")
        raise TuneInputError(f"model {loaded.source!r} cannot walk: {reason}") from None


def take(prepared: G.Prepared, index) -> G.Prepared:
    """The conditions ``index`` (numpy int array) of a prepared batch, sliced on the host
    (device slicing would compile a program per index shape)."""
    return jax.tree_util.tree_map(lambda x: np.asarray(x)[index], prepared)


def prepare_set(task: G.Task, n: int, seed: int, gains) -> G.Prepared:
    """``n`` conditions of ``task``'s spread from ``seed``, prepared to roll out from the
    task's start (:func:`jaxsim.control.gain_tuning.prepare`, the default ``gains``)."""
    conds = G.sample_conditions(task.setup, task.spread, n, seed, task.shove_window)
    return G.prepare(task.setup, task.gait, task.spread, conds, task.t0, gains, seed)


def chunked_terms(task: G.Task, gains, prepared: G.Prepared, size: int):
    """Unnormalised loss terms (dict of (B,)) and fall flags (B,) of every condition,
    rolled out ``size`` at a time (:func:`jaxsim.control.gain_tuning.chunked_evaluate`),
    so that batches of any size, and the held-out report at the same ``size``, share one
    compiled program."""
    terms, falls, _, _ = G.chunked_evaluate(task, gains, prepared, size)
    return terms, falls


def loss_scales(terms: dict) -> dict:
    """The normalisers of :func:`jaxsim.control.gain_tuning.total_loss`: the mean of each
    term (``zmp`` m², ``com`` m², ``effort``) over the conditions of ``terms``."""
    return {k: float(np.mean(terms[k])) for k in ("zmp", "com", "effort")}


def minibatch_index(seed: int, tuning: int, iteration: int, pool: int, size: int):
    """The pool conditions of one iteration's minibatch (without replacement), a pure
    function of its arguments (a resumed tuning draws the same ones)."""
    rng = np.random.default_rng(set_seed(seed, "minibatch", tuning, iteration))
    return np.sort(rng.choice(pool, size, replace=False))


def training_objective(tail: float, minibatch: int) -> str:
    """The training objective in words (the summary's ``training_objective``)."""
    k = max(1, math.ceil(tail * minibatch - 1e-9))
    return ("mean loss of the minibatch" if k == minibatch else
            f"mean loss of the worst {k} of {minibatch} minibatch conditions")


def relative_change(before: float, after: float) -> float:
    """``after / before − 1``."""
    return after / before - 1.0


def mean_sd(values) -> dict:
    """``{"mean", "sd"}`` of the values (sample sd, ``ddof = 1``; 0 for one value)."""
    v = np.asarray(values, np.float64)
    return {"mean": float(v.mean()), "sd": float(v.std(ddof=1)) if len(v) > 1 else 0.0}


def run_job(loaded, names=G.DEFAULT_GAINS, *, out_dir, options: JobOptions = JobOptions(),
            params: dict | None = None, progress: bool = True) -> dict:
    """``jaxsim tune gains``: ``options.seeds`` tunings (module docstring) and the outputs in
    ``out_dir``: ``summary.json``, ``params.json`` (the given ``params`` with the chosen
    tuning's gains in ``controller``), ``loss.png`` (each tuning's minibatch and validation
    losses), ``trajectory.npz`` (the chosen gains' walk on the first held-out condition) and
    ``seed-I/checkpoint.npz`` (resumed by a rerun of the same command)."""
    from jaxsim import compile_cache, runfile, tune

    opt = options
    opt.check()
    G.check_gain_names(names)
    out = Path(out_dir)
    params = {k: dict(v) for k, v in (params or {}).items()}
    check_walking_model(loaded, params)
    m = opt.minibatch

    t_start = _time.perf_counter()
    # the task's own two sets are the calibration and held-out sets
    task = G.make_task(loaded, horizon_steps=opt.horizon_steps, train=opt.calibration,
                       heldout=opt.heldout, seed=set_seed(opt.seed, "calibration"),
                       heldout_seed=set_seed(opt.seed, "heldout"), window=opt.window,
                       params=params)
    # the start: the controller's gains sized to this robot (the built-in robot's own)
    defaults = walk_gains(params, dims=task.setup.dims)
    to_gains, x0, log_scaled = G.gain_parameters(tuple(names), defaults)
    dtype = jnp.asarray(defaults.w_com).dtype
    validation = prepare_set(task, opt.validation, set_seed(opt.seed, "validation"), defaults)
    pools = [jax.tree_util.tree_map(np.asarray, prepare_set(
        task, opt.train, set_seed(opt.seed, "train", i), defaults)) for i in range(opt.seeds)]
    build_s = _time.perf_counter() - t_start

    calibration_terms, _ = chunked_terms(task, defaults, task.train, m)
    scales = loss_scales(calibration_terms)

    def set_loss(x, prepared) -> float:
        terms, _ = chunked_terms(task, to_gains(jnp.asarray(x, dtype)), prepared, m)
        return float(G.total_loss(terms, scales))

    def minibatch_loss(x, prepared):
        terms, _ = G.batch_terms(task, to_gains(x), prepared)
        return G.tail_mean(G.per_condition_loss(terms, scales), opt.tail)

    loss_and_grad = jax.jit(jax.value_and_grad(minibatch_loss))
    before, _ = G.heldout_report(task, defaults, scales, m)
    validation_initial = set_loss(x0, validation)
    definition = {"job": "gains", "model": loaded.source, "gains": list(names),
                  "options": {k: v for k, v in dataclasses.asdict(opt).items()
                              if k != "seeds"},
                  "params": params}

    runs, curves = [], {}
    for i, pool in enumerate(pools):
        def value_and_grad(x, k, pool=pool):
            batch = take(pool, minibatch_index(opt.seed, i, k, opt.train, m))
            value, grad = loss_and_grad(jnp.asarray(x, dtype), batch)
            return value, grad

        first = take(pool, np.arange(m))
        problem = tune.Problem(tuple(names), np.asarray(x0), value_and_grad,
                               lambda x, first=first: minibatch_loss(x, first),
                               lambda x: gain_values(to_gains(jnp.asarray(x, dtype)), names),
                               stochastic=True)
        watch = tune.Validation(lambda x: set_loss(x, validation), opt.validate_every,
                                opt.patience)
        history = tune.optimise(problem, optimizer="adam", iterations=opt.iterations,
                                lr=opt.lr, out_dir=out / f"seed-{i}",
                                definition={**definition, "tuning": i}, progress=progress,
                                desc=f"tuning gains (seed {i + 1}/{opt.seeds})",
                                schedule="cosine", clip=opt.clip, validation=watch)
        best = history.best
        tuned = to_gains(jnp.asarray(history.xs[best], dtype))
        after, arrays = G.heldout_report(task, tuned, scales, m)
        runs.append({
            "tuning": i, "train_seed": set_seed(opt.seed, "train", i),
            "loss_initial": set_loss(x0, pool), "loss_final": set_loss(history.xs[best], pool),
            "validation_loss_initial": validation_initial,
            "validation_loss_final": float(history.val_losses[
                list(history.val_iterations).index(best)]),
            "best_iteration": best, "iterations": int(history.iterations),
            "stopped_early": bool(history.converged),
            "heldout_loss_final": after["loss"], "fall_rate_final": after["fall_rate"],
            "heldout_change": relative_change(before["loss"], after["loss"]),
            "heldout_terms_final": after["terms"],
            "heldout_condition_losses_final": after["condition_losses"],
            "params_final": gain_values(tuned, names),
            "minibatch_losses": history.losses.tolist(),
            "grad_norms": history.grad_norms.tolist(),
            "validation_iterations": history.val_iterations.tolist(),
            "validation_losses": history.val_losses.tolist(),
            "wall_time_s": float(history.wall_time_s), "arrays": arrays})
        curves[f"seed {i} minibatch"] = (np.arange(len(history.losses)), history.losses)
        curves[f"seed {i} validation"] = (history.val_iterations, history.val_losses)

    chosen = min(runs, key=lambda r: r["validation_loss_final"])
    arrays = chosen.pop("arrays")
    for r in runs:
        r.pop("arrays", None)
    changes = [r["heldout_change"] for r in runs]
    summary = {
        "job": "gains", "model": loaded.source, "gains": list(names),
        "log_scaled": dict(zip(names, log_scaled)), "optimizer": "adam",
        "schedule": "cosine", **dataclasses.asdict(opt),
        "training_objective": training_objective(opt.tail, m),
        "window": None if not np.isfinite(opt.window) else opt.window,
        "horizon_s": task.n_control * closed_loop.DT * closed_loop.CONTROL_EVERY,
        "horizon_start_s": task.t0,
        "set_seeds": {"calibration": set_seed(opt.seed, "calibration"),
                      "validation": set_seed(opt.seed, "validation"),
                      "heldout": set_seed(opt.seed, "heldout"),
                      "train": [r["train_seed"] for r in runs]},
        "loss_scales": scales, "loss_weights": G.LOSS_WEIGHTS,
        "chosen_tuning": chosen["tuning"],
        "loss_initial": chosen["loss_initial"], "loss_final": chosen["loss_final"],
        "params_initial": gain_values(defaults, names),
        "params_final": chosen["params_final"],
        "iterations": chosen["iterations"], "wall_time_s": sum(r["wall_time_s"] for r in runs),
        "heldout_loss_initial": before["loss"], "heldout_loss_final": chosen["heldout_loss_final"],
        "fall_rate_initial": before["fall_rate"], "fall_rate_final": chosen["fall_rate_final"],
        "heldout_terms_initial": before["terms"],
        "heldout_condition_losses_initial": before["condition_losses"],
        "heldout_change": mean_sd(changes), "heldout_changes": changes,
        "fall_rates_final": [r["fall_rate_final"] for r in runs],
        "validation_loss_initial": validation_initial,
        "task_build_s": build_s, "tunings": runs,
    }
    controller = dict(params.get("controller", {}))
    controller.update(chosen["params_final"])
    tune.write_json(out / "params.json", {**params, "controller": controller})
    tune.plot_losses(out / "loss.png", curves, "gain tuning",
                     "loss (default gains: 2.1 + fall penalty)")
    runfile.write_run(out / "trajectory.npz", arrays)
    summary.update(compile_cache.timings())
    tune.write_json(out / "summary.json", summary)
    return summary


def gain_values(gains, names) -> dict:
    """{name: float or list} of the named gains (JSON-able, the parameter-file format)."""
    out = {}
    for n in names:
        v = np.asarray(getattr(gains, n), np.float64)
        out[n] = v.tolist() if v.ndim else float(v)
    return out
