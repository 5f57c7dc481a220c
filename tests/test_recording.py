"""A user's own recordings as ``jaxsim tune impedance --reference`` (jaxsim.recording).

* MuJoCo C's motion of a motor-driven two-link leg (not the built-in humanoid), made here
  with ``mujoco.mj_step`` and saved as an npz and as a CSV, is fitted with ``--model`` in
  one fit of both files: the joint damping, which means the same in MuJoCo and jaxsim
  (a passive torque -b q̇ on the joint), comes back to 1e-4 of MuJoCo's value;
* a ``--heldout`` file is replayed and reported, never trained on: another held-out file
  gives the same fitted values bit for bit;
* ``qvel`` left out is finite-differenced with the error of central differences;
* a ``jaxsim simulate`` run file is replayed with the integrator and step it records, and
  says so on stderr (a batched one is one reference per rollout); other settings are a warning naming both and the experiment that
  measures the bias (walk and push run files replay in ``tests/test_walking.py``);
* a bad recording (wrong column count, non-uniform time, NaN, a diverged run, a bare npz or
  CSV without ``--model``) is one line, exit status 2, nothing written.
"""

import contextlib
import io
import json

import mujoco
import numpy as np
import pytest

from jaxsim import identify, recording, runfile
from jaxsim.cli import main
from jaxsim.load import load_mjmodel

LEG = """
<mujoco model="two_link_leg">
  <option timestep="0.001" integrator="RK4" gravity="0 0 -9.81"/>
  <worldbody>
    <body name="thigh" pos="0 0 1">
      <joint name="hip" type="hinge" axis="0 1 0" damping="0.4" armature="0.03"/>
      <geom type="capsule" fromto="0 0 0 0 0 -0.35" size="0.04" mass="1.4" contype="0"
            conaffinity="0"/>
      <body name="shank" pos="0 0 -0.35">
        <joint name="knee" type="hinge" axis="0 1 0" damping="0.15" armature="0.008"/>
        <geom type="capsule" fromto="0 0 0 0 0 -0.3" size="0.03" mass="0.7" contype="0"
              conaffinity="0"/>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor name="hip_motor" joint="hip" gear="1"/>
    <motor name="knee_motor" joint="knee" gear="2"/>
  </actuator>
</mujoco>
"""
TRUTH = {"joint_damping:hip": 0.4, "joint_damping:knee": 0.15}
START = {"joint_damping:hip": 1.2, "joint_damping:knee": 0.05}
EVERY = 5
"""MuJoCo steps (1 ms) per recorded sample."""


def mujoco_recording(seed: int, duration: float = 0.4, actuated: bool = True):
    """``(time, qpos, qvel, ctrl)`` of MuJoCo C stepping :data:`LEG` with ``mj_step`` from
    a random pose, sampled every :data:`EVERY` steps; ``ctrl[k]`` is held from sample k to
    k + 1 (sums of sines, N m before the gear; zero when not ``actuated``)."""
    m = mujoco.MjModel.from_xml_string(LEG)
    d = mujoco.MjData(m)
    rng = np.random.default_rng(seed)
    d.qpos[:] = rng.uniform(-0.6, 0.6, m.nq)
    n = round(duration / (m.opt.timestep * EVERY))
    t = np.arange(n + 1) * m.opt.timestep * EVERY
    phase = rng.uniform(0, 2 * np.pi, (3, m.nu))
    ctrl = 2.0 * np.mean(np.sin(2 * np.pi * np.array([1.7, 3.3, 6.1])[None, :, None]
                                * t[:, None, None] + phase[None]), axis=1)
    ctrl *= float(actuated)
    qpos, qvel = [d.qpos.copy()], [d.qvel.copy()]
    for k in range(n):
        d.ctrl[:] = ctrl[k]
        for _ in range(EVERY):
            mujoco.mj_step(m, d)
        qpos.append(d.qpos.copy())
        qvel.append(d.qvel.copy())
    return t, np.asarray(qpos), np.asarray(qvel), ctrl


def write_csv(path, t, qpos, qvel=None, ctrl=None):
    """The recording as a CSV with the header ``time,qpos_0,...,qvel_0,...,ctrl_0,...``."""
    cols, data = ["time"], [t[:, None]]
    for name, a in (("qpos", qpos), ("qvel", qvel), ("ctrl", ctrl)):
        if a is not None:
            cols += [f"{name}_{i}" for i in range(a.shape[1])]
            data.append(a)
    np.savetxt(path, np.hstack(data), delimiter=",", header=",".join(cols), comments="",
               fmt="%.17g")
    return path


def cli(*argv):
    """``jaxsim ARGV`` in this process: ``(exit status, stdout, stderr)``."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main([str(a) for a in argv])
    return code, out.getvalue(), err.getvalue()


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("recordings")
    (tmp / "leg.xml").write_text(LEG)
    t, q, v, u = mujoco_recording(0)
    np.savez(tmp / "rec.npz", time=t, qpos=q, qvel=v, ctrl=u)
    write_csv(tmp / "rec_same.csv", t, q, v, u)
    write_csv(tmp / "rec.csv", *mujoco_recording(1))
    t, q, v, u = mujoco_recording(2)
    np.savez(tmp / "held_a.npz", time=t, qpos=q, qvel=v, ctrl=u)
    write_csv(tmp / "held_b.csv", *mujoco_recording(3)[:2], ctrl=mujoco_recording(3)[3])
    return tmp


def _fit(files, heldout, out):
    code, stdout, stderr = cli(
        "tune", "impedance", "--reference", files / "rec.npz", "--reference",
        files / "rec.csv", "--model", files / "leg.xml", "--fit", ",".join(TRUTH),
        *[a for n, v in START.items() for a in ("--init", f"{n}={v}")],
        "--heldout", heldout, "--iterations", "8", "--quiet", "--out", out)
    assert code == 0, stderr
    return json.loads((out / "summary.json").read_text()), stderr


@pytest.fixture(scope="module")
def fit_a(files):
    return _fit(files, files / "held_a.npz", files / "fit_a")


def test_mujoco_recordings_as_npz_and_csv_give_mujocos_joint_damping(fit_a, files):
    """Both integrate the same equations with RK4 (MuJoCo at 1 ms, the fit at 0.25 ms): the
    two discretisations differ by O(h⁴), about 1e-9 rad over a 50 ms window here, so the
    fitted damping is MuJoCo's to far better than 1e-4 (a damping torque of another sign
    convention, or integrated implicitly as MuJoCo's Euler does, would be percent off)."""
    summary, stderr = fit_a
    assert summary["reference"] == [str(files / "rec.npz"), str(files / "rec.csv")]
    assert "does not record its integrator and step: fitting with rk4" in stderr
    for name, truth in TRUTH.items():
        assert summary["params_initial"][name] == START[name]
        assert summary["params_final"][name] == pytest.approx(truth, rel=1e-4), name


def test_heldout_file_is_reported_and_not_trained_on(fit_a, files):
    summary_a, _ = fit_a
    summary_b, _ = _fit(files, files / "held_b.csv", files / "fit_b")
    assert summary_a["params_final"] == summary_b["params_final"]
    assert summary_a["loss_final"] == summary_b["loss_final"]
    for summary, held in ((summary_a, "held_a.npz"), (summary_b, "held_b.csv")):
        key = str(files / held)
        assert summary["heldout"] == [key]
        before = summary["heldout_mismatch_initial"][key]["joint_rms_rad"]
        after = summary["heldout_mismatch_final"][key]["joint_rms_rad"]
        assert after < before, (held, before, after)
    # with MuJoCo's own velocities the held-out motion replays as closely as the fitted ones
    key = str(files / "held_a.npz")
    assert (summary_a["heldout_mismatch_final"][key]["joint_rms_rad"]
            < 1e-3 * summary_a["heldout_mismatch_initial"][key]["joint_rms_rad"])
    assert (summary_a["heldout_loss_final"][str(files / "held_a.npz")]
            != summary_b["heldout_loss_final"][str(files / "held_b.csv")])


def test_csv_and_npz_of_one_recording_read_the_same(files):
    loaded = load_mjmodel(str(files / "leg.xml"))
    a = recording.read_recording(files / "rec.npz", loaded)
    b = recording.read_recording(files / "rec_same.csv", loaded)
    for key in ("time", "qpos", "qvel", "ctrl"):
        np.testing.assert_array_equal(getattr(a, key), getattr(b, key), err_msg=key)


def test_missing_qvel_is_finite_differenced_with_central_difference_error(files, tmp_path):
    """Unactuated (a smooth motion): inside, (q[k+1] - q[k-1]) / 2h misses q̇ by h² q⃛ / 6
    to leading order, the three-point one-sided differences at the ends by h² q⃛ / 3; q⃛ is
    MuJoCo's own acceleration differenced between samples."""
    t, q, v, _ = mujoco_recording(4, actuated=False)
    loaded = load_mjmodel(str(files / "leg.xml"))
    ref = recording.read_recording(write_csv(tmp_path / "q.csv", t, q), loaded)
    h = t[1] - t[0]
    m = mujoco.MjModel.from_xml_string(LEG)
    d = mujoco.MjData(m)
    qacc = []
    for qk, vk in zip(q, v):
        d.qpos[:], d.qvel[:] = qk, vk
        mujoco.mj_forward(m, d)
        qacc.append(d.qacc.copy())
    jerk = np.abs(np.diff(np.asarray(qacc), axis=0)).max() / h
    err = np.abs(ref.qvel - v)
    inside, ends = err[1:-1].max(), err[[0, -1]].max()
    assert inside <= 1.2 * h ** 2 * jerk / 6, (inside, h ** 2 * jerk / 6)
    assert ends <= 1.2 * h ** 2 * jerk / 3, (ends, h ** 2 * jerk / 3)
    assert inside > 0.05 * h ** 2 * jerk / 6  # the velocities are differenced, not copied


def test_simulate_run_file_replays_its_recorded_settings(tmp_path):
    """A box (not the humanoid) run by ``jaxsim simulate`` (implicit, 2 ms, float32) and
    fitted from 0.7x / 1.3x: the fit replays implicit at 2 ms and says so, and finds the
    run's K and D. What is left is the float32 run against the float64 replay: the run's
    state is rounded to 6e-8 of itself every step, a residual of ~1e-7 m at the truth,
    which moves K and D by a few 1e-6 (1e-4 allowed); replaying other settings moves them
    by percent (experiments/identification_step_bias.py)."""
    xml = tmp_path / "box.xml"
    xml.write_text(identify.synthetic_model("box").xml)
    run = tmp_path / "run.npz"
    code, _, err = cli("simulate", xml, "--duration", "0.3", "--dt", "0.002", "--integrator",
                       "implicit", "--stiffness", "15000", "--damping", "20", "--quiet",
                       "--out", run)
    assert code == 0, err
    out = tmp_path / "fit"
    code, _, err = cli("tune", "impedance", "--reference", run, "--init", "stiffness=10500",
                       "--init", "damping=26", "--iterations", "10", "--quiet", "--out", out)
    assert code == 0, err
    notes = [ln for ln in err.splitlines() if ln.startswith("jaxsim: ")]
    assert "jaxsim: replaying the reference's settings: implicit, dt 0.002 s" in notes[0]
    assert not any("warning" in ln for ln in notes), notes
    s = json.loads((out / "summary.json").read_text())
    assert s["reference"] == str(run)
    assert s["replay"]["source"] == "recorded" and s["replay"]["dt"] == 0.002
    assert s["params_final"]["stiffness"] == pytest.approx(15000, rel=1e-4)
    assert s["params_final"]["damping"] == pytest.approx(20, rel=1e-4)
    # other settings: chosen, and a warning naming both and where the bias is measured
    replay = identify.plan_replay(recording.read_recordings(run), ("stiffness",),
                                  identify.FitSettings(), "rk4", 2.5e-4)
    assert replay.source == "chosen"
    assert replay.warning.startswith("fitting with rk4 at dt 0.00025 s a reference made by "
                                     "implicit, dt 0.002 s")
    assert "experiments.identification_step_bias" in replay.warning


def test_batched_run_file_is_one_reference_per_rollout(tmp_path):
    """``jaxsim simulate --batch 2`` writes (B, T, ...) arrays: read as a reference, each
    rollout is one recording with the file's settings (a fit of all of them is one fit of
    several references, as in the MuJoCo test above)."""
    xml = tmp_path / "box.xml"
    xml.write_text(identify.synthetic_model("box").xml)
    run = tmp_path / "batch.npz"
    code, _, err = cli("simulate", xml, "--duration", "0.02", "--dt", "0.002", "--batch", "2",
                       "--noise", "0.005", "--quiet", "--out", run)
    assert code == 0, err
    data = runfile.read_run(run)
    refs = recording.read_recordings(run)
    assert [r.source for r in refs] == [f"{run}[rollout 0]", f"{run}[rollout 1]"]
    for i, r in enumerate(refs):
        np.testing.assert_array_equal(r.qpos, data["qpos"][i])
        np.testing.assert_array_equal(r.qvel, data["qvel"][i])
        assert (r.settings.integrator, r.settings.dt) == ("implicit", 0.002)
    assert not np.array_equal(refs[0].qpos, refs[1].qpos)


def _bad_files(tmp, files):
    t, q, v, u = mujoco_recording(5, duration=0.05)
    write_csv(tmp / "few_qpos.csv", t, q[:, :1], v, u)
    write_csv(tmp / "short_row.csv", t, q, v, u)
    lines = (tmp / "short_row.csv").read_text().splitlines()
    lines[3] = lines[3].rsplit(",", 1)[0]
    (tmp / "short_row.csv").write_text("\n".join(lines) + "\n")
    jitter = t.copy()
    jitter[4] += 0.3 * (t[1] - t[0])
    np.savez(tmp / "jitter.npz", time=jitter, qpos=q, ctrl=u)
    nan = q.copy()
    nan[2, 1] = np.nan
    np.savez(tmp / "nan.npz", time=t, qpos=nan, ctrl=u)
    write_csv(tmp / "nan.csv", t, nan, v, u)
    np.savez(tmp / "bare.npz", time=t, qpos=q, qvel=v, ctrl=u)
    np.savez(tmp / "wrong_ctrl.npz", time=t, qpos=q, ctrl=u[:, :1])
    np.savez(tmp / "diverged.npz", time=t, qpos=q, ctrl=u, diverged=np.asarray(True),
             first_bad_step=np.asarray(7))
    np.savez(tmp / "schema_text.npz", time=t, qpos=q, ctrl=u, schema=np.asarray("one"))
    np.savez(tmp / "schema_99.npz", time=t, qpos=q, ctrl=u, schema=np.asarray(99))


@pytest.mark.parametrize("name, model, want", [
    ("few_qpos.csv", True, "1 qpos columns, the model"),
    ("short_row.csv", True, "line 4 has 6 cells, the header has 7"),
    ("jitter.npz", True, "'time' is not uniformly spaced: sample 4"),
    ("nan.npz", True, "'qpos' has non-finite values"),
    ("nan.csv", True, "line 4, column 'qpos_1': nan is not finite"),
    ("wrong_ctrl.npz", True, "'ctrl' has shape (11, 1)"),
    ("diverged.npz", True, "the run diverged (physics step 7): not a motion to fit"),
    ("schema_text.npz", True, "'schema' must be an integer version"),
    ("schema_99.npz", True, "schema 99 is not supported (expected 1)"),
    ("bare.npz", False, "has no model_xml: give --model MODEL"),
    ("nan.csv", False, "a CSV recording has no model: give --model MODEL"),
])
def test_bad_recording_is_one_line_exit_2_nothing_written(tmp_path, files, name, model, want):
    _bad_files(tmp_path, files)
    out = tmp_path / "out"
    argv = ["tune", "impedance", "--reference", tmp_path / name, "--out", out]
    code, stdout, stderr = cli(*argv, *(["--model", files / "leg.xml"] if model else []))
    assert code == 2, (stdout, stderr)
    lines = [ln for ln in stderr.splitlines() if ln]
    assert len(lines) == 1 and lines[0].startswith("jaxsim: error") and want in lines[0], \
        stderr
    assert not out.exists()
    # the same file as a held-out motion is refused alike
    if model:
        code, _, stderr = cli("tune", "impedance", "--reference", files / "rec.npz",
                              "--heldout", tmp_path / name, "--model", files / "leg.xml",
                              "--out", out)
        assert code == 2 and want in stderr and not out.exists(), stderr
