"""Benchmarks: jaxsim against MJX, MuJoCo C and Pinocchio (``jaxsim bench``; BENCHMARKS.md).

Every ``table_*`` function measures one table in the current process and returns a JSON-able
dict ``{"table", "env", "config", "rows"}``; :func:`run_tables` runs several, each in its own
process (``python -m jaxsim bench --table NAME``), and writes one JSON file per table.

Measurement rules (all tables):

* Device work is timed after a warm-up call with ``jax.block_until_ready``; the figure is the
  median over repeats (at least ``min_repeats``, more while they fit ``budget_s``). Compile
  time is ``first call - steady call`` for ``jax.jit`` functions (``compile_table``), or the
  ``lower().compile()`` time for ahead-of-time compiled ones (throughput and profile tables,
  which may compile several sizes at once in threads: those compile times are then
  contended and only indicative).
* Inputs differ per environment: every batch is a set of perturbed initial states
  (``sigma`` noise on every position and velocity coordinate), never one state repeated.
* Ours: float32 unless stated, soft contact (``mode="hard"``, K, D per point), semi-implicit
  Euler, zero motor command, the scene of :func:`jaxsim.sim.build_scene` (joint-limit
  springs, motor friction) with only the 8 sole points of the built-in humanoid
  (``contact_*`` sites). MJX: the model file's own solver settings and timestep; "no
  constraints" sets ``mjDSBL_CONSTRAINT`` (no contacts, no joint limits: the smooth-dynamics
  bound).
* Throughput = ``batch * steps / wall time`` (steps/s) and ``steps/s * dt`` (simulated
  seconds per wall second, summed over environments).
"""

from __future__ import annotations

import datetime
import json
import os
import platform
import statistics
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

TABLES = ("throughput-ours", "throughput-mjx", "kernels", "compile-grad-ours",
          "compile-grad-mjx", "profile", "walking")

GPU_BATCHES = (1, 1024, 4096, 16384, 65536)
CPU_BATCHES = (1, 1024)

DEFAULT_K = 1.0e5  # N/m per point
DEFAULT_D = 500.0  # N s/m per point
DEFAULT_DT = 1.0e-3  # s
THROUGHPUT_CONFIGS = (("implicit", 5.0e-3), ("euler", 1.0e-3))  # (integrator, dt s) of ours
DEFAULT_SIGMA = 0.01  # initial-state noise (m, rad, m/s, rad/s)


# ------------------------------------------------------------------------------------------
# environment and timing
# ------------------------------------------------------------------------------------------

def _version(dist: str):
    try:
        from importlib.metadata import version

        return version(dist)
    except Exception:  # noqa: BLE001
        return None


def _nvidia_smi() -> dict | None:
    try:
        out = subprocess.run(
            ["nvidia-smi", ("--query-gpu=name,driver_version,memory.total,clocks.max.sm,"
                            "power.limit"), "--format=csv,noheader"], capture_output=True,
            text=True, timeout=20, check=False)
    except (OSError, subprocess.TimeoutExpired):
        return None
    if out.returncode != 0:
        return None
    line = out.stdout.strip().splitlines()[0] if out.stdout.strip() else ""
    keys = ("name", "driver", "memory_total", "max_sm_clock", "power_limit")
    return dict(zip(keys, [s.strip() for s in line.split(",")]))


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def environment(command: str | None = None) -> dict:
    """Hardware and software of this process: device, driver, versions, CPU, load, date."""
    import jax

    dev = jax.devices()[0]
    env = {
        "date": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
        "command": command if command is not None else " ".join(sys.argv),
        "platform": dev.platform,
        "device": getattr(dev, "device_kind", str(dev)),
        "device_count": jax.device_count(),
        "jax": jax.__version__,
        "jaxlib": _version("jaxlib"),
        "mujoco": _version("mujoco"),
        "mujoco_mjx": _version("mujoco-mjx"),
        "pinocchio": _version("pin"),
        "numpy": np.__version__,
        "python": platform.python_version(),
        "cpu": _cpu_model(),
        "cpu_count": os.cpu_count(),
        "loadavg": list(os.getloadavg()) if hasattr(os, "getloadavg") else None,
        "x64": bool(jax.config.jax_enable_x64),
        "matmul_precision": str(jax.config.jax_default_matmul_precision),
        "xla_flags": os.environ.get("XLA_FLAGS", ""),
    }
    if dev.platform == "gpu":
        env["nvidia_smi"] = _nvidia_smi()
    return env


def _block(x):
    import jax

    return jax.block_until_ready(x)


def time_calls(fn, args, *, min_repeats: int = 3, max_repeats: int = 50,
               budget_s: float = 2.0) -> dict:
    """Time ``fn(*args)``: a first call (compiles a ``jax.jit`` function), a warm-up call, then
    repeats while they fit ``budget_s`` (between ``min_repeats`` and ``max_repeats``).

    Returns ``first_s``, ``median_s``, ``min_s``, ``repeats``, ``times_s`` and
    ``compile_s = first_s - median_s``."""
    t0 = time.perf_counter()
    _block(fn(*args))
    first = time.perf_counter() - t0
    t0 = time.perf_counter()
    _block(fn(*args))
    warm = time.perf_counter() - t0
    n = int(min(max_repeats, max(min_repeats, budget_s / max(warm, 1e-9))))
    times = []
    for _ in range(n):
        t0 = time.perf_counter()
        _block(fn(*args))
        times.append(time.perf_counter() - t0)
    med = statistics.median(times)
    return {"first_s": first, "median_s": med, "min_s": min(times), "repeats": n,
            "times_s": times, "compile_s": first - med}


def compile_aot(jobs: list, threads: int = 1) -> list:
    """Ahead-of-time compile ``jobs`` = [(jitted_fn, args)]: lower each in this thread, then
    compile in ``threads`` threads (XLA compiles outside the GIL). Returns
    ``[(compiled, compile_s)]``; compile times overlap (and so are inflated) when threads > 1."""
    lowered = []
    for fn, args in jobs:
        t0 = time.perf_counter()
        low = fn.lower(*args)
        lowered.append((low, time.perf_counter() - t0))

    def one(item):
        low, lower_s = item
        t0 = time.perf_counter()
        c = low.compile()
        return c, lower_s + time.perf_counter() - t0

    if threads > 1 and len(lowered) > 1:
        with ThreadPoolExecutor(max_workers=threads) as ex:
            return list(ex.map(one, lowered))
    return [one(item) for item in lowered]


def time_compiled(fn, args, *, budget_s: float = 2.0, min_repeats: int = 3) -> tuple:
    """Compile ``fn`` (a ``jax.jit`` function) ahead of time for ``args`` and time it.

    Returns ``(compiled, timing)`` with timing as :func:`time_calls` plus ``lower_compile_s``;
    ``compile_s`` is ``lower + compile + first execution - steady call``, i.e. the first
    call minus a steady call of the jitted function, measured with one compilation."""
    t0 = time.perf_counter()
    c = fn.lower(*args).compile()
    lc = time.perf_counter() - t0
    t = time_calls(c, args, budget_s=budget_s, min_repeats=min_repeats)
    t["lower_compile_s"] = lc
    t["compile_s"] = lc + t["first_s"] - t["median_s"]
    return c, t


def cost_of(compiled) -> dict:
    """XLA's flop / byte estimate and the memory plan of a compiled executable."""
    out = {}
    try:
        ca = compiled.cost_analysis()
        if isinstance(ca, (list, tuple)):
            ca = ca[0] if ca else {}
        out["flops"] = float(ca.get("flops", float("nan")))
        out["bytes_accessed"] = float(ca.get("bytes accessed", float("nan")))
    except Exception:  # noqa: BLE001
        pass
    try:
        ma = compiled.memory_analysis()
        out["temp_bytes"] = int(ma.temp_size_in_bytes)
        out["argument_bytes"] = int(ma.argument_size_in_bytes)
        out["output_bytes"] = int(ma.output_size_in_bytes)
    except Exception:  # noqa: BLE001
        pass
    return out


def hlo_kernel_counts(compiled) -> dict:
    """Rough launch count of a compiled executable: ``fusion`` and ``custom-call``
    instructions (cuBLAS/cuSOLVER calls on GPU) and while loops in its optimised HLO, and the
    custom-call targets."""
    try:
        text = compiled.as_text()
    except Exception:  # noqa: BLE001
        return {}
    import re

    lines = [ln for ln in text.splitlines() if " = " in ln]
    targets = sorted(set(re.findall(r'custom_call_target="([^"]+)"', text)))
    return {"fusion": sum(" fusion(" in ln for ln in lines),
            "custom_call": sum(" custom-call(" in ln for ln in lines),
            "while": sum(" while(" in ln for ln in lines),
            "custom_call_targets": targets}


def kernel_profile(fn, args, *, calls: int = 5, top: int = 30) -> dict:
    """Device-side time by kernel of ``fn(*args)`` (already compiled and warm), from a
    ``jax.profiler`` trace of ``calls`` calls: for each line of the device planes (GPU:
    CUDA streams and "XLA Ops"), the ``top`` event names by total time (ns per call) with
    their launch counts per call, and the line's total. Empty on platforms whose trace has
    no device plane (CPU)."""
    import glob
    import tempfile

    import jax

    d = tempfile.mkdtemp(prefix="jaxsim-trace-")
    _block(fn(*args))
    with jax.profiler.trace(d):
        for _ in range(calls):
            _block(fn(*args))
    files = glob.glob(f"{d}/**/*.xplane.pb", recursive=True)
    if not files:
        return {}
    pdata = jax.profiler.ProfileData.from_file(files[0])
    out = {}
    for plane in pdata.planes:
        if not plane.name.startswith("/device:"):
            continue
        for line in plane.lines:
            agg = {}
            for ev in line.events:
                t, n = agg.get(ev.name, (0.0, 0))
                agg[ev.name] = (t + ev.duration_ns, n + 1)
            if not agg:
                continue
            rows = sorted(agg.items(), key=lambda kv: -kv[1][0])
            total = sum(t for t, _ in agg.values())
            out[f"{plane.name} {line.name}"] = {
                "total_ns_per_call": total / calls,
                "events_per_call": sum(n for _, n in agg.values()) / calls,
                "top": [{"name": k[:160], "ns_per_call": t / calls, "count_per_call": n / calls}
                        for k, (t, n) in rows[:top]]}
    return out


def device_memory() -> dict | None:
    """``memory_stats()`` of the first device (None on CPU): bytes in use and peak."""
    import jax

    try:
        ms = jax.devices()[0].memory_stats()
    except Exception:  # noqa: BLE001
        return None
    if not ms:
        return None
    return {k: int(ms[k]) for k in ("bytes_in_use", "peak_bytes_in_use", "bytes_limit")
            if k in ms}


def _platform() -> str:
    import jax

    return jax.devices()[0].platform


# ------------------------------------------------------------------------------------------
# set-ups: ours and MJX
# ------------------------------------------------------------------------------------------

def mjx_humanoid_path() -> Path:
    """MJX's humanoid (``mujoco/mjx/test_data/humanoid/humanoid.xml``)."""
    from mujoco import mjx

    return Path(mjx.__file__).parent / "test_data" / "humanoid" / "humanoid.xml"


def ours_setup(source: str = "humanoid", *, dtype=None, stiffness: float = DEFAULT_K,
               damping: float = DEFAULT_D, points: str = "soles", mode: str = "hard"):
    """``(loaded, model, scene, state0)`` for a benchmark of ours.

    ``points``: ``"soles"`` keeps the ``contact_*`` sites (the built-in humanoid's 8 sole
    points), ``"all"`` every point of :func:`jaxsim.sim.build_scene` (for MJX's humanoid: its
    4 foot capsules' 8 cap spheres). ``state0``: the model's first keyframe (MJX's humanoid:
    ``squat``, feet on the floor), contacts fresh."""
    import jax
    import jax.numpy as jnp

    from jaxsim import contact, sim
    from jaxsim.load import load_mjmodel
    from jaxsim.model import from_mjmodel

    dtype = dtype or jnp.float32
    loaded = load_mjmodel(source)
    model = from_mjmodel(loaded.mjmodel, loaded.source).astype(dtype)
    scene = sim.build_scene(loaded, model, {"stiffness": stiffness, "damping": damping,
                                            "mode": mode})
    if points == "soles":
        idx = scene.points.indices("contact_")
        if len(idx) == 0:
            raise ValueError(f"{source}: no contact_* sole points")
        pts = scene.points.subset(idx)
        pts = jax.tree_util.tree_map(lambda x: jnp.asarray(x, dtype), pts)
        scene = scene.replace(points=pts)
    state = sim.start_state(loaded, model, scene)
    if scene.points is not None:
        state = state.replace(contact=contact.initial_contact_state(scene.points, dtype=dtype))
    return loaded, model, scene, state


def _ours_source(name: str):
    """(model source, points rule) of a throughput model name: ``"humanoid"`` (8 sole
    points), ``"mjx-humanoid"`` (its foot capsules' points), or a model path (its
    ``contact_*`` sites when it has any, else all its points)."""
    if name == "mjx-humanoid":
        return str(mjx_humanoid_path()), "all"
    if name == "humanoid":
        return name, "soles"
    import mujoco

    from jaxsim.load import load_mjmodel

    mjm = load_mjmodel(name).mjmodel
    sites = [mujoco.mj_id2name(mjm, mujoco.mjtObj.mjOBJ_SITE, i) or "" for i in range(mjm.nsite)]
    return name, "soles" if any(n.startswith("contact_") for n in sites) else "all"


def ours_batch(model, state, batch: int, sigma: float = DEFAULT_SIGMA, seed: int = 0):
    """``batch`` perturbed copies of ``state`` (leading axis), all different."""
    from jaxsim import sim

    return sim.perturbed_states(model, state, batch, sigma, seed)


def gradient_problem(name: str, batch: int):
    """The gradient benchmarks' set-up: ``(model, scene, states, stiffness)`` for the model
    ``name`` (built-in name, path or ``mjx-humanoid``) in float32 with its sole points,
    ``batch`` perturbed initial states and a contact stiffness (N/m) per environment,
    spread over ``DEFAULT_K`` … 1.1 ``DEFAULT_K`` (inputs differ per environment)."""
    import jax.numpy as jnp

    source, points = _ours_source(name)
    _, model, scene, st0 = ours_setup(source, dtype=jnp.float32, points=points)
    states = ours_batch(model, st0, batch, DEFAULT_SIGMA, seed=1)
    K = DEFAULT_K * (1.0 + 0.1 * jnp.linspace(0.0, 1.0, batch, dtype=jnp.float32))
    return model, scene, states, K


def final_heights(model, scene, states, stiffness, n_steps: int, *, dt: float,
                  integrator: str = "implicit", checkpoint: str = "none",
                  save_every: int | None = None):
    """Final base height (m, world z) of each environment (batch,) after ``n_steps`` physics
    steps of ``dt`` s from ``states`` (leading batch axis), each environment with its own
    contact stiffness ``stiffness`` (batch,; N/m): the loss of the gradient benchmarks.
    ``checkpoint``/``save_every`` are :func:`jaxsim.integrate.rollout`'s (default: one
    block of ``n_steps``)."""
    import jax

    from jaxsim.integrate import rollout

    def one(x, k):
        sc = scene.replace(contact=scene.contact.replace(stiffness=k))
        out = rollout(model, sc, x, n_steps, dt=dt, save_every=save_every or n_steps,
                      checkpoint=checkpoint, log=lambda m, s, y, info: y.qpos[2],
                      integrator=integrator)
        return out[0].qpos[2]

    return jax.vmap(one)(states, stiffness)


def ours_rollout_fn(n_steps: int, dt: float, integrator: str = "euler", controller=None,
                    controller_params=None, reference=None, sensors=None,
                    control_every: int = 1):
    """``jit(vmap(state -> final state after n_steps))`` of :func:`jaxsim.integrate.rollout`
    with model and scene as (unbatched) arguments."""
    import jax

    from jaxsim.integrate import rollout

    n_control = n_steps // control_every

    def one(model, scene, st):
        kw = {}
        if controller is not None:
            kw = dict(controller=controller, controller_params=controller_params,
                      reference=reference, sensors=sensors)
        out = rollout(model, scene, st, n_control, dt=dt, integrator=integrator,
                      control_every=control_every, save_every=n_control,
                      log=lambda m, s, x, info: x.qpos, **kw)
        return out[0], out[2].diverged

    return jax.jit(jax.vmap(one, in_axes=(None, None, 0)))


def mjx_setup(*, constraints: bool = True, source: Path | None = None, keyframe: int = 0):
    """``(mjmodel, mjx_model, qpos0, qvel0)`` of MJX's humanoid (file settings; with
    ``constraints=False`` the copy has ``mjDSBL_CONSTRAINT``)."""
    import mujoco
    from mujoco import mjx

    mjm = mujoco.MjModel.from_xml_path(str(source or mjx_humanoid_path()))
    if not constraints:
        mjm.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONSTRAINT)
    d = mujoco.MjData(mjm)
    if mjm.nkey > keyframe:
        mujoco.mj_resetDataKeyframe(mjm, d, keyframe)
    return mjm, mjx.put_model(mjm), d.qpos.copy(), d.qvel.copy()


def mjx_batch(mjm, m, qpos0, qvel0, batch: int, sigma: float = DEFAULT_SIGMA, seed: int = 0):
    """A batch of MJX ``Data`` at perturbed states (tangent-space noise as ours)."""
    import jax
    import jax.numpy as jnp
    import mujoco
    from mujoco import mjx

    rng = np.random.default_rng(seed)
    qpos = np.empty((batch, mjm.nq))
    for i in range(batch):  # mj_integratePos: quaternions rotated by the noise
        q = qpos0.copy()
        mujoco.mj_integratePos(mjm, q, sigma * rng.normal(size=mjm.nv), 1.0)
        qpos[i] = q
    qvel = qvel0 + sigma * rng.normal(size=(batch, mjm.nv))
    dtype = jnp.float64 if jax.config.jax_enable_x64 else jnp.float32

    def make(q, v):
        return mjx.make_data(m).replace(qpos=q, qvel=v)

    return jax.jit(jax.vmap(make))(jnp.asarray(qpos, dtype), jnp.asarray(qvel, dtype))


def mjx_rollout_fn(n_steps: int):
    """``jit(vmap(data -> data after n_steps mjx.step))`` with the model as an argument."""
    import jax
    from mujoco import mjx

    def one(m, d):
        def body(d, _):
            return mjx.step(m, d), None

        d, _ = jax.lax.scan(body, d, None, length=n_steps)
        return d.qpos, d.qvel

    return jax.jit(jax.vmap(one, in_axes=(None, 0)))


def default_steps(batch: int, platform_: str, sim_: str = "ours") -> int:
    """Physics steps per timed call: enough work per call, few seconds per call."""
    if platform_ == "cpu":
        if batch == 1:
            return 1000
        return 100 if sim_ == "ours" else 20
    if batch <= 1024:
        return 1000
    if batch <= 4096:
        return 500
    if batch <= 16384:
        return 200
    return 100


# ------------------------------------------------------------------------------------------
# throughput
# ------------------------------------------------------------------------------------------

def _throughput_row(compiled, args, batch, n_steps, dt, compile_s, budget_s, extra=None):
    t = time_calls(compiled, args, budget_s=budget_s)
    out = compiled(*args)
    sps = batch * n_steps / t["median_s"]
    row = {"batch": batch, "steps_per_call": n_steps, "dt": dt, "call_s": t["median_s"],
           "call_min_s": t["min_s"], "repeats": t["repeats"], "steps_per_s": sps,
           "sim_s_per_wall_s": sps * dt, "compile_s": compile_s, "cost": cost_of(compiled)}
    row.update(extra(out) if extra else {})
    return row


def table_throughput_ours(batches=None, steps=None, *, configs=THROUGHPUT_CONFIGS,
                          stiffness=DEFAULT_K, damping=DEFAULT_D,
                          models=("humanoid", "mjx-humanoid"), threads: int = 1,
                          budget_s: float = 2.0, sigma=DEFAULT_SIGMA) -> dict:
    """Batched step throughput of ours (float32): built-in humanoid with its 8 sole points,
    and MJX's humanoid with its 8 foot-capsule points, for each ``(integrator, dt)`` of
    ``configs`` (default: linearly implicit Euler at MJX's 5 ms, semi-implicit Euler at
    1 ms, below its stable bound)."""
    import jax.numpy as jnp

    from jaxsim import sim

    plat = _platform()
    batches = tuple(batches or (GPU_BATCHES if plat == "gpu" else CPU_BATCHES))
    rows, config = [], {}
    for name in models:
        source, points = _ours_source(name)
        _, model, scene, st0 = ours_setup(source, dtype=jnp.float32, stiffness=stiffness,
                                               damping=damping, points=points)
        for integrator, dt in configs:
            variant = f"{integrator} {dt * 1e3:g} ms"
            bound = sim.stable_timestep(model, scene, st0.qpos, integrator)
            config[f"{name} {variant}"] = {
                "points": scene.points.num, "point_names": list(scene.points.names),
                "stiffness": stiffness, "damping": damping, "dt": dt,
                "integrator": integrator,
                "stable_dt_bound": bound if np.isfinite(bound) else None,
                "mass_kg": float(np.sum(np.asarray(model.body_mass))),
                "nv": model.topo.nv, "dtype": "float32", "sigma": sigma,
                "contact_mode": scene.contact.mode}
            jobs, metas = [], []
            for b in batches:
                n = (steps or {}).get(b) or default_steps(b, plat, "ours")
                states = ours_batch(model, st0, b, sigma, seed=b)
                jobs.append((ours_rollout_fn(n, dt, integrator), (model, scene, states)))
                metas.append((b, n))
            compiled = compile_aot(jobs, threads)
            for (b, n), (c, cs), (_, args) in zip(metas, compiled, jobs):
                def extra(out):
                    st, div = out
                    return {"diverged_fraction": float(np.mean(np.asarray(div))),
                            "final_base_z_mean": float(np.mean(np.asarray(st.qpos[:, 2])))}

                row = _throughput_row(c, args, b, n, dt, cs, budget_s, extra)
                row.update({"sim": "ours", "model": name, "variant": variant,
                            "integrator": integrator})
                rows.append(row)
                print(f"ours {name} {variant} batch {b}: {row['steps_per_s']:.4g} steps/s "
                      f"({row['sim_s_per_wall_s']:.4g} sim-s/s), compile {cs:.1f} s",
                      flush=True)
                del c
    return {"table": "throughput-ours", "config": config, "rows": rows,
            "compile_threads": threads}


MJX_VARIANTS = ("default", "no-constraints")


def table_throughput_mjx(batches=None, steps=None, *, threads: int = 1, budget_s: float = 2.0,
                         sigma=DEFAULT_SIGMA, variants=MJX_VARIANTS,
                         source=None) -> dict:
    """Batched ``mjx.step`` throughput of MJX's humanoid: the file's solver settings, and with
    ``mjDSBL_CONSTRAINT`` (no contacts or limits)."""
    plat = _platform()
    batches = tuple(batches or (GPU_BATCHES if plat == "gpu" else CPU_BATCHES))
    rows, config = [], {}
    for variant in variants:
        mjm, m, q0, v0 = mjx_setup(constraints=variant == "default", source=source)
        dt = float(mjm.opt.timestep)
        config[variant] = {"dt": dt, "solver": int(mjm.opt.solver),
                           "iterations": int(mjm.opt.iterations),
                           "ls_iterations": int(mjm.opt.ls_iterations),
                           "integrator": int(mjm.opt.integrator), "cone": int(mjm.opt.cone),
                           "disableflags": int(mjm.opt.disableflags), "npair": int(mjm.npair),
                           "nv": int(mjm.nv), "keyframe": 0, "sigma": sigma,
                           "mass_kg": float(mjm.body_mass.sum())}
        jobs, metas = [], []
        for b in batches:
            n = (steps or {}).get(b) or default_steps(b, plat, "mjx")
            d = mjx_batch(mjm, m, q0, v0, b, sigma, seed=b)
            jobs.append((mjx_rollout_fn(n), (m, d)))
            metas.append((b, n))
        compiled = compile_aot(jobs, threads)
        for (b, n), (c, cs), (_, args) in zip(metas, compiled, jobs):
            def extra(out):
                q, v = out
                q = np.asarray(q)
                return {"diverged_fraction": float(np.mean(~np.isfinite(q).all(axis=1))),
                        "final_base_z_mean": float(np.nanmean(q[:, 2]))}

            row = _throughput_row(c, args, b, n, dt, cs, budget_s, extra)
            row.update({"sim": "mjx", "model": "mjx-humanoid", "variant": variant})
            rows.append(row)
            print(f"mjx {variant} batch {b}: {row['steps_per_s']:.4g} steps/s "
                  f"({row['sim_s_per_wall_s']:.4g} sim-s/s), compile {cs:.1f} s", flush=True)
            del c
    return {"table": "throughput-mjx", "config": config, "rows": rows,
            "compile_threads": threads}


# ------------------------------------------------------------------------------------------
# dynamics kernels
# ------------------------------------------------------------------------------------------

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
    from jaxsim import mjx_bridge

    mjm = loaded.mjmodel
    pm = mjx_bridge.pinocchio_model_from_mjmodel(mjm)
    pd = pm.createData()
    layout = mjx_bridge.pinocchio_layout(mjm, pm)
    qpos, qvel, u = _random_inputs(mjm, n, 3)
    Q, V = zip(*(mujoco_state for mujoco_state in
                 (mjx_bridge.mujoco_to_pinocchio_state(layout, qpos[i], qvel[i])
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

    plat = _platform()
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


# ------------------------------------------------------------------------------------------
# compile times and gradients
# ------------------------------------------------------------------------------------------

def _record_compiled(rows: list, sim_name: str, name: str, fn, args, batch: int,
                     budget_s: float, **extra):
    """Compile ``fn`` for ``args``, time it (:func:`time_compiled`), append a row of the
    compile/gradient tables to ``rows`` and return ``(row, compiled)``."""
    c, t = time_compiled(fn, args, budget_s=budget_s)
    row = {"what": name, "batch": batch, "first_s": t["first_s"], "call_s": t["median_s"],
           "compile_s": t["compile_s"], "lower_compile_s": t["lower_compile_s"],
           "repeats": t["repeats"], "device_memory_after": device_memory(), "cost": cost_of(c)}
    row.update(extra)
    rows.append(row)
    print(f"{sim_name} {name}: call {t['median_s'] * 1e3:.3g} ms, compile "
          f"{t['compile_s']:.2f} s", flush=True)
    return row, c


GRADIENT_CHECKPOINTS = (("step", 1), ("block", 10), ("none", 1))


def _gradient_label(checkpoint: str, every: int) -> str:
    return {"step": "checkpoint each step", "none": "no checkpoint"}.get(
        checkpoint, f"checkpoint every {every} steps")


def table_compile_grad_ours(batch=None, n_steps: int = 100, *,
                            integrator: str = THROUGHPUT_CONFIGS[0][0],
                            dt: float = THROUGHPUT_CONFIGS[0][1], stiffness=DEFAULT_K,
                            damping=DEFAULT_D, sigma=DEFAULT_SIGMA,
                            checkpoints=GRADIENT_CHECKPOINTS, mode: str = "hard",
                            budget_s: float = 2.0, source: str = "humanoid",
                            gradients=("K", "state"), forward_mode: bool = True) -> dict:
    """Compile times (first call - steady call) of one step, a rollout of ``n_steps`` and its
    reverse-mode gradient; gradient cost = gradient call / forward rollout call; memory.

    The loss is the mean final base height; gradients w.r.t. each environment's contact
    stiffness K (a batched leaf) for each ``(checkpoint, save_every)`` of ``checkpoints``
    (``integrate.rollout``'s modes: each step rematerialised, blocks of ``save_every``
    steps rematerialised, or the full tape), and w.r.t. the initial state (qpos, qvel)
    with the first of them. With ``forward_mode`` also the same K-gradient by one
    forward-mode pass (``jax.jvp``; exact here because each environment's loss term
    depends on its own K alone), with its differences to the reverse-mode one."""
    import jax
    import jax.numpy as jnp

    from jaxsim.integrate import step

    plat = _platform()
    batch = batch or (4096 if plat == "gpu" else 64)
    src, points = _ours_source(source)
    loaded, model, scene, st0 = ours_setup(src, dtype=jnp.float32, stiffness=stiffness,
                                           damping=damping, mode=mode, points=points)
    states = ours_batch(model, st0, batch, sigma, seed=1)
    K = jnp.asarray(stiffness * (1.0 + 0.1 * np.random.default_rng(2).uniform(size=batch)),
                    jnp.float32)
    ctrl = jnp.zeros((batch, model.topo.nu), jnp.float32)
    rows = []
    mem0 = device_memory()

    def record(name, fn, args, **extra):
        return _record_compiled(rows, "ours", name, fn, args, batch, budget_s, **extra)

    def one_step(model, scene, st, u):
        return step(model, scene, st, u, dt, integrator)[0]

    record("step", jax.jit(jax.vmap(one_step, in_axes=(None, None, 0, 0))),
           (model, scene, states, ctrl), n_steps=1)

    def heights(m, s, st, k, checkpoint="none", every=n_steps):
        return final_heights(m, s, st, k, n_steps, dt=dt, integrator=integrator,
                             checkpoint=checkpoint, save_every=every)

    def check(r, g):
        """Add the gradient's cost ratio and sanity figures to row ``r``."""
        r["ratio_to_forward"] = r["call_s"] / f["call_s"]
        r["grad_finite"] = bool(np.all(np.isfinite(g)))
        r["grad_abs_mean"] = float(np.mean(np.abs(g)))

    fwd = jax.jit(lambda m, s, st, k: jnp.mean(heights(m, s, st, k)))
    f, _ = record("rollout", fwd, (model, scene, states, K), n_steps=n_steps)
    reverse_k = None  # the first reverse-mode gradient w.r.t. K, to check forward mode
    for i, (ckpt, every) in enumerate(checkpoints if gradients else ()):
        label = _gradient_label(ckpt, every)
        if "K" in gradients:
            gk = jax.jit(jax.grad(lambda k, st, m, s, ckpt=ckpt, every=every: jnp.mean(
                heights(m, s, st, k, ckpt, every))))
            r, c = record(f"rollout gradient wrt K ({label})", gk, (K, states, model, scene),
                          n_steps=n_steps, checkpoint=ckpt, save_every=every)
            g = np.asarray(c(K, states, model, scene))
            check(r, g)
            reverse_k = g if reverse_k is None else reverse_k
            del c
        if i or "state" not in gradients:
            continue  # the initial-state gradient only with the first (default) mode

        def loss_x(qv, st, k, m, s, ckpt=ckpt, every=every):
            return jnp.mean(heights(m, s, st.replace(qpos=qv[0], qvel=qv[1]), k, ckpt, every))

        gx = jax.jit(jax.grad(loss_x, argnums=0))
        r, c = record(f"rollout gradient wrt initial qpos, qvel ({label})",
                      gx, ((states.qpos, states.qvel), states, K, model, scene),
                      n_steps=n_steps, checkpoint=ckpt, save_every=every)
        check(r, np.asarray(c((states.qpos, states.qvel), states, K, model, scene)[1]))
        del c
    if "K" in gradients and forward_mode:
        # Each environment's final height depends on its own K only, so one jvp with the
        # tangent 1/batch everywhere gives every component of d(mean)/dK at once.
        def k_jvp(k, st, m, s):
            return jax.jvp(lambda kk: heights(m, s, st, kk), (k,),
                           (jnp.full_like(k, 1.0 / batch),))[1]

        r, c = record("rollout derivative wrt K (forward mode, jvp)", jax.jit(k_jvp),
                      (K, states, model, scene), n_steps=n_steps)
        g_fwd = np.asarray(c(K, states, model, scene))
        check(r, g_fwd)
        if reverse_k is not None:  # the same numbers as the reverse-mode gradient, up to
            # float32 rounding (which the rollout's sensitivities can amplify)
            diff = np.abs(g_fwd - reverse_k)
            r["max_rel_diff_to_reverse"] = float(
                np.max(diff) / max(np.max(np.abs(reverse_k)), 1e-30))
            r["median_rel_diff_to_reverse"] = float(
                np.median(diff / np.maximum(np.abs(reverse_k), 1e-30)))
        del c
    return {"table": "compile-grad-ours",
            "config": {"model": source, "points": scene.points.num, "batch": batch,
                       "n_steps": n_steps, "integrator": integrator,
                       "dt": dt, "stiffness": stiffness, "damping": damping,
                       "contact_mode": mode, "dtype": "float32", "loss": "mean final base z",
                       "device_memory_before": mem0},
            "rows": rows}


def table_compile_grad_mjx(batch=None, n_steps: int = 100, *, sigma=DEFAULT_SIGMA,
                           budget_s: float = 2.0, gradient: bool = True) -> dict:
    """MJX's humanoid (file settings): compile times of ``mjx.step``, a rollout of
    ``n_steps`` and its reverse-mode gradient (mean final base height w.r.t. the initial
    qvel), gradient / forward time, memory."""
    import jax
    import jax.numpy as jnp
    from mujoco import mjx

    plat = _platform()
    batch = batch or (4096 if plat == "gpu" else 64)
    mjm, m, q0, v0 = mjx_setup(constraints=True)
    d = mjx_batch(mjm, m, q0, v0, batch, sigma, seed=1)
    rows = []
    mem0 = device_memory()

    def record(name, fn, args, **extra):
        return _record_compiled(rows, "mjx", name, fn, args, batch, budget_s, **extra)

    record("step", jax.jit(jax.vmap(mjx.step, in_axes=(None, 0))), (m, d), n_steps=1)
    # (each record keeps only its row: compiled executables are dropped as it returns)

    def run(m, d):
        def body(d, _):
            return mjx.step(m, d), None

        d, _ = jax.lax.scan(body, d, None, length=n_steps)
        return d.qpos[2]

    fwd = jax.jit(lambda m, d: jnp.mean(jax.vmap(run, in_axes=(None, 0))(m, d)))
    f, _ = record("rollout", fwd, (m, d), n_steps=n_steps)
    if gradient:
        def loss(qvel, m, d):
            return jnp.mean(jax.vmap(run, in_axes=(None, 0))(m, d.replace(qvel=qvel)))

        g = jax.jit(jax.grad(loss))
        r, c = record("rollout gradient wrt initial qvel", g, (d.qvel, m, d), n_steps=n_steps)
        r["ratio_to_forward"] = r["call_s"] / f["call_s"]
        r["grad_finite"] = bool(np.all(np.isfinite(np.asarray(c(d.qvel, m, d)))))
    return {"table": "compile-grad-mjx",
            "config": {"model": "mjx humanoid.xml as shipped", "batch": batch,
                       "n_steps": n_steps, "dt": float(mjm.opt.timestep),
                       "loss": "mean final base z", "device_memory_before": mem0},
            "rows": rows}


# ------------------------------------------------------------------------------------------
# profile of our step
# ------------------------------------------------------------------------------------------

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

    plat = _platform()
    batch = batch or (16384 if plat == "gpu" else 256)
    src, points = _ours_source(source)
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


# ------------------------------------------------------------------------------------------
# walking controller (when it exists)
# ------------------------------------------------------------------------------------------

def walking_available() -> str | None:
    """None if ``jaxsim.control.walking`` offers a runnable controller, else why not."""
    try:
        import importlib

        w = importlib.import_module("jaxsim.control.walking")
    except Exception as e:  # noqa: BLE001
        return f"jaxsim.control.walking not importable ({type(e).__name__}: {e})"
    missing = [n for n in ("walk_setup", "walk_gains", "make_plan",
                           "CONTROL_EVERY", "DT") if not hasattr(w, n)]
    if missing:
        return f"jaxsim.control.walking lacks {', '.join(missing)}"
    return None


def table_walking(batches=None, steps=None, *, threads: int = 1, budget_s: float = 2.0,
                  sigma: float = 1e-3, iterations: int | None = None,
                  walk_steps: int = 4) -> dict:
    """Physics + the walking controller (:mod:`jaxsim.control.walking`: reference sampling
    and the whole-body QP every control period) per physics step, next to the same scene
    with zero torque; flat ground, built-in humanoid, the walking set-up's contact points."""
    why = walking_available()
    if why is not None:
        return {"table": "walking", "pending": why, "rows": []}
    import jax

    from jaxsim.control import closed_loop
    from jaxsim.control import walking as W
    from jaxsim.control import wbc
    from jaxsim.integrate import rollout
    from jaxsim.load import load_mjmodel

    plat = _platform()
    batches = tuple(batches or ((1, 1024, 4096, 16384) if plat == "gpu" else (1, 128)))
    if iterations is None:
        iterations = int(getattr(wbc, "QP_ITERATIONS", 40))
    loaded = load_mjmodel("humanoid")
    setup, gait, _ = W.walk_setup(loaded, "flat", walk_steps)
    gains = W.walk_gains()
    plan = W.make_plan(setup, gait)
    controller = closed_loop.wbc_controller(setup.model, setup.rmap, iterations)
    sensors = closed_loop.walking_sensors(setup.rmap)
    cs0 = wbc.initial_state(setup.model, setup.rmap)
    every = int(W.CONTROL_EVERY)
    dt = float(W.DT)

    def make(n_steps, walking):
        n_control = n_steps // every

        def one(model, scene, params, cs, st):
            kw = {}
            if walking:
                kw = dict(controller=controller, controller_params=params,
                          controller_state=cs, reference=lambda t: t, sensors=sensors)
            out = rollout(model, scene, st, n_control, dt=dt, control_every=every,
                          save_every=n_control, log=lambda m, s, x, info: x.qpos[2], **kw)
            return out[0].qpos, out[2].diverged

        return jax.jit(jax.vmap(one, in_axes=(None, None, None, None, 0)))

    jobs, metas = [], []
    for walking in (True, False):
        for b in batches:
            n = (steps or {}).get(b) or (500 if plat == "gpu" else 100)
            n = max(every, n // every * every)
            states = ours_batch(setup.model, setup.state0, b, sigma, seed=b)
            jobs.append((make(n, walking), (setup.model, setup.scene, (gains, plan), cs0,
                                            states)))
            metas.append((b, n, walking))
    compiled = compile_aot(jobs, threads)
    rows = []
    for (b, n, walking), (c, cs), (_, args) in zip(metas, compiled, jobs):
        def extra(out):
            q, div = out
            return {"diverged_fraction": float(np.mean(np.asarray(div))),
                    "final_base_z_mean": float(np.mean(np.asarray(q)[:, 2]))}

        row = _throughput_row(c, args, b, n, dt, cs, budget_s, extra)
        row.update({"sim": "ours", "model": "humanoid",
                    "controller": "walking (WBC QP, %d iterations)" % iterations if walking
                    else "zero torque"})
        rows.append(row)
        print(f"walking={walking} batch {b}: {row['steps_per_s']:.4g} physics steps/s, "
              f"compile {cs:.1f} s", flush=True)
    return {"table": "walking", "rows": rows, "compile_threads": threads,
            "config": {"points": setup.scene.points.num, "dt": dt, "control_every": every,
                       "qp_iterations": iterations, "sigma": sigma, "terrain": "flat",
                       "walk_steps": walk_steps, "contact": {
                           "stiffness": float(np.max(np.asarray(setup.scene.contact.stiffness))),
                           "damping": float(np.max(np.asarray(setup.scene.contact.damping))),
                           "mode": setup.scene.contact.mode}}}


# ------------------------------------------------------------------------------------------
# driver
# ------------------------------------------------------------------------------------------

TABLE_FUNCTIONS = {
    "throughput-ours": table_throughput_ours,
    "throughput-mjx": table_throughput_mjx,
    "kernels": table_kernels,
    "compile-grad-ours": table_compile_grad_ours,
    "compile-grad-mjx": table_compile_grad_mjx,
    "profile": table_profile,
    "walking": table_walking,
}


def run_table(name: str, out_dir=None, command: str | None = None, **kwargs) -> dict:
    """Run one table in this process; add the environment; write ``out_dir/NAME.json``."""
    if name not in TABLE_FUNCTIONS:
        raise ValueError(f"unknown table {name!r}: use one of {', '.join(TABLES)}")
    t0 = time.perf_counter()
    load0 = list(os.getloadavg()) if hasattr(os, "getloadavg") else None
    result = TABLE_FUNCTIONS[name](**kwargs)
    result["env"] = environment(command)
    result["env"]["loadavg_start"] = load0
    result["wall_s"] = time.perf_counter() - t0
    if out_dir is not None:
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        (out / f"{name}.json").write_text(json.dumps(result, indent=1, default=_json_default))
    return result


def _json_default(x):
    if isinstance(x, (np.floating, np.integer)):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    return str(x)


def run_tables(names, out_dir, extra_args=(), timeout_s: float | None = None,
               python: str | None = None, total_s: float | None = None) -> dict:
    """Run each table in its own process (``python -m jaxsim bench --table NAME --out DIR``);
    a table that fails or times out is reported and the others still run. ``timeout_s``
    limits each table, ``total_s`` all of them (a table is skipped when under 20 s is
    left)."""
    status = {}
    start = time.perf_counter()
    for name in names:
        cmd = [python or sys.executable, "-m", "jaxsim", "bench", "--table", name,
               "--out", str(out_dir), *extra_args]
        limit = timeout_s
        if total_s is not None:
            left = total_s - (time.perf_counter() - start)
            if left < 20:
                status[name] = {"rc": "skipped (total time)", "wall_s": 0.0}
                print(f"== table {name}: skipped, {left:.0f} s left", flush=True)
                continue
            limit = left if limit is None else min(limit, left)
        t0 = time.perf_counter()
        try:
            rc = subprocess.run(cmd, timeout=limit, check=False).returncode
        except subprocess.TimeoutExpired:
            rc = "timeout"
        status[name] = {"rc": rc, "wall_s": time.perf_counter() - t0}
        print(f"== table {name}: rc={rc} in {status[name]['wall_s']:.0f} s", flush=True)
    return status


# ------------------------------------------------------------------------------------------
# reporting
# ------------------------------------------------------------------------------------------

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


def report(results_dir) -> str:
    """Markdown of every table JSON in ``results_dir``."""
    d = Path(results_dir)
    load = lambda n: json.loads((d / f"{n}.json").read_text()) if (d / f"{n}.json").exists() \
        else None
    out = []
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


# ------------------------------------------------------------------------------------------
# command line (``jaxsim bench``)
# ------------------------------------------------------------------------------------------

def _table_kwargs(name: str, args) -> dict:
    """Keyword arguments of table ``name`` from the ``jaxsim bench`` flags."""
    try:
        batches = tuple(int(b) for b in args.batches.split(",")) if args.batches else None
    except ValueError:
        batches = ()
    if batches == () or (batches and min(batches) < 1):
        raise ValueError(f"--batches must be comma-separated positive integers, "
                         f"got {args.batches!r}")
    budget = args.budget
    if args.quick:  # smoke run: tiny batches, few steps, one repeat's worth of budget
        batches = batches or (1, 2)
        budget = min(budget, 0.05)
    steps = args.steps or (5 if args.quick else None)
    per_batch = {b: steps for b in batches} if (steps and batches) else None
    first = batches[-1] if batches else None
    if name in ("throughput-ours", "throughput-mjx"):
        kw = {"batches": batches, "steps": per_batch, "threads": args.threads,
              "budget_s": budget}
        if name == "throughput-ours" and (args.models or args.quick):
            kw["models"] = tuple(args.models.split(",")) if args.models else ("humanoid",)
        if name == "throughput-mjx" and args.mjx_variants:
            variants = tuple(args.mjx_variants.split(","))
            bad = [v for v in variants if v not in MJX_VARIANTS]
            if bad:
                raise ValueError(f"unknown --mjx-variants {', '.join(bad)}: use "
                                 f"{', '.join(MJX_VARIANTS)}")
            kw["variants"] = variants
        return kw
    if name == "kernels":
        return {"batches": batches, "budget_s": budget}
    if name == "compile-grad-ours":
        kw = {"batch": first, "n_steps": steps or 100, "budget_s": budget}
        if args.quick:
            kw["checkpoints"] = (("step", 1), ("block", steps))
        return kw
    if name == "compile-grad-mjx":
        return {"batch": first, "n_steps": steps or 100, "budget_s": budget,
                "gradient": not args.no_mjx_gradient}
    if name == "walking":
        return {"batches": batches, "steps": per_batch, "threads": args.threads,
                "budget_s": budget}
    if name == "profile":
        return {"batch": first, "threads": args.threads, "budget_s": budget,
                "rollout_steps": steps or 100}
    return {}


def bench_command(args) -> int:
    """``jaxsim bench``: one table in this process, several each in its own process."""
    if args.report:
        print(report(args.out), end="")
        return 0
    names = args.table or ["all"]
    if "all" in names:
        names = [t for t in TABLES]
    for n in names:
        if n not in TABLE_FUNCTIONS:
            raise ValueError(f"unknown table {n!r}: use one of {', '.join(TABLES)} or all")
    if len(names) == 1:
        flags = sys.argv[1:]  # after "bench" (jaxsim) or after the script (experiments/bench.py)
        flags = flags[1:] if flags[:1] == ["bench"] else flags
        run_table(names[0], args.out, command="jaxsim bench " + " ".join(flags),
                  **_table_kwargs(names[0], args))
        print(f"wrote {Path(args.out) / (names[0] + '.json')}")
        return 0
    passthrough = []
    for flag, value in (("--batches", args.batches), ("--steps", args.steps),
                        ("--threads", args.threads), ("--budget", args.budget)):
        if value is not None:
            passthrough += [flag, str(value)]
    if args.quick:
        passthrough.append("--quick")
    if args.no_mjx_gradient:
        passthrough.append("--no-mjx-gradient")
    for flag, value in (("--models", args.models), ("--mjx-variants", args.mjx_variants)):
        if value:
            passthrough += [flag, value]
    status = run_tables(names, args.out, passthrough, timeout_s=args.timeout,
                        total_s=args.total)
    print("status: " + json.dumps(status))
    print(report(args.out), end="")
    return 0 if all(s["rc"] == 0 for s in status.values()) else 1
