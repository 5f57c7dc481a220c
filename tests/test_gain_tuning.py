"""Gain tuning (jaxsim.control.gain_tuning, ``jaxsim tune gains``).

A short tuning (two training conditions, one walking step, three Adam iterations) lowers
the training loss, writes the job's outputs (the parameter file runs with ``jaxsim walk``),
and its conditions reach the physics (the batch's rollouts differ); bad input is one line,
exit status 2, nothing written. The suite runs in float64; the walking controller's
programs are float32 like ``jaxsim walk``'s.
"""

import json
import subprocess
import sys

import numpy as np
import pytest

from jaxsim import runfile
from jaxsim.control import gain_tuning as G
from jaxsim.control.run import walk_gains
from jaxsim.load import load_mjmodel

GAINS = ("com_kp", "w_com", "zmp_k")


@pytest.fixture(scope="module")
def tuned(tmp_path_factory):
    out = tmp_path_factory.mktemp("gains")
    summary = G.run_tuning(load_mjmodel("humanoid"), GAINS, out_dir=out, train=2, heldout=2,
                           horizon_steps=1, iterations=3, lr=0.05, seed=3, progress=False)
    return out, summary


def test_short_tuning_lowers_the_training_loss(tuned):
    _, s = tuned
    assert len(s["losses"]) == 4
    assert s["loss_final"] < s["loss_initial"], s["losses"]
    # the default gains score the normalised terms' weights plus their fall penalty
    base = sum(G.LOSS_WEIGHTS[k] for k in ("zmp", "com", "effort"))
    assert base <= s["loss_initial"] < base + 1.0
    assert s["params_initial"]["zmp_k"] == 0.0 and s["params_final"]["zmp_k"] != 0.0


def test_tuning_outputs(tuned):
    out, s = tuned
    for key in ("loss_initial", "loss_final", "params_initial", "params_final", "iterations",
                "wall_time_s", "heldout_loss_initial", "heldout_loss_final",
                "fall_rate_initial", "fall_rate_final"):
        assert key in s, key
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


def _cli(*args):
    r = subprocess.run([sys.executable, "-m", "jaxsim", *args], capture_output=True,
                       text=True, timeout=600)
    return r.returncode, r.stdout, r.stderr


@pytest.mark.parametrize("args, want", [
    (["--gains", "com_kp,no_such_gain"], "'no_such_gain'"),
    (["--params", "missing.json"], "not found"),
    (["--model", "missing.xml"], "missing.xml"),
])
def test_bad_input_is_one_line_exit_2_nothing_written(args, want, tmp_path):
    out = tmp_path / "out"
    code, stdout, stderr = _cli("tune", "gains", *args, "--out", str(out))
    assert code == 2, (stdout, stderr)
    lines = [ln for ln in stderr.splitlines() if ln.startswith("jaxsim: error")]
    assert len(lines) == 1 and want in lines[0], stderr
    assert "Traceback" not in stderr and not out.exists()
