"""The compiler flags jaxsim's entry points add to XLA_FLAGS (jaxsim.xla_flags)."""

import os

import pytest

from jaxsim import xla_flags

FLAG = "--xla_gpu_experimental_enable_fusion_autotuner"


def test_flags_are_added_once_and_respect_the_user(monkeypatch):
    monkeypatch.setattr(xla_flags, "CHECKED_JAXLIB", ("",))  # any installed jaxlib
    monkeypatch.setenv("XLA_FLAGS", "--xla_dump_to=/tmp/x")
    assert xla_flags.apply() == [f"{FLAG}=false"]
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


def test_host_devices_flag_gives_one_device_per_core_unless_set(monkeypatch):
    monkeypatch.setenv("XLA_FLAGS", "--xla_dump_to=/tmp/x")
    assert xla_flags.apply_host_devices(3)
    assert os.environ["XLA_FLAGS"] == f"--xla_dump_to=/tmp/x {xla_flags.HOST_DEVICES_FLAG}=3"
    assert not xla_flags.apply_host_devices(4)  # already set: the first setting stays
    monkeypatch.setenv("XLA_FLAGS", "")
    assert not xla_flags.apply_host_devices(1)  # one core: nothing to shard over
    monkeypatch.setenv("JAXSIM_XLA_DEFAULTS", "0")
    assert not xla_flags.apply_host_devices(2) and os.environ["XLA_FLAGS"] == ""


@pytest.mark.parametrize("command", [["sweep", "--list-params"], ["bench", "--report"]])
def test_sweep_and_bench_commands_ask_for_one_cpu_device_per_core(command, monkeypatch,
                                                                   capsys, tmp_path):
    """``jaxsim sweep`` and ``jaxsim bench`` set the host-device count to the cores before
    JAX starts (here a 3-core machine; the flag only matters in a fresh process)."""
    from jaxsim import cli

    monkeypatch.setattr(xla_flags, "host_cores", lambda: 3)
    monkeypatch.setenv("XLA_FLAGS", "--xla_dump_to=/tmp/x")
    monkeypatch.delenv("JAXSIM_XLA_DEFAULTS", raising=False)
    monkeypatch.chdir(tmp_path)
    argv = command + (["--out", str(tmp_path)] if command[0] == "bench" else [])
    assert cli.main(argv) == 0
    assert f"{xla_flags.HOST_DEVICES_FLAG}=3" in os.environ["XLA_FLAGS"].split()
