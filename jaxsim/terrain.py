"""Terrain and obstacles: planes (slopes), boxes (steps, stairs, obstacles), a heightfield.

A :class:`Terrain` is a small pytree. Its *structure* (how many planes and boxes, which body
each box is fixed to, whether there is a heightfield and its grid shape) is static; every
number (normals, offsets, box poses and sizes, heights, cell sizes) is an array leaf, so a
batch of terrains with the same structure runs in one ``vmap`` and new values never recompile.

Elements (all SI: m, rad; world frame z up unless a box is on a body):

* **planes** ``normal`` (NP, 3) unit, ``offset`` (NP,): the surface is ``n·x = offset``, the
  solid is the half-space ``n·x < offset``. A tilted plane is a slope.
* **boxes** ``box_center`` (NB, 3), ``box_quat`` (NB, 4, wxyz), ``box_half`` (NB, 3), given in
  the frame of body ``box_body[j]`` (static; ``-1``: the world). World boxes are steps, stairs
  and fixed obstacles; a box on a (free) body is a *moving* obstacle: a contact point that
  touches it pushes that body (the reaction is applied in :mod:`jaxsim.contact`). A box with
  zero half-sizes is, for contact purposes, absent (use it to pad a batch of terrains).
* **heightfield** (optional, static flag ``has_hfield``): ``hf_origin`` (2,) the world xy of
  grid node ``[0, 0]``, ``hf_cell`` (2,) the node spacing in x and y, ``hf_heights`` (H, W)
  with ``hf_heights[i, j]`` the height (world z, m) at ``x = ox + j dx``, ``y = oy + i dy``
  (rows run along y, MuJoCo's hfield layout). Height inside a cell is the bilinear
  interpolation of its four nodes; the normal is that of the bilinear patch,
  ``(-∂h/∂x, -∂h/∂y, 1)/|·|``. Outside the grid there is no heightfield (MuJoCo's behaviour):
  put a plane under it (:func:`rough` does) if the robot can walk off it.

:func:`query` gives, for world points, the signed penetration depth (> 0 inside) of the
deepest element and its outward normal (a "deepest surface wins" rule: one surface per point,
so a contact's tangential anchor lives in one frame). Box depth is the box's signed distance
(inside: the distance to the nearest face, whose normal is returned); heightfield depth is the
distance to the local tangent plane, ``(h(x, y) - z) n_z``. :func:`height` casts vertical rays
(for planners and plots). No Python loop over points or elements, no branching on values.
"""

from __future__ import annotations

from collections.abc import Sequence

import jax
import jax.numpy as jnp
import numpy as np

from jaxsim import spatial
from jaxsim.errors import InputError
from jaxsim.types import SurfaceHit, Terrain

#: depth (m) reported where an element is absent (no element, outside the heightfield).
FAR = 1.0e3


def describe(terrain: Terrain) -> str:
    """One line: counts of each element kind (``jaxsim info``); same as ``terrain.describe()``."""
    return terrain.describe()


# ------------------------------------------------------------------------------------------
# construction
# ------------------------------------------------------------------------------------------

def _arr(x, shape_tail, dtype=np.float64):
    a = np.asarray(x, dtype=dtype)
    return a.reshape((-1,) + shape_tail) if shape_tail else a.reshape(-1)


def make(planes: Sequence[tuple] = (), boxes: Sequence[tuple] = (), heightfield=None,
         box_body: Sequence[int] | None = None) -> Terrain:
    """Build a terrain from Python lists (numpy float64 leaves; cast with ``astype``).

    ``planes``: ``(normal (3,), offset)`` pairs (normals are normalised here).
    ``boxes``: ``(center (3,), quat wxyz (4,), half_sizes (3,))`` triples.
    ``heightfield``: ``(origin (2,), cell (2,), heights (H, W))`` or ``None``.
    ``box_body``: body index per box (default all ``-1``, world-fixed)."""
    n = np.array([p[0] for p in planes], dtype=np.float64).reshape(-1, 3)
    if len(n):
        nn = np.linalg.norm(n, axis=1, keepdims=True)
        if np.any(nn == 0):
            raise InputError("terrain: a plane normal is zero")
        n = n / nn
    off = np.array([p[1] for p in planes], dtype=np.float64).reshape(-1)
    bc = np.array([b[0] for b in boxes], dtype=np.float64).reshape(-1, 3)
    bq = np.array([b[1] for b in boxes], dtype=np.float64).reshape(-1, 4)
    if len(bq):
        bq = bq / np.linalg.norm(bq, axis=1, keepdims=True)
    bh = np.array([b[2] for b in boxes], dtype=np.float64).reshape(-1, 3)
    if np.any(bh < 0):
        raise InputError(f"terrain: negative box half-size {bh[bh < 0][0]}")
    bb = tuple(int(b) for b in (box_body if box_body is not None else [-1] * len(boxes)))
    if len(bb) != len(boxes):
        raise InputError(f"terrain: box_body has {len(bb)} entries for {len(boxes)} boxes")
    if heightfield is None:
        hf = (np.zeros(0), np.zeros(0), np.zeros((0, 0)))
    else:
        o, c, h = heightfield
        hf = (_arr(o, ()), _arr(c, ()), np.asarray(h, dtype=np.float64))
        if hf[0].shape != (2,) or hf[1].shape != (2,) or hf[2].ndim != 2:
            raise InputError("terrain: heightfield needs origin (2,), cell (2,), heights (H, W)")
        if min(hf[2].shape) < 2:
            raise InputError(f"terrain: heightfield grid {hf[2].shape} needs >= 2x2 nodes")
        if np.any(hf[1] <= 0):
            raise InputError(f"terrain: heightfield cell size {hf[1]} must be > 0")
    return Terrain(n, off, bc, bq, bh, *hf, box_body=bb, has_hfield=heightfield is not None)


def combine(*terrains: Terrain) -> Terrain:
    """Union of terrains (planes and boxes concatenated; at most one may have a heightfield)."""
    hfs = [t for t in terrains if t.has_hfield]
    if len(hfs) > 1:
        raise InputError("terrain: combine() supports at most one heightfield")
    cat = lambda name: np.concatenate([np.asarray(getattr(t, name)) for t in terrains])
    src = hfs[0] if hfs else terrains[0]
    return Terrain(cat("normal"), cat("offset"), cat("box_center"), cat("box_quat"),
                   cat("box_half"), np.asarray(src.hf_origin), np.asarray(src.hf_cell),
                   np.asarray(src.hf_heights),
                   box_body=sum((t.box_body for t in terrains), ()), has_hfield=bool(hfs))


def stack(terrains: Sequence[Terrain]) -> Terrain:
    """A batched terrain (leading axis) from terrains of identical structure, for ``vmap``."""
    return jax.tree_util.tree_map(lambda *xs: np.stack([np.asarray(x) for x in xs]), *terrains)


def flat(height: float = 0.0) -> Terrain:
    """Horizontal ground plane ``z = height`` (m)."""
    return make(planes=[((0.0, 0.0, 1.0), height)])


def _axis_vec(axis) -> np.ndarray:
    if isinstance(axis, str):
        return {"x": np.array([1.0, 0, 0]), "y": np.array([0, 1.0, 0])}[axis]
    a = np.asarray(axis, dtype=np.float64)
    return a / np.linalg.norm(a)


def slope(angle: float, axis="y", point=(0.0, 0.0, 0.0)) -> Terrain:
    """Inclined plane through ``point`` (m, world): the up normal ``e_z`` rotated by ``angle``
    (rad) about ``axis`` (``"x"``, ``"y"`` or a 3-vector, world). ``slope(θ, "y")`` has normal
    ``(sin θ, 0, cos θ)``: it rises towards ``-x`` with gradient ``tan θ``."""
    R = np.asarray(spatial.axis_angle_to_mat(jnp.asarray(_axis_vec(axis)), jnp.asarray(angle)))
    n = R @ np.array([0.0, 0.0, 1.0])
    return make(planes=[(n, float(n @ np.asarray(point, dtype=np.float64)))])


def steps(heights: Sequence[float], length: float | Sequence[float] = 0.3, width: float = 2.0,
          start: float = 0.5, y: float = 0.0, base: float = 0.1, floor: float | None = 0.0,
          yaw: float = 0.0) -> Terrain:
    """Blocks in a row along x (optionally yawed by ``yaw`` rad about the world z axis at the
    origin): block k spans ``x ∈ [start + Σ_{i<k} L_i, start + Σ_{i≤k} L_i]`` (``length``: one
    value or one per block, m), ``|y - y0| ≤ width/2``, and ``z ∈ [-base, heights[k]]``.
    Heights ≥ 0 (m) may go up and down; a block of height 0 is flush with the floor.
    ``floor``: height of a ground plane to add (``None``: no plane)."""
    h = np.asarray(heights, dtype=np.float64).reshape(-1)
    L = np.broadcast_to(np.asarray(length, dtype=np.float64), h.shape)
    if np.any(L <= 0) or width <= 0:
        raise InputError("terrain.steps: lengths and width must be > 0")
    x0 = start + np.concatenate([[0.0], np.cumsum(L)[:-1]])
    c, s = np.cos(yaw), np.sin(yaw)
    q = np.array([np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)])
    boxes = []
    for xk, Lk, hk in zip(x0, L, h):
        cx, cz = xk + Lk / 2, (hk - base) / 2
        boxes.append(((c * cx - s * y, s * cx + c * y, cz), q, (Lk / 2, width / 2, (hk + base) / 2)))
    t = make(boxes=boxes)
    return combine(flat(floor), t) if floor is not None else t


def stairs(num_steps: int = 5, rise: float = 0.05, run: float = 0.3, width: float = 2.0,
           start: float = 0.5, landing: float = 1.0, descend: bool = False, **kw) -> Terrain:
    """A staircase of ``num_steps`` steps of height ``rise`` and depth ``run`` (m) starting at
    ``x = start``, ending in a top ``landing`` (m); ``descend=True`` adds the same stairs going
    down after the landing. Other keywords go to :func:`steps`."""
    up = [rise * (k + 1) for k in range(num_steps)]
    heights = up + [rise * num_steps] + (up[::-1][1:] if descend else [])
    lengths = [run] * num_steps + [landing] + ([run] * (num_steps - 1) if descend else [])
    return steps(heights, lengths, width=width, start=start, **kw)


def rough(heights, cell: float | Sequence[float] = 0.1, origin=None,
          floor: float | None | str = "min") -> Terrain:
    """Heightfield terrain: ``heights`` (H, W) m on nodes spaced ``cell`` (m; one value or
    (dx, dy)); ``origin`` the world xy of node [0, 0] (default: the grid centred at the world
    origin). ``floor``: plane height under/around it (``"min"``: the lowest node; ``None``: no
    plane)."""
    h = np.asarray(heights, dtype=np.float64)
    cell = np.broadcast_to(np.asarray(cell, dtype=np.float64), (2,))
    if origin is None:
        origin = -0.5 * cell * (np.array([h.shape[1], h.shape[0]]) - 1)
    t = make(heightfield=(origin, cell, h))
    if floor is None:
        return t
    return combine(flat(float(h.min()) if floor == "min" else float(floor)), t)


# ------------------------------------------------------------------------------------------
# queries
# ------------------------------------------------------------------------------------------

def _safe_norm(v, axis=-1, keepdims=False):
    s = jnp.sum(v * v, axis=axis, keepdims=keepdims)
    pos = s > 0
    return jnp.where(pos, jnp.sqrt(jnp.where(pos, s, 1.0)), 0.0)


def box_world_poses(terrain: Terrain, body_pos=None, body_rot=None):
    """World centre (NB, 3) and rotation (NB, 3, 3) of every box; body boxes need the body
    poses ``body_pos`` (nbody, 3) and ``body_rot`` (nbody, 3, 3) (world, e.g. from
    :class:`jaxsim.kinematics.Kinematics`; index 0 must be the world)."""
    R = spatial.quat_to_mat(terrain.box_quat)
    c = terrain.box_center
    if terrain.has_body_boxes:
        if body_pos is None or body_rot is None:
            raise InputError("terrain has boxes on bodies: pass body_pos and body_rot")
        b = np.maximum(np.asarray(terrain.box_body, dtype=int), 0)
        isb = (np.asarray(terrain.box_body) >= 0)
        Rb = jnp.where(isb[:, None, None], body_rot[b], jnp.eye(3, dtype=R.dtype))
        pb = jnp.where(isb[:, None], body_pos[b], 0.0)
        c = pb + jnp.einsum("nij,nj->ni", Rb, c)
        R = Rb @ R
    return c, R


def _planes(terrain: Terrain, p):
    depth = terrain.offset - p @ terrain.normal.T  # (P, NP)
    normal = jnp.broadcast_to(terrain.normal, depth.shape + (3,))
    return depth, normal


def _boxes(terrain: Terrain, p, body_pos, body_rot):
    c, R = box_world_poses(terrain, body_pos, body_rot)
    q = jnp.einsum("nji,pnj->pni", R, p[:, None, :] - c)  # (P, NB, 3) box coordinates
    d = jnp.abs(q) - terrain.box_half
    dmax = jnp.max(d, axis=-1)
    outside = jnp.maximum(d, 0.0)
    dist_out = _safe_norm(outside)
    sdf = dist_out + jnp.minimum(dmax, 0.0)
    sgn = jnp.where(q >= 0, 1.0, -1.0).astype(p.dtype)
    face = jax.nn.one_hot(jnp.argmax(d, axis=-1), 3, dtype=p.dtype) * sgn
    n_out = outside * sgn / jnp.where(dist_out > 0, dist_out, 1.0)[..., None]
    n_local = jnp.where((dmax > 0)[..., None], n_out, face)
    return -sdf, jnp.einsum("nij,pnj->pni", R, n_local)


def _hfield_eval(terrain: Terrain, xy):
    """Bilinear height (…,), gradient (…, 2) and in-grid flag at world ``xy`` (…, 2)."""
    H = terrain.hf_heights
    nr, nc = H.shape
    uv = (xy - terrain.hf_origin) / terrain.hf_cell  # (…, 2): (col, row) coordinates
    inside = jnp.all((uv >= 0) & (uv <= jnp.array([nc - 1, nr - 1], uv.dtype)), axis=-1)
    j0 = jnp.clip(jnp.floor(uv[..., 0]), 0, nc - 2).astype(jnp.int32)
    i0 = jnp.clip(jnp.floor(uv[..., 1]), 0, nr - 2).astype(jnp.int32)
    fu = jnp.clip(uv[..., 0] - j0, 0.0, 1.0)
    fv = jnp.clip(uv[..., 1] - i0, 0.0, 1.0)
    h00, h01 = H[i0, j0], H[i0, j0 + 1]
    h10, h11 = H[i0 + 1, j0], H[i0 + 1, j0 + 1]
    h = (h00 * (1 - fu) * (1 - fv) + h01 * fu * (1 - fv) + h10 * (1 - fu) * fv + h11 * fu * fv)
    hx = ((h01 - h00) * (1 - fv) + (h11 - h10) * fv) / terrain.hf_cell[0]
    hy = ((h10 - h00) * (1 - fu) + (h11 - h01) * fu) / terrain.hf_cell[1]
    return h, jnp.stack([hx, hy], -1), inside


def _hfield(terrain: Terrain, p):
    h, g, inside = _hfield_eval(terrain, p[:, :2])
    n = jnp.concatenate([-g, jnp.ones_like(h)[:, None]], -1)
    n = n / jnp.linalg.norm(n, axis=-1, keepdims=True)
    depth = jnp.where(inside, (h - p[:, 2]) * n[:, 2], -FAR)
    return depth[:, None], n[:, None, :]


def _pick(values: jax.Array, k: jax.Array) -> jax.Array:
    """``values[i, k[i]]`` for per-point element choices ``k`` (P,) of ``values`` (P, NE, …),
    as a masked sum over the few elements: elementwise, so it fuses with its neighbours
    (a data-dependent gather's reverse-mode derivative is a ``scatter-add``). Exact."""
    if values.shape[1] == 1:
        return values[:, 0]
    chosen = jnp.arange(values.shape[1]) == k[:, None]
    chosen = chosen.reshape(chosen.shape + (1,) * (values.ndim - 2))
    return jnp.sum(jnp.where(chosen, values, 0), axis=1)


def query(terrain: Terrain, body_pos, body_rot, p: jax.Array, exclude=None) -> SurfaceHit:
    """Deepest terrain surface at world points ``p`` (P, 3) m.

    Returns a :class:`SurfaceHit`: signed penetration ``depth`` (P,) m (> 0 inside the solid),
    the chosen element's outward unit ``normal`` (P, 3, world), the ``body`` the surface
    belongs to (-1: world) and the ``element`` index (planes, then boxes, then heightfield).
    ``body_pos`` (nbody, 3), ``body_rot`` (nbody, 3, 3): world body poses, needed only when
    the terrain has boxes on bodies (else may be ``None``). ``exclude`` (P, NB) bool, optional
    and static: boxes each point must ignore (e.g. boxes on the point's own body).
    Where there is no element at all, ``depth = -FAR`` with normal ``+z``."""
    p = jnp.asarray(p)
    P = p.shape[0]
    depths, normals = [], []
    if terrain.num_planes:
        d, n = _planes(terrain, p)
        depths.append(d)
        normals.append(n)
    if terrain.num_boxes:
        d, n = _boxes(terrain, p, body_pos, body_rot)
        if exclude is not None:
            d = jnp.where(jnp.asarray(exclude), -FAR, d)
        depths.append(d)
        normals.append(n)
    if terrain.has_hfield:
        d, n = _hfield(terrain, p)
        depths.append(d)
        normals.append(n)
    if not depths:
        z = jnp.zeros((P,), jnp.int32)
        return SurfaceHit(jnp.full((P,), -FAR, p.dtype),
                          jnp.broadcast_to(jnp.array([0.0, 0.0, 1.0], p.dtype), (P, 3)),
                          z - 1, z - 1)
    depth = jnp.concatenate(depths, axis=1)  # (P, NE)
    normal = jnp.concatenate(normals, axis=1)  # (P, NE, 3)
    k = jnp.argmax(depth, axis=1)
    elem_body = np.array([-1] * terrain.num_planes + list(terrain.box_body)
                         + [-1] * int(terrain.has_hfield), dtype=np.int32)
    return SurfaceHit(_pick(depth, k), _pick(normal, k), jnp.asarray(elem_body)[k],
                      k.astype(jnp.int32))


def height(terrain: Terrain, xy: jax.Array, body_pos=None, body_rot=None,
           z_top: float = 100.0):
    """Terrain height under world points ``xy`` (…, 2) m: the highest surface a vertical ray
    from ``z_top`` (m) hits, and that surface's outward unit normal (…, 3). Returns
    ``(z, normal)``; ``z = -FAR`` where nothing is hit. Planes with a vertical normal are
    ignored; boxes are intersected exactly (slab test), the heightfield bilinearly."""
    xy = jnp.asarray(xy)
    shape = xy.shape[:-1]
    xy = xy.reshape(-1, 2)
    dtype = xy.dtype
    zs, ns = [], []
    if terrain.num_planes:
        n = terrain.normal
        ok = n[:, 2] > 1e-9
        z = (terrain.offset - xy @ n[:, :2].T) / jnp.where(ok, n[:, 2], 1.0)
        zs.append(jnp.where(ok, z, -FAR))
        ns.append(jnp.broadcast_to(n, z.shape + (3,)))
    if terrain.num_boxes:
        c, R = box_world_poses(terrain, body_pos, body_rot)
        o = jnp.concatenate([xy, jnp.full(xy.shape[:1] + (1,), z_top, dtype)], -1)
        ol = jnp.einsum("nji,pnj->pni", R, o[:, None, :] - c)  # ray origin, box frame
        dl = jnp.broadcast_to(-R[:, 2, :], ol.shape)  # ray direction (0,0,-1), box frame
        h = terrain.box_half
        par = jnp.abs(dl) < 1e-12
        dsafe = jnp.where(par, 1.0, dl)
        t1, t2 = (-h - ol) / dsafe, (h - ol) / dsafe
        tlo = jnp.where(par, jnp.where(jnp.abs(ol) <= h, -jnp.inf, jnp.inf), jnp.minimum(t1, t2))
        thi = jnp.where(par, jnp.where(jnp.abs(ol) <= h, jnp.inf, -jnp.inf), jnp.maximum(t1, t2))
        tnear, tfar = jnp.max(tlo, -1), jnp.min(thi, -1)
        hit = (tnear <= tfar) & (tfar >= 0)
        zs.append(jnp.where(hit, z_top - tnear, -FAR))
        ax = jnp.argmax(tlo, -1)
        sgn = -jnp.sign(jnp.take_along_axis(dl, ax[..., None], -1))
        nl = jax.nn.one_hot(ax, 3, dtype=dtype) * sgn
        ns.append(jnp.einsum("nij,pnj->pni", R, nl))
    if terrain.has_hfield:
        hh, g, inside = _hfield_eval(terrain, xy)
        n = jnp.concatenate([-g, jnp.ones_like(hh)[:, None]], -1)
        zs.append(jnp.where(inside, hh, -FAR)[:, None])
        ns.append((n / jnp.linalg.norm(n, axis=-1, keepdims=True))[:, None, :])
    if not zs:
        return (jnp.full(shape, -FAR, dtype),
                jnp.broadcast_to(jnp.array([0.0, 0.0, 1.0], dtype), shape + (3,)))
    z = jnp.concatenate(zs, 1)
    n = jnp.concatenate(ns, 1)
    k = jnp.argmax(z, 1)
    return _pick(z, k).reshape(shape), _pick(n, k).reshape(shape + (3,))


# ------------------------------------------------------------------------------------------
# from MuJoCo
# ------------------------------------------------------------------------------------------

def _pair_geoms(mjm) -> set[int]:
    return {int(g) for g in np.concatenate([mjm.pair_geom1, mjm.pair_geom2])} if mjm.npair else set()


def geom_collides(mjm, g: int) -> bool:
    """False for geoms MuJoCo would never collide: contype = conaffinity = 0, in no <pair>."""
    return bool(mjm.geom_contype[g] or mjm.geom_conaffinity[g]) or g in _pair_geoms(mjm)


def geoms_collide(mjm, a: int, b: int) -> bool:
    """Whether MuJoCo collides geoms ``a`` and ``b`` of a compiled ``MjModel``: an explicit
    ``<contact><pair>`` of the two always; otherwise (MuJoCo's dynamic pairs, as MJX's
    ``collision_driver``) not when their bodies are an ``<exclude>``d pair, are welded
    together (the same ``body_weldid``), or are parent and child (``filterparent`` on, neither
    welded to the world), nor for two planes or a plane and a heightfield; else when
    ``(contype_a & conaffinity_b) | (contype_b & conaffinity_a)`` is non-zero."""
    import mujoco

    for g1, g2 in zip(mjm.pair_geom1, mjm.pair_geom2):
        if {int(g1), int(g2)} == {a, b}:
            return True
    b1, b2 = sorted((int(mjm.geom_bodyid[a]), int(mjm.geom_bodyid[b])))
    if mjm.nexclude and ((b1 << 16) + b2) in set(int(x) for x in mjm.exclude_signature):
        return False
    w1, w2 = int(mjm.body_weldid[b1]), int(mjm.body_weldid[b2])
    if w1 == w2:
        return False
    filterparent = not (mjm.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_FILTERPARENT)
    p1 = int(mjm.body_weldid[mjm.body_parentid[w1]])
    p2 = int(mjm.body_weldid[mjm.body_parentid[w2]])
    if filterparent and w1 != 0 and w2 != 0 and (w1 == p2 or w2 == p1):
        return False
    G = mujoco.mjtGeom
    types = {int(mjm.geom_type[a]), int(mjm.geom_type[b])}
    if types <= {G.mjGEOM_PLANE, G.mjGEOM_HFIELD} and G.mjGEOM_PLANE in types:
        return False
    return bool((mjm.geom_contype[a] & mjm.geom_conaffinity[b])
                or (mjm.geom_contype[b] & mjm.geom_conaffinity[a]))


def terrain_geoms(mjm) -> list[int]:
    """The geoms of a compiled ``MjModel`` that :func:`terrain_from_mjmodel` turns into
    terrain elements, in element order within each kind (see there)."""
    import mujoco

    G = mujoco.mjtGeom
    collidable = [g for g in range(mjm.ngeom) if geom_collides(mjm, g)]
    root = np.asarray(mjm.body_rootid)
    out = []
    for g in collidable:
        b = int(mjm.geom_bodyid[g])
        t = int(mjm.geom_type[g])
        if int(mjm.body_weldid[b]) == 0:
            if t in (G.mjGEOM_PLANE, G.mjGEOM_BOX, G.mjGEOM_HFIELD):
                out.append(g)
        elif t == G.mjGEOM_BOX:
            others = [o for o in collidable if root[mjm.geom_bodyid[o]] != root[b]
                      and mjm.geom_bodyid[o] != 0 and mjm.body_weldid[mjm.geom_bodyid[o]] != 0]
            if any(geoms_collide(mjm, g, o) for o in others) or _has_site_points(mjm, root, b):
                out.append(g)
    return out


def terrain_from_mjmodel(mjm, qpos=None) -> Terrain:
    """Terrain of a compiled ``mujoco.MjModel``.

    Static geoms (on the world body or welded to it) that MuJoCo would collide become terrain:
    planes (normal = the geom's z axis), boxes, and at most one heightfield (axis-aligned; its
    heights are ``pos_z + data * size[2]``, MuJoCo's layout). Box geoms on moving bodies become
    *body boxes* (their pose in the body frame) when some collidable geom of another kinematic
    tree could touch them (:func:`geoms_collide`) or another tree has ``contact*`` sites: a
    free box on the floor becomes an obstacle a hand can push, while the robot's own sole and
    pelvis boxes stay out of the terrain of a robot alone (self-collision is out of scope).
    Other static geom types (spheres, capsules, meshes, …) are ignored. ``qpos`` (default
    ``qpos0``) only matters for static bodies' poses, which do not depend on it."""
    import mujoco

    data = mujoco.MjData(mjm)
    if qpos is not None:
        data.qpos[:] = qpos
    mujoco.mj_kinematics(mjm, data)
    G = mujoco.mjtGeom
    planes, boxes, box_body, hf = [], [], [], None
    for g in terrain_geoms(mjm):
        b = int(mjm.geom_bodyid[g])
        t = int(mjm.geom_type[g])
        R = data.geom_xmat[g].reshape(3, 3)
        pos = data.geom_xpos[g].copy()
        if int(mjm.body_weldid[b]) != 0:
            boxes.append((mjm.geom_pos[g].copy(), mjm.geom_quat[g].copy(),
                          mjm.geom_size[g].copy()))
            box_body.append(b)
        elif t == G.mjGEOM_PLANE:
            n = R[:, 2]
            planes.append((n, float(n @ pos)))
        elif t == G.mjGEOM_BOX:
            q = np.zeros(4)
            mujoco.mju_mat2Quat(q, R.reshape(9))
            boxes.append((pos, q, mjm.geom_size[g].copy()))
            box_body.append(-1)
        else:
            if hf is not None:
                raise InputError("terrain_from_mjmodel: more than one heightfield geom")
            if not np.allclose(R, np.eye(3), atol=1e-9):
                raise InputError("terrain_from_mjmodel: rotated heightfield geoms are not "
                                 "supported")
            h = int(mjm.geom_dataid[g])
            nr, nc = int(mjm.hfield_nrow[h]), int(mjm.hfield_ncol[h])
            rx, ry, ez, _ = mjm.hfield_size[h]
            adr = int(mjm.hfield_adr[h])
            data_h = np.asarray(mjm.hfield_data[adr:adr + nr * nc]).reshape(nr, nc)
            hf = (pos[:2] - np.array([rx, ry]),
                  np.array([2 * rx / (nc - 1), 2 * ry / (nr - 1)]),
                  pos[2] + ez * data_h)
    return make(planes, boxes, hf, box_body)


def _has_site_points(mjm, root, b) -> bool:
    """A tree other than ``b``'s carries ``contact*`` sites (points that may touch the box)."""
    import mujoco

    for s in range(mjm.nsite):
        name = mujoco.mj_id2name(mjm, mujoco.mjtObj.mjOBJ_SITE, s) or ""
        sb = int(mjm.site_bodyid[s])
        if name.startswith("contact") and sb != 0 and root[sb] != root[b]:
            return True
    return False
