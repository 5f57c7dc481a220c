"""Timing, compilation and the environment record of every benchmark: warm-up, then the
median of repeated calls with ``jax.block_until_ready``; ahead-of-time compilation (in
threads); XLA's cost and memory analysis; a device profile by kernel."""

from __future__ import annotations

import datetime
import os
import platform
import statistics
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

def _version(dist: str):
    try:
        from importlib.metadata import version

        return version(dist)
    except Exception:  # noqa: BLE001
        return None


def _nvidia_smi() -> dict | None:
    try:
        out = subprocess.run(
            ["nvidia-smi", ("--query-gpu=name,driver_version,memory.total,clocks.max.sm,"
                            "power.limit"), "--format=csv,noheader"], capture_output=True,
            text=True, timeout=20, check=False)
    except (OSError, subprocess.TimeoutExpired):
        return None
    if out.returncode != 0:
        return None
    line = out.stdout.strip().splitlines()[0] if out.stdout.strip() else ""
    keys = ("name", "driver", "memory_total", "max_sm_clock", "power_limit")
    return dict(zip(keys, [s.strip() for s in line.split(",")]))


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def environment(command: str | None = None) -> dict:
    """Hardware and software of this process: device, driver, versions, CPU, load, date."""
    import jax

    dev = jax.devices()[0]
    env = {
        "date": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
        "command": command if command is not None else " ".join(sys.argv),
        "platform": dev.platform,
        "device": getattr(dev, "device_kind", str(dev)),
        "device_count": jax.device_count(),
        "jax": jax.__version__,
        "jaxlib": _version("jaxlib"),
        "mujoco": _version("mujoco"),
        "mujoco_mjx": _version("mujoco-mjx"),
        "pinocchio": _version("pin"),
        "optax": _version("optax"),
        "scipy": _version("scipy"),
        "numpy": np.__version__,
        "python": platform.python_version(),
        "cpu": _cpu_model(),
        "cpu_count": os.cpu_count(),
        "loadavg": list(os.getloadavg()) if hasattr(os, "getloadavg") else None,
        "x64": bool(jax.config.jax_enable_x64),
        "matmul_precision": str(jax.config.jax_default_matmul_precision),
        "xla_flags": os.environ.get("XLA_FLAGS", ""),
    }
    if dev.platform == "gpu":
        env["nvidia_smi"] = _nvidia_smi()
    return env


def _block(x):
    import jax

    return jax.block_until_ready(x)


def time_calls(fn, args, *, min_repeats: int = 3, max_repeats: int = 50,
               budget_s: float = 2.0) -> dict:
    """Time ``fn(*args)``: a first call (compiles a ``jax.jit`` function), a warm-up call, then
    repeats while they fit ``budget_s`` (between ``min_repeats`` and ``max_repeats``).

    Returns ``first_s``, ``median_s``, ``min_s``, ``repeats``, ``times_s`` and
    ``compile_s = first_s - median_s``."""
    t0 = time.perf_counter()
    _block(fn(*args))
    first = time.perf_counter() - t0
    t0 = time.perf_counter()
    _block(fn(*args))
    warm = time.perf_counter() - t0
    n = int(min(max_repeats, max(min_repeats, budget_s / max(warm, 1e-9))))
    times = []
    for _ in range(n):
        t0 = time.perf_counter()
        _block(fn(*args))
        times.append(time.perf_counter() - t0)
    med = statistics.median(times)
    return {"first_s": first, "median_s": med, "min_s": min(times), "repeats": n,
            "times_s": times, "compile_s": first - med}


def compile_aot(jobs: list, threads: int = 1) -> list:
    """Ahead-of-time compile ``jobs`` = [(jitted_fn, args)]: lower each in this thread, then
    compile in ``threads`` threads (XLA compiles outside the GIL). Returns
    ``[(compiled, compile_s)]``; compile times overlap (and so are inflated) when threads > 1."""
    lowered = []
    for fn, args in jobs:
        t0 = time.perf_counter()
        low = fn.lower(*args)
        lowered.append((low, time.perf_counter() - t0))

    def one(item):
        low, lower_s = item
        t0 = time.perf_counter()
        c = low.compile()
        return c, lower_s + time.perf_counter() - t0

    if threads > 1 and len(lowered) > 1:
        with ThreadPoolExecutor(max_workers=threads) as ex:
            return list(ex.map(one, lowered))
    return [one(item) for item in lowered]


def time_compiled(fn, args, *, budget_s: float = 2.0, min_repeats: int = 3) -> tuple:
    """Compile ``fn`` (a ``jax.jit`` function) ahead of time for ``args`` and time it.

    Returns ``(compiled, timing)`` with timing as :func:`time_calls` plus ``lower_compile_s``;
    ``compile_s`` is ``lower + compile + first execution - steady call``, i.e. the first
    call minus a steady call of the jitted function, measured with one compilation."""
    t0 = time.perf_counter()
    c = fn.lower(*args).compile()
    lc = time.perf_counter() - t0
    t = time_calls(c, args, budget_s=budget_s, min_repeats=min_repeats)
    t["lower_compile_s"] = lc
    t["compile_s"] = lc + t["first_s"] - t["median_s"]
    return c, t


def cost_of(compiled) -> dict:
    """XLA's flop / byte estimate and the memory plan of a compiled executable."""
    out = {}
    try:
        ca = compiled.cost_analysis()
        if isinstance(ca, (list, tuple)):
            ca = ca[0] if ca else {}
        out["flops"] = float(ca.get("flops", float("nan")))
        out["bytes_accessed"] = float(ca.get("bytes accessed", float("nan")))
    except Exception:  # noqa: BLE001
        pass
    try:
        ma = compiled.memory_analysis()
        out["temp_bytes"] = int(ma.temp_size_in_bytes)
        out["argument_bytes"] = int(ma.argument_size_in_bytes)
        out["output_bytes"] = int(ma.output_size_in_bytes)
    except Exception:  # noqa: BLE001
        pass
    return out


def hlo_kernel_counts(compiled) -> dict:
    """Rough launch count of a compiled executable: ``fusion`` and ``custom-call``
    instructions (cuBLAS/cuSOLVER calls on GPU) and while loops in its optimised HLO, and the
    custom-call targets."""
    try:
        text = compiled.as_text()
    except Exception:  # noqa: BLE001
        return {}
    import re

    lines = [ln for ln in text.splitlines() if " = " in ln]
    targets = sorted(set(re.findall(r'custom_call_target="([^"]+)"', text)))
    return {"fusion": sum(" fusion(" in ln for ln in lines),
            "custom_call": sum(" custom-call(" in ln for ln in lines),
            "while": sum(" while(" in ln for ln in lines),
            "custom_call_targets": targets}


def kernel_profile(fn, args, *, calls: int = 5, top: int = 30) -> dict:
    """Device-side time by kernel of ``fn(*args)`` (already compiled and warm), from a
    ``jax.profiler`` trace of ``calls`` calls: for each line of the device planes (GPU:
    CUDA streams and "XLA Ops"), the ``top`` event names by total time (ns per call) with
    their launch counts per call, and the line's total. Empty on platforms whose trace has
    no device plane (CPU)."""
    import glob
    import tempfile

    import jax

    d = tempfile.mkdtemp(prefix="jaxsim-trace-")
    _block(fn(*args))
    with jax.profiler.trace(d):
        for _ in range(calls):
            _block(fn(*args))
    files = glob.glob(f"{d}/**/*.xplane.pb", recursive=True)
    if not files:
        return {}
    pdata = jax.profiler.ProfileData.from_file(files[0])
    out = {}
    for plane in pdata.planes:
        if not plane.name.startswith("/device:"):
            continue
        for line in plane.lines:
            agg = {}
            for ev in line.events:
                t, n = agg.get(ev.name, (0.0, 0))
                agg[ev.name] = (t + ev.duration_ns, n + 1)
            if not agg:
                continue
            rows = sorted(agg.items(), key=lambda kv: -kv[1][0])
            total = sum(t for t, _ in agg.values())
            out[f"{plane.name} {line.name}"] = {
                "total_ns_per_call": total / calls,
                "events_per_call": sum(n for _, n in agg.values()) / calls,
                "top": [{"name": k[:160], "ns_per_call": t / calls, "count_per_call": n / calls}
                        for k, (t, n) in rows[:top]]}
    return out


def device_memory() -> dict | None:
    """``memory_stats()`` of the first device (None on CPU): bytes in use and peak."""
    import jax

    try:
        ms = jax.devices()[0].memory_stats()
    except Exception:  # noqa: BLE001
        return None
    if not ms:
        return None
    return {k: int(ms[k]) for k in ("bytes_in_use", "peak_bytes_in_use", "bytes_limit")
            if k in ms}


def platform_kind() -> str:
    import jax

    return jax.devices()[0].platform
