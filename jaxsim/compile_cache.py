"""JAX's persistent compilation cache for jaxsim's command line.

Most of a short ``jaxsim`` job is XLA compiling its programs. With the cache on, a program
compiled once (for the same model shapes, options, jaxlib and device) is read back from disk
by the next command instead of compiled again. JAX keys each entry by the program's HLO, the
compile options and the backend, so a changed model, flag or jaxsim version compiles afresh
and never reads a stale program.

Where: ``JAX_COMPILATION_CACHE_DIR`` when the user sets it (JAX reads it itself), else
``$XDG_CACHE_HOME/jaxsim/xla`` (``~/.cache/jaxsim/xla``). Off with ``JAXSIM_COMPILE_CACHE=0``.
Only programs that took at least :data:`MIN_COMPILE_S` to compile are stored; the folder is
not pruned (deleting it is always safe: programs are then compiled again). ``jaxsim bench``
leaves the cache off (its tables time the compilation). Library users call :func:`enable`
themselves (importing jaxsim changes no JAX setting).
"""

from __future__ import annotations

import os
from pathlib import Path

MIN_COMPILE_S = 0.5
"""Programs compiled faster than this (s) are not written to the cache."""


def default_dir() -> Path:
    """``$XDG_CACHE_HOME/jaxsim/xla``, or ``~/.cache/jaxsim/xla``."""
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "jaxsim" / "xla"


def enable() -> Path | None:
    """Turn JAX's persistent compilation cache on (module docstring); returns the folder in
    use, or ``None`` when ``JAXSIM_COMPILE_CACHE=0`` or the folder cannot be created (then
    every program compiles as without the cache)."""
    if os.environ.get("JAXSIM_COMPILE_CACHE", "1") == "0":
        return None
    import jax

    user = os.environ.get("JAX_COMPILATION_CACHE_DIR")
    folder = Path(user) if user else default_dir()
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError:
        return None
    if not user:
        jax.config.update("jax_compilation_cache_dir", str(folder))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", MIN_COMPILE_S)
    return folder
