"""Gradients of whole rollouts through contact (float64): reverse mode (``jax.grad`` through
``integrate.rollout`` with its default ``checkpoint="step"``) and forward mode (``jax.jvp``)
against central finite differences, with respect to the contact stiffness K, damping D,
dynamic friction μd, a PD controller's gain and a link mass.

The scene is a 1 kg, 0.2 x 0.2 x 0.1 m box moving in the x-z plane (joints: slide x,
slide z, hinge about y; its 4 bottom corners are contact points), pushed along x by a motor
on the x slide under a PD controller towards x = 0.3 m. It starts 2 cm up, tilted, moving at
0.6 m/s and rotating: one edge touches down, the box rocks onto the other, lifts off, lands
again, slides (μd acts) and sticks where the push falls below the static friction limit,
with the corners of one edge lifting while the other's stay down. The loss is a sum of final
coordinates (x, height, tilt) and the mean height over the run, so every parameter moves it.

Each compiled function takes the parameters and the start state as arguments: the +/- runs
of the finite differences and the boundary states of the NaN checks reuse one compilation.
"""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxsim import contact, integrate, spatial, terrain
from jaxsim.load import load_mjmodel_from_xml_string
from jaxsim.model import from_mjmodel
from jaxsim.sim import build_scene

XML = """<mujoco><option gravity="0 0 -9.81"/>
  <worldbody><geom type="plane" size="0 0 1"/>
    <body name="box" pos="0 0 0.05">
      <joint name="x" type="slide" axis="1 0 0"/>
      <joint name="z" type="slide" axis="0 0 1"/>
      <joint name="pitch" type="hinge" axis="0 1 0"/>
      <geom type="box" size="0.1 0.1 0.05" mass="1"/>
    </body></worldbody>
  <actuator><motor joint="x" ctrlrange="-100 100" ctrllimited="true"/></actuator>
</mujoco>"""

BOX = 1  # body index of the box (the link whose mass is differentiated)
NAMES = ("stiffness K", "damping D", "mu_dynamic", "PD gain kp", "box mass scale")
P0 = np.array([1.0e4, 5.0, 0.4, 20.0, 1.0])  # K (N/m), D (N s/m), μd, kp (N/m), mass x
MU_STATIC = 0.5
KD = 2.0  # PD damping gain (N s/m)
X_TARGET = 0.3  # m
SMOOTH = {"smoothing": 3e-5, "slip_smoothing": 0.1}  # w ≪ static penetration ~3e-4 m
# (dt s, steps): semi-implicit Euler at 0.5 ms (sim.stable_timestep at K = 1e4 on this 1 kg
# box: ~5 ms), implicit Euler at 1 ms
STEPS = {"euler": (5e-4, 600), "implicit": (1e-3, 300)}
FD_REL = 1e-7  # relative central-difference step: its truncation error (∝ h²) and round-off
# (~1e-16 L / h) both stay far below 1e-4 (the smooth law's narrow widths make some second
# derivatives large: a 1e-5 step would leave a ~3e-3 truncation error in d L / d mass)


def _start():
    """Bottom 2 cm above the floor, pitched 0.05 rad (the +x edge lower), moving at 0.6 m/s
    along x and rotating at 0.3 rad/s."""
    return np.array([0.0, 0.02, 0.05]), np.array([0.6, 0.0, 0.3])


def _sensors(model, scene, state, info, key):
    return state.qpos[0], state.qvel[0]


def _pd(params, ref, sensed, ctrl_state):
    kp, kd = params
    q, qd = sensed
    return jnp.atleast_1d(kp * (X_TARGET - q) - kd * qd), ctrl_state


def _log(model, scene, state, info):
    c = info.contact
    return state.qpos[1], c.active, c.stick_gain, c.normal_gain, c.depth


@functools.cache
def _problem(mode: str, integrator: str):
    """``(loss, value_and_grad)`` for one contact law and integrator. ``loss(p, qpos, qvel)``
    with ``p`` = (K, D, μd, kp, box mass scale) returns ``(L, (active, stick_gain,
    normal_gain, depth, diverged))``: per step and point the contact output of the state the
    step starts from (row 0: the start state); ``value_and_grad`` (jitted) differentiates L
    w.r.t. ``p``, ``qpos`` and ``qvel``."""
    loaded = load_mjmodel_from_xml_string(XML)
    model = from_mjmodel(loaded.mjmodel)
    overrides = {"stiffness": P0[0], "damping": P0[1], "mu_static": MU_STATIC,
                 "mu_dynamic": P0[2], "mode": mode}
    if mode == "smooth":
        overrides.update(SMOOTH)
    scene = build_scene(loaded, model, overrides)
    # the box's 4 bottom corners (the face it slides on; its top corners never touch here)
    bottom = np.flatnonzero(np.asarray(scene.points.pos)[:, 2] < 0)
    scene = scene.replace(points=scene.points.subset(bottom))
    dt, n = STEPS[integrator]
    mass = jnp.asarray(model.body_mass)

    def loss(p, qpos, qvel):
        K, D, mu, kp, scale = p[0], p[1], p[2], p[3], p[4]
        sc = scene.replace(contact=scene.contact.replace(stiffness=K, damping=D, mu_dynamic=mu))
        m = model.replace(body_mass=mass.at[BOX].multiply(scale))
        st = integrate.initial_state(m, sc, qpos, qvel)
        final, _, health, (z, active, stick, gain, depth) = integrate.rollout(
            m, sc, st, n, dt=dt, integrator=integrator, controller=_pd,
            controller_params=(kp, KD), sensors=_sensors, log=_log)
        q = final.qpos
        L = q[0] + q[1] + q[2] + jnp.mean(z)
        return L, (active, stick, gain, depth, health.diverged)

    vg = jax.jit(jax.value_and_grad(loss, argnums=(0, 1, 2), has_aux=True))
    return loss, vg


def _central_differences(vg, p, qpos, qvel, rel=FD_REL):
    """Per parameter: the central difference and the (active, stick, normal-gain) flags of
    the + and - runs."""
    fd, flags = [], []
    for i in range(len(p)):
        h = rel * abs(p[i])
        e = np.zeros(len(p))
        e[i] = h
        (lp, ap), _ = vg(p + e, qpos, qvel)
        (lm, am), _ = vg(p - e, qpos, qvel)
        fd.append((float(lp) - float(lm)) / (2 * h))
        flags.append((ap[:3], am[:3]))
    return np.array(fd), flags


def _same_flags(a, b) -> bool:
    return all(np.array_equal(np.asarray(x), np.asarray(y)) for x, y in zip(a, b))


def _relerr(g, fd):
    return np.abs(np.asarray(g) - fd) / np.abs(fd)


def _assert_makes_and_breaks_contact(active, stick):
    """The run has touch-downs after lift-offs (contact made, broken, made again), points
    that slip and points that stick while in contact, and corners that lift while others
    stay down."""
    active, stick = np.asarray(active), np.asarray(stick)
    any_down = active.any(axis=1)
    landings = np.flatnonzero(any_down[1:] & ~any_down[:-1])
    liftoffs = np.flatnonzero(~any_down[1:] & any_down[:-1])
    assert len(landings) >= 2 and len(liftoffs) >= 1, (landings, liftoffs)
    assert np.any(active & (stick < 0.5)), "no point slips"
    assert np.any(active & (stick > 0.5)), "no point sticks"
    partial = any_down & ~active.all(axis=1)
    assert partial.sum() > 10, "no step with some corners down and others lifted"


CASES = [("smooth", "euler"), ("hard", "implicit")]


@pytest.mark.parametrize("mode, integrator", CASES)
def test_rollout_gradients_match_central_differences(mode, integrator):
    """d L / d (K, D, μd, kp, box mass) of a rollout that makes and breaks contact (smooth
    law: 600 semi-implicit Euler steps of 0.5 ms; hard law: 300 implicit Euler steps of
    1 ms), by reverse mode, equals central differences to 1e-4.

    Smooth law: differentiable everywhere, any values. Hard law: the rollout is only piecewise
    smooth in the parameters; its derivative is the central difference's limit only where no
    contact onset / lift-off, stick/slip switch or normal-force clamp moves between the - and
    + runs. How the values are chosen: the nominal values are physically ordinary (not tuned
    to or away from an event); the relative step 1e-7 is set by the error budget of the
    difference itself (truncation ∝ h² and round-off ~1e-16 L / h both ≪ 1e-4, see FD_REL)
    and so small that a switch lands inside the interval only if some switch quantity
    (depth of a corner at the step it touches or leaves, |F_t| - μs F_n, K δ + D δ̇) passes
    within a relative ~1e-7 of zero at some step; nothing in these values puts one there,
    and the test asserts the condition itself: the per-step, per-point ``active``,
    ``stick_gain`` and ``normal_gain`` of the + and - runs equal the nominal run's, for
    every parameter."""
    _, vg = _problem(mode, integrator)
    qpos, qvel = _start()
    (L, (active, stick, gain, _, diverged)), (g, _, _) = vg(P0, qpos, qvel)
    assert not bool(diverged)
    _assert_makes_and_breaks_contact(active, stick)
    fd, flags = _central_differences(vg, P0, qpos, qvel)
    if mode == "hard":
        for i, (plus, minus) in enumerate(flags):
            assert _same_flags(plus, (active, stick, gain)), f"a switch moves ({NAMES[i]})"
            assert _same_flags(minus, (active, stick, gain)), f"a switch moves ({NAMES[i]})"
    g = np.asarray(g)
    # every parameter moves L (a relative error of a vanishing derivative would say nothing)
    assert np.all(np.abs(g) * np.abs(P0) > 1e-4 * abs(float(L))), g
    err = _relerr(g, fd)
    print(f"\n{mode} {integrator} relative errors:", dict(zip(NAMES, err)))
    assert np.all(err <= 1e-4), dict(zip(NAMES, err))


def test_switch_check_detects_a_switch_inside_the_interval():
    """The hard-law condition is not vacuous. A 5 % step in K moves touch-down / lift-off
    steps of some corners, and the flag comparison of the + and - runs reports it. Bisection
    on K between the nominal value and +5 %, on the ``normal_gain`` flags (where a corner's
    normal force switches on or off: a touch-down with force, a clamp at 0), then finds a K*
    with such a switch inside the 1e-7 central-difference interval: the comparison reports
    it, and there the central difference is not the derivative (the loss jumps across the
    switch), which is what the condition guards against."""
    _, vg = _problem("hard", "implicit")
    qpos, qvel = _start()

    def run(K):
        p = P0.copy()
        p[0] = K
        (L, aux), (g, _, _) = vg(p, qpos, qvel)
        return aux[:3], float(L), float(g[0])

    lo, hi = P0[0], 1.05 * P0[0]
    f_lo, f_hi = run(lo)[0], run(hi)[0]
    assert not _same_flags(f_lo, f_hi)
    assert np.any(np.asarray(f_lo[0]) != np.asarray(f_hi[0])), "no onset / lift-off moves"
    gain_lo = np.asarray(f_lo[2])
    assert not np.array_equal(gain_lo, np.asarray(f_hi[2]))
    while hi - lo > FD_REL * P0[0]:
        mid = 0.5 * (lo + hi)
        if np.array_equal(np.asarray(run(mid)[0][2]), gain_lo):
            lo = mid
        else:
            hi = mid
    K = 0.5 * (lo + hi)
    h = FD_REL * K
    (fp, Lp, _), (fm, Lm, _), (_, _, gK) = run(K + h), run(K - h), run(K)
    assert not _same_flags(fp, fm)
    fd = (Lp - Lm) / (2 * h)
    print(f"\nK* = {K:.9g}: central difference {fd:.6g}, reverse mode {gK:.6g}")
    assert abs(fd - gK) > abs(gK)


def test_forward_and_reverse_mode_agree_with_central_differences():
    """Smooth law, semi-implicit Euler: along d = p0 (all five parameters scaled together),
    the forward-mode derivative (``jax.jvp``), reverse mode's g·d and the central difference
    (L(p0 + h d) - L(p0 - h d)) / 2h agree: forward and reverse to rounding, both with the
    difference to 1e-4."""
    loss, vg = _problem("smooth", "euler")
    qpos, qvel = _start()
    _, (g, _, _) = vg(P0, qpos, qvel)
    jvp = jax.jit(lambda p, t: jax.jvp(lambda q: loss(q, qpos, qvel)[0], (p,), (t,)))
    L0, fwd = jvp(P0, P0)
    rev = float(np.dot(np.asarray(g), P0))
    np.testing.assert_allclose(float(fwd), rev, rtol=1e-9)
    Lp, Lm = jvp((1 + FD_REL) * P0, P0)[0], jvp((1 - FD_REL) * P0, P0)[0]
    fd = (float(Lp) - float(Lm)) / (2 * FD_REL)
    print(f"\nsmooth euler, d = p0: relative errors reverse {abs(rev - fd) / abs(fd):.2e}, "
          f"forward {abs(float(fwd) - fd) / abs(fd):.2e}")
    assert abs(rev - fd) <= 1e-4 * abs(fd) and abs(float(fwd) - fd) <= 1e-4 * abs(fd)
    assert abs(fd) > 1e-2 * abs(float(L0))


def _boundary_states():
    """Start states at the non-smooth points of the law: bottom corners exactly at depth 0
    (the model's reference pose, qpos = 0) at exactly zero velocity; the same moving only along
    the normal (zero tangential velocity); and corners 0.1 mm deep at zero velocity (a new
    contact anchors where it touches: zero tangential displacement, velocity and force)."""
    level, deep = np.zeros(3), np.array([0.0, -1e-4, 0.0])
    zero, down = np.zeros(3), np.array([0.0, -0.1, 0.0])
    return {"depth 0, at rest": (level, zero), "depth 0, normal velocity": (level, down),
            "in contact, at rest": (deep, zero)}


@pytest.mark.parametrize("mode, integrator", CASES)
def test_no_nan_gradient_at_contact_boundaries_zero_velocity_and_zero_norm_vectors(
        mode, integrator):
    """Gradients w.r.t. the parameters and the start state are finite where the law has its
    kinks and its zero-norm vectors: rollouts from the boundary states (depth exactly 0,
    zero velocity, zero tangential velocity and force), and the point law's Jacobian w.r.t.
    every input and parameter on a grid of depth (0, ±0.1 mm), velocity (zero, tangential,
    approaching, separating), anchor offset (zero, tangential) and friction (μs, μd = 0.5,
    0.4 and 0, 0)."""
    _, vg = _problem(mode, integrator)
    for name, (qpos, qvel) in _boundary_states().items():
        (_, (_, _, _, depth, diverged)), grads = vg(P0, qpos, qvel)
        assert not bool(diverged)
        # the first logged step's contact output is evaluated at the start state
        d0 = np.asarray(depth[0])
        assert np.all(d0 == 0.0) if name.startswith("depth 0") else np.all(d0 > 0), (name, d0)
        for leaf, what in zip(grads, ("parameters", "qpos", "qvel")):
            assert np.all(np.isfinite(np.asarray(leaf))), f"{mode}, {name}: d/d {what}"

    n = jnp.array([[0.0, 0.0, 1.0]])

    def law(K, D, ms, md, depth, v, offset):
        prm = contact.contact_params(mode=mode, **(SMOOTH if mode == "smooth" else {}))
        prm = prm.replace(stiffness=K, damping=D, mu_static=ms, mu_dynamic=md)
        p = jnp.stack([jnp.zeros(()), jnp.zeros(()), -depth[0]])[None]
        F, anchor, _, gn, gt = contact.contact_forces(prm, depth, n, p, v, p + offset,
                                                      jnp.array([True]))
        return jnp.concatenate([F.ravel(), anchor.ravel(), gn, gt])

    grid = [(d, v, o, mu) for d in (0.0, 1e-4, -1e-4)
            for v in ((0, 0, 0), (0.3, 0, 0), (0, 0, -0.2), (0, 0, 0.2))
            for o in ((0, 0, 0), (1e-5, 0, 0)) for mu in ((0.5, 0.4), (0.0, 0.0))]
    depth = jnp.array([[d] for d, _, _, _ in grid])
    v = jnp.array([[v] for _, v, _, _ in grid], float)
    offset = jnp.array([[o] for _, _, o, _ in grid], float)
    ms, md = (jnp.array([mu[k] for _, _, _, mu in grid]) for k in (0, 1))
    jac = jax.vmap(jax.jacrev(law, argnums=tuple(range(7))), in_axes=(None, None, 0, 0, 0, 0, 0))
    J = jax.jit(jac)(P0[0], P0[1], ms, md, depth, v, offset)
    finite = np.all([np.isfinite(np.asarray(leaf)).reshape(len(grid), -1).all(1) for leaf in J],
                    axis=0)
    assert finite.all(), [grid[i] for i in np.flatnonzero(~finite)]


def test_no_nan_gradient_in_the_geometry_at_zero():
    """The geometry the law reads is differentiable at its zero points too: the terrain
    query's depth and normal w.r.t. the query points and the terrain's numbers at points
    exactly on a world box's face, edge and corner (depth 0: a zero-norm outside vector) and
    on a slope, and the free-joint orientation update q ⊗ exp(ω h) w.r.t. q and ω at ω = 0
    exactly."""
    ter = terrain.combine(
        terrain.make(boxes=[((0.0, 0.0, 0.05), (1.0, 0.0, 0.0, 0.0), (0.1, 0.1, 0.05))]),
        terrain.slope(0.2, point=(2.0, 0.0, -1.0)))
    n = np.asarray(ter.normal[0])
    on_slope = np.array([2.0, 0.3, -1.0]) - 0.1 * np.cross(n, [0.0, 1.0, 0.0])
    pts = jnp.asarray([[0.0, 0.0, 0.1], [0.1, 0.0, 0.1], [0.1, 0.1, 0.1], [0.0, 0.1, 0.05],
                       on_slope])
    def surface(p, t):
        hit = terrain.query(t, None, None, p)
        return hit.depth, hit.normal

    value_and_jacobian = jax.jit(lambda p, t: (surface(p, t)[0],
                                               jax.jacrev(surface, argnums=(0, 1))(p, t)))
    depth, J = value_and_jacobian(pts, ter)
    np.testing.assert_allclose(np.asarray(depth), 0.0, atol=1e-15)
    assert np.all(np.asarray(depth[:4]) == 0.0)  # box face, edge, corner, side: exactly 0
    for leaf in jax.tree_util.tree_leaves(J):
        assert np.all(np.isfinite(np.asarray(leaf)))

    h = 5e-4
    update_jacobian = jax.jit(jax.jacrev(spatial.quat_integrate_local, argnums=(0, 1)))
    for q in (np.array([1.0, 0.0, 0.0, 0.0]), np.array([0.5, 0.5, -0.5, 0.5])):
        J = update_jacobian(jnp.asarray(q), jnp.zeros(3), h)
        for leaf in J:
            assert np.all(np.isfinite(np.asarray(leaf)))
        # at ω = 0 the update's ω-derivative is the exponential map's: column i is
        # q ⊗ (0, h/2 e_i) = h/2 (-q_v·e_i, w e_i + q_v × e_i)
        w, qv = q[0], q[1:]
        expect = 0.5 * h * np.vstack([-qv, w * np.eye(3) + np.cross(qv, np.eye(3)).T])
        np.testing.assert_allclose(np.asarray(J[1]), expect, atol=1e-15)
