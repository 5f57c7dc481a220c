"""The paper's numerical (eqs. 2-26) and analytical (eqs. 27-45) derivations of eq. (1)
against CRBA/RNEA (jaxsim.dynamics) and kinematics.point_jacobian, float64."""

import pathlib

import jax
import jax.numpy as jnp
import mujoco
import mujoco.mjx  # locates the MJX test model (prints harmless "Failed to import warp")
import numpy as np
import pytest

from jaxsim import check, derive, dynamics, kinematics, spatial
from jaxsim.model import from_mjmodel

MJX_HUMANOID = pathlib.Path(mujoco.mjx.__file__).parent / "test_data" / "humanoid" / "humanoid.xml"
BUILTIN = pathlib.Path(__file__).resolve().parents[1] / "assets" / "humanoid.xml"
NSTATES = 20
NPOINTS = 4  # random points per leaf body
TOL = 1e-10

# Ball, slide and two-joint bodies, armature, and a second free body that is not part of
# the robot (eq. 28 counts the robot only; ball joints add structure constants to c).
MIXED_XML = """<mujoco><worldbody>
<body name="base" pos="0 0 1"><freejoint/>
  <geom type="box" size=".2 .1 .05" pos=".03 .02 -.04" mass="5"/>
  <body name="a" pos=".2 0 0"><joint type="ball" pos=".01 0 0" armature=".02"/>
    <geom type="capsule" fromto="0 0 0 .3 .1 0" size=".03" mass="1"/>
    <body name="b" pos=".3 .1 0"><joint type="slide" axis="0 .6 .8"/>
      <joint type="hinge" axis="1 0 0" pos="0 .02 0"/>
      <geom type="sphere" size=".05" pos=".02 0 .01" mass=".5"/></body></body>
  <body name="c" pos="-.2 0 0"><joint type="hinge" axis="0 1 0" armature=".1"/>
    <geom type="capsule" fromto="0 0 0 0 0 -.3" size=".03" mass="1"/></body>
</body>
<body name="box" pos="2 0 1"><freejoint/><geom type="box" size=".1 .2 .3" pos=".05 0 0" mass="2"/></body>
</worldbody></mujoco>"""


@pytest.fixture(scope="module", autouse=True)
def x64():
    prev = jax.config.jax_enable_x64
    jax.config.update("jax_enable_x64", True)
    yield
    jax.config.update("jax_enable_x64", prev)


def _rel(a, b):
    """Per-state relative Frobenius error over all but the leading (state) axis."""
    a, b = np.asarray(a), np.asarray(b)
    ax = tuple(range(1, a.ndim))
    return np.sqrt(((a - b) ** 2).sum(ax)) / np.maximum(np.sqrt((b ** 2).sum(ax)), 1e-9)


def _random_states(mjm, n, seed):
    return check.random_states(mjm, n, seed)


class Case:
    """One model, its random states and every quantity evaluated at them."""

    def __init__(self, path, seed):
        if isinstance(path, pathlib.Path):
            mjm = mujoco.MjModel.from_xml_path(str(path))
        else:
            mjm = mujoco.MjModel.from_xml_string(path)
        self.mjm = mjm
        self.model = model = from_mjmodel(mjm, str(path)[:40])
        topo = model.topo
        qs, vs = _random_states(mjm, NSTATES, seed)
        has_child = {topo.body_parent[b] for b in range(1, topo.nbody)}
        leaves = [b for b in range(2, topo.nbody) if b not in has_child]
        self.bodies = np.repeat(np.array([1] + leaves), NPOINTS)
        rng = np.random.default_rng(seed + 1)
        pts = rng.uniform(-0.1, 0.1, size=(NSTATES, self.bodies.size, 3))
        self.qs, self.vs, self.pts = jnp.asarray(qs), jnp.asarray(vs), jnp.asarray(pts)
        bodies = jnp.asarray(self.bodies)

        robot = jnp.asarray(model.body_mass * topo.body_dof_mask[:, 0])

        def robot_com(kin):
            return robot @ kin.body_com / jnp.sum(robot)

        def everything(q, v, pts):
            kin = kinematics.forward_kinematics(model, q)  # shared by all but the autodiff
            M = dynamics.mass_matrix(model, kin)
            pw = kinematics.point_position(kin, bodies, pts)
            num = derive.numerical_dynamics(model, q, v, kin=kin)
            num.pop("limbs")
            return {
                # references: CRBA, RNEA, point Jacobians
                "M": M,
                "c": dynamics.coriolis_forces(model, kin, v),
                "g": dynamics.gravity_forces(model, kin),
                "J": kinematics.point_jacobian(model, kin, bodies, pw),
                # (a) numerical
                "num": num,
                "num_J": jax.vmap(
                    lambda b, p: derive.numerical_jacobian(model, q, b, p, kin=kin))(bodies, pts),
                # (b) analytical
                "eq31_M": derive.eq31_mass_matrix(model, kin),
                "ana_M": derive.analytical_mass_matrix(model, kin),
                "ana_blocks": derive.analytical_blocks(model, kin),
                "ana_g": derive.analytical_gravity(model, kin),
                "printed_gB": derive.gravity_base_as_printed(model, kin),
                "tip_J": jax.vmap(lambda b, p: derive.limb_tip_jacobian(model, kin, b, p))(
                    bodies, pts),
                "ana_c": derive.analytical_coriolis(model, q, v),
                "ana_c_lagrange": derive.analytical_coriolis(model, q, v, method="lagrange"),
                # for the checks of the corrections
                "RB": kin.body_rot[1],
                "pB": kin.body_pos[1],
                "comB": kin.body_com[1],
                "com": robot_com(kin),  # the robot's (base subtree's) CoM
                "Mv_struct": jnp.einsum("abc,a,c->b",
                                        jnp.asarray(derive.structure_constants(model)), v,
                                        (M - jnp.diag(model.dof_armature)) @ v),
            }

        # one jit per model: compiling dominates (the evaluation takes milliseconds)
        args = (self.qs, self.vs, self.pts)
        self.out = jax.tree_util.tree_map(np.asarray,
                                          _compile(jax.vmap(everything), *args)(*args))


def _compile(f, *args):
    """jit-compile ``f`` with XLA's cheap CPU pipeline (the tests are compile-bound: the
    run itself is milliseconds); falls back to the default options."""
    lowered = jax.jit(f).lower(*args)
    try:
        return lowered.compile({"xla_backend_optimization_level": 0,
                                "xla_llvm_disable_expensive_passes": True})
    except (RuntimeError, ValueError, TypeError):  # an XLA without these options
        return lowered.compile()


@pytest.fixture(scope="module", params=["mjx_humanoid", "builtin", "mixed"])
def case(request, x64):
    return _case(request.param)


_CACHE = {}


def _case(name):
    if name not in _CACHE:
        path = {"mjx_humanoid": MJX_HUMANOID, "builtin": BUILTIN, "mixed": MIXED_XML}[name]
        _CACHE[name] = Case(path, seed={"mjx_humanoid": 7, "builtin": 11, "mixed": 13}[name])
    return _CACHE[name]


@pytest.fixture(scope="module")
def mjx_case(x64):
    return _case("mjx_humanoid")


@pytest.fixture(scope="module")
def builtin_case(x64):
    return _case("builtin")


# ---- (a) numerical method ------------------------------------------------------------------

def test_numerical_dynamics_matches_crba_rnea(case):
    o = case.out
    assert _rel(o["num"]["M"], o["M"]).max() <= TOL
    assert _rel(o["num"]["c"], o["c"]).max() <= TOL
    assert _rel(o["num"]["g"], o["g"]).max() <= TOL
    # the eq. (1) blocks are the right slices
    assert _rel(o["num"]["B_M_B"], o["M"][:, :6, :6]).max() <= TOL
    assert _rel(o["num"]["B_M_L"], o["M"][:, :6, 6:]).max() <= TOL
    assert _rel(o["num"]["L_M_L"], o["M"][:, 6:, 6:]).max() <= TOL
    assert _rel(o["num"]["g_B"], o["g"][:, :6]).max() <= TOL
    assert _rel(o["num"]["c_L"], o["c"][:, 6:]).max() <= TOL


def test_numerical_jacobian_matches_point_jacobian(case):
    assert _rel(case.out["num_J"], case.out["J"]).max() <= TOL


# ---- (b) analytical method -----------------------------------------------------------------

def test_analytical_mass_matrix(case):
    o = case.out
    assert _rel(o["eq31_M"], o["M"]).max() <= TOL  # dense eq. (31), one contraction
    assert _rel(o["ana_M"], o["M"]).max() <= TOL  # blocks from eqs. (28, 30, 33, 36, 37, 31)
    assert _rel(o["ana_blocks"]["B_M_B"], o["M"][:, :6, :6]).max() <= TOL
    assert _rel(o["ana_blocks"]["B_M_L"], o["M"][:, :6, 6:]).max() <= TOL
    assert _rel(o["ana_blocks"]["L_M_L"], o["M"][:, 6:, 6:]).max() <= TOL


def test_eq28_total_mass(case):
    mtot = float(derive.total_mass(case.model))
    assert mtot == pytest.approx(case.mjm.body_subtreemass[1], rel=1e-14)  # robot only
    E = np.broadcast_to(mtot * np.eye(3), (NSTATES, 3, 3))
    assert _rel(case.out["M"][:, :3, :3], E).max() <= TOL
    assert _rel(case.out["ana_blocks"]["m_v"], E).max() <= TOL


def test_eq33_corrected_sign_and_frame(case):
    o = case.out
    mtot = float(derive.total_mass(case.model))
    rc = o["com"] - o["pB"]
    corrected = -mtot * np.asarray(spatial.skew(rc)) @ o["RB"]
    assert _rel(o["M"][:, :3, 3:6], corrected).max() <= TOL
    printed = mtot * np.asarray(spatial.skew(rc))  # eq. (33) as printed: + m [p_B,CoM]x
    assert _rel(printed, o["M"][:, :3, 3:6]).min() > 0.1


def test_analytical_gravity(case):
    assert _rel(case.out["ana_g"], case.out["g"]).max() <= TOL


def test_corrected_g_B(case):
    """g_B of eq. (38): as printed it misses the base link's own CoM and the frame."""
    o = case.out
    g_B = o["g"][:, :6]
    printed = o["printed_gB"]
    assert _rel(printed[:, :3], g_B[:, :3]).max() <= TOL  # the force part is right
    assert _rel(printed, g_B).min() > 1e-2  # the moment is not
    mB = case.mjm.body_mass[1]
    gvec = case.mjm.opt.gravity
    base_term = mB * np.cross(o["comB"] - o["pB"], -gvec)
    fixed = np.einsum("sji,sj->si", o["RB"], printed[:, 3:] + base_term)
    assert _rel(fixed, g_B[:, 3:]).max() <= TOL
    assert np.abs(case.model.body_com[1]).max() > 1e-3  # the base CoM is off its origin


def test_analytical_coriolis(case):
    assert _rel(case.out["ana_c"], case.out["c"]).max() <= TOL  # Christoffel symbols
    assert _rel(case.out["ana_c_lagrange"], case.out["c"]).max() <= TOL  # Γ-free form


def test_structure_constant_term_is_needed(case):
    """Without the quasi-velocity term, Christoffel symbols of ∂M/∂q would miss ω × (Mv)_ω."""
    o = case.out
    assert np.min(np.linalg.norm(o["Mv_struct"], axis=1) / np.linalg.norm(o["c"], axis=1)) > 1e-3


def test_limb_tip_jacobian(case):
    o = case.out
    assert _rel(o["tip_J"], o["J"]).max() <= TOL
    # eq. (41, 43): base columns [E3; 0] and rotated [e_i x p; e_i]; eq. (42, 44): zero for
    # joints off the tip's path
    mask = case.model.topo.body_dof_mask[case.bodies]  # (P, nv)
    assert np.all(o["tip_J"] * (1 - mask)[None, :, None, :] == 0)
    on_robot = mask[:, 0] == 1  # (a free box in the scene is no limb of the robot)
    tip = o["tip_J"][:, on_robot]
    np.testing.assert_array_equal(tip[:, :, :3, :3], np.broadcast_to(np.eye(3),
                                                                     tip[:, :, :3, :3].shape))
    np.testing.assert_array_equal(tip[:, :, 3:, :3], 0.0)
    np.testing.assert_allclose(tip[:, :, 3:, 3:6], np.broadcast_to(
        o["RB"][:, None], tip[:, :, 3:, 3:6].shape), atol=1e-14)


# ---- m_ij = 0 and when it fails ------------------------------------------------------------

def test_builtin_limbs_uncoupled(builtin_case):
    """Every limb of the built-in humanoid hangs directly off the base: m_ij = 0, i != j."""
    model = builtin_case.model
    assert len(model.topo.limb_dofs()) == 5
    assert [d for _, d in derive.limb_chains(model)] == [d for _, d in model.topo.limb_dofs()]
    for M in builtin_case.out["M"]:
        rep = derive.limb_coupling(model, M)
        assert not rep["coupled"].any() and not rep["shares_links"].any()
        assert rep["pairs"] == ()
        assert rep["norm"][~np.eye(len(rep["names"]), dtype=bool)].max() <= TOL * np.linalg.norm(M)


def test_mjx_humanoid_legs_coupled(mjx_case):
    """The MJX humanoid's legs hang below its abdomen chain (shared links): as the paper's
    four limbs (chains base -> foot / hand) the legs are coupled, the arms are not."""
    model = mjx_case.model
    chains = derive.limb_chains(model)
    names = [n for n, _ in chains]
    assert names == ["foot_right", "foot_left", "hand_right", "hand_left"]
    iR, iL, ia = names.index("foot_right"), names.index("foot_left"), names.index("hand_right")
    for M in mjx_case.out["M"]:
        rep = derive.limb_coupling(model, M, chains)
        assert rep["pairs"] == (("foot_right", "foot_left"),)
        np.testing.assert_array_equal(rep["coupled"], rep["shares_links"])
        assert rep["norm"][iR, iL] > 1e-3 * np.linalg.norm(M)
        assert rep["norm"][iR, ia] <= TOL * np.linalg.norm(M)
        # as subtrees off the base (both legs in one 'waist_lower' limb) nothing couples
        assert derive.limb_coupling(model, M)["pairs"] == ()


def test_jit_grad_through_derivations(builtin_case):
    """The derivations are differentiable (here d g_L / d mass through eq. 39)."""
    model = builtin_case.model
    q = builtin_case.qs[0]

    def f(mass):
        kin = kinematics.forward_kinematics(model.replace(body_mass=mass), q)
        return jnp.sum(derive.analytical_gravity(model.replace(body_mass=mass), kin) ** 2)

    mass = jnp.asarray(model.body_mass)
    gr = _compile(jax.grad(f), mass)(mass)
    assert gr.shape == (model.topo.nbody,) and np.all(np.isfinite(gr))


def test_analytical_blocks_need_floating_base():
    """The analytical base blocks name the requirement when there is no floating base."""
    mjm = mujoco.MjModel.from_xml_string(
        "<mujoco><worldbody><body><joint type='hinge'/><geom size='0.1'/></body>"
        "</worldbody></mujoco>")
    model = from_mjmodel(mjm)
    with pytest.raises(ValueError, match="floating base"):
        derive.analytical_blocks(model, None)
