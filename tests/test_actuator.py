"""Motor dynamics: friction, torque limits, joint limits, disturbance, rotor inertia, shoves."""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from jaxsim import actuator, dynamics, kinematics, stable_step
from jaxsim.model import from_mjmodel

XML = """
<mujoco>
  <compiler angle="radian"/>
  <worldbody>
    <body name="base" pos="0 0 1">
      <freejoint name="root"/>
      <geom type="box" size=".1 .15 .2" mass="4"/>
      <body name="upper" pos="0.1 0 0">
        <joint name="shoulder" type="hinge" axis="0 1 0" range="-0.5 1.0" limited="true"
               damping="0.2" frictionloss="0.3"/>
        <geom type="capsule" fromto="0 0 0 .3 0 0" size=".03" mass="1"/>
        <body name="lower" pos="0.3 0 0">
          <joint name="elbow" type="hinge" axis="0 0 1" limited="false"/>
          <geom type="capsule" fromto="0 0 0 .25 0 0" size=".02" mass="0.5"/>
          <body name="slider" pos="0.25 0 0">
            <joint name="slide" type="slide" axis="1 0 0" range="-0.05 0.05" limited="true"/>
            <geom type="sphere" size=".03" mass="0.2"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor name="m_shoulder" joint="shoulder" gear="2" forcelimited="true" forcerange="-5 4"/>
    <motor name="m_elbow" joint="elbow" gear="3"/>
  </actuator>
</mujoco>
"""


@pytest.fixture(scope="module")
def mjm():
    return mujoco.MjModel.from_xml_string(XML)


@pytest.fixture(scope="module")
def model(mjm):
    return from_mjmodel(mjm).astype(jnp.float32)


@pytest.fixture(scope="module")
def x64():
    with jax.enable_x64(True):
        yield


def _state(mjm, seed=0):
    rng = np.random.default_rng(seed)
    qpos = np.array(mjm.qpos0, dtype=np.float64)
    qpos[:3] = rng.normal(size=3)
    q = rng.normal(size=4)
    qpos[3:7] = q / np.linalg.norm(q)
    qpos[7:] = rng.uniform(-0.3, 0.3, size=mjm.nq - 7)
    qvel = rng.normal(size=mjm.nv)
    return qpos, qvel


SH, EL, SL = 6, 7, 8  # dof indices of shoulder, elbow, slide

# jitted once per module (eager op-by-op dispatch compiles every small op: slow on 2 cores)
_jf = jax.jit(actuator.joint_forces)
_ff = jax.jit(actuator.friction_forces)
_jl = jax.jit(actuator.joint_limit_forces)


@jax.jit
def _inertias(m):
    """Mass matrix and effective joint inertias at qpos0 (one compilation for the module)."""
    kin = kinematics.forward_kinematics(m, jnp.asarray(m.qpos0))
    return dynamics.mass_matrix(m, kin), stable_step.effective_joint_inertia(m, kin)


def test_defaults_from_model(model, mjm):
    p = actuator.actuator_params_from_model(model)
    np.testing.assert_allclose(p.coulomb, mjm.dof_frictionloss, rtol=1e-6)
    assert np.all(np.asarray(p.viscous) == 0)
    np.testing.assert_allclose(p.torque_limit[0], [-5, 4])
    assert np.all(np.isinf(np.asarray(p.torque_limit[1])))
    assert p.limit_stiffness.shape == (mjm.njnt,)
    assert p.coulomb.dtype == jnp.float32
    q = actuator.actuator_params_from_model(model, viscous=0.5, friction_width=0.0)
    assert np.all(np.asarray(q.viscous) == 0.5) and np.all(np.asarray(q.friction_width) == 0)
    with pytest.raises(TypeError, match="nonsense"):
        actuator.actuator_params_from_model(model, nonsense=1.0)


def test_friction_opposes_motion_and_saturates(model):
    p = actuator.actuator_params_from_model(model, coulomb=0.7, viscous=0.0,
                                            friction_width=0.05)
    qpos = jnp.asarray(model.qpos0)
    jf = jax.jit(lambda v: _jf(model, p, qpos, v, None, 0.0))
    for v in (-3.0, -0.01, 0.02, 5.0):
        qfrc = jf(jnp.zeros(model.topo.nv).at[EL].set(v))
        assert qfrc[EL] * v < 0  # opposes the motion
        assert abs(float(qfrc[EL])) <= 0.7 + 1e-6  # never more than the Coulomb level
    fast = _ff(p, jnp.full(model.topo.nv, 10.0))
    np.testing.assert_allclose(fast, 0.7, rtol=1e-6)  # saturated at |v| >> width
    # viscous adds b*v with the same sign
    pv = p.replace(viscous=2.0)
    qvel = jnp.full(model.topo.nv, 3.0)
    np.testing.assert_allclose(_ff(pv, qvel) - _ff(
        p, qvel), 6.0, rtol=1e-6)


def test_smooth_tends_to_hard(model):
    p = actuator.actuator_params_from_model(model, coulomb=1.0)
    v = jnp.asarray([0.0, 1e-3, -1e-3, 3e-3, -0.01, 0.1, -0.5, 1.0, 20.0])  # includes 0
    hard = _ff(p.replace(friction_width=0.0), v)
    np.testing.assert_array_equal(hard, np.sign(np.asarray(v)))
    errs = [float(jnp.max(jnp.abs(_ff(p.replace(friction_width=w), v)
                                  - hard))) for w in (1e-2, 1e-3, 1e-4)]
    assert errs[0] > errs[1] > errs[2] and errs[2] < 1e-6  # min |v| away from 0 is 1e-3
    # hard law at exactly zero velocity: no friction (documented), gradient finite for smooth
    g = jax.grad(lambda w: _ff(p.replace(friction_width=w), v).sum())(0.1)
    assert np.isfinite(g)


def test_torque_limits_clip_and_gear(model):
    p = actuator.actuator_params_from_model(model)
    qpos = jnp.asarray(model.qpos0)
    zero = jnp.zeros(model.topo.nv)
    free = p.replace(coulomb=0.0, limit_stiffness=0.0)
    for ctrl, expect_sh in (([10.0, 0.0], 4.0), ([-10.0, 0.0], -5.0), ([1.5, 0.0], 1.5)):
        qfrc = _jf(model, free, qpos, zero, jnp.asarray(ctrl), 0.0)
        np.testing.assert_allclose(qfrc[SH], 2.0 * expect_sh, rtol=1e-6)  # gear 2
    qfrc = _jf(model, free, qpos, zero, jnp.asarray([0.0, 100.0]), 0.0)
    np.testing.assert_allclose(qfrc[EL], 300.0, rtol=1e-6)  # unlimited, gear 3
    assert np.all(np.asarray(qfrc)[[0, 1, 2, 3, 4, 5, SH, SL]] == 0)
    np.testing.assert_allclose(actuator.saturated_actuator_forces(p, jnp.asarray([9.0, -1e9])),
                               [4.0, -1e9])


def test_joint_limit_spring_pushes_back_only_outside(model):
    p = actuator.actuator_params_from_model(model, coulomb=0.0, limit_stiffness=100.0,
                                            limit_damping=5.0)
    q0 = jnp.asarray(model.qpos0)
    zero = jnp.zeros(model.topo.nv)
    qa_sh = model.topo.joint_qadr[1]
    qa_sl = model.topo.joint_qadr[3]
    qa_el = model.topo.joint_qadr[2]

    def lim(q_sh, v_sh=0.0, q_sl=0.0, q_el=0.0):
        qpos = q0.at[qa_sh].set(q_sh).at[qa_sl].set(q_sl).at[qa_el].set(q_el)
        return _jl(model, p, qpos, zero.at[SH].set(v_sh))

    # inside the range [-0.5, 1.0]: nothing, whatever the velocity
    for q, v in ((0.0, 0.0), (-0.49, -3.0), (0.99, 4.0)):
        assert np.all(np.asarray(lim(q, v)) == 0)
    # below the lower limit: pushes up, spring + damper
    np.testing.assert_allclose(lim(-0.6)[SH], 100.0 * 0.1, rtol=1e-5)
    np.testing.assert_allclose(lim(-0.6, -1.0)[SH], 10.0 + 5.0, rtol=1e-5)
    # returning fast: the damper would pull it out, clamped to zero (never attracts)
    assert float(lim(-0.6, 3.0)[SH]) == 0.0
    np.testing.assert_allclose(lim(-0.6, 1.0)[SH], 10.0 - 5.0, rtol=1e-5)
    # above the upper limit: pushes down
    np.testing.assert_allclose(lim(1.2)[SH], -20.0, rtol=1e-5)
    assert float(lim(1.2, -10.0)[SH]) == 0.0
    # slide joint is limited too; the unlimited elbow never gets a force
    np.testing.assert_allclose(lim(0.0, q_sl=0.07)[SL], -100.0 * 0.02, rtol=1e-4)
    assert np.all(np.asarray(lim(0.0, q_el=50.0)) == 0)
    # the free joint's dofs never get a limit force
    assert np.all(np.asarray(lim(-2.0)[:6]) == 0)


def test_disturbance_sign_and_profile(model):
    p = actuator.actuator_params_from_model(model, coulomb=0.0)
    dist = jnp.zeros(model.topo.nv).at[EL].set(1.5)
    amp = jnp.zeros(model.topo.nv).at[SH].set(2.0)
    p = p.replace(dist_const=dist, dist_amp=amp, dist_freq=0.5, dist_phase=0.0)
    q0, zero = jnp.asarray(model.qpos0), jnp.zeros(model.topo.nv)
    t = 0.5  # sin(2π 0.5 0.5) = 1
    qfrc = _jf(model, p, q0, zero, None, t)
    np.testing.assert_allclose(qfrc[EL], -1.5, rtol=1e-6)  # τ_dis > 0 decelerates q̇ > 0
    np.testing.assert_allclose(qfrc[SH], -2.0, rtol=1e-5)
    extra = jnp.zeros(model.topo.nv).at[SL].set(0.25)
    qfrc2 = _jf(model, p, q0, zero, None, t, disturbance=extra)
    np.testing.assert_allclose(qfrc2 - qfrc, -extra, atol=1e-7)
    # in the dynamics (at rest, no gravity): a positive disturbance alone decelerates its dof
    only = _jf(model, p.replace(dist_amp=0.0), q0, zero, None, t)
    M, _ = _inertias(model)
    qacc = np.linalg.solve(np.asarray(M, np.float64), np.asarray(only, np.float64))
    assert qacc[EL] < 0


def test_validate(model):
    p = actuator.actuator_params_from_model(model)
    actuator.validate_actuator_params(p, model)
    bad = {"coulomb": p.coulomb.at[SH].set(-1.0), "viscous": p.viscous.at[0].set(-0.1),
           "friction_width": p.friction_width.at[EL].set(-1e-3),
           "limit_stiffness": p.limit_stiffness.at[1].set(-5.0),
           "limit_damping": p.limit_damping.at[3].set(-1.0)}
    for name, val in bad.items():
        with pytest.raises(ValueError, match=name):
            actuator.validate_actuator_params(p.replace(**{name: val}), model)
    with pytest.raises(ValueError, match="shoulder"):
        actuator.validate_actuator_params(p.replace(coulomb=p.coulomb.at[SH].set(-1.0)), model)
    with pytest.raises(ValueError, match=r"lower 3.0 > upper 1.0.*m_shoulder"):
        actuator.validate_actuator_params(
            p.replace(torque_limit=p.torque_limit.at[0].set(jnp.asarray([3.0, 1.0], p.torque_limit.dtype))), model)
    with pytest.raises(ValueError, match="not finite"):
        actuator.validate_actuator_params(p.replace(dist_amp=p.dist_amp.at[0].set(jnp.nan)))
    with pytest.raises(ValueError, match="range lower"):
        actuator.validate_actuator_params(
            p, model.replace(jnt_range=jnp.asarray(model.jnt_range).at[1].set(
                jnp.asarray([1.0, -1.0], model.jnt_range.dtype))))


def test_rotor_inertia_as_armature(model):
    assert float(actuator.reflected_armature(2e-5, 100.0)) == pytest.approx(0.2)
    m2 = actuator.set_rotor_inertia(model, jnp.asarray([1e-3, 2e-3]))  # gear 2 and 3
    arm = np.asarray(m2.dof_armature)
    np.testing.assert_allclose(arm[[SH, EL]], [4e-3, 18e-3], rtol=1e-6)
    np.testing.assert_allclose(arm[SL], np.asarray(model.dof_armature)[SL])
    m3 = actuator.set_rotor_inertia(m2, 1e-3, gear_ratio=10.0, add=True)
    np.testing.assert_allclose(np.asarray(m3.dof_armature)[[SH, EL]], [0.104, 0.118],
                               rtol=1e-6)
    dM = _inertias(m2)[0] - _inertias(model)[0]
    np.testing.assert_allclose(np.diag(dM), arm - np.asarray(model.dof_armature), atol=1e-6)


def test_jit_vmap_grad_no_recompile(model):
    traces = []

    @jax.jit
    def f(p, qvel, ctrl, t):
        traces.append(1)
        return _jf(model, p, jnp.asarray(model.qpos0), qvel, ctrl, t)

    p = actuator.actuator_params_from_model(model)
    qvel = jnp.ones(model.topo.nv)
    f(p, qvel, jnp.ones(2), 0.0)
    f(p.replace(coulomb=2.0, friction_width=0.0, torque_limit=jnp.asarray([[-1.0, 1.0]] * 2)),
      qvel, jnp.ones(2), 1.0)
    assert len(traces) == 1
    batch = jax.vmap(lambda c: f(p.replace(coulomb=c), qvel, jnp.ones(2), 0.0))(
        jnp.linspace(0.0, 1.0, 4))
    assert batch.shape == (4, model.topo.nv)
    g = jax.grad(lambda p: f(p, qvel, jnp.ones(2), 0.0).sum())(p)
    assert float(g.coulomb[SH]) < 0 and float(g.limit_stiffness.sum()) == 0.0


def test_stable_timestep_bound(model):
    """The semi-implicit Euler bound of a 1-dof spring-damper: stable just below, not above."""
    k, b, inertia = 400.0, 3.0, 0.05
    p = actuator.actuator_params_from_model(model, coulomb=0.0, limit_stiffness=k,
                                            limit_damping=b)
    m0 = model.replace(dof_damping=jnp.zeros(model.topo.nv))
    dt_max = float(jax.jit(stable_step.joint_stable_timestep)(m0, p, jnp.full(model.topo.nv, inertia)))
    alpha, beta = k / inertia, b / inertia
    assert dt_max == pytest.approx((-beta + np.sqrt(beta ** 2 + 4 * alpha)) / alpha, rel=1e-5)

    def grows(dt):
        x, v = 1.0, 0.0
        for _ in range(4000):
            v += dt * (-k * x - b * v) / inertia
            x += dt * v
        return abs(x) > 1.0

    assert not grows(0.98 * dt_max) and grows(1.02 * dt_max)
    # effective inertia lies between the armature and the mass-matrix diagonal
    M, ieff = (np.asarray(x) for x in _inertias(model))
    assert np.all(ieff <= np.diag(M) * (1 + 1e-5))
    assert np.all(ieff >= np.asarray(model.dof_armature) * (1 - 1e-5))
    ks, ds = jax.jit(stable_step.limit_gains_from_timeconst)(model, ieff, 0.02, 1.0)
    np.testing.assert_allclose(ds[1], 2.0 * ieff[SH] / 0.02, rtol=1e-5)
    np.testing.assert_allclose(ks[1], ieff[SH] / 4e-4, rtol=1e-5)
    assert float(ks[0]) == 0.0  # the free joint


def test_shove_window_and_generalized_force(mjm, model, x64):
    m = from_mjmodel(mjm).astype(jnp.float64)
    qpos, qvel = _state(mjm, 3)
    shoves = actuator.make_shoves(
        m, {"body": "lower", "force": [3.0, -2.0, 5.0], "point": [0.1, 0.02, -0.01],
            "start": 0.5, "duration": 0.2},
        {"body": 1, "force": [0.0, 40.0, 0.0], "point": [0.0, 0.0, 0.1], "start": 0.6,
         "duration": 0.1})
    qv, qa = jnp.asarray(qvel), jnp.zeros(m.topo.nv)

    @jax.jit
    def compute(shoves, t):
        kin = kinematics.forward_kinematics(m, jnp.asarray(qpos))
        ext = actuator.shove_forces(m, kin, shoves, t)
        gen = (dynamics.inverse_dynamics(m, kin, qv, qa)
               - dynamics.inverse_dynamics(m, kin, qv, qa, ext))
        expected = jnp.zeros(m.topo.nv)
        for s in range(2):  # J^T f at each point, with the active windows applied by hand
            b = shoves.body[s]
            p = kinematics.point_position(kin, b, shoves.point[s])
            J = kinematics.point_jacobian(m, kin, b, p)[:3]
            on = (t >= shoves.start[s]) & (t < shoves.start[s] + shoves.duration[s])
            expected = expected + on * (J.T @ shoves.force[s])
        return ext, gen, expected, actuator.shove_generalized_forces(m, kin, shoves, t)

    for t in (0.0, 0.49, 0.7, 2.0):  # outside both windows (end is exclusive)
        ext, gen, _, _ = compute(shoves, t)
        assert np.all(np.asarray(ext) == 0)
        np.testing.assert_allclose(gen, 0.0, atol=1e-12)
    ext, gen, expected, sgen = compute(shoves, 0.65)  # both active
    assert ext.shape == (m.topo.nbody, 6)
    assert np.linalg.norm(np.asarray(expected)) > 1.0
    np.testing.assert_allclose(gen, expected, atol=1e-12)
    np.testing.assert_allclose(sgen, expected, atol=1e-12)
    # only the first shove at t = 0.55
    one, gen, expected, _ = compute(shoves, 0.55)
    assert np.all(np.asarray(one[1]) == 0) and np.any(np.asarray(one[3]) != 0)
    np.testing.assert_allclose(gen, expected, atol=1e-12)
    # no shoves at all
    empty = actuator.make_shoves(m)
    assert empty.force.shape == (0, 3)
    ext0 = jax.jit(lambda s: actuator.shove_forces(
        m, kinematics.forward_kinematics(m, jnp.asarray(qpos)), s, 0.0))(empty)
    assert np.all(np.asarray(ext0) == 0)
