"""Spatial algebra, rotations and quaternions.

Conventions (used everywhere in jaxsim):

* Quaternions are ``wxyz`` (MuJoCo's order), Hamilton product, unit norm for rotations.
* Rotation matrices map body coordinates to world coordinates: ``x_world = R @ x_body``.
* Spatial (6-D) vectors are in Featherstone's order ``[angular; linear]`` and, unless a
  name says otherwise, expressed in world coordinates at the world origin (Plücker
  coordinates): a motion vector ``[w; v_O]`` has the angular velocity ``w`` (rad/s) and the
  linear velocity ``v_O`` (m/s) of the body-fixed point that is instantaneously at the world
  origin; a force vector ``[n_O; f]`` has the moment about the origin (N m) and the force (N).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp


def skew(v: jnp.ndarray) -> jnp.ndarray:
    """Skew-symmetric matrix ``[v]x`` with ``[v]x @ u == cross(v, u)``; ``v`` (..., 3)."""
    x, y, z = v[..., 0], v[..., 1], v[..., 2]
    o = jnp.zeros_like(x)
    return jnp.stack(
        [jnp.stack([o, -z, y], -1), jnp.stack([z, o, -x], -1), jnp.stack([-y, x, o], -1)], -2
    )


def quat_normalize(q: jnp.ndarray) -> jnp.ndarray:
    """Unit quaternion ``q / |q|`` (wxyz, (..., 4)); the zero quaternion maps to identity."""
    n = jnp.linalg.norm(q, axis=-1, keepdims=True)
    ident = jnp.zeros_like(q).at[..., 0].set(1.0)
    return jnp.where(n > 0, q / jnp.where(n > 0, n, 1.0), ident)


def quat_mul(a: jnp.ndarray, b: jnp.ndarray) -> jnp.ndarray:
    """Hamilton product ``a ⊗ b`` of wxyz quaternions (..., 4)."""
    aw, ax, ay, az = a[..., 0], a[..., 1], a[..., 2], a[..., 3]
    bw, bx, by, bz = b[..., 0], b[..., 1], b[..., 2], b[..., 3]
    return jnp.stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        -1,
    )


def quat_conj(q: jnp.ndarray) -> jnp.ndarray:
    """Conjugate (inverse of a unit quaternion), wxyz."""
    return q * jnp.array([1.0, -1.0, -1.0, -1.0], dtype=q.dtype)


def quat_to_mat(q: jnp.ndarray) -> jnp.ndarray:
    """Rotation matrix (..., 3, 3) of a wxyz quaternion (normalised first)."""
    q = quat_normalize(q)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return jnp.stack(
        [
            jnp.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            jnp.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            jnp.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        -2,
    )


def mat_to_quat(R: jnp.ndarray) -> jnp.ndarray:
    """Unit wxyz quaternion (w >= 0) of a rotation matrix (..., 3, 3), branch-free (Shepperd)."""
    m00, m11, m22 = R[..., 0, 0], R[..., 1, 1], R[..., 2, 2]
    tr = m00 + m11 + m22
    cands = jnp.stack(
        [
            jnp.stack([1 + tr, R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0],
                       R[..., 1, 0] - R[..., 0, 1]], -1),
            jnp.stack([R[..., 2, 1] - R[..., 1, 2], 1 + m00 - m11 - m22,
                       R[..., 0, 1] + R[..., 1, 0], R[..., 0, 2] + R[..., 2, 0]], -1),
            jnp.stack([R[..., 0, 2] - R[..., 2, 0], R[..., 0, 1] + R[..., 1, 0],
                       1 - m00 + m11 - m22, R[..., 1, 2] + R[..., 2, 1]], -1),
            jnp.stack([R[..., 1, 0] - R[..., 0, 1], R[..., 0, 2] + R[..., 2, 0],
                       R[..., 1, 2] + R[..., 2, 1], 1 - m00 - m11 + m22], -1),
        ],
        -2,
    )  # (..., 4 candidates, 4); candidate i has component i equal to 4 q_i^2
    diag = jnp.stack([1 + tr, 1 + m00 - m11 - m22, 1 - m00 + m11 - m22, 1 - m00 - m11 + m22], -1)
    best = jnp.argmax(diag, axis=-1)
    q = jnp.take_along_axis(cands, best[..., None, None], axis=-2)[..., 0, :]
    q = quat_normalize(q)
    return jnp.where(q[..., :1] < 0, -q, q)


def axis_angle_to_mat(axis: jnp.ndarray, angle: jnp.ndarray) -> jnp.ndarray:
    """Rotation matrix of ``angle`` (rad) about the unit ``axis`` (Rodrigues); (..., 3, 3)."""
    K = skew(axis)
    s, c = jnp.sin(angle)[..., None, None], jnp.cos(angle)[..., None, None]
    eye = jnp.eye(3, dtype=axis.dtype)
    return eye + s * K + (1 - c) * (K @ K)


def so3_exp_quat(rotvec: jnp.ndarray) -> jnp.ndarray:
    """Unit quaternion of the rotation vector ``rotvec`` (rad, (..., 3)): exp map of SO(3).

    Smooth at zero (uses a Taylor series there), so gradients pass through it.
    """
    theta2 = jnp.sum(rotvec * rotvec, axis=-1, keepdims=True)
    small = theta2 < 1e-12
    theta = jnp.sqrt(jnp.where(small, 1.0, theta2))
    half = 0.5 * theta
    sinc_half = jnp.where(small, 0.5 - theta2 / 48.0, jnp.sin(half) / theta)
    w = jnp.where(small, 1.0 - theta2 / 8.0, jnp.cos(half))
    return jnp.concatenate([w, sinc_half * rotvec], axis=-1)


def so3_log_quat(q: jnp.ndarray) -> jnp.ndarray:
    """Rotation vector (rad, (..., 3)) of a unit quaternion, in [-pi, pi]: log map of SO(3)."""
    q = jnp.where(q[..., :1] < 0, -q, q)
    w, v = q[..., :1], q[..., 1:]
    s2 = jnp.sum(v * v, axis=-1, keepdims=True)
    small = s2 < 1e-18
    # the norm only where it is non-zero: its gradient at v = 0 would be NaN (and 0 · NaN
    # is NaN in a chain rule even where the branch is not taken)
    sin_half = jnp.sqrt(jnp.where(small, 1.0, s2))
    angle = 2.0 * jnp.arctan2(sin_half, w)
    scale = jnp.where(small, 2.0 / jnp.maximum(w, 1e-30), angle / sin_half)
    return scale * v


def quat_integrate_local(q: jnp.ndarray, omega_local: jnp.ndarray, dt) -> jnp.ndarray:
    """Advance the orientation ``q`` (wxyz) by the body-frame angular velocity ``omega_local``
    (rad/s) held constant over ``dt`` seconds, on the manifold: ``q ⊗ exp(omega_local dt)``."""
    return quat_normalize(quat_mul(q, so3_exp_quat(omega_local * dt)))


def quat_difference_local(q: jnp.ndarray, q_ref: jnp.ndarray) -> jnp.ndarray:
    """Rotation vector (rad, in the frame of ``q_ref``) taking ``q_ref`` to ``q``:
    ``log(q_ref^-1 ⊗ q)``. MuJoCo's ``mju_subQuat(q, q_ref)``."""
    return so3_log_quat(quat_mul(quat_conj(q_ref), q))


def cross_motion(v: jnp.ndarray, m: jnp.ndarray) -> jnp.ndarray:
    """Spatial motion cross product ``v ×ₘ m`` of 6-vectors ``[angular; linear]`` (..., 6)."""
    w, u = v[..., :3], v[..., 3:]
    mw, mu = m[..., :3], m[..., 3:]
    return jnp.concatenate([jnp.cross(w, mw), jnp.cross(w, mu) + jnp.cross(u, mw)], -1)


def cross_force(v: jnp.ndarray, f: jnp.ndarray) -> jnp.ndarray:
    """Spatial force cross product ``v ×* f``; ``v`` motion ``[w; u]``, ``f`` force ``[n; f]``."""
    w, u = v[..., :3], v[..., 3:]
    fn, ff = f[..., :3], f[..., 3:]
    return jnp.concatenate([jnp.cross(w, fn) + jnp.cross(u, ff), jnp.cross(w, ff)], -1)


def _mm_broadcast(a, b):
    return jnp.sum(a[..., :, :, None] * b[..., None, :, :], axis=-2)


def _mv_broadcast(a, x):
    return jnp.sum(a * x[..., None, :], axis=-1)


def mm(a: jnp.ndarray, b: jnp.ndarray) -> jnp.ndarray:
    """Matrix product ``a @ b`` of small matrices (..., n, k) x (..., k, m), per device:
    on GPUs a broadcast product and a sum over ``k``, which XLA fuses with its neighbours
    under ``vmap`` (``@`` becomes a batched GEMM launch with layout transposes around it for
    per-environment sizes of 3-30); on CPU ``jnp.matmul``, which XLA's CPU dot runs faster
    there."""
    return jax.lax.platform_dependent(a, b, cpu=jnp.matmul, default=_mm_broadcast)


def mv(a: jnp.ndarray, x: jnp.ndarray) -> jnp.ndarray:
    """Matrix-vector product ``a @ x`` ((..., n, k) x (..., k)), per device as :func:`mm`."""
    return jax.lax.platform_dependent(
        a, x, cpu=lambda a, x: jnp.matmul(a, x[..., None])[..., 0], default=_mv_broadcast)


def apply_inertia(mass, com, inertia_com, v: jnp.ndarray) -> jnp.ndarray:
    """Spatial momentum ``I v`` (force-like ``[angular about origin; linear]``) without forming
    the 6x6 spatial inertia ``[[Ic + m [c][c]ᵀ, m[c]], [m[c]ᵀ, m E]]`` about the frame's
    origin: ``mass`` (...,) kg, ``com`` (..., 3) m, ``inertia_com`` (..., 3, 3) kg m² about
    the CoM (axes of the same frame), ``v`` motion ``[w; u]`` (..., 6)."""
    w, u = v[..., :3], v[..., 3:]
    lin = mass[..., None] * (u + jnp.cross(w, com))
    ang = mv(inertia_com, w) + jnp.cross(com, lin)
    return jnp.concatenate([ang, lin], -1)


def force_at_point(force: jnp.ndarray, point: jnp.ndarray, torque=None) -> jnp.ndarray:
    """Spatial force ``[n_O; f]`` (world origin) of a force (N) applied at ``point`` (m, world)
    plus an optional free torque (N m, world)."""
    n = jnp.cross(point, force)
    if torque is not None:
        n = n + torque
    return jnp.concatenate([n, force], -1)
