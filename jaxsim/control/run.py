"""Walking runs: the closed loop run in jitted chunks, and scenarios (a) and (b) of the paper.

* (a) :func:`run_walk` ``terrain="flat"``, ``wave_hand=True``: walk on even ground while
  waving the right hand (Figs. 4–5);
* (b) :func:`run_walk` ``terrain="uneven"``: blocks of 1–4 cm, one per foothold, added to
  the MJCF (footholds follow the terrain height; the double-support polygon is the
  virtual one of Fig. 1), with the arms moving to suppress the yaw moment
  (``arm_compensation``) or held (Figs. 6–7);
* (c), the push, is :mod:`jaxsim.control.push`.

Pieces: the reference is :mod:`jaxsim.control.reference` (footsteps from the robot's
measured sole centres, ZMP, preview-control CoM, swing feet) plus the joint, torso, CoM
offset and hand schedules of a :class:`~jaxsim.control.plan.WalkPlan`; every control
period (5 ms) :func:`jaxsim.control.plan.command` samples them into a :class:`~jaxsim.control.wbc.WBCCommand` and
:func:`jaxsim.control.wbc.solve` turns it into motor torques; the physics runs at 1 ms
(semi-implicit Euler), torques held between control ticks. Long runs are a Python loop
over one jitted chunk (1 s of simulation) that is a *module-level* jit taking model,
scene and plan as arguments, so it compiles once per model/scene structure and reference
length and every later call reuses it; a tqdm bar runs between chunks.

Everything the controller follows is ``(gains, plan)``, one pytree of array leaves: a
batch over gains, gait or initial states is one ``vmap`` (the walk sweeps of
:mod:`jaxsim.sweep.scenarios`).
"""

from __future__ import annotations

import dataclasses
import functools
import math
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from jaxsim import params as params_lib
from jaxsim import settings, sim
from jaxsim.control import closed_loop, reference, wbc
from jaxsim.control import parts as parts_lib
from jaxsim.control.closed_loop import CONTROL_EVERY, DT
from jaxsim.control.metrics import walk_log, walk_run_arrays, walk_summary
from jaxsim.control.plan import WalkPlan, default_gait, make_plan, split_controller_params
from jaxsim.control.robot_scene import (WalkSetup, add_blocks, make_setup, measured_feet,
                                        uneven_blocks)
from jaxsim.errors import InputError
from jaxsim.integrate import healthy

CHUNK_STEPS = 1000
"""Physics steps per jitted chunk (1 s)."""


@functools.partial(jax.jit, static_argnames=("n_control", "iterations"))
def _chunk(model, scene, rmap, gains, plan, state, cstate, health, offset, n_control: int,
           iterations: int):
    return closed_loop.walk_rollout(model, scene, rmap, gains, plan, state, cstate, n_control,
                                    log=walk_log(rmap), health=health, step_offset=offset,
                                    iterations=iterations)


_initial_qp_state = jax.jit(closed_loop.initial_controller_state,
                            static_argnames=("iterations",))


def controller_warm_start(setup: WalkSetup, gains: wbc.WBCGains, plan: WalkPlan,
                          iterations: int = 60) -> wbc.WBCState:
    """The controller's warm start for t = 0 at the set-up's start state
    (:func:`jaxsim.control.closed_loop.initial_controller_state`)."""
    st = setup.state0
    return _initial_qp_state(setup.model, setup.rmap, gains, plan, st.qpos, st.qvel,
                             iterations=iterations)


def simulate_walk(setup: WalkSetup, gains: wbc.WBCGains, plan: WalkPlan, duration: float,
                  progress: bool = True, iterations: int = wbc.QP_ITERATIONS,
                  desc: str = "walking"):
    """Run the closed-loop walk for ``duration`` s in jitted 1 s chunks
    (:func:`jaxsim.sim.run_chunks`). Returns ``(logs: dict of numpy arrays (T, ...) of
    :func:`jaxsim.control.metrics.walk_log`, health, timing)``, timing as
    :func:`jaxsim.sim.run_chunks`'."""
    n_chunks = max(1, math.ceil(duration / (CHUNK_STEPS * DT) - 1e-9))
    n_control = CHUNK_STEPS // CONTROL_EVERY

    def chunk(carry, c):
        state, cstate, health = carry
        state, cstate, health, lg = _chunk(setup.model, setup.scene, setup.rmap, gains, plan,
                                           state, cstate, health, c * CHUNK_STEPS,
                                           n_control=n_control, iterations=iterations)
        return (state, cstate, health), lg

    carry = (setup.state0, controller_warm_start(setup, gains, plan), healthy())
    (_, _, health), logs, timing = sim.run_chunks(
        chunk, carry, n_chunks, CHUNK_STEPS * DT, progress=progress, desc=desc)
    keep = round(duration / (DT * CONTROL_EVERY))
    logs = {k: v[:keep] for k, v in logs.items()}
    logs["time"] = settings.exact_time(float(setup.state0.time), len(logs["time"]), DT,
                                       CONTROL_EVERY)
    return logs, health, timing


def walk_record(setup: WalkSetup, params: dict, command: str) -> dict:
    """The run file's settings record (:func:`jaxsim.settings.record`) of a walk: the
    controller's physics (:data:`DT` semi-implicit Euler, a sample per control period) and
    the parameter-file sections ``params`` it ran with."""
    return settings.record(command, setup.loaded, integrator="euler", dt=DT,
                           save_dt=DT * CONTROL_EVERY,
                           precision=str(np.asarray(setup.model.body_mass).dtype),
                           gravity=setup.loaded.mjmodel.opt.gravity, params=params)


def load_params(params) -> dict:
    """A parameter file's dict: ``params`` itself (a dict), the file at that path (read by
    :func:`jaxsim.params.load_file`), or ``{}`` for None."""
    if params is None:
        return {}
    if isinstance(params, (str, Path)):
        return params_lib.load_file(params)
    return dict(params)


TERRAINS = ("flat", "uneven")
"""The walks' terrains: even ground, or blocks of 1–4 cm (:func:`build_walk`)."""


@dataclasses.dataclass(frozen=True, eq=False)
class Walk:
    """A walk ready to plan (:func:`jaxsim.control.plan.make_plan`) and run: what
    ``jaxsim walk``, the sweep's walk scenario and ``jaxsim tune gains`` start from
    (:func:`build_walk`).

    Attributes:
      loaded: the robot's model alone (:class:`jaxsim.load.LoadedModel`, no blocks).
      setup: :class:`~jaxsim.control.robot_scene.WalkSetup` of the robot on its terrain
        (the blocks added to the MJCF on uneven ground).
      gait: :class:`~jaxsim.control.reference.GaitParams`; gains:
        :class:`~jaxsim.control.wbc.WBCGains` (both with the parameter file's values).
      blocks: the uneven terrain's layout ``[(x0, x1, y0, y1, h), ...]`` m
        (:func:`~jaxsim.control.robot_scene.uneven_blocks`), ``()`` on flat ground.
    """

    loaded: object
    setup: WalkSetup
    gait: reference.GaitParams
    gains: wbc.WBCGains
    blocks: tuple = ()

    @property
    def blocks_are_the_boxes(self) -> bool:
        """The terrain's world boxes are exactly the blocks (so that
        :func:`jaxsim.params.block_terrain` may set their heights)."""
        return self.setup.scene.terrain.num_boxes == len(self.blocks)


def walk_gait(steps: int, params=None, dims=None) -> reference.GaitParams:
    """The gait of a ``steps``-step walk: :func:`~jaxsim.control.plan.default_gait`, sized
    to a robot of ``dims`` (:class:`~jaxsim.control.parts.RobotDimensions`,
    :func:`~jaxsim.control.parts.scaled_gait`) when given, with the parameter file's
    ``controller`` gait values."""
    _, gait_kw = split_controller_params(load_params(params).get("controller"))
    if dims is not None:
        return parts_lib.scaled_gait(dims, steps, **gait_kw)
    return default_gait(steps, **gait_kw)


def build_walk(loaded, terrain: str = "flat", steps: int = 10, params=None, parts=None,
               gait: reference.GaitParams | None = None) -> Walk:
    """The :class:`Walk` of ``loaded`` walking ``steps`` steps (or ``gait``, default
    :func:`walk_gait`) on ``terrain``: ``"flat"``, or ``"uneven"``: blocks of 1–4 cm added
    to the MJCF, one per foothold (:func:`~jaxsim.control.robot_scene.uneven_blocks` from
    the start feet), and a swing clearance of at least 7 cm. ``params``: a parameter
    file's dict or path (contact / actuator overrides, controller gains and gait values);
    ``parts``: the robot's parts (:data:`~jaxsim.control.robot_scene.DEFAULT_PARTS`)."""
    if terrain not in TERRAINS:
        raise InputError(f"terrain must be 'flat' or 'uneven', got {terrain!r}")
    params = load_params(params)
    setup = make_setup(loaded, params, parts)
    gait = gait or walk_gait(steps, params, setup.dims)
    blocks = ()
    if terrain == "uneven":
        x0 = float(measured_feet(setup)[:, 0].mean())
        blocks = tuple(uneven_blocks(int(gait.n_steps), float(gait.step_length), x0))
        setup = make_setup(add_blocks(loaded, blocks), params, parts)
        gait = gait.replace(swing_clearance=max(float(gait.swing_clearance), 0.07))
    return Walk(loaded, setup, gait, walk_gains(params, dims=setup.dims), blocks)


def walk_gains(params=None, dtype=jnp.float32, dims=None) -> wbc.WBCGains:
    """The controller's gains: :class:`~jaxsim.control.wbc.WBCGains` defaults, sized to a
    robot of ``dims`` (:func:`~jaxsim.control.parts.scaled_gains`) when given, with the
    parameter file's ``controller`` gain values (gait values are :func:`walk_gait`'s)."""
    g, _ = split_controller_params(load_params(params).get("controller"))
    named = wbc.gains_from_dict(g, dtype)
    if dims is None:
        return named
    scaled = parts_lib.scaled_gains(wbc.default_gains(dtype), dims)
    return scaled.replace(**{k: getattr(named, k) for k in g})


def run_walk(loaded, terrain: str = "flat", steps: int = 10, wave_hand: bool = False,
             arm_compensation: bool = True, params=None, progress: bool = True,
             parts: dict | None = None, num_samples: int | None = None):
    """Scenario (a)/(b): walk ``steps`` steps on ``terrain`` (``"flat"`` / ``"uneven"``),
    optionally waving the right hand, with or without yaw-compensating arm motion.

    ``loaded``: :class:`jaxsim.load.LoadedModel` (the built-in humanoid or another with
    the parts of :data:`~jaxsim.control.robot_scene.DEFAULT_PARTS`, overridable by ``parts``). ``params``: a parameter
    file's dict (or its path): ``contact`` / ``actuator`` overrides, and ``controller``
    gains (:class:`~jaxsim.control.wbc.WBCGains` names) and gait values
    (:data:`~jaxsim.control.plan.GAIT_KEYS`). ``num_samples``: pad the reference to this many samples (shares
    one compilation between walks of different lengths).

    Returns ``(arrays, summary)``: run-file arrays
    (:func:`~jaxsim.control.metrics.walk_run_arrays`) and the metrics
    (:func:`~jaxsim.control.metrics.walk_summary`)."""
    walk = build_walk(loaded, terrain, steps, params, parts)
    setup, gait, gains = walk.setup, walk.gait, walk.gains
    # footholds on the uneven terrain; on flat ground at the start feet's height
    plan = make_plan(setup, gait, wave_hand=wave_hand, arm_compensation=arm_compensation,
                     terrain=setup.scene.terrain if terrain == "uneven" else None,
                     num_samples=num_samples)
    duration = float(reference.walk_duration(gait))
    logs, health, timing = simulate_walk(setup, gains, plan, duration, progress=progress,
                                         desc=f"walk {terrain}")
    arrays = walk_run_arrays(setup, plan, logs, health)
    arrays[settings.RECORD_KEY] = settings.record_json(walk_record(setup, load_params(params),
                                                                   "walk"))
    summary = walk_summary(setup, plan, gait, logs, arrays, timing, wave_hand)
    summary.update(terrain=terrain, wave_hand=bool(wave_hand),
                   arm_compensation=bool(arm_compensation))
    return arrays, summary
