"""How often does each 95 % interval of ``jaxsim tune impedance`` contain the truth?

    python -m experiments.identification_interval_coverage --out experiments/results/cpu
        [--cases box,slide] [--repeats 20] [--sigma 1e-4] [--duration T]
        [--window 0.01] [--iterations 15]
        [--conditions NAME=INTEGRATOR:DT/INTEGRATOR:DT,...]

For each synthetic case (:func:`jaxsim.identify.synthetic_recording`, small models: a
1 kg box dropped 6 cm onto its face, bouncing and settling, 0.8 s; a 1 kg box sliding
down a 30° slope, 0.5 s; ``--duration`` sets both), each condition and each repeat
(seed), Gaussian noise of ``--sigma`` m is added to every ``qpos`` sample of the
reference (:func:`jaxsim.identify.noisy_recording`: on positions, ``sigma / 0.1 m`` rad on
rotations), the contact law is fitted by Levenberg–Marquardt from the truth
(:func:`jaxsim.identify.refit`, up to ``--iterations`` steps: the fit lands on the noisy
reference's own optimum), and :func:`jaxsim.identify.uncertainty` is taken there with the
discretisation bias of a refit at half the step (:func:`jaxsim.identify.half_step_bias`).
A condition is ``NAME=REFERENCE/FIT``, each ``integrator:dt``: the reference is simulated
by the first, the fit by the second. The default conditions:

* ``matched``: reference and fit semi-implicit Euler at 0.25 ms: the model is exact, only
  noise moves the fit (the Gauss–Newton interval's own assumptions);
* ``fit_step``: reference RK4 at 0.1 ms, fit semi-implicit Euler at 0.25 ms: the fit's
  discretisation biases it (what ``step_bias`` measures);
* ``coarse_reference``: reference semi-implicit Euler at 1 ms, fit the same integrator at
  0.25 ms: the reference's discretisation is the model error, which ``step_bias`` (the
  fit's own) does not see.

An interval covers when ``|fitted − truth| ≤ half-width``. Reported per case, condition,
parameter and interval (``ci95_gauss_newton``, ``ci95_bootstrap``, ``ci95_total``): the
covered fraction with its Wilson 95 % range over the repeats, the median half-width
relative to the truth, the fraction ``determined`` by the interval rule alone (a
recording that does not state its settings, a user's data) and the fraction that is
covered or not determined. ``jaxsim tune impedance`` on a run file that records its
settings also makes nothing determined when the fit replays other settings
(``replays_recorded``: false in every mismatched condition here). The first repeat of each
condition also checks the bootstrap's weighted one-step refit against explicit refits of
resampled windows (a full Levenberg–Marquardt fit of the replicate's windows gathered by
index). Writes ``OUT/identification-interval-coverage.json`` (every repeat; command,
versions, machine).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

INTERVALS = ("ci95_gauss_newton", "ci95_bootstrap", "ci95_total")
CONDITIONS = ("matched=euler:2.5e-4/euler:2.5e-4,fit_step=rk4:1e-4/euler:2.5e-4,"
              "coarse_reference=euler:1e-3/euler:2.5e-4")


def wilson(k: int, n: int) -> list[float]:
    """Wilson 95 % range of a binomial fraction ``k / n``."""
    z = 1.96
    centre = (k + z * z / 2) / (n + z * z)
    half = z * math.sqrt(k * (n - k) / n + z * z / 4) / (n + z * z)
    return [centre - half, centre + half]


def parse_conditions(text: str) -> list[tuple[str, tuple[str, float], tuple[str, float]]]:
    """``NAME=INT:DT/INT:DT,...`` -> [(name, (reference integrator, dt), (fit integrator,
    dt))]."""
    out = []
    for item in text.split(","):
        name, _, pair = item.partition("=")
        ref, fit = (p.split(":") for p in pair.split("/"))
        out.append((name, (ref[0], float(ref[1])), (fit[0], float(fit[1]))))
    return out


def replicate_check(setup, ls_of, data, x, seed, identify, np, jnp, count=2):
    """The bootstrap's weighted one-step refit against explicit refits of resampled
    windows: one Gauss–Newton step (agrees to rounding) and a full Levenberg–Marquardt
    fit (agrees to the linearisation) for ``count`` replicates of bootstrap seed
    ``seed``."""
    ls = ls_of(data)
    r, J = (np.asarray(a) for a in ls.residual_and_jacobian(jnp.asarray(x)))
    n = data[0].shape[0]
    counts = identify.bootstrap_counts(n, identify.BOOTSTRAP_REPLICATES, seed)
    A, g = identify.window_sums(r, J, identify.residual_windows(setup, n, data[4] is not None),
                                n)
    delta = identify.bootstrap_refits(A, g, counts)
    out = []
    for b in range(count):
        idx = np.repeat(np.arange(n), counts[b])
        sub = tuple(None if a is None else a[idx] for a in data)
        ls_b = ls_of(sub)
        rb, Jb = (np.asarray(a) for a in ls_b.residual_and_jacobian(jnp.asarray(x)))
        one_step = -np.linalg.lstsq(Jb, rb, rcond=None)[0]
        full, done = identify.refit(ls_b, x, 10)
        out.append({"replicate": b, "weighted_one_step": delta[b].tolist(),
                    "explicit_one_step": one_step.tolist(),
                    "explicit_full_refit": (full - x).tolist(), "full_refit_converged": done})
    return out


def summarise(repeats, names, truth, np) -> dict:
    """Coverage, width and ``determined`` fractions of ``repeats`` per interval and name."""
    n_rep = len(repeats)
    out = {}
    for key in INTERVALS:
        out[key] = {}
        for n in names:
            k = sum(r["covered"][key][n] for r in repeats)
            ok = sum(r["covered"][key][n] or not r["determined"][n] for r in repeats)
            out[key][n] = {"covered": k, "repeats": n_rep, "fraction": k / n_rep,
                           "wilson95": wilson(k, n_rep),
                           "covered_or_not_determined_fraction": ok / n_rep,
                           "median_half_width_rel": float(np.median(
                               [r["intervals"][key][n] / truth[n] for r in repeats]))}
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", required=True)
    ap.add_argument("--cases", default="box,slide")
    ap.add_argument("--repeats", type=int, default=20)
    ap.add_argument("--sigma", type=float, default=1e-4)
    ap.add_argument("--duration", type=float, default=None)
    ap.add_argument("--window", type=float, default=0.01)
    ap.add_argument("--iterations", type=int, default=15)
    ap.add_argument("--conditions", default=CONDITIONS)
    args = ap.parse_args(argv)

    import jax

    jax.config.update("jax_enable_x64", True)
    import jax.numpy as jnp
    import numpy as np

    from jaxsim import identify
    from jaxsim.bench import environment

    t_start = time.perf_counter()
    results = {}
    for case in args.cases.split(","):
        truth = identify.SYNTHETIC_TRUTH[case]
        names = tuple(truth)
        x_true = np.log([truth[n] for n in names])
        fixed = {"contact": identify.SYNTHETIC_FIXED[case]}
        for condition, (ref_int, ref_dt), (fit_int, fit_dt) in parse_conditions(args.conditions):
            ref = identify.synthetic_recording(case, args.duration, integrator=ref_int,
                                               dt=ref_dt)
            settings = identify.FitSettings(integrator=fit_int, max_dt=fit_dt,
                                            window=args.window)
            setup = identify.setup_fit(ref, names, settings, fixed)
            replays_recorded = (ref_int, ref_dt) == (fit_int, setup.dt)
            half = identify.half_step_setup(setup)
            ls_of, half_ls_of = (identify.window_least_squares(s) for s in (setup, half))
            t0 = time.perf_counter()
            repeats, check = [], None
            for seed in range(args.repeats):
                noisy = identify.noisy_recording(ref, args.sigma, seed)
                data = identify.window_data(setup, noisy)
                ls = ls_of(data)
                x, done = identify.refit(ls, x_true, args.iterations)
                hb = identify.half_step_bias(setup, noisy, x, half_ls_of(
                    identify.window_data(half, noisy)), args.iterations)
                stats = identify.uncertainty(setup, noisy, x, ls.residual_and_jacobian,
                                             converged=done, step_bias=hb["step_bias"],
                                             seed=seed)
                theta = np.exp(x)
                err = {n: abs(t - truth[n]) for n, t in zip(names, theta)}
                repeats.append({
                    "seed": seed, "fitted": dict(zip(names, theta.tolist())),
                    "converged": done, "half_step": hb,
                    "residual_rms_m": stats["residual_rms_m"],
                    "intervals": {k: stats[k] for k in INTERVALS},
                    "covered": {k: {n: bool(err[n] <= stats[k][n]) for n in names}
                                for k in INTERVALS},
                    "determined": stats["determined"],
                    "determined_by_the_cli": {n: d and replays_recorded
                                              for n, d in stats["determined"].items()}})
                if seed == 0:
                    check = replicate_check(setup, ls_of, data, x, seed, identify, np, jnp)
            wall = time.perf_counter() - t0
            coverage = summarise(repeats, names, truth, np)
            bias = {n: float(np.median([r["fitted"][n] / truth[n] - 1 for r in repeats]))
                    for n in names}
            determined = {n: sum(r["determined"][n] for r in repeats) / len(repeats)
                          for n in names}
            results[f"{case}/{condition}"] = {
                "case": case, "condition": condition,
                "reference": {"integrator": ref_int, "dt": ref_dt},
                "fit": {"integrator": fit_int, "dt": setup.dt},
                "replays_recorded": replays_recorded, "windows": int(data[0].shape[0]),
                "truth": truth, "median_rel_error": bias, "coverage": coverage,
                "determined_fraction": determined, "wall_s": wall,
                "replicate_check": check, "repeats": repeats}
            line = "; ".join(
                f"{n} bias {100 * bias[n]:+.2g}% det {determined[n]:.1f} "
                + " ".join(f"{key[5:]} {coverage[key][n]['fraction']:.2f}"
                           f" (±{100 * coverage[key][n]['median_half_width_rel']:.2g}%)"
                           for key in INTERVALS)
                for n in names)
            print(f"{case} {condition} ({ref_int}:{ref_dt:g} -> {fit_int}:{setup.dt:g}, "
                  f"{wall:.0f} s): {line}", flush=True)
    result = {"question": "coverage of the truth by the fit's 95 % intervals, with "
                          "measurement noise only and with a settings mismatch",
              "sample_dt": identify.SAMPLE_DT, "duration_s": args.duration,
              "sigma_m": args.sigma, "window_s": args.window, "repeats": args.repeats,
              "iterations": args.iterations,
              "bootstrap_replicates": identify.BOOTSTRAP_REPLICATES,
              "determined_rule": identify.DETERMINED_RULE,
              "results": results, "wall_s": time.perf_counter() - t_start,
              "environment": environment(" ".join(
                  ["python -m experiments.identification_interval_coverage"] + sys.argv[1:]))}
    path = Path(args.out) / "identification-interval-coverage.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(result, indent=2) + "\n")
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
