"""The command line's persistent compilation cache and compile-time clock
(jaxsim.compile_cache): where the cache lives and how it is turned off or moved, the
``compile_s`` / ``run_s`` a command reports, and the stderr line announcing a long
compilation."""

import json
import os
import subprocess
import sys

import jax
import jax.numpy as jnp
import pytest

from jaxsim import compile_cache


def _env(tmp_path, **extra):
    """The environment of a ``jaxsim`` subprocess whose user cache folder is under
    ``tmp_path`` (never the user's own), without the test session's cache folder."""
    env = {k: v for k, v in os.environ.items()
           if k not in ("JAX_COMPILATION_CACHE_DIR", "JAXSIM_COMPILE_CACHE")}
    env["XDG_CACHE_HOME"] = str(tmp_path / "home-cache")
    env.update(extra)
    return env


def test_the_cache_folder_follows_the_environment(tmp_path, monkeypatch):
    for name in ("JAXSIM_COMPILE_CACHE", "JAX_COMPILATION_CACHE_DIR"):
        monkeypatch.delenv(name, raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert compile_cache.folder() == tmp_path / "xdg" / "jaxsim" / "xla"
    monkeypatch.setenv("JAX_COMPILATION_CACHE_DIR", str(tmp_path / "jax"))
    assert compile_cache.folder() == tmp_path / "jax"
    monkeypatch.setenv("JAXSIM_COMPILE_CACHE", str(tmp_path / "mine"))  # a path wins
    assert compile_cache.folder() == tmp_path / "mine"
    monkeypatch.setenv("JAXSIM_COMPILE_CACHE", "1")  # on, where it would be anyway
    assert compile_cache.folder() == tmp_path / "jax"
    monkeypatch.setenv("JAXSIM_COMPILE_CACHE", "0")
    assert compile_cache.folder() is None and compile_cache.enable() is None


def test_the_command_line_keeps_compiled_programs_and_reports_compile_time(tmp_path):
    """``jaxsim simulate`` stores its programs under ``$XDG_CACHE_HOME/jaxsim/xla`` (JAX's
    persistent cache, which later commands read) and reports ``compile_s`` and ``run_s``;
    ``--no-compile-cache`` stores nothing."""
    cmd = [sys.executable, "-m", "jaxsim", "simulate", "humanoid", "--duration", "0.002",
           "--quiet", "--out", str(tmp_path / "run.npz")]
    folder = tmp_path / "home-cache" / "jaxsim" / "xla"
    r = subprocess.run(cmd, env=_env(tmp_path), capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    assert any(folder.iterdir()), "no compiled program was stored"
    report = json.loads(r.stdout.splitlines()[0])
    assert report["compile_s"] > 0 and report["run_s"] >= 0, report

    off = tmp_path / "off"
    r = subprocess.run([cmd[0], "-m", "jaxsim", "--no-compile-cache", *cmd[3:]],
                       env=_env(off), capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    assert not (off / "home-cache").exists()


def test_compile_seconds_count_overlapping_spans_once():
    assert compile_cache.compile_seconds([]) == 0.0
    spans = [(0.0, 2.0), (1.0, 3.0), (5.0, 6.0), (5.5, 5.7)]  # nested and overlapping
    assert compile_cache.compile_seconds(spans) == pytest.approx(4.0)


def test_a_long_compilation_is_announced_and_counted(monkeypatch, capsys):
    """The clock counts compilation seconds, and a compilation still running after
    :data:`ANNOUNCE_AFTER_S` (here 0 s: every one) gets the stderr line."""
    monkeypatch.setattr(compile_cache, "ANNOUNCE_AFTER_S", 0.0)
    compile_cache.start_clock()
    assert compile_cache.timings()["compile_s"] == 0.0

    def a_program_with_some_compilation(x):
        for k in range(60):
            x = jnp.sin(x @ x.T + k) / (1.0 + jnp.abs(x))
        return x

    jax.block_until_ready(jax.jit(a_program_with_some_compilation)(jnp.ones((16, 16))))
    t = compile_cache.timings()
    assert t["compile_s"] > 0 and t["run_s"] >= 0
    err = capsys.readouterr().err
    assert "jaxsim: compiling jit(a_program_with_some_compilation) … (" in err, err
