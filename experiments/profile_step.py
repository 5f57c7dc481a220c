"""Where does our physics step's time go? Each stage timed alone, the device's measured
ceilings, and unrolled small-matrix variants of the mass-matrix solve to compare against.

    python experiments/profile_step.py --out DIR [--batch B] [--threads N] [--budget S]

Our step's parts (forward kinematics, mass matrix, its Cholesky factor (``jnp.linalg`` and
an unrolled column loop), solve, bias forces, contact, actuation, accelerations, the whole
step) on the built-in humanoid, float32, each as ``jit(vmap(part))`` over ``B`` perturbed
states (default 16384 on a GPU, 256 on a CPU): time per call, XLA's flop and byte
estimates, launch counts (fusions, library calls); the whole step under float32 matmul
precisions; a rollout per step; the accuracy of float32 ``qacc`` for the precisions and the
unrolled Cholesky; the device's bandwidth and matmul ceilings. Writes
``DIR/profile-step.json`` (the exact command, versions, machine) and prints a table.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np


from jaxsim.bench.timing import (compile_aot, cost_of, hlo_kernel_counts, platform_kind,
                                 time_calls)
from jaxsim.bench.workloads import (DEFAULT_SIGMA, ours_batch, ours_rollout_fn, ours_setup,
                                    ours_source)

DEFAULT_DT = 1.0e-3  # s


def cholesky_unrolled(M):
    """Cholesky factor of a small SPD matrix by an unrolled column loop (n static): plain
    element-wise ops that XLA fuses, instead of a cuSOLVER call (profiling variant)."""
    import jax.numpy as jnp

    n = M.shape[-1]
    L = jnp.zeros_like(M)
    for j in range(n):
        s = M[..., j:, j] - jnp.einsum("...ik,...k->...i", L[..., j:, :j], L[..., j, :j])
        d = jnp.sqrt(s[..., 0])
        L = L.at[..., j, j].set(d)
        L = L.at[..., j + 1:, j].set(s[..., 1:] / d[..., None])
    return L


def solve_unrolled(L, b):
    """Solve ``L Lᵀ x = b`` by unrolled forward/back substitution (profiling variant)."""
    import jax.numpy as jnp

    n = L.shape[-1]
    y = jnp.zeros_like(b)
    for i in range(n):
        y = y.at[..., i].set((b[..., i] - jnp.sum(L[..., i, :i] * y[..., :i], -1))
                             / L[..., i, i])
    x = jnp.zeros_like(b)
    for i in reversed(range(n)):
        x = x.at[..., i].set((y[..., i] - jnp.sum(L[..., i + 1:, i] * x[..., i + 1:], -1))
                             / L[..., i, i])
    return x


def profile_components(model, scene, st0, dt):
    """The parts of our step as separate functions of one state (for timing by parts)."""
    import jax
    import jax.numpy as jnp

    from jaxsim import actuator, contact, dynamics, integrate, kinematics

    nu = model.topo.nu

    def fk(st):
        return kinematics.forward_kinematics(model, st.qpos)

    def fk_m(st):
        return dynamics.mass_matrix(model, fk(st))

    def fk_m_chol(st):
        M = fk_m(st)
        L = jnp.linalg.cholesky(M)
        return jax.scipy.linalg.cho_solve((L, True), st.qvel)

    def fk_m_chol_unrolled(st):
        M = fk_m(st)
        return solve_unrolled(cholesky_unrolled(M), st.qvel)

    def fk_m_solve(st):
        return jnp.linalg.solve(fk_m(st), st.qvel)

    def fk_bias(st):
        return dynamics.bias_forces(model, fk(st), st.qvel)

    def fk_contact(st):
        kin = fk(st)
        return contact.contact_step(model, scene.points, scene.contact, scene.terrain, kin,
                                    st.qvel, st.contact)[0]

    def actuation(st):
        return (actuator.joint_forces(model, scene.actuator, st.qpos, st.qvel,
                                      jnp.zeros(nu, st.qvel.dtype), st.time)
                + dynamics.passive_forces(model, st.qpos, st.qvel))

    def accelerations(st):
        return integrate.accelerations(model, scene, st, jnp.zeros(nu, st.qvel.dtype))[0]

    def full_step(st):
        return integrate.step(model, scene, st, jnp.zeros(nu, st.qvel.dtype), dt)[0]

    return {"fk": fk, "fk+M": fk_m, "fk+M+cholesky solve (jnp.linalg)": fk_m_chol,
            "fk+M+cholesky solve (unrolled)": fk_m_chol_unrolled,
            "fk+M+LU solve (jnp.linalg.solve)": fk_m_solve, "fk+bias (RNEA)": fk_bias,
            "fk+contact": fk_contact, "actuators+passive": actuation,
            "accelerations (whole right-hand side + solve)": accelerations,
            "step": full_step}


def fd_unrolled(model, kin, qvel, qfrc):
    """Forward dynamics with :func:`cholesky_unrolled` (the profile's proposed variant)."""
    import jax.numpy as jnp

    from jaxsim import dynamics

    rhs = qfrc - dynamics.inverse_dynamics(model, kin, qvel, jnp.zeros_like(qvel))
    return solve_unrolled(cholesky_unrolled(dynamics.mass_matrix(model, kin)), rhs)


def device_ceilings(n_bytes: int = 1 << 30, n_mat: int = 8192) -> dict:
    """Measured ceilings of this device: memory bandwidth of an element-wise pass over
    ``n_bytes`` of float32 (bytes read + written per second) and float32 matmul rate
    (``highest`` precision, and the default one)."""
    import jax
    import jax.numpy as jnp

    out = {}
    n = n_bytes // 4
    x = jax.random.uniform(jax.random.PRNGKey(0), (n,), jnp.float32)
    f = jax.jit(lambda a: a * 1.0001 + 1e-4)
    t = time_calls(f, (x,), budget_s=0.5)
    out["bandwidth_GBps"] = 2 * n * 4 / t["median_s"] / 1e9
    del x
    a = jax.random.normal(jax.random.PRNGKey(1), (n_mat, n_mat), jnp.float32)
    for prec in ("highest", "default"):
        with jax.default_matmul_precision(prec):
            g = jax.jit(lambda u: u @ u)
            t = time_calls(g, (a,), budget_s=0.5)
        out[f"matmul_f32_{prec}_TFLOPs"] = 2 * n_mat ** 3 / t["median_s"] / 1e12
    return out


def table_profile(batch=None, *, dt=DEFAULT_DT, budget_s: float = 1.0, threads: int = 1,
                  sigma=DEFAULT_SIGMA, precisions=("default", "highest"),
                  rollout_steps: int = 100, source: str = "humanoid") -> dict:
    """Our step by parts at one batch size: time per call of each part (jit(vmap)), XLA's
    flop and byte estimates, launch counts (fusions, library calls); the full step under
    float32 matmul precisions; a rollout per step for comparison; and the accuracy of
    float32 ``qacc`` against float64 (host) for the precisions and the unrolled Cholesky."""
    import jax
    import jax.numpy as jnp

    from jaxsim import dynamics, integrate, kinematics

    plat = platform_kind()
    batch = batch or (16384 if plat == "gpu" else 256)
    src, points = ours_source(source)
    loaded, model, scene, st0 = ours_setup(src, dtype=jnp.float32, points=points)
    states = ours_batch(model, st0, batch, sigma, seed=5)
    comps = profile_components(model, scene, st0, dt)
    rows = []
    jobs, names = [], []
    for name, fn in comps.items():
        jobs.append((jax.jit(jax.vmap(fn)), (states,)))
        names.append((name, "default"))
    for prec in precisions:
        if prec == "default":
            continue
        with jax.default_matmul_precision(prec):
            jobs.append((jax.jit(jax.vmap(comps["step"])), (states,)))
        names.append(("step", prec))
    n = rollout_steps
    jobs.append((ours_rollout_fn(n, dt), (model, scene, states)))
    names.append((f"rollout of {n} steps (per step)", "default"))
    compiled = compile_aot(jobs, threads)
    for (name, prec), (c, cs), (_, args) in zip(names, compiled, jobs):
        t = time_calls(c, args, budget_s=budget_s)
        per = t["median_s"] / (n if name.startswith("rollout") else 1)
        row = {"part": name, "precision": prec, "batch": batch, "call_s": t["median_s"],
               "per_step_s": per, "per_env_step_ns": per / batch * 1e9, "compile_s": cs,
               "cost": cost_of(c), "kernels": hlo_kernel_counts(c)}
        rows.append(row)
        print(f"profile {name} [{prec}]: {per * 1e3:.3g} ms per call "
              f"({row['per_env_step_ns']:.3g} ns/env), kernels {row['kernels'].get('fusion')}",
              flush=True)
    try:  # before the accuracy check: cheap, and wanted even if a time limit cuts the rest
        ceil = device_ceilings() if plat == "gpu" else device_ceilings(1 << 26, 1024)
    except Exception as e:  # noqa: BLE001
        ceil = {"error": str(e)}
    # accuracy of the float32 accelerations: default vs 'highest' matmul precision, and the
    # unrolled Cholesky against jnp.linalg's (both float32, same device)
    acc = {}
    nb = min(batch, 256)
    sub = jax.tree_util.tree_map(lambda x: x[:nb], states)

    def qacc_default(st):
        return integrate.accelerations(model, scene, st, jnp.zeros(model.topo.nu))[0]

    base = np.asarray(jax.jit(jax.vmap(qacc_default))(sub))
    with jax.default_matmul_precision("highest"):
        hi = np.asarray(jax.jit(jax.vmap(qacc_default))(sub))

    def qacc_unrolled(st):
        kin = kinematics.forward_kinematics(model, st.qpos)
        qfrc = dynamics.passive_forces(model, st.qpos, st.qvel)
        return (fd_unrolled(model, kin, st.qvel, qfrc),
                dynamics.forward_dynamics(model, kin, st.qvel, qfrc))

    a, b = (np.asarray(x) for x in jax.jit(jax.vmap(qacc_unrolled))(sub))
    rel = lambda x, y: float(np.linalg.norm(x - y) / max(np.linalg.norm(y), 1e-30))
    acc["qacc default vs highest precision (relative)"] = rel(base, hi)
    acc["contact-free FD: unrolled vs jnp.linalg Cholesky (relative)"] = rel(a, b)
    return {"table": "profile", "ceilings": ceil,
            "config": {"model": source, "points": scene.points.num,
                                           "batch": batch,
                                           "dt": dt, "dtype": "float32"},
            "rows": rows, "accuracy": acc, "compile_threads": threads}


def markdown_profile(p: dict) -> str:
    """The profile's rows as a markdown table."""
    lines = [("| part | precision | per call (ms) | ns per env | GFLOP per call | GB accessed "
              "per call | fusions | library calls |"), "|---|---|---|---|---|---|---|---|"]
    for r in p.get("rows", []):
        c, k = r.get("cost", {}), r.get("kernels", {})
        fl, by = c.get("flops"), c.get("bytes_accessed")
        flops = f"{fl / 1e9:.3g}" if fl is not None else "-"
        nbytes = f"{by / 1e9:.3g}" if by is not None else "-"
        calls = k.get("custom_call", "-")
        targets = ", ".join(k.get("custom_call_targets", []))
        lines.append(f"| {r['part']} | {r['precision']} | {r['per_step_s'] * 1e3:.3g} | "
                     f"{r['per_env_step_ns']:.3g} | {flops} | {nbytes} | "
                     f"{k.get('fusion', '-')} | {calls}{f' ({targets})' if targets else ''} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", required=True)
    ap.add_argument("--batch", type=int)
    ap.add_argument("--threads", type=int, default=1, help="threads compiling at once")
    ap.add_argument("--budget", type=float, default=1.0, help="seconds of calls per part")
    ap.add_argument("--rollout-steps", type=int, default=100)
    args = ap.parse_args(argv)
    if (args.batch is not None and args.batch < 1) or args.threads < 1 or \
            not args.budget > 0 or args.rollout_steps < 1:
        ap.error("--batch, --threads and --rollout-steps must be >= 1, --budget > 0")
    out = Path(args.out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        ap.error(f"--out {out}: {e.strerror}")

    from jaxsim import xla_flags

    xla_flags.apply()
    from jaxsim.bench import environment

    result = table_profile(args.batch, budget_s=args.budget, threads=args.threads,
                           rollout_steps=args.rollout_steps)
    result["env"] = environment("python experiments/profile_step.py " + " ".join(
        sys.argv[1:] if argv is None else argv))
    (out / "profile-step.json").write_text(json.dumps(result, indent=1, default=str))
    print(markdown_profile(result))
    print("accuracy: " + json.dumps(result["accuracy"]))
    print("ceilings: " + json.dumps(result["ceilings"]))
    return 0


if __name__ == "__main__":
    sys.exit(main())
