"""Play, compare and export run files in the browser with viser.

Live viewer::

    jaxsim view RUN.npz [--model MODEL] [--port P]

prints ``http://localhost:P`` and serves until Ctrl-C. The model comes from the run file's
``model_xml`` (``--model`` overrides it; its ``nq`` must match the run's ``qpos``).

What is shown:

* every geom of the model (box, sphere, capsule, cylinder, ellipsoid, mesh; world planes as a
  grid floor, world boxes as steps, height fields as a triangle mesh) in its model colour
  (``geom_rgba``, or the material's colour when the geom keeps MuJoCo's default rgba).
  Geometry is added once; each frame only sends body poses (``mujoco.mj_kinematics`` on the
  compiled model: ``xpos``/``xquat`` per body, so geoms follow exactly as in MuJoCo). Free
  bodies that are not the robot (a pushed box) move the same way. Geoms of groups 3-5 are
  added hidden (a checkbox shows them), as in MuJoCo's viewer; fully transparent geoms are
  skipped.
* playback: frame slider, play/pause, speed, loop, step back/forward; a label above the robot
  gives the time.
* overlays (each toggled in the GUI, present when the run has the keys): CoM (red sphere, its
  ground projection and a trail), ``com_ref`` (orange, translucent), ZMP (green disc + trail),
  ``zmp_ref`` (blue, translucent), the support polygon (convex hull of the xy of the contact
  points carrying force, cyan), contact-force arrows (length = force x scale, magenta) and the
  footstep plan (``footsteps``: x, y, z, yaw rectangles, yellow; walking runs' optional
  ``start_feet`` (2, 4) are drawn too and their ``footprint`` (length, width) sizes the
  rectangles, else the model's largest foot/sole box).
* batched runs (a leading batch axis): pick a rollout by index, or the min/max of a metric
  (final base height, final CoM height, CoM travel, diverged, first bad step), and show up to
  16 others at once as translucent coloured ghosts spread over that metric's ranking
  (blue = low, red = high).

Export (no server is left running)::

    jaxsim view RUN.npz --export run.viser     # viser scene recording, one frame per saved step
    jaxsim view RUN.npz --html run.html        # self-contained page that plays it offline

* ``run.html``: open the file in a browser (double-click, or ``chromium run.html``). It is
  viser's own single-file client build (JavaScript, zstd decoder and the default environment
  map all inlined; ``StateSerializer.as_html``) with the recording embedded as base64, so it
  needs no server and no network. The recording plays in real time with viser's timeline
  (play/pause, scrub, speed, loop).
* ``run.viser``: a zstd-compressed msgpack recording (``server.get_scene_serializer()``). Play
  it with ``jaxsim view run.viser [--port P]`` (serves viser's client and the file locally and
  prints ``http://localhost:P/?playbackPath=/recording.viser``), or put the file next to viser's
  ``client/build/index.html`` behind any static HTTP server and open
  ``index.html?playbackPath=run.viser``. :func:`read_recording` decodes it in Python.

Meshes are sent as plain vertex/face arrays (``add_mesh_simple``), never Draco-compressed GLB:
viser's client would fetch the Draco decoder from the internet.

Python API: :func:`load_run`, :class:`Viewer` (``show_frame``, ``set_rollout``,
``set_ghosts``, ``play``/``pause``, ``stop``), :func:`export`, :func:`read_recording`,
:func:`serve_recording`, :func:`view_command` (the CLI).
"""

from __future__ import annotations

import base64
import contextlib
import dataclasses
import http.server
import io
import os
import re
import threading
import time
from pathlib import Path

import mujoco
import numpy as np

from jaxsim.load import LoadedModel, load_mjmodel, load_mjmodel_from_xml_string
from jaxsim.runfile import RunFileError, atomic_write, read_run
from jaxsim.errors import InputError

__all__ = [
    "Viewer",
    "body_poses",
    "convex_hull_xy",
    "export",
    "load_run",
    "read_recording",
    "rollout_metrics",
    "serve_recording",
    "view_command",
]

_DEFAULT_RGBA = np.array([0.5, 0.5, 0.5, 1.0], dtype=np.float32)
_HIDDEN_GROUPS_FROM = 3  # MuJoCo's viewer shows geom groups 0, 1, 2 by default
_MAX_GHOSTS = 16
_TRAIL_POINTS = 120

# overlay colours (RGB 0-255)
_C_COM = (220, 40, 40)
_C_COM_REF = (255, 150, 20)
_C_ZMP = (20, 170, 60)
_C_ZMP_REF = (40, 90, 230)
_C_SUPPORT = (0, 190, 210)
_C_FORCE = (210, 30, 200)
_C_STEPS = (235, 200, 0)


# ---------------------------------------------------------------------------------------------
# loading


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
    loaded = load_mjmodel(model) if model else load_mjmodel_from_xml_string(run["model_xml"])
    mjm = loaded.mjmodel
    nq, nv = run["qpos"].shape[-1], run["qvel"].shape[-1]
    if (nq, nv) != (mjm.nq, mjm.nv):
        which = f"model {model}" if model else "its model_xml"
        raise RunFileError(f"{path}: 'qpos'/'qvel' have nq={nq}, nv={nv} but {which} has "
                           f"nq={mjm.nq}, nv={mjm.nv}")
    return run, loaded


# ---------------------------------------------------------------------------------------------
# kinematics and overlay geometry (pure numpy / MuJoCo)


def body_poses(mjm: mujoco.MjModel, qpos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World poses of all bodies along a trajectory, by ``mujoco.mj_kinematics``.

    Args:
      mjm: compiled model.
      qpos: (T, nq) in MuJoCo's layout. Frames with non-finite entries (a diverged rollout)
        repeat the last finite pose.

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


def convex_hull_xy(points: np.ndarray) -> np.ndarray:
    """Convex hull of 2-D points (monotone chain), counter-clockwise, no repeated end point.

    Args:
      points: (N, 2).

    Returns:
      Indices (H,) into ``points`` of the hull's vertices (H <= N; all points when N <= 2).
    """
    pts = np.asarray(points, dtype=np.float64)
    n = len(pts)
    if n <= 2:
        return np.arange(n)
    order = np.lexsort((pts[:, 1], pts[:, 0]))

    def cross(o, a, b):
        return (pts[a, 0] - pts[o, 0]) * (pts[b, 1] - pts[o, 1]) - \
               (pts[a, 1] - pts[o, 1]) * (pts[b, 0] - pts[o, 0])

    lower: list[int] = []
    for i in order:
        while len(lower) >= 2 and cross(lower[-2], lower[-1], i) <= 1e-12:
            lower.pop()
        lower.append(int(i))
    upper: list[int] = []
    for i in order[::-1]:
        while len(upper) >= 2 and cross(upper[-2], upper[-1], i) <= 1e-12:
            upper.pop()
        upper.append(int(i))
    hull = lower[:-1] + upper[:-1]
    return np.asarray(hull if hull else [int(order[0])])


def _base_height(mjm: mujoco.MjModel, qpos: np.ndarray, com: np.ndarray) -> np.ndarray:
    """(..., T) height of the floating base (free joint at qpos[0:7]) or else of the CoM."""
    if mjm.njnt and mjm.jnt_type[0] == mujoco.mjtJoint.mjJNT_FREE and mjm.jnt_qposadr[0] == 0:
        return qpos[..., 2]
    return com[..., 2]


def _last_finite(x: np.ndarray) -> np.ndarray:
    """(B, T) -> (B,): the last finite value along T (nan when none)."""
    out = np.full(x.shape[0], np.nan)
    for b in range(x.shape[0]):
        ok = np.flatnonzero(np.isfinite(x[b]))
        if len(ok):
            out[b] = x[b, ok[-1]]
    return out


def rollout_metrics(run: dict, mjm: mujoco.MjModel) -> dict[str, np.ndarray]:
    """Per-rollout scalars to pick or rank rollouts of a batched run by.

    Returns:
      name -> (B,) array: ``final base height`` (m; free-joint base, else CoM), ``final CoM
      height`` (m), ``CoM travel xy`` (m, final minus initial), ``diverged`` (0/1) and
      ``first bad step`` (-1 when none). Values are taken at the last finite frame.
    """
    qpos = np.asarray(run["qpos"], dtype=np.float64)
    com = np.asarray(run["com"], dtype=np.float64)
    if qpos.ndim == 2:
        qpos, com = qpos[None], com[None]
    travel = np.linalg.norm(com[:, :, :2] - com[:, :1, :2], axis=-1)
    return {
        "final base height": _last_finite(_base_height(mjm, qpos, com)),
        "final CoM height": _last_finite(com[:, :, 2]),
        "CoM travel xy": _last_finite(travel),
        "diverged": np.atleast_1d(np.asarray(run["diverged"])).astype(np.float64),
        "first bad step": np.atleast_1d(np.asarray(run["first_bad_step"])).astype(np.float64),
    }


# ---------------------------------------------------------------------------------------------
# geometry


def _geom_rgba(mjm: mujoco.MjModel, g: int) -> np.ndarray:
    rgba = np.asarray(mjm.geom_rgba[g], dtype=np.float32)
    mat = int(mjm.geom_matid[g])
    if mat >= 0 and np.allclose(rgba, _DEFAULT_RGBA):
        rgba = np.asarray(mjm.mat_rgba[mat], dtype=np.float32)
    return rgba


def _rgb255(rgba) -> tuple[int, int, int]:
    return tuple(round(255 * float(np.clip(c, 0, 1))) for c in rgba[:3])


def _capsule_mesh(radius: float, half_length: float, sections: int = 24):
    """Vertices/faces of a capsule along z (cylinder half-length ``half_length``)."""
    rings = sections // 2
    verts = [(0.0, 0.0, half_length + radius)]
    # rings from the top pole to the bottom pole; the equator ring is duplicated for the
    # two hemispheres so the cylinder part appears between them
    ring_z = []
    for i in range(1, rings + 1):  # top hemisphere, down to the equator
        phi = 0.5 * np.pi * i / rings
        ring_z.append((radius * np.sin(phi), half_length + radius * np.cos(phi)))
    for i in range(rings):  # bottom hemisphere, from the equator
        phi = 0.5 * np.pi * i / rings
        ring_z.append((radius * np.cos(phi), -half_length - radius * np.sin(phi)))
    theta = 2 * np.pi * np.arange(sections) / sections
    for r, z in ring_z:
        verts.extend((r * np.cos(t), r * np.sin(t), z) for t in theta)
    verts.append((0.0, 0.0, -half_length - radius))
    nring, faces = len(ring_z), []
    for j in range(sections):  # top cap
        faces.append((0, 1 + j, 1 + (j + 1) % sections))
    for i in range(nring - 1):
        a, b = 1 + i * sections, 1 + (i + 1) * sections
        for j in range(sections):
            j1 = (j + 1) % sections
            faces.append((a + j, b + j, b + j1))
            faces.append((a + j, b + j1, a + j1))
    last, bottom = 1 + (nring - 1) * sections, len(verts) - 1
    for j in range(sections):
        faces.append((last + j, bottom, last + (j + 1) % sections))
    return np.asarray(verts, np.float32), np.asarray(faces, np.uint32)


def _hfield_mesh(mjm: mujoco.MjModel, h: int):
    """Top surface of height field ``h`` as a triangle mesh in the geom frame."""
    nrow, ncol = int(mjm.hfield_nrow[h]), int(mjm.hfield_ncol[h])
    adr = int(mjm.hfield_adr[h])
    rx, ry, zmax, _zbase = (float(v) for v in mjm.hfield_size[h])
    z = np.asarray(mjm.hfield_data[adr:adr + nrow * ncol], np.float64).reshape(nrow, ncol) * zmax
    x = np.linspace(-rx, rx, ncol)
    y = np.linspace(-ry, ry, nrow)
    X, Y = np.meshgrid(x, y)  # (nrow, ncol): row index is y, as in MuJoCo
    verts = np.stack([X.ravel(), Y.ravel(), z.ravel()], axis=-1).astype(np.float32)
    r, c = np.meshgrid(np.arange(nrow - 1), np.arange(ncol - 1), indexing="ij")
    v00 = (r * ncol + c).ravel()
    v01, v10, v11 = v00 + 1, v00 + ncol, v00 + ncol + 1
    faces = np.concatenate([np.stack([v00, v01, v11], -1), np.stack([v00, v11, v10], -1)])
    return verts, faces.astype(np.uint32)


def _add_geom(scene, name: str, mjm: mujoco.MjModel, g: int, *, color=None, opacity=None,
              visible: bool = True):
    """Add geom ``g`` as a child node ``name`` at its body-local pose. Returns the handle, or
    None for geom types that have no shape (SDF)."""
    rgba = _geom_rgba(mjm, g)
    rgb = _rgb255(rgba) if color is None else tuple(color)
    if opacity is None:
        opacity = None if rgba[3] >= 0.999 else float(rgba[3])
    pose = {"position": np.asarray(mjm.geom_pos[g], np.float64),
            "wxyz": np.asarray(mjm.geom_quat[g], np.float64), "visible": visible}
    size = np.asarray(mjm.geom_size[g], np.float64)
    t = int(mjm.geom_type[g])
    G = mujoco.mjtGeom
    if t == G.mjGEOM_PLANE:
        inf = size[0] <= 0 or size[1] <= 0
        w, h = (20.0, 20.0) if inf else (2 * size[0], 2 * size[1])
        return scene.add_grid(name, width=w, height=h, plane="xy", infinite_grid=inf,
                              cell_size=0.5, section_size=2.0, cell_color=(190, 190, 190),
                              section_color=(120, 120, 120), plane_color=rgb,
                              plane_opacity=0.5 if opacity is None else opacity,
                              shadow_opacity=0.2, fade_distance=40.0, **pose)
    if t == G.mjGEOM_SPHERE:
        return scene.add_icosphere(name, radius=float(size[0]), color=rgb, subdivisions=3,
                                   opacity=opacity, **pose)
    if t == G.mjGEOM_ELLIPSOID:
        return scene.add_icosphere(name, radius=1.0, color=rgb, subdivisions=3,
                                   scale=tuple(float(s) for s in size), opacity=opacity, **pose)
    if t == G.mjGEOM_CYLINDER:
        return scene.add_cylinder(name, radius=float(size[0]), height=2 * float(size[1]),
                                  color=rgb, opacity=opacity, **pose)
    if t == G.mjGEOM_BOX:
        return scene.add_box(name, color=rgb, dimensions=tuple(2 * size), opacity=opacity,
                             **pose)
    if t == G.mjGEOM_CAPSULE:
        verts, faces = _capsule_mesh(float(size[0]), float(size[1]))
        return scene.add_mesh_simple(name, verts, faces, color=rgb, opacity=opacity, **pose)
    if t == G.mjGEOM_MESH:
        m = int(mjm.geom_dataid[g])
        va, vn = int(mjm.mesh_vertadr[m]), int(mjm.mesh_vertnum[m])
        fa, fn = int(mjm.mesh_faceadr[m]), int(mjm.mesh_facenum[m])
        verts = np.asarray(mjm.mesh_vert[va:va + vn], np.float32)
        faces = np.asarray(mjm.mesh_face[fa:fa + fn], np.uint32)
        return scene.add_mesh_simple(name, verts, faces, color=rgb, opacity=opacity,
                                     side="double", **pose)
    if t == G.mjGEOM_HFIELD:
        verts, faces = _hfield_mesh(mjm, int(mjm.geom_dataid[g]))
        return scene.add_mesh_simple(name, verts, faces, color=rgb, opacity=opacity,
                                     side="double", flat_shading=True, **pose)
    return None


@contextlib.contextmanager
def _quiet(on: bool = True):
    """Silence stdout (viser's banner and "Server stopped" lines) while ``on``."""
    if not on:
        yield
        return
    with contextlib.redirect_stdout(io.StringIO()):
        yield


def _safe(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", text) or "unnamed"


def _body_node(mjm: mujoco.MjModel, b: int) -> str:
    return f"b{b:02d}_{_safe(mujoco.mj_id2name(mjm, mujoco.mjtObj.mjOBJ_BODY, b) or 'body')}"


def _geom_node(mjm: mujoco.MjModel, g: int) -> str:
    name = mujoco.mj_id2name(mjm, mujoco.mjtObj.mjOBJ_GEOM, g)
    if not name:
        name = mujoco.mjtGeom(int(mjm.geom_type[g])).name.split("_", 1)[1].lower()
    return f"g{g:03d}_{_safe(name)}"


def _foot_size(mjm: mujoco.MjModel) -> tuple[float, float]:
    """(length, width) of a footprint: the largest box geom on a body or geom named like a
    foot or sole, else 0.22 x 0.12 m."""
    best = None
    for g in range(mjm.ngeom):
        if mjm.geom_type[g] != mujoco.mjtGeom.mjGEOM_BOX or mjm.geom_bodyid[g] == 0:
            continue
        names = (mujoco.mj_id2name(mjm, mujoco.mjtObj.mjOBJ_GEOM, g) or "") + \
            (mujoco.mj_id2name(mjm, mujoco.mjtObj.mjOBJ_BODY, int(mjm.geom_bodyid[g])) or "")
        if re.search("foot|sole|ankle", names, re.IGNORECASE):
            s = mjm.geom_size[g]
            cand = (2 * float(max(s[0], s[1])), 2 * float(min(s[0], s[1])))
            if best is None or cand[0] * cand[1] > best[0] * best[1]:
                best = cand
    return best or (0.22, 0.12)


def _footstep_segments(steps: np.ndarray, size: tuple[float, float]) -> np.ndarray:
    """(S, 4) x, y, z, yaw -> line segments (S*5, 2, 3): a rectangle and a heading tick each."""
    L, W = size
    corners = np.array([[L / 2, W / 2], [-L / 2, W / 2], [-L / 2, -W / 2], [L / 2, -W / 2]])
    segs = []
    for x, y, z, yaw in np.asarray(steps, np.float64):
        if not np.all(np.isfinite([x, y, z, yaw])):
            continue
        c, s = np.cos(yaw), np.sin(yaw)
        R = np.array([[c, -s], [s, c]])
        pts = corners @ R.T + [x, y]
        p3 = np.column_stack([pts, np.full(4, z + 0.003)])
        for i in range(4):
            segs.append((p3[i], p3[(i + 1) % 4]))
        segs.append(((x, y, z + 0.003), (x + 0.4 * L * c, y + 0.4 * L * s, z + 0.003)))
    return np.asarray(segs, np.float32).reshape(-1, 2, 3)


def _trail(points: np.ndarray, k: int, n_back: int) -> np.ndarray:
    """Line segments through points[k - n_back .. k] (subsampled to <= _TRAIL_POINTS)."""
    lo = max(0, k - n_back)
    idx = np.unique(np.linspace(lo, k, min(k - lo + 1, _TRAIL_POINTS)).round().astype(int))
    p = np.asarray(points[idx], np.float32)
    p = p[np.all(np.isfinite(p), axis=1)]
    if len(p) < 2:
        p = np.repeat(p[:1] if len(p) else np.zeros((1, 3), np.float32), 2, axis=0)
    return np.stack([p[:-1], p[1:]], axis=1)


def _disc(scene, name, color, radius=0.025, opacity=None):
    return scene.add_cylinder(name, radius=radius, height=0.004, color=color, opacity=opacity,
                              cast_shadow=False)


def _ghost_color(rank: float) -> tuple[int, int, int]:
    """Blue (0) -> red (1) through purple."""
    r = float(np.clip(rank, 0, 1))
    return (int(40 + 200 * r), int(80 - 40 * abs(r - 0.5)), int(240 - 200 * r))


# ---------------------------------------------------------------------------------------------
# the viewer


@dataclasses.dataclass
class _Rollout:
    """Per-frame arrays of one rollout (unbatched)."""

    time: np.ndarray  # (T,)
    xpos: np.ndarray  # (T, nbody, 3)
    xquat: np.ndarray  # (T, nbody, 4)
    com: np.ndarray  # (T, 3)
    contact_pos: np.ndarray  # (T, P, 3)
    contact_force: np.ndarray  # (T, P, 3)
    zmp: np.ndarray | None
    zmp_ref: np.ndarray | None
    com_ref: np.ndarray | None
    footsteps: np.ndarray | None  # (S, 4)


class Viewer:
    """A viser scene of one run file: geometry added once, poses and overlays per frame.

    Args:
      run: arrays from :func:`load_run` / :func:`jaxsim.runfile.read_run`.
      loaded: the compiled model (:class:`jaxsim.load.LoadedModel`).
      server: a ``viser.ViserServer`` to draw into; by default one is started on ``host``:``port``
        (viser moves to the next free port when taken: see :attr:`port`).
      rollout: the rollout shown first (batched runs).
      ghosts: number of other rollouts shown as ghosts at start (batched runs).
      environment_map: image-based lighting from viser's built-in HDRI (embedded in its client,
        no download). Off: the default lights only, much cheaper on software WebGL.

    Attributes:
      server: the ``viser.ViserServer``.
      bodies: body name -> scene handle of that body's frame (``/robot/b07_l_shank``), whose
        ``position``/``wxyz`` are the body's world pose at the current frame.
      frame_slider: the GUI slider of the frame index (setting ``.value`` shows that frame).
      num_frames, batch: T and B (B = 0 for an unbatched run).
    """

    def __init__(self, run: dict, loaded: LoadedModel, *, server=None, host: str = "0.0.0.0",
                 port: int = 8080, verbose: bool = False, rollout: int = 0, ghosts: int = 0,
                 environment_map: bool = True):
        import viser

        self.run = run
        self.loaded = loaded
        self.mjm = mjm = loaded.mjmodel
        self._owns_server = server is None
        self._verbose = verbose
        if server is None:
            with _quiet(not verbose):  # viser prints its banner whatever `verbose` says
                server = viser.ViserServer(host=host, port=port, verbose=verbose)
        self.server = server
        self.scene = self.server.scene
        self._lock = threading.RLock()
        self._stop_event = threading.Event()
        self._play_thread: threading.Thread | None = None
        self._playing = False
        self._play_time = 0.0
        self._from_player = False

        qpos = np.asarray(run["qpos"])
        self.batch = qpos.shape[0] if qpos.ndim == 3 else 0
        self.num_frames = int(qpos.shape[-2])
        self._cache: dict[int, _Rollout] = {}
        self.metrics = rollout_metrics(run, mjm) if self.batch else {}
        self.rollout = int(np.clip(rollout, 0, max(self.batch - 1, 0)))
        self.frame = 0
        self._ghost_ids: list[int] = []
        self._ghost_nodes: list[dict] = []

        total_mass = float(np.sum(mjm.body_mass))
        self._weight = max(total_mass * float(np.linalg.norm(mjm.opt.gravity)), 1e-6)
        self._active_force = 1e-3 * self._weight  # N: a contact point "carries force" above this
        self._foot = _foot_size(mjm)
        fp = np.asarray(run.get("footprint", ()), np.float64).reshape(-1)
        if fp.size >= 2 and np.all(np.isfinite(fp[-2:])) and np.all(fp[-2:] > 0):
            self._foot = (float(fp[-2]), float(fp[-1]))  # walking runs: sole length, width

        self.scene.set_up_direction("+z")
        if not environment_map:
            self.scene.configure_environment_map(None)
        self._add_static_scene()
        self._add_robot()
        self._add_overlays()
        self._add_gui()
        self._set_camera()
        if self.batch and ghosts:
            self.set_ghosts(ghosts)
        self.show_frame(0)

    # -- data -----------------------------------------------------------------------------------

    def _data(self, b: int) -> _Rollout:
        if b in self._cache:
            return self._cache[b]
        run = self.run

        def pick(key):
            if key not in run:
                return None
            a = np.asarray(run[key])
            return a[b] if self.batch and key != "footsteps" else a

        steps = None
        if "footsteps" in run:
            steps = self._per_rollout(run["footsteps"], b)
            if "start_feet" in run:  # walking runs: the feet's poses before the first swing
                start = self._per_rollout(run["start_feet"], b)
                if start.shape[-1:] == (4,):
                    steps = np.concatenate([start, steps])
        xpos, xquat = body_poses(self.mjm, pick("qpos"))
        data = _Rollout(time=np.asarray(pick("time"), np.float64), xpos=xpos, xquat=xquat,
                        com=np.asarray(pick("com"), np.float64),
                        contact_pos=np.asarray(pick("contact_pos"), np.float64),
                        contact_force=np.asarray(pick("contact_force"), np.float64),
                        zmp=pick("zmp"), zmp_ref=pick("zmp_ref"), com_ref=pick("com_ref"),
                        footsteps=steps)
        if len(self._cache) > 64:
            self._cache.pop(next(iter(self._cache)))
        self._cache[b] = data
        return data

    def _per_rollout(self, a, b: int) -> np.ndarray:
        """(S, 4) or (B, S, 4) -> (S, 4) for rollout ``b``."""
        a = np.asarray(a, np.float64)
        return a[b if self.batch else 0] if a.ndim == 3 else a.reshape(-1, a.shape[-1])

    # -- scene ----------------------------------------------------------------------------------

    def _geom_visible(self, g: int) -> bool:
        return int(self.mjm.geom_group[g]) < _HIDDEN_GROUPS_FROM

    def _drawable(self, g: int) -> bool:
        return _geom_rgba(self.mjm, g)[3] > 0 and \
            int(self.mjm.geom_type[g]) != mujoco.mjtGeom.mjGEOM_SDF

    def _add_static_scene(self):
        mjm = self.mjm
        self.scene.add_frame("/terrain", show_axes=False)
        self._hidden_geoms = []  # (handle) of geoms in groups >= 3
        self.terrain = {}
        for g in np.flatnonzero(mjm.geom_bodyid == 0):
            if not self._drawable(g):
                continue
            h = _add_geom(self.scene, f"/terrain/{_geom_node(mjm, g)}", mjm, int(g),
                          visible=self._geom_visible(g))
            if h is not None:
                self.terrain[_geom_node(mjm, g)] = h
                if not self._geom_visible(g):
                    self._hidden_geoms.append(h)
        if not any(mjm.geom_type[g] in (mujoco.mjtGeom.mjGEOM_PLANE, mujoco.mjtGeom.mjGEOM_HFIELD)
                   for g in np.flatnonzero(mjm.geom_bodyid == 0)):
            self.scene.add_grid("/terrain/reference_grid", width=20, height=20, plane="xy",
                                infinite_grid=True, cell_size=0.5, section_size=2.0)

    def _robot_bodies(self) -> list[int]:
        """Bodies (besides the world) with at least one drawable geom."""
        if not hasattr(self, "_robot_body_ids"):
            mjm = self.mjm
            self._robot_body_ids = [
                b for b in range(1, mjm.nbody)
                if any(self._drawable(g) for g in np.flatnonzero(mjm.geom_bodyid == b))]
        return self._robot_body_ids

    def _add_body_tree(self, root: str, *, color=None, opacity=None) -> dict:
        """Frames per body under ``root`` with their geoms as children; returns body -> handle."""
        mjm = self.mjm
        root_handle = self.scene.add_frame(root, show_axes=False)
        handles = {}
        for b in self._robot_bodies():
            node = f"{root}/{_body_node(mjm, b)}"
            handles[b] = self.scene.add_frame(node, show_axes=False)
            for g in np.flatnonzero(mjm.geom_bodyid == b):
                if not self._drawable(g):
                    continue
                visible = self._geom_visible(g)
                if color is not None and not visible:
                    continue  # ghosts: only the default-visible geoms
                h = _add_geom(self.scene, f"{node}/{_geom_node(mjm, g)}", mjm, int(g),
                              color=color, opacity=opacity, visible=visible)
                if h is not None and not visible:
                    self._hidden_geoms.append(h)
        return root_handle, handles

    def _add_robot(self):
        _, self._body_handles = self._add_body_tree("/robot")
        self.bodies = {mujoco.mj_id2name(self.mjm, mujoco.mjtObj.mjOBJ_BODY, b) or
                       _body_node(self.mjm, b): h for b, h in self._body_handles.items()}

    def _add_overlays(self):
        s, run = self.scene, self.run
        self.overlays: dict[str, object] = {}

        def group(name):
            h = s.add_frame(f"/overlay/{name}", show_axes=False)
            self.overlays[name] = h
            return f"/overlay/{name}"

        s.add_frame("/overlay", show_axes=False)
        self._time_label = s.add_label("/overlay/time", "t = 0.000 s", anchor="bottom-center",
                                       font_screen_scale=1.2)
        o = group("com")
        self._com = s.add_icosphere(f"{o}/marker", radius=0.03, color=_C_COM, cast_shadow=False)
        self._com_ground = _disc(s, f"{o}/ground", _C_COM, radius=0.02)
        self._com_trail = s.add_line_segments(f"{o}/trail", np.zeros((1, 2, 3)), _C_COM,
                                              thickness=0.006)
        self._com_ref = self._zmp = self._zmp_ref = None
        if "com_ref" in run:
            o = group("com_ref")
            self._com_ref = s.add_icosphere(f"{o}/marker", radius=0.032, color=_C_COM_REF,
                                            opacity=0.55, cast_shadow=False)
            self._com_ref_trail = s.add_line_segments(f"{o}/trail", np.zeros((1, 2, 3)),
                                                      _C_COM_REF, thickness=0.005)
        if "zmp" in run:
            o = group("zmp")
            self._zmp = _disc(s, f"{o}/marker", _C_ZMP, radius=0.03)
            self._zmp_trail = s.add_line_segments(f"{o}/trail", np.zeros((1, 2, 3)), _C_ZMP,
                                                  thickness=0.006)
        if "zmp_ref" in run:
            o = group("zmp_ref")
            self._zmp_ref = _disc(s, f"{o}/marker", _C_ZMP_REF, radius=0.035, opacity=0.55)
            self._zmp_ref_trail = s.add_line_segments(f"{o}/trail", np.zeros((1, 2, 3)),
                                                      _C_ZMP_REF, thickness=0.005)
        o = group("support")
        self._support = s.add_line_segments(f"{o}/polygon", np.zeros((1, 2, 3)), _C_SUPPORT,
                                            thickness=0.008)
        o = group("forces")
        self._forces = s.add_arrows(f"{o}/arrows", np.zeros((1, 2, 3)), _C_FORCE,
                                    shaft_radius=0.006, head_radius=0.015, head_length=0.03)
        self._steps = None
        if "footsteps" in run:
            group("footsteps")
            self._draw_footsteps()
        self.force_scale = 0.6 / self._weight  # m per N: the robot's weight is 0.6 m long
        self.trail_seconds = 2.0

    def _draw_footsteps(self):
        steps = self._data(self.rollout).footsteps
        segs = _footstep_segments(steps, self._foot) if steps is not None else np.zeros((0, 2, 3))
        if len(segs) == 0:
            segs = np.zeros((1, 2, 3), np.float32)
        if self._steps is not None:
            self._steps.points = segs
        else:
            self._steps = self.scene.add_line_segments("/overlay/footsteps/plan", segs, _C_STEPS,
                                                       thickness=0.008)

    def _set_camera(self):
        d = self._data(self.rollout)
        pts = d.xpos[0, self._robot_bodies()] if self._robot_bodies() else d.com[:1]
        center = d.com[0] if np.all(np.isfinite(d.com[0])) else pts.mean(axis=0)
        extent = float(np.ptp(pts, axis=0).max()) if len(pts) > 1 else 1.0
        dist = 1.5 * max(extent, 0.8)
        self.server.initial_camera.look_at = tuple(center)
        self.server.initial_camera.position = tuple(center + dist * np.array([0.8, -1.0, 0.35]))

    # -- GUI ------------------------------------------------------------------------------------

    def _add_gui(self):
        gui = self.server.gui
        T = self.num_frames
        with gui.add_folder("Playback"):
            self.frame_slider = gui.add_slider("frame", 0, max(T - 1, 1), 1, 0)
            self.time_text = gui.add_text("time [s]", "0.000", disabled=True)
            self.play_button = gui.add_button("Play", icon="player-play")
            self.step_buttons = gui.add_button_group("step", ("◀ back", "forward ▶"))
            self.speed_slider = gui.add_slider("speed ×", 0.05, 4.0, 0.05, 1.0)
            self.loop_checkbox = gui.add_checkbox("loop", True)
        self.frame_slider.on_update(lambda _: self._on_slider())
        self.play_button.on_click(lambda _: self.pause() if self._playing else self.play())
        self.step_buttons.on_click(lambda e: self.step(-1 if "back" in e.target.value else 1))

        with gui.add_folder("Overlays"):
            self.overlay_checkboxes = {}
            labels = {"com": "CoM + trail (red)", "com_ref": "CoM reference (orange)",
                      "zmp": "ZMP + trail (green)", "zmp_ref": "ZMP reference (blue)",
                      "support": "support polygon (cyan)", "forces": "contact forces (magenta)",
                      "footsteps": "footstep plan (yellow)"}
            for key, label in labels.items():
                if key in self.overlays:
                    cb = gui.add_checkbox(label, True)
                    cb.on_update(lambda e, k=key: self.set_overlay(k, e.target.value))
                    self.overlay_checkboxes[key] = cb
            self.time_label_checkbox = gui.add_checkbox("time label", True)
            self.time_label_checkbox.on_update(
                lambda e: setattr(self._time_label, "visible", e.target.value))
            self.force_slider = gui.add_slider("force scale [mm/N]", 0.01, 5.0, 0.01,
                                               float(np.clip(1e3 * self.force_scale, 0.01, 5.0)))
            self.force_slider.on_update(lambda e: self._set_force_scale(e.target.value / 1e3))
            self.trail_slider = gui.add_slider("trail [s]", 0.0, 10.0, 0.1, self.trail_seconds)
            self.trail_slider.on_update(lambda e: self._set_trail(e.target.value))
            hidden = gui.add_checkbox("geom groups 3-5", False)
            hidden.on_update(lambda e: self._show_hidden(e.target.value))

        if self.batch:
            names = list(self.metrics)
            with gui.add_folder("Rollouts"):
                self.rollout_slider = gui.add_slider("rollout", 0, max(self.batch - 1, 1), 1,
                                                     self.rollout)
                self.metric_dropdown = gui.add_dropdown("metric", names, initial_value=names[0])
                self.pick_buttons = gui.add_button_group("pick by metric", ("min", "max"))
                self.ghost_slider = gui.add_slider("ghosts", 0, min(self.batch - 1, _MAX_GHOSTS)
                                                   or 1, 1, 0)
                self.metric_text = gui.add_markdown(self._metric_markdown())
            self.rollout_slider.on_update(lambda e: self.set_rollout(int(e.target.value)))
            self.pick_buttons.on_click(lambda e: self.pick(self.metric_dropdown.value,
                                                           e.target.value))
            self.ghost_slider.on_update(lambda e: self.set_ghosts(int(e.target.value)))
            self.metric_dropdown.on_update(lambda e: self.set_ghosts(len(self._ghost_ids)))

    def _metric_markdown(self) -> str:
        b = self.rollout
        rows = [f"| {k} | {v[b]:.4g} |" for k, v in self.metrics.items()]
        return f"**rollout {b}** of {self.batch}\n\n| metric | value |\n|---|---|\n" + \
            "\n".join(rows)

    def _on_slider(self):
        k = int(self.frame_slider.value)
        if not self._from_player:
            d = self._data(self.rollout)
            self._play_time = float(d.time[min(k, self.num_frames - 1)])
        self.show_frame(k)

    def _show_hidden(self, on: bool):
        for h in self._hidden_geoms:
            h.visible = on

    def set_overlay(self, name: str, on: bool) -> None:
        """Show or hide an overlay: ``com``, ``com_ref``, ``zmp``, ``zmp_ref``, ``support``,
        ``forces``, ``footsteps`` (those present in the run)."""
        self.overlays[name].visible = bool(on)

    def _set_force_scale(self, scale: float):
        self.force_scale = float(scale)
        self.show_frame(self.frame)

    def _set_trail(self, seconds: float):
        self.trail_seconds = float(seconds)
        self.show_frame(self.frame)

    # -- frames ---------------------------------------------------------------------------------

    def show_frame(self, k: int) -> None:
        """Show saved step ``k`` (clamped to [0, T-1]): body poses of the rollout and its ghosts,
        overlays and the time label. Only poses/overlay data are sent, never geometry."""
        with self._lock:
            k = int(np.clip(k, 0, self.num_frames - 1))
            self.frame = k
            d = self._data(self.rollout)
            with self.server.atomic():
                for b, h in self._body_handles.items():
                    h.position = d.xpos[k, b]
                    h.wxyz = d.xquat[k, b]
                for ghost in self._ghost_nodes:
                    gd = self._data(ghost["rollout"])
                    for b, h in ghost["bodies"].items():
                        h.position = gd.xpos[k, b]
                        h.wxyz = gd.xquat[k, b]
                self._update_overlays(d, k)
            if self.frame_slider.value != k:
                self.frame_slider.value = k
            self.time_text.value = f"{d.time[k]:.3f}"

    def _ground_z(self, d: _Rollout, k: int) -> float:
        f = np.linalg.norm(d.contact_force[k], axis=-1)
        on = (f > self._active_force) & np.all(np.isfinite(d.contact_pos[k]), axis=-1)
        return float(np.mean(d.contact_pos[k][on, 2])) if on.any() else 0.0

    def _update_overlays(self, d: _Rollout, k: int):
        t = d.time
        dt = float(np.median(np.diff(t))) if len(t) > 1 else 1.0
        n_back = round(self.trail_seconds / max(dt, 1e-9))
        zg = self._ground_z(d, k)
        com = d.com[k]
        ok = np.all(np.isfinite(com))
        if ok:
            self._com.position = com
            self._com_ground.position = (com[0], com[1], zg + 0.002)
        self._com_trail.points = _trail(d.com, k, n_back)
        top = d.xpos[k, self._robot_bodies(), 2].max() if self._robot_bodies() else com[2]
        label = f"t = {t[k]:.3f} s" + (f"   rollout {self.rollout}" if self.batch else "")
        self._time_label.text = label
        self._time_label.position = (com[0], com[1], top + 0.35) if ok else (0.0, 0.0, 1.0)
        if self._com_ref is not None:
            if np.all(np.isfinite(d.com_ref[k])):
                self._com_ref.position = d.com_ref[k]
            self._com_ref_trail.points = _trail(d.com_ref, k, n_back)
        for marker, xy, trail in ((self._zmp, d.zmp, "_zmp_trail"),
                                  (self._zmp_ref, d.zmp_ref, "_zmp_ref_trail")):
            if marker is None:
                continue
            p3 = np.column_stack([np.asarray(xy, np.float64), np.full(len(xy), zg + 0.004)])
            if np.all(np.isfinite(p3[k])):
                marker.position = p3[k]
            getattr(self, trail).points = _trail(p3, k, n_back)
        # support polygon and contact forces
        pos, frc = d.contact_pos[k], d.contact_force[k]
        fn = np.linalg.norm(frc, axis=-1)
        on = (fn > self._active_force) & np.all(np.isfinite(pos), axis=-1) & \
            np.all(np.isfinite(frc), axis=-1)
        if on.any():
            p = pos[on]
            hull = p[convex_hull_xy(p[:, :2])]
            z = np.full((len(hull), 1), float(np.mean(p[:, 2])) + 0.003)
            h3 = np.hstack([hull[:, :2], z])
            segs = np.stack([h3, np.roll(h3, -1, axis=0)], axis=1)
            self._support.points = segs.astype(np.float32)
            self._support.visible = True
            arrows = np.stack([p, p + frc[on] * self.force_scale], axis=1)
            self._forces.points = arrows.astype(np.float32)
            self._forces.visible = True
        else:
            self._support.visible = False
            self._forces.visible = False

    def step(self, n: int = 1) -> None:
        """Pause and move ``n`` saved steps (negative: back); wraps when ``loop`` is on."""
        self.pause()
        k = self.frame + n
        if self.loop_checkbox.value:
            k %= self.num_frames
        self.frame_slider.value = int(np.clip(k, 0, self.num_frames - 1))

    # -- playback -------------------------------------------------------------------------------

    def play(self) -> None:
        """Start real-time playback (times ``speed``) from the current frame."""
        d = self._data(self.rollout)
        if self.frame >= self.num_frames - 1:
            self.frame_slider.value = 0
        self._play_time = float(d.time[self.frame])
        self._playing = True
        self.play_button.label, self.play_button.icon = "Pause", "player-pause"
        if self._play_thread is None or not self._play_thread.is_alive():
            self._play_thread = threading.Thread(target=self._play_loop, daemon=True,
                                                 name="jaxsim-viewer-playback")
            self._play_thread.start()

    def pause(self) -> None:
        """Stop playback at the current frame."""
        self._playing = False
        self.play_button.label, self.play_button.icon = "Play", "player-play"

    @property
    def playing(self) -> bool:
        return self._playing

    def _play_loop(self):
        last = time.perf_counter()
        while not self._stop_event.wait(1 / 60):
            now = time.perf_counter()
            if not self._playing:
                last = now
                continue
            d = self._data(self.rollout)
            self._play_time += (now - last) * float(self.speed_slider.value)
            last = now
            if self._play_time > d.time[-1]:
                if self.loop_checkbox.value:
                    self._play_time = float(d.time[0])
                else:
                    self._play_time = float(d.time[-1])
                    self.pause()
            k = int(np.clip(np.searchsorted(d.time, self._play_time, side="right") - 1,
                            0, self.num_frames - 1))
            if k != self.frame:
                self._from_player = True
                try:
                    self.frame_slider.value = k
                finally:
                    self._from_player = False

    # -- batches --------------------------------------------------------------------------------

    def set_rollout(self, b: int) -> None:
        """Show rollout ``b`` of a batched run (the ghosts are re-chosen around it)."""
        if not self.batch:
            return
        with self._lock:
            self.rollout = int(np.clip(b, 0, self.batch - 1))
            if int(self.rollout_slider.value) != self.rollout:
                self.rollout_slider.value = self.rollout
            if self._steps is not None:
                self._draw_footsteps()
            self.metric_text.content = self._metric_markdown()
            if self._ghost_ids:
                self.set_ghosts(len(self._ghost_ids))
            self.show_frame(self.frame)

    def pick(self, metric: str, which: str = "min") -> int:
        """Select the rollout with the smallest (``which="min"``) or largest value of ``metric``
        (a key of :attr:`metrics`); returns its index."""
        v = self.metrics[metric]
        if np.all(np.isnan(v)):
            return self.rollout
        b = int(np.nanargmin(v) if which == "min" else np.nanargmax(v))
        self.set_rollout(b)
        return b

    def ghost_indices(self, n: int, metric: str | None = None) -> list[int]:
        """``n`` rollouts other than the selected one, spread evenly over the ranking by
        ``metric`` (default: the GUI's metric)."""
        if not self.batch or n <= 0:
            return []
        metric = metric or (self.metric_dropdown.value if hasattr(self, "metric_dropdown")
                            else next(iter(self.metrics)))
        v = np.nan_to_num(self.metrics[metric], nan=np.inf)
        order = [int(i) for i in np.argsort(v, kind="stable") if i != self.rollout]
        n = min(n, len(order))
        pick = np.unique(np.linspace(0, len(order) - 1, n).round().astype(int))
        return [order[i] for i in pick]

    def set_ghosts(self, ghosts) -> None:
        """Show other rollouts as translucent ghosts: a count (spread over the GUI's metric
        ranking, see :meth:`ghost_indices`) or an explicit list of rollout indices. Ghost
        geometry is added here (on request), never per frame."""
        if not self.batch:
            return
        with self._lock:
            ids = self.ghost_indices(int(ghosts)) if np.isscalar(ghosts) else \
                [int(i) for i in ghosts if 0 <= int(i) < self.batch and int(i) != self.rollout]
            ids = ids[:_MAX_GHOSTS]
            if ids == self._ghost_ids:
                return
            for ghost in self._ghost_nodes:
                ghost["handle"].remove()  # removes its body frames and geoms too
            self._ghost_nodes = []
            metric = self.metrics[self.metric_dropdown.value] if hasattr(
                self, "metric_dropdown") else next(iter(self.metrics.values()))
            ranks = np.argsort(np.argsort(np.nan_to_num(metric, nan=np.inf), kind="stable"))
            for j, b in enumerate(ids):
                root = f"/ghost{j:02d}_rollout{b}"
                color = _ghost_color(ranks[b] / max(self.batch - 1, 1))
                handle, bodies = self._add_body_tree(root, color=color, opacity=0.35)
                self._ghost_nodes.append({"root": root, "rollout": b, "bodies": bodies,
                                          "handle": handle})
            self._ghost_ids = ids
            if hasattr(self, "ghost_slider") and int(self.ghost_slider.value) != len(ids):
                self.ghost_slider.value = len(ids)
            if self._ghost_nodes:
                self.show_frame(self.frame)

    # -- lifetime -------------------------------------------------------------------------------

    @property
    def port(self) -> int:
        return self.server.get_port()

    @property
    def url(self) -> str:
        host = self.server.get_host()
        host = "localhost" if host in ("0.0.0.0", "::", "") else host
        return f"http://{host}:{self.port}"

    def stop(self) -> None:
        """Stop playback and, when the viewer started it, the viser server."""
        self._playing = False
        self._stop_event.set()
        if self._play_thread is not None:
            self._play_thread.join(timeout=2.0)
        if self._owns_server:
            with _quiet(not self._verbose):
                self.server.stop()


# ---------------------------------------------------------------------------------------------
# export


def _atomic_write(path: Path, data: bytes | str) -> Path:
    payload = data.encode() if isinstance(data, str) else data
    return atomic_write(path, lambda tmp: Path(tmp).write_bytes(payload))


def _free_port() -> int:
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def export(run, viser_path=None, html_path=None, *, model: str | None = None,
           rollout: int = 0, ghosts: int | None = None, loaded: LoadedModel | None = None,
           dark_mode: bool = False, environment_map: bool = True) -> dict[str, Path]:
    """Record the whole playback of a run: one frame per saved step, in real time.

    The scene (geometry, overlays, the first frame) is the recording's start; each later
    saved step ``k`` comes after a sleep of ``time[k] - time[k-1]`` and holds only that
    frame's pose and overlay updates.

    Args:
      run: path of a run file, or its arrays (then ``loaded`` or ``model`` gives the model).
      viser_path: write the ``.viser`` recording here.
      html_path: write a self-contained ``.html`` page playing it offline here.
      model: model overriding the run's ``model_xml``.
      rollout: the rollout recorded (batched runs).
      ghosts: other rollouts recorded as ghosts (batched runs; default min(B - 1, 7)).
      dark_mode: dark page background for the HTML.
      environment_map: see :class:`Viewer`.

    Returns:
      ``{"viser": path, "html": path}`` for the files written. Files are written atomically.
    """
    if viser_path is None and html_path is None:
        raise InputError("export: give viser_path and/or html_path")
    if isinstance(run, (str, os.PathLike)):
        run, loaded = load_run(run, model)
    elif loaded is None:
        loaded = load_mjmodel(model) if model else load_mjmodel_from_xml_string(run["model_xml"])
    batch = np.asarray(run["qpos"]).shape[0] if np.ndim(run["qpos"]) == 3 else 0
    if ghosts is None:
        ghosts = min(batch - 1, 7) if batch else 0
    viewer = Viewer(run, loaded, host="127.0.0.1", port=_free_port(), rollout=rollout,
                    ghosts=ghosts, environment_map=environment_map)
    try:
        serializers = {}
        with viewer.server.atomic():
            for kind, p in (("viser", viser_path), ("html", html_path)):
                if p is not None:
                    serializers[kind] = viewer.server.get_scene_serializer()
        t = viewer._data(viewer.rollout).time
        for k in range(1, viewer.num_frames):
            for ser in serializers.values():
                ser.insert_sleep(max(float(t[k] - t[k - 1]), 0.0))
            viewer.show_frame(k)
        out = {}
        if "viser" in serializers:
            out["viser"] = _atomic_write(Path(viser_path), serializers["viser"].serialize())
        if "html" in serializers:
            out["html"] = _atomic_write(Path(html_path),
                                        serializers["html"].as_html(dark_mode=dark_mode))
        return out
    finally:
        viewer.stop()


def read_recording(source) -> dict:
    """Decode a ``.viser`` recording (path or bytes), or the one embedded in an exported HTML.

    Returns:
      ``{"durationSeconds": float, "messages": [(time_s, message_dict), ...],
      "viserVersion": str, "frames": [time_s, ...]}`` where ``frames`` lists the distinct
      message times (the first is the initial scene).
    """
    import msgspec.msgpack
    import zstandard

    if isinstance(source, (bytes, bytearray)):
        data = bytes(source)
    else:
        path = Path(source)
        if path.suffix.lower() in (".html", ".htm"):
            m = re.search(r'__VISER_EMBED_DATA__="([A-Za-z0-9+/=]+)"', path.read_text())
            if not m:
                raise InputError(f"{path}: no embedded viser recording found")
            data = base64.b64decode(m.group(1))
        else:
            data = path.read_bytes()
    size = int.from_bytes(data[:8], "little")
    inner = zstandard.ZstdDecompressor().decompress(data[8:], max_output_size=size)
    n = int.from_bytes(inner[:8], "little")
    payload = msgspec.msgpack.decode(inner[8:8 + n])
    payload["frames"] = sorted({float(t) for t, _ in payload["messages"]})
    return payload


# ---------------------------------------------------------------------------------------------
# serving


def serve_recording(path, host: str = "0.0.0.0", port: int = 8080):
    """Serve viser's client and a ``.viser`` recording over HTTP (a background thread).

    Open ``http://localhost:PORT/?playbackPath=/recording.viser``. Returns the
    ``http.server.ThreadingHTTPServer`` (call ``shutdown()`` to stop); the port moves up when
    taken.
    """
    import viser

    path = Path(path)
    if not path.is_file():
        raise RunFileError(f"recording not found: {path}")
    client = (Path(viser.__file__).parent / "client" / "build" / "index.html").read_bytes()
    recording = path.read_bytes()

    class Handler(http.server.BaseHTTPRequestHandler):
        def do_GET(self):
            route = self.path.split("?", 1)[0]
            if route in ("/", "/index.html"):
                body, ctype = client, "text/html; charset=utf-8"
            elif route == "/recording.viser":
                body, ctype = recording, "application/octet-stream"
            else:
                self.send_error(404)
                return
            self.send_response(200)
            self.send_header("Content-Type", ctype)
            self.send_header("Content-Length", str(len(body)))
            self.end_headers()
            self.wfile.write(body)

        def log_message(self, *args):
            pass

    for attempt in range(port, port + 50):
        try:
            httpd = http.server.ThreadingHTTPServer((host, attempt), Handler)
            break
        except OSError:
            continue
    else:
        raise OSError(f"no free port in {port}..{port + 49}")
    threading.Thread(target=httpd.serve_forever, daemon=True, name="jaxsim-viser-file").start()
    return httpd


def view_command(run, model: str | None = None, port: int = 8080, export_path=None,
                 html_path=None, host: str = "0.0.0.0") -> int:
    """``jaxsim view``: export (and return) when ``export_path``/``html_path`` are given, else
    serve until Ctrl-C. A ``.viser`` file is served as a recording playback."""
    import sys

    if Path(run).suffix.lower() == ".viser":
        if export_path or html_path or model:
            raise RunFileError(f"{run}: a .viser recording is only played (no --model, "
                               "--export or --html)")
        httpd = serve_recording(run, host=host, port=port)
        print(f"jaxsim view: playing {run} at "
              f"http://localhost:{httpd.server_address[1]}/?playbackPath=/recording.viser "
              "(Ctrl-C to stop)", flush=True)
        try:
            _wait_for_interrupt()
        finally:
            httpd.shutdown()
        return 0

    for p, ext in ((export_path, ".viser"), (html_path, ".html")):
        if p is not None and Path(p).suffix.lower() != ext:
            raise RunFileError(f"{p}: expected a {ext} file name")
    data, loaded = load_run(run, model)
    if export_path or html_path:
        written = export(data, export_path, html_path, loaded=loaded)
        T = np.asarray(data["time"]).shape[-1]
        for kind, p in written.items():
            print(f"jaxsim view: wrote {p} ({kind}, {T} frames, "
                  f"{p.stat().st_size / 1e6:.2f} MB)", file=sys.stderr)
        return 0
    viewer = Viewer(data, loaded, host=host, port=port)
    print(f"jaxsim view: serving {run} at {viewer.url} (Ctrl-C to stop)", flush=True)
    try:
        _wait_for_interrupt()
    finally:
        viewer.stop()
    return 0


def _wait_for_interrupt() -> None:
    """Block until Ctrl-C or SIGTERM (both end the server cleanly)."""
    import signal

    def on_term(*_):
        raise KeyboardInterrupt

    main = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGTERM, on_term) if main else None
    try:
        while True:
            time.sleep(3600)
    except KeyboardInterrupt:
        pass
    finally:
        if main:
            signal.signal(signal.SIGTERM, previous)
