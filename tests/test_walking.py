"""The paper's section-V scenarios at test length (jaxsim.control.run, jaxsim.control.push):

(a) flat ground, waving the right hand: no fall, distance ≈ steps × step length (10 %),
    measured ZMP ≥ 1 cm inside the support polygon for ≥ 95 % of stance time;
(b) steps of 1–4 cm: no fall, and arm compensation lowers the yaw moment;
(c) walk to a free box and push it with the right hand: no fall, the box moves.

A falling robot must be reported as fallen (weak motors). Walks share one compiled chunk
per scene structure (module-level jit), so the 4-step walks here compile three times in
all (flat — shared with test_wbc's standing test —, blocks, box).
"""

import json

import jax
import numpy as np
import pytest

from jaxsim import identify, recording, runfile
from jaxsim.control.plots import save_run
from jaxsim.control.push import PushParams, run_push
from jaxsim.control.run import run_walk
from jaxsim.load import load_mjmodel
from jaxsim.sweep import METRIC_COLUMNS

STEPS = 4


@pytest.fixture(scope="module")
def loaded():
    return load_mjmodel("humanoid")


@pytest.fixture(scope="module")
def flat(loaded):
    return run_walk(loaded, "flat", STEPS, wave_hand=True, progress=False)


@pytest.fixture(scope="module")
def uneven(loaded):
    return {comp: run_walk(loaded, "uneven", STEPS, arm_compensation=comp, progress=False)
            for comp in (True, False)}


def _no_fall(arrays, summary):
    assert not summary["fell"], summary
    assert not bool(arrays["diverged"])
    assert not arrays["fall_ground"].any()
    assert summary["steps_completed"] == summary["steps_requested"]


def _distance_ok(summary):
    expected = summary["steps_requested"] * summary["step_length"]
    assert abs(summary["distance"] - expected) <= 0.1 * expected, summary


def test_flat_walk_waving(flat):
    arrays, s = flat
    _no_fall(arrays, s)
    _distance_ok(s)
    assert s["zmp_in_support_fraction"] >= 0.95, s
    assert s["hand_wave_amplitude"] > 0.2  # the right hand really waves
    assert s["com_tracking_rms"] < 0.02 and s["zmp_tracking_rms"] < 0.04


def test_flat_walk_outputs(flat, tmp_path):
    """The run file passes the run-file contract (walking keys included), the summary has
    the sweep's metric names (one name per number: ``results.csv``'s columns) and the
    walk's own, and the plots are written."""
    arrays, s = flat
    keys = METRIC_COLUMNS + ("steps_completed", "hand_wave_amplitude", "sim_time_s",
                             "wall_time_s")
    assert all(k in s for k in keys), sorted(set(keys) - set(s))
    assert not s["diverged"] and s["fall_time"] is None and s["max_penetration"] > 0
    out = save_run(tmp_path, arrays, s)
    back = runfile.read_run(out["trajectory"])
    for k in runfile.WALKING:
        assert k in back
    T = len(back["time"])
    assert back["zmp"].shape == (T, 2) and back["com_ref"].shape == (T, 3)
    assert back["footsteps"].shape == (STEPS + 1, 4)
    assert json.loads(out["summary"].read_text())["steps_completed"] == STEPS
    assert all(p.is_file() and p.stat().st_size > 1000 for p in out["plots"])


def _replay_windows(path):
    """The run file at ``path`` as a fit reference (:func:`recording.read_recording`),
    and the fit's multiple-shooting residual at the run's own parameters, replayed with the
    settings the file records, as ``jaxsim tune impedance --reference`` plans it without
    ``--integrator``/``--dt`` (:func:`identify.plan_replay`; float64: the test session's
    precision)."""
    ref = recording.read_recording(path)
    rec = runfile.settings_of(runfile.read_arrays(path))
    replay = identify.plan_replay([ref], ("stiffness",), identify.FitSettings(window=0.05))
    assert replay.source == "recorded" and replay.warning is None, replay.note
    assert (replay.settings.integrator, replay.settings.max_dt) == (rec["integrator"],
                                                                     rec["dt"])
    setup = identify.setup_fit(ref, ("stiffness",), replay.settings, rec["params"])
    x = np.log([identify.starting_values(setup, {})["stiffness"]])
    r = jax.jit(identify.residual_fn(setup, ref))(jax.numpy.asarray(x))
    return ref, rec, setup, identify.window_mismatch(setup, r)


def test_walk_run_file_is_a_replayable_reference(flat, tmp_path):
    """A walk's run file says how it was made (the controller's 1 ms Euler, a sample per
    5 ms control period, float32), its time is exact, and it carries the commands: replayed
    open loop with those settings, 50 ms windows from the recorded states follow the
    recording to within a tenth of a millimetre / milliradian (float32 run, float64
    replay; the contact anchors restart at each window)."""
    arrays, s = flat
    path = runfile.write_run(tmp_path / "walk.npz", arrays)
    ref, rec, setup, err = _replay_windows(path)
    assert (rec["command"], rec["integrator"], rec["precision"]) == ("walk", "euler",
                                                                      "float32")
    assert rec["dt"] == 1e-3 and rec["save_dt"] == 5e-3 and setup.substeps == 5
    np.testing.assert_allclose(np.diff(ref.time), 5e-3, rtol=1e-12, atol=0)  # float64, exact
    assert ref.ctrl is not None and np.abs(ref.ctrl).max() > 1.0
    assert err["base_height_rms_m"] < 1e-4 and err["joint_rms_rad"] < 1e-3, err


def test_uneven_walk_and_arm_compensation(uneven):
    for comp in (True, False):
        arrays, s = uneven[comp]
        _no_fall(arrays, s)
        _distance_ok(s)
        # the footholds follow the blocks: the robot ends up on raised ground
        assert np.ptp(arrays["footsteps"][:, 2]) > 0.01
    on, off = uneven[True][1], uneven[False][1]
    assert on["yaw_moment_rms"] < 0.8 * off["yaw_moment_rms"], (on, off)


def test_push_box(loaded, tmp_path):
    push = PushParams(steps=2, t_push=3.0, push_travel=0.3, t_rest=0.5)
    arrays, s = run_push(loaded, progress=False, push=push)
    # the run file is a reference a fit replays: the box's free joint included
    ref, rec, setup, err = _replay_windows(runfile.write_run(tmp_path / "push.npz", arrays))
    assert rec["command"] == "push" and ref.qpos.shape[1] == loaded.mjmodel.nq + 7
    assert err["base_height_rms_m"] < 1e-4 and err["joint_rms_rad"] < 1e-3, err
    _no_fall(arrays, s)
    assert s["box_displacement"] > 0.15, s
    # the box slid: the hand pushed against its friction (μ m g = 24.5 N, less the lift)
    assert s["peak_hand_force"] > 15.0 and s["mean_push_force"] > 10.0
    assert s["zmp_in_support_fraction"] >= 0.9


def test_weak_motors_fall_is_reported(loaded):
    """Motors limited to ±5 N m cannot hold the robot: it must be reported as fallen."""
    weak = {"actuator": {"torque_limit": [[-5.0, 5.0]] * 23}}
    _, s = run_walk(loaded, "flat", STEPS, progress=False, params=weak)
    assert s["fell"]
    assert s["steps_completed"] < STEPS
