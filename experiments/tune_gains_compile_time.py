"""How long does a short ``jaxsim tune gains`` take from a cold and from a warm compilation
cache, and which programs does it compile, how often, for how long?

    python -m experiments.tune_gains_compile_time [--repeats 3] [--checkout DIR]
        [--label NAME] [--note TEXT] [--cold-only] [--out experiments/results/cpu]
    python -m experiments.tune_gains_compile_time --from-log STDERR.txt --label NAME --note TEXT

Each repeat runs, in a subprocess, exactly

    python -m jaxsim tune gains --iterations 2 --train 2 --heldout 2 --out DIR

first with an empty persistent compilation cache (a fresh folder given by
``JAXSIM_COMPILE_CACHE``: the **cold** run), then again with the cache that run filled (the
**warm** run; a fresh ``DIR`` each time, so nothing is resumed). Every run sets
``JAX_LOG_COMPILES=1``; its stderr is parsed into one row per jitted function: how many
times it was traced, lowered and compiled and the seconds each took (JAX's own "Finished
tracing / jaxpr to MLIR module conversion / XLA compilation" lines; on a warm run the
compilation seconds are the cache reads). The run's wall time, its summary's ``compile_s``
and ``run_s`` (absent from checkouts that do not write them), the training and held-out
losses (a fixed seed: every repeat must give the same ones) and ``os.getloadavg()`` before
and after (the machine may be shared) are kept for every repeat. ``--checkout DIR`` times
another checkout of jaxsim (its folder goes first on ``PYTHONPATH``), e.g. an older commit
for a before/after comparison; ``--from-log`` keeps the compile table of a saved stderr of
the command instead of running it.

Writes ``OUT/tune-gains-compile-time.json``: one entry per ``--label`` (default
``current``; an existing file keeps its other labels), each with the exact command, the
checkout's commit, every repeat, and the mean and sd of the cold and warm wall times.
"""

from __future__ import annotations

import argparse
import collections
import json
import os
import platform
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

COMMAND = ["-m", "jaxsim", "tune", "gains", "--iterations", "2", "--train", "2",
           "--heldout", "2"]
LOG_LINE = re.compile(r"^Finished (?:tracing (?P<trace>\S+) for jit|jaxpr to MLIR module "
                      r"conversion (?P<lower>.+?)|XLA compilation of (?P<compile>.+?)) in "
                      r"(?P<seconds>[0-9.eE+-]+) sec")


def compile_table(stderr: str) -> list[dict]:
    """One row per jitted function from a ``JAX_LOG_COMPILES=1`` stderr: ``function``,
    ``{trace,lower,compile}_count`` and ``{trace,lower,compile}_s`` (sums), sorted by
    total seconds, largest first."""
    rows = collections.defaultdict(lambda: {f"{k}_{u}": 0 if u == "count" else 0.0
                                            for k in ("trace", "lower", "compile")
                                            for u in ("count", "s")})
    for line in stderr.splitlines():
        m = LOG_LINE.match(line)
        if not m:
            continue
        kind = next(k for k in ("trace", "lower", "compile") if m[k])
        name = f"jit({m[kind]})" if kind == "trace" else m[kind]
        rows[name][f"{kind}_count"] += 1
        rows[name][f"{kind}_s"] += float(m["seconds"])
    table = [{"function": name, **row} for name, row in rows.items()]
    return sorted(table, key=lambda r: -(r["trace_s"] + r["lower_s"] + r["compile_s"]))


def one_run(python: str, env: dict, out_dir: Path, checkout: Path) -> dict:
    """Run the command once into ``out_dir`` from the folder ``checkout`` (``python -m``
    imports the working directory's ``jaxsim`` first); its wall time, load, summary figures
    and compile table."""
    cmd = [python, *COMMAND, "--out", str(out_dir)]
    load_before = os.getloadavg()
    t0 = time.perf_counter()
    r = subprocess.run(cmd, env=env, cwd=checkout, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    row = {"command": " ".join(["python", *COMMAND, "--out", "DIR"]), "returncode": r.returncode,
           "wall_s": wall, "loadavg_before": load_before, "loadavg_after": os.getloadavg()}
    if r.returncode != 0:
        row["stderr_tail"] = r.stderr[-3000:]
        return row
    summary = json.loads((out_dir / "summary.json").read_text())
    row.update({k: summary.get(k) for k in ("compile_s", "run_s", "task_build_s",
                                            "wall_time_s", "losses", "heldout_loss_initial",
                                            "heldout_loss_final")})
    row["announced"] = [ln for ln in r.stderr.splitlines() if ln.startswith("jaxsim: compiling")]
    table = compile_table(r.stderr)
    row["compile_table"] = table
    row["logged_s"] = {k: sum(t[f"{k}_s"] for t in table) for k in ("trace", "lower", "compile")}
    return row


def mean_sd(xs) -> dict:
    xs = [x for x in xs if x is not None]
    return {"mean": statistics.fmean(xs) if xs else None,
            "sd": statistics.stdev(xs) if len(xs) > 1 else None, "n": len(xs)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--checkout", default=str(Path(__file__).resolve().parents[1]))
    ap.add_argument("--label", default="current")
    ap.add_argument("--note", default="", help="what the checkout is (kept in the JSON)")
    ap.add_argument("--cold-only", action="store_true")
    ap.add_argument("--out", default="experiments/results/cpu")
    ap.add_argument("--from-log", metavar="FILE", help="instead of running, keep the compile "
                    "table of a saved JAX_LOG_COMPILES=1 stderr of the command (with --note "
                    "saying how it was made)")
    args = ap.parse_args(argv)
    if args.from_log:
        return keep(args.out, args.label, {
            "command": "python " + " ".join(COMMAND) + " --out DIR", "note": args.note,
            "compile_table": compile_table(Path(args.from_log).read_text())})
    checkout = Path(args.checkout).resolve()
    env = {k: v for k, v in os.environ.items()
           if k not in ("JAX_COMPILATION_CACHE_DIR", "XLA_FLAGS", "JAXSIM_COMPILE_CACHE")}
    env["PYTHONPATH"] = os.pathsep.join([str(checkout), *filter(None, [env.get("PYTHONPATH")])])
    env["JAX_LOG_COMPILES"] = "1"
    commit = subprocess.run(["git", "-C", str(checkout), "rev-parse", "HEAD"],
                            capture_output=True, text=True).stdout.strip() or None
    repeats = []
    with tempfile.TemporaryDirectory(prefix="tune-gains-compile-") as tmp:
        for i in range(args.repeats):
            cache = Path(tmp) / f"cache{i}"
            # XDG_CACHE_HOME too: a checkout that does not read JAXSIM_COMPILE_CACHE=PATH
            # keeps its cache in the user cache folder, which must be empty for a cold run
            run_env = {**env, "JAXSIM_COMPILE_CACHE": str(cache), "XDG_CACHE_HOME": str(cache)}
            rep = {"cold": one_run(sys.executable, run_env, Path(tmp) / f"cold{i}", checkout)}
            if not args.cold_only:
                rep["warm"] = one_run(sys.executable, run_env, Path(tmp) / f"warm{i}",
                                      checkout)
            repeats.append(rep)
            print(json.dumps({k: {q: v.get(q) for q in ("wall_s", "compile_s", "run_s",
                                                        "returncode")}
                              for k, v in rep.items()}), flush=True)
    entry = {"command": "python " + " ".join(COMMAND) + " --out DIR",
             "environment": "JAXSIM_COMPILE_CACHE=XDG_CACHE_HOME=<fresh folder per repeat> "
                            "JAX_LOG_COMPILES=1; XLA_FLAGS unset; run from the checkout",
             "checkout": str(checkout), "commit": commit, "note": args.note,
             "experiment_command": " ".join(["python", "-m", "experiments.tune_gains_compile_time",
                                             *(argv if argv is not None else sys.argv[1:])]),
             "machine": {"platform": platform.platform(), "processor": platform.processor(),
                         "cpus": os.cpu_count(), "python": platform.python_version()},
             "repeats": repeats}
    for kind in ("cold", "warm"):
        runs = [r[kind] for r in repeats if kind in r]
        entry[kind] = {q: mean_sd([r.get(q) for r in runs]) for q in ("wall_s", "compile_s",
                                                                      "run_s")}
    keep(args.out, args.label, entry)
    return 0 if all(r[k]["returncode"] == 0 for r in repeats for k in r) else 1


def keep(out_dir, label: str, entry: dict) -> int:
    """Store ``entry`` under ``label`` in ``out_dir/tune-gains-compile-time.json`` (other
    labels kept)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    path = out / "tune-gains-compile-time.json"
    data = json.loads(path.read_text()) if path.exists() else {}
    data[label] = entry
    path.write_text(json.dumps(data, indent=2) + "\n")
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
