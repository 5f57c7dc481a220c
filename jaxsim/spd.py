"""Small symmetric positive definite solves ``M x = b`` (M: the joint-space inertia, or the
implicit step's ``M + h B + h² K``), the one factorisation of every physics step.

Two implementations of the same Cholesky algorithm:

* ``"cholesky"``: ``jnp.linalg.cholesky`` + ``cho_solve`` — LAPACK on the CPU, on the GPU
  cuSOLVER's batched ``potrf`` and cuBLAS's batched ``trsm`` (four library launches per
  solve that, for 29 x 29 matrices at batch 65536, take half of our step's time).
* ``"fused"``: one Pallas (Triton) kernel that factors and solves one matrix per program
  with the whole matrix in registers: right-looking Cholesky column by column, forward
  substitution folded into the factorisation, then back substitution. The matrix is padded
  to the next power of two (the padding is the identity) for Triton's block shapes.
  Reverse-mode derivatives come from a ``custom_vjp`` that reuses the kernel:
  ``b̄ = M⁻¹ x̄``, ``M̄ = −½ (b̄ xᵀ + x b̄ᵀ)``.

``solve(M, b, method="auto")`` takes ``"fused"`` on CUDA GPUs and ``"cholesky"``
elsewhere (``jax.lax.platform_dependent``, so one traced program serves both). The fused
kernel runs on CPU only in Pallas' interpreter (``interpret=True``, for tests).
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp

METHODS = ("auto", "cholesky", "fused")


def cholesky_solve(M: jax.Array, b: jax.Array) -> jax.Array:
    """``M⁻¹ b`` by ``jnp.linalg.cholesky`` and ``cho_solve`` (M (n, n) SPD, b (n,))."""
    L = jnp.linalg.cholesky(M)
    return jax.scipy.linalg.cho_solve((L, True), b)


def _padded_size(n: int) -> int:
    return max(16, 1 << (n - 1).bit_length())


def _fused_kernel(m_ref, b_ref, x_ref, *, n: int):
    """One program: Cholesky of the (N, N) block in ``m_ref`` (its leading n x n part; the
    padding is never read past n), forward and back substitution of ``b_ref``."""
    A = m_ref[...]
    y = b_ref[...]
    N = A.shape[-1]
    cols = jax.lax.broadcasted_iota(jnp.int32, (N, N), 1)
    idx = jax.lax.broadcasted_iota(jnp.int32, (N,), 0)
    zero = jnp.zeros((), A.dtype)
    Lcols = []
    for j in range(n):
        colj = jnp.sum(jnp.where(cols == j, A, zero), axis=1)  # A[:, j] after j updates
        d = jnp.sqrt(jnp.sum(jnp.where(idx == j, colj, zero)))
        lj = jnp.where(idx >= j, colj / d, zero)  # column j of L (L[j, j] = d)
        Lcols.append(lj)
        A = A - lj[:, None] * lj[None, :]  # Schur complement (rows/cols <= j unused)
        yj = jnp.sum(jnp.where(idx == j, y, zero)) / d  # forward substitution L y = b
        y = jnp.where(idx == j, yj, jnp.where(idx > j, y - lj * yj, y))
    x = y
    for j in reversed(range(n)):  # back substitution Lᵀ x = y
        lj = Lcols[j]
        s = jnp.sum(jnp.where(idx > j, lj * x, zero))
        xj = (jnp.sum(jnp.where(idx == j, x, zero)) - s) / jnp.sum(
            jnp.where(idx == j, lj, zero))
        x = jnp.where(idx == j, xj, x)
    x_ref[...] = x


def _fused_call(M: jax.Array, b: jax.Array, interpret: bool,
                num_warps: int | None = None) -> jax.Array:
    """The kernel on one matrix (vmap adds a grid axis: one program per matrix).
    ``num_warps``: Triton's warps per program (default: one per 1024 matrix entries; more
    were measured slower, BENCHMARKS.md)."""
    from jax.experimental import pallas as pl

    n = M.shape[-1]
    N = _padded_size(n)
    Mp = jnp.pad(M, ((0, N - n), (0, N - n)))
    Mp = Mp + jnp.diag((jnp.arange(N) >= n).astype(M.dtype))
    bp = jnp.pad(b, (0, N - n))
    kw = {}
    if not interpret:
        from jax.experimental.pallas import triton as plgpu

        kw["compiler_params"] = plgpu.CompilerParams(
            num_warps=num_warps or max(1, N * N // 1024), num_stages=1)
    x = pl.pallas_call(functools.partial(_fused_kernel, n=n),
                       out_shape=jax.ShapeDtypeStruct((N,), b.dtype),
                       interpret=interpret, **kw)(Mp, bp)
    return x[:n]


@functools.partial(jax.custom_vjp, nondiff_argnums=(2,))
def fused_solve(M: jax.Array, b: jax.Array, interpret: bool = False) -> jax.Array:
    """``M⁻¹ b`` (M (n, n) SPD, b (n,)) by the fused Pallas kernel (module docstring).
    ``interpret``: run Pallas' interpreter (any platform; slow, for tests)."""
    return _fused_call(M, b, interpret)


def _fused_fwd(M, b, interpret):
    x = _fused_call(M, b, interpret)
    return x, (M, x)


def _fused_bwd(interpret, res, g):
    M, x = res
    gb = _fused_call(M, g, interpret)  # M symmetric: M⁻ᵀ g = M⁻¹ g
    gM = -0.5 * (gb[:, None] * x[None, :] + x[:, None] * gb[None, :])
    return gM, gb


fused_solve.defvjp(_fused_fwd, _fused_bwd)


def solve(M: jax.Array, b: jax.Array, method: str = "auto") -> jax.Array:
    """``M⁻¹ b`` for one SPD matrix ``M`` (n, n) and ``b`` (n,) (vmap for batches) by
    ``method`` in :data:`METHODS` (module docstring)."""
    if method == "cholesky":
        return cholesky_solve(M, b)
    if method == "fused":
        return fused_solve(M, b)
    if method != "auto":
        raise ValueError(f"unknown SPD solve method {method!r}: use one of {METHODS}")
    return jax.lax.platform_dependent(M, b, cuda=fused_solve, default=cholesky_solve)
