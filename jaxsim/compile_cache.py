"""JAX's persistent compilation cache for jaxsim's command line, and the command's
compile-time clock.

Most of a short ``jaxsim`` job is XLA compiling its programs. With the cache on, a program
compiled once (for the same model shapes, options, jaxlib and device) is read back from disk
by the next command instead of compiled again. JAX keys each entry by the program's HLO, the
compile options and the backend, so a changed model, flag or jaxsim version compiles afresh
and never reads a stale program.

Where (:func:`folder`): ``JAXSIM_COMPILE_CACHE=PATH`` when set to a path, else
``JAX_COMPILATION_CACHE_DIR`` when the user sets it (JAX reads it itself), else
``$XDG_CACHE_HOME/jaxsim/xla`` (``~/.cache/jaxsim/xla``). Off with ``JAXSIM_COMPILE_CACHE=0``
or the command's ``--no-compile-cache``. Only programs that took at least
:data:`MIN_COMPILE_S` to compile are stored; the folder is not pruned (deleting it is always
safe: programs are then compiled again). ``jaxsim bench`` leaves the cache off (its tables
time the compilation). Library users call :func:`enable` themselves (importing jaxsim
changes no JAX setting).

The clock (:func:`start_clock`, :func:`timings`) adds up the wall time JAX spends tracing,
lowering and compiling programs (or reading them back from the cache), from JAX's own
compile-time events, so that a command's summary says how much of its time was
compilation (``compile_s``) and how much was the work itself (``run_s``). While it runs, a
program whose compilation takes longer than :data:`ANNOUNCE_AFTER_S` is announced on
stderr (``jaxsim: compiling jit(name) … (cached for next time)``); a program read back
from the cache comes within that time and is not announced.
"""

from __future__ import annotations

import os
import sys
import threading
import time
from pathlib import Path

MIN_COMPILE_S = 0.5
"""Programs compiled faster than this (s) are not written to the cache."""
ANNOUNCE_AFTER_S = 5.0
"""A compilation still running after this long (s) is announced on stderr. Reading a
program back from the cache takes less (the largest, ``tune gains``' gradient program, is
read in a few seconds on a busy 2-core CPU: ``experiments/tune_gains_compile_time.py``);
the compilations worth announcing take tens of seconds to minutes there."""

_TRACE_EVENT = "/jax/core/compile/jaxpr_trace_duration"
_LOWER_EVENT = "/jax/core/compile/jaxpr_to_mlir_module_duration"
_COMPILE_EVENT = "/jax/core/compile/backend_compile_duration"
"""JAX's compile-time events (``jax.monitoring``): each reports a duration when it ends;
the XLA compilation (or cache read) of a program starts right after its lowering ends."""


def default_dir() -> Path:
    """``$XDG_CACHE_HOME/jaxsim/xla``, or ``~/.cache/jaxsim/xla``."""
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "jaxsim" / "xla"


def folder() -> Path | None:
    """The cache folder the environment asks for (module docstring), ``None`` when
    ``JAXSIM_COMPILE_CACHE=0``."""
    choice = os.environ.get("JAXSIM_COMPILE_CACHE", "").strip()
    if choice == "0":
        return None
    if choice and choice != "1":
        return Path(choice).expanduser()
    user = os.environ.get("JAX_COMPILATION_CACHE_DIR")
    return Path(user) if user else default_dir()


def enable() -> Path | None:
    """Turn JAX's persistent compilation cache on in :func:`folder`; returns the folder in
    use, or ``None`` when the cache is off or the folder cannot be created (then every
    program compiles as without the cache)."""
    where = folder()
    if where is None:
        return None
    import jax

    try:
        where.mkdir(parents=True, exist_ok=True)
    except OSError:
        return None
    jax.config.update("jax_compilation_cache_dir", str(where))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", MIN_COMPILE_S)
    _STATE["cache"] = where
    return where


_STATE: dict = {"start": None, "spans": [], "cache": None, "pending": {},
                "lock": threading.Lock()}


def _on_duration(event: str, duration: float, **kwargs) -> None:
    if event not in (_TRACE_EVENT, _LOWER_EVENT, _COMPILE_EVENT):
        return
    end, thread = time.perf_counter(), threading.get_ident()
    with _STATE["lock"]:
        _STATE["spans"].append((end - float(duration), end))
        pending = _STATE["pending"].pop(thread, None)  # this thread's compilation ended
    if pending is not None:
        pending.cancel()
    if event == _LOWER_EVENT:  # this thread's XLA compilation (or cache read) starts now
        name = str(kwargs.get("fun_name", "a program"))
        note = "cached for next time" if _STATE["cache"] is not None else "compile cache off"
        timer = threading.Timer(ANNOUNCE_AFTER_S, _announce, (f"compiling {name} … ({note})",))
        timer.daemon = True
        with _STATE["lock"]:
            _STATE["pending"][thread] = timer
        timer.start()


def _announce(line: str) -> None:
    print(f"jaxsim: {line}", file=sys.stderr, flush=True)


def start_clock() -> None:
    """Start the command's clock (module docstring): :func:`timings` counts from here.
    Called once per process (the ``jaxsim`` command calls it before its work); a second
    call restarts the count."""
    import jax

    with _STATE["lock"]:
        first = _STATE["start"] is None
        _STATE["start"], _STATE["spans"] = time.perf_counter(), []
    if first:
        jax.monitoring.register_event_duration_secs_listener(_on_duration)


def compile_seconds(spans) -> float:
    """Wall time (s) covered by the union of the ``(start, end)`` intervals ``spans``
    (nested events, such as a jitted function traced inside another's tracing, count
    once)."""
    total, reach = 0.0, -float("inf")
    for a, b in sorted(spans):
        if b > reach:
            total += b - max(a, reach)
            reach = b
    return total


def timings() -> dict:
    """``{"compile_s", "run_s"}`` since :func:`start_clock`: the wall time (s) JAX spent
    tracing, lowering and compiling (or reading compiled programs back from the cache),
    and the rest of the wall time; both ``None`` when the clock was not started."""
    with _STATE["lock"]:
        start, spans = _STATE["start"], list(_STATE["spans"])
    if start is None:
        return {"compile_s": None, "run_s": None}
    wall = time.perf_counter() - start
    compile_s = compile_seconds([(max(a, start), b) for a, b in spans if b > start])
    return {"compile_s": compile_s, "run_s": max(wall - compile_s, 0.0)}


def add_timings(summary_path) -> dict:
    """Add :func:`timings` to the JSON summary at ``summary_path`` (rewritten atomically),
    for a command whose summary a library function wrote; returns the updated summary."""
    import json

    from jaxsim import runfile

    path = Path(summary_path)
    summary = {**json.loads(path.read_text()), **timings()}
    runfile.atomic_write(path, lambda tmp: Path(tmp).write_text(
        json.dumps(summary, indent=2) + "\n"))
    return summary
