"""Smoke test of ``python -m experiments.identification_vs_mujoco_sysid``: its ``--quick`` run (the
arm, mass and joint damping from 2x / 0.5x the truth, one 0.3 s MuJoCo C trajectory, one
repeat of each tool) recovers the truth with mujoco.sysid, with ``tune impedance``'s
Levenberg–Marquardt, with our L-BFGS and with our exact Jacobian in MuJoCo's
Levenberg–Marquardt, and writes every key the report reads.

The script runs in a subprocess (it configures JAX globally) and inherits the session's
fast-compile XLA flags (``conftest.py``); most of its time is compiling
``tune.optimise``'s L-BFGS update."""

import json
import math
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_quick_run_recovers_the_truth_with_every_tool(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "experiments.identification_vs_mujoco_sysid", "--out", str(tmp_path), "--quick"],
                          cwd=ROOT, capture_output=True, text=True, timeout=900,
                          check=False)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-4000:]
    data = json.loads((tmp_path / "identification_vs_sysid.json").read_text())

    assert "--quick" in data["command"]
    assert data["environment"]["x64"] is True
    assert data["environment"]["mujoco"] and data["environment"]["jax"]
    assert data["settings"]["repeats"] == 1 and "drop" not in data
    (rec,) = data["arm"]
    names = rec["names"]
    assert names == ["mass:link2", "joint_damping"]
    assert rec["windows"] == 2
    # the two tools' simulations of the same windows agree at the truth
    assert rec["sysid_residual_at_truth_max"] < 1e-9
    assert rec["trajectory_error"]["truth"]["ours"] < 1e-9
    assert rec["trajectory_error"]["truth"]["mujoco"] < 1e-9
    assert rec["trajectory_error"]["start"]["ours"] > 1e-3

    for tool in ("sysid", "ours", "ours_lbfgs", "ours_lm"):
        (run,) = rec[tool]
        assert 1 <= run["iterations"] <= data["settings"]["iterations"], tool
        assert run["wall_s"] > 0, tool
        assert len(run["x"]) == len(names) == len(run["param_rel_error"]), tool
        assert rec["trajectory_error"][tool] < 1e-5, tool
    assert rec["sysid"][0]["max_rel_error"] < 1e-8
    assert rec["ours_lm"][0]["max_rel_error"] < 1e-8
    assert rec["ours"][0]["max_rel_error"] < 1e-8 and rec["ours"][0]["converged"]
    assert rec["ours"][0]["jacobian_evals"] == rec["ours"][0]["iterations"] + 1
    assert rec["ours_lbfgs"][0]["max_rel_error"] < 1e-4
    assert rec["sysid"][0]["time_to_tol_s"] is not None
    assert rec["ours_lm"][0]["iterations_to_tol"] is not None

    # evaluation counts and compile-free timing of ours
    assert rec["sysid"][0]["fd_jacobian_calls"] >= rec["sysid"][0]["iterations"]
    lb = rec["ours_lbfgs"][0]
    assert lb["jacobian_evals"] == lb["iterations"] + 1 + sum(lb["linesearch_steps"])
    assert all(s >= 1 for s in lb["linesearch_steps"])
    assert lb["compile_s"] > 0 and 0 < lb["wall_s"] < lb["loop_s"]
    assert rec["ours_value_and_grad_compile_s"] > 0
    assert rec["ours_micro"]["jacobian"]["median_s"] > 0
    assert rec["sysid_micro"]["fd_jacobian"]["median_s"] > 0

    # confidence intervals: one finite, non-negative half-width per parameter
    ours_ci = rec["ours_uncertainty"]["ci95_gauss_newton"]
    assert set(ours_ci) == set(names)
    assert all(math.isfinite(v) and v >= 0 for v in ours_ci.values())
    sysid_ci = rec["sysid"][0]["ci95"]
    assert len(sysid_ci) == len(names)
    assert all(math.isfinite(v) and v >= 0 for v in sysid_ci)
