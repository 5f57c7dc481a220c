"""The one walk-metrics function (jaxsim.control.metrics.walk_metrics) on samples built by
hand, where every metric is known: a three-step walk whose third step misses its foothold
and whose robot falls at a known sample; the metrics stop at the fall, the steps count up to
the first miss, the distance is the feet's advance along the start heading."""

import jax.numpy as jnp
import numpy as np

from jaxsim.control import metrics
from jaxsim.control.reference import Footsteps, GaitParams

DT = 0.005
T = 240  # 1.2 s of samples


def _walk(fall_at=None, diverged=False, frozen=False, nan_at=None):
    gait = GaitParams(step_length=0.1, ss_duration=0.2, ds_duration=0.1, init_hold=0.1,
                      n_steps=3, left_first=True, close_feet=False)
    t = DT * (np.arange(T) + 1)
    yaw0 = 0.3  # start heading: the walk goes along (cos 0.3, sin 0.3)
    fwd = np.array([np.cos(yaw0), np.sin(yaw0)])
    side = np.array([-np.sin(yaw0), np.cos(yaw0)])
    start = np.array([[*(0.1 * side), 0.0, yaw0], [*(-0.1 * side), 0.0, yaw0]])
    holds = np.array([[*(0.1 * fwd * (k + 1) + (0.1 if k % 2 == 0 else -0.1) * side), 0.0, yaw0]
                      for k in range(3)])
    feet = np.repeat(start[None, :, :3], T, 0)
    for k in range(3):  # touchdown k at the end of its swing: 0.1 + (k+1) * 0.3 s
        foot = k % 2
        target = holds[k, :3] + (np.array([0.08, 0, 0]) if k == 2 else 0.0)  # 3rd misses
        feet[t >= 0.1 + (k + 1) * 0.3, foot] = target
    base = np.full(T, 0.7)
    if fall_at is not None:
        base[fall_at:] = 0.2
    if nan_at is not None:
        base[nan_at:] = np.nan
    zmp_err = np.where(np.arange(T) <= (fall_at if fall_at is not None else T), 0.01, 0.5)
    margin = np.full(T, 0.03)
    margin[50] = 0.004  # inside the hull, but not by 1 cm
    support = np.ones(T, bool)
    support[60:64] = False  # four samples without a loaded sole point
    samples = {
        "time": jnp.asarray(t, jnp.float32),
        "zmp": jnp.asarray(np.c_[zmp_err, np.zeros(T)], jnp.float32),
        "support": jnp.asarray(support), "zmp_margin": jnp.asarray(margin, jnp.float32),
        "yaw_moment": jnp.full((T,), 2.0, jnp.float32),
        "com": jnp.zeros((T, 3), jnp.float32), "feet": jnp.asarray(feet, jnp.float32),
        "base_height": jnp.asarray(base, jnp.float32),
        "fall_ground": jnp.zeros((T, 2), bool),
        "contact_force_total": jnp.asarray(np.linspace(0, 450, T), jnp.float32),
        "penetration": jnp.asarray(np.linspace(-0.01, 0.002, T), jnp.float32)}
    fs = Footsteps(jnp.asarray(holds, jnp.float32), jnp.asarray(start[0], jnp.float32),
                   jnp.asarray(start[1], jnp.float32), True)
    zeros = jnp.zeros((T, 2), jnp.float32), jnp.zeros((T, 3), jnp.float32)
    out = metrics.walk_metrics(samples, *zeros, gait, fs, jnp.asarray(diverged),
                               jnp.asarray(frozen))
    return {k: np.asarray(v) for k, v in out.items()}, t


def test_metrics_of_a_walk_without_fall():
    m, t = _walk()
    assert not m["fell"] and np.isnan(m["fall_time"]) and not m["diverged"]
    # steps 1 and 2 land on their footholds, the third 8 cm off: two completed
    assert m["steps_requested"] == 3 and m["steps_completed"] == 2
    # the feet end on foothold 2 and 8 cm (world x) past foothold 3: their midpoint is
    # 0.25 m along the heading plus the 4 cm offset's projection on it
    np.testing.assert_allclose(m["distance"], 0.25 + 0.04 * np.cos(0.3), rtol=1e-5)
    n_sup = T - 4
    np.testing.assert_allclose(m["zmp_in_support_fraction"], (n_sup - 1) / n_sup, rtol=1e-6)
    np.testing.assert_allclose(m["zmp_margin_min"], 0.004, rtol=1e-6)
    np.testing.assert_allclose(m["zmp_tracking_rms"], 0.01, rtol=1e-6)
    np.testing.assert_allclose(m["com_tracking_rms"], 0.0, atol=0)
    np.testing.assert_allclose(m["yaw_moment_rms"], 2.0, rtol=1e-6)
    np.testing.assert_allclose(m["peak_contact_force"], 450.0, rtol=1e-6)
    np.testing.assert_allclose(m["max_penetration"], 0.002, rtol=1e-5)


def test_metrics_stop_at_the_fall():
    """Base below 0.45 m from sample 120 (t = 0.605 s): the fall time is that sample's, the
    second step (checked at 0.8 s) comes after it, and the tracking error after the fall
    (0.5 m) does not count."""
    m, t = _walk(fall_at=120)
    assert m["fell"] and not m["diverged"]
    np.testing.assert_allclose(m["fall_time"], t[120], rtol=1e-6)
    assert m["steps_completed"] == 1
    np.testing.assert_allclose(m["zmp_tracking_rms"], 0.01, rtol=1e-6)
    n_sup = 121 - 4
    np.testing.assert_allclose(m["zmp_in_support_fraction"], (n_sup - 1) / n_sup, rtol=1e-6)


def test_a_non_finite_state_or_divergence_is_a_fall():
    m, t = _walk(nan_at=100)
    assert m["fell"]
    np.testing.assert_allclose(m["fall_time"], t[100], rtol=1e-6)
    # the integrator froze a diverging state: a fall from the first sample on
    m, t = _walk(diverged=True, frozen=True)
    assert m["fell"] and m["diverged"]
    np.testing.assert_allclose(m["fall_time"], t[0], rtol=1e-6)
    assert m["steps_completed"] == 0
    # diverged by another test (a point sunk too deep), the state finite: fell, no fall time
    m, _ = _walk(diverged=True)
    assert m["fell"] and np.isnan(m["fall_time"]) and m["steps_completed"] == 2
