"""Robot sensors: joint encoders, a base IMU, sole force/torque sensors; noise and delay.

:func:`read_sensors` turns one simulation state into a :class:`Sensors` reading, as the
paper's robots measure it:

* **Encoders**: positions and velocities of every non-free joint (qpos / qvel entries in
  MuJoCo's order; hinge rad, slide m), with optional Gaussian noise and quantisation.
* **IMU** on a body (default the floating base, body 1, at its frame origin; or a site):
  orientation ``quat`` (wxyz, IMU frame → world, ``w ≥ 0``), angular velocity ``gyro``
  (rad/s, IMU frame) and linear acceleration ``acc`` (m/s², IMU frame) as a real
  accelerometer measures it: the **specific force** ``Rᵀ (a_p − g)``, which includes the
  reaction to gravity — a body at rest reads ``+9.81`` along the world's up axis. MuJoCo's
  ``accelerometer`` sensor is the same quantity.
* **Sole force/torque** per foot from the contact forces of that foot's points (eq. 51/52):
  the total force ``F = Σ F_i`` and the moment about the foot frame origin
  ``τ = Σ (p_i − p_foot) × F_i``, both in the foot (body) frame. These are the wrench the
  environment exerts on the foot (standing still: ``F_z`` = +weight on the foot). With
  vertical contact forces this equals eq. (52)'s ``(p_ZMP − p_foot) × F_ZMP``; with friction
  forces the sum is exact while eq. (52) drops their moment arms.

Acceleration of the IMU point. The point's classical acceleration is ``J q̈ + J̇ q̇``. We
take it from the body's spatial acceleration built from the RNEA pieces already used by
:mod:`jaxsim.dynamics` (no extra pass through the kinematics):
``a_b = Σ_k A[b,k] (s_k q̈_k + ṡ_k q̇_k)`` with ``ṡ_k = v_pre(k) ×ₘ s_k`` (world Plücker,
``[α; a_O]``), then ``a_p = a_O + α × p + ω × v_p`` (the ``ω × v_p`` turns the spatial
acceleration into the classical one). The tests check it against ``jax.jvp`` of the point
velocity along ``(q̇, q̈)`` and against MuJoCo's ``accelerometer``.

Delay: :class:`DelayLine` is a fixed-length ring buffer of past readings (any pytree);
:func:`push` stores the newest, :func:`read` returns the one ``k`` pushes (control periods)
ago. Noise: pass a ``jax.random`` key to :func:`read_sensors` (``None``: noise-free); the
standard deviations are array leaves of :class:`SensorParams` (zero: that channel exact).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from jaxsim import dynamics, kinematics, spatial
from jaxsim.kinematics import Kinematics, body_velocities
from jaxsim.pytree import PyTreeNode, static_field
from jaxsim.types import JointType, Model
from jaxsim.errors import InputError

__all__ = [
    "DelayLine",
    "Foot",
    "SensorParams",
    "Sensors",
    "delay_line",
    "feet_from_points",
    "foot_wrenches",
    "imu_frame",
    "push",
    "read",
    "read_sensors",
    "sensor_params_from_model",
    "validate_sensor_params",
]


# --------------------------------------------------------------------------------------
# Feet
# --------------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class Foot:
    """A foot for the sole F/T sensor (static): its ``name`` (the body's), ``body`` index,
    and ``points``: indices into the contact points whose forces it sums."""

    name: str
    body: int
    points: tuple[int, ...]


def feet_from_points(points: Any, body_names=("l_foot", "r_foot"), model: Model | None = None
                     ) -> tuple[Foot, ...]:
    """One :class:`Foot` per name in ``body_names``, collecting the contact points on that
    body. ``points`` is a ContactPoints-like object with a ``body`` tuple (a body index or a
    body name per point) and a ``names`` tuple. Body indices need ``model`` to resolve the
    foot names (or ``points.body_names``). ``InputError`` when a foot has no point."""
    bodies = tuple(points.body)
    names = tuple(getattr(points, "names", ()))
    table = None
    if model is not None:
        table = model.topo.body_names
    elif getattr(points, "body_names", None) is not None:
        table = tuple(points.body_names)
    feet = []
    for foot in body_names:
        if bodies and isinstance(bodies[0], str):
            idx = tuple(i for i, b in enumerate(bodies) if b == foot)
            body = table.index(foot) if table is not None and foot in table else -1
        else:
            if table is None:
                raise InputError("feet_from_points: contact points name bodies by index; "
                                 "pass model= to resolve the foot body names")
            if foot not in table:
                raise InputError(f"feet_from_points: no body named {foot!r}; bodies: "
                                 f"{', '.join(table)}")
            body = table.index(foot)
            idx = tuple(i for i, b in enumerate(bodies) if int(b) == body)
        if not idx:
            raise InputError(f"feet_from_points: no contact point on body {foot!r} "
                             f"(points: {', '.join(names) or len(bodies)})")
        feet.append(Foot(name=foot, body=int(body), points=idx))
    return tuple(feet)


# --------------------------------------------------------------------------------------
# Parameters
# --------------------------------------------------------------------------------------
_NOISE_FIELDS = ("encoder_pos_std", "encoder_vel_std", "encoder_resolution", "orient_std",
                 "gyro_std", "accel_std", "force_std", "torque_std", "gyro_bias", "accel_bias")
_SENSOR_LEAVES = _NOISE_FIELDS + ("imu_pos", "imu_quat")


class SensorParams(PyTreeNode):
    """Sensor configuration. Leaves (arrays; scalars broadcast over their channel):

    * ``encoder_pos_std`` (rad or m), ``encoder_vel_std`` (rad/s or m/s): encoder noise std;
      ``encoder_resolution`` (rad or m per count; 0 = not quantised).
    * ``orient_std`` (rad): std of a random rotation applied to the IMU quaternion (per axis,
      IMU frame); ``gyro_std`` (rad/s), ``accel_std`` (m/s²), ``gyro_bias`` (3,) rad/s,
      ``accel_bias`` (3,) m/s²: IMU noise and constant biases (IMU frame).
    * ``force_std`` (N), ``torque_std`` (N m): sole F/T noise std (foot frame).
    * ``imu_pos`` (3,) m and ``imu_quat`` (4,) wxyz: IMU pose in the frame of ``imu_body``.

    Static: ``imu_body`` (int, body index of the IMU), ``feet`` (tuple of :class:`Foot`)."""

    encoder_pos_std: jax.Array
    encoder_vel_std: jax.Array
    encoder_resolution: jax.Array
    orient_std: jax.Array
    gyro_std: jax.Array
    accel_std: jax.Array
    force_std: jax.Array
    torque_std: jax.Array
    gyro_bias: jax.Array
    accel_bias: jax.Array
    imu_pos: jax.Array
    imu_quat: jax.Array
    imu_body: int = static_field(default=1)
    feet: tuple[Foot, ...] = static_field(default=())



def sensor_params_from_model(model: Model, feet: tuple[Foot, ...] = (), *,
                             imu_site: str | None = None, imu_body: str | int | None = None,
                             **noise) -> SensorParams:
    """:class:`SensorParams` for ``model``: noise-free unless keyword ``noise`` values are
    given (names of the std/bias/resolution leaves).

    IMU placement: ``imu_site`` (a site name: its body, position and orientation), else
    ``imu_body`` (name or index, at its frame origin), else the floating base (body 1) at its
    origin. ``feet`` from :func:`feet_from_points`."""
    topo = model.topo
    dt = jnp.asarray(model.body_mass).dtype
    if imu_site is not None:
        s = topo.site_id(imu_site)
        body = topo.site_body[s]
        pos = jnp.asarray(model.site_pos[s], dt)
        quat = jnp.asarray(model.site_quat[s], dt)
    else:
        if imu_body is None:
            if topo.nbody < 2:
                raise InputError("the model has no body for an IMU")
            body = 1
        else:
            body = topo.body_id(imu_body) if isinstance(imu_body, str) else int(imu_body)
        pos = jnp.zeros(3, dt)
        quat = jnp.asarray([1.0, 0.0, 0.0, 0.0], dt)
    unknown = set(noise) - set(_NOISE_FIELDS)
    if unknown:
        raise TypeError(f"unknown sensor parameter(s) {sorted(unknown)}; known: "
                        f"{', '.join(_NOISE_FIELDS)}")
    vals = {f: jnp.asarray(noise.get(f, 0.0), dt) for f in _NOISE_FIELDS}
    for f in ("gyro_bias", "accel_bias"):
        vals[f] = jnp.broadcast_to(vals[f], (3,))
    return SensorParams(**vals, imu_pos=pos, imu_quat=quat, imu_body=int(body),
                        feet=tuple(feet))


def validate_sensor_params(params: SensorParams, model: Model | None = None) -> None:
    """Raise ``InputError`` naming a bad value: negative or non-finite std or resolution,
    non-finite bias or IMU pose, a zero IMU quaternion, or (with ``model``) an IMU body or
    foot body / point index out of range. Concrete arrays only (call outside ``jit``)."""
    for f in _SENSOR_LEAVES:
        x = np.asarray(getattr(params, f), dtype=np.float64)
        if not np.all(np.isfinite(x)):
            raise InputError(f"sensor parameter {f!r} is not finite: {x}")
        if (f.endswith("_std") or f == "encoder_resolution") and (x < 0).any():
            raise InputError(f"sensor parameter {f!r} must be >= 0; got {x.min()}")
    if np.linalg.norm(np.asarray(params.imu_quat, np.float64)) == 0:
        raise InputError("sensor parameter 'imu_quat' is the zero quaternion")
    if model is not None:
        nb = model.topo.nbody
        if not 0 < params.imu_body < nb:
            raise InputError(f"IMU body index {params.imu_body} out of range 1..{nb - 1}")
        for foot in params.feet:
            if not 0 < foot.body < nb:
                raise InputError(f"foot {foot.name!r}: body index {foot.body} out of range")
            if not foot.points or min(foot.points) < 0:
                raise InputError(f"foot {foot.name!r}: bad contact point indices {foot.points}")


# --------------------------------------------------------------------------------------
# Readings
# --------------------------------------------------------------------------------------
class Sensors(PyTreeNode):
    """One sensor reading (SI units).

    ``joint_pos`` (nq_j,) and ``joint_vel`` (nv_j,): encoders of the non-free joints, in
    MuJoCo's qpos/qvel order; ``imu_quat`` (4,) wxyz IMU→world; ``imu_gyro`` (3,) rad/s and
    ``imu_acc`` (3,) m/s² specific force, both IMU frame; ``foot_force`` (nfeet, 3) N and
    ``foot_torque`` (nfeet, 3) N m about the foot frame origin, foot frame (environment on
    foot)."""

    joint_pos: jax.Array
    joint_vel: jax.Array
    imu_quat: jax.Array
    imu_gyro: jax.Array
    imu_acc: jax.Array
    foot_force: jax.Array
    foot_torque: jax.Array


def _encoder_indices(model: Model):
    topo = model.topo
    qi, vi = [], []
    for j, jt in enumerate(topo.joint_type):
        if jt == JointType.FREE:
            continue
        qi.extend(range(topo.joint_qadr[j], topo.joint_qadr[j] + JointType(jt).nq))
        vi.extend(range(topo.joint_dadr[j], topo.joint_dadr[j] + JointType(jt).nv))
    return np.asarray(qi, np.int32), np.asarray(vi, np.int32)


def imu_frame(model: Model, params: SensorParams, kin: Kinematics):
    """World position (3,) m and rotation (3, 3) (IMU → world) of the IMU."""
    b = params.imu_body
    R_b = kin.body_rot[b]
    pos = kin.body_pos[b] + R_b @ params.imu_pos
    return pos, R_b @ spatial.quat_to_mat(params.imu_quat)


def foot_wrenches(params: SensorParams, kin: Kinematics, contact_force: jax.Array,
                  contact_position: jax.Array):
    """Sole wrenches of every foot in ``params.feet``: force (nfeet, 3) N and moment about
    the foot frame origin (nfeet, 3) N m, both in the foot frame, from world contact forces
    (P, 3) (on the robot) applied at world positions (P, 3): ``F = Σ F_i``,
    ``τ = Σ (p_i − p_foot) × F_i`` (eq. 52)."""
    dtype = kin.body_pos.dtype
    if not params.feet:
        z = jnp.zeros((0, 3), dtype)
        return z, z
    forces, torques = [], []
    for foot in params.feet:
        idx = np.asarray(foot.points, np.int32)
        f, p = contact_force[idx], contact_position[idx]
        origin = kin.body_pos[foot.body]
        forces.append(jnp.sum(f, 0))
        torques.append(jnp.sum(jnp.cross(p - origin, f), 0))
    bodies = np.asarray([foot.body for foot in params.feet], np.int32)
    Rt = jnp.swapaxes(kin.body_rot[bodies], -1, -2)
    F = jnp.einsum("fij,fj->fi", Rt, jnp.stack(forces))
    T = jnp.einsum("fij,fj->fi", Rt, jnp.stack(torques))
    return F, T


def read_sensors(model: Model, params: SensorParams, kin: Kinematics, qpos: jax.Array,
                 qvel: jax.Array, qacc: jax.Array, contact_output: Any = None,
                 key: jax.Array | None = None) -> Sensors:
    """Sensor reading at one state (see the module docstring for frames and signs).

    ``kin`` = :func:`jaxsim.kinematics.forward_kinematics` at ``qpos``; ``qacc`` (nv,) the
    accelerations of this state (from the forward dynamics, contact included: the IMU
    needs them); ``contact_output`` an object with ``force`` (P, 3) N (environment on the
    robot, world) and ``position`` (P, 3) m (world) — ``None``: zero sole wrenches;
    ``key``: a ``jax.random`` key for the Gaussian noise (``None``: noise-free; biases and
    quantisation apply either way)."""
    dtype = qvel.dtype
    qi, vi = _encoder_indices(model)
    joint_pos, joint_vel = qpos[qi], qvel[vi]

    pos, R = imu_frame(model, params, kin)
    V = body_velocities(model, kin, qvel)[params.imu_body]
    Acc = dynamics.body_accelerations(model, kin, qvel, qacc)[params.imu_body]
    a_world = kinematics.point_acceleration(V, Acc, pos) - jnp.asarray(model.gravity, dtype)
    acc = R.T @ a_world + params.accel_bias
    gyro = R.T @ V[:3] + params.gyro_bias
    quat = spatial.mat_to_quat(R)

    nfeet = len(params.feet)
    if contact_output is None or nfeet == 0:
        F = jnp.zeros((nfeet, 3), dtype)
        T = jnp.zeros((nfeet, 3), dtype)
    else:
        F, T = foot_wrenches(params, kin, contact_output.force, contact_output.position)

    if key is not None:
        # one draw for all channels (cheaper to compile than one per channel), then sliced
        chans = (joint_pos, joint_vel, quat[:3], gyro, acc, F, T)
        sizes = [int(np.prod(c.shape)) for c in chans]
        z = jax.random.normal(key, (sum(sizes),), dtype)
        offs = np.cumsum([0] + sizes)
        n = lambda i, x: z[offs[i]:offs[i + 1]].reshape(x.shape)
        joint_pos = joint_pos + params.encoder_pos_std * n(0, joint_pos)
        joint_vel = joint_vel + params.encoder_vel_std * n(1, joint_vel)
        dq = params.orient_std * n(2, gyro)
        quat = spatial.quat_normalize(spatial.quat_mul(quat, spatial.so3_exp_quat(dq)))
        quat = jnp.where(quat[:1] < 0, -quat, quat)
        gyro = gyro + params.gyro_std * n(3, gyro)
        acc = acc + params.accel_std * n(4, acc)
        F = F + params.force_std * n(5, F)
        T = T + params.torque_std * n(6, T)
    res = params.encoder_resolution
    quantised = res > 0
    safe = jnp.where(quantised, res, 1.0)
    joint_pos = jnp.where(quantised, jnp.round(joint_pos / safe) * safe, joint_pos)
    return Sensors(joint_pos=joint_pos, joint_vel=joint_vel, imu_quat=quat, imu_gyro=gyro,
                   imu_acc=acc, foot_force=F, foot_torque=T)


# --------------------------------------------------------------------------------------
# Delay line
# --------------------------------------------------------------------------------------
class DelayLine(PyTreeNode):
    """Ring buffer of the last ``L`` readings: ``data`` a pytree like one reading with a
    leading axis (L, ...); ``head`` () int32, the slot of the newest reading. ``L`` (the
    leading size) is static; it bounds the delay: ``0 ≤ k ≤ L − 1``."""

    data: Any
    head: jax.Array

    @property
    def length(self) -> int:
        return jax.tree_util.tree_leaves(self.data)[0].shape[0]


def delay_line(reading: Any, max_delay: int) -> DelayLine:
    """A :class:`DelayLine` of length ``max_delay + 1`` with every slot filled with
    ``reading`` (so reads before enough pushes return the initial reading)."""
    if max_delay < 0:
        raise InputError(f"max_delay must be >= 0, got {max_delay}")
    L = int(max_delay) + 1
    data = jax.tree_util.tree_map(
        lambda x: jnp.broadcast_to(jnp.asarray(x), (L,) + jnp.shape(x)), reading)
    return DelayLine(data=data, head=jnp.asarray(0, jnp.int32))


def push(buffer: DelayLine, reading: Any) -> DelayLine:
    """Store ``reading`` as the newest entry (overwrites the oldest). Jittable."""
    L = buffer.length
    head = (buffer.head + 1) % L
    data = jax.tree_util.tree_map(lambda d, x: d.at[head].set(jnp.asarray(x, d.dtype)),
                                  buffer.data, reading)
    return DelayLine(data=data, head=head)


def read(buffer: DelayLine, delay_steps) -> Any:
    """The reading pushed ``delay_steps`` pushes ago (0: the newest). ``delay_steps`` may be
    a Python int or an int array (traced, e.g. vmapped per rollout); it is clipped to
    ``[0, L − 1]``."""
    L = buffer.length
    k = jnp.clip(jnp.asarray(delay_steps, jnp.int32), 0, L - 1)
    slot = (buffer.head - k) % L
    return jax.tree_util.tree_map(lambda d: d[slot], buffer.data)
