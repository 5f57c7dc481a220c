"""The whole-body controller commanding servos (jaxsim.control.wbc with position and
velocity actuators): the ctrl it returns, applied in MuJoCo C's ``mj_forward`` at the same
state, gives ``qfrc_actuator`` equal to the commanded joint torques, and exactly the
saturation bound where the torque was out of reach; the QP plans with those bounds; an
actuator with activation dynamics is refused; and the built-in humanoid converted to
position servos walks (tests/models/make_servo_humanoids.py wrote the models).
"""

from pathlib import Path

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from jaxsim.control import plan as plan_lib
from jaxsim.control import wbc
from jaxsim.control.plan import default_gait, make_plan, standing_plan
from jaxsim.control.robot_scene import make_setup
from jaxsim.control.run import run_walk
from jaxsim.errors import InputError
from jaxsim.load import load_mjmodel, load_mjmodel_from_xml_string

MODELS = Path(__file__).parent / "models"
F64 = jnp.float64
NARROW = ("l_knee", "r_hip_pitch", "l_shoulder_pitch")
"""Actuators whose ctrl range is narrowed around the test state, so that their torque
bound binds."""
_command = jax.jit(plan_lib.command)
_solve = jax.jit(wbc.solve, static_argnames=("iterations",))
"""The controller's tick as one program (both servo models' ticks share it)."""


@jax.jit
def _free_plan(model, rm, cmd, qpos, qvel):
    """The torques the tick's QP plans without the actuators' torque rows (90 iterations
    from a cold start), as a motor-driven robot's controller would."""
    qp = wbc.build_qp(model, rm, wbc.default_gains(F64), cmd, qpos, qvel)
    x, _, res = wbc.solve_qp(qp, wbc.cold_start_state(model, rm, F64), 90)
    return wbc.finish(model, rm.replace(servo=False), qp, x, res)


def _tick(path: str, narrow_half_width: float, qvel_sd: float, iterations: int):
    """One float64 control tick of a standing command at a perturbed state of the model at
    ``path``, with the ctrl ranges of :data:`NARROW` cut to ± ``narrow_half_width`` around
    (position servos: the joint position; velocity servos: the joint velocity). Returns
    ``(mjmodel, setup, qpos, qvel, command, WBCOutput)``."""
    loaded = load_mjmodel(str(path))
    mjm = loaded.mjmodel
    rng = np.random.default_rng(0)
    qpos = np.array(mjm.key_qpos[0] if mjm.nkey else mjm.qpos0)
    qpos[2] -= 0.002
    qpos[7:] += rng.normal(0.0, 0.05, mjm.nq - 7)
    qvel = rng.normal(0.0, qvel_sd, mjm.nv)
    position = mjm.actuator_biasprm[0, 1] != 0.0
    for name in NARROW:
        a = mjm.actuator(name).id
        j = mjm.actuator_trnid[a, 0]
        centre = qpos[mjm.jnt_qposadr[j]] if position else qvel[mjm.jnt_dofadr[j]]
        mjm.actuator_ctrlrange[a] = [centre - narrow_half_width, centre + narrow_half_width]
    setup = make_setup(loaded, dtype=F64)
    rm = setup.rmap
    plan = standing_plan(setup, make_plan(setup, default_gait(4)))
    cmd = jax.tree_util.tree_map(lambda x: jnp.asarray(x, F64), _command(rm, plan, 0.0))
    out, _ = _solve(setup.model, rm, wbc.default_gains(F64), cmd, jnp.asarray(qpos),
                    jnp.asarray(qvel), wbc.cold_start_state(setup.model, rm, F64),
                    iterations=iterations)
    return mjm, setup, qpos, qvel, cmd, out


def _act_torques(rm, out):
    """The controller's planned joint torques (nu,) in actuator order."""
    jd = list(rm.joint_dofs)
    return np.asarray(out.tau)[[jd.index(d) for d in rm.act_dofs]]


@pytest.fixture(scope="module", params=["position", "velocity"])
def servo_tick(request):
    path = MODELS / f"humanoid_{request.param}_servos.xml"
    half = 0.03 if request.param == "position" else 0.1
    return request.param, _tick(path, half, qvel_sd=1.0, iterations=30)


def test_servo_ctrl_gives_commanded_torque_in_mujoco(servo_tick):
    """MuJoCo C's qfrc_actuator under the returned ctrl is the commanded torque (1e-9 N m)
    where it is within reach, and the saturation bound (ctrlrange through the servo law at
    this state, or forcerange) where it is not: the narrowed actuators."""
    kind, (mjm, setup, qpos, qvel, _, out) = servo_tick
    rm = setup.rmap
    assert rm.servo
    tau = _act_torques(rm, out)
    q, v = qpos[np.asarray(rm.act_qadr)], qvel[np.asarray(rm.act_dofs)]
    bounds = np.asarray(wbc.actuator_torque_bounds(rm, jnp.asarray(q), jnp.asarray(v)))
    d = mujoco.MjData(mjm)
    d.qpos[:], d.qvel[:], d.ctrl[:] = qpos, qvel, np.asarray(out.ctrl)
    mujoco.mj_forward(mjm, d)
    got = d.qfrc_actuator[np.asarray(rm.act_dofs)]
    inside = (tau > bounds[:, 0]) & (tau < bounds[:, 1])
    assert inside.sum() >= 15, kind
    np.testing.assert_allclose(got[inside], tau[inside], rtol=0, atol=1e-9)
    # out of reach: MuJoCo gives exactly the bound, which is MuJoCo's own limit at this
    # state (the servo at the end of its ctrl range, or its force range)
    out_of_reach = ~inside
    assert out_of_reach.any()
    at_bound = np.where(tau > bounds[:, 1], bounds[:, 1], bounds[:, 0])
    np.testing.assert_allclose(got[out_of_reach], at_bound[out_of_reach], rtol=0, atol=1e-9)
    for a in np.flatnonzero(out_of_reach):
        ends = []
        for c in mjm.actuator_ctrlrange[a]:
            d.ctrl[a] = c
            mujoco.mj_forward(mjm, d)
            ends.append(d.qfrc_actuator[rm.act_dofs[a]])
        assert min(abs(got[a] - e) for e in ends) < 1e-9, (kind, mjm.actuator(a).name)


def test_qp_plans_within_servo_saturation(servo_tick):
    """The narrowed actuators' torque bounds are rows of the QP: the planned torques stay
    within them to under 0.1 N m (the penalty's accuracy; the same QP without
    the rows plans tens of N m beyond them) while the base rows of eq. (1) still hold."""
    kind, (mjm, setup, qpos, qvel, cmd, out) = servo_tick
    rm, model = setup.rmap, setup.model
    q, v = qpos[np.asarray(rm.act_qadr)], qvel[np.asarray(rm.act_dofs)]
    bounds = np.asarray(wbc.actuator_torque_bounds(rm, jnp.asarray(q), jnp.asarray(v)))
    ids = [mjm.actuator(n).id for n in NARROW]
    excess = lambda tau: np.maximum(bounds[ids, 0] - tau[ids], tau[ids] - bounds[ids, 1])
    free = _free_plan(model, rm, cmd, jnp.asarray(qpos), jnp.asarray(qvel))
    assert float(out.base_residual) < 1e-6
    assert np.all(excess(_act_torques(rm, out)) < 0.1), (kind, excess(_act_torques(rm, out)))
    assert np.max(excess(_act_torques(rm, free))) > 10.0, (kind, excess(_act_torques(rm, free)))


def _with_dynamics(dyn: str) -> str:
    """The built-in humanoid's MJCF with actuator ``l_knee`` given activation dynamics."""
    spec = mujoco.MjSpec.from_file(str(MODELS.parents[1] / "assets" / "humanoid.xml"))
    act = spec.actuator("l_knee")
    if dyn == "filter":
        act.dyntype = mujoco.mjtDyn.mjDYN_FILTER
        act.dynprm[0] = 0.02
    else:
        act.set_to_intvelocity(kp=100.0)
        act.actrange = [-1.0, 1.0]
        act.actlimited = mujoco.mjtLimited.mjLIMITED_TRUE
    return spec.to_xml()


@pytest.mark.parametrize("dyn", ["filter", "intvelocity"])
def test_actuator_with_activation_dynamics_is_refused(dyn):
    loaded = load_mjmodel_from_xml_string(_with_dynamics(dyn))
    with pytest.raises(InputError, match="actuator 'l_knee' has activation dynamics"):
        make_setup(loaded)


def test_position_servo_humanoid_walks():
    """Two steps of the built-in humanoid converted to position servos (kp 300 / 100 /
    20 N m/rad, ctrl range = joint range, the motors' torque limits as force range), the
    controller's torques commanded through the servos: no fall, ZMP inside the support."""
    loaded = load_mjmodel(str(MODELS / "humanoid_position_servos.xml"))
    arrays, s = run_walk(loaded, "flat", 2, progress=False)
    assert not s["fell"] and not bool(arrays["diverged"]), s
    assert s["steps_completed"] == 2
    assert s["zmp_in_support_fraction"] >= 0.95, s
    assert s["com_tracking_rms"] < 0.02, s



def test_actuator_torques_are_what_mujoco_applies(servo_tick):
    """The servo law forward (what the gain tuning's effort term reads, a servo's ctrl
    being a set-point): MuJoCo C's ``qfrc_actuator`` under the same ctrl and state, within
    the force limits; and the inverse of the controller's ctrl where within reach."""
    kind, (mjm, setup, qpos, qvel, _, out) = servo_tick
    rm = setup.rmap
    q, v = qpos[np.asarray(rm.act_qadr)], qvel[np.asarray(rm.act_dofs)]
    d = mujoco.MjData(mjm)
    d.qpos[:], d.qvel[:], d.ctrl[:] = qpos, qvel, np.asarray(out.ctrl)
    mujoco.mj_forward(mjm, d)
    want = np.clip(d.qfrc_actuator[np.asarray(rm.act_dofs)], *np.asarray(rm.tau_limit).T)
    got = np.asarray(wbc.actuator_torques(rm, out.ctrl, jnp.asarray(q), jnp.asarray(v)))
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-9, err_msg=kind)
