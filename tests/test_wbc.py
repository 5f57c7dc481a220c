"""Whole-body controller (jaxsim.control.wbc): one QP tick checked against its own
contract (eq. (1) base rows, friction pyramid, contact switching, fixed-iteration
convergence, gradients w.r.t. the gains), then the standing robot held still for 5 s.

The session enables float64; the controller and the rollouts here run in float32 (the
fast default) except the gradient check, which needs float64 finite differences.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxsim import kinematics
from jaxsim.control import plan as plan_lib
from jaxsim.control.plan import default_gait, make_plan, standing_plan
from jaxsim.control.robot_scene import make_setup
from jaxsim.control.run import simulate_walk
from jaxsim.control import wbc
from jaxsim.load import load_mjmodel

F32 = jnp.float32
_command = jax.jit(plan_lib.command)
"""The walking layer's command at a time, one program per plan's shapes."""


@pytest.fixture(scope="module")
def loaded():
    return load_mjmodel("humanoid")


@pytest.fixture(scope="module")
def setup(loaded):
    return make_setup(loaded)


def _stand_command(setup, dtype=F32, contact=(1.0, 1.0)):
    """Zero commanded accelerations at the start pose (the walking layer's standing plan at
    t = 0, i.e. CoM and feet where they are)."""
    gait = default_gait(4)
    plan = standing_plan(setup, make_plan(setup, gait))
    cmd = _command(setup.rmap, plan, 0.0)
    cmd = cmd.replace(contact=jnp.asarray(contact, cmd.contact.dtype))
    return jax.tree_util.tree_map(lambda x: jnp.asarray(x, dtype), cmd)


@pytest.fixture(scope="module")
def solve32(setup):
    m, rm = setup.model, setup.rmap

    @jax.jit
    def f(gains, cmd, qpos, qvel, state):
        return wbc.solve(m, rm, gains, cmd, qpos, qvel, state)

    return f


@pytest.fixture(scope="module")
def standing_tick(setup, solve32):
    st = setup.state0
    cmd = _stand_command(setup)
    out, _ = solve32(wbc.default_gains(F32), cmd, st.qpos, st.qvel,
                     wbc.cold_start_state(setup.model, setup.rmap))
    return cmd, out


def test_base_rows_hold_and_weight_is_carried(setup, standing_tick):
    _, out = standing_tick
    m = setup.model
    weight = float(np.sum(np.asarray(m.body_mass)) * 9.81)
    # eq. (1) base rows M_B q̈ + h_B − J_Bᵀ f = 0 by elimination (float32 round-off)
    assert float(out.base_residual) < 1e-4 * weight
    f = np.asarray(out.force)
    assert abs(f[..., 2].sum() - weight) < 0.02 * weight  # standing: Σ f_z = m g
    assert np.abs(f[..., :2].sum((0, 1))).max() < 0.01 * weight  # no net horizontal push
    assert np.abs(np.asarray(out.qacc)).max() < 1.0  # commanded ≈ zero accelerations
    assert np.all(np.isfinite(np.asarray(out.ctrl)))


def test_friction_pyramid_and_unilaterality(standing_tick):
    _, out = standing_tick
    f = np.asarray(out.force).reshape(-1, 3)
    mu = float(wbc.WBCGains().mu)
    assert np.all(f[:, 2] >= -1e-4)
    # inscribed pyramid: |f_x| + ... each edge pair bounds |f_t,i| ≤ μ f_z
    assert np.all(np.abs(f[:, 0]) <= mu * f[:, 2] + 1e-3)
    assert np.all(np.abs(f[:, 1]) <= mu * f[:, 2] + 1e-3)


def test_swing_foot_carries_no_force(setup, solve32):
    st = setup.state0
    cmd = _stand_command(setup, contact=(1.0, 0.0))  # right foot "swinging"
    out, _ = solve32(wbc.default_gains(F32), cmd, st.qpos, st.qvel,
                     wbc.cold_start_state(setup.model, setup.rmap))
    f = np.asarray(out.force)
    assert np.abs(f[1]).max() == 0.0
    assert f[0, :, 2].sum() > 400.0  # the stance foot takes the weight


@pytest.fixture(scope="module")
def setup64(loaded):
    return make_setup(loaded, dtype=jnp.float64)


def test_fixed_iterations_converge(setup, setup64, solve32):
    """8 active-set iterations from a cold start in float32 against the float64 optimum
    (300 iterations, tiny proximal weight) of the same QP, in a moving state: the
    accelerations to 5 %, the net contact force to 1 % of the weight."""
    moving = lambda s, dt: s.state0.qvel.at[6:].set(
        0.3 * jnp.sin(jnp.arange(s.model.topo.nv - 6, dtype=dt)))
    st = setup.state0
    a, _ = solve32(wbc.default_gains(F32), _stand_command(setup, contact=(1.0, 0.0)),
                   st.qpos, moving(setup, F32), wbc.cold_start_state(setup.model, setup.rmap))
    m, rm, st = setup64.model, setup64.rmap, setup64.state0
    g = wbc.default_gains(jnp.float64, qp_prox=1e-10)
    cmd = _stand_command(setup64, jnp.float64, contact=(1.0, 0.0))
    b = jax.jit(lambda q, v: wbc.solve(m, rm, g, cmd, q, v, wbc.cold_start_state(m, rm),
                                       iterations=300)[0])(st.qpos, moving(setup64,
                                                                           jnp.float64))
    qa, qb = np.asarray(a.qacc, np.float64), np.asarray(b.qacc)
    assert np.linalg.norm(qa - qb) <= 0.05 * np.linalg.norm(qb)
    weight = 9.81 * float(np.sum(np.asarray(setup.model.body_mass)))
    fa = np.asarray(a.force, np.float64).sum((0, 1))
    fb = np.asarray(b.force).sum((0, 1))
    assert np.abs(fa - fb).max() <= 0.01 * weight
    assert float(b.qp_residual) < 1e-6  # the reference did converge
    # the float64 optimum satisfies the bounds and the base rows
    assert float(b.base_residual) < 1e-8 * weight
    assert np.all(np.asarray(b.force)[1] == 0.0)


def test_gradients_reach_the_gains(setup64):
    """d(torques)/d(gain) by reverse mode through the unrolled active-set iterations equals
    central finite differences (float64), and a batch of gains runs under vmap."""
    s64 = setup64
    m, rm = s64.model, s64.rmap
    st = s64.state0
    cmd = _stand_command(s64, jnp.float64)
    cmd = cmd.replace(com=cmd.com + jnp.array([0.01, -0.01, 0.0]))  # a CoM error to act on
    ws = wbc.cold_start_state(m, rm)
    w = jnp.asarray(np.random.default_rng(0).normal(size=m.topo.nu))

    def loss(kp):
        g = wbc.default_gains(jnp.float64).replace(com_kp=kp)
        out, _ = wbc.solve(m, rm, g, cmd, st.qpos, st.qvel, ws)
        return out.ctrl @ w

    kp = jnp.asarray([60.0, 60.0, 100.0])
    val, grad = jax.jit(jax.value_and_grad(loss))(kp)
    f = jax.jit(loss)
    h = 1e-3
    for i in range(3):
        e = jnp.zeros(3).at[i].set(h)
        fd = (f(kp + e) - f(kp - e)) / (2 * h)
        assert abs(float(grad[i]) - float(fd)) <= 1e-4 * max(1.0, abs(float(fd)))
    assert np.any(np.abs(np.asarray(grad)) > 1e-6)
    vals = jax.jit(jax.vmap(loss))(jnp.stack([kp, 2 * kp]))
    assert np.isclose(float(vals[0]), float(val), rtol=1e-6, atol=1e-8)


def test_standing_holds_still_for_5_s(setup):
    """Zero commanded accelerations: the base does not drift over 5 s."""
    gait = default_gait(4)
    plan = standing_plan(setup, make_plan(setup, gait))
    logs, health, _ = simulate_walk(setup, wbc.default_gains(F32), plan, 5.0, progress=False)
    q = logs["qpos"]
    assert not bool(health.diverged)
    drift = np.linalg.norm(q[-1, :3] - np.asarray(setup.state0.qpos[:3]))
    assert drift < 2e-3, drift
    # settled: nothing moves at the end, and the base stays upright
    assert np.abs(logs["qvel"][-1]).max() < 1e-2
    kin = kinematics.forward_kinematics(setup.model, jnp.asarray(q[-1]))
    assert float(kin.body_rot[1][2, 2]) > 0.9999
