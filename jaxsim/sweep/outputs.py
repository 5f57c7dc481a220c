"""Sweep outputs: ``results.csv``, ``summary.json``, plots and the saved run files."""

from __future__ import annotations

import csv
import io
from pathlib import Path

import numpy as np

from jaxsim.sweep.definition import (HIGHER_IS_BETTER, REASON_CODE, REASON_COLUMN, UNITS,
                                     param_unit)
from jaxsim.sweep.scenarios import Program, rollout_noise


def diverged_reasons(results: dict) -> np.ndarray:
    """(N,) why each rollout diverged (:data:`jaxsim.divergence.DIVERGED_REASONS`; "" when
    it did not) from the results' :data:`~jaxsim.sweep.definition.REASON_CODE`; results
    without it: ``nonfinite`` where ``diverged``."""
    from jaxsim.divergence import DIVERGED_REASONS

    if REASON_CODE in results:
        code = np.nan_to_num(np.asarray(results[REASON_CODE], float), nan=0.0)
        return np.asarray(DIVERGED_REASONS, dtype=object)[code.astype(int)]
    return np.where(np.asarray(results["diverged"]) > 0.5, "nonfinite", "").astype(object)


def metric_columns(results: dict) -> list:
    """The metric names of ``results`` in their order (the reason's index left out)."""
    return [k for k in results if k != REASON_CODE]


def rollout_status(results: dict) -> np.ndarray:
    """``diverged``, else ``fell`` (walk, push), else ``ok``, per rollout."""
    n = len(next(iter(results.values())))
    status = np.full(n, "ok", dtype=object)
    if "fell" in results:
        status[results["fell"] > 0.5] = "fell"
    status[results["diverged"] > 0.5] = "diverged"
    return status


def _fmt(x: float, float64: bool) -> str:
    """A metric's cell: every digit of its precision (17 significant digits of a float64,
    9 of a float32, which read back to the same number); empty when undefined."""
    if not np.isfinite(x):
        return ""
    return f"{float(x):.17g}" if float64 else f"{float(np.float32(x)):.9g}"


def results_csv(names, values, results: dict, status, float64: bool = False) -> str:
    """``results.csv``: ``rollout``, the swept parameters, ``status``, ``diverged_reason``
    (:func:`diverged_reasons`), the metrics; one row per rollout in the sweep's order
    (metrics with every digit of the sweep's precision, 17 significant digits with
    ``float64``, else 9; an undefined value is empty)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    metrics = metric_columns(results)
    reasons = diverged_reasons(results)
    w.writerow(["rollout", *names, "status", REASON_COLUMN, *metrics])
    for i in range(len(values)):
        w.writerow([i, *(f"{v:.10g}" for v in values[i]), status[i], reasons[i],
                    *(_fmt(results[k][i], float64) for k in metrics)])
    return buf.getvalue()


def summarize(defn, names, values, results, status, timing, record=None) -> dict:
    """``summary.json``: the settings (``record``, the run files' settings record of the
    sweep's physics, :func:`jaxsim.settings.record`; else the definition's), the
    scenario's metric names, counts (and of the diverged, per reason), fall and
    divergence rates, the best rollout per metric (lowest, or highest for the scenario's
    :data:`HIGHER_IS_BETTER`; among rollouts that neither fell nor diverged), timing
    (``wall_time_s``: this run's, from its first chunk to the last chunk of any process,
    compilation included; ``rollouts_per_s`` and ``simulated_s_per_wall_s`` over the
    ``rollouts_run`` that no earlier run had written), devices and processes."""
    n = len(values)
    counts = {s: int(np.sum(status == s)) for s in ("ok", "fell", "diverged")}
    best = {}
    good = status == "ok"
    for k, v in results.items():
        if k in ("fell", "diverged", "fall_time", REASON_CODE):
            continue
        ok = good & np.isfinite(v)
        if not ok.any():
            continue
        idx = np.flatnonzero(ok)
        higher = k in HIGHER_IS_BETTER[defn["scenario"]]
        i = int(idx[np.argmax(v[ok]) if higher else np.argmin(v[ok])])
        best[k] = {"value": float(v[i]), "rollout": i,
                   "params": {nm: float(values[i, j]) for j, nm in enumerate(names)}}
    wall, ran = timing["wall_time_s"], timing["rollouts_run"]
    reasons = diverged_reasons(results)
    return {"scenario": defn["scenario"], "model": defn["model"], "rollouts": n,
            "swept": list(names), "set": defn["set"], "settings": record or defn["settings"],
            "metrics": metric_columns(results), "counts": counts,
            "diverged_reasons": {r: int(np.sum(reasons == r)) for r in sorted(set(reasons))
                                 if r},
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


def save_trajectories(program: Program, defn, rows, results, status, out: Path) -> list:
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


def _axis_label(name: str, unit: str) -> str:
    return f"{name} [{unit}]" if unit else name


def _colour_bar(fig, ax, im, z, label: str, unit: str) -> None:
    """The map's colour bar, labelled with its unit; a map of one value says so (one tick,
    "constant: VALUE UNIT") instead of spanning a range it does not have."""
    finite = np.asarray(z, float)[np.isfinite(z)]
    bar = fig.colorbar(im, ax=ax, label=_axis_label(label, unit))
    if finite.size and finite.min() == finite.max():
        c = float(finite[0])
        im.set_clim(c - max(abs(c), 1.0), c + max(abs(c), 1.0))
        bar.set_ticks([c])
        bar.set_ticklabels([f"constant: {c:.3g} {unit}".strip()])
    elif not finite.size:
        bar.set_ticks([])
        bar.set_label(f"{_axis_label(label, unit)}: no defined value")


def _cell_edges(centres: np.ndarray, log: bool) -> np.ndarray:
    """Edges of the map cells around sorted grid ``centres``: midway between neighbours
    (geometrically on a log axis), the outer cells as wide as their neighbours."""
    c = np.log10(centres) if log else np.asarray(centres, float)
    mid = 0.5 * (c[1:] + c[:-1])
    edges = np.concatenate([[2 * c[0] - mid[0]], mid, [2 * c[-1] - mid[-1]]])
    return 10 ** edges if log else edges


def map_figure(names, values, z, label: str, log=()):
    """The map of metric ``z`` (N,) over two swept parameters ``names`` (values (N, 2)):
    a heatmap of cells around the grid points (the mean over repeats) when the values
    form a grid, else a scatter; the axes and the colour bar labelled with their units, a
    log axis for each name in ``log``, and a colour bar that says "constant: VALUE UNIT"
    for a map of one value. Returns the matplotlib figure."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    x, z = np.asarray(values, float), np.asarray(z, float)
    is_log = [n in set(log) for n in names]
    fig, ax = plt.subplots(figsize=(5.5, 4.5))
    ux, uy = np.unique(x[:, 0]), np.unique(x[:, 1])
    if len(ux) * len(uy) <= len(x) and len(ux) > 1 and len(uy) > 1:
        grid = np.full((len(uy), len(ux)), np.nan)
        for a in range(len(ux)):
            for b in range(len(uy)):
                sel = (x[:, 0] == ux[a]) & (x[:, 1] == uy[b]) & np.isfinite(z)
                if sel.any():
                    grid[b, a] = np.mean(z[sel])
        im = ax.pcolormesh(_cell_edges(ux, is_log[0]), _cell_edges(uy, is_log[1]), grid,
                           shading="flat")
    else:
        im = ax.scatter(x[:, 0], x[:, 1], c=z, s=18)
    _colour_bar(fig, ax, im, z, label, UNITS.get(label, ""))
    ax.set_xlabel(_axis_label(names[0], param_unit(names[0])))
    ax.set_ylabel(_axis_label(names[1], param_unit(names[1])))
    if is_log[0]:
        ax.set_xscale("log")
    if is_log[1]:
        ax.set_yscale("log")
    ax.set_title(label)
    fig.tight_layout()
    return fig


def plot_sweep(names, values, results, status, out: Path, scenario: str, log=()) -> list:
    """PNG plots (metrics with no defined value left out; every axis and colour bar with
    its unit, :data:`~jaxsim.sweep.definition.UNITS` and the parameters' units; a log axis
    for each parameter in ``log``, the log-spaced grids). One swept parameter: every
    metric against it (``metrics.png``). Two: heatmaps (grid) or scatter maps (random) of
    the fall rate (the share of rollouts that fell or diverged) and of a tracking metric
    (``com_tracking_rms``; ``max_penetration`` for drop), ``map_<metric>.png``; a map of
    one value says so on its colour bar. More: each metric's mean in bins of each
    parameter (``marginals.png``) and parallel coordinates (``parallel.png``: one line
    per rollout through its parameters, each axis scaled to its range (log for ``log``
    parameters), and the tracking metric, coloured by status)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    log = set(log)
    paths = []
    shown = [k for k in metric_columns(results)
             if k != "diverged" and np.isfinite(results[k]).any()]
    x = values
    xlabel = [_axis_label(n, param_unit(n)) for n in names]
    if len(names) == 1:
        order = np.argsort(x[:, 0], kind="stable")
        cols = 3
        rows = -(-len(shown) // cols)
        fig, axs = plt.subplots(rows, cols, figsize=(4 * cols, 2.6 * rows), squeeze=False)
        for ax, k in zip(axs.ravel(), shown):
            ax.plot(x[order, 0], results[k][order], "o-", ms=3)
            ax.set_xlabel(xlabel[0])
            ax.set_ylabel(_axis_label(k, UNITS.get(k, "")))
            if names[0] in log:
                ax.set_xscale("log")
        for ax in axs.ravel()[len(shown):]:
            ax.axis("off")
        fig.tight_layout()
        paths.append(out / "metrics.png")
        fig.savefig(paths[-1], dpi=110)
        plt.close(fig)
        return paths
    if len(names) == 2:
        track = "max_penetration" if scenario == "drop" else "com_tracking_rms"
        for label, z in (("fall_rate", (status != "ok").astype(float)),
                         (track, results[track])):
            fig = map_figure(names, x, z, label, log)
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
            means = [np.mean(results[k][(which == b) & np.isfinite(results[k])])
                     if np.isfinite(results[k][which == b]).any() else np.nan
                     for b in range(max(len(edges) - 1, 1)) if (which == b).any()]
            axs[r, j].plot(centres, means, "o-", ms=3)
            axs[r, j].set_xlabel(xlabel[j])
            if nm in log:
                axs[r, j].set_xscale("log")
            if j == 0:
                axs[r, j].set_ylabel(_axis_label(k, UNITS.get(k, "")))
    fig.tight_layout()
    paths.append(out / "marginals.png")
    fig.savefig(paths[-1], dpi=100)
    plt.close(fig)
    paths.append(_parallel_coordinates(plt, names, x, results, status, out, scenario, log))
    return paths


def _parallel_coordinates(plt, names, x, results, status, out: Path, scenario: str,
                          log) -> Path:
    track = "max_penetration" if scenario == "drop" else "com_tracking_rms"
    cols = np.concatenate([x, results[track][:, None]], 1)
    is_log = np.array([n in log for n in names] + [False])
    axes = np.where(is_log, np.log10(np.where(is_log, cols, 1.0)), cols)
    lo, hi = np.nanmin(axes, 0), np.nanmax(axes, 0)
    scaled = (axes - lo) / np.where(hi > lo, hi - lo, 1.0)
    fig, ax = plt.subplots(figsize=(1.6 * cols.shape[1] + 2, 4.5))
    colour = {"ok": "tab:green", "fell": "tab:orange", "diverged": "tab:red"}
    alpha = min(1.0, max(0.05, 30.0 / len(x)))
    for st in ("ok", "fell", "diverged"):
        sel = status == st
        if sel.any():
            ax.plot(np.arange(cols.shape[1]), scaled[sel].T, color=colour[st],
                    alpha=alpha if st == "ok" else max(alpha, 0.5), lw=0.8)
            ax.plot([], [], color=colour[st], label=f"{st} ({int(sel.sum())})")
    labels = [_axis_label(n, param_unit(n)) for n in names] + [
        _axis_label(track, UNITS[track])]
    span = [(10 ** a, 10 ** b, " (log)") if lg else (a, b, "")
            for a, b, lg in zip(lo, hi, is_log)]
    ax.set_xticks(np.arange(cols.shape[1]),
                  [f"{k}\n{a:.3g}..{b:.3g}{tag}" for k, (a, b, tag) in zip(labels, span)],
                  fontsize=7)
    ax.set_yticks([0, 1], ["low", "high"])
    for j in range(cols.shape[1]):
        ax.axvline(j, color="0.6", lw=0.6)
    ax.legend(loc="upper right", fontsize=7)
    fig.tight_layout()
    path = out / "parallel.png"
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
