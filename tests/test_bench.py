"""Smoke test of the benchmark code (``jaxsim bench``): tiny model, tiny batch, few steps.

No speed assertions: only that every table function runs, returns finite measurements of
the documented shape, writes its JSON, and renders in the report. A one-body box (4 sole
``contact_*`` sites) stands in for the humanoids so that compiling stays in seconds."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from jaxsim import bench, xla_flags
from jaxsim.cli import main

ROOT = Path(__file__).resolve().parents[1]

BOX = """<mujoco model="bench-box">
  <compiler angle="radian"/>
  <option timestep="0.002"/>
  <worldbody>
    <geom name="floor" type="plane" size="5 5 0.1"/>
    <body name="box" pos="0 0 0.05">
      <freejoint name="root"/>
      <geom type="box" size="0.1 0.1 0.05" mass="2"/>
      <site name="contact_0" pos="-0.1 -0.1 -0.05"/>
      <site name="contact_1" pos="0.1 -0.1 -0.05"/>
      <site name="contact_2" pos="-0.1 0.1 -0.05"/>
      <site name="contact_3" pos="0.1 0.1 -0.05"/>
      <body name="arm" pos="0.1 0 0.05">
        <joint name="hinge" type="hinge" axis="0 1 0" range="-1 1" armature="0.01"/>
        <geom type="capsule" fromto="0 0 0 0.2 0 0" size="0.02" mass="0.2" contype="0"
              conaffinity="0"/>
      </body>
    </body>
  </worldbody>
  <actuator><motor joint="hinge" ctrlrange="-1 1"/></actuator>
  <keyframe><key qpos="0 0 0.0499 1 0 0 0 0.1"/></keyframe>
</mujoco>
"""


@pytest.fixture(scope="module")
def box_xml(tmp_path_factory):
    path = tmp_path_factory.mktemp("bench") / "box.xml"
    path.write_text(BOX)
    return str(path)


def test_timing_helpers():
    import jax
    import jax.numpy as jnp

    f = jax.jit(lambda x: jnp.sin(x) @ x.T)
    x = jnp.ones((8, 8))
    t = bench.time_calls(f, (x,), min_repeats=2, budget_s=0.01)
    assert t["repeats"] >= 2 and t["median_s"] > 0 and t["first_s"] > 0
    (c, cs), = bench.compile_aot([(f, (x,))])
    assert cs > 0 and np.allclose(c(x), f(x))
    assert bench.hlo_kernel_counts(c)["fusion"] >= 1  # sin is one fused loop
    assert "flops" in bench.cost_of(c) or "temp_bytes" in bench.cost_of(c)
    env = bench.environment("test")
    assert env["jax"] == jax.__version__ and env["command"] == "test"


def test_tables_run_and_report(box_xml, tmp_path):
    r = bench.run_table("throughput-ours", tmp_path, models=(box_xml,), batches=(2,),
                        steps={2: 3}, budget_s=0.01)
    assert [row["variant"] for row in r["rows"]] == ["implicit 5 ms", "euler 1 ms"]
    for row in r["rows"]:
        assert row["batch"] == 2 and row["steps_per_call"] == 3 and row["steps_per_s"] > 0
        assert row["diverged_fraction"] == 0.0
    assert r["config"][f"{box_xml} euler 1 ms"]["points"] == 4
    assert (tmp_path / "throughput-ours.json").exists()

    g = bench.run_table("compile-grad-ours", tmp_path, source=box_xml, batch=2, n_steps=2,
                        checkpoints=("step",), gradients=("K",), budget_s=0.01)
    whats = [x["what"] for x in g["rows"]]
    assert whats == ["step", "rollout", "rollout gradient wrt K (checkpoint each step)",
                     "rollout derivative wrt K (forward mode, jvp)"]
    assert g["rows"][3]["grad_finite"] and g["rows"][3]["max_rel_diff_to_reverse"] < 1e-4
    assert g["rows"][2]["grad_finite"] and g["rows"][2]["ratio_to_forward"] > 0
    assert g["rows"][2]["grad_abs_mean"] > 0
    assert g["config"]["standing"]["valid"] and g["config"]["workload"].startswith("standing")
    assert all(len(x["times_s"]) == x["repeats"] for x in g["rows"])

    from jaxsim.load import load_mjmodel

    loaded = load_mjmodel(box_xml)
    rows = bench.ours_kernels(loaded, (2,), ("float32",), budget_s=0.01, kernels=("M", "FD"))
    rows += bench.pinocchio_kernels(loaded, n=3) + bench.mujoco_kernels(loaded, n=3)
    assert all(x["per_eval_s"] > 0 for x in rows)
    assert {x["sim"] for x in rows} >= {"ours", "mujoco"}
    (tmp_path / "kernels.json").write_text(json.dumps(
        {"table": "kernels", "env": bench.environment(), "config": {}, "rows": rows}))
    md = bench.report(tmp_path)
    assert "Throughput" in md and "Dynamics kernels" in md and "compile-grad-ours" in md


def test_cli_bench_errors_and_report(tmp_path, capsys):
    assert main(["bench", "--table", "nope"]) == 2
    assert "unknown table" in capsys.readouterr().err
    assert main(["bench", "--batches", "x,1", "--table", "kernels"]) == 2
    capsys.readouterr()
    assert main(["bench", "--batches", "abc", "--out", str(tmp_path / "all")]) == 2
    err = capsys.readouterr().err  # all tables: refused once, before any table process
    assert err.count("--batches must be") == 1 and not (tmp_path / "all").exists()
    (tmp_path / "walking.json").write_text(json.dumps(
        {"table": "walking", "rows": [], "env": bench.environment(),
         "config": {"points": 8, "dt": 0.001}}))
    assert main(["bench", "--report", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "### Walking controller" in out and '"points": 8' in out


def test_cli_bench_model_and_variant_flags(box_xml, tmp_path, capsys):
    assert main(["bench", "--table", "throughput-mjx", "--mjx-variants", "default,nope"]) == 2
    assert "unknown --mjx-variants nope" in capsys.readouterr().err
    assert main(["bench", "--table", "throughput-ours", "--models", box_xml, "--batches", "2",
                 "--steps", "3", "--budget", "0.01", "--out", str(tmp_path)]) == 0
    rows = json.loads((tmp_path / "throughput-ours.json").read_text())["rows"]
    assert {r["model"] for r in rows} == {box_xml} and len(rows) == 2


def test_profile_gradient_experiment_writes_its_rows(box_xml, tmp_path):
    """``experiments/profile_gradient.py`` on the box: the gradient program of the given
    ``--step-saves`` besides the forward rollout, the step and its vjp, finite times (also
    interleaved), the gradient's XLA program larger than the forward's; a bad flag or an
    unknown checkpoint name is refused."""
    def experiment(*flags):
        return subprocess.run([sys.executable, "-m", "experiments.profile_gradient",
                               "--out", str(tmp_path), *flags], cwd=ROOT, capture_output=True,
                              text=True, timeout=600, check=False)

    for bad in (["--steps", "0"], ["--step-saves", "qacc,velocity"]):
        proc = experiment(*bad)
        assert proc.returncode == 2 and "error:" in proc.stderr.strip().splitlines()[-1]
    proc = experiment("--batch", "2", "--steps", "2", "--model", box_xml, "--step-saves", "",
                      "--interleave", "2")
    assert proc.returncode == 0, proc.stderr[-3000:]
    rows = json.loads((tmp_path / "profile-gradient.json").read_text())["rows"]
    assert [r["program"] for r in rows] == ["forward", "gradient", "step", "step vjp"]
    assert all(np.isfinite(r["call_s"]) and r["call_s"] > 0 for r in rows)
    by = {r["program"]: r for r in rows}
    assert by["gradient"]["fusions"] > by["forward"]["fusions"]
    assert all(r["interleaved_repeats"] == 2 and r["interleaved_s"] > 0 for r in rows)


def test_standing_table_runs_both_simulators_on_the_same_model(tmp_path):
    """The standing workload on the box without sole sites (our points: its geom's corners,
    what MJX collides too; its hinge held at the keyframe by the PD, its body on the
    floor): our implicit step and MJX's, the same steps per call at each batch and the
    long call, every repeat's time, the robots standing, the rows valid and rendered."""
    from jaxsim.bench import standing

    box_xml = tmp_path / "box-geoms.xml"
    box_xml.write_text("\n".join(ln for ln in BOX.splitlines() if "<site" not in ln))
    r = bench.run_table("standing", tmp_path, batches=(2,), seconds=0.02, long_seconds=0.04,
                        models=(str(box_xml),), configs=(("implicit", 5e-3),), budget_s=0.01)
    rows = r["rows"]
    ours = len(standing.device_counts(2))  # one device, and all where several (bench CLI)
    assert [(x["sim"], x["integrator"], x["seconds_per_call"]) for x in rows] == [
        *[("jaxsim", "implicit", 0.02)] * ours, ("mjx", "mjx", 0.02), ("mujoco", "euler", 0.02),
        *[("jaxsim", "implicit", 0.04)] * ours, ("mjx", "mjx", 0.04), ("mujoco", "euler", 0.04)]
    assert [x["devices"] for x in rows if x["sim"] == "jaxsim"] == [
        *standing.device_counts(2)] * 2
    assert all(x["threads"] == min(2, xla_flags.host_cores()) for x in rows
               if x["sim"] == "mujoco")
    for x in rows:
        assert x["steps_per_call"] == round(x["seconds_per_call"] / x["dt"])
        assert len(x["times_s"]) == x["repeats"] >= 3
        assert x["standing_fraction"] == 1.0 and x["diverged"] == 0 and x["valid"], x
        assert x["sim_s_per_wall_s"] == pytest.approx(
            x["batch"] * x["seconds_per_call"] / x["wall_s"])
    md = bench.report(tmp_path)
    assert "Standing" in md and "not a benchmark" not in md
    assert standing.STANDING_FRACTION == 0.8


def test_standing_row_is_no_benchmark_when_a_robot_falls_or_diverges():
    from jaxsim.bench import standing

    timing = {"median_s": 0.5, "times_s": [0.5, 0.5, 0.5], "repeats": 3, "compile_s": 1.0}
    q0 = np.zeros((4, 8))
    q0[:, 2] = 1.0
    q = q0.copy()
    q[1, 2] = 0.7  # below 0.8 of its start: fell
    q[2, 3] = np.nan  # not finite: diverged
    row = standing.result_row("jaxsim", "m", "euler", 1e-3, 4, 1.0, timing, q0,
                              (q, np.array([False, False, False, True])))
    assert row["standing_fraction"] == 0.25  # a diverged rollout does not stand
    assert row["diverged"] == 2 and not row["valid"]
    assert row["steps_per_s"] == pytest.approx(4 * 1000 / 0.5)


def test_standing_pd_is_the_documented_law(box_xml):
    """ctrl = clip((kp (q_key - q) - kd qdot) / gear, ctrlrange) on the box's hinge (gear 1,
    range ±1; keyframe angle 0.1)."""
    from jaxsim.bench import standing
    from jaxsim.load import load_mjmodel

    mjm = load_mjmodel(box_xml).mjmodel
    pd = standing.pd_controller(mjm, kp=2.0, kd=0.5)
    q = np.array([0, 0, 0.05, 1, 0, 0, 0, 0.3])
    for qd, want in ((0.0, 2.0 * (0.1 - 0.3)), (0.4, 2.0 * (0.1 - 0.3) - 0.5 * 0.4),
                     (-9.0, 1.0)):
        v = np.zeros(7)
        v[6] = qd
        np.testing.assert_allclose(np.asarray(pd(q, v)), [want], atol=1e-12)


def test_mujoco_servos_apply_the_standing_pd(loaded_models):
    """MuJoCo C's standing row runs the PD as position servos (``standing.servo_model``):
    at random states of MJX's humanoid (gear 40, control range ±1: some motors
    saturate), its actuator forces equal the PD's motor commands applied to the original
    motors, and so do the accelerations of one step."""
    import mujoco

    from jaxsim.bench import standing

    mjm = loaded_models["mjx_humanoid"].mjmodel
    servo, ctrl = standing.servo_model(mjm, kp=200.0, kd=5.0)
    pd = standing.pd_controller(mjm, kp=200.0, kd=5.0)
    qpos, qvel = standing.start_states(mjm, 6, sigma=0.3, seed=3)
    saturated = 0
    for q, v in zip(qpos, qvel):
        d, e = mujoco.MjData(mjm), mujoco.MjData(servo)
        d.qpos[:], d.qvel[:], e.qpos[:], e.qvel[:] = q, v, q, v
        d.ctrl[:] = np.asarray(pd(q, v))
        e.ctrl[:] = ctrl
        mujoco.mj_forward(mjm, d)
        mujoco.mj_forward(servo, e)
        saturated += int(np.sum(np.abs(d.ctrl) == 1.0))
        np.testing.assert_allclose(e.actuator_force, d.actuator_force, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(e.qacc, d.qacc, rtol=1e-9, atol=1e-9)
    assert saturated > 0  # the clipping is exercised
