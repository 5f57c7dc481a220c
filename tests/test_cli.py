"""The jaxsim command: outputs, and bad input (one line on stderr, exit 2, nothing written)."""

import json

import numpy as np
import pytest

from jaxsim import runfile
from jaxsim.cli import main

PENDULUM = """
<mujoco>
  <option timestep="0.002"/>
  <worldbody>
    <body name="base" pos="0 0 1">
      <freejoint name="root"/>
      <geom type="box" size="0.1 0.1 0.1" mass="1"/>
      <body name="arm" pos="0 0 -0.1">
        <joint name="hinge" type="hinge" axis="0 1 0" range="-1 1"/>
        <geom type="capsule" fromto="0 0 0 0 0 -0.3" size="0.03" mass="0.5"/>
      </body>
    </body>
  </worldbody>
</mujoco>
"""


def run(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_info_json(capsys):
    code, out, _ = run(capsys, "info", "humanoid", "--json")
    assert code == 0
    info = json.loads(out)
    assert info["nv"] == 29 and info["floating_base"]
    assert 30 < info["total_mass_kg"] < 60
    assert info["contact_points"] >= 8


def test_check_json_and_trajectory(capsys, tmp_path):
    model = tmp_path / "pendulum.xml"
    model.write_text(PENDULUM)
    code, out, _ = run(capsys, "check", str(model), "--states", "3", "--trajectory", "0.02",
                       "--json")
    report = json.loads(out)
    assert code == 0 and report["pass"] is True
    for key in ("mass_matrix", "bias_forces", "gravity_forces", "jacobian", "com", "fk",
                "trajectory"):
        assert report[key] <= 1e-9, (key, report[key])
    assert set(report["references"]) >= {"mujoco", "mjx"}


def test_check_json_stdout_is_only_json(tmp_path):
    """In a fresh process (where mujoco.mjx is imported for the first time, and its optional
    backend reports itself missing on stdout) ``check --json`` prints one JSON object."""
    import subprocess
    import sys

    model = tmp_path / "pendulum.xml"
    model.write_text(PENDULUM)
    r = subprocess.run([sys.executable, "-m", "jaxsim", "check", str(model), "--states", "2",
                        "--json"], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["pass"] is True


ACTUATED_CYLINDERS = """
<mujoco>
  <worldbody>
    <geom name="ground" type="box" size="2 2 0.1" pos="0 0 -0.1"/>
    <body name="base" pos="0 0 1">
      <freejoint/>
      <geom type="cylinder" size="0.1 0.2" mass="2"/>
      <body name="leg" pos="0 0 -0.2">
        <joint name="knee" axis="0 1 0" range="-1 1"/>
        <geom type="cylinder" fromto="0 0 0 0 0 -0.4" size="0.04" mass="0.5"/>
      </body>
    </body>
  </worldbody>
  <actuator><position joint="knee" kp="200"/></actuator>
  <keyframe><key qpos="0 0 1 1 0 0 0 0.4"/></keyframe>
</mujoco>
"""


def test_check_trajectory_compares_the_same_passive_system(capsys, tmp_path):
    """Cylinder collision geoms (a pair MJX does not collide) and a position servo that
    pushes at ctrl = 0 from a bent knee: the trajectory check turns collisions and
    actuation off in MuJoCo C and MJX as in our passive rollout, and passes."""
    model = tmp_path / "cylinders.xml"
    model.write_text(ACTUATED_CYLINDERS)
    code, out, _ = run(capsys, "check", str(model), "--states", "2", "--trajectory", "0.05",
                       "--json")
    report = json.loads(out)
    assert code == 0 and report["pass"] is True, report
    assert report["by_reference"]["mjx"]["trajectory"] <= 1e-8
    assert report["by_reference"]["mujoco"]["trajectory"] <= 1e-8
    assert set(report["notes"]) <= {"mujoco"}  # the actuated RK4 is compared with MJX only
    assert report["by_reference"]["mjx"]["actuated_trajectory"] <= 1e-8


def test_simulate_writes_a_run_file(capsys, tmp_path):
    out = tmp_path / "run.npz"
    code, stdout, _ = run(capsys, "simulate", "humanoid", "--duration", "0.05", "--batch", "2",
                          "--noise", "0.01", "--save-dt", "0.01", "--quiet", "--out", str(out))
    assert code == 0
    assert f"jaxsim view {out}" in stdout
    data = runfile.read_run(out)
    assert data["qpos"].shape == (2, 5, 30)
    assert data["contact_force"].shape[:2] == (2, 5)
    assert list(data["diverged"]) == [False, False]
    assert "<mujoco" in data["model_xml"]
    assert np.all(np.isfinite(data["qpos"]))
    # the file says how it was made, and its time is the step index times dt in float64
    rec = runfile.settings_of(data)
    assert {k: rec[k] for k in ("integrator", "dt", "save_dt", "precision", "command")} == {
        "integrator": "implicit", "dt": 0.001, "save_dt": 0.01, "precision": "float32",
        "command": "simulate"}
    assert rec["params"] == {} and rec["floor"] is None and rec["jaxsim_version"]
    assert data["time"].dtype == np.float64
    np.testing.assert_array_equal(data["time"], np.broadcast_to(
        np.arange(1, 6) * 0.01, (2, 5)))


def test_run_file_records_the_parameter_file_and_contact_flags(capsys, tmp_path):
    """The record holds the values the run applied: the parameter file's sections with the
    command line's contact flags on top."""
    params = tmp_path / "p.json"
    params.write_text(json.dumps({"contact": {"stiffness": 3e4, "damping": 80.0},
                                  "actuator": {"viscous": 0.5}}))
    out = tmp_path / "run.npz"
    code, _, _ = run(capsys, "simulate", "humanoid", "--duration", "0.004", "--params",
                     str(params), "--damping", "120", "--integrator", "rk4", "--dt", "0.002",
                     "--x64", "--quiet", "--out", str(out))
    assert code == 0
    rec = runfile.settings_of(runfile.read_run(out))
    assert rec["params"] == {"contact": {"stiffness": 3e4, "damping": 120.0},
                             "actuator": {"viscous": 0.5}}
    assert (rec["integrator"], rec["dt"], rec["precision"]) == ("rk4", 0.002, "float64")


def test_simulate_warns_when_dt_exceeds_the_stable_bound(capsys, tmp_path):
    code, _, err = run(capsys, "simulate", "humanoid", "--duration", "0.02", "--dt", "0.01",
                       "--integrator", "euler", "--quiet", "--out", str(tmp_path / "r.npz"))
    assert code == 0
    assert "exceeds the stable step" in err


@pytest.mark.parametrize("argv, needle", [
    (["info", "{tmp}/missing.xml"], "not found"),
    (["info", "{tmp}/bad.xml"], "malformed"),
    (["info", "{tmp}/tendon.xml"], "tendon"),
    (["check", "humanoid", "--states", "many"], "--states"),
    (["simulate", "humanoid", "--duration", "1", "--stiffness", "-5", "--out", "{tmp}/o.npz"],
     "--stiffness"),
    (["simulate", "humanoid", "--duration", "1", "--mu-static", "0.2", "--mu-dynamic", "0.5",
      "--out", "{tmp}/o.npz"], "mu_dynamic"),
    (["simulate", "humanoid", "--duration", "1", "--dt", "0", "--out", "{tmp}/o.npz"], "--dt"),
    (["simulate", "humanoid", "--duration", "1", "--params", "{tmp}/bad.json",
      "--out", "{tmp}/o.npz"], "unknown contact parameter"),
    (["simulate", "humanoid", "--duration", "1", "--out", "{tmp}/o.txt"], ".npz"),
    (["simulate", "humanoid", "--duration", "1", "--stiffness", "-1e5", "--out",
      "{tmp}/o.npz"], "--stiffness: expected a finite number >= 0, got -1e5"),
    (["simulate", "humanoid", "--duration", "1", "--dt", "-0.001", "--out", "{tmp}/o.npz"],
     "--dt: expected a finite number > 0, got -0.001"),
    (["simulate", "humanoid", "--duration", "1", "--dt", "0", "--out", "{tmp}/o.npz"],
     "--dt: expected a finite number > 0, got 0"),
    (["simulate", "humanoid", "--duration", "1", "--out", "{tmp}/file.txt/o.npz"],
     "cannot be written"),
    (["walk", "--steps", "1", "--out", "{tmp}/file.txt"], "exists and is not a directory"),
    (["push", "--out", "{tmp}/file.txt"], "exists and is not a directory"),
    (["walk", "--steps", "1", "--params", "{tmp}/missing.json", "--out", "{tmp}/w"],
     "parameter file not found"),
    (["walk", "--steps", "1", "--model", "{tmp}/pendulum.xml", "--out", "{tmp}/w"],
     "cannot walk: no two feet"),
    (["push", "--params", "{tmp}/bad.json", "--out", "{tmp}/w"], "unknown contact parameter"),
    (["walk", "--steps", "0", "--out", "{tmp}/w"], "--steps"),
    (["view", "{tmp}/text.npz"], "not a zip archive"),
    (["view", "{tmp}/truncated.npz"], "damaged or truncated"),
    (["view", "{tmp}/missing.npz"], "not found"),
    (["view", "{tmp}/good.npz", "--port", "99999"], "port number 1-65535"),
    (["view", "{tmp}/bad_schema.npz", "--export", "{tmp}/x.viser"], "'schema' must be"),
    (["view", "{tmp}/bad_settings.npz", "--export", "{tmp}/x.viser"],
     "'settings' is not valid JSON"),
    (["info", "humanoid", "--floor", "nan"], "--floor: expected a finite number"),
    (["simulate", "humanoid", "--duration", "1", "--batch", "1000000000000", "--out",
      "{tmp}/o.npz"], "GB of host memory for its logs"),
    (["frobnicate"], "invalid choice"),
])
def test_bad_input_is_one_line_exit_2_nothing_written(capsys, tmp_path, argv, needle):
    (tmp_path / "bad.xml").write_text("<mujoco><worldbody><body></mujoco>")
    (tmp_path / "tendon.xml").write_text(
        "<mujoco><worldbody><body><joint name='j'/><geom size='0.1'/><site name='a'/>"
        "<site name='b' pos='0 0 1'/></body></worldbody><tendon><spatial name='t'>"
        "<site site='a'/><site site='b'/></spatial></tendon></mujoco>")
    (tmp_path / "bad.json").write_text(json.dumps({"contact": {"stiffnes": 1e5}}))
    (tmp_path / "pendulum.xml").write_text(PENDULUM)
    (tmp_path / "file.txt").write_text("a file, not a folder")
    (tmp_path / "text.npz").write_text("time,qpos\n0,1\n")
    good = runfile.write_run(tmp_path / "good.npz", _small_run())
    (tmp_path / "truncated.npz").write_bytes(good.read_bytes()[:200])
    np.savez(tmp_path / "bad_schema.npz", **dict(_small_run(), schema=np.asarray("one")))
    np.savez(tmp_path / "bad_settings.npz", **dict(_small_run(), schema=np.asarray(1),
                                                     settings=np.asarray("{dt:")))
    before = sorted(p.name for p in tmp_path.iterdir())
    code, _out, err = run(capsys, *[a.format(tmp=tmp_path) for a in argv])
    assert code == 2
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("jaxsim: error:"), err
    assert needle in lines[0], lines[0]
    assert "Traceback" not in err
    assert sorted(p.name for p in tmp_path.iterdir()) == before  # nothing written


def _small_run() -> dict:
    """A valid two-sample run file of the pendulum (the layout :mod:`jaxsim.runfile`
    checks)."""
    t = 2
    return {"time": np.array([0.0, 0.01]), "qpos": np.zeros((t, 8)), "qvel": np.zeros((t, 7)),
            "com": np.zeros((t, 3)), "momentum": np.zeros((t, 6)), "energy": np.zeros(t),
            "contact_force": np.zeros((t, 0, 3)), "contact_pos": np.zeros((t, 0, 3)),
            "diverged": np.asarray(False), "first_bad_step": np.asarray(-1),
            "model_xml": np.asarray(PENDULUM)}


def test_an_internal_error_is_a_traceback_not_a_usage_line(monkeypatch):
    """A ValueError that is not bad input (a bug) propagates: exit 1 with a traceback."""
    from jaxsim.cli import info

    def broken(args):
        raise ValueError("an internal inconsistency")

    monkeypatch.setattr(info, "cmd_info", broken)
    with pytest.raises(ValueError, match="internal inconsistency"):
        main(["info", "humanoid"])


def test_written_files_follow_the_umask(tmp_path):
    import os

    old = os.umask(0o022)
    try:
        path = runfile.write_run(tmp_path / "r.npz", _small_run())
    finally:
        os.umask(old)
    assert path.stat().st_mode & 0o777 == 0o644


FLOATING_BOX = """
<mujoco>
  <worldbody>
    <body name="box" pos="0.3 0 1.5"><freejoint/><geom type="box" size="0.1 0.1 0.1" mass="1"/></body>
  </worldbody>
</mujoco>
"""


def test_simulate_on_an_added_floor_starts_standing_on_it(capsys, tmp_path):
    """A model without a floor: ``--floor 0.2`` adds a plane at 0.2 m and the box starts with
    its bottom on it (not 1.3 m above), then rests there (implicit, its own 2 ms step)."""
    model = tmp_path / "box.xml"
    model.write_text(FLOATING_BOX)
    out = tmp_path / "box.npz"
    code, stdout, _ = run(capsys, "simulate", str(model), "--floor", "0.2", "--duration", "0.3",
                          "--quiet", "--out", str(out))
    assert code == 0 and json.loads(stdout.splitlines()[0])["diverged"] == 0
    data = runfile.read_run(out)
    z = data["qpos"][:, 2]
    assert abs(z[0] - 0.3) < 1e-3 and abs(z[-1] - 0.3) < 1e-3, (z[0], z[-1])
    assert "floor" in data["model_xml"]


FEET_MODEL = """
<mujoco>
  <asset><mesh name="foot" file="{foot}"/></asset>
  <worldbody><geom name="floor" type="plane" size="0 0 1"/>
    <body name="base" pos="0 0 {z}"><freejoint/>
      <geom type="box" size="0.1 0.1 0.05" mass="2"/>
      <body name="leg" pos="0 0 -0.05"><joint type="hinge" axis="0 1 0"/>
        <geom type="capsule" fromto="0 0 0 0 0 -0.2" size="0.02" mass="0.5"
              contype="0" conaffinity="0"/>
        <body name="foot" pos="0 0 -0.25"><joint type="hinge" axis="0 1 0"/>
          <inertial pos="0 0 0" mass="0.3" diaginertia="1e-3 1e-3 1e-3"/>
          <geom type="mesh" mesh="foot"/></body></body></body>
  </worldbody>
</mujoco>
"""
FOOT_OBJ = ("v -0.05 -0.03 -0.02\nv 0.05 -0.03 -0.02\nv 0.05 0.03 -0.02\nv -0.05 0.03 -0.02\n"
            "v 0 0 0.02\nf 1 3 2\nf 1 4 3\nf 1 2 5\nf 2 3 5\nf 3 4 5\nf 4 1 5\n")


def test_info_lists_points_per_body_and_bodies_without_contact(capsys, tmp_path):
    """The foot mesh's 5 hull vertices, the base box's 8 corners; the leg's capsule never
    collides (contype = conaffinity = 0): the leg is named as a body without contact. With
    the mesh file missing, the foot loses its contact (a warning names it) and
    --require-contact refuses the model (one line, exit 2)."""
    (tmp_path / "foot.obj").write_text(FOOT_OBJ)
    model = tmp_path / "robot.xml"
    model.write_text(FEET_MODEL.format(foot=tmp_path / "foot.obj", z=0.6))
    code, out, _ = run(capsys, "info", str(model), "--json")
    info = json.loads(out)
    assert code == 0 and info["contact_points"] == 13
    assert info["contact_points_per_body"] == {"base": 8, "foot": 5}
    assert info["bodies_without_contact"] == ["leg"]
    code, out, _ = run(capsys, "info", str(model), "--json", "--mesh-points", "3")
    assert json.loads(out)["contact_points_per_body"] == {"base": 8, "foot": 3}
    (tmp_path / "foot.obj").unlink()
    with pytest.warns(UserWarning, match=r"'foot' \(all its collision geometry: no contact\)"):
        code, out, _ = run(capsys, "info", str(model), "--json")
    assert code == 0 and json.loads(out)["bodies_without_contact"] == ["leg", "foot"]
    code, out, err = run(capsys, "info", str(model), "--require-contact")
    assert code == 2 and out == ""
    assert err.count("\n") == 1 and "body 'foot' loses 1 collision geom" in err
    with pytest.warns(UserWarning, match="'foot'"):
        code, _, err = run(capsys, "info", str(model), "--fixed-base")
    assert code == 0


def test_simulate_lifts_a_start_in_the_ground_unless_kept(capsys, tmp_path):
    """The robot's pose (no keyframe) puts its foot 3 cm into the floor: simulate lifts the
    base by 30 mm (one warning line saying so) and the run starts with the foot on the
    floor (the base 0.32 m up after one 2 ms step of falling, 20 µm); --keep-initial-pose
    starts it where it is (the penetration named instead)."""
    (tmp_path / "foot.obj").write_text(FOOT_OBJ)
    model = tmp_path / "robot.xml"
    model.write_text(FEET_MODEL.format(foot=tmp_path / "foot.obj", z=0.29))
    lifted, kept = tmp_path / "lifted.npz", tmp_path / "kept.npz"
    code, _, err = run(capsys, "simulate", str(model), "--duration", "0.004", "--quiet",
                       "--out", str(lifted))
    assert code == 0 and "lifted by 30.0 mm" in err
    code, _, err = run(capsys, "simulate", str(model), "--duration", "0.004", "--quiet",
                       "--keep-initial-pose", "--out", str(kept))
    assert code == 0 and "lifted" not in err and "in the ground" in err
    # the depth logged with the first step is the start's
    assert runfile.read_run(lifted)["max_penetration"][0] < 1e-6
    assert runfile.read_run(kept)["max_penetration"][0] == pytest.approx(0.03, abs=1e-6)
    assert runfile.read_run(lifted)["qpos"][0, 2] == pytest.approx(0.32, abs=1e-4)
