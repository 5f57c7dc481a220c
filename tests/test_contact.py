"""Contact (eqs. 46–52): the force law, contact points from MJCF, generalised forces, moving
boxes, rolling, ZMP / wrenches / support polygon, and dynamic laws through the integrator:
resting penetration, sliding on a slope, sticking on a gentler one, bounce restitution."""

import functools
from pathlib import Path

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from jaxsim import contact as C
from jaxsim import kinematics
from jaxsim import model as jm
from jaxsim import terrain as T

ASSET = Path(__file__).resolve().parents[1] / "assets" / "humanoid.xml"


@pytest.fixture(scope="module", autouse=True)
def x64():
    with jax.enable_x64(True):
        yield


def params(mode="hard", K=1e4, D=50.0, ms=0.8, md=0.6, w=1e-5, eps=0.05):
    return C.contact_params(K, D, ms, md, w, eps, mode)


_law = jax.jit(C.contact_forces)


def law(par, depth, n, p, v, anchor, cont):
    a = lambda x: jnp.asarray(np.atleast_1d(x), jnp.float64)
    f, an, act, _, _ = _law(par, a(depth), a(n).reshape(-1, 3), a(p).reshape(-1, 3),
                            a(v).reshape(-1, 3), a(anchor).reshape(-1, 3),
                            jnp.asarray(np.atleast_1d(cont)))
    return np.asarray(f), np.asarray(an), np.asarray(act)


def frame(n):
    n = np.asarray(n, float) / np.linalg.norm(n)
    t1 = np.cross(n, [1.0, 0, 0])
    t1 /= np.linalg.norm(t1)
    return n, t1, np.cross(n, t1)


N_TILT, T1, T2 = frame([0.3, -0.2, 1.0])
P0 = np.array([0.4, -0.1, 0.02])


# ------------------------------------------------------------------------------ force law

def test_stick_force_is_the_spring_damper():
    par = params()  # K 1e4, D 50, μs 0.8
    v = 0.01 * T1 - 0.02 * N_TILT  # approaching at 2 cm/s
    anchor = P0 - (1e-4 * T1 + 2e-4 * T2) + 5e-4 * N_TILT  # normal offset is ignored
    f, an, act = law(par, 1e-3, N_TILT, P0, v, anchor, True)
    fn = 1e4 * 1e-3 + 50 * 0.02  # K δ + D δ̇ = 11 N
    ft = -1e4 * (1e-4 * T1 + 2e-4 * T2) - 50 * 0.01 * T1  # -K Δx_t - D Δẋ_t
    np.testing.assert_allclose(f[0], fn * N_TILT + ft, atol=1e-12)
    np.testing.assert_allclose(an[0], anchor, atol=1e-15)  # sticking: the anchor stays
    assert act[0]


def test_slip_force_is_mu_dynamic_opposing_and_anchor_moves():
    par = params()
    v = 0.01 * T1
    anchor = P0 - 2e-3 * T1  # trial force 20.5 N > μs F_n = 8 N: slips
    f, an, _ = law(par, 1e-3, N_TILT, P0, v, anchor, True)
    fn = 10.0
    np.testing.assert_allclose(f[0] @ N_TILT, fn, atol=1e-12)
    ft = f[0] - (f[0] @ N_TILT) * N_TILT
    np.testing.assert_allclose(ft, -0.6 * fn * T1, atol=1e-12)  # |F_t| = μd F_n, against slip
    # the moved anchor makes the spring alone equal to the slip force
    dx = P0 - an[0]
    dx_t = dx - (dx @ N_TILT) * N_TILT
    np.testing.assert_allclose(-1e4 * dx_t, ft, atol=1e-12)
    # a skewed trial force: still |F_t| = μd F_n, along the trial force -K Δx - D v
    anchor2 = P0 - 2e-3 * T1 + 1e-3 * T2
    f2, _, _ = law(par, 1e-3, N_TILT, P0, v, anchor2, True)
    ft2 = f2[0] - (f2[0] @ N_TILT) * N_TILT
    trial = -1e4 * (2e-3 * T1 - 1e-3 * T2) - 50 * v
    np.testing.assert_allclose(ft2, 6.0 * trial / np.linalg.norm(trial), atol=1e-12)


@pytest.mark.parametrize("mode", ["hard", "smooth"])
def test_normal_force_never_pulls(mode):
    par = params(mode)
    vn = np.linspace(-1.0, 1.0, 41)  # separating fast at the end: K δ - D v_n < 0
    depth = np.full_like(vn, 1e-3)
    f, _, _ = law(par, depth, np.tile(N_TILT, (41, 1)), np.tile(P0, (41, 1)),
                  vn[:, None] * N_TILT + 0.05 * T2, np.tile(P0, (41, 1)), np.ones(41, bool))
    fn = f @ N_TILT
    assert np.all(fn >= 0)
    if mode == "hard":
        np.testing.assert_allclose(fn, np.maximum(0, 10.0 - 50 * vn), atol=1e-12)
        # no normal force: no friction either
        np.testing.assert_allclose(f[vn > 0.2], 0.0, atol=1e-12)
    # out of contact: nothing (hard), exponentially little (smooth)
    f, _, act = law(par, -1e-3, N_TILT, P0, -0.5 * N_TILT + T1, P0, False)
    assert not act[0]
    assert np.linalg.norm(f) <= (0.0 if mode == "hard" else 1e-20)


def test_new_contact_anchors_where_it_touches():
    par = params()
    far_anchor = P0 + 0.3 * T1  # stale, from an earlier contact
    v = 0.02 * T2
    f, an, _ = law(par, 1e-3, N_TILT, P0, v, far_anchor, False)
    np.testing.assert_allclose(f[0], 10.0 * N_TILT - 50 * v, atol=1e-12)  # damper only
    np.testing.assert_allclose(an[0], P0, atol=1e-15)


def test_smooth_tends_to_hard():
    rng = np.random.default_rng(3)
    n = 400
    normal = np.tile(N_TILT, (n, 1))
    depth = rng.uniform(-2e-3, 3e-3, n)
    dxt = rng.normal(size=(n, 2)) * 5e-4
    anchor = P0 - dxt[:, :1] * T1 - dxt[:, 1:] * T2
    v = rng.normal(size=(n, 3)) * 0.05
    cont = rng.uniform(size=n) < 0.8
    hard = law(params("hard"), depth, normal, np.tile(P0, (n, 1)), v, anchor, cont)
    # stay away from the law's kinks (the surface, the friction-cone edge, the clamp)
    fn_h = hard[0] @ N_TILT
    vn = v @ N_TILT
    trial = -1e4 * (np.where(cont[:, None], dxt[:, :1] * T1 + dxt[:, 1:] * T2, 0)) - 50 * (
        v - vn[:, None] * N_TILT)
    ratio = np.linalg.norm(trial, axis=1) / np.maximum(0.8 * fn_h, 1e-9)
    ok = (np.abs(depth) > 2e-4) & (np.abs(ratio - 1) > 0.05) & (
        np.abs(1e4 * depth - 50 * vn) > 0.5)
    assert ok.sum() > 150
    errs = []
    for w, eps in [(1e-5, 1e-2), (1e-7, 1e-4), (1e-9, 1e-6)]:
        sm = law(params("smooth", w=w, eps=eps), depth, normal, np.tile(P0, (n, 1)), v, anchor,
                 cont)
        errs.append((np.abs(sm[0] - hard[0])[ok].max(), np.abs(sm[1] - hard[1])[ok].max()))
    errs = np.array(errs)
    assert np.all(np.diff(errs[:, 0]) < 0), errs
    assert errs[-1, 0] < 1e-6 and errs[-1, 1] < 1e-9, errs  # N, m


def test_smooth_law_has_finite_gradients_at_the_kinks():
    par = params("smooth")

    def total(par, depth, v):
        f, an = C.contact_forces(par, depth, jnp.tile(jnp.asarray(N_TILT), (3, 1)),
                                 jnp.tile(jnp.asarray(P0), (3, 1)), v,
                                 jnp.tile(jnp.asarray(P0), (3, 1)), jnp.ones(3, bool))[:2]
        return jnp.sum(f ** 2) + jnp.sum(an ** 2)

    # exactly at the surface, at zero tangential force, at the clamp
    depth = jnp.array([0.0, 1e-3, 1e-3])
    v = jnp.array([[0.0, 0, 0], [0, 0, 0], list(0.2 * N_TILT)])
    g = jax.jit(jax.grad(total, argnums=(0, 1, 2)))(par, depth, v)
    for leaf in jax.tree_util.tree_leaves(g):
        assert np.all(np.isfinite(np.asarray(leaf)))
    assert abs(float(g[0].stiffness)) > 0


def test_validate_contact_params():
    C.validate_contact_params(params())
    for kw, msg in [({"stiffness": -1.0}, "stiffness K"), ({"damping": -2.0}, "damping D"),
                    ({"mu_static": -0.1, "mu_dynamic": 0.0}, "mu_static"),
                    ({"mu_dynamic": -0.5}, "mu_dynamic"),
                    ({"mu_static": 0.5, "mu_dynamic": 0.7}, "mu_dynamic"),
                    ({"stiffness": np.nan}, "finite"),
                    ({"mode": "sticky"}, "mode"),
                    ({"mode": "smooth", "smoothing": 0.0}, "smoothing")]:
        with pytest.raises(ValueError, match=msg):
            C.contact_params(**kw)
    with pytest.raises(ValueError, match="3 values for 8 points"):
        C.validate_contact_params(C.contact_params(stiffness=np.ones(3) * 1e4), num_points=8)
    # per-point arrays are fine
    C.validate_contact_params(C.contact_params(mu_static=np.full(8, 1.0)), num_points=8)


# --------------------------------------------------------------------- points from MJCF

@pytest.fixture(scope="module")
def humanoid():
    mjm = mujoco.MjModel.from_xml_path(str(ASSET))
    model = jm.from_mjmodel(mjm)
    return mjm, model, C.contact_points_from_mjmodel(mjm, model)


def test_humanoid_contact_points(humanoid):
    mjm, model, pts = humanoid
    soles = pts.indices("contact_")
    assert [pts.names[i] for i in soles] == [f"contact_{s}_{k}" for s in "lr" for k in range(1, 5)]
    for i in soles:
        s = mujoco.mj_name2id(mjm, mujoco.mjtObj.mjOBJ_SITE, pts.names[i])
        np.testing.assert_allclose(pts.pos[i], mjm.site_pos[s])
        assert pts.radius[i] == 0 and pts.body[i] == mjm.site_bodyid[s]
    # the sole boxes are replaced by the sites: no other point on the feet
    feet = {model.topo.body_id("l_foot"), model.topo.body_id("r_foot")}
    assert set(pts.on_bodies(feet)) == set(soles)
    # every fall-check site is represented by a point that contains it
    assert set(pts.fall_sites) == {"fall_l_knee", "fall_r_knee", "fall_l_hand", "fall_r_hand",
                                   "fall_pelvis", "fall_head"}
    for i, s in zip(pts.fall, pts.fall_sites):
        sid = mujoco.mj_name2id(mjm, mujoco.mjtObj.mjOBJ_SITE, s)
        assert pts.body[i] == mjm.site_bodyid[sid]
        assert np.linalg.norm(mjm.site_pos[sid] - pts.pos[i]) <= pts.radius[i] + 1e-9
    head = pts.fall[pts.fall_sites.index("fall_head")]
    assert pts.names[head] == "head_geom" and pts.radius[head] == pytest.approx(0.1)
    # vis geoms (contype = conaffinity = 0) give nothing: e.g. no capsule cap points
    assert not any("/" in n and not n.startswith(("pelvis_geom/", "torso_geom/"))
                   for n in pts.names)
    assert len(pts.indices("pelvis_geom/")) == 8  # boxes: all 8 corners
    assert len(pts.indices("torso_geom/")) == 8  # a fallen robot lands on its torso
    sub = pts.subset(soles)
    assert sub.num == 8 and sub.fall == ()


POINTS_XML = """
<mujoco><compiler angle="radian"/>
  <worldbody>
    <geom type="plane" size="0 0 1"/>
    <body name="free" pos="0 0 1"><freejoint/>
      <geom name="fb" type="box" size="0.1 0.2 0.3"/></body>
    <body name="arm" pos="1 0 1"><joint type="hinge" axis="0 1 0"/>
      <geom name="ab" type="box" size="0.1 0.2 0.3" euler="1.5707963267948966 0 0"/>
      <geom name="ball" type="sphere" size="0.05" pos="0 0 -0.5"/>
      <geom name="cap" type="capsule" size="0.03 0.2" pos="0.5 0 0" euler="0 1.5707963267948966 0"/>
      <geom name="ghost" type="sphere" size="0.1" contype="0" conaffinity="0"/>
      <geom name="paired" type="sphere" size="0.02" pos="0 0.3 0" contype="0" conaffinity="0"/>
      <body name="hand"><joint type="hinge"/>
        <geom type="sphere" size="0.04"/>
        <site name="contact_tip" pos="0 0 -0.1"/><site name="not_a_contact" pos="0 0 0.1"/>
      </body>
    </body>
  </worldbody>
  <contact><pair geom1="paired" geom2="fb"/></contact>
</mujoco>
"""


def test_contact_point_rules():
    mjm = mujoco.MjModel.from_xml_string(POINTS_XML)
    pts = C.contact_points_from_mjmodel(mjm)
    by = {n: i for i, n in enumerate(pts.names)}
    assert len(pts.indices("fb/")) == 8  # free body: all corners
    # a box on a hinge body gets its 8 corners too (any face can land): rotated 90° about
    # x, its corners are at body (±0.1, ±0.3, ±0.2)
    ab = pts.indices("ab/")
    assert len(ab) == 8
    corners = np.array([pts.pos[i] for i in ab])
    np.testing.assert_allclose(np.abs(corners), np.tile([0.1, 0.3, 0.2], (8, 1)), atol=1e-12)
    assert len({tuple(np.sign(c)) for c in corners}) == 8
    np.testing.assert_allclose(pts.pos[by["ball"]], [0, 0, -0.5])
    assert pts.radius[by["ball"]] == pytest.approx(0.05)
    caps = [pts.pos[by["cap/0"]], pts.pos[by["cap/1"]]]
    np.testing.assert_allclose(sorted(c[0] for c in caps), [0.3, 0.7], atol=1e-12)
    assert pts.radius[by["cap/0"]] == pytest.approx(0.03)
    assert "ghost" not in by and "paired" in by  # contype 0 without / with a <pair>
    hand = pts.indices("contact_tip")
    assert len(hand) == 1 and "not_a_contact" not in by
    assert all(n == "contact_tip" for n in (pts.names[i] for i in pts.on_bodies([3])))
    more = C.add_points(pts, 2, [[0, 0, 0.3], [0.1, 0, 0.3]], radius=0.01, names=["u1", "u2"])
    assert more.num == pts.num + 2 and more.body[-2:] == (2, 2)
    np.testing.assert_allclose(more.radius[-2:], 0.01)
    with pytest.raises(ValueError, match="negative radius"):
        C.add_points(pts, 1, [[0, 0, 0]], radius=-1)


# ------------------------------------------------------------------- contact_step geometry

@pytest.fixture(scope="module")
def step_fn():
    return jax.jit(C.contact_step)


_fk = jax.jit(kinematics.forward_kinematics)


def test_generalised_force_is_sum_of_jacobian_transposes(humanoid, step_fn):
    mjm, model, pts = humanoid
    rng = np.random.default_rng(0)
    key = mujoco.mj_name2id(mjm, mujoco.mjtObj.mjOBJ_KEY, "stand")
    qpos = mjm.key_qpos[key].copy()
    qpos[2] -= 0.002
    qpos[7:] += rng.normal(size=model.topo.nv - 6) * 0.05
    qvel = rng.normal(size=model.topo.nv) * 0.1
    ter = T.combine(T.flat(), T.slope(0.05, "x", point=(0, 0, -0.001)))
    kin = _fk(model, jnp.asarray(qpos))
    qfrc, _, out = step_fn(model, pts, params(K=1e5, D=300.0), ter, kin, jnp.asarray(qvel),
                           C.initial_contact_state(pts))
    act = np.asarray(out.active)
    assert act.sum() >= 4
    J = jax.jit(kinematics.point_jacobian)(model, kin, np.asarray(pts.body), out.position)
    ref = np.einsum("pkv,pk->v", np.asarray(J[:, :3]), np.asarray(out.force))
    np.testing.assert_allclose(qfrc, ref, atol=1e-10)
    # velocities: the damper saw the Jacobian velocity of each point
    np.testing.assert_allclose(np.asarray(out.force)[~act], 0.0)


CRATE_XML = """
<mujoco>
  <worldbody>
    <geom type="plane" size="0 0 1"/>
    <body name="crate" pos="0 0 1"><freejoint/><geom type="box" size="0.2 0.2 0.1" mass="5"/></body>
    <body name="ball" pos="0.05 0 1.149"><freejoint/><geom name="ball" type="sphere" size="0.05" mass="1"/></body>
  </worldbody>
</mujoco>
"""


@pytest.fixture(scope="module")
def crate():
    mjm = mujoco.MjModel.from_xml_string(CRATE_XML)
    model = jm.from_mjmodel(mjm)
    pts = C.contact_points_from_mjmodel(mjm, model)
    ter = T.terrain_from_mjmodel(mjm)
    return mjm, model, pts, ter


def _rot_z(a):
    return np.array([np.cos(a / 2), 0, 0, np.sin(a / 2)])


def test_body_box_reaction_and_relative_velocity(crate, step_fn):
    mjm, model, pts, ter = crate
    assert ter.box_body == (1,) and pts.names[-1] == "ball"
    qpos = mjm.qpos0.copy()
    qvel = np.zeros(12)
    qvel[2] = 0.1  # the crate moves up into the resting ball: approach 0.1 m/s
    kin = _fk(model, jnp.asarray(qpos))
    par = params(K=1e4, D=20.0)
    qfrc, st, out = step_fn(model, pts, par, ter, kin, jnp.asarray(qvel),
                            C.initial_contact_state(pts))
    i = pts.num - 1
    assert bool(out.active[i]) and not np.any(np.asarray(out.active)[:i])
    np.testing.assert_allclose(out.depth[i], 1e-3, atol=1e-12)
    np.testing.assert_allclose(out.force[i], [0, 0, 1e4 * 1e-3 + 20 * 0.1], atol=1e-10)
    np.testing.assert_allclose(out.position[i], [0.05, 0, 1.099], atol=1e-12)
    # ball gets +F, crate -F at the contact point (its torque about the crate's centre)
    F = np.asarray(out.force[i])
    np.testing.assert_allclose(qfrc[6:9], F, atol=1e-10)
    np.testing.assert_allclose(qfrc[0:3], -F, atol=1e-10)
    r = np.asarray(out.position[i]) - np.array([0, 0, 1.0])
    np.testing.assert_allclose(qfrc[3:6], -np.cross(r, F), atol=1e-10)  # crate frame = world
    assert int(st.surface[i]) == 1 and bool(st.active[i])


def test_anchor_lives_in_the_box_frame(crate, step_fn):
    mjm, model, pts, ter = crate
    par = params(K=1e4, D=20.0, ms=1.0, md=0.9)
    q0 = mjm.qpos0.copy()
    kin = _fk(model, jnp.asarray(q0))
    _, st, _ = step_fn(model, pts, par, ter, kin, jnp.zeros(12), C.initial_contact_state(pts))
    # move crate and ball rigidly together: yaw 0.3 about the crate centre, shift by (0.2, 0.1)
    a, shift = 0.3, np.array([0.2, 0.1, 0.0])
    Rz = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
    q1 = q0.copy()
    q1[0:3] = q0[0:3] + shift
    q1[3:7] = _rot_z(a)
    q1[7:10] = q0[0:3] + shift + Rz @ (q0[7:10] - q0[0:3])
    q1[10:14] = _rot_z(a)
    kin1 = _fk(model, jnp.asarray(q1))
    _, _, out = step_fn(model, pts, par, ter, kin1, jnp.zeros(12), st)
    f = np.asarray(out.force[-1])
    np.testing.assert_allclose(f[:2], 0.0, atol=1e-9)  # no tangential spring: it moved along
    # the same motion of the ball alone (the box stays): the spring is stretched, capped by μ
    q2 = q0.copy()
    q2[7:10] = q0[7:10] + [2e-4, 0, 0]
    kin2 = _fk(model, jnp.asarray(q2))
    _, _, out2 = step_fn(model, pts, par, ter, kin2, jnp.zeros(12), st)
    np.testing.assert_allclose(out2.force[-1][0], -1e4 * 2e-4, atol=1e-9)


def test_rolling_sphere_feels_no_tangential_spring(crate, step_fn):
    mjm, model, pts, ter = crate
    par = params(K=1e4, D=20.0, ms=1.0, md=0.9)
    r, d = 0.05, 1e-3
    st_roll = st_slide = C.initial_contact_state(pts)
    ft_roll, ft_slide = [], []
    w = 2.0  # rad/s about y
    dt = 0.005
    for k in range(40):
        th = w * dt * k
        for mode in ("roll", "slide"):
            q = mjm.qpos0.copy()
            q[2] = 3.0  # the crate far above, out of the way
            q[7:10] = [r * th + 0.5, 0, r - d]
            q[10:14] = [np.cos(th / 2), 0, np.sin(th / 2), 0] if mode == "roll" else [1, 0, 0, 0]
            v = np.zeros(12)
            v[6] = r * w  # no slip at the contact point
            if mode == "roll":
                v[10] = w  # local angular velocity about y
            kin = _fk(model, jnp.asarray(q))
            st = st_roll if mode == "roll" else st_slide
            _, st, out = step_fn(model, pts, par, ter, kin, jnp.asarray(v), st)
            (ft_roll if mode == "roll" else ft_slide).append(float(out.force[-1][0]))
            if mode == "roll":
                st_roll = st
            else:
                st_slide = st
    fn = 1e4 * d
    # rolling: the material contact point does not slide, the spring stays slack
    # (the contact moves 0.5 mm per step; a fixed anchor would saturate at μd F_n = 9 N)
    assert max(abs(f) for f in ft_roll) < 1e-3 * fn
    # sliding (same centre motion, no rotation): full dynamic friction against the motion
    np.testing.assert_allclose(ft_slide[-1], -0.9 * fn, rtol=1e-9)


def test_leaving_contact_or_changing_surface_resets_the_anchor(crate, step_fn):
    mjm, model, pts, ter = crate
    par = params(K=1e4, D=20.0, ms=1.0, md=0.9)
    i = pts.num - 1
    q = mjm.qpos0.copy()
    kin = _fk(model, jnp.asarray(q))
    st = C.initial_contact_state(pts)
    stale = C.ContactState(st.anchor.at[i].set(jnp.array([0.3, 0.0, 0.0])),
                           st.active.at[i].set(True), st.surface.at[i].set(1), st.material)
    # same surface (the crate, element 1): the stale anchor pulls (saturated at μd F_n)
    _, _, out = step_fn(model, pts, par, ter, kin, jnp.zeros(12), stale)
    np.testing.assert_allclose(np.linalg.norm(out.force[i][:2]), 0.9 * 10.0, rtol=1e-9)
    # the recorded surface was the floor (element 0): a new contact, anchored where it touches
    moved = C.ContactState(stale.anchor, stale.active, stale.surface.at[i].set(0), stale.material)
    _, _, out = step_fn(model, pts, par, ter, kin, jnp.zeros(12), moved)
    np.testing.assert_allclose(out.force[i][:2], 0.0, atol=1e-12)
    # lift the ball off: inactive, surface -1
    q[9] += 0.01
    kin = _fk(model, jnp.asarray(q))
    _, st2, out = step_fn(model, pts, par, ter, kin, jnp.zeros(12), stale)
    assert not bool(out.active[i]) and int(st2.surface[i]) == -1
    np.testing.assert_allclose(out.force[i], 0.0)


def test_batch_of_params_and_terrains_no_recompile(crate):
    mjm, model, pts, _ = crate
    traces = []

    @jax.jit
    def batched(par, ter, qpos):
        traces.append(1)

        def one(par, ter):
            kin = kinematics.forward_kinematics(model, qpos)
            return C.contact_step(model, pts, par, ter, kin, jnp.zeros(12),
                                  C.initial_contact_state(pts))[2].force[:, 2].sum()
        return jax.vmap(one)(par, ter)

    def batch(seed, n=256):
        rng = np.random.default_rng(seed)
        par = C.ContactParams(rng.uniform(1e4, 1e5, n), rng.uniform(10, 100, n), np.ones(n),
                              np.full(n, 0.5), np.full(n, 1e-5), np.full(n, 0.05))
        offs = rng.uniform(0.9, 0.901, n)  # floor heights just above the crate's bottom (0.9)
        ter = T.stack([T.combine(T.flat(o), T.make(boxes=[((0, 0, 0), (1, 0, 0, 0),
                                                           (0.2, 0.2, 0.1))], box_body=[1]))
                       for o in offs])
        return par, ter, offs

    qpos = jnp.asarray(mjm.qpos0)
    p1, t1, o1 = batch(1)
    p2, t2, o2 = batch(2)
    f1 = batched(p1, t1, qpos)
    f2 = batched(p2, t2, qpos)
    assert len(traces) == 1
    # 4 bottom corners of the crate in the floor, plus the ball 1 mm deep in the crate's top
    np.testing.assert_allclose(f1, p1.stiffness * (4 * (o1 - 0.9) + 1e-3), rtol=1e-8)
    np.testing.assert_allclose(f2, p2.stiffness * (4 * (o2 - 0.9) + 1e-3), rtol=1e-8)


# -------------------------------------------------------------- ZMP, wrenches, polygon

SQUARE = np.array([[0.1, 0.05, 0.0], [0.1, -0.05, 0.0], [-0.1, -0.05, 0.0], [-0.1, 0.05, 0.0]])


def test_zmp_of_symmetric_and_weighted_loads():
    f = np.zeros((4, 3))
    f[:, 2] = 50.0
    np.testing.assert_allclose(C.zmp(jnp.asarray(f), jnp.asarray(SQUARE)), [0, 0, 0], atol=1e-15)
    f[:, 2] = [30.0, 30.0, 10.0, 10.0]
    f[:, :2] = [[3.0, -1.0]] * 4  # tangential forces do not move the flat-ground ZMP
    z = C.zmp(jnp.asarray(f), jnp.asarray(SQUARE))
    np.testing.assert_allclose(z, [0.1 * 60 / 80 - 0.1 * 20 / 80, 0, 0], atol=1e-15)
    np.testing.assert_allclose(C.zmp_from_wrench(jnp.asarray(f), jnp.asarray(SQUARE)), z,
                               atol=1e-15)
    # masking: only the two front points
    np.testing.assert_allclose(C.zmp(jnp.asarray(f), jnp.asarray(SQUARE),
                                     np.array([1, 1, 0, 0], bool)), [0.1, 0, 0], atol=1e-15)
    # flight: no force -> the plain mean of the points
    np.testing.assert_allclose(C.zmp(jnp.zeros((4, 3)), jnp.asarray(SQUARE + 1.0)), [1, 1, 1])


def test_zmp_weights_are_the_pushing_forces_and_flight_is_gradient_safe():
    """A point pulled down (F_z < 0) carries no support: the ZMP is the mean of the pushing
    points weighted by their F_z, inside their hull. In flight the ZMP is the points' plain
    mean and its gradient with respect to the forces is finite (here zero), as it is at a
    loaded support."""
    f = np.zeros((4, 3))
    f[:, 2] = [30.0, 10.0, -20.0, 0.0]
    np.testing.assert_allclose(C.zmp(jnp.asarray(f), jnp.asarray(SQUARE)),
                               (30 * SQUARE[0] + 10 * SQUARE[1]) / 40, atol=1e-15)
    pos = jnp.asarray(SQUARE + 1.0)
    for fz in ([0.0] * 4, [-5.0] * 4, [30.0, 10.0, 0.0, 0.0]):
        g = jax.grad(lambda F: jnp.sum(C.zmp(F, pos)[:2]))(jnp.asarray(
            np.c_[np.zeros((4, 2)), fz]))
        assert np.all(np.isfinite(np.asarray(g))), (fz, g)
    np.testing.assert_allclose(C.zmp(-jnp.ones((4, 3)), pos), [1, 1, 1])


def test_zmp_on_uneven_ground_vs_exact_wrench():
    pos = SQUARE.copy()
    pos[:2, 2] = 0.1  # the front two points on a 10 cm step
    f = np.array([[5.0, 0, 40.0]] * 4)
    weighted = np.asarray(C.zmp(jnp.asarray(f), jnp.asarray(pos)))
    np.testing.assert_allclose(weighted, [0, 0, 0.05], atol=1e-15)
    exact = np.asarray(C.zmp_from_wrench(jnp.asarray(f), jnp.asarray(pos), height=0.0))
    # by hand: x = (h F_x - τ_y)/F_z with τ_y = Σ (z_i F_x - x_i F_z) = 0.2 * 5
    np.testing.assert_allclose(exact, [(0 - 0.2 * 5.0) / 160.0, 0.0, 0.0], atol=1e-15)


def test_foot_wrench_eq52_and_exact_moment():
    f = np.array([[0, 0, 30.0], [0, 0, 30.0], [0, 0, 10.0], [0, 0, 10.0]])
    o = np.array([0.02, 0.0, 0.0])
    w = C.foot_wrench(jnp.asarray(f), jnp.asarray(SQUARE), None, o)
    np.testing.assert_allclose(w.force, [0, 0, 80.0])
    exact = sum(np.cross(p - o, fi) for p, fi in zip(SQUARE, f))
    np.testing.assert_allclose(w.torque, exact, atol=1e-13)
    np.testing.assert_allclose(w.torque_zmp, exact, atol=1e-13)  # vertical forces: equal
    f[:, 0] = 4.0  # tangential forces at the sole, ankle above it: the CoP form still holds
    o2 = np.array([0.0, 0.0, 0.08])  # ankle 8 cm above the sole
    w = C.foot_wrench(jnp.asarray(f), jnp.asarray(SQUARE), None, o2)
    exact = sum(np.cross(p - o2, fi) for p, fi in zip(SQUARE, f))
    np.testing.assert_allclose(w.torque, exact, atol=1e-13)
    zmp = np.asarray(C.zmp(jnp.asarray(f), jnp.asarray(SQUARE)))
    np.testing.assert_allclose(w.torque_zmp, np.cross(zmp - o2, f.sum(0)), atol=1e-13)
    np.testing.assert_allclose(w.torque, w.torque_zmp, atol=1e-13)  # same: CoP on the sole
    # a tangential couple (a free moment about the normal): only the exact moment has it
    f[:, 1] = [3.0, 3.0, -3.0, -3.0]
    w = C.foot_wrench(jnp.asarray(f), jnp.asarray(SQUARE), None, o2)
    np.testing.assert_allclose(w.torque[2] - w.torque_zmp[2], 4 * 0.1 * 3.0, atol=1e-13)
    np.testing.assert_allclose(w.torque[:2], w.torque_zmp[:2], atol=1e-13)


def _hull_numpy(xy):
    """Andrew's monotone chain (CCW), independent reference."""
    pts = sorted(map(tuple, xy))

    def cross(o, a, b):
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])
    lower, upper = [], []
    for p in pts:
        while len(lower) >= 2 and cross(lower[-2], lower[-1], p) <= 1e-12:
            lower.pop()
        lower.append(p)
    for p in reversed(pts):
        while len(upper) >= 2 and cross(upper[-2], upper[-1], p) <= 1e-12:
            upper.pop()
        upper.append(p)
    return np.array(lower[:-1] + upper[:-1])


@pytest.fixture(scope="module")
def polygon_fn():
    return jax.jit(C.support_polygon), jax.jit(C.zmp_margin)


def _sole(cx, cy):
    return np.array([[cx + 0.13, cy + 0.06], [cx + 0.13, cy - 0.06], [cx - 0.09, cy - 0.06],
                     [cx - 0.09, cy + 0.06]])


def test_support_polygon_of_eight_sole_points(polygon_fn):
    hull, margin = polygon_fn
    xy = np.concatenate([_sole(0.1, 0.1), _sole(-0.05, -0.1)])  # left foot ahead
    pos = np.concatenate([xy, np.zeros((8, 1))], 1)
    v, m = hull(jnp.asarray(pos), jnp.ones(8, bool))
    got = np.asarray(v)[np.asarray(m)]
    ref = _hull_numpy(xy)
    assert len(got) == len(ref) == 6  # a hexagon: two inner corners are inside
    # same vertex cycle, counter-clockwise
    k = int(np.argmin(np.linalg.norm(ref - got[0], axis=1)))
    np.testing.assert_allclose(got, np.roll(ref, -k, axis=0), atol=1e-12)
    area = 0.5 * np.sum(got[:, 0] * np.roll(got[:, 1], -1) - np.roll(got[:, 0], -1) * got[:, 1])
    assert area > 0
    # single support: the left foot's rectangle
    act = np.array([1, 1, 1, 1, 0, 0, 0, 0], bool)
    v, m = hull(jnp.asarray(pos), jnp.asarray(act))
    assert int(np.sum(m)) == 4
    # margin: the left sole's centre is 0.06 from its long edges
    poly = (v, m)
    np.testing.assert_allclose(margin(jnp.array([0.12, 0.1]), poly), 0.06, atol=1e-12)
    np.testing.assert_allclose(margin(jnp.array([0.12, 0.3]), poly), -0.14, atol=1e-12)
    np.testing.assert_allclose(margin(jnp.array([0.33, 0.26]), poly), -np.sqrt(0.02),
                               atol=1e-12)  # nearest: the corner (0.23, 0.16)
    # degenerate: collinear, two, one, none
    line = np.array([[0, 0, 0], [0.1, 0, 0], [0.2, 0, 0], [5, 5, 0]], float)
    v, m = hull(jnp.asarray(line), jnp.array([1, 1, 1, 0], bool))
    np.testing.assert_allclose(np.asarray(v)[np.asarray(m)], [[0, 0], [0.2, 0]], atol=1e-12)
    np.testing.assert_allclose(margin(jnp.array([0.1, 0.1]), (v, m)), -0.1, atol=1e-12)
    v, m = hull(jnp.asarray(line), jnp.array([0, 0, 0, 1], bool))
    assert int(np.sum(m)) == 1
    v, m = hull(jnp.asarray(line), jnp.zeros(4, bool))
    assert int(np.sum(m)) == 0 and float(margin(jnp.zeros(2), (v, m))) < -100


def test_support_polygon_in_float32_with_collinear_sole_corners():
    """Feet side by side (corners collinear on the hull's edges), some points lifted, far
    from the origin, float32: the hull and ZMP margin agree with the float64 reference."""
    rng = np.random.default_rng(7)
    n = 400
    xy, act, z = [], [], []
    for i in range(n):
        x0 = rng.uniform(-3.0, 3.0)
        dx = rng.choice([0.0, 0.05, 0.1]) if i % 2 else rng.uniform(-0.2, 0.2)
        pts = np.concatenate([_sole(x0, 0.1), _sole(x0 + dx, -0.1)])
        a = rng.uniform(size=8) > 0.2
        a[0] = True
        xy.append(pts)
        act.append(a)
        z.append(pts[a].mean(0) + 0.05 * rng.normal(size=2))
    xy, act, z = (np.asarray(x) for x in (xy, act, z))
    pos = np.concatenate([xy, np.zeros((n, 8, 1))], -1).astype(np.float32)
    margins = jax.jit(jax.vmap(lambda p, a, q: C.zmp_margin(q, C.support_polygon(p, a))))(
        jnp.asarray(pos), jnp.asarray(act), jnp.asarray(z, jnp.float32))
    for i in range(n):
        h = _hull_numpy(pos[i, act[i], :2].astype(np.float64))
        ref = _margin_numpy(z[i].astype(np.float32).astype(np.float64), h)
        np.testing.assert_allclose(float(margins[i]), ref, atol=2e-6, err_msg=f"case {i}")


def _margin_numpy(x, h):
    """Signed distance of x to the hull h (CCW vertices): > 0 inside, < 0 outside."""
    a, b = h, np.roll(h, -1, 0)
    e = b - a
    L = np.linalg.norm(e, axis=1)
    Ls = np.where(L > 0, L, 1.0)
    side = (e[:, 0] * (x[1] - a[:, 1]) - e[:, 1] * (x[0] - a[:, 0])) / Ls
    t = np.clip(np.sum((x - a) * e, 1) / Ls ** 2, 0.0, 1.0)
    seg = np.linalg.norm(x - (a + t[:, None] * e), axis=1)
    if len(h) >= 3 and np.all(side >= 0):
        return float(side[L > 0].min())
    return float(-seg.min())


# ------------------------------------------------------------ dynamics through integrate

def box_xml(theta=0.0, height=0.0, mass=2.0):
    """A 0.2 x 0.2 x 0.1 m free box of ``mass`` kg resting on (``height`` m above) a plane
    tilted by ``theta`` rad about y (its normal (sin θ, 0, cos θ)), box aligned with it."""
    n = np.array([np.sin(theta), 0.0, np.cos(theta)])
    c = [float(x) for x in (0.05 + height) * n]
    theta = float(theta)
    return f"""<mujoco><compiler angle="radian"/><option gravity="0 0 -9.81"/>
      <worldbody><geom type="plane" size="0 0 1" euler="0 {theta!r} 0"/>
        <body name="box" pos="{c[0]!r} {c[1]!r} {c[2]!r}" euler="0 {theta!r} 0"><freejoint/>
          <geom type="box" size="0.1 0.1 0.05" mass="{mass!r}"/></body></worldbody></mujoco>"""


N_STEPS = 4000


def _box_run(model, scene, qpos, qvel, dt, integrator):
    from jaxsim import integrate as I

    st = I.initial_state(model, scene, qpos, qvel)
    log = lambda m, s, st, info: (st.qpos, st.qvel, info.contact.depth, info.contact.force)
    _, _, health, logs = I.rollout(model, scene, st, N_STEPS, dt=dt, log=log,
                                   integrator=integrator)
    return health.diverged, logs


_box_run_jit = jax.jit(_box_run, static_argnames="integrator")


@pytest.fixture(scope="module")
def box_rollout():
    """``sim(theta, height, dt, integrator, qvel, full, **contact)``: N_STEPS of the free box;
    returns ``(model, t, qpos, qvel, depth)`` (``full``: also contact forces and the
    divergence flag)."""
    from jaxsim import integrate as I

    def sim(theta=0.0, height=0.0, dt=2.5e-4, integrator="euler", qvel=None, full=False,
            **kw):
        mjm = mujoco.MjModel.from_xml_string(box_xml(theta, height))
        model = jm.from_mjmodel(mjm)
        pts = C.contact_points_from_mjmodel(mjm, model)
        assert pts.num == 8  # a free box: all corners
        scene = I.Scene(points=pts, contact=C.contact_params(**kw),
                        terrain=T.terrain_from_mjmodel(mjm))
        qvel = jnp.zeros(6) if qvel is None else jnp.asarray(qvel, jnp.float64)
        bad, (q, v, d, f) = _box_run_jit(model, scene, jnp.asarray(mjm.qpos0), qvel,
                                         jnp.asarray(dt), integrator)
        out = (model, dt * np.arange(1, N_STEPS + 1), np.asarray(q), np.asarray(v),
               np.asarray(d))
        return out + (np.asarray(f), bool(bad)) if full else out

    return sim


def test_box_rests_at_weight_over_stiffness(box_rollout):
    K = 1e5
    model, _t, q, _v, d = box_rollout(stiffness=K, damping=500.0)
    m, g = float(model.body_mass[1]), -float(model.gravity[2])
    np.testing.assert_allclose(d[-1, :4], m * g / (4 * K), rtol=1e-6)  # 4 bottom corners
    np.testing.assert_allclose(0.05 - q[-1, 2], m * g / (4 * K), rtol=1e-6)
    assert np.all(d[-1, 4:] < 0)


def _downhill(theta):
    return np.array([np.cos(theta), 0.0, -np.sin(theta)])


def test_box_slides_down_a_steep_slope(box_rollout):
    th, ms, md = np.deg2rad(30.0), 0.5, 0.4  # tan 30° = 0.577 > μs
    model, t, _q, v, _d = box_rollout(theta=th, stiffness=1e5, damping=500.0, mu_static=ms,
                                    mu_dynamic=md)
    vs = v[:, :3] @ _downhill(th)
    sel = (t > 0.3) & (t < 1.0)
    a = np.polyfit(t[sel], vs[sel], 1)[0]
    g = -float(model.gravity[2])
    np.testing.assert_allclose(a, g * (np.sin(th) - md * np.cos(th)), rtol=0.02)


def test_box_sticks_on_a_gentle_slope(box_rollout):
    th, ms, md, K = np.deg2rad(20.0), 0.5, 0.4, 1e5  # tan 20° = 0.364 < μs
    model, t, q, _v, _d = box_rollout(theta=th, stiffness=K, damping=500.0, mu_static=ms,
                                    mu_dynamic=md)
    s = (q[:, :3] - q[0, :3]) @ _downhill(th)
    m, g = float(model.body_mass[1]), -float(model.gravity[2])
    deflection = m * g * np.sin(th) / (4 * K)  # tangential spring stretch per corner
    assert abs(s[-1]) < 2 * deflection  # settling transient + the spring's stretch
    half = len(t) // 2
    assert abs(s[-1] - s[half]) < 1e-6 * deflection  # no creep over the last 0.5 s


def _ode_restitution(K, D, m, v_in, g, dt=1e-7):
    """Semi-implicit Euler of m z'' = -m g + max(0, K δ - D ż) from touchdown (δ = -z)."""
    z, v = 0.0, -v_in
    while True:
        f = max(0.0, -K * z - D * v) if z < 0 else 0.0
        v += dt * (f / m - g)
        z += dt * v
        if z >= 0 and v > 0:
            return v / v_in


def test_bounce_restitution_with_the_unilateral_clamp(box_rollout):
    m, K, zeta, h0 = 2.0, 1e5, 0.3, 0.15
    Ktot = 4 * K
    Dtot = 2 * zeta * np.sqrt(Ktot * m)
    model, t, _q, v, d = box_rollout(height=h0, dt=5e-5, stiffness=K, damping=Dtot / 4)
    g = -float(model.gravity[2])
    dep = d[:, :4].max(1)
    i0 = int(np.argmax(dep > 0))
    i1 = i0 + int(np.argmax(dep[i0:] <= 0))
    assert i0 > 0 and i1 > i0 and i1 < len(t) - 1
    e_sim = -v[i1, 2] / v[i0 - 1, 2]
    e_pred = _ode_restitution(Ktot, Dtot, m, np.sqrt(2 * g * h0), g)
    np.testing.assert_allclose(e_sim, e_pred, rtol=0.02)
    # the clamp matters: without gravity the 1-DoF law gives 0.451 (not the classic 0.372)
    e0 = _ode_restitution(Ktot, Dtot, m, 1.0, 0.0, dt=1e-6)
    np.testing.assert_allclose(e0, 0.451, atol=1e-3)
    assert e_pred > 1.1 * np.exp(-np.pi * zeta / np.sqrt(1 - zeta ** 2))


def test_smooth_vs_hard_measured(box_rollout):
    """The smooth law against the hard one on a drop and a slide (numbers in contact.py)."""
    common = {"stiffness": 1e5, "damping": 500.0, "mu_static": 0.5, "mu_dynamic": 0.4}
    res = {}
    for mode in ("hard", "smooth"):
        _, t, q, v, d = box_rollout(height=0.0, mode=mode, **common)
        res[mode, "rest"] = d[-1, :4].mean()
        th = np.deg2rad(30.0)
        _, t, q, v, d = box_rollout(theta=th, mode=mode, **common)
        sel = (t > 0.3) & (t < 1.0)
        res[mode, "accel"] = np.polyfit(t[sel], (v[:, :3] @ _downhill(th))[sel], 1)[0]
        th = np.deg2rad(20.0)
        _, t, q, v, d = box_rollout(theta=th, mode=mode, **common)
        s = (q[:, :3] - q[0, :3]) @ _downhill(th)
        res[mode, "creep"] = (s[-1] - s[len(t) // 2]) / (t[-1] - t[len(t) // 2])
        Dtot = 2 * 0.3 * np.sqrt(4e5 * 2.0)  # ζ = 0.3
        _model, t, q, v, d = box_rollout(height=0.15, dt=5e-5, mode=mode,
                                        **(common | {"damping": Dtot / 4}))
        dep = d[:, :4].max(1)
        i0 = int(np.argmax(dep > 0))
        i1 = i0 + int(np.argmax(dep[i0:] <= 0))
        res[mode, "restitution"] = -v[i1, 2] / v[i0 - 1, 2]
    print({k: float(x) for k, x in res.items()})
    np.testing.assert_allclose(res["smooth", "rest"], res["hard", "rest"], rtol=0.01)
    np.testing.assert_allclose(res["smooth", "accel"], res["hard", "accel"], rtol=0.01)
    np.testing.assert_allclose(res["smooth", "restitution"], res["hard", "restitution"], rtol=0.01)
    assert abs(res["smooth", "creep"]) < 1e-5  # m/s; the hard law: none


# ------------------------------------------------- linearly implicit Euler ("implicit")
# Box: 2 kg on 4 corners, K = 1e5, D = 500 N s/m per corner: ω = 447 rad/s, ζ = 1.12; the
# explicit (semi-implicit Euler) step is stable below 1.7 ms.

def test_implicit_box_rests_at_weight_over_stiffness_at_5ms(box_rollout):
    K = 1e5
    model, _t, _q, _v, d, f, bad = box_rollout(stiffness=K, damping=500.0, dt=5e-3,
                                              integrator="implicit", height=0.02, full=True)
    m, g = float(model.body_mass[1]), -float(model.gravity[2])
    assert not bad
    np.testing.assert_allclose(d[-1, :4], m * g / (4 * K), rtol=1e-9)
    np.testing.assert_allclose(f[-1].sum(0), [0.0, 0.0, m * g], rtol=1e-9, atol=1e-9)
    # the explicit step at 5 ms never settles: the unstable contact mode, cut off by the
    # unilateral clamp (no pulling), throws the box off the floor
    _m, _t, _q, v_ex, _d = box_rollout(stiffness=K, damping=500.0, dt=5e-3, height=0.02)
    assert np.abs(v_ex[-200:, 2]).max() > 0.01


def test_implicit_box_slides_and_sticks_at_5ms(box_rollout):
    ms, md, K = 0.5, 0.4, 1e5
    th = np.deg2rad(30.0)
    model, t, _q, v, _d = box_rollout(theta=th, stiffness=K, damping=500.0, mu_static=ms,
                                    mu_dynamic=md, dt=5e-3, integrator="implicit")
    g = -float(model.gravity[2])
    sel = (t > 0.3) & (t < 3.0)
    a = np.polyfit(t[sel], (v[:, :3] @ _downhill(th))[sel], 1)[0]
    np.testing.assert_allclose(a, g * (np.sin(th) - md * np.cos(th)), rtol=1e-3)
    th = np.deg2rad(20.0)
    model, t, q, _v, _d = box_rollout(theta=th, stiffness=K, damping=500.0, mu_static=ms,
                                    mu_dynamic=md, dt=5e-3, integrator="implicit")
    s = (q[:, :3] - q[0, :3]) @ _downhill(th)
    m = float(model.body_mass[1])
    deflection = m * g * np.sin(th) / (4 * K)
    # the box starts touching the surface (depth 0: no force yet), so its first 5 ms step is
    # a free fall that moves it downhill by ~ g sin θ dt² before the contact holds it
    assert abs(s[-1]) < 2 * deflection + g * np.sin(th) * 5e-3 ** 2
    assert abs(s[-1] - s[len(t) // 2]) < 1e-9 * deflection  # no creep


def test_implicit_is_first_order_on_a_linear_contact():
    """Pressed into the floor at 0.1 m/s, the (overdamped) box never leaves contact: a
    linear spring-damper ODE, on which the implicit step converges at first order to the
    fine explicit solution."""
    from jaxsim import integrate as I

    mjm = mujoco.MjModel.from_xml_string(box_xml())
    model = jm.from_mjmodel(mjm)
    scene = I.Scene(points=C.contact_points_from_mjmodel(mjm, model),
                    contact=C.contact_params(1e5, 500.0), terrain=T.terrain_from_mjmodel(mjm))
    st = I.initial_state(model, scene, mjm.qpos0, np.array([0, 0, -0.1, 0, 0, 0.0]))
    T_END = 0.005  # mid-transient (decay time 3.6 ms)

    @functools.partial(jax.jit, static_argnames=("n", "integrator"))
    def z_end(n, integrator):
        return I.rollout(model, scene, st, n, dt=T_END / n, integrator=integrator,
                         save_every=n)[0].qpos[2]

    ref = float(z_end(20000, "euler"))  # 0.25 µs steps
    err = [abs(float(z_end(n, "implicit")) - ref) for n in (10, 20, 40, 80)]
    ratios = np.array(err[:-1]) / np.array(err[1:])
    assert np.all((ratios > 1.7) & (ratios < 2.3)), (err, ratios)


def test_implicit_bounce_never_gains_energy(box_rollout):
    """A stiff (K = 1e6 N/m per corner) bounce at 5 ms: the implicit step only dissipates."""
    model, _t, q, v, d, _f, bad = box_rollout(height=0.05, stiffness=1e6, damping=100.0,
                                              dt=5e-3, integrator="implicit", full=True)
    assert not bad
    m, g = float(model.body_mass[1]), -float(model.gravity[2])
    energy = 0.5 * m * np.sum(v[:, :3] ** 2, 1) + m * g * q[:, 2]  # rotation stays 0
    e0 = m * g * (0.05 + 0.05)
    assert np.all(energy <= e0 + 1e-9), energy.max() - e0
    assert np.max(d) > 0  # it did hit the floor


def test_implicit_damping_matrix_is_the_velocity_jacobian(loaded_models):
    """B of the implicit step equals −∂qfrc/∂q̇ of all applied forces (contact in stick,
    joint damping and smooth friction, active joint limits) at a standing pose."""
    from jaxsim import integrate as I
    from jaxsim import sim

    loaded = loaded_models["builtin"]
    model = jm.from_mjmodel(loaded.mjmodel)
    scene = sim.build_scene(loaded, model, {"stiffness": 1e5, "damping": 500.0})
    st = sim.start_state(loaded, model, scene)
    rng = np.random.default_rng(3)
    st = st.replace(qvel=jnp.asarray(0.01 * rng.normal(size=model.topo.nv)))
    ctrl = jnp.zeros(model.topo.nu)
    kin = kinematics.forward_kinematics(model, st.qpos)
    # press the robot 1 mm into the floor so that its sole points touch and stick
    st = st.replace(qpos=st.qpos.at[2].add(-1e-3 - float(jnp.min(
        kinematics.point_position(kin, np.array(scene.points.body), scene.points.pos)[:, 2]))))

    @jax.jit
    def damping_matrices(st):
        """The stick gains, the implicit step's B and −∂qfrc/∂q̇ at ``st``."""
        kin = kinematics.forward_kinematics(model, st.qpos)

        def qfrc_of(v):
            return I.applied_forces(model, scene, st.replace(qvel=v), ctrl, kin)[0]

        _, _, _, cout = I.applied_forces(model, scene, st, ctrl, kin)
        B = I.force_slopes(model, scene, st, kin, cout).damping()
        return cout.stick_gain, B, -jax.jacfwd(qfrc_of)(st.qvel)

    stick_gain, B, B_ad = damping_matrices(st)
    assert int(np.sum(np.asarray(stick_gain))) >= 4
    np.testing.assert_allclose(B, B_ad, rtol=1e-10, atol=1e-9 * float(jnp.max(jnp.abs(B_ad))))


@pytest.mark.parametrize("integrator,dt", [("euler", 2.5e-4), ("implicit", 5e-3)])
@pytest.mark.parametrize("mode", ["hard", "smooth"])
def test_rollout_gradient_of_resting_height(integrator, dt, mode):
    """Reverse-mode gradient of the box's final height through a whole rollout (it lands
    and settles): d z / d K equals the static law's m g / (4 K²) and central finite
    differences; d z / d D equals its finite difference (≈ 0 at rest)."""
    from jaxsim import integrate as I

    mjm = mujoco.MjModel.from_xml_string(box_xml(height=0.002))
    model = jm.from_mjmodel(mjm)
    pts = C.contact_points_from_mjmodel(mjm, model)
    ter = T.terrain_from_mjmodel(mjm)
    st = I.initial_state(model, I.Scene(points=pts), mjm.qpos0)
    n = round(0.4 / dt)

    @jax.jit
    def z_final(K, D):
        scene = I.Scene(points=pts, terrain=ter,
                        contact=C.contact_params(mode=mode).replace(stiffness=K, damping=D))
        return I.rollout(model, scene, st, n, dt=dt, integrator=integrator,
                         save_every=n // 10, log=lambda *a: 0.0)[0].qpos[2]

    K, D = 1e5, 500.0
    gK, gD = jax.jit(jax.grad(z_final, argnums=(0, 1)))(jnp.float64(K), jnp.float64(D))
    m, g = float(model.body_mass[1]), -float(model.gravity[2])
    # the final height is 0.05 m minus the static penetration δ(K) at which each of the 4
    # corners carries m g / 4: δ = F/K (hard law), or the root of the smooth law's
    # F_n(δ) = F (bisection in numpy, the law's formula at rest)
    F = m * g / 4
    if mode == "hard":
        dz_dK = F / K ** 2
    else:
        w = float(C.contact_params().smoothing)

        def rest_depth(k):
            def fn(d):
                ks = k * w * np.logaddexp(0.0, d / w)
                fw = 1.0 / (10.0 / ks + 1.0 / (k * w))
                return fw * np.logaddexp(0.0, ks / fw)
            lo, hi = -1e-3, 1e-2
            for _ in range(200):
                mid = 0.5 * (lo + hi)
                lo, hi = (mid, hi) if fn(mid) < F else (lo, mid)
            return 0.5 * (lo + hi)

        dz_dK = -(rest_depth(K * (1 + 1e-4)) - rest_depth(K * (1 - 1e-4))) / (2e-4 * K)
    np.testing.assert_allclose(float(gK), dz_dK, rtol=1e-3)
    hK, hD = 1e-3 * K, 1e-3 * D
    fdK = (z_final(K + hK, D) - z_final(K - hK, D)) / (2 * hK)
    fdD = (z_final(K, D + hD) - z_final(K, D - hD)) / (2 * hD)
    np.testing.assert_allclose(float(gK), float(fdK), rtol=1e-4)
    assert abs(float(gD) - float(fdD)) < 1e-4 * abs(float(gK)) * K / D


def test_rollout_gradient_is_the_same_for_every_checkpoint_mode():
    """Rematerialising each step, each block, or nothing changes what is stored, not the
    gradient: the three modes agree to rounding (a dropping, landing box, implicit step,
    w.r.t. K and the initial velocity); an unknown mode is refused."""
    from jaxsim import integrate as I

    mjm = mujoco.MjModel.from_xml_string(box_xml(height=0.01))
    model = jm.from_mjmodel(mjm)
    pts = C.contact_points_from_mjmodel(mjm, model)
    ter = T.terrain_from_mjmodel(mjm)
    st = I.initial_state(model, I.Scene(points=pts), mjm.qpos0)

    def z_final(K, v0, checkpoint):
        scene = I.Scene(points=pts, terrain=ter, contact=C.contact_params().replace(stiffness=K))
        return I.rollout(model, scene, st.replace(qvel=v0), 40, dt=5e-3, integrator="implicit",
                         save_every=8, checkpoint=checkpoint, log=lambda *a: 0.0)[0].qpos[2]

    v0 = jnp.asarray(np.random.default_rng(3).normal(size=mjm.nv) * 0.1)
    grads = {c: jax.jit(jax.grad(z_final, argnums=(0, 1)), static_argnums=2)(1e5, v0, c)
             for c in I.CHECKPOINTS}
    for c in ("block", "none"):
        np.testing.assert_allclose(grads[c][0], grads["step"][0], rtol=1e-9)
        np.testing.assert_allclose(grads[c][1], grads["step"][1], rtol=1e-9, atol=1e-12)
    assert abs(float(grads["step"][0])) > 0
    with pytest.raises(ValueError, match="unknown checkpoint"):
        z_final(1e5, v0, "every")


def test_humanoid_rollout_derivative_forward_reverse_and_finite_differences_agree(
        humanoid_on_soles):
    """The built-in humanoid on its 8 sole points, 40 implicit 5 ms steps from a perturbed
    standing state: d(final base height)/dK by reverse mode (checkpoint each step), by
    forward mode (jvp) and by central finite differences agree (float64)."""
    from jaxsim import integrate as I
    from jaxsim import sim

    model, scene, st0 = humanoid_on_soles(jnp.float64)
    st = jax.tree_util.tree_map(lambda x: x[0], sim.perturbed_states(model, st0, 1, 0.01,
                                                                      seed=4))

    @jax.jit
    def z_final(K):
        sc = scene.replace(contact=scene.contact.replace(stiffness=K))
        return I.rollout(model, sc, st, 40, dt=5e-3, integrator="implicit", save_every=40,
                         log=lambda *a: 0.0)[0].qpos[2]

    K = jnp.float64(1e5)
    g_rev = float(jax.jit(jax.grad(z_final))(K))
    g_fwd = float(jax.jit(lambda k: jax.jvp(z_final, (k,), (jnp.ones_like(k),))[1])(K))
    h = 1e-4 * float(K)
    fd = (float(z_final(K + h)) - float(z_final(K - h))) / (2 * h)
    assert abs(g_rev) > 0
    np.testing.assert_allclose(g_fwd, g_rev, rtol=1e-9)
    np.testing.assert_allclose(g_rev, fd, rtol=1e-5)


def test_contact_jacobian_and_damping_with_a_moving_box(crate):
    """On a body box the implicit step's contact Jacobian is the relative velocity's (point
    minus box surface) and its contact damping J_iᵀ D_i J_i equals −∂qfrc/∂q̇."""
    from jaxsim import integrate as I

    mjm, model, pts, ter = crate
    scene = I.Scene(points=pts, contact=params(K=1e4, D=20.0), terrain=ter)
    qvel = jnp.asarray(np.random.default_rng(4).normal(size=12) * 0.05)
    st = I.initial_state(model, scene, mjm.qpos0, qvel)
    i, h = pts.num - 1, 5e-3

    @jax.jit
    def quantities(st):
        """The ball's contact (active, surface body, J_i q̇ and v_rel) and the implicit
        step's slopes at ``st``: B, −∂qfrc/∂q̇, K and the factored forms at step ``h``."""
        qvel = st.qvel
        kin = _fk(model, st.qpos)
        _, _, _, out = I.applied_forces(model, scene, st, jnp.zeros(0), kin)
        J = C.contact_jacobians(model, pts, ter, kin, out)
        # v_rel of the ball's contact point: its velocity minus the crate's at the same point
        V = kinematics.body_velocities(model, kin, qvel)
        p = out.position[i]
        v_rel = kinematics.point_velocity(V[pts.body[i]], p) - kinematics.point_velocity(V[1], p)
        slopes = I.force_slopes(model, scene, st, kin, out)
        qfrc_of = lambda v: I.applied_forces(model, scene, st.replace(qvel=v), jnp.zeros(0),
                                             kin)[0]
        shift = slopes.inertia_shift(h)
        return {"active": out.active[i], "surface_body": out.surface_body[i],
                "Jv": J[i] @ qvel, "v_rel": v_rel, "B": slopes.damping(),
                "B_ad": -jax.jacfwd(qfrc_of)(qvel), "K": slopes.stiffness(),
                "shift_dense": shift.dense(), "shift_times": shift.times(qvel),
                "K_times": slopes.stiffness_times(qvel)}

    q = quantities(st)
    assert bool(q["active"]) and int(q["surface_body"]) == 1
    np.testing.assert_allclose(q["Jv"], q["v_rel"], atol=1e-14)
    B = q["B"]
    np.testing.assert_allclose(B, q["B_ad"], atol=1e-10)
    # the factored forms the implicit step uses agree with the dense matrices
    K = q["K"]
    np.testing.assert_allclose(q["shift_dense"], h * B + h * h * K, rtol=1e-12,
                               atol=1e-12 * float(jnp.max(jnp.abs(K))))
    np.testing.assert_allclose(q["shift_times"], (h * B + h * h * K) @ qvel,
                               rtol=1e-12, atol=1e-12 * float(jnp.max(jnp.abs(K))))
    np.testing.assert_allclose(q["K_times"], K @ qvel, rtol=1e-12,
                               atol=1e-12 * float(jnp.max(jnp.abs(K))))
    assert float(jnp.max(jnp.abs(K))) > 1e3  # the ball's contact is in the sum
