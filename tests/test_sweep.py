"""Parameter sweeps (jaxsim.sweep, ``jaxsim sweep``).

One small drop sweep (stiffness x noise, 21 rollouts in chunks of 4: a ragged, padded last
chunk; every other drop parameter is a ``--set`` leaf of the same program) is run once in
this process and once as two ``jax.distributed`` processes of four host devices each; an
interrupted copy resumes to the same table; new values, of every parameter, reuse the
compiled program; a short walk shows larger shoves falling more often. Bad definitions
exit 2 before anything is written. The suite runs in float64; the sweep programs are
float32 (as on the command line), so the subprocesses and this process run the same
program.
"""

import csv
import dataclasses
import io
import json
import os
import re
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from jaxsim import cli, divergence, settings, sim, sweep, viewer
from jaxsim.load import load_mjmodel
from jaxsim.sweep import outputs

REPO = Path(__file__).resolve().parents[1]
# on a 0.2 rad slope with a 50 N shove as the feet land, so that friction, slope and the
# shove's time and direction all act within 0.15 s
DROP_SET = {"damping": 500.0, "mu_static": 1.0, "mu_dynamic": 0.8, "mass_scale": 1.0,
            "mass_scale:base": 1.0, "slope": 0.2, "shove_force": 50.0, "shove_time": 0.11,
            "shove_direction": 1.5708, "drop_height": 0.05}
DROP = ["sweep", "--scenario", "drop", "--grid", "stiffness=2e4:2e5:3", "--log", "stiffness",
        "--grid", "noise=0:0.3:7", "--duration", "0.15", "--chunk-size", "4", "--quiet",
        *(a for k, v in DROP_SET.items() for a in ("--set", f"{k}={v:g}"))]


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
    assert [r["rollout"] for r in rows] == [str(i) for i in range(21)]
    assert list(rows[0])[3:] == ["status", "diverged_reason", *sweep.METRICS["drop"]]
    assert all(r["status"] == "ok" and r["diverged_reason"] == "" for r in rows)
    depth = np.array([float(r["max_penetration"]) for r in rows]).reshape(3, 7)
    k = np.array([float(r["stiffness"]) for r in rows]).reshape(3, 7)
    assert np.allclose(k[:, 0], [2e4, 2e4 * 10 ** 0.5, 2e5]) and np.all(k.T == k[:, 0])
    # the same start (noise 0): stiffer, shallower; every rollout draws its own noise, so
    # over the noisy starts the law holds on average
    assert depth[0, 0] > depth[1, 0] > depth[2, 0] > 0, depth[:, 0]
    mean = depth.mean(1)
    assert mean[0] > mean[1] > mean[2], mean
    # a static sink m g / (n K) of a few mm is the floor of the dynamic peak
    assert np.all((1e-4 < depth) & (depth < 0.05))
    # noise reaches the start state: same stiffness, other peak force
    assert rows[0]["peak_contact_force"] != rows[1]["peak_contact_force"]
    # a drop has no gait: no ZMP, tracking or yaw-moment columns
    assert not {"com_tracking_rms", "zmp_tracking_rms", "zmp_margin_min",
                "yaw_moment_rms"} & set(rows[0])


def test_summary_and_plots(drop_run):
    s = json.loads((drop_run / "summary.json").read_text())
    assert s["rollouts"] == 21 and s["counts"] == {"ok": 21, "fell": 0, "diverged": 0}
    assert s["divergence_rate"] == 0.0 and s["fall_rate"] == 0.0 and s["chunk_size"] == 4
    depth = [float(r["max_penetration"]) for r in table(drop_run / "results.csv")]
    best = s["best"]["max_penetration"]
    assert best["rollout"] == int(np.argmin(depth)) and best["value"] == pytest.approx(min(depth))
    slide = [float(r["distance"]) for r in table(drop_run / "results.csv")]
    assert s["best"]["distance"]["value"] == pytest.approx(min(slide))  # a drop: the least
    assert s["metrics"] == list(sweep.METRICS["drop"]) and s["diverged_reasons"] == {}
    assert s["compile_s"] > 0 and s["run_s"] > 0  # the command's clock (jaxsim.compile_cache)
    # the settings record of the run files: simulate's defaults (implicit, the model's step)
    assert s["settings"]["integrator"] == "implicit" and s["settings"]["dt"] == 1e-3
    assert s["settings"]["command"] == "sweep" and s["settings"]["precision"] == "float32"
    chunking = json.loads((drop_run / "chunks.json").read_text())
    assert chunking["chunk_size"] == 4 and chunking["device_count"] == 1
    assert chunking["settings"] == s["settings"]
    assert s["rollouts_run"] == 21
    assert s["rollouts_per_s"] > 0 and s["simulated_s_per_wall_s"] > 0
    assert s["processes"] == 1 and s["device_count"] == 1
    for name in ("map_fall_rate.png", "map_max_penetration.png"):
        assert (drop_run / name).stat().st_size > 1000
    assert json.loads((drop_run / "sweep.json").read_text())["grid"][0][0] == "stiffness"


def test_every_drop_parameter_reaches_the_physics_without_recompiling(drop_run):
    """One rollout per parameter, each with that parameter moved off the fixture's
    values, through the fixture's compiled chunk: each changes the metrics, none
    recompiles."""
    defn = definition(DROP + ["--out", "x"])
    program = sweep.build_program(load_mjmodel("humanoid"), defn)
    names, rows = sweep.program_values(defn)
    traces = sweep.TRACES["drop"]
    moved = {"stiffness": 5e4, "noise": 0.1, "damping": 1500.0, "mu_static": 0.85,
             "mu_dynamic": 0.3, "mass_scale": 1.3, "mass_scale:base": 1.5, "slope": 0.1,
             "shove_force": 300.0, "shove_time": 0.13, "shove_direction": 0.0,
             "drop_height": 0.08}
    assert set(moved) == set(names)
    drop_params = {k for k, p in sweep.parameters().items() if "drop" in p.scenarios}
    servo_gains = {"kp:ACTUATOR", "kv:ACTUATOR"}  # the humanoid has motors only: see
    # test_actuators_mujoco.py's drop sweep of a servo model
    assert drop_params - servo_gains == set(names) - {"mass_scale:base"} | {"mass_scale:BODY"}
    base = rows[10]  # stiffness 6.3e4 N/m, noise 0.15
    batch = [base]
    for k, v in moved.items():
        batch.append(base.copy())
        batch[-1][names.index(k)] = v
    eps = np.repeat(sweep.rollout_noise(0, 0, 1, program.nv), len(batch), 0)
    res = {}
    for a in range(0, len(batch), 4):
        part = sweep.run_rows(program, np.array(batch[a:a + 4]), eps[a:a + 4], 4)
        for k, v in part.items():
            res.setdefault(k, []).extend(v)
    assert sweep.TRACES["drop"] == traces
    first = {k: v[0] for k, v in res.items()}
    for i, k in enumerate(moved, 1):
        changed = [m for m in ("distance", "peak_contact_force", "max_penetration")
                   if res[m][i] != first[m]]
        assert changed, k


def test_diverging_rollouts_are_recorded_not_dropped(drop_run, tmp_path):
    """Two rollouts of a chunk go wrong in different ways, through the fixture's compiled
    program: one without contact (no stiffness, no damping) falls through the floor
    (``sank``), one started at 1e4 rad/s leaves the integrator's range (``nonfinite``); the
    chunk still returns every rollout, the others unharmed, and the table calls them
    diverged with their reasons."""
    defn = definition(DROP + ["--out", "x"])
    program = sweep.build_program(load_mjmodel("humanoid"), defn)
    names, rows = sweep.program_values(defn)
    traces = sweep.TRACES["drop"]
    batch = np.repeat(rows[:1], 4, 0)
    for k in ("stiffness", "damping", "drop_height"):
        batch[1, names.index(k)] = 0.0
    batch[2, names.index("noise")] = 1e4
    eps = sweep.rollout_noise(0, 0, 4, program.nv)
    res = sweep.run_rows(program, batch, eps, 4)
    assert sweep.TRACES["drop"] == traces
    assert res["diverged"].tolist() == [0, 1, 1, 0]
    assert res["max_penetration"][1] > divergence.SINK_DEPTH
    assert np.all(np.isfinite(res["max_penetration"][[0, 2, 3]]))
    assert outputs.rollout_status(res).tolist() == ["ok", "diverged", "diverged", "ok"]
    text = outputs.results_csv(names, rows[:4], res, outputs.rollout_status(res))
    reasons = [r["diverged_reason"] for r in csv.DictReader(io.StringIO(text))]
    assert reasons == ["", "sank", "nonfinite", ""]


def test_two_processes_of_four_devices_give_the_same_table(tmp_path):
    """``jax.distributed`` on this machine: two CPU processes (no cross-process collective
    is needed: each runs its chunks on its own devices, files carry the results), each
    with four forced host devices; process 0 merges into the same ``results.csv`` as one
    process on one device. Both sides run as commands with XLA's MLIR fusion emitters (its
    default; the suite's :data:`conftest.FAST_COMPILE` turns them off): with its loop
    emitters the four-device program and the one-device program round float32
    differently in the last digits (rollouts with a velocity noise), with the fusion
    emitters not at all."""
    out, ref = tmp_path / "sharded", tmp_path / "one"
    flags = f"{os.environ.get('XLA_FLAGS', '')} --xla_cpu_use_fusion_emitters=true"
    env = dict(os.environ, XLA_FLAGS=flags.strip(), PYTHONPATH=str(REPO))
    env4 = dict(env, XLA_FLAGS=f"{flags} --xla_force_host_platform_device_count=4".strip())
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    # chunks of 16 over 4 devices: 4 rollouts per device, as in the unsharded chunks of 4
    # (XLA's CPU code for another per-device batch rounds float32 differently); 21
    # rollouts: process 0 runs rollouts 0-15, process 1 rollouts 16-20 (padded)
    argv = ["16" if a == "4" else a for a in DROP]
    procs = []
    for pid in (0, 1):
        extra = ["--save-trajectories", "2"] + (["--quiet"] if pid else [])
        cmd = [sys.executable, "-m", "jaxsim", *[a for a in argv if a != "--quiet"], *extra,
               "--out", str(out), "--coordinator", f"127.0.0.1:{port}",
               "--num-processes", "2", "--process-id", str(pid)]
        procs.append(subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                      text=True, env=env4, cwd=tmp_path))
    procs.append(subprocess.Popen([sys.executable, "-m", "jaxsim", *DROP, "--out", str(ref)],
                                  stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                  env=env, cwd=tmp_path))
    logs = [p.communicate(timeout=300) for p in procs]
    for p, (_, err) in zip(procs, logs):
        assert p.returncode == 0, err[-2000:]
    err0, err1 = logs[0][1], logs[1][1]
    assert "chunks of 16 (--chunk-size) over 4 device(s), process 0 of 2 runs 1" in err0
    assert "process 1 of 2 runs 1 chunk(s)" in err1
    assert "rollout/s" in err0 and "left" in err0  # the progress bar: rate and time left
    assert (out / "results.csv").read_bytes() == (ref / "results.csv").read_bytes()
    s = json.loads((out / "summary.json").read_text())
    assert s["device_count"] == 8 and s["processes"] == 2 and s["rollouts_run"] == 21
    assert len(s["trajectories"]) == 2
    rows = table(out / "results.csv")
    for path in s["trajectories"]:
        run, _ = viewer.load_run(path)  # what ``jaxsim view`` opens
        i = int(Path(path).stem.split("-")[1])
        assert not bool(run["diverged"]) and run["qpos"].shape[0] == 150
        # the run file is the rollout of its row: the same peak total contact force
        peak = np.max(np.linalg.norm(run["contact_force"].sum(1), axis=-1))
        assert float(rows[i]["peak_contact_force"]) == pytest.approx(peak, rel=0.05)


def test_interrupted_sweep_resumes_to_the_same_table(drop_run, tmp_path, capsys):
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
    with pytest.raises(sweep.SweepInputError, match="holds chunks of 4 rollouts"):
        sweep.run_sweep(loaded, defn, out, chunk=8, progress=False)
    ran = []
    # without --chunk-size the rerun takes the chunk size recorded by the first run
    s = sweep.run_sweep(loaded, defn, out, progress=False,
                        after_chunk=lambda a, b: ran.append((a, b)))
    assert ran == [(4, 8), (8, 12), (12, 16), (16, 20), (20, 21)]
    assert first[0].stat().st_mtime_ns == stamp and s["rollouts_run"] == 17
    assert s["chunk_size"] == 4 and s["chunk_size_reason"].endswith("recorded in chunks.json")
    assert (out / "results.csv").read_bytes() == (drop_run / "results.csv").read_bytes()
    assert sweep.TRACES["drop"] == traces  # the fixture's compiled program, reused
    damaged = out / sweep.CHUNK_DIR / "rollouts-0000004-0000008.npz"
    damaged.write_bytes(damaged.read_bytes()[:100])  # a truncated chunk is named and rerun
    short = out / sweep.CHUNK_DIR / "rollouts-0000012-0000016.npz"
    with np.load(short) as f:  # and so is one without every metric
        np.savez(short, **{k: f[k] for k in f.files if k != "energy_change"})
    capsys.readouterr()
    ran.clear()
    sweep.run_sweep(loaded, defn, out, progress=False, after_chunk=lambda a, b: ran.append((a, b)),
                    say=lambda line: None)
    assert ran == [(4, 8), (12, 16)]
    err = capsys.readouterr().err
    assert f"{damaged} is damaged (BadZipFile" in err and "Traceback" not in err
    assert f"{short} is damaged (ValueError: no 4 values of 'energy_change')" in err
    assert (out / "results.csv").read_bytes() == (drop_run / "results.csv").read_bytes()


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
    (["--grid", "stiffness=1e4:2e4:2", "--grid", "stiffness=3e4:4e4:2"],
     "--grid stiffness: given twice"),
    (["--grid", "stiffness=1e4:2e4:100000", "--grid", "damping=100:200:100000"],
     "a sweep of 1e+10 rollouts needs ~"),
])
def test_bad_definitions_exit_2_and_write_nothing(extra, message, tmp_path, capsys):
    out = tmp_path / "out"
    rc = cli.main(["sweep", "--scenario", "drop", *extra, "--out", str(out)])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and message in err[0], err
    assert not out.exists()


def test_block_height_without_blocks_is_refused(tmp_path, capsys):
    """A 2-step walk's uneven terrain has no blocks: sweeping their height is an error
    found before the walk is set up or anything written."""
    out = tmp_path / "out"
    rc = cli.main(["sweep", "--scenario", "walk", "--terrain", "uneven", "--grid",
                   "block_height=0:0.04:2", "--steps", "2", "--out", str(out)])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "has no blocks" in err[0] and "--steps 3" in err[0]
    assert not out.exists()


def test_unwritable_out_and_another_sweeps_dir_are_refused(drop_run, tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    rc = cli.main(DROP + ["--out", str(blocker / "sub")])
    assert rc == 2 and "cannot be written" in capsys.readouterr().err
    before = (drop_run / "results.csv").read_bytes()
    argv = [a.replace("noise=0:0.3:7", "noise=0:0.1:7") for a in DROP]
    rc = cli.main(argv + ["--out", str(drop_run)])
    err = capsys.readouterr().err
    assert rc == 2 and "holds another sweep" in err and "--overwrite" in err
    assert (drop_run / "results.csv").read_bytes() == before
    rc = cli.main(["sweep", "--scenario", "walk", "--grid", "shove_force=0:1:2",
                   "--terrain", "uneven", "--steps", "1", "--duration", "2", "--out",
                   str(tmp_path / "w")])
    assert rc == 2 and "not allowed with argument" in capsys.readouterr().err


def test_a_folder_another_live_sweep_writes_is_refused(drop_run, tmp_path, capsys):
    """A sweep holds ``sweep.lock`` (its pid) while it writes: a second sweep into the same
    folder is refused while that process lives, and takes a lock left by a process that is
    gone over; the lock is gone after a run."""
    assert not (drop_run / sweep.LOCK_FILE).exists()
    lock = drop_run / sweep.LOCK_FILE
    lock.write_text(json.dumps({"pid": os.getpid(), "host": socket.gethostname()}))
    before = (drop_run / "results.csv").read_bytes()
    rc = cli.main(DROP + ["--out", str(drop_run)])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "being written by another sweep" in err[0], err
    assert (drop_run / "results.csv").read_bytes() == before and lock.exists()
    gone = subprocess.Popen([sys.executable, "-c", "pass"])
    gone.wait()
    lock.write_text(json.dumps({"pid": gone.pid, "host": socket.gethostname()}))
    taken = sweep.acquire_sweep_lock(drop_run)
    assert json.loads(taken.read_text())["pid"] == os.getpid()
    assert "which is gone; taking it over" in capsys.readouterr().err
    taken.unlink()
    fresh = sweep.acquire_sweep_lock(tmp_path / "new")
    assert fresh.parent.is_dir() and fresh.exists()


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
    cfg.write_text('scenario = "drop"\nintegrator = "euler"\ndt = 0.002\nfloor = 0.1\n'
                   'package_path = ["/tmp"]\n')
    rec = definition(["sweep", "--config", str(cfg), "--grid", "stiffness=1:2:2", "--dt",
                      "0.001", "--out", "x"])["settings"]
    assert (rec["integrator"], rec["dt"], rec["floor"], rec["package_path"]) == (
        "euler", 0.001, 0.1, ["/tmp"])  # the command line's --dt wins
    for line, message in (('random = "ten"', "random must be an integer, got str"),
                          ("lhs = 1", "lhs must be true or false, got int"),
                          ("duration = true", "duration must be a number (s), got bool"),
                          ('log = ["stiffness", 3]', "log must be a list of names"),
                          ("grid = 5", "grid must be a table"),
                          ('dt = "fast"', "dt must be a number (s), got str"),
                          ('integrator = "verlet"', "unknown integrator 'verlet'"),
                          ("dt = -1", "--dt must be a finite number > 0")):
        cfg.write_text(f'scenario = "drop"\n{line}\n')
        with pytest.raises(sweep.SweepInputError, match=re.escape(message)):
            definition(["sweep", "--config", str(cfg), "--grid", "stiffness=1:2:2",
                        "--out", "x"])


def test_chunks_and_process_shares_cover_every_rollout_once():
    chunks = sweep.chunks_of(23, 4)
    assert chunks[:2] == [(0, 4), (4, 8)] and chunks[-1] == (20, 23) and len(chunks) == 6
    for count in (1, 2, 3, 4):
        shares = [sweep.process_share(chunks, p, count) for p in range(count)]
        covered = sorted(i for s in shares for a, b in s for i in range(a, b))
        assert covered == list(range(23))
        assert max(map(len, shares)) - min(map(len, shares)) <= 1


def test_chunk_size_from_the_memory_estimate(drop_run):
    program = sweep.build_program(load_mjmodel("humanoid"), definition(DROP + ["--out", "x"]))
    p = dataclasses.replace(program, bytes_per_rollout=10**6)
    n, why = sweep.chunk_size(p, 10_000, 4, 4 * 10**9)
    assert n == 1000 and why == "~1.00 MB per rollout, a quarter of 4.0 GB"
    n, why = sweep.chunk_size(p, 10, 4, 4 * 10**9)
    assert n == 12 and why.endswith("all 10 rollouts fit")  # a multiple of the devices


def test_plots_of_one_and_of_three_parameters(tmp_path):
    rng = np.random.default_rng(0)
    res = {k: rng.uniform(size=12) for k in sweep.METRIC_COLUMNS}
    res["fell"], res["diverged"] = (res["fell"] > 0.5).astype(float), np.zeros(12)
    status = outputs.rollout_status(res)
    one = outputs.plot_sweep(("stiffness",), rng.uniform(size=(12, 1)), res, status,
                             tmp_path, "walk")
    three = outputs.plot_sweep(("stiffness", "com_kp", "noise"), rng.uniform(size=(12, 3)),
                               res, status, tmp_path, "walk")
    assert [q.name for q in one + three] == ["metrics.png", "marginals.png", "parallel.png"]
    assert all(q.stat().st_size > 1000 for q in one + three)


def test_list_params(capsys):
    assert cli.main(["sweep", "--list-params"]) == 0
    out = capsys.readouterr().out
    for name in ("stiffness", "com_kp", "step_length", "mass_scale:BODY", "shove_force",
                 "block_height", "noise"):
        assert f"\n{name} " in out


def test_larger_shoves_fall_more_often(tmp_path):
    """Four walks, 3.5 s (standing, then a step and a half): a shove of 0, 150, 300 or
    450 N sideways for 0.1 s in the first single support. The harder the shove, the
    earlier the fall (the two hardest fall) and the more the CoM leaves its reference. A
    softer swing foot (``swing_kp``, a ``--set`` leaf) changes the walks without
    recompiling."""
    loaded = load_mjmodel("humanoid")
    argv = ["sweep", "--scenario", "walk", "--grid", "shove_force=0:450:4", "--duration",
            "3.5", "--set", "swing_kp=600"]
    out = tmp_path / "walk"
    s = sweep.run_sweep(loaded, definition(argv + ["--out", str(out)]), out, progress=False)
    rows = table(out / "results.csv")
    assert list(rows[0])[2:] == ["status", "diverged_reason", *sweep.METRIC_COLUMNS]
    assert {r["diverged_reason"] for r in rows} == {""}
    fell = [int(r["fell"]) for r in rows]
    assert fell == sorted(fell) and fell[0] == 0 and fell[-1] == 1
    assert s["counts"]["diverged"] == 0 and s["fall_rate"] == np.mean(fell)
    t_fall = [float(r["fall_time"]) for r in rows if r["fell"] == "1"]
    assert t_fall == sorted(t_fall, reverse=True) and len(t_fall) >= 2
    calm = rows[0]
    assert calm["status"] == "ok" and calm["fall_time"] == ""
    assert float(calm["zmp_in_support_fraction"]) > 0.5
    track = [float(r["com_tracking_rms"]) for r in rows]
    assert track[1] > 1.5 * track[0] and track[-1] > track[1]
    traces = sweep.TRACES["walk"]
    soft = tmp_path / "soft"
    sweep.run_sweep(loaded, definition([a.replace("=600", "=300") for a in argv]
                                       + ["--out", str(soft)]), soft, progress=False)
    assert sweep.TRACES["walk"] == traces
    assert table(soft / "results.csv")[0]["com_tracking_rms"] != calm["com_tracking_rms"]


def test_a_gait_value_reaches_the_walk_plan_without_recompiling(tmp_path):
    """Two-step walks of step length 0.10 m and 0.16 m: the plan is built inside the
    program from the swept gait value, and each walk travels in proportion to its step
    length (two steps of length L: about 2 L); other lengths run in the same program."""
    loaded = load_mjmodel("humanoid")
    argv = ["sweep", "--scenario", "walk", "--grid", "step_length=0.10:0.16:2", "--steps", "2"]
    out = tmp_path / "gait"
    s = sweep.run_sweep(loaded, definition(argv + ["--out", str(out)]), out, progress=False)
    rows = table(out / "results.csv")
    assert s["counts"]["ok"] == 2
    for r in rows:
        assert abs(float(r["distance"]) / (2 * float(r["step_length"])) - 1) < 0.05, r
    traces = sweep.TRACES["walk"]
    other = tmp_path / "other"
    sweep.run_sweep(loaded, definition(["sweep", "--scenario", "walk", "--grid",
                                        "step_length=0.13:0.14:2", "--steps", "2",
                                        "--out", str(other)]), other, progress=False)
    assert sweep.TRACES["walk"] == traces


def test_a_walk_chunk_of_256_makes_lapack_calls_of_at_most_eight_matrices():
    """The walk sweep's chunk program vmapped over 256 rollouts (wider than the 128 above
    which one LAPACK call per solve can deadlock XLA's CPU thread pool,
    ``experiments/cpu_vmap_hang_batched_solve.py``) makes no LAPACK call on more than
    ``jaxsim.spd.LAPACK_CHUNK`` matrices: the controller's QP solves, the base's 6 x 6
    solve and the physics step's, in the lowered program."""
    import jax

    from jaxsim import spd

    defn = definition(["sweep", "--scenario", "walk", "--grid", "step_length=0.10:0.16:2",
                       "--steps", "2", "--out", "x"])
    program = sweep.build_program(load_mjmodel("humanoid"), defn)
    values = np.repeat(sweep.program_values(defn)[1][:1], 256, 0)
    chunk = jax.jit(jax.vmap(program.rollout, in_axes=(None, 0, 0)))
    hlo = chunk.lower(program.base, values.astype(program.dtype),
                      np.zeros((256, program.nv), program.dtype)).as_text()
    calls = re.findall(r"custom_call @(lapack_\w+)\(.*?\) .*?: \(tensor<([\dx]*)x\d+x\d+x", hlo)
    assert {name for name, _ in calls} >= {"lapack_spotrf_ffi", "lapack_strsm_ffi"}, calls
    batches = [int(np.prod([int(d) for d in shape.split("x") if d])) for _, shape in calls]
    assert max(batches) <= spd.LAPACK_CHUNK, sorted(set(calls))


# A 0.9 kg four-legged robot on passive hips (no actuators, so its energy can only fall):
# a torso box and four capsule legs, MuJoCo's 10 ms step.
QUADRUPED = """
<mujoco model="small_quadruped">
  <option timestep="0.01"/>
  <worldbody>
    <geom name="floor" type="plane" size="5 5 0.1"/>
    <body name="torso" pos="0 0 0.2">
      <freejoint/>
      <geom type="box" size="0.12 0.06 0.03" mass="0.5"/>
""" + "".join(f"""
      <body name="{leg}" pos="{x} {y} 0">
        <joint name="{leg}_hip" type="hinge" axis="0 1 0" range="-1 1" damping="0.01"/>
        <geom type="capsule" fromto="0 0 0 0 0 -0.12" size="0.012" mass="0.1"/>
      </body>""" for leg, x, y in (("fl", 0.1, 0.07), ("fr", 0.1, -0.07),
                                   ("hl", -0.1, 0.07), ("hr", -0.1, -0.07))) + """
    </body>
  </worldbody>
</mujoco>
"""
QUAD_DROP = ["sweep", "--scenario", "drop", "--grid", "drop_height=0.05:0.05:1", "--duration",
             "1", "--quiet"]


@pytest.fixture(scope="module")
def quadruped(tmp_path_factory):
    path = tmp_path_factory.mktemp("quadruped") / "quadruped.xml"
    path.write_text(QUADRUPED)
    return str(path)


def test_explicit_euler_at_10ms_is_flagged_and_implicit_is_not(quadruped, tmp_path, capsys):
    """The 0.9 kg quadruped dropped 5 cm at its own 10 ms step: explicit Euler is far past
    its stable step (the warning ``simulate`` prints says so) and bounces it up metres
    while every number stays finite; the in-program health check flags each row diverged
    by energy growth. The default integrator (implicit) at the same step is healthy and,
    the robot being passive, ends with less energy than it started with. A saved
    trajectory is a ``tune impedance --reference`` file that says how it was made."""
    from jaxsim import recording

    euler = tmp_path / "euler"
    assert cli.main(QUAD_DROP + ["--model", quadruped, "--integrator", "euler",
                                 "--out", str(euler)]) == 0
    assert "exceeds the stable step" in capsys.readouterr().err
    rows = table(euler / "results.csv")
    (row,) = rows
    assert (row["status"], row["diverged_reason"]) == ("diverged", "energy_growth")
    # finite numbers, yet it bounces metres high with its energy up from ~1 J
    assert float(row["rebound_height"]) > 0.5 and float(row["energy_change"]) > 10
    s = json.loads((euler / "summary.json").read_text())
    assert s["diverged_reasons"] == {"energy_growth": 1} and s["settings"]["dt"] == 0.01
    assert s["settings"]["integrator"] == "euler"
    implicit = tmp_path / "implicit"
    assert cli.main(QUAD_DROP + ["--model", quadruped, "--save-trajectories", "1",
                                 "--out", str(implicit)]) == 0
    assert "stable step" not in capsys.readouterr().err
    (row,) = table(implicit / "results.csv")
    assert (row["status"], row["diverged_reason"]) == ("ok", "")
    assert float(row["energy_change"]) < 0 and float(row["rebound_height"]) < 0.05
    (path,) = json.loads((implicit / "summary.json").read_text())["trajectories"]
    ref = recording.read_recording(path)  # what tune impedance --reference reads
    rec = ref.settings
    assert (rec.integrator, rec.dt, rec.save_dt, rec.precision, rec.command) == (
        "implicit", 0.01, 0.01, "float32", "sweep")
    assert rec.gravity == (0.0, 0.0, -9.81) and rec.model_source == quadruped
    with np.load(path) as f:  # exact: the step index times the step, in float64
        np.testing.assert_array_equal(f["time"], np.arange(1, 101) * 0.01)
    assert ref.time.dtype == np.float64 and len(ref.time) == 100
    assert rec.raw["sweep_values"] == {"drop_height": 0.05}


def test_float64_rows_do_not_depend_on_the_chunk_size(quadruped, tmp_path):
    """In float64 a sweep's rows are the same whether its four rollouts (the quadruped
    dropped from noisy starts, its legs splaying and its body sliding centimetres) run in
    chunks of 3 (the last padded) or in one chunk of 4; the table keeps every float64
    digit, and chunks.json records the chunk size and precision."""
    loaded = load_mjmodel(quadruped)
    argv = ["sweep", "--scenario", "drop", "--model", quadruped, "--grid", "noise=0:0.75:4",
            "--duration", "0.5", "--dt", "0.002", "--x64"]
    tables = []
    for size in (3, 4):
        out = tmp_path / f"chunks{size}"
        s = sweep.run_sweep(loaded, definition(argv + ["--out", str(out)]), out,
                            progress=False, chunk=size)
        assert s["chunk_size"] == size and s["settings"]["precision"] == "float64"
        assert json.loads((out / "chunks.json").read_text())["precision"] == "float64"
        tables.append(table(out / "results.csv"))
    a, b = tables
    assert [r["status"] for r in a] == [r["status"] for r in b] == ["ok"] * 4
    assert len({r["distance"] for r in a}) == 4
    for col in sweep.METRICS["drop"]:
        x = np.array([float(r[col] or "nan") for r in a])
        y = np.array([float(r[col] or "nan") for r in b])
        np.testing.assert_allclose(x, y, rtol=1e-12, atol=1e-15, err_msg=col)
    # 17 significant digits: the float64 values themselves, not a float32 rounding
    assert len(a[-1]["max_penetration"].replace(".", "").lstrip("0")) > 9


def test_sweep_takes_simulates_settings_flags(quadruped):
    """``sweep`` reads the settings flags of ``simulate`` into one RunSettings, with its
    defaults (implicit, the model's step): the definition records them, and the drop's
    program runs with them (its settings record says the step, the integrator, the added
    floor and the welded base)."""
    argv = ["sweep", "--scenario", "drop", "--model", quadruped, "--grid",
            "noise=0:0.1:2", "--out", "x"]
    d = definition(argv)
    assert d["settings"]["integrator"] == "implicit" and d["settings"]["dt"] is None
    d = definition(argv + ["--dt", "0.002", "--integrator", "rk4", "--floor", "-0.1",
                           "--fixed-base", "--clamp-initial-pose", "--package-path", "/tmp"])
    rec = d["settings"]
    assert (rec["dt"], rec["integrator"], rec["floor"], rec["fixed_base"],
            rec["clamp_initial_pose"], rec["package_path"]) == (0.002, "rk4", -0.1, True,
                                                                True, ["/tmp"])
    floorless = Path(quadruped).with_name("floorless.xml")
    floorless.write_text(QUADRUPED.replace('<geom name="floor" type="plane" size="5 5 0.1"/>',
                                           ""))
    d = definition([str(floorless) if a == quadruped else a for a in argv] + [
        "--dt", "0.002", "--integrator", "rk4", "--floor", "-0.1", "--fixed-base"])
    program = sweep.build_program(settings.load(sweep.run_settings(d), str(floorless)), d)
    assert (program.record["dt"], program.record["integrator"], program.record["floor"],
            program.record["fixed_base"]) == (0.002, "rk4", -0.1, True)


@pytest.mark.parametrize("extra, message", [
    (["--integrator", "implicit"], "--integrator: the walk scenario runs the walking"),
    (["--dt", "0.002"], "--dt: the walk scenario runs the walking"),
    (["--floor", "0"], "--floor: the walk scenario"),
    (["--dt", "nan"], "--dt"),
])
def test_walk_refuses_other_physics(extra, message, tmp_path, capsys):
    """Walk and push run the walking controller's physics: a physics flag is one line,
    exit 2, nothing written."""
    out = tmp_path / "out"
    rc = cli.main(["sweep", "--scenario", "walk", "--grid", "shove_force=0:1:2", *extra,
                   "--out", str(out)])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and message in err[-1], err
    assert not out.exists()


def test_size_guards_name_the_estimate_and_the_limit(drop_run, tmp_path):
    """Before anything is written: saved trajectories larger than half the host memory,
    and a requested chunk larger than half the device's memory, are refused naming the
    estimate and the limit."""
    defn = definition(DROP + ["--out", "x", "--save-trajectories", "2"])
    program = sweep.build_program(load_mjmodel("humanoid"), defn)
    out = tmp_path / "out"
    need = sweep.memory_estimate(program, defn, 4)
    assert need["trajectory_files"] == 2 * need["trajectory"] > 0
    assert need["chunk"] == 4 * program.bytes_per_rollout
    huge = dataclasses.replace(program, trajectory_bytes=sim.available_host_bytes())
    with pytest.raises(sweep.SweepInputError, match=r"needs ~.* GB of host memory .* the "
                       r"limit is half of the .* GB available"):
        sweep.check_sweep_fits(huge, defn, out, None, "cpu", 0)
    with pytest.raises(sweep.SweepInputError, match=r"--chunk-size 4: ~.* GB of device "
                       r"memory; the limit is half of the device's"):
        sweep.check_sweep_fits(program, defn, out, 4, "gpu", program.bytes_per_rollout)
    sweep.check_sweep_fits(program, defn, out, 4, "gpu", 10**10)
    assert not out.exists()


def test_maps_have_units_log_axes_and_say_when_they_are_constant():
    """A stiffness (log grid) × damping map: units on both axes and the colour bar, a log
    x axis with the cells centred on the grid points, and, for a metric that is the same
    everywhere, a colour bar saying so instead of a gradient."""
    x = np.array([(k, d) for k in (1e4, 1e5, 1e6) for d in (100.0, 200.0)])
    varying = outputs.map_figure(("stiffness", "damping"), x, x[:, 0] * 1e-9,
                                 "max_penetration", log=("stiffness",))
    ax, bar = varying.axes
    assert ax.get_xscale() == "log" and ax.get_yscale() == "linear"
    assert ax.get_xlabel() == "stiffness [N/m]" and ax.get_ylabel() == "damping [N s/m]"
    assert bar.get_ylabel() == "max_penetration [m]"
    mesh = ax.collections[0]
    edges = np.unique(mesh.get_coordinates()[..., 0])
    assert np.allclose(np.sqrt(edges[1:] * edges[:-1]), [1e4, 1e5, 1e6])  # log centred
    constant = outputs.map_figure(("stiffness", "damping"), x, np.zeros(6), "fall_rate",
                                  log=("stiffness",))
    bar = constant.axes[1]
    assert [t.get_text() for t in bar.get_yticklabels()] == [
        "constant: 0 share of rollouts"]
