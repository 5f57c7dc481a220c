"""Markdown tables of BENCHMARKS.md rendered from committed JSON (``jaxsim bench
--report``).

Two uses. ``report(DIR)`` renders every ``jaxsim bench`` table JSON in a results folder.
``rerender(text, root)`` re-renders the *marked* tables of a markdown document: each table
of BENCHMARKS.md sits between

    <!-- table: RENDERER PATH [PATH ...] -->
    ...
    <!-- end table -->

where ``RENDERER`` names one of :data:`RENDERERS` and each ``PATH`` (relative to ``root``,
the repository) is a JSON it reads; ``jaxsim bench --report BENCHMARKS.md`` rewrites the
blocks in place and the test suite checks that the committed text equals the rendering.
"""

from __future__ import annotations

import json
import re
import statistics
from pathlib import Path
from jaxsim.errors import InputError

NOT_A_BENCHMARK = "**not a benchmark: robots fell or diverged**"
"""The mark of a row whose robots did not all stand to the end."""


def _fmt(x, digits=3):
    if x is None:
        return "-"
    if isinstance(x, str):
        return x
    if x == 0:
        return "0"
    ax = abs(x)
    if ax >= 1e6:
        return f"{x / 1e6:.{digits}g} M"
    if ax >= 1e3:
        return f"{x / 1e3:.{digits}g} k"
    return f"{x:.{digits}g}"


def env_line(env: dict) -> str:
    smi = env.get("nvidia_smi") or {}
    dev = smi.get("name") or env.get("device")
    drv = f", driver {smi['driver']}" if smi.get("driver") else ""
    return (f"{dev}{drv} ({env.get('platform')}); CPU {env.get('cpu')} x{env.get('cpu_count')}"
            f", load {', '.join(f'{x:.2f}' for x in env.get('loadavg') or [])}; "
            f"JAX {env.get('jax')}, jaxlib {env.get('jaxlib')}, mujoco {env.get('mujoco')}, "
            f"mujoco-mjx {env.get('mujoco_mjx')}, pinocchio {env.get('pinocchio')}; "
            f"{env.get('date')}; `{env.get('command')}`")


def markdown_throughput(ours: dict | None, mjx: dict | None) -> str:
    """Throughput tables (steps/s, then simulated s per wall s): ours and MJX side by side,
    with the ratios ours / MJX (file solver) and ours / MJX without constraints per batch."""
    rows = (ours or {}).get("rows", []) + (mjx or {}).get("rows", [])
    batches = sorted({r["batch"] for r in rows})
    cols = []
    for r in rows:
        key = (r["sim"], r.get("model"), r.get("variant"))
        if key not in cols:
            cols.append(key)
    label = {("ours", "humanoid", None): "ours: built-in humanoid",
             ("ours", "mjx-humanoid", None): "ours: MJX humanoid",
             ("mjx", "mjx-humanoid", "default"): "MJX",
             ("mjx", "mjx-humanoid", "no-constraints"): "MJX no constraints"}
    names = {"humanoid": "built-in humanoid", "mjx-humanoid": "MJX humanoid"}
    name = lambda c: label.get(c, f"ours: {names.get(c[1], c[1])}, {c[2]}" if c[0] == "ours"
                               else c[1])
    by = {(r["sim"], r.get("model"), r.get("variant"), r["batch"]): r for r in rows}
    refs = [c for c in cols if c[0] == "mjx"]
    ours_cols = [c for c in cols if c[0] == "ours"]
    out = []
    for key, title in (("steps_per_s", "steps/s"), ("sim_s_per_wall_s", "simulated s / wall s")):
        head = ["batch"] + [name(c) for c in cols] + [
            f"{name(o)} / {name(m)}" for m in refs for o in ours_cols]
        out.append(f"{title}:\n")
        out.append("| " + " | ".join(head) + " |")
        out.append("|" + "---|" * len(head))
        for b in batches:
            cells = [str(b)]
            for c in cols:
                r = by.get(c + (b,))
                cells.append(_fmt(r[key]) if r else "-")
            for m in refs:
                for o in ours_cols:
                    r, q = by.get(o + (b,)), by.get(m + (b,))
                    cells.append(f"{r[key] / q[key]:.2f}" if r and q else "-")
            out.append("| " + " | ".join(cells) + " |")
        out.append("")
    return "\n".join(out)


def markdown_kernels(k: dict) -> str:
    """The dynamics-kernel table: per evaluation, ours (one jitted call of a batch, divided
    by the batch) beside Pinocchio's and MuJoCo C's (a Python loop of single calls)."""
    rows = k.get("rows", [])
    lines = ["| kernel | simulator | dtype | batch | mode | per evaluation (µs) | compile (s) |",
             "|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['kernel']} | {r['sim']}{' (' + r['function'] + ')' if r.get('function') else ''}"
                     f" | {r['dtype']} | {r['batch']} | {r['mode']} | "
                     f"{r['per_eval_s'] * 1e6:.3g} | "
                     f"{_fmt(r.get('compile_s')) if r.get('compile_s') is not None else '-'} |")
    return "\n".join(lines)


def markdown_standing(t: dict) -> str:
    """The standing table: simulated seconds per wall second first (the headline), then
    steps/s, with each row's standing fraction and divergences; a row where a robot fell or
    diverged is marked as no benchmark."""
    out = ["| model | simulator | step | batch | s per call | **sim s / wall s** | steps/s | "
           "standing | diverged | compile (s) | |",
           "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in t["rows"]:
        if "unsupported" in r:
            out.append(f"| {r['model']} | {r['sim']} | | {r['batch']} | "
                       f"{r['seconds_per_call']:g} | | | | | | unsupported: "
                       f"{r['unsupported']} |")
            continue
        step = f"{r['integrator']} {r['dt'] * 1e3:g} ms"
        flag = "" if r["valid"] else NOT_A_BENCHMARK
        sim = (f"MuJoCo C, {r['threads']} thread{'s' if r['threads'] > 1 else ''}"
               if r["sim"] == "mujoco" else
               f"{r['sim']}, {r['devices']} devices" if r.get("devices", 1) > 1 else r["sim"])
        out.append(f"| {r['model']} | {sim} | {step} | {r['batch']} | "
                   f"{r['seconds_per_call']:g} | "
                   f"**{_fmt(r['sim_s_per_wall_s'])}** | {_fmt(r['steps_per_s'])} | "
                   f"{r['standing_fraction']:.2f} | {r['diverged']} | {r['compile_s']:.3g} | "
                   f"{flag} |")
    return "\n".join(out)


def markdown_walking(w: dict) -> str:
    """The walking table: our whole-body controller's physics steps/s and simulated s per
    wall s per batch, beside the same scene with zero torque."""
    lines = ["| controller | batch | steps per call | **sim s / wall s** | physics steps/s | "
             "repeats | compile (s) | diverged | final base height, mean (m) |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in w["rows"]:
        lines.append(f"| {r['controller']} | {r['batch']} | {r['steps_per_call']} | "
                     f"**{_fmt(r['sim_s_per_wall_s'])}** | {_fmt(r['steps_per_s'])} | "
                     f"{r['repeats']} | {r['compile_s']:.3g} | "
                     f"{r['diverged_fraction']:.2f} | {r['final_base_z_mean']:.3f} |")
    return "\n".join(lines)


def _median_range(xs, digits=3) -> str:
    """``median (min–max)`` of ``xs``."""
    return (f"{statistics.median(xs):.{digits}g} ({min(xs):.{digits}g}–"
            f"{max(xs):.{digits}g})")


def _bytes(n: int) -> str:
    """A byte count in MB below a GB, else in GB (3 significant digits)."""
    return f"{n / 1e6:.3g} MB" if n < 1e9 else f"{n / 1e9:.3g} GB"


def _pct(x, digits=1) -> str:
    """A fraction as a signed percentage."""
    return f"{100.0 * x:+.{digits}f} %"


PARAM_SYMBOL = {"stiffness": "K", "damping": "D", "mu_static": "μs", "mu_dynamic": "μd"}


def markdown_compile_grads(*tables: dict) -> str:
    """The gradient tables of ``jaxsim bench --table compile-grad-ours/-mjx`` side by side:
    one row per program, the simulator first, each gradient's cost against its own
    simulator's forward rollout."""
    lines = [("| simulator | what | batch | call (ms) | repeats | compile (s) | gradient / "
              "forward | peak device memory after (GB) | XLA temporaries (GB) | standing |"),
             "|---|---|---|---|---|---|---|---|---|---|"]
    for t in tables:
        sim = "jaxsim" if t["table"] == "compile-grad-ours" else "mjx"
        st = t["config"].get("standing")
        for r in t["rows"]:
            standing = (f"{st['standing_fraction']:.2f}" + ("" if st["valid"] else
                        " " + NOT_A_BENCHMARK)
                        if st and r["what"] == "rollout" else "")
            mem = (r.get("device_memory_after") or {}).get("peak_bytes_in_use")
            tmp = (r.get("cost") or {}).get("temp_bytes")
            ratio = f"**{r['ratio_to_forward']:.3g}**" if "ratio_to_forward" in r else "-"
            lines.append(
                f"| {sim} | {r['what']} | {r['batch']} | {r['call_s'] * 1e3:.4g} | "
                f"{r['repeats']} | {r['compile_s']:.3g} | {ratio} | "
                f"{f'{mem / 1e9:.3g}' if mem else '-'} | "
                f"{f'{tmp / 1e9:.3g}' if tmp is not None else '-'} | {standing} |")
    return "\n".join(lines)


WALK_METRIC_SUFFIXED = {"zmp_tracking_rms": "zmp_tracking_rms_m",
                        "com_tracking_rms": "com_tracking_rms_m",
                        "yaw_moment_rms": "yaw_moment_rms_nm", "zmp_margin_min": "zmp_margin_min_m"}
"""The names with a unit suffix under which walk summaries written before the metric keys
became :data:`jaxsim.sweep.METRIC_COLUMNS` hold these metrics (results JSON recorded then
keep them as written)."""


def _walk_metric(summary: dict, key: str):
    """Metric ``key`` of a walk summary, by its name or its unit-suffixed older name."""
    return summary[key] if key in summary else summary[WALK_METRIC_SUFFIXED[key]]


def _uneven_walk_rows(w: dict) -> list:
    """Table rows of the uneven walk's metrics with the default and the tuned gains."""
    change = lambda a, b: _pct(b / a - 1.0) if a else ""
    lines = []
    a, b = w["default"], w["tuned"]
    for key, name, scale, unit in (
            ("zmp_tracking_rms", "ZMP tracking RMS", 1e3, "mm"),
            ("com_tracking_rms", "CoM tracking RMS", 1e3, "mm"),
            ("yaw_moment_rms", "yaw moment RMS", 1.0, "N m"),
            ("zmp_margin_min", "smallest ZMP margin", 1e3, "mm")):
        x, y = _walk_metric(a, key), _walk_metric(b, key)
        lines.append(f"| uneven walk: {name} ({unit}) | {x * scale:.3g} | "
                     f"{y * scale:.3g} | {change(x, y)} |")
    fell = lambda r: f"{'yes' if r['fell'] else 'no'} / {r['steps_completed']}"
    lines.append(f"| uneven walk: fell / steps completed | {fell(a)} | {fell(b)} | |")
    return lines


def markdown_tuned_gains_seeds(*docs: dict) -> str:
    """``experiments/tuned_gains_on_uneven_ground.py`` with the seeded job, one JSON per
    platform: every tuning's chosen iterate, its training loss (its pool) and held-out loss
    (common to the tunings) at the default and the chosen gains, the held-out fall rates,
    and the mean ± sd of the held-out change over the tunings."""
    lines = ["| platform | tuning | chosen iteration / run | training loss: default → tuned | "
             "held-out loss: default → tuned | held-out change | held-out fall rate: "
             "default → tuned |", "|---|---|---|---|---|---|---|"]
    for d in docs:
        t = d["tuning"]
        where = d["environment"]["platform"]
        h0, f0 = t["heldout_loss_initial"], 100 * t["fall_rate_initial"]
        for r in t["tunings"]:
            lines.append(
                f"| {where} | {r['tuning']} | {r['best_iteration']} / {r['iterations']} | "
                f"{r['loss_initial']:.3f} → {r['loss_final']:.3f} | {h0:.3f} → "
                f"{r['heldout_loss_final']:.3f} | {_pct(r['heldout_change'])} | "
                f"{f0:.0f} % → {100 * r['fall_rate_final']:.0f} % |")
        c = t["heldout_change"]
        lines.append(f"| **{where}** | **mean ± sd ({len(t['tunings'])})** | | | | "
                     f"**{_pct(c['mean'])} ± {100 * c['sd']:.1f} %** | |")
    return "\n".join(lines)


def _tune_flags(command: str) -> str:
    """The flags of a ``jaxsim tune gains`` command line, without ``--quiet`` and
    ``--out DIR`` (``(defaults)`` when there are none)."""
    words = command.split()
    words = words[words.index("gains") + 1:]
    kept, skip = [], False
    for w in words:
        if skip:
            skip = False
        elif w == "--out":
            skip = True
        elif w != "--quiet":
            kept.append(w)
    return "`" + " ".join(kept) + "`" if kept else "(defaults)"


def markdown_tuned_gains_variants(*docs: dict) -> str:
    """``experiments/tuned_gains_on_uneven_ground.py`` run with other ``tune gains`` flags,
    one JSON per variant: the training objective, every tuning's held-out change, their
    mean ± sd, the median over held-out conditions of each tuning's per-condition change
    (its range over the tunings), the largest per-condition change, and the held-out fall
    rates."""
    lines = ["| flags | training objective | held-out change per tuning | mean ± sd | "
             "median condition's change | worst condition's change | held-out fall rate: "
             "default → tuned |", "|---|---|---|---|---|---|---|"]
    for d in docs:
        t = d["tuning"]
        h0 = t["heldout_condition_losses_initial"]
        per = [[b / a - 1.0 for a, b in zip(h0, r["heldout_condition_losses_final"])]
               for r in t["tunings"]]
        med = [statistics.median(p) for p in per]
        worst = max(max(p) for p in per)
        c = t["heldout_change"]
        falls = ", ".join(f"{100 * f:.0f}" for f in t["fall_rates_final"])
        lines.append(
            f"| {_tune_flags(d['commands']['tune'])} | "
            f"{t.get('training_objective', 'mean loss of the minibatch')} | "
            + ", ".join(_pct(x) for x in t["heldout_changes"])
            + f" | **{_pct(c['mean'])} ± {100 * c['sd']:.1f} %** | {_pct(min(med))} to "
            f"{_pct(max(med))} | {_pct(worst, 0)} | {100 * t['fall_rate_initial']:.0f} % → "
            f"{falls} % |")
    return "\n".join(lines)


def markdown_heldout_loss_reachable(*docs: dict) -> str:
    """``experiments/heldout_loss_reachable.py``, one JSON per platform and optimiser: the
    held-out loss of ``tune gains`` at the default gains and at the best iterate of a tuning
    on the held-out conditions themselves, the change, the iteration it was reached at (of
    those run), the CoM and ZMP terms at both points, the median and worst condition's
    change, and the largest gradient norm met (a cliff of the walk)."""
    lines = ["| platform | tuned on the held-out set by | best iteration / run | held-out loss: "
             "default → best | **change** | CoM term | ZMP term | median condition's change | "
             "worst condition's change | largest gradient norm |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for d in docs:
        a, b = d["heldout_initial"], d["heldout_best"]
        per = [y / x - 1.0 for x, y in zip(a["condition_losses"], b["condition_losses"])]
        how = (f"Adam from {d['lr']:g}, {d['schedule']}, clip {d['clip']:g}"
               if d["optimizer"] == "adam" else f"L-BFGS, line-search step ≤ {d['lr']:g}")
        lines.append(
            f"| {d['environment']['platform']} | {how} | {d['best_iteration']} / "
            f"{d['iterations']} | {a['loss']:.3f} → "
            f"{b['loss']:.3f} | **{_pct(d['heldout_change'])}** | {a['terms']['com']:.3f} → "
            f"{b['terms']['com']:.3f} | {a['terms']['zmp']:.3f} → {b['terms']['zmp']:.3f} | "
            f"{_pct(statistics.median(per))} | {_pct(max(per))} | "
            f"{max(d['grad_norms']):.3g} |")
    return "\n".join(lines)


def markdown_tuned_gains_walk(d: dict) -> str:
    """``experiments/tuned_gains_on_uneven_ground.py`` with the seeded job: the uneven
    walk (scenario (b)) with the default and with the chosen tuning's gains."""
    return "\n".join(["| | default gains | tuned gains | change |", "|---|---|---|---|"]
                     + _uneven_walk_rows(d["walk_uneven"]))


def markdown_gain_tuning_scales(d: dict) -> str:
    """``experiments/gain_tuning_generalisation.py``: the default gains' loss on the
    conditions that set the loss scales and on the others, and each term's spread across
    conditions."""
    s = d["scales"]
    n, k = s["conditions"], s["subset"]
    own, other = (s["default_loss_training_subset_own_scales"],
                  s["default_loss_heldout_rest_training_scales"])
    lines = ["| default gains, scales from a few conditions | value |", "|---|---|",
             f"| loss on the {k} conditions that set the scales | {own['mean']:.3f} |",
             f"| **loss on the other {n - k}: mean ± sd over {s['resamples']} draws** | "
             f"**{other['mean']:.3f} ± {other['sd']:.3f}** |",
             f"| loss on the other {n - k}: 5–95 % (min–max) | {other['p5']:.3f}–"
             f"{other['p95']:.3f} ({other['min']:.3f}–{other['max']:.3f}) |",
             f"| loss on all {n} with their own scales | "
             f"{s['default_loss_all_conditions']:.3f} |"]
    for key, name in (("com", "CoM"), ("zmp", "ZMP"), ("effort", "effort"),
                      ("fall", "fall penalty")):
        t = s["term_spread"][key]
        lines.append(f"| {name} term: largest / median condition (coefficient of variation) | "
                     f"{t['max_over_median']:.2f} ({t['cv']:.2f}) |")
    t = d.get("tuned")
    if t:
        c = t["change_scales_from_subsets"]
        lines += [f"| `{t['source']}`'s gains: reported held-out change | "
                  f"{_pct(t['reported_change'])} |",
                  f"| **same gains, {t['heldout']} other held-out conditions, scales of all "
                  f"{n}** | **{_pct(t['change_scales_all_conditions'])}** |",
                  f"| same gains and conditions, scales of {k}: mean ± sd (5–95 %) | "
                  f"{_pct(c['mean'])} ± {100 * c['sd']:.1f} % ({_pct(c['p5'])} to "
                  f"{_pct(c['p95'])}) |"]
    return "\n".join(lines)


def markdown_gain_gradient_variance(d: dict) -> str:
    """``experiments/gain_gradient_variance.py``: per gain the mean, spread and
    signal-to-noise ratio of the per-condition gradients, whole horizon and windowed."""
    keys = list(d["results"])
    head = " | ".join(
        f"{'whole horizon' if k == 'inf' else f'{float(k):g} s windows'}: mean | std | SNR"
        for k in keys)
    lines = [f"| gain | {head} |", "|---|" + "---|---|---|" * len(keys)]
    for i, g in enumerate(d["gains"]):
        cells = []
        for k in keys:
            r = d["results"][k]
            cells += [f"{r['mean'][i]:+.3g}", f"{r['std'][i]:.3g}",
                      f"{r['snr_of_batch_mean'][i]:.2g}"]
        lines.append(f"| {g} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def markdown_identification_synthetic(d: dict) -> str:
    """``experiments/identification_recovers_contact.py``, synthetic cases: per case and
    start the values found against the truth, errors, intervals, iterations, and the
    held-out base-height mismatch before and after the fit."""
    lines = ["| case | start | fitted | found (truth) | rel. error | 95 % half-width | "
             "iterations | fit wall (s) | held-out base-height RMS before → after |",
             "|---|---|---|---|---|---|---|---|---|"]
    for case, entry in d["cases"].items():
        fits = entry["summary"].get("fits")
        if not fits:
            continue
        for name, f in fits.items():
            params = list(f["truth"])
            start = name[len(case) + 1:]
            h0 = f["heldout_mismatch_initial"]["base_height_rms_m"] * 1e3
            h1 = f["heldout_mismatch_final"]["base_height_rms_m"] * 1e3
            lines.append(
                f"| {case} | {start} | {', '.join(PARAM_SYMBOL.get(p, p) for p in params)} | "
                + " / ".join(f"{f['params_final'][p]:.5g} ({f['truth'][p]:.5g})"
                             for p in params) + " | "
                + " / ".join(_pct(f["rel_error"][p], 3) for p in params) + " | "
                + " / ".join(f"{_gauss_newton_ci95(f)[p]:.3g}" for p in params) + " | "
                f"{f['iterations']} | {f['wall_time_s']:.1f} | {h0:.3g} → {h1:.3g} mm |")
    return "\n".join(lines)


def _gauss_newton_ci95(fit: dict) -> dict:
    """A fit summary's Gauss–Newton 95 % half-widths: ``ci95_gauss_newton``, or ``ci95``
    in a summary of the older layout (stored results under ``experiments/results``)."""
    return fit["ci95_gauss_newton"] if "ci95_gauss_newton" in fit else fit["ci95"]


def _mismatch(m: dict, star: str = "") -> str:
    return (f"{m['base_height_rms_m'] * 1e3:.3g} mm{star} / "
            f"{m['base_orientation_rms_rad'] * 1e3:.3g} mrad{star} / "
            f"{m['joint_rms_rad'] * 1e3:.3g} mrad{star}")


def markdown_identification_mjx(d: dict) -> str:
    """``experiments/identification_recovers_contact.py``, cases against MJX: the start and
    each fit's K, D (± the 95 % half-width), loss, windowed and whole-trajectory mismatch
    (base height / orientation / joints), peak penetration; then the windowed mismatch
    before any contact point touches (``contact_free``), the part no contact law changes.
    A fit whose window is the whole trajectory (single shooting) has its windowed figures
    starred: its one window is the whole trajectory."""
    fits = [(c, e["summary"]) for c, e in d["cases"].items()
            if e["summary"].get("reference", "").startswith("mjx")]
    first = fits[0][1]
    ref_pen = first["mismatch_initial"]["peak_penetration_reference_m"] * 1e3
    lines = ["| fit | K found (N/m) | D found (N s/m) | loss before → after | windowed base "
             "height / orientation / joints | whole base height / orientation / joints | "
             f"peak penetration (MJX {ref_pen:.3g} mm) |", "|---|---|---|---|---|---|---|"]
    p0 = first["params_initial"]
    lines.append(f"| start (every fit) | {p0['stiffness']:.0f} | {p0['damping']:.0f} | | "
                 f"{_mismatch(first['window_mismatch_initial'])} | "
                 f"{_mismatch(first['mismatch_initial'])} | "
                 f"{first['mismatch_initial']['peak_penetration_m'] * 1e3:.3g} mm |")
    for case, s in fits:
        window = s["settings"]["window"]
        single = window is None or window == float("inf")
        label = "single shooting" if single else f"{window * 1e3:g} ms windows"
        pf, ci = s["params_final"], _gauss_newton_ci95(s)
        star = "\\*" if single else ""
        lines.append(
            f"| {label} | {pf['stiffness']:.0f} ± {ci['stiffness']:.0f} | "
            f"{pf['damping']:.0f} ± {ci['damping']:.0f} | "
            f"{s['loss_initial']:.3g} → {s['loss_final']:.3g} | "
            f"{_mismatch(s['window_mismatch_final'], star)} | "
            f"{_mismatch(s['mismatch_final'])} | "
            f"{s['mismatch_final']['peak_penetration_m'] * 1e3:.3g} mm |")
    free = first["window_mismatch_final"]["contact_free"]
    lines.append(f"| before contact ({free['samples']} samples, every fit) | | | | "
                 f"{_mismatch(free)} | | |")
    return "\n".join(lines)


SYSID_TOOLS = ("sysid", "ours", "ours_lm", "ours_lbfgs")


def markdown_identification_vs_sysid(d: dict) -> str:
    """``experiments/identification_vs_mujoco_sysid.py``: per noise-free arm problem
    (parameters, trajectories) and tool, iterations, the time to reach the tolerance of the
    truth and the whole fit's wall time (median of the repeats, min–max), the final
    largest relative error."""
    tol = d["tol"]
    lines = [f"| parameters | trajectories | tool | iterations | time to {tol:g} of the truth "
             "(s) | wall of the whole fit (s) | final max rel. error |",
             "|---|---|---|---|---|---|---|"]
    for c in d["arm"]:
        cfg = c["config"]
        if cfg["noise"]:
            continue
        for tool in SYSID_TOOLS:
            reps = c[tool]
            err = max(r["max_rel_error"] for r in reps)
            tto = [r["time_to_tol_s"] for r in reps if r.get("time_to_tol_s") is not None]
            lines.append(
                f"| {cfg['p']} | {cfg['n_traj']} | `{tool}` | "
                f"{statistics.median(r['iterations'] for r in reps):g} | "
                f"{_median_range(tto) if len(tto) == len(reps) else 'not reached'} | "
                f"{statistics.median(r['wall_s'] for r in reps):.3g} | "
                f"{'0' if err == 0 else f'{err:.0e}'} |")
    return "\n".join(lines)


def markdown_gradient_cost(*runs: dict) -> str:
    """``experiments/tuning_gradient_cost.py``: per run (job, batch, horizon, mode, the walk
    QP's solve, OpenBLAS threads) the median forward and gradient times of alternated
    rounds (or why a program was not run), their ratio, compile times, the gradient's XLA
    temporaries and the peak RSS."""
    lines = ["| job | batch | horizon (s) | mode | what reverse mode keeps | QP solves | OpenBLAS "
             "threads | forward (s) | gradient (s) | gradient / forward | compile forward / "
             "gradient (s) | XLA temporaries of the gradient | peak RSS (GB) |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in runs:
        p, med = r["programs"], r["median_s"]
        tmp = p["gradient"]["memory_bytes"]["temporaries"]
        not_run = r.get("not_run") or {}
        cell = lambda n: f"not run: {not_run[n]}" if n in not_run else f"{med[n]:.3g}"
        ratio = r["gradient_over_forward"]
        lines.append(
            f"| {r['job']} | {r['batch']} | {r['horizon_s']:g} | {r['mode']} | "
            f"{_tape(r)} | {r.get('qp_solve', '-') if r['job'] == 'walk' else '-'} | "
            f"{r.get('openblas_threads') or 'its default'} | {cell('forward')} | {cell('gradient')} | "
            f"{f'**{ratio:.3g}**' if ratio is not None else '-'} | "
            f"{p['forward']['compile_s']:.0f} / {p['gradient']['compile_s']:.0f} | "
            f"{_bytes(tmp)} | {r['peak_rss_bytes'] / 1e9:.3g} |")
    return "\n".join(lines)


def _tape(r: dict) -> str:
    """What a tuning-cost run's reverse-mode gradient stores (``-`` in forward mode)."""
    if r["mode"] != "reverse":
        return "-"
    setup = r.get("setup", {})
    if setup.get("remat_sub_batches"):
        return (f"each step rematerialised; one sub-batch of {setup['sub_batch']} at a time "
                "(recomputed)")
    return "each step rematerialised; the whole batch"


def markdown_sweep_throughput(*docs: dict) -> str:
    """``experiments/sweep_throughput.py`` (one or more of its JSON files, in order): every
    run of each scenario (the first compiles) with its device count and chunk size, then
    the median of the warm runs."""
    lines = ["| scenario | rollouts | devices | chunk | run | wall (s) | rollouts/s | "
             "simulated s per wall s | first chunk (s) |",
             "|---|---|---|---|---|---|---|---|---|"]
    for name, r in ((n, r) for d in docs for n, r in d["results"].items()):
        warm = []
        setup = ""
        for run in r["runs"]:
            label = "compiles" if run.get("compiled_in_this_run") else f"warm {len(warm) + 1}"
            if not run.get("compiled_in_this_run"):
                warm.append(run)
            setup = f"{run['device_count']} | {run['chunk_size']}"
            lines.append(f"| {name} | {r['rollouts']} | {setup} | {label} | "
                         f"{run['wall_time_s']:.1f} | {run['rollouts_per_s']:.3g} | "
                         f"{run['simulated_s_per_wall_s']:.3g} | {run['first_chunk_s']:.1f} |")
        if len(warm) > 1:
            lines.append(
                f"| {name} | {r['rollouts']} | {setup} | **warm, median of {len(warm)}** | "
                f"{_median_range([x['wall_time_s'] for x in warm], 4)} | "
                f"**{statistics.median(x['rollouts_per_s'] for x in warm):.3g}** | "
                f"**{statistics.median(x['simulated_s_per_wall_s'] for x in warm):.3g}** | |")
    return "\n".join(lines)


def markdown_tune_gains_compile_time(d: dict) -> str:
    """``experiments/tune_gains_compile_time.py``: every repeat of each labelled entry, cold
    (empty compilation cache) then warm (the cache that run filled): wall time,
    ``compile_s`` / ``run_s`` of its summary and the 1-minute load average before it, then
    the entry's mean ± sd. Entries without repeats (a compile table only) are left out."""
    lines = ["| entry | repeat | cold wall (s) | cold compile_s / run_s | load before cold | "
             "warm wall (s) | warm compile_s / run_s | load before warm |",
             "|---|---|---|---|---|---|---|---|"]

    def split(r):
        if r.get("compile_s") is None:
            return "-"
        return f"{r['compile_s']:.0f} / {r['run_s']:.0f}"

    def ms(x):
        if x["mean"] is None:
            return "-"
        return f"{x['mean']:.0f}" + (f" ± {x['sd']:.0f}" if x["sd"] is not None else "")

    for label, e in d.items():
        if not e.get("repeats"):
            continue
        for i, rep in enumerate(e["repeats"]):
            c, w = rep["cold"], rep.get("warm") or {}
            lines.append(
                f"| {label} | {i + 1} | {c['wall_s']:.0f} | {split(c)} | "
                f"{c['loadavg_before'][0]:.1f} | "
                + (f"{w['wall_s']:.0f} | {split(w)} | {w['loadavg_before'][0]:.1f} |"
                   if w else "- | - | - |"))
        cold, warm = e["cold"], e.get("warm") or {}
        lines.append(f"| **{label}** | mean ± sd | **{ms(cold['wall_s'])}** | "
                     f"{ms(cold['compile_s'])} / {ms(cold['run_s'])} | | "
                     + (f"**{ms(warm['wall_s'])}** | {ms(warm['compile_s'])} / "
                        f"{ms(warm['run_s'])} | |" if warm else "- | - | |"))
    return "\n".join(lines)


def markdown_compile_table(d: dict, label: str | None = None) -> str:
    """The functions that ``tune gains`` compiles, from the ``before`` entry's compile table
    and the first cold repeat of every other entry of
    ``experiments/tune_gains_compile_time.py``: seconds of tracing / lowering / XLA
    compilation (one compilation each unless a count is given), the six longest functions
    and the totals."""
    tables = {}
    for name, e in d.items():
        if e.get("compile_table"):
            tables[name] = e["compile_table"]
        elif e.get("repeats") and e["repeats"][0]["cold"].get("compile_table"):
            tables[name] = e["repeats"][0]["cold"]["compile_table"]
    names = list(tables)
    top = []
    for name in names:
        for r in tables[name][:6]:
            if r["function"] not in top:
                top.append(r["function"])
    lines = ["| function | " + " | ".join(f"{n}: trace / lower / compile s" for n in names) + " |",
             "|---|" + "---|" * len(names)]

    def cell(r):
        if r is None:
            return "-"
        n = r["compile_count"]
        return (f"{r['trace_s']:.1f} / {r['lower_s']:.1f} / {r['compile_s']:.1f}"
                + (f" ({n}×)" if n != 1 else ""))

    for f in top:
        lines.append(f"| {f} | " + " | ".join(
            cell(next((r for r in tables[n] if r["function"] == f), None)) for n in names) + " |")
    lines.append("| all functions | " + " | ".join(
        f"{sum(r['trace_s'] for r in tables[n]):.0f} / {sum(r['lower_s'] for r in tables[n]):.0f}"
        f" / {sum(r['compile_s'] for r in tables[n]):.0f} ({len(tables[n])} functions)"
        for n in names) + " |")
    return "\n".join(lines)


def _walk_rows(doc: dict):
    """``(robot, terrain, summary)`` of every walk in a walking experiment's JSON:
    ``experiments/walk_other_humanoids.py``'s ``runs`` (the push runs left out),
    ``experiments/public_humanoids_walk.py``'s accepted ``models`` (flat walks), or
    ``experiments/walk_through_servos.py``'s ``walks`` (keys ``ROBOT_TERRAIN``, the model
    from its command's ``--model``)."""
    if "runs" in doc:
        return [(r["model"], r["terrain"], r) for r in doc["runs"] if r["terrain"] != "push"]
    if "models" in doc:
        return [(Path(m["model"]).name + f" ({m['source']})", "flat", m["walk"])
                for m in doc["models"] if m.get("walk")]
    def model_of(command: str) -> str:
        words = command.split()
        return words[words.index("--model") + 1]
    return [(model_of(doc["commands"][k]), k.rsplit("_", 1)[1], w)
            for k, w in doc["walks"].items()]


def markdown_walking_robots(*docs: dict) -> str:
    """10-step walks of several robots (``jaxsim walk --model``): per robot and terrain
    whether it fell, steps completed, distance (m), speed (m/s, distance over the stepping
    time, where the JSON records it), the time ZMP was inside the support polygon, the
    least ZMP margin and the CoM tracking RMS (mm)."""
    lines = ["| robot | terrain | fell | steps | distance (m) | speed (m/s) | ZMP in support | "
             "least ZMP margin (mm) | CoM tracking RMS (mm) |",
             "|---|---|---|---|---|---|---|---|---|"]
    for d in docs:
        for robot, terrain, w in _walk_rows(d):
            speed = f"{w['speed_m_per_s']:.3f}" if "speed_m_per_s" in w else ""
            lines.append(
                f"| `{robot}` | {terrain} | {'yes' if w['fell'] else 'no'} | "
                f"{w['steps_completed']} | {w['distance']:.3f} | {speed} | "
                f"{100 * w['zmp_in_support_fraction']:.0f} % | "
                f"{1000 * w['zmp_margin_min']:.1f} | {1000 * w['com_tracking_rms']:.2f} |")
    return "\n".join(lines)


def markdown_cpu_step_dispatch(d: dict) -> str:
    """``experiments/cpu_step_dispatch_bound.py``: per batch and XLA CPU compiler option, the
    kernels one step launches, microseconds per step (median of the round-robin rounds), the
    per-round ratio to the default (median, min–max) and the largest final joint-position
    difference from the default; then the launch floor (kernels x the measured cost per
    launch) and the default's top traced kernels."""
    lines = ["| batch | XLA CPU options | kernels per step | us per step (whole batch) | "
             "ratio to default (median, min–max) | final qpos vs default |",
             "|---|---|---|---|---|---|"]
    for batch, b in d["batches"].items():
        for name, r in b["variants"].items():
            if "refused" in r:
                lines.append(f"| {batch} | {name} | refused | | | |")
                continue
            q = r["ratio_to_default"]
            lines.append(f"| {batch} | {name} | {r['kernels']['total']} | "
                         f"{r['us_per_step']:.1f} | {q['median']:.2f} ({q['min']:.2f}–"
                         f"{q['max']:.2f}) | {_fmt(r['final_qpos_max_abs_diff_from_default'], 2)} |")
    lines += ["", "| batch | launch floor (us per step) | kernel | output | us per step (traced) "
              "| share of traced |", "|---|---|---|---|---|---|"]
    for batch, b in d["batches"].items():
        for i, k in enumerate(b["kernel_times"]["top"][:6]):
            floor = f"{b['launch_floor_us_per_step']:.1f}" if i == 0 else ""
            shape = "tuple" if k["shape"].startswith("(") else k["shape"].split("{")[0]
            lines.append(f"| {batch if i == 0 else ''} | {floor} | {k['kernel']} | `{shape}` | "
                         f"{k['us_per_step']:.1f} | {100 * k['share']:.1f} % |")
    return "\n".join(lines)


RENDERERS = {
    "standing": markdown_standing,
    "kernels": markdown_kernels,
    "cpu-step-dispatch": markdown_cpu_step_dispatch,
    "compile-grad": markdown_compile_grads,
    "walking": markdown_walking,
    "walking-robots": markdown_walking_robots,
    "tuned-gains-seeds": markdown_tuned_gains_seeds,
    "tuned-gains-walk": markdown_tuned_gains_walk,
    "tuned-gains-variants": markdown_tuned_gains_variants,
    "heldout-loss-reachable": markdown_heldout_loss_reachable,
    "gain-gradient-variance": markdown_gain_gradient_variance,
    "gain-tuning-scales": markdown_gain_tuning_scales,
    "identification-synthetic": markdown_identification_synthetic,
    "identification-mjx": markdown_identification_mjx,
    "identification-vs-sysid": markdown_identification_vs_sysid,
    "gradient-cost": markdown_gradient_cost,
    "sweep-throughput": markdown_sweep_throughput,
    "tune-gains-compile-time": markdown_tune_gains_compile_time,
    "tune-gains-compile-table": markdown_compile_table,
}
"""Renderer name (as a BENCHMARKS.md block names it) -> ``f(*json_documents) -> markdown``."""

BLOCK = re.compile(r"(<!-- table: (\S+)((?: \S+)+) -->\n)(.*?)(<!-- end table -->)", re.S)
"""A marked table: its opening comment (renderer, JSON paths), body and closing comment."""


def render(renderer: str, paths, root=".") -> str:
    """The markdown table that ``renderer`` (:data:`RENDERERS`) makes of the JSON files
    ``paths`` (relative to ``root``)."""
    if renderer not in RENDERERS:
        raise InputError(f"unknown table renderer {renderer!r}: use one of "
                         f"{', '.join(RENDERERS)}")
    docs = [json.loads((Path(root) / p).read_text()) for p in paths]
    return RENDERERS[renderer](*docs)


def rerender(text: str, root=".") -> str:
    """``text`` with the body of every marked table (module docstring) replaced by its
    rendering from the JSON it names."""
    return BLOCK.sub(lambda m: m.group(1) + render(m.group(2), m.group(3).split(), root)
                     + "\n" + m.group(5), text)


def blocks(text: str) -> list:
    """``(renderer, paths, body)`` of every marked table of ``text``."""
    return [(m.group(2), m.group(3).split(), m.group(4)) for m in BLOCK.finditer(text)]


def report(results_dir) -> str:
    """Markdown of every ``jaxsim bench`` table JSON in ``results_dir``."""
    d = Path(results_dir)
    load = lambda n: json.loads((d / f"{n}.json").read_text()) if (d / f"{n}.json").exists() \
        else None
    out = []
    st = load("standing")
    if st:
        out.append("### Standing: the same workload in both simulators\n")
        out.append(f"- {env_line(st['env'])}; config {json.dumps(st['config'])}\n")
        out.append(markdown_standing(st))
        out.append("")
    ours, mjx = load("throughput-ours"), load("throughput-mjx")
    if ours or mjx:
        out.append("### Throughput\n")
        for t in (ours, mjx):
            if t:
                out.append(f"- {t['table']}: {env_line(t['env'])}")
        out.append("")
        out.append(markdown_throughput(ours, mjx))
    k = load("kernels")
    if k:
        out.append("\n### Dynamics kernels\n")
        out.append(f"- {env_line(k['env'])}\n")
        out.append(markdown_kernels(k))
    grads = [t for t in (load("compile-grad-ours"), load("compile-grad-mjx")) if t]
    if grads:
        out.append("\n### Compile times and gradients\n")
        for t in grads:
            out.append(f"- {t['table']}: {env_line(t['env'])}; config "
                       f"{json.dumps(t['config'])}")
        out.append("")
        out.append(markdown_compile_grads(*grads))
    w = load("walking")
    if w:
        out.append("\n### Walking controller\n")
        out.append(f"- {env_line(w['env'])}; config {json.dumps(w['config'])}\n")
        out.append(markdown_walking(w))
    return "\n".join(out) + "\n"
