"""Walking humanoids unlike the built-in one: parts found from the model, a standing start,
the gait and gains sized to the robot (jaxsim.control.parts), on the two test humanoids of
tests/models (30 kg box-soled, no keyframe; 70 kg geared, sole sites, other joint order).

Independent references: the built-in model's hand-written part names (DEFAULT_PARTS) and
its contact sites; MuJoCo C's kinematics and dynamics for the standing poses; the
Froude number and the dimensionless gains of dynamic similarity for the scaling."""

import math

import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from jaxsim.cli import main
from jaxsim.contact import contact_points_from_mjmodel
from jaxsim.control import parts as P
from jaxsim.control import wbc
from jaxsim.control.plan import default_gait
from jaxsim.control.robot_scene import DEFAULT_PARTS, make_setup
from jaxsim.control.run import walk_gains, walk_gait
from jaxsim.errors import InputError
from jaxsim.load import keyframe_qpos, load_mjmodel, load_mjmodel_from_xml_string

from conftest import REPO

SMALL = str(REPO / "tests" / "models" / "biped_small_boxsoles.xml")
LARGE = str(REPO / "tests" / "models" / "biped_large_geared.xml")
SMALL_SERVOS = str(REPO / "tests" / "models" / "biped_small_position_servos.xml")


def _found(mjm):
    return P.find_parts(mjm, contact_points_from_mjmodel(mjm))


@pytest.fixture(scope="module")
def setups():
    """The walk set-ups (float64) of the two test humanoids (the small one's standing pose is
    computed: it has no keyframe)."""
    return {m: make_setup(load_mjmodel(m), dtype=jnp.float64) for m in (SMALL, LARGE)}


def test_found_parts_of_the_builtin_humanoid_are_its_named_parts():
    mjm = load_mjmodel("humanoid").mjmodel
    found = _found(mjm).parts
    for k in ("feet", "hands", "wave_joints", "wave_joint", "swing_arm_joints"):
        assert found[k] == DEFAULT_PARTS[k], k
    assert set(found["arm_joints"]) == set(DEFAULT_PARTS["arm_joints"])
    # the sole points are the contact_l_* / contact_r_* corner sites, in the foot frames
    for foot, prefix, pts in zip(DEFAULT_PARTS["feet"], DEFAULT_PARTS["sole_prefixes"],
                                 found["sole_points"]):
        sites = [s for s in range(mjm.nsite) if mujoco.mj_id2name(mjm, 6, s).startswith(prefix)]
        assert all(mujoco.mj_id2name(mjm, 1, mjm.site_bodyid[s]) == foot for s in sites)
        np.testing.assert_array_equal(pts, mjm.site_pos[sites])


@pytest.mark.parametrize("path, feet, hands, wave_joint, n_arm", [
    (SMALL, ("left_ankle_b", "right_ankle_b"), ("left_lower_arm", "right_lower_arm"),
     "right_arm_out", 6),
    (LARGE, ("sole_link_L", "sole_link_R"), ("palm_L", "palm_R"), "shoulderX_R", 11),
    (SMALL_SERVOS, ("left_ankle_b", "right_ankle_b"), ("left_lower_arm", "right_lower_arm"),
     "right_arm_out", 6)])
def test_parts_found_on_humanoids_with_other_names_and_layouts(path, feet, hands, wave_joint,
                                                                n_arm):
    mjm = load_mjmodel(path).mjmodel
    fp = _found(mjm)
    p = fp.parts
    assert p["feet"] == feet and p["hands"] == hands and p["wave_joint"] == wave_joint
    assert len(p["arm_joints"]) == n_arm and all(len(leg) == 6 for leg in fp.leg_joints)
    # the sole points: the 4 bottom corners, at the sole's lowest level in the foot frame
    assert p["sole_points"].shape == (2, 4, 3)
    assert np.ptp(p["sole_points"][..., 2]) == 0.0
    # shoulder pitch joints swing; their world axis is along y (checked in MuJoCo's frames)
    d = mujoco.MjData(mjm)
    d.qpos[:] = keyframe_qpos(mjm)
    mujoco.mj_kinematics(mjm, d)
    for n in p["swing_arm_joints"]:
        assert abs(d.xaxis[mujoco.mj_name2id(mjm, 3, n)][1]) > 0.99
    assert abs(d.xaxis[mujoco.mj_name2id(mjm, 3, wave_joint)][0]) > 0.99
    assert set(fp.rules) >= {"torso", "feet", "soles", "legs", "hands", "arm_joints", "wave"}


def _edited(path, edit) -> str:
    spec = mujoco.MjSpec.from_file(path)
    edit(spec)
    return spec.to_xml()


def _drop_actuator(name):
    def edit(spec):
        spec.delete(spec.actuator(name))
    return edit


def _weld_joint(name):
    def edit(spec):
        spec.delete(spec.joint(name))
        for a in list(spec.actuators):
            if a.target == name:
                spec.delete(a)
    return edit


def _no_free_base(spec):
    spec.delete(spec.joint("floating"))


def _one_leg(spec):
    spec.delete(spec.body("right_hip_a"))
    for a in list(spec.actuators):
        if a.target.startswith("right_") and ("hip" in a.target or "knee" in a.target
                                              or "ankle" in a.target):
            spec.delete(a)


@pytest.mark.parametrize("edit, needle", [
    (_no_free_base, "no floating base"),
    (_one_leg, "no two feet"),
    (_weld_joint("left_hip_twist"), "fewer than 6"),
    (_drop_actuator("m_right_knee_flex"), "'right_knee_flex' (to foot 'right_ankle_b') has no "
                                          "actuator")])
def test_a_model_that_cannot_walk_is_refused_with_the_reason(edit, needle):
    mjm = load_mjmodel_from_xml_string(_edited(SMALL, edit)).mjmodel
    with pytest.raises(InputError, match="cannot walk: ") as e:
        _found(mjm)
    assert needle in str(e.value)


def test_cli_refuses_a_model_that_cannot_walk_exit_2(capsys, tmp_path):
    f = tmp_path / "no_actuator.xml"
    f.write_text(_edited(SMALL, _drop_actuator("m_left_hip_flex")))
    out = tmp_path / "walk"
    assert main(["walk", "--model", str(f), "--steps", "2", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "'left_hip_flex'" in err[0] and "no actuator" in err[0]
    assert not out.exists()


def test_show_parts_prints_each_part_with_its_rule(capsys):
    assert main(["walk", "--model", LARGE, "--show-parts"]) == 0
    out = capsys.readouterr().out
    assert "found" in out.splitlines()[0]
    for needle in ("sole_link_L / sole_link_R: the lowest contact geometry",
                   "palm_L / palm_R: the leaf bodies", "[hipZ_L, hipY_L, hipX_L, kneeY_L",
                   "start             the first keyframe", "70.2 kg"):
        assert needle in out, needle


def test_parts_file_names_the_parts_and_is_validated(tmp_path, setups):
    mjm = load_mjmodel(LARGE).mjmodel
    good = tmp_path / "parts.toml"
    good.write_text('hands = ["radius_L", "radius_R"]\nswing_arm_joints = ["shoulderY_L", '
                    '"shoulderY_R"]\n')
    parts = P.read_parts_file(good, mjm)
    assert parts == {"hands": ("radius_L", "radius_R"),
                     "swing_arm_joints": ("shoulderY_L", "shoulderY_R")}
    s = make_setup(load_mjmodel(LARGE), parts=parts, dtype=jnp.float64)
    tid = lambda n: s.model.topo.body_id(n)
    assert s.rmap.hand_bodies == (tid("radius_L"), tid("radius_R"))
    # the found feet and soles are kept
    np.testing.assert_array_equal(np.asarray(s.rmap.sole_points),
                                  np.asarray(setups[LARGE].rmap.sole_points))
    for text, needle in (('foot = ["a", "b"]', "unknown key(s) 'foot'"),
                         ('feet = ["sole_link_L", "toe"]', "no body 'toe'"),
                         ('arm_joints = ["elbowY_L", "elbow"]', "no joint 'elbow'"),
                         ('feet = "sole_link_L"', "two names"),
                         ('feet = [', "parts file")):
        bad = tmp_path / "bad.toml"
        bad.write_text(text)
        with pytest.raises(InputError, match=None) as e:
            P.read_parts_file(bad, mjm)
        assert needle in str(e.value), (text, str(e.value))


def test_builtin_gait_and_gains_are_reproduced_exactly_at_scale_one():
    mjm = load_mjmodel("humanoid").mjmodel
    dims = P.robot_dimensions(mjm, _found(mjm))
    assert P.scaled_gait(dims, 6) == default_gait(6)
    g0 = wbc.default_gains()
    g1 = P.scaled_gains(g0, dims)
    for k in wbc.GAIN_NAMES:
        np.testing.assert_array_equal(np.asarray(getattr(g1, k)), np.asarray(getattr(g0, k)), k)


def test_sized_gait_and_gains_keep_the_dimensionless_numbers(setups):
    """Dynamic similarity: Froude number v²/(g l) of the walk, step length over leg length,
    stiffness × l/g and damping × √(l/g), force regularisation × (m g)² stay the built-in
    robot's; a parameter file's value still wins."""
    ref, g = P.builtin_dimensions(), 9.81
    g0, gains0 = default_gait(4), wbc.default_gains(jnp.float64)
    froude = lambda gait, L: (gait.step_length / (gait.ss_duration + gait.ds_duration)) ** 2 / (
        g * L)
    for m in (SMALL, LARGE):
        d = setups[m].dims
        gait = walk_gait(4, None, d)
        assert d.leg_length != pytest.approx(ref.leg_length, abs=0.1)
        assert froude(gait, d.leg_length) == pytest.approx(froude(g0, ref.leg_length), rel=1e-12)
        assert gait.step_length / d.leg_length == pytest.approx(g0.step_length / ref.leg_length)
        gains = walk_gains(None, jnp.float64, d)
        for k in P.GAIN_SCALING["stiffness"]:
            np.testing.assert_allclose(np.asarray(getattr(gains, k)) * d.leg_length,
                                       np.asarray(getattr(gains0, k)) * ref.leg_length)
        for k in P.GAIN_SCALING["damping"]:
            np.testing.assert_allclose(np.asarray(getattr(gains, k)) * math.sqrt(d.leg_length),
                                       np.asarray(getattr(gains0, k)) * math.sqrt(ref.leg_length))
        assert float(gains.r_force) * d.mass ** 2 == pytest.approx(
            float(gains0.r_force) * ref.mass ** 2)
        wins = walk_gains({"controller": {"com_kd": [1.0, 2.0, 3.0], "step_length": 0.1}},
                          jnp.float64, d)
        np.testing.assert_array_equal(np.asarray(wins.com_kd), [1.0, 2.0, 3.0])
        assert float(walk_gait(4, {"controller": {"step_length": 0.1}}, d).step_length) == 0.1


def _mujoco_stands(mjm, qpos, feet, sole_points, seconds=1.0):
    """In MuJoCo C: the soles' lowest corners at the floor (m) and the CoM margin in their hull
    at ``qpos``, then ``seconds`` of joint PD holding ``qpos`` (stiff, critically damped):
    returns ``(sole heights (2, C), CoM margin m, base height change m, base tilt rad)``."""
    d = mujoco.MjData(mjm)
    d.qpos[:] = qpos
    mujoco.mj_forward(mjm, d)
    bid = [mujoco.mj_name2id(mjm, 1, f) for f in feet]
    pts = np.stack([d.xpos[b][:, None] + d.xmat[b].reshape(3, 3) @ np.asarray(sole_points[i]).T
                    for i, b in enumerate(bid)]).transpose(0, 2, 1)
    margin = P.support_margin(d.subtree_com[1, :2], pts.reshape(-1, 3)[:, :2])
    z0 = d.qpos[2]
    qa = mjm.jnt_qposadr[mjm.actuator_trnid[:, 0]]
    va = mjm.jnt_dofadr[mjm.actuator_trnid[:, 0]]
    gear = mjm.actuator_gear[:, 0]
    for _ in range(int(seconds / mjm.opt.timestep)):
        tau = 3000.0 * (qpos[qa] - d.qpos[qa]) - 60.0 * d.qvel[va]
        d.ctrl[:] = tau / gear
        mujoco.mj_step(mjm, d)
    tilt = 2 * math.acos(min(1.0, abs(d.qpos[3])))
    return pts[..., 2], margin, d.qpos[2] - z0, tilt


@pytest.mark.parametrize("path", [SMALL, LARGE])
def test_start_pose_stands_in_mujoco(setups, path):
    s = setups[path]
    mjm = s.loaded.mjmodel
    p = s.parts
    qpos = np.asarray(s.state0.qpos, np.float64).copy()
    sink = qpos[2]
    qpos[2] = keyframe_qpos(mjm)[2] if mjm.nkey else qpos[2]
    heights, margin, dz, tilt = _mujoco_stands(mjm, qpos, p["feet"], p["sole_points"])
    if mjm.nkey:  # the keyframe is taken as it is (then sunk into the soft contact)
        assert "first keyframe" in s.start_rule and sink < qpos[2]
        np.testing.assert_allclose(heights, 0.0, atol=1e-9)
    else:
        assert s.start_rule.startswith("computed")
        # our start is sunk m g / (n K) into the soft contact: the soles sit that far below
        np.testing.assert_allclose(heights, heights.mean(), atol=1e-4)
        assert -0.01 < heights.mean() < 0.0
        # at the walking CoM height, the CoM over the soles' midpoint
        com_h = float(walk_gait(1, None, s.dims).com_height)
        d = mujoco.MjData(mjm)
        d.qpos[:] = qpos
        mujoco.mj_forward(mjm, d)
        assert d.subtree_com[1, 2] - heights.mean() == pytest.approx(com_h, abs=1e-4)
    assert margin > P.STAND_MARGIN
    assert abs(dz) < 0.02 and tilt < 0.05


def test_walk_two_steps_on_the_small_test_humanoid():
    """The 30 kg box-soled robot, from its computed standing pose, with the sized gait and
    gains (the 10-step walks of both test robots, flat and uneven, are
    experiments/walk_other_humanoids.py's: 2 steps are too few to reach the blocks)."""
    from jaxsim.control.run import run_walk

    _, s = run_walk(load_mjmodel(SMALL), terrain="flat", steps=2, progress=False)
    assert not s["fell"] and not s["diverged"], s
    assert s["steps_completed"] == s["steps_requested"] == 2
    assert s["zmp_in_support_fraction"] >= 0.95
    step = float(walk_gait(2, None, make_setup(load_mjmodel(SMALL)).dims).step_length)
    assert s["distance"] == pytest.approx(2 * step, rel=0.1)


def test_push_is_sized_like_the_gait(setups):
    """The built-in robot's push comes back unchanged; another robot's lengths scale with its
    leg, its times with √(leg), its push force and box mass with its mass."""
    from jaxsim.control.push import PUSH_LENGTHS, PushParams, sized_push

    pp, ref = PushParams(), P.builtin_dimensions()
    assert sized_push(pp, ref) == pp
    d = setups[LARGE].dims
    big = sized_push(pp, d)
    s = d.leg_length / ref.leg_length
    for n in PUSH_LENGTHS:
        assert getattr(big, n) == pytest.approx(getattr(pp, n) * s)
    assert big.t_push == pytest.approx(pp.t_push * math.sqrt(s))
    assert big.push_force / d.mass == pytest.approx(pp.push_force / ref.mass)
    assert big.box_mass / d.mass == pytest.approx(pp.box_mass / ref.mass)


def test_a_servo_driven_biped_gets_the_motor_biped_s_parts_size_and_start():
    """The 30 kg biped with position servos instead of motors: the same parts, size and
    start pose as with its motors, and the controller's map commands servos."""
    motors, servos = (make_setup(load_mjmodel(m), dtype=jnp.float64) for m in (SMALL, SMALL_SERVOS))
    assert servos.rmap.servo and not motors.rmap.servo
    assert servos.parts["feet"] == motors.parts["feet"]
    np.testing.assert_array_equal(servos.rmap.sole_points, motors.rmap.sole_points)
    assert servos.dims == motors.dims
    np.testing.assert_allclose(servos.state0.qpos, motors.state0.qpos, rtol=0, atol=1e-12)
