"""Tuning the walking controller's gains by gradient over perturbed walks (``jaxsim tune gains``).

A tuning task walks the built-in humanoid (or another with the walking parts) over blocks
of random heights under a batch of perturbed **conditions** (:class:`Conditions`):

* terrain: every foothold's block 0 to ``block_height`` high (m), the footholds following
  it (plans of one layout, one compilation);
* a shove on the torso: a horizontal force of up to ``shove_force`` N in a random
  direction for ``shove_duration`` s at a random time of the walk;
* link-mass errors: every link's mass (and inertia) scaled by 1 ± ``mass_error`` in the
  physics, while the controller plans with the nominal model;
* contact spread: the contact stiffness scaled log-uniformly in ``stiffness_scale`` and
  μs uniform in ``mu_static`` (μd = 0.8 μs);
* initial-state noise: N(0, ``noise``²) on every velocity at the start of the horizon.

Each rollout starts at ``t0`` (the last 0.4 s of the standing phase before the first
step), from the state the default controller reaches there under that condition
(simulated once, no gradient: the standing phase is the same for every gain set worth
keeping and costs 1.2 s of simulation per rollout), and walks ``horizon_steps`` steps.
The loss of a condition (:func:`condition_losses`) is, over the horizon's control periods,

    L = w_zmp  e_zmp  / e_zmp⁰  +  w_com  e_com / e_com⁰  +  w_effort  e_τ / e_τ⁰  +  w_fall  F

with ``e_zmp`` the support-weighted mean squared ZMP tracking error (measured eq. 51 ZMP
against the reference), ``e_com`` the mean squared CoM tracking error (against the
commanded CoM), ``e_τ`` the mean squared motor command relative to its limit, the ``⁰``
values those of the default gains on a calibration set of conditions (the job,
:mod:`jaxsim.control.gain_tuning_job`, fixes them before tuning; the default gains then
score about ``w_zmp + w_com + w_effort`` plus their fall penalty on any large set), and
``F`` a differentiable fall penalty: the mean over periods of ``softplus((h_fall − h)/w) w / w`` with ``h`` the base
height above the feet, ``h_fall`` = :data:`FALL_MARGIN_HEIGHT`. The task's loss is the
mean over conditions. Gains are tuned in log space (one scale per named gain, vectors
scaled as a whole) except those whose default is 0 (``dcm_k``, ``zmp_k``), tuned as values.

Truncation: ``window`` splits the horizon into windows between which the gradient is
stopped (the state carries on); ``inf`` differentiates the whole horizon.
"""

from __future__ import annotations

import dataclasses
import functools
import math

import jax
import jax.numpy as jnp
import numpy as np

from jaxsim import params as params_lib
from jaxsim.control import closed_loop, reference, wbc
from jaxsim.control.metrics import (SAMPLE_KEYS, fell, walk_log, walk_references,
                                    walk_run_arrays)
from jaxsim.control.plan import make_plan
from jaxsim.control.robot_scene import WalkSetup, add_blocks
from jaxsim.control.run import build_walk, controller_warm_start
from jaxsim.pytree import PyTreeNode
from jaxsim.tune import TuneInputError
from jaxsim.types import Health

DEFAULT_GAINS = ("com_kp", "com_kd", "dcm_k", "zmp_k", "swing_kp", "swing_kd", "torso_kp",
                 "torso_kd", "joint_kp", "joint_kd", "w_com", "w_torso")
"""The gains ``jaxsim tune gains`` tunes by default."""
LOSS_WEIGHTS = {"zmp": 1.0, "com": 1.0, "effort": 0.1, "fall": 10.0}
FALL_MARGIN_HEIGHT = 0.55
"""Base height above the feet (m) below which the fall penalty grows (the fall check's
threshold is :data:`jaxsim.control.FALL_BASE_HEIGHT`, 0.45 m)."""
FALL_WIDTH = 0.02
SUPPORT_FORCE = 20.0
"""Vertical sole force (N) above which a period counts for the ZMP error (a smooth step of
width 5 N)."""
T0_BEFORE_STEP = 0.4
"""The horizon starts this long (s) before the first double support begins to shift."""


@dataclasses.dataclass(frozen=True)
class Spread:
    """Ranges of the perturbed conditions (see the module docstring; SI units)."""

    block_height: float = 0.04
    shove_force: float = 60.0
    shove_duration: float = 0.1
    mass_error: float = 0.10
    stiffness_scale: tuple[float, float] = (0.6, 1.5)
    mu_static: tuple[float, float] = (0.6, 1.0)
    noise: float = 0.03


class Conditions(PyTreeNode):
    """A batch of B perturbed conditions (array leaves with a leading axis B).

    Attributes:
      mass_scale: (B, nbody) factor on each body's mass and inertia (physics only).
      stiffness_scale: (B,) factor on the contact stiffness.
      mu_static: (B,) static friction (μd = 0.8 μs).
      block_height: (B, NB) m, the height of each terrain block.
      shove_force: (B, 3) N, world, on the torso origin.
      shove_start: (B,) s.
      qvel_noise: (B, nv) added to the start velocity.
    """

    mass_scale: jax.Array
    stiffness_scale: jax.Array
    mu_static: jax.Array
    block_height: jax.Array
    shove_force: jax.Array
    shove_start: jax.Array
    qvel_noise: jax.Array


@dataclasses.dataclass(frozen=True, eq=False)
class Task:
    """A tuning task: the scene, the gait, the horizon and the batched conditions.

    Attributes:
      loaded: the robot's model alone; blocks: the blocks' layout ``[(x0, x1, y0, y1,
        h), ...]`` (:func:`jaxsim.control.uneven_blocks`; heights per condition).
      setup: :class:`jaxsim.control.WalkSetup` of the robot on the blocks.
      gait: the walk's :class:`~jaxsim.control.reference.GaitParams`.
      spread: :class:`Spread`. t0: start of the horizon (s); n_control: its periods.
      window: periods per truncation window (``n_control``: none).
      train, heldout: :class:`Prepared` condition batches.
      shove_window: (start, end) s, the times a condition's shove may start
        (:func:`sample_conditions`; more batches of the same walk).
    """

    loaded: object
    blocks: tuple
    setup: WalkSetup
    gait: reference.GaitParams
    spread: Spread
    t0: float
    n_control: int
    window: int
    train: Prepared
    heldout: Prepared
    shove_window: tuple[float, float]


class Prepared(PyTreeNode):
    """A batch of conditions ready to roll out from ``t0``: ``conditions``, their plans
    (batched :class:`~jaxsim.control.plan.WalkPlan`), start states and QP warm starts."""

    conditions: Conditions
    plans: object
    states: object
    controller_states: object


def physics_of(setup: WalkSetup, cond: Conditions, spread: Spread):
    """``(model, scene)`` of the physics under one condition (unbatched leaves), set by
    :func:`jaxsim.params.apply`: the link masses and inertias scaled, the contact stiffness
    scaled, μs and μd = 0.8 μs on every point, the blocks' heights, and one shove on the
    torso origin for ``spread.shove_duration`` s."""
    scene = setup.scene
    dt = jnp.asarray(scene.contact.stiffness).dtype
    scene = scene.replace(shoves=params_lib.one_shove(setup.rmap.torso_body,
                                                      spread.shove_duration, dt))
    return params_lib.apply(setup.model, scene, {
        "body_mass_scale": cond.mass_scale, "stiffness_scale": cond.stiffness_scale,
        "mu_static": cond.mu_static, "mu_dynamic": 0.8 * cond.mu_static,
        "block_heights": cond.block_height, "shove_force_world": cond.shove_force,
        "shove_time": cond.shove_start})


def sample_conditions(setup: WalkSetup, spread: Spread, n: int, seed: int,
                      shove_window: tuple[float, float]) -> Conditions:
    """``n`` conditions drawn from ``spread`` (numpy ``default_rng(seed)``); shove times
    uniform in ``shove_window`` (s)."""
    rng = np.random.default_rng(seed)
    topo = setup.model.topo
    nb = setup.scene.terrain.num_boxes
    dt = np.asarray(setup.model.body_mass).dtype
    mass = 1.0 + spread.mass_error * rng.uniform(-1.0, 1.0, size=(n, topo.nbody))
    mass[:, [b for b in range(topo.nbody) if b not in setup.rmap.robot_bodies]] = 1.0
    lo, hi = np.log(spread.stiffness_scale)
    ang = rng.uniform(0.0, 2 * np.pi, size=n)
    mag = spread.shove_force * rng.uniform(0.0, 1.0, size=n)
    force = np.stack([mag * np.cos(ang), mag * np.sin(ang), np.zeros(n)], -1)
    return Conditions(
        mass_scale=jnp.asarray(mass, dt),
        stiffness_scale=jnp.asarray(np.exp(rng.uniform(lo, hi, size=n)), dt),
        mu_static=jnp.asarray(rng.uniform(*spread.mu_static, size=n), dt),
        block_height=jnp.asarray(rng.uniform(0.0, spread.block_height, size=(n, nb)), dt),
        shove_force=jnp.asarray(force, dt),
        shove_start=jnp.asarray(rng.uniform(*shove_window, size=n), dt),
        qvel_noise=jnp.asarray(spread.noise * rng.normal(size=(n, topo.nv)), dt))


# ------------------------------------------------------------------------------------------
# rollouts and losses
# ------------------------------------------------------------------------------------------


def tuning_log(rmap: wbc.RobotMap):
    """A per-period ``log`` for :func:`jaxsim.control.closed_loop.walk_rollout` with what
    the loss and the fall check need: :func:`jaxsim.control.metrics.walk_log`'s samples
    and state and contact record (for run files), and ``effort``, the mean squared actuator
    torque relative to its upper limit (motors: ``ctrl`` is the torque over the gear;
    servos, whose ``ctrl`` is a set-point: the torque their law gives for that ``ctrl`` at
    the sampled state, within the limits)."""
    walk = walk_log(rmap)
    upper = jnp.maximum(jnp.abs(rmap.tau_limit[:, 1]), 1e-9)

    def log(model, scene, state, info):
        out = walk(model, scene, state, info)
        if rmap.servo:
            tau = wbc.actuator_torques(rmap, info.ctrl, state.qpos[np.asarray(rmap.act_qadr)],
                                       state.qvel[np.asarray(rmap.act_dofs)])
            out["effort"] = jnp.mean((tau / upper) ** 2)
        else:
            out["effort"] = jnp.mean((info.ctrl / (upper / rmap.gear)) ** 2)
        return out
    return log


def rollout_terms(task: Task, gains: wbc.WBCGains, cond: Conditions, plan, state, cstate,
                  health=None):
    """Per-period signals of one condition's horizon (dict of (n_control, ...) arrays) and
    its health, with the gradient stopped between truncation windows. ``health``: the
    start's record (default healthy; :func:`batch_terms` passes a batched one, so that
    the rollout's scans see their health carry batched from the start under ``vmap``)."""
    from jaxsim.integrate import healthy

    setup = task.setup
    model, scene = physics_of(setup, cond, task.spread)
    log = tuning_log(setup.rmap)
    n_win = task.n_control // task.window

    def window(carry, _):
        st, cs, hl = jax.lax.stop_gradient(carry) if n_win > 1 else carry
        st, cs, hl, logs = closed_loop.walk_rollout(model, scene, setup.rmap, gains, plan, st,
                                                    cs, task.window, controller_model=setup.model,
                                                    log=log, health=hl)
        return (st, cs, hl), logs

    carry = (state, cstate, healthy() if health is None else health)
    if n_win == 1:  # one window: no scan around it (each nested scan adds to tracing)
        (st, cs, hl), logs = window(carry, None)
    else:
        (st, cs, hl), logs = jax.lax.scan(window, carry, None, length=n_win)
        logs = jax.tree_util.tree_map(lambda x: x.reshape((-1,) + x.shape[2:]), logs)
    logs["zmp_ref"], logs["com_ref"] = walk_references(setup.rmap, plan, logs["time"])
    return logs, hl


def condition_losses(logs: dict) -> dict:
    """Unnormalised loss terms of one condition from :func:`rollout_terms`' signals:
    ``zmp`` (m²), ``com`` (m²), ``effort`` (-), ``fall`` (-)."""
    w = jax.nn.sigmoid((logs["support_force"] - SUPPORT_FORCE) / 5.0)
    ez = jnp.sum((logs["zmp"] - logs["zmp_ref"]) ** 2, -1)
    ec = jnp.sum((logs["com"] - logs["com_ref"]) ** 2, -1)
    fall = jax.nn.softplus((FALL_MARGIN_HEIGHT - logs["base_height"]) / FALL_WIDTH)
    return {"zmp": jnp.sum(w * ez) / jnp.maximum(jnp.sum(w), 1.0), "com": jnp.mean(ec),
            "effort": jnp.mean(logs["effort"]), "fall": jnp.mean(fall)}


def batch_terms(task: Task, gains: wbc.WBCGains, prepared: Prepared, keep_logs: bool = False):
    """Loss terms (dict of (B,)) and fall flags (B,) of every condition of ``prepared``;
    with ``keep_logs`` also the per-period signals (dict of (B, n_control, ...))."""
    def one(cond, plan, st, cs, hl):
        logs, hl = rollout_terms(task, gains, cond, plan, st, cs, hl)
        out = (condition_losses(logs), fell(logs, hl.diverged))
        return out + ((logs, hl) if keep_logs else ())

    B = prepared.conditions.stiffness_scale.shape[0]
    # the start's health as a batched input: an unbatched one would make every scan of the
    # rollout trace its body twice under vmap (batched-carry fixed point)
    start = Health(jnp.zeros((B,), bool), jnp.full((B,), -1, jnp.int32))
    return jax.vmap(one)(prepared.conditions, prepared.plans, prepared.states,
                         prepared.controller_states, start)


evaluate = jax.jit(batch_terms, static_argnums=(0, 3))
"""Jitted :func:`batch_terms` (the task and ``keep_logs`` static): batches of the same
size share one compilation."""


def total_loss(terms: dict, scales: dict) -> jax.Array:
    """The task loss (mean over conditions) from :func:`batch_terms`' terms and the
    default gains' ``scales`` of the normalised terms (module docstring)."""
    return jnp.mean(per_condition_loss(terms, scales))


def per_condition_loss(terms: dict, scales: dict) -> jax.Array:
    """(B,) every condition's loss ``L`` (module docstring) from :func:`batch_terms`'
    terms and the ``scales`` of the normalised terms."""
    out = 0.0
    for k, w in LOSS_WEIGHTS.items():
        out = out + w * terms[k] / (scales[k] if k in scales else 1.0)
    return out


def tail_mean(losses: jax.Array, fraction: float) -> jax.Array:
    """The mean of the largest ``ceil(fraction · B)`` of the (B,) ``losses`` (their
    conditional value at risk at level ``1 − fraction``; ``fraction = 1``: the mean).
    Its gradient reaches only the conditions in that tail, each with ``1 / k``: a gain
    change that helps the easy conditions by hurting a hard one does not lower it."""
    k = max(1, math.ceil(fraction * losses.shape[0] - 1e-9))
    return jnp.mean(jax.lax.top_k(losses, k)[0])


# ------------------------------------------------------------------------------------------
# building a task
# ------------------------------------------------------------------------------------------


def check_gain_names(names) -> None:
    """Raise :class:`TuneInputError` (one line) naming the first of ``names`` that is not a
    controller gain (:data:`jaxsim.control.wbc.GAIN_NAMES`)."""
    bad = [n for n in names if n not in wbc.GAIN_NAMES]
    if bad:
        raise TuneInputError(f"unknown controller gain {bad[0]!r} (known: "
                             f"{', '.join(wbc.GAIN_NAMES)})")


def gain_parameters(names, defaults: wbc.WBCGains):
    """``(to_gains, x0, log_scaled)``: ``to_gains(x)`` the gains with the named ones set
    from ``x`` (n,) — ``default · exp(x)`` for gains with a non-zero default, ``x``
    itself for those whose default is zero — and ``x0`` the defaults' coordinates."""
    check_gain_names(names)
    log_scaled = tuple(bool(np.any(np.asarray(getattr(defaults, n)) != 0)) for n in names)
    x0 = np.array([0.0 if ls else float(np.mean(np.asarray(getattr(defaults, n))))
                   for n, ls in zip(names, log_scaled)])

    def to_gains(x):
        changes = {}
        for i, (n, ls) in enumerate(zip(names, log_scaled)):
            d = jnp.asarray(getattr(defaults, n))
            changes[n] = (d * jnp.exp(x[i]) if ls else jnp.broadcast_to(x[i], d.shape)
                          ).astype(d.dtype)
        return defaults.replace(**changes)

    return to_gains, x0, log_scaled


@functools.partial(jax.jit, static_argnames=("n_control",))
def _warm_start(setup_model, scene, rmap, gains, plan, state, cstate, n_control: int):
    st, cs, hl, _ = closed_loop.walk_rollout(setup_model, scene, rmap, gains, plan, state,
                                             cstate, n_control, log=lambda *a: ())
    return st, cs, hl


def prepare(task_setup: WalkSetup, gait, spread: Spread, conds: Conditions, t0: float,
            gains: wbc.WBCGains, seed: int) -> Prepared:
    """Plans (footholds on each condition's blocks), start states at ``t0`` (the default
    ``gains`` walked there under each condition, then velocity noise) and QP warm
    starts."""
    setup = task_setup
    plans, states, cstates = [], [], []
    n0 = round(t0 / closed_loop.DT / closed_loop.CONTROL_EVERY)
    B = conds.stiffness_scale.shape[0]
    # conditions sliced and batches stacked on the host: as JAX operations each leaf's shape
    # would compile its own small program
    host = jax.tree_util.tree_map(np.asarray, conds)
    for b in range(B):
        cond = jax.tree_util.tree_map(lambda x: x[b], host)
        model, scene = physics_of(setup, cond, spread)
        plan = make_plan(setup, gait, terrain=scene.terrain)
        cs0 = controller_warm_start(setup, gains, plan)
        st, cs, hl = _warm_start(model, scene, setup.rmap, gains, plan, setup.state0, cs0,
                                 n_control=n0)
        if bool(hl.diverged):
            raise RuntimeError("a condition's standing phase diverged")
        st = st.replace(qvel=st.qvel + cond.qvel_noise)
        plans.append(plan)
        states.append(st)
        cstates.append(cs)
    stack = lambda xs: jax.tree_util.tree_map(lambda *a: jnp.asarray(np.stack(a)), *xs)
    return Prepared(conds, stack(plans), stack(states), stack(cstates))


def make_task(loaded, *, horizon_steps: int = 2, train: int = 8, heldout: int = 16,
              seed: int = 0, spread: Spread | None = None, window: float = math.inf,
              params: dict | None = None, heldout_seed: int | None = None) -> Task:
    """A :class:`Task`: ``loaded`` (a humanoid with the walking parts) walking
    ``horizon_steps`` steps over blocks, ``train`` training conditions from ``seed`` and
    ``heldout`` others from another seed (``heldout_seed``, default ``seed + 1``), never
    trained on. ``params``: a parameter file's dict (contact / actuator / controller values
    of the set-up)."""
    if horizon_steps < 1 or train < 1 or heldout < 1:
        raise TuneInputError("--horizon-steps, --train and --heldout must be >= 1")
    spread = spread or Spread()
    walk = build_walk(loaded, "uneven", horizon_steps, params)
    setup, gait, gains, blocks = walk.setup, walk.gait, walk.gains, walk.blocks
    if not walk.blocks_are_the_boxes:
        raise TuneInputError("the model's own world boxes would be moved as blocks: gain "
                             "tuning needs a model whose only world boxes are the blocks")
    t_first = float(gait.init_hold)
    t0 = t_first - T0_BEFORE_STEP
    t_end = t_first + horizon_steps * (float(gait.ss_duration) + float(gait.ds_duration)) + float(
        gait.ds_duration)
    period = closed_loop.DT * closed_loop.CONTROL_EVERY
    n_control = round((t_end - t0) / period)
    win = n_control if not np.isfinite(window) else max(1, round(window / period))
    n_control = -(-n_control // win) * win
    shove_window = (t_first, t_end - 0.3)
    tr = sample_conditions(setup, spread, train, seed, shove_window)
    heldout_seed = seed + 1 if heldout_seed is None else heldout_seed
    ho = sample_conditions(setup, spread, heldout, heldout_seed, shove_window)
    return Task(loaded, blocks, setup, gait, spread, t0, n_control, win,
                prepare(setup, gait, spread, tr, t0, gains, seed),
                prepare(setup, gait, spread, ho, t0, gains, heldout_seed), shove_window)


# ------------------------------------------------------------------------------------------
# the held-out report (the job: jaxsim.control.gain_tuning_job)
# ------------------------------------------------------------------------------------------


def chunked_evaluate(task: Task, gains: wbc.WBCGains, prepared: Prepared, size: int):
    """:func:`evaluate` (logs kept) of every condition of ``prepared``, ``size`` conditions
    at a time (the last chunk padded with the first conditions, sliced on the host), so
    that batches of any size share one compiled program: loss terms (dict of (B,)) and
    fall flags (B,) of every condition, and the per-period signals (dict of (size,
    n_control, ...)) and health of the first chunk."""
    B = int(prepared.conditions.stiffness_scale.shape[0])
    index = np.arange(-(-B // size) * size) % B
    host = jax.tree_util.tree_map(np.asarray, prepared)
    parts = [evaluate(task, gains, jax.tree_util.tree_map(lambda x: x[index[i:i + size]], host),
                      True) for i in range(0, len(index), size)]
    terms = {k: np.concatenate([np.asarray(p[0][k]) for p in parts])[:B] for k in parts[0][0]}
    falls = np.concatenate([np.asarray(p[1]) for p in parts])[:B]
    return terms, falls, parts[0][2], parts[0][3]


def heldout_report(task: Task, gains: wbc.WBCGains, scales: dict,
                   size: int | None = None) -> tuple[dict, dict]:
    """Loss, loss terms (normalised) and fall rate of ``gains`` on the held-out
    conditions, and the run-file arrays of the first held-out condition; rolled out
    ``size`` conditions at a time (:func:`chunked_evaluate`; ``None``: all at once)."""
    size = size or int(task.heldout.conditions.stiffness_scale.shape[0])
    terms, falls, logs, health = chunked_evaluate(task, gains, task.heldout, size)
    per = sum(w * np.asarray(terms[k]) / scales.get(k, 1.0) for k, w in LOSS_WEIGHTS.items())
    report = {"loss": float(total_loss(terms, scales)),
              "terms": {k: float(jnp.mean(v) / scales.get(k, 1.0)) for k, v in terms.items()},
              "fall_rate": float(np.mean(np.asarray(falls))),
              "condition_losses": np.asarray(per, np.float64).tolist()}
    return report, _run_arrays(task, logs, health)


def _run_arrays(task: Task, logs: dict, health) -> dict:
    """Run-file arrays of the first condition of a held-out evaluation (its ``model_xml``
    has that condition's block heights and the nominal link masses)."""
    setup = task.setup
    pick = lambda tree: jax.tree_util.tree_map(lambda x: np.asarray(x[0]), tree)
    cond, plan = pick(task.heldout.conditions), pick(task.heldout.plans)
    model, scene = physics_of(setup, cond, task.spread)
    keys = ("qpos", "qvel", "ctrl", "contact_force", "contact_pos", "contact_active",
            "contact_normal_z") + SAMPLE_KEYS
    blocks = [b[:4] + (float(h),) for b, h in zip(task.blocks, cond.block_height)]
    shown = dataclasses.replace(setup, loaded=add_blocks(task.loaded, blocks),
                                model=model, scene=scene)
    return walk_run_arrays(shown, plan, {k: pick(logs)[k] for k in keys}, pick(health))
