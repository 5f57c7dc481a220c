"""The standing benchmark: the same workload in both simulators, the robot on its feet.

Every environment of a batch holds the model's first keyframe (MJX's humanoid: ``squat``;
the built-in humanoid: ``stand``) under the same joint PD controller, computed every
physics step from the measured joint positions and velocities and applied through the
model's own motors:

    ctrl = clip((kp (q_key − q) − kd q̇) / gear, ctrlrange)

(``kp`` in N m/rad, ``kd`` in N m s/rad: the same torques in both simulators, clipped at
the same motor limits). The batch starts from the same perturbed states in both
simulators (N(0, σ²) on every velocity and, in the tangent space, every joint position;
the floating base's pose unperturbed, so no foot starts inside the floor), generated once
with MuJoCo's ``mj_integratePos``. A call simulates ``seconds`` of simulated time: the same
number of steps per call at every batch. After the timed calls the final states are
checked: an environment *stands* when its base height stays above
:data:`STANDING_FRACTION` of its start, and *diverged* when its state is not finite (ours
also counts the rollout's own divergence flag). A row where any environment fell or
diverged is marked ``valid: false``: it is not a benchmark.

Rows: ours with the semi-implicit step at 5 ms (``implicit``) and with semi-implicit Euler
at 1 ms (``euler``), on one device and, on a CPU run with one XLA device per core
(``jaxsim bench`` sets that up, :func:`jaxsim.xla_flags.apply_host_devices`), also with
the batch sharded over every core (:func:`device_counts`); MJX as the model file sets it (MJX's humanoid: Euler at 5 ms, one
solver iteration), MuJoCo C's ``mujoco.rollout`` on the same file (its threads = the
host's cores, one at batch 1; float64; the PD as position servos, :func:`servo_model`),
on MJX's humanoid (our points: its foot capsules' end spheres, the
geoms MJX collides); the built-in humanoid (8 sole points) is ours only. Simulated seconds per wall second = batch × seconds / wall time.
"""

from __future__ import annotations

import itertools

import numpy as np

from jaxsim import baselines, xla_flags
from jaxsim.bench.timing import platform_kind, time_compiled
from jaxsim.bench.workloads import DEFAULT_D, DEFAULT_K, DEFAULT_SIGMA
from jaxsim.errors import InputError
from jaxsim.load import keyframe_qpos

STANDING_FRACTION = 0.8
"""An environment stands when its final base height is above this fraction of its start."""
DEFAULT_KP, DEFAULT_KD = 200.0, 5.0
"""The joint PD gains (N m/rad, N m s/rad), the same in both simulators."""
MODEL_GAINS = {"mjx-humanoid": (DEFAULT_KP, DEFAULT_KD), "humanoid": (600.0, 20.0),
               "humanoid-all": (600.0, 20.0)}
"""Per model the PD gains that hold it standing for the long calls (N m/rad, N m s/rad):
the built-in humanoid (45 kg, only its 8 sole points collide) tips over within 10 s under
the default gains; other models get the defaults."""
OURS_CONFIGS = (("implicit", 5.0e-3), ("euler", 1.0e-3))
"""(integrator, step s) of our rows."""
OURS_ONLY = ("humanoid", "humanoid-all")
"""Models without an MJX row: the built-in humanoid's geoms collide with each other and
with the floor in MJX (a self-collision workload, at its file's 1 ms step), not the same
work as our points against the floor."""
MODELS = ("mjx-humanoid", "humanoid", "humanoid-all")
"""The standing table's models: ``humanoid-all`` is the built-in humanoid with every
contact point its model gives (:func:`jaxsim.bench.workloads.ours_source`), beside its 8
sole points: what the extra points cost."""


def start_states(mjm, batch: int, sigma: float = DEFAULT_SIGMA, seed: int = 0):
    """``(qpos (B, nq), qvel (B, nv))`` float64: the first keyframe with N(0, σ²) noise on
    every joint position (tangent space, ``mj_integratePos``) and every velocity; the free
    joint's position and orientation are left at the keyframe's."""
    import mujoco

    rng = np.random.default_rng(seed)
    key_q = keyframe_qpos(mjm)
    key_v = np.array(mjm.key_qvel[0] if mjm.nkey else np.zeros(mjm.nv), np.float64)
    free = np.zeros(mjm.nv, bool)
    for j in range(mjm.njnt):
        if int(mjm.jnt_type[j]) == int(mujoco.mjtJoint.mjJNT_FREE):
            free[mjm.jnt_dofadr[j]:mjm.jnt_dofadr[j] + 6] = True
    qpos = np.empty((batch, mjm.nq))
    for i in range(batch):
        q = key_q.copy()
        dq = sigma * rng.normal(size=mjm.nv)
        dq[free] = 0.0
        mujoco.mj_integratePos(mjm, q, dq, 1.0)
        qpos[i] = q
    return qpos, key_v + sigma * rng.normal(size=(batch, mjm.nv))


def _pd_terms(mjm):
    """``(key pose (nq,), qpos addresses (nu,), dof addresses (nu,), gear (nu,))`` of the
    standing PD: the first keyframe (else ``qpos0``) and each motor's joint; every actuator
    must drive a hinge or slide joint."""
    import mujoco

    key_q = keyframe_qpos(mjm)
    qa, da = [], []
    for i in range(mjm.nu):
        j = mjm.actuator_trnid[i, 0]
        if (int(mjm.actuator_trntype[i]) != int(mujoco.mjtTrn.mjTRN_JOINT)
                or int(mjm.jnt_type[j]) not in (int(mujoco.mjtJoint.mjJNT_HINGE),
                                                int(mujoco.mjtJoint.mjJNT_SLIDE))):
            raise InputError(f"actuator {i} does not drive a hinge or slide joint")
        qa.append(mjm.jnt_qposadr[j])
        da.append(mjm.jnt_dofadr[j])
    return (key_q, np.asarray(qa, dtype=int), np.asarray(da, dtype=int),
            np.asarray(mjm.actuator_gear[:, 0], np.float64))


def pd_controller(mjm, kp: float = DEFAULT_KP, kd: float = DEFAULT_KD):
    """``(qpos, qvel) -> ctrl (nu,)``: the PD toward the first keyframe through the motors
    (module docstring); every actuator must drive a hinge or slide joint."""
    import jax.numpy as jnp

    key_q, qa, da, gear = _pd_terms(mjm)
    limited = np.asarray(mjm.actuator_ctrllimited, bool)
    lo = np.where(limited, mjm.actuator_ctrlrange[:, 0], -np.inf)
    hi = np.where(limited, mjm.actuator_ctrlrange[:, 1], np.inf)

    def ctrl(qpos, qvel):
        tau = kp * (key_q[qa] - qpos[..., qa]) - kd * qvel[..., da]
        return jnp.clip(tau / gear, lo, hi).astype(qpos.dtype)

    return ctrl


def joint_pd(mjm, kp: float = DEFAULT_KP, kd: float = DEFAULT_KD, dtype=None):
    """:func:`pd_controller`'s PD as a :class:`jaxsim.lane_step.JointPD` (the lane step's
    controller): target the keyframe's joint positions, gains ``kp / gear`` and
    ``kd / gear`` in actuator units (the ctrl range clamps in the actuator law)."""
    import jax.numpy as jnp

    from jaxsim.lane_step import JointPD

    key_q, qa, _, gear = _pd_terms(mjm)
    dtype = dtype or jnp.float32
    return JointPD(jnp.asarray(key_q[qa], dtype), jnp.asarray(kp / gear, dtype),
                   jnp.asarray(kd / gear, dtype))


def servo_model(mjm, kp: float = DEFAULT_KP, kd: float = DEFAULT_KD):
    """A copy of ``mjm`` whose motors apply :func:`pd_controller`'s PD inside MuJoCo C's
    step, so that ``mujoco.rollout`` can run the standing workload without a Python
    controller: each motor (gear g, control range [lo, hi]) becomes a position servo with
    ``ctrl`` = the keyframe's joint position and force

        clip(kp/g · ctrl − kp/g² · length − kd/g² · velocity, lo, hi)

    where MuJoCo's actuator ``length`` = g q and ``velocity`` = g q̇, i.e. the same
    ``clip((kp (q_key − q) − kd q̇) / g, lo, hi)`` as :func:`pd_controller`, evaluated at the
    same state of every step. Returns ``(servo MjModel, ctrl (nu,))``; motors only."""
    import copy

    import mujoco

    pd_controller(mjm, kp, kd)  # the same checks: every actuator drives a hinge or slide
    m = copy.deepcopy(mjm)
    if np.any(m.actuator_gaintype != int(mujoco.mjtGain.mjGAIN_FIXED)) or np.any(
            m.actuator_biastype != int(mujoco.mjtBias.mjBIAS_NONE)) or np.any(
            m.actuator_dyntype != int(mujoco.mjtDyn.mjDYN_NONE)):
        raise InputError("the MuJoCo C standing row needs a model driven by motors only")
    gear = np.asarray(m.actuator_gear[:, 0], np.float64)
    key_q = keyframe_qpos(mjm)
    ctrl = key_q[mjm.jnt_qposadr[mjm.actuator_trnid[:, 0]]]
    m.actuator_gaintype[:] = int(mujoco.mjtGain.mjGAIN_FIXED)
    m.actuator_biastype[:] = int(mujoco.mjtBias.mjBIAS_AFFINE)
    m.actuator_gainprm[:] = 0.0
    m.actuator_biasprm[:] = 0.0
    m.actuator_gainprm[:, 0] = kp / gear
    m.actuator_biasprm[:, 1] = -kp / gear ** 2
    m.actuator_biasprm[:, 2] = -kd / gear ** 2
    limited = np.asarray(mjm.actuator_ctrllimited, bool)
    lo = np.where(limited, mjm.actuator_ctrlrange[:, 0], -np.inf)
    hi = np.where(limited, mjm.actuator_ctrlrange[:, 1], np.inf)
    forced = np.asarray(mjm.actuator_forcelimited, bool)
    lo = np.maximum(lo, np.where(forced, mjm.actuator_forcerange[:, 0], -np.inf))
    hi = np.minimum(hi, np.where(forced, mjm.actuator_forcerange[:, 1], np.inf))
    bounded = np.isfinite(lo) | np.isfinite(hi)
    m.actuator_forcelimited[:] = bounded
    m.actuator_forcerange[:] = np.stack([np.where(bounded, lo, 0.0),
                                         np.where(bounded, hi, 0.0)], -1)
    m.actuator_ctrllimited[:] = 0
    return m, ctrl


def mujoco_standing_fn(mjm, qpos0, qvel0, n_steps: int, kp: float = DEFAULT_KP,
                       kd: float = DEFAULT_KD, threads: int = 1):
    """``(call, final, close)`` of MuJoCo C's threaded ``mujoco.rollout`` on the standing
    workload (:func:`servo_model`, float64, the model file's integrator and step):
    ``call()`` simulates ``n_steps`` from the starts ``qpos0`` (B, nq), ``qvel0`` (B, nv) in
    a pool of ``threads`` threads (1: the calling thread) into a preallocated state
    buffer; ``final(out)`` gives ``(final qpos (B, nq), diverged (B,))`` of a call's
    output; ``close()`` stops the pool."""
    import mujoco
    from mujoco import rollout

    m, ctrl = servo_model(mjm, kp, kd)
    batch = qpos0.shape[0]
    spec = int(mujoco.mjtState.mjSTATE_FULLPHYSICS)
    d = mujoco.MjData(m)
    init = np.empty((batch, mujoco.mj_stateSize(m, spec)))
    for i in range(batch):
        mujoco.mj_resetData(m, d)
        d.qpos[:], d.qvel[:] = qpos0[i], qvel0[i]
        mujoco.mj_getState(m, d, init[i], spec)
    control = ctrl[None, None, :].copy()  # one constant control, tiled by the rollout
    state = np.empty((batch, n_steps, init.shape[1]))
    datas = [mujoco.MjData(m) for _ in range(threads)]
    runner = rollout.Rollout(nthread=threads if threads > 1 else 0)

    def call():
        runner.rollout(m, datas, init, control, nstep=n_steps, state=state)
        return state

    def final(out):
        qpos = np.empty((batch, m.nq))
        for i in range(batch):
            mujoco.mj_setState(m, d, out[i, -1], spec)
            qpos[i] = d.qpos
        finite = np.all(np.isfinite(out[:, -1]), axis=1)
        return qpos, ~finite

    return call, final, runner.close


def ours_standing(model, scene, pd, n_steps: int, dt: float, integrator: str,
                  checkpoint: str = "step"):
    """``(qpos, qvel, stiffness) -> (final qpos, diverged)`` of one environment: ``n_steps``
    of our rollout under ``pd`` (applied every step) with contact stiffness ``stiffness``
    (N/m; ``None``: the scene's); ``checkpoint`` is :func:`jaxsim.integrate.rollout`'s
    (what a reverse-mode gradient stores)."""
    from jaxsim import integrate

    def one(qpos, qvel, stiffness=None):
        sc = scene if stiffness is None else scene.replace(
            contact=scene.contact.replace(stiffness=stiffness))
        st = integrate.initial_state(model, sc, qpos, qvel)
        out = integrate.rollout(model, sc, st, n_steps, dt=dt, integrator=integrator,
                                controller=lambda p, ref, sensed, cs: (pd(*sensed), cs),
                                sensors=lambda m, s, x, info, key: (x.qpos, x.qvel),
                                save_every=n_steps, log=lambda *a: 0.0,
                                checkpoint=checkpoint)
        return out[0].qpos, out[2].diverged

    return one


def ours_standing_fn(model, scene, pd, n_steps: int, dt: float, integrator: str,
                     devices: int = 1):
    """``jit(vmap((qpos, qvel) -> (final qpos, diverged)))`` of :func:`ours_standing`;
    with ``devices > 1`` (the local device count) the batch is sharded over the local
    devices (the sweep's :func:`jaxsim.sweep.execution.device_mesh`, ``NamedSharding`` on
    the batch axis: each device steps its share)."""
    import jax

    one = ours_standing(model, scene, pd, n_steps, dt, integrator)
    fn = jax.vmap(lambda q, v: one(q, v))
    if devices == 1:
        return jax.jit(fn)
    from jax.sharding import NamedSharding, PartitionSpec

    from jaxsim.sweep.execution import device_mesh

    mesh = device_mesh()
    if mesh.size != devices:
        raise ValueError(f"devices={devices}: shard over all {mesh.size} local devices or one")
    batch = NamedSharding(mesh, PartitionSpec("batch"))
    return jax.jit(fn, in_shardings=(batch, batch), out_shardings=(batch, batch))


def ours_fused_standing_fn(model, scene, mjm, kp: float, kd: float, n_steps: int, dt: float,
                           integrator: str = "implicit", block: int = 64,
                           num_warps: int = 2):
    """``jit((qpos (B, nq), qvel (B, nv)) -> (final qpos, diverged))`` of the standing
    workload in one kernel per call (:func:`jaxsim.lane_kernel.rollout`): the PD of
    :func:`pd_controller` toward the first keyframe (:func:`joint_pd`), fresh contacts at the start. GPU only
    (``experiments/fused_rollout.py``)."""
    import jax

    from jaxsim import integrate, lane_kernel, lane_step

    pd = joint_pd(mjm, kp, kd, model.body_mass.dtype)

    def fn(qpos, qvel):
        st = jax.vmap(lambda q, v: integrate.initial_state(model, scene, q, v))(qpos, qvel)
        out, bad, _ = lane_kernel.rollout(model, scene, lane_step.to_lanes(st), pd, n_steps,
                                          dt, integrator, block=block, num_warps=num_warps)
        return out.qpos.T, bad

    return jax.jit(fn)


def device_counts(batch: int) -> tuple[int, ...]:
    """Device counts our rows run a batch on: one, and on a CPU with several local devices
    (:func:`jaxsim.xla_flags.apply_host_devices`) also all of them where they divide the
    batch, as MuJoCo C's row runs on the host's cores."""
    import jax

    n = jax.local_device_count()
    if platform_kind() == "cpu" and 1 < n <= batch and batch % n == 0:
        return (1, n)
    return (1,)


def mjx_standing(mx, pd, n_steps: int, checkpoint: str = "none"):
    """``(qpos, qvel) -> (final qpos, diverged)`` of one environment: ``n_steps`` of
    ``mjx.step``, ``ctrl`` from ``pd`` before each step; ``checkpoint="step"`` wraps the
    step in ``jax.checkpoint`` (a reverse-mode gradient then stores the state before each
    step and recomputes the step, as our ``"step"`` policy), ``"none"`` stores its every
    intermediate."""
    import jax
    import jax.numpy as jnp
    mjx = baselines.import_mjx()

    advance = jax.checkpoint(mjx.step) if checkpoint == "step" else mjx.step

    def one(qpos, qvel):
        d = mjx.make_data(mx)
        d = d.replace(qpos=qpos.astype(d.qpos.dtype), qvel=qvel.astype(d.qvel.dtype))

        def body(d, _):
            return advance(mx, d.replace(ctrl=pd(d.qpos, d.qvel))), None

        d, _ = jax.lax.scan(body, d, None, length=n_steps)
        return d.qpos, ~(jnp.all(jnp.isfinite(d.qpos)) & jnp.all(jnp.isfinite(d.qvel)))

    return one


def mjx_standing_fn(mx, pd, n_steps: int):
    """``jit(vmap((qpos, qvel) -> (final qpos, diverged)))`` of :func:`mjx_standing`."""
    import jax

    return jax.jit(jax.vmap(mjx_standing(mx, pd, n_steps)))


def standing_status(qpos0, qpos, diverged) -> dict:
    """The standing criterion (module docstring) of final positions ``qpos`` (B, nq) from
    starts ``qpos0`` (B, nq), with the rollouts' divergence flags ``diverged`` (B,):
    ``standing_fraction``, ``diverged`` (count, non-finite states included) and ``valid``
    (every environment standing)."""
    qpos, diverged = np.asarray(qpos), np.asarray(diverged).astype(bool)
    bad = diverged | ~np.all(np.isfinite(qpos), axis=1)
    standing = ~bad & (qpos[:, 2] > STANDING_FRACTION * qpos0[:, 2])
    return {"standing_fraction": float(np.mean(standing)), "diverged": int(bad.sum()),
            "valid": bool(standing.all())}


def result_row(sim_name, model_name, integrator, dt, batch, seconds, timing, qpos0, out
               ) -> dict:
    """One row of the table from a timed call's ``timing`` (:func:`time_compiled`), the
    start positions ``qpos0`` (B, nq) and the call's output ``(final qpos (B, nq),
    diverged (B,))``: rates, the fraction standing, divergences and ``valid``."""
    qpos = np.asarray(out[0])
    finite = np.all(np.isfinite(qpos), axis=1)
    z = qpos[:, 2]
    wall = timing["median_s"]
    n_steps = round(seconds / dt)
    return {"sim": sim_name, "model": model_name, "integrator": integrator, "dt": dt,
            "batch": batch, "seconds_per_call": seconds, "steps_per_call": n_steps,
            "wall_s": wall, "times_s": timing["times_s"], "repeats": timing["repeats"],
            "compile_s": timing["compile_s"],
            "steps_per_s": batch * n_steps / wall, "sim_s_per_wall_s": batch * seconds / wall,
            **standing_status(qpos0, *out),
            "final_base_z_mean": float(np.nanmean(np.where(finite, z, np.nan)))
            if finite.any() else None}


def table_standing(batches=None, *, seconds: float = 1.0, long_seconds: float = 10.0,
                   long_batch: int | None = None, models=MODELS,
                   configs=OURS_CONFIGS, mjx: bool = True, mujoco_c: bool = True,
                   threads: int | None = None, kp: float | None = None,
                   kd: float | None = None, sigma: float = DEFAULT_SIGMA,
                   stiffness: float = DEFAULT_K, damping: float = DEFAULT_D,
                   budget_s: float = 2.0) -> dict:
    """The standing table (module docstring): for every model and batch, our rows
    (``configs``) and MJX's (``mjx``; on the model file's own step; only where our contact
    points are all the model's collision geoms, as on MJX's humanoid: on the built-in
    humanoid MJX would collide every geom where we use 8 sole points), and MuJoCo C's
    (``mujoco_c``; the same models, the model file's step, ``mujoco.rollout`` in
    ``min(batch, threads)`` threads, default :func:`jaxsim.xla_flags.host_cores`),
    each timed on calls of ``seconds`` simulated seconds, then the same rows at
    ``long_batch`` (default: the largest batch, at most 1024) on calls of ``long_seconds``
    (0: none). PD gains ``kp``, ``kd`` (default: :data:`MODEL_GAINS` per model). Float32
    in both; each program is compiled on its own."""
    import jax.numpy as jnp
    mjx_lib = baselines.import_mjx()

    from jaxsim.bench.workloads import ours_setup, ours_source
    from jaxsim.load import load_mjmodel

    plat = platform_kind()
    batches = tuple(batches or ((1, 1024, 4096, 16384) if plat == "gpu" else (1, 64)))
    runs = [(b, seconds) for b in batches]
    if long_seconds:
        runs.append((long_batch or min(max(batches), 1024), long_seconds))
    rows, gains = [], {}
    for name in models:
        source, points = ours_source(name)
        mjm = load_mjmodel(source).mjmodel
        gains[name] = (kp if kp is not None else MODEL_GAINS.get(name, (DEFAULT_KP,))[0],
                       kd if kd is not None else MODEL_GAINS.get(name, (0, DEFAULT_KD))[1])
        pd = pd_controller(mjm, *gains[name])
        _, model, scene, _ = ours_setup(source, dtype=jnp.float32, stiffness=stiffness,
                                        damping=damping, points=points)
        for batch, secs in runs:
            qpos0, qvel0 = start_states(mjm, batch, sigma, seed=batch)
            args = (jnp.asarray(qpos0, jnp.float32), jnp.asarray(qvel0, jnp.float32))
            for (integrator, dt), devices in itertools.product(configs,
                                                               device_counts(batch)):
                fn = ours_standing_fn(model, scene, pd, round(secs / dt), dt, integrator,
                                      devices)
                compiled, timing = time_compiled(fn, args, budget_s=budget_s)
                rows.append(result_row("jaxsim", name, integrator, dt, batch, secs, timing,
                                 qpos0, compiled(*args)))
                rows[-1]["devices"] = devices
                print(row_line(rows[-1]), flush=True)
            if mjx and name not in OURS_ONLY and (name == "mjx-humanoid" or points == "all"):
                dt = float(mjm.opt.timestep)
                try:
                    mx = mjx_lib.put_model(mjm)
                except NotImplementedError as e:  # a geom pair MJX does not collide
                    rows.append({"sim": "mjx", "model": name, "batch": batch,
                                 "seconds_per_call": secs, "unsupported": str(e)})
                    continue
                fn = mjx_standing_fn(mx, pd, round(secs / dt))
                compiled, timing = time_compiled(fn, args, budget_s=budget_s)
                rows.append(result_row("mjx", name, "mjx", dt, batch, secs, timing, qpos0,
                                 compiled(*args)))
                print(row_line(rows[-1]), flush=True)
            if mujoco_c and name not in OURS_ONLY and (name == "mjx-humanoid"
                                                       or points == "all"):
                rows.append(mujoco_row(mjm, name, batch, secs, qpos0, qvel0, gains[name],
                                       threads or xla_flags.host_cores(), budget_s))
                print(row_line(rows[-1]), flush=True)
    return {"table": "standing", "rows": rows,
            "config": {"seconds_per_call": seconds, "long_seconds_per_call": long_seconds,
                       "pd_gains_kp_kd": gains, "sigma": sigma,
                       "stiffness": stiffness, "damping": damping, "contact": "hard",
                       "standing_fraction_threshold": STANDING_FRACTION, "dtype": "float32",
                       "points": {n: ours_source(n)[1] for n in models},
                       "scene": "jaxsim.sim.build_scene (joint-limit springs, motor friction)"}}


def mujoco_row(mjm, model_name: str, batch: int, seconds: float, qpos0, qvel0, gains,
               threads: int, budget_s: float) -> dict:
    """The MuJoCo C row (:func:`mujoco_standing_fn`, ``min(batch, threads)`` threads) of one
    batch: timed like ours (a first call, a warm-up, repeats within ``budget_s``), the
    same starts, the standing check on its final states; the model file's integrator and
    step, float64 (MuJoCo C has no float32)."""
    import mujoco

    from jaxsim.bench.timing import time_calls

    dt = float(mjm.opt.timestep)
    n = min(batch, threads)
    call, final, close = mujoco_standing_fn(mjm, qpos0, qvel0, round(seconds / dt), *gains,
                                            threads=n)
    try:
        timing = time_calls(call, (), budget_s=budget_s)
        out = final(call())
    finally:
        close()
    integrator = mujoco.mjtIntegrator(int(mjm.opt.integrator)).name.removeprefix(
        "mjINT_").lower()
    row = result_row("mujoco", model_name, integrator, dt, batch, seconds, timing, qpos0, out)
    row.update(threads=n, dtype="float64", compile_s=0.0)
    return row


def row_line(r: dict) -> str:
    """One printed line of a table row: simulator, model, step, batch, rates, standing."""
    return (f"  {r['sim']:6s} x{r.get('devices', r.get('threads', 1))} {r['model']:12s} "
            f"{r['integrator']:8s} dt {r['dt'] * 1e3:g} ms "
            f"batch {r['batch']:6d}: {r['sim_s_per_wall_s']:.3g} sim s/s, "
            f"{r['steps_per_s']:.3g} steps/s, standing {r['standing_fraction']:.2f}, "
            f"diverged {r['diverged']}, compile {r['compile_s']:.0f} s")
