"""Gain tuning (jaxsim.control.gain_tuning, jaxsim.control.gain_tuning_job, ``jaxsim tune
gains``).

A short job (two tunings of three gains, one walking step, a pool of two conditions,
minibatches of one, two Adam iterations, validation every iteration) writes the job's
outputs (the parameter file runs with ``jaxsim walk``); its conditions reach the physics
(the batch's rollouts differ), the validation set chooses each tuning's iterate, the
seeds' figures add up to the summary's mean ± sd, and the condition sets are distinct
seed streams. The optimisation loop's minibatches, validation and early stopping are
checked on a cheap loss. Bad input (a model that cannot walk included) is one line, exit
status 2, nothing written. The suite runs in float64; the walking controller's programs
are float32 like ``jaxsim walk``'s.
"""

import contextlib
import dataclasses
import io
import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxsim import runfile, tune
from jaxsim.cli import main
from jaxsim.control import gain_tuning as G
from jaxsim.control import gain_tuning_job as J
from jaxsim.control.run import walk_gains
from jaxsim.load import load_mjmodel

GAINS = ("com_kp", "w_com", "zmp_k")
OPTIONS = J.JobOptions(calibration=2, validation=1, heldout=2, train=2, minibatch=1,
                       horizon_steps=1, iterations=2, lr=0.05, validate_every=1,
                       patience=0, seed=3, seeds=2)


@pytest.fixture(scope="module")
def tuned(tmp_path_factory):
    out = tmp_path_factory.mktemp("gains")
    summary = J.run_job(load_mjmodel("humanoid"), GAINS, out_dir=out, options=OPTIONS,
                        progress=False)
    return out, summary


def test_tuning_outputs(tuned):
    out, s = tuned
    for key in ("loss_initial", "loss_final", "params_initial", "params_final", "iterations",
                "wall_time_s", "heldout_loss_initial", "heldout_loss_final",
                "fall_rate_initial", "fall_rate_final", "loss_scales"):
        assert key in s, key
    assert s["params_initial"]["zmp_k"] == 0.0 and s["params_final"]["zmp_k"] != 0.0
    params = json.loads((out / "params.json").read_text())
    assert set(GAINS) <= set(params["controller"])
    assert np.allclose(params["controller"]["com_kp"], s["params_final"]["com_kp"])
    run = runfile.read_run(out / "trajectory.npz")
    assert run["qpos"].shape[0] == len(run["time"]) > 100
    assert (out / "loss.png").stat().st_size > 1000
    g = walk_gains(str(out / "params.json"))
    assert float(g.zmp_k) == pytest.approx(s["params_final"]["zmp_k"], rel=1e-6)


def test_conditions_reach_the_physics(tuned):
    """The held-out conditions roll out differently under the same gains (their terrain,
    shove, masses, contact law and noise are leaves of one compiled program)."""
    _, s = tuned
    losses = np.asarray(s["heldout_condition_losses_initial"])
    assert losses.shape == (2,) and np.all(np.isfinite(losses))
    assert abs(losses[0] - losses[1]) > 1e-3 * losses.max()


def test_validation_chooses_each_tunings_iterate(tuned):
    """Each tuning's gains are those of its checkpointed iterate with the lowest validation
    loss, and the summary's DESIGN keys are those of the tuning with the lowest one."""
    out, s = tuned
    to_gains, _, _ = G.gain_parameters(GAINS, walk_gains())
    for r in s["tunings"]:
        val = np.asarray(r["validation_losses"])
        assert r["validation_iterations"] == [0, 1, 2]
        assert r["best_iteration"] == r["validation_iterations"][int(np.argmin(val))]
        assert r["validation_loss_final"] == val.min() <= r["validation_loss_initial"]
        with np.load(out / f"seed-{r['tuning']}" / tune.CHECKPOINT) as ck:
            x = ck["xs"][r["best_iteration"]]
        assert np.isclose(float(to_gains(jnp.asarray(x, jnp.float32)).w_com),
                          r["params_final"]["w_com"], rtol=1e-6)
    chosen = min(s["tunings"], key=lambda r: r["validation_loss_final"])
    assert s["chosen_tuning"] == chosen["tuning"]
    for key in ("loss_initial", "loss_final", "heldout_loss_final", "fall_rate_final",
                "params_final", "iterations"):
        assert s[key] == chosen[key], key


def test_seeds_differ_and_the_summary_is_their_mean_and_sd(tuned):
    _, s = tuned
    a, b = s["tunings"]
    assert a["train_seed"] != b["train_seed"]
    assert a["minibatch_losses"] != b["minibatch_losses"]
    changes = [r["heldout_loss_final"] / s["heldout_loss_initial"] - 1 for r in s["tunings"]]
    assert s["heldout_changes"] == pytest.approx(changes, rel=1e-12)
    assert s["heldout_change"]["mean"] == pytest.approx(np.mean(changes), rel=1e-12)
    assert s["heldout_change"]["sd"] == pytest.approx(np.std(changes, ddof=1), rel=1e-12)
    assert all(v > 0 for v in s["loss_scales"].values())


def test_condition_sets_are_distinct_seed_streams():
    seeds = {J.set_seed(0, role) for role in J.SET_ROLES}
    seeds |= {J.set_seed(0, "train", i) for i in range(3)} | {J.set_seed(1, "heldout")}
    assert len(seeds) == len(J.SET_ROLES) + 3 + 1
    a = J.minibatch_index(0, 0, 5, 10, 4)
    assert np.array_equal(a, J.minibatch_index(0, 0, 5, 10, 4))
    assert len(set(a)) == 4 and not np.array_equal(a, J.minibatch_index(0, 1, 5, 10, 4))


def test_tail_mean_is_the_mean_of_the_worst_fraction_and_its_gradient_reaches_only_them():
    losses = jnp.asarray([1.0, 4.0, 2.0, 3.0, 0.5, 6.0, 2.5, 0.1])
    assert float(G.tail_mean(losses, 0.25)) == pytest.approx((6.0 + 4.0) / 2)
    assert float(G.tail_mean(losses, 0.3)) == pytest.approx((6.0 + 4.0 + 3.0) / 3)
    assert float(G.tail_mean(losses, 1.0)) == pytest.approx(float(jnp.mean(losses)))
    assert float(G.tail_mean(losses, 1e-3)) == 6.0
    g = np.asarray(jax.grad(lambda v: G.tail_mean(v, 0.5))(losses))
    np.testing.assert_allclose(g, [0, 0.25, 0, 0.25, 0, 0.25, 0.25, 0])
    # the per-condition losses average to the task loss
    terms = {"zmp": jnp.asarray([1.0, 3.0]), "com": jnp.asarray([2.0, 0.0]),
             "effort": jnp.asarray([4.0, 4.0]), "fall": jnp.asarray([0.0, 0.5])}
    scales = {"zmp": 2.0, "com": 1.0, "effort": 4.0}
    per = np.asarray(G.per_condition_loss(terms, scales))
    np.testing.assert_allclose(per, [0.5 + 2.0 + 0.1, 1.5 + 0.0 + 0.1 + 5.0])
    assert float(G.total_loss(terms, scales)) == pytest.approx(per.mean())
    assert J.training_objective(1.0, 4) == "mean loss of the minibatch"
    assert J.training_objective(0.5, 8) == "mean loss of the worst 4 of 8 minibatch conditions"
    with pytest.raises(tune.TuneInputError, match="--tail"):
        J.JobOptions(tail=0.0).check()


def _noisy_quadratic(noise=0.5):
    """A stochastic loss ``|x - 1|²`` whose iteration-``k`` gradient has a fixed noise
    drawn from ``k`` (a minibatch's), and the validation loss, the noise-free one."""
    def value_and_grad(x, k):
        e = np.random.default_rng(k).normal(size=2) * noise
        x = jnp.asarray(x)
        return jnp.sum((x - 1.0) ** 2), 2.0 * (x - 1.0) + e

    value = jax.jit(lambda x: jnp.sum((x - 1.0) ** 2))
    return tune.Problem(("a", "b"), np.zeros(2), value_and_grad, value,
                        lambda x: dict(zip(("a", "b"), np.asarray(x).tolist())),
                        stochastic=True), lambda x: float(value(jnp.asarray(x)))


def test_stochastic_resume_validation_and_early_stop(tmp_path):
    """Minibatch ``k`` is a function of ``k``: a run cut after 3 iterations resumes to the
    same end, validation history included; a validation that rises stops the run after
    ``patience`` evaluations and the best iterate is the validation minimum."""
    problem, val = _noisy_quadratic()
    kw = dict(optimizer="adam", iterations=6, lr=0.3, definition={"test": "stochastic"},
              progress=False, schedule="cosine", clip=1.0,
              validation=tune.Validation(val, every=2))
    whole = tune.optimise(problem, out_dir=tmp_path / "whole", **kw)
    assert list(whole.val_iterations) == [0, 2, 4, 6]
    calls = {"n": 0}

    def cut(x, k):
        calls["n"] += 1
        if calls["n"] > 3:
            raise KeyboardInterrupt
        return problem.value_and_grad(x, k)

    with pytest.raises(KeyboardInterrupt):
        tune.optimise(dataclasses.replace(problem, value_and_grad=cut),
                      out_dir=tmp_path / "cut", **kw)
    resumed = tune.optimise(problem, out_dir=tmp_path / "cut", **kw)
    assert resumed.resumed_from == 3
    np.testing.assert_array_equal(resumed.x, whole.x)
    np.testing.assert_array_equal(resumed.val_losses, whole.val_losses)

    rising = tune.Validation(lambda x: float(np.sum(np.asarray(x) ** 2)), every=1, patience=2)
    early = tune.optimise(problem, out_dir=tmp_path / "early",
                          **{**kw, "validation": rising, "iterations": 10})
    assert early.converged and early.iterations == 2 and early.best == 0
    assert list(early.val_iterations) == [0, 1, 2]


def _cli(*args):
    """``jaxsim ARGS`` in this process: ``(exit status, stdout, stderr)``."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main([str(a) for a in args])
    return code, out.getvalue(), err.getvalue()


BOX = """<mujoco><worldbody><body name="box"><freejoint/><geom type="box" size=".1 .1 .1"
mass="1"/></body></worldbody></mujoco>"""


@pytest.mark.parametrize("args, want", [
    (["--gains", "com_kp,no_such_gain"], "'no_such_gain'"),
    (["--params", "missing.json"], "not found"),
    (["--model", "missing.xml"], "missing.xml"),
    (["--model", "BOX"], "box.xml' cannot walk: no contact points on the robot's limbs"),
    (["--minibatch", "9", "--train", "4"], "--minibatch (9) must not exceed --train (4)"),
])
def test_bad_input_is_one_line_exit_2_nothing_written(args, want, tmp_path):
    out = tmp_path / "out"
    box = tmp_path / "box.xml"
    box.write_text(BOX)
    args = [str(box) if a == "BOX" else a for a in args]
    code, stdout, stderr = _cli("tune", "gains", *args, "--out", str(out))
    assert code == 2, (stdout, stderr)
    lines = [ln for ln in stderr.splitlines() if ln.startswith("jaxsim: error")]
    assert len(lines) == 1 and want in lines[0], stderr
    assert "Traceback" not in stderr and not out.exists()
