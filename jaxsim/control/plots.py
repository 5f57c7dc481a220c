"""A walk's plots (matplotlib, Agg) and its output folder (run file, summary, plots)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from jaxsim import runfile


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(plt, fig, path: Path) -> Path:
    """Lay out, write (PNG, 130 dpi) and close ``fig``; returns ``path``."""
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)
    return path


def _reference_vs_measured(plt, t, ref, measured, axes: str, quantity: str, path: Path,
                           title: str | None = None, figsize=(8, 4.8)) -> Path:
    """One panel per axis (``axes``, e.g. ``"xyz"``) of ``ref`` (dashed) and ``measured``
    (T, len(axes)) m over time ``t`` (T,) s, written to ``path``."""
    fig, axs = plt.subplots(len(axes), 1, figsize=figsize, sharex=True)
    for i, lab in enumerate(axes):
        axs[i].plot(t, ref[:, i], "k--", lw=1.2, label="reference")
        axs[i].plot(t, measured[:, i], "C0" if quantity == "CoM" else "C3", lw=1.0,
                    label="measured")
        axs[i].set_ylabel(f"{quantity} {lab} [m]")
    axs[0].legend(fontsize=8)
    if title:
        axs[0].set_title(title)
    axs[-1].set_xlabel("time [s]")
    return _save(plt, fig, path)


def _footprints(ax, arrays):
    from matplotlib.patches import Polygon

    L, Wd = np.asarray(arrays.get("footprint", (0.22, 0.12)), float)
    feet = np.concatenate([np.asarray(arrays["start_feet"]), np.asarray(arrays["footsteps"])])
    for k, (x, y, _, yaw) in enumerate(feet):
        c, s = np.cos(yaw), np.sin(yaw)
        corners = np.array([[L / 2, Wd / 2], [L / 2, -Wd / 2], [-L / 2, -Wd / 2],
                            [-L / 2, Wd / 2]])
        pts = corners @ np.array([[c, s], [-s, c]]) + [x, y]
        ax.add_patch(Polygon(pts, closed=True, fill=False, lw=0.8,
                             ec="0.5" if k < 2 else "0.25"))


def plot_walk(arrays: dict, out_dir) -> list[Path]:
    """PNG plots of a walk: ``zmp_plane.png`` (the paper's Fig. 5: ZMP reference and
    measurement in the horizontal plane over the footprints), ``com.png`` (Fig. 7: CoM
    reference vs measured, x/y/z over time), ``zmp_time.png`` (ZMP x/y over time).
    Returns the paths."""
    plt = _plt()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    t = np.asarray(arrays["time"])
    zmp, zref = np.asarray(arrays["zmp"]), np.asarray(arrays["zmp_ref"])
    com, cref = np.asarray(arrays["com"]), np.asarray(arrays["com_ref"])
    sup = np.asarray(arrays.get("support", np.ones(len(t), bool)))

    fig, ax = plt.subplots(figsize=(9, 4.2))
    _footprints(ax, arrays)
    ax.plot(zref[:, 0], zref[:, 1], "k--", lw=1.2, label="ZMP reference")
    zm = np.where(sup[:, None], zmp, np.nan)
    ax.plot(zm[:, 0], zm[:, 1], "C3", lw=0.9, label="ZMP measured (eq. 51)")
    ax.plot(com[:, 0], com[:, 1], "C0", lw=0.9, alpha=0.7, label="CoM")
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title("ZMP in the horizontal plane (cf. paper Fig. 5)")
    ax.legend(loc="upper left", fontsize=8)
    return [_save(plt, fig, out / "zmp_plane.png"),
            _reference_vs_measured(plt, t, cref, com, "xyz", "CoM", out / "com.png",
                                   "CoM reference vs measured (cf. paper Fig. 7)", (8, 6.5)),
            _reference_vs_measured(plt, t, zref, zm, "xy", "ZMP", out / "zmp_time.png")]


def save_run(out_dir, arrays: dict, summary: dict, plot=plot_walk) -> dict:
    """Write ``trajectory.npz`` (:func:`jaxsim.runfile.write_run`), ``summary.json`` and the
    plots to ``out_dir``. Returns ``{"trajectory": path, "summary": path, "plots": [...]}``."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    traj = runfile.write_run(out / "trajectory.npz", arrays)
    plots = plot(arrays, out)
    sp = runfile.atomic_write(out / "summary.json", lambda tmp: Path(tmp).write_text(
        json.dumps(summary, indent=2) + "\n"))
    return {"trajectory": traj, "summary": sp, "plots": plots}


def plot_push(arrays: dict, out_dir) -> list[Path]:
    """The walk plots plus ``hand_force.png``: right-hand contact force (norm and x) and the
    box's displacement over time (cf. paper Fig. 8)."""
    paths = plot_walk(arrays, out_dir)
    plt = _plt()
    t = np.asarray(arrays["time"])
    f = np.asarray(arrays["hand_force"])[:, 1]
    box = np.asarray(arrays["qpos"])[:, -7:-4]
    fig, axs = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
    axs[0].plot(t, np.linalg.norm(f, axis=-1), "C3", label="|F| on the hand")
    axs[0].plot(t, -f[:, 0], "C0", lw=0.9, label="push force on the box (x)")
    axs[0].set_ylabel("hand force [N]")
    axs[0].legend(fontsize=8)
    axs[0].set_title("Hand contact force while pushing the box (cf. paper Fig. 8)")
    axs[1].plot(t, box[:, 0] - box[0, 0], "C2")
    axs[1].set_ylabel("box x displacement [m]")
    axs[1].set_xlabel("time [s]")
    return paths + [_save(plt, fig, Path(out_dir) / "hand_force.png")]
