"""Named parameters (jaxsim.params): the perturbations ``params.apply`` sets — mass
factors, the contact stiffness factor, the floor's slope, block heights, the shove — on a
model of a two-link capsule robot and a free ball on a floor with a world block, checked
against the terrain's own height query and hand arithmetic, traced under ``vmap`` and
``grad``."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxsim import params, sim
from jaxsim import terrain as terrain_lib
from jaxsim.load import load_mjmodel_from_xml_string
from jaxsim.model import from_mjmodel

XML = """
<mujoco>
  <worldbody>
    <geom name="floor" type="plane" size="5 5 0.1"/>
    <geom name="block" type="box" pos="1 0 0.01" size="0.2 0.2 0.06"/>
    <body name="robot" pos="0 0 0.5">
      <freejoint/>
      <geom type="capsule" size="0.05 0.2" mass="3"/>
      <body name="arm" pos="0 0 0.3">
        <joint name="elbow" type="hinge" axis="0 1 0"/>
        <geom type="sphere" size="0.05" mass="0.5"/>
      </body>
    </body>
    <body name="ball" pos="0.5 0 0.1">
      <freejoint/>
      <geom type="sphere" size="0.1" mass="2"/>
    </body>
  </worldbody>
</mujoco>
"""


@pytest.fixture(scope="module")
def two_bodies():
    loaded = load_mjmodel_from_xml_string(XML)
    model = from_mjmodel(loaded.mjmodel, loaded.source)
    scene = sim.build_scene(loaded, model)
    return model, scene.replace(shoves=params.one_shove(1, 0.1, model.body_mass.dtype))


def test_mass_factors_scale_mass_and_inertia_of_the_bodies_they_name(two_bodies):
    model, scene = two_bodies
    topo = model.topo
    robot, arm, ball = (topo.body_id(n) for n in ("robot", "arm", "ball"))
    m0, I0 = np.asarray(model.body_mass), np.asarray(model.body_inertia)
    m, _ = params.apply(model, scene, {"mass_scale": 1.5, "mass_scale:arm": 2.0},
                        robot_bodies=(robot, arm))
    want = m0 * np.where(np.isin(np.arange(topo.nbody), [robot, arm]), 1.5, 1.0)
    want[arm] *= 2.0
    np.testing.assert_allclose(np.asarray(m.body_mass), want, rtol=1e-12)
    np.testing.assert_allclose(np.asarray(m.body_inertia), I0 * (want / np.where(
        m0 > 0, m0, 1.0))[:, None, None], rtol=1e-12)
    assert float(m.body_mass[ball]) == float(m0[ball])
    # default robot: every body but the world; a per-body vector; a set mass then a factor
    m, _ = params.apply(model, scene, {"mass_scale": 2.0})
    np.testing.assert_allclose(np.asarray(m.body_mass), 2.0 * m0, rtol=1e-12)
    vec = np.linspace(0.5, 1.5, topo.nbody)
    m, _ = params.apply(model, scene, {"mass:ball": 4.0, "body_mass_scale": vec})
    assert float(m.body_mass[ball]) == pytest.approx(4.0 * vec[ball], rel=1e-12)
    np.testing.assert_allclose(np.asarray(m.body_inertia[ball]),
                               I0[ball] * 2.0 * vec[ball], rtol=1e-12)


def test_mass_factor_is_traceable_and_differentiable(two_bodies):
    model, scene = two_bodies
    total = lambda s: jnp.sum(params.apply(model, scene, {"mass_scale": s})[0].body_mass)
    assert float(jax.grad(total)(1.3)) == pytest.approx(3.5 + 2.0, rel=1e-12)
    batch = jax.vmap(total)(jnp.asarray([0.5, 1.0, 2.0]))
    np.testing.assert_allclose(np.asarray(batch), 5.5 * np.array([0.5, 1.0, 2.0]), rtol=1e-12)


def test_terrain_perturbations_move_the_surface_the_height_query_sees(two_bodies):
    model, scene = two_bodies
    slope, h = 0.2, 0.3
    _, s = params.apply(model, scene, {"slope": slope, "block_heights": jnp.asarray([h])})
    z, n = terrain_lib.height(s.terrain, jnp.asarray([[1.0, 0.0], [-1.0, 0.0]]))
    assert float(z[0]) == pytest.approx(h, abs=1e-12)  # the block's top, above the floor
    # the tilted floor (through the origin) rises along +x: 1 m back it is tan(slope) down
    assert float(z[1]) == pytest.approx(-np.tan(slope), rel=1e-12)
    np.testing.assert_allclose(np.asarray(n[1]), [-np.sin(slope), 0.0, np.cos(slope)],
                               atol=1e-12)
    bottom = s.terrain.box_center[0, 2] - s.terrain.box_half[0, 2]
    assert float(bottom) == pytest.approx(-params.BLOCK_BASE, abs=1e-12)


def test_contact_stiffness_factor_and_shove(two_bodies):
    model, scene = two_bodies
    _, s = params.apply(model, scene, {"stiffness": 2e4, "stiffness_scale": 3.0,
                                       "shove_force": 10.0, "shove_direction": np.pi / 2,
                                       "shove_time": 0.7})
    np.testing.assert_allclose(np.asarray(s.contact.stiffness), 6e4, rtol=1e-12)
    np.testing.assert_allclose(np.asarray(s.shoves.force), [[0.0, 10.0, 0.0]], atol=1e-12)
    assert float(s.shoves.start[0]) == 0.7 and float(s.shoves.duration[0]) == 0.1
    _, s = params.apply(model, scene, {"shove_force_world": jnp.asarray([1.0, -2.0, 3.0])})
    np.testing.assert_array_equal(np.asarray(s.shoves.force), [[1.0, -2.0, 3.0]])
    for bad, what in (({"shove_force": 5.0}, "go together"),
                      ({"shove_force": 5.0, "shove_direction": 0.0,
                        "shove_force_world": jnp.zeros(3)}, "both set"),
                      ({"no_such": 1.0}, "unknown parameter")):
        with pytest.raises(ValueError, match=what):
            params.apply(model, scene, bad)
    assert params.known("mass_scale:arm") and params.known("kp:elbow")
    assert not params.known("block_height") and not params.known("noise")
