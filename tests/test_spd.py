"""The fused Pallas Cholesky kernel (run by Pallas' interpreter here) against numpy, and
its custom reverse-mode rule against the derivative of jnp.linalg's Cholesky solve."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxsim import spd


def _spd(rng, batch, n):
    A = rng.normal(size=(batch, n, n))
    return A @ np.swapaxes(A, 1, 2) + n * np.eye(n), rng.normal(size=(batch, n))


@pytest.mark.parametrize("n", [6, 29, 38])  # padded to 16, 32, 64
def test_fused_solve_matches_numpy(n):
    rng = np.random.default_rng(n)
    M, b = _spd(rng, 3, n)
    x = jax.jit(jax.vmap(lambda M, b: spd.fused_solve(M, b, True)))(M, b)
    ref = np.linalg.solve(M, b[..., None])[..., 0]
    np.testing.assert_allclose(np.asarray(x), ref, rtol=1e-12, atol=1e-14)


def test_fused_solve_gradient_matches_cholesky():
    rng = np.random.default_rng(1)
    M, b = _spd(rng, 1, 29)
    loss = lambda solve: lambda M, b: jnp.sum(jnp.sin(solve(M, b)))
    g = jax.grad(loss(lambda M, b: spd.fused_solve(M, b, True)), argnums=(0, 1))(M[0], b[0])
    ref = jax.grad(loss(spd.cholesky_solve), argnums=(0, 1))(M[0], b[0])
    for a, r in zip(g, ref):
        np.testing.assert_allclose(np.asarray(a), np.asarray(r), rtol=1e-10, atol=1e-14)


def test_implicit_solve_derivatives_match_the_factorisations():
    """``implicit_solve``'s derivative (one more solve with the factor) equals the
    derivative through ``jnp.linalg.cholesky`` in reverse and forward mode."""
    rng = np.random.default_rng(4)
    M, b = _spd(rng, 1, 29)
    dM, db = rng.normal(size=M[0].shape), rng.normal(size=b[0].shape)
    dM = dM + dM.T
    loss = lambda solve: lambda M, b: jnp.sum(jnp.sin(solve(M, b)))
    g = jax.grad(loss(spd.implicit_solve), argnums=(0, 1))(M[0], b[0])
    ref = jax.grad(loss(spd.cholesky_solve), argnums=(0, 1))(M[0], b[0])
    for a, r in zip(g, ref):
        np.testing.assert_allclose(np.asarray(a), np.asarray(r), rtol=1e-10, atol=1e-14)
    t = jax.jvp(spd.implicit_solve, (M[0], b[0]), (dM, db))[1]
    t_ref = jax.jvp(spd.cholesky_solve, (M[0], b[0]), (dM, db))[1]
    np.testing.assert_allclose(np.asarray(t), np.asarray(t_ref), rtol=1e-10, atol=1e-13)


def test_auto_is_cholesky_off_gpu_and_methods_are_checked():
    rng = np.random.default_rng(2)
    M, b = _spd(rng, 1, 29)
    if jax.default_backend() != "gpu":
        np.testing.assert_array_equal(np.asarray(jax.jit(spd.solve)(M[0], b[0])),
                                      np.asarray(jax.jit(spd.cholesky_solve)(M[0], b[0])))
    with pytest.raises(ValueError, match="unknown SPD solve method"):
        spd.solve(M[0], b[0], "qr")


@pytest.mark.parametrize("method,interpret", [("cholesky", False), ("fused", True)])
def test_factor_solve_gives_the_cholesky_factor_and_factored_solve_reuses_it(method, interpret):
    rng = np.random.default_rng(3)
    M, b = _spd(rng, 2, 29)
    c = rng.normal(size=b.shape)
    x, L = jax.jit(jax.vmap(lambda M, b: spd.factor_solve(M, b, method, interpret)))(M, b)
    y = jax.jit(jax.vmap(lambda L, c: spd.factored_solve(L, c, method, interpret)))(L, c)
    np.testing.assert_allclose(np.asarray(L), np.linalg.cholesky(M), rtol=1e-12, atol=1e-13)
    np.testing.assert_allclose(np.asarray(x), np.linalg.solve(M, b[..., None])[..., 0],
                               rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(np.asarray(y), np.linalg.solve(M, c[..., None])[..., 0],
                               rtol=1e-12, atol=1e-14)


def test_pack_lower_round_trip():
    L = np.tril(np.random.default_rng(4).normal(size=(29, 29)))
    packed = spd.pack_lower(jnp.asarray(L))
    assert packed.shape == (29 * 30 // 2,)
    np.testing.assert_array_equal(np.asarray(spd.unpack_lower(packed, 29)), L)


def test_fused_kernels_lower_to_triton_for_cuda():
    """The GPU path, lowered on any machine: the factor-and-solve kernel (with and without
    writing L) and the factored solve become Triton custom calls for CUDA (this checks
    Pallas' Triton lowering of every op in them; compiling the PTX needs a GPU)."""
    M = jnp.broadcast_to(jnp.eye(29, dtype=jnp.float32), (4, 29, 29))
    b = jnp.ones((4, 29), jnp.float32)
    for f in (lambda M, b: spd.fused_solve(M, b), lambda M, b: spd.factor_solve(M, b, "fused"),
              lambda M, b: spd.factored_solve(M, b, "fused")):
        text = jax.jit(jax.vmap(f)).trace(M, b).lower(lowering_platforms=("cuda",)).as_text()
        assert "__gpu$xla.gpu.triton" in text


def test_unrolled_cholesky_solve_matches_numpy_and_the_implicit_derivative():
    """The written-out 6 x 6 solve (the walking controller's floating-base block) equals
    numpy's solve for a vector and a matrix right-hand side, batched with no LAPACK call,
    and its directional derivative along a symmetric ``dM`` and any ``dB`` is the
    implicit-function law ``dX = M⁻¹ (dB − dM X)``."""
    rng = np.random.default_rng(6)
    M, _ = _spd(rng, 300, 6)
    B = rng.normal(size=(300, 6, 4))
    X = jax.jit(jax.vmap(spd.unrolled_cholesky_solve))(M, B)
    np.testing.assert_allclose(np.asarray(X), np.linalg.solve(M, B), rtol=1e-11, atol=1e-13)
    x = spd.unrolled_cholesky_solve(M[0], B[0, :, 0])
    np.testing.assert_allclose(np.asarray(x), np.linalg.solve(M[0], B[0, :, 0]), rtol=1e-11)
    hlo = jax.jit(jax.vmap(spd.unrolled_cholesky_solve)).lower(M, B).as_text()
    assert "custom_call" not in hlo
    dA = rng.normal(size=(6, 6))
    dM, dB = dA + dA.T, rng.normal(size=(6, 4))
    X0, dX = jax.jvp(spd.unrolled_cholesky_solve, (M[0], B[0]), (dM, dB))
    np.testing.assert_allclose(np.asarray(dX),
                               np.linalg.solve(M[0], dB - dM @ np.asarray(X0)),
                               rtol=1e-10, atol=1e-12)
