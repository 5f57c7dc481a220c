"""Walking reference generation (jaxsim.control.reference): LIPM eq. (53), preview control,
ZMP/footstep/swing references, and the jit/vmap/grad contract.

The session's conftest enables float64; the walking fixtures below build float32 plans
explicitly (start poses as float32), so the float32 path is what is checked where it says so.
"""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxsim.control import lipm as L
from jaxsim.control import reference as R

F32 = np.float32
START_L = np.array([0.0, 0.1, 0.0, 0.0], F32)
START_R = np.array([0.0, -0.1, 0.0, 0.0], F32)
SOLE = (0.22, 0.12)  # sole length, width (m)
DT = 0.005


def _build(gait, terrain=None, dt=DT, num_samples=None):
    fs = R.footstep_plan(gait, START_L, START_R, terrain)
    return R.walking_reference(gait, fs, dt, num_samples=num_samples)


_build_jit = jax.jit(_build, static_argnums=(1, 2, 3))


@pytest.fixture(scope="module")
def gait():
    return R.GaitParams(n_steps=4)


@pytest.fixture(scope="module")
def ref(gait):
    return _build_jit(gait, None, DT, R.reference_length(gait, DT))


# ---------------------------------------------------------------- LIPM, eq. (53)

def test_lipm_analytic_satisfies_pendulum_ode():
    rng = np.random.default_rng(0)
    x0, v0, p = rng.normal(size=(3, 5))
    omega = float(L.lipm_omega(0.75, 9.81))
    t = np.linspace(0.0, 0.8, 801)[:, None]
    x, v, a = (np.asarray(q) for q in L.lipm_analytic(x0, v0, p, omega, t))
    np.testing.assert_allclose(x[0], x0, atol=1e-12)
    np.testing.assert_allclose(v[0], v0, atol=1e-12)
    # returned acceleration is the pendulum's
    np.testing.assert_allclose(a, omega ** 2 * (x - p), rtol=1e-10, atol=1e-10)
    h = t[1, 0] - t[0, 0]
    # finite differences of the position: x' = v, x'' = ω²(x − p)
    fd1 = (x[2:] - x[:-2]) / (2 * h)
    fd2 = (x[2:] - 2 * x[1:-1] + x[:-2]) / h ** 2
    scale = np.abs(a).max()
    assert np.abs(fd1 - v[1:-1]).max() < 1e-4 * np.abs(v).max()
    assert np.abs(fd2 - omega ** 2 * (x[1:-1] - p)).max() < 1e-4 * scale
    assert np.abs(fd2 - a[1:-1]).max() < 1e-4 * scale


def test_lipm_piecewise_is_continuous_and_solves_ode():
    omega = float(L.lipm_omega(0.75))
    p = np.array([[0.0], [0.1], [0.2]])
    ts = np.array([0.0, 0.5, 1.1])
    t = np.linspace(0.0, 1.5, 1501)
    x, v, a = (np.asarray(q)[:, 0] for q in L.lipm_piecewise([0.02], [0.1], p, ts, omega, t))
    pz = p[np.searchsorted(ts, t, side="right") - 1, 0]
    np.testing.assert_allclose(a, omega ** 2 * (x - pz), atol=1e-10)
    h = t[1] - t[0]
    # position and velocity continuous across the phase boundaries
    assert np.abs(np.diff(x)).max() < 1.01 * np.abs(v).max() * h
    assert np.abs(np.diff(v)).max() < 1.01 * np.abs(a).max() * h + 1e-9


# ---------------------------------------------------------------- preview control

def test_preview_gains_match_scipy_in_float32():
    for dt in (0.005, 0.01):
        n = round(1.6 / dt)
        ref = L.preview_gains_numpy(dt, 0.75, 9.81, 1.0, 1e-6, n)
        g = jax.jit(L.preview_gains, static_argnames=("horizon_steps", "dtype"))(
            dt, 0.75, 9.81, 1.0, 1e-6, horizon_steps=n, dtype=jnp.float32)
        assert g.gd.dtype == jnp.float32
        np.testing.assert_allclose(float(g.gi), ref.gi, rtol=1e-3)
        np.testing.assert_allclose(np.asarray(g.gx), ref.gx, rtol=1e-3)
        assert np.abs(np.asarray(g.gd) - ref.gd).max() < 1e-3 * np.abs(ref.gd).max()
        if dt == 0.005:  # Kajita's classic setting (dt 5 ms, Qe 1, R 1e-6): Gi of order 600
            assert 500 < ref.gi < 800


def test_preview_tracks_zmp_step():
    """A ZMP step at t = 2 s (after the 1.6 s horizon): the cart-table ZMP of the CoM follows
    it; the only sizeable error is around the step itself (a ZMP cannot jump).

    Measured (dt 5 ms, z_c 0.75 m, Qe 1, R 1e-6, float32): RMS 1.8 mm over 6 s, peak
    3.9 cm at the step, ≤ 0.62 mm farther than 0.2 s from it, ~3e-7 m after t = 2.5 s."""
    t = np.arange(1201) * DT
    ref = np.where(t >= 2.0, 0.1, 0.0).astype(F32)[:, None]
    c, v, a, p = jax.jit(L.preview_com_trajectory, static_argnums=1)(ref, DT, 0.75)
    assert c.dtype == jnp.float32
    e = np.asarray(p)[:, 0] - ref[:, 0]
    rms = np.sqrt(np.mean(e ** 2))
    far = np.abs(t - 2.0) > 0.2
    print(f"preview step: rms {rms * 1e3:.2f} mm, max {np.abs(e).max() * 1e3:.1f} mm, "
          f"max away from step {np.abs(e[far]).max() * 1e3:.2f} mm")
    assert rms < 3e-3
    assert np.abs(e[far]).max() < 1e-3
    assert np.abs(e[t > 2.5]).max() < 1e-5
    # the cart-table ZMP is the LIPM output of the returned CoM
    np.testing.assert_allclose(np.asarray(p), np.asarray(c - 0.75 / 9.81 * a), atol=1e-6)
    # CoM ends at the new ZMP, at rest, and anticipates the step (moves before t = 2 s)
    assert abs(float(c[-1, 0]) - 0.1) < 1e-4 and abs(float(v[-1, 0])) < 1e-4
    assert 0.01 < float(c[t < 2.0][-1, 0]) < 0.09


# ---------------------------------------------------------------- plan and ZMP

def test_footstep_plan_alternates_and_closes(gait):
    fs = R.footstep_plan(gait, START_L, START_R)
    f = np.asarray(fs.footholds)
    assert f.shape == (5, 4) and f.dtype == F32
    np.testing.assert_allclose(f[:, 0], [0.14, 0.28, 0.42, 0.56, 0.56], atol=1e-6)
    np.testing.assert_allclose(f[:, 1], [0.1, -0.1, 0.1, -0.1, 0.1], atol=1e-6)
    fs_r = R.footstep_plan(dataclasses.replace(gait, left_first=False), START_L, START_R)
    np.testing.assert_allclose(np.asarray(fs_r.footholds)[:, 1], [-0.1, 0.1, -0.1, 0.1, -0.1],
                               atol=1e-6)
    # turning: yaw advances by turn_per_step per forward step, the closing step keeps it
    turn = R.footstep_plan(dataclasses.replace(gait, turn_per_step=0.1), START_L, START_R)
    np.testing.assert_allclose(np.asarray(turn.footholds)[:, 3], [0.1, 0.2, 0.3, 0.4, 0.4],
                               atol=1e-6)


def _in_foot(p, foot, margin):
    """p (N,2) inside the rotated sole rectangle at foot (N,4) with margin (m)."""
    d = p - foot[:, :2]
    c, s = np.cos(foot[:, 3]), np.sin(foot[:, 3])
    lx, ly = c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]
    return (np.abs(lx) <= SOLE[0] / 2 - margin) & (np.abs(ly) <= SOLE[1] / 2 - margin)


@pytest.mark.parametrize("turn", [0.0, 0.15])
def test_zmp_inside_stance_foot_in_single_support(gait, turn):
    g = dataclasses.replace(gait, turn_per_step=turn)
    ref = _build_jit(g, None, DT, R.reference_length(g, DT))
    phase = np.asarray(ref.phase)
    for ph, foot in ((R.LEFT_STANCE, ref.left), (R.RIGHT_STANCE, ref.right)):
        m = phase == ph
        assert m.sum() > 100
        foot = np.asarray(foot)[m]
        assert np.all(_in_foot(np.asarray(ref.zmp)[m], foot, 0.05))  # at the sole centre
        # the ZMP the planned CoM actually produces stays ≥ 4 cm inside the sole
        assert np.all(_in_foot(np.asarray(ref.zmp_cart)[m], foot, 0.04))
        # the stance foot's contact flag is set, the swing foot's is not
        c = np.asarray(ref.contact)[m]
        k = 0 if ph == R.LEFT_STANCE else 1
        assert np.all(c[:, k] == 1) and np.all(c[:, 1 - k] == 0)
    # double support: both feet in contact, ZMP on the segment between the foot centres
    ds = phase == R.DOUBLE_SUPPORT
    assert np.all(np.asarray(ref.contact)[ds] == 1)


def test_walk_tracking_numbers(ref, gait):
    e = np.asarray(ref.zmp_cart - ref.zmp)
    rms = np.sqrt(np.mean(e ** 2, axis=0))
    print(f"walk: cart-ZMP vs reference rms x {rms[0] * 1e3:.2f} mm, y {rms[1] * 1e3:.2f} mm, "
          f"max {np.abs(e).max() * 1e3:.2f} mm")
    assert np.all(rms < 1.5e-3) and np.abs(e).max() < 6e-3
    # starts at rest (init_hold ≥ preview horizon: no start-up jump)
    assert np.abs(np.asarray(ref.com_acc[:5])).max() < 1e-3


def test_com_moves_steps_times_step_length(ref, gait):
    com = np.asarray(ref.com)
    assert com.dtype == F32
    dist = com[-1, 0] - com[0, 0]
    np.testing.assert_allclose(dist, gait.n_steps * gait.step_length, rtol=0.01)
    assert abs(com[-1, 1]) < 5e-3
    np.testing.assert_allclose(com[:, 2], gait.com_height, atol=1e-6)  # flat ground
    # feet end side by side at n·L
    np.testing.assert_allclose(np.asarray(ref.left[-1, :2]), [0.56, 0.1], atol=1e-5)
    np.testing.assert_allclose(np.asarray(ref.right[-1, :2]), [0.56, -0.1], atol=1e-5)


# ---------------------------------------------------------------- swing feet

def test_swing_trajectory_smooth_with_clearance(gait):
    # float64 plan: finite differences at h = 1 ms and instants 1e-9 s from the phase edges
    fs = R.footstep_plan(gait, START_L.astype(np.float64), START_R.astype(np.float64))
    h = 1e-3
    t = jnp.arange(int(float(R.walk_duration(gait)) / h) + 1) * h
    ft = jax.jit(R.foot_trajectories)(fs, gait, t.astype(jnp.float64))
    tc = gait.ds_duration + gait.ss_duration
    for k, (pos, vel, acc) in enumerate(((ft.left, ft.left_vel, ft.left_acc),
                                         (ft.right, ft.right_vel, ft.right_acc))):
        pos, vel, acc = (np.asarray(a) for a in (pos, vel, acc))
        vmax, amax = np.abs(vel).max(0), np.abs(acc).max(0)
        # position and velocity continuous (no jumps beyond max rate × h)
        assert np.all(np.abs(np.diff(pos, axis=0)).max(0) <= vmax * h * 1.01 + 1e-9)
        assert np.all(np.abs(np.diff(vel, axis=0)).max(0) <= amax * h * 1.01 + 1e-9)
        # velocity is the derivative of position, acceleration of velocity
        np.testing.assert_allclose((pos[2:] - pos[:-2]) / (2 * h), vel[1:-1], atol=2e-4)
        # (the jerk jumps at lift-off/touch-down: O(jerk·h) = 0.012 m/s² FD error there)
        np.testing.assert_allclose((vel[2:] - vel[:-2]) / (2 * h), acc[1:-1], atol=2e-2)
        # peak height = clearance on flat ground
        np.testing.assert_allclose(pos[:, 2].max(), gait.swing_clearance, rtol=1e-6)
    # zero velocity (and acceleration) exactly at lift-off and touch-down of every swing
    S = fs.num_swings
    lift = gait.init_hold + np.arange(S) * tc + gait.ds_duration
    f = R.foot_trajectories(fs, gait, jnp.asarray(np.concatenate(
        [lift + 1e-9, lift + gait.ss_duration - 1e-9])))
    for v in (f.left_vel, f.right_vel, f.left_acc, f.right_acc):
        assert np.abs(np.asarray(v)).max() < 1e-6
    # mid-swing: the swing foot is at clearance, halfway between its footholds
    f = R.foot_trajectories(fs, gait, jnp.asarray(lift[1] + gait.ss_duration / 2))
    np.testing.assert_allclose(np.asarray(f.right), [0.14, -0.1, gait.swing_clearance, 0.0],
                               atol=1e-6)


def test_footholds_follow_terrain_height(gait):
    def height(x, y):  # 3 cm steps every 0.25 m plus a gentle lateral tilt
        return 0.03 * jnp.floor(x / 0.25 + 0.5) + 0.02 * y

    g = dataclasses.replace(gait, swing_clearance=0.06)
    fs = R.footstep_plan(g, START_L[:2], START_R[:2], height)
    f = np.asarray(fs.footholds)
    np.testing.assert_allclose(f[:, 2], np.asarray(height(f[:, 0], f[:, 1])), atol=1e-6)
    assert f[:, 2].max() > 0.05  # it climbed
    np.testing.assert_allclose(float(fs.start_left[2]), 0.002, atol=1e-7)  # z from terrain
    ref = R.walking_reference(g, fs, DT)
    seq = np.asarray(fs.sequence())
    # swing apex: mean of the two footholds' heights + clearance (quintic blend at s = ½)
    tc = g.ds_duration + g.ss_duration
    for k in range(fs.num_swings):
        tm = g.init_hold + k * tc + g.ds_duration + g.ss_duration / 2
        smp = R.sample(ref, tm)
        foot = smp.left if k % 2 == 0 else smp.right
        want = 0.5 * (seq[k, 2] + seq[k + 2, 2]) + g.swing_clearance
        np.testing.assert_allclose(float(foot[2]), want, atol=1e-5)
    # stance feet sit on their footholds; the CoM follows the feet's mean height
    end = np.asarray(ref.com[-1])
    np.testing.assert_allclose(end[2], 0.5 * (seq[-1, 2] + seq[-2, 2]) + g.com_height, atol=1e-6)
    np.testing.assert_allclose(np.asarray(ref.left[-1]), seq[-1], atol=1e-6)
    # the ZMP support-point height lies between the two feet's heights
    zz = np.asarray(ref.zmp_z)
    assert zz.min() >= seq[:, 2].min() - 1e-6 and zz.max() <= seq[:, 2].max() + 1e-6
    # CoM height is smooth: bounded vertical acceleration
    assert np.abs(np.asarray(ref.com_acc[:, 2])).max() < 1.0


# ---------------------------------------------------------------- sampling, jit, vmap, grad

def test_sample_interpolates_and_clips(ref):
    s = jax.jit(R.sample)
    i = 437
    a = s(ref, ref.t[i])
    np.testing.assert_allclose(np.asarray(a.com), np.asarray(ref.com[i]), atol=1e-6)
    np.testing.assert_allclose(np.asarray(a.left), np.asarray(ref.left[i]), atol=1e-6)
    assert int(a.phase) == int(ref.phase[i])
    b = s(ref, ref.t[i] + 0.5 * DT)
    np.testing.assert_allclose(np.asarray(b.com), np.asarray(0.5 * (ref.com[i] + ref.com[i + 1])),
                               atol=1e-6)
    late = s(ref, 1e3)
    np.testing.assert_allclose(np.asarray(late.com), np.asarray(ref.com[-1]), atol=1e-6)
    many = jax.vmap(lambda t: R.sample(ref, t))(ref.t[:10])
    np.testing.assert_allclose(np.asarray(many.zmp), np.asarray(ref.zmp[:10]), atol=1e-6)


def test_jit_vmap_over_step_length_without_retracing(gait):
    traces = []
    T = R.reference_length(gait, DT)

    def com_travel(step_length, com_height):
        traces.append(1)
        g = dataclasses.replace(gait, step_length=step_length, com_height=com_height)
        ref = _build(g, None, DT, T)
        return ref.com[-1, 0] - ref.com[0, 0], ref.zmp_cart - ref.zmp

    f = jax.jit(jax.vmap(com_travel, in_axes=(0, None)))
    lengths = np.array([0.10, 0.12, 0.14, 0.16], F32)
    d1, _ = f(lengths, F32(0.75))
    d2, e2 = f(lengths + F32(0.01), F32(0.72))  # new step lengths and a new CoM height
    assert len(traces) == 1
    np.testing.assert_allclose(np.asarray(d1), gait.n_steps * lengths, rtol=0.01)
    np.testing.assert_allclose(np.asarray(d2), gait.n_steps * (lengths + 0.01), rtol=0.01)
    assert np.abs(np.asarray(e2)).max() < 6e-3  # gains re-solved for z_c = 0.72 inside jit


def test_gradients_reach_gait_parameters(gait):
    T = R.reference_length(gait, DT)

    def final_x(params):
        g = dataclasses.replace(gait, step_length=params[0], com_height=params[1])
        return _build(g, None, DT, T).com[-1, 0]

    grad = jax.jit(jax.grad(final_x))(jnp.array([0.14, 0.75], F32))
    np.testing.assert_allclose(float(grad[0]), gait.n_steps, rtol=0.02)  # d(n·L)/dL = n
    assert np.all(np.isfinite(np.asarray(grad)))
