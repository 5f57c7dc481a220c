"""Identification (jaxsim.identify, jaxsim.tune, ``jaxsim tune impedance``).

* a short synthetic identification recovers the contact law's K and D from 0.3x the truth
  within 5 %: the reference is RK4 at 0.1 ms sampled every 1 ms, the fit semi-implicit
  Euler at 0.25 ms (not the settings that generated it; its program compiles in about half
  the time of RK4's);
* the intervals (``ci95_gauss_newton``, ``ci95_bootstrap``, ``ci95_total`` with the
  half-step ``step_bias``): on a noisy drop made by the fit's own settings the bootstrap
  interval contains the true K and D; a parameter the motion does not load (μs on a flat
  drop) is not determined; under a settings mismatch (RK4-made reference, Euler fit) the
  model-error interval contains the truth; ``tune impedance`` on a run file determines K
  when it replays the recorded settings and nothing when it replays others;
* the optimisation loop (every optimiser, on a cheap loss: the loop is the part both jobs
  share) resumes after an interrupt and ends with the same parameters as an
  uninterrupted run; a checkpoint of another definition is refused; a non-finite
  gradient stops with the iteration and the parameter named and keeps the last good
  checkpoint;
* bad input to ``jaxsim tune impedance`` (unknown parameter, non-positive start, a run file
  without qpos or model_xml, a model without contact points) is one line, exit status 2,
  and nothing is written; ``--synthetic`` and ``--against mjx`` write their outputs.
"""

import contextlib
import dataclasses
import io
import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxsim import identify, recording, runfile, tune
from jaxsim.cli import main

SETTINGS = identify.FitSettings(integrator="euler", max_dt=2.5e-4, window=0.05)


@pytest.fixture(scope="module")
def box_ref():
    return identify.synthetic_recording("box", duration=0.3)


@pytest.fixture(scope="module")
def box_fit(box_ref):
    fixed = {"contact": identify.SYNTHETIC_FIXED["box"]}
    setup = identify.setup_fit(box_ref, ("stiffness", "damping"), SETTINGS, fixed)
    truth = identify.SYNTHETIC_TRUTH["box"]
    x0 = np.log([0.3 * truth["stiffness"], 0.3 * truth["damping"]])
    return setup, identify.make_problem(setup, box_ref, x0), truth


def test_short_identification_recovers_stiffness_and_damping(box_fit, tmp_path):
    """Levenberg-Marquardt (the command's default) from 0.3x: every accepted step lowers
    the loss, and the fit ends within 5 % of the truth."""
    setup, problem, truth = box_fit
    h = tune.optimise(problem, optimizer="lm", iterations=15, lr=1.0, out_dir=tmp_path,
                      definition={"test": "recover"}, progress=False)
    values = problem.to_values(h.x)
    for n in ("stiffness", "damping"):
        assert abs(values[n] / truth[n] - 1) < 0.05, (n, values[n], truth[n])
    assert h.losses[-1] < 1e-2 * h.losses[0]
    assert np.all(np.diff(h.losses) <= 0.0)


NOISE_M = 1e-4
"""Measurement noise of the interval tests (m on positions, 1 mrad on rotations)."""
MATCHED = identify.FitSettings(integrator="euler", max_dt=2.5e-4, window=0.01)
"""The interval tests' fit: the settings that make their noisy reference (an exact model)."""
WITH_FRICTION = ("stiffness", "damping", "mu_static")
BOX_TRUTH = {**identify.SYNTHETIC_TRUTH["box"], "mu_static": 0.8}


@pytest.fixture(scope="module")
def drop_intervals():
    """The box dropped flat (no tangential load: μs unseen) for 0.6 s, made by the fit's
    own settings, and the fit's least squares over any window data of that shape (one
    compiled program for every noisy copy and for the RK4-made reference)."""
    ref = identify.synthetic_recording("box", 0.6, integrator="euler", dt=2.5e-4)
    setup = identify.setup_fit(ref, WITH_FRICTION, MATCHED, {"contact": {"mu_dynamic": 0.6}})
    return ref, setup, identify.window_least_squares(setup)


def _noisy_fit(setup, ls_of, ref, seed):
    """``ref`` with noise draw ``seed`` and the fit's optimum on it (from the truth)."""
    noisy = identify.noisy_recording(ref, NOISE_M, seed)
    ls = ls_of(identify.window_data(setup, noisy))
    x, done = identify.refit(ls, np.log([BOX_TRUTH[n] for n in setup.names]), 20)
    err = {n: abs(v - BOX_TRUTH[n]) for n, v in zip(setup.names, np.exp(x))}
    return noisy, ls, x, done, err


@pytest.mark.parametrize("seed", [0])
def test_bootstrap_interval_covers_the_truth_and_a_drop_leaves_friction_undetermined(
        drop_intervals, seed):
    """Noise of 0.1 mm on a drop the fit's model makes exactly: the window bootstrap's
    95 % interval contains the true K and D (about 26 of the 60 windows touch the floor;
    20 of 20 seeds in ``experiments/identification_interval_coverage.py``), K is
    determined, and μs, which nothing in a flat drop loads, has infinite intervals and is
    not determined. The interval keys are those of ``summary.json``, in the parameters'
    units."""
    ref, setup, ls_of = drop_intervals
    noisy, ls, x, done, err = _noisy_fit(setup, ls_of, ref, seed)
    stats = identify.uncertainty(setup, noisy, x, ls.residual_and_jacobian, converged=done,
                                 seed=seed)
    for key in ("ci95_gauss_newton", "ci95_bootstrap", "ci95_total", "determined", "units"):
        assert set(stats[key]) == set(WITH_FRICTION), key
    assert stats["units"] == {"stiffness": "N/m", "damping": "N s/m", "mu_static": "-"}
    assert stats["determined_rule"] == identify.DETERMINED_RULE
    for n in ("stiffness", "damping"):
        assert 0 < stats["ci95_gauss_newton"][n] <= stats["ci95_total"][n] < np.inf, n
        assert err[n] <= stats["ci95_bootstrap"][n], (n, err[n], stats["ci95_bootstrap"][n])
    assert stats["determined"]["stiffness"]
    assert stats["ci95_bootstrap"]["mu_static"] == np.inf
    assert stats["ci95_gauss_newton"]["mu_static"] == np.inf
    assert not stats["determined"]["mu_static"]


def test_a_settings_mismatch_is_covered_by_the_model_error_interval(drop_intervals):
    """The reference made by RK4 at 0.1 ms, the fit semi-implicit Euler at 0.25 ms: the
    fit's discretisation moves the optimum. The model-error interval (``ci95_total``:
    bootstrap and the half-step ``step_bias``) contains the true K and D (40 of 40 in
    ``experiments/identification_interval_coverage.py``, where the Gauss–Newton interval
    holds K in 8 of 20), and the refit at half the step moves K towards the truth
    (Euler's bias shrinks with the step). A fit that replays other settings than a
    recording states (``replays_recorded`` false) determines nothing."""
    _, setup, ls_of = drop_intervals
    noisy, ls, x, done, err = _noisy_fit(setup, ls_of, identify.synthetic_recording("box", 0.6),
                                         0)
    bias = identify.half_step_bias(setup, noisy, x)
    stats = identify.uncertainty(setup, noisy, x, ls.residual_and_jacobian, converged=done,
                                 step_bias=bias["step_bias"])
    for n in ("stiffness", "damping"):
        assert err[n] <= stats["ci95_total"][n], (n, err[n], stats["ci95_total"][n])
        assert stats["ci95_total"][n] >= (stats["ci95_bootstrap"][n]
                                          + abs(stats["step_bias"][n])) * (1 - 1e-12)
    # both fits see the same noisy samples, so they differ by the step's effect: Euler's
    # bias of K (about -3 %) about halves with the step (0.5-0.6 of the error, 4 seeds)
    assert (abs(bias["half_step_values"]["stiffness"] - BOX_TRUTH["stiffness"])
            < 0.8 * err["stiffness"])
    assert not stats["determined"]["mu_static"]
    other = identify.uncertainty(setup, noisy, x, ls.residual_and_jacobian, converged=done,
                                 step_bias=bias["step_bias"], replays_recorded=False)
    assert not any(other["determined"].values())
    assert other["ci95_total"] == stats["ci95_total"]


def test_window_mismatch_reads_the_residual_layout():
    """With one window (single shooting) the fit's windowed mismatch, read from the
    residual vector, equals the whole-trajectory mismatch of an independent rollout
    (:func:`identify.simulate_recording`) over the same samples (the first, the start,
    has no error): RMS² x n = RMS² x (n + 1). The tilted, moving box drop (the held-out
    variant) moves every coordinate."""
    box_ref = identify.synthetic_recording("box", duration=0.2, variant=1)
    single = dataclasses.replace(SETTINGS, window=float("inf"))
    setup = identify.setup_fit(box_ref, ("stiffness", "damping"), single,
                               {"contact": identify.SYNTHETIC_FIXED["box"]})
    values = {"stiffness": 9000.0, "damping": 30.0}
    r = jax.jit(identify.residual_fn(setup, box_ref))(jnp.log(jnp.asarray(
        [values["stiffness"], values["damping"]])))
    win = identify.window_mismatch(setup, r)
    whole = identify.mismatch(setup, box_ref, identify.simulate_recording(setup, box_ref,
                                                                         values))
    n = len(box_ref.time) - 1
    for key in ("base_height_rms_m", "base_orientation_rms_rad"):
        assert whole[key] > 1e-4
        np.testing.assert_allclose(win[key] ** 2 * n, whole[key] ** 2 * (n + 1), rtol=1e-6)



def test_contact_free_samples_are_those_in_the_air(box_ref):
    """The box drop stays flat (its start has no tilt or spin), so a compared sample is
    free of contact exactly when the box's centre has stayed above its half-height
    (0.05 m: its bottom corners, of zero radius, above the floor) from its window's start
    through that sample; the drop and a bounce give samples of both kinds."""
    setup = identify.setup_fit(box_ref, ("stiffness",), SETTINGS)
    free = identify.contact_free_samples(setup, box_ref)
    W, z = setup.length, box_ref.qpos[:, 2]
    assert np.max(np.abs(box_ref.qpos[:, 3] - 1.0)) < 1e-12
    want = [[bool(np.all(z[s:s + i + 2] > 0.05)) for i in range(W)]
            for s in range(0, len(z) - W, W)]
    np.testing.assert_array_equal(free, want)
    assert free.any() and not free.all()
    r = np.ones(free.size * 6)
    win = identify.window_mismatch(setup, r, free)
    assert win["contact_free"]["samples"] == int(free.sum())
    assert win["contact_free"]["base_height_rms_m"] == pytest.approx(1.0)


@pytest.mark.parametrize("case", identify.SYNTHETIC_CASES)
def test_synthetic_starts_are_clear_of_the_ground(case):
    """Every synthetic motion starts above the ground: the box 6 cm or 10 cm, the
    humanoid 3 cm or 5 cm, the slide's box 1 mm above the slope with its bottom parallel to
    it (all four bottom corners at the same distance)."""
    loaded = identify.synthetic_model(case)
    want = {"box": (0.06, 0.1), "humanoid": (0.03, 0.05), "slide": (1e-3, 1e-3)}[case]
    for variant, clearance in enumerate(want):
        q0, v0 = identify.synthetic_start(case, loaded, variant)
        start = recording.Recording(loaded, np.arange(3) * 1e-3, np.stack([q0] * 3),
                                   np.stack([v0] * 3))
        setup = identify.setup_fit(start, ("stiffness",), SETTINGS)
        depth = identify.recording_depth(setup, start)[0]
        assert depth.max() < 0, (variant, depth.max())
        if case == "slide":
            np.testing.assert_allclose(np.sort(depth)[-4:], -clearance, atol=1e-12)
        elif case == "box" and variant == 0:
            np.testing.assert_allclose(depth.max(), -clearance, atol=1e-12)


def _interrupted(problem, after: int):
    calls = {"n": 0}

    def value_and_grad(x):
        calls["n"] += 1
        if calls["n"] > after:
            raise KeyboardInterrupt
        return problem.value_and_grad(x)

    def residual_and_jacobian(x):
        calls["n"] += 1
        if calls["n"] > after:
            raise KeyboardInterrupt
        return problem.least_squares.residual_and_jacobian(x)

    ls = dataclasses.replace(problem.least_squares, residual_and_jacobian=residual_and_jacobian)
    return dataclasses.replace(problem, value_and_grad=value_and_grad, least_squares=ls)


def _rosenbrock_problem():
    """A curved valley (minimum at (1, 1)) on which every optimiser takes steps of changing
    length and direction (Levenberg-Marquardt's damping changes too), so that a resume must
    restore the optimiser's state, not only the point. As least squares: r = (1 - a,
    √10 (b - a²)), loss = r₁² + r₂² = 2 mean(r²)."""

    def residual(x):
        return jnp.stack([1.0 - x[0], jnp.sqrt(10.0) * (x[1] - x[0] ** 2)])

    def value(x):
        return jnp.sum(residual(x) ** 2)

    ls = tune.LeastSquares(jax.jit(residual), jax.jit(
        lambda x: (residual(x), jax.jacfwd(residual)(x))), 2.0)
    return tune.Problem(("a", "b"), np.array([-1.2, 1.0]), jax.jit(jax.value_and_grad(value)),
                        jax.jit(value), lambda x: {"a": float(x[0]), "b": float(x[1])}, ls)


@pytest.mark.parametrize("optimizer", tune.OPTIMIZERS)
def test_resume_after_interrupt_gives_the_same_parameters(optimizer, tmp_path):
    """The loop is the same for both jobs, so it is tested on a cheap loss: cut after 3 of
    6 iterations (Levenberg-Marquardt does not converge on it in 6), the rerun resumes at 3 and ends bit for bit where an uninterrupted run
    does; a checkpoint of another definition is refused."""
    problem = _rosenbrock_problem()
    kw = dict(optimizer=optimizer, iterations=6, lr=0.5 if optimizer == "adam" else 1.0,
              definition={"test": "resume"}, progress=False)
    whole = tune.optimise(problem, out_dir=tmp_path / "whole", **kw)
    assert whole.losses[-1] < whole.losses[0]
    with pytest.raises(KeyboardInterrupt):
        tune.optimise(_interrupted(problem, 3), out_dir=tmp_path / "cut", **kw)
    with np.load(tmp_path / "cut" / tune.CHECKPOINT) as ck:
        assert int(ck["iteration"]) == 3
    resumed = tune.optimise(problem, out_dir=tmp_path / "cut", **kw)
    assert resumed.resumed_from == 3
    np.testing.assert_array_equal(resumed.x, whole.x)
    np.testing.assert_array_equal(resumed.losses, whole.losses)
    with pytest.raises(tune.TuneInputError, match="different tuning run"):
        tune.optimise(problem, out_dir=tmp_path / "cut", **{**kw, "definition": {"test": "x"}})
    ck = tmp_path / "cut" / tune.CHECKPOINT
    ck.write_bytes(ck.read_bytes()[:150])
    with pytest.raises(tune.TuneInputError, match="checkpoint is damaged or truncated"):
        tune.optimise(problem, out_dir=tmp_path / "cut", **kw)


def test_levenberg_marquardt_step_lowers_the_loss_within_its_step_limit():
    """From Rosenbrock's start, an accepted step lowers 0.5 ‖r‖² and, with a step limit,
    changes no coordinate by more than it; at the minimum no step lowers the loss
    (converged, the point kept)."""
    ls = _rosenbrock_problem().least_squares
    x = np.array([-1.2, 1.0])
    r, J = (np.asarray(a) for a in ls.residual_and_jacobian(x))
    for limit in (np.inf, 0.05):
        x1, damping, factor, done = tune.levenberg_marquardt_step(
            ls.residual, x, r, J, tune.LM_INITIAL_DAMPING, 2.0, limit)
        r1 = np.asarray(ls.residual(x1))
        assert r1 @ r1 < r @ r and not done
        assert np.max(np.abs(x1 - x)) <= limit * (1 + 1e-12)
    x_min = np.array([1.0, 1.0])
    r, J = (np.asarray(a) for a in ls.residual_and_jacobian(x_min))
    x1, _, _, done = tune.levenberg_marquardt_step(ls.residual, x_min, r, J, 1e-3, 2.0)
    assert done and np.array_equal(x1, x_min)


def test_nonfinite_gradient_stops_naming_iteration_and_parameter(tmp_path):
    names = ("alpha", "beta")

    def value(x):
        return jnp.sum((x - 1.0) ** 2)

    state = {"n": 0}

    def value_and_grad(x):
        state["n"] += 1
        v, g = 2.0 * jnp.sum((x - 1.0) ** 2), 2.0 * (x - 1.0)
        return (v, g.at[1].set(jnp.nan)) if state["n"] == 3 else (v, g)

    problem = tune.Problem(names, np.zeros(2), value_and_grad, value, lambda x: dict(
        zip(names, np.asarray(x).tolist())))
    with pytest.raises(tune.TuneDiverged, match=r"iteration 2 for parameter 'beta'"):
        tune.optimise(problem, optimizer="adam", iterations=5, lr=0.1, out_dir=tmp_path,
                      definition={"test": "nan"}, progress=False)
    with np.load(tmp_path / tune.CHECKPOINT) as ck:
        assert int(ck["iteration"]) == 2
        assert np.all(np.isfinite(ck["x"]))


def _cli(*args):
    """``jaxsim ARGS`` in this process: ``(exit status, stdout, stderr)``."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main([str(a) for a in args])
    return code, out.getvalue(), err.getvalue()


def _pendulum_run(path):
    """A run file of a model without contact points (a pendulum, no floor)."""
    from jaxsim.load import load_mjmodel_from_xml_string

    xml = """<mujoco><worldbody><body name="link"><joint name="hinge" type="hinge"
      axis="0 1 0"/><geom type="capsule" fromto="0 0 0 0.3 0 0" size="0.02" mass="1"
      contype="0" conaffinity="0"/></body></worldbody></mujoco>"""
    loaded = load_mjmodel_from_xml_string(xml)
    T = 5
    np.savez(path, model_xml=np.asarray(loaded.xml), time=np.arange(T) * 1e-3,
             qpos=np.zeros((T, 1)), qvel=np.zeros((T, 1)))


@pytest.mark.parametrize("case", ["unknown_param", "nonpositive_init", "no_qpos",
                                  "no_model_xml", "no_contact_points", "mu_on_box_sweep",
                                  "reverse_with_lm"])
def test_bad_input_is_one_line_exit_2_nothing_written(case, tmp_path, box_ref):
    ref_path = tmp_path / "ref.npz"
    runfile.write_run(ref_path, box_ref.run_arrays())
    args = ["tune", "impedance", "--reference", str(ref_path)]
    want = {"unknown_param": "'foo'", "nonpositive_init": "must start > 0",
            "no_qpos": "no qpos", "no_model_xml": "no model_xml",
            "no_contact_points": "no contact points", "mu_on_box_sweep": "fits",
            "reverse_with_lm": "--optimizer lbfgs"}[case]
    if case == "unknown_param":
        args += ["--fit", "stiffness,foo"]
    elif case == "nonpositive_init":
        args += ["--init", "stiffness=-5"]
    elif case in ("no_qpos", "no_model_xml"):
        arrays = dict(np.load(ref_path))
        arrays.pop("qpos" if case == "no_qpos" else "model_xml")
        np.savez(ref_path, **arrays)
    elif case == "no_contact_points":
        _pendulum_run(ref_path)
    elif case == "reverse_with_lm":
        args += ["--gradient", "reverse"]
    else:
        args = ["tune", "impedance", "--synthetic", "--case", "box", "--fit", "mu_dynamic"]
    out = tmp_path / "out"
    code, stdout, stderr = _cli(*args, "--out", str(out))
    assert code == 2, (stdout, stderr)
    lines = [ln for ln in stderr.splitlines() if ln.startswith("jaxsim: error")]
    assert len(lines) == 1 and want in lines[0], stderr
    assert "Traceback" not in stderr
    assert not out.exists()


def _read(out):
    summary = json.loads((out / "summary.json").read_text())
    for name in ("params.json", "loss.png", "fit.png", "trajectory.npz", "reference.npz",
                 "checkpoint.npz"):
        assert (out / name).is_file(), name
    runfile.read_run(out / "trajectory.npz")
    return summary


def test_cli_synthetic_writes_the_outputs_and_the_params_run(tmp_path):
    out = tmp_path / "box"
    code, stdout, stderr = _cli("tune", "impedance", "--synthetic", "--case", "box",
                                "--start", "0.3", "--duration", "0.3", "--iterations", "3",
                                "--integrator", "euler", "--dt", "2.5e-4",
                                "--quiet", "--out", str(out))
    assert code == 0, stderr
    s = _read(out)
    for key in ("loss_initial", "loss_final", "params_initial", "params_final", "iterations",
                "wall_time_s", *identify.UNCERTAINTY_KEYS, "determined", "determined_rule",
                "half_step_values", "rel_error", "heldout_mismatch_final"):
        assert key in s, key
    for key in identify.UNCERTAINTY_KEYS:
        assert set(s[key]) == {"stiffness", "damping"}, key
    assert s["loss_final"] < s["loss_initial"]
    params = json.loads((out / "params.json").read_text())
    assert params["contact"]["stiffness"] == pytest.approx(s["params_final"]["stiffness"])
    # the parameter file runs as it is
    xml = tmp_path / "box.xml"
    xml.write_text(identify.synthetic_model("box").xml)
    code, _, stderr = _cli("simulate", str(xml), "--duration", "0.01", "--params",
                           str(out / "params.json"), "--quiet", "--out",
                           str(tmp_path / "again.npz"))
    assert code == 0, stderr


def test_cli_against_mjx_reports_mismatch_before_and_after(tmp_path):
    xml = tmp_path / "box.xml"
    xml.write_text(identify.synthetic_model("box").xml)
    out = tmp_path / "mjx"
    code, stdout, stderr = _cli("tune", "impedance", "--against", "mjx", "--model", str(xml),
                                "--duration", "0.3", "--iterations", "3", "--integrator",
                                "euler", "--dt", "2.5e-4",
                                "--quiet", "--out", str(out))
    assert code == 0, stderr
    s = _read(out)
    before, after = s["mismatch_initial"], s["mismatch_final"]
    assert after["base_height_rms_m"] < before["base_height_rms_m"]
    w0, w1 = s["window_mismatch_initial"], s["window_mismatch_final"]
    assert w1["base_height_rms_m"] < w0["base_height_rms_m"]
    assert s["reference"].startswith("mjx:")


def test_a_fit_replaying_other_settings_than_recorded_determines_nothing(tmp_path):
    """A run file records how it was made (semi-implicit Euler at 0.25 ms, float64, a box
    drop): the fit that replays those settings determines K, the same fit at another step
    (0.5 ms instead of the recorded 0.25 ms) is warned, says so in ``replay`` and determines
    nothing (no interval measures the bias of replaying other settings). Both report every
    interval in the parameters' units. (The other fit's half-step refit, at 0.25 ms, is the
    recorded fit's program: the persistent compilation cache reads it back.)"""
    xml = tmp_path / "box.xml"
    xml.write_text(identify.synthetic_model("box").xml)
    run = tmp_path / "run.npz"
    code, _, stderr = _cli("simulate", str(xml), "--duration", "0.6", "--integrator", "euler",
                           "--dt", "2.5e-4", "--save-dt", "1e-3", "--x64", "--stiffness",
                           "1.5e4", "--damping", "20", "--quiet", "--out", str(run))
    assert code == 0, stderr
    fits = {}
    # the other settings' fit need not converge: it determines nothing whatever its values
    for label, extra in (("recorded", ("--iterations", "20")),
                         ("other", ("--dt", "5e-4", "--iterations", "3"))):
        out = tmp_path / label
        code, _, stderr = _cli("tune", "impedance", "--reference", str(run), *extra,
                               "--window", "0.01", "--init", "stiffness=1.2e4",
                               "--init", "damping=25", "--quiet", "--out", str(out))
        assert code == 0, stderr
        assert ("warning" in stderr) == (label == "other"), stderr
        fits[label] = s = _read(out)
        assert s["units"] == {"stiffness": "N/m", "damping": "N s/m"}
        for key in identify.UNCERTAINTY_KEYS:
            assert set(s[key]) == {"stiffness", "damping"}, key
        assert s["determined_rule"] == identify.DETERMINED_RULE
    assert fits["recorded"]["replay"]["source"] == "recorded"
    assert fits["recorded"]["converged"] and fits["recorded"]["determined"]["stiffness"]
    assert fits["other"]["replay"]["source"] == "chosen"
    assert fits["other"]["determined"] == {"stiffness": False, "damping": False}
