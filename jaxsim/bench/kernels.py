"""The dynamics kernels table: our forward kinematics, mass matrix, bias forces, forward
dynamics and RNEA against Pinocchio and MuJoCo C, per call."""

from __future__ import annotations

import statistics
import time

import numpy as np

from jaxsim.bench.timing import platform_kind, time_calls

KERNELS = ("fk", "M", "bias", "M+bias", "FD", "RNEA")


def ours_kernel_fns(model):
    """Our per-state kernels, each from ``(qpos, qvel, u)`` (``u``: torque for FD,
    acceleration for RNEA), each including forward kinematics."""
    from jaxsim import dynamics, kinematics

    fk = kinematics.forward_kinematics

    def k_fk(q, v, u):
        return fk(model, q).body_pos

    def k_m(q, v, u):
        return dynamics.mass_matrix(model, fk(model, q))

    def k_bias(q, v, u):
        return dynamics.bias_forces(model, fk(model, q), v)

    def k_mbias(q, v, u):
        kin = fk(model, q)
        return dynamics.mass_matrix(model, kin), dynamics.bias_forces(model, kin, v)

    def k_fd(q, v, u):
        return dynamics.forward_dynamics(model, fk(model, q), v, u)

    def k_rnea(q, v, u):
        return dynamics.inverse_dynamics(model, fk(model, q), v, u)

    return {"fk": k_fk, "M": k_m, "bias": k_bias, "M+bias": k_mbias, "FD": k_fd, "RNEA": k_rnea}


def _random_inputs(mjm, n, seed):
    from jaxsim.check import random_states

    qpos, qvel = random_states(mjm, n, seed)
    u = np.random.default_rng(seed + 1).normal(size=(n, mjm.nv))
    return qpos, qvel, u


def ours_kernels(loaded, batches, dtypes=("float32",), budget_s: float = 1.0,
                 kernels=KERNELS) -> list:
    """Per-evaluation time of our kernels, ``jit(vmap(kernel))`` at each batch (batch 1: one
    jitted call per evaluation, dispatch included) and, at batch 1, also 1000 sequential
    evaluations in one ``lax.map`` (no dispatch)."""
    import jax
    import jax.numpy as jnp

    from jaxsim.model import from_mjmodel

    rows = []
    for dname in dtypes:
        dtype = jnp.float64 if dname == "float64" else jnp.float32
        model = from_mjmodel(loaded.mjmodel).astype(dtype)
        fns = ours_kernel_fns(model)
        for b in batches:
            q, v, u = (jnp.asarray(x, dtype) for x in _random_inputs(loaded.mjmodel, b, b))
            for name in kernels:
                f = jax.jit(jax.vmap(fns[name]))
                t = time_calls(f, (q, v, u), budget_s=budget_s)
                rows.append({"sim": "ours", "kernel": name, "batch": b, "dtype": dname,
                             "mode": "vmap", "per_eval_s": t["median_s"] / b,
                             "call_s": t["median_s"], "compile_s": t["compile_s"],
                             "repeats": t["repeats"]})
                if b == 1:
                    n = 1000
                    qs, vs, us = (jnp.asarray(x, dtype)
                                  for x in _random_inputs(loaded.mjmodel, n, 7))
                    g = jax.jit(lambda a, c, d, fn=fns[name]: jax.lax.map(
                        lambda x: fn(*x), (a, c, d)))
                    t = time_calls(g, (qs, vs, us), budget_s=budget_s)
                    rows.append({"sim": "ours", "kernel": name, "batch": 1, "dtype": dname,
                                 "mode": "sequential (lax.map of 1000)",
                                 "per_eval_s": t["median_s"] / n, "call_s": t["median_s"],
                                 "compile_s": t["compile_s"], "repeats": t["repeats"]})
                print(f"ours {dname} {name} batch {b}: {rows[-1]['per_eval_s'] * 1e6:.3g} us",
                      flush=True)
    return rows


def _loop_time(fn, n, repeats=5):
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for i in range(n):
            fn(i)
        times.append((time.perf_counter() - t0) / n)
    return statistics.median(times)


def pinocchio_kernels(loaded, n: int = 2000) -> list:
    """Pinocchio (C++, float64, one thread, called from Python) per evaluation: ``crba``,
    ``nonLinearEffects``, both, ``aba``, ``rnea``, ``forwardKinematics``; median over 5 loops
    of ``n`` different states (Python call overhead included)."""
    try:
        import pinocchio as pin
    except ImportError:
        return []
    from jaxsim import baselines

    mjm = loaded.mjmodel
    pm = baselines.pinocchio_model_from_mjmodel(mjm)
    pd = pm.createData()
    layout = baselines.pinocchio_layout(mjm, pm)
    qpos, qvel, u = _random_inputs(mjm, n, 3)
    Q, V = zip(*(mujoco_state for mujoco_state in
                 (baselines.mujoco_to_pinocchio_state(layout, qpos[i], qvel[i])
                  for i in range(n))))
    U = [np.ascontiguousarray(x) for x in u]
    fns = {
        "fk": lambda i: pin.forwardKinematics(pm, pd, Q[i]),
        "M": lambda i: pin.crba(pm, pd, Q[i]),
        "bias": lambda i: pin.nonLinearEffects(pm, pd, Q[i], V[i]),
        "M+bias": lambda i: (pin.crba(pm, pd, Q[i]), pin.nonLinearEffects(pm, pd, Q[i], V[i])),
        "FD": lambda i: pin.aba(pm, pd, Q[i], V[i], U[i]),
        "RNEA": lambda i: pin.rnea(pm, pd, Q[i], V[i], U[i]),
    }
    rows = []
    for name, fn in fns.items():
        t = _loop_time(fn, n)
        rows.append({"sim": "pinocchio", "kernel": name, "batch": 1, "dtype": "float64",
                     "mode": "loop", "per_eval_s": t,
                     "function": {"fk": "forwardKinematics", "M": "crba",
                                  "bias": "nonLinearEffects",
                                  "M+bias": "crba + nonLinearEffects", "FD": "aba",
                                  "RNEA": "rnea"}[name]})
        print(f"pinocchio {name}: {t * 1e6:.3g} us", flush=True)
    return rows


def mujoco_kernels(loaded, n: int = 2000) -> list:
    """MuJoCo C (float64, one thread, from Python) per evaluation: M = ``mj_kinematics`` +
    ``mj_comPos`` + ``mj_crb`` (sparse M; + ``mj_fullM`` in "M dense"), bias = kinematics +
    comPos + ``mj_comVel`` + ``mj_rne``, FD = ``mj_forward`` and RNEA = ``mj_inverse`` with
    contacts and constraints disabled."""
    import copy

    import mujoco

    m = copy.deepcopy(loaded.mjmodel)
    m.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONSTRAINT) | int(
        mujoco.mjtDisableBit.mjDSBL_CONTACT)
    d = mujoco.MjData(m)
    qpos, qvel, u = _random_inputs(m, n, 3)
    dense = np.zeros((m.nv, m.nv))
    res = np.zeros(m.nv)

    def set_state(i):
        d.qpos[:] = qpos[i]
        d.qvel[:] = qvel[i]

    def k_fk(i):
        set_state(i)
        mujoco.mj_kinematics(m, d)

    def k_m(i):
        set_state(i)
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        mujoco.mj_crb(m, d)

    def k_mdense(i):
        k_m(i)
        mujoco.mj_fullM(m, d, dense)

    def k_bias(i):
        set_state(i)
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        mujoco.mj_comVel(m, d)
        mujoco.mj_rne(m, d, 0, res)

    def k_mbias(i):
        set_state(i)
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        mujoco.mj_crb(m, d)
        mujoco.mj_comVel(m, d)
        mujoco.mj_rne(m, d, 0, res)

    def k_fd(i):
        set_state(i)
        d.qfrc_applied[:] = u[i]
        mujoco.mj_forward(m, d)

    def k_rnea(i):
        set_state(i)
        d.qacc[:] = u[i]
        mujoco.mj_inverse(m, d)

    fns = {"fk": k_fk, "M": k_m, "M dense": k_mdense, "bias": k_bias, "M+bias": k_mbias,
           "FD": k_fd, "RNEA": k_rnea}
    try:
        k_mdense(0)
    except TypeError:  # other signature
        fns.pop("M dense")
    rows = []
    for name, fn in fns.items():
        t = _loop_time(fn, n)
        rows.append({"sim": "mujoco", "kernel": name, "batch": 1, "dtype": "float64",
                     "mode": "loop", "per_eval_s": t})
        print(f"mujoco {name}: {t * 1e6:.3g} us", flush=True)
    return rows


def table_kernels(batches=None, *, source: str = "humanoid", dtypes=None,
                  budget_s: float = 1.0) -> dict:
    """Dynamics kernels per evaluation: ours (vmapped; float32, and float64 on CPU) and, on
    CPU, Pinocchio and MuJoCo C."""
    import jax

    from jaxsim.load import load_mjmodel

    plat = platform_kind()
    if dtypes is None:
        dtypes = ("float32", "float64") if plat == "cpu" else ("float32",)
    if "float64" in dtypes:
        jax.config.update("jax_enable_x64", True)
    batches = tuple(batches or ((1, 1024, 65536) if plat == "gpu" else (1, 1024)))
    loaded = load_mjmodel(source)
    rows = ours_kernels(loaded, batches, dtypes, budget_s)
    if plat == "cpu":
        rows += pinocchio_kernels(loaded)
        rows += mujoco_kernels(loaded)
    return {"table": "kernels", "config": {"model": loaded.source, "nv": int(loaded.mjmodel.nv),
                                           "nbody": int(loaded.mjmodel.nbody)},
            "rows": rows}
