"""Does the whole-body controller walk a robot driven by position (or velocity) servos as
well as the same robot driven by torque motors, and what torque error does the servos'
state-dependent force cause while a command is held over the control period?

    python -m experiments.walk_through_servos [--steps 10] [--drift-steps 2] [--out DIR]

The robot: the built-in humanoid (torque motors) and the same humanoid with every motor
replaced by a MuJoCo position servo (``tests/models/humanoid_position_servos.xml``,
written by ``python -m tests.models.make_servo_humanoids``: kp 300 / 100 / 20 N m/rad,
kv 10 / 3 / 0.5 N m s/rad for legs / arms / wrists and neck, ctrl range = the joint range,
the motors' torque limits as force range), and with velocity servos
(``tests/models/humanoid_velocity_servos.xml``: kv 40 / 15 / 2 N m s/rad, ctrl range
±8 rad/s). Each walks ``--steps`` steps with ``jaxsim walk --model MODEL --terrain
flat|uneven`` (walk outputs under ``--out``); their summaries' figures are compared.

Torque drift: the controller's ctrl is held for the 5 ms control period (five 1 ms physics
steps) while the servo's bias ``−kp L − kv L̇`` follows the moving joint. Over a
``--drift-steps`` walk on flat ground with the servos, every physics step's servo torque
(the simulator's actuator law at that step's state under the held ctrl) is compared with
the torque the controller commanded for the period, once with the servo law inverted at
the tick's state (lookahead 0) and once at the state predicted half a period ahead
(:data:`jaxsim.control.closed_loop.SERVO_LOOKAHEAD`, the controller's default): RMS and
maximum error per physics step and of the period mean, over all actuators and periods
whose torque is within the servos' reach. Writes
``experiments/results/cpu/walk-through-servos.json`` with every figure, the commands and
the machine.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SERVO_MODEL = "tests/models/humanoid_position_servos.xml"
MODELS = {"motors": "humanoid", "position_servos": SERVO_MODEL,
          "velocity_servos": "tests/models/humanoid_velocity_servos.xml"}
WALK_KEYS = ("fell", "steps_completed", "distance", "zmp_in_support_fraction",
             "zmp_margin_min", "zmp_tracking_rms", "com_tracking_rms", "yaw_moment_rms")
RESULT = ROOT / "experiments" / "results" / "cpu" / "walk-through-servos.json"


def _run(cmd: list[str]) -> float:
    print("$", " ".join(cmd), flush=True)
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, cwd=ROOT)
    return time.perf_counter() - t0


def servo_torque_drift(model_path: str, steps: int, lookahead: float) -> dict:
    """The servo torque error of a ``steps``-step closed-loop walk on flat ground when the
    controller inverts the servo law ``lookahead`` s ahead of each tick (module
    docstring): per physics step ``τ_servo(q_k, q̇_k, ctrl) − τ_commanded`` (N m), and the
    period mean of it, over the actuators whose commanded torque is inside their bounds at
    the tick."""
    from jaxsim import actuator, integrate
    from jaxsim.control import closed_loop, wbc
    from jaxsim.control.plan import command, make_plan
    from jaxsim.control.run import build_walk, controller_warm_start
    from jaxsim.control import reference
    from jaxsim.load import load_mjmodel

    walk = build_walk(load_mjmodel(str(ROOT / model_path)), "flat", steps)
    setup, gains = walk.setup, walk.gains
    plan = make_plan(setup, walk.gait, arm_compensation=True)
    model, scene, rmap = setup.model, setup.scene, setup.rmap
    sensors = closed_loop.walking_sensors(rmap)
    ad = np.asarray(rmap.act_dofs)
    jd = list(rmap.joint_dofs)
    rows = np.asarray([jd.index(d) for d in ad])

    @jax.jit
    def period(state, cs, info):
        qpos, qvel, hands, zmp = sensors(model, scene, state, info, None)
        out, cs = wbc.solve(model, rmap, gains, command(rmap, plan, state.time), qpos, qvel,
                            cs, hands, zmp_measured=zmp, lookahead=lookahead)
        tau = out.tau[rows]
        q, v = qpos[np.asarray(rmap.act_qadr)], qvel[ad]
        b = wbc.actuator_torque_bounds(rmap, q, v)
        reach = (tau > b[:, 0]) & (tau < b[:, 1])

        def physics(st, _):
            servo = actuator.actuator_generalized_forces(model, scene.actuator, st.qpos,
                                                         st.qvel, out.ctrl)[ad]
            new, inf = integrate.step(model, scene, st, out.ctrl, closed_loop.DT)
            return new, (servo - tau, inf)

        state, (err, infos) = jax.lax.scan(physics, state, None,
                                           length=closed_loop.CONTROL_EVERY)
        info = jax.tree_util.tree_map(lambda x: x[-1], infos)
        return state, cs, info, err, reach, tau

    state = setup.state0
    cs = controller_warm_start(setup, gains, plan)
    _, info = integrate.step(model, scene, state, jnp.zeros(model.topo.nu, state.qvel.dtype),
                             0.0)
    n = int(round(float(reference.walk_duration(walk.gait))
                  / (closed_loop.DT * closed_loop.CONTROL_EVERY)))
    errs, reaches, taus = [], [], []
    for _ in range(n):
        state, cs, info, err, reach, tau = period(state, cs, info)
        errs.append(np.asarray(err))
        reaches.append(np.asarray(reach))
        taus.append(np.asarray(tau))
    err, reach, tau = np.stack(errs), np.stack(reaches), np.stack(taus)  # (T, 5, nu), (T, nu)
    step_err = err[np.broadcast_to(reach[:, None, :], err.shape)]
    mean_err = err.mean(1)[reach]
    return {
        "lookahead_s": lookahead, "periods": n, "fell": bool(state.qpos[2] < 0.5 * float(
            setup.state0.qpos[2])),
        "commanded_torque_rms_nm": float(np.sqrt(np.mean(tau[reach] ** 2))),
        "out_of_reach_fraction": float(1.0 - reach.mean()),
        "step_error_rms_nm": float(np.sqrt(np.mean(step_err ** 2))),
        "step_error_max_nm": float(np.max(np.abs(step_err))),
        "period_mean_error_rms_nm": float(np.sqrt(np.mean(mean_err ** 2))),
        "period_mean_error_max_nm": float(np.max(np.abs(mean_err))),
        "first_step_error_max_nm": float(np.max(np.abs(err[:, 0][reach]))),
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--steps", type=int, default=10)
    ap.add_argument("--drift-steps", type=int, default=2)
    ap.add_argument("--out", default="runs/walk-through-servos")
    args = ap.parse_args(argv)
    out = Path(args.out).resolve()
    py = [sys.executable, "-m", "jaxsim", "walk"]
    commands = {f"{name}_{terrain}": py + ["--model", path, "--terrain", terrain, "--steps",
                                           str(args.steps), "--quiet", "--out",
                                           str(out / f"{name}-{terrain}")]
                for name, path in MODELS.items() for terrain in ("flat", "uneven")}
    wall = {k: _run(c) for k, c in commands.items()}
    walks = {k: {m: json.loads((Path(c[-1]) / "summary.json").read_text())[m]
                 for m in WALK_KEYS} for k, c in commands.items()}
    from jaxsim.control.closed_loop import SERVO_LOOKAHEAD

    t0 = time.perf_counter()
    drift = {f"lookahead_{s * 1e3:g}ms": servo_torque_drift(SERVO_MODEL, args.drift_steps, s)
             for s in (0.0, SERVO_LOOKAHEAD)}
    drift_wall = time.perf_counter() - t0
    from jaxsim.bench import environment

    result = {
        "question": "does the whole-body controller walk the humanoid through position "
                    "servos as well as through torque motors, and what torque error does "
                    "the servo bias drift over a held control period cause?",
        "commands": {k: " ".join(c) for k, c in commands.items()}, "command_wall_s": wall,
        "walks": walks,
        "servo_torque_drift": {"walk_steps": args.drift_steps, "terrain": "flat",
                               "model": SERVO_MODEL, "wall_s": drift_wall, **drift},
        "environment": environment(" ".join(["python", "-m", "experiments.walk_through_servos",
                                             *(argv if argv is not None else sys.argv[1:])])),
    }
    RESULT.parent.mkdir(parents=True, exist_ok=True)
    RESULT.write_text(json.dumps(result, indent=2) + "\n")
    print(json.dumps({k: result[k] for k in ("walks", "servo_torque_drift")}, indent=2))
    print(f"wrote {RESULT}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
