"""Shared fixtures. The whole test session runs with float64 enabled (checks need it);
tests that exercise float32 cast explicitly (``model.astype(jnp.float32)``).

Models are loaded once per session: the MuJoCo/MJX/Pinocchio reference functions in
``jaxsim.mjx_bridge`` are cached per ``MjModel`` object, so sharing these objects shares the
(slow) MJX compilations between test modules."""

from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

import mujoco
import mujoco.mjx
import pytest

REPO = Path(__file__).resolve().parents[1]
MJX_HUMANOID = Path(mujoco.mjx.__file__).parent / "test_data" / "humanoid" / "humanoid.xml"


def icub_urdf() -> str:
    import icub_models

    return str(icub_models.get_model_file("iCubGazeboV2_5"))


@pytest.fixture(scope="session")
def loaded_models():
    """name -> jaxsim.load.LoadedModel for the three certification models."""
    from jaxsim.load import load_mjmodel

    return {
        "builtin": load_mjmodel("humanoid"),
        "mjx_humanoid": load_mjmodel(str(MJX_HUMANOID)),
        "icub": load_mjmodel(icub_urdf()),
    }


FAST_COMPILE = "--xla_backend_optimization_level=0 --xla_llvm_disable_expensive_passes=true"
"""XLA flags for the tests that run a whole command in a subprocess: those compile a dozen
short-lived programs each, and at these flags XLA's CPU backend compiles them in a fraction
of the time (the programs compute the same thing; only their speed differs)."""


@pytest.fixture
def fast_compile_env():
    """The environment for a subprocess with :data:`FAST_COMPILE` added to ``XLA_FLAGS``."""
    import os

    env = dict(os.environ)
    env["XLA_FLAGS"] = f"{env.get('XLA_FLAGS', '')} {FAST_COMPILE}".strip()
    return env
