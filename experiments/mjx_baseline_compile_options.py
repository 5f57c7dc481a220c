"""What do XLA's compile options cost the MJX baseline of ``jaxsim check``?

    python -m experiments.mjx_baseline_compile_options [--states 2] [--out DIR]

``jaxsim check`` evaluates :func:`jaxsim.baselines.mjx_baseline` once per random state
(20 by default), a program compiled once per model. For example-robot-data's panda (a
9-body chain with a mimic-jointed gripper) and MJX's humanoid test model, this compiles
that program with three sets of XLA CPU options: backend optimisation level 0 with LLVM's
expensive passes off, LLVM's expensive passes off only
(``jaxsim.baselines.MJX_COMPILER_OPTIONS``, what ``jaxsim check`` uses), and XLA's defaults,
and times the compilation and each evaluation. Writes ``DIR/mjx-baseline-compile-options.json``.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

OPTIONS = {
    "opt_level_0_and_no_expensive_llvm": {"xla_backend_optimization_level": 0,
                                          "xla_llvm_disable_expensive_passes": True},
    "no_expensive_llvm": {"xla_llvm_disable_expensive_passes": True},
    "xla_defaults": {},
}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--states", type=int, default=2)
    p.add_argument("--out", default=str(ROOT / "experiments" / "results" / "cpu"))
    args = p.parse_args()

    import jax
    jax.config.update("jax_enable_x64", True)
    import jax.numpy as jnp
    import importlib.metadata

    import mujoco

    from jaxsim import baselines
    from jaxsim.check import random_states
    from jaxsim.load import load_mjmodel

    models = {
        "panda": str(importlib.metadata.distribution("example-robot-data").locate_file(
            "cmeel.prefix/share/example-robot-data/robots/panda_description/urdf/panda.urdf")),
        "mjx_humanoid": str(Path(mujoco.__file__).parent / "mjx" / "test_data" / "humanoid"
                            / "humanoid.xml"),
    }
    out = {}
    for name, path in models.items():
        mjm = load_mjmodel(path).mjmodel
        qpos, qvel = random_states(mjm, args.states)
        out[name] = {}
        for label, options in OPTIONS.items():
            fresh = load_mjmodel(path).mjmodel  # a new object: no cached program
            t = time.perf_counter()
            f = baselines.mjx_baseline_program(fresh, compiler_options=options)
            compile_s = time.perf_counter() - t
            calls = []
            for i in range(args.states):
                t = time.perf_counter()
                jax.block_until_ready(f(jnp.asarray(qpos[i]), jnp.asarray(qvel[i])))
                calls.append(time.perf_counter() - t)
            out[name][label] = {"compile_s": compile_s, "per_state_s": calls}
            print(name, label, out[name][label], flush=True)
    path = Path(args.out) / "mjx-baseline-compile-options.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(out, indent=2))
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
