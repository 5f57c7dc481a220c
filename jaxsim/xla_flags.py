"""XLA compiler flags that jaxsim's entry points (the ``jaxsim`` command, the experiment
scripts) set before JAX starts its backends.

``--xla_gpu_experimental_enable_fusion_autotuner=false``: XLA's GPU fusion autotuner
compiles some of our small reduction fusions a second way (Triton) to compare, and that
compilation sometimes takes minutes for one kernel, where the step otherwise compiles in
seconds. Without it XLA uses its native emitters for those fusions.

The flags are appended to ``XLA_FLAGS`` only where the user has not set them, only for the
jaxlib versions they were checked with (an unknown flag aborts XLA), and not at all when
``JAXSIM_XLA_DEFAULTS=0``. Library users who want them call :func:`apply` before their
first JAX computation.
"""

from __future__ import annotations

import os

DEFAULT_FLAGS = {"--xla_gpu_experimental_enable_fusion_autotuner": "false"}
CHECKED_JAXLIB = ("0.10.", "0.11.")
"""jaxlib version prefixes known to have every flag of :data:`DEFAULT_FLAGS`."""


def apply() -> list[str]:
    """Append :data:`DEFAULT_FLAGS` not already in ``XLA_FLAGS``; returns those added
    (none when opted out or the installed jaxlib is not one of :data:`CHECKED_JAXLIB`).
    Takes effect only before JAX initialises its backends."""
    if os.environ.get("JAXSIM_XLA_DEFAULTS", "1") == "0":
        return []
    try:
        from importlib.metadata import version

        jaxlib = version("jaxlib")
    except Exception:  # noqa: BLE001 (no jaxlib metadata: leave XLA alone)
        return []
    if not jaxlib.startswith(CHECKED_JAXLIB):
        return []
    current = os.environ.get("XLA_FLAGS", "")
    added = [f"{k}={v}" for k, v in DEFAULT_FLAGS.items() if k not in current]
    if added:
        os.environ["XLA_FLAGS"] = " ".join([current, *added]).strip()
    return added


HOST_DEVICES_FLAG = "--xla_force_host_platform_device_count"


def host_cores() -> int:
    """The CPU cores this process may run on."""
    return (len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity")
            else os.cpu_count() or 1)


def apply_host_devices(count: int | None = None) -> bool:
    """Give XLA's CPU platform ``count`` devices (default: :func:`host_cores`), so that a
    batch sharded over them (``jax.sharding``) runs on every core at once, one program per
    core; ``jaxsim bench`` (for its CPU rows) and ``jaxsim sweep`` do this. Returns
    whether the flag was added (not when the user set it, opted out with
    ``JAXSIM_XLA_DEFAULTS=0``, or ``count`` is 1). Takes effect only before JAX initialises
    its backends; GPU platforms ignore it."""
    if os.environ.get("JAXSIM_XLA_DEFAULTS", "1") == "0":
        return False
    if count is None:
        count = host_cores()
    current = os.environ.get("XLA_FLAGS", "")
    if count <= 1 or HOST_DEVICES_FLAG in current:
        return False
    os.environ["XLA_FLAGS"] = f"{current} {HOST_DEVICES_FLAG}={count}".strip()
    return True
