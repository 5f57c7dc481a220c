"""Parts found on a published humanoid whose feet are capsules (MJX's test humanoid,
shipped with the mujoco package): soles made of the capsule ends' bottoms, legs that hang
from a shared waist, shoulders with oblique axes; and a URDF (iCub) refused for having no
actuators rather than matched by its built-in-like names.

Independent references: MuJoCo C's geom frames (the capsule ends), the foot geometry as
written in the MJCF (the sole's trapezoid area), the MJCF's joint names."""

from pathlib import Path

import mujoco
import numpy as np
import pytest

from jaxsim.contact import contact_points_from_mjmodel
from jaxsim.control import parts as P
from jaxsim.control.robot_scene import make_setup
from jaxsim.errors import InputError
from jaxsim.load import keyframe_qpos, load_mjmodel, load_mjmodel_from_xml_string

from conftest import icub_urdf

MJX_HUMANOID = Path(mujoco.__file__).parent / "mjx" / "test_data" / "humanoid" / "humanoid.xml"
FOOT_RADIUS = 0.027  # the MJCF's foot capsules: size .027
# foot1 fromto -.07 -.01 0 .14 -.03 0, foot2 fromto -.07 .01 0 .14 .03 0 (foot frame, m):
# the ends span a trapezoid of parallel sides 0.02 (heel) and 0.06 (toe) m, 0.21 m apart
SOLE_AREA = 0.5 * (0.02 + 0.06) * 0.21


@pytest.fixture(scope="module")
def mjx_humanoid():
    mjm = load_mjmodel(str(MJX_HUMANOID)).mjmodel
    return mjm, P.find_parts(mjm, contact_points_from_mjmodel(mjm))


def test_capsule_feet_give_soles_of_the_capsule_ends_bottoms(mjx_humanoid):
    mjm, found = mjx_humanoid
    p = found.parts
    assert p["feet"] == ("foot_left", "foot_right")
    assert p["sole_points"].shape == (2, 4, 3)
    d = mujoco.MjData(mjm)
    d.qpos[:] = keyframe_qpos(mjm)
    mujoco.mj_kinematics(mjm, d)
    for foot, sole in zip(p["feet"], p["sole_points"]):
        b = mujoco.mj_name2id(mjm, mujoco.mjtObj.mjOBJ_BODY, foot)
        world = d.xpos[b] + sole @ d.xmat[b].reshape(3, 3).T
        # MuJoCo's capsule ends (geom frame z = its axis, half length size[1]), lowered by
        # the radius along world down: each sole point is one of them
        ends = []
        for g in range(mjm.ngeom):
            if mjm.geom_bodyid[g] == b:
                assert mjm.geom_type[g] == mujoco.mjtGeom.mjGEOM_CAPSULE
                assert mjm.geom_size[g, 0] == pytest.approx(FOOT_RADIUS)
                axis = d.geom_xmat[g].reshape(3, 3)[:, 2]
                for s in (-1, 1):
                    ends.append(d.geom_xpos[g] + s * mjm.geom_size[g, 1] * axis
                                - FOOT_RADIUS * np.array([0.0, 0.0, 1.0]))
        ends = np.array(ends)
        assert len(ends) == 4
        for w in world:
            assert np.min(np.linalg.norm(ends - w, axis=1)) < 1e-9
        # the four points span the MJCF's trapezoid: area from the diagonals heel→toe
        heel, toe = sole[sole[:, 0] < 0], sole[sole[:, 0] > 0]
        heel, toe = heel[np.argsort(heel[:, 1])], toe[np.argsort(toe[:, 1])]
        area = 0.5 * np.linalg.norm(np.cross(toe[1] - heel[0], toe[0] - heel[1]))
        assert area == pytest.approx(SOLE_AREA, rel=1e-6)
    assert "4 sphere bottoms per foot" in found.rules["soles"]


def test_legs_leave_out_the_shared_waist_and_oblique_shoulders_are_found(mjx_humanoid):
    mjm, found = mjx_humanoid
    side = ("left", "right")
    assert found.leg_joints == tuple(
        tuple(f"{j}_{s}" for j in ("hip_x", "hip_z", "hip_y", "knee", "ankle_y", "ankle_x"))
        for s in side)
    # the abdomen joints (both legs hang from them) are held like the arms
    assert {"abdomen_x", "abdomen_y", "abdomen_z"} <= set(found.parts["arm_joints"])
    # shoulders: axes "2 1 1" (shoulder1) and "0 -1 1" (shoulder2, elbow) in the MJCF: no
    # hinge within AXIS_TOL of world y or x; pitch = shoulder2 (|cos y| = 0.71), roll =
    # shoulder1 (|cos x| = 0.82), elbow = elbow (|cos y| = 0.71)
    assert found.parts["swing_arm_joints"] == ("shoulder2_left", "shoulder2_right",
                                               "elbow_left", "elbow_right")
    assert found.parts["wave_joint"] == "shoulder1_right"
    dims = P.robot_dimensions(mjm, found)
    assert dims.hip_spacing == pytest.approx(0.2, abs=1e-9)  # thighs at y = ±0.1


def test_a_foot_of_collinear_capsule_ends_is_refused_by_name():
    xml = MJX_HUMANOID.read_text().replace('<geom fromto="-.07 .01 0 .14  .03 0"/>',
                                           '<geom fromto="-.07 -.01 0 .14 -.03 0"/>')
    assert xml != MJX_HUMANOID.read_text()
    mjm = load_mjmodel_from_xml_string(xml).mjmodel
    with pytest.raises(InputError, match="sole sphere bottoms of foot 'foot_left' lie on a "
                                         "line"):
        P.find_parts(mjm, contact_points_from_mjmodel(mjm))


def test_a_urdf_with_builtin_like_names_is_refused_for_no_actuators():
    with pytest.raises(InputError, match="cannot walk: the model has no actuators"):
        make_setup(load_mjmodel(icub_urdf()))
