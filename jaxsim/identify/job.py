"""The identification jobs of ``jaxsim tune impedance``: fit recorded motions and write the
outputs (:func:`run_fit`), the synthetic cases with their held-out motions
(:func:`run_synthetic`), and the replay of motions a fit did not see
(:func:`heldout_report`)."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from jaxsim import runfile, spatial, tune
from jaxsim import params as params_lib
from jaxsim.identify.compare import (contact_free_samples, mismatch, simulate_recording,
                                     window_mismatch)
from jaxsim.identify.intervals import (UNCERTAINTY_KEYS, half_step_bias,
                                       half_step_least_squares, uncertainty)
from jaxsim.identify.replay import Replay
from jaxsim.identify.residual import SIGMA, make_problem, residual_fn
from jaxsim.identify.setup import FitSettings, Setup, recording_list, setup_fit, starting_values
from jaxsim.identify.synthetic import SYNTHETIC_FIXED, SYNTHETIC_TRUTH, synthetic_recording
from jaxsim.recording import Recording
from jaxsim.tune import LeastSquares, Problem, TuneInputError


def _plot_fit(path, rec: Recording, runs: dict, setup: Setup):
    """Write the fit plot ``path`` (PNG): the base height, the base orientation error (deg)
    and the joints' RMS error (deg) over time of each run in ``runs`` ({label: run arrays
    of :func:`simulate_recording`}) against the recording ``rec``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = (int(setup.lin_q.size > 0) + int(setup.rot_q.size > 0)
            + int(setup.hinge_q.size > 0))
    fig, axs = plt.subplots(max(rows, 1), 1, figsize=(8, 2.6 * max(rows, 1)), sharex=True,
                            squeeze=False)
    axs = axs[:, 0]
    t = rec.time
    k = 0
    if setup.lin_q.size:
        z = setup.lin_q[0, 2]
        axs[k].plot(t, rec.qpos[:, z], "k", lw=1.6, label="reference")
        for (label, arr), style in zip(runs.items(), ("C3--", "C0")):
            axs[k].plot(t, arr["qpos"][:, z], style, lw=1.0, label=label)
        axs[k].set_ylabel("base height [m]")
        k += 1
    if setup.rot_q.size:
        i = setup.rot_q[0]
        for (label, arr), style in zip(runs.items(), ("C3--", "C0")):
            dq = spatial.quat_mul(spatial.quat_conj(jnp.asarray(rec.qpos[:, i])),
                                  jnp.asarray(arr["qpos"][:, i]))
            axs[k].plot(t, np.degrees(np.linalg.norm(np.asarray(
                jax.vmap(spatial.so3_log_quat)(dq)), axis=-1)), style, lw=1.0, label=label)
        axs[k].set_ylabel("orientation error [deg]")
        k += 1
    if setup.hinge_q.size:
        h = setup.hinge_q
        for (label, arr), style in zip(runs.items(), ("C3--", "C0")):
            axs[k].plot(t, np.degrees(np.sqrt(np.mean((arr["qpos"][:, h] - rec.qpos[:, h]) ** 2,
                                                      axis=1))), style, lw=1.0, label=label)
        axs[k].set_ylabel("joint RMS error [deg]")
    axs[0].legend(fontsize=8)
    axs[-1].set_xlabel("time [s]")
    axs[0].set_title(f"reference vs fit: {rec.source}")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return Path(path)


def _by_source(recs, values) -> dict:
    """{source: value} (a repeated source gets ``#2``, ``#3``... appended)."""
    out = {}
    for r, v in zip(recs, values):
        key, k = r.source, 2
        while key in out:
            key, k = f"{r.source}#{k}", k + 1
        out[key] = v
    return out


def heldout_report(heldout, names, settings: FitSettings, params: dict | None,
                   start: dict, final: dict) -> dict:
    """How well the start and the fitted values ``final`` replay motions the fit did not
    see (``heldout``: :class:`Recording` list): per file (by source) the whole-trajectory
    :func:`mismatch`, the windowed mismatch (:func:`window_mismatch`) and the windowed loss
    (the fit's own loss, mean r²/σ², on that file's windows), each before and after."""
    out = {k: [] for k in ("heldout_mismatch_initial", "heldout_mismatch_final",
                           "heldout_window_mismatch_initial", "heldout_window_mismatch_final",
                           "heldout_loss_initial", "heldout_loss_final")}
    x0 = np.log([start[n] for n in names])
    x1 = np.log([final[n] for n in names])
    for h in heldout:
        hs = setup_fit(h, names, settings, params)
        res = residual_fn(hs, h)
        free = contact_free_samples(hs, h)
        for tag, x, values in (("initial", x0, start), ("final", x1, final)):
            r = np.asarray(res(jnp.asarray(x)))
            out[f"heldout_mismatch_{tag}"].append(
                mismatch(hs, h, simulate_recording(hs, h, values)))
            out[f"heldout_window_mismatch_{tag}"].append(window_mismatch(hs, r, free))
            out[f"heldout_loss_{tag}"].append(float(np.mean(r * r)) / SIGMA ** 2)
    return {"heldout": [h.source for h in heldout],
            **{k: _by_source(heldout, v) for k, v in out.items()}}


def run_fit(recs, names, *, settings: FitSettings, out_dir, init: dict | None = None,
            params: dict | None = None, iterations: int = 30, lr: float | None = None,
            truth: dict | None = None, heldout=None,
            progress: bool = True, desc: str = "identifying",
            prepared: tuple[Setup, Problem] | None = None, optimizer: str = "lm",
            replay: Replay | None = None, half_step: LeastSquares | None = None) -> dict:
    """Fit ``names`` to ``recs`` (a :class:`Recording` or a list of them: same model and
    sample interval, all their windows in one residual) and write the job's outputs into
    ``out_dir``: ``summary.json``, ``params.json`` (the ``--params`` format: the given
    ``params`` with the fitted values), ``loss.png``, ``fit.png`` (recording, start and
    fit), ``trajectory.npz`` (our fitted trajectory), ``reference.npz`` (the recording
    fitted; these two and the plot are of the first recording) and ``checkpoint.npz``
    (resumed by a rerun). ``truth`` (synthetic recordings) adds ``rel_error``; ``heldout`` (a
    :class:`Recording` or a list: motions the fit does not see) adds
    :func:`heldout_report`'s entries; ``replay`` (:func:`plan_replay`) adds ``replay``.
    With one recording ``reference`` (its source), ``mismatch_*`` and ``window_mismatch_*`` are its
    own; with several ``reference`` is the list of sources and each ``mismatch_*`` a
    {source: mismatch}. ``prepared``: the ``(setup, problem)`` of these ``recs``,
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
    recs = recording_list(recs)
    rec = recs[0]
    heldout = [] if heldout is None else ([heldout] if isinstance(heldout, Recording)
                                          else list(heldout))
    out = Path(out_dir)
    if lr is None:
        lr = math.inf if optimizer == "lm" else 1.0
    init = dict(init or {})
    setup = prepared[0] if prepared else setup_fit(rec, names, settings, params)
    start = starting_values(setup, init)
    x0 = np.log([start[n] for n in setup.names])
    sources = [r.source for r in recs]
    definition = {"job": "impedance", "reference": rec.source if len(recs) == 1 else sources,
                  "fit": list(setup.names),
                  "start": start, "settings": dataclasses.asdict(settings),
                  "params": params or {}, "iterations": iterations, "optimizer": optimizer,
                  "lr": lr,
                  "samples": sum(len(r.time) for r in recs),
                  "qpos_sum": float(sum(np.sum(r.qpos) for r in recs))}
    problem = (dataclasses.replace(prepared[1], x0=np.asarray(x0, np.float64)) if prepared
               else make_problem(setup, recs, x0))
    history = tune.optimise(problem, optimizer=optimizer, iterations=iterations, lr=lr,
                            out_dir=out, definition=definition, progress=progress, desc=desc)
    final = problem.to_values(history.x)
    residual = problem.least_squares.residual
    free = contact_free_samples(setup, recs)
    bias = half_step_bias(setup, recs, history.x, half_step)
    stats = uncertainty(setup, recs, history.x, problem.least_squares.residual_and_jacobian,
                        converged=bool(history.converged), step_bias=bias["step_bias"],
                        replays_recorded=replay is None or replay.warning is None)
    runs = [{"start": simulate_recording(setup, r, start),
             "fit": simulate_recording(setup, r, final)} for r in recs]
    one = lambda v: v[0] if len(recs) == 1 else _by_source(recs, v)
    summary = {
        "job": "impedance", "reference": rec.source if len(recs) == 1 else sources,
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
        "mismatch_initial": one([mismatch(setup, r, x["start"]) for r, x in zip(recs, runs)]),
        "mismatch_final": one([mismatch(setup, r, x["fit"]) for r, x in zip(recs, runs)]),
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
        section = "contact" if n in params_lib.CONTACT_LAW_PARAMS else "model"
        fitted.setdefault(section, {})[n] = v
    tune.write_json(out / "params.json", fitted)
    tune.plot_losses(out / "loss.png", {"training loss": (np.arange(len(history.losses)),
                                                          history.losses)},
                     f"identification of {', '.join(setup.names)}", "loss (mean r² / 1 mm²)")
    _plot_fit(out / "fit.png", rec, runs[0], setup)
    arrays = dict(runs[0]["fit"])
    arrays.pop("depth")
    runfile.write_run(out / "trajectory.npz", arrays)
    runfile.write_run(out / "reference.npz", rec.run_arrays())
    tune.write_json(out / "summary.json", summary)
    return summary


def run_synthetic(cases, starts, out_dir, *, settings: FitSettings, fit=None,
                  iterations: int = 30, lr: float | None = None,
                  duration: float | None = None,
                  progress: bool = True, optimizer: str = "lm") -> dict:
    """``jaxsim tune impedance --synthetic``: for every case (:data:`SYNTHETIC_CASES`) and
    start (a factor on every true value), fit the case's parameters (default: those of
    :data:`SYNTHETIC_TRUTH`; ``fit`` names a subset) to its recording and check the fit on
    the case's held-out motion (variant 1). One fit writes :func:`run_fit`'s outputs into
    ``out_dir``; several write them into ``out_dir/<case>-<start>x/`` and a summary of all
    into ``out_dir/summary.json`` (``max_abs_rel_error``, per fit ``rel_error``, the
    intervals and ``determined``, losses, iterations, times, held-out mismatch).
    ``duration``: the recordings' length (s; ``None``: each case's own,
    :func:`synthetic_recording`); ``optimizer`` as in :func:`run_fit`."""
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
        if case not in prepared:  # one recording and one compiled problem per case
            rec = synthetic_recording(case, duration)
            setup = setup_fit(rec, names, settings, {"contact": fixed})
            prepared[case] = (rec, synthetic_recording(case, duration, variant=1),
                              (setup, make_problem(setup, rec, np.zeros(len(names)))),
                              half_step_least_squares(setup, rec))
        rec, held, setup_problem, half_step = prepared[case]
        s = run_fit(rec, names, settings=settings, out_dir=sub,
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
