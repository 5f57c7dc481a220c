"""Running tables (each in this process, or several each in its own process) and the
``jaxsim bench`` command."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from jaxsim.bench.timing import environment
from jaxsim.bench.gradients import table_compile_grad_mjx, table_compile_grad_ours
from jaxsim.bench.kernels import table_kernels
from jaxsim.bench.markdown import blocks, report, rerender
from jaxsim.bench.standing import table_standing
from jaxsim.bench.throughput import (MJX_VARIANTS, table_throughput_mjx,
                                     table_throughput_ours, table_walking)
from jaxsim.errors import InputError

TABLES = ("standing", "throughput-ours", "throughput-mjx", "kernels", "compile-grad-ours",
          "compile-grad-mjx", "walking")


TABLE_FUNCTIONS = {
    "standing": table_standing,
    "throughput-ours": table_throughput_ours,
    "throughput-mjx": table_throughput_mjx,
    "kernels": table_kernels,
    "compile-grad-ours": table_compile_grad_ours,
    "compile-grad-mjx": table_compile_grad_mjx,
    "walking": table_walking,
}


def run_table(name: str, out_dir=None, command: str | None = None, **kwargs) -> dict:
    """Run one table in this process; add the environment; write ``out_dir/NAME.json``."""
    if name not in TABLE_FUNCTIONS:
        raise InputError(f"unknown table {name!r}: use one of {', '.join(TABLES)}")
    t0 = time.perf_counter()
    load0 = list(os.getloadavg()) if hasattr(os, "getloadavg") else None
    result = TABLE_FUNCTIONS[name](**kwargs)
    result["env"] = environment(command)
    result["env"]["loadavg_start"] = load0
    result["wall_s"] = time.perf_counter() - t0
    if out_dir is not None:
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        (out / f"{name}.json").write_text(json.dumps(result, indent=1, default=_json_default))
    return result


def _json_default(x):
    if isinstance(x, (np.floating, np.integer)):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    return str(x)


def run_tables(names, out_dir, extra_args=(), timeout_s: float | None = None,
               python: str | None = None, total_s: float | None = None) -> dict:
    """Run each table in its own process (``python -m jaxsim bench --table NAME --out DIR``);
    a table that fails or times out is reported and the others still run. ``timeout_s``
    limits each table, ``total_s`` all of them (a table is skipped when under 20 s is
    left)."""
    status = {}
    start = time.perf_counter()
    for name in names:
        cmd = [python or sys.executable, "-m", "jaxsim", "bench", "--table", name,
               "--out", str(out_dir), *extra_args]
        limit = timeout_s
        if total_s is not None:
            left = total_s - (time.perf_counter() - start)
            if left < 20:
                status[name] = {"rc": "skipped (total time)", "wall_s": 0.0}
                print(f"== table {name}: skipped, {left:.0f} s left", flush=True)
                continue
            limit = left if limit is None else min(limit, left)
        t0 = time.perf_counter()
        try:
            rc = subprocess.run(cmd, timeout=limit, check=False).returncode
        except subprocess.TimeoutExpired:
            rc = "timeout"
        status[name] = {"rc": rc, "wall_s": time.perf_counter() - t0}
        print(f"== table {name}: rc={rc} in {status[name]['wall_s']:.0f} s", flush=True)
    return status


def _table_kwargs(name: str, args) -> dict:
    """Keyword arguments of table ``name`` from the ``jaxsim bench`` flags."""
    try:
        batches = tuple(int(b) for b in args.batches.split(",")) if args.batches else None
    except ValueError:
        batches = ()
    if batches == () or (batches and min(batches) < 1):
        raise InputError(f"--batches must be comma-separated positive integers, "
                         f"got {args.batches!r}")
    budget = args.budget
    if args.quick:  # smoke run: tiny batches, few steps, one repeat's worth of budget
        batches = batches or (1, 2)
        budget = min(budget, 0.05)
    steps = args.steps or (5 if args.quick else None)
    per_batch = {b: steps for b in batches} if (steps and batches) else None
    first = batches[-1] if batches else None
    if name in ("throughput-ours", "throughput-mjx"):
        kw = {"batches": batches, "steps": per_batch, "threads": args.threads,
              "budget_s": budget}
        if name == "throughput-ours" and (args.models or args.quick):
            kw["models"] = tuple(args.models.split(",")) if args.models else ("humanoid",)
        if name == "throughput-mjx" and args.mjx_variants:
            variants = tuple(args.mjx_variants.split(","))
            bad = [v for v in variants if v not in MJX_VARIANTS]
            if bad:
                raise InputError(f"unknown --mjx-variants {', '.join(bad)}: use "
                                 f"{', '.join(MJX_VARIANTS)}")
            kw["variants"] = variants
        return kw
    if name == "kernels":
        return {"batches": batches, "budget_s": budget}
    if name == "standing":
        seconds = args.seconds or (0.02 if args.quick else 1.0)
        kw = {"batches": batches, "budget_s": budget, "seconds": seconds,
              "long_seconds": 2 * seconds if args.quick else 10 * seconds}
        if args.models:
            kw["models"] = tuple(args.models.split(","))
        return kw
    if name == "compile-grad-ours":
        kw = {"batch": first, "n_steps": steps or 100, "budget_s": budget}
        if args.quick:
            kw["checkpoints"] = ("step",)
        return kw
    if name == "compile-grad-mjx":
        return {"batch": first, "n_steps": steps or 100, "budget_s": budget,
                "gradient": not args.no_mjx_gradient}
    if name == "walking":
        return {"batches": batches, "steps": per_batch, "threads": args.threads,
                "budget_s": budget}
    return {}


def report_into(doc: Path) -> int:
    """Re-render the marked tables of the markdown file ``doc`` in place (:func:`rerender`,
    JSON paths relative to the current folder); print which blocks changed."""
    if not doc.is_file():
        raise InputError(f"--report: no such markdown file: {doc}")
    text = doc.read_text()
    found = blocks(text)
    if not found:
        raise InputError(f"--report: {doc} has no marked tables")
    missing = [p for _, paths, _ in found for p in paths if not Path(p).is_file()]
    if missing:
        raise InputError(f"--report: {doc} names JSON that does not exist: {missing[0]}")
    new = rerender(text)
    changed = sum(a[2] != b[2] for a, b in zip(found, blocks(new)))
    if new != text:
        doc.write_text(new)
    print(f"{doc}: {len(found)} tables, {changed} re-rendered with changes")
    return 0


def bench_command(args) -> int:
    """``jaxsim bench``: one table in this process, several each in its own process."""
    if args.report is True:
        print(report(args.out), end="")
        return 0
    if args.report:
        return report_into(Path(args.report))
    names = args.table or ["all"]
    if "all" in names:
        names = [t for t in TABLES]
    for n in names:
        if n not in TABLE_FUNCTIONS:
            raise InputError(f"unknown table {n!r}: use one of {', '.join(TABLES)} or all")
    for n in names:  # every table's flags checked here, before any table starts
        _table_kwargs(n, args)
    if len(names) == 1:
        flags = sys.argv[1:]  # after "bench" (jaxsim) or after the program's name
        flags = flags[1:] if flags[:1] == ["bench"] else flags
        run_table(names[0], args.out, command="jaxsim bench " + " ".join(flags),
                  **_table_kwargs(names[0], args))
        print(f"wrote {Path(args.out) / (names[0] + '.json')}")
        return 0
    passthrough = []
    for flag, value in (("--batches", args.batches), ("--steps", args.steps),
                        ("--threads", args.threads), ("--budget", args.budget),
                        ("--seconds", args.seconds)):
        if value is not None:
            passthrough += [flag, str(value)]
    if args.quick:
        passthrough.append("--quick")
    if args.no_mjx_gradient:
        passthrough.append("--no-mjx-gradient")
    for flag, value in (("--models", args.models), ("--mjx-variants", args.mjx_variants)):
        if value:
            passthrough += [flag, value]
    status = run_tables(names, args.out, passthrough, timeout_s=args.timeout,
                        total_s=args.total)
    print("status: " + json.dumps(status))
    print(report(args.out), end="")
    return 0 if all(s["rc"] == 0 for s in status.values()) else 1
