"""jaxsim.indexing: static-index take/put equal NumPy-style gathers and scatters, in value
and in forward- and reverse-mode derivatives, and lower without XLA gather/scatter."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxsim import indexing

INDICES = {
    "permutation": np.array([3, 0, 4, 1, 2, 5]),
    "reordered runs with repeats": np.array([2, 0, 0, 0, 5, 1, 4, 3]),
    "runs and repeats": np.array([0, 0, 0, 1, 2, 3, 3, 5, 4, 2]),
    "repeated pairs out of order": np.array([4, 4, 0, 0, 3, 3, 1, 1, 5, 5, 2, 2]),
    "2-D (quaternion rows)": np.array([[0, 1, 2, 3], [2, 3, 4, 5]]),
    "identity": np.arange(6),
    "empty": np.zeros((0,), dtype=int),
}


def _x(shape=(6, 3, 2), seed=0):
    return jnp.asarray(np.random.default_rng(seed).normal(size=shape))


@pytest.mark.parametrize("name", list(INDICES))
def test_take_equals_indexing_and_its_derivatives(name):
    idx = INDICES[name]
    x = _x()
    np.testing.assert_array_equal(indexing.take(x, idx), x[idx])
    ct = jnp.asarray(np.random.default_rng(1).normal(size=idx.shape + x.shape[1:]))
    g_ours = jax.vjp(lambda y: indexing.take(y, idx), x)[1](ct)[0]
    g_ref = jax.vjp(lambda y: y[idx], x)[1](ct)[0]
    np.testing.assert_allclose(g_ours, g_ref, rtol=1e-12, atol=1e-12)
    t = _x(seed=2)
    np.testing.assert_array_equal(jax.jvp(lambda y: indexing.take(y, idx), (x,), (t,))[1],
                                  t[idx])
    w = jnp.asarray(np.random.default_rng(3).normal(size=idx.shape + x.shape[1:]))

    def curved(take):
        return lambda y: jnp.sum(w * jnp.sin(take(y)) ** 2)

    v = _x(seed=4)
    hvp_ours = jax.jvp(jax.grad(curved(lambda y: indexing.take(y, idx))), (x,), (v,))[1]
    hvp_ref = jax.jvp(jax.grad(curved(lambda y: y[idx])), (x,), (v,))[1]
    np.testing.assert_allclose(hvp_ours, hvp_ref, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("add", [False, True])
@pytest.mark.parametrize("idx", [np.array([4, 0, 2]), np.array([[1, 2], [5, 3]]),
                                 np.array([1, 1, 4, 1])])
def test_put_equals_at_set_and_add_with_derivatives(idx, add):
    if not add and len(np.unique(idx)) != idx.size:
        with pytest.raises(ValueError, match="repeated"):
            indexing.put(_x(), idx, _x(idx.shape + (3, 2)))
        return
    base, vals = _x(), _x(idx.shape + (3, 2), seed=3)

    def ours(b, v):
        return indexing.put(b, idx, v, add=add)

    def ref(b, v):
        return b.at[idx].add(v) if add else b.at[idx].set(v)

    np.testing.assert_allclose(ours(base, vals), ref(base, vals), rtol=1e-12)
    ct = _x(seed=4)
    for a, b in zip(jax.vjp(ours, base, vals)[1](ct), jax.vjp(ref, base, vals)[1](ct)):
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12)
    tb, tv = _x(seed=5), _x(idx.shape + (3, 2), seed=6)
    np.testing.assert_allclose(jax.jvp(ours, (base, vals), (tb, tv))[1],
                               jax.jvp(ref, (base, vals), (tb, tv))[1], rtol=1e-12)


def test_few_runs_lower_without_gather_or_scatter_under_vmap_and_grad():
    idx = np.array([0, 0, 0, 1, 2, 3, 3, 5])  # runs: 0 three times, 1..3, 3, 5
    assert len(indexing._runs(idx)) <= indexing.MAX_RUNS

    def f(x):
        y = indexing.take(x, idx)
        return jnp.sum(indexing.put(jnp.zeros_like(x), idx, y * y, add=True) ** 2)

    hlo = jax.jit(jax.vmap(jax.grad(f))).lower(_x((4, 6, 3))).as_text()
    assert "gather" not in hlo and "scatter" not in hlo


@pytest.mark.parametrize("name", ["permutation", "reordered runs with repeats"])
def test_many_runs_are_one_gather_of_distinct_rows(name):
    """Many runs: one gather, of each row once (repeats are taken from its result by
    slices), so the reverse pass scatters without colliding updates."""
    idx = INDICES[name]
    assert len(indexing._runs(idx)) > indexing.MAX_RUNS
    hlo = jax.jit(jax.grad(lambda x: jnp.sum(indexing.take(x, idx) ** 3))).lower(
        _x()).as_text()
    assert hlo.count('"stablehlo.gather"(') == 1 and hlo.count('"stablehlo.scatter"(') == 1
    assert "unique_indices = true" in hlo.split('"stablehlo.scatter"(')[1]


def test_out_of_range_index_is_refused():
    with pytest.raises(IndexError, match="out of range"):
        indexing.take(_x(), np.array([0, 6]))
    with pytest.raises(IndexError, match="out of range"):
        indexing.put(_x(), np.array([-1]), _x((1, 3, 2)))
