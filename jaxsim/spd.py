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
``method="step"``, the physics step's (:func:`jaxsim.dynamics.forward_dynamics`), is
``"auto"`` on one matrix and on CUDA GPUs; on a vmapped batch elsewhere it makes LAPACK
calls of at most :data:`LAPACK_CHUNK` matrices (``jax.custom_batching.custom_vmap`` sees
the batch). One LAPACK call on a larger batch splits it into tasks on XLA's intra-op
thread pool and blocks its pool thread until they finish; when programs run on several
CPU devices at once (a batch sharded over one device per core) every pool thread can end
up so blocked, and the process deadlocks (on this 2-core machine: a batch of 64 over two
devices). In calls of 8 it runs, as fast per matrix as one call. ``"step"`` has no
reverse-mode rule of its own (``custom_vmap``): it serves primal solves, such as those of
:func:`jaxsim.dynamics.forward_dynamics`, whose derivative rule only calls it.

:func:`implicit_solve` is ``M⁻¹ b`` for problems that differentiate through it (the
whole-body controller's QP iterations, by ``"step"``: :func:`implicit_step_solve`): its
derivative is ``dx = M⁻¹ (db − dM x)``, one more solve with the primal's factor, in
forward and reverse mode, instead of differentiating the factorisation (whose reverse pass
costs triangular solves with matrix right-hand sides). :func:`unrolled_cholesky_solve`
writes a small solve (the floating base's 6 x 6 block) out as element-wise operations:
no library call at any batch size.

For a second solve with the same matrix (the derivative rule of
:func:`jaxsim.dynamics.forward_dynamics`), ``factor_solve`` also returns the factor ``L``
(the fused kernel writes it out) and ``factored_solve(L, b)`` does only the two triangular
solves (one more Pallas kernel on the GPU); ``pack_lower`` stores ``L`` in half the memory.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from jaxsim import indexing

METHODS = ("auto", "cholesky", "fused", "step")


def cholesky_solve(M: jax.Array, b: jax.Array) -> jax.Array:
    """``M⁻¹ b`` by ``jnp.linalg.cholesky`` and ``cho_solve`` (M (n, n) SPD, b (n,))."""
    L = jnp.linalg.cholesky(M)
    return jax.scipy.linalg.cho_solve((L, True), b)


def _padded_size(n: int) -> int:
    return max(16, 1 << (n - 1).bit_length())


def _lanes(N: int, dtype):
    """Index grids of an (N, N) register block: column index (N, N), row index (N,), and a
    zero of ``dtype`` (the masks every kernel step selects with)."""
    return (jax.lax.broadcasted_iota(jnp.int32, (N, N), 1),
            jax.lax.broadcasted_iota(jnp.int32, (N,), 0), jnp.zeros((), dtype))


def _column(A, j, cols, zero):
    """Column ``j`` of the (N, N) register block ``A`` as an (N,) vector."""
    return jnp.sum(jnp.where(cols == j, A, zero), axis=1)


def _eliminate(y, lj, j, idx, zero):
    """One step of forward substitution ``L y = b`` with column ``lj`` of ``L``."""
    yj = jnp.sum(jnp.where(idx == j, y, zero)) / jnp.sum(jnp.where(idx == j, lj, zero))
    return jnp.where(idx == j, yj, jnp.where(idx > j, y - lj * yj, y))


def _back_substitute(Lcols, x, idx, zero):
    """Solve ``Lᵀ x_out = x`` given the columns of ``L`` (root column first)."""
    for j in reversed(range(len(Lcols))):
        lj = Lcols[j]
        s = jnp.sum(jnp.where(idx > j, lj * x, zero))
        xj = (jnp.sum(jnp.where(idx == j, x, zero)) - s) / jnp.sum(
            jnp.where(idx == j, lj, zero))
        x = jnp.where(idx == j, xj, x)
    return x


def _fused_kernel(m_ref, b_ref, x_ref, l_ref=None, *, n: int):
    """One program: Cholesky of the (N, N) block in ``m_ref`` (its leading n x n part; the
    padding is never read past n), forward and back substitution of ``b_ref``; with
    ``l_ref`` also writes the factor ``L`` (zero above the diagonal and past n)."""
    A = m_ref[...]
    y = b_ref[...]
    N = A.shape[-1]
    cols, idx, zero = _lanes(N, A.dtype)
    Lcols = []
    for j in range(n):
        colj = _column(A, j, cols, zero)  # A[:, j] after j updates
        d = jnp.sqrt(jnp.sum(jnp.where(idx == j, colj, zero)))
        lj = jnp.where(idx >= j, colj / d, zero)  # column j of L (L[j, j] = d)
        Lcols.append(lj)
        A = A - lj[:, None] * lj[None, :]  # Schur complement (rows/cols <= j unused)
        y = _eliminate(y, lj, j, idx, zero)  # forward substitution L y = b
    x_ref[...] = _back_substitute(Lcols, y, idx, zero)
    if l_ref is not None:
        L = jnp.zeros((N, N), A.dtype)
        for j, lj in enumerate(Lcols):
            L = jnp.where(cols == j, lj[:, None], L)
        l_ref[...] = L


def _factored_kernel(l_ref, b_ref, x_ref, *, n: int):
    """One program: ``L Lᵀ x = b`` by forward and back substitution with the factor in
    ``l_ref`` (the identity past n)."""
    L = l_ref[...]
    y = b_ref[...]
    cols, idx, zero = _lanes(L.shape[-1], L.dtype)
    Lcols = [_column(L, j, cols, zero) for j in range(n)]
    for j, lj in enumerate(Lcols):
        y = _eliminate(y, lj, j, idx, zero)
    x_ref[...] = _back_substitute(Lcols, y, idx, zero)


def _pad_identity(M: jax.Array, N: int) -> jax.Array:
    """``M`` (n, n) in the top-left corner of an (N, N) identity."""
    n = M.shape[-1]
    return jnp.pad(M, ((0, N - n), (0, N - n))) + jnp.diag((jnp.arange(N) >= n).astype(M.dtype))


def _pallas(kernel, args, out_shape, interpret: bool, num_warps: int | None = None):
    """``pallas_call`` of one program (vmap adds a grid axis: one program per matrix).
    ``num_warps``: Triton's warps per program (default: one per 1024 matrix entries)."""
    from jax.experimental import pallas as pl

    kw = {}
    if not interpret:
        from jax.experimental.pallas import triton as plgpu

        N = args[0].shape[-1]
        kw["compiler_params"] = plgpu.CompilerParams(
            num_warps=num_warps or max(1, N * N // 1024), num_stages=1)
    return pl.pallas_call(kernel, out_shape=out_shape, interpret=interpret, **kw)(*args)


@functools.partial(jax.jit, static_argnums=(2, 3, 4))
def _fused_call(M: jax.Array, b: jax.Array, interpret: bool, factor: bool = False,
                num_warps: int | None = None):
    """The factor-and-solve kernel on one matrix: ``x`` (n,), or ``(x, L)`` with
    ``factor``. Jitted so that its trace is made once per shape and kept: every program
    with a solve traces it, even off CUDA (``platform_dependent`` traces every branch)."""
    n = M.shape[-1]
    N = _padded_size(n)
    args = (_pad_identity(M, N), jnp.pad(b, (0, N - n)))
    x_shape = jax.ShapeDtypeStruct((N,), b.dtype)
    if not factor:
        x = _pallas(functools.partial(_fused_kernel, n=n), args, x_shape, interpret, num_warps)
        return x[:n]
    x, L = _pallas(functools.partial(_fused_kernel, n=n), args,
                   (x_shape, jax.ShapeDtypeStruct((N, N), M.dtype)), interpret, num_warps)
    return x[:n], L[:n, :n]


@functools.partial(jax.jit, static_argnums=(2,))
def _factored_call(L: jax.Array, b: jax.Array, interpret: bool) -> jax.Array:
    """The two triangular solves' kernel on one factor (jitted as :func:`_fused_call`)."""
    n = L.shape[-1]
    N = _padded_size(n)
    x = _pallas(functools.partial(_factored_kernel, n=n),
                (_pad_identity(L, N), jnp.pad(b, (0, N - n))),
                jax.ShapeDtypeStruct((N,), b.dtype), interpret)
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


LAPACK_CHUNK = 8
"""Matrices per LAPACK call of ``method="step"`` on a vmapped batch off CUDA."""


def _batched(in_batched, axis_size, *args):
    """``args`` with the unbatched ones broadcast to ``axis_size`` (a custom_vmap rule's
    inputs)."""
    return [a if bat else jnp.broadcast_to(a, (axis_size, *a.shape))
            for a, bat in zip(args, in_batched)]


def _chunked(fn, axis_size, *args):
    """``vmap(fn)`` over the batch ``args`` (each (B, ...)) in LAPACK calls of at most
    :data:`LAPACK_CHUNK` matrices: the batch viewed as (B / c, c) with c calls, the calls
    a ``lax.map`` over the minor axis, so that a batch sharded over devices (its major
    axis) stays where it is and every device makes c calls on its share."""
    calls = -(-axis_size // LAPACK_CHUNK)
    while axis_size % calls:
        calls += 1
    if calls == 1:
        return jax.vmap(fn)(*args)
    split = [jnp.moveaxis(a.reshape(axis_size // calls, calls, *a.shape[1:]), 1, 0)
             for a in args]
    out = jax.lax.map(lambda xs: jax.vmap(fn)(*xs), split)
    return jax.tree_util.tree_map(
        lambda o: jnp.moveaxis(o, 0, 1).reshape(axis_size, *o.shape[2:]), out)


def _step_method(one, out_batched):
    """``one`` (a solve of one matrix and vector by ``"auto"``) as a ``custom_vmap``
    function whose batched rule is ``"auto"`` on CUDA and :func:`_chunked` elsewhere;
    ``out_batched`` is the rule's output batching (a pytree of True like ``one``'s
    output)."""
    fn = jax.custom_batching.custom_vmap(one)

    @fn.def_vmap
    def _rule(axis_size, in_batched, A, b):
        A, b = _batched(in_batched, axis_size, A, b)
        chunks = lambda A, b: _chunked(one, axis_size, A, b)
        return jax.lax.platform_dependent(A, b, cuda=jax.vmap(one), default=chunks), out_batched

    return fn


_step_factor_solve = _step_method(lambda M, b: factor_solve(M, b, "auto"), (True, True))
_step_factored_solve = _step_method(lambda L, b: factored_solve(L, b, "auto"), True)


def _check(method: str):
    if method not in METHODS:
        raise ValueError(f"unknown SPD solve method {method!r}: use one of {METHODS}")


def solve(M: jax.Array, b: jax.Array, method: str = "auto") -> jax.Array:
    """``M⁻¹ b`` for one SPD matrix ``M`` (n, n) and ``b`` (n,) (vmap for batches) by
    ``method`` in :data:`METHODS` (module docstring)."""
    if method == "cholesky":
        return cholesky_solve(M, b)
    if method == "fused":
        return fused_solve(M, b)
    if method == "step":
        return factor_solve(M, b, method)[0]
    _check(method)
    return jax.lax.platform_dependent(M, b, cuda=fused_solve, default=cholesky_solve)


def _cholesky_factor_solve(M, b):
    L = jnp.linalg.cholesky(M)
    return jax.scipy.linalg.cho_solve((L, True), b), L


def pack_lower(L: jax.Array) -> jax.Array:
    """The lower triangle of ``L`` (n, n), row by row, as an (n (n + 1) / 2,) vector: a
    Cholesky factor stored in half the memory (a checkpoint residual)."""
    n = L.shape[-1]
    rows, cols = np.tril_indices(n)
    return indexing.take(L.reshape(n * n), rows * n + cols)


def unpack_lower(packed: jax.Array, n: int) -> jax.Array:
    """The (n, n) lower-triangular matrix of :func:`pack_lower`'s vector (zero above the
    diagonal)."""
    rows, cols = np.tril_indices(n)
    slot = np.full(n * n, rows.size)  # the appended zero
    slot[rows * n + cols] = np.arange(rows.size)
    padded = jnp.concatenate([packed, jnp.zeros(1, packed.dtype)])
    return indexing.take(padded, slot).reshape(n, n)


def factor_solve(M: jax.Array, b: jax.Array, method: str = "auto",
                 interpret: bool = False) -> tuple[jax.Array, jax.Array]:
    """``(M⁻¹ b, L)`` with ``L`` (n, n) the lower Cholesky factor, ``M = L Lᵀ``, for one SPD
    ``M`` (n, n) and ``b`` (n,), by ``method`` (as :func:`solve`; the fused kernel also
    writes ``L``). Not differentiable itself: for primal passes whose derivative rule
    solves again with :func:`factored_solve` (``jaxsim.dynamics.forward_dynamics``).
    ``interpret``: the fused kernel in Pallas' interpreter (tests)."""
    _check(method)
    fused = lambda M, b: _fused_call(M, b, interpret, factor=True)
    if method == "cholesky":
        return _cholesky_factor_solve(M, b)
    if method == "fused":
        return fused(M, b)
    if method == "step":
        return _step_factor_solve(M, b)
    return jax.lax.platform_dependent(M, b, cuda=fused, default=_cholesky_factor_solve)


def factored_solve(L: jax.Array, b: jax.Array, method: str = "auto",
                   interpret: bool = False) -> jax.Array:
    """``(L Lᵀ)⁻¹ b`` (n,) for the Cholesky factor ``L`` (n, n) of :func:`factor_solve`:
    two triangular solves, no factorisation (the fused method: one Pallas kernel)."""
    _check(method)
    fused = lambda L, b: _factored_call(L, b, interpret)
    cho = lambda L, b: jax.scipy.linalg.cho_solve((L, True), b)
    if method == "cholesky":
        return cho(L, b)
    if method == "fused":
        return fused(L, b)
    if method == "step":
        return _step_factored_solve(L, b)
    return jax.lax.platform_dependent(L, b, cuda=fused, default=cho)


def unrolled_cholesky_solve(M: jax.Array, B: jax.Array) -> jax.Array:
    """``M⁻¹ B`` for a small SPD ``M`` (n, n) and ``B`` (n,) or (n, k): the Cholesky
    factorisation and both triangular substitutions written out entry by entry over the
    static ``n``, as element-wise XLA operations (no LAPACK call, so no batched library
    call at any vmapped batch size; differentiated by JAX like any arithmetic). Its trace
    grows as n³: for blocks of a few rows, such as the floating base's 6 x 6 inertia."""
    n = M.shape[-1]
    L = [[None] * n for _ in range(n)]
    for j in range(n):
        L[j][j] = jnp.sqrt(M[j, j] - sum(L[j][k] ** 2 for k in range(j)))
        for i in range(j + 1, n):
            L[i][j] = (M[i, j] - sum(L[i][k] * L[j][k] for k in range(j))) / L[j][j]
    y = []
    for i in range(n):
        y.append((B[i] - sum(L[i][k] * y[k] for k in range(i))) / L[i][i])
    x = [None] * n
    for i in reversed(range(n)):
        x[i] = (y[i] - sum(L[k][i] * x[k] for k in range(i + 1, n))) / L[i][i]
    return jnp.stack(x)


@functools.partial(jax.custom_jvp, nondiff_argnums=(2,))
def implicit_solve(M: jax.Array, b: jax.Array, method: str = "auto") -> jax.Array:
    """``M⁻¹ b`` (M (n, n) symmetric positive definite, b (n,)) by ``method`` (as
    :func:`solve`), differentiated implicitly: ``dx = M⁻¹ (db − dM x)`` with the primal's
    factor (:func:`factor_solve`, :func:`factored_solve`); ``dM`` is taken symmetric."""
    return factor_solve(M, b, method)[0]


@implicit_solve.defjvp
def _implicit_solve_jvp(method, primals, tangents):
    M, b = primals
    dM, db = tangents
    x, L = factor_solve(M, b, method)
    dM = 0.5 * (dM + dM.T)
    dx = jax.lax.custom_linear_solve(
        lambda v: M @ v, db - dM @ x, lambda _, r: factored_solve(L, r, method),
        symmetric=True)
    return x, dx


def implicit_step_solve(M: jax.Array, b: jax.Array) -> jax.Array:
    """:func:`implicit_solve` by ``method="step"``: on a vmapped batch off CUDA, LAPACK calls
    of at most :data:`LAPACK_CHUNK` matrices (so that a batched program with several
    independent solves in flight, such as the walking controller's QP, runs at any batch
    size), its derivative the same one more solve with the primal's factor."""
    return implicit_solve(M, b, "step")
