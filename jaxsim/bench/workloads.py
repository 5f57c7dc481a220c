"""What the benchmarks simulate: our set-up of a model (scene, contact points, perturbed
batches of initial states), MJX's, and the rollout functions both are timed with."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from jaxsim import baselines
from jaxsim.errors import InputError


DEFAULT_K = 1.0e5  # N/m per point
DEFAULT_D = 500.0  # N s/m per point
DEFAULT_SIGMA = 0.01  # initial-state noise (m, rad, m/s, rad/s)


def mjx_humanoid_path() -> Path:
    """MJX's humanoid (``mujoco/mjx/test_data/humanoid/humanoid.xml``)."""
    mjx = baselines.import_mjx()

    return Path(mjx.__file__).parent / "test_data" / "humanoid" / "humanoid.xml"


def ours_setup(source: str = "humanoid", *, dtype=None, stiffness: float = DEFAULT_K,
               damping: float = DEFAULT_D, points: str = "soles", mode: str = "hard"):
    """``(loaded, model, scene, state0)`` for a benchmark of ours.

    ``points``: ``"soles"`` keeps the ``contact_*`` sites (the built-in humanoid's 8 sole
    points), ``"all"`` every point of :func:`jaxsim.sim.build_scene` (for MJX's humanoid: its
    4 foot capsules' 8 cap spheres). ``state0``: the model's first keyframe (MJX's humanoid:
    ``squat``, feet on the floor), contacts fresh."""
    import jax
    import jax.numpy as jnp

    from jaxsim import contact, sim
    from jaxsim.load import load_mjmodel
    from jaxsim.model import from_mjmodel

    dtype = dtype or jnp.float32
    loaded = load_mjmodel(source)
    model = from_mjmodel(loaded.mjmodel, loaded.source).astype(dtype)
    scene = sim.build_scene(loaded, model, {"stiffness": stiffness, "damping": damping,
                                            "mode": mode})
    if points == "soles":
        idx = scene.points.indices("contact_")
        if len(idx) == 0:
            raise InputError(f"{source}: no contact_* sole points")
        pts = scene.points.subset(idx)
        pts = jax.tree_util.tree_map(lambda x: jnp.asarray(x, dtype), pts)
        scene = scene.replace(points=pts)
    state = sim.start_state(loaded, model, scene)
    if scene.points is not None:
        state = state.replace(contact=contact.initial_contact_state(scene.points, dtype=dtype))
    return loaded, model, scene, state


def ours_source(name: str):
    """(model source, points rule) of a throughput model name: ``"humanoid"`` (8 sole
    points), ``"humanoid-all"`` (the built-in humanoid with every point it gets from its
    model: the soles, and the limbs' and torso's collision geoms a fallen robot lands on),
    ``"mjx-humanoid"`` (its foot capsules' points), or a model path (its ``contact_*`` sites
    when it has any, else all its points)."""
    if name == "mjx-humanoid":
        return str(mjx_humanoid_path()), "all"
    if name == "humanoid":
        return name, "soles"
    if name == "humanoid-all":
        return "humanoid", "all"
    import mujoco

    from jaxsim.load import load_mjmodel

    mjm = load_mjmodel(name).mjmodel
    sites = [mujoco.mj_id2name(mjm, mujoco.mjtObj.mjOBJ_SITE, i) or "" for i in range(mjm.nsite)]
    return name, "soles" if any(n.startswith("contact_") for n in sites) else "all"


def ours_batch(model, state, batch: int, sigma: float = DEFAULT_SIGMA, seed: int = 0):
    """``batch`` perturbed copies of ``state`` (leading axis), all different."""
    from jaxsim import sim

    return sim.perturbed_states(model, state, batch, sigma, seed)


def gradient_problem(name: str, batch: int):
    """The gradient benchmarks' set-up: ``(model, scene, states, stiffness)`` for the model
    ``name`` (built-in name, path or ``mjx-humanoid``) in float32 with its sole points,
    ``batch`` perturbed initial states and a contact stiffness (N/m) per environment,
    spread over ``DEFAULT_K`` … 1.1 ``DEFAULT_K`` (inputs differ per environment)."""
    import jax.numpy as jnp

    source, points = ours_source(name)
    _, model, scene, st0 = ours_setup(source, dtype=jnp.float32, points=points)
    states = ours_batch(model, st0, batch, DEFAULT_SIGMA, seed=1)
    K = DEFAULT_K * (1.0 + 0.1 * jnp.linspace(0.0, 1.0, batch, dtype=jnp.float32))
    return model, scene, states, K


def final_heights(model, scene, states, stiffness, n_steps: int, *, dt: float,
                  integrator: str = "implicit", checkpoint: str = "none",
                  save_every: int | None = None, step_saves: tuple | None = None):
    """Final base height (m, world z) of each environment (batch,) after ``n_steps`` physics
    steps of ``dt`` s from ``states`` (leading batch axis), each environment with its own
    contact stiffness ``stiffness`` (batch,; N/m): the loss of the gradient benchmarks.
    ``checkpoint``/``save_every``/``step_saves`` are :func:`jaxsim.integrate.rollout`'s
    (default: one block of ``n_steps``; the rollout's own saves)."""
    import jax

    from jaxsim.integrate import STEP_SAVES, rollout

    def one(x, k):
        sc = scene.replace(contact=scene.contact.replace(stiffness=k))
        out = rollout(model, sc, x, n_steps, dt=dt, save_every=save_every or n_steps,
                      checkpoint=checkpoint, log=lambda m, s, y, info: y.qpos[2],
                      integrator=integrator,
                      step_saves=STEP_SAVES if step_saves is None else step_saves)
        return out[0].qpos[2]

    return jax.vmap(one)(states, stiffness)


def ours_rollout_fn(n_steps: int, dt: float, integrator: str = "euler", controller=None,
                    controller_params=None, reference=None, sensors=None,
                    control_every: int = 1):
    """``jit(vmap(state -> final state after n_steps))`` of :func:`jaxsim.integrate.rollout`
    with model and scene as (unbatched) arguments."""
    import jax

    from jaxsim.integrate import rollout

    n_control = n_steps // control_every

    def one(model, scene, st):
        kw = {}
        if controller is not None:
            kw = dict(controller=controller, controller_params=controller_params,
                      reference=reference, sensors=sensors)
        out = rollout(model, scene, st, n_control, dt=dt, integrator=integrator,
                      control_every=control_every, save_every=n_control,
                      log=lambda m, s, x, info: x.qpos, **kw)
        return out[0], out[2].diverged

    return jax.jit(jax.vmap(one, in_axes=(None, None, 0)))


def mjx_setup(*, constraints: bool = True, source: Path | None = None, keyframe: int = 0):
    """``(mjmodel, mjx_model, qpos0, qvel0)`` of MJX's humanoid (file settings; with
    ``constraints=False`` the copy has ``mjDSBL_CONSTRAINT``)."""
    import mujoco
    mjx = baselines.import_mjx()

    mjm = mujoco.MjModel.from_xml_path(str(source or mjx_humanoid_path()))
    if not constraints:
        mjm.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONSTRAINT)
    d = mujoco.MjData(mjm)
    if mjm.nkey > keyframe:
        mujoco.mj_resetDataKeyframe(mjm, d, keyframe)
    return mjm, mjx.put_model(mjm), d.qpos.copy(), d.qvel.copy()


def mjx_batch(mjm, m, qpos0, qvel0, batch: int, sigma: float = DEFAULT_SIGMA, seed: int = 0):
    """A batch of MJX ``Data`` at perturbed states (tangent-space noise as ours)."""
    import jax
    import jax.numpy as jnp
    import mujoco
    mjx = baselines.import_mjx()

    rng = np.random.default_rng(seed)
    qpos = np.empty((batch, mjm.nq))
    for i in range(batch):  # mj_integratePos: quaternions rotated by the noise
        q = qpos0.copy()
        mujoco.mj_integratePos(mjm, q, sigma * rng.normal(size=mjm.nv), 1.0)
        qpos[i] = q
    qvel = qvel0 + sigma * rng.normal(size=(batch, mjm.nv))
    dtype = jnp.float64 if jax.config.jax_enable_x64 else jnp.float32

    def make(q, v):
        return mjx.make_data(m).replace(qpos=q, qvel=v)

    return jax.jit(jax.vmap(make))(jnp.asarray(qpos, dtype), jnp.asarray(qvel, dtype))


def mjx_rollout_fn(n_steps: int):
    """``jit(vmap(data -> data after n_steps mjx.step))`` with the model as an argument."""
    import jax
    mjx = baselines.import_mjx()

    def one(m, d):
        def body(d, _):
            return mjx.step(m, d), None

        d, _ = jax.lax.scan(body, d, None, length=n_steps)
        return d.qpos, d.qvel

    return jax.jit(jax.vmap(one, in_axes=(None, 0)))


def default_steps(batch: int, platform_: str, sim_: str = "ours") -> int:
    """Physics steps per timed call: enough work per call, few seconds per call."""
    if platform_ == "cpu":
        if batch == 1:
            return 1000
        return 100 if sim_ == "ours" else 20
    if batch <= 1024:
        return 1000
    if batch <= 4096:
        return 500
    if batch <= 16384:
        return 200
    return 100
