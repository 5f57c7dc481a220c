"""Markdown tables of BENCHMARKS.md rendered from the tables' JSON (``jaxsim bench
--report``)."""

from __future__ import annotations

import json
from pathlib import Path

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
    rows = k.get("rows", [])
    lines = ["| kernel | simulator | dtype | batch | mode | per evaluation (µs) | compile (s) |",
             "|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['kernel']} | {r['sim']}{' (' + r['function'] + ')' if r.get('function') else ''}"
                     f" | {r['dtype']} | {r['batch']} | {r['mode']} | "
                     f"{r['per_eval_s'] * 1e6:.3g} | "
                     f"{_fmt(r.get('compile_s')) if r.get('compile_s') is not None else '-'} |")
    return "\n".join(lines)


def markdown_compile_grad(t: dict) -> str:
    lines = [("| what | batch | call (ms) | compile (s) | gradient / forward | peak device "
              "memory after (GB) | XLA temp buffer (GB) |"), "|---|---|---|---|---|---|---|"]
    for r in t.get("rows", []):
        mem = (r.get("device_memory_after") or {}).get("peak_bytes_in_use")
        tmp = (r.get("cost") or {}).get("temp_bytes")
        ratio = f"{r['ratio_to_forward']:.3g}" if "ratio_to_forward" in r else "-"
        cells = [r["what"], str(r["batch"]), f"{r['call_s'] * 1e3:.4g}",
                 f"{r['compile_s']:.3g}", ratio, f"{mem / 1e9:.3g}" if mem else "-",
                 f"{tmp / 1e9:.3g}" if tmp is not None else "-"]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def markdown_profile(p: dict) -> str:
    lines = [("| part | precision | per call (ms) | ns per env | GFLOP per call | GB accessed "
              "per call | fusions | library calls |"), "|---|---|---|---|---|---|---|---|"]
    for r in p.get("rows", []):
        c, k = r.get("cost", {}), r.get("kernels", {})
        fl = c.get("flops")
        by = c.get("bytes_accessed")
        lines.append(f"| {r['part']} | {r['precision']} | {r['per_step_s'] * 1e3:.3g} | "
                     f"{r['per_env_step_ns']:.3g} | "
                     f"{fl / 1e9:.3g} | {by / 1e9:.3g} | {k.get('fusion', '-')} | "
                     f"{k.get('custom_call', '-')} ({', '.join(k.get('custom_call_targets', []))}) |"
                     if fl is not None and by is not None else
                     f"| {r['part']} | {r['precision']} | {r['per_step_s'] * 1e3:.3g} | "
                     f"{r['per_env_step_ns']:.3g} | - | - | {k.get('fusion', '-')} | "
                     f"{k.get('custom_call', '-')} |")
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
        flag = "" if r["valid"] else "**not a benchmark: robots fell or diverged**"
        out.append(f"| {r['model']} | {r['sim']} | {step} | {r['batch']} | "
                   f"{r['seconds_per_call']:g} | "
                   f"**{_fmt(r['sim_s_per_wall_s'])}** | {_fmt(r['steps_per_s'])} | "
                   f"{r['standing_fraction']:.2f} | {r['diverged']} | {r['compile_s']:.3g} | "
                   f"{flag} |")
    return "\n".join(out)


def report(results_dir) -> str:
    """Markdown of every table JSON in ``results_dir``."""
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
    for n in ("compile-grad-ours", "compile-grad-mjx"):
        t = load(n)
        if t:
            out.append(f"\n### {n}\n")
            out.append(f"- {env_line(t['env'])}; config {json.dumps(t['config'])}\n")
            out.append(markdown_compile_grad(t))
    p = load("profile")
    if p:
        out.append("\n### Profile of our step\n")
        out.append(f"- {env_line(p['env'])}\n")
        out.append(markdown_profile(p))
        out.append("\nAccuracy: " + json.dumps(p.get("accuracy")))
        out.append("\nDevice ceilings (measured): " + json.dumps(p.get("ceilings")))
    w = load("walking")
    if w:
        out.append("\n### Walking controller\n")
        if w.get("pending"):
            out.append(f"pending: {w['pending']}")
        else:
            out.append(f"- {env_line(w['env'])}; config {json.dumps(w['config'])}\n")
            out.append("| controller | batch | physics steps/s | sim-s/s | compile (s) | "
                       "diverged |")
            out.append("|---|---|---|---|---|---|")
            for r in w["rows"]:
                out.append(f"| {r['controller']} | {r['batch']} | {_fmt(r['steps_per_s'])} | "
                           f"{_fmt(r['sim_s_per_wall_s'])} | {r['compile_s']:.3g} | "
                           f"{r['diverged_fraction']:.2f} |")
    return "\n".join(out) + "\n"
