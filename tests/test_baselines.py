"""Baseline dynamics (MuJoCo C, MJX, Pinocchio) agree with each other; layout converters are exact."""

import textwrap

import mujoco
import numpy as np
import pinocchio as pin
import pytest
from conftest import icub_urdf

from jaxsim import baselines
from jaxsim.check import random_states
from jaxsim.load import load_mjmodel, load_mjmodel_from_xml_string

KEYS = {"mass_matrix", "bias_forces", "gravity_forces", "com", "fk_pos", "fk_quat", "jacobian"}
TOL = 1e-9
N_STATES = 20


def worst_errors(mjm, others, n_states=N_STATES, seed=1):
    """Largest relative error per (baseline, quantity) against MuJoCo C over random states."""
    worst = {}
    for qpos, qvel in zip(*random_states(mjm, n_states, seed)):
        ours = baselines.mujoco_baseline(mjm, qpos, qvel)
        assert set(ours) == KEYS
        for name, fn in others.items():
            theirs = fn(mjm, qpos, qvel)
            assert set(theirs) == KEYS
            for key, err in baselines.compare(theirs, ours).items():
                worst[name, key] = max(worst.get((name, key), 0.0), err)
    return worst


def assert_agree(worst, label):
    bad = {f"{ref}/{key}": f"{err:.1e}" for (ref, key), err in worst.items() if err > TOL}
    assert not bad, f"{label}: {bad}"


@pytest.mark.parametrize("name", ["mjx_humanoid", "icub", "builtin"])
def test_mujoco_mjx_pinocchio_agree(loaded_models, name):
    loaded = loaded_models[name]
    refs = {"mjx": baselines.mjx_baseline, "pinocchio": baselines.pinocchio_baseline}
    if loaded.kind == "urdf":
        refs["pinocchio_urdf"] = lambda m, q, v: baselines.pinocchio_baseline(
            m, q, v, urdf=loaded.source)
    worst = worst_errors(loaded.mjmodel, refs)
    assert len(worst) == len(refs) * len(KEYS)
    assert_agree(worst, name)


def test_icub_fixed_base_agrees_with_pinocchio_urdf():
    mjm = load_mjmodel(icub_urdf(), fixed_base=True).mjmodel
    urdf = lambda m, q, v: baselines.pinocchio_baseline(m, q, v, urdf=icub_urdf())
    assert_agree(worst_errors(mjm, {"pinocchio_urdf": urdf}, n_states=5), "icub fixed base")


# Two free bodies, a hinge on a world child, several joints in one body (hinge with ref, unnamed
# slide with ref, ball), static bodies (one welded to the world with mass), armature, tilted
# gravity that the model disables (the baselines must still use it).
SCENE = """
<mujoco model="scene">
  <option gravity="0.3 -0.2 -9.7"><flag gravity="disable"/></option>
  <worldbody>
    <body name="table" pos="1 0 .3" euler="0 0 30"><geom type="box" size=".3 .3 .05" mass="12"/></body>
    <body name="robot" pos="0 0 1">
      <freejoint name="base"/>
      <geom type="box" size=".1 .15 .2" mass="5" pos=".01 .02 0"/>
      <body name="arm" pos="0 .2 0" euler="20 10 0">
        <joint name="sh_x" axis="1 0 0" pos="0 0 .05" ref=".3" range="-1 1" armature=".02"/>
        <joint name="sh_y" axis="0 1 1" pos=".01 0 .05"/>
        <joint type="slide" axis="0 0 1" ref=".1" armature=".1"/>
        <geom type="capsule" fromto="0 0 0 .02 0 -.3" size=".03" mass="1"/>
        <body name="hand" pos="0 0 -.35">
          <joint name="wrist" type="ball" pos="0 0 .02" armature=".01"/>
          <geom type="box" size=".04 .02 .05" mass=".5" pos=".02 0 -.03" euler="0 30 0"/>
        </body>
      </body>
      <body name="head" pos="0 0 .3"><geom type="sphere" size=".08" mass="2" pos="0 .01 .02"/></body>
    </body>
    <body name="box" pos="2 0 .5"><freejoint/><geom type="box" size=".1 .2 .3" mass="3"/></body>
    <body name="pendulum" pos="0 2 1">
      <joint name="pivot" axis="0 1 0" pos=".05 0 0"/>
      <geom type="capsule" fromto="0 0 0 .3 0 0" size=".02" mass=".7"/>
    </body>
  </worldbody>
</mujoco>
"""


@pytest.fixture(scope="module")
def scene():
    return load_mjmodel_from_xml_string(SCENE).mjmodel


def test_scene_baselines_agree(scene):
    flags = scene.opt.disableflags
    worst = worst_errors(scene, {"mjx": baselines.mjx_baseline,
                                 "pinocchio": baselines.pinocchio_baseline})
    assert_agree(worst, "scene")
    assert scene.opt.disableflags == flags  # the model is not modified
    ref = baselines.mujoco_baseline(scene, scene.qpos0, np.zeros(scene.nv))
    base_force = ref["gravity_forces"][:3]  # generalized force of the robot's world translation
    moving_mass = scene.body_subtreemass[scene.body("robot").id]
    np.testing.assert_allclose(base_force, -moving_mass * scene.opt.gravity, rtol=1e-12)


def test_continuous_urdf_joint_maps_to_unbounded_pinocchio_joint(tmp_path):
    link = """<link name="{0}"><inertial><origin xyz=".02 .01 .1" rpy=".1 .2 .3"/><mass value="{1}"/>
      <inertia ixx=".01" ixy=".001" ixz="0" iyy=".02" iyz="0" izz=".03"/></inertial></link>"""
    path = tmp_path / "wheel.urdf"
    path.write_text(textwrap.dedent(f"""
      <robot name="wheeled">
        {link.format("base", 3.0)}{link.format("wheel", 0.4)}{link.format("slider", 0.2)}
        <joint name="spin" type="continuous"><parent link="base"/><child link="wheel"/>
          <origin xyz=".1 0 0" rpy="0 .5 0"/><axis xyz="0 1 0"/></joint>
        <joint name="lift" type="prismatic"><parent link="wheel"/><child link="slider"/>
          <origin xyz="0 .1 0"/><axis xyz="0 0 1"/>
          <limit lower="-.2" upper=".2" effort="1" velocity="1"/></joint>
      </robot>"""))
    mjm = load_mjmodel(str(path)).mjmodel
    model = pin.buildModelFromUrdf(str(path), pin.JointModelFreeFlyer())
    layout = baselines.pinocchio_layout(mjm, model)
    assert [jm.unbounded for jm in layout.joints] == [False, True, False]
    assert (model.nq, mjm.nq) == (mjm.nq + 1, 9)
    urdf = lambda m, q, v: baselines.pinocchio_baseline(m, q, v, urdf=str(path))
    assert_agree(worst_errors(mjm, {"pinocchio_urdf": urdf}), "continuous joint")
    for qpos, qvel in zip(*random_states(mjm, 5, seed=2)):
        back = baselines.pinocchio_to_mujoco_state(
            layout, *baselines.mujoco_to_pinocchio_state(layout, qpos, qvel))
        np.testing.assert_allclose(back[0], qpos, atol=1e-14)
        np.testing.assert_allclose(back[1], qvel, atol=1e-14)


# --- converters ------------------------------------------------------------------------------


@pytest.fixture(scope="module", params=["icub", "scene"])
def layout_case(request, loaded_models, scene):
    """(MjModel, Pinocchio model, data, layout): iCub via Pinocchio's own URDF parser (its joint
    order differs from MuJoCo's), the scene via pinocchio_model_from_mjmodel."""
    if request.param == "icub":
        mjm = loaded_models["icub"].mjmodel
        model = pin.buildModelFromUrdf(icub_urdf(), pin.JointModelFreeFlyer())
    else:
        mjm, model = scene, baselines.pinocchio_model_from_mjmodel(scene)
    return mjm, model, model.createData(), baselines.pinocchio_layout(mjm, model)


def test_icub_joint_order_differs_and_is_matched_by_name(loaded_models):
    mjm = loaded_models["icub"].mjmodel
    model = pin.buildModelFromUrdf(icub_urdf(), pin.JointModelFreeFlyer())
    layout = baselines.pinocchio_layout(mjm, model)
    assert any(jm.mj_v != jm.pin_v for jm in layout.joints)
    for j, jm in enumerate(layout.joints[1:], start=1):
        assert model.names[model.getJointId(mjm.joint(j).name)] == mjm.joint(j).name
        assert model.idx_vs[model.getJointId(mjm.joint(j).name)] == jm.pin_v


def test_state_round_trips(layout_case):
    mjm, model, _, layout = layout_case
    for qpos, qvel in zip(*random_states(mjm, N_STATES, seed=4)):
        q, v = baselines.mujoco_to_pinocchio_state(layout, qpos, qvel)
        assert q.shape == (model.nq,) and v.shape == (model.nv,)
        qpos2, qvel2 = baselines.pinocchio_to_mujoco_state(layout, q, v)
        np.testing.assert_allclose(qpos2, qpos, atol=1e-14)
        np.testing.assert_allclose(qvel2, qvel, atol=1e-14)
        q2, v2 = baselines.mujoco_to_pinocchio_state(layout, qpos2, qvel2)
        np.testing.assert_allclose(q2, q, atol=1e-14)
        np.testing.assert_allclose(v2, v, atol=1e-14)
        t = baselines.velocity_map(layout, qpos)
        np.testing.assert_allclose(t @ v, qvel, atol=1e-14)
        np.testing.assert_allclose(t.T @ t, np.eye(mjm.nv), atol=1e-14)


def test_velocity_map_dot_is_time_derivative(layout_case):
    """Ṫ against a finite difference of T along the motion (qpos integrated with mj_integratePos)."""
    mjm, _, _, layout = layout_case
    qpos, qvel = (x[0] for x in random_states(mjm, 1, seed=6))
    h = 1e-6
    plus, minus = qpos.copy(), qpos.copy()
    mujoco.mj_integratePos(mjm, plus, qvel, h)
    mujoco.mj_integratePos(mjm, minus, qvel, -h)
    numeric = (baselines.velocity_map(layout, plus)
               - baselines.velocity_map(layout, minus)) / (2 * h)
    np.testing.assert_allclose(baselines.velocity_map_dot(layout, qpos, qvel), numeric, atol=1e-8)


def test_mass_matrix_bias_and_jacobian_conversions(layout_case):
    """M_pin = Tᵀ M_mj T, J_pin = J_mj T; bias needs the Ṫ term, the naive Tᵀ c does not match."""
    mjm, model, data, layout = layout_case
    naive_errors = []
    for qpos, qvel in zip(*random_states(mjm, N_STATES, seed=7)):
        ref = baselines.mujoco_baseline(mjm, qpos, qvel)
        q, v = baselines.mujoco_to_pinocchio_state(layout, qpos, qvel)
        t = baselines.velocity_map(layout, qpos)
        m_pin = pin.crba(model, data, q)
        m_pin = np.triu(m_pin) + np.triu(m_pin, 1).T
        assert baselines.compare({"m": t.T @ ref["mass_matrix"] @ t}, {"m": m_pin})["m"] < TOL

        c_pin = pin.nonLinearEffects(model, data, q, v)
        converted = baselines.bias_mujoco_to_pinocchio(layout, qpos, qvel, ref["bias_forces"],
                                                ref["mass_matrix"])
        assert baselines.compare({"c": converted}, {"c": c_pin})["c"] < TOL
        back = baselines.bias_pinocchio_to_mujoco(layout, qpos, qvel, c_pin, m_pin)
        assert baselines.compare({"c": back}, {"c": ref["bias_forces"]})["c"] < TOL
        naive_errors.append(baselines.compare({"c": t.T @ ref["bias_forces"]}, {"c": c_pin})["c"])

        g_pin = pin.computeGeneralizedGravity(model, data, q)
        assert baselines.compare({"g": t.T @ ref["gravity_forces"]}, {"g": g_pin})["g"] < TOL

        pin.computeJointJacobians(model, data, q)
        pin.updateFramePlacements(model, data)
        body = mjm.nbody - 1
        fid = model.getFrameId(mjm.body(body).name, pin.FrameType.BODY)
        j_pin = pin.getFrameJacobian(model, data, fid, pin.LOCAL_WORLD_ALIGNED)
        jacp, jacr = np.zeros((3, mjm.nv)), np.zeros((3, mjm.nv))
        d = mujoco.MjData(mjm)
        d.qpos[:] = qpos
        mujoco.mj_kinematics(mjm, d)
        mujoco.mj_comPos(mjm, d)
        mujoco.mj_jacBody(mjm, d, jacp, jacr, body)
        assert baselines.compare({"j": np.vstack([jacp, jacr]) @ t}, {"j": j_pin})["j"] < TOL
    # the naive Tᵀ c is off by 1-50 % (median ~12 %), far beyond the tolerance
    assert min(naive_errors) > 1e-3 and np.median(naive_errors) > 0.05, naive_errors


def test_compare():
    q = np.array([[1.0, 0, 0, 0], [0.5, 0.5, 0.5, 0.5]])
    assert baselines.compare({"fk_quat": -q}, {"fk_quat": q}) == {"fk_quat": 0.0}
    assert baselines.compare({"fk_quat": q * [[1], [-1]]}, {"fk_quat": q})["fk_quat"] == 0.0
    errors = baselines.compare({"a": np.array([1.0, 2.0]), "z": np.zeros(2), "only_ours": 1.0},
                        {"a": np.array([1.0, 1.0]), "z": np.zeros(2)})
    assert errors == {"a": pytest.approx(1 / np.sqrt(2)), "z": 0.0}
    assert baselines.compare({"q": -q}, {"q": q})["q"] > 1  # sign matters for other keys


def test_one_dof_model_agrees_with_pinocchio():
    """A single pendulum: Pinocchio's binding gives a one-dof Jacobian as a vector; the
    baseline still compares it as (6, nv)."""
    mjm = load_mjmodel_from_xml_string("""<mujoco><worldbody><body pos="0 0 1">
        <joint axis="0 1 0"/><geom type="capsule" fromto="0 0 0 0 0 -.5" size=".05"/>
        </body></worldbody></mujoco>""").mjmodel
    qpos, qvel = random_states(mjm, 2, seed=0)
    for q, v in zip(qpos, qvel):
        errors = baselines.compare(baselines.pinocchio_baseline(mjm, q, v),
                                   baselines.mujoco_baseline(mjm, q, v))
        assert set(errors) >= {"jacobian", "mass_matrix", "bias_forces"}
        assert max(errors.values()) < 1e-12, errors
