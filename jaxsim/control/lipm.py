"""The linear inverted pendulum (cart-table) model of the walking reference's CoM: the
CoM height ``z_c`` (m) is constant and the horizontal CoM ``x`` (m, world) follows
``ẍ = ω² (x − p_zmp)``, ``ω = √(g/z_c)`` (1/s), driven by the ZMP ``p_zmp`` (m).

Solved either in closed form per phase (the paper's eq. (53), :func:`lipm_analytic`,
:func:`lipm_piecewise`) or by Kajita's preview control of the cart-table model
(:func:`preview_com_trajectory`, which :func:`jaxsim.control.reference.walking_reference`
uses). The preview gains are computed **in JAX** from ``(dt, z_c, g, Qe, R)`` (fixed-count
Riccati value iteration, float32, well under 1 ms on CPU), so a new CoM height, gravity or
weight neither recompiles nor needs Python; :func:`preview_gains_numpy` (scipy, float64) is
the cross-check, and precomputed :class:`PreviewGains` can be passed instead to skip the
solve. Every number is a pytree leaf; the preview horizon (samples) is static.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from jaxsim.pytree import PyTreeNode, static_field


def lipm_omega(z_c, g=9.81):
    """LIPM natural frequency ``ω = √(g / z_c)`` (1/s) for CoM height ``z_c`` (m)."""
    return jnp.sqrt(jnp.asarray(g) / jnp.asarray(z_c))


@jax.jit
def lipm_analytic(x0, v0, p_zmp, omega, t):
    """Closed-form LIPM solution with a constant ZMP: the paper's eq. (53), per axis.

    ``x(t) = (x0 − p) cosh(ω t) + v0/ω sinh(ω t) + p``,
    ``ẋ(t) = ω (x0 − p) sinh(ω t) + v0 cosh(ω t)``,
    ``ẍ(t) = ω² (x0 − p) cosh(ω t) + ω v0 sinh(ω t)``  (= ω² (x − p)).

    Args:
      x0, v0: CoM position (m) and velocity (m/s) at the phase start (any axis, world
        frame), broadcastable.
      p_zmp: constant ZMP of the phase (m), same axis.
      omega: ``√(g/z_c)`` (1/s).
      t: time since the phase start, ``t − t0`` (s), broadcastable.

    Returns:
      ``(x, xd, xdd)`` broadcast to a common shape: m, m/s, m/s².
    """
    x0, v0, p, w, t = (jnp.asarray(a) for a in (x0, v0, p_zmp, omega, t))
    ch, sh = jnp.cosh(w * t), jnp.sinh(w * t)
    e = x0 - p
    return e * ch + v0 / w * sh + p, w * e * sh + v0 * ch, w * w * e * ch + w * v0 * sh


@jax.jit
def lipm_piecewise(x0, v0, p_zmp, t_start, omega, t):
    """Eq. (53) chained over phases of constant ZMP (as the paper does per phase).

    Args:
      x0, v0: (D,) CoM position (m) / velocity (m/s) at ``t_start[0]``.
      p_zmp: (K, D) ZMP of each phase (m).
      t_start: (K,) increasing phase start times (s); phase K-1 lasts forever.
      omega: ``√(g/z_c)`` (1/s).
      t: (T,) query times (s), ``>= t_start[0]``.

    Returns:
      ``(x, xd, xdd)`` each (T, D): the pendulum started from (x0, v0) and driven by the
      piecewise-constant ZMP (position and velocity continuous at phase boundaries). Open
      loop and unstable by nature: the initial state decides whether it diverges.
    """
    p = jnp.asarray(p_zmp)
    ts = jnp.asarray(t_start, p.dtype)
    dur = jnp.diff(ts)

    def body(c, inp):
        pk, dk = inp
        x, v, _ = lipm_analytic(c[0], c[1], pk, omega, dk)
        return (x, v), c

    (xl, vl), (xs, vs) = jax.lax.scan(
        body, (jnp.asarray(x0, p.dtype), jnp.asarray(v0, p.dtype)), (p[:-1], dur))
    xs = jnp.concatenate([xs, xl[None]], 0)  # (K, D): state at each phase start
    vs = jnp.concatenate([vs, vl[None]], 0)
    t = jnp.asarray(t, p.dtype)
    k = jnp.clip(jnp.sum(t[:, None] >= ts[None, :], axis=1) - 1, 0, ts.shape[0] - 1)
    return lipm_analytic(xs[k], vs[k], p[k], omega, (t - ts[k])[:, None])


# --------------------------------------------------------------------------------------
# Kajita preview control on the cart-table model
# --------------------------------------------------------------------------------------


class PreviewParams(PyTreeNode):
    """Preview-controller weights of the cost ``Σ_k qe·e_k² + r·u_k²`` (e: ZMP error, m;
    u: CoM jerk, m/s³; only the ratio qe/r matters). Both are leaves; Kajita's classic
    setting is Qe = 1, R = 1e-6. ``horizon``: preview length, s (static: it fixes the
    number of preview gains)."""

    qe: float = 1.0
    r: float = 1e-6
    horizon: float = static_field(default=1.6)


class PreviewGains(PyTreeNode):
    """Cart-table model and optimal preview gains for one ``(dt, z_c, g, Qe, R)``.

    State ``x = (c, ċ, c̈)`` per horizontal axis, input jerk ``u``, output cart-table ZMP
    ``p = c − (z_c/g) c̈``:  ``x⁺ = A x + B u``, ``p = C x``. Control law (Katayama/Kajita):
    ``u_k = −gi Σ_{i≤k}(p_i − p_ref,i) − gx·x_k − Σ_{j=1}^{N} gd_j p_ref,k+j``.

    Attributes: ``A (3,3)``, ``B (3,)``, ``C (3,)``, ``gi ()``, ``gx (3,)``, ``gd (N,)``,
    ``dt ()`` (s)."""

    A: jax.Array
    B: jax.Array
    C: jax.Array
    gi: jax.Array
    gx: jax.Array
    gd: jax.Array
    dt: jax.Array

    @property
    def horizon_steps(self) -> int:
        return self.gd.shape[-1]


def cart_table(dt, z_c, g=9.81, dtype=None):
    """Discrete cart-table model with jerk input: ``(A (3,3), B (3,), C (3,))``.

    ``dt`` sample period (s), ``z_c`` CoM height (m), ``g`` (m/s²)."""
    dtype = dtype or jnp.result_type(float)
    dt, z_c, g = (jnp.asarray(a, dtype) for a in (dt, z_c, g))
    one, zero = jnp.ones((), dtype), jnp.zeros((), dtype)
    A = jnp.stack([jnp.stack([one, dt, dt * dt / 2]), jnp.stack([zero, one, dt]),
                   jnp.stack([zero, zero, one])])
    B = jnp.stack([dt ** 3 / 6, dt * dt / 2, dt])
    C = jnp.stack([one, zero, -z_c / g])
    return A, B, C


def _augmented(A, B, C):
    """Integral-augmented system (Katayama): state (Σe, Δx)."""
    CA = C @ A
    At = jnp.concatenate([jnp.concatenate([jnp.ones((1, 1), A.dtype), CA[None]], 1),
                          jnp.concatenate([jnp.zeros((3, 1), A.dtype), A], 1)], 0)
    Bt = jnp.concatenate([(C @ B)[None], B])
    return At, Bt


def _dare_iterate(A, b, Q, r, iterations):
    """Stabilising solution of ``P = Q + AᵀPA − AᵀPb (r + bᵀPb)⁻¹ bᵀPA`` (single input).

    Riccati value iteration from ``P = Q`` for a fixed number of steps: only matrix
    products and one scalar division per step (no linear solves, so it compiles in ~0.1 s
    and is differentiable by plain scan reverse-mode). The error shrinks by ρ² per step
    (ρ: closed-loop spectral radius, 0.982 at dt 5 ms, 0.993 at 2 ms), so ~450 steps reach
    1e-7 at 5 ms; the default 4000 covers dt ≥ 1 ms with margin. float32 result agrees with
    scipy's float64 ``solve_discrete_are`` to ~2e-6 relative (dt 5–10 ms)."""

    def body(P, _):
        Pb = P @ b
        APb = A.T @ Pb
        Pn = Q + A.T @ P @ A - jnp.outer(APb, APb) / (r + b @ Pb)
        return 0.5 * (Pn + Pn.T), None

    P, _ = jax.lax.scan(body, Q, None, length=iterations)
    return P


@functools.partial(jax.jit, static_argnames=("horizon_steps", "iterations", "dtype"))
def preview_gains(dt, z_c, g=9.81, qe=1.0, r=1e-6, horizon_steps: int = 320,
                  iterations: int = 4000, dtype=None) -> PreviewGains:
    """Optimal preview gains of the cart-table model, pure JAX (jittable, differentiable).

    Solves the discrete Riccati equation of the integral-augmented system by fixed-count
    value iteration (:func:`_dare_iterate`) and evaluates ``N = horizon_steps`` preview
    gains by a scan. In float32 the gains match scipy's float64 ``solve_discrete_are`` to
    ~1e-4 relative (tests); it costs well under a millisecond on CPU, so it runs inside
    jit for every new ``z_c`` (no Python-side recomputation).

    Args:
      dt: sample period, s (5–10 ms classic). z_c: CoM height, m. g: gravity, m/s².
      qe: weight on the integrated ZMP error. r: weight on the jerk input.
      horizon_steps: static number of preview samples (≈ 1.6 s / dt).
      iterations: static number of Riccati iterations.
    """
    A, B, C = cart_table(dt, z_c, g, dtype)
    At, Bt = _augmented(A, B, C)
    Q = jnp.zeros((4, 4), A.dtype).at[0, 0].set(qe)
    P = _dare_iterate(At, Bt, Q, jnp.asarray(r, A.dtype), iterations)
    s = jnp.asarray(r, A.dtype) + Bt @ P @ Bt
    K = (Bt @ P @ At) / s  # (4,): [gi, gx]
    Ac = At - jnp.outer(Bt, K)
    X0 = -Ac.T @ P[:, 0]

    def body(X, _):
        return Ac.T @ X, (Bt @ X) / s

    _, gd_tail = jax.lax.scan(body, X0, None, length=horizon_steps - 1)
    gd = jnp.concatenate([-K[:1], gd_tail])
    return PreviewGains(A, B, C, K[0], K[1:], gd, jnp.asarray(dt, A.dtype))


def preview_gains_numpy(dt: float, z_c: float, g: float = 9.81, qe: float = 1.0,
                        r: float = 1e-6, horizon_steps: int = 320) -> PreviewGains:
    """Same gains as :func:`preview_gains`, in float64 NumPy with scipy's
    ``solve_discrete_are`` (set-up time / cross-check). Returns NumPy float64 arrays."""
    import scipy.linalg

    A = np.array([[1.0, dt, dt * dt / 2], [0.0, 1.0, dt], [0.0, 0.0, 1.0]])
    B = np.array([dt ** 3 / 6, dt * dt / 2, dt])
    C = np.array([1.0, 0.0, -z_c / g])
    At = np.block([[np.ones((1, 1)), (C @ A)[None]], [np.zeros((3, 1)), A]])
    Bt = np.concatenate([[C @ B], B])
    Q = np.zeros((4, 4))
    Q[0, 0] = qe
    P = scipy.linalg.solve_discrete_are(At, Bt[:, None], Q, np.array([[r]]))
    s = r + Bt @ P @ Bt
    K = (Bt @ P @ At) / s
    Ac = At - np.outer(Bt, K)
    X = -Ac.T @ P[:, 0]
    gd = [-K[0]]
    for _ in range(horizon_steps - 1):
        gd.append((Bt @ X) / s)
        X = Ac.T @ X
    return PreviewGains(A, B, C, np.float64(K[0]), K[1:], np.array(gd), np.float64(dt))


def preview_com_trajectory(zmp_ref, dt, z_c, g=9.81, *, gains: PreviewGains | None = None,
                           qe=1.0, r=1e-6, horizon: float = 1.6,
                           horizon_steps: int | None = None, x0=None):
    """CoM trajectory whose cart-table ZMP tracks ``zmp_ref`` (Kajita 2003 preview control).

    Args:
      zmp_ref: (T, D) ZMP reference sampled every ``dt`` (m; D=2 for x, y in world frame).
        Samples past the end are taken equal to the last one.
      dt: sample period (s). z_c: CoM height above the ZMP plane (m). g: gravity (m/s²).
      gains: precomputed :class:`PreviewGains` (must match dt, z_c, g); else computed here
        in JAX from ``(dt, z_c, g, qe, r)`` with ``horizon_steps`` (default
        ``round(horizon/dt)``, needs a concrete dt) preview samples.
      x0: initial cart state (3, D) = (c, ċ, c̈); default ``(zmp_ref[0], 0, 0)``.

    Returns:
      ``(com (T, D), com_vel (T, D), com_acc (T, D), zmp_cart (T, D))`` at the sample times
      (m, m/s, m/s², m), sample 0 being ``x0``; ``zmp_cart = com − (z_c/g)·com_acc`` is the
      cart-table ZMP of the planned CoM. A ``lax.scan`` over T.
    """
    ref = jnp.asarray(zmp_ref)
    if ref.ndim == 1:
        ref = ref[:, None]
    if gains is None:
        if horizon_steps is None:
            horizon_steps = round(float(horizon) / float(dt))
        gains = preview_gains(dt, z_c, g, qe, r, horizon_steps, dtype=ref.dtype)
    return _preview_scan(ref, gains, x0)


@jax.jit
def _preview_scan(ref, gains, x0):
    """The preview-control rollout of :func:`preview_com_trajectory` (ref: (T, D))."""
    D = ref.shape[1]
    A, B, C = (jnp.asarray(a, ref.dtype) for a in (gains.A, gains.B, gains.C))
    gi, gx, gd = (jnp.asarray(a, ref.dtype) for a in (gains.gi, gains.gx, gains.gd))
    N = gd.shape[0]
    pad = jnp.concatenate([ref[1:], jnp.broadcast_to(ref[-1], (N, D))], 0)  # ref[k+1:]
    # f[k] = Σ_{j=1..N} gd[j-1] · ref[k+j]: one correlation per axis, before the scan
    f = jax.vmap(lambda col: jnp.correlate(col, gd, mode="valid"), 1, 1)(pad)  # (T, D)
    if x0 is None:
        x0 = jnp.zeros((3, D), ref.dtype).at[0].set(ref[0])
    x0 = jnp.asarray(x0, ref.dtype)

    def body(carry, inp):
        x, esum = carry
        pref, fk = inp
        p = C @ x
        esum = esum + p - pref
        u = -gi * esum - gx @ x - fk
        return (A @ x + jnp.outer(B, u), esum), (x, p)

    _, (xs, ps) = jax.lax.scan(body, (x0, jnp.zeros((D,), ref.dtype)), (ref, f))
    return xs[:, 0], xs[:, 1], xs[:, 2], ps
