"""How well a fit pins each parameter: intervals at the optimum and the rule that calls a
parameter determined.

At the optimum (:func:`uncertainty`) three intervals are taken, each a 95 % half-width in
the parameter's unit: ``ci95_gauss_newton`` from the Gauss–Newton covariance ``s² (JᵀJ)⁻¹``
(independent measurement noise on an exact model), ``ci95_bootstrap`` from a block
bootstrap over the windows (errors correlated within a window, windows that want
different values), and ``ci95_total``, the larger of the two widened by ``step_bias``, the
change of the fitted values when the fit's step is halved, extrapolated to step zero
(:func:`half_step_bias`). ``determined`` marks a parameter the motion pins
(:data:`DETERMINED_RULE`): a parameter the motion does not see (μs on a drop) has an
infinite interval or a correlation near ±1. ``experiments/identification_interval_coverage.py``
measures how often each interval contains the truth.
"""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp
import numpy as np

from jaxsim.identify.residual import residual_windows, window_data, window_least_squares
from jaxsim.identify.setup import Setup
from jaxsim.tune import LM_INITIAL_DAMPING, LeastSquares, levenberg_marquardt_step

BOOTSTRAP_REPLICATES = 200
"""Window-bootstrap replicates of :func:`uncertainty`."""
STEP_BIAS_ITERATIONS = 8
"""Largest number of Levenberg–Marquardt iterations of the half-step refit
(:func:`half_step_bias`), started from the fit's optimum."""
DETERMINED_FRACTION = 0.1
"""A determined parameter's ``ci95_total`` is below this fraction of its value. The
intervals are first order in the noise and the model error; a bias of second order (noise
on the windows' start states through the one-sided contact law, a curved loss) grows
with the square of the interval's relative width and reaches its size at a few tens of
percent (the slide's K with 0.1 mm noise: ±24 %, off by +29 %,
``experiments/identification_interval_coverage.py``), so only a narrow interval counts."""
COLLINEAR = 0.99
"""A determined parameter's largest |correlation| with another fitted parameter."""
UNCERTAINTY_KEYS = ("units", "ci95_gauss_newton", "ci95_bootstrap", "step_bias", "ci95_total")
"""The per-parameter interval entries of a fit's ``summary.json`` (:func:`uncertainty`)."""
DETERMINED_RULE = (f"converged, and the fit replays the reference's recorded integrator and "
                   f"step (when it records them), and ci95_total < {DETERMINED_FRACTION:g} x "
                   f"the value, and |correlation| with every other fitted parameter <= "
                   f"{COLLINEAR:g}")
"""The rule of :func:`uncertainty`'s ``determined``, as ``summary.json`` states it."""


def parameter_unit(name: str) -> str:
    """The unit of fitted parameter ``name`` (:func:`jaxsim.params.apply`' names) and
    so of its intervals and ``step_bias``."""
    head = name.partition(":")[0]
    return {"stiffness": "N/m", "damping": "N s/m", "mu_static": "-", "mu_dynamic": "-",
            "mass": "kg", "armature": "kg m^2 (hinge) or kg (slide)",
            "joint_damping": "N m s/rad (hinge) or N s/m (slide)",
            "frictionloss": "N m (hinge) or N (slide)",
            "kp": "N m/rad (hinge) or N/m (slide)",
            "kv": "N m s/rad (hinge) or N s/m (slide)"}.get(head, "?")


def bootstrap_counts(n_windows: int, replicates: int, seed: int) -> np.ndarray:
    """(replicates, n_windows) int: how often each window is drawn in each replicate of a
    block bootstrap (``n_windows`` draws with replacement)."""
    rng = np.random.default_rng(seed)
    return rng.multinomial(n_windows, np.full(n_windows, 1.0 / n_windows), size=replicates)


def window_sums(r, J, windows, n_windows: int) -> tuple[np.ndarray, np.ndarray]:
    """Each window's share of the Gauss–Newton system at residual ``r`` (m,) and Jacobian
    ``J`` (m, p): ``A_k = J_kᵀ J_k`` (n, p, p) and ``g_k = J_kᵀ r_k`` (n, p), ``J_k``, ``r_k``
    the entries of window ``k`` (``windows`` (m,), :func:`residual_windows`)."""
    r, J = np.asarray(r, np.float64), np.asarray(J, np.float64)
    p = J.shape[1]
    A = np.zeros((n_windows, p, p))
    g = np.zeros((n_windows, p))
    np.add.at(A, windows, J[:, :, None] * J[:, None, :])
    np.add.at(g, windows, J * r[:, None])
    return A, g


def bootstrap_refits(A, g, counts) -> np.ndarray:
    """(B, p) change of the log-parameters in each replicate of a block bootstrap over the
    windows: one Gauss–Newton step from the optimum on the replicate's residual. A
    replicate's residual is the optimum's with every entry of window ``k`` weighted by
    the times it is drawn, ``counts[b, k]`` (:func:`bootstrap_counts`), so from the
    windows' shares ``A``, ``g`` (:func:`window_sums`) ``δ_b = −(Σ_k c_bk A_k)⁻¹ Σ_k c_bk
    g_k``. ``nan`` for a parameter no window sees, and in a replicate whose drawn windows
    leave the others undetermined (singular after scaling by the whole fit's curvature)."""
    A_b = np.einsum("bk,kij->bij", counts, A)
    g_b = np.einsum("bk,ki->bi", counts, g)
    full = np.einsum("kii->i", A)
    seen = full > 1e-12 * max(float(np.max(full)), 1e-300)
    out = np.full((counts.shape[0], A.shape[1]), np.nan)
    if not seen.any():
        return out
    scale = 1.0 / np.sqrt(full[seen])
    A_s = A_b[:, seen][:, :, seen] * scale[None, :, None] * scale[None, None, :]
    g_s = g_b[:, seen] * scale[None]
    eig = np.linalg.eigvalsh(A_s)
    ok = eig[:, 0] > 1e-10 * np.maximum(eig[:, -1], 1e-300)
    step = np.linalg.solve(np.where(ok[:, None, None], A_s, np.eye(A_s.shape[1])),
                           g_s[..., None])[..., 0]
    out[np.ix_(ok, seen)] = -(step * scale[None])[ok]
    return out


def refit(least_squares: LeastSquares, x, iterations: int) -> tuple[np.ndarray, bool]:
    """Up to ``iterations`` Levenberg–Marquardt steps (:func:`jaxsim.tune.
    levenberg_marquardt_step`) of ``least_squares`` from log-parameters ``x``: the final
    log-parameters and whether it converged."""
    x = np.asarray(x, np.float64)
    damping, factor = LM_INITIAL_DAMPING, 2.0
    for _ in range(iterations):
        r, J = least_squares.residual_and_jacobian(jnp.asarray(x))
        x, damping, factor, done = levenberg_marquardt_step(
            least_squares.residual, x, r, J, damping, factor)
        if done:
            return x, True
    return x, False


def half_step_setup(setup: Setup) -> Setup:
    """``setup`` with half its physics step (twice the steps per sample), same integrator."""
    return dataclasses.replace(
        setup, settings=dataclasses.replace(setup.settings, max_dt=setup.dt / 2,
                                            exact_dt=True),
        dt=setup.dt / 2, substeps=2 * setup.substeps)


def half_step_least_squares(setup: Setup, recs) -> LeastSquares:
    """The jitted residual and Jacobian of ``recs`` at half ``setup``'s step
    (:func:`half_step_setup`), for :func:`half_step_bias`."""
    half = half_step_setup(setup)
    return window_least_squares(half)(window_data(half, recs))


def half_step_bias(setup: Setup, recs, x, least_squares: LeastSquares | None = None,
                   iterations: int = STEP_BIAS_ITERATIONS) -> dict:
    """The discretisation bias of the fitted values at log-parameters ``x`` (the fit's
    optimum): refit from ``x`` at half the physics step, same integrator
    (``least_squares``: :func:`half_step_least_squares` if compiled already), and
    extrapolate to step zero assuming the fitted values converge at first order in the
    step (Richardson: ``θ(h) − θ(0) ≈ 2 (θ(h) − θ(h/2))``; a higher order makes this an
    over-estimate, and contact events keep even RK4 near first order). It measures how
    far the fit's own discretisation moves the values, not how far the recording's does:
    a recording made at a coarse step by another integrator is a model error it does not
    see. Returns ``step_bias`` {name: θ(h) − θ(0) in the parameter's unit},
    ``half_step_values`` {name: θ(h/2)} and ``half_step_converged``."""
    least_squares = least_squares or half_step_least_squares(setup, recs)
    x_half, done = refit(least_squares, x, iterations)
    theta, half = np.exp(np.asarray(x, np.float64)), np.exp(x_half)
    return {"step_bias": {n: float(2.0 * (t - h)) for n, t, h in zip(setup.names, theta, half)},
            "half_step_values": {n: float(h) for n, h in zip(setup.names, half)},
            "half_step_converged": bool(done)}


def uncertainty(setup: Setup, recs, x, residual_and_jacobian=None, *, converged: bool = True,
                step_bias: dict | None = None, replays_recorded: bool = True,
                replicates: int = BOOTSTRAP_REPLICATES, seed: int = 0) -> dict:
    """Intervals of the fitted values at log-parameters ``x`` (the fit's optimum), every
    half-width and bias in the parameter's unit (``units``, :func:`parameter_unit`):

    * ``ci95_gauss_newton``: ``1.96 θ √Cov_ii`` with ``Cov = s² (JᵀJ)⁻¹``, ``s² =
      ‖r‖²/(m − p)`` (delta method in the log-parameter): the interval of independent
      measurement noise on an exact model. A model error (other integrator or step than
      the recording's) moves the optimum by far more than this.
    * ``ci95_bootstrap``: a block bootstrap over the multiple-shooting windows
      (``replicates`` resamples of the windows with replacement, ``seed``), each replicate
      refitted by one Gauss–Newton step from the optimum (:func:`bootstrap_refits`); the
      half-width is the larger distance from θ to the replicates' 2.5 % or 97.5 % point.
      Errors correlated within a window and a model error that makes different windows
      want different values widen it; a bias every window shares does not. ``inf`` when
      more than 2.5 % of the replicates draw no window that sees the parameter.
    * ``step_bias`` (when given, :func:`half_step_bias`'s): the fitted value's
      discretisation bias, θ(h) − θ(0).
    * ``ci95_total``: ``max(ci95_gauss_newton, ci95_bootstrap) + |step_bias|`` (a bias
      widens a symmetric interval by its size).
    * ``determined`` {name: bool}: the motion pins the parameter
      (:data:`DETERMINED_RULE`): the fit ``converged``, ``replays_recorded`` (the fit
      simulates with the integrator and step the recording records; ``False`` when it
      records them and the fit uses others, a bias none of these intervals measures),
      ``ci95_total`` below :data:`DETERMINED_FRACTION` of the value, and no |correlation|
      with another parameter above :data:`COLLINEAR` (``correlation``: (p, p) nested
      lists from ``Cov``). A parameter no residual entry sees (μs on a vertical drop) has
      infinite intervals and is never determined.

    Also ``residual_rms_m``, ``windows`` (the number resampled), ``bootstrap_replicates``
    and ``determined_rule``. ``residual_and_jacobian``: the jitted ``x -> (r, J)`` of
    these ``recs`` if compiled already (a problem's :class:`jaxsim.tune.LeastSquares`)."""
    q0, _, _, _, f_rec = data = window_data(setup, recs)
    if residual_and_jacobian is None:
        residual_and_jacobian = window_least_squares(setup)(data).residual_and_jacobian
    r, J = residual_and_jacobian(jnp.asarray(x))
    r, J = np.asarray(r, np.float64), np.asarray(J, np.float64)
    m, p = J.shape
    s2 = float(r @ r) / max(m - p, 1)
    JtJ = J.T @ J
    cov = s2 * np.linalg.pinv(JtJ, rcond=1e-12)
    sd = np.sqrt(np.maximum(np.diag(cov), 0.0))
    theta = np.exp(np.asarray(x, np.float64))
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov / np.outer(sd, sd)
    corr = np.where(np.isfinite(corr), corr, 0.0)
    unseen = np.diag(JtJ) <= 1e-12 * max(float(np.max(np.diag(JtJ))), 1e-300)
    gauss_newton = np.where(unseen, np.inf, 1.96 * sd * theta)

    n_windows = q0.shape[0]
    A, g = window_sums(r, J, residual_windows(setup, n_windows, f_rec is not None), n_windows)
    delta = bootstrap_refits(A, g, bootstrap_counts(n_windows, replicates, seed))
    # a replicate that cannot refit (nan) lies beyond both percentile points
    low = np.quantile(np.where(np.isnan(delta), -np.inf, delta), 0.025, axis=0,
                      method="lower")
    high = np.quantile(np.where(np.isnan(delta), np.inf, delta), 0.975, axis=0,
                       method="higher")
    with np.errstate(over="ignore"):
        bootstrap = theta * np.maximum(np.exp(high) - 1.0, 1.0 - np.exp(low))
    bootstrap = np.where(unseen, np.inf, bootstrap)

    bias = np.array([abs(step_bias[n]) for n in setup.names]) if step_bias else np.zeros(p)
    total = np.maximum(gauss_newton, bootstrap) + bias
    off = np.abs(corr - np.diag(np.diag(corr)))
    collinear = np.max(off, axis=1) > COLLINEAR
    determined = ((total < DETERMINED_FRACTION * theta) & ~collinear & bool(converged)
                  & bool(replays_recorded))
    named = lambda a: {n: float(v) for n, v in zip(setup.names, a)}
    out = {"units": {n: parameter_unit(n) for n in setup.names},
           "ci95_gauss_newton": named(gauss_newton), "ci95_bootstrap": named(bootstrap)}
    if step_bias:
        out["step_bias"] = {n: float(step_bias[n]) for n in setup.names}
    out.update({"ci95_total": named(total), "correlation": corr.round(6).tolist(),
                "residual_rms_m": float(np.sqrt(np.mean(r * r))),
                "windows": int(n_windows), "bootstrap_replicates": int(replicates),
                "determined": {n: bool(d) for n, d in zip(setup.names, determined)},
                "determined_rule": DETERMINED_RULE})
    return out

