"""Terrain: heights, normals and depths of planes, slopes, steps, heightfields, boxes; MuJoCo
import; batches of terrains under vmap without recompiling."""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from jaxsim import terrain as T


@pytest.fixture(scope="module", autouse=True)
def x64():
    with jax.enable_x64(True):
        yield


_query = jax.jit(T.query)
_height = jax.jit(T.height)


def q(terrain, p, body_pos=None, body_rot=None, exclude=None):
    return _query(terrain, body_pos, body_rot, jnp.asarray(p, jnp.float64), exclude)


def height(terrain, xy, body_pos=None, body_rot=None):
    return _height(terrain, jnp.asarray(xy, jnp.float64), body_pos, body_rot)


def test_flat_depth_normal():
    t = T.flat(0.2)
    hit = q(t, [[0, 0, 0.15], [1, 2, 0.3], [5, -3, 0.2]])
    np.testing.assert_allclose(hit.depth, [0.05, -0.1, 0.0], atol=1e-15)
    np.testing.assert_allclose(hit.normal, np.tile([0, 0, 1.0], (3, 1)))
    assert np.all(np.asarray(hit.body) == -1) and np.all(np.asarray(hit.element) == 0)


def test_slope_plane_distance_and_height():
    th = 0.3
    t = T.slope(th, "y", point=(0.0, 0.0, 0.1))
    n = np.array([np.sin(th), 0.0, np.cos(th)])
    np.testing.assert_allclose(np.asarray(t.normal)[0], n, atol=1e-15)
    rng = np.random.default_rng(0)
    p = rng.normal(size=(20, 3))
    hit = q(t, p)
    np.testing.assert_allclose(hit.depth, -(p - [0, 0, 0.1]) @ n, atol=1e-14)
    xy = rng.normal(size=(20, 2))
    z, nz = height(t, jnp.asarray(xy))
    np.testing.assert_allclose(z, 0.1 - np.tan(th) * xy[:, 0], atol=1e-13)  # rises towards -x
    np.testing.assert_allclose(nz, np.tile(n, (20, 1)), atol=1e-15)


def test_box_depth_normal_rotated():
    ang = 0.4
    quat = [np.cos(ang / 2), 0, 0, np.sin(ang / 2)]  # yaw
    t = T.make(boxes=[((1.0, 2.0, 0.5), quat, (0.3, 0.2, 0.1))])
    R = np.array([[np.cos(ang), -np.sin(ang), 0], [np.sin(ang), np.cos(ang), 0], [0, 0, 1]])
    local = np.array([[0.05, 0.02, 0.07],   # inside, nearest the top face (0.03 away)
                      [0.28, 0.0, 0.0],     # inside, nearest +x face (0.02 away)
                      [0.0, -0.5, 0.0],     # outside below -y face by 0.3
                      [0.4, 0.3, 0.1]])     # outside near the +x+y edge: distance sqrt(.01+.01)
    p = np.array([1.0, 2.0, 0.5]) + local @ R.T
    hit = q(t, p)
    np.testing.assert_allclose(hit.depth, [0.03, 0.02, -0.3, -np.sqrt(0.02)], atol=1e-13)
    n_loc = np.array([[0, 0, 1], [1, 0, 0], [0, -1, 0], [1 / np.sqrt(2), 1 / np.sqrt(2), 0]])
    np.testing.assert_allclose(hit.normal, n_loc @ R.T, atol=1e-13)


def test_steps_and_stairs_heights_and_risers():
    t = T.steps([0.1, 0.25, 0.0], length=[0.3, 0.4, 0.5], start=1.0, width=1.0)
    xs = np.array([0.5, 1.1, 1.29, 1.31, 1.69, 1.75, 2.1, 2.5, 1.2])
    ys = np.array([0, 0, 0, 0, 0, 0, 0, 0, 0.7])  # last one beside the blocks
    z, n = height(t, jnp.stack([xs, ys], -1))
    np.testing.assert_allclose(z, [0, 0.1, 0.1, 0.25, 0.25, 0.0, 0.0, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(np.asarray(n)[:, 2], 1.0)
    # a point pushed into the riser of the second block from the front: -x normal
    hit = q(t, [[1.305, 0.0, 0.2], [1.2, 0.0, 0.09]])
    np.testing.assert_allclose(hit.depth, [0.005, 0.01], atol=1e-12)
    np.testing.assert_allclose(hit.normal, [[-1, 0, 0], [0, 0, 1]], atol=1e-12)
    s = T.stairs(num_steps=3, rise=0.05, run=0.25, start=0.5, landing=0.6, descend=True)
    z, _ = height(s, jnp.array([[0.6, 0], [0.8, 0], [1.1, 0], [1.5, 0], [1.9, 0], [2.2, 0],
                                  [2.5, 0]]))
    np.testing.assert_allclose(z, [0.05, 0.10, 0.15, 0.15, 0.10, 0.05, 0.0], atol=1e-12)


def test_heightfield_bilinear_and_normal_by_hand():
    H = np.array([[0.0, 0.1, 0.3], [0.2, 0.05, 0.0]])  # rows: y = oy, oy + dy
    t = T.rough(H, cell=(0.5, 0.4), origin=(-1.0, 2.0), floor=None)
    x, y = -1.0 + 0.5 * 1.3, 2.0 + 0.4 * 0.25  # cell (row 0, col 1), fu = .3, fv = .25
    fu, fv = 0.3, 0.25
    h00, h01, h10, h11 = 0.1, 0.3, 0.05, 0.0
    h = (1 - fu) * (1 - fv) * h00 + fu * (1 - fv) * h01 + (1 - fu) * fv * h10 + fu * fv * h11
    hx = ((h01 - h00) * (1 - fv) + (h11 - h10) * fv) / 0.5
    hy = ((h10 - h00) * (1 - fu) + (h11 - h01) * fu) / 0.4
    n = np.array([-hx, -hy, 1.0]) / np.linalg.norm([-hx, -hy, 1.0])
    z, nz = height(t, jnp.array([[x, y]]))
    np.testing.assert_allclose(z, [h], atol=1e-14)
    np.testing.assert_allclose(nz[0], n, atol=1e-14)
    hit = q(t, [[x, y, h - 0.01], [x, y, h + 0.02], [5.0, 5.0, -1.0]])
    np.testing.assert_allclose(hit.depth[:2], [0.01 * n[2], -0.02 * n[2]], atol=1e-14)
    np.testing.assert_allclose(hit.normal[0], n, atol=1e-14)
    assert float(hit.depth[2]) == -T.FAR  # outside the grid: no heightfield
    # with a floor under it, outside the grid the floor (at the lowest node) is there
    tf = T.rough(H, cell=(0.5, 0.4), origin=(-1.0, 2.0))
    np.testing.assert_allclose(q(tf, [[5.0, 5.0, -0.01]]).depth, [0.01], atol=1e-14)


def test_body_box_follows_body_and_exclusion():
    t = T.combine(T.flat(), T.make(boxes=[((0.1, 0, 0), (1, 0, 0, 0), (0.2, 0.2, 0.2))],
                                   box_body=[1]))
    body_pos = jnp.array([[0.0, 0, 0], [1.0, 0, 0.2]])
    c, s = np.cos(0.5), np.sin(0.5)
    body_rot = jnp.array([np.eye(3), [[c, -s, 0], [s, c, 0], [0, 0, 1]]])
    centre = np.array([1.0, 0, 0.2]) + np.array([c * 0.1, s * 0.1, 0])
    p = [centre + [0, 0, 0.19]]
    hit = q(t, p, body_pos, body_rot)
    np.testing.assert_allclose(hit.depth, [0.01], atol=1e-13)
    np.testing.assert_allclose(hit.normal, [[0, 0, 1]], atol=1e-13)
    assert int(hit.body[0]) == 1 and int(hit.element[0]) == 1
    hit = q(t, p, body_pos, body_rot, exclude=np.array([[True]]))
    assert int(hit.body[0]) == -1 and float(hit.depth[0]) < 0  # only the floor is left
    with pytest.raises(ValueError, match="body_pos"):
        q(t, p)


def test_empty_terrain_and_zero_box():
    t = T.make()
    hit = q(t, [[0, 0, -1.0]])
    assert float(hit.depth[0]) == -T.FAR
    tz = T.make(boxes=[((0, 0, 0), (1, 0, 0, 0), (0, 0, 0))])  # a padding box: never inside
    assert float(q(tz, [[0.0, 0.0, 0.0]]).depth[0]) <= 0.0


def test_depth_gradients_reach_leaves():
    t = T.combine(T.slope(0.2), T.steps([0.1], start=0.0), T.rough(np.zeros((3, 3)), floor=None))
    p = jnp.array([[0.15, 0.0, 0.05], [0.25, 0.05, 0.095]])

    def f(t):
        return jnp.sum(T.query(t, None, None, p).depth)

    g = jax.jit(jax.grad(f))(t.astype(jnp.float64))
    assert all(np.all(np.isfinite(np.asarray(x))) for x in jax.tree_util.tree_leaves(g))
    # the box top is the deepest surface for both points: d depth / d box z = 1 per point
    np.testing.assert_allclose(g.box_center[0, 2], 2.0, atol=1e-12)


def test_vmap_batch_of_terrains_no_recompile():
    traces = []

    @jax.jit
    def batched(terr, p):
        traces.append(1)
        return jax.vmap(lambda t: T.query(t, None, None, p).depth)(terr)

    def make_batch(seed, n=64):
        rng = np.random.default_rng(seed)
        ts = [T.combine(T.slope(rng.uniform(-0.3, 0.3), "x"),
                        T.steps(rng.uniform(0, 0.2, 2), start=0.2),
                        T.rough(rng.uniform(0, 0.05, (4, 5)), cell=0.3, floor=None))
              for _ in range(n)]
        return T.stack(ts)

    p = jnp.array([[0.3, 0.0, 0.05], [1.5, 0.2, 0.0], [0.0, 0.0, -0.1]])
    b1, b2 = make_batch(1), make_batch(2)
    d1 = batched(b1, p)
    d2 = batched(b2, p)
    assert d1.shape == (64, 3) and len(traces) == 1
    assert not np.allclose(d1, d2)
    # each batch member equals its own unbatched query
    one = jax.tree_util.tree_map(lambda x: x[5], b2)
    np.testing.assert_allclose(d2[5], q(one, p).depth, atol=1e-14)


# ---------------------------------------------------------------------------------- MuJoCo

SCENE = """
<mujoco>
  <asset><hfield name="hf" nrow="3" ncol="4" size="1.5 1 0.5 0.1"
                 elevation="0 1 2 3  4 5 6 7  8 9 10 11"/></asset>
  <worldbody>
    <geom name="floor" type="plane" size="0 0 1"/>
    <geom name="ramp" type="plane" size="1 1 1" pos="5 0 0" euler="0 -0.2 0"/>
    <geom name="step" type="box" size="0.3 0.5 0.05" pos="2 0 0.05" euler="0 0 0.3"/>
    <geom name="ghost" type="box" size="1 1 1" pos="0 0 0" contype="0" conaffinity="0" group="3"/>
    <geom name="terrain" type="hfield" hfield="hf" pos="-4 0.3 0.05"/>
    <body name="fixed" pos="0 3 0"><geom type="box" size="0.1 0.1 0.1"/></body>
    <body name="crate" pos="1 1 0.1"><freejoint/><geom type="box" size="0.1 0.2 0.1" pos="0 0 0.01"/></body>
    <body name="robot" pos="0 -2 1"><freejoint/><geom type="sphere" size="0.05"/>
      <body name="arm"><joint type="hinge"/><geom type="box" size="0.05 0.05 0.05" contype="1"
                                                   conaffinity="0"/></body></body>
  </worldbody>
</mujoco>
"""


def test_terrain_from_mjmodel_matches_mujoco():
    mjm = mujoco.MjModel.from_xml_string(SCENE)
    t = T.terrain_from_mjmodel(mjm)
    assert t.num_planes == 2 and t.has_hfield
    crate = mujoco.mj_name2id(mjm, mujoco.mjtObj.mjOBJ_BODY, "crate")
    arm = mujoco.mj_name2id(mjm, mujoco.mjtObj.mjOBJ_BODY, "arm")
    # world: step + welded "fixed" body; moving: crate (touchable by the robot) and the
    # robot's arm box (touchable by the crate); the ghost box is not collidable
    assert sorted(t.box_body) == sorted((-1, -1, crate, arm))
    data = mujoco.MjData(mjm)
    mujoco.mj_forward(mjm, data)
    gid = np.zeros(1, np.int32)
    pts = [(0.7, -0.4), (2.0, 0.0), (2.2, 0.1), (0.0, 3.0), (5.3, 0.2), (4.7, -0.5)]
    # heightfield grid nodes (MuJoCo triangulates cells; nodes are exact)
    nudge = lambda k, n: 1e-9 * (k == 0) - 1e-9 * (k == n - 1)
    pts += [(-5.5 + 1.0 * j + nudge(j, 4), -0.7 + 1.0 * i + nudge(i, 3))
            for i in range(3) for j in range(4)]
    xy = np.array(pts)
    z, _ = height(t, xy, data.xpos, data.xmat.reshape(-1, 3, 3))
    for k, (x, y) in enumerate(pts):
        d = mujoco.mj_ray(mjm, data, np.array([x, y, 3.0]), np.array([0, 0, -1.0]),
                          np.array([1, 1, 1, 0, 1, 1], np.uint8), 1, crate, gid)
        np.testing.assert_allclose(z[k], 3.0 - d, atol=1e-6, err_msg=f"height at {x, y}")


def test_humanoid_floor_only():
    from pathlib import Path
    mjm = mujoco.MjModel.from_xml_path(str(Path(__file__).parents[1] / "assets" / "humanoid.xml"))
    t = T.terrain_from_mjmodel(mjm)
    assert t.num_planes == 1 and t.num_boxes == 0 and not t.has_hfield
