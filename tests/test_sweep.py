"""Parameter sweeps (jaxsim.sweep, ``jaxsim sweep``).

One small drop sweep (stiffness x noise, 6 rollouts in chunks of 4: a ragged, padded last
chunk) is run once in this process and once in a subprocess with four host devices; an
interrupted copy resumes to the same table; new values reuse the compiled program; a short
walk shows a shove reaching the physics. Bad definitions exit 2 before anything is
written. The suite runs in float64; the sweep programs are float32 (as on the command
line), so the subprocess and this process run the same program.
"""

import csv
import io
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from jaxsim import cli, runfile, sweep
from jaxsim.load import load_mjmodel

REPO = Path(__file__).resolve().parents[1]
DROP = ["sweep", "--scenario", "drop", "--grid", "stiffness=2e4:2e5:3", "--log", "stiffness",
        "--grid", "noise=0:0.3:2", "--duration", "0.15", "--chunk-size", "4", "--quiet"]


def table(path) -> list[dict]:
    return list(csv.DictReader(io.StringIO(Path(path).read_text())))


def definition(argv):
    args = cli.build_parser().parse_args(argv)
    return sweep.definition_from_args(args)[0]


@pytest.fixture(scope="module")
def drop_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("drop") / "run"
    assert cli.main(DROP + ["--out", str(out)]) == 0
    return out


def test_stiffer_contact_penetrates_less(drop_run):
    rows = table(drop_run / "results.csv")
    assert [r["rollout"] for r in rows] == [str(i) for i in range(6)]
    assert all(r["status"] == "ok" for r in rows)
    for noise in ("0", "0.3"):
        sel = [r for r in rows if r["noise"] == noise]
        k = [float(r["stiffness"]) for r in sel]
        depth = [float(r["max_penetration"]) for r in sel]
        assert k == sorted(k) and np.allclose(k, [2e4, 2e4 * 10 ** 0.5, 2e5])
        assert depth[0] > depth[1] > depth[2] > 0, depth
        # a static sink m g / (n K) of a few mm is the floor of the dynamic peak
        assert 1e-4 < depth[2] < 0.05
    # noise reaches the start state: same stiffness, other peak force
    assert rows[0]["peak_contact_force"] != rows[1]["peak_contact_force"]


def test_summary_and_plots(drop_run):
    s = json.loads((drop_run / "summary.json").read_text())
    assert s["rollouts"] == 6 and s["counts"] == {"ok": 6, "fell": 0, "diverged": 0}
    assert s["divergence_rate"] == 0.0 and s["chunk_size"] == 4
    assert s["best"]["max_penetration"]["params"]["stiffness"] == pytest.approx(2e5)
    assert s["rollouts_per_s"] > 0 and s["simulated_s_per_wall_s"] > 0
    assert s["processes"] == 1 and s["device_count"] == 1
    for name in ("map_divergence_rate.png", "map_max_penetration.png"):
        assert (drop_run / name).stat().st_size > 1000
    assert json.loads((drop_run / "sweep.json").read_text())["grid"][0][0] == "stiffness"


def test_sharded_over_four_devices_gives_the_same_table(drop_run, tmp_path):
    out = tmp_path / "sharded"
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=4",
               PYTHONPATH=str(REPO))
    # chunks of 16 over 4 devices: 4 rollouts per device, as in the unsharded chunks of 4
    # (XLA's CPU code for another per-device batch rounds float32 differently)
    argv = ["16" if a == "4" else a for a in DROP]
    r = subprocess.run([sys.executable, "-m", "jaxsim", *argv, "--save-trajectories", "2",
                        "--out", str(out)], capture_output=True, text=True, env=env,
                       cwd=tmp_path)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "chunks of 16 (--chunk-size) over 4 device(s)" in r.stderr
    assert (out / "results.csv").read_bytes() == (drop_run / "results.csv").read_bytes()
    s = json.loads((out / "summary.json").read_text())
    assert s["device_count"] == 4 and len(s["trajectories"]) == 2
    rows = table(out / "results.csv")
    for path in s["trajectories"]:
        run = runfile.read_run(path)
        i = int(Path(path).stem.split("-")[1])
        assert not bool(run["diverged"]) and run["qpos"].shape[0] == 150
        # the run file is the rollout of its row: the same deepest contact
        depth = np.max(-np.minimum(run["contact_pos"][..., 2], 0.0))
        assert float(rows[i]["max_penetration"]) == pytest.approx(depth, rel=0.05, abs=2e-4)


def test_interrupted_sweep_resumes_to_the_same_table(drop_run, tmp_path):
    out = tmp_path / "resumed"
    defn = definition(DROP + ["--out", str(out)])
    loaded = load_mjmodel("humanoid")
    traces = sweep.TRACES["drop"]

    class Killed(Exception):
        pass

    def kill(a, b):
        raise Killed

    with pytest.raises(Killed):
        sweep.run_sweep(loaded, defn, out, chunk=4, progress=False, after_chunk=kill)
    first = sorted((out / sweep.CHUNK_DIR).iterdir())
    assert [p.name for p in first] == ["rollouts-0000000-0000004.npz"]
    assert not (out / "results.csv").exists()
    stamp = first[0].stat().st_mtime_ns
    ran = []
    sweep.run_sweep(loaded, defn, out, chunk=4, progress=False,
                    after_chunk=lambda a, b: ran.append((a, b)))
    assert ran == [(4, 6)] and first[0].stat().st_mtime_ns == stamp
    assert (out / "results.csv").read_bytes() == (drop_run / "results.csv").read_bytes()
    assert sweep.TRACES["drop"] == traces  # the fixture's compiled program, reused


def test_new_values_do_not_recompile(drop_run, tmp_path):
    traces = sweep.TRACES["drop"]
    assert traces >= 1
    out = tmp_path / "other"
    argv = [a.replace("stiffness=2e4:2e5:3", "stiffness=5e4:5e5:3") for a in DROP]
    assert cli.main(argv + ["--out", str(out)]) == 0
    assert sweep.TRACES["drop"] == traces
    new, old = table(out / "results.csv"), table(drop_run / "results.csv")
    assert float(new[0]["stiffness"]) == 5e4
    assert float(new[0]["max_penetration"]) < float(old[0]["max_penetration"])


@pytest.mark.parametrize("extra, message", [
    (["--grid", "bogus=1:2:3"], "unknown parameter 'bogus'"),
    (["--grid", "stiffness=2:1:3"], "reversed range"),
    (["--grid", "stiffness=1:1:3"], "empty range"),
    (["--grid", "stiffness=1:2:0"], "N must be >= 1"),
    (["--grid", "stiffness=-5:2:3"], "stiffness must be >= 0"),
    (["--grid", "stiffness=0:1e5:3", "--log", "stiffness"], "log grid needs LO > 0"),
    (["--grid", "com_kp=10:20:2"], "does not apply to the drop scenario"),
    (["--grid", "stiffness=1:2:2", "--set", "mu_static=0.5"], "mu_dynamic 0.8 exceeds"),
    (["--grid", "mass_scale:nobody=0.9:1.1:2"], "no body 'nobody'"),
    (["--grid", "stiffness"], "expects NAME=LO:HI:N"),
    (["--grid", "block_height=0:0.04:2"], "does not apply to the drop"),
])
def test_bad_definitions_exit_2_and_write_nothing(extra, message, tmp_path, capsys):
    out = tmp_path / "out"
    rc = cli.main(["sweep", "--scenario", "drop", *extra, "--out", str(out)])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and message in err[0], err
    assert not out.exists()


def test_unwritable_out_and_another_sweeps_dir_are_refused(drop_run, tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    rc = cli.main(DROP + ["--out", str(blocker / "sub")])
    assert rc == 2 and "cannot be written" in capsys.readouterr().err
    before = (drop_run / "results.csv").read_bytes()
    argv = [a.replace("noise=0:0.3:2", "noise=0:0.1:2") for a in DROP]
    rc = cli.main(argv + ["--out", str(drop_run)])
    err = capsys.readouterr().err
    assert rc == 2 and "holds another sweep" in err and "--overwrite" in err
    assert (drop_run / "results.csv").read_bytes() == before
    rc = cli.main(["sweep", "--scenario", "walk", "--grid", "shove_force=0:1:2",
                   "--terrain", "uneven", "--steps", "1", "--duration", "2", "--out",
                   str(tmp_path / "w")])
    assert rc == 2 and "not allowed with argument" in capsys.readouterr().err


def test_overwrite_clears_the_other_sweep(tmp_path):
    a = definition(DROP + ["--out", str(tmp_path)])
    b = dict(a, seed=7)
    sweep.prepare_out_dir(tmp_path, a, overwrite=False)
    (tmp_path / sweep.CHUNK_DIR).mkdir()
    (tmp_path / sweep.CHUNK_DIR / "rollouts-0000000-0000004.npz").write_bytes(b"")
    with pytest.raises(sweep.SweepInputError, match="holds another sweep"):
        sweep.prepare_out_dir(tmp_path, b, overwrite=False)
    sweep.prepare_out_dir(tmp_path, b, overwrite=True)
    assert not list((tmp_path / sweep.CHUNK_DIR).iterdir())
    assert json.loads((tmp_path / "sweep.json").read_text())["seed"] == 7


def test_grids_random_lhs_and_config(tmp_path):
    d = definition(["sweep", "--scenario", "drop", "--grid", "damping=100:400:4",
                    "--grid", "stiffness=1e4:1e6:3", "--log", "stiffness", "--out", "x"])
    names, v = sweep.sweep_points(d)
    assert names == ("damping", "stiffness") and v.shape == (12, 2)
    assert np.allclose(v[:3, 1], [1e4, 1e5, 1e6]) and np.all(v[:3, 0] == 100)
    d = definition(["sweep", "--scenario", "walk", "--grid", "com_kp=10:50:2", "--grid",
                    "stiffness=1e4:1e6:2", "--log", "stiffness", "--random", "20", "--lhs",
                    "--seed", "3", "--out", "x"])
    _, v = sweep.sweep_points(d)
    assert v.shape == (20, 2)
    # Latin hypercube: one sample in each of the 20 strata of each axis
    assert sorted(np.floor((v[:, 0] - 10) / 40 * 20).astype(int)) == list(range(20))
    logs = (np.log(v[:, 1]) - np.log(1e4)) / (np.log(1e6) - np.log(1e4))
    assert sorted(np.floor(logs * 20).astype(int)) == list(range(20))
    cfg = tmp_path / "s.toml"
    cfg.write_text('scenario = "drop"\nduration = 0.5\nseed = 4\nout = "o"\n'
                   '[grid]\nstiffness = [1e4, 2e4, 3]\ndamping = [100, 200, 2]\n'
                   '[set]\nmu_static = 0.9\n')
    d = definition(["sweep", "--config", str(cfg), "--grid", "stiffness=5e4:6e4:2",
                    "--seed", "9"])
    assert d["grid"] == [["stiffness", 5e4, 6e4, 2], ["damping", 100.0, 200.0, 2]]
    assert d["seed"] == 9 and d["duration"] == 0.5 and d["set"] == {"mu_static": 0.9}


def test_chunks_and_process_shares_cover_every_rollout_once():
    chunks = sweep.chunks_of(23, 4)
    assert chunks[:2] == [(0, 4), (4, 8)] and chunks[-1] == (20, 23) and len(chunks) == 6
    for count in (1, 2, 3, 4):
        shares = [sweep.process_share(chunks, p, count) for p in range(count)]
        covered = sorted(i for s in shares for a, b in s for i in range(a, b))
        assert covered == list(range(23))
        assert max(map(len, shares)) - min(map(len, shares)) <= 1


def test_list_params(capsys):
    assert cli.main(["sweep", "--list-params"]) == 0
    out = capsys.readouterr().out
    for name in ("stiffness", "com_kp", "step_length", "mass_scale:BODY", "shove_force",
                 "block_height", "noise"):
        assert f"\n{name} " in out


def test_a_shove_reaches_the_walk(tmp_path):
    """Two walks, 2.6 s (standing, then the first step): a 250 N shove sideways for
    0.1 s in the first single support moves the CoM off its reference."""
    out = tmp_path / "walk"
    d = definition(["sweep", "--scenario", "walk", "--grid", "shove_force=0:250:2",
                    "--duration", "2.6", "--out", str(out)])
    s = sweep.run_sweep(load_mjmodel("humanoid"), d, out, progress=False)
    rows = table(out / "results.csv")
    calm, shoved = rows
    assert calm["status"] == "ok" and calm["fell"] == "0"
    assert float(calm["zmp_in_support_fraction"]) > 0.5
    assert float(shoved["com_tracking_rms"]) > 1.5 * float(calm["com_tracking_rms"])
    assert s["counts"]["diverged"] == 0
    for k in sweep.WALK_METRICS:
        assert k in calm
