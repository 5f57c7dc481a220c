"""Run files as the viewer sees them: loading, body kinematics, per-rollout arrays, metrics.

Everything here is NumPy/MuJoCo on the host: no viser. A run's arrays are those of
:mod:`jaxsim.runfile` (world frame, metres, seconds, newtons); a batched run has a leading
batch axis B on its per-step arrays.
"""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np

from jaxsim.load import LoadedModel, load_mjmodel, load_mjmodel_from_xml_string
from jaxsim.runfile import RunFileError, read_run

__all__ = [
    "RolloutCache",
    "RolloutData",
    "base_height",
    "body_poses",
    "last_finite",
    "load_run",
    "rollout_data",
    "rollout_metrics",
    "rollout_rows",
    "run_batch",
    "run_model",
]


def run_model(run: dict, model: str | None = None) -> LoadedModel:
    """Compile the model of a run: ``model`` (path or ``"humanoid"``) when given, else the run's
    own ``model_xml``.

    Raises:
      ModelError: the model cannot be loaded.
    """
    return load_mjmodel(model) if model else load_mjmodel_from_xml_string(run["model_xml"])


def load_run(path, model: str | None = None) -> tuple[dict, LoadedModel]:
    """Read and validate a run file and compile its model.

    Args:
      path: the ``.npz`` run file.
      model: optional model source (path or ``"humanoid"``) overriding ``model_xml``.

    Returns:
      ``(run, loaded)``: the run's arrays (see :mod:`jaxsim.runfile`) and the compiled model.

    Raises:
      RunFileError: missing file or keys, mismatched shapes, or a model whose ``nq``/``nv``
        differ from the run's ``qpos``/``qvel``.
      ModelError: the model cannot be loaded.
    """
    run = read_run(path)
    loaded = run_model(run, model)
    mjm = loaded.mjmodel
    nq, nv = run["qpos"].shape[-1], run["qvel"].shape[-1]
    if (nq, nv) != (mjm.nq, mjm.nv):
        which = f"model {model}" if model else "its model_xml"
        raise RunFileError(f"{path}: 'qpos'/'qvel' have nq={nq}, nv={nv} but {which} has "
                           f"nq={mjm.nq}, nv={mjm.nv}")
    na = np.shape(run["act"])[-1] if "act" in run else mjm.na
    if na != mjm.na:
        which = f"model {model}" if model else "its model_xml"
        raise RunFileError(f"{path}: 'act' has na={na} but {which} has na={mjm.na}")
    return run, loaded


def run_batch(run: dict) -> int:
    """B for a batched run (``qpos`` of shape (B, T, nq)), 0 for an unbatched one (T, nq)."""
    qpos = np.asarray(run["qpos"])
    return int(qpos.shape[0]) if qpos.ndim == 3 else 0


def body_poses(mjm: mujoco.MjModel, qpos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World poses of all bodies along a trajectory, by ``mujoco.mj_kinematics``.

    Args:
      mjm: compiled model.
      qpos: (T, nq) in MuJoCo's layout. Frames with non-finite entries (a diverged rollout)
        repeat the last finite pose (``qpos0`` before the first one).

    Returns:
      ``xpos`` (T, nbody, 3) in m and ``xquat`` (T, nbody, 4) wxyz, world frame.
    """
    qpos = np.asarray(qpos, dtype=np.float64)
    data = mujoco.MjData(mjm)
    T = qpos.shape[0]
    xpos = np.empty((T, mjm.nbody, 3))
    xquat = np.empty((T, mjm.nbody, 4))
    last = mjm.qpos0.copy()
    for k in range(T):
        if np.all(np.isfinite(qpos[k])):
            last = qpos[k]
        data.qpos[:] = last
        mujoco.mj_kinematics(mjm, data)
        xpos[k] = data.xpos
        xquat[k] = data.xquat
    return xpos, xquat


def base_height(mjm: mujoco.MjModel, qpos: np.ndarray, com: np.ndarray) -> np.ndarray:
    """Height (m, world z) of the floating base along a trajectory, else of the CoM.

    Args:
      mjm: compiled model; its base is a free joint at ``qpos[0:7]`` when joint 0 is free and
        starts the qpos vector.
      qpos: (..., T, nq).
      com: (..., T, 3) in m, world frame.

    Returns:
      (..., T): ``qpos[..., 2]`` for a free-joint base, else ``com[..., 2]``.
    """
    if mjm.njnt and mjm.jnt_type[0] == mujoco.mjtJoint.mjJNT_FREE and mjm.jnt_qposadr[0] == 0:
        return qpos[..., 2]
    return com[..., 2]


def last_finite(x: np.ndarray) -> np.ndarray:
    """The last finite value of each row.

    Args:
      x: (B, T).

    Returns:
      (B,): per row, the value at its last finite index (nan when the row has none).
    """
    out = np.full(x.shape[0], np.nan)
    for b in range(x.shape[0]):
        ok = np.flatnonzero(np.isfinite(x[b]))
        if len(ok):
            out[b] = x[b, ok[-1]]
    return out


def rollout_metrics(run: dict, mjm: mujoco.MjModel) -> dict[str, np.ndarray]:
    """Per-rollout scalars to pick or rank rollouts of a batched run by.

    Args:
      run: a run's arrays (batched or not).
      mjm: its compiled model.

    Returns:
      name -> (B,) array (B = 1 for an unbatched run): ``final base height`` (m, world z;
      free-joint base, else CoM), ``final CoM height`` (m, world z), ``CoM travel xy`` (m,
      horizontal distance of the CoM from its initial position), ``diverged`` (0/1) and
      ``first bad step`` (step index, -1 when none). Values are taken at the last finite frame.
    """
    qpos = np.asarray(run["qpos"], dtype=np.float64)
    com = np.asarray(run["com"], dtype=np.float64)
    if qpos.ndim == 2:
        qpos, com = qpos[None], com[None]
    travel = np.linalg.norm(com[:, :, :2] - com[:, :1, :2], axis=-1)
    return {
        "final base height": last_finite(base_height(mjm, qpos, com)),
        "final CoM height": last_finite(com[:, :, 2]),
        "CoM travel xy": last_finite(travel),
        "diverged": np.atleast_1d(np.asarray(run["diverged"])).astype(np.float64),
        "first bad step": np.atleast_1d(np.asarray(run["first_bad_step"])).astype(np.float64),
    }


def rollout_rows(a, b: int, batched: bool) -> np.ndarray:
    """The rows of a per-run table (``footsteps`` (S, 4), ``start_feet`` (2, 4)) for rollout ``b``.

    Args:
      a: (S, n), or (B, S, n) when each rollout has its own table.
      b: the rollout.
      batched: whether the run is batched (a 3-D ``a`` then holds one table per rollout).

    Returns:
      (S, n) float64.
    """
    a = np.asarray(a, np.float64)
    return a[b if batched else 0] if a.ndim == 3 else a.reshape(-1, a.shape[-1])


@dataclasses.dataclass
class RolloutData:
    """Per-frame arrays of one rollout (unbatched), world frame.

    Attributes:
      time: (T,) simulation time of each saved step, s.
      xpos: (T, nbody, 3) body positions, m.
      xquat: (T, nbody, 4) body orientations, wxyz.
      com: (T, 3) centre of mass, m.
      contact_pos: (T, P, 3) contact points, m.
      contact_force: (T, P, 3) contact forces on the robot, N.
      zmp: (T, 2) ZMP xy in m, or None when the run has none.
      zmp_ref: (T, 2) reference ZMP xy in m, or None.
      com_ref: (T, 3) reference CoM in m, or None.
      footsteps: (S, 4) planned footsteps x, y, z (m), yaw (rad) -- walking runs' ``start_feet``
        first when present -- or None.
    """

    time: np.ndarray
    xpos: np.ndarray
    xquat: np.ndarray
    com: np.ndarray
    contact_pos: np.ndarray
    contact_force: np.ndarray
    zmp: np.ndarray | None
    zmp_ref: np.ndarray | None
    com_ref: np.ndarray | None
    footsteps: np.ndarray | None


def rollout_data(run: dict, mjm: mujoco.MjModel, b: int = 0) -> RolloutData:
    """The arrays of rollout ``b`` of a run, with its body poses (:func:`body_poses`).

    Args:
      run: a run's arrays (batched or not; ``b`` is ignored for an unbatched run).
      mjm: its compiled model.
      b: the rollout.
    """
    batched = run_batch(run) > 0

    def pick(key):
        if key not in run:
            return None
        a = np.asarray(run[key])
        return a[b] if batched else a

    steps = None
    if "footsteps" in run:
        steps = rollout_rows(run["footsteps"], b, batched)
        if "start_feet" in run:  # walking runs: the feet's poses before the first swing
            start = rollout_rows(run["start_feet"], b, batched)
            if start.shape[-1:] == (4,):
                steps = np.concatenate([start, steps])
    xpos, xquat = body_poses(mjm, pick("qpos"))
    return RolloutData(time=np.asarray(pick("time"), np.float64), xpos=xpos, xquat=xquat,
                       com=np.asarray(pick("com"), np.float64),
                       contact_pos=np.asarray(pick("contact_pos"), np.float64),
                       contact_force=np.asarray(pick("contact_force"), np.float64),
                       zmp=pick("zmp"), zmp_ref=pick("zmp_ref"), com_ref=pick("com_ref"),
                       footsteps=steps)


class RolloutCache:
    """:func:`rollout_data` per rollout, computed on first use and kept for the ``size`` most
    recently added rollouts.

    Args:
      run: a run's arrays.
      mjm: its compiled model.
      size: how many rollouts are kept.
    """

    def __init__(self, run: dict, mjm: mujoco.MjModel, size: int = 64):
        self.run, self.mjm, self.size = run, mjm, int(size)
        self._data: dict[int, RolloutData] = {}

    def __call__(self, b: int) -> RolloutData:
        """The :class:`RolloutData` of rollout ``b``."""
        b = int(b)
        if b not in self._data:
            if len(self._data) >= self.size:
                self._data.pop(next(iter(self._data)))
            self._data[b] = rollout_data(self.run, self.mjm, b)
        return self._data[b]
