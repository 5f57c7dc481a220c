"""How far off is a fit that replays other settings than the recording's?

    PYTHONPATH=. python experiments/identification_step_bias.py --out experiments/results/cpu
        [--runs implicit:0.01,implicit:5e-4,rk4:1e-4] [--duration 0.4] [--iterations 10]

Records a tilted box (not the built-in humanoid: 0.5 kg, 10 cm, K = 2e4 N/m and
D = 60 N s/m per corner, dropped 6 cm with a tilt and a sideways push, so it bounces,
rocks and slides) with :func:`jaxsim.sim.simulate` in float32, as ``jaxsim simulate``
runs, once per ``integrator:dt`` of ``--runs``, every run saved every 10 ms into a run
file with its ``settings`` (:mod:`jaxsim.recording`). Each run file is read back as
``jaxsim tune impedance --reference`` reads it and K, D are fitted (Levenberg-Marquardt,
the command's default, 50 ms windows) twice: replaying the recorded settings
(:func:`jaxsim.identify.plan_replay`, the command's default) and with the defaults of a
reference that records nothing (RK4 at 0.25 ms). Each fit starts *at* the values the run
used, so the iterations only move to where the fit's rollout matches the recording best:
the relative error of that optimum from the run's values is the bias the replayed
settings cause (a start away from the truth would mix in the optimiser's own failures:
from 0.5x, LM stops at a local minimum of the implicit 10 ms box, K -10 %, D +33 %, with
100x the loss of the truth's). Writes
``DIR/identification-step-bias.json`` (every fit's values, relative errors, losses,
iterations, wall time; ``max_abs_rel_error`` of each kind of fit; command, versions,
machine).
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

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


def record(path, integrator: str, dt: float, duration: float):
    """Run the box in float32 with ``integrator`` at ``dt`` and write a run file with its
    settings, saved every :data:`SAVE_DT`."""
    import jax.numpy as jnp
    import numpy as np

    from jaxsim import runfile, sim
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
    save_every = round(SAVE_DT / dt)
    logs, health, _, _ = sim.simulate(model, scene, state, duration, dt, integrator=integrator,
                                      save_every=save_every, progress=False)
    arrays = sim.run_arrays(loaded, logs, health)
    arrays["settings"] = np.asarray(json.dumps({
        "integrator": integrator, "dt": dt, "save_dt": SAVE_DT, "precision": "float32",
        "params": params, "gravity": [0.0, 0.0, -9.81], "floor": None, "fixed_base": False,
        "model_source": "experiments/identification_step_bias.py", "command": "simulate"}))
    runfile.write_run(path, arrays)
    return bool(np.asarray(health.diverged))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", required=True)
    ap.add_argument("--runs", default="implicit:0.01,implicit:5e-4,rk4:1e-4")
    ap.add_argument("--duration", type=float, default=0.4)
    ap.add_argument("--iterations", type=int, default=10)
    args = ap.parse_args(argv)

    import jax

    jax.config.update("jax_enable_x64", True)
    import numpy as np

    from jaxsim import identify, tune
    from jaxsim.bench import environment

    names = tuple(TRUTH)
    fits = []
    with tempfile.TemporaryDirectory() as tmp:
        for item in args.runs.split(","):
            integrator, dt = item.split(":")
            path = Path(tmp) / f"{integrator}-{dt}.npz"
            diverged = record(path, integrator, float(dt), args.duration)
            ref = identify.reference_from_run(path)
            for label, choice in (("recorded", (None, None)), ("default", ("rk4", 2.5e-4))):
                replay = identify.plan_replay([ref], names, identify.FitSettings(), *choice)
                setup = identify.setup_fit(ref, names, replay.settings, replay.params)
                x0 = np.log([TRUTH[n] for n in names])
                prob = identify.make_problem(setup, ref, x0)
                h = tune.optimise(prob, optimizer="lm", iterations=args.iterations,
                                  lr=float("inf"), out_dir=Path(tmp) / f"{item}-{label}",
                                  definition={"run": item, "fit": label}, progress=False)
                final = prob.to_values(h.x)
                rel = {n: final[n] / TRUTH[n] - 1.0 for n in names}
                fits.append({"run": {"integrator": integrator, "dt": float(dt),
                                     "diverged": diverged},
                             "fit": label, "replay": replay.source,
                             "fit_integrator": setup.settings.integrator, "fit_dt": setup.dt,
                             "final": final, "rel_error": rel,
                             "losses": np.asarray(h.losses).tolist(),
                             "iterations": int(h.iterations), "converged": bool(h.converged),
                             "wall_time_s": h.wall_time_s})
                print(f"run {item}, fit {label} ({setup.settings.integrator} "
                      f"{setup.dt:.3g} s): " + ", ".join(f"{n} {100 * e:+.3f} %"
                                                         for n, e in rel.items()), flush=True)
    worst = {label: max(abs(e) for f in fits if f["fit"] == label
                        for e in f["rel_error"].values()) for label in ("recorded", "default")}
    other = [f for f in fits if f["fit"] == "default" and f["replay"] == "chosen"]
    result = {"question": "how far off is a fit that replays other settings than the "
                          "recording's", "model": "tilted box, 0.5 kg, 8 corner points",
              "truth": TRUTH, "fixed": FIXED, "save_dt": SAVE_DT, "duration_s": args.duration,
              "start": "the truth", "fits": fits, "max_abs_rel_error": worst,
              "max_abs_rel_error_other_settings": max(
                  abs(e) for f in other for e in f["rel_error"].values()),
              "environment": environment(" ".join(["python"] + sys.argv))}
    path = Path(args.out) / "identification-step-bias.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(result, indent=2) + "\n")
    print(f"max |rel. error|: {worst}; with other settings than the recording's: "
          f"{result['max_abs_rel_error_other_settings']:.3g}")
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
