"""How much does fitting with another integrator or step than the reference's bias the fit?

    python -m experiments.identification_step_bias --out experiments/results/cpu
        [--runs implicit:0.01,implicit:1e-3,rk4:5e-4] [--seeds 3] [--duration 0.4]
        [--iterations 8]

A tilted box (not the built-in humanoid: 0.5 kg, 10 cm, K = 2e4 N/m and D = 60 N s/m per
corner, dropped 6 cm with a tilt and a sideways push, so it bounces, rocks and slides) is
run by :func:`jaxsim.sim.simulate` in float32, as ``jaxsim simulate`` runs it, once per
``integrator:dt`` of ``--runs``, saved every 10 ms into a run file that records its
settings (:func:`jaxsim.settings.record`). Each run file is read back as ``jaxsim tune
impedance --reference`` reads it; as it is, and per seed with Gaussian measurement noise
(base position 0.05 mm, quaternion components 2.5e-5 then renormalised, about 0.05 mrad;
velocities 0.5 mm/s and 0.5 mrad/s), K and D are fitted (Levenberg-Marquardt, the
command's default, 50 ms windows) twice: replaying the recorded settings
(:func:`jaxsim.identify.plan_replay` without ``--integrator``/``--dt``: the command's
default) and replaying RK4 at 0.25 ms
(``--integrator rk4 --dt 2.5e-4``, the defaults of a recording that records nothing).
Each fit starts *at* the values the run used, so the iterations only move to where the
fit's rollout matches the recording best: the relative error of that optimum is the bias of
the replayed settings (the noise-free fit) plus what the noise adds (a start away from the
truth would mix in the optimiser's own failures). Writes
``DIR/identification-step-bias.json``: every fit (values, relative errors, losses,
iterations, wall time), per (run, fit) pair the noise-free error and the mean ± sd over
the noise seeds, the command, versions and machine.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import tempfile
from pathlib import Path

BOX_XML = """
<mujoco model="tilted_box">
  <option timestep="0.01"/>
  <worldbody>
    <geom name="floor" type="plane" size="3 3 0.1"/>
    <body name="box" pos="0 0 0.2">
      <freejoint name="box_free"/>
      <geom name="box_geom" type="box" size="0.05 0.05 0.05" mass="0.5"/>
    </body>
  </worldbody>
</mujoco>
"""
TRUTH = {"stiffness": 2.0e4, "damping": 60.0}
FIXED = {"mu_static": 1.0, "mu_dynamic": 0.8}
SAVE_DT = 0.01
NOISE = {"position_m": 5e-5, "quaternion": 2.5e-5, "velocity": 5e-4}
"""Measurement noise σ: base position (m), quaternion components (then renormalised),
every velocity (m/s, rad/s)."""
OTHER = ("rk4", 2.5e-4)
"""The other settings a fit replays: ``--integrator rk4 --dt 2.5e-4``."""


def record(path, integrator: str, dt: float, duration: float) -> bool:
    """Run the box in float32 with ``integrator`` at ``dt`` (s) for ``duration`` (s) and
    write a run file with its settings, saved every :data:`SAVE_DT`. Returns whether the
    run diverged."""
    import jax.numpy as jnp
    import numpy as np

    from jaxsim import runfile, settings, sim
    from jaxsim.load import load_mjmodel_from_xml_string
    from jaxsim.model import from_mjmodel

    loaded = load_mjmodel_from_xml_string(BOX_XML)
    params = {"contact": {**TRUTH, **FIXED}}
    model = from_mjmodel(loaded.mjmodel, loaded.source).astype(jnp.float32)
    scene = sim.build_scene(loaded, model, params["contact"])
    state = sim.start_state(loaded, model, scene)
    tilt = 0.3
    q = np.asarray(state.qpos, np.float64).copy()
    q[2] = 0.05 * (np.cos(tilt) + np.sin(tilt)) + 0.06
    q[3:7] = [np.cos(tilt / 2), np.sin(tilt / 2), 0.0, 0.0]
    v = np.zeros(6)
    v[0] = 0.4
    state = state.replace(qpos=jnp.asarray(q, jnp.float32), qvel=jnp.asarray(v, jnp.float32))
    every = round(SAVE_DT / dt)
    logs, health, _, _ = sim.simulate(model, scene, state, duration, dt, integrator=integrator,
                                      save_every=every, progress=False)
    arrays = sim.run_arrays(loaded, logs, health)
    arrays["time"] = settings.exact_time(0.0, len(arrays["time"]), dt, every)
    arrays[settings.RECORD_KEY] = settings.record_json(settings.record(
        "simulate", loaded, integrator=integrator, dt=dt, save_dt=dt * every,
        precision="float32", gravity=loaded.mjmodel.opt.gravity, params=params))
    runfile.write_run(path, arrays)
    return bool(np.asarray(health.diverged))


def with_noise(ref, seed: int):
    """``ref`` with the measurement noise :data:`NOISE` of ``seed`` on its free-body
    state (qpos [0:7], qvel [0:6])."""
    import numpy as np

    rng = np.random.default_rng(seed)
    qpos, qvel = ref.qpos.copy(), ref.qvel.copy()
    T = len(qpos)
    qpos[:, :3] += rng.normal(0.0, NOISE["position_m"], (T, 3))
    quat = qpos[:, 3:7] + rng.normal(0.0, NOISE["quaternion"], (T, 4))
    qpos[:, 3:7] = quat / np.linalg.norm(quat, axis=1, keepdims=True)
    qvel += rng.normal(0.0, NOISE["velocity"], qvel.shape)
    return dataclasses.replace(ref, qpos=qpos, qvel=qvel, source=f"{ref.source}#seed{seed}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", required=True)
    ap.add_argument("--runs", default="implicit:0.01,implicit:1e-3,rk4:5e-4")
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--duration", type=float, default=0.4)
    ap.add_argument("--iterations", type=int, default=8)
    args = ap.parse_args(argv)

    import jax

    jax.config.update("jax_enable_x64", True)
    import numpy as np

    from jaxsim import identify, recording, tune
    from jaxsim.bench import environment

    names = tuple(TRUTH)
    fits, table = [], []
    with tempfile.TemporaryDirectory() as tmp:
        for item in args.runs.split(","):
            integrator, dt = item.split(":")
            path = Path(tmp) / f"{integrator}-{dt}.npz"
            diverged = record(path, integrator, float(dt), args.duration)
            recorded = recording.read_recording(path)
            for label, choice in (("recorded", (None, None)), ("other", OTHER)):
                rels = []
                for seed in [None] + list(range(args.seeds)):
                    ref = recorded if seed is None else with_noise(recorded, seed)
                    replay = identify.plan_replay([ref], names, identify.FitSettings(),
                                                  *choice)
                    setup = identify.setup_fit(ref, names, replay.settings, replay.params)
                    prob = identify.make_problem(setup, ref, np.log([TRUTH[n] for n in names]))
                    h = tune.optimise(prob, optimizer="lm", iterations=args.iterations,
                                      lr=float("inf"),
                                      out_dir=Path(tmp) / f"{item}-{label}-{seed}",
                                      definition={"run": item, "fit": label, "seed": seed},
                                      progress=False)
                    final = prob.to_values(h.x)
                    rel = {n: final[n] / TRUTH[n] - 1.0 for n in names}
                    if seed is None:
                        noise_free = rel
                    else:
                        rels.append(rel)
                    fits.append({"run": {"integrator": integrator, "dt": float(dt),
                                         "diverged": diverged},
                                 "fit": label, "seed": seed, "replay": replay.source,
                                 "fit_integrator": setup.settings.integrator,
                                 "fit_dt": setup.dt, "final": final, "rel_error": rel,
                                 "losses": np.asarray(h.losses).tolist(),
                                 "iterations": int(h.iterations),
                                 "converged": bool(h.converged), "wall_time_s": h.wall_time_s})
                row = {"run": item, "fit": label, "fit_integrator": setup.settings.integrator,
                       "fit_dt": setup.dt, "replay": replay.source, "seeds": args.seeds}
                for n in names:
                    row[f"{n}_rel_error_noise_free"] = noise_free[n]
                    e = np.array([r[n] for r in rels])
                    row[f"{n}_rel_error_mean"] = float(e.mean())
                    row[f"{n}_rel_error_sd"] = float(e.std(ddof=1)) if len(e) > 1 else None
                table.append(row)
                print(f"run {item}, fit {label} ({setup.settings.integrator} {setup.dt:.3g} s): "
                      + ", ".join(f"{n} {100 * noise_free[n]:+.3f} % noise-free, "
                                  f"{100 * row[f'{n}_rel_error_mean']:+.2f} ± "
                                  f"{100 * (row[f'{n}_rel_error_sd'] or 0.0):.2f} %"
                                  for n in names), flush=True)
    result = {"question": "how much does fitting with another integrator or step than the "
                          "reference's bias the fitted contact law",
              "model": "tilted box, 0.5 kg, 10 cm, 8 corner points", "truth": TRUTH,
              "fixed": FIXED, "save_dt": SAVE_DT, "duration_s": args.duration,
              "noise": NOISE, "other_settings": {"integrator": OTHER[0], "dt": OTHER[1]},
              "start": "the truth", "optimizer": "lm", "iterations": args.iterations,
              "bias": table, "fits": fits,
              "environment": environment(" ".join(["python -m experiments."
                                                   "identification_step_bias"] + sys.argv[1:]))}
    path = Path(args.out) / "identification-step-bias.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(result, indent=2) + "\n")
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
