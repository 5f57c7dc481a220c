"""Rigid-body dynamics against MuJoCo C, MJX and Pinocchio, and floating-base laws (float64)."""

import copy

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from jaxsim import check, dynamics, kinematics, spatial
from jaxsim.model import from_mjmodel

MODELS = ("builtin", "mjx_humanoid", "icub")


@pytest.fixture(scope="module")
def reports(loaded_models):
    """check_model on every certification model, 20 random states, all three baselines."""
    return {name: check.check_model(loaded_models[name], n_states=20, seed=1) for name in MODELS}


@pytest.mark.parametrize("name", MODELS)
def test_quantities_match_every_baseline(reports, loaded_models, name):
    report = reports[name]
    assert set(report.by_baseline) == {"mujoco", "mjx", "pinocchio"}
    actuated = set(check.ACTUATION_QUANTITIES) if loaded_models[name].mjmodel.nu else set()
    for ref, errors in report.by_baseline.items():
        # MuJoCo C and MJX also compare the actuator forces (Pinocchio has no actuators)
        want = set(check.QUANTITIES) | (actuated if ref != "pinocchio" else set())
        assert set(errors) == want, ref
        for quantity, err in errors.items():
            assert err <= 1e-9, f"{name}: {quantity} vs {ref}: {err:.2e}"
    assert report.passed


@pytest.fixture(scope="module")
def jitted(loaded_models):
    """Per model: Model and a jitted (qpos, qvel) -> (M, c, g, kin)."""
    out = {}
    for name in MODELS:
        model = from_mjmodel(loaded_models[name].mjmodel)

        def fn(qpos, qvel, model=model):
            kin = kinematics.forward_kinematics(model, qpos)
            return (dynamics.mass_matrix(model, kin), dynamics.coriolis_forces(model, kin, qvel),
                    dynamics.gravity_forces(model, kin), kin)

        out[name] = (model, jax.jit(fn))
    return out


@pytest.mark.parametrize("name", MODELS)
def test_mass_matrix_laws(loaded_models, jitted, name):
    """SPD; top-left 3x3 = total moving mass x identity (eq. 28); translating the base
    leaves M, c and g unchanged."""
    mjm = loaded_models[name].mjmodel
    model, fn = jitted[name]
    qpos, qvel = check.random_states(mjm, 5, seed=3)
    moving = mjm.body_mass[np.asarray(model.topo.body_dof_mask).any(axis=1)].sum()
    for q, v in zip(qpos, qvel):
        M, c, g, _ = fn(q, v)
        M = np.asarray(M)
        np.testing.assert_allclose(M, M.T, atol=1e-12 * np.abs(M).max())
        assert np.linalg.eigvalsh(M).min() > 0
        np.testing.assert_allclose(M[:3, :3], moving * np.eye(3), rtol=1e-12, atol=1e-12)
        shifted = q.copy()
        shifted[:3] += np.array([3.0, -2.0, 0.7])
        M2, c2, g2, _ = fn(shifted, v)
        np.testing.assert_allclose(M2, M, rtol=0, atol=1e-9 * np.abs(M).max())
        np.testing.assert_allclose(c2, c, rtol=0, atol=1e-9 * np.abs(c).max())
        np.testing.assert_allclose(g2, g, rtol=0, atol=1e-9 * np.abs(g).max())


def test_limb_blocks_zero_when_limbs_share_no_link(jitted, loaded_models):
    """The built-in humanoid's limbs hang directly off the base: m_ij = 0 for i != j."""
    model, fn = jitted["builtin"]
    limbs = model.topo.limb_dofs()
    assert len(limbs) == 5  # two legs, two arms, head
    qpos, qvel = check.random_states(loaded_models["builtin"].mjmodel, 3, seed=4)
    for q in qpos:
        M = np.asarray(fn(q, qvel[0])[0])
        for i, (_, di) in enumerate(limbs):
            for j, (_, dj) in enumerate(limbs):
                block = M[np.ix_(di, dj)]
                if i != j:
                    assert np.abs(block).max() == 0.0
                else:
                    assert np.abs(block).max() > 0


def test_eq1_blocks(jitted, loaded_models):
    model, fn = jitted["builtin"]
    q, v = check.random_states(loaded_models["builtin"].mjmodel, 1, seed=5)
    M, c, g, _ = fn(q[0], v[0])
    blocks = dynamics.eq1_blocks(model, M, c, g)
    np.testing.assert_array_equal(blocks["B_M_L"], np.asarray(blocks["L_M_B"]).T)
    np.testing.assert_array_equal(blocks["B_M_B"], M[:6, :6])
    assert blocks["L_M_L"].shape == (model.topo.nv - 6,) * 2
    assert sorted(k for _, d in blocks["limbs"] for k in d) == list(range(model.topo.nv - 6))


SPRINGS = """
<mujoco>
  <option gravity="0.3 -0.2 -9.81"/>
  <worldbody>
    <body name="a" pos="0 0 1">
      <freejoint name="root"/>
      <geom type="box" size="0.1 0.2 0.3" mass="2"/>
      <body name="b" pos="0.2 0 0" quat="0.9 0.1 0.3 0.2">
        <joint name="h" type="hinge" axis="0.3 1 0.2" pos="0.05 0 0" stiffness="7"
               springref="0.3" damping="0.4" ref="0.1"/>
        <joint name="s" type="slide" axis="1 0 0.5" stiffness="3" damping="0.2"/>
        <geom type="capsule" size="0.05 0.2" mass="1" pos="0.1 0.05 0"/>
        <body name="c" pos="0 0.3 0">
          <joint name="ball" type="ball" stiffness="2" damping="0.3" pos="0 0 0.02"/>
          <geom type="ellipsoid" size="0.1 0.05 0.07" mass="0.5" pos="0.02 0 0.1"/>
        </body>
      </body>
    </body>
  </worldbody>
</mujoco>
"""


@pytest.fixture(scope="module")
def spring_model():
    mjm = mujoco.MjModel.from_xml_string(SPRINGS)
    mjm.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONSTRAINT)
    return mjm, from_mjmodel(mjm)


def test_passive_and_forward_dynamics_match_mujoco(spring_model):
    """Springs + dampers (hinge with ref, slide, ball), multi-joint body, applied
    generalised forces and body wrenches: qfrc_passive and qacc equal MuJoCo's."""
    mjm, model = spring_model
    qpos, qvel = check.random_states(mjm, 5, seed=6)
    rng = np.random.default_rng(7)
    d = mujoco.MjData(mjm)

    @jax.jit
    def ours(q, v, tau, ext):
        kin = kinematics.forward_kinematics(model, q)
        passive = dynamics.passive_forces(model, q, v)
        return passive, dynamics.forward_dynamics(model, kin, v, tau + passive, ext), kin

    for q, v in zip(qpos, qvel):
        tau = rng.normal(size=mjm.nv)
        force, torque = rng.normal(size=(mjm.nbody, 3)), rng.normal(size=(mjm.nbody, 3))
        force[0] = torque[0] = 0
        d.qpos[:], d.qvel[:], d.qfrc_applied[:] = q, v, tau
        d.xfrc_applied[:] = np.concatenate([force, torque], 1)
        mujoco.mj_forward(mjm, d)
        kin = kinematics.forward_kinematics(model, q)
        ext = spatial.force_at_point(jnp.asarray(force), kin.body_com, jnp.asarray(torque))
        passive, qacc, _ = ours(q, v, tau, ext)
        np.testing.assert_allclose(passive, d.qfrc_passive, rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(qacc, d.qacc, rtol=1e-9, atol=1e-9 * np.abs(d.qacc).max())


def test_momentum_energy_and_centroidal_matrix(spring_model):
    """Momentum about the world origin and about the CoM (centroidal momentum matrix) and
    kinetic energy against MuJoCo's subtree momentum and energy."""
    mjm, model = spring_model
    mjm = copy.copy(mjm)
    mjm.opt.enableflags |= int(mujoco.mjtEnableBit.mjENBL_ENERGY)
    mjm.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_SPRING)  # no spring energy
    d = mujoco.MjData(mjm)
    qpos, qvel = check.random_states(mjm, 3, seed=8)
    total = mjm.body_mass.sum()
    for q, v in zip(qpos, qvel):
        d.qpos[:], d.qvel[:] = q, v
        mujoco.mj_forward(mjm, d)
        mujoco.mj_subtreeVel(mjm, d)
        kin = kinematics.forward_kinematics(model, q)
        h = np.asarray(dynamics.momentum(model, kin, v))
        hg = np.asarray(dynamics.centroidal_momentum_matrix(model, kin) @ v)
        com = d.subtree_com[0]
        np.testing.assert_allclose(h[:3], total * d.subtree_linvel[0], rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(hg[:3], h[:3], rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(hg[3:], d.subtree_angmom[0], rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(h[3:], hg[3:] + np.cross(com, h[:3]), rtol=1e-10, atol=1e-12)
        ke = float(dynamics.kinetic_energy(model, kin, v))
        M = np.asarray(dynamics.mass_matrix(model, kin))
        np.testing.assert_allclose(ke, 0.5 * v @ M @ v, rtol=1e-12)
        np.testing.assert_allclose(ke, d.energy[1], rtol=1e-10)
        np.testing.assert_allclose(float(dynamics.potential_energy(model, kin)), d.energy[0],
                                   rtol=1e-10, atol=1e-10)


def test_dynamics_float32_close_to_float64(loaded_models):
    """float32 (the fast default) stays within float32 accuracy of the float64 result."""
    mjm = loaded_models["builtin"].mjmodel
    model = from_mjmodel(mjm)
    q, v = check.random_states(mjm, 1, seed=9)
    ref = check.quantities_fn(model)(q, v)
    low = check.quantities_fn(model.astype(jnp.float32))(q.astype(np.float32),
                                                          v.astype(np.float32))
    for key in ("mass_matrix", "bias_forces", "jacobian"):
        assert low[key].dtype == jnp.float32
        err = np.linalg.norm(np.asarray(low[key], float) - ref[key]) / np.linalg.norm(ref[key])
        assert err < 1e-5, (key, err)


@pytest.mark.parametrize("shift_form", ["dense", "factored"])
def test_forward_dynamics_derivatives_match_finite_differences(spring_model, shift_form):
    """The inverse-dynamics derivative rule of ``forward_dynamics`` (forward and reverse
    mode) against central finite differences along a random direction of every input at
    once: configuration (q ⊕ δ, through FK), velocity, generalised and body forces, the
    inertia shift (a dense matrix, or factored as ``integrate.InertiaShift``: diagonal,
    point Jacobians and weights) and the body masses."""
    from jaxsim.integrate import InertiaShift, integrate_positions

    mjm, model = spring_model
    (q,), (v,) = check.random_states(mjm, 1, seed=11)
    rng = np.random.default_rng(12)
    nv, nb, P = mjm.nv, mjm.nbody, 3
    G = rng.normal(size=(nv, nv))
    W = rng.normal(size=(P, 3, 3))
    shift = (0.1 * G @ G.T if shift_form == "dense" else
             (rng.uniform(size=nv), rng.normal(size=(P, 3, nv)), W @ W.transpose(0, 2, 1)))
    x0 = (np.zeros(nv), v, rng.normal(size=nv), rng.normal(size=(nb, 6)), shift,
          np.asarray(model.body_mass))
    direction = list(jax.tree_util.tree_map(lambda a: rng.normal(size=np.shape(a)), x0))
    sym = lambda a: a + np.swapaxes(a, -1, -2)  # symmetric perturbations of the matrices
    direction[4] = (sym(direction[4]) if shift_form == "dense" else
                    (direction[4][0], direction[4][1], sym(direction[4][2])))
    direction[5][0] = 0.0  # the world body's mass is not a parameter

    def qacc(delta, qvel, qfrc, ext, shift, mass):
        m = model.replace(body_mass=mass)
        kin = kinematics.forward_kinematics(m, integrate_positions(m, jnp.asarray(q), delta, 1.0))
        S = shift if shift_form == "dense" else InertiaShift(*shift)
        return dynamics.forward_dynamics(m, kin, qvel, qfrc, ext, inertia_shift=S)

    eps = 1e-6
    at = lambda t: jax.tree_util.tree_map(lambda a, d: jnp.asarray(a + t * d), list(x0),
                                          direction)
    fd = (np.asarray(qacc(*at(eps))) - np.asarray(qacc(*at(-eps)))) / (2 * eps)
    primals = jax.tree_util.tree_map(jnp.asarray, tuple(x0))
    _, jvp = jax.jvp(qacc, primals, jax.tree_util.tree_map(jnp.asarray, tuple(direction)))
    np.testing.assert_allclose(jvp, fd, rtol=1e-6, atol=1e-6 * np.abs(fd).max())
    w = rng.normal(size=nv)  # reverse mode: <w, J d> = <J^T w, d>
    _, vjp = jax.vjp(qacc, *primals)
    back = sum(float(np.sum(np.asarray(g) * d)) for g, d in zip(
        jax.tree_util.tree_leaves(vjp(jnp.asarray(w))), jax.tree_util.tree_leaves(direction)))
    np.testing.assert_allclose(back, w @ fd, rtol=1e-6)


def test_inertial_frames_follow_mujocos_sameframe():
    """MJX's convex-mesh model: the dodecahedron's compiled CoM sits 2.4e-9 m off its body
    frame, which MuJoCo's compiler declares the same frame (``body_sameframe``) and its
    dynamics use as such. Ours take the same frames, so the mass matrix, bias and CoM equal
    MuJoCo C's to rounding (raw ``body_ipos`` would put them 3e-9 apart)."""
    from pathlib import Path

    from jaxsim.baselines import mujoco_baseline
    from jaxsim.model import inertial_frames

    path = Path(mujoco.mjx.__file__).parent / "test_data" / "convex.xml"
    mjm = mujoco.MjModel.from_xml_path(str(path))
    ipos, iquat = inertial_frames(mjm)
    dodecahedron = mjm.body("dodecahedron").id
    assert 1e-9 < np.linalg.norm(mjm.body_ipos[dodecahedron]) < 1e-8
    assert np.all(ipos[dodecahedron] == 0.0)
    model = from_mjmodel(mjm)
    qpos, qvel = check.random_states(mjm, 3, 0)
    for q, v in zip(qpos, qvel):
        kin = kinematics.forward_kinematics(model, q)
        ref = mujoco_baseline(mjm, q, v)
        M = np.asarray(dynamics.mass_matrix(model, kin))
        np.testing.assert_allclose(M, ref["mass_matrix"], rtol=0, atol=1e-13 * np.abs(M).max())
        c = np.asarray(dynamics.bias_forces(model, kin, v))
        np.testing.assert_allclose(c, ref["bias_forces"], rtol=0,
                                   atol=1e-13 * np.abs(ref["bias_forces"]).max())
        np.testing.assert_allclose(kinematics.center_of_mass(model, kin), ref["com"],
                                   rtol=0, atol=1e-13)
