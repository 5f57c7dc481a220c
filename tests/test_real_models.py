"""Public robot descriptions as users have them (the example-robot-data package, a test
extra): URDFs with dummy base links, zero inertias and tensors off by rounding load with a
repair, their dynamics agree with MuJoCo C and Pinocchio (given the same repaired
inertias) to machine precision, mimic joints included."""

import importlib.metadata
import warnings

import pytest

from jaxsim.check import check_model
from jaxsim.load import ModelError, load_mjmodel

ROBOTS = importlib.metadata.distribution("example-robot-data").locate_file(
    "cmeel.prefix/share/example-robot-data/robots")

REPAIRED = {
    # 1e-6 kg dummy base with a rounding-negative tensor, zero-mass camera links
    "go1": "go1_description/urdf/go1.urdf",
    # finger links whose principal moments break the triangle inequality by rounding
    "allegro": "allegro_hand_description/urdf/allegro_left_hand.urdf",
    # sensor-frame links without any <inertial>, bounded like the rest
    "anymal_c": "anymal_c_simple_description/urdf/anymal.urdf",
}


@pytest.mark.parametrize("name", list(REPAIRED))
def test_repaired_urdf_passes_the_check(name):
    path = str(ROBOTS / REPAIRED[name])
    with pytest.raises(ModelError, match="MuJoCo cannot compile"), warnings.catch_warnings():
        warnings.simplefilter("ignore")
        load_mjmodel(path, repair_inertia=False)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        loaded = load_mjmodel(path, package_dirs=[ROBOTS.parent])
    repairs = [w for w in caught if "degenerate inertias repaired" in str(w.message)]
    assert len(repairs) == 1 and loaded.repaired
    assert all(f"'{b}'" in str(repairs[0].message) for b in loaded.repaired)
    report = check_model(loaded, n_states=4, use_mjx=False)
    assert report.passed and set(report.baselines) == {"mujoco", "pinocchio"}, report.errors
    assert max(report.errors.values()) <= 1e-12, report.errors
    assert report.to_json()["inertia_repaired"] == list(loaded.repaired)


def test_urdf_with_mimic_joints_passes_the_check():
    """The panda's second finger mimics the first: held as an exact coupling, checked on the
    coupling's residual and Jacobian against MuJoCo's equality rows and on the coupled
    accelerations against the saddle-point system of MuJoCo's own dynamics, and over a
    short trajectory."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        loaded = load_mjmodel(str(ROBOTS / "panda_description/urdf/panda.urdf"),
                              package_dirs=[ROBOTS.parent])
    report = check_model(loaded, n_states=4, use_mjx=False, trajectory_seconds=0.05)
    assert report.passed and set(report.baselines) == {"mujoco", "pinocchio"}, report.errors
    assert {"coupling_residual", "coupling_jacobian", "coupled_qacc"} <= set(report.errors)
    assert max(report.errors.values()) <= 1e-12, report.errors


def test_a_urdf_rooted_at_a_world_link_has_a_fixed_base():
    """The URDF way of fixing a robot: a root link named ``world``. MuJoCo merges it into its
    world body, Pinocchio builds a fixed base: no free joint is added, and the check agrees."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        loaded = load_mjmodel(str(ROBOTS / "asr_twodof_description/urdf/TwoDofs.urdf"))
    assert loaded.mjmodel.nv == 2 and loaded.mjmodel.njnt == 2
    report = check_model(loaded, n_states=4, use_mjx=False)
    assert report.passed and max(report.errors.values()) <= 1e-12, report.errors
