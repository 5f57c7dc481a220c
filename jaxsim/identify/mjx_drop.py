"""MJX's own simulation of a model as a recorded motion to fit (``jaxsim tune impedance
--against mjx``): a passive drop with MJX's soft-constraint contact."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from jaxsim import baselines
from jaxsim.load import LoadedModel, keyframe_qpos
from jaxsim.recording import Recording


def mjx_drop_recording(loaded: LoadedModel, duration: float = 1.0, drop_height: float = 0.05
                       ) -> Recording:
    """MJX's passive drop of ``loaded`` (its soft-constraint contact as the model sets it,
    its own integrator and timestep): from the first keyframe (else ``qpos0``) with every
    free body raised by ``drop_height`` (m), at rest, for ``duration`` s, sampled every
    step."""
    mjx = baselines.import_mjx()

    mjm = loaded.mjmodel
    q0 = keyframe_qpos(mjm)
    for j in range(mjm.njnt):
        if mjm.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE:
            q0[mjm.jnt_qposadr[j] + 2] += drop_height
    v0 = np.zeros(mjm.nv)
    dt = float(mjm.opt.timestep)
    n = max(2, round(duration / dt))
    mx = mjx.put_model(mjm)
    dx = mjx.make_data(mx).replace(qpos=jnp.asarray(q0), qvel=jnp.asarray(v0))

    def body(d, _):
        d = mjx.step(mx, d)
        return d, (d.qpos, d.qvel)

    _, (q, v) = jax.jit(lambda d: jax.lax.scan(body, d, None, length=n))(dx)
    qpos = np.concatenate([q0[None], np.asarray(q, np.float64)], 0)
    qvel = np.concatenate([v0[None], np.asarray(v, np.float64)], 0)
    if not (np.all(np.isfinite(qpos)) and np.all(np.isfinite(qvel))):
        raise RuntimeError("MJX's reference drop diverged")
    return Recording(loaded, np.arange(n + 1) * dt, qpos, qvel, None, None,
                     f"mjx:{loaded.source}")

