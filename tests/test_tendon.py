"""Fixed tendons (:mod:`jaxsim.tendon`) against MuJoCo C: lengths, Jacobians, passive and
actuator forces, accelerations, a passive rollout; the implicit step and the stable step
with a stiff tendon; tendon limits (one-sided spring-dampers); gradients; ``jaxsim check``
and what the loader still refuses (float64)."""

import copy
import re

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from jaxsim import actuator, check, dynamics, integrate, kinematics, sim, stable_step, tendon
from jaxsim.integrate import Scene, initial_state, rollout
from jaxsim.errors import InputError
from jaxsim.load import ModelError, load_mjmodel_from_xml_string
from jaxsim.model import from_mjmodel

# A 4-joint tree: a hinge-hinge-slide chain and a hinge on a second branch. Tendon ``band``
# has a dead band [0.1, 0.4] and a damper; ``cross`` couples the two branches and rests at
# its length at the joints' springref (the default springlength); one motor pulls ``band``
# (ctrl-limited), one drives joint ``j1``.
XML = """
<mujoco>
  <option timestep="0.002"/>
  <worldbody>
    <body name="a" pos="0 0 1">
      <joint name="j0" type="hinge" axis="0 1 0" damping="0.1"/>
      <geom type="capsule" fromto="0 0 0 0 0 -0.4" size="0.04" mass="1"/>
      <body name="b" pos="0 0 -0.4">
        <joint name="j1" type="hinge" axis="1 0 0" ref="10"/>
        <geom type="capsule" fromto="0 0 0 0.3 0 -0.3" size="0.03" mass="0.7"/>
        <body name="c" pos="0.3 0 -0.3">
          <joint name="j2" type="slide" axis="1 0 1" ref="0.05"/>
          <geom type="box" size="0.05 0.04 0.03" mass="0.4"/>
        </body>
      </body>
    </body>
    <body name="d" pos="0.5 0 1">
      <joint name="j3" type="hinge" axis="0 0 1" springref="30"/>
      <geom type="box" size="0.2 0.05 0.05" pos="0.1 0 0" mass="0.5"/>
    </body>
  </worldbody>
  <tendon>
    <fixed name="band" stiffness="{k}" damping="1.5" springlength="0.1 0.4" {limits}>
      <joint joint="j0" coef="1"/>
      <joint joint="j1" coef="-0.5"/>
      <joint joint="j2" coef="2"/>
    </fixed>
    <fixed name="cross" stiffness="20" damping="0.3">
      <joint joint="j1" coef="0.7"/>
      <joint joint="j3" coef="-1.2"/>
    </fixed>
  </tendon>
  <actuator>
    <motor name="pull" tendon="band" gear="3" ctrlrange="-1 1"/>
    <motor name="m1" joint="j1" gear="2"/>
  </actuator>
</mujoco>
"""


def tendon_xml(stiffness=40.0, limits="") -> str:
    return XML.replace("{k}", repr(float(stiffness))).replace("{limits}", limits)


@pytest.fixture(scope="module")
def loaded():
    return load_mjmodel_from_xml_string(tendon_xml())


@pytest.fixture(scope="module")
def model(loaded):
    return from_mjmodel(loaded.mjmodel, loaded.source)


def _states(mjm, n, seed):
    rng = np.random.default_rng(seed)
    return (rng.uniform(-1.0, 1.0, (n, mjm.nq)), rng.normal(size=(n, mjm.nv)),
            rng.uniform(-1.5, 1.5, (n, mjm.nu)))


@pytest.fixture(scope="module")
def ours(model):
    """Jitted (qpos, qvel, ctrl) -> our tendon quantities and accelerations."""
    scene = Scene()

    def fn(qpos, qvel, ctrl):
        state = initial_state(model, scene, qpos, qvel)
        kin = kinematics.forward_kinematics(model, qpos)
        qfrc, _, _, _ = integrate.applied_forces(model, scene, state, ctrl, kin)
        lo, hi = model.actuator_force_range[:, 0], model.actuator_force_range[:, 1]
        return {"length": tendon.tendon_lengths(model, qpos),
                "jacobian": tendon.tendon_jacobian(model),
                "velocity": tendon.tendon_velocities(model, qvel),
                "passive": dynamics.passive_forces(model, qpos, qvel),
                "actuator": actuator.transmitted_forces(model, jnp.clip(ctrl, lo, hi)),
                "moment": actuator.actuator_moments(model),
                "qacc": dynamics.forward_dynamics(model, kin, qvel, qfrc)}

    return jax.jit(fn)


def test_matches_mujoco_at_random_states(loaded, ours):
    """Length, Jacobian, velocity, passive and actuator forces, moments and the
    constraint-free accelerations of ``mj_forward`` to rounding."""
    mjm = copy.deepcopy(loaded.mjmodel)
    mjm.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONSTRAINT)
    d = mujoco.MjData(mjm)
    band = np.asarray(mjm.tendon_lengthspring[0])
    seen = set()
    for qpos, qvel, ctrl in zip(*_states(mjm, 12, seed=0)):
        d.qpos[:], d.qvel[:], d.ctrl[:] = qpos, qvel, ctrl
        mujoco.mj_forward(mjm, d)
        seen.add(int(np.searchsorted(band, d.ten_length[0])))  # below, inside, above
        J = np.zeros((mjm.ntendon, mjm.nv))
        mujoco.mju_sparse2dense(J, d.ten_J, mjm.ten_J_rownnz, mjm.ten_J_rowadr,
                                mjm.ten_J_colind)
        moment = np.zeros((mjm.nu, mjm.nv))
        mujoco.mju_sparse2dense(moment, d.actuator_moment, d.moment_rownnz, d.moment_rowadr,
                                d.moment_colind)
        out = jax.tree_util.tree_map(np.asarray, ours(qpos, qvel, ctrl))
        for key, ref in (("length", d.ten_length), ("jacobian", J),
                         ("velocity", d.ten_velocity), ("passive", d.qfrc_passive),
                         ("actuator", d.qfrc_actuator), ("moment", moment),
                         ("qacc", d.qacc)):
            np.testing.assert_allclose(out[key], ref, rtol=1e-12, atol=1e-12, err_msg=key)
    assert seen == {0, 1, 2}, "the states should cover both springs and the dead band"


def test_actuator_params_path_matches(model, loaded):
    """With actuator parameters (friction, limits, disturbance off) the motors give
    MuJoCo's ``qfrc_actuator`` through the tendon too."""
    params = actuator.actuator_params_from_model(model, coulomb=0.0)
    qpos, qvel, ctrl = (x[0] for x in _states(loaded.mjmodel, 1, seed=5))
    d = mujoco.MjData(loaded.mjmodel)
    d.qpos[:], d.qvel[:], d.ctrl[:] = qpos, qvel, ctrl
    mujoco.mj_forward(loaded.mjmodel, d)
    got = actuator.actuator_generalized_forces(model, params, jnp.asarray(qpos),
                                               jnp.asarray(qvel), jnp.asarray(ctrl))
    np.testing.assert_allclose(got, d.qfrc_actuator, rtol=1e-12, atol=1e-12)


def test_force_slopes_are_the_force_derivatives(model):
    """The tendons' ``Jᵀ k J`` (outside the dead band) and ``Jᵀ b J`` in
    :func:`integrate.force_slopes` are ``−∂qfrc/∂q`` and ``−∂qfrc/∂q̇`` of the passive
    forces; inside the dead band the band tendon's spring drops out."""
    scene = Scene()
    qvel = jnp.asarray([0.3, -0.2, 0.1, 0.4])
    slopes_of = jax.jit(jax.jacfwd(lambda q, v: dynamics.passive_forces(model, q, v), (0, 1)))
    for qpos in (jnp.asarray([0.9, -0.4, 0.2, 0.3]), jnp.asarray([0.2, 0.0, 0.05, 0.0])):
        state = initial_state(model, scene, qpos, qvel)
        slopes = integrate.force_slopes(model, scene, state, None, None)
        K, B = (-x for x in slopes_of(qpos, qvel))
        np.testing.assert_allclose(slopes.stiffness(), K, atol=1e-12)
        np.testing.assert_allclose(slopes.damping(), B, atol=1e-12)
        h = 0.01
        x = jnp.asarray([1.0, 2.0, -1.0, 0.5])
        np.testing.assert_allclose(slopes.inertia_shift(h).times(x),
                                   (h * B + h * h * K) @ x, atol=1e-12)
    assert float(tendon.dead_band_slopes(model, qpos)[0]) == 0.0  # last qpos: inside


def test_passive_rollout_matches_mujoco(loaded, model):
    """0.2 s of the passive system (tendon springs and dampers on in both) against MuJoCo
    C's Euler and RK4 step by step."""
    errors = check.trajectory_errors(loaded, model, 0.2, seed=2, use_mjx=False)
    assert errors["mujoco"] < 1e-10, errors


def _final_state(model, integrator, dt, n):
    scene = Scene()
    q0 = jnp.asarray([0.6, -0.3, 0.2, 0.4])
    st = initial_state(model, scene, q0)
    final, _, health, _ = jax.jit(lambda s: rollout(model, scene, s, n, dt=dt,
                                                    integrator=integrator, save_every=n))(st)
    return final, health


def test_implicit_step_is_stable_with_a_stiff_tendon():
    """A 1e6 N/m tendon spring at a 5 ms step: semi-implicit Euler diverges, the implicit
    step stays bounded and settles the tendon inside its dead band."""
    stiff = load_mjmodel_from_xml_string(tendon_xml(1e6))
    model = from_mjmodel(stiff.mjmodel, stiff.source)
    _, euler = _final_state(model, "euler", 0.005, 200)
    assert bool(euler.diverged)
    final, health = _final_state(model, "implicit", 0.005, 200)
    assert not bool(health.diverged)
    assert float(jnp.max(jnp.abs(final.qvel))) < 10.0
    L = float(tendon.tendon_lengths(model, final.qpos)[0])
    lo, hi = np.asarray(model.tendon_lengthspring[0])
    assert lo - 1e-3 < L < hi + 1e-3


def test_stable_timestep_bounds_the_stiff_tendon():
    """``sim.stable_timestep`` counts the tendon spring along the tendon: the bound is
    below the 5 ms that diverges, and Euler at less than half of it (the dead band makes the
    spring one-sided: see ``sim.stable_timestep``) stays bounded."""
    stiff = load_mjmodel_from_xml_string(tendon_xml(1e6))
    model = from_mjmodel(stiff.mjmodel, stiff.source)
    scene = Scene(actuator=actuator.actuator_params_from_model(model))
    q0 = np.asarray([0.6, -0.3, 0.2, 0.4])
    bound = sim.stable_timestep(model, scene, q0)
    assert bound < 0.005
    kin = kinematics.forward_kinematics(model, jnp.asarray(q0))
    along = stable_step.effective_tendon_inertia(model, kin)[0]
    omega = np.sqrt(1e6 / along)
    assert bound <= 2.0 / omega  # the undamped spring's bound
    _, health = _final_state(model, "euler", 0.4 * bound, 200)
    assert not bool(health.diverged)


@pytest.fixture(scope="module")
def limited():
    """The model with tendon ``band`` limited to [-0.2, 0.5] and its actuator parameters
    (no friction)."""
    loaded = load_mjmodel_from_xml_string(tendon_xml(limits='limited="true" range="-0.2 0.5"'))
    model = from_mjmodel(loaded.mjmodel, loaded.source)
    params = actuator.actuator_params_from_model(model, coulomb=0.0,
                                                 tendon_limit_stiffness=[500.0, 0.0],
                                                 tendon_limit_damping=[7.0, 0.0])
    return model, params


def test_tendon_limit_is_a_one_sided_spring_damper(limited):
    """Below the range the limit pushes the length up, above it down, inside it nothing;
    the damper never pulls the tendon further out; it acts as ``Jᵀ f``."""
    model, params = limited
    J = np.asarray(tendon.tendon_jacobian(model))
    lo, hi = np.asarray(model.tendon_range[0])
    force = jax.jit(lambda q, v: actuator.tendon_limit_forces(model, params, q, v))
    rng = np.random.default_rng(3)
    cases = set()
    for _ in range(30):
        q, v = rng.uniform(-0.8, 0.8, 4), rng.normal(size=4)
        L, Ld = J[0] @ q, J[0] @ v
        f = 0.0
        if L < lo:
            f = max(0.0, 500.0 * (lo - L) - 7.0 * Ld)
        elif L > hi:
            f = min(0.0, -500.0 * (L - hi) - 7.0 * Ld)
        cases.add((L < lo, L > hi, f != 0.0))
        np.testing.assert_allclose(force(q, v), J[0] * f, atol=1e-12)
    assert {(True, False, True), (False, True, True), (False, False, False)} <= cases


def test_limit_slopes_and_implicit_step(limited):
    """Past the limit, ``force_slopes`` holds ``−∂qfrc/∂q`` and ``−∂qfrc/∂q̇`` of all the
    applied forces (tendon springs, dampers and limit); the implicit step pushes a tendon
    started past its limit back into the range."""
    model, params = limited
    scene = Scene(actuator=params)
    qpos = jnp.asarray([0.9, -0.4, 0.2, 0.3])  # band length 1.5 > 0.5
    qvel = jnp.asarray([-0.1, 0.2, 0.1, 0.4])
    ctrl = jnp.zeros(model.topo.nu)

    def qfrc(q, v):
        st = initial_state(model, scene, q, v)
        kin = kinematics.forward_kinematics(model, q)
        return integrate.applied_forces(model, scene, st, ctrl, kin)[0]

    st = initial_state(model, scene, qpos, qvel)
    slopes = jax.jit(lambda s: integrate.force_slopes(model, scene, s, None, None))(st)
    K, B = jax.jit(jax.jacfwd(qfrc, (0, 1)))(qpos, qvel)
    np.testing.assert_allclose(slopes.stiffness(), -K, atol=1e-10)
    np.testing.assert_allclose(slopes.damping(), -B, atol=1e-10)
    final, _, health, _ = jax.jit(lambda s: rollout(model, scene, s, 400, dt=0.005,
                                                    integrator="implicit", save_every=400))(st)
    assert not bool(health.diverged)
    assert float(tendon.tendon_lengths(model, final.qpos)[0]) < 0.5 + 0.05


def test_rollout_gradient_wrt_tendon_gains_matches_finite_differences(model):
    """d/dk and d/db of a rollout loss (100 Euler steps) by reverse mode and by central
    differences."""
    scene = Scene()
    st = initial_state(model, scene, jnp.asarray([0.9, -0.4, 0.2, 0.3]))

    def loss(k, b):
        m = model.replace(tendon_stiffness=k, tendon_damping=b)
        final, _, _, _ = rollout(m, scene, st, 100, dt=0.002, save_every=100)
        return jnp.sum(final.qpos ** 2) + 0.1 * jnp.sum(final.qvel ** 2)

    k, b = jnp.asarray(model.tendon_stiffness), jnp.asarray(model.tendon_damping)
    f = jax.jit(loss)
    gk, gb = jax.jit(jax.grad(loss, argnums=(0, 1)))(k, b)
    eps = 1e-5
    for i in range(model.topo.ntendon):
        e = jnp.zeros_like(k).at[i].set(1.0)
        fd_k = (f(k + eps * e * k[i], b) - f(k - eps * e * k[i], b)) / (2 * eps * k[i])
        fd_b = (f(k, b + eps * e * b[i]) - f(k, b - eps * e * b[i])) / (2 * eps * b[i])
        np.testing.assert_allclose(gk[i], fd_k, rtol=1e-6)
        np.testing.assert_allclose(gb[i], fd_b, rtol=1e-6)


def test_check_passes_with_tendon_quantities(loaded):
    """``jaxsim check`` compares the tendon quantities with MuJoCo C and MJX (Pinocchio
    has no tendons) and passes, trajectory included."""
    report = check.check_model(loaded, n_states=4, seed=1, trajectory_seconds=0.05,
                               use_pinocchio=False)
    assert report.passed, report.errors
    for ref in ("mujoco", "mjx"):
        assert set(check.TENDON_QUANTITIES) <= set(report.by_baseline[ref]), ref
    assert report.errors["passive_forces"] < 1e-12


@pytest.mark.parametrize("attrs, what", [
    ('frictionloss="0.1"', "(frictionloss)"),
    ('armature="0.1"', "(armature)"),
    ('stiffness="1 2"', "(nonlinear stiffness)"),
    ('springyield="0.5"', "(springyield)"),
    ('actuatorfrcrange="-1 1"', "(actuatorfrcrange)"),
])
def test_refused_fixed_tendon_properties_are_named(attrs, what):
    xml = ("<mujoco><worldbody><body><joint name='j' type='hinge'/><geom size='.1'/></body>"
           f"</worldbody><tendon><fixed name='t' {attrs}><joint joint='j' coef='1'/></fixed>"
           "</tendon></mujoco>")
    with pytest.raises(ModelError, match=re.escape(f"<tendon><fixed> 't' {what}")):
        load_mjmodel_from_xml_string(xml)


def test_tree_solve_refuses_a_tendon_across_branches(model):
    """Tendon ``cross`` couples the two branches: the tree-pattern solve cannot take its
    slopes, the dense one can."""
    assert tendon.couples_branches(model)
    scene = Scene()
    st = initial_state(model, scene, jnp.zeros(4))
    kin = kinematics.forward_kinematics(model, st.qpos)
    shift = integrate.force_slopes(model, scene, st, kin, None).inertia_shift(0.01)
    z = jnp.zeros(4)
    with pytest.raises(InputError, match="tree"):
        dynamics.forward_dynamics(model, kin, z, z, method="tree", inertia_shift=shift)
    dynamics.forward_dynamics(model, kin, z, z, method="cholesky", inertia_shift=shift)


def test_a_start_with_a_tendon_outside_its_range_is_named():
    """``band`` is 0.013 m long at the reference pose, below its range [0.1, 0.5]."""
    from jaxsim import sim

    loaded = load_mjmodel_from_xml_string(tendon_xml(limits='limited="true" range="0.1 0.5"'))
    model = from_mjmodel(loaded.mjmodel, loaded.source)
    (name, length, lo, hi), = sim.tendons_out_of_range(model, loaded.mjmodel.qpos0)
    assert name == "band" and (lo, hi) == (0.1, 0.5)
    assert length == pytest.approx(float(loaded.mjmodel.tendon_length0[0]), abs=1e-12)
    with pytest.warns(UserWarning, match=r"1 limited tendon\(s\) outside their range \('band'"):
        sim.start_state(loaded, model, sim.build_scene(loaded, model))
