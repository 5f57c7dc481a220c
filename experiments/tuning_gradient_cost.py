"""What do the tuning jobs' gradients cost against their forward rollouts, in time and memory?

    python experiments/tuning_gradient_cost.py --job walk|drop --out DIR [--batch B]
        [--horizon SECONDS] [--rounds R] [--mode reverse|forward]
        [--qp-solve implicit|factorisation] [--openblas-threads N]
        [--sub-batch N] [--remat-sub-batches]

* ``walk`` (``jaxsim tune gains``' gradient): the built-in humanoid walks 2 steps on flat
  ground under the whole-body controller (5 ms control period, 1 ms semi-implicit Euler
  physics), ``B`` rollouts from velocity-perturbed starts (σ 0.01), under one ``vmap`` or
  in sub-batches run one after the other (``--sub-batch``; by default the whole batch, and
  with ``--qp-solve factorisation`` on the CPU at most :data:`FACTORISATION_CPU_WIDTH`; with
  ``--remat-sub-batches`` the backward pass recomputes each sub-batch's forward and keeps
  one sub-batch's tape at a time); loss = mean squared
  base displacement over the horizon; gradient w.r.t. a log-scale on each of
  ``gain_tuning.DEFAULT_GAINS`` (reverse mode, per-step checkpointing). ``--qp-solve
  factorisation`` differentiates the QP's solves through their Cholesky factorisation
  (one LAPACK call per batched solve) instead of :func:`jaxsim.spd.implicit_step_solve`
  (the controller's: LAPACK calls of at most 8 matrices).
* ``drop`` (``jaxsim tune impedance``' gradient): the built-in humanoid dropped 3 cm onto
  its feet, passive, ``B`` perturbed starts (σ 0.01), RK4 at 0.5 ms; loss = mean squared
  base height; gradient w.r.t. (log K, log D) by forward mode (``jax.jacfwd``) or reverse
  mode.

Forward and gradient programs are compiled ahead of time (compile seconds recorded), then
called in turn ``R`` rounds (every call's time kept). XLA's memory analysis of each
program (argument, output and temporary bytes) and the process's peak RSS are recorded; a
program whose temporaries exceed the memory this machine has free is not run (it would be
killed) and the JSON says so under ``not_run``.
``--openblas-threads`` sets ``OPENBLAS_NUM_THREADS`` for this process before anything loads
(the default 1 is what importing jaxsim sets; 0 leaves OpenBLAS its own default). Writes
``DIR/tuning-gradient-cost-<job>-<tag>.json`` with the exact command, versions and machine.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import sys
import time
from pathlib import Path

FACTORISATION_CPU_WIDTH = 128
"""Widest ``vmap`` of the walk with ``--qp-solve factorisation`` on the CPU: its batched
solves are one LAPACK call each, which above a batch of 128 can deadlock XLA's CPU thread
pool (``experiments/cpu_vmap_hang_batched_solve.py``)."""


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--job", choices=("walk", "drop"), required=True)
    ap.add_argument("--out", required=True)
    ap.add_argument("--batch", type=int, default=1)
    ap.add_argument("--horizon", type=float, default=1.0, help="simulated seconds")
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--mode", choices=("reverse", "forward"), default="reverse")
    ap.add_argument("--qp-solve", choices=("implicit", "factorisation"), default="implicit")
    ap.add_argument("--openblas-threads", type=int, default=1)
    ap.add_argument("--sub-batch", type=int, help="walk: rollouts under one vmap (default "
                    "the batch; with --qp-solve factorisation on the CPU at most "
                    f"{FACTORISATION_CPU_WIDTH})")
    ap.add_argument("--remat-sub-batches", action="store_true",
                    help="walk: rematerialise each sub-batch in the backward pass (its tape "
                    "is kept one sub-batch at a time, for one more forward pass)")
    args = ap.parse_args(argv)
    if args.batch < 1 or args.rounds < 1 or not args.horizon > 0:
        ap.error("--batch and --rounds must be >= 1, --horizon > 0")
    if args.openblas_threads > 0:
        os.environ["OPENBLAS_NUM_THREADS"] = str(args.openblas_threads)
    else:
        os.environ.pop("OPENBLAS_NUM_THREADS", None)
        os.environ["OPENBLAS_NUM_THREADS"] = ""  # keep jaxsim's import from setting it

    from jaxsim import xla_flags

    xla_flags.apply()
    if args.job == "drop":
        import jax

        jax.config.update("jax_enable_x64", True)
    import jax
    import numpy as np

    from jaxsim.bench import environment

    fwd, grad, inputs, meta = (_walk if args.job == "walk" else _drop)(args)
    rows = {}
    for name, fn in (("forward", fwd), ("gradient", grad)):
        t0 = time.perf_counter()
        compiled = jax.jit(fn).lower(*inputs).compile()
        rows[name] = {"compile_s": time.perf_counter() - t0, "compiled": compiled,
                      "times_s": []}
        mem = compiled.memory_analysis()
        rows[name]["memory_bytes"] = None if mem is None else {
            "arguments": int(mem.argument_size_in_bytes), "outputs": int(mem.output_size_in_bytes),
            "temporaries": int(mem.temp_size_in_bytes)}
    # a program whose temporaries exceed the memory this machine has free is not run: it
    # would be killed (the record says so, with XLA's figure)
    available = _available_memory_bytes()
    too_big = [n for n, r in rows.items() if r["memory_bytes"] and available
               and r["memory_bytes"]["temporaries"] > available]
    for name in rows:
        if name not in too_big:
            jax.block_until_ready(rows[name]["compiled"](*inputs))  # warm-up
    for _ in range(args.rounds):
        for name in ("forward", "gradient"):
            if name in too_big:
                continue
            t0 = time.perf_counter()
            jax.block_until_ready(rows[name]["compiled"](*inputs))
            rows[name]["times_s"].append(time.perf_counter() - t0)
    out = {name: {k: v for k, v in r.items() if k != "compiled"} for name, r in rows.items()}
    med = {n: float(np.median(r["times_s"])) if r["times_s"] else None for n, r in out.items()}
    tag = f"{args.mode}-{args.qp_solve}-blas{args.openblas_threads}-b{args.batch}" + (
        f"-remat{meta['sub_batch']}" if args.remat_sub_batches else "")
    ratio = med["gradient"] / med["forward"] if None not in med.values() else None
    result = {
        "question": "gradient cost / forward rollout cost of a tuning job",
        "job": args.job, "batch": args.batch, "horizon_s": args.horizon, "mode": args.mode,
        "qp_solve": args.qp_solve, "openblas_threads": os.environ.get("OPENBLAS_NUM_THREADS"),
        "programs": out, "median_s": med, "gradient_over_forward": ratio,
        "not_run": {n: f"XLA's temporaries {rows[n]['memory_bytes']['temporaries'] / 1e9:.1f} "
                       f"GB exceed the {available / 1e9:.1f} GB available"
                    for n in too_big},
        "available_memory_bytes": available,
        "peak_rss_bytes": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024,
        "setup": meta, "environment": environment(" ".join(["python"] + sys.argv)),
    }
    path = Path(args.out) / f"tuning-gradient-cost-{args.job}-{tag}.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(result, indent=2) + "\n")
    print(f"{args.job} batch {args.batch} {args.horizon} s {tag}: median s {med}, ratio "
          f"{ratio}, compile {out['forward']['compile_s']:.0f}/"
          f"{out['gradient']['compile_s']:.0f} s, not run: {result['not_run'] or 'none'}")
    print(f"wrote {path}")
    return 0


def _available_memory_bytes() -> int | None:
    """MemAvailable of /proc/meminfo (bytes), or None where there is none."""
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                return int(line.split()[1]) * 1024
    except OSError:
        return None
    return None


def _walk(args):
    import jax
    import jax.numpy as jnp
    import numpy as np

    from jaxsim import spd
    from jaxsim.control import box_qp, closed_loop, gain_tuning, wbc
    from jaxsim.control.plan import make_plan
    from jaxsim.control.run import build_walk, controller_warm_start
    from jaxsim.control.plan import command
    from jaxsim.load import load_mjmodel
    from jaxsim.sim import perturbed_states

    walk = build_walk(load_mjmodel("humanoid"), "flat", 2)
    setup, gait, gains = walk.setup, walk.gait, walk.gains
    plan = make_plan(setup, gait)
    cs0 = controller_warm_start(setup, gains, plan)
    names = gain_tuning.DEFAULT_GAINS
    to_gains, x0, _ = gain_tuning.gain_parameters(names, gains)
    n_control = round(args.horizon / (closed_loop.DT * closed_loop.CONTROL_EVERY))
    states = perturbed_states(setup.model, setup.state0, args.batch, 0.0, 0)
    rng = np.random.default_rng(0)
    states = states.replace(qvel=states.qvel + jnp.asarray(
        0.01 * rng.normal(size=states.qvel.shape), states.qvel.dtype))
    solve = spd.implicit_step_solve if args.qp_solve == "implicit" else spd.cholesky_solve
    model, rmap = setup.model, setup.rmap

    def controller(params, t, sensed, cs):
        g, p = params
        qpos, qvel, hands, zmp = sensed
        cmd = command(rmap, p, t)
        qp = wbc.build_qp(model, rmap, g, cmd, qpos, qvel, hands, zmp)
        x, mu, res = box_qp.pdas_box_qp(qp.H, qp.g, qp.lo, qp.hi, cs.x, cs.mu,
                                     wbc.QP_ITERATIONS, qp.prox, solve)
        return wbc.finish(model, rmap, qp, x, res).ctrl, wbc.WBCState(x, mu)

    from jaxsim import integrate

    def loss(x, st):
        g = to_gains(x)

        def one(s):
            _, _, _, base = integrate.rollout(
                model, setup.scene, s, n_control, dt=closed_loop.DT,
                control_every=closed_loop.CONTROL_EVERY, controller=controller,
                controller_params=(g, plan), controller_state=cs0, reference=lambda t: t,
                sensors=closed_loop.walking_sensors(rmap),
                log=lambda m, sc, state, info: state.qpos[:3])
            return jnp.mean(jnp.sum((base - s.qpos[:3]) ** 2, -1))

        # lax.map runs the sub-batches one after the other; each under one vmap
        body = jax.vmap(one)
        if args.remat_sub_batches:  # the backward pass keeps one sub-batch's tape at a time
            body = jax.checkpoint(body)
        subs = jax.tree_util.tree_map(
            lambda a: a.reshape((args.batch // width, width) + a.shape[1:]), st)
        return jnp.mean(jax.lax.map(body, subs))

    width = args.sub_batch or (min(args.batch, FACTORISATION_CPU_WIDTH)
                               if args.qp_solve == "factorisation"
                               and jax.default_backend() == "cpu" else args.batch)
    if args.batch % width or width > args.batch:
        raise SystemExit(f"--batch {args.batch} is not a multiple of the sub-batch {width}")

    x = jnp.asarray(x0, jnp.float32)
    meta = {"model": "humanoid (built-in)", "walk_steps": 2, "n_control": n_control,
            "dt": closed_loop.DT, "control_every": closed_loop.CONTROL_EVERY,
            "gains": list(names), "qp_iterations": wbc.QP_ITERATIONS, "sub_batch": width,
            "remat_sub_batches": bool(args.remat_sub_batches)}
    return loss, jax.grad(loss), (x, states), meta


def _drop(args):
    import jax
    import jax.numpy as jnp
    import numpy as np

    from jaxsim import identify, integrate, params, sim
    from jaxsim.load import load_mjmodel

    loaded = load_mjmodel("humanoid")
    model, scene = identify.base_scene(loaded)
    q0 = np.array(loaded.mjmodel.key_qpos[0])
    q0[2] += 0.03
    st = integrate.initial_state(model, scene, q0)
    states = sim.perturbed_states(model, st, args.batch, 0.01, 0)
    dt = 5e-4
    n = round(args.horizon / dt)

    def heights(x, sts):
        m, s = params.apply(model, scene, {"stiffness": jnp.exp(x[0]),
                                           "damping": jnp.exp(x[1])})

        def one(state):
            _, _, _, z = integrate.rollout(m, s, state, n, dt=dt, integrator="rk4",
                                           log=lambda mm, ss, stt, info: stt.qpos[2])
            return jnp.mean(z ** 2)

        return jnp.mean(jax.vmap(one)(sts))

    x = jnp.log(jnp.asarray([1e5, 500.0]))
    grad = (jax.grad(heights) if args.mode == "reverse"
            else lambda x, s: jax.jacfwd(heights)(x, s))
    meta = {"model": "humanoid (built-in), passive, dropped 3 cm", "dt": dt,
            "integrator": "rk4", "steps": n, "parameters": ["log stiffness", "log damping"]}
    return heights, grad, (x, states), meta


if __name__ == "__main__":
    sys.exit(main())
