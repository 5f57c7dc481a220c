"""The lane step (jaxsim.lane_step) and the one-kernel rollout (jaxsim.lane_kernel) against
the reference step, jaxsim.integrate.step.

The lane step runs op by op here (eagerly): XLA's CPU compiler duplicates the unrolled
scalar chains into every consumer and does not finish compiling a humanoid's step (see
the module docstring). The kernel runs in Pallas' interpreter on a box."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxsim import integrate, lane_kernel, lane_step, sim
from jaxsim.bench import standing
from jaxsim.bench.workloads import ours_setup
from jaxsim.errors import InputError

from conftest import MJX_HUMANOID, REPO

MODELS = {
    "mjx-humanoid": (str(MJX_HUMANOID), "all"),
    "builtin": ("humanoid", "soles"),
    # 30 kg biped written for the tests: gear-1 torque motors, box soles (38 points)
    "biped-small": (str(REPO / "tests" / "models" / "biped_small_boxsoles.xml"), "all"),
}


def _setup(name, dtype):
    src, pts = MODELS[name]
    loaded, model, scene, st0 = ours_setup(src, dtype=dtype, points=pts)
    return loaded, model, scene, st0


def _pd(loaded, model):
    mjm = loaded.mjmodel
    return (standing.joint_pd(mjm, 200.0, 5.0, model.body_mass.dtype),
            standing.pd_controller(mjm, 200.0, 5.0))


def _pressed_states(model, st0, n, seed):
    """``n`` perturbed copies of the start, lowered 1 cm so the feet press into the floor
    (stick and slip both occur under the noise on the velocities)."""
    states = sim.perturbed_states(model, st0, n, 0.3, seed)
    return states.replace(qpos=states.qpos.at[:, 2].add(-0.01))


@pytest.mark.parametrize("name,integrator", [("mjx-humanoid", "implicit"),
                                             ("builtin", "euler"),
                                             ("biped-small", "implicit")])
def test_lane_step_equals_the_reference_step(name, integrator):
    """Float64, three consecutive steps from pressed, moving states (contacts starting,
    sticking and slipping): accelerations to 1e-10 relative, positions and velocities,
    contact anchors, material points and activity as the reference's."""
    loaded, model, scene, st0 = _setup(name, jnp.float64)
    pd_lanes, pd = _pd(loaded, model)
    dt = 5e-3 if integrator == "implicit" else 1e-3
    states = _pressed_states(model, st0, 3, seed=1)

    @jax.jit
    def ref(states):
        def one(st):
            new, info = integrate.step(model, scene, st, pd(st.qpos, st.qvel), dt, integrator)
            return new, info.qacc
        return jax.vmap(one)(states)

    active_seen = 0
    for _ in range(3):
        new_ref, qacc_ref = ref(states)
        lanes, qacc = lane_step.step(model, scene, lane_step.to_lanes(states), pd_lanes, dt,
                                     integrator)
        new = lane_step.from_lanes(lanes)
        scale = np.abs(np.asarray(qacc_ref)).max()
        np.testing.assert_allclose(np.asarray(qacc.T), qacc_ref, rtol=0, atol=1e-10 * scale)
        np.testing.assert_allclose(new.qpos, new_ref.qpos, rtol=0, atol=1e-12)
        np.testing.assert_allclose(new.qvel, new_ref.qvel, rtol=0, atol=1e-10 * scale * dt)
        np.testing.assert_array_equal(new.contact.active, new_ref.contact.active)
        on = np.asarray(new_ref.contact.active)
        np.testing.assert_allclose(np.asarray(new.contact.anchor)[on],
                                   np.asarray(new_ref.contact.anchor)[on], rtol=0, atol=1e-12)
        np.testing.assert_allclose(new.contact.material, new_ref.contact.material, rtol=0,
                                   atol=1e-12)
        active_seen += int(on.sum())
        states = new_ref
    assert active_seen > 0  # the comparison covered contact forces


def test_lane_step_in_float32_is_within_1e5_of_float64():
    """Float32 accelerations of the lane step on pressed, moving states of MJX's humanoid
    are within 1e-5 of the largest of the float64 reference step's (the issue's bound for
    the fast paths; the float32 reference step itself is within 4e-6 here)."""
    loaded, model64, scene64, st64 = _setup("mjx-humanoid", jnp.float64)
    pd_lanes64, pd = _pd(loaded, model64)
    states64 = _pressed_states(model64, st64, 2, seed=2)
    to32 = lambda t: jax.tree_util.tree_map(
        lambda x: x.astype(jnp.float32) if jnp.issubdtype(x.dtype, jnp.floating) else x, t)
    one = lambda st: integrate.step(model64, scene64, st, pd(st.qpos, st.qvel), 5e-3,
                                    "implicit")[1].qacc
    exact = np.asarray(jax.jit(jax.vmap(one))(states64))
    _, qacc32 = lane_step.step(model64.astype(jnp.float32), to32(scene64),
                               lane_step.to_lanes(to32(states64)), to32(pd_lanes64), 5e-3,
                               "implicit")
    err = np.abs(np.asarray(qacc32.T, np.float64) - exact).max()
    assert err <= 1e-5 * np.abs(exact).max()


def test_parameter_views_give_the_same_step():
    """The kernel reads the model, scene and controller through ParamView offsets into
    one packed vector: the step through those views equals the step on the arrays."""
    loaded, model, scene, st0 = _setup("builtin", jnp.float64)
    pd_lanes, _ = _pd(loaded, model)
    rows = lane_step.rows_of(lane_step.to_lanes(_pressed_states(model, st0, 2, seed=3)))
    theta, treedef, layout = lane_kernel.pack_params((model, scene, pd_lanes), jnp.float64)
    assert theta.shape[0] & (theta.shape[0] - 1) == 0
    views = jax.tree_util.tree_unflatten(
        treedef, [lane_kernel.ParamView(theta, off, shape, theta.dtype)
                  for off, shape in layout])
    direct, qacc = lane_step.step_rows(model, scene, rows, pd_lanes, 5e-3, "implicit")
    viewed, qacc_v = lane_step.step_rows(*views[:2], rows, views[2], 5e-3, "implicit")
    np.testing.assert_array_equal(np.stack(qacc), np.stack(qacc_v))
    np.testing.assert_array_equal(np.stack(direct.qpos), np.stack(viewed.qpos))


def test_kernel_rollout_in_the_interpreter_equals_the_reference_rollout():
    """The one-kernel rollout in Pallas' interpreter (lanes padded to a block, the loop of
    steps, the state packed in rows) against jaxsim.integrate.rollout on a falling box:
    the same final states; a lane started beyond the divergence limit is flagged at step
    0 and keeps its start, as the reference rollout keeps it."""
    loaded, model, scene, st0 = ours_setup("assets/box_drop.xml", dtype=jnp.float64,
                                           points="all")
    states = sim.perturbed_states(model, st0, 3, 0.1, 0)
    states = states.replace(qvel=states.qvel.at[2, 0].set(2.0e4))
    pd_lanes = standing.joint_pd(loaded.mjmodel, 0.0, 0.0, jnp.float64)
    out, bad, first = lane_kernel.rollout(model, scene, lane_step.to_lanes(states), pd_lanes,
                                          80, 5e-3, "implicit", block=4, interpret=True)

    def ref(st):
        final, _, health, _ = integrate.rollout(model, scene, st, 80, dt=5e-3,
                                                integrator="implicit", save_every=80,
                                                log=lambda *a: 0.0)
        return final, health

    final, health = jax.jit(jax.vmap(ref))(states)
    np.testing.assert_array_equal(np.asarray(bad), np.asarray(health.diverged))
    np.testing.assert_array_equal(np.asarray(first), np.asarray(health.first_bad_step))
    assert list(np.asarray(bad)) == [False, False, True]
    np.testing.assert_allclose(np.asarray(out.qpos.T), final.qpos, rtol=0, atol=1e-12)
    np.testing.assert_allclose(np.asarray(out.qvel.T), final.qvel, rtol=0, atol=1e-10)
    np.testing.assert_array_equal(np.asarray(out.qpos.T)[2], states.qpos[2])
    np.testing.assert_array_equal(np.asarray(out.active.T)[:2], final.contact.active[:2])
    assert np.asarray(out.active)[:, :2].sum() >= 8  # both boxes landed: contacts were on


BALL_ARM = """<mujoco><worldbody><geom type="plane" size="1 1 .1"/>
<body pos="0 0 1"><joint type="ball"/><geom type="capsule" size=".05" fromto="0 0 0 0 0 -.5"/>
</body></worldbody></mujoco>"""


def test_what_the_lane_step_does_not_cover_is_refused_by_name(tmp_path):
    from jaxsim.load import load_mjmodel
    from jaxsim.model import from_mjmodel

    path = tmp_path / "ball_arm.xml"
    path.write_text(BALL_ARM)
    loaded = load_mjmodel(str(path))
    model = from_mjmodel(loaded.mjmodel, loaded.source)
    scene = sim.build_scene(loaded, model)
    assert "ball joint" in lane_step.unsupported(model, scene, "implicit")
    loaded, model, scene, st0 = _setup("builtin", jnp.float32)
    assert "rk4" in lane_step.unsupported(model, scene, "rk4")
    smooth = scene.replace(contact=scene.contact.replace(mode="smooth"))
    assert "smooth contact law" in lane_step.unsupported(model, smooth, "implicit")
    lanes = lane_step.to_lanes(sim.perturbed_states(model, st0, 2, 0.1, 0))
    pd_lanes = standing.joint_pd(loaded.mjmodel, 0.0, 0.0)
    with pytest.raises(InputError, match="smooth contact law"):
        lane_kernel.rollout(model, smooth, lanes, pd_lanes, 2, 1e-3, interpret=True)
