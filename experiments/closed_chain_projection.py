"""How many Gauss–Newton iterations does the projection onto the loop closures need?

    python experiments/closed_chain_projection.py [--out DIR]

On tests/test_closed_chains.py's closed-chain leg (floating torso; connect, weld, two
tendon equalities, a joint coupling) and planar four-bar: (1) along a 1 s passive Euler
rollout from unit random velocities, at every 25th state, one more step's largest
equality residual before the projection and after 1, 2 and 3 iterations of
:func:`jaxsim.equality.project` (and ``|G q̇|`` after it), at 2 ms and 5 ms steps (what
:data:`jaxsim.equality.PROJECTION_ITERATIONS` is chosen from); (2) from the reference
pose perturbed by N(0, σ²) in every coordinate (5 draws per σ), the largest residual after
k = 0..8 iterations (:data:`jaxsim.equality.START_ITERATIONS`). Writes
``DIR/closed-chain-projection.json``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", default=str(ROOT / "experiments" / "results" / "cpu"))
    args = p.parse_args()

    import jax
    jax.config.update("jax_enable_x64", True)
    import jax.numpy as jnp
    import numpy as np

    from jaxsim import equality
    from jaxsim.configuration import integrate_positions
    from jaxsim.integrate import accelerations, initial_state, rollout
    from jaxsim.load import load_mjmodel_from_xml_string
    from jaxsim.model import from_mjmodel
    from jaxsim.types import Scene
    FOURBAR = (ROOT / "assets" / "closed_chains" / "fourbar.xml").read_text()
    LEG = (ROOT / "assets" / "closed_chains" / "floating_leg.xml").read_text()

    out = {}
    for name, xml in (("leg", LEG), ("fourbar", FOURBAR)):
        loaded = load_mjmodel_from_xml_string(xml)
        model = from_mjmodel(loaded.mjmodel)
        rng = np.random.default_rng(0)
        st0 = initial_state(model, Scene(), loaded.mjmodel.qpos0, rng.normal(size=model.topo.nv))
        per_model = {"steps": {}, "starts": {}}
        for dt in (2e-3, 5e-3):
            @jax.jit
            def measure(st):
                a = accelerations(model, Scene(), st, jnp.zeros(model.topo.nu))[0]
                v = st.qvel + dt * a
                q = integrate_positions(model, st.qpos, v, dt)
                worst = [jnp.max(jnp.abs(equality.residual(model, q)))]
                for k in (1, 2, 3):
                    qk, vk = equality.project(model, q, v, k)
                    worst.append(jnp.max(jnp.abs(equality.residual(model, qk))))
                worst.append(jnp.max(jnp.abs(equality.jacobian(model, qk) @ vk)))
                return jnp.stack(worst)

            n = round(1.0 / dt)
            _, _, _, logs = jax.jit(lambda s: rollout(model, Scene(), s, n, dt=dt,
                                                      save_every=25))(st0)
            worst = np.zeros(5)
            for i in range(logs.qpos.shape[0]):
                st = st0.replace(qpos=logs.qpos[i], qvel=logs.qvel[i])
                worst = np.maximum(worst, np.asarray(measure(st)))
            per_model["steps"][f"{dt * 1e3:g} ms"] = {
                "before_projection": worst[0], "after_1": worst[1], "after_2": worst[2],
                "after_3": worst[3], "velocity_rows_after_3": worst[4]}
        project = jax.jit(lambda q, k: equality.project(model, q, jnp.zeros(model.topo.nv), k)[0],
                          static_argnums=1)
        for sigma in (0.05, 0.1, 0.3):
            worst = np.zeros(9)
            for _ in range(5):
                q = integrate_positions(model, jnp.asarray(loaded.mjmodel.qpos0),
                                        jnp.asarray(sigma * rng.normal(size=model.topo.nv)), 1.0)
                worst[0] = max(worst[0], float(jnp.max(jnp.abs(equality.residual(model, q)))))
                for k in range(1, 9):
                    r = equality.residual(model, project(q, k))
                    worst[k] = max(worst[k], float(jnp.max(jnp.abs(r))))
            per_model["starts"][f"sigma {sigma:g}"] = [float(x) for x in worst]
        out[name] = jax.tree_util.tree_map(float, per_model)
    path = Path(args.out) / "closed-chain-projection.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(out, indent=2))
    print(json.dumps(out, indent=2))
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
