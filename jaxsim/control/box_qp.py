"""Bound-constrained convex QPs by a fixed number of proximal primal-dual active-set
iterations (a semismooth Newton method), the whole-body controller's solver
(:mod:`jaxsim.control.wbc`).

``min ½ xᵀHx + gᵀx`` subject to ``lo ≤ x ≤ hi`` (:func:`pdas_box_qp`) and, by a penalty,
general linear rows ``rlo ≤ A x + c ≤ rhi`` (:func:`pdas_rows_qp`). No data-dependent stop
and no ``while_loop``: both jit, vmap and differentiate (an unrolled ``fori_loop``; each
iteration's SPD solve is differentiated implicitly by default,
:func:`jaxsim.spd.implicit_step_solve`). Units are the caller's.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from jaxsim import spd


def pdas_box_qp(H, g, lo, hi, x0, mu0, iterations: int, prox=1e-3,
                solve=spd.implicit_step_solve):
    """Fixed-iteration proximal primal-dual active-set method for
    ``min ½ xᵀHx + gᵀx, lo ≤ x ≤ hi`` (H positive semi-definite), Jacobi-scaled.

    Iteration k solves the proximal problem ``min ½ xᵀHx + gᵀx + (ε/2)‖x − x_k‖²`` with
    the active set predicted from ``(x_k, μ_k)``: lower bound active where
    ``μ + (lo − x) > 0``, upper where ``−μ + (x − hi) > 0``, variables with ``lo = hi``
    always; those variables are fixed at their bound, the others solve one Cholesky system
    of the masked ``H + εI``; then ``μ = H x + g + ε (x − x_k)`` on the active set. Once the
    active set is right every direction of curvature λ converges by the factor ε/(λ + ε)
    per iteration (ε = ``prox`` in scaled units: 1e-3 keeps the float32 factorisation
    well conditioned; flat directions — internal contact forces that move nothing — keep
    their warm-started value and are drawn to zero by the force regularisation over the
    following ticks). The result is projected onto the box. Returns ``(x, μ, last step
    size)``, unscaled. ``solve(K, rhs)`` solves each iteration's SPD system (default
    :func:`jaxsim.spd.implicit_step_solve`, whose derivative reuses its factor and which,
    vmapped on the CPU, makes LAPACK calls of a few matrices;
    :func:`jaxsim.spd.cholesky_solve` differentiates through the factorisation).
    """
    d = 1.0 / jnp.sqrt(jnp.maximum(jnp.diag(H), 1e-30))
    Hs = H * d[:, None] * d[None, :]
    gs = g * d
    los, his = lo / d, hi / d
    fixed = los >= his
    n = H.shape[0]
    Hp = Hs + prox * jnp.eye(n, dtype=H.dtype)

    def body(_, carry):
        x, mu, _r = carry
        act_lo = fixed | ((mu + (los - x)) > 0)
        act_hi = ~act_lo & ((-mu + (x - his)) > 0)
        a = act_lo | act_hi
        xf = jnp.where(act_lo, los, jnp.where(act_hi, his, 0.0))
        K = jnp.where(a[:, None] | a[None, :], 0.0, Hp) + jnp.diag(a.astype(H.dtype))
        rhs = jnp.where(a, xf, -gs + prox * x - Hp @ xf)
        xn = solve(K, rhs)
        mu = jnp.where(a, Hs @ xn + gs + prox * (xn - x), 0.0)
        return xn, mu, jnp.max(jnp.abs(xn - x))

    x0s, mu0s = jnp.clip(x0 / d, los, his), mu0 * d
    x, mu, r = jax.lax.fori_loop(0, iterations, body, (x0s, mu0s, jnp.zeros((), H.dtype)))
    xc = jnp.clip(x, los, his)
    return xc * d, mu / d, r


def pdas_rows_qp(H, g, lo, hi, A, c, rlo, rhi, x0, mu0, iterations: int, passes: int,
                 prox, penalty):
    """``min ½ xᵀHx + gᵀx`` s.t. ``lo ≤ x ≤ hi`` and, by a penalty, ``rlo ≤ A x + c ≤ rhi``
    (general rows): the QP without the rows by :func:`pdas_box_qp` (``iterations``
    iterations from ``x0``, ``mu0``), then ``passes`` (static) times: every row that is
    outside its bounds at the last solution joins the penalised set, each penalised row
    adds ``(ρ/2)‖a_i x + c_i − clip(a_i x_k + c_i, rlo_i, rhi_i)‖²`` (at its bound if it
    is out, held near its value if it was out at an earlier pass and is now in), and the
    QP is solved again, warm-started (``iterations`` more). Each row is normalised in the
    variables Jacobi-scaled by ``H``'s diagonal, so ``penalty`` ρ is relative to the unit
    scaled diagonal: a penalised row keeps about ``1/ρ`` of its excess. A row that only
    the last pass pushes out is not held. Returns ``(x, μ, last step size)``, x within
    the box."""
    d = 1.0 / jnp.sqrt(jnp.maximum(jnp.diag(H), 1e-30))
    norm = jnp.maximum(jnp.linalg.norm(A * d[None, :], axis=1), 1e-30)
    A, c, rlo, rhi = A / norm[:, None], c / norm, rlo / norm, rhi / norm
    rho = jnp.asarray(penalty, H.dtype)
    x, mu, res = pdas_box_qp(H, g, lo, hi, x0, mu0, iterations, prox)
    held = jnp.zeros(c.shape, bool)
    for _ in range(passes):
        r = A @ x + c
        bound = jnp.clip(r, rlo, rhi)
        held = held | (r != bound)
        Aa = A * held.astype(A.dtype)[:, None]
        x, mu, res = pdas_box_qp(H + rho * (Aa.T @ Aa), g + rho * (Aa.T @ (c - bound)), lo,
                                 hi, x, mu, iterations, prox)
    return x, mu, res
