"""Walking reference generation: the paper's "Reference" block (Fig. 3a, section V).

Pipeline (every stage a pure, jittable, vmappable, differentiable function)::

    GaitParams ──footstep_plan──> Footsteps ──zmp_reference──> ZMP ref (T,2) + GaitPhase
                                      │                              │
                                      │              lipm.preview_com_trajectory (Kajita)
                                      │              or lipm.lipm_analytic (eq. 53)
                                      └──foot_trajectories──> swing/stance feet (T,4)
    walking_reference(...) -> WalkingReference (time grid)  ──sample(ref, t)──> ReferenceSample

Conventions
-----------
* World frame: z up, x forward, y left; positions in m, angles in rad, time in s.
* A *foothold* / foot pose is ``(x, y, z, yaw)`` of the **sole centre on the ground
  surface** (z = ground height under it; yaw about world z). Converting to an ankle or
  foot-body frame is the controller's job (for the built-in humanoid the sole centre is
  +0.02 m forward of the ankle and 0.08 m below it).
* Feet are indexed ``[left, right]`` wherever a pair appears (e.g. ``contact (..., 2)``).

Timeline of a walk with ``S = num_swings(gait)`` swings (``n_steps`` forward steps plus,
with ``close_feet``, one closing step)::

    | init_hold | DS_0 | SS_0 | DS_1 | SS_1 | ... | DS_{S-1} | SS_{S-1} | DS_S | final_hold |

During ``DS_k`` the ZMP moves linearly from its previous support point to the stance foot
of swing ``k``; during ``SS_k`` it stays at the stance foot's centre while the swing foot
travels from its previous foothold to its new one; ``DS_S`` moves the ZMP to the midpoint
of the final feet. On uneven terrain the DS segment between the two foot centres lies in
the *virtual* support polygon of the paper's Fig. 1 (the convex hull of both soles, whose
heights differ).

Forward step ``k`` (``k = 0 … n_steps-1``) puts its foot ``(k+1)·step_length`` ahead of
the start along the walking path (the first is a half stride, later swings travel
``2·step_length``); the closing step puts the trailing foot beside the leading one, so
the walk advances ``n_steps · step_length`` in total.

CoM: the linear inverted pendulum of :mod:`jaxsim.control.lipm`, by Kajita's preview
control of the cart-table model (:func:`jaxsim.control.lipm.preview_com_trajectory`).

Every number is a pytree leaf (grad/vmap reach it; new values don't recompile). Static
sizes (``n_steps``, number of samples, preview horizon in samples) are metadata or static
Python ints. No Python branching on traced values, no ``while_loop``.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np

from jaxsim.control.lipm import (PreviewGains, PreviewParams, lipm_omega,
                                 preview_com_trajectory, preview_gains)
from jaxsim.pytree import PyTreeNode, static_field
from jaxsim.errors import InputError

DOUBLE_SUPPORT = 0
"""``GaitPhase.phase`` value: both feet on the ground (also the initial/final holds)."""
LEFT_STANCE = 1
"""``GaitPhase.phase`` value: single support on the left foot (right foot swinging)."""
RIGHT_STANCE = 2
"""``GaitPhase.phase`` value: single support on the right foot (left foot swinging)."""




# --------------------------------------------------------------------------------------
# Gait parameters and footstep plan
# --------------------------------------------------------------------------------------


class GaitParams(PyTreeNode):
    """Gait description; every number an array leaf, sizes/choices static metadata.

    Defaults suit a ~1.45 m, 45 kg humanoid with 0.22 x 0.12 m soles starting at
    y = ±0.1 m (published walkers of that size: SS 0.6–0.8 s, DS 0.1–0.2 s, steps 0.1–0.2 m).

    Attributes:
      step_length: advance of the walking path per step (distance between successive
        footholds along the heading), m.
      step_width: lateral distance between the left and right foot centres, m.
      ss_duration: single-support (swing) duration, s.
      ds_duration: double-support duration between swings, s.
      turn_per_step: heading change per forward step, rad (positive = turn left).
      com_height: CoM height above the support level (the LIPM/cart-table ``z_c``), m.
      swing_clearance: swing-foot apex above the line between the two footholds, m.
      init_hold: double-support standing time before the first DS, s. Keep it at least
        the preview horizon (1.6 s): the preview controller sees the first ZMP shift from
        t = 0 and, starting at rest, would otherwise begin with a jump in CoM acceleration
        (hold 1.0 s: 0.65 m/s² and a 5.7 cm cart-ZMP error at t = 0; 1.6 s: none).
      final_hold: double-support standing time after the last DS, s.
      gravity: gravitational acceleration magnitude, m/s².
      n_steps: number of forward steps (static).
      left_first: the left foot swings first (static).
      close_feet: add a final step that brings the trailing foot beside the leading one
        (static); ``num_swings = n_steps + close_feet``.
    """

    step_length: float = 0.14
    step_width: float = 0.2
    ss_duration: float = 0.7
    ds_duration: float = 0.15
    turn_per_step: float = 0.0
    com_height: float = 0.75
    swing_clearance: float = 0.05
    init_hold: float = 1.6
    final_hold: float = 1.0
    gravity: float = 9.81
    n_steps: int = static_field(default=10)
    left_first: bool = static_field(default=True)
    close_feet: bool = static_field(default=True)


def num_swings(gait: GaitParams) -> int:
    """Number of swing phases (static int): forward steps plus the closing step."""
    return int(gait.n_steps) + int(bool(gait.close_feet))


def walk_duration(gait: GaitParams) -> jax.Array:
    """Total duration of the walk (holds included), s; a traced scalar under jit."""
    s = num_swings(gait)
    return (jnp.asarray(gait.init_hold) + s * (jnp.asarray(gait.ss_duration) + gait.ds_duration)
            + gait.ds_duration + gait.final_hold)


def reference_length(gait: GaitParams, dt: float) -> int:
    """Number of time samples ``T`` covering the walk at period ``dt`` (s), endpoints included.

    Needs concrete durations (it fixes an array size): call it outside jit, or where the
    durations are Python/NumPy numbers (e.g. only ``step_length`` is vmapped)."""
    try:
        dur = float(walk_duration(gait))
    except (jax.errors.ConcretizationTypeError, jax.errors.TracerArrayConversionError,
            TypeError) as e:  # pragma: no cover - message only
        raise ValueError("reference_length needs concrete gait durations; under jit pass "
                         "num_samples= explicitly") from e
    return math.floor(dur / float(dt) + 1e-6) + 1


class Footsteps(PyTreeNode):
    """A footstep plan. Poses are ``(x, y, z, yaw)`` of sole centres, world frame (m, rad).

    Attributes:
      footholds: (S, 4) landing pose of swing ``k``; swings alternate feet, the first is the
        left foot when ``left_first``.
      start_left, start_right: (4,) initial foot poses.
      left_first: static; which foot swings first.
    """

    footholds: jax.Array
    start_left: jax.Array
    start_right: jax.Array
    left_first: bool = static_field(default=True)

    @property
    def num_swings(self) -> int:
        return self.footholds.shape[0]

    def swing_is_left(self, k):
        """Whether swing ``k`` (int array, any shape) moves the left foot."""
        even = (jnp.asarray(k) % 2) == 0
        return even if self.left_first else ~even

    def sequence(self) -> jax.Array:
        """(S+2, 4): [start of first swing foot, start of other foot, footholds...].

        Swing ``k`` moves a foot from ``sequence[k]`` to ``sequence[k+2]`` while standing on
        ``sequence[k+1]``."""
        a, b = ((self.start_left, self.start_right) if self.left_first
                else (self.start_right, self.start_left))
        return jnp.concatenate([a[None], b[None], self.footholds], axis=0)


def _pose4(p, terrain_height_fn):
    """Pad a start pose given as (x, y[, z[, yaw]]) to (4,)."""
    p = jnp.asarray(p)
    if not jnp.issubdtype(p.dtype, jnp.floating):
        p = p.astype(jnp.result_type(float))
    n = p.shape[-1]
    if n < 2 or n > 4:
        raise InputError("a foot pose is (x, y[, z[, yaw]])")
    if n == 2:
        z = terrain_height_fn(p[0], p[1]) if terrain_height_fn is not None else 0.0
        p = jnp.concatenate([p, jnp.reshape(jnp.asarray(z, p.dtype), (1,))])
    if p.shape[-1] == 3:
        p = jnp.concatenate([p, jnp.zeros((1,), p.dtype)])
    return p


@functools.partial(jax.jit, static_argnums=(3,))
def footstep_plan(gait: GaitParams, start_left=(0.0, 0.1, 0.0, 0.0),
                  start_right=(0.0, -0.1, 0.0, 0.0),
                  terrain_height_fn: Callable | None = None) -> Footsteps:
    """Footholds of a straight (or, with ``turn_per_step``, circular) walk.

    Args:
      gait: :class:`GaitParams`.
      start_left, start_right: initial sole-centre poses ``(x, y[, z[, yaw]])`` (m, rad),
        world frame. A missing z is taken from ``terrain_height_fn`` (else 0).
      terrain_height_fn: optional pure function ``(x, y) -> z`` (scalars in, scalar out;
        it is vmapped over the footholds), e.g. ``lambda x, y: terrain.height(ter,
        jnp.stack([x, y]))``. Without it every foothold is at the mean start height.

    Returns:
      :class:`Footsteps` with ``footholds (S, 4)``, ``S = num_swings(gait)``. The walking
      path starts at the feet's midpoint with their mean heading; forward step ``k`` lands
      at path point ``k+1`` (``step_length`` further along a chord turned by
      ``turn_per_step``), offset ``±step_width/2`` to its side, yaw = path heading; the
      closing step lands beside the last forward foothold.
    """
    sl = _pose4(start_left, terrain_height_fn)
    sr = _pose4(start_right, terrain_height_fn)
    dtype = sl.dtype
    n, S = int(gait.n_steps), num_swings(gait)
    if S < 1:
        raise InputError("a walk needs at least one swing (n_steps >= 1 or close_feet)")
    L = jnp.asarray(gait.step_length, dtype)
    w = jnp.asarray(gait.step_width, dtype)
    th = jnp.asarray(gait.turn_per_step, dtype)
    c0 = 0.5 * (sl[:2] + sr[:2])
    h0 = jnp.arctan2(jnp.sin(sl[3]) + jnp.sin(sr[3]), jnp.cos(sl[3]) + jnp.cos(sr[3]))

    i = jnp.arange(n, dtype=dtype)
    chord = h0 + (i + 0.5) * th  # heading of the chord of forward step i
    adv = L * jnp.stack([jnp.cos(chord), jnp.sin(chord)], -1)  # (n, 2)
    path = c0 + jnp.concatenate([jnp.zeros((1, 2), dtype), jnp.cumsum(adv, 0)], 0)  # (n+1, 2)
    head = h0 + jnp.arange(n + 1, dtype=dtype) * th  # (n+1,)
    k = np.arange(S)
    node = np.minimum(k + 1, n)  # forward step k -> path point k+1; closing -> last point
    even = (k % 2) == 0
    side = np.where(even == bool(gait.left_first), 1.0, -1.0)  # +1: left foot
    hk = head[node]
    off = 0.5 * w * jnp.asarray(side, dtype)
    xy = path[node] + off[:, None] * jnp.stack([-jnp.sin(hk), jnp.cos(hk)], -1)
    if terrain_height_fn is None:
        z = jnp.full((S,), 0.5 * (sl[2] + sr[2]), dtype)
    else:
        z = jax.vmap(terrain_height_fn)(xy[:, 0], xy[:, 1]).astype(dtype)
    footholds = jnp.concatenate([xy, z[:, None], hk[:, None]], -1)
    return Footsteps(footholds, sl, sr, bool(gait.left_first))


# --------------------------------------------------------------------------------------
# Phase, ZMP reference, support height
# --------------------------------------------------------------------------------------


class GaitPhase(PyTreeNode):
    """Where time ``t`` (any shape ``...``) falls in the walk.

    Attributes:
      cycle: int (...): swing index ``k`` whose DS/SS contains t (0 during the initial hold,
        S during the final DS and hold).
      phase: int (...): :data:`DOUBLE_SUPPORT`, :data:`LEFT_STANCE` or :data:`RIGHT_STANCE`.
      single_support: bool (...).
      progress: (...) in [0, 1]: progress through the current DS or SS (0 in the initial
        hold, 1 in the final hold).
      contact: (..., 2) float 0/1: whether [left, right] foot is a support foot.
      swing_is_left: bool (...): the foot swinging in ``cycle`` is the left one (meaningful
        when ``single_support``).
    """

    cycle: jax.Array
    phase: jax.Array
    single_support: jax.Array
    progress: jax.Array
    contact: jax.Array
    swing_is_left: jax.Array


def _safe_div(a, b):
    ok = b > 0
    return jnp.where(ok, a / jnp.where(ok, b, 1.0), 1.0)


def _timing(footsteps: Footsteps, gait: GaitParams, t):
    """Common timing quantities of :func:`gait_phase`."""
    S = footsteps.num_swings
    t = jnp.asarray(t, footsteps.footholds.dtype)
    ds, ss = jnp.asarray(gait.ds_duration, t.dtype), jnp.asarray(gait.ss_duration, t.dtype)
    tc = ds + ss
    tau = t - gait.init_hold
    kraw = jnp.floor(tau / tc)
    k = jnp.clip(kraw, 0, S).astype(jnp.int32)
    u = tau - k.astype(t.dtype) * tc  # time since the start of cycle k's DS
    final = kraw >= S
    in_ss = (tau >= 0) & ~final & (u >= ds)
    s_ds = jnp.clip(_safe_div(u, ds), 0.0, 1.0)
    s_ss = jnp.clip(_safe_div(u - ds, ss), 0.0, 1.0)
    return {"t": t, "tau": tau, "tc": tc, "ds": ds, "ss": ss, "k": k, "u": u, "in_ss": in_ss,
            "s_ds": s_ds, "s_ss": s_ss, "final": final}


@jax.jit
def gait_phase(footsteps: Footsteps, gait: GaitParams, t) -> GaitPhase:
    """Support phase at time(s) ``t`` (s, any shape); see :class:`GaitPhase`."""
    tm = _timing(footsteps, gait, t)
    in_ss, k = tm["in_ss"], tm["k"]
    swing_left = footsteps.swing_is_left(k)
    phase = jnp.where(in_ss, jnp.where(swing_left, RIGHT_STANCE, LEFT_STANCE), DOUBLE_SUPPORT)
    progress = jnp.where(in_ss, tm["s_ss"], tm["s_ds"])
    dt = tm["t"].dtype
    contact = jnp.stack([~(in_ss & swing_left), ~(in_ss & ~swing_left)], -1).astype(dt)
    return GaitPhase(k, phase.astype(jnp.int32), in_ss, progress, contact, swing_left)


def _zmp_knots(footsteps: Footsteps) -> jax.Array:
    """(S+2, 3) ZMP support points: feet midpoint, stance foot of each swing, final midpoint."""
    seq = footsteps.sequence()[:, :3]
    S = footsteps.num_swings
    first = 0.5 * (seq[0] + seq[1])
    last = 0.5 * (seq[S] + seq[S + 1])
    return jnp.concatenate([first[None], seq[1:S + 1], last[None]], 0)


@jax.jit
def zmp_reference(footsteps: Footsteps, gait: GaitParams, t):
    """Piecewise-linear ZMP reference (world frame, m) at time(s) ``t`` (s, any shape).

    At the start feet's midpoint during the initial hold; at the stance foot's sole centre
    during single support; moving linearly from one support point to the next during
    double support; at the final feet's midpoint at the end.

    Returns:
      ``(zmp (..., 2), phase: GaitPhase)``. The height of the support point (the ZMP plane,
      for the virtual support polygon on uneven terrain) is :func:`zmp_height`.
    """
    p = _zmp_point(footsteps, gait, t)
    return p[..., :2], gait_phase(footsteps, gait, t)


def _zmp_point(footsteps, gait, t):
    tm = _timing(footsteps, gait, t)
    knots = _zmp_knots(footsteps)
    k, s = tm["k"], tm["s_ds"][..., None]
    return knots[k] + (knots[k + 1] - knots[k]) * s


@jax.jit
def zmp_height(footsteps: Footsteps, gait: GaitParams, t) -> jax.Array:
    """Height (m) of the ZMP reference's support point, interpolated like the ZMP (...)."""
    return _zmp_point(footsteps, gait, t)[..., 2]


def min_jerk(s):
    """Minimum-jerk blend 10s³−15s⁴+6s⁵ on s ∈ [0,1] and its 1st/2nd derivatives in s."""
    s2 = s * s
    return (s2 * s * (10.0 - 15.0 * s + 6.0 * s2), 30.0 * s2 * (1.0 - s) ** 2,
            60.0 * s * (1.0 - s) * (1.0 - 2.0 * s))


def _bump(s):
    """Bump 64 s³(1−s)³ (peak 1 at s=½, zero value/slope/curvature at 0 and 1) and derivatives."""
    a, b = s * (1.0 - s), 1.0 - 2.0 * s
    return 64.0 * a ** 3, 192.0 * a * a * b, 384.0 * a * (b * b - a)


@jax.jit
def support_height(footsteps: Footsteps, gait: GaitParams, t):
    """Support level under the CoM (m) and its rate (m/s) and acceleration (m/s²) at ``t``.

    The level is the mean height of the two feet's footholds; over each step cycle (DS+SS
    of swing k) it blends from its value before swing k to its value after it with a
    minimum-jerk profile, so it is C² and flat (zero rate) on flat ground. The CoM
    reference height is ``support level + gait.com_height``.
    """
    tm = _timing(footsteps, gait, t)
    S = footsteps.num_swings
    z = footsteps.sequence()[:, 2]
    level = 0.5 * (z[:-1] + z[1:])  # (S+1,): level after j swings
    tc = tm["tc"]
    x = tm["tau"] / tc
    k = jnp.clip(jnp.floor(x), 0, S - 1).astype(jnp.int32)
    s = jnp.clip(x - k.astype(x.dtype), 0.0, 1.0)
    inside = (x >= 0) & (x < S)
    q, dq, ddq = min_jerk(s)
    dz = level[k + 1] - level[k]
    return (level[k] + dz * q, jnp.where(inside, dz * dq / tc, 0.0),
            jnp.where(inside, dz * ddq / (tc * tc), 0.0))


# --------------------------------------------------------------------------------------
# Swing-foot trajectories
# --------------------------------------------------------------------------------------


@jax.jit
def swing_trajectory(start, end, clearance, duration, s):
    """Swing-foot pose, velocity and acceleration between two footholds.

    xy and yaw follow a minimum-jerk (quintic) blend; z is the quintic blend of the two
    footholds' heights plus ``clearance · 64 s³(1−s)³``. Velocity and acceleration are zero
    at lift-off (s=0) and touchdown (s=1); on flat ground the apex (s=½) is ``clearance``.

    Args:
      start, end: (..., 4) footholds ``(x, y, z, yaw)`` (m, rad), world frame.
      clearance: apex height above the line between the footholds, m.
      duration: swing (single-support) duration, s.
      s: (...) normalised time in [0, 1] (clipped).

    Returns:
      ``(pose, vel, acc)``, each (..., 4): m, m/s, m/s² (yaw: rad, rad/s, rad/s²).
    """
    start, end = jnp.asarray(start), jnp.asarray(end)
    s = jnp.clip(jnp.asarray(s, start.dtype), 0.0, 1.0)[..., None]
    d = end - start
    d = d.at[..., 3].set(jnp.arctan2(jnp.sin(d[..., 3]), jnp.cos(d[..., 3])))
    q, dq, ddq = min_jerk(s)
    b, db, ddb = _bump(s)
    ez = jnp.zeros(4, start.dtype).at[2].set(1.0)
    T = jnp.asarray(duration, start.dtype)
    pos = start + d * q + clearance * b * ez
    vel = (d * dq + clearance * db * ez) / T
    acc = (d * ddq + clearance * ddb * ez) / (T * T)
    return pos, vel, acc


class FootTrajectories(PyTreeNode):
    """Foot references at time(s) ``t`` (shape ``...``), sole-centre poses in world frame.

    ``left``/``right``: (..., 4) pose (x, y, z, yaw) (m, rad); ``*_vel`` (m/s, rad/s),
    ``*_acc`` (m/s², rad/s²); ``contact`` (..., 2) float: [left, right] is a support foot.
    A support foot is fixed at its foothold (zero velocity and acceleration)."""

    left: jax.Array
    left_vel: jax.Array
    left_acc: jax.Array
    right: jax.Array
    right_vel: jax.Array
    right_acc: jax.Array
    contact: jax.Array


@jax.jit
def foot_trajectories(footsteps: Footsteps, gait: GaitParams, t) -> FootTrajectories:
    """Left/right foot pose, velocity, acceleration at time(s) ``t`` (s, any shape).

    The swinging foot of swing k moves from ``sequence[k]`` to ``sequence[k+2]`` during
    ``SS_k`` (:func:`swing_trajectory`); otherwise each foot rests on its latest foothold.
    """
    tm = _timing(footsteps, gait, t)
    seq = footsteps.sequence()
    S = footsteps.num_swings
    k, in_ss = tm["k"], tm["in_ss"][..., None]
    kk = jnp.minimum(k, S - 1)
    sp, sv, sa = swing_trajectory(seq[kk], seq[kk + 2], gait.swing_clearance,
                                  tm["ss"], tm["s_ss"])
    a_pose = jnp.where(in_ss, sp, seq[k])  # the foot that swings in cycle k
    zero = jnp.zeros_like(sp)
    a_vel, a_acc = jnp.where(in_ss, sv, zero), jnp.where(in_ss, sa, zero)
    b_pose = seq[k + 1]  # the stance foot of cycle k
    left = footsteps.swing_is_left(k)[..., None]
    ph = gait_phase(footsteps, gait, t)
    return FootTrajectories(
        left=jnp.where(left, a_pose, b_pose), left_vel=jnp.where(left, a_vel, zero),
        left_acc=jnp.where(left, a_acc, zero), right=jnp.where(left, b_pose, a_pose),
        right_vel=jnp.where(left, zero, a_vel), right_acc=jnp.where(left, zero, a_acc),
        contact=ph.contact)


# --------------------------------------------------------------------------------------
# The whole reference on a time grid, and sampling it inside a simulation
# --------------------------------------------------------------------------------------

_INTERP_FIELDS = ("zmp", "zmp_z", "com", "com_vel", "com_acc", "zmp_cart", "dcm", "left",
                  "left_vel", "left_acc", "right", "right_vel", "right_acc", "progress")
_NEAREST_FIELDS = ("contact", "phase", "cycle")


class WalkingReference(PyTreeNode):
    """A walking reference on a uniform time grid ``t_k = k·dt`` (T samples), world frame.

    Attributes:
      t: (T,) s.   dt: () s.
      zmp: (T, 2) ZMP reference, m.   zmp_z: (T,) its support-point height, m.
      com: (T, 3) CoM reference (xy from preview control, z = support level + com_height), m.
      com_vel, com_acc: (T, 3) m/s, m/s².
      zmp_cart: (T, 2) cart-table ZMP of the planned CoM (what the LIPM plan achieves), m.
      dcm: (T, 2) divergent component of motion ``c + ċ/ω``, m.
      left, right: (T, 4) sole-centre pose (x, y, z, yaw), m / rad.
      left_vel, right_vel, left_acc, right_acc: (T, 4) m/s (rad/s), m/s² (rad/s²).
      contact: (T, 2) float 0/1, [left, right] support flags.
      phase: (T,) int (:data:`DOUBLE_SUPPORT`, :data:`LEFT_STANCE`, :data:`RIGHT_STANCE`).
      cycle: (T,) int swing index. progress: (T,) progress through the current DS/SS.
      footsteps: the :class:`Footsteps` plan (for footprints in plots).
      omega: () LIPM ω = √(g/z_c), 1/s.
    """

    t: jax.Array
    dt: jax.Array
    zmp: jax.Array
    zmp_z: jax.Array
    com: jax.Array
    com_vel: jax.Array
    com_acc: jax.Array
    zmp_cart: jax.Array
    dcm: jax.Array
    left: jax.Array
    left_vel: jax.Array
    left_acc: jax.Array
    right: jax.Array
    right_vel: jax.Array
    right_acc: jax.Array
    contact: jax.Array
    phase: jax.Array
    cycle: jax.Array
    progress: jax.Array
    footsteps: Footsteps
    omega: jax.Array

    @property
    def num_samples(self) -> int:
        return self.t.shape[-1]


class ReferenceSample(PyTreeNode):
    """:class:`WalkingReference` at one time ``t`` (s): the same fields without the T axis
    (continuous ones linearly interpolated, ``contact``/``phase``/``cycle`` from the
    nearest sample)."""

    t: jax.Array
    zmp: jax.Array
    zmp_z: jax.Array
    com: jax.Array
    com_vel: jax.Array
    com_acc: jax.Array
    zmp_cart: jax.Array
    dcm: jax.Array
    left: jax.Array
    left_vel: jax.Array
    left_acc: jax.Array
    right: jax.Array
    right_vel: jax.Array
    right_acc: jax.Array
    progress: jax.Array
    contact: jax.Array
    phase: jax.Array
    cycle: jax.Array


def walking_reference(gait: GaitParams, footsteps: Footsteps, dt: float = 0.005,
                      preview: PreviewParams | None = None,
                      num_samples: int | None = None, com0=None,
                      gains: PreviewGains | None = None) -> WalkingReference:
    """The full walking reference on a time grid (the controller's ``reference(t)`` source).

    Args:
      gait: :class:`GaitParams` (its leaves may be traced/vmapped).
      footsteps: :class:`Footsteps` (e.g. :func:`footstep_plan` of the same gait).
      dt: grid period, s (static Python float; 5 ms default).
      preview: :class:`PreviewParams` (Qe, R leaves; horizon static, s); default
        ``PreviewParams()`` (Qe 1, R 1e-6, 1.6 s).
      num_samples: static T; default :func:`reference_length` (needs concrete durations).
        Samples past the end of the walk hold the final standing pose.
      com0: optional (2,) initial CoM xy (m); default the start feet's midpoint.
      gains: optional precomputed :class:`PreviewGains` for ``(dt, com_height, gravity)``;
        by default they are solved in JAX from the gait's ``com_height``/``gravity``.

    Returns:
      :class:`WalkingReference`. CoM xy comes from preview control of the cart-table model
      at ``z_c = gait.com_height`` over the piecewise-linear ZMP reference; CoM z is
      :func:`support_height` + ``com_height`` (flat: constant).
    """
    if num_samples is None:
        num_samples = reference_length(gait, dt)
    preview = PreviewParams() if preview is None else preview
    return _walking_reference(gait, footsteps, preview, com0, gains, float(dt), int(num_samples))


@functools.partial(jax.jit, static_argnums=(5, 6))
def _walking_reference(gait, footsteps, preview, com0, gains, dt, num_samples):
    """Body of :func:`walking_reference` (jitted so eager callers don't dispatch op by op)."""
    dtype = footsteps.footholds.dtype
    t = jnp.arange(num_samples, dtype=dtype) * jnp.asarray(dt, dtype)
    zmp, ph = zmp_reference(footsteps, gait, t)
    zmp_z = zmp_height(footsteps, gait, t)
    hsteps = round(float(preview.horizon) / float(dt))
    if gains is None:
        gains = preview_gains(dt, gait.com_height, gait.gravity, preview.qe, preview.r, hsteps,
                              dtype=dtype)
    x0 = None
    if com0 is not None:
        x0 = jnp.zeros((3, 2), dtype).at[0].set(jnp.asarray(com0, dtype))
    c, cd, cdd, pc = preview_com_trajectory(zmp, dt, gait.com_height, gait.gravity,
                                            gains=gains, x0=x0)
    z, zd, zdd = support_height(footsteps, gait, t)
    com = jnp.concatenate([c, (z + gait.com_height)[:, None]], -1)
    com_vel = jnp.concatenate([cd, zd[:, None]], -1)
    com_acc = jnp.concatenate([cdd, zdd[:, None]], -1)
    omega = lipm_omega(gait.com_height, gait.gravity).astype(dtype)
    feet = foot_trajectories(footsteps, gait, t)
    return WalkingReference(
        t=t, dt=jnp.asarray(dt, dtype), zmp=zmp, zmp_z=zmp_z, com=com, com_vel=com_vel,
        com_acc=com_acc, zmp_cart=pc, dcm=c + cd / omega, left=feet.left,
        left_vel=feet.left_vel, left_acc=feet.left_acc, right=feet.right,
        right_vel=feet.right_vel, right_acc=feet.right_acc, contact=feet.contact,
        phase=ph.phase, cycle=ph.cycle, progress=ph.progress, footsteps=footsteps, omega=omega)


@jax.jit
def sample(ref: WalkingReference, t) -> ReferenceSample:
    """The reference at time ``t`` (s, scalar; vmap for many): jittable dynamic indexing.

    Continuous quantities are linearly interpolated between the two neighbouring grid
    samples; discrete ones (``contact``, ``phase``, ``cycle``) come from the nearest sample.
    ``t`` is clipped to the grid ``[0, (T-1)·dt]``."""
    T = ref.num_samples
    t = jnp.asarray(t, ref.t.dtype)
    x = jnp.clip(t / ref.dt, 0.0, T - 1)
    i = jnp.clip(jnp.floor(x).astype(jnp.int32), 0, max(T - 2, 0))
    w = jnp.clip(x - i.astype(x.dtype), 0.0, 1.0)
    j = jnp.clip(jnp.round(x).astype(jnp.int32), 0, T - 1)
    i1 = jnp.minimum(i + 1, T - 1)
    out = {}
    for name in _INTERP_FIELDS:
        a = getattr(ref, name)
        out[name] = a[i] * (1.0 - w) + a[i1] * w
    for name in _NEAREST_FIELDS:
        out[name] = getattr(ref, name)[j]
    return ReferenceSample(t=t, **out)
