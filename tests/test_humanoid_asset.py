"""Checks of the built-in humanoid model, assets/humanoid.xml (MuJoCo only, no jaxsim)."""

import itertools
import pathlib

import mujoco
import numpy as np
import pytest

ASSET = pathlib.Path(__file__).resolve().parents[1] / "assets" / "humanoid.xml"

LIMB_ROOTS = {
    "l_hip_yaw_link": "l_foot",
    "r_hip_yaw_link": "r_foot",
    "l_shoulder_pitch_link": "l_hand",
    "r_shoulder_pitch_link": "r_hand",
    "head": "head",
}
FALL_SITES = ["fall_l_knee", "fall_r_knee", "fall_l_hand", "fall_r_hand", "fall_pelvis", "fall_head"]


@pytest.fixture(scope="module")
def model():
    return mujoco.MjModel.from_xml_path(str(ASSET))


@pytest.fixture(scope="module")
def stand(model):
    data = mujoco.MjData(model)
    key = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_KEY, "stand")
    assert key >= 0, "keyframe 'stand' missing"
    mujoco.mj_resetDataKeyframe(model, data, key)
    mujoco.mj_kinematics(model, data)
    mujoco.mj_comPos(model, data)
    return data


def _id(model, obj, name):
    i = mujoco.mj_name2id(model, obj, name)
    assert i >= 0, f"{name} missing"
    return i


def test_compiles_and_options(model):
    assert model.opt.timestep == pytest.approx(0.001)
    assert model.opt.integrator == mujoco.mjtIntegrator.mjINT_EULER
    assert model.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_EULERDAMP
    np.testing.assert_allclose(model.opt.gravity, [0.0, 0.0, -9.81])
    floor = _id(model, mujoco.mjtObj.mjOBJ_GEOM, "floor")
    assert model.geom_type[floor] == mujoco.mjtGeom.mjGEOM_PLANE
    assert model.geom_bodyid[floor] == 0


def test_loads_in_mjx(model):
    from mujoco import mjx
    mx = mjx.put_model(model)
    assert mx.nv == model.nv


def test_total_mass_and_inertias(model):
    assert 30.0 <= model.body_mass.sum() <= 60.0
    for b in range(1, model.nbody):
        assert model.body_mass[b] > 0.0, model.body(b).name
        i0, i1, i2 = model.body_inertia[b]
        assert min(i0, i1, i2) > 0.0
        for a, c, e in itertools.permutations((i0, i1, i2)):
            assert a + c >= e * (1 - 1e-9), f"triangle inequality fails for {model.body(b).name}"


def test_free_joint_first_and_tree(model):
    assert model.jnt_type[0] == mujoco.mjtJoint.mjJNT_FREE
    assert model.joint(0).name == "root"
    base = _id(model, mujoco.mjtObj.mjOBJ_BODY, "base")
    assert model.jnt_bodyid[0] == base and model.body_parentid[base] == 0
    assert np.sum(model.jnt_type == mujoco.mjtJoint.mjJNT_FREE) == 1
    # every other joint is a hinge
    assert np.all(model.jnt_type[1:] == mujoco.mjtJoint.mjJNT_HINGE)
    # the limbs and head attach directly to the base, and no body is shared between limbs
    children = {model.body(b).name for b in range(model.nbody) if model.body_parentid[b] == base}
    assert children == set(LIMB_ROOTS), children

    def limb_of(b):
        while model.body_parentid[b] != base:
            b = model.body_parentid[b]
        return model.body(b).name

    for root, end in LIMB_ROOTS.items():
        assert model.body_parentid[_id(model, mujoco.mjtObj.mjOBJ_BODY, root)] == base
        assert limb_of(_id(model, mujoco.mjtObj.mjOBJ_BODY, end)) == root
    # legs have 6 DoF, arms at least 4
    dofs = {r: 0 for r in LIMB_ROOTS}
    for j in range(1, model.njnt):
        dofs[limb_of(model.jnt_bodyid[j])] += 1
    assert dofs["l_hip_yaw_link"] == 6 and dofs["r_hip_yaw_link"] == 6
    assert dofs["l_shoulder_pitch_link"] >= 4 and dofs["r_shoulder_pitch_link"] >= 4
    for side in "lr":
        for jn in ["hip_yaw", "hip_roll", "hip_pitch", "knee", "ankle_pitch", "ankle_roll",
                   "shoulder_pitch", "shoulder_roll", "shoulder_yaw", "elbow"]:
            _id(model, mujoco.mjtObj.mjOBJ_JOINT, f"{side}_{jn}")


def test_joints_limited_armature_damping(model):
    for j in range(1, model.njnt):
        name = model.joint(j).name
        assert model.jnt_limited[j], name
        lo, hi = model.jnt_range[j]
        assert -np.pi <= lo < hi <= np.pi, name
        dof = model.jnt_dofadr[j]
        assert model.dof_armature[dof] > 0.0, name
        assert 0.0 < model.dof_damping[dof] <= 1.0, name


def test_one_motor_per_hinge(model):
    hinges = [j for j in range(model.njnt) if model.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE]
    assert model.nu == len(hinges)
    assert np.all(model.actuator_trntype == mujoco.mjtTrn.mjTRN_JOINT)
    assert sorted(model.actuator_trnid[:, 0].tolist()) == hinges
    np.testing.assert_allclose(model.actuator_gear[:, 0], 1.0)
    for a in range(model.nu):
        limited = model.actuator_ctrllimited[a] or model.actuator_forcelimited[a]
        assert limited, model.actuator(a).name
        rng = model.actuator_ctrlrange[a] if model.actuator_ctrllimited[a] else model.actuator_forcerange[a]
        assert np.all(np.isfinite(rng)) and rng[0] < 0.0 < rng[1]


def test_contact_sites_at_sole_corners(model, stand):
    for side in "lr":
        foot = _id(model, mujoco.mjtObj.mjOBJ_BODY, f"{side}_foot")
        soles = [g for g in range(model.ngeom)
                 if model.geom_bodyid[g] == foot and model.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX]
        assert len(soles) == 1
        g = soles[0]
        np.testing.assert_allclose(2 * model.geom_size[g], [0.22, 0.12, 0.03], atol=0.03)
        R = stand.geom_xmat[g].reshape(3, 3)
        h = model.geom_size[g]
        corners = np.array([stand.geom_xpos[g] + R @ (np.array([sx, sy, -1.0]) * h)
                            for sx in (-1, 1) for sy in (-1, 1)])
        sites = np.array([stand.site_xpos[_id(model, mujoco.mjtObj.mjOBJ_SITE, f"contact_{side}_{i}")]
                          for i in range(1, 5)])
        for i in range(1, 5):
            s = _id(model, mujoco.mjtObj.mjOBJ_SITE, f"contact_{side}_{i}")
            assert model.site_bodyid[s] == foot
        # each site is one corner, all four corners covered
        dist = np.linalg.norm(sites[:, None, :] - corners[None, :, :], axis=-1)
        assert np.all(dist.min(axis=1) < 1e-9)
        assert len(set(dist.argmin(axis=1).tolist())) == 4
        # soles flat on the floor in the stand keyframe
        np.testing.assert_allclose(sites[:, 2], 0.0, atol=1e-4)
        np.testing.assert_allclose(R[:, 2], [0.0, 0.0, 1.0], atol=1e-6)


def test_stand_keyframe_height_and_balance(model, stand):
    head = stand.site_xpos[_id(model, mujoco.mjtObj.mjOBJ_SITE, "fall_head")]
    assert head[2] >= 1.2 and head[2] <= 1.6
    # no geom pokes above the head top
    top = max(stand.geom_xpos[g][2] + model.geom_rbound[g] for g in range(model.ngeom)
              if model.geom_bodyid[g] != 0)
    assert top >= 1.2 and top <= 1.65
    # CoM xy lies inside the support rectangle spanned by the 8 sole corners
    pts = np.array([stand.site_xpos[_id(model, mujoco.mjtObj.mjOBJ_SITE, f"contact_{s}_{i}")]
                    for s in "lr" for i in range(1, 5)])
    com = stand.subtree_com[_id(model, mujoco.mjtObj.mjOBJ_BODY, "base")]
    assert pts[:, 0].min() < com[0] < pts[:, 0].max()
    assert pts[:, 1].min() < com[1] < pts[:, 1].max()
    # the robot starts with its soles touching the floor and nothing else
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, 0)
    mujoco.mj_forward(model, data)
    touching = {model.geom(data.contact.geom2[i]).name for i in range(data.ncon)}
    touching |= {model.geom(data.contact.geom1[i]).name for i in range(data.ncon)}
    assert touching == {"floor", "l_sole", "r_sole"}


def test_fall_sites_and_collision_filter(model, stand):
    for name in FALL_SITES:
        _id(model, mujoco.mjtObj.mjOBJ_SITE, name)
    head_top = stand.site_xpos[_id(model, mujoco.mjtObj.mjOBJ_SITE, "fall_head")][2]
    pelvis = stand.site_xpos[_id(model, mujoco.mjtObj.mjOBJ_SITE, "fall_pelvis")][2]
    assert head_top > pelvis > 0.5
    floor = _id(model, mujoco.mjtObj.mjOBJ_GEOM, "floor")

    def collides(a, b):
        return bool((model.geom_contype[a] & model.geom_conaffinity[b])
                    or (model.geom_contype[b] & model.geom_conaffinity[a]))

    robot = [g for g in range(model.ngeom) if model.geom_bodyid[g] != 0]
    for a, b in itertools.combinations(robot, 2):
        assert not collides(a, b), (model.geom(a).name, model.geom(b).name)
    colliders = {model.body(model.geom_bodyid[g]).name for g in robot if collides(g, floor)}
    assert {"l_foot", "r_foot", "l_shank", "r_shank", "l_hand", "r_hand", "head", "base"} == colliders
