"""Overlays drawn over the robot: time label, CoM, ZMP, references, support polygon, contact
forces, footstep plan, trails; their geometry as pure functions and their per-frame update.

All positions are in metres, world frame (+z up); forces in newtons. Scene nodes live under
``/overlay``, one frame per overlay (``/overlay/com``, ``/overlay/zmp``, ...) so each can be
shown or hidden as a whole.

The markers (CoM, its ground projection, ZMP, references) and the time label's position are
node poses, sent as ``SetPositionMessage``; the label's text, the trails, the support polygon
and the force arrows are node properties (``SceneNodeUpdateMessage``). Both are sent together
for a frame, but viser's client applies poses in the rendered frame they arrive in and
properties one React commit later, i.e. in the next rendered frame: a browser rendering at
60 frames/s shows them 1/60 s apart, software WebGL at one to a few frames/s that frame's
duration apart during playback (see :mod:`jaxsim.viewer`). The CoM's markers and ground
projection are poses, so they move with the robot in either case.
"""

from __future__ import annotations

import mujoco
import numpy as np

from jaxsim.viewer.rollout import RolloutData
from jaxsim.viewer.scene import Ground, foot_size

__all__ = [
    "COLORS",
    "Overlays",
    "TRAIL_POINTS",
    "contact_height",
    "convex_hull_xy",
    "footstep_segments",
    "force_arrow_points",
    "loaded_contacts",
    "support_polygon_segments",
    "time_label_text",
    "trail_segments",
]

TRAIL_POINTS = 120  # most points of a trail

# overlay colours (RGB 0-255)
COLORS = {
    "com": (220, 40, 40),
    "com_ref": (255, 150, 20),
    "zmp": (20, 170, 60),
    "zmp_ref": (40, 90, 230),
    "support": (0, 190, 210),
    "forces": (210, 30, 200),
    "footsteps": (235, 200, 0),
}

_LIFT = 0.003  # m: lines drawn on the ground sit this far above it (no z-fighting)


# ---------------------------------------------------------------------------------------------
# geometry (pure numpy)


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


def loaded_contacts(pos: np.ndarray, force: np.ndarray, threshold: float) -> np.ndarray:
    """Which contact points carry force.

    Args:
      pos: (P, 3) contact points, m.
      force: (P, 3) contact forces, N.
      threshold: N; a point carries force when ``|force|`` exceeds it.

    Returns:
      (P,) bool: loaded, with finite position and force.
    """
    fn = np.linalg.norm(force, axis=-1)
    return (fn > threshold) & np.all(np.isfinite(pos), axis=-1) & \
        np.all(np.isfinite(force), axis=-1)


def contact_height(pos: np.ndarray, force: np.ndarray, threshold: float) -> float:
    """Mean z (m, world) of the loaded contact points (:func:`loaded_contacts`); 0 when none."""
    on = loaded_contacts(pos, force, threshold)
    return float(np.mean(pos[on, 2])) if on.any() else 0.0


def support_polygon_segments(pos: np.ndarray, force: np.ndarray,
                             threshold: float) -> np.ndarray | None:
    """The support polygon: convex hull of the xy of the loaded contact points, as a closed loop
    of line segments at their mean height (+3 mm).

    Args:
      pos: (P, 3) contact points, m, world frame.
      force: (P, 3) contact forces, N.
      threshold: N, see :func:`loaded_contacts`.

    Returns:
      (H, 2, 3) float32 segments (start, end), the end of each the start of the next; None when
      no point is loaded.
    """
    on = loaded_contacts(pos, force, threshold)
    if not on.any():
        return None
    p = pos[on]
    hull = p[convex_hull_xy(p[:, :2])]
    z = np.full((len(hull), 1), float(np.mean(p[:, 2])) + _LIFT)
    h3 = np.hstack([hull[:, :2], z])
    return np.stack([h3, np.roll(h3, -1, axis=0)], axis=1).astype(np.float32)


def force_arrow_points(pos: np.ndarray, force: np.ndarray, threshold: float,
                       scale: float) -> np.ndarray | None:
    """Contact-force arrows from each loaded contact point.

    Args:
      pos: (P, 3) contact points, m, world frame.
      force: (P, 3) contact forces, N, world frame.
      threshold: N, see :func:`loaded_contacts`.
      scale: arrow length per force, m/N.

    Returns:
      (n, 2, 3) float32 (start = contact point, end = point + force x scale); None when no
      point is loaded.
    """
    on = loaded_contacts(pos, force, threshold)
    if not on.any():
        return None
    return np.stack([pos[on], pos[on] + force[on] * scale], axis=1).astype(np.float32)


def footstep_segments(steps: np.ndarray, size: tuple[float, float]) -> np.ndarray:
    """Footstep rectangles as line segments.

    Args:
      steps: (S, 4) x, y, z (m, world frame), yaw (rad) per footstep; rows with non-finite
        entries are skipped.
      size: footprint (length, width), m; length along the yaw direction.

    Returns:
      (S' * 5, 2, 3) float32: per step the rectangle's 4 edges and a heading tick from its
      centre (0.4 x length long), 3 mm above ``z``.
    """
    L, W = size
    corners = np.array([[L / 2, W / 2], [-L / 2, W / 2], [-L / 2, -W / 2], [L / 2, -W / 2]])
    segs = []
    for x, y, z, yaw in np.asarray(steps, np.float64):
        if not np.all(np.isfinite([x, y, z, yaw])):
            continue
        c, s = np.cos(yaw), np.sin(yaw)
        R = np.array([[c, -s], [s, c]])
        pts = corners @ R.T + [x, y]
        p3 = np.column_stack([pts, np.full(4, z + _LIFT)])
        for i in range(4):
            segs.append((p3[i], p3[(i + 1) % 4]))
        segs.append(((x, y, z + _LIFT), (x + 0.4 * L * c, y + 0.4 * L * s, z + _LIFT)))
    return np.asarray(segs, np.float32).reshape(-1, 2, 3)


def trail_segments(points: np.ndarray, k: int, n_back: int) -> np.ndarray:
    """A trail through ``points[k - n_back .. k]`` as line segments.

    Args:
      points: (T, 3), m.
      k: the current frame.
      n_back: how many frames back the trail reaches (subsampled to at most
        :data:`TRAIL_POINTS` points; non-finite points are dropped).

    Returns:
      (N - 1, 2, 3) float32 consecutive segments (one degenerate segment when fewer than two
      points remain).
    """
    lo = max(0, k - n_back)
    idx = np.unique(np.linspace(lo, k, min(k - lo + 1, TRAIL_POINTS)).round().astype(int))
    p = np.asarray(points[idx], np.float32)
    p = p[np.all(np.isfinite(p), axis=1)]
    if len(p) < 2:
        p = np.repeat(p[:1] if len(p) else np.zeros((1, 3), np.float32), 2, axis=0)
    return np.stack([p[:-1], p[1:]], axis=1)


def time_label_text(t: float, rollout: int | None = None) -> str:
    """The time label: ``t = 1.234 s`` (simulation time, s), with ``   rollout 3`` for batched
    runs."""
    return f"t = {t:.3f} s" + (f"   rollout {rollout}" if rollout is not None else "")


# ---------------------------------------------------------------------------------------------
# scene nodes


class Overlays:
    """The overlay scene nodes of a viewer and their per-frame update (:meth:`update`).

    Args:
      scene: a ``viser.SceneApi``.
      mjm: compiled model (its weight sets the force scale and the loaded-contact threshold;
        its world geoms are the ground of the CoM projection).
      run: the run's arrays; ``com_ref``, ``zmp``, ``zmp_ref`` and ``footsteps`` overlays are
        added when the run has those keys, ``footprint`` (length, width in m) sizes the
        footsteps (else :func:`jaxsim.viewer.scene.foot_size`).
      bodies: the robot's body ids (the time label floats 0.35 m above the highest).

    Attributes:
      groups: overlay name (``com``, ``com_ref``, ``zmp``, ``zmp_ref``, ``support``, ``forces``,
        ``footsteps``; those present) -> handle of its frame under ``/overlay``.
      time_label: label above the robot with :func:`time_label_text`.
      com_marker: red sphere at the CoM (inside the robot's links at most frames).
      com_label: ``CoM`` label at the CoM, drawn over all geometry (no depth test).
      com_ground: frame at the CoM's ground projection: CoM x, y and :class:`Ground` height
        there (0 where no terrain is under it); holds a red disc and a vertical line up to the
        CoM height (``com_plumb``).
      com_plumb: that line, points in ``com_ground``'s frame: (0, 0, 0) -> (0, 0, CoM height
        above the ground), redrawn when the height changes by more than 1 mm.
      com_trail: the CoM's path over the last :attr:`trail_seconds`.
      com_ref_marker, zmp_marker, zmp_ref_marker: the reference CoM (orange, translucent),
        ZMP (green disc) and reference ZMP (blue, translucent disc), None when absent; the
        discs lie at the loaded contacts' mean height (:func:`contact_height`). Each has a
        trail (``com_ref_trail``, ``zmp_trail``, ``zmp_ref_trail``).
      support_polygon: :func:`support_polygon_segments` (cyan), hidden when nothing is loaded.
      force_arrows: :func:`force_arrow_points` (magenta), hidden when nothing is loaded.
      footstep_plan: :func:`footstep_segments` of the plan (yellow), or None without
        ``footsteps``.
      weight: the model's weight, N (total mass x |gravity|).
      active_force: N; a contact point carries force above this (1e-3 x weight).
      force_scale: arrow length per force, m/N (the weight is drawn 0.6 m long).
      trail_seconds: how far back the trails reach, s of simulation time.
      foot: footprint (length, width), m.
    """

    def __init__(self, scene, mjm: mujoco.MjModel, run: dict, bodies: list[int]):
        self.scene = scene
        self.bodies = list(bodies)
        self.ground = Ground(mjm)
        self.weight = max(float(np.sum(mjm.body_mass)) * float(np.linalg.norm(mjm.opt.gravity)),
                          1e-6)
        self.active_force = 1e-3 * self.weight
        self.force_scale = 0.6 / self.weight
        self.trail_seconds = 2.0
        self.foot = foot_size(mjm)
        fp = np.asarray(run.get("footprint", ()), np.float64).reshape(-1)
        if fp.size >= 2 and np.all(np.isfinite(fp[-2:])) and np.all(fp[-2:] > 0):
            self.foot = (float(fp[-2]), float(fp[-1]))  # walking runs: sole length, width
        self.groups: dict[str, object] = {}
        self._plumb_height = None
        s, C = scene, COLORS
        empty = np.zeros((1, 2, 3))

        s.add_frame("/overlay", show_axes=False)
        self.time_label = s.add_label("/overlay/time", time_label_text(0.0),
                                      anchor="bottom-center", font_screen_scale=1.2)
        o = self._group("com")
        self.com_marker = s.add_icosphere(f"{o}/marker", radius=0.03, color=C["com"],
                                          cast_shadow=False)
        self.com_label = s.add_label(f"{o}/label", "CoM", anchor="center-center",
                                     font_screen_scale=0.75, depth_test=False)
        self.com_ground = s.add_frame(f"{o}/ground", show_axes=False)
        self._disc(f"{o}/ground/disc", C["com"], radius=0.035, position=(0.0, 0.0, 0.002))
        self.com_plumb = s.add_line_segments(f"{o}/ground/plumb", empty, C["com"],
                                             thickness=0.004)
        self.com_trail = s.add_line_segments(f"{o}/trail", empty, C["com"], thickness=0.006)
        self.com_ref_marker = self.zmp_marker = self.zmp_ref_marker = None
        if "com_ref" in run:
            o = self._group("com_ref")
            self.com_ref_marker = s.add_icosphere(f"{o}/marker", radius=0.032,
                                                  color=C["com_ref"], opacity=0.55,
                                                  cast_shadow=False)
            self.com_ref_trail = s.add_line_segments(f"{o}/trail", empty, C["com_ref"],
                                                     thickness=0.005)
        if "zmp" in run:
            o = self._group("zmp")
            self.zmp_marker = self._disc(f"{o}/marker", C["zmp"], radius=0.03)
            self.zmp_trail = s.add_line_segments(f"{o}/trail", empty, C["zmp"],
                                                 thickness=0.006)
        if "zmp_ref" in run:
            o = self._group("zmp_ref")
            self.zmp_ref_marker = self._disc(f"{o}/marker", C["zmp_ref"], radius=0.035,
                                             opacity=0.55)
            self.zmp_ref_trail = s.add_line_segments(f"{o}/trail", empty, C["zmp_ref"],
                                                     thickness=0.005)
        o = self._group("support")
        self.support_polygon = s.add_line_segments(f"{o}/polygon", empty, C["support"],
                                                   thickness=0.008)
        o = self._group("forces")
        self.force_arrows = s.add_arrows(f"{o}/arrows", empty, C["forces"], shaft_radius=0.006,
                                         head_radius=0.015, head_length=0.03)
        self.footstep_plan = None
        if "footsteps" in run:
            self._group("footsteps")

    def _group(self, name: str) -> str:
        path = f"/overlay/{name}"
        self.groups[name] = self.scene.add_frame(path, show_axes=False)
        return path

    def _disc(self, name, color, radius, opacity=None, position=(0.0, 0.0, 0.0)):
        return self.scene.add_cylinder(name, radius=radius, height=0.004, color=color,
                                       opacity=opacity, cast_shadow=False, position=position)

    def set_visible(self, name: str, on: bool) -> None:
        """Show or hide overlay ``name`` (a key of :attr:`groups`)."""
        self.groups[name].visible = bool(on)

    def draw_footsteps(self, steps: np.ndarray | None) -> None:
        """Draw the footstep plan ``steps`` ((S, 4) x, y, z in m, yaw in rad; None or empty:
        nothing) as :func:`footstep_segments` of :attr:`foot`."""
        segs = footstep_segments(steps, self.foot) if steps is not None else np.zeros((0, 2, 3))
        if len(segs) == 0:
            segs = np.zeros((1, 2, 3), np.float32)
        if self.footstep_plan is not None:
            self.footstep_plan.points = segs
        else:
            self.footstep_plan = self.scene.add_line_segments(
                "/overlay/footsteps/plan", segs, COLORS["footsteps"], thickness=0.008)

    def update(self, d: RolloutData, k: int, rollout: int | None = None) -> None:
        """Move every overlay to frame ``k`` of rollout data ``d``: markers, trails, support
        polygon, force arrows and the time label (``rollout`` is named in it when given).
        Non-finite markers keep their last position."""
        t = d.time
        dt = float(np.median(np.diff(t))) if len(t) > 1 else 1.0
        n_back = round(self.trail_seconds / max(dt, 1e-9))
        pos, frc = d.contact_pos[k], d.contact_force[k]
        zc = contact_height(pos, frc, self.active_force)
        com = d.com[k]
        ok = bool(np.all(np.isfinite(com)))
        if ok:
            self.com_marker.position = com
            self.com_label.position = com
            zg = float(self.ground.height(com[:2]))
            zg = 0.0 if not np.isfinite(zg) else zg
            self.com_ground.position = (com[0], com[1], zg)
            h = float(com[2] - zg)
            if self._plumb_height is None or abs(h - self._plumb_height) > 1e-3:
                self.com_plumb.points = np.array([[[0.0, 0.0, 0.0], [0.0, 0.0, h]]], np.float32)
                self._plumb_height = h
        self.com_trail.points = trail_segments(d.com, k, n_back)
        top = d.xpos[k, self.bodies, 2].max() if self.bodies else com[2]
        self.time_label.text = time_label_text(float(t[k]), rollout)
        self.time_label.position = (com[0], com[1], top + 0.35) if ok else (0.0, 0.0, 1.0)
        if self.com_ref_marker is not None:
            if np.all(np.isfinite(d.com_ref[k])):
                self.com_ref_marker.position = d.com_ref[k]
            self.com_ref_trail.points = trail_segments(d.com_ref, k, n_back)
        for marker, xy, trail in ((self.zmp_marker, d.zmp, "zmp_trail"),
                                  (self.zmp_ref_marker, d.zmp_ref, "zmp_ref_trail")):
            if marker is None:
                continue
            p3 = np.column_stack([np.asarray(xy, np.float64), np.full(len(xy), zc + 0.004)])
            if np.all(np.isfinite(p3[k])):
                marker.position = p3[k]
            getattr(self, trail).points = trail_segments(p3, k, n_back)
        support = support_polygon_segments(pos, frc, self.active_force)
        arrows = force_arrow_points(pos, frc, self.active_force, self.force_scale)
        if support is not None:
            self.support_polygon.points = support
            self.force_arrows.points = arrows
        self.support_polygon.visible = support is not None
        self.force_arrows.visible = support is not None
