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

