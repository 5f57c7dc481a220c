"""Closed chains held exactly: MuJoCo's ``<equality><connect>``, ``<weld>`` and ``<tendon>``.

References: MuJoCo's own equality rows (``efc_pos``, ``efc_J``), the saddle-point system
built from MuJoCo's mass matrix, bias and passive forces with those rows, MuJoCo's dynamics
stepped with the equalities exact, MuJoCo's soft equality constraint in its stiff limit,
conservation of energy, and central differences."""

from pathlib import Path

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from jaxsim import dynamics, equality, kinematics, sim
from jaxsim.check import check_model
from jaxsim.integrate import initial_state, rollout
from jaxsim.load import ModelError, load_mjmodel_from_xml_string
from jaxsim.model import from_mjmodel
from jaxsim.types import Scene, State

ASSETS = Path(__file__).resolve().parents[1] / "assets" / "closed_chains"
# A planar crank-rocker four-bar closed by a connect (three rows, two independent), and a
# floating torso with a parallel-rod knee, welded hands, a tendon-coupled tail and a
# one-tendon elbow equality: the files' comments say more.
FOURBAR = (ASSETS / "fourbar.xml").read_text()
LEG = (ASSETS / "floating_leg.xml").read_text()


ROW_TOLERANCE = 1e-13  # relative, residuals and Jacobians against MuJoCo's efc rows
QACC_TOLERANCE = 1e-10  # relative; the reference's bias is a five-point difference (~1e-12)
ON_CONSTRAINT = 1e-13  # m (rotation rows: dimensionless), every saved state of a rollout


@pytest.fixture(scope="module")
def fourbar():
    loaded = load_mjmodel_from_xml_string(FOURBAR)
    return loaded, from_mjmodel(loaded.mjmodel)


@pytest.fixture(scope="module")
def leg():
    loaded = load_mjmodel_from_xml_string(LEG)
    return loaded, from_mjmodel(loaded.mjmodel)


def _energy(model, q, v):
    kin = kinematics.forward_kinematics(model, q)
    return dynamics.kinetic_energy(model, kin, v) + dynamics.potential_energy(model, kin)


def test_topology_lists_the_closures(leg):
    _, model = leg
    assert model.topo.equality_names == ("knee_linkage", "hands", "tail_coupling", "elbow_held")
    assert model.topo.equality_nrows == (3, 6, 1, 1)
    assert model.topo.coupling_names == ("tail_tip_follows",)


@pytest.mark.parametrize("name", ["fourbar", "leg"])
def test_the_check_compares_the_closures_with_mujoco(name, request):
    """``jaxsim check`` (random states, off the constraints too): the rows are MuJoCo's
    ``efc_pos``/``efc_J``; the accelerations solve the saddle-point system of MuJoCo's
    dynamics with those rows; a 0.1 s Euler rollout follows MuJoCo's dynamics stepped with
    the equalities exact."""
    loaded, _ = request.getfixturevalue(name)
    report = check_model(loaded, n_states=4, seed=2, use_mjx=False, use_pinocchio=False,
                         trajectory_seconds=0.1)
    err = report.by_baseline["mujoco"]
    assert err["equality_residual"] <= ROW_TOLERANCE and err["equality_jacobian"] <= ROW_TOLERANCE
    assert err["coupled_qacc"] <= QACC_TOLERANCE, err
    assert report.passed, report.errors


def test_fourbar_rows_are_dependent_and_held(fourbar):
    """The planar four-bar's connect gives a zero out-of-plane row (rank 2 of 3); the solve
    still holds ``G q̈ = b`` to rounding on the constraint, and ``b = −Ġ q̇`` keeps
    ``r̈ = 0``: the residual of a state moved along the constrained motion grows only as
    t³."""
    _, model = fourbar
    st = initial_state(model, Scene(), jnp.array([0.3, -0.2, 0.1]), jnp.array([2.0, 0.0, 0.0]))

    @jax.jit
    def rows_and_qacc(q, v):
        rows = equality.rows(model, q, v)
        kin = kinematics.forward_kinematics(model, q)
        qacc = dynamics.forward_dynamics(model, kin, v, dynamics.passive_forces(model, q, v),
                                         coupling=rows)
        return rows.jacobian, rows.bias, qacc

    G, b, qacc = rows_and_qacc(st.qpos, st.qvel)
    assert np.linalg.matrix_rank(np.asarray(G)) == 2 and np.all(np.asarray(G[1]) == 0)
    assert np.max(np.abs(G @ qacc - b)) <= 1e-12 * np.max(np.abs(b))
    assert np.max(np.abs(G @ st.qvel)) <= 1e-14
    # second-order Taylor step along the constrained motion: r = O(t³)
    res = [float(jnp.max(jnp.abs(equality.residual(
        model, st.qpos + t * st.qvel + 0.5 * t * t * qacc)))) for t in (1e-2, 5e-3)]
    assert 6 < res[0] / res[1] < 10, res


@jax.jit
def _closure_rows(model, qs, vs):
    """Position residuals and velocity rows ``G q̇`` of states (n, nq) / (n, nv), one
    compiled program (op by op, every batch shape would compile each operation anew)."""
    res = jax.vmap(lambda q: equality.residual(model, q))(qs)
    vel = jax.vmap(lambda q, v: equality.jacobian(model, q) @ v)(qs, vs)
    return res, vel


def _assert_on_the_closures(model, qs, vs):
    """Every row of every state (..., nq) / (..., nv) within ``ON_CONSTRAINT``."""
    res, vel = _closure_rows(model, qs.reshape(-1, qs.shape[-1]), vs.reshape(-1, vs.shape[-1]))
    assert np.max(np.abs(res)) <= ON_CONSTRAINT and np.max(np.abs(vel)) <= ON_CONSTRAINT


def test_rollouts_stay_on_the_closures(leg):
    """Starts perturbed off the constraints (``sim.perturbed_states``, σ = 0.05) are
    projected onto them; every saved state of euler and implicit rollouts (0.4 s at 2 ms,
    two starts batched) satisfies every row to ``ON_CONSTRAINT`` in position and velocity
    (RK4: the four-bar's energy test)."""
    loaded, model = leg
    st0 = initial_state(model, Scene(), loaded.mjmodel.qpos0)
    starts = sim.perturbed_states(model, st0, 2, 0.05, seed=3)
    _assert_on_the_closures(model, starts.qpos, starts.qvel)

    @jax.jit
    def run(st):
        out = []
        for integrator in ("euler", "implicit"):
            _, _, health, logs = jax.vmap(lambda s: rollout(
                model, Scene(), s, 200, dt=2e-3, integrator=integrator, save_every=20))(st)
            out.append((health.diverged, logs.qpos, logs.qvel))
        return out

    for diverged, qs, vs in run(starts):
        assert not np.any(diverged)
        _assert_on_the_closures(model, qs, vs)


def test_rk4_conserves_energy_on_a_passive_fourbar():
    """Without damping the four-bar is conservative: RK4's energy drift is small and falls
    ~16x per halving of the step (one program, the step traced), the projection onto the
    closure after every step included; every state stays on the closure."""
    loaded = load_mjmodel_from_xml_string(FOURBAR.replace(' damping="0.02"', ""))
    model = from_mjmodel(loaded.mjmodel)
    st = initial_state(model, Scene(), jnp.zeros(3), jnp.array([6.0, 0.0, 0.0]))

    @jax.jit
    def run(dt):  # 100 steps: 0.4 s at 4 ms, 0.2 s at 2 ms
        _, _, _, logs = rollout(model, Scene(), st, 100, dt=dt, integrator="rk4")
        return logs.qpos, logs.qvel, jax.vmap(lambda q, v: _energy(model, q, v))(
            logs.qpos, logs.qvel)

    e0 = _energy(model, st.qpos, st.qvel)
    _, _, coarse = run(jnp.asarray(4e-3))
    qs, vs, fine = run(jnp.asarray(2e-3))
    drifts = [float(jnp.max(jnp.abs(coarse[:50] - e0))), float(jnp.max(jnp.abs(fine - e0)))]
    assert drifts[1] < 1e-6 and 10 < drifts[0] / drifts[1] < 24, drifts
    _assert_on_the_closures(model, qs, vs)


def test_gradients_through_closures_match_finite_differences(fourbar):
    """Reverse-mode gradients of a four-bar Euler rollout (30 steps, each projected onto
    the closure) with respect to the connect's anchor on the world and the start velocity,
    against central differences."""
    _, model = fourbar
    q0 = initial_state(model, Scene(), jnp.array([0.2, 0.0, 0.0])).qpos

    def loss(data, v0):
        m = model.replace(equality_data=data)
        st, _, _, _ = rollout(m, Scene(), State(q0, v0, jnp.zeros(())), 30, dt=2e-3)
        return jnp.sum(jnp.sin(st.qpos)) + jnp.sum(st.qvel ** 2)

    value_and_grad = jax.jit(jax.value_and_grad(loss, argnums=(0, 1)))  # one program
    f = lambda d, v: value_and_grad(d, v)[0]
    data, v0 = jnp.asarray(model.equality_data), jnp.array([1.5, -0.5, 0.3])
    _, (g_data, g_v) = value_and_grad(data, v0)
    eps = 1e-6
    for idx in [(0, 3), (0, 5)]:
        e = jnp.zeros_like(data).at[idx].set(eps)
        fd = (f(data + e, v0) - f(data - e, v0)) / (2 * eps)
        assert abs(g_data[idx] - fd) <= 1e-6 * max(1.0, abs(fd)), (idx, g_data[idx], fd)
    for k in range(3):
        e = jnp.zeros_like(v0).at[k].set(eps)
        fd = (f(data, v0 + e) - f(data, v0 - e)) / (2 * eps)
        assert abs(g_v[k] - fd) <= 1e-6 * max(1.0, abs(fd)), (k, g_v[k], fd)


def test_mujocos_soft_equalities_tend_to_the_exact_closures(leg):
    """MuJoCo's connect, weld and tendon equalities are soft; at rest on the constraints
    (where ``b = 0`` and MuJoCo's reference acceleration is zero) its accelerations approach
    ours linearly in 1 − impedance (10x closer per decade; 1.6e-3 apart at MuJoCo's
    stiffest, 0.9999)."""
    loaded, model = leg
    # on the constraints, off the hip spring's rest (a free fall at qpos0 needs no
    # constraint force)
    st = jax.tree_util.tree_map(lambda x: x[0], sim.perturbed_states(
        model, initial_state(model, Scene(), loaded.mjmodel.qpos0), 1, 0.1, seed=5))
    q, v = st.qpos, jnp.zeros(model.topo.nv)
    ours = np.asarray(jax.jit(lambda q: dynamics.forward_dynamics(
        model, kinematics.forward_kinematics(model, q), v, dynamics.passive_forces(model, q, v),
        coupling=equality.rows(model, q, v)))(q))
    q = np.asarray(q)
    errors = []
    for impedance in (0.999, 0.9999):  # MuJoCo caps the impedance at 0.9999 (mjMAXIMP)
        m = load_mjmodel_from_xml_string(LEG).mjmodel
        m.eq_solimp[:, :2] = impedance
        m.opt.tolerance, m.opt.iterations = 1e-14, 1000
        d = mujoco.MjData(m)
        d.qpos[:] = q
        mujoco.mj_forward(m, d)
        errors.append(np.linalg.norm(d.qacc - ours) / np.linalg.norm(ours))
    assert errors[1] < 3e-3
    assert 8 < errors[0] / errors[1] < 12, errors


def test_unmodelled_equalities_are_refused_by_name():
    """A flex equality is named (its element as the file writes it)."""
    xml = FOURBAR.replace("  </worldbody>", '    <flexcomp name="cloth" type="grid" count="3 3 1" '
                          'spacing=".1 .1 .1" dim="2" pos="2 0 1" mass=".1"/>\n  </worldbody>')
    xml = xml.replace("</equality>", '<flex name="fe" flex="cloth"/></equality>')
    with pytest.raises(ModelError, match="unsupported element: <equality><flex> 'fe'"):
        load_mjmodel_from_xml_string(xml)


def test_an_inactive_closure_is_off():
    """``active="false"``: MuJoCo starts with the equality off; jaxsim does not simulate it."""
    loaded = load_mjmodel_from_xml_string(FOURBAR.replace('name="pin"', 'name="pin" active="false"'))
    assert from_mjmodel(loaded.mjmodel).topo.nequality == 0
