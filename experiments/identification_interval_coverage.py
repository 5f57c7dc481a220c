"""How often does each 95 % interval of ``jaxsim tune impedance`` contain the truth?

    python experiments/identification_interval_coverage.py --out experiments/results/cpu
        [--cases box,slide] [--repeats 20] [--sigma 1e-5] [--duration 0.3]
        [--window 0.02] [--matched rk4:1e-4] [--mismatched euler:2.5e-4] [--iterations 6]

For each synthetic case (:func:`jaxsim.identify.synthetic_reference`: RK4 at 0.1 ms,
sampled every 1 ms, ``--duration`` s) and each repeat (seed), Gaussian noise of ``--sigma``
m is added to every ``qpos`` sample (:func:`jaxsim.identify.noisy_reference`: on
positions, and ``sigma / 0.1 m`` rad on rotations), the contact law is fitted by
Levenberg–Marquardt from the truth (:func:`jaxsim.identify.refit`, up to ``--iterations``
steps: the fit lands on the noisy reference's own optimum) and the statistics of
:func:`jaxsim.identify.uncertainty` are taken there, with the discretisation bias of a
refit at half the step (:func:`jaxsim.identify.half_step_bias`). Two conditions:

* ``matched``: the fit simulates with the reference's own integrator and step, so the
  model is exact and only the noise moves the fit;
* ``mismatched``: the fit simulates with another integrator or step (default
  semi-implicit Euler at 0.25 ms), so the fitted values are biased by the fit's model.

An interval covers when ``|fitted − truth| ≤ half-width`` for that parameter. Reported per
case, condition, parameter and interval (``ci95_gauss_newton``, ``ci95_bootstrap``,
``ci95_recommended``): the covered fraction (with its Wilson 95 % range over the repeats)
and the median half-width relative to the truth. The first repeat of each condition also
checks the bootstrap's weighted one-step refit against explicit refits on resampled
windows (a full Levenberg–Marquardt fit of the replicate's windows gathered by index).
Writes ``OUT/identification-interval-coverage.json`` (every repeat; command, versions,
machine).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

INTERVALS = ("ci95_gauss_newton", "ci95_windows", "ci95_bootstrap", "ci95_recommended")


def wilson(k: int, n: int) -> list[float]:
    """Wilson 95 % range of a binomial fraction ``k / n``."""
    z = 1.96
    centre = (k + z * z / 2) / (n + z * z)
    half = z * math.sqrt(k * (n - k) / n + z * z / 4) / (n + z * z)
    return [centre - half, centre + half]


def compiled(setup, identify, tune, jax, jnp):
    """Jitted ``(x, data) -> r`` and ``(x, data) -> (r, J)`` of ``setup`` (window data as
    an argument: one program for every noisy copy and resample)."""
    residual = identify.window_residual(setup)

    def residual_and_jacobian(x, data):
        return identify.residual_and_jacobian_fn(lambda y: residual(y, data))(x)

    r, rj = jax.jit(residual), jax.jit(residual_and_jacobian)
    return lambda data: tune.LeastSquares(lambda x: r(x, data), lambda x: rj(x, data),
                                          1.0 / identify.SIGMA ** 2)


def replicate_check(setup, ls_of, data, x, stats_seed, identify, np, jnp, count=3):
    """The bootstrap's weighted one-step refit against explicit refits of resampled
    windows: one Gauss–Newton step (must agree to rounding) and a full Levenberg–Marquardt
    fit (agrees to the linearisation) for ``count`` replicates."""
    ls = ls_of(data)
    r, J = (np.asarray(a) for a in ls.residual_and_jacobian(jnp.asarray(x)))
    n = data[0].shape[0]
    counts = identify.bootstrap_counts(n, identify.BOOTSTRAP_REPLICATES, stats_seed)
    A, g = identify.window_sums(r, J, identify.residual_windows(setup, n), n)
    delta = identify.bootstrap_refits(A, g, counts)
    out = []
    for b in range(count):
        idx = np.repeat(np.arange(n), counts[b])
        sub = tuple(None if a is None else a[idx] for a in data)
        ls_b = ls_of(sub)
        rb, Jb = (np.asarray(a) for a in ls_b.residual_and_jacobian(jnp.asarray(x)))
        one_step = -np.linalg.lstsq(Jb, rb, rcond=None)[0]
        full, done = identify.refit(ls_b, x, 20)
        out.append({"replicate": b, "weighted_one_step": delta[b].tolist(),
                    "explicit_one_step": one_step.tolist(),
                    "explicit_full_refit": (full - x).tolist(), "full_refit_converged": done})
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", required=True)
    ap.add_argument("--cases", default="box,slide")
    ap.add_argument("--repeats", type=int, default=20)
    ap.add_argument("--sigma", type=float, default=1e-5)
    ap.add_argument("--duration", type=float, default=0.3)
    ap.add_argument("--window", type=float, default=0.02)
    ap.add_argument("--matched", default="rk4:1e-4")
    ap.add_argument("--mismatched", default="euler:2.5e-4")
    ap.add_argument("--iterations", type=int, default=6)
    args = ap.parse_args(argv)

    import jax

    jax.config.update("jax_enable_x64", True)
    import jax.numpy as jnp
    import numpy as np

    from jaxsim import identify, tune
    from jaxsim.bench import environment

    t_start = time.perf_counter()
    results = {}
    for case in args.cases.split(","):
        ref = identify.synthetic_reference(case, args.duration)
        truth = identify.SYNTHETIC_TRUTH[case]
        names = tuple(truth)
        theta_true = np.array([truth[n] for n in names])
        x_true = np.log(theta_true)
        fixed = {"contact": identify.SYNTHETIC_FIXED[case]}
        for condition, item in (("matched", args.matched), ("mismatched", args.mismatched)):
            integrator, dt = item.split(":")
            settings = identify.FitSettings(integrator=integrator, max_dt=float(dt),
                                            window=args.window)
            setup = identify.setup_fit(ref, names, settings, fixed)
            half = identify.half_step_setup(setup)
            ls_of, half_ls_of = (compiled(s, identify, tune, jax, jnp) for s in (setup, half))
            t0 = time.perf_counter()
            repeats, check = [], None
            for seed in range(args.repeats):
                noisy = identify.noisy_reference(ref, args.sigma, seed)
                data = identify.window_data(setup, noisy)
                ls = ls_of(data)
                x, done = identify.refit(ls, x_true, args.iterations)
                hb = identify.half_step_bias(setup, noisy, x, half_ls_of(
                    identify.window_data(half, noisy)), args.iterations)
                stats = identify.uncertainty(setup, noisy, x, ls.residual_and_jacobian,
                                             converged=done, step_bias=hb["step_bias"],
                                             seed=seed)
                theta = np.exp(x)
                err = np.abs(theta - theta_true)
                rep = {"seed": seed, "fitted": dict(zip(names, theta.tolist())),
                       "converged": done, "half_step": hb,
                       "residual_rms_m": stats["residual_rms_m"],
                       "determined": stats["determined"]}
                for key in INTERVALS:
                    rep[key] = stats[key]
                    rep[f"covered_{key}"] = {n: bool(e <= stats[key][n])
                                             for n, e in zip(names, err)}
                repeats.append(rep)
                if seed == 0:
                    check = replicate_check(setup, ls_of, data, x, seed, identify, np, jnp)
            wall = time.perf_counter() - t0
            coverage = {}
            for key in INTERVALS:
                coverage[key] = {}
                for i, n in enumerate(names):
                    k = sum(r[f"covered_{key}"][n] for r in repeats)
                    width = [r[key][n] / truth[n] for r in repeats]
                    coverage[key][n] = {"covered": k, "repeats": len(repeats),
                                        "fraction": k / len(repeats),
                                        "wilson95": wilson(k, len(repeats)),
                                        "median_half_width_rel": float(np.median(width))}
            bias = {n: float(np.median([r["fitted"][n] / truth[n] - 1 for r in repeats]))
                    for n in names}
            results[f"{case}/{condition}"] = {
                "case": case, "condition": condition, "integrator": integrator,
                "max_dt": float(dt), "fit_dt": setup.dt, "windows": int(identify.window_data(setup, ref)[0].shape[0]),
                "truth": truth,
                "median_rel_error": bias, "coverage": coverage, "wall_s": wall,
                "replicate_check": check, "repeats": repeats}
            line = "; ".join(
                f"{n} " + " ".join(f"{key[5:]} {coverage[key][n]['fraction']:.2f}"
                                   f" (±{100 * coverage[key][n]['median_half_width_rel']:.2g}%)"
                                   for key in INTERVALS) + f" bias {100 * bias[n]:+.2g}%"
                for n in names)
            print(f"{case} {condition} ({item}, {wall:.0f} s): {line}", flush=True)
    result = {"question": "coverage of the truth by the fit's 95 % intervals, with noise "
                          "only and with a settings mismatch",
              "reference": {"integrator": identify.REFERENCE_INTEGRATOR,
                            "dt": identify.REFERENCE_DT, "sample_dt": identify.SAMPLE_DT,
                            "duration_s": args.duration},
              "sigma_m": args.sigma, "window_s": args.window, "repeats": args.repeats,
              "iterations": args.iterations,
              "bootstrap_replicates": identify.BOOTSTRAP_REPLICATES,
              "results": results, "wall_s": time.perf_counter() - t_start,
              "environment": environment(" ".join(["python"] + sys.argv))}
    path = Path(args.out) / "identification-interval-coverage.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(result, indent=2) + "\n")
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
