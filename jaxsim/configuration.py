"""Operations on the configuration manifold: positions advanced by velocities.

``qpos`` (nq,) and ``qvel`` (nv,) are in MuJoCo's layout: a free joint's world position and
wxyz quaternion with its world linear and body-frame angular velocity, a ball joint's
quaternion with its body-frame angular velocity, hinge and slide coordinates with their
rates. :mod:`jaxsim.integrate` steps with these; :mod:`jaxsim.equality` projects onto
the equality constraints with them.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from jaxsim import indexing, spatial
from jaxsim.types import JointType, Model


def integrate_positions(model: Model, qpos: jax.Array, qvel: jax.Array, dt) -> jax.Array:
    """``qpos ⊕ dt·qvel`` on the configuration manifold (MuJoCo's ``mj_integratePos``):
    hinge/slide add, a free joint's position adds the world linear velocity, quaternions
    advance by the body-frame angular velocity through the exponential map."""
    topo = model.topo
    lin_q, lin_v, rot_q, rot_v = [], [], [], []  # coordinates that add, quaternions
    for j, jt in enumerate(topo.joint_type):
        qa, da = topo.joint_qadr[j], topo.joint_dadr[j]
        if jt == JointType.FREE:
            lin_q += range(qa, qa + 3)
            lin_v += range(da, da + 3)
            rot_q.append(qa + 3)
            rot_v.append(da + 3)
        elif jt == JointType.BALL:
            rot_q.append(qa)
            rot_v.append(da)
        elif jt in (JointType.HINGE, JointType.SLIDE):
            lin_q.append(qa)
            lin_v.append(da)
    rows, values = [], []
    if lin_q:
        rows.append(np.array(lin_q))
        values.append(indexing.take(qpos, lin_q) + dt * indexing.take(qvel, lin_v))
    if rot_q:
        qi = np.array(rot_q)[:, None] + np.arange(4)
        vi = np.array(rot_v)[:, None] + np.arange(3)
        quat = spatial.quat_integrate_local(indexing.take(qpos, qi), indexing.take(qvel, vi), dt)
        rows.append(qi.ravel())
        values.append(quat.ravel())
    if not rows:
        return qpos
    return indexing.put(qpos, np.concatenate(rows), jnp.concatenate(values))


def position_rate(model: Model, qpos: jax.Array, qvel: jax.Array) -> jax.Array:
    """Time derivative of ``qpos`` (nq,) at velocity ``qvel``: hinge/slide rates, free-joint
    position rate = world linear velocity, quaternion rate ``½ q ⊗ (0, ω_body)``."""
    topo = model.topo
    rate = jnp.zeros_like(qpos)
    for j, jt in enumerate(topo.joint_type):
        qa, da = topo.joint_qadr[j], topo.joint_dadr[j]
        if jt == JointType.FREE:
            rate = rate.at[qa:qa + 3].set(qvel[da:da + 3])
            qa, da = qa + 3, da + 3
        if jt in (JointType.FREE, JointType.BALL):
            omega = jnp.concatenate([jnp.zeros(1, qvel.dtype), qvel[da:da + 3]])
            rate = rate.at[qa:qa + 4].set(0.5 * spatial.quat_mul(qpos[qa:qa + 4], omega))
        else:
            rate = rate.at[qa].set(qvel[da])
    return rate


def normalize_quaternions(model: Model, qpos: jax.Array) -> jax.Array:
    """``qpos`` with every free/ball quaternion scaled to unit norm."""
    idx = [model.topo.joint_qadr[j] + (3 if jt == JointType.FREE else 0)
           for j, jt in enumerate(model.topo.joint_type)
           if jt in (JointType.FREE, JointType.BALL)]
    if not idx:
        return qpos
    qi = np.array(idx)[:, None] + np.arange(4)
    return qpos.at[qi].set(spatial.quat_normalize(qpos[qi]))
