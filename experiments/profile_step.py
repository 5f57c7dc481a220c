"""Profile our physics step by variant and part on one device (the optimisation notebook).

    python experiments/profile_step.py --out DIR [--batches 4096,16384] [--variants a,b]
                                       [--trace step-euler,step-implicit]

Each variant is ``jit(vmap(f))`` over a batch of perturbed states of the built-in humanoid
(float32, 8 sole points, K = 1e5 N/m, D = 500 N s/m), compiled ahead of time and timed after
warm-up (median, ``jaxsim.bench.time_compiled``). For the ``--trace`` variants a
``jax.profiler`` trace gives device time by kernel (``jaxsim.bench.kernel_profile``) and the
optimised HLO is saved. Writes ``DIR/profile-step.json`` (and ``DIR/hlo-*.txt``) and prints
one line per measurement, then a table.
"""

from __future__ import annotations

import argparse
import functools
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def _with_solver(method, fn, *args):
    """``fn(*args)`` with every mass-matrix solve forced to ``method`` (profiling only)."""
    from jaxsim import dynamics

    orig = dynamics.solve_mass_matrix
    dynamics.solve_mass_matrix = lambda model, M, b, m="auto": orig(model, M, b, method)
    try:
        return fn(*args)
    finally:
        dynamics.solve_mass_matrix = orig


def _with_fused(fn, *args, **call_kw):
    """``fn(*args)`` with the fused SPD kernel called with ``call_kw`` (profiling only)."""
    from jaxsim import spd

    orig = spd._fused_call
    spd._fused_call = lambda M, b, interpret, **kw: orig(M, b, interpret, **kw, **call_kw)
    try:
        return fn(*args)
    finally:
        spd._fused_call = orig


def variants(model, scene, dt):
    """name -> function of one State (the parts overlap: each includes FK)."""
    import jax
    import jax.numpy as jnp

    from jaxsim import actuator, contact, dynamics, integrate, kinematics, spd

    nu = model.topo.nu
    zero = lambda st: jnp.zeros(nu, st.qvel.dtype)
    fk = lambda st: kinematics.forward_kinematics(model, st.qpos)
    M = lambda st: dynamics.mass_matrix(model, fk(st))

    def chol(st):
        L = jnp.linalg.cholesky(M(st))
        return jax.scipy.linalg.cho_solve((L, True), st.qvel)

    out = {
        "step-euler": lambda st: integrate.step(model, scene, st, zero(st), dt, "euler")[0],
        "step-euler-cholesky": lambda st: _with_solver("cholesky", integrate.step, model,
                                                       scene, st, zero(st), dt, "euler")[0],
        "step-implicit": lambda st: integrate.step(model, scene, st, zero(st), dt,
                                                   "implicit")[0],
        "fk": fk,
        "fk+M": M,
        "fk+M+cholesky": chol,
        "fk+M+lu": lambda st: jnp.linalg.solve(M(st), st.qvel),
        "fk+bias": lambda st: dynamics.bias_forces(model, fk(st), st.qvel),
        "fk+contact": lambda st: contact.contact_step(model, scene.points, scene.contact,
                                                      scene.terrain, fk(st), st.qvel,
                                                      st.contact)[0],
        "actuators+passive": lambda st: (
            actuator.joint_forces(model, scene.actuator, st.qpos, st.qvel, zero(st), st.time)
            + dynamics.passive_forces(model, st.qpos, st.qvel)),
    }
    for method in ("fused", "tree") if jax.default_backend() == "gpu" else ("tree",):
        out[f"fk+M+{method}"] = functools.partial(
            lambda st, method: dynamics.solve_mass_matrix(model, M(st), st.qvel, method),
            method=method)
    if jax.default_backend() == "gpu":
        fused = lambda st: dynamics.solve_mass_matrix(model, M(st), st.qvel, "fused")
        for warps in (2, 4):
            out[f"fk+M+fused-w{warps}"] = functools.partial(_with_fused, fused,
                                                            num_warps=warps)
        out["fk+M-lower+fused"] = lambda st: spd._fused_call(
            _mass_matrix_lower(model, fk(st)), st.qvel, False)
    return out


def _mass_matrix_lower(model, kin):
    """Candidate: M's lower triangle only (one product ``F Sᵀ``, no transpose pass; the
    entries of dofs on one node come in both triangles), zeros above; the fused kernel
    reads nothing above the diagonal, so it solves with this as with M."""
    import jax.numpy as jnp

    from jaxsim import dynamics, spatial

    S, F = kin.dof_motion, dynamics.composite_momenta(model, kin)
    lower = jnp.asarray(model.topo.dof_ancestor_mask).T  # [l, k]: k above l
    return jnp.where(lower, spatial.mm(F, S.T), 0.0) + jnp.diag(model.dof_armature)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", required=True)
    ap.add_argument("--batches", default="4096,16384")
    ap.add_argument("--variants", default=None, help="comma-separated (default all)")
    ap.add_argument("--trace", default="step-euler,step-implicit")
    ap.add_argument("--dt", type=float, default=1e-3)
    ap.add_argument("--budget", type=float, default=0.5, help="timing budget per row (s)")
    args = ap.parse_args(argv)

    from jaxsim import xla_flags

    xla_flags.apply()
    import jax
    import jax.numpy as jnp

    from jaxsim import bench

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    _, model, scene, st0 = bench.ours_setup("humanoid", dtype=jnp.float32)
    fns = variants(model, scene, args.dt)
    names = args.variants.split(",") if args.variants else list(fns)
    traced = set(args.trace.split(",")) if args.trace else set()
    result = {"environment": bench.environment(" ".join(sys.argv)), "rows": []}
    for batch in (int(b) for b in args.batches.split(",")):
        states = bench.ours_batch(model, st0, batch, seed=7)
        for name in names:
            t0 = time.perf_counter()
            try:
                compiled, t = bench.time_compiled(jax.jit(jax.vmap(fns[name])), (states,),
                                                  budget_s=args.budget)
            except Exception as e:  # noqa: BLE001 (record it, go on with the others)
                result["rows"].append({"variant": name, "batch": batch, "error": repr(e)})
                print(f"{name:>20s} @ {batch:6d}: FAILED {e!r}"[:2000], flush=True)
                continue
            row = {"variant": name, "batch": batch, "call_s": t["median_s"],
                   "ns_per_env": t["median_s"] / batch * 1e9, "compile_s": t["compile_s"],
                   "kernels": bench.hlo_kernel_counts(compiled), "cost": bench.cost_of(compiled)}
            if name in traced:
                row["trace"] = bench.kernel_profile(compiled, (states,))
                (out / f"hlo-{name}-{batch}.txt").write_text(compiled.as_text())
            result["rows"].append(row)
            print(f"{name:>20s} @ {batch:6d}: {t['median_s'] * 1e3:8.3f} ms "
                  f"({row['ns_per_env']:6.1f} ns/env), fusions {row['kernels'].get('fusion')}, "
                  f"custom calls {row['kernels'].get('custom_call')}, compile "
                  f"{t['compile_s']:.1f} s [{time.perf_counter() - t0:.0f} s]", flush=True)
            (out / "profile-step.json").write_text(json.dumps(result, indent=1))
    for row in result["rows"]:
        for line, tr in (row.get("trace") or {}).items():
            print(f"\n{row['variant']} @ {row['batch']} — {line}: "
                  f"{tr['total_ns_per_call'] / 1e3:.1f} µs, {tr['events_per_call']:.0f} events")
            for e in tr["top"][:12]:
                print(f"   {e['ns_per_call'] / 1e3:8.1f} µs x{e['count_per_call']:.0f}  "
                      f"{e['name'][:90]}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
