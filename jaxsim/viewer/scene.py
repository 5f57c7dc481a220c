"""The model's geometry in a viser scene: geoms, meshes, body trees, terrain, camera.

Geometry is added once. A body tree is one viser frame per body (named by
:func:`body_node_name`) with that body's geoms as children at their body-local poses (named by
:func:`geom_node_name`), so setting a body frame's world pose moves its geoms exactly as in
MuJoCo. Positions are in metres, world frame (+z up); orientations are wxyz quaternions.
"""

from __future__ import annotations

import dataclasses
import re

import mujoco
import numpy as np

__all__ = [
    "BodyTree",
    "DEFAULT_RGBA",
    "Ground",
    "HIDDEN_GROUPS_FROM",
    "TerrainNodes",
    "add_body_tree",
    "add_geom",
    "add_terrain",
    "body_node_name",
    "camera_pose",
    "capsule_mesh",
    "foot_size",
    "geom_drawable",
    "geom_node_name",
    "geom_rgba",
    "geom_shown",
    "hfield_mesh",
    "rgb255",
    "robot_body_ids",
    "safe_name",
]

DEFAULT_RGBA = np.array([0.5, 0.5, 0.5, 1.0], dtype=np.float32)  # MuJoCo's default geom rgba
HIDDEN_GROUPS_FROM = 3  # MuJoCo's viewer shows geom groups 0, 1, 2 by default


# ---------------------------------------------------------------------------------------------
# names and colours


def safe_name(text: str) -> str:
    """``text`` with every run of characters other than ``A-Za-z0-9_.-`` replaced by ``_``."""
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", text) or "unnamed"


def body_node_name(mjm: mujoco.MjModel, b: int) -> str:
    """Scene node name (one path component) of body ``b``'s frame: ``b07_l_shank``."""
    return f"b{b:02d}_{safe_name(mujoco.mj_id2name(mjm, mujoco.mjtObj.mjOBJ_BODY, b) or 'body')}"


def geom_node_name(mjm: mujoco.MjModel, g: int) -> str:
    """Scene node name (one path component) of geom ``g``: ``g012_torso``, or the geom type for
    unnamed geoms (``g013_capsule``)."""
    name = mujoco.mj_id2name(mjm, mujoco.mjtObj.mjOBJ_GEOM, g)
    if not name:
        name = mujoco.mjtGeom(int(mjm.geom_type[g])).name.split("_", 1)[1].lower()
    return f"g{g:03d}_{safe_name(name)}"


def geom_rgba(mjm: mujoco.MjModel, g: int) -> np.ndarray:
    """RGBA in [0, 1] of geom ``g``: ``geom_rgba``, or its material's colour when the geom keeps
    MuJoCo's default rgba."""
    rgba = np.asarray(mjm.geom_rgba[g], dtype=np.float32)
    mat = int(mjm.geom_matid[g])
    if mat >= 0 and np.allclose(rgba, DEFAULT_RGBA):
        rgba = np.asarray(mjm.mat_rgba[mat], dtype=np.float32)
    return rgba


def rgb255(rgba) -> tuple[int, int, int]:
    """The RGB part of an RGB(A) colour in [0, 1] as integers 0-255."""
    return tuple(round(255 * float(np.clip(c, 0, 1))) for c in rgba[:3])


def geom_shown(mjm: mujoco.MjModel, g: int) -> bool:
    """Whether geom ``g`` is shown by default: groups 0-2, as in MuJoCo's viewer."""
    return int(mjm.geom_group[g]) < HIDDEN_GROUPS_FROM


def geom_drawable(mjm: mujoco.MjModel, g: int) -> bool:
    """Whether geom ``g`` is drawn at all: not fully transparent and not an SDF."""
    return geom_rgba(mjm, g)[3] > 0 and int(mjm.geom_type[g]) != mujoco.mjtGeom.mjGEOM_SDF


def robot_body_ids(mjm: mujoco.MjModel) -> list[int]:
    """Bodies (besides the world) with at least one drawable geom, in body order."""
    return [b for b in range(1, mjm.nbody)
            if any(geom_drawable(mjm, g) for g in np.flatnonzero(mjm.geom_bodyid == b))]


# ---------------------------------------------------------------------------------------------
# meshes


def capsule_mesh(radius: float, half_length: float,
                 sections: int = 24) -> tuple[np.ndarray, np.ndarray]:
    """Triangle mesh of a capsule along z, centred at the origin.

    Args:
      radius: m.
      half_length: half-length of the cylinder part, m (the capsule spans
        ``+-(half_length + radius)`` in z).
      sections: vertices per ring.

    Returns:
      ``(vertices (V, 3) float32 in m, faces (F, 3) uint32)``, faces counter-clockwise seen from
      outside.
    """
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


def hfield_mesh(mjm: mujoco.MjModel, h: int) -> tuple[np.ndarray, np.ndarray]:
    """Top surface of height field ``h`` as a triangle mesh.

    Returns:
      ``(vertices (nrow * ncol, 3) float32, faces (F, 3) uint32)`` in m, in the frame of a geom
      using the height field (x, y spanning ``+-hfield_size[:2]``, z = elevation x
      ``hfield_size[2]``).
    """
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


# ---------------------------------------------------------------------------------------------
# scene nodes


def add_geom(scene, name: str, mjm: mujoco.MjModel, g: int, *, color=None, opacity=None,
             visible: bool = True):
    """Add geom ``g`` as scene node ``name`` at its body-local pose (``geom_pos``/``geom_quat``).

    Args:
      scene: a ``viser.SceneApi`` (``server.scene``).
      name: the node's full path (``/robot/b01_torso/g000_torso``).
      mjm: compiled model.
      g: the geom.
      color: RGB 0-255 overriding the model colour (:func:`geom_rgba`).
      opacity: in [0, 1], overriding the model's alpha (None: the model's; opaque at alpha 1).
      visible: whether the node starts visible.

    Returns:
      The viser handle, or None for geom types without a shape here (SDF). World planes become
      a grid floor (20 x 20 m when infinite), height fields and capsules triangle meshes, meshes
      the model's own vertices and faces (``add_mesh_simple``, never Draco-compressed GLB).
    """
    rgba = geom_rgba(mjm, g)
    rgb = rgb255(rgba) if color is None else tuple(color)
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
        verts, faces = capsule_mesh(float(size[0]), float(size[1]))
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
        verts, faces = hfield_mesh(mjm, int(mjm.geom_dataid[g]))
        return scene.add_mesh_simple(name, verts, faces, color=rgb, opacity=opacity,
                                     side="double", flat_shading=True, **pose)
    return None


@dataclasses.dataclass
class BodyTree:
    """The scene nodes of one copy of the robot.

    Attributes:
      root: handle of the tree's root frame (removing it removes the whole tree).
      bodies: body id -> handle of that body's frame; its ``position``/``wxyz`` are the body's
        world pose (m, wxyz).
      hidden: handles of the geoms added hidden (groups 3-5).
    """

    root: object
    bodies: dict[int, object]
    hidden: list


def add_body_tree(scene, mjm: mujoco.MjModel, root: str, *, bodies=None, color=None,
                  opacity=None) -> BodyTree:
    """Add one frame per body under ``root`` (``{root}/{body_node_name}``) with its drawable
    geoms as children (``.../{geom_node_name}``), all body frames at the world origin.

    Args:
      scene: a ``viser.SceneApi``.
      mjm: compiled model.
      root: path of the tree's root frame (``/robot``).
      bodies: the body ids to add (default :func:`robot_body_ids`).
      color: RGB 0-255 for every geom (ghosts); then geoms hidden by default are left out.
      opacity: in [0, 1] for every geom (None: the model's).
    """
    root_handle = scene.add_frame(root, show_axes=False)
    handles, hidden = {}, []
    for b in robot_body_ids(mjm) if bodies is None else bodies:
        node = f"{root}/{body_node_name(mjm, b)}"
        handles[b] = scene.add_frame(node, show_axes=False)
        for g in np.flatnonzero(mjm.geom_bodyid == b):
            if not geom_drawable(mjm, g):
                continue
            visible = geom_shown(mjm, g)
            if color is not None and not visible:
                continue  # ghosts: only the default-visible geoms
            h = add_geom(scene, f"{node}/{geom_node_name(mjm, g)}", mjm, int(g), color=color,
                         opacity=opacity, visible=visible)
            if h is not None and not visible:
                hidden.append(h)
    return BodyTree(root=root_handle, bodies=handles, hidden=hidden)


@dataclasses.dataclass
class TerrainNodes:
    """The scene nodes of the world body's geoms.

    Attributes:
      geoms: :func:`geom_node_name` -> handle, under ``/terrain``.
      hidden: handles of the geoms added hidden (groups 3-5).
    """

    geoms: dict[str, object]
    hidden: list


def add_terrain(scene, mjm: mujoco.MjModel) -> TerrainNodes:
    """Add the world body's drawable geoms under ``/terrain`` (planes as a grid floor, boxes as
    steps, height fields as meshes), at their world poses. A model without a plane or height
    field gets an infinite reference grid at z = 0 (``/terrain/reference_grid``)."""
    scene.add_frame("/terrain", show_axes=False)
    geoms, hidden = {}, []
    world = np.flatnonzero(mjm.geom_bodyid == 0)
    for g in world:
        if not geom_drawable(mjm, g):
            continue
        name = geom_node_name(mjm, g)
        h = add_geom(scene, f"/terrain/{name}", mjm, int(g), visible=geom_shown(mjm, g))
        if h is not None:
            geoms[name] = h
            if not geom_shown(mjm, g):
                hidden.append(h)
    if not any(mjm.geom_type[g] in (mujoco.mjtGeom.mjGEOM_PLANE, mujoco.mjtGeom.mjGEOM_HFIELD)
               for g in world):
        scene.add_grid("/terrain/reference_grid", width=20, height=20, plane="xy",
                       infinite_grid=True, cell_size=0.5, section_size=2.0)
    return TerrainNodes(geoms=geoms, hidden=hidden)


class Ground:
    """Height of the drawn terrain (the world body's drawable geoms) under world xy points.

    A vertical ray is cast down onto every such geom (``mju_rayGeom``, ``mj_rayHfield``,
    ``mj_rayMesh``); the highest hit is the ground. Robot bodies are never hit.

    Args:
      mjm: compiled model.
    """

    def __init__(self, mjm: mujoco.MjModel):
        self.mjm = mjm
        self._d = mujoco.MjData(mjm)
        mujoco.mj_kinematics(mjm, self._d)  # world geoms' poses (static)
        self.geoms = [int(g) for g in np.flatnonzero(mjm.geom_bodyid == 0)
                      if geom_drawable(mjm, g)]
        tops = [self._d.geom_xpos[g, 2] + mjm.geom_rbound[g] for g in self.geoms]
        self._z_top = float(max(tops, default=0.0)) + 1.0

    def height(self, xy) -> np.ndarray:
        """Ground height (m, world z) under each point.

        Args:
          xy: (..., 2) world x, y in m.

        Returns:
          (...,) the highest terrain surface under each point; nan where no terrain geom lies
          under it (or the point is not finite).
        """
        mjm, d = self.mjm, self._d
        xy = np.asarray(xy, np.float64)
        flat = xy.reshape(-1, 2)
        out = np.full(len(flat), np.nan)
        down = np.array([0.0, 0.0, -1.0])
        G = mujoco.mjtGeom
        for i, (x, y) in enumerate(flat):
            if not (np.isfinite(x) and np.isfinite(y)):
                continue
            pnt = np.array([x, y, self._z_top])
            best = np.inf
            for g in self.geoms:
                t = int(mjm.geom_type[g])
                if t == G.mjGEOM_HFIELD:
                    dist = mujoco.mj_rayHfield(mjm, d, g, pnt, down)
                elif t == G.mjGEOM_MESH:
                    dist = mujoco.mj_rayMesh(mjm, d, g, pnt, down)
                else:
                    dist = mujoco.mju_rayGeom(d.geom_xpos[g], d.geom_xmat[g], mjm.geom_size[g],
                                              pnt, down, t)
                if 0 <= dist < best:
                    best = dist
            if np.isfinite(best):
                out[i] = self._z_top - best
        return out.reshape(xy.shape[:-1])


def foot_size(mjm: mujoco.MjModel) -> tuple[float, float]:
    """(length, width) in m of a footprint: the largest box geom on a body or geom named like a
    foot, sole or ankle (length along its longer horizontal axis), else 0.22 x 0.12 m."""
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


def camera_pose(points: np.ndarray, center=None) -> tuple[np.ndarray, np.ndarray]:
    """An initial camera looking at the robot from the front-right, slightly above.

    Args:
      points: (N, 3) world positions (m) of the robot's bodies at the first frame.
      center: the point looked at (m, world; default the mean of ``points``), e.g. the CoM.

    Returns:
      ``(position, look_at)`` (3,) each, m, world frame; the distance is 1.5 x the robot's
      largest extent (at least 0.8 m).
    """
    pts = np.asarray(points, np.float64).reshape(-1, 3)
    look = pts.mean(axis=0) if center is None or not np.all(np.isfinite(center)) else \
        np.asarray(center, np.float64)
    extent = float(np.ptp(pts, axis=0).max()) if len(pts) > 1 else 1.0
    dist = 1.5 * max(extent, 0.8)
    return look + dist * np.array([0.8, -1.0, 0.35]), look
