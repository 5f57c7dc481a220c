"""Contact points from every collision geom type (jaxsim.contact.contact_points_from_mjmodel),
checked against MuJoCo C and analytic rest heights: free bodies of each geom type dropped on
a plane settle where MuJoCo settles them and where geometry says they must (a mesh
polyhedron on a face, a capsule lying down, a tilted box falling onto a face, cylinders on a
cap and on their side, an ellipsoid on its shortest axis); which geoms get points follows
MuJoCo's own collision filters (contype/conaffinity, <pair>, <exclude>), read from the
contacts MuJoCo C makes; mesh points are the hull's vertices, subsampled to the budget."""

import numpy as np
import pytest

import jax
import jax.numpy as jnp
import mujoco

from jaxsim import contact, sim
from jaxsim.load import load_mjmodel
from jaxsim.model import from_mjmodel


@pytest.fixture(scope="module", autouse=True)
def x64():
    with jax.enable_x64(True):
        yield


def _quat_between(u, v) -> np.ndarray:
    """wxyz quaternion rotating unit vector u onto unit vector v."""
    u, v = np.asarray(u, float) / np.linalg.norm(u), np.asarray(v, float) / np.linalg.norm(v)
    axis = np.cross(u, v)
    s = np.linalg.norm(axis)
    angle = np.arctan2(s, u @ v)
    return np.concatenate([[np.cos(angle / 2)], np.sin(angle / 2) * axis / s])


def _tilted(q, axis, degrees) -> np.ndarray:
    """q followed by a small world rotation (so nothing starts balanced on an edge)."""
    a = np.radians(degrees) / 2
    r = np.concatenate([[np.cos(a)], np.sin(a) * np.asarray(axis, float)])
    out = np.zeros(4)
    mujoco.mju_mulQuat(out, r, np.asarray(q, float))
    return out


A_OCT = 0.1    # octahedron vertices at ±A_OCT on each axis; a face is A/√3 from the centre
S_TET = 0.08   # regular tetrahedron vertices S (±1, ±1, ±1) (even sign count); face: S/√3
TET_OBJ = "\n".join(
    [f"v {S_TET * x} {S_TET * y} {S_TET * z}" for x, y, z in
     ((1, 1, 1), (1, -1, -1), (-1, 1, -1), (-1, -1, 1))]
    + ["f 1 3 2", "f 1 2 4", "f 1 4 3", "f 2 3 4"]) + "\n"
R_CAP, H_CAP = 0.04, 0.15
BOX = (0.1, 0.08, 0.05)
R_CYL, H_CYL = 0.05, 0.08
ELL = (0.12, 0.08, 0.05)

# (body name, analytic rest height of the body origin = geom centre above the floor, m)
REST = {"oct": A_OCT / np.sqrt(3), "tet": S_TET / np.sqrt(3), "cap": R_CAP, "box": BOX[2],
        "cyl_up": H_CYL, "cyl_side": R_CYL, "ell": ELL[2]}


def _rest_xml(tmp_path) -> str:
    (tmp_path / "tet.obj").write_text(TET_OBJ)
    q = {
        # a face (normal (1,1,1)/√3) turned down, then tilted 4°: it settles onto that face
        "oct": _tilted(_quat_between([1, 1, 1], [0, 0, -1]), [1, 0, 0], 4),
        # the face opposite vertex (1,1,1) (normal -(1,1,1)/√3) turned down, tilted 4°
        "tet": _tilted(_quat_between([-1, -1, -1], [0, 0, -1]), [0, 1, 0], 4),
        "cap": _tilted(_quat_between([0, 0, 1], [1, 0, 0]), [0, 1, 0], 3),
        "box": _tilted([1, 0, 0, 0], [1, 0, 0], 30),  # on its edge, 30° off its face
        "cyl_up": _tilted([1, 0, 0, 0], [1, 0, 0], 3),
        "cyl_side": _tilted(_quat_between([0, 0, 1], [0, 1, 0]), [1, 0, 0], 3),
        "ell": _tilted(_tilted([1, 0, 0, 0], [1, 0, 0], 3), [0, 1, 0], 2),
    }
    geoms = {
        "oct": 'type="mesh" mesh="oct"', "tet": 'type="mesh" mesh="tet"',
        "cap": f'type="capsule" size="{R_CAP} {H_CAP}"',
        "box": 'type="box" size="{} {} {}"'.format(*BOX),
        "cyl_up": f'type="cylinder" size="{R_CYL} {H_CYL}"',
        "cyl_side": f'type="cylinder" size="{R_CYL} {H_CYL}"',
        "ell": 'type="ellipsoid" size="{} {} {}"'.format(*ELL),
    }
    bodies = "\n".join(
        f'<body name="{n}" pos="{0.6 * i} 0 {REST[n] + 0.06}" quat="{" ".join(map(str, q[n]))}">'
        f'<freejoint/><geom name="{n}_g" {geoms[n]} contype="1" conaffinity="0"/></body>'
        for i, n in enumerate(REST))
    oct_vertices = " ".join(f"{A_OCT * x:g}" for v in np.concatenate([np.eye(3), -np.eye(3)])
                            for x in v)
    xml = f"""<mujoco><option timestep="0.001"/>
      <asset><mesh name="oct" vertex="{oct_vertices} 0.02 0.01 0.02"/>
             <mesh name="tet" file="tet.obj"/></asset>
      <worldbody><geom name="floor" type="plane" size="0 0 1"/>{bodies}</worldbody></mujoco>"""
    path = tmp_path / "rest.xml"
    path.write_text(xml)
    return str(path)


SETTLE_S = 1.5
"""Our run (s); MuJoCo C (cheap) runs MUJOCO_SETTLE_S, long enough for its ellipsoid,
which rocks on its curved surface with little damping, to come to rest."""
MUJOCO_SETTLE_S = 4.0


@pytest.fixture(scope="module")
def rest(tmp_path_factory):
    """Body heights (m) and vertical speeds (m/s) at rest: MuJoCo C's and ours (implicit
    Euler, 1 ms). Cylinders and capsules may keep rolling: their height is what rests."""
    path = _rest_xml(tmp_path_factory.mktemp("rest"))
    loaded = load_mjmodel(path)
    mjm = loaded.mjmodel
    data = mujoco.MjData(mjm)
    for _ in range(round(MUJOCO_SETTLE_S / mjm.opt.timestep)):
        mujoco.mj_step(mjm, data)
    ids = {n: mjm.body(n).id for n in REST}
    vz = lambda qvel, b: float(abs(qvel[mjm.jnt_dofadr[mjm.body_jntadr[b]] + 2]))
    theirs = {n: float(data.xpos[b, 2]) for n, b in ids.items()}
    theirs_speed = {n: vz(data.qvel, b) for n, b in ids.items()}
    model = from_mjmodel(mjm, loaded.source)
    scene = sim.build_scene(loaded, model)
    state = sim.start_state(loaded, model, scene)
    _, _, final, _ = sim.simulate(model, scene, state, SETTLE_S, 1e-3, integrator="implicit",
                                  progress=False)
    qpos = np.asarray(final.qpos)
    ours = {n: float(qpos[mjm.jnt_qposadr[mjm.body_jntadr[b]] + 2]) for n, b in ids.items()}
    ours_speed = {n: vz(np.asarray(final.qvel), b) for n, b in ids.items()}
    return {"mjm": mjm, "points": scene.points, "ours": ours, "theirs": theirs,
            "theirs_speed": theirs_speed, "ours_speed": ours_speed,
            "mass": {n: float(mjm.body_subtreemass[b]) for n, b in ids.items()}}


# MuJoCo's soft contact rests its bodies slightly in the plane (solref 0.02 s, solimp
# 0.9..0.95): below 1.5 mm for these 0.4-3 kg bodies; ours rests m g / (n K) deep.
MUJOCO_PENETRATION = 1.5e-3


@pytest.mark.parametrize("name", list(REST))
def test_rest_height_matches_mujoco_and_geometry(rest, name):
    """Each body settles at its analytic height: ours within its static spring
    penetration (m g / K: all its weight on one point, the largest it can be), MuJoCo's
    within its soft-contact penetration; so the two agree to that."""
    assert rest["ours_speed"][name] < 1e-3  # at rest
    assert rest["theirs_speed"][name] < 1e-2  # MuJoCo's ellipsoid still rocks at 2.5 mm/s
    h = REST[name]
    ours, theirs = rest["ours"][name], rest["theirs"][name]
    static = rest["mass"][name] * 9.81 / 1e5
    assert h - static - 1e-6 <= ours <= h + 1e-6, (name, ours, h)
    assert abs(theirs - h) <= MUJOCO_PENETRATION, (name, theirs, h)
    assert abs(ours - theirs) <= MUJOCO_PENETRATION + static


def test_rest_heights_are_not_the_bounding_box(rest):
    """The mesh bodies' bounding boxes would rest them elsewhere (the octahedron on its
    box's corners at A_OCT, 4.2 cm higher): the test can tell the hull from the box."""
    assert rest["ours"]["oct"] < A_OCT - 0.04
    assert rest["ours"]["tet"] < S_TET - 0.03


def test_mesh_points_are_the_hull_vertices(rest):
    """The octahedron's points are its 6 hull vertices (MuJoCo's hull leaves the interior
    vertex out), in the body frame (the body origin is the mesh centre here)."""
    mjm, pts = rest["mjm"], rest["points"]
    b = mjm.body("oct").id
    mine = np.asarray(pts.pos)[[i for i, bb in enumerate(pts.body) if bb == b]]
    assert len(mine) == 6
    R = np.zeros(9)
    mujoco.mju_quat2Mat(R, mjm.geom_quat[mjm.geom("oct_g").id])
    local = (mine - mjm.geom_pos[mjm.geom("oct_g").id]) @ R.reshape(3, 3)
    want = A_OCT * np.concatenate([np.eye(3), -np.eye(3)])
    d = np.linalg.norm(local[:, None] - want[None], axis=-1)
    # MuJoCo stores mesh vertices in float32
    assert np.allclose(d.min(axis=1), 0, atol=1e-7) and len(set(d.argmin(axis=1))) == 6


def test_mesh_budget_farthest_points():
    """A mesh whose hull has 40 vertices gets ``mesh_points`` of them: the budget, every
    point a hull vertex, the first the farthest from the centroid, each next the farthest
    from those before (greedy: no two closer than the last pick's distance)."""
    rng = np.random.default_rng(3)
    v = rng.normal(size=(40, 3))
    v = 0.1 * v / np.linalg.norm(v, axis=1, keepdims=True) * (1 + 0.2 * rng.uniform(size=(40, 1)))
    xml = f"""<mujoco><asset><mesh name="m" vertex="{' '.join(f'{x:.6f}' for x in v.ravel())}"/>
      </asset><worldbody><geom type="plane" size="0 0 1"/>
      <body name="b" pos="0 0 1"><freejoint/><geom name="g" type="mesh" mesh="m"/></body>
      </worldbody></mujoco>"""
    mjm = mujoco.MjModel.from_xml_string(xml)
    hull = contact.mesh_hull_vertices(mjm, 0)
    g = mjm.geom("g").id
    for budget in (1, 8, contact.MESH_POINTS, 200):
        pts = contact.contact_points_from_mjmodel(mjm, mesh_points=budget)
        assert pts.num == min(budget, len(hull))
        R = np.zeros(9)
        mujoco.mju_quat2Mat(R, mjm.geom_quat[g])
        local = (np.asarray(pts.pos) - mjm.geom_pos[g]) @ R.reshape(3, 3)
        d = np.linalg.norm(local[:, None] - hull[None], axis=-1)
        assert np.allclose(d.min(axis=1), 0, atol=1e-7)  # hull vertices (float32)
        assert len(set(d.argmin(axis=1))) == pts.num  # distinct
        if budget == 8:
            first = np.linalg.norm(hull - hull.mean(0), axis=1).max()
            assert np.linalg.norm(local[0] - hull.mean(0)) == pytest.approx(first)
            gaps = [np.linalg.norm(local[:k] - local[k], axis=1).min() for k in range(1, 8)]
            assert all(a >= b - 1e-12 for a, b in zip(gaps, gaps[1:]))  # non-increasing
    with pytest.raises(ValueError, match="mesh points"):
        contact.contact_points_from_mjmodel(mjm, mesh_points=0)


FILTER_XML = """
<mujoco>
  <worldbody>
    <geom name="floor" type="plane" size="0 0 1"/>
    <body name="plain" pos="0 0 0.02"><freejoint/>
      <geom name="plain" type="sphere" size="0.05"/></body>
    <body name="wrong_bits" pos="1 0 0.02"><freejoint/>
      <geom name="type2" type="sphere" size="0.05" contype="2" conaffinity="0"/>
      <geom name="affinity2" type="sphere" size="0.05" pos="0 0.2 0" contype="0" conaffinity="2"/>
      <geom name="affinity1" type="sphere" size="0.05" pos="0 0.4 0" contype="0" conaffinity="1"/>
    </body>
    <body name="paired" pos="2 0 0.02"><freejoint/>
      <geom name="ghost_paired" type="capsule" size="0.03 0.1" euler="0 90 0" contype="0" conaffinity="0"/>
      <geom name="ghost" type="sphere" size="0.05" pos="0 0.3 0" contype="0" conaffinity="0"/>
    </body>
    <body name="excluded" pos="3 0 0.02"><freejoint/>
      <geom name="excluded" type="ellipsoid" size="0.06 0.05 0.04"/></body>
    <body name="arm" pos="4 0 0.02"><freejoint/>
      <geom name="arm" type="cylinder" size="0.04 0.05" contype="4" conaffinity="4"/>
      <body name="hand" pos="0.3 0 0"><joint type="hinge"/>
        <geom name="hand" type="sphere" size="0.05" contype="4" conaffinity="1"/></body>
    </body>
  </worldbody>
  <contact>
    <pair geom1="ghost_paired" geom2="floor"/>
    <exclude body1="world" body2="excluded"/>
  </contact>
</mujoco>
"""


def test_filters_give_the_geoms_mujoco_collides():
    """Every geom overlaps the floor: the geoms with contact points are exactly those MuJoCo
    C makes a contact for with the floor (contype/conaffinity bits, an explicit <pair>
    regardless of bits, an <exclude>d body pair)."""
    mjm = mujoco.MjModel.from_xml_string(FILTER_XML)
    data = mujoco.MjData(mjm)
    mujoco.mj_forward(mjm, data)
    floor = mjm.geom("floor").id
    theirs = {mjm.geom(int(g1 if g2 == floor else g2)).name
              for g1, g2 in zip(data.contact.geom1[:data.ncon], data.contact.geom2[:data.ncon])
              if floor in (g1, g2)}
    pts = contact.contact_points_from_mjmodel(mjm)
    ours = {n.split("/")[0] for n in pts.names}
    assert ours == theirs
    assert theirs == {"plain", "affinity1", "ghost_paired", "hand"}  # the cases above


def test_no_terrain_geoms_keeps_every_collidable_geom():
    """A model without terrain geoms (its terrain given later, e.g. jaxsim walk's) keeps the
    geoms MuJoCo could collide at all; contype = conaffinity = 0 ones give nothing."""
    mjm = mujoco.MjModel.from_xml_string("""<mujoco><worldbody>
      <body><freejoint/><geom name="a" type="sphere" size="0.1" contype="2" conaffinity="0"/>
      <geom name="b" type="sphere" size="0.1" contype="0" conaffinity="0"/></body>
      </worldbody></mujoco>""")
    assert contact.contact_points_from_mjmodel(mjm).names == ("a",)


def test_capsule_and_cylinder_point_sets():
    """Capsule: its two cap centres with its radius; with ``capsule_spacing`` s, sphere
    centres along the axis from cap to cap at most s r apart. Cylinder: rim points on both
    caps (radius 0) and inscribed spheres of its radius touching the side."""
    mjm = mujoco.MjModel.from_xml_string(f"""<mujoco><worldbody>
      <geom type="plane" size="0 0 1"/>
      <body><freejoint/><geom name="short" type="capsule" size="0.05 0.1"/>
      <geom name="cyl" type="cylinder" size="{R_CYL} {H_CYL}" pos="2 0 0"/></body>
      </worldbody></mujoco>""")
    pts = contact.contact_points_from_mjmodel(mjm)
    pos, rad = np.asarray(pts.pos), np.asarray(pts.radius)
    short = list(pts.indices("short/"))
    np.testing.assert_allclose(np.sort(pos[short, 2]), [-0.1, 0.1])
    np.testing.assert_allclose(rad[short], 0.05)
    dense = contact.contact_points_from_mjmodel(mjm, capsule_spacing=0.7)
    z = np.sort(np.asarray(dense.pos)[list(dense.indices("short/")), 2])
    assert z[0] == pytest.approx(-0.1) and z[-1] == pytest.approx(0.1)
    assert len(z) == 7 and np.diff(z).max() <= 0.7 * 0.05 + 1e-12  # ceil(0.2/0.035) = 6 gaps
    cyl = list(pts.indices("cyl/"))
    rim = [i for i in cyl if rad[i] == 0]
    spheres = [i for i in cyl if rad[i] > 0]
    assert len(rim) == 2 * contact.CYLINDER_RIM_POINTS
    local = pos[rim] - [2, 0, 0]
    np.testing.assert_allclose(np.hypot(local[:, 0], local[:, 1]), R_CYL)
    np.testing.assert_allclose(np.abs(local[:, 2]), H_CYL)
    np.testing.assert_allclose(rad[spheres], R_CYL)
    np.testing.assert_allclose(np.abs(pos[spheres, 2]) + R_CYL, H_CYL)  # touch the caps


RIDGE_XML = """<mujoco><worldbody>
  <geom type="plane" size="0 0 1"/>
  <geom name="ridge" type="box" size="0.002 1 0.05" pos="0 0 0.05"/>
  <body name="cap" pos="{x} 0 {z}"><freejoint/>
    <geom type="capsule" size="{r} 0.15" euler="0 90 0"/></body>
</worldbody></mujoco>"""


def test_capsule_across_a_ridge():
    """A capsule (r = 3 cm, half-length 15 cm) lying across a 4 mm wide ridge, its true
    surface touching the ridge's top 12 mm from its centre: its cap spheres, far beyond the
    ridge, are 10 cm above the floor (nothing holds it); with capsule_spacing 1 the sphere
    nearest the ridge is d = 1 cm from the ridge's edge, and its depth is the analytic
    r - √(d² + r²) = -1.6 mm (the box's signed distance to the edge), within the stated
    sag r (1 - √(1 - 1/4))."""
    from jaxsim import kinematics, terrain
    from jaxsim.model import from_mjmodel

    r = 0.03
    mjm = mujoco.MjModel.from_xml_string(RIDGE_XML.format(x=0.012, z=0.1 + r, r=r))
    model = from_mjmodel(mjm)
    ter = terrain.terrain_from_mjmodel(mjm)
    kin = kinematics.forward_kinematics(model, jnp.asarray(mjm.qpos0))
    for spacing, want in ((None, r - 0.1 - r), (1.0, r - np.hypot(0.01, r))):
        pts = contact.contact_points_from_mjmodel(mjm, capsule_spacing=spacing)
        depth, _ = contact.penetration_depths(model, pts, ter, kin)
        assert float(np.max(depth)) == pytest.approx(want, abs=1e-12), spacing
    assert want >= -r * (1 - np.sqrt(0.75))
