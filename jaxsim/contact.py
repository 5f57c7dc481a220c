"""Soft contact: spring-damper points with stick/slip friction (eqs. 46–50), ZMP and foot
wrenches (eqs. 51–52), support polygon.

Contact points
--------------
A :class:`ContactPoints` is a set of P points fixed to bodies (``pos`` in the body frame) with
a ``radius`` (0 for corner points, r for sphere centres). The *centre* is queried
against the :mod:`jaxsim.terrain`; the contact location is ``p = centre - r n`` and the
penetration ``depth = depth(centre) + r``, so a sphere's lowest point is right at any
orientation. :func:`contact_points_from_mjmodel` says which points a model gets.

Force law (hard, ``mode="hard"``), per point in the surface frame (normal n, tangent plane):

* penetration δ (> 0 inside), rate δ̇ = -n·v_rel with ``v_rel`` the point's velocity minus the
  surface's material velocity at p (a moving box's own velocity counts);
* normal (eq. 48): ``F_n = max(0, K δ + D δ̇)`` where δ > 0, else 0 — it never pulls, also while
  the damper would (fast separation);
* tangential (eqs. 46–47): ``F_t = -K Δx_t - D v_t`` with Δx_t the tangential displacement
  from the *anchor* (where the contact began, carried in :class:`ContactState` in the
  surface's frame: world for static terrain, the box body's frame for a body box);
* stick while ``|F_t| ≤ μs F_n``; else slip (eqs. 49–50): ``F_t = μd F_n · F̂_trial`` (the
  trial force's direction, which in steady sliding is ``-v̂_t``) and the anchor moves to
  ``p + F_t / K`` so that the spring alone equals the slip force (a point that stops after
  slipping keeps pressing with μd F_n and sticks);
* a point leaving contact (δ ≤ 0), or changing surface element, resets its anchor: a new
  contact anchors where it touches.
* Rolling: for points with r > 0 the anchor follows the contact location as it rolls over the
  body (the deflection is measured at the *material* point that was in contact at the previous
  step), so a ball rolling without slip feels no tangential spring; for r = 0 this is exactly
  the anchor rule above.

Generalised force: ``Σ_i J_i(p_i)ᵀ F_i - J_s(p_i)ᵀ F_i`` (the reaction on a body box).

Smooth variant (``mode="smooth"``; widths ``smoothing`` w in m, ``slip_smoothing`` ε)
------------------------------------------------------------------------------------
The same law made differentiable everywhere in the state (only the anchor *reset* at δ = 0
stays a discrete event): smoothed penetration force ``k_s = K w softplus(δ/w)``, contact gate
``g = σ(δ/w)`` on the damper, normal force ``F_n = f softplus((k_s + D δ̇ g)/f)`` (a smooth
``max(0, ·)`` of width ``f``: 10 % of ``k_s`` near the surface, ``K w`` deep in contact, so it
is ≥ 0 and → 0 away from the surface); slip fraction ``β = σ((|F_trial| - μs F_n)/W)`` with
``W = ε (μs F_n + K w)``; slip force ``F_slip = smin(|F_trial|, μd F_n) F̂_trial`` (a k-norm
smooth min, k = 1.6/ε, so a stick force below μd F_n is never relaxed);
``F_t = (1-β) h F_trial + β F_slip`` (``h = F_n²/(F_n² + (ε K w)²)`` turns the stick part
off out of contact); the anchor moves by the fraction β towards its slip position. As
w, ε → 0 every piece tends to the hard law (tested). Differences by construction: a
contact force of order ``K w`` already within a few w of the surface, so keep
``w ≪ m g/(n K)`` (the static penetration); creep below the friction limit where
``|F_t| > μd F_n`` (β > 0 there), none below μd F_n.

Measured (``tests/test_contact.py::test_smooth_vs_hard_measured``; 2 kg 0.2x0.2x0.1 m free
box, 4 bottom corners of its 8 points touching, K = 1e5 N/m, D = 500 N s/m per point,
μs = 0.5, μd = 0.4, w = 1e-5 m, ε = 0.05, semi-implicit Euler dt = 0.25 ms, float64):

=================================  ==============  ==============  ===============
quantity                           hard            smooth          smooth - hard
=================================  ==============  ==============  ===============
resting penetration (m g/4K =      4.9050e-05 m    4.8976e-05 m    -0.15 %
4.905e-5 m)
slide on 30°: acceleration         1.506716 m/s²   1.506716 m/s²   1e-13 relative
(g(sin θ - μd cos θ) = 1.506716)
gentle 20° slope: creep speed      5e-15 m/s       1.6e-6 m/s      creep (smooth)
drop 0.15 m, ζ = 0.3 (dt 50 µs):   0.4353          0.4382          +0.7 %
restitution
=================================  ==============  ==============  ===============

With w = 1e-4 m (2x the static penetration) the smooth box instead floats 4.6e-5 m *above*
the plane: the width must stay below the penetration. Rollout gradients of the settled
height w.r.t. K and D (``tests/test_contact.py::test_rollout_gradient_of_resting_height``,
both laws, semi-implicit Euler at 0.25 ms and implicit Euler at 5 ms) agree with the static
law's derivative to 1e-3 and with central finite differences to 1e-4.

ZMP, wrenches, support polygon
------------------------------
:func:`zmp` (eq. 51 on any terrain: the mean of the contact positions weighted by the
vertical force clipped at zero, world z up; in flight the plain mean of the points),
:func:`zmp_from_wrench` (exact ZMP on a horizontal plane from the total wrench; equal to
eq. 51 when all points are at that height and push), :func:`foot_wrench` (eq. 52 and the exact
moment), :func:`support_polygon` (convex hull of active points, fixed size + mask) and
:func:`zmp_margin` (signed distance to the hull edge, > 0 inside).
"""

from __future__ import annotations

import itertools

import jax
import jax.numpy as jnp
import numpy as np

from jaxsim import indexing, spatial
from jaxsim import terrain as terrain_lib
from jaxsim.kinematics import Kinematics, body_velocities, point_jacobian, point_velocity
from jaxsim.errors import InputError
from jaxsim.pytree import PyTreeNode
from jaxsim.types import (ContactOutput, ContactParams, ContactPoints, ContactState, Model,
                          Terrain)

# ------------------------------------------------------------------------------------------
# pytrees
# ------------------------------------------------------------------------------------------

def contact_params(stiffness=1.0e5, damping=500.0, mu_static=1.0, mu_dynamic=0.8,
                   smoothing=1.0e-5, slip_smoothing=0.05, mode: str = "hard") -> ContactParams:
    """:class:`ContactParams` with numpy float64 leaves (scalars or arrays), validated.

    Defaults: K = 1e5 N/m and D = 500 N s/m per point (a 45 kg humanoid on 8 points sinks
    ~0.6 mm; stable with semi-implicit Euler at dt = 1 ms), μs = 1.0, μd = 0.8; smooth law:
    w = 0.01 mm, ε = 0.05."""
    f = lambda x: np.asarray(x, dtype=np.float64)
    p = ContactParams(f(stiffness), f(damping), f(mu_static), f(mu_dynamic), f(smoothing),
                      f(slip_smoothing), mode)
    validate_contact_params(p)
    return p


def validate_contact_params(params: ContactParams, num_points: int | None = None) -> None:
    """Raise ``InputError`` naming the first bad value: negative (or non-finite) K, D, μs, μd or
    smoothing, μd > μs, an unknown mode, a zero smoothing in smooth mode, or a per-point array
    whose length is not ``num_points``. Needs concrete (non-traced) values."""
    if params.mode not in ("hard", "smooth"):
        raise InputError(f"contact mode must be 'hard' or 'smooth', got {params.mode!r}")
    names = {"stiffness": "stiffness K", "damping": "damping D", "mu_static": "mu_static",
             "mu_dynamic": "mu_dynamic", "smoothing": "smoothing",
             "slip_smoothing": "slip_smoothing"}
    vals = {}
    for field, label in names.items():
        v = np.asarray(getattr(params, field), dtype=np.float64)
        if not np.all(np.isfinite(v)):
            raise InputError(f"contact {label} must be finite, got {v.ravel()[~np.isfinite(v.ravel())][0]}")
        if np.any(v < 0):
            raise InputError(f"contact {label} must be >= 0, got {v.ravel()[v.ravel() < 0][0]:g}")
        if num_points is not None and v.ndim >= 1 and v.shape[-1] not in (1, num_points):
            raise InputError(f"contact {label} has {v.shape[-1]} values for {num_points} points")
        vals[field] = v
    ms, md = np.broadcast_arrays(vals["mu_static"], vals["mu_dynamic"])
    if np.any(md > ms):
        i = np.flatnonzero((md > ms).ravel())[0]
        raise InputError(f"contact mu_dynamic ({md.ravel()[i]:g}) must not exceed mu_static "
                         f"({ms.ravel()[i]:g})")
    for field in ("smoothing", "slip_smoothing"):
        v = vals[field].ravel()
        if params.mode == "smooth" and np.any(v <= 0):
            raise InputError(f"contact {field} must be > 0 in smooth mode, got {v[v <= 0][0]:g}")


def initial_contact_state(points: ContactPoints, dtype=None) -> ContactState:
    """A state with no active contact (anchors reset at first touch)."""
    pos = jnp.asarray(points.pos, dtype)
    P = points.num
    return ContactState(jnp.zeros((P, 3), pos.dtype), jnp.zeros((P,), bool),
                        jnp.full((P,), -1, jnp.int32), pos)


# ------------------------------------------------------------------------------------------
# contact points from MuJoCo
# ------------------------------------------------------------------------------------------

MESH_POINTS = 16
"""Default contact points per collision mesh: its convex hull's vertices, farthest-point
subsampled to this many (``--mesh-points``)."""
CYLINDER_RIM_POINTS = 8
"""Points on each cap rim of a cylinder (2x this per cylinder)."""


_ELLIPSOID_DIRECTIONS = np.array([np.asarray(u) / np.linalg.norm(u) for u in
                                  itertools.product((-1, 0, 1), repeat=3) if any(u)])
"""The 26 unit directions towards the faces, edges and corners of a cube."""


def _farthest_point_subset(v: np.ndarray, k: int) -> np.ndarray:
    """Indices of ``k`` of the points ``v`` (n, 3) picked by farthest-point sampling: first
    the point farthest from their centroid, then repeatedly the one farthest from those
    picked (all of them when n <= k). Deterministic."""
    n = len(v)
    if n <= k:
        return np.arange(n)
    chosen = [int(np.argmax(np.linalg.norm(v - v.mean(0), axis=1)))]
    d = np.linalg.norm(v - v[chosen[0]], axis=1)
    for _ in range(k - 1):
        i = int(np.argmax(d))
        chosen.append(i)
        d = np.minimum(d, np.linalg.norm(v - v[i], axis=1))
    return np.asarray(chosen)


def mesh_hull_vertices(mjm, mesh: int) -> np.ndarray:
    """Vertices (n, 3) m of the convex hull MuJoCo computed for mesh ``mesh`` of a compiled
    ``MjModel``, in the mesh's (= its geoms') frame (``mesh_graph``; all the mesh's vertices
    where MuJoCo kept no hull)."""
    adr, num = int(mjm.mesh_vertadr[mesh]), int(mjm.mesh_vertnum[mesh])
    verts = np.asarray(mjm.mesh_vert[adr:adr + num], dtype=np.float64)
    gadr = int(mjm.mesh_graphadr[mesh])
    if gadr < 0:
        return verts
    nv = int(mjm.mesh_graph[gadr])
    ids = np.asarray(mjm.mesh_graph[gadr + 2 + nv:gadr + 2 + 2 * nv], dtype=int)
    return verts[ids]


def _geom_points(mjm, g: int, mesh_points: int, capsule_spacing: float | None):
    """Body-frame point centres (k, 3), radii (k,) and names of one collision geom (the
    point sets of :func:`contact_points_from_mjmodel`)."""
    import mujoco

    G = mujoco.mjtGeom
    t = int(mjm.geom_type[g])
    name = mujoco.mj_id2name(mjm, mujoco.mjtObj.mjOBJ_GEOM, g) or f"geom{g}"
    size = np.asarray(mjm.geom_size[g], dtype=np.float64)
    r = 0.0
    if t == G.mjGEOM_SPHERE:
        local, r = np.zeros((1, 3)), size[0]
    elif t == G.mjGEOM_CAPSULE:
        r, h = size[0], size[1]
        inner = (max(0, int(np.ceil(2 * h / (capsule_spacing * r))) - 1)
                 if capsule_spacing and r > 0 else 0)
        z = np.linspace(-h, h, 2 + inner)
        local = np.stack([np.zeros_like(z), np.zeros_like(z), z], 1)
    elif t == G.mjGEOM_BOX:
        signs = np.array([[sx, sy, sz] for sz in (-1, 1) for sy in (-1, 1) for sx in (-1, 1)])
        local = signs * size
    elif t == G.mjGEOM_CYLINDER:
        rc, h = size[0], size[1]
        a = 2 * np.pi * np.arange(CYLINDER_RIM_POINTS) / CYLINDER_RIM_POINTS
        rim = np.stack([rc * np.cos(a), rc * np.sin(a)], 1)
        rim = np.concatenate([np.column_stack([rim, np.full(len(a), z)]) for z in (-h, h)])
        # inscribed spheres touching the side (and the caps' centres): exact on the side
        rs, zs = min(rc, h), max(h - rc, 0.0)
        centres = np.array([[0.0, 0.0, -zs], [0.0, 0.0, zs]]) if zs > 0 else np.zeros((1, 3))
        local = np.concatenate([rim, centres])
        radii = np.concatenate([np.zeros(len(rim)), np.full(len(centres), rs)])
    elif t == G.mjGEOM_ELLIPSOID:
        # the inscribed sphere (radius: the shortest semi-axis), then the surface points
        # a ⊙ u of the 26 unit directions u of the cube's faces, edges and corners
        local = np.concatenate([np.zeros((1, 3)), size * _ELLIPSOID_DIRECTIONS])
        radii = np.concatenate([[size.min()], np.zeros(len(local) - 1)])
    elif t == G.mjGEOM_MESH:
        hull = mesh_hull_vertices(mjm, int(mjm.geom_dataid[g]))
        local = hull[_farthest_point_subset(hull, mesh_points)]
    else:  # plane, heightfield, sdf on a moving body: no points
        return np.zeros((0, 3)), np.zeros(0), []
    Rg = np.zeros(9)
    mujoco.mju_quat2Mat(Rg, mjm.geom_quat[g])
    pos = mjm.geom_pos[g] + local @ Rg.reshape(3, 3).T
    names = [name] if len(pos) == 1 else [f"{name}/{i}" for i in range(len(pos))]
    if t not in (G.mjGEOM_CYLINDER, G.mjGEOM_ELLIPSOID):
        radii = np.full(len(pos), float(r))
    return pos, radii, names


def geom_touches_terrain(mjm, g: int, terrain_geoms=None) -> bool:
    """Whether geom ``g`` (on a moving body) of a compiled ``MjModel`` could touch the
    model's terrain: MuJoCo would collide it (:func:`jaxsim.terrain.geoms_collide`:
    ``<pair>``, ``<exclude>``, contype/conaffinity, parent filter) with at least one terrain
    geom (:func:`jaxsim.terrain.terrain_geoms`) that is not on its own kinematic tree. A model
    without terrain geoms (a terrain given later) keeps every geom MuJoCo could collide at
    all (:func:`jaxsim.terrain.geom_collides`)."""
    tg = terrain_lib.terrain_geoms(mjm) if terrain_geoms is None else terrain_geoms
    if not tg:
        return terrain_lib.geom_collides(mjm, g)
    root = np.asarray(mjm.body_rootid)
    own = root[mjm.geom_bodyid[g]]
    return any(terrain_lib.geoms_collide(mjm, g, t) for t in tg
               if root[mjm.geom_bodyid[t]] != own)


def contact_points_from_mjmodel(mjm, model: Model | None = None,
                                fall_prefix: str = "fall",
                                mesh_points: int = MESH_POINTS,
                                capsule_spacing: float | None = None) -> ContactPoints:
    """Contact points of a compiled ``mujoco.MjModel``.

    Per moving body (static bodies' geoms are terrain): sites named ``contact*`` are corner
    points (radius 0) and, where a body has any, replace that body's geom points; otherwise
    every geom that could touch the terrain (:func:`geom_touches_terrain`: MuJoCo's
    contype/conaffinity, ``<pair>``, ``<exclude>`` and parent filters against the terrain
    geoms) gives points, in the body frame:

    ==========  ====================================================================
    sphere      its centre, with its radius: exact on any terrain
    capsule     its two cap centres with its radius: the segment's lowest point against a
                plane is then exact, and so is a capsule whose end rests on a box face or
                edge. Where its middle is what touches (lying across a ridge, a step edge
                under its middle with both ends free, a heightfield bump between its ends)
                the cap spheres do not see it and the capsule sinks onto whatever its ends
                reach. ``capsule_spacing`` s adds sphere centres along the axis at most
                s r apart: then it sinks at most r (1 - √(1 - s²/4)) below its true surface
                there (0.134 r at s = 1). Off by default: the force law's K and D are per
                point, so more points make a capsule lying flat stiffer
    box         its 8 corners (any face can land)
    cylinder    :data:`CYLINDER_RIM_POINTS` points on each cap's rim, and inscribed spheres
                of its radius r on the axis at ±(h - r) (one sphere of radius h at the
                centre when h < r): exact standing on a cap and lying on its side; resting
                tilted on a rim edge the lowest rim point may be missed by up to
                r (1 - cos(pi/8)) = 0.076 r times the sine of the tilt
    ellipsoid   its inscribed sphere (radius: the shortest semi-axis c) and the 26
                surface points (a, b, c) ⊙ u of the unit directions u to a cube's faces,
                edges and corners: exact resting on its shortest axis (its rest pose on a
                plane) and standing on any tip; between those orientations the points lie
                inside the surface: its support height above a plane falls short by at most
                11.3 % (1 - cos of the 26 directions' covering angle: the affine image keeps
                the ratio, so it holds for any semi-axes; 200 000 random orientations)
    mesh        the vertices of MuJoCo's convex hull of it (:func:`mesh_hull_vertices`),
                farthest-point subsampled to ``mesh_points`` (default
                :data:`MESH_POINTS`): exact on a plane while the hull has at most that many
                vertices; beyond, the hull's extreme vertices come first, and a face
                resting between left-out vertices is represented by the picked ones
    plane etc.  none (a plane, heightfield or sdf on a moving body)
    ==========  ====================================================================

    All points but sphere and capsule centres have radius 0. Fall-check sites (names
    starting with ``fall_prefix``) are contact points too: each maps to a point of the same
    body that already covers it (a sphere containing it, or a coinciding corner), else it is
    added as a corner point. Their indices are ``points.fall`` (in ``points.fall_sites``
    order). ``model`` (optional) is checked for matching bodies."""
    import mujoco

    if model is not None and model.topo.nbody != mjm.nbody:
        raise ValueError("contact_points_from_mjmodel: model and mjmodel differ in bodies")
    if int(mesh_points) != mesh_points or mesh_points < 1:
        raise InputError(f"mesh points per mesh must be an integer >= 1, got {mesh_points}")
    if capsule_spacing is not None and not capsule_spacing > 0:
        raise InputError(f"capsule spacing must be > 0 radii, got {capsule_spacing}")
    site_name = [mujoco.mj_id2name(mjm, mujoco.mjtObj.mjOBJ_SITE, s) or "" for s in range(mjm.nsite)]
    tgeoms = terrain_lib.terrain_geoms(mjm)
    pos, rad, body, names = [], [], [], []
    for b in range(1, mjm.nbody):
        if int(mjm.body_weldid[b]) == 0:
            continue
        sites = [s for s in range(mjm.nsite)
                 if mjm.site_bodyid[s] == b and site_name[s].startswith("contact")]
        if sites:
            for s in sites:
                pos.append(mjm.site_pos[s].copy())
                rad.append(0.0)
                body.append(b)
                names.append(site_name[s])
            continue
        for g in range(mjm.ngeom):
            if mjm.geom_bodyid[g] != b or not geom_touches_terrain(mjm, g, tgeoms):
                continue
            p, r, n = _geom_points(mjm, g, int(mesh_points), capsule_spacing)
            pos += list(p)
            rad += list(r)
            body += [b] * len(p)
            names += n
    fall, fall_sites = [], []
    for s in range(mjm.nsite):
        if not site_name[s].startswith(fall_prefix):
            continue
        b = int(mjm.site_bodyid[s])
        sp = mjm.site_pos[s]
        best, best_d = -1, np.inf
        for i in range(len(pos)):
            if body[i] != b:
                continue
            d = np.linalg.norm(sp - pos[i])
            if d <= rad[i] + 1e-6 and d < best_d:
                best, best_d = i, d
        if best < 0:
            pos.append(sp.copy())
            rad.append(0.0)
            body.append(b)
            names.append(site_name[s])
            best = len(pos) - 1
        fall.append(best)
        fall_sites.append(site_name[s])
    return ContactPoints(np.asarray(pos, dtype=np.float64).reshape(-1, 3),
                         np.asarray(rad, dtype=np.float64), tuple(body), tuple(names),
                         tuple(fall), tuple(fall_sites))


def add_points(points: ContactPoints, body, pos, radius=0.0, names=None) -> ContactPoints:
    """Append user points: ``body`` an int or one per point, ``pos`` (k, 3) m in the body frame,
    ``radius`` (m, scalar or (k,)), ``names`` (default ``user{i}``)."""
    pos = np.asarray(pos, dtype=np.float64).reshape(-1, 3)
    k = len(pos)
    bodies = tuple(int(b) for b in np.broadcast_to(np.asarray(body, dtype=int), (k,)))
    rad = np.broadcast_to(np.asarray(radius, dtype=np.float64), (k,))
    if np.any(rad < 0):
        raise InputError(f"add_points: negative radius {rad[rad < 0][0]:g}")
    if names is None:
        names = [f"user{points.num + i}" for i in range(k)]
    names = tuple(names)
    if len(names) != k:
        raise InputError(f"add_points: {len(names)} names for {k} points")
    return ContactPoints(np.concatenate([np.asarray(points.pos).reshape(-1, 3), pos]),
                         np.concatenate([np.asarray(points.radius).reshape(-1), rad]),
                         points.body + bodies, points.names + names, points.fall,
                         points.fall_sites)


# ------------------------------------------------------------------------------------------
# the force law
# ------------------------------------------------------------------------------------------

def _root_bodies(topo) -> np.ndarray:
    """Root body (child of the world) of every body's kinematic tree (0 for the world)."""
    root = np.zeros(topo.nbody, dtype=int)
    for b in range(1, topo.nbody):
        a = b
        while topo.body_parent[a] != 0:
            a = topo.body_parent[a]
        root[b] = a
    return root


def _exclude_mask(topo, points: ContactPoints, terrain: Terrain):
    """(P, NB) static: boxes on a point's own kinematic tree (no self-collision)."""
    if not terrain.has_body_boxes:
        return None
    root = _root_bodies(topo)
    pr = root[np.asarray(points.body, dtype=int)]
    bb = np.asarray(terrain.box_body, dtype=int)
    br = np.where(bb >= 0, root[np.maximum(bb, 0)], -1)
    return pr[:, None] == br[None, :]


def _safe_norm(v):
    s = jnp.sum(v * v, axis=-1)
    pos = s > 0
    return jnp.where(pos, jnp.sqrt(jnp.where(pos, s, 1.0)), 0.0)


def _dot(a, b):
    return jnp.sum(a * b, axis=-1)


def contact_forces(params: ContactParams, depth, normal, p, v_rel, anchor_eff, cont):
    """The point force law alone (world vectors), for P points.

    ``depth`` (P,) m; ``normal`` (P, 3); ``p`` (P, 3) contact location; ``v_rel`` (P, 3) m/s
    point minus surface velocity; ``anchor_eff`` (P, 3) world anchor (ignored where ``cont`` is
    false: a new contact anchors at ``p``); ``cont`` (P,) bool, the contact continues.
    Returns ``(force (P, 3) N on the point, new world anchor (P, 3), in_contact (P,),
    normal_gain (P,), stick_gain (P,))``: the gains are the force law's local slopes that
    :func:`contact_impedance` turns into stiffness and damping matrices (hard law: 1 or 0 —
    normal force not clamped at 0, point sticking; smooth law: the blends' weights)."""
    P = depth.shape[0]
    dt = depth.dtype
    K = jnp.broadcast_to(jnp.asarray(params.stiffness, dt), (P,))
    D = jnp.broadcast_to(jnp.asarray(params.damping, dt), (P,))
    ms = jnp.broadcast_to(jnp.asarray(params.mu_static, dt), (P,))
    md = jnp.broadcast_to(jnp.asarray(params.mu_dynamic, dt), (P,))
    in_contact = depth > 0
    cont = cont & in_contact
    anchor = jnp.where(cont[:, None], anchor_eff, p)
    dx = p - anchor
    dx_t = dx - _dot(dx, normal)[:, None] * normal
    vn = _dot(v_rel, normal)  # > 0: separating (δ̇ = -vn)
    v_t = v_rel - vn[:, None] * normal
    f_trial = -K[:, None] * dx_t - D[:, None] * v_t
    Ksafe = jnp.where(K > 0, K, 1.0)
    if params.mode == "hard":
        fn = jnp.where(in_contact, jnp.maximum(0.0, K * depth - D * vn), 0.0)
        ft_norm = _safe_norm(f_trial)
        stick = ft_norm <= ms * fn
        f_slip = (md * fn / jnp.where(ft_norm > 0, ft_norm, 1.0))[:, None] * f_trial
        ft = jnp.where(in_contact[:, None], jnp.where(stick[:, None], f_trial, f_slip), 0.0)
        new_anchor = jnp.where(stick[:, None], anchor, p + ft / Ksafe[:, None])
        normal_gain = (fn > 0).astype(dt)
        stick_gain = (in_contact & stick & (fn > 0)).astype(dt)
    else:
        w = jnp.maximum(jnp.broadcast_to(jnp.asarray(params.smoothing, dt), (P,)), 1e-12)
        eps = jnp.broadcast_to(jnp.asarray(params.slip_smoothing, dt), (P,))
        x = depth / w
        g = jax.nn.sigmoid(x)  # smooth contact indicator (gates the damper)
        ks = K * w * jax.nn.softplus(x)  # spring force of the smoothed penetration (> 0)
        # clamp width: ~10 % of the spring force near the surface, K w deep in contact
        fw = 1.0 / (10.0 / jnp.maximum(ks, 1e-30) + 1.0 / jnp.maximum(K * w, 1e-30))
        fn = fw * jax.nn.softplus((ks - D * vn * g) / fw)  # ≈ max(0, K δ_s + D δ̇ g)
        lim = ms * fn
        width = jnp.maximum(eps * (lim + K * w), 1e-30)
        a = jnp.sqrt(_dot(f_trial, f_trial) + (1e-3 * width) ** 2)
        beta = jax.nn.sigmoid((a - lim) / width)  # slip fraction
        # slip magnitude: a smooth min(|F_trial|, μd F_n) (a k-norm, k = 1.6/ε: 32 at the default,
        # always >= 0), so a stick force below μd F_n is not relaxed (no creep at rest) and
        # full slip gives μd F_n
        b = md * fn
        k = 1.6 / jnp.maximum(eps, 1e-12)
        tiny = 1e-30
        slip_mag = jnp.exp(-jnp.logaddexp(-k * jnp.log(a + tiny), -k * jnp.log(b + tiny)) / k)
        f_slip = (slip_mag / a)[:, None] * f_trial
        # stick part gated off out of contact (F_n -> 0), ~1 in contact
        h = fn ** 2 / (fn ** 2 + (eps * K * w) ** 2 + 1e-30)
        ft = ((1.0 - beta) * h)[:, None] * f_trial + beta[:, None] * f_slip
        slip_anchor = p + f_slip / Ksafe[:, None]
        new_anchor = anchor + beta[:, None] * (slip_anchor - anchor)
        normal_gain = g * jax.nn.sigmoid((ks - D * vn * g) / fw)
        stick_gain = (1.0 - beta) * h
    return fn[:, None] * normal + ft, new_anchor, in_contact, normal_gain, stick_gain


def penetration_depths(model: Model, points: ContactPoints, terrain: Terrain,
                       kin: Kinematics) -> tuple[jax.Array, jax.Array]:
    """Penetration depth (P,) m of each point into the terrain (> 0 inside; spheres by their
    surface: ``depth(centre) + r``) and the outward unit normal (P, 3) of the surface it is
    measured to, at the configuration of ``kin``
    (:func:`jaxsim.kinematics.forward_kinematics`); the depth :func:`contact_step` uses."""
    dtype = kin.body_pos.dtype
    b = np.asarray(points.body, dtype=int)
    centre = indexing.take(kin.body_pos, b) + spatial.mv(indexing.take(kin.body_rot, b),
                                                         jnp.asarray(points.pos, dtype))
    hit = terrain_lib.query(terrain, kin.body_pos, kin.body_rot, centre,
                            _exclude_mask(model.topo, points, terrain))
    return hit.depth + jnp.asarray(points.radius, dtype), hit.normal


def contact_step(model: Model, points: ContactPoints, params: ContactParams,
                 terrain: Terrain, kin: Kinematics, qvel: jax.Array,
                 cstate: ContactState):
    """Contact forces of all points at one state, and the updated contact memory.

    ``kin`` from :func:`jaxsim.kinematics.forward_kinematics` at the current ``qpos``; ``qvel``
    (nv,) MuJoCo layout; ``cstate`` the :class:`ContactState` of the previous step.
    Returns ``(qfrc (nv,) generalised contact force, new ContactState, ContactOutput)``;
    ``qfrc = Σ_i J_i(p_i)ᵀ F_i - J_surface(p_i)ᵀ F_i`` (the second term only for body boxes).
    Pure and fixed-shape: jit/vmap/grad friendly; call it once per physics step."""
    topo = model.topo
    dtype = kin.body_pos.dtype
    b = np.asarray(points.body, dtype=int)
    Rb, pb = indexing.take(kin.body_rot, b), indexing.take(kin.body_pos, b)
    r = jnp.asarray(points.radius, dtype)
    centre = pb + spatial.mv(Rb, jnp.asarray(points.pos, dtype))
    hit = terrain_lib.query(terrain, kin.body_pos, kin.body_rot, centre,
                            _exclude_mask(topo, points, terrain))
    n = hit.normal
    depth = hit.depth + r
    p = centre - r[:, None] * n
    V = body_velocities(model, kin, qvel)
    if terrain.has_body_boxes:
        sb = jnp.maximum(hit.body, 0)
        Rs, ps = kin.body_rot[sb], kin.body_pos[sb]
        v_surf = point_velocity(V[sb], p)
    else:
        sb = None
        Rs = jnp.broadcast_to(jnp.eye(3, dtype=dtype), (points.num, 3, 3))
        ps = jnp.zeros((points.num, 3), dtype)
        v_surf = 0.0
    v_rel = point_velocity(indexing.take(V, b), p) - v_surf
    anchor_w = ps + spatial.mv(Rs, cstate.anchor)
    material_w = pb + spatial.mv(Rb, cstate.material)
    anchor_eff = anchor_w + (p - material_w)  # the anchor follows a rolling contact
    cont = cstate.active & (cstate.surface == hit.element)
    force, new_anchor_w, in_contact, gn, gt = contact_forces(params, depth, n, p, v_rel,
                                                             anchor_eff, cont)
    new_state = ContactState(
        anchor=spatial.mv(jnp.swapaxes(Rs, -1, -2), new_anchor_w - ps),
        active=in_contact,
        surface=jnp.where(in_contact, hit.element, -1).astype(jnp.int32),
        material=spatial.mv(jnp.swapaxes(Rb, -1, -2), p - pb))
    # generalised force: wrench [p x F; F] (world origin) on the point's body, minus on the
    # surface body; s_k · w summed over the bodies each dof moves.
    wrench = jnp.concatenate([jnp.cross(p, force), force], -1)  # (P, 6)
    Sw = spatial.mm(wrench, kin.dof_motion.T)  # (P, nv)
    A = jnp.asarray(topo.body_dof_mask, dtype)
    sel = A[b]
    if sb is not None:
        sel = sel - A[sb]
    qfrc = jnp.sum(sel * Sw, axis=0)
    surface_body = jnp.broadcast_to(jnp.asarray(hit.body, jnp.int32), (points.num,))
    return qfrc, new_state, ContactOutput(force, p, depth, in_contact, n, gn, gt, surface_body)


def contact_jacobians(model: Model, points: ContactPoints, terrain: Terrain,
                      kin: Kinematics, out: ContactOutput) -> jax.Array:
    """Jacobians (P, 3, nv) of the points' relative velocities (point minus surface, m/s,
    world) at their contact locations ``out.position``: ``v_rel,i = J_i q̇``."""
    body = np.asarray(points.body, dtype=int)
    J = point_jacobian(model, kin, body, out.position)[:, :3]
    if terrain.has_body_boxes:
        sb = out.surface_body
        Js = point_jacobian(model, kin, jnp.maximum(sb, 0), out.position)[:, :3]
        J = J - jnp.where((sb >= 0)[:, None, None], Js, 0.0)
    return J


def contact_impedance(params: ContactParams, out: ContactOutput):
    """Stiffness and damping matrices (P, 3, 3) of the force law about the current state
    (world, N/m and N s/m): ``K_i = K (g_n n nᵀ + g_t (I − n nᵀ))`` and likewise with D, the
    gains from :func:`contact_forces` (a slipping point keeps only its normal part, a
    point out of contact or with a clamped normal force has none). Symmetric positive
    semi-definite: what the implicit integrator adds to the mass matrix."""
    n = out.normal
    dtype = n.dtype
    P = n.shape[0]
    nn = n[:, :, None] * n[:, None, :]
    shape = out.normal_gain[:, None, None] * nn + out.stick_gain[:, None, None] * (
        jnp.eye(3, dtype=dtype) - nn)
    K = jnp.broadcast_to(jnp.asarray(params.stiffness, dtype), (P,))
    D = jnp.broadcast_to(jnp.asarray(params.damping, dtype), (P,))
    return K[:, None, None] * shape, D[:, None, None] * shape


# ------------------------------------------------------------------------------------------
# ZMP, foot wrenches, support polygon (eqs. 51-52)
# ------------------------------------------------------------------------------------------

def _mask(mask, P, dtype):
    if mask is None:
        return jnp.ones((P,), dtype)
    return jnp.asarray(mask).astype(dtype)


def zmp(forces: jax.Array, positions: jax.Array, mask=None) -> jax.Array:
    """Eq. (51) on any terrain: the ZMP / CoP (3,) m, world (z up), as the mean of the contact
    positions weighted by their vertical force clipped at zero, ``w_i = max(F_z,i, 0)``.

    ``forces``, ``positions`` (P, 3) world (e.g. :class:`ContactOutput` fields); ``mask``
    (P,) bool/weights selects points (default all). The weights are never negative, so the
    result lies in the convex hull of the loaded points (a point pulled down, e.g. by
    friction on a block's side, carries no support and does not move it). With no vertical
    load (flight, or no point selected) it returns the plain mean of the selected positions
    (the origin when none is selected); the switch is a ``where`` over a safe denominator,
    so the gradient stays finite on both sides."""
    m = _mask(mask, forces.shape[0], forces.dtype)
    w = jnp.maximum(forces[:, 2], 0.0) * m
    tot = jnp.sum(w)
    mean = jnp.sum(positions * m[:, None], 0) / jnp.maximum(jnp.sum(m), 1e-30)
    z = jnp.sum(positions * w[:, None], 0) / jnp.where(tot > 0, tot, 1.0)
    return jnp.where(tot > 0, z, mean)


def zmp_from_wrench(forces: jax.Array, positions: jax.Array, mask=None,
                    height=0.0) -> jax.Array:
    """Exact ZMP (3,) m on the horizontal plane ``z = height`` (m) from the total contact wrench:
    the point of that plane about which the contact moment has no horizontal component,
    ``x = (h F_x - τ_y)/F_z``, ``y = (h F_y + τ_x)/F_z`` (τ about the world origin). Equals
    :func:`zmp` when every loaded point lies on the plane and pushes (F_z ≥ 0)."""
    m = _mask(mask, forces.shape[0], forces.dtype)
    F = jnp.sum(forces * m[:, None], 0)
    tau = jnp.sum(jnp.cross(positions, forces) * m[:, None], 0)
    h = jnp.asarray(height, forces.dtype)
    fz = jnp.where(jnp.abs(F[2]) > 0, F[2], 1.0)
    return jnp.stack([(h * F[0] - tau[1]) / fz, (h * F[1] + tau[0]) / fz, h])


class FootWrench(PyTreeNode):
    """Contact wrench of a foot (world axes).

    Attributes:
      force: (3,) N, Σ F_i (eq. 52, F_foot = F_ZMP).
      torque: (3,) N m, the exact moment Σ (p_i − p_foot) × F_i about the foot origin.
      torque_zmp: (3,) N m, eq. 52's (p_zmp − p_foot) × F.
      zmp: (3,) m, the foot's ZMP / CoP (eq. 51 over its points).
    """

    force: jax.Array
    torque: jax.Array
    torque_zmp: jax.Array
    zmp: jax.Array


def foot_wrench(forces: jax.Array, positions: jax.Array, mask, foot_origin) -> FootWrench:
    """Eq. (52) for the points ``mask`` (P,) of one foot (or of both: the total) about
    ``foot_origin`` (3,) m, world. ``torque_zmp`` is the paper's form; ``torque`` the exact
    moment, which also has the free moment about the normal and the moment of tangential
    forces at the points' height."""
    m = _mask(mask, forces.shape[0], forces.dtype)
    fo = jnp.asarray(foot_origin, forces.dtype)
    F = jnp.sum(forces * m[:, None], 0)
    tau = jnp.sum(jnp.cross(positions - fo, forces) * m[:, None], 0)
    pz = zmp(forces, positions, m)
    return FootWrench(F, tau, jnp.cross(pz - fo, F), pz)


def support_polygon(positions: jax.Array, active) -> tuple[jax.Array, jax.Array]:
    """Convex hull (counter-clockwise, seen from +z) of the xy of the active points.

    ``positions`` (P, 3) or (P, 2) m world; ``active`` (P,) bool. Returns ``(vertices (P, 2),
    mask (P,))``: the hull's vertices first, in order, padded with copies of the first; ``mask``
    marks the real ones. Collinear points are dropped; 1 or 2 active points give a point or a
    segment. Fixed-iteration gift wrapping (P steps of an O(P²) test): fine for P ≤ ~32."""
    xy = jnp.asarray(positions)[:, :2]
    P = xy.shape[0]
    act = jnp.asarray(active, bool)
    dtype = xy.dtype
    scale = jnp.maximum(jnp.max(jnp.where(act[:, None], jnp.abs(xy), 0.0)), 1.0)
    eps = 1e-9 * scale if dtype == jnp.float64 else 1e-5 * scale
    # start: the active point with the smallest x, then the smallest y among those within
    # eps of it (a hull vertex; a weighted key x + c y would lose the tie-break to rounding)
    xmin = jnp.min(jnp.where(act, xy[:, 0], jnp.inf))
    leftmost = act & (xy[:, 0] <= xmin + eps)
    start = jnp.argmin(jnp.where(leftmost, xy[:, 1], jnp.inf))

    def body(carry, _):
        cur, done = carry
        d = xy - xy[cur]  # (P, 2) candidates q - cur
        cand = act & (jnp.sum(d * d, -1) > eps * eps)
        # cross[q, s] = (q - cur) x (s - cur); q valid if every active s is left of / on it
        cr = d[:, None, 0] * d[None, :, 1] - d[:, None, 1] * d[None, :, 0]
        ok = jnp.all((cr >= -eps * jnp.sqrt(jnp.sum(d * d, -1))[:, None]) | ~act[None, :], 1)
        ok = cand & ok
        dist = jnp.where(ok, jnp.sum(d * d, -1), -1.0)
        nxt = jnp.where(jnp.any(ok), jnp.argmax(dist), start)
        out = jnp.where(done, -1, cur)
        done = done | (nxt == start)
        return (nxt, done), out

    (_, _), order = jax.lax.scan(body, (start, ~jnp.any(act)), None, length=P)
    mask = order >= 0
    verts = jnp.where(mask[:, None], xy[jnp.maximum(order, 0)], xy[start])
    return verts, mask


def zmp_margin(point: jax.Array, polygon: tuple[jax.Array, jax.Array]) -> jax.Array:
    """Signed distance (m) from ``point`` (xy, or xyz whose z is ignored) to the boundary of the
    convex ``polygon`` ``(vertices, mask)`` of :func:`support_polygon`: > 0 inside, < 0 outside
    (minus the distance to the hull). A hull of 1–2 vertices has no inside. No vertex: -FAR."""
    verts, mask = polygon
    x = jnp.asarray(point)[:2]
    P = verts.shape[0]
    n = jnp.sum(mask.astype(jnp.int32))
    i = jnp.arange(P)
    nxt = jnp.where(i + 1 < n, i + 1, 0)
    a, bv = verts, verts[nxt]
    e = bv - a
    L = _safe_norm(e)
    Ls = jnp.where(L > 0, L, 1.0)
    side = (e[:, 0] * (x[1] - a[:, 1]) - e[:, 1] * (x[0] - a[:, 0])) / Ls  # > 0: left of edge
    t = jnp.clip(jnp.sum((x - a) * e, -1) / (Ls * Ls), 0.0, 1.0)
    seg = _safe_norm(x - (a + t[:, None] * e))
    big = terrain_lib.FAR
    inside = (n >= 3) & jnp.all(jnp.where(mask, side >= 0, True))
    din = jnp.min(jnp.where(mask & (L > 0), side, big))
    dout = jnp.min(jnp.where(mask, seg, big))
    return jnp.where(n == 0, -big, jnp.where(inside, din, -dout))


init_contact_state = initial_contact_state  # alias
