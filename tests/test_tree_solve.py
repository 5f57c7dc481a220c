"""Tree-sparse LᵀDL factorisation and solve of the joint-space inertia (float64)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxsim import check, dynamics, kinematics
from jaxsim.model import from_mjmodel

MODELS = ("builtin", "mjx_humanoid", "icub")


@pytest.fixture(scope="module")
def setups(loaded_models):
    """Per model: Model, jitted qpos -> M, jitted (M, b) -> tree solve."""
    out = {}
    for name in MODELS:
        model = from_mjmodel(loaded_models[name].mjmodel)
        mass = jax.jit(lambda q, model=model: dynamics.mass_matrix(
            model, kinematics.forward_kinematics(model, q)))
        solve = jax.jit(lambda M, b, model=model: dynamics.solve_mass_matrix(model, M, b, "tree"))
        out[name] = (model, mass, solve)
    return out


@pytest.mark.parametrize("name", MODELS)
def test_dof_tree_matches_ancestor_mask(setups, name):
    model = setups[name][0]
    parent, strict, levels = dynamics.dof_tree(model.topo)
    assert np.all(parent < np.arange(model.topo.nv))
    assert sorted(np.concatenate(levels).tolist()) == list(range(model.topo.nv))
    mask = model.topo.dof_ancestor_mask
    assert np.array_equal(strict | strict.T | np.eye(model.topo.nv, dtype=bool), mask | mask.T)


@pytest.mark.parametrize("name", MODELS)
def test_tree_solve_matches_numpy(loaded_models, setups, name):
    model, mass, solve = setups[name]
    _, strict, _ = dynamics.dof_tree(model.topo)
    nv = model.topo.nv
    rng = np.random.default_rng(0)
    # random SPD matrix with the tree sparsity, and its known factors
    L0 = np.where(strict, 0.3 * rng.normal(size=(nv, nv)), 0.0) + np.eye(nv)
    d0 = rng.uniform(0.5, 2.0, nv)
    M0 = L0.T @ (d0[:, None] * L0)
    L, d = jax.jit(lambda M: dynamics.tree_ldl(model, M))(jnp.asarray(M0))
    np.testing.assert_allclose(L, L0, atol=1e-10)
    np.testing.assert_allclose(d, d0, rtol=1e-10)
    b = jnp.asarray(rng.normal(size=nv))
    x = np.linalg.solve(M0, np.asarray(b))
    x_tree = jax.jit(lambda L, d, b: dynamics.tree_ldl_solve(model, L, d, b))(L, d, b)
    np.testing.assert_allclose(x_tree, x,
                               rtol=1e-9, atol=1e-9 * np.abs(x).max())
    # real mass matrices at random configurations
    qpos, _ = check.random_states(loaded_models[name].mjmodel, 3, seed=5)
    for q in qpos:
        M = np.asarray(mass(q))
        b = rng.normal(size=nv) * np.sqrt(np.diag(M))
        x = np.linalg.solve(M, b)
        err = np.linalg.norm(np.asarray(solve(M, b)) - x) / np.linalg.norm(x)
        assert err < 1e-11, f"{name}: {err:.1e}"


def test_tree_solve_gradient_matches_cholesky(loaded_models, setups):
    """d(w · M⁻¹ b)/d(M, b) equals the Cholesky path's on M's tree pattern (the tree solve
    ignores entries outside it, which are zero in a real M)."""
    model, mass, _ = setups["builtin"]
    q = check.random_states(loaded_models["builtin"].mjmodel, 1, seed=7)[0][0]
    M = mass(q)
    rng = np.random.default_rng(1)
    b, w = rng.normal(size=(2, model.topo.nv))

    def grads(method):
        loss = lambda M, b: jnp.dot(w, dynamics.solve_mass_matrix(model, M, b, method))
        return jax.jit(jax.grad(loss, (0, 1)))(M, b)

    (gtM, gtb), (gcM, gcb) = grads("tree"), grads("cholesky")
    _, strict, _ = dynamics.dof_tree(model.topo)
    pattern = strict | strict.T | np.eye(model.topo.nv, dtype=bool)
    gcM = np.where(pattern, 0.5 * (gcM + gcM.T), 0.0)
    np.testing.assert_allclose(gtb, gcb, rtol=1e-9, atol=1e-9 * np.abs(gcb).max())
    np.testing.assert_allclose(gtM, gcM, rtol=1e-9, atol=1e-9 * np.abs(gcM).max())


def test_forward_dynamics_tree_method(loaded_models, setups):
    model = setups["builtin"][0]
    qpos, qvel = check.random_states(loaded_models["builtin"].mjmodel, 1, seed=9)
    qfrc = jnp.asarray(np.random.default_rng(2).normal(size=model.topo.nv))

    @jax.jit
    def both(q, v):
        kin = kinematics.forward_kinematics(model, q)
        return (dynamics.forward_dynamics(model, kin, v, qfrc, method="tree"),
                dynamics.forward_dynamics(model, kin, v, qfrc))

    a, c = both(qpos[0], qvel[0])
    np.testing.assert_allclose(a, c, rtol=1e-10, atol=1e-10 * np.abs(c).max())
    with pytest.raises(ValueError):
        dynamics.solve_mass_matrix(model, jnp.eye(model.topo.nv), qfrc, method="lu")
