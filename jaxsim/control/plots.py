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
    paths = []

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
    fig.tight_layout()
    paths.append(out / "zmp_plane.png")
    fig.savefig(paths[-1], dpi=130)
    plt.close(fig)

    fig, axs = plt.subplots(3, 1, figsize=(8, 6.5), sharex=True)
    for i, lab in enumerate("xyz"):
        axs[i].plot(t, cref[:, i], "k--", lw=1.2, label="reference")
        axs[i].plot(t, com[:, i], "C0", lw=1.0, label="measured")
        axs[i].set_ylabel(f"CoM {lab} [m]")
    axs[0].legend(fontsize=8)
    axs[0].set_title("CoM reference vs measured (cf. paper Fig. 7)")
    axs[-1].set_xlabel("time [s]")
    fig.tight_layout()
    paths.append(out / "com.png")
    fig.savefig(paths[-1], dpi=130)
    plt.close(fig)

    fig, axs = plt.subplots(2, 1, figsize=(8, 4.8), sharex=True)
    for i, lab in enumerate("xy"):
        axs[i].plot(t, zref[:, i], "k--", lw=1.2, label="reference")
        axs[i].plot(t, np.where(sup, zmp[:, i], np.nan), "C3", lw=0.9, label="measured")
        axs[i].set_ylabel(f"ZMP {lab} [m]")
    axs[0].legend(fontsize=8)
    axs[-1].set_xlabel("time [s]")
    fig.tight_layout()
    paths.append(out / "zmp_time.png")
    fig.savefig(paths[-1], dpi=130)
    plt.close(fig)
    return paths


def save_run(out_dir, arrays: dict, summary: dict, plot=plot_walk) -> dict:
    """Write ``trajectory.npz`` (:func:`jaxsim.runfile.write_run`), ``summary.json`` and the
    plots to ``out_dir``. Returns ``{"trajectory": path, "summary": path, "plots": [...]}``."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    traj = runfile.write_run(out / "trajectory.npz", arrays)
    plots = plot(arrays, out)
    sp = out / "summary.json"
    tmp = sp.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(summary, indent=2) + "\n")
    tmp.replace(sp)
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
    fig.tight_layout()
    p = Path(out_dir) / "hand_force.png"
    fig.savefig(p, dpi=130)
    plt.close(fig)
    return paths + [p]
