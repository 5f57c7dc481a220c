"""The walking controller closed around the physics: one public, differentiable rollout.

:func:`walk_rollout` is ``(gains, plan, scene, initial state) -> (final state, logs)``:
every control period (:data:`CONTROL_EVERY` physics steps of :data:`DT`) the plan is
sampled into a :class:`~jaxsim.control.wbc.WBCCommand` (:func:`jaxsim.control.plan.
command`), the whole-body QP turns it into motor torques, and the physics runs with the
torques held. It is a pure function of array leaves: ``jax.vmap`` over gains, plans,
scenes (terrain, contact law, shoves), models (link masses) or states runs a batch, and
``jax.grad`` / ``jax.jvp`` reach every one of them. The walking scenarios
(:mod:`jaxsim.control.run`, :mod:`jaxsim.control.push`), gain tuning (:mod:`jaxsim.control.gain_tuning`) and
sweeps call it.

The controller may see another model than the physics (``controller_model``): a link
mass error is a physics model whose masses differ from the ones the controller plans with.
The controller reads the true state (a perfect estimator) and the contact force on each
hand (a wrist F/T sensor).
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from jaxsim import contact, integrate
from jaxsim.control import wbc
from jaxsim.control.plan import WalkPlan, command
from jaxsim.types import Health, State

DT = 0.001
"""Physics step (s): semi-implicit Euler."""
CONTROL_EVERY = 5
"""Physics steps per control period (5 ms)."""
SERVO_LOOKAHEAD = 0.5 * (CONTROL_EVERY - 1) * DT
"""How far ahead (s) the controller predicts a servo's state when it inverts the servo's
law (:func:`jaxsim.control.wbc.actuator_controls`): the held ctrl acts at the starts of
the period's physics steps, ``0, DT, …, (CONTROL_EVERY − 1) DT`` after the tick, whose
mean this is; the servo's torque over the period then averages the commanded one to
first order in the motion."""


def hand_point_indices(points, rmap: wbc.RobotMap) -> list[tuple[int, ...]]:
    """Indices of the contact points on each hand body (two tuples, possibly empty)."""
    return [tuple(i for i, b in enumerate(points.body) if b == hb) for hb in rmap.hand_bodies]


def sole_indices(points, rmap: wbc.RobotMap) -> tuple[int, ...]:
    """Indices of the contact points on the foot bodies."""
    return tuple(i for i, b in enumerate(points.body) if b in rmap.foot_bodies)


def walking_sensors(rmap: wbc.RobotMap):
    """A ``sensors`` callable for :func:`jaxsim.integrate.rollout`: the true ``qpos``,
    ``qvel``, the contact force on each hand (2, 3) N, world (the wrist F/T sensors),
    summed over the hand's contact points, and the sole forces' ZMP (2,) m (world xy,
    :func:`jaxsim.contact.zmp`) with their total vertical force clipped at zero () N (the
    sole F/T sensors), all at the last physics step."""
    def sensors(model, scene, state, info, *_):
        c = info.contact
        f = c.force
        hands = jnp.stack([jnp.sum(f[np.asarray(ix, int)], 0) if ix else jnp.zeros(3, f.dtype)
                           for ix in hand_point_indices(scene.points, rmap)])
        sole = np.asarray(sole_indices(scene.points, rmap), int)
        zmp = contact.zmp(f[sole], c.position[sole])[:2]
        total = jnp.sum(jnp.maximum(f[sole, 2], 0.0))
        return state.qpos, state.qvel, hands, (zmp, total)
    return sensors


def wbc_controller(model, rmap: wbc.RobotMap, iterations: int = wbc.QP_ITERATIONS):
    """A ``controller`` callable for :func:`jaxsim.integrate.rollout`: parameters
    ``(gains, plan)``, reference the time (s), readings from :func:`walking_sensors`;
    one whole-body QP tick (:func:`jaxsim.control.wbc.solve`, ``iterations`` active-set
    iterations) on ``model``, the controller's model of the robot, with the hand forces
    and the measured ZMP of :func:`walking_sensors`; servos are commanded at the state
    :data:`SERVO_LOOKAHEAD` ahead."""
    def controller(params, t, sensed, cs):
        gains, plan = params
        qpos, qvel, hands, zmp = sensed
        cmd = command(rmap, plan, t)
        out, cs = wbc.solve(model, rmap, gains, cmd, qpos, qvel, cs, hands,
                            iterations=iterations, zmp_measured=zmp,
                            lookahead=SERVO_LOOKAHEAD)
        return out.ctrl, cs
    return controller


def initial_controller_state(model, rmap: wbc.RobotMap, gains: wbc.WBCGains, plan: WalkPlan,
                             qpos, qvel, iterations: int = 60) -> wbc.WBCState:
    """The QP's warm start for t = 0: the first tick solved with ``iterations`` active-set
    iterations from a cold start (afterwards each tick starts from the previous one)."""
    cmd = command(rmap, plan, 0.0)
    _, cs = wbc.solve(model, rmap, gains, cmd, qpos, qvel, wbc.cold_start_state(model, rmap),
                      iterations=iterations)
    return cs


def contact_log(model, scene, state, info) -> dict:
    """Per-period record of a walk: time (s), ``qpos``, ``qvel``, the actuator commands
    ``ctrl`` (nu,) applied during the period that ends here, and the contact points' force
    (P, 3) N, location (P, 3) m, active flag (P,) and normal's z component (P,)."""
    c = info.contact
    return {"time": state.time, "qpos": state.qpos, "qvel": state.qvel, "ctrl": info.ctrl,
            "contact_force": c.force, "contact_pos": c.position, "contact_active": c.active,
            "contact_normal_z": c.normal[:, 2]}


def walk_rollout(model, scene, rmap: wbc.RobotMap, gains: wbc.WBCGains, plan: WalkPlan,
                 state: State, controller_state: wbc.WBCState, n_control: int, *,
                 controller_model=None, log=contact_log, save_every: int = 1,
                 health: Health | None = None, step_offset=0,
                 iterations: int = wbc.QP_ITERATIONS, checkpoint: str = "step"):
    """Walk ``n_control`` control periods (5 ms each, 1 ms semi-implicit Euler physics).

    ``model``/``scene``: the physics (robot, terrain, contact law, shoves);
    ``controller_model``: the model the controller plans with (default ``model``);
    ``gains``/``plan``: the controller's numbers and references; ``state``: the start
    (its ``time`` is the plan's clock); ``controller_state``: the QP's warm start
    (:func:`initial_controller_state`). ``log(model, scene, state, info)`` is recorded
    every ``save_every`` periods. ``iterations`` (static): QP active-set iterations per
    tick; ``checkpoint`` (static): what reverse mode stores
    (:data:`jaxsim.integrate.CHECKPOINTS`).

    Returns ``(state, controller_state, health, logs)`` as
    :func:`jaxsim.integrate.rollout`."""
    cm = model if controller_model is None else controller_model
    return integrate.rollout(
        model, scene, state, n_control, dt=DT, control_every=CONTROL_EVERY,
        save_every=save_every, controller=wbc_controller(cm, rmap, iterations),
        controller_params=(gains, plan), controller_state=controller_state,
        reference=lambda t: t, sensors=walking_sensors(rmap), log=log, health=health,
        step_offset=step_offset, checkpoint=checkpoint)
