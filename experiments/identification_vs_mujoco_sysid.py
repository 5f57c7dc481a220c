"""Does jaxsim's identification (exact forward-mode Jacobians of one batched, differentiable
rollout) fit the same MuJoCo C trajectories faster or better than mujoco.sysid (MuJoCo C
rollouts, finite-difference Jacobians)?

    python experiments/identification_vs_mujoco_sysid.py --out DIR [--quick]
        [--repeats 3] [--iterations 30]

Writes ``DIR/identification_vs_sysid.json`` (every repeat, the command, the versions).

References: every trajectory is simulated by MuJoCo C (``mujoco.mj_step``, Euler at 1 ms,
``eulerdamp`` off for the arm) with known true parameters and sampled every step
(``qpos``, ``qvel``; ``ctrl`` held from each sample to the next). Both tools fit the same
samples with the same multiple-shooting windows (each window restarts from the reference's
state at its start), from the same starting values, with the same iteration budget:

* ``arm``: a fixed-base 3-link pendulum arm (hinges, ``armature``, ``damping``, motors)
  driven by sums of sines. Fitted: ``mass:link2`` (the body's inertia tensor scaled with
  its mass on both sides: sysid through a custom modifier, because its own
  ``InertiaType.Mass`` modifier assigns a 1-element array to ``MjsBody.mass`` and raises
  ``TypeError`` in mujoco 4.0.1), one ``joint_damping`` and one ``armature`` for all three
  joints, and ``mass:link3`` for the fourth parameter. Joint friction loss is left out: in
  MuJoCo it is a constraint, in jaxsim a smooth Coulomb force law. Starting values: 2x,
  0.5x, 2x, 0.5x the truth. Both tools simulate with their own semi-implicit Euler at the
  reference's 1 ms step (they agree to ~1e-14), so both can recover the truth exactly; the
  ``noisy`` configuration adds N(0, (1 mrad)²) to the recorded joint positions to give the
  confidence intervals something to measure.
* ``drop``: a free 1 kg box (0.2 x 0.16 x 0.1 m) dropped 6 cm flat, on its side, onto a
  floor for 0.6 s (MuJoCo's soft contact, ``solref`` = (0.01 s, 0.3) on both geoms, its
  other contact defaults). sysid fits ``solref`` from (0.02, 0.15) and, separately, from
  (0.02, 0.6); jaxsim fits its spring-damper ``stiffness``/``damping`` per contact point
  from the spring-damper with the same natural frequency ω = 1/(timeconst·dampratio) and
  damping ratio ζ = dampratio as sysid's start (K = m ω²/4, D = m 2 ζ ω/4 over the 4
  touching corners), with its defaults (``identify.FitSettings()``: RK4 at 0.25 ms, 50 ms windows,
  the hard contact law, μs = 1, μd = 0.8; MuJoCo's friction is 1). The laws differ, so the
  measure is the whole drop simulated from its first sample with each tool's fit:
  box-centre position RMS and orientation RMS.

Tools (the stopping budget is ``--iterations`` for all four):

* ``sysid``: ``mujoco.sysid.optimize`` with its default backend (MuJoCo's
  Levenberg–Marquardt, ``mujoco.minimize.least_squares``, forward finite differences; it
  also stops on its own default tolerances), bounds 0.1x–10x the truth, its default
  residual (observed minus predicted positions, each column divided by its norm over the
  window); confidence intervals by ``sysid.calculate_intervals`` at the optimum.
* ``ours``: what ``jaxsim tune impedance`` runs: ``jaxsim.identify.make_problem`` +
  ``jaxsim.tune.optimise`` with its Levenberg–Marquardt (``optimizer="lm"``: exact
  forward-mode Jacobians, stops once no step lowers the loss); log-parameters, all windows
  of all trajectories in one ``vmap``; intervals by ``identify.uncertainty`` at its
  optimum. Its residual and Jacobian programs are compiled before the clock starts
  (``ours_lm_compile_s``).
* ``ours_lbfgs``: ``jaxsim.identify.make_problem`` + ``jaxsim.tune.optimise`` (L-BFGS,
  ``lr`` 1.0, fixed iteration count), log-parameters, forward-mode Jacobians, all windows
  of all trajectories in one ``vmap``.
* ``ours_lm``: our residual and its exact Jacobian (``jax.jacfwd``, jitted) handed to the
  same Levenberg–Marquardt that sysid uses (``mujoco.minimize.least_squares`` with
  ``jacobian=``): the same optimiser with exact instead of finite-difference Jacobians.

Timing: ``wall_s`` of every fit excludes our compilation. ``tune.optimise`` compiles its
L-BFGS update (whose line search contains the loss) at the first iteration of the first
call on a loss; the per-iteration clock (timestamps at each ``value_and_grad`` call, the
line-search step counts read from the checkpoint it writes after each iteration)
replaces the first two iterations' update time by ``steps x`` the median update time per
line-search step of the later iterations and reports the rest as ``compile_s`` (about
zero in the repeats after the first); ``loop_s`` is the whole call. ``time_to_tol_s`` is the
compile-free time until a parameter vector within ``TOL`` (relative, every parameter) of
the truth has been evaluated. The machine's cores are shared by MuJoCo's rollout threads
(``os.cpu_count()``) and XLA's.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import datetime
import io
import json
import logging
import os
import shlex
import shutil
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

from jaxsim import xla_flags

xla_flags.apply()

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp
import mujoco
import mujoco.rollout
import numpy as np
from mujoco import minimize

from jaxsim.bench import timing

OUT_NAME = "identification_vs_sysid.json"
DT = 1e-3
"""Reference step and sample interval (s)."""
TOL = 1e-6
"""Relative parameter error that counts as converged (time and iterations to tolerance)."""
FD_EPS = np.finfo(np.float64).eps ** 0.5
"""mujoco.minimize's finite-difference step (times max(1, |x|))."""

# ------------------------------------------------------------------------------------------
# models
# ------------------------------------------------------------------------------------------

ARM_XML = """
<mujoco model="arm3">
  <compiler angle="radian"/>
  <option timestep="{dt}" integrator="Euler" gravity="0 0 -9.81">
    <flag eulerdamp="disable"/>
  </option>
  <worldbody>
    <body name="link1" pos="0 0 1">
      <joint name="j1" type="hinge" axis="0 1 0" armature="{armature}" damping="{damping}"/>
      <inertial pos="0 0 -0.15" mass="1.0" diaginertia="0.008 0.008 0.001"/>
      <geom type="capsule" fromto="0 0 0 0 0 -0.3" size="0.03" contype="0" conaffinity="0"/>
      <body name="link2" pos="0 0 -0.3">
        <joint name="j2" type="hinge" axis="0 1 0" armature="{armature}" damping="{damping}"/>
        <inertial pos="0 0 -0.125" mass="{mass2}" diaginertia="0.005 0.005 0.0008"/>
        <geom type="capsule" fromto="0 0 0 0 0 -0.25" size="0.025" contype="0"
              conaffinity="0"/>
        <body name="link3" pos="0 0 -0.25">
          <joint name="j3" type="hinge" axis="0 1 0" armature="{armature}"
                 damping="{damping}"/>
          <inertial pos="0 0 -0.1" mass="{mass3}" diaginertia="0.002 0.002 0.0004"/>
          <geom type="capsule" fromto="0 0 0 0 0 -0.2" size="0.02" contype="0"
                conaffinity="0"/>
        </body>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor name="m1" joint="j1"/>
    <motor name="m2" joint="j2"/>
    <motor name="m3" joint="j3"/>
  </actuator>
</mujoco>
"""
ARM_TRUTH = {"mass:link2": 0.8, "joint_damping": 0.15, "armature": 0.02, "mass:link3": 0.5}
ARM_START = {"mass:link2": 2.0, "joint_damping": 0.5, "armature": 2.0, "mass:link3": 0.5}
"""Starting value of each parameter as a multiple of its truth."""
ARM_ORDER = ("mass:link2", "joint_damping", "armature", "mass:link3")
ARM_JOINTS = ("j1", "j2", "j3")
ARM_TORQUE = np.array([3.0, 1.5, 0.6])
"""Peak torque scale (N m) of each joint's sum of three sines."""

BOX_XML = """
<mujoco model="box_drop">
  <option timestep="{dt}" integrator="Euler" gravity="0 0 -9.81"/>
  <worldbody>
    <geom name="floor" type="plane" size="2 2 0.1" solref="{tc} {dr}"/>
    <body name="box" pos="0 0 0.2">
      <freejoint name="box_free"/>
      <geom name="box_geom" type="box" size="0.1 0.08 0.05" mass="{mass}" solref="{tc} {dr}"/>
    </body>
  </worldbody>
</mujoco>
"""
BOX_MASS = 1.0
SOLREF_TRUTH = (0.01, 0.3)
SOLREF_STARTS = {"drop_tc2x_dr05x": (0.02, 0.15), "drop_tc2x_dr2x": (0.02, 0.6)}
"""The drop's two starting solrefs: (2x, 0.5x) keeps MuJoCo's ω = 1/(timeconst·dampratio)
and halves the damping; (2x, 2x) lowers ω fourfold."""
DROP_GAP = 0.06
"""Height (m) of the box's lowest corner above the floor at release."""


def arm_xml(values: dict | None = None) -> str:
    v = {**ARM_TRUTH, **(values or {})}
    return ARM_XML.format(dt=DT, armature=v["armature"], damping=v["joint_damping"],
                          mass2=v["mass:link2"], mass3=v["mass:link3"])


def box_xml(solref=SOLREF_TRUTH) -> str:
    return BOX_XML.format(dt=DT, tc=solref[0], dr=solref[1], mass=BOX_MASS)


def equivalent_spring(solref, mass=BOX_MASS, points=4):
    """The per-point spring-damper (K N/m, D N s/m) with MuJoCo's reference dynamics'
    natural frequency ω = 1/(timeconst·dampratio) and damping ratio ζ = dampratio for
    ``mass`` on ``points`` contacts (MuJoCo's impedance d ≈ 0.9–0.95 ignored)."""
    tc, dr = solref
    w = 1.0 / (tc * dr)
    return mass * w * w / points, mass * 2.0 * dr * w / points


# ------------------------------------------------------------------------------------------
# references (MuJoCo C)
# ------------------------------------------------------------------------------------------


def arm_excitation(n: int, seed: int):
    """Start pose (3,) and commands (n + 1, 3): per joint three sines of 0.5–5 Hz."""
    rng = np.random.default_rng(seed)
    t = np.arange(n + 1) * DT
    ctrl = np.zeros((n + 1, 3))
    for j in range(3):
        for f in rng.uniform(0.5, 5.0, size=3):
            ctrl[:, j] += ARM_TORQUE[j] / 3 * np.sin(2 * np.pi * f * t + rng.uniform(0, 2 * np.pi))
    return rng.uniform(-0.4, 0.4, size=3), ctrl


def mujoco_reference(xml: str, q0, v0, ctrl, n: int):
    """MuJoCo C's trajectory: qpos (n + 1, nq), qvel (n + 1, nv) from (q0, v0), ctrl[i]
    held over step i."""
    m = mujoco.MjModel.from_xml_string(xml)
    d = mujoco.MjData(m)
    d.qpos[:], d.qvel[:] = q0, v0
    qpos, qvel = [d.qpos.copy()], [d.qvel.copy()]
    for i in range(n):
        if m.nu:
            d.ctrl[:] = ctrl[i]
        mujoco.mj_step(m, d)
        qpos.append(d.qpos.copy())
        qvel.append(d.qvel.copy())
    return np.asarray(qpos), np.asarray(qvel)


def box_start():
    """The box lying on its side (body x axis rotated 90° about world x) and yawed 0.5 rad,
    DROP_GAP above the floor, at rest: it lands flat and bounces vertically. On its side
    every quaternion component stays away from zero (sysid divides each observed column by
    its norm over the window; a box resting on its bottom face has qx = qy = 0, and the
    round-off of a restarted window, so divided, makes sysid's residual at the truth 0.1)."""
    def quat(axis, angle):
        axis = np.asarray(axis, float) / np.linalg.norm(axis)
        return np.concatenate([[np.cos(angle / 2)], np.sin(angle / 2) * axis])

    q = np.zeros(4)
    mujoco.mju_mulQuat(q, quat([0, 0, 1], 0.5), quat([1, 0, 0], np.pi / 2))
    return np.concatenate([[0.3, 0.2, 0.08 + DROP_GAP], q]), np.zeros(6)


# ------------------------------------------------------------------------------------------
# mujoco.sysid side
# ------------------------------------------------------------------------------------------


def sysid_module():
    from mujoco import sysid

    if not hasattr(sysid, "optimize"):
        raise RuntimeError("mujoco.sysid needs its extra dependencies: pip install "
                           "'mujoco[sysid]'")
    return sysid


def sysid_param_modifiers(spec0_model):
    """Modifiers writing each of our parameter names into an MjSpec (the arm), all joints
    at once for the joint parameters and the inertia scaled with the mass."""
    def joint_attr(attr):
        def mod(spec, p):
            for j in ARM_JOINTS:
                if attr == "damping":
                    d = np.array(spec.joint(j).damping, float)
                    d[0] = float(p.value[0])
                    spec.joint(j).damping = d
                else:
                    spec.joint(j).armature = float(p.value[0])
        return mod

    def mass(body):
        m0 = float(spec0_model.body(body).mass[0])
        inertia0 = np.array(spec0_model.body(body).inertia, float)

        def mod(spec, p):
            b = spec.body(body)
            m = float(p.value[0])
            b.mass = m
            b.inertia = inertia0 * (m / m0)
        return mod

    return {"mass:link2": mass("link2"), "mass:link3": mass("link3"),
            "joint_damping": joint_attr("damping"), "armature": joint_attr("armature")}


def sysid_windows(sysid, model, refs, W: int, obs):
    """Initial states, commands and observed positions of the windows of every reference,
    exactly the windows jaxsim's fit uses (starts every W samples, W samples compared)."""
    inits, ctrls, sens = [], [], []
    tw = np.arange(W + 1) * DT
    for ref in refs:
        T = len(ref.time)
        for s in range(0, T - W, W):
            inits.append(sysid.create_initial_state(model, ref.qpos[s], ref.qvel[s]))
            u = (np.zeros((W + 1, 0)) if ref.ctrl is None else ref.ctrl[s:s + W + 1])
            ctrls.append(sysid.TimeSeries(tw.copy(), np.array(u, float)))
            sens.append(sysid.TimeSeries.from_names(tw[1:].copy(), ref.qpos[s + 1:s + W + 1].copy(),
                                                    model, names=obs))
    return inits, ctrls, sens


@contextlib.contextmanager
def quiet_absl():
    """sysid warns once per window that its observations are states, not sensors."""
    lg = logging.getLogger("absl")
    old = lg.level
    lg.setLevel(logging.ERROR)
    try:
        yield
    finally:
        lg.setLevel(old)


class SysidCase:
    """The sysid problem of a configuration: spec, ParameterDict, windows, residual."""

    def __init__(self, sysid, xml, refs, W, obs, names, truth, start, lo, hi, modifiers):
        self.sysid, self.names = sysid, tuple(names)
        self.spec = mujoco.MjSpec.from_string(xml)
        model = self.spec.compile()
        inits, ctrls, sens = sysid_windows(sysid, model, refs, W, obs)
        self.n_windows = len(inits)
        with quiet_absl():
            self.ms = sysid.ModelSequences("case", self.spec, [f"w{i}" for i in range(len(inits))],
                                           inits, ctrls, sens, allow_missing_sensors=True)
        self.truth = np.concatenate([np.atleast_1d(truth[n]) for n in names]).astype(float)
        self.start = np.concatenate([np.atleast_1d(start[n]) for n in names]).astype(float)
        params = sysid.ParameterDict()
        for n in names:
            params.add(sysid.Parameter(n, truth[n], lo[n], hi[n], modifier=modifiers[n]))
        self.params = params
        self.residual_fn = sysid.build_residual_fn(models_sequences=[self.ms])

    def fresh_params(self):
        p = self.params.copy()
        p.update_from_vector(self.start.copy())
        return p

    def residual(self, x):
        p = self.params.copy()
        r, _, _ = self.residual_fn(np.asarray(x, float), p)
        return np.concatenate(r)

    def rollout_micro(self, x) -> dict:
        """The parts of one residual evaluation: building the model as sysid's residual
        does once per window and column (the modifiers applied to its spec, compiled), and
        MuJoCo C's rollout of every window in one ``mujoco.rollout`` call on
        ``os.cpu_count()`` threads (sysid's residual calls it once per window)."""
        p = self.params.copy()
        p.update_from_vector(np.asarray(x, float))

        def build():
            self.sysid.apply_param_modifiers(p, self.spec)

        model = self.model_at(x)
        rolls = self.ms.measured_rollout
        init = np.stack([r.initial_state for r in rolls])
        u = np.stack([r.control.data[:-1] for r in rolls])
        datas = [mujoco.MjData(model) for _ in range(os.cpu_count() or 1)]

        def roll():
            mujoco.rollout.rollout([model] * len(rolls), datas, init, u)

        return {"model_build": median_time(build),
                "mujoco_rollout_all_windows": median_time(roll)}

    def model_at(self, x):
        p = self.params.copy()
        p.update_from_vector(np.asarray(x, float))
        return self.sysid.apply_param_modifiers(p, self.spec.copy())


def run_sysid(case: SysidCase, iterations: int) -> dict:
    """One ``sysid.optimize`` (default backend) from the start values; counts every residual
    call (finite-difference calls have several columns, or one column at exactly
    FD_EPS·max(1, |x|) from the previous call's point)."""
    sysid = case.sysid
    calls = []

    def counted(x, p, **kw):
        t0 = time.perf_counter()
        out = case.residual_fn(x, p, **kw)
        calls.append((np.array(x, float), t0, time.perf_counter()))
        return out

    params = case.fresh_params()
    buf = io.StringIO()
    t0 = time.perf_counter()
    with contextlib.redirect_stdout(buf):
        opt, res = sysid.optimize(params, counted, verbose=False, max_iters=iterations)
    wall = time.perf_counter() - t0
    x = opt.as_vector()
    t1 = time.perf_counter()
    r_star, _, _ = case.residual_fn(x, opt.copy())
    _, ci = sysid.calculate_intervals(r_star, res.jac)
    t_int = time.perf_counter() - t1

    fd, trial_points, trial_end = 0, [], []
    prev = None
    for xc, s, e in calls:
        x2 = xc.reshape(len(case.start), -1)
        is_fd = x2.shape[1] > 1 or (prev is not None and np.allclose(
            np.abs(x2[:, 0] - prev), FD_EPS * np.maximum(1.0, np.abs(prev)), rtol=1e-6, atol=0))
        if is_fd:
            fd += 1
        else:
            prev = x2[:, 0]
            trial_points.append(x2[:, 0])
            trial_end.append(e - t0)
    columns = sum(c[0].reshape(len(case.start), -1).shape[1] for c in calls)
    candidates = np.asarray(res.extras.get("candidate", []), float)
    tail = [ln for ln in buf.getvalue().splitlines() if ln.startswith("Terminated")]
    out = {"x": x.tolist(), "wall_s": wall, "intervals_s": t_int,
           "iterations": max(len(candidates) - 1, 0),
           "objective": [float(v) for v in res.extras.get("objective", [])],
           "params_per_iteration": candidates.tolist(),
           "residual_calls": len(calls), "residual_columns": columns,
           "fd_jacobian_calls": fd, "trial_calls": len(calls) - fd,
           "window_rollouts": columns * case.n_windows,
           "time_in_residual_s": float(sum(e - s for _, s, e in calls)),
           "ci95": ci.tolist(), "termination": tail[-1] if tail else None}
    if case.truth is not None:
        err = lambda v: float(np.max(np.abs(np.asarray(v) / case.truth - 1.0)))
        out["param_rel_error"] = (np.abs(x / case.truth - 1.0)).tolist()
        out["max_rel_error"] = err(x)
        hit = [k for k, v in enumerate(candidates) if err(v) < TOL]
        out["iterations_to_tol"] = hit[0] if hit else None
        hit_t = [t for v, t in zip(trial_points, trial_end) if err(v) < TOL]
        out["time_to_tol_s"] = hit_t[0] if hit_t else None
    return out


def mujoco_trajectory(model, ref):
    """MuJoCo C's whole trajectory (qpos (T, nq)) of ``ref`` from its first sample."""
    data = mujoco.MjData(model)
    st = np.empty(mujoco.mj_stateSize(model, mujoco.mjtState.mjSTATE_FULLPHYSICS.value))
    data.qpos[:], data.qvel[:] = ref.qpos[0], ref.qvel[0]
    mujoco.mj_getState(model, data, st, mujoco.mjtState.mjSTATE_FULLPHYSICS.value)
    n = len(ref.time) - 1
    u = np.zeros((n, 0)) if ref.ctrl is None else ref.ctrl[:-1]
    state, _ = mujoco.rollout.rollout(model, data, st, u)
    q = np.asarray(state)[0, :, 1:1 + model.nq]
    return np.concatenate([ref.qpos[:1], q], 0)


# ------------------------------------------------------------------------------------------
# jaxsim side
# ------------------------------------------------------------------------------------------


def lbfgs_leaf_indices(x0) -> dict:
    """Indices, among the L-BFGS state's leaves (as ``tune.optimise`` checkpoints them), of
    the line search's step count and of its accepted step size."""
    from jaxsim import tune

    state = tune.make_optimizer("lbfgs", 1.0).init(jnp.asarray(x0))
    out = {}
    for i, (path, _) in enumerate(jax.tree_util.tree_flatten_with_path(state)[0]):
        key = jax.tree_util.keystr(path)
        for name in ("num_linesearch_steps", "learning_rate"):
            if key.endswith(f".{name}"):
                out[name] = i
    if len(out) != 2:
        raise RuntimeError(f"the L-BFGS state has no line-search step count/size: {out}")
    return out


def run_ours_lbfgs(problem, iterations: int, definition: dict, truth_log=None) -> dict:
    """One ``tune.optimise`` (L-BFGS, lr 1.0) with a per-iteration clock (module docstring)."""
    from jaxsim import tune

    leaf = lbfgs_leaf_indices(problem.x0)
    out_dir = Path(tempfile.mkdtemp(prefix="id-vs-sysid-"))
    ck = out_dir / tune.CHECKPOINT
    calls = []

    def value_and_grad(x):
        t0 = time.perf_counter()
        v, g = problem.value_and_grad(x)
        v, g = float(v), np.asarray(g, np.float64)
        t1 = time.perf_counter()
        ls = None
        if ck.is_file():
            with np.load(ck) as f:
                ls = (int(f[f"opt_{leaf['num_linesearch_steps']}"]),
                      float(f[f"opt_{leaf['learning_rate']}"]))
        calls.append((t0, t1, time.perf_counter(), ls))
        return v, g

    timed = dataclasses.replace(problem, value_and_grad=value_and_grad)
    t0 = time.perf_counter()
    try:
        hist = tune.optimise(timed, optimizer="lbfgs", iterations=iterations, lr=1.0,
                             out_dir=out_dir, definition=definition, progress=False)
    finally:
        loop = time.perf_counter() - t0
        shutil.rmtree(out_dir, ignore_errors=True)
    c = np.asarray([(s, e, q) for s, e, q, _ in calls])
    vg = c[:, 1] - c[:, 0]
    ls = np.asarray([calls[k + 1][3][0] for k in range(iterations)], float)
    step = [calls[k + 1][3][1] for k in range(iterations)]
    upd = np.asarray([c[k + 1, 0] - c[k, 2] for k in range(iterations)])
    steady = upd[2:] / np.maximum(ls[2:], 1.0)
    per_step = float(np.median(steady)) if len(steady) else float(np.median(vg))
    upd_clean = upd.copy()
    upd_clean[:2] = np.maximum(ls[:2], 1.0) * per_step
    iter_clean = vg[:iterations] + upd_clean
    wall = float(np.sum(iter_clean) + vg[iterations])
    xs = np.asarray(hist.xs)
    out = {"x": np.exp(hist.x).tolist(), "loop_s": loop, "wall_s": wall,
           "compile_s": float(np.sum(upd[:2] - upd_clean[:2])),
           "iterations": int(hist.iterations), "losses": hist.losses.tolist(),
           "grad_norms": hist.grad_norms.tolist(), "params_per_iteration": np.exp(xs).tolist(),
           "iteration_s": iter_clean.tolist(), "update_s_raw": upd.tolist(),
           "value_and_grad_s": vg.tolist(), "linesearch_steps": ls.astype(int).tolist(),
           "step_sizes": step,
           "jacobian_evals": int(iterations + 1 + np.sum(ls)),
           "checkpoint_reads_s": float(np.sum(c[:, 2] - c[:, 1]))}
    if truth_log is not None:
        rel = np.abs(np.exp(xs - truth_log) - 1.0)
        hit = np.flatnonzero(rel.max(axis=1) < TOL)
        out["param_rel_error"] = rel[-1].tolist()
        out["max_rel_error"] = float(rel[-1].max())
        out["iterations_to_tol"] = int(hit[0]) if len(hit) else None
        out["time_to_tol_s"] = (float(np.sum(iter_clean[:hit[0]])) if len(hit) else None)
    return out


def run_ours(problem, iterations: int, definition: dict, truth_log=None) -> dict:
    """One ``tune.optimise`` with ``optimizer="lm"`` (compiled beforehand), every residual
    and Jacobian evaluation timestamped."""
    from jaxsim import tune

    ls = problem.least_squares
    calls = []

    def timed(fn, kind):
        def call(x):
            t0 = time.perf_counter()
            out = jax.block_until_ready(fn(x))
            calls.append((kind, np.asarray(x, np.float64).copy(), t0, time.perf_counter()))
            return out
        return call

    timed_ls = dataclasses.replace(ls, residual=timed(ls.residual, "res"),
                                   residual_and_jacobian=timed(ls.residual_and_jacobian, "jac"))
    out_dir = Path(tempfile.mkdtemp(prefix="id-vs-sysid-"))
    t0 = time.perf_counter()
    try:
        hist = tune.optimise(dataclasses.replace(problem, least_squares=timed_ls),
                             optimizer="lm", iterations=iterations, lr=1.0, out_dir=out_dir,
                             definition=definition, progress=False)
    finally:
        wall = time.perf_counter() - t0
        shutil.rmtree(out_dir, ignore_errors=True)
    out = {"x": np.exp(hist.x).tolist(), "wall_s": wall, "iterations": int(hist.iterations),
           "converged": bool(hist.converged), "losses": hist.losses.tolist(),
           "params_per_iteration": np.exp(np.asarray(hist.xs)).tolist(),
           "residual_evals": sum(k == "res" for k, *_ in calls),
           "jacobian_evals": sum(k == "jac" for k, *_ in calls),
           "time_in_residual_s": float(sum(e - s for k, _, s, e in calls if k == "res")),
           "time_in_jacobian_s": float(sum(e - s for k, _, s, e in calls if k == "jac"))}
    if truth_log is not None:
        err = lambda v: float(np.max(np.abs(np.exp(np.asarray(v) - truth_log) - 1.0)))
        out["param_rel_error"] = np.abs(np.exp(hist.x - truth_log) - 1.0).tolist()
        out["max_rel_error"] = err(hist.x)
        hit = [k for k, v in enumerate(hist.xs) if err(v) < TOL]
        out["iterations_to_tol"] = hit[0] if hit else None
        hit_t = [e - t0 for _, v, _, e in calls if err(v) < TOL]
        out["time_to_tol_s"] = hit_t[0] if hit_t else None
    return out


def run_ours_lm(res_j, jac_j, x0, sigma, iterations: int, truth_log=None) -> dict:
    """Our residual (divided by σ, as in our loss) and exact Jacobian in the
    Levenberg–Marquardt sysid uses (``mujoco.minimize.least_squares``, its defaults)."""
    calls = {"res": [], "jac": []}
    t_start = [0.0]

    def residual(x):
        x = np.asarray(x, float).reshape(len(x0), -1)
        t0 = time.perf_counter()
        r = np.stack([np.asarray(res_j(jnp.asarray(x[:, i]))) / sigma
                      for i in range(x.shape[1])], 1)
        calls["res"].append((x[:, 0].copy(), t0, time.perf_counter()))
        return r

    def jacobian(x, r):
        t0 = time.perf_counter()
        J = np.asarray(jac_j(jnp.asarray(np.asarray(x, float).ravel()))) / sigma
        calls["jac"].append((t0, time.perf_counter()))
        return J

    buf = io.StringIO()
    t0 = time.perf_counter()
    t_start[0] = t0
    with contextlib.redirect_stdout(buf):
        x, trace = minimize.least_squares(np.asarray(x0, float), residual, jacobian=jacobian,
                                          max_iter=iterations)
    wall = time.perf_counter() - t0
    cand = np.asarray([np.ravel(t.candidate) for t in trace])
    tail = [ln for ln in buf.getvalue().splitlines() if ln.startswith("Terminated")]
    out = {"x": np.exp(x).tolist(), "wall_s": wall, "iterations": max(len(trace) - 1, 0),
           "objective": [float(t.objective) for t in trace],
           "params_per_iteration": np.exp(cand).tolist(),
           "residual_evals": len(calls["res"]), "jacobian_evals": len(calls["jac"]),
           "time_in_residual_s": float(sum(e - s for _, s, e in calls["res"])),
           "time_in_jacobian_s": float(sum(e - s for s, e in calls["jac"])),
           "termination": tail[-1] if tail else None}
    if truth_log is not None:
        err = lambda v: float(np.max(np.abs(np.exp(np.asarray(v) - truth_log) - 1.0)))
        out["param_rel_error"] = np.abs(np.exp(x - truth_log) - 1.0).tolist()
        out["max_rel_error"] = err(x)
        hit = [k for k, v in enumerate(cand) if err(v) < TOL]
        out["iterations_to_tol"] = hit[0] if hit else None
        hit_t = [e - t0 for v, _, e in calls["res"] if err(v) < TOL]
        out["time_to_tol_s"] = hit_t[0] if hit_t else None
    return out


def median_time(fn, reps: int = 5) -> dict:
    ts = []
    for _ in range(reps):
        t0 = time.perf_counter()
        jax.block_until_ready(fn())
        ts.append(time.perf_counter() - t0)
    return {"median_s": float(np.median(ts)), "all_s": ts}


# ------------------------------------------------------------------------------------------
# one configuration, both tools
# ------------------------------------------------------------------------------------------


def fit_configuration(cfg: dict, refs, sys_case: SysidCase, settings, names, x0_ours,
                      truth_log, args, traj_error) -> dict:
    """Every tool's repeats, intervals, micro-timings and whole-trajectory errors."""
    from jaxsim import identify

    rec = {"config": cfg, "windows": sys_case.n_windows, "loadavg_before": os.getloadavg()}
    # --- sysid
    x_sys0 = sys_case.start
    r_truth = sys_case.residual(sys_case.truth) if sys_case.truth is not None else None
    rec["sysid_residual_at_truth_max"] = (None if r_truth is None
                                          else float(np.max(np.abs(r_truth))))
    rec["sysid_micro"] = {
        "residual": median_time(lambda: sys_case.residual(x_sys0.reshape(-1, 1))),
        "fd_jacobian": median_time(lambda: sys_case.residual(
            x_sys0[:, None] + FD_EPS * np.diag(np.maximum(1, np.abs(x_sys0))))),
        **sys_case.rollout_micro(x_sys0)}
    rec["sysid"] = [run_sysid(sys_case, args.iterations) for _ in range(args.repeats)]
    # --- ours
    setup = identify.setup_fit(refs[0], names, settings)
    problem = identify.make_problem(setup, refs, x0_ours)
    t0 = time.perf_counter()
    jax.block_until_ready(problem.value_and_grad(jnp.asarray(x0_ours)))
    first = time.perf_counter() - t0
    vg = median_time(lambda: problem.value_and_grad(jnp.asarray(x0_ours)))
    rec["ours_value_and_grad_compile_s"] = first - vg["median_s"]
    definition = {"experiment": "identification_vs_mujoco_sysid", "config": cfg["name"],
                  "names": list(names)}
    rec["ours_lbfgs"] = [run_ours_lbfgs(problem, args.iterations, definition, truth_log)
                         for _ in range(args.repeats)]
    ls = problem.least_squares
    t0 = time.perf_counter()
    jax.block_until_ready(ls.residual(jnp.asarray(x0_ours)))
    jax.block_until_ready(ls.residual_and_jacobian(jnp.asarray(x0_ours)))
    rec["ours_lm_compile_s"] = time.perf_counter() - t0
    rec["ours"] = [run_ours(problem, args.iterations, {**definition, "optimizer": "lm"},
                            truth_log) for _ in range(args.repeats)]
    t0 = time.perf_counter()
    unc = identify.uncertainty(setup, refs, np.log(rec["ours"][-1]["x"]),
                               ls.residual_and_jacobian)
    rec["ours_uncertainty"] = {**unc, "wall_s_incl_compile": time.perf_counter() - t0}
    # --- ours in sysid's Levenberg-Marquardt
    residual = identify.residual_fn(setup, refs)
    res_j, jac_j = jax.jit(residual), jax.jit(jax.jacfwd(residual))
    xj = jnp.asarray(x0_ours)
    t0 = time.perf_counter()
    jax.block_until_ready(res_j(xj))
    t1 = time.perf_counter()
    jax.block_until_ready(jac_j(xj))
    t2 = time.perf_counter()
    micro = {"residual": median_time(lambda: res_j(xj)), "jacobian": median_time(lambda: jac_j(xj)),
             "value_and_grad": vg}
    micro["residual_compile_s"] = (t1 - t0) - micro["residual"]["median_s"]
    micro["jacobian_compile_s"] = (t2 - t1) - micro["jacobian"]["median_s"]
    rec["ours_micro"] = micro
    rec["ours_lm"] = [run_ours_lm(res_j, jac_j, x0_ours, identify.SIGMA, args.iterations,
                                  truth_log) for _ in range(args.repeats)]
    rec["trajectory_error"] = traj_error(setup, rec)
    rec["loadavg_after"] = os.getloadavg()
    return rec


def arm_configurations(quick: bool, n_traj_max: int):
    if quick:
        return [{"name": "quick_p2_n1", "p": 2, "n_traj": 1, "noise": 0.0}]
    cfgs = [{"name": f"p{p}_n1", "p": p, "n_traj": 1, "noise": 0.0} for p in (1, 2, 3, 4)]
    cfgs += [{"name": f"p3_n{n}", "p": 3, "n_traj": n, "noise": 0.0}
             for n in (2, 4, 8) if n <= n_traj_max]
    cfgs.append({"name": "p3_n1_noisy", "p": 3, "n_traj": 1, "noise": 1e-3})
    return cfgs


def arm_case(args, sysid, emit) -> None:
    from jaxsim import identify, recording
    from jaxsim.load import load_mjmodel_from_xml_string

    xml = arm_xml()
    loaded = load_mjmodel_from_xml_string(xml)
    model0 = mujoco.MjModel.from_xml_string(xml)
    mods = sysid_param_modifiers(model0)
    n = round(args.duration / DT)
    W = round(args.window / DT)
    clean = []
    for i in range(max(c["n_traj"] for c in arm_configurations(args.quick, args.max_traj))):
        q0, ctrl = arm_excitation(n, seed=100 + i)
        qpos, qvel = mujoco_reference(xml, q0, np.zeros(3), ctrl, n)
        clean.append((qpos, qvel, ctrl))
    settings = identify.FitSettings(integrator="euler", max_dt=DT, window=args.window)
    whole = dataclasses.replace(settings, window=float("inf"))
    for cfg in arm_configurations(args.quick, args.max_traj):
        names = ARM_ORDER[:cfg["p"]]
        rng = np.random.default_rng(7)
        refs = []
        for i, (qpos, qvel, ctrl) in enumerate(clean[:cfg["n_traj"]]):
            q = qpos + cfg["noise"] * rng.normal(size=qpos.shape) if cfg["noise"] else qpos
            refs.append(recording.Recording(loaded, np.arange(n + 1) * DT, q, qvel, ctrl=ctrl,
                                           contact_force=None, source=f"mujoco:arm:{i}"))
        truth = {k: ARM_TRUTH[k] for k in names}
        start = {k: ARM_TRUTH[k] * ARM_START[k] for k in names}
        lo = {k: 0.1 * ARM_TRUTH[k] for k in names}
        hi = {k: 10.0 * ARM_TRUTH[k] for k in names}
        sys_case = SysidCase(sysid, xml, refs, W, [f"{j}_qpos" for j in ARM_JOINTS], names,
                             truth, start, lo, hi, mods)
        truth_log = np.log([truth[k] for k in names])
        x0 = np.log([start[k] for k in names])
        noisy = bool(cfg["noise"])
        clean_refs = [recording.Recording(loaded, r.time, c[0], c[1], ctrl=c[2],
                                         contact_force=None, source=r.source)
                      for r, c in zip(refs, clean)]

        def traj_error(setup, rec, names=names, clean_refs=clean_refs, sys_case=sys_case,
                       x0=x0, truth_log=truth_log):
            """Joint RMS (rad) of whole-trajectory single shooting from each noise-free
            reference's first sample, over all its later samples and all references of
            the configuration."""
            single = identify.setup_fit(clean_refs[0], names, whole)
            r_fn = jax.jit(identify.residual_fn(single, clean_refs))
            ours = lambda x: float(np.sqrt(np.mean(np.asarray(r_fn(jnp.asarray(np.log(x))))
                                                   ** 2)) / identify.ANGLE_LENGTH)

            def mj(x):
                m = sys_case.model_at(x)
                h = np.asarray(single.hinge_q)
                e = [mujoco_trajectory(m, r)[1:, h] - r.qpos[1:, h] for r in clean_refs]
                return float(np.sqrt(np.mean(np.concatenate(e) ** 2)))

            return {"measure": "joint RMS (rad), single shooting over every whole trajectory",
                    "start": {"ours": ours(np.exp(x0)), "mujoco": mj(sys_case.start)},
                    "truth": {"ours": ours(np.exp(truth_log)), "mujoco": mj(sys_case.truth)},
                    "sysid": mj(rec["sysid"][-1]["x"]),
                    "ours": ours(rec["ours"][-1]["x"]),
                    "ours_lbfgs": ours(rec["ours_lbfgs"][-1]["x"]),
                    "ours_lm": ours(rec["ours_lm"][-1]["x"])}

        print(f"[arm {cfg['name']}] {len(refs)} trajectories, {sys_case.n_windows} windows, "
              f"fitting {', '.join(names)}", flush=True)
        rec = fit_configuration(cfg, refs, sys_case, settings, names, x0,
                                None if noisy else truth_log, args, traj_error)
        rec.update(names=list(names), truth=truth, start=start)
        if noisy:
            rec["noisy_fit"] = noisy_summary(rec, names, truth)
        summarize(rec)
        emit(rec)


def noisy_summary(rec, names, truth) -> dict:
    """Each tool's fitted values, errors and 95 % intervals on the noisy references."""
    t = np.array([truth[k] for k in names])
    out = {}
    for tool, ci in (("sysid", rec["sysid"][-1]["ci95"]),
                     ("ours", [rec["ours_uncertainty"]["ci95_gauss_newton"][k] for k in names])):
        x = np.asarray(rec[tool][-1]["x"])
        out[tool] = {"x": x.tolist(), "rel_error": (x / t - 1).tolist(), "ci95": list(ci),
                     "truth_within_ci95": (np.abs(x - t) <= np.asarray(ci)).tolist()}
    for tool in ("ours_lbfgs", "ours_lm"):
        x = np.asarray(rec[tool][-1]["x"])
        out[tool] = {"x": x.tolist(), "rel_error": (x / t - 1).tolist()}
    return out


def drop_case(args, sysid, emit) -> None:
    from jaxsim import identify, recording
    from jaxsim.load import load_mjmodel_from_xml_string

    xml = box_xml()
    loaded = load_mjmodel_from_xml_string(xml)
    n = round(args.drop_duration / DT)
    W = round(identify.DEFAULT_WINDOW / DT)
    q0, v0 = box_start()
    qpos, qvel = mujoco_reference(xml, q0, v0, None, n)
    ref = recording.Recording(loaded, np.arange(n + 1) * DT, qpos, qvel, ctrl=None,
                             contact_force=None, source="mujoco:box_drop")

    def solref_mod(spec, p):
        for g in ("floor", "box_geom"):
            spec.geom(g).solref = np.array(p.value, float)

    names = ("stiffness", "damping")
    settings = identify.FitSettings()  # the fit's defaults (RK4, 0.25 ms, 50 ms windows)
    for cname, solref0 in SOLREF_STARTS.items():
        sys_case = SysidCase(sysid, xml, [ref], W, ["box_qpos"], ["solref"],
                             {"solref": np.array(SOLREF_TRUTH)}, {"solref": np.array(solref0)},
                             {"solref": np.array([0.002, 0.05])},
                             {"solref": np.array([0.1, 2.0])}, {"solref": solref_mod})
        start = dict(zip(names, equivalent_spring(solref0)))
        x0 = np.log([start[k] for k in names])

        def traj_error(setup, rec, sys_case=sys_case, start=start):
            def mj(x):
                return pose_errors(mujoco_trajectory(sys_case.model_at(x), ref), qpos)

            def ours(values):
                arr = identify.simulate_recording(setup, ref, values)
                return {**pose_errors(arr["qpos"], qpos),
                        **identify.mismatch(setup, ref, arr)}

            return {"measure": "box-centre position RMS (m) and orientation RMS (rad) over "
                               "the whole drop, simulated from its first sample",
                    "start": {"ours": ours(start), "mujoco": mj(sys_case.start)},
                    "truth": {"mujoco": mj(sys_case.truth)},
                    "sysid": mj(rec["sysid"][-1]["x"]),
                    "ours": ours(dict(zip(names, rec["ours"][-1]["x"]))),
                    "ours_lbfgs": ours(dict(zip(names, rec["ours_lbfgs"][-1]["x"]))),
                    "ours_lm": ours(dict(zip(names, rec["ours_lm"][-1]["x"])))}

        cfg = {"name": cname, "p": 2, "n_traj": 1, "noise": 0.0}
        print(f"[{cname}] {sys_case.n_windows} windows; sysid fits solref from {solref0}, "
              f"ours stiffness, damping from {start}", flush=True)
        rec = fit_configuration(cfg, [ref], sys_case, settings, names, x0, None, args,
                                traj_error)
        rec.update(sysid_names=["solref"], sysid_truth=list(SOLREF_TRUTH),
                   sysid_start=list(solref0), names=list(names), start=start,
                   equivalent_spring_of_truth=dict(zip(names, equivalent_spring(SOLREF_TRUTH))),
                   drop={"gap_m": DROP_GAP, "duration_s": args.drop_duration,
                         "q0": q0.tolist()})
        summarize(rec)
        emit(rec)


def pose_errors(q, q_ref) -> dict:
    pos = np.sqrt(np.mean(np.sum((q[:, :3] - q_ref[:, :3]) ** 2, axis=1)))
    dots = np.clip(np.abs(np.sum(q[:, 3:7] * q_ref[:, 3:7], axis=1)), 0.0, 1.0)
    ang = 2 * np.arccos(dots)
    return {"position_rms_m": float(pos), "orientation_rms_rad": float(np.sqrt(np.mean(ang ** 2)))}


def summarize(rec) -> None:
    med = lambda tool, key: np.median([r[key] for r in rec[tool]])
    line = [f"  {rec['config']['name']}:"]
    for tool in ("sysid", "ours", "ours_lbfgs", "ours_lm"):
        err = rec[tool][-1].get("max_rel_error")
        line.append(f"{tool} {med(tool, 'wall_s'):.3g} s, {rec[tool][-1]['iterations']} it"
                    + ("" if err is None else f", err {err:.2g}"))
    print("; ".join(line), flush=True)


def source_state() -> dict:
    """The commit and the uncommitted changes to the library the run used."""
    import subprocess

    def git(*a):
        try:
            return subprocess.run(["git", *a], cwd=ROOT, capture_output=True, text=True,
                                  check=False).stdout.rstrip("\n")
        except OSError:
            return None

    return {"commit": (git("rev-parse", "HEAD") or "").strip(),
            "uncommitted_library_files": (git("status", "--porcelain", "jaxsim") or "").split("\n")}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", required=True, help="output directory")
    ap.add_argument("--quick", action="store_true",
                    help="smoke run: the arm, 2 parameters, one 0.3 s trajectory, 1 repeat")
    ap.add_argument("--repeats", type=int, default=None, help="repeats per tool (default 3)")
    ap.add_argument("--iterations", type=int, default=None,
                    help="iteration budget of every fit (default 30)")
    ap.add_argument("--cases", default=None, help="comma list of arm, drop (default both)")
    ap.add_argument("--max-traj", type=int, default=8,
                    help="largest number of reference trajectories (default 8)")
    args = ap.parse_args(argv)
    q = args.quick
    args.repeats = args.repeats or (1 if q else 3)
    args.iterations = args.iterations or (8 if q else 30)
    cases = (args.cases or ("arm" if q else "arm,drop")).split(",")
    if min(args.repeats, args.iterations) < 1 or args.iterations < 3:
        ap.error("--repeats must be >= 1 and --iterations >= 3")
    if set(cases) - {"arm", "drop"}:
        ap.error("--cases: use arm, drop")
    args.duration = 0.3 if q else 1.0
    args.window = 0.15 if q else 0.25
    args.drop_duration = 0.6
    sysid = sysid_module()
    cache = None
    if q:  # the smoke run reuses identical XLA programs (timings there mean nothing)
        cache = Path(tempfile.mkdtemp(prefix="id-vs-sysid-xla-"))
        jax.config.update("jax_compilation_cache_dir", str(cache))
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
        jax.config.update("jax_persistent_cache_min_entry_size_bytes", -1)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    result = {"experiment": "identification_vs_mujoco_sysid",
              "question": __doc__.split("\n\n")[0].replace("\n", " "),
              "command": "python -m experiments.identification_vs_mujoco_sysid "
                         + shlex.join(sys.argv[1:] if argv is None else list(argv)),
              "date": datetime.datetime.now().isoformat(timespec="seconds"),
              "environment": timing.environment(), "source": source_state(), "tol": TOL, "dt": DT,
              "settings": {"repeats": args.repeats, "iterations": args.iterations,
                           "arm_trajectory_s": args.duration, "arm_window_s": args.window,
                           "drop_s": args.drop_duration, "cases": cases},
              "arm_truth": ARM_TRUTH, "arm_start_factor": ARM_START}
    from jaxsim import tune

    t0 = time.perf_counter()

    def save(complete: bool):
        result["complete"] = complete
        result["total_s"] = time.perf_counter() - t0
        return tune.write_json(out / OUT_NAME, json.loads(json.dumps(result, default=_jsonable)))

    def emitter(case):
        result[case] = []

        def emit(rec):  # the JSON is rewritten after every configuration
            result[case].append(rec)
            save(False)
        return emit

    try:
        if "arm" in cases:
            arm_case(args, sysid, emitter("arm"))
        if "drop" in cases:
            drop_case(args, sysid, emitter("drop"))
    finally:
        if cache is not None:
            shutil.rmtree(cache, ignore_errors=True)
    print(f"wrote {save(True)}")
    return 0


def _jsonable(o):
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (np.floating, np.integer, np.bool_)):
        return o.item()
    raise TypeError(f"not JSON-able: {type(o)}")


if __name__ == "__main__":
    sys.exit(main())
