"""Model certification: our dynamics of *a user's* model against MuJoCo C, MJX and Pinocchio.

``jaxsim check MODEL`` draws random states (joints uniform within their limits, ±π where
unlimited; free bodies at a random pose with a random unit quaternion; velocities N(0, 1)),
evaluates mass matrix, bias and gravity forces, CoM Jacobians, CoM and forward kinematics
(with fixed tendons also tendon lengths, Jacobians and velocities, passive forces and
actuator moments, :data:`TENDON_QUANTITIES`, against MuJoCo C and MJX)
with jaxsim and with every available baseline, all in float64, and reports per quantity
the largest relative error ‖ours − theirs‖_F / max(‖theirs‖_F, 1e-9) over states and
baselines. ``--trajectory T`` adds a contact-free rollout compared step by step with
MuJoCo C (semi-implicit Euler; MuJoCo with ``mjDSBL_CONSTRAINT`` and ``eulerdamp`` off) and
MuJoCo C's RK4 (jaxsim ``rk4``: quaternion rates in the embedding) and MJX's RK4 (jaxsim
``rk4-mjx``: exponential-map stages); the two RK4 rules differ from each other by ~1e-7.

A model with actuators is also compared on actuation (:data:`ACTUATION_QUANTITIES`:
``actuator_force`` (nu,) and ``qfrc_actuator`` (nv,)) at the random states with random
controls and activations (:func:`random_controls`) against MuJoCo C and MJX (MJX does not
implement ``actearly``: a model with it is compared with MuJoCo C only), and
``--trajectory`` adds ``actuated_trajectory``: the same contact-free rollouts (and
baselines) under a random constant control within the ctrl ranges, with the activations
in the compared state (on a model with free or ball joints MuJoCo C's RK4 is left out,
see :func:`trajectory_errors`). Both trajectories use :data:`TRAJECTORY_TOLERANCE`.

A model with joint couplings (:mod:`jaxsim.coupling`) or loop-closing equalities
(:mod:`jaxsim.equality`: connect, weld, tendon) is also compared on them (residuals and
Jacobians against MuJoCo's ``efc_pos``/``efc_J`` equality rows, ``coupling_*`` and
``equality_*``, and the accelerations with all of them held exactly, ``coupled_qacc``,
against the saddle-point system built from MuJoCo's quantities:
:func:`jaxsim.baselines.mujoco_coupling_baseline`); its trajectory is compared with
:func:`jaxsim.baselines.mujoco_coupled_euler` (MuJoCo's dynamics, equalities exact), and
not with MJX, whose equality constraints are soft.

Needs ``jax_enable_x64`` (the CLI turns it on before anything else).
"""

from __future__ import annotations

import copy
import dataclasses
import functools

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from jaxsim import actuator, baselines, coupling, dynamics, equality, kinematics, tendon
from jaxsim.integrate import Scene, initial_state, rollout
from jaxsim.load import LoadedModel, keyframe_qpos
from jaxsim.model import from_mjmodel
from jaxsim.types import Model

QUANTITIES = ("mass_matrix", "bias_forces", "gravity_forces", "jacobian", "com", "fk")
TENDON_QUANTITIES = baselines.TENDON_KEYS
"""Compared too on a model with tendons (with MuJoCo C and MJX; ``actuator_moment`` only
with actuators)."""
ACTUATION_QUANTITIES = baselines.ACTUATION_KEYS
"""Compared too on a model with actuators (with MuJoCo C and MJX)."""
TRAJECTORY_QUANTITIES = ("trajectory", "actuated_trajectory")
DEFAULT_TOLERANCE = 1e-9
TRAJECTORY_TOLERANCE = 1e-8


def random_states(mjm: mujoco.MjModel, n: int, seed: int = 0):
    """``n`` random states (qpos (n, nq), qvel (n, nv)) in MuJoCo's layout (see module doc)."""
    rng = np.random.default_rng(seed)
    qpos = np.tile(mjm.qpos0, (n, 1))
    for j in range(mjm.njnt):
        a, t = mjm.jnt_qposadr[j], mjm.jnt_type[j]
        if t == mujoco.mjtJoint.mjJNT_FREE:
            qpos[:, a:a + 3] = rng.normal(size=(n, 3))
            quat = rng.normal(size=(n, 4))
            qpos[:, a + 3:a + 7] = quat / np.linalg.norm(quat, axis=1, keepdims=True)
        elif t == mujoco.mjtJoint.mjJNT_BALL:
            quat = rng.normal(size=(n, 4))
            qpos[:, a:a + 4] = quat / np.linalg.norm(quat, axis=1, keepdims=True)
        else:
            lo, hi = mjm.jnt_range[j] if mjm.jnt_limited[j] else (-np.pi, np.pi)
            qpos[:, a] = rng.uniform(lo, hi, size=n)
    return qpos, rng.normal(size=(n, mjm.nv))


def _widened(lo, hi, n, rng):
    """``n`` draws uniform on ``[lo, hi]`` widened by a fifth of its width on each side,
    or N(0, 1) where the range is unbounded."""
    if np.isfinite(lo) and np.isfinite(hi):
        w = hi - lo
        return rng.uniform(lo - 0.2 * w, hi + 0.2 * w, size=n)
    return rng.normal(size=n)


def random_controls(mjm: mujoco.MjModel, n: int, seed: int = 0):
    """``n`` random controls (n, nu) and activations (n, na): uniform over each limited
    ctrl (act) range widened by 20 % on both sides (so that the clamps act), N(0, 1) where
    unlimited. Drawn from their own stream of ``seed``."""
    rng = np.random.default_rng([seed, 1])
    ctrl = np.zeros((n, mjm.nu))
    act = np.zeros((n, mjm.na))
    for a in range(mjm.nu):
        lo, hi = mjm.actuator_ctrlrange[a] if mjm.actuator_ctrllimited[a] else (-np.inf, np.inf)
        ctrl[:, a] = _widened(lo, hi, n, rng)
        if mjm.actuator_actadr[a] >= 0:
            lo, hi = (mjm.actuator_actrange[a] if mjm.actuator_actlimited[a]
                      else (-np.inf, np.inf))
            act[:, mjm.actuator_actadr[a]] = _widened(lo, hi, n, rng)
    return ctrl, act


def actuation_fn(model: Model):
    """A jitted ``(qpos, qvel, ctrl, act) -> dict`` (batched) of our
    :data:`ACTUATION_QUANTITIES` (:func:`jaxsim.actuator.actuator_forces`,
    :func:`jaxsim.actuator.actuator_generalized_forces`)."""
    na = model.topo.na

    def one(qpos, qvel, ctrl, act):
        act = act if na else None
        return {"actuator_force": actuator.actuator_forces(model, qpos, qvel, ctrl, act),
                "qfrc_actuator": actuator.actuator_generalized_forces(model, None, qpos, qvel,
                                                                      ctrl, act)}

    return jax.jit(jax.vmap(one))


def quantities_fn(model: Model):
    """A jitted ``(qpos, qvel) -> dict`` of our quantities with the baseline keys of
    :mod:`jaxsim.baselines` (``fk_pos``/``fk_quat``, CoM Jacobians of bodies 1..; with
    tendons also :data:`TENDON_QUANTITIES`)."""
    topo = model.topo

    def one(qpos, qvel):
        kin = kinematics.forward_kinematics(model, qpos)
        out = {
            "mass_matrix": dynamics.mass_matrix(model, kin),
            "bias_forces": dynamics.bias_forces(model, kin, qvel),
            "gravity_forces": dynamics.gravity_forces(model, kin),
            "com": kinematics.center_of_mass(model, kin),
            "fk_pos": kin.body_pos,
            "fk_quat": kinematics.body_quat(kin),
            "jacobian": kinematics.body_com_jacobians(model, kin)[1:],
        }
        if model.topo.ncoupling:
            out["coupling_residual"] = coupling.residual(model, qpos)
            out["coupling_jacobian"] = coupling.jacobian(model, qpos)
        if model.topo.nequality:
            out["equality_residual"] = equality.closure_residual(model, qpos)
            out["equality_jacobian"] = equality.closure_jacobian(model, qpos)
        if model.topo.ncoupling or model.topo.nequality:
            out["coupled_qacc"] = dynamics.forward_dynamics(
                model, kin, qvel, dynamics.passive_forces(model, qpos, qvel),
                coupling=equality.rows(model, qpos, qvel))
        if topo.ntendon:
            out["tendon_length"] = tendon.tendon_lengths(model, qpos)
            out["tendon_jacobian"] = tendon.tendon_jacobian(model)
            out["tendon_velocity"] = tendon.tendon_velocities(model, qvel)
            out["passive_forces"] = dynamics.passive_forces(model, qpos, qvel)
            if topo.nu:
                out["actuator_moment"] = actuator.actuator_moments(model)
        return out

    return jax.jit(jax.vmap(one))


@dataclasses.dataclass
class CheckReport:
    """Largest relative error per quantity (``errors``) and per baseline
    (``by_baseline[name][quantity]``), the tolerances used and the verdict. ``to_json`` is
    ``jaxsim check --json``'s object, where ``by_baseline`` and ``baselines`` keep their
    keys ``by_reference`` and ``references``."""

    errors: dict
    by_baseline: dict
    tolerance: float
    trajectory_tolerance: float
    states: int
    baselines: list
    """The baselines compared (``mujoco``, ``mjx``, ``pinocchio``), in that order."""
    notes: dict = dataclasses.field(default_factory=dict)
    """Per baseline skipped or limited, why (e.g. a model MJX cannot take)."""
    inertia_repaired: tuple = ()
    """Bodies whose inertias the loader repaired (both sides compare the repaired model)."""

    @property
    def passed(self) -> bool:
        return all(e <= self.tolerance_for(q) for q, e in self.errors.items())

    def tolerance_for(self, quantity: str) -> float:
        return (self.trajectory_tolerance if quantity in TRAJECTORY_QUANTITIES
                else self.tolerance)

    def to_json(self) -> dict:
        out = dict(self.errors)
        out["pass"] = self.passed
        out["by_reference"] = self.by_baseline
        out["tolerance"] = self.tolerance
        out["trajectory_tolerance"] = self.trajectory_tolerance
        out["states"] = self.states
        out["references"] = self.baselines
        out["notes"] = self.notes
        out["inertia_repaired"] = list(self.inertia_repaired)
        return out


def _merge(errs: dict) -> dict:
    """Fold fk_pos/fk_quat into ``fk``."""
    out = {k: v for k, v in errs.items() if not k.startswith("fk_")}
    out["fk"] = max(errs["fk_pos"], errs["fk_quat"])
    return out


def pinocchio_available() -> bool:
    try:
        import pinocchio  # noqa: F401
    except ImportError:
        return False
    return True


def check_model(loaded: LoadedModel, n_states: int = 20, seed: int = 0,
                trajectory_seconds: float | None = None, use_mjx: bool = True,
                use_pinocchio: bool = True, tolerance: float = DEFAULT_TOLERANCE,
                progress=None) -> CheckReport:
    """Compare jaxsim with MuJoCo C, MJX and (if installed) Pinocchio on ``loaded``.

    ``progress`` is an optional callable taking a short status string."""
    mjm = loaded.mjmodel
    model = from_mjmodel(mjm, loaded.source)
    qpos, qvel = random_states(mjm, n_states, seed)
    ours = jax.tree_util.tree_map(np.asarray, quantities_fn(model)(qpos, qvel))
    baseline_fns = {"mujoco": lambda m, q, v: {**baselines.mujoco_baseline(m, q, v),
                                               **baselines.mujoco_coupling_baseline(m, q, v)}}
    if use_mjx:
        baseline_fns["mjx"] = baselines.mjx_baseline
    if use_pinocchio and pinocchio_available():
        urdf = loaded.source if loaded.kind == "urdf" else None
        baseline_fns["pinocchio"] = lambda m, q, v: baselines.pinocchio_baseline(
            m, q, v, urdf=urdf, repaired=loaded.repaired)
    by_baseline, notes = {}, {}
    for name, fn in baseline_fns.items():
        if progress:
            progress(f"comparing with {name}")
        worst = {}
        for i in range(n_states):
            try:
                theirs = fn(mjm, qpos[i], qvel[i])
            except NotImplementedError as e:  # MJX lacks a feature of this model
                notes[name] = f"skipped: {name} cannot take this model: {e}"
                break
            errs = baselines.compare({k: v[i] for k, v in ours.items()}, theirs)
            for k, e in _merge(errs).items():
                worst[k] = max(worst.get(k, 0.0), e)
        if worst:
            by_baseline[name] = worst
    mjx_usable = use_mjx and "mjx" not in notes
    if mjm.nu:
        ctrl, act = random_controls(mjm, n_states, seed)
        mine = jax.tree_util.tree_map(np.asarray, actuation_fn(model)(qpos, qvel, ctrl, act))
        actuation_fns = {"mujoco": baselines.mujoco_actuation_baseline}
        if mjx_usable:
            actuation_fns["mjx"] = baselines.mjx_actuation_baseline
        for name, fn in actuation_fns.items():
            if progress:
                progress(f"comparing actuation with {name}")
            for i in range(n_states):
                try:
                    theirs = fn(mjm, qpos[i], qvel[i], ctrl[i], act[i])
                except NotImplementedError as e:
                    notes[name] = f"actuation skipped: {e}"
                    break
                errs = baselines.compare({k: v[i] for k, v in mine.items()}, theirs)
                worst = by_baseline.setdefault(name, {})
                for k, e in errs.items():
                    worst[k] = max(worst.get(k, 0.0), e)
    if trajectory_seconds:
        runs = [("trajectory", False)] + ([("actuated_trajectory", True)] if mjm.nu else [])
        for key, actuated in runs:
            if progress:
                progress(f"contact-free {'actuated ' * actuated}trajectory of "
                         f"{trajectory_seconds} s")
            traj = trajectory_errors(loaded, model, trajectory_seconds, seed, mjx_usable,
                                     actuated=actuated)
            for name in ("mjx", "mujoco"):
                if f"{name}_note" in traj:
                    note = key.replace("_", " ") + " " + traj.pop(f"{name}_note")
                    notes[name] = f"{notes[name]}; {note}" if name in notes else note
            for name, e in traj.items():
                by_baseline.setdefault(name, {})[key] = e
    errors = {}
    for worst in by_baseline.values():
        for k, e in worst.items():
            errors[k] = max(errors.get(k, 0.0), e)
    return CheckReport(errors, by_baseline, tolerance, TRAJECTORY_TOLERANCE, n_states,
                       [b for b in baseline_fns if b in by_baseline], notes, loaded.repaired)


def _contact_free_copy(mjm: mujoco.MjModel, integrator, actuated: bool = False
                       ) -> mujoco.MjModel:
    """The system our contact-free rollout simulates, as a MuJoCo model: constraints
    (contacts, joint limits, equalities) off, actuation off unless ``actuated`` (a position
    servo pushes at ctrl = 0; our passive rollout applies no command), no collision
    geometry (MJX need not support its pairs), Euler damping off (MuJoCo's Euler takes
    ``dof_damping`` implicitly; ours explicitly), the given integrator. Joint and tendon
    springs and dampers stay on in both."""
    m = copy.deepcopy(mjm)
    m.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONSTRAINT)
    m.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_EULERDAMP)
    if not actuated:
        m.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_ACTUATION)
    m.geom_contype[:] = 0
    m.geom_conaffinity[:] = 0
    m.opt.integrator = integrator
    return m


def initial_condition(mjm: mujoco.MjModel, seed: int = 0):
    """First keyframe (or the reference pose) plus N(0, 0.5²) velocities drawn from ``seed``."""
    qpos = keyframe_qpos(mjm)
    rng = np.random.default_rng(seed)
    return qpos, 0.5 * rng.normal(size=mjm.nv)


def trajectory_controls(mjm: mujoco.MjModel, seed: int = 0):
    """The actuated trajectory's constant control (nu,): uniform within each limited ctrl
    range, N(0, 1) where unlimited (its own stream of ``seed``); and its initial
    activations (na,): the first keyframe's, else zero."""
    rng = np.random.default_rng([seed, 2])
    ctrl = np.array([rng.uniform(*mjm.actuator_ctrlrange[a]) if mjm.actuator_ctrllimited[a]
                     else rng.normal() for a in range(mjm.nu)])
    act = mjm.key_act[0].copy() if mjm.nkey else np.zeros(mjm.na)
    return ctrl, act


def _hold_control(params, ref, sensed, cs):
    """A controller (:func:`jaxsim.integrate.rollout`'s signature) that commands
    ``params``, the constant control, at every step."""
    return params, cs


@functools.partial(jax.jit, static_argnames=("n", "dt", "integrator"))
def _contact_free_rollout(model: Model, scene: Scene, state, ctrl, *, n: int, dt: float,
                          integrator: str):
    """The logs of ``n`` steps of ``integrator`` from ``state`` under the constant
    ``ctrl``: one program per shape and integrator (the passive and the actuated
    trajectory of a model share it; the model's values are arguments)."""
    return rollout(model, scene, state, n, dt=dt, integrator=integrator,
                   controller=_hold_control, controller_params=ctrl)[3]


def trajectory_errors(loaded: LoadedModel, model: Model, seconds: float, seed: int = 0,
                      use_mjx: bool = True, actuated: bool = False) -> dict:
    """Largest relative state error ‖x_ours − x_theirs‖ / ‖x_theirs‖ over a contact-free rollout
    of ``seconds`` at the model's timestep, per baseline: ``mujoco`` (semi-implicit Euler, and
    ``rk4`` whose stage rule is MuJoCo C's) and ``mjx`` (``rk4-mjx``, MJX's stage rule; MJX's
    Euler equals MuJoCo C's to 1e-15). The same system in all three: joint limits,
    friction and actuation off in ours, constraints and actuation off in theirs
    (:func:`_contact_free_copy`); with ``actuated``, actuation on in both under the
    constant control of :func:`trajectory_controls`, the state compared being
    ``(qpos, qvel, act)``. A model MJX cannot take gets ``mjx_note`` (why) instead
    of an ``mjx`` error (so does one with ``actearly``, which MJX does not implement); an
    actuated model with joint couplings gets ``mujoco_note`` (its coupled baseline is
    passive), and so does the RK4 comparison of an actuated model with free or ball
    joints, which is made with MJX only (MuJoCo C's RK4 rotates them by a stage rule that
    under actuation differs from both of jaxsim's by up to ~1e-6, where the passive
    rollouts agree to ~1e-16)."""
    mjm = loaded.mjmodel
    dt = float(mjm.opt.timestep)
    n = max(1, round(seconds / dt))
    q0, v0 = initial_condition(mjm, seed)
    q0, v0 = (np.asarray(x) for x in equality.project(
        model, jnp.asarray(q0), jnp.asarray(v0), equality.START_ITERATIONS))
    ctrl, act0 = trajectory_controls(mjm, seed) if actuated else (np.zeros(mjm.nu),
                                                                  np.zeros(mjm.na))
    scene = Scene()
    out = {}
    if not actuated:  # no actuator force at all, as MuJoCo with actuation disabled
        nu = model.topo.nu
        model = model.replace(actuator_gain=np.zeros(nu), actuator_bias=np.zeros((nu, 3)),
                              actuator_forcerange=np.tile([-np.inf, np.inf], (nu, 1)))

    def ours(integrator):
        st = initial_state(model, scene, q0, v0, act=act0)
        logs = _contact_free_rollout(model, scene, st, jnp.asarray(ctrl, st.qvel.dtype), n=n,
                                     dt=dt, integrator=integrator)
        parts = [logs.qpos, logs.qvel] + ([logs.act] if actuated and mjm.na else [])
        return np.concatenate([np.asarray(x) for x in parts], 1)

    def rel(a, b):
        return float(np.max(np.linalg.norm(a - b, axis=1) /
                            np.maximum(np.linalg.norm(b, axis=1), 1e-9)))

    def mujoco_c_rollout(integrator):
        m_c = _contact_free_copy(mjm, integrator, actuated)
        d = mujoco.MjData(m_c)
        d.qpos[:], d.qvel[:], d.ctrl[:], d.act[:] = q0, v0, ctrl, act0
        width = mjm.nq + mjm.nv + (mjm.na if actuated else 0)
        states = np.zeros((n, width))
        for i in range(n):
            mujoco.mj_step(m_c, d)
            states[i] = np.concatenate([d.qpos, d.qvel] + ([d.act] if actuated else []))
        return states

    if model.topo.ncoupling or model.topo.nequality:
        # MuJoCo's equalities are soft: its dynamics, with the equalities held exactly
        if actuated:
            return {"mujoco_note": "skipped: the constrained reference rollout is passive"}
        theirs = baselines.mujoco_coupled_euler(
            _contact_free_copy(mjm, mujoco.mjtIntegrator.mjINT_EULER), q0, v0, n)
        out["mujoco"] = rel(ours("euler"), theirs)
        if use_mjx:
            out["mjx_note"] = ("skipped: MJX holds equality constraints as soft constraints "
                               "(jaxsim holds them exactly)")
        return out
    out["mujoco"] = rel(ours("euler"), mujoco_c_rollout(mujoco.mjtIntegrator.mjINT_EULER))
    rotations = any(int(t) in (mujoco.mjtJoint.mjJNT_FREE, mujoco.mjtJoint.mjJNT_BALL)
                    for t in mjm.jnt_type)
    if actuated and rotations:
        out["mujoco_note"] = ("RK4 compared with MJX only: under actuation MuJoCo C's RK4 "
                              "rotates free and ball joints by a stage rule that differs "
                              "from jaxsim's rk4 and rk4-mjx by up to ~1e-6")
    else:
        out["mujoco"] = max(out["mujoco"],
                            rel(ours("rk4"), mujoco_c_rollout(mujoco.mjtIntegrator.mjINT_RK4)))
    if use_mjx and actuated and np.any(mjm.actuator_actearly):
        out["mjx_note"] = "skipped: MJX does not implement actuator actearly"
    elif use_mjx:
        mjx = baselines.import_mjx()

        try:
            mx = mjx.put_model(_contact_free_copy(mjm, mujoco.mjtIntegrator.mjINT_RK4,
                                                  actuated))
        except (NotImplementedError, ValueError) as e:
            out["mjx_note"] = f"MJX cannot take this model: {type(e).__name__}: {e}"
            return out
        mine = ours("rk4-mjx")
        dx = mjx.make_data(mx).replace(qpos=jnp.asarray(q0), qvel=jnp.asarray(v0),
                                       ctrl=jnp.asarray(ctrl), act=jnp.asarray(act0))
        # the scan's carry takes the step's own dtypes: under x64 MJX's step returns the
        # tendon wrap indices as int64, which make_data gives as int32
        step_types = jax.eval_shape(lambda d: mjx.step(mx, d), dx)
        dx = jax.tree_util.tree_map(lambda x, t: jnp.asarray(x, t.dtype), dx, step_types)

        def mjx_step(d, _):
            d = mjx.step(mx, d)
            return d, jnp.concatenate([d.qpos, d.qvel] + ([d.act] if actuated else []))

        # One compiled scan: a Python loop of jitted steps re-sends the model every call.
        theirs = jax.jit(lambda d: jax.lax.scan(mjx_step, d, None, length=n)[1])(dx)
        out["mjx"] = rel(mine, np.asarray(theirs))
    return out
