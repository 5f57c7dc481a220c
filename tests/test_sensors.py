"""Sensors: IMU against MuJoCo's accelerometer/gyro, IMU at rest, sole F/T, noise, delay."""

import collections
import functools

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from jaxsim import dynamics, kinematics, sensors, spatial
from jaxsim.model import from_mjmodel

XML = """
<mujoco>
  <compiler angle="radian"/>
  <option gravity="0.3 -0.2 -9.81"/>
  <worldbody>
    <body name="base" pos="0 0 1">
      <freejoint name="root"/>
      <geom type="box" size=".1 .15 .2" mass="6"/>
      <site name="imu" pos="0.03 -0.02 0.1" quat="0.9 0.1 0.3 -0.2"/>
      <body name="l_leg" pos="0 0.1 -0.2">
        <joint name="l_hip" type="hinge" axis="0 1 0.2"/>
        <geom type="capsule" fromto="0 0 0 0 0 -.4" size=".03" mass="1"/>
        <body name="l_foot" pos="0 0 -0.4" quat="0.95 0.1 -0.2 0.1">
          <joint name="l_ankle" type="hinge" axis="1 0 0"/>
          <joint name="l_slide" type="slide" axis="0 0 1"/>
          <geom type="box" size=".1 .05 .02" mass="0.5"/>
          <site name="c_l_1" pos="0.1 0.05 -0.05"/>
          <site name="c_l_2" pos="0.1 -0.05 -0.05"/>
          <site name="c_l_3" pos="-0.08 -0.05 -0.05"/>
          <site name="c_l_4" pos="-0.08 0.05 -0.05"/>
        </body>
      </body>
      <body name="r_leg" pos="0 -0.1 -0.2">
        <joint name="r_hip" type="hinge" axis="0 1 0"/>
        <geom type="capsule" fromto="0 0 0 0 0 -.4" size=".03" mass="1"/>
        <body name="r_foot" pos="0 0 -0.4">
          <joint name="r_ankle" type="hinge" axis="1 0 0"/>
          <geom type="box" size=".1 .05 .02" mass="0.5"/>
          <site name="c_r_1" pos="0.1 0.05 -0.05"/>
          <site name="c_r_2" pos="0.1 -0.05 -0.05"/>
          <site name="c_r_3" pos="-0.08 -0.05 -0.05"/>
          <site name="c_r_4" pos="-0.08 0.05 -0.05"/>
          <site name="tip" pos="0.05 0.01 0.02" quat="0.7 0.2 0.1 0.4"/>
        </body>
      </body>
    </body>
  </worldbody>
  <sensor>
    <accelerometer site="imu"/>
    <gyro site="imu"/>
    <framequat objtype="site" objname="imu"/>
    <accelerometer site="tip"/>
    <gyro site="tip"/>
  </sensor>
</mujoco>
"""

Points = collections.namedtuple("Points", ["body", "names"])
Contact = collections.namedtuple("Contact", ["force", "position", "active"])
CONTACT_SITES = [f"c_{s}_{i}" for s in "lr" for i in range(1, 5)]


@pytest.fixture(scope="module")
def x64():
    with jax.enable_x64(True):
        yield


@pytest.fixture(scope="module")
def mjm():
    return mujoco.MjModel.from_xml_string(XML)


@pytest.fixture(scope="module")
def model64(mjm, x64):
    return from_mjmodel(mjm).astype(jnp.float64)


def _random_state(mjm, seed):
    rng = np.random.default_rng(seed)
    d = mujoco.MjData(mjm)
    d.qpos[:3] = rng.normal(size=3)
    q = rng.normal(size=4)
    d.qpos[3:7] = q / np.linalg.norm(q)
    d.qpos[7:] = rng.uniform(-0.8, 0.8, size=mjm.nq - 7)
    d.qvel[:] = 2.0 * rng.normal(size=mjm.nv)
    d.qfrc_applied[:] = 5.0 * rng.normal(size=mjm.nv)  # a non-trivial qacc
    mujoco.mj_forward(mjm, d)
    return d


def _points(model):
    topo = model.topo
    return Points(body=tuple(topo.site_body[topo.site_id(s)] for s in CONTACT_SITES),
                  names=tuple(CONTACT_SITES))


TRACES = []


_fk = jax.jit(kinematics.forward_kinematics)


@jax.jit
def _read_kin(m, params, kin, qpos, qvel, qacc, contact=None, key=None):
    TRACES.append(1)
    return sensors.read_sensors(m, params, kin, qpos, qvel, qacc, contact, key)


def _read(m, params, qpos, qvel, qacc, contact=None, key=None):
    return _read_kin(m, params, _fk(m, qpos), qpos, qvel, qacc, contact, key)


def reader(m):
    """read_sensors of model ``m``. Forward kinematics and the sensor read are jitted apart,
    once for all tests (the model is an argument, so equal topologies and pytree
    structures share one compilation: the tests stay fast on two cores)."""
    return functools.partial(_read, m)


@pytest.fixture(scope="module")
def model32(mjm):
    return from_mjmodel(mjm).astype(jnp.float32)


@pytest.fixture(scope="module")
def read64(model64):
    """site name -> function (qpos, qvel, qacc) reading an IMU at that site."""
    return lambda site: functools.partial(
        reader(model64), sensors.sensor_params_from_model(model64, imu_site=site))


def test_imu_matches_mujoco_accelerometer(mjm, model64, read64):
    """Accelerometer (specific force, gravity reaction included), gyro and frame quaternion
    against MuJoCo's sensors at the same state and qacc (MuJoCo's accelerometer uses the
    cacc of mj_rnePostConstraint, computed from that qacc)."""
    for seed in range(3):
        d = _random_state(mjm, seed)
        qpos, qvel, qacc = (jnp.asarray(x) for x in (d.qpos, d.qvel, d.qacc))
        imu = read64("imu")(qpos, qvel, qacc)
        tip = read64("tip")(qpos, qvel, qacc)
        sd = d.sensordata
        assert np.linalg.norm(sd[0:3]) > 1.0 and np.linalg.norm(sd[10:13]) > 1.0
        np.testing.assert_allclose(imu.imu_acc, sd[0:3], rtol=0, atol=1e-9)
        np.testing.assert_allclose(imu.imu_gyro, sd[3:6], rtol=0, atol=1e-9)
        q_mj = sd[6:10] * np.sign(sd[6])
        np.testing.assert_allclose(imu.imu_quat, q_mj, rtol=0, atol=1e-9)
        np.testing.assert_allclose(tip.imu_acc, sd[10:13], rtol=0, atol=1e-9)
        np.testing.assert_allclose(tip.imu_gyro, sd[13:16], rtol=0, atol=1e-9)


def _quat2mat(q):
    R = np.zeros(9)
    mujoco.mju_quat2Mat(R, np.asarray(q, np.float64))
    return R.reshape(3, 3)


def _quat_log_diff(q, q_ref):
    """Rotation vectors (n, 3) of q_ref^-1 q for arrays of wxyz quaternions (numpy)."""
    q, q_ref = np.broadcast_arrays(np.asarray(q, np.float64), np.asarray(q_ref, np.float64))
    out = np.zeros(q.shape[:-1] + (3,))
    for i in np.ndindex(q.shape[:-1]):
        dq = np.zeros(4)
        neg = np.array(q_ref[i]) * np.array([1.0, -1.0, -1.0, -1.0])
        mujoco.mju_mulQuat(dq, neg, np.array(q[i]))
        mujoco.mju_quat2Vel(out[i], dq, 1.0)
    return out


def _qpos_dot(qpos, qvel):
    """d qpos / dt of the free base + hinge/slide model (MuJoCo layout)."""
    omega = qvel[3:6]
    qdot = 0.5 * spatial.quat_mul(qpos[3:7], jnp.concatenate([jnp.zeros(1), omega]))
    return jnp.concatenate([qvel[:3], qdot, qvel[6:]])


def test_point_acceleration_equals_jvp_of_point_velocity(mjm, model64):
    """J q̈ + J̇ q̇ from the RNEA pieces equals the time derivative of J(q) q̇ taken by
    jax.jvp along (q̇, q̈)."""
    m = model64
    site = m.topo.site_id("tip")
    body = m.topo.site_body[site]

    def v_point(qpos, qvel):
        kin = kinematics.forward_kinematics(m, qpos)
        p = kinematics.point_position(kin, body, m.site_pos[site])
        return kinematics.point_jacobian(m, kin, body, p)[:3] @ qvel

    @jax.jit
    def both(qpos, qvel, qacc):
        _, a_jvp = jax.jvp(v_point, (qpos, qvel), (_qpos_dot(qpos, qvel), qacc))
        kin = kinematics.forward_kinematics(m, qpos)
        V = kinematics.body_velocities(m, kin, qvel)[body]
        A = dynamics.body_accelerations(m, kin, qvel, qacc)[body]
        p = kinematics.point_position(kin, body, m.site_pos[site])
        return a_jvp, kinematics.point_acceleration(V, A, p)

    d = _random_state(mjm, 7)
    a_jvp, a_rnea = both(*(jnp.asarray(x) for x in (d.qpos, d.qvel, d.qacc)))
    assert np.linalg.norm(a_jvp) > 1.0
    np.testing.assert_allclose(a_rnea, a_jvp, rtol=0, atol=1e-10)


def test_imu_at_rest_reads_plus_g(mjm, model32, read64):
    """A body at rest (q̇ = 0, q̈ = 0) reads the gravity reaction: +|g| up in world."""
    g = np.asarray(mjm.opt.gravity)
    for seed in range(3):
        d = _random_state(mjm, seed)  # random pose; then put it at rest
        qpos = jnp.asarray(d.qpos)
        zero = jnp.zeros(mjm.nv)
        s = read64("imu")(qpos, zero, zero)
        R = _quat2mat(s.imu_quat)
        np.testing.assert_allclose(R @ np.asarray(s.imu_acc), -g, atol=1e-12)
        np.testing.assert_allclose(np.linalg.norm(s.imu_acc), np.linalg.norm(g), rtol=1e-12)
        np.testing.assert_allclose(s.imu_gyro, 0.0, atol=1e-15)
    # upright base with the default IMU (base origin, base axes) and standard gravity
    m = model32.replace(gravity=jnp.asarray([0.0, 0.0, -9.81], jnp.float32))
    params = sensors.sensor_params_from_model(m)
    assert params.imu_body == 1
    qpos = jnp.asarray(mjm.qpos0, jnp.float32)
    zero = jnp.zeros(mjm.nv, jnp.float32)
    read = reader(m)
    s = read(params, qpos, zero, zero)
    assert s.imu_acc.dtype == jnp.float32
    np.testing.assert_allclose(s.imu_acc, [0.0, 0.0, 9.81], atol=1e-5)
    np.testing.assert_allclose(s.imu_quat, [1.0, 0.0, 0.0, 0.0], atol=1e-6)
    # free fall (q̈ = the gravity acceleration of the whole body): reads zero
    qacc = jnp.asarray(np.eye(mjm.nv)[2] * -9.81, jnp.float32)
    np.testing.assert_allclose(read(params, qpos, zero, qacc).imu_acc, 0.0, atol=1e-5)


def test_feet_from_points(model64):
    pts = _points(model64)
    feet = sensors.feet_from_points(pts, model=model64)
    assert [f.name for f in feet] == ["l_foot", "r_foot"]
    assert feet[0].points == (0, 1, 2, 3) and feet[1].points == (4, 5, 6, 7)
    assert feet[0].body == model64.topo.body_id("l_foot")
    named = Points(body=tuple(model64.topo.body_names[b] for b in pts.body), names=pts.names)
    assert sensors.feet_from_points(named, model=model64) == feet
    with pytest.raises(ValueError, match="model="):
        sensors.feet_from_points(pts)
    with pytest.raises(ValueError, match="no contact point on body 'base'"):
        sensors.feet_from_points(pts, body_names=("base",), model=model64)
    with pytest.raises(ValueError, match="no body named 'nope'"):
        sensors.feet_from_points(pts, body_names=("nope",), model=model64)


def test_foot_force_torque(mjm, model64):
    m = model64
    feet = sensors.feet_from_points(_points(m), model=m)
    params = sensors.sensor_params_from_model(m, feet)
    d = _random_state(mjm, 4)
    qpos = jnp.asarray(d.qpos)
    z = jnp.zeros(m.topo.nv)
    # contact points at the sites, foot frames: MuJoCo's poses (the same as jaxsim's FK)
    pos = np.array([d.site_xpos[m.topo.site_id(s)] for s in CONTACT_SITES])
    rot = {f.body: d.xmat[f.body].reshape(3, 3) for f in feet}
    org = {f.body: d.xpos[f.body] for f in feet}
    rng = np.random.default_rng(0)
    force = rng.normal(size=(8, 3)) + np.array([0.0, 0.0, 40.0])
    contact = Contact(force=jnp.asarray(force), position=jnp.asarray(pos), active=None)
    read = reader(m)
    s = read(params, qpos, z, z, contact)
    assert s.foot_force.shape == (2, 3) and s.foot_torque.shape == (2, 3)
    for i, foot in enumerate(feet):
        R, o = rot[foot.body], org[foot.body]
        idx = list(foot.points)
        F_world = R @ np.asarray(s.foot_force[i])
        np.testing.assert_allclose(F_world, force[idx].sum(0), atol=1e-12)
        # the world-vertical components sum to the given ones
        np.testing.assert_allclose(F_world[2], force[idx, 2].sum(), atol=1e-12)
        tau = np.cross(pos[idx] - o, force[idx]).sum(0)
        np.testing.assert_allclose(R @ np.asarray(s.foot_torque[i]), tau, atol=1e-12)
    # vertical forces only: the moment equals eq. (52), (p_ZMP - p_foot) x F_ZMP, per foot
    fz = np.zeros((8, 3))
    fz[:, 2] = rng.uniform(5.0, 50.0, size=8)
    T = read(params, qpos, z, z, Contact(jnp.asarray(fz), jnp.asarray(pos), None)).foot_torque
    for i, foot in enumerate(feet):
        idx = list(foot.points)
        p = pos[idx]
        zmp = (p * fz[idx, 2:3]).sum(0) / fz[idx, 2].sum()
        eq52 = np.cross(zmp - org[foot.body], fz[idx].sum(0))
        np.testing.assert_allclose(rot[foot.body] @ np.asarray(T[i]), eq52, atol=1e-12)
    # no contact output: zero wrenches of the right shape
    s0 = read(params, qpos, z, z, None)
    assert s0.foot_force.shape == (2, 3) and np.all(np.asarray(s0.foot_force) == 0)


def test_encoders(mjm, model64, read64):
    d = _random_state(mjm, 2)
    s = read64("imu")(*(jnp.asarray(x) for x in (d.qpos, d.qvel, d.qacc)))
    np.testing.assert_array_equal(s.joint_pos, d.qpos[7:])
    np.testing.assert_array_equal(s.joint_vel, d.qvel[6:])


def test_noise_statistics(mjm, model64):
    m = model64
    feet = sensors.feet_from_points(_points(m), model=m)
    std = {"encoder_pos_std": 0.01, "encoder_vel_std": 0.2, "orient_std": 0.02,
           "gyro_std": 0.05, "accel_std": 0.3, "force_std": 2.0, "torque_std": 0.4}
    params = sensors.sensor_params_from_model(m, feet, imu_site="imu", **std,
                                              gyro_bias=[0.01, -0.02, 0.03])
    d = _random_state(mjm, 5)
    qpos, qvel, qacc = (jnp.asarray(x) for x in (d.qpos, d.qvel, d.qacc))
    contact = Contact(force=jnp.ones((8, 3)), position=jnp.zeros((8, 3)), active=None)

    read = reader(m)
    n = 4000
    clean = read(params, qpos, qvel, qacc, contact)
    kin = _fk(m, qpos)
    vread = jax.jit(jax.vmap(_read_kin, in_axes=(None,) * 7 + (0,)))
    batch = lambda p, *a: vread(m, p, kin, *a)
    keys = jax.random.split(jax.random.PRNGKey(0), n)
    noisy = jax.tree_util.tree_map(np.asarray, batch(params, qpos, qvel, qacc, contact, keys))
    clean = jax.tree_util.tree_map(np.asarray, clean)
    checks = {"joint_pos": "encoder_pos_std", "joint_vel": "encoder_vel_std",
              "imu_gyro": "gyro_std", "imu_acc": "accel_std", "foot_force": "force_std",
              "foot_torque": "torque_std"}
    for field, s_name in checks.items():
        err = (getattr(noisy, field) - getattr(clean, field)[None]).reshape(n, -1)
        sigma = std[s_name]
        np.testing.assert_allclose(err.std(0), sigma, rtol=0.08)
        assert np.all(np.abs(err.mean(0)) < 4 * sigma / np.sqrt(n))
    # channels are independent (no shared draw between gyro axes and accelerometer axes)
    e = np.concatenate([(noisy.imu_gyro - clean.imu_gyro) / std["gyro_std"],
                        (noisy.imu_acc - clean.imu_acc) / std["accel_std"]], 1)
    corr = np.corrcoef(e.T) - np.eye(6)
    assert np.max(np.abs(corr)) < 0.08
    # orientation noise: a rotation of std orient_std per axis, quaternion kept unit, w >= 0
    q_err = _quat_log_diff(noisy.imu_quat, clean.imu_quat[None])
    np.testing.assert_allclose(q_err.std(0), std["orient_std"], rtol=0.08)
    np.testing.assert_allclose(np.linalg.norm(noisy.imu_quat, axis=-1), 1.0, atol=1e-12)
    assert np.all(noisy.imu_quat[:, 0] >= 0)
    # the bias is in the clean reading too, and a zero-std channel stays exact
    f64 = m.body_mass.dtype
    ref = read(params.replace(gyro_bias=jnp.zeros(3, f64)), qpos, qvel, qacc, contact)
    np.testing.assert_allclose(clean.imu_gyro - ref.imu_gyro, [0.01, -0.02, 0.03], atol=1e-12)
    quiet = batch(params.replace(accel_std=jnp.zeros((), f64)), qpos, qvel, qacc, contact, keys)
    np.testing.assert_array_equal(np.asarray(quiet.imu_acc), np.broadcast_to(clean.imu_acc,
                                                                             (n, 3)))


def test_encoder_quantisation(mjm, model64):
    m = model64
    params = sensors.sensor_params_from_model(m, encoder_resolution=2 * np.pi / 4096)
    d = _random_state(mjm, 6)
    qpos = jnp.asarray(d.qpos)
    z = jnp.zeros(m.topo.nv)
    s = reader(m)(params, qpos, z, z)
    counts = np.asarray(s.joint_pos) / (2 * np.pi / 4096)
    np.testing.assert_allclose(counts, np.round(counts), atol=1e-9)
    assert np.max(np.abs(np.asarray(s.joint_pos) - d.qpos[7:])) <= np.pi / 4096 + 1e-12


def test_validate_sensor_params(model64):
    p = sensors.sensor_params_from_model(model64)
    sensors.validate_sensor_params(p, model64)
    with pytest.raises(ValueError, match="gyro_std"):
        sensors.validate_sensor_params(p.replace(gyro_std=jnp.asarray(-1.0)))
    with pytest.raises(ValueError, match="accel_bias"):
        sensors.validate_sensor_params(p.replace(accel_bias=jnp.asarray([0.0, jnp.inf, 0.0])))
    with pytest.raises(ValueError, match="IMU body"):
        sensors.validate_sensor_params(p.replace(imu_body=99), model64)
    with pytest.raises(TypeError, match="gyro_sdt"):
        sensors.sensor_params_from_model(model64, gyro_sdt=0.1)


def test_no_recompile_when_noise_changes(mjm, model32):
    m = model32
    params = sensors.sensor_params_from_model(m)
    qpos = jnp.asarray(mjm.qpos0, jnp.float32)
    z = jnp.zeros(m.topo.nv, jnp.float32)
    read = reader(m)
    key = jax.random.PRNGKey(0)
    read(params, qpos, z, z, None, key)
    n = len(TRACES)
    read(params.replace(gyro_std=jnp.asarray(0.5, jnp.float32),
                        imu_pos=jnp.asarray([0.1, 0.0, 0.0], jnp.float32)), qpos, z, z, None, key)
    read(params, qpos, z, z, None, jax.random.PRNGKey(5))
    _read(m.replace(gravity=jnp.asarray([0.0, 0.0, -1.0], jnp.float32)), params, qpos, z, z,
         None, key)
    assert len(TRACES) == n


def test_delay_line():
    reading = {"a": jnp.zeros(3, jnp.float32), "b": jnp.asarray(0, jnp.int32)}

    def body(buf, i):
        buf = sensors.push(buf, {"a": jnp.full(3, i, jnp.float32), "b": i})
        return buf, (sensors.read(buf, 0)["b"], sensors.read(buf, 2)["b"],
                     sensors.read(buf, 4)["b"])

    @jax.jit
    def run(reading):
        buf = sensors.delay_line(reading, max_delay=4)
        first = sensors.read(buf, 3)["a"]
        buf, reads = jax.lax.scan(body, buf, jnp.arange(1, 13))
        # traced delays (e.g. one per rollout under vmap), clipped to the buffer length
        ks = jnp.asarray([0, 1, 3, 4, 10])
        return first, buf.length, reads, jax.vmap(lambda k: sensors.read(buf, k)["a"][0])(ks)

    first, length, (r0, r2, r4), got = run(reading)
    assert length == 5
    np.testing.assert_array_equal(first, 0.0)  # filled with the first reading
    i = np.arange(1, 13)
    np.testing.assert_array_equal(r0, i)
    np.testing.assert_array_equal(r2, np.maximum(i - 2, 0))  # 0 = the initial fill
    np.testing.assert_array_equal(r4, np.maximum(i - 4, 0))
    np.testing.assert_array_equal(got, [12, 11, 9, 8, 8])
    with pytest.raises(ValueError):
        sensors.delay_line(reading, -1)


def test_humanoid_feet_and_imu_site():
    """The built-in humanoid: its contact points (jaxsim.contact) give two feet of the 4
    sole sites each; the IMU site is on the base. (Topology only: nothing to compile.)"""
    from jaxsim import contact
    from jaxsim.load import BUILTIN_MODELS

    mjm = mujoco.MjModel.from_xml_path(str(BUILTIN_MODELS["humanoid"]))
    m = from_mjmodel(mjm)
    pts = contact.contact_points_from_mjmodel(mjm, m)
    feet = sensors.feet_from_points(pts, model=m)
    assert [f.name for f in feet] == ["l_foot", "r_foot"]
    for foot, side in zip(feet, "lr"):
        assert [pts.names[i] for i in foot.points] == [f"contact_{side}_{i}" for i in
                                                       range(1, 5)]
    params = sensors.sensor_params_from_model(m, feet, imu_site="imu")
    assert params.imu_body == m.topo.body_id("base") == 1
    sensors.validate_sensor_params(params, m)
