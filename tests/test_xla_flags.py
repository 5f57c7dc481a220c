"""The compiler flags jaxsim's entry points add to XLA_FLAGS (jaxsim.xla_flags)."""

from jaxsim import xla_flags

FLAG = "--xla_gpu_experimental_enable_fusion_autotuner"


def test_flags_are_added_once_and_respect_the_user(monkeypatch):
    monkeypatch.setattr(xla_flags, "CHECKED_JAXLIB", ("",))  # any installed jaxlib
    monkeypatch.setenv("XLA_FLAGS", "--xla_dump_to=/tmp/x")
    assert xla_flags.apply() == [f"{FLAG}=false"]
    import os

    assert os.environ["XLA_FLAGS"] == f"--xla_dump_to=/tmp/x {FLAG}=false"
    assert xla_flags.apply() == []  # already there: not repeated
    monkeypatch.setenv("XLA_FLAGS", f"{FLAG}=true")  # the user's own setting wins
    assert xla_flags.apply() == [] and os.environ["XLA_FLAGS"] == f"{FLAG}=true"
    monkeypatch.setenv("XLA_FLAGS", "")
    monkeypatch.setenv("JAXSIM_XLA_DEFAULTS", "0")  # opted out
    assert xla_flags.apply() == [] and os.environ["XLA_FLAGS"] == ""


def test_unchecked_jaxlib_versions_are_left_alone(monkeypatch):
    monkeypatch.setattr(xla_flags, "CHECKED_JAXLIB", ("99.",))
    monkeypatch.setenv("XLA_FLAGS", "")
    assert xla_flags.apply() == []


def test_the_command_line_keeps_compiled_programs_for_the_next_command(tmp_path, monkeypatch):
    """``jaxsim`` stores the programs it compiles under ``$XDG_CACHE_HOME/jaxsim/xla`` (JAX's
    persistent cache, which later commands read); ``JAXSIM_COMPILE_CACHE=0`` turns it off."""
    import os
    import subprocess
    import sys

    from jaxsim import compile_cache

    env = {k: v for k, v in os.environ.items() if k != "JAX_COMPILATION_CACHE_DIR"}
    env["XDG_CACHE_HOME"] = str(tmp_path / "cache")
    r = subprocess.run([sys.executable, "-m", "jaxsim", "simulate", "humanoid", "--duration",
                        "0.002", "--out", str(tmp_path / "run.npz")], env=env,
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    folder = tmp_path / "cache" / "jaxsim" / "xla"
    assert any(folder.iterdir()), "no compiled program was stored"
    monkeypatch.setenv("JAXSIM_COMPILE_CACHE", "0")
    assert compile_cache.enable() is None
