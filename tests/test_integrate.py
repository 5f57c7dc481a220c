"""Integrators and rollouts: MuJoCo C / MJX trajectories, conservation laws, batching,
divergence flags (float64 unless stated)."""

import re

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxsim import check, dynamics, kinematics
from jaxsim.integrate import Scene, initial_state, rollout
from jaxsim.model import from_mjmodel


@pytest.mark.parametrize("name, use_mjx", [("builtin", True), ("mjx_humanoid", False)])
def test_contact_free_trajectory_matches_mujoco_and_mjx(loaded_models, name, use_mjx):
    """1 s contact-free: semi-implicit Euler and RK4 vs MuJoCo C, RK4 vs MJX (same stage
    rule; on the built-in humanoid: MJX's own is compared with MJX at random states in
    test_dynamics, and its MJX trajectory is the same machinery)."""
    loaded = loaded_models[name]
    model = from_mjmodel(loaded.mjmodel)
    errors = check.trajectory_errors(loaded, model, seconds=1.0, seed=2, use_mjx=use_mjx)
    assert errors["mujoco"] <= 1e-9, errors
    assert (errors["mjx"] <= 1e-9) if use_mjx else ("mjx" not in errors), errors


def _free_flight(model, qpos, qvel, dt, n):
    scene = Scene()

    def log(m, s, st, info):
        kin = kinematics.forward_kinematics(m, st.qpos)
        return (dynamics.momentum(m, kin, st.qvel), dynamics.kinetic_energy(m, kin, st.qvel))

    run = jax.jit(lambda st: rollout(model, scene, st, n, dt=dt, integrator="rk4", log=log))
    return run(initial_state(model, scene, qpos, qvel))[3]


@pytest.fixture(scope="module")
def free_flyer(loaded_models):
    """Built-in humanoid without gravity, damping or springs, spinning at ~3.5 rad/s."""
    mjm = loaded_models["builtin"].mjmodel
    model = from_mjmodel(mjm)
    model = model.replace(gravity=np.zeros(3), dof_damping=np.zeros(model.topo.nv),
                          jnt_stiffness=np.zeros(model.topo.njnt))
    qpos = mjm.key_qpos[0].copy()
    rng = np.random.default_rng(0)
    qvel = 0.5 * rng.normal(size=mjm.nv)
    qvel[3:6] = np.array([2.0, -2.5, 1.5])
    return model, qpos, qvel


def _drift(model, qpos, qvel, dt, seconds=1.0):
    n = round(seconds / dt)
    h, e = _free_flight(model, qpos, qvel, dt, n)
    h, e = np.asarray(h), np.asarray(e)
    kin = kinematics.forward_kinematics(model, qpos)
    h0 = np.asarray(dynamics.momentum(model, kin, qvel))
    e0 = float(dynamics.kinetic_energy(model, kin, qvel))
    lin = np.abs(h[:, :3] - h0[:3]).max() / np.linalg.norm(h0[:3])
    ang = np.abs(h[:, 3:] - h0[3:]).max() / np.linalg.norm(h0[3:])
    return lin, ang, np.abs(e - e0).max() / e0


def test_free_flight_conserves_momentum_and_energy(free_flyer):
    """1000 RK4 steps at 1 ms: momentum and energy conserved to 1e-8; energy drift falls at
    fourth order as dt halves."""
    model, qpos, qvel = free_flyer
    assert np.linalg.norm(qvel[3:6]) > 2
    lin, ang, energy = _drift(model, qpos, qvel, 1e-3)
    assert lin <= 1e-8 and ang <= 1e-8 and energy <= 1e-8, (lin, ang, energy)
    coarse = _drift(model, qpos, qvel, 8e-3)[2]
    fine = _drift(model, qpos, qvel, 4e-3)[2]
    order = np.log2(coarse / fine)
    assert 3.5 < order < 4.6, (coarse, fine, order)


def test_batched_rollouts_do_not_recompile(loaded_models):
    """vmap over initial states and a model leaf (gravity); new values reuse the trace."""
    mjm = loaded_models["builtin"].mjmodel
    model = from_mjmodel(mjm).astype(jnp.float32)
    scene = Scene()
    traces = []

    def run(gravity, qvel):
        traces.append(1)
        m = model.replace(gravity=gravity)
        st = initial_state(m, scene, mjm.key_qpos[0], qvel)
        return rollout(m, scene, st, 10, dt=1e-3)[3].qpos[-1]

    batched = jax.jit(jax.vmap(run))
    rng = np.random.default_rng(0)
    for _ in range(3):
        g = rng.normal(size=(16, 3)).astype(np.float32)
        v = rng.normal(size=(16, mjm.nv)).astype(np.float32)
        out = batched(g, v)
    assert out.shape == (16, mjm.nq) and out.dtype == jnp.float32
    assert len(traces) == 1


def test_divergence_is_flagged_per_rollout_and_frozen(loaded_models):
    """One exploding rollout in a batch is flagged with its first bad step; the others
    are untouched and nothing non-finite leaves the rollout."""
    mjm = loaded_models["builtin"].mjmodel
    model = from_mjmodel(mjm)
    scene = Scene()
    qvel = np.zeros((3, mjm.nv))
    qvel[1, 0] = 6e3  # x = 3000, 6000, 9000, 12000 m: past DIVERGENCE_LIMIT at step 3

    def run(v):
        st = initial_state(model, scene, mjm.key_qpos[0], v)
        return rollout(model, scene, st, 8, dt=0.5)

    state, _, health, logs = jax.jit(jax.vmap(run))(qvel)
    assert list(np.asarray(health.diverged)) == [False, True, False]
    assert int(health.first_bad_step[1]) == 3
    assert int(health.first_bad_step[0]) == -1
    assert np.all(np.isfinite(np.asarray(logs.qpos))) and np.all(np.isfinite(state.qpos))
    np.testing.assert_array_equal(logs.qpos[1, -1], logs.qpos[1, 3])  # frozen


def test_a_non_finite_velocity_is_flagged_at_the_first_step(loaded_models):
    """A NaN, +inf or -inf joint velocity makes the first step's state non-finite: that
    rollout is flagged at step 0 and frozen at its start, the finite one is not flagged."""
    mjm = loaded_models["builtin"].mjmodel
    model = from_mjmodel(mjm)
    scene = Scene()
    qvel = np.zeros((4, mjm.nv))
    qvel[1, 7], qvel[2, 0], qvel[3, mjm.nv - 1] = np.nan, np.inf, -np.inf

    def run(v):
        st = initial_state(model, scene, mjm.key_qpos[0], v)
        return rollout(model, scene, st, 4, dt=1e-3)

    state, _, health, logs = jax.jit(jax.vmap(run))(qvel)
    assert list(np.asarray(health.diverged)) == [False, True, True, True]
    assert list(np.asarray(health.first_bad_step)) == [-1, 0, 0, 0]
    assert np.all(np.isfinite(np.asarray(logs.qpos)))
    np.testing.assert_array_equal(state.qpos[1:], np.broadcast_to(mjm.key_qpos[0], (3, mjm.nq)))


def test_step_checkpoint_saves_the_accelerations_and_the_inertia_factor(capsys,
                                                                        humanoid_on_soles):
    """The per-step checkpoint's policy names values that the traced derivative of a step
    really produces: the reverse pass of an implicit humanoid step saves ``q̈`` and the
    factor of ``M + h B + h² K`` (its lower triangle) instead of recomputing them, and the
    kinematics name exists for policies that add it (a renamed or removed
    ``checkpoint_name`` would silently save nothing)."""
    from jaxsim import integrate

    model, scene, st0 = humanoid_on_soles(jnp.float64)
    nv = model.topo.nv
    policy = jax.checkpoint_policies.save_only_these_names(*integrate.STEP_SAVES)
    advance = jax.checkpoint(lambda st: integrate.step(
        model, scene, st, jnp.zeros(model.topo.nu), 5e-3, "implicit")[0].qpos, policy=policy)
    jax.ad_checkpoint.print_saved_residuals(lambda st: jnp.sum(advance(st)), st0)
    saved = capsys.readouterr().out
    assert f"[{nv}] named '{dynamics.QACC_NAME}'" in saved
    assert f"[{nv * (nv + 1) // 2}] named '{dynamics.FACTOR_NAME}'" in saved
    assert kinematics.KINEMATICS_NAME not in saved
    with_poses = jax.checkpoint_policies.save_only_these_names(
        *integrate.STEP_SAVES, kinematics.KINEMATICS_NAME)
    advance = jax.checkpoint(lambda st: integrate.step(
        model, scene, st, jnp.zeros(model.topo.nu), 5e-3, "implicit")[0].qpos, policy=with_poses)
    jax.ad_checkpoint.print_saved_residuals(lambda st: jnp.sum(advance(st)), st0)
    nnode = len(model.topo.node_parent)
    assert f"[{nnode},3,3] named '{kinematics.KINEMATICS_NAME}'" in capsys.readouterr().out


def test_gpu_gradient_factors_once_per_step(humanoid_on_soles):
    """The reverse-mode rollout gradient lowered for CUDA (on any machine) launches the
    fused Cholesky kernel once per step, in the forward pass, and in the backward pass only
    the factored solve with the saved factor: no second factorisation."""
    model, scene, st0 = humanoid_on_soles(jnp.float32)

    def final_height(k):
        sc = scene.replace(contact=scene.contact.replace(stiffness=k))
        return rollout(model, sc, st0, 3, dt=5e-3, integrator="implicit")[0].qpos[2]

    text = jax.jit(jax.grad(final_height)).trace(jnp.float32(1e5)).lower(
        lowering_platforms=("cuda",)).as_text()
    kernels = re.findall(r'name = "(\w+)"', text)
    assert sorted(k for k in kernels if k.endswith("_kernel")) == ["_factored_kernel",
                                                                   "_fused_kernel"]
