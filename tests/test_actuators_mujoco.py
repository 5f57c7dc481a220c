"""MuJoCo's actuator model (:mod:`jaxsim.actuator`) against MuJoCo C and MJX.

Models written here (not the built-in humanoid): a four-joint chain with a fixed tendon
driven by every supported actuator type (motor, position with and without kv, velocity,
intvelocity, general affine) and dynamics (none, filter, filterexact, integrator, with
actrange and actearly), a falling three-joint position-servo leg, and a stiff servo.
"""

import copy

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from jaxsim import actuator, baselines, check, kinematics, params, sim, stable_step
from jaxsim.cli import main
from jaxsim.integrate import Scene, initial_state, rollout
from jaxsim.load import ModelError, load_mjmodel
from jaxsim.model import from_mjmodel

CHAIN = """
<mujoco>
  <option timestep="0.002"/>
  <worldbody>
    <body name="b1" pos="0 0 1">
      <joint name="j1" type="hinge" axis="0 1 0" range="-1 1" actuatorfrcrange="-3 3"/>
      <geom type="capsule" fromto="0 0 0 0 0 -0.4" size="0.05" mass="1"/>
      <body name="b2" pos="0 0 -0.4">
        <joint name="j2" type="hinge" axis="0 1 0"/>
        <geom type="capsule" fromto="0 0 0 0 0 -0.4" size="0.04" mass="0.7"/>
        <body name="b3" pos="0 0 -0.4">
          <joint name="j3" type="slide" axis="1 0 0"/>
          <geom type="box" size="0.05 0.05 0.05" mass="0.3"/>
          <body name="b4" pos="0 0 -0.1">
            <joint name="j4" type="hinge" axis="1 0 0"/>
            <geom type="sphere" size="0.05" mass="0.2"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
  <tendon><fixed name="t"><joint joint="j2" coef="0.7"/><joint joint="j4" coef="-0.4"/></fixed></tendon>
  <actuator>
    <motor name="motor" joint="j1" gear="2" ctrlrange="-1 1"/>
    <position name="position" joint="j2" kp="30" ctrlrange="-1 1"/>
    <position name="position_kv" joint="j3" kp="50" kv="3" forcerange="-8 8" gear="1.5"/>
    <velocity name="velocity" joint="j4" kv="0.05"/>
    <intvelocity name="intvelocity" joint="j1" kp="20" actrange="-0.5 0.5"/>
    <general name="general_tendon_filter" tendon="t" gainprm="4" biastype="affine"
             biasprm="0.3 -5 -0.1" dyntype="filter" dynprm="0.05"/>
    <general name="general_filterexact_early" joint="j2" gainprm="3" biastype="affine"
             biasprm="0 -6 -0.5" dyntype="filterexact" dynprm="0.03" actearly="true"
             actlimited="true" actrange="-0.4 0.6"/>
    <position name="position_timeconst" joint="j3" kp="10" timeconst="0.02"/>
    <general name="integrator_early" joint="j4" gainprm="2" dyntype="integrator"
             actlimited="true" actrange="-1 1" actearly="true"/>
    <motor name="tendon_motor" tendon="t" gear="0.5" forcerange="-0.3 0.2"/>
  </actuator>
</mujoco>
"""
"""Every supported actuator type and dynamics (MJX: the copy without actearly)."""

LEG = """
<mujoco>
  <compiler angle="radian"/>
  <option timestep="0.002"/>
  <worldbody>
    <body name="pelvis" pos="0 0 1">
      <freejoint name="root"/>
      <geom type="box" size="0.1 0.15 0.05" mass="5"/>
      <body name="thigh" pos="0 0 -0.05">
        <joint name="hip" type="hinge" axis="0 1 0" range="-1.5 1.5"/>
        <geom type="capsule" fromto="0 0 0 0 0 -0.4" size="0.05" mass="3"/>
        <body name="shin" pos="0 0 -0.4">
          <joint name="knee" type="hinge" axis="0 1 0" range="-0.1 2.5"/>
          <geom type="capsule" fromto="0 0 0 0 0 -0.4" size="0.04" mass="2"/>
          <body name="foot" pos="0 0 -0.4">
            <joint name="ankle" type="hinge" axis="0 1 0" range="-1 1"/>
            <geom type="box" size="0.1 0.05 0.02" mass="0.8"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
  <actuator>
    <position name="hip" joint="hip" kp="200" kv="5" ctrlrange="-1.5 1.5"/>
    <position name="knee" joint="knee" kp="150" kv="4" ctrlrange="-0.1 2.5"/>
    <position name="ankle" joint="ankle" kp="60" ctrlrange="-1 1"/>
  </actuator>
  <keyframe><key qpos="0 0 1 1 0 0 0 -0.3 0.55 -0.2" ctrl="-0.2 0.4 0.1"/></keyframe>
</mujoco>
"""
"""A position-servo leg (not the built-in humanoid), falling freely under its keyframe
ctrl: the issue's knee target 0.4 rad."""

STIFF = """
<mujoco>
  <option timestep="0.005"/>
  <worldbody>
    <body name="link" pos="0 0 1">
      <joint name="j" type="hinge" axis="0 1 0"/>
      <geom type="capsule" fromto="0 0 0 0 0 -0.2" size="0.02" mass="0.3"/>
    </body>
  </worldbody>
  <actuator><position name="servo" joint="j" kp="3000"/></actuator>
</mujoco>
"""
"""A servo whose natural frequency (~870 rad/s) is far beyond an explicit 5 ms step."""


def _write(tmp_path_factory, name, xml):
    path = tmp_path_factory.mktemp("actuators") / f"{name}.xml"
    path.write_text(xml)
    return str(path)


@pytest.fixture(scope="module")
def chain(tmp_path_factory):
    loaded = load_mjmodel(_write(tmp_path_factory, "chain", CHAIN))
    return loaded, from_mjmodel(loaded.mjmodel, loaded.source)


@pytest.fixture(scope="module")
def chain_no_early(tmp_path_factory):
    loaded = load_mjmodel(_write(tmp_path_factory, "chain_mjx",
                                 CHAIN.replace(' actearly="true"', "")))
    return loaded, from_mjmodel(loaded.mjmodel, loaded.source)


def _states(mjm, n, seed):
    qpos, qvel = check.random_states(mjm, n, seed)
    ctrl, act = check.random_controls(mjm, n, seed)
    return qpos, qvel, ctrl, act


def test_every_type_and_dynamics_is_in_the_chain(chain):
    """The chain covers what the comparisons claim to cover."""
    loaded, model = chain
    mjm = loaded.mjmodel
    assert set(model.topo.actuator_kind) == {"motor", "position", "velocity", "intvelocity",
                                             "general"}
    assert set(mjm.actuator_dyntype) == {int(d) for d in (
        mujoco.mjtDyn.mjDYN_NONE, mujoco.mjtDyn.mjDYN_INTEGRATOR, mujoco.mjtDyn.mjDYN_FILTER,
        mujoco.mjtDyn.mjDYN_FILTEREXACT)}
    assert mjm.actuator_actearly.any() and mjm.actuator_actlimited.any()
    assert (mjm.actuator_trntype == mujoco.mjtTrn.mjTRN_TENDON).sum() == 2
    assert mjm.jnt_actfrclimited.any() and mjm.actuator_forcelimited.any()


def test_forces_match_mujoco_c(chain):
    """``actuator_force``, ``qfrc_actuator``, ``act_dot``, lengths and velocities at random
    states, controls (beyond the ctrl ranges too) and activations equal MuJoCo C's."""
    loaded, model = chain
    mjm = loaded.mjmodel
    qpos, qvel, ctrl, act = _states(mjm, 12, seed=3)
    ours = jax.tree_util.tree_map(np.asarray, check.actuation_fn(model)(qpos, qvel, ctrl, act))
    rates = jax.jit(jax.vmap(lambda c, a: actuator.activation_rates(model, c, a)))(ctrl, act)
    lengths = jax.jit(jax.vmap(lambda q: actuator.actuator_lengths(model, q)))(qpos)
    vels = jax.jit(jax.vmap(lambda v: actuator.actuator_velocities(model, v)))(qvel)
    d = mujoco.MjData(mjm)
    clamped = 0
    for i in range(len(qpos)):
        d.qpos[:], d.qvel[:], d.ctrl[:], d.act[:] = qpos[i], qvel[i], ctrl[i], act[i]
        mujoco.mj_forward(mjm, d)
        np.testing.assert_allclose(ours["actuator_force"][i], d.actuator_force, rtol=1e-12,
                                   atol=1e-12)
        np.testing.assert_allclose(ours["qfrc_actuator"][i], d.qfrc_actuator, rtol=1e-12,
                                   atol=1e-12)
        np.testing.assert_allclose(rates[i], d.act_dot, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(lengths[i], d.actuator_length, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(vels[i], d.actuator_velocity, rtol=1e-12, atol=1e-12)
        clamped += int(abs(d.qfrc_actuator[0]) == 3.0)
    assert clamped, "the states should reach j1's actuatorfrcrange"


def test_forces_match_mjx(chain_no_early):
    """The same quantities from MJX (which does not implement actearly)."""
    loaded, model = chain_no_early
    mjm = loaded.mjmodel
    qpos, qvel, ctrl, act = _states(mjm, 4, seed=4)
    ours = jax.tree_util.tree_map(np.asarray, check.actuation_fn(model)(qpos, qvel, ctrl, act))
    for i in range(len(qpos)):
        theirs = baselines.mjx_actuation_baseline(mjm, qpos[i], qvel[i], ctrl[i], act[i])
        errs = baselines.compare({k: v[i] for k, v in ours.items()}, theirs)
        assert max(errs.values()) < 1e-12, errs


def _trajectories(mjm, model, integrator, mj_integrator, n=150, mj_model=None, seed=1):
    """Our rollout of ``model`` and MuJoCo C's of ``mj_model`` (default ``mjm``;
    constraints and Euler damping off) of ``n`` steps under a constant random ctrl, states
    (qpos, qvel, act) after each step."""
    rng = np.random.default_rng(seed)
    ctrl = rng.uniform(-1.0, 1.0, mjm.nu)
    q0 = rng.uniform(-0.5, 0.5, mjm.nq)
    v0 = 0.5 * rng.normal(size=mjm.nv)
    dt = float(mjm.opt.timestep)
    st = initial_state(model, Scene(), q0, v0)
    run = jax.jit(lambda s, c: rollout(model, Scene(), s, n, dt=dt, integrator=integrator,
                                       controller=lambda p, r, x, cs: (p, cs),
                                       controller_params=c)[3])
    logs = run(st, jnp.asarray(ctrl))
    acts = [] if logs.act is None else [np.asarray(logs.act)]
    ours = np.concatenate([np.asarray(logs.qpos), np.asarray(logs.qvel)] + acts, 1)
    m = copy.deepcopy(mjm if mj_model is None else mj_model)
    m.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONSTRAINT)
    m.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_EULERDAMP)
    m.opt.integrator = mj_integrator
    d = mujoco.MjData(m)
    d.qpos[:], d.qvel[:], d.ctrl[:] = q0, v0, ctrl
    ref = np.zeros_like(ours)
    for i in range(n):
        mujoco.mj_step(m, d)
        ref[i] = np.concatenate([d.qpos, d.qvel, d.act])
    return ours, ref


def _rel(a, b):
    return float(np.max(np.linalg.norm(a - b, axis=1) / np.linalg.norm(b, axis=1)))


@pytest.mark.parametrize("integrator, mj_integrator", [
    ("euler", mujoco.mjtIntegrator.mjINT_EULER), ("rk4", mujoco.mjtIntegrator.mjINT_RK4)])
def test_trajectory_matches_mujoco_c(chain, integrator, mj_integrator):
    """Semi-implicit Euler and RK4 with every actuator type and dynamics, activations in
    the state, follow MuJoCo C's rollout."""
    loaded, model = chain
    ours, ref = _trajectories(loaded.mjmodel, model, integrator, mj_integrator)
    assert _rel(ours, ref) < 1e-10
    assert np.ptp(ref[:, -loaded.mjmodel.na:], axis=0).min() > 1e-3  # activations move


def test_implicit_matches_implicitfast():
    """Our implicit step is MuJoCo's ``implicitfast`` with each servo's ``b2`` replaced by
    ``b2 + h b1`` (its position term taken into the matrix, module docstring of
    :func:`jaxsim.integrate.implicit_velocity_step`); without position terms it is
    ``implicitfast`` itself, also where a force range or a joint's actuatorfrcrange
    clamps (both drop the clamped actuator's slope)."""
    free = CHAIN
    for r in ('forcerange="-8 8"', 'forcerange="-0.3 0.2"', 'actuatorfrcrange="-3 3"'):
        free = free.replace(r, "")  # force ranges would clamp the two systems differently
    free = mujoco.MjModel.from_xml_string(free)
    lowered = copy.deepcopy(free)
    affine = lowered.actuator_biastype == mujoco.mjtBias.mjBIAS_AFFINE
    lowered.actuator_biasprm[affine, 2] += lowered.opt.timestep * lowered.actuator_biasprm[
        affine, 1]
    ours, ref = _trajectories(free, from_mjmodel(free), "implicit",
                              mujoco.mjtIntegrator.mjINT_IMPLICITFAST, mj_model=lowered)
    assert _rel(ours, ref) < 1e-10
    # velocity terms only, with clamping force and joint ranges: implicitfast as it is
    head, _, rest = CHAIN.partition("<actuator>")
    dampers = mujoco.MjModel.from_xml_string(head + """<actuator>
    <motor name="motor" joint="j1" gear="2" ctrlrange="-1 1"/>
    <velocity name="velocity" joint="j4" kv="0.05" forcerange="-0.01 0.01"/>
    <general name="damper_j1" joint="j1" gainprm="0.5" biastype="affine" biasprm="0 0 -0.5"/>
    <velocity name="tendon_damper" tendon="t" kv="0.2" gear="0.5"/>
    </actuator></mujoco>""")
    ours, ref = _trajectories(dampers, from_mjmodel(dampers), "implicit",
                              mujoco.mjtIntegrator.mjINT_IMPLICITFAST)
    assert _rel(ours, ref) < 1e-10


def test_knee_target_gives_mujocos_servo_force(tmp_path):
    """The issue's case: a knee position servo with target 0.4 rad pushes with
    kp (0.4 − q) − kv q̇ (MuJoCo's force), not 0.4 N m; the leg falling under its keyframe
    ctrl follows MuJoCo C to 1e-8 over 0.3 s."""
    path = tmp_path / "leg.xml"
    path.write_text(LEG)
    loaded = load_mjmodel(str(path))
    mjm = loaded.mjmodel
    model = from_mjmodel(mjm, loaded.source)
    d = mujoco.MjData(mjm)
    mujoco.mj_resetDataKeyframe(mjm, d, 0)
    d.qvel[:] = np.linspace(-0.5, 0.5, mjm.nv)
    mujoco.mj_forward(mjm, d)
    force = np.asarray(actuator.actuator_forces(model, jnp.asarray(d.qpos), jnp.asarray(d.qvel),
                                                jnp.asarray(d.ctrl)))
    knee = mjm.actuator("knee").id
    expected = 150 * (0.4 - 0.55) - 4 * d.qvel[mjm.joint("knee").dofadr[0]]
    np.testing.assert_allclose(force[knee], expected, rtol=1e-12)
    np.testing.assert_allclose(force, d.actuator_force, rtol=1e-12, atol=1e-12)
    assert abs(force[knee] - 0.4) > 5.0
    # free fall under the keyframe ctrl (no floor): joints as MuJoCo C's Euler
    n = round(0.3 / mjm.opt.timestep)
    st = sim.start_state(loaded, model, Scene())
    run = jax.jit(lambda s, c: rollout(model, Scene(), s, n, dt=float(mjm.opt.timestep),
                                       controller=lambda p, r, x, cs: (p, cs),
                                       controller_params=c)[3])
    logs = run(st, jnp.asarray(mjm.key_ctrl[0]))
    m = copy.deepcopy(mjm)
    m.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONSTRAINT)
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, 0)
    ref = []
    for _ in range(n):
        mujoco.mj_step(m, d)
        ref.append(np.concatenate([d.qpos, d.qvel]))
    ours = np.concatenate([np.asarray(logs.qpos), np.asarray(logs.qvel)], 1)
    assert _rel(ours, np.asarray(ref)) < 1e-8
    joints = np.asarray(logs.qpos)[-1, 7:]
    np.testing.assert_allclose(joints, d.qpos[7:], atol=1e-8)
    assert np.max(np.abs(joints - mjm.key_qpos[0, 7:])) > 0.1  # the servos moved the joints


def test_stiff_servo_is_stable_with_the_implicit_step(tmp_path):
    """A 3000 N m/rad servo on a 0.3 kg link at 5 ms: the explicit step (and MuJoCo's
    implicitfast, velocity terms only) diverges; ours, with the servo's stiffness in the
    implicit matrix, settles where kp (target − q) balances gravity."""
    path = tmp_path / "stiff.xml"
    path.write_text(STIFF)
    loaded = load_mjmodel(str(path))
    mjm = loaded.mjmodel
    model = from_mjmodel(mjm, loaded.source)
    target = 0.5
    st = initial_state(model, Scene(), np.zeros(1))

    def run(integrator):
        return jax.jit(lambda s: rollout(model, Scene(), s, 400, dt=0.005,
                                         integrator=integrator,
                                         controller=lambda p, r, x, cs: (p, cs),
                                         controller_params=jnp.asarray([target]))[:3])(st)

    final, _, health = run("implicit")
    assert not bool(health.diverged)
    q = float(final.qpos[0])
    torque = 3000 * (target - q) - 0.3 * 9.81 * 0.1 * np.sin(q)  # kp (target − q) − m g l sin q
    assert abs(torque) < 1e-6 and abs(float(final.qvel[0])) < 1e-6
    assert bool(run("euler")[2].diverged)
    inertia = stable_step.effective_joint_inertia(model, kinematics.forward_kinematics(
        model, jnp.zeros(1)))
    bound = float(stable_step.joint_stable_timestep(
        model, actuator.actuator_params_from_model(model), inertia))
    np.testing.assert_allclose(bound, 2.0 / np.sqrt(3000 / float(inertia[0])), rtol=1e-12)
    assert bound < 0.005 / 2  # the explicit step's bound names the servo
    m = copy.deepcopy(mjm)
    m.opt.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    d = mujoco.MjData(m)
    d.ctrl[:] = target
    largest = 0.0
    for _ in range(400):
        mujoco.mj_step(m, d)
        largest = max(largest, float(np.max(np.abs(d.qpos))))
    bad = d.warning[mujoco.mjtWarning.mjWARN_BADQACC].number  # MuJoCo resets a diverged run
    assert largest > 10 or bad > 0  # MuJoCo's implicitfast diverges


def test_kp_gradient_matches_finite_differences(tmp_path):
    """d(knee angle)/d(kp:knee) after a 0.05 s rollout of the leg through
    :func:`jaxsim.params.apply`, against central finite differences."""
    path = tmp_path / "leg.xml"
    path.write_text(LEG)
    loaded = load_mjmodel(str(path))
    model = from_mjmodel(loaded.mjmodel, loaded.source)
    scene = Scene()
    params.check_model_names(model, scene, ["kp:knee", "kv:knee"])
    st = sim.start_state(loaded, model, scene)
    ctrl = jnp.asarray(loaded.mjmodel.key_ctrl[0])
    knee = model.topo.joint_qadr[model.topo.joint_id("knee")]

    @jax.jit
    def final_knee(kp):
        m, s = params.apply(model, scene, {"kp:knee": kp})
        final = rollout(m, s, st, 25, dt=0.002, controller=lambda p, r, x, cs: (p, cs),
                        controller_params=ctrl)[0]
        return final.qpos[knee]

    kp, eps = 150.0, 1e-3
    grad = float(jax.jit(jax.grad(final_knee))(kp))
    fd = (float(final_knee(kp + eps)) - float(final_knee(kp - eps))) / (2 * eps)
    assert abs(grad) > 1e-4
    np.testing.assert_allclose(grad, fd, rtol=1e-6)


def test_servo_gains_by_name(chain):
    """``kp:`` and ``kv:`` set MuJoCo's gain and bias as its shortcuts do; the wrong kind or
    an unknown actuator is refused by name; sweeps list the names."""
    loaded, model = chain
    scene = Scene()
    m, _ = params.apply(model, scene, {"kp:position_kv": 80.0, "kv:position_kv": 7.0,
                                       "kv:velocity": 0.2, "kp:intvelocity": 9.0})
    a = {n: i for i, n in enumerate(model.topo.actuator_names)}
    gain, bias = np.asarray(m.actuator_gain), np.asarray(m.actuator_bias)
    np.testing.assert_array_equal(gain[a["position_kv"]], 80.0)
    np.testing.assert_array_equal(bias[a["position_kv"]], [0.0, -80.0, -7.0])
    np.testing.assert_array_equal([gain[a["velocity"]], *bias[a["velocity"]]],
                                  [0.2, 0.0, 0.0, -0.2])
    np.testing.assert_array_equal([gain[a["intvelocity"]], *bias[a["intvelocity"]]],
                                  [9.0, 0.0, -9.0, 0.0])
    assert params.value_of(m, scene, "kv:position_kv") == 7.0
    assert params.value_of(m, scene, "kp:position_kv") == 80.0
    shortcut = CHAIN.replace('kp="50" kv="3"', 'kp="80" kv="7"')  # MuJoCo's compiler
    np.testing.assert_array_equal(
        from_mjmodel(mujoco.MjModel.from_xml_string(shortcut)).actuator_bias[a["position_kv"]],
        bias[a["position_kv"]])
    for name, what in (("kp:motor", "'motor' is a motor actuator"),
                       ("kv:nothing", "no actuator named 'nothing'"),
                       ("kp:velocity", "'velocity' is a velocity actuator")):
        with pytest.raises(ValueError, match=what):
            params.check_model_names(model, scene, [name])
    from jaxsim.sweep import definition

    table = definition.list_params()
    assert "kp:ACTUATOR" in table and "kv:ACTUATOR" in table


DROP_SERVO = """
<mujoco>
  <compiler angle="radian"/>
  <option timestep="0.002"/>
  <worldbody>
    <geom name="floor" type="plane" size="5 5 0.1"/>
    <body name="base" pos="0 0 0.06">
      <freejoint name="root"/>
      <geom type="box" size="0.1 0.1 0.05" mass="2"/>
      <body name="arm" pos="0.1 0 0">
        <joint name="shoulder" type="hinge" axis="0 1 0"/>
        <geom type="capsule" fromto="0 0 0 0.2 0 0" size="0.03" mass="0.5"/>
      </body>
    </body>
  </worldbody>
  <actuator><position name="arm" joint="shoulder" kp="20" kv="1"/></actuator>
  <keyframe><key qpos="0 0 0.06 1 0 0 0 -0.8"/></keyframe>
</mujoco>
"""


def test_drop_sweep_takes_servo_gains(tmp_path):
    """``kp:ACTUATOR``/``kv:ACTUATOR`` are sweep parameters of the drop scenario: new gains
    reach the physics through the same compiled program; a motor's name is refused."""
    from jaxsim import cli, sweep

    path = tmp_path / "drop_servo.xml"
    path.write_text(DROP_SERVO)
    argv = ["sweep", "--scenario", "drop", "--model", str(path), "--grid", "kp:arm=5:200:2",
            "--set", "kv:arm=0.5", "--duration", "0.15", "--chunk-size", "2", "--quiet",
            "--out", str(tmp_path / "out")]
    defn = sweep.definition_from_args(cli.build_parser().parse_args(argv))[0]
    loaded = load_mjmodel(str(path))
    program = sweep.build_program(loaded, defn)
    names, rows = sweep.program_values(defn)
    assert names == ("kp:arm", "kv:arm")
    eps = np.zeros((2, program.nv))
    first = sweep.run_rows(program, rows, eps, 2)
    traces = sweep.TRACES["drop"]
    again = sweep.run_rows(program, rows * [[1.5, 4.0]], eps, 2)
    assert sweep.TRACES["drop"] == traces
    assert first["distance"][0] != first["distance"][1]
    assert again["distance"][1] != first["distance"][1]
    bad = dict(defn, grid=[["kp:nothing", 1.0, 2.0, 2]])
    with pytest.raises(ValueError, match="no actuator named 'nothing'"):
        sweep.build_program(loaded, bad)


@pytest.mark.parametrize("element, expected", [
    ('<muscle name="mu" joint="j1" lengthrange="0 1"/>',
     "actuator 'mu' (activation dynamics muscle, gain type muscle, bias type muscle)"),
    ('<general name="u" joint="j1" dyntype="user"/>', "actuator 'u' (activation dynamics user)"),
    ('<general name="g" joint="j1" gaintype="user"/>', "actuator 'g' (gain type user)"),
    ('<general name="b" joint="j1" biastype="user"/>', "actuator 'b' (bias type user)"),
    ('<general name="a" joint="j1" gaintype="affine"/>', "actuator 'a' (gain type affine)"),
])
def test_unsupported_actuators_are_refused_by_name(tmp_path, element, expected):
    xml = CHAIN.replace("</actuator>", element + "</actuator>")
    path = tmp_path / "bad.xml"
    path.write_text(xml)
    with pytest.raises(ModelError) as err:
        load_mjmodel(str(path))
    assert expected in str(err.value), str(err.value)


def test_run_file_holds_the_activations(tmp_path):
    """A run of a model with activation dynamics from its keyframe (``sim.start_state``,
    ``sim.standard_log``) writes ``act`` (T, na), which follows MuJoCo C's activations at
    ctrl 0 (the filter decays), and reads back through the viewer's loader."""
    from jaxsim import runfile
    from jaxsim.viewer.rollout import load_run

    xml = SERVO_CHECK.replace("</actuator>", '</actuator><keyframe><key act="0.7"/></keyframe>')
    path = tmp_path / "filtered.xml"
    path.write_text(xml)
    loaded = load_mjmodel(str(path))
    mjm = loaded.mjmodel
    model = from_mjmodel(mjm, loaded.source)
    st = sim.start_state(loaded, model, Scene())
    _, _, health, logs = jax.jit(lambda s: rollout(model, Scene(), s, 10, dt=0.002,
                                                   log=sim.standard_log))(st)
    out = runfile.write_run(tmp_path / "run.npz", sim.run_arrays(
        loaded, jax.tree_util.tree_map(np.asarray, logs), health))
    run, _ = load_run(out)
    assert run["act"].shape == (len(run["time"]), mjm.na) == (10, 1)
    m = copy.deepcopy(mjm)
    m.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONSTRAINT)
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, 0)
    acts = []
    for _ in range(10):
        mujoco.mj_step(m, d)
        acts.append(d.act.copy())
    np.testing.assert_allclose(run["act"], acts, rtol=1e-12)
    assert run["act"][-1, 0] < 0.7 * 0.9
    with pytest.raises(runfile.RunFileError, match="'act' has shape"):
        runfile.validate(dict(run, act=run["act"][:3]))


SERVO_CHECK = """
<mujoco>
  <option timestep="0.002"/>
  <worldbody>
    <body name="a" pos="0 0 1">
      <joint name="h1" type="hinge" axis="0 1 0"/>
      <geom type="capsule" fromto="0 0 0 0 0 -0.3" size="0.04" mass="1"/>
      <body name="b" pos="0 0 -0.3">
        <joint name="h2" type="hinge" axis="1 0 0"/>
        <geom type="capsule" fromto="0 0 0 0 0 -0.3" size="0.03" mass="0.5"/>
      </body>
    </body>
  </worldbody>
  <actuator>
    <position name="p1" joint="h1" kp="40" kv="2" ctrlrange="-1 1"/>
    <general name="f2" joint="h2" gainprm="5" biastype="affine" biasprm="0 -5 -0.3"
             dyntype="filterexact" dynprm="0.04"/>
  </actuator>
</mujoco>
"""


def test_check_compares_actuation(capsys, tmp_path, monkeypatch):
    """``jaxsim check`` passes a servo model on actuation (its forces against MuJoCo C
    and MJX, the actuated trajectory against MuJoCo C), and fails with exit status 1 when
    our actuator gain is off by 1e-6."""
    import json

    path = tmp_path / "servo.xml"
    path.write_text(SERVO_CHECK)
    report = check.check_model(load_mjmodel(str(path)), n_states=3, trajectory_seconds=0.05,
                               use_mjx=False, use_pinocchio=False)
    assert report.passed
    for key in ("actuator_force", "qfrc_actuator", "actuated_trajectory", "trajectory"):
        assert report.errors[key] <= 1e-12, key

    real = check.from_mjmodel
    monkeypatch.setattr(check, "from_mjmodel", lambda mjm, source="<model>": (
        lambda m: m.replace(actuator_gain=m.actuator_gain * (1 + 1e-6)))(real(mjm, source)))
    code = main(["check", str(path), "--states", "3", "--json"])
    report = json.loads(capsys.readouterr().out)
    assert code == 1 and not report["pass"]
    assert report["mass_matrix"] < 1e-12
    for ref in ("mujoco", "mjx"):
        assert report["by_reference"][ref]["actuator_force"] > 1e-7, ref
