"""Shared fixtures. The whole test session runs with float64 enabled (checks need it);
tests that exercise float32 cast explicitly (``model.astype(jnp.float32)``).

The session (and every command a test runs in a subprocess, which inherits the
environment) compiles with XLA's fast CPU flags, :data:`FAST_COMPILE`: the tests run
hundreds of short-lived programs, most of whose time is XLA's optimising compilation; at
these flags the programs compute the same thing and compile in a fraction of the time.
Among them, XLA's loop emitters instead of its MLIR fusion emitters
(``--xla_cpu_use_fusion_emitters=false``) halve the compile time of a contact rollout's
gradient (4.4-6.1 s -> 2.3-3.2 s on this 2-core machine, the same values to 13 digits)
and take a short gain tuning's test from 125 s to 99 s. Under them a program sharded over
several devices rounds float32 differently from its one-device form, so the test of a
sweep's device-independent table runs its commands with the fusion emitters.

Programs compiled once are kept for the session in a persistent XLA cache (a temporary
folder made by the first process of the session, shared by the xdist workers and every
subprocess through ``JAX_COMPILATION_CACHE_DIR``, removed at the end): a program that a
command run in a subprocess, or another worker, compiled again is read back instead.

Models are loaded once per session: the MuJoCo/MJX/Pinocchio baseline functions in
``jaxsim.baselines`` are cached per ``MjModel`` object, so sharing these objects shares the
(slow) MJX compilations between test modules."""

import os
import shutil
import tempfile
from pathlib import Path

if "JAXSIM_TEST_XLA_CACHE" not in os.environ:  # the session's first process makes it
    os.environ["JAXSIM_TEST_XLA_CACHE"] = tempfile.mkdtemp(prefix="jaxsim-test-xla-cache-")
    os.environ["JAXSIM_TEST_XLA_CACHE_OWNER"] = str(os.getpid())
os.environ.setdefault("JAX_COMPILATION_CACHE_DIR", os.environ["JAXSIM_TEST_XLA_CACHE"])

FAST_COMPILE = ("--xla_backend_optimization_level=0 --xla_llvm_disable_expensive_passes=true "
                "--xla_cpu_use_fusion_emitters=false")
# One CPU device for the session and its subprocesses, whatever command runs first in a
# process: ``jaxsim bench`` and ``jaxsim sweep`` ask for one device per core only where
# XLA_FLAGS do not say (tests that shard give their subprocesses their own count).
ONE_DEVICE = "--xla_force_host_platform_device_count=1"
_flags = f"{os.environ.get('XLA_FLAGS', '')} {FAST_COMPILE}"
if "--xla_force_host_platform_device_count" not in _flags:
    _flags += f" {ONE_DEVICE}"
os.environ["XLA_FLAGS"] = _flags.strip()

import jax  # noqa: E402 (after XLA_FLAGS: XLA reads them when its backend starts)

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



@pytest.fixture(scope="session")
def humanoid_on_soles():
    """``dtype -> (model, scene, state)``: the built-in humanoid with only its 8 sole
    points (``contact_*`` sites), the hard contact law at K = 1e5 N/m and D = 500 N s/m
    per point, standing in its keyframe with fresh contacts."""
    import jax
    import jax.numpy as jnp

    from jaxsim import contact, sim
    from jaxsim.load import load_mjmodel
    from jaxsim.model import from_mjmodel

    loaded = load_mjmodel("humanoid")

    def build(dtype):
        model = from_mjmodel(loaded.mjmodel, loaded.source).astype(dtype)
        scene = sim.build_scene(loaded, model, {"stiffness": 1e5, "damping": 500.0,
                                                "mode": "hard"})
        pts = scene.points.subset(scene.points.indices("contact_"))
        scene = scene.replace(points=jax.tree_util.tree_map(
            lambda x: jnp.asarray(x, dtype), pts))
        state = sim.start_state(loaded, model, scene)
        return model, scene, state.replace(
            contact=contact.initial_contact_state(scene.points, dtype=dtype))

    return build


def pytest_unconfigure(config):
    """The process that made the session's compilation cache removes it."""
    if os.environ.get("JAXSIM_TEST_XLA_CACHE_OWNER") == str(os.getpid()):
        shutil.rmtree(os.environ["JAXSIM_TEST_XLA_CACHE"], ignore_errors=True)
