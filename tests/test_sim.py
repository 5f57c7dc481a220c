"""Simulation-level laws: pendulum period, standing robot's sole forces through the sensor
pipeline (control rate, delay), and the stable-step bound."""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from jaxsim import contact, divergence, sensors, sim, terrain
from jaxsim.integrate import Scene, healthy, initial_state, rollout
from jaxsim.model import from_mjmodel

PENDULUM = """
<mujoco><option gravity="0 0 -9.81"/>
  <worldbody><body name="bob" pos="0 0 1">
    <joint name="pivot" type="hinge" axis="0 1 0"/>
    <geom type="sphere" pos="0 0 -0.5" size="0.05" mass="2"/>
  </body></worldbody>
</mujoco>
"""


def test_pendulum_small_amplitude_period():
    """Physical pendulum: T = 2π √(I_pivot / (m g l)) at 0.01 rad amplitude (RK4, 1 ms)."""
    mjm = mujoco.MjModel.from_xml_string(PENDULUM)
    model = from_mjmodel(mjm)
    m, l, r = 2.0, 0.5, 0.05
    period = 2 * np.pi * np.sqrt((m * l ** 2 + 0.4 * m * r ** 2) / (m * 9.81 * l))
    scene = Scene()
    st = initial_state(model, scene, np.array([0.01]))
    logs = jax.jit(lambda s: rollout(model, scene, s, 4000, dt=1e-3, integrator="rk4"))(st)[3]
    q, t = np.asarray(logs.qpos[:, 0]), np.asarray(logs.time)
    up = np.flatnonzero((q[:-1] < 0) & (q[1:] >= 0))  # upward zero crossings
    crossings = t[up] + (t[up + 1] - t[up]) * (-q[up] / (q[up + 1] - q[up]))
    measured = np.mean(np.diff(crossings))
    assert abs(measured - period) / period < 1e-4, (measured, period)


@pytest.fixture(scope="module")
def standing(loaded_models):
    """The built-in humanoid held at its keyframe by a joint PD running every 2 physics
    steps on encoder readings delayed by one control period."""
    loaded = loaded_models["builtin"]
    model = from_mjmodel(loaded.mjmodel).astype(jnp.float32)
    scene = sim.build_scene(loaded, model)
    feet = sensors.feet_from_points(scene.points, model=model)
    params = sensors.sensor_params_from_model(model, feet)
    q_ref = jnp.asarray(loaded.mjmodel.key_qpos[0][7:], jnp.float32)
    topo = model.topo
    dofs = np.array([topo.joint_dadr[j] for j in topo.actuator_joint]) - 6
    qidx = np.array([topo.joint_qadr[j] for j in topo.actuator_joint]) - 7

    def pd(gains, ref, sensed, cs):
        kp, kd = gains
        tau = kp * (q_ref[qidx] - sensed.joint_pos[qidx]) - kd * sensed.joint_vel[dofs]
        return tau, cs

    readout = sim.sensor_readout(params)
    st = sim.start_state(loaded, model, scene)
    run = jax.jit(lambda s: rollout(
        model, scene, s, 750, dt=1e-3, control_every=2, save_every=50, controller=pd,
        controller_params=(jnp.float32(1500.0), jnp.float32(10.0)), sensors=readout,
        sensor_delay=1, log=lambda m, sc, x, info: readout(m, sc, x, info, None)))
    return model, scene, run(st)


def test_standing_sole_forces_equal_weight(standing):
    """After 1.5 s held still, the two sole F/T sensors carry the robot's weight."""
    model, _, (state, _, health, logs) = standing
    weight = float(model.body_mass.sum() * 9.81)
    assert not bool(health.diverged)
    assert abs(float(state.qpos[2]) - 0.807) < 0.01  # the base stays up
    total = np.asarray(jnp.sum(logs.foot_force[:, :, 2], axis=1))
    assert np.all(np.abs(total[-3:] - weight) / weight < 0.01), (total[-3:], weight)


BOX = """
<mujoco><worldbody><geom type="plane" size="5 5 0.1"/>
  <body name="box" pos="0 0 0.1"><freejoint/>
    <geom type="box" size="0.1 0.1 0.1" mass="1"/></body>
</worldbody></mujoco>
"""


def test_stable_timestep_bound_separates_settling_from_chatter():
    """A box resting on its 4 bottom corners (all in contact, as the bound assumes) settles
    at dt below the bound and does not settle above it."""
    mjm = mujoco.MjModel.from_xml_string(BOX)
    model = from_mjmodel(mjm)
    points = contact.contact_points_from_mjmodel(mjm, model)
    points = points.subset(np.flatnonzero(np.asarray(points.pos)[:, 2] < 0))  # the 4 resting
    scene = Scene(points=points, contact=contact.contact_params(stiffness=1e5, damping=20.0),
                  terrain=terrain.terrain_from_mjmodel(mjm))
    qpos = np.array([0, 0, 0.1 - 9.81 / 4e5, 1, 0, 0, 0])
    bound = sim.stable_timestep(model, scene, qpos)

    def final_speed(dt):
        st = initial_state(model, scene, qpos, np.array([0, 0, -0.05, 0.1, 0.05, 0]))
        out = rollout(model, scene, st, int(0.5 / dt), dt=dt)
        return float(np.abs(np.asarray(out[0].qvel)).max()), bool(out[2].diverged)

    below, _ = final_speed(0.9 * bound)
    above, diverged = final_speed(1.15 * bound)
    assert below < 1e-3, below
    assert diverged or above > 100 * max(below, 1e-6), (above, below)


def test_simulate_reuses_its_compiled_chunk_and_matches_rollout():
    """Two runs of the same shapes compile once; the chunked run (3 chunks of 40 steps)
    equals one rollout of 120 steps."""
    mjm = mujoco.MjModel.from_xml_string(PENDULUM)
    model = from_mjmodel(mjm)
    scene = Scene()
    st = initial_state(model, scene, np.array([0.3]))
    logs, health, _, _ = sim.simulate(model, scene, st, 0.12, 1e-3, chunk_steps=40,
                                          progress=False)
    size = sim._run_chunk._cache_size()
    st2 = initial_state(model, scene, np.array([-0.2]))
    sim.simulate(model, scene, st2, 0.12, 1e-3, chunk_steps=40, progress=False)
    assert sim._run_chunk._cache_size() == size
    ref = jax.jit(lambda s: rollout(model, scene, s, 120, dt=1e-3, log=sim.standard_log))(st)
    np.testing.assert_allclose(logs["qpos"], np.asarray(ref[3]["qpos"]), rtol=1e-12,
                               atol=1e-15)
    assert not bool(health.diverged)


def test_a_passive_blow_up_is_flagged_while_still_finite():
    """The resting box of the stable-step test at twice the semi-implicit Euler bound
    bounces higher and higher (every number finite): its energy rises above the start,
    which a passive system cannot do, and the run is marked diverged with the reason and a
    warning; below the bound the same run is healthy. A controller (not passive) is never
    judged by energy; a velocity past :data:`jaxsim.divergence.VELOCITY_BOUND` is."""
    mjm = mujoco.MjModel.from_xml_string(BOX)
    model = from_mjmodel(mjm)
    points = contact.contact_points_from_mjmodel(mjm, model)
    points = points.subset(np.flatnonzero(np.asarray(points.pos)[:, 2] < 0))
    scene = Scene(points=points, contact=contact.contact_params(stiffness=1e5, damping=20.0),
                  terrain=terrain.terrain_from_mjmodel(mjm))
    qpos = np.array([0, 0, 0.1 - 9.81 / 4e5, 1, 0, 0, 0])
    bound = sim.stable_timestep(model, scene, qpos)
    st = initial_state(model, scene, qpos, np.array([0, 0, -0.05, 0.1, 0.05, 0]))
    logs, health, _, _ = sim.simulate(model, scene, st, 0.3, 0.9 * bound, progress=False)
    assert str(logs["diverged_reason"]) == "" and not bool(health.diverged)
    with pytest.warns(UserWarning, match="1 of 1 rollout.*energy_growth"):
        logs, health, _, _ = sim.simulate(model, scene, st, 0.3, 2.0 * bound, progress=False)
    assert str(logs["diverged_reason"]) == "energy_growth" and bool(health.diverged)
    assert np.all(np.isfinite(logs["qpos"])) and np.all(np.isfinite(logs["qvel"]))
    k = int(health.first_bad_step)
    assert 0 < k <= len(logs["time"])
    assert logs["energy"][k - 1] - logs["energy"][0] > divergence.ENERGY_GROWTH[0] * 9.81 * float(
        np.sum(mjm.body_mass))
    for key in ("time", "qpos", "qvel", "energy", "contact_force"):  # stopped at the flag
        assert np.all(logs[key][k:] == logs[key][k - 1]), key
    assert k < len(logs["time"]) and logs["time"][-1] == logs["time"][k - 1]
    same = {key: logs[key] for key in ("qpos", "qvel", "energy")}
    active, _ = divergence.blowup_check(model, same, healthy(), 1, passive=False)
    assert not bool(active.diverged)
    fast = dict(same, qvel=np.where(np.arange(len(logs["time"]))[:, None] == 3,
                                    2 * divergence.VELOCITY_BOUND, 0.0)
                * np.ones_like(same["qvel"]))
    fast["energy"] = np.zeros_like(same["energy"])
    h, why = divergence.blowup_check(model, fast, healthy(), 1, passive=True)
    assert str(why) == "velocity_bound" and int(h.first_bad_step) == 4


def test_batched_logs_stop_where_each_rollout_was_flagged():
    """Three rollouts saved every 2 steps: one healthy, one flagged after the run at
    physics step 6 (saved sample 2), one non-finite (frozen by the loop, left alone)."""
    from jaxsim.types import Health

    T = 6
    base = np.arange(3 * T, dtype=float).reshape(3, T)
    logs = {"time": base.copy(), "qpos": np.stack([base, -base], -1), "model_like": np.ones(3)}
    health = Health(np.array([False, True, True]), np.array([-1, 6, 3], np.int32))
    out = divergence.freeze_after_divergence(
        logs, health, np.array(["", "energy_growth", "nonfinite"]), 2, batched=True)
    np.testing.assert_array_equal(out["time"][0], base[0])
    np.testing.assert_array_equal(out["time"][1], [6, 7, 8, 8, 8, 8])
    np.testing.assert_array_equal(out["qpos"][1, :, 1], -np.array([6, 7, 8, 8, 8, 8]))
    np.testing.assert_array_equal(out["time"][2], base[2])
    np.testing.assert_array_equal(out["model_like"], logs["model_like"])


ARM_OUTSIDE_ITS_RANGE = """
<mujoco><compiler angle="radian"/><option gravity="0 0 0"/>
  <worldbody><body name="arm">
    <joint name="elbow" type="hinge" axis="0 1 0" range="-0.5 0.5"/>
    <geom type="capsule" fromto="0 0 0 0.3 0 0" size="0.02" mass="0.2"/>
  </body></worldbody>
  <keyframe><key qpos="0.8"/></keyframe>
</mujoco>
"""


def test_a_start_outside_the_joint_range_is_named_and_clamped_on_request():
    from jaxsim.load import load_mjmodel_from_xml_string

    loaded = load_mjmodel_from_xml_string(ARM_OUTSIDE_ITS_RANGE)
    model = from_mjmodel(loaded.mjmodel)
    scene = sim.build_scene(loaded, model)
    assert sim.joints_out_of_range(model, [0.8]) == [("elbow", 0.8, -0.5, 0.5)]
    with pytest.warns(UserWarning, match=r"1 joint\(s\) outside their range \('elbow' at 0.8"):
        st = sim.start_state(loaded, model, scene)
    assert float(st.qpos[0]) == 0.8
    with pytest.warns(UserWarning, match="clamped onto the range"):
        st = sim.start_state(loaded, model, scene, clamp_to_range=True)
    assert float(st.qpos[0]) == 0.5 and sim.joints_out_of_range(model, st.qpos) == []


def test_stable_timestep_includes_the_joint_limit_spring():
    """An arm pressed 0.3 rad into its limit spring (k = 100 N m/rad, no damping): the
    bound of the step is the spring's, 2 √(I / k) for semi-implicit Euler. At half the
    bound the arm bounces between its limits at a constant speed; above it the run blows
    up and is flagged. (At 0.9 of the bound the one-sided spring gains energy at every
    bounce, and the run is flagged too: the bound is the linear spring's.)"""
    from jaxsim.load import load_mjmodel_from_xml_string

    loaded = load_mjmodel_from_xml_string(ARM_OUTSIDE_ITS_RANGE)
    model = from_mjmodel(loaded.mjmodel)
    scene = sim.build_scene(loaded, model, actuator_overrides={"limit_stiffness": 100.0,
                                                               "limit_damping": 0.0})
    bound = sim.stable_timestep(model, scene, np.array([0.8]))
    d = mujoco.MjData(loaded.mjmodel)
    mujoco.mj_forward(loaded.mjmodel, d)
    inertia = np.zeros(1)
    mujoco.mj_mulM(loaded.mjmodel, d, inertia, np.ones(1))  # M e_1: MuJoCo's joint inertia
    np.testing.assert_allclose(bound, 2 * np.sqrt(inertia[0] / 100.0), rtol=1e-9)
    assert sim.stable_timestep(model, scene, np.array([0.8]), "implicit") == np.inf
    st = initial_state(model, scene, np.array([0.8]))
    below, h_below, _, _ = sim.simulate(model, scene, st, 2.0, 0.5 * bound, progress=False)
    assert not bool(h_below.diverged)
    assert np.max(np.abs(below["qpos"][:, 0])) < 0.81
    speed = np.abs(below["qvel"][:, 0])
    assert np.max(speed) < 1.1 * np.sqrt(100.0 / inertia[0]) * 0.3
    with pytest.warns(UserWarning, match="diverged"):
        _, h_near, _, _ = sim.simulate(model, scene, st, 2.0, 0.9 * bound, progress=False)
    assert bool(h_near.diverged)
    with pytest.warns(UserWarning, match="diverged"):
        _, h_above, _, _ = sim.simulate(model, scene, st, 2.0, 1.1 * bound, progress=False)
    assert bool(h_above.diverged)


def test_a_start_in_the_ground_is_named():
    """The box's bottom corners 2 cm into the floor (the pose kept): four points named with
    their depth; resting on the floor: none."""
    from jaxsim.load import load_mjmodel_from_xml_string

    loaded = load_mjmodel_from_xml_string(BOX.replace('pos="0 0 0.1"', 'pos="0 0 0.08"'))
    model = from_mjmodel(loaded.mjmodel)
    scene = sim.build_scene(loaded, model)
    st = sim.start_state(loaded, model, scene, keep_pose=True)
    deep = sim.penetrating_points(model, scene, st)
    assert len(deep) == 4 and np.allclose([d for _, d in deep], 0.02, atol=1e-9)
    with pytest.warns(UserWarning, match=r"4 contact point\(s\) in the ground \(\S+ 20.0 mm"):
        sim.warn_if_penetrating("box", model, scene, st)
    on_floor = st.replace(qpos=st.qpos.at[2].set(0.1))
    assert sim.penetrating_points(model, scene, on_floor) == []


TILTED_BOX_IN_SLOPE = """
<mujoco><worldbody>
  <geom type="plane" size="5 5 0.1" euler="0 20 0"/>
  <body name="box" pos="-0.3 0 0.02" euler="10 5 0"><freejoint/>
    <geom type="box" size="0.1 0.08 0.05" mass="1"/>
    <body name="lid" pos="0 0 0.05"><joint type="hinge" axis="1 0 0"/>
      <geom type="sphere" size="0.03" mass="0.1"/></body></body>
</worldbody></mujoco>
"""


def test_a_start_in_the_ground_is_lifted_onto_it(tmp_path):
    """A tilted box (and the sphere on its hinge) started deep in a 20° slope: the floating
    base is lifted, by one warning's stated amount, until its deepest point touches the
    slope (depth 0 to 1e-9 m; by 8 moves at most, each exact for a plane point); keep_pose
    keeps the start; a fixed base is never moved."""
    from jaxsim.load import load_mjmodel_from_xml_string

    loaded = load_mjmodel_from_xml_string(TILTED_BOX_IN_SLOPE)
    model = from_mjmodel(loaded.mjmodel)
    scene = sim.build_scene(loaded, model)
    kept = sim.start_state(loaded, model, scene, keep_pose=True)
    before = sim.contact_depths(model, scene, kept.qpos)
    assert before.max() > 0.05
    with pytest.warns(UserWarning, match=r"up to (\S+) mm in the ground: the floating base is "
                      r"lifted by (\S+) mm") as record:
        st = sim.start_state(loaded, model, scene)
    after = sim.contact_depths(model, scene, st.qpos)
    assert abs(after.max()) <= 1e-9
    lift = float(st.qpos[2] - kept.qpos[2])
    np.testing.assert_allclose(np.asarray(st.qpos)[[0, 1]], np.asarray(kept.qpos)[[0, 1]])
    np.testing.assert_allclose(np.asarray(st.qpos)[3:], np.asarray(kept.qpos)[3:])
    # a point of depth d on a plane of normal n rises out by d / n_z: exact
    deepest = int(np.argmax(before))
    assert lift == pytest.approx(before[deepest] / np.cos(np.radians(20)), rel=1e-9)
    said = [w for w in record if "lifted by" in str(w.message)][0]
    assert f"lifted by {1e3 * lift:.1f} mm" in str(said.message)
    assert f"up to {1e3 * before.max():.1f} mm" in str(said.message)
    assert sim.lift_out_of_ground(model, scene, st)[1] == 0.0  # on the ground: no lift
    from jaxsim.load import load_mjmodel

    path = tmp_path / "box.xml"
    path.write_text(TILTED_BOX_IN_SLOPE)
    fixed = load_mjmodel(str(path), fixed_base=True)
    fmodel = from_mjmodel(fixed.mjmodel)
    fscene = sim.build_scene(fixed, fmodel)
    fst = sim.start_state(fixed, fmodel, fscene)
    assert sim.lift_out_of_ground(fmodel, fscene, fst)[1] == 0.0


SINKING_BALL = """
<mujoco><worldbody><geom type="plane" size="5 5 0.1"/>
  <body name="ball" pos="0 0 0.1"><freejoint/>
    <geom type="sphere" size="0.1" mass="2"/></body>
</worldbody></mujoco>
"""


def test_sinking_is_a_failure():
    """A 2 kg ball on one contact point: with K = 1e5 N/m it rests m g / K = 0.2 mm deep
    (healthy); with K = 200 N/m its rest is m g / K = 9.8 cm deep, past
    :data:`jaxsim.divergence.SINK_DEPTH`: the run is marked diverged with reason ``sank`` at the
    first saved state past the bound (checked against the logged depth), with a warning.
    Both runs share one compiled chunk (K is an array leaf)."""
    from jaxsim.load import load_mjmodel_from_xml_string

    loaded = load_mjmodel_from_xml_string(SINKING_BALL)
    model = from_mjmodel(loaded.mjmodel)
    firm = sim.build_scene(loaded, model, {"stiffness": 1e5, "damping": 500.0})
    soft = sim.build_scene(loaded, model, {"stiffness": 200.0, "damping": 20.0})
    st = sim.start_state(loaded, model, firm)
    logs, health, _, _ = sim.simulate(model, firm, st, 1.0, 1e-3, integrator="implicit",
                                      save_every=10, progress=False)
    assert str(logs["diverged_reason"]) == "" and not bool(health.diverged)
    assert logs["max_penetration"][-1] == pytest.approx(2 * 9.81 / 1e5, rel=1e-3)
    with pytest.warns(UserWarning, match=r"1 of 1 rollout\(s\) diverged \(1 sank"):
        logs, health, _, _ = sim.simulate(model, soft, st, 1.0, 1e-3, integrator="implicit",
                                          progress=False)
    assert str(logs["diverged_reason"]) == "sank" and bool(health.diverged)
    depth = logs["max_penetration"]
    k = int(np.argmax(depth > divergence.SINK_DEPTH))
    assert depth[k] > divergence.SINK_DEPTH and np.all(depth[:k] <= divergence.SINK_DEPTH)
    assert int(health.first_bad_step) == k + 1
    # the depth logged with a step is the ball's at the step's start: its radius minus its
    # centre height at the saved state before
    z = logs["qpos"][:, 2]
    np.testing.assert_allclose(depth[1:k + 1], np.maximum(0.1 - z[:k], 0.0), atol=1e-12)
    # and the run stops there: every later saved sample repeats the flagged one
    assert np.all(depth[k:] == depth[k]) and np.all(logs["qpos"][k:] == logs["qpos"][k])
