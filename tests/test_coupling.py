"""Joint couplings (URDF ``<mimic>``, MuJoCo ``<equality><joint>``) held exactly.

References: MuJoCo's own equality rows (``efc_pos``, ``efc_J``), the saddle-point system
built from MuJoCo's mass matrix, bias and passive forces, MuJoCo's soft equality
constraint in its stiff limit, conservation of energy, and finite differences."""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from jaxsim import coupling, dynamics, kinematics
from jaxsim.check import check_model, random_states
from jaxsim.integrate import initial_state, rollout
from jaxsim.load import load_mjmodel_from_xml_string
from jaxsim.baselines import mujoco_coupling_baseline
from jaxsim.model import from_mjmodel
from jaxsim.types import Scene

# A floating torso with a leg whose knee follows the hip through a quartic, an ankle that
# follows the knee (a follower of a follower, listed first in the file) and a slide held
# at a constant; springs and dampers on the joints; no contacts (MuJoCo's solver would
# mix them into its equality solve).
COUPLED = """
<mujoco><option timestep="0.002"><flag contact="disable"/></option>
  <worldbody>
    <body name="torso" pos="0 0 1"><freejoint/><geom type="box" size=".1 .15 .2" mass="8"/>
      <body name="thigh" pos="0 0 -.2">
        <joint name="hip" axis="0 1 0" ref="5" stiffness="3" damping="0.2"/>
        <geom type="capsule" fromto="0 0 0 0 0 -.4" size=".04" mass="2"/>
        <body name="shin" pos="0 0 -.4">
          <joint name="knee" axis="0 1 0" ref="-10" damping="0.1"/>
          <geom type="capsule" fromto="0 0 0 .05 0 -.4" size=".035" mass="1.5"/>
          <body name="foot" pos=".05 0 -.4">
            <joint name="ankle" axis="1 0 0"/>
            <geom type="box" size=".1 .04 .02" mass=".5"/>
            <body name="toe" pos=".1 0 0">
              <joint name="toe_slide" type="slide" axis="1 0 0"/>
              <geom type="sphere" size=".02" mass=".1"/>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
  <equality>
    <joint name="ankle_follows_knee" joint1="ankle" joint2="knee" polycoef="0.05 -0.6 0 0 0"/>
    <joint name="knee_follows_hip" joint1="knee" joint2="hip" polycoef="0.1 0.8 0.3 -0.2 0.1"/>
    <joint name="toe_held" joint1="toe_slide" polycoef="0.01 0 0 0 0"/>
  </equality>
</mujoco>
"""

LINEAR = COUPLED.replace('polycoef="0.1 0.8 0.3 -0.2 0.1"', 'polycoef="0.1 0.8 0 0 0"')


@pytest.fixture(scope="module")
def coupled():
    loaded = load_mjmodel_from_xml_string(COUPLED)
    return loaded, from_mjmodel(loaded.mjmodel)


def _coupled_qacc(model, qpos, qvel):
    kin = kinematics.forward_kinematics(model, qpos)
    return dynamics.forward_dynamics(model, kin, qvel, dynamics.passive_forces(model, qpos, qvel),
                                     coupling=coupling.rows(model, qpos, qvel))


def test_couplings_are_ordered_leader_first(coupled):
    loaded, model = coupled
    names = [loaded.mjmodel.joint(j).name for j in model.topo.coupling_follower]
    assert names.index("knee") < names.index("ankle")
    assert model.topo.coupling_names == ("knee_follows_hip", "toe_held", "ankle_follows_knee")


def test_coupling_rows_and_accelerations_match_mujoco(coupled):
    """At random states (off the couplings too): residuals and Jacobians are MuJoCo's
    equality rows; the accelerations solve the saddle-point system of MuJoCo's dynamics."""
    loaded, model = coupled
    qpos, qvel = random_states(loaded.mjmodel, 6, seed=3)
    ours = jax.jit(jax.vmap(lambda q, v: (coupling.residual(model, q),
                                          coupling.jacobian(model, q),
                                          _coupled_qacc(model, q, v))))(qpos, qvel)
    for i in range(len(qpos)):
        ref = mujoco_coupling_baseline(loaded.mjmodel, qpos[i], qvel[i])
        np.testing.assert_allclose(ours[0][i], ref["coupling_residual"], rtol=0, atol=1e-14)
        np.testing.assert_allclose(ours[1][i], ref["coupling_jacobian"], rtol=0, atol=1e-14)
        scale = np.linalg.norm(ref["coupled_qacc"])
        assert np.linalg.norm(ours[2][i] - ref["coupled_qacc"]) <= 1e-12 * scale


def test_the_check_passes_with_couplings(coupled):
    """``jaxsim check`` compares the couplings too, and the trajectory against MuJoCo's
    dynamics with the couplings held exactly."""
    loaded, _ = coupled
    report = check_model(loaded, n_states=3, use_mjx=False, trajectory_seconds=0.1)
    assert {"coupling_residual", "coupling_jacobian", "coupled_qacc", "trajectory"} <= set(
        report.errors)
    assert report.passed, report.errors


def test_mujocos_soft_equality_tends_to_the_exact_coupling():
    """MuJoCo's joint equality is soft; for linear couplings on a state that satisfies them,
    its accelerations approach ours linearly in 1 − impedance (10x closer per decade)."""
    loaded = load_mjmodel_from_xml_string(LINEAR)
    model = from_mjmodel(loaded.mjmodel)
    qpos, qvel = random_states(loaded.mjmodel, 1, seed=5)
    q, v = coupling.project(model, jnp.asarray(qpos[0]), jnp.asarray(qvel[0]))
    ours = np.asarray(jax.jit(lambda q, v: _coupled_qacc(model, q, v))(q, v))
    errors = []
    for impedance in (0.999, 0.9999):
        m = load_mjmodel_from_xml_string(LINEAR).mjmodel
        m.eq_solimp[:, :2] = impedance
        d = mujoco.MjData(m)
        d.qpos[:], d.qvel[:] = np.asarray(q), np.asarray(v)
        mujoco.mj_forward(m, d)
        errors.append(np.linalg.norm(d.qacc - ours) / np.linalg.norm(ours))
    assert errors[1] < 1e-3
    assert 8 < errors[0] / errors[1] < 12, errors


@pytest.mark.parametrize("integrator", ["euler", "implicit"])
def test_rollouts_stay_on_the_couplings(coupled, integrator):
    """From a state off the couplings: the start is projected, every saved state satisfies
    the couplings in position and velocity to rounding, batched as single (RK4: below)."""
    loaded, model = coupled
    qpos, qvel = random_states(loaded.mjmodel, 2, seed=7)
    qpos[:, 2] = 2.0  # the torso high: nothing to hit, no contact model anyway

    def run(q, v):
        st = initial_state(model, Scene(), q, v)
        _, _, health, logs = rollout(model, Scene(), st, 200, dt=1e-3, integrator=integrator,
                                     save_every=20)
        return health.diverged, logs.qpos, logs.qvel

    diverged, qs, vs = jax.jit(jax.vmap(run))(qpos, qvel)
    assert not np.any(diverged)
    _assert_on_the_couplings(model, qs, vs)
    single = jax.jit(run)(qpos[1], qvel[1])
    np.testing.assert_allclose(single[1], qs[1], rtol=0, atol=1e-12)


def _assert_on_the_couplings(model, qs, vs):
    res = jax.vmap(jax.vmap(lambda q: coupling.residual(model, q)))(qs)
    vel = jax.vmap(jax.vmap(lambda q, v: coupling.jacobian(model, q) @ v))(qs, vs)
    assert np.max(np.abs(res)) <= 1e-13 and np.max(np.abs(vel)) <= 1e-12


def test_coupled_rk4_conserves_energy_on_the_couplings():
    """Without springs and dampers the coupled system is conservative: RK4's energy drift
    over 0.2 s is at rounding level and falls ~16x per halving of the step (one program,
    the step a traced argument), and the states stay on the couplings."""
    loaded = load_mjmodel_from_xml_string(
        COUPLED.replace('stiffness="3" damping="0.2"', "").replace('damping="0.1"', ""))
    model = from_mjmodel(loaded.mjmodel)
    q0, v0 = random_states(loaded.mjmodel, 1, seed=11)
    st = initial_state(model, Scene(), q0[0], 0.5 * v0[0])

    def energy(q, v):
        kin = kinematics.forward_kinematics(model, q)
        return dynamics.kinetic_energy(model, kin, v) + dynamics.potential_energy(model, kin)

    @jax.jit
    def run(dt):  # 100 steps: 0.2 s at 2 ms, 0.4 s at 4 ms
        _, _, _, logs = rollout(model, Scene(), st, 100, dt=dt, integrator="rk4")
        return logs.qpos, logs.qvel, jax.vmap(energy)(logs.qpos, logs.qvel)

    e0 = energy(st.qpos, st.qvel)
    qs, vs, fine = run(jnp.asarray(2e-3))
    _, _, coarse = run(jnp.asarray(4e-3))
    drifts = [float(jnp.max(jnp.abs(coarse[:50] - e0))), float(jnp.max(jnp.abs(fine - e0)))]
    assert drifts[1] < 1e-6 and 10 < drifts[0] / drifts[1] < 24, drifts
    _assert_on_the_couplings(model, qs[None], vs[None])


def test_gradients_through_couplings_match_finite_differences(coupled):
    """Reverse-mode gradients of an implicit-Euler rollout with respect to the coupling's
    polynomial and the start velocity, against central differences."""
    loaded, model = coupled
    qpos, qvel = random_states(loaded.mjmodel, 1, seed=13)

    @jax.jit
    def loss(coef, v0):
        m = model.replace(coupling_polycoef=coef)
        st = initial_state(m, Scene(), qpos[0], v0)
        st, _, _, _ = rollout(m, Scene(), st, 20, dt=2e-3, integrator="implicit")
        return jnp.sum(st.qpos[7:] ** 2) + jnp.sum(jnp.sin(st.qvel))

    coef, v0 = jnp.asarray(model.coupling_polycoef), jnp.asarray(qvel[0])
    g_coef, g_v = jax.grad(loss, argnums=(0, 1))(coef, v0)
    eps = 1e-6
    for idx in [(0, 1), (0, 2), (1, 0), (2, 0)]:
        e = jnp.zeros_like(coef).at[idx].set(eps)
        fd = (loss(coef + e, v0) - loss(coef - e, v0)) / (2 * eps)
        assert abs(g_coef[idx] - fd) <= 1e-6 * max(1.0, abs(fd)), (idx, g_coef[idx], fd)
    for k in (2, 6, 7):
        e = jnp.zeros_like(v0).at[k].set(eps)
        fd = (loss(coef, v0 + e) - loss(coef, v0 - e)) / (2 * eps)
        assert abs(g_v[k] - fd) <= 1e-6 * max(1.0, abs(fd)), (k, g_v[k], fd)
