"""Model loading: URDF (iCub) mass and frames, XML round trips, errors for bad or unsupported input."""

import textwrap
import warnings
import xml.etree.ElementTree as ET

import mujoco
import numpy as np
import pytest
from conftest import MJX_HUMANOID, icub_urdf

from jaxsim import load
from jaxsim.check import check_model, random_states
from jaxsim.load import BUILTIN_MODELS, ModelError, load_mjmodel, load_mjmodel_from_xml_string
from jaxsim.baselines import mujoco_baseline
from jaxsim.model import from_mjmodel


def urdf_mass(path: str) -> float:
    """Sum of the URDF's ``<inertial><mass value>``."""
    return sum(float(m.get("value")) for m in ET.parse(path).getroot().iter("mass"))


@pytest.mark.parametrize("fixed_base", [False, True])
def test_icub_total_mass_equals_urdf_sum(loaded_models, fixed_base):
    mjm = (
        loaded_models["icub"].mjmodel if not fixed_base else load_mjmodel(icub_urdf(), True).mjmodel
    )
    total = urdf_mass(icub_urdf())
    assert abs(total - 33.0616727) < 1e-6
    assert mjm.body_mass.sum() == pytest.approx(total, rel=1e-12)
    assert mjm.body_subtreemass[0] == pytest.approx(total, rel=1e-12)
    assert mjm.nq == (32 if fixed_base else 39)


def test_icub_free_root_and_links(loaded_models):
    loaded, mjm = loaded_models["icub"], loaded_models["icub"].mjmodel
    assert loaded.kind == "urdf" and loaded.source == icub_urdf()
    assert mjm.jnt_type[0] == mujoco.mjtJoint.mjJNT_FREE and mjm.joint(0).name == "root"
    assert mjm.body(mjm.jnt_bodyid[0]).name == "root_link"
    root = ET.parse(icub_urdf()).getroot()
    links = {link.get("name") for link in root.iter("link")}
    bodies = {mjm.body(b).name for b in range(1, mjm.nbody)}
    sites = {mjm.site(s).name for s in range(mjm.nsite)}
    assert bodies | sites == links and not bodies & sites
    massive = {link.get("name") for link in root.iter("link") if link.find("inertial") is not None}
    assert massive <= bodies  # every link with an inertial stays a body
    revolute = {j.get("name") for j in root.iter("joint") if j.get("type") == "revolute"}
    assert {mjm.joint(j).name for j in range(1, mjm.njnt)} == revolute


def test_icub_frame_sites_match_pinocchio_frames(loaded_models):
    """Frame-only links became sites; their world poses equal Pinocchio's link frames."""
    import pinocchio as pin

    from jaxsim import baselines

    mjm = loaded_models["icub"].mjmodel
    model = pin.buildModelFromUrdf(icub_urdf(), pin.JointModelFreeFlyer())
    data, layout = model.createData(), baselines.pinocchio_layout(mjm, model)
    d = mujoco.MjData(mjm)
    for qpos, qvel in zip(*random_states(mjm, 5, seed=3)):
        d.qpos[:] = qpos
        mujoco.mj_kinematics(mjm, d)
        q, _ = baselines.mujoco_to_pinocchio_state(layout, qpos, qvel)
        pin.framesForwardKinematics(model, data, q)
        for s in range(mjm.nsite):
            frame = data.oMf[model.getFrameId(mjm.site(s).name, pin.FrameType.BODY)]
            np.testing.assert_allclose(d.site_xpos[s], frame.translation, atol=1e-12)
            np.testing.assert_allclose(d.site_xmat[s].reshape(3, 3), frame.rotation, atol=1e-12)


@pytest.mark.parametrize("name", ["builtin", "mjx_humanoid", "icub"])
def test_xml_round_trip(loaded_models, name, tmp_path, monkeypatch):
    """``LoadedModel.xml`` re-loads (from a string, and from a file elsewhere) to the same model."""
    loaded = loaded_models[name]
    monkeypatch.chdir(tmp_path)
    path = tmp_path / "copy.xml"
    path.write_text(loaded.xml)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # asset paths are absolute: nothing may go missing
        copies = [load_mjmodel_from_xml_string(loaded.xml), load_mjmodel(str(path))]
    qpos, qvel = random_states(loaded.mjmodel, 1, seed=5)
    ref = mujoco_baseline(loaded.mjmodel, qpos[0], qvel[0])
    for copy in copies:
        m = copy.mjmodel
        assert (m.nq, m.nv, m.nbody, m.njnt, m.ngeom, m.nsite, m.nu, m.nmesh) == (
            loaded.mjmodel.nq, loaded.mjmodel.nv, loaded.mjmodel.nbody, loaded.mjmodel.njnt,
            loaded.mjmodel.ngeom, loaded.mjmodel.nsite, loaded.mjmodel.nu, loaded.mjmodel.nmesh,
        )
        for field in ("body_mass", "body_inertia", "body_ipos", "body_pos", "jnt_axis",
                      "jnt_range", "dof_armature", "dof_damping", "qpos0"):
            np.testing.assert_allclose(getattr(m, field), getattr(loaded.mjmodel, field),
                                       atol=1e-12, err_msg=field)
        for key, value in mujoco_baseline(m, qpos[0], qvel[0]).items():
            np.testing.assert_allclose(value, ref[key], atol=1e-10, err_msg=key)
    assert copies[0].kind == "mjcf" and copies[0].source == "<string>"


def test_builtin_humanoid_loads():
    path = BUILTIN_MODELS["humanoid"]
    loaded = load_mjmodel("humanoid")
    assert loaded.kind == "builtin" and loaded.source == str(path)
    assert loaded.mjmodel.jnt_type[0] == mujoco.mjtJoint.mjJNT_FREE


def test_fixed_base_mjcf_drops_free_joint_and_keyframe_coordinates():
    free = load_mjmodel(str(MJX_HUMANOID)).mjmodel
    fixed = load_mjmodel(str(MJX_HUMANOID), fixed_base=True).mjmodel
    assert (fixed.nq, fixed.nv) == (free.nq - 7, free.nv - 6)
    assert not (fixed.jnt_type == mujoco.mjtJoint.mjJNT_FREE).any()
    assert fixed.nkey == free.nkey > 0
    np.testing.assert_array_equal(fixed.key_qpos, free.key_qpos[:, 7:])
    np.testing.assert_allclose(fixed.body_pos[1], free.body_pos[1])


# --- errors ----------------------------------------------------------------------------------


def test_missing_file():
    with pytest.raises(ModelError, match="model file not found: /no/such/robot.urdf"):
        load_mjmodel("/no/such/robot.urdf")
    assert issubclass(ModelError, ValueError)


def test_unsupported_file_type(tmp_path):
    path = tmp_path / "robot.sdf"
    path.write_text("<sdf/>")
    with pytest.raises(ModelError, match=r"robot\.sdf: unsupported model file type '\.sdf'"):
        load_mjmodel(str(path))


@pytest.mark.parametrize(
    "suffix, text",
    [(".xml", "<mujoco><worldbody><body></worldbody></mujoco>"), (".urdf", "<robot name='r'><link")],
)
def test_malformed_xml(tmp_path, suffix, text):
    path = tmp_path / f"broken{suffix}"
    path.write_text(text)
    with pytest.raises(ModelError) as err:
        load_mjmodel(str(path))
    message = str(err.value)
    assert message.startswith(f"{path}: malformed model file: ") and "\n" not in message


BASE_MJCF = """
<mujoco>
  {option}
  <worldbody>
    <body name="b" pos="0 0 1" {body}>
      <freejoint/>
      <geom type="sphere" size=".1" mass="1"/>
      <site name="s"/>
      <body name="b2" pos="0 0 -.3">
        <joint name="j1" axis="0 1 0"/>
        <geom type="capsule" fromto="0 0 0 0 0 -.3" size=".05" mass="1"/>
        {inner}
      </body>
    </body>
    {world}
  </worldbody>
  {extra}
</mujoco>
"""


def write_mjcf(tmp_path, option="", body="", inner="", world="", extra="") -> str:
    path = tmp_path / "model.xml"
    path.write_text(BASE_MJCF.format(option=option, body=body, inner=inner, world=world, extra=extra))
    return str(path)


UNSUPPORTED = {
    "fixed tendon with friction": (
        {"extra": '<tendon><fixed name="t1" frictionloss="0.1"><joint joint="j1" coef="1"/>'
                  '</fixed></tendon>'},
        "<tendon><fixed> 't1' (frictionloss)",
    ),
    "spatial tendon": (
        {"inner": '<site name="s2"/>',
             "extra": '<tendon><spatial name="t2"><site site="s"/><site site="s2"/></spatial></tendon>'},
        "<tendon><spatial> 't2'",
    ),
    "flex equality": (
        {"world": '<flexcomp name="cloth" type="grid" count="3 3 1" spacing=".1 .1 .1" dim="2"'
                   ' pos="2 0 1" mass=".1"/>',
         "extra": '<equality><flex name="fe" flex="cloth"/></equality>'},
        "<equality><flex> 'fe'",
    ),
    "flex": (
        {"world": '<flexcomp name="cloth" type="grid" count="3 3 1" spacing=".1 .1 .1" dim="2"'
                   ' pos="2 0 1" mass=".1"/>'},
        "flex 'cloth' (dim 2)",
    ),
    "mocap": ({"world": '<body name="target" mocap="true"><geom size=".1"/></body>'},
              "body 'target' (type mocap)"),
    "gravcomp": ({"body": 'gravcomp="1"'}, "body 'b' (gravcomp 1)"),
    "site actuator": ({"extra": '<actuator><motor name="m" site="s"/></actuator>'},
                      "actuator 'm' (transmission site)"),
    "muscle": ({"extra": '<actuator><muscle name="mu" joint="j1" lengthrange="0 1"/></actuator>'},
               "actuator 'mu' (activation dynamics muscle, gain type muscle, bias type muscle)"),
    "user dynamics": (
        {"extra": '<actuator><general name="u" joint="j1" dyntype="user"/></actuator>'},
        "actuator 'u' (activation dynamics user)",
    ),
    "user gain": (
        {"extra": '<actuator><general name="g" joint="j1" gaintype="user"/></actuator>'},
        "actuator 'g' (gain type user)",
    ),
    "fluid": ({"option": '<option density="1.2"/>'}, "fluid forces are not supported"),
}


@pytest.mark.parametrize("case", list(UNSUPPORTED))
def test_unsupported_element(tmp_path, case):
    parts, expected = UNSUPPORTED[case]
    path = write_mjcf(tmp_path, **parts)
    with pytest.raises(ModelError) as err, warnings.catch_warnings():
        warnings.simplefilter("ignore")  # MuJoCo warns that the flex has no passive forces
        load_mjmodel(path)
    message = str(err.value)
    assert message.startswith(f"{path}: unsupported element: ") and expected in message, message


def test_several_unsupported_elements_in_one_message(tmp_path):
    path = write_mjcf(
        tmp_path, world='<body name="target" mocap="true"><geom size=".1"/></body>',
        option='<option density="1.2"/>',
    )
    with pytest.raises(ModelError, match=r"body 'target' \(type mocap\).*\(and 1 more unsupported element\(s\)\)"):
        load_mjmodel(path)


def test_supported_actuators_load(tmp_path):
    actuators = """<actuator>
      <motor joint="j1" gear="2" ctrlrange="-1 1"/>
      <position joint="j1" kp="50"/>
      <velocity joint="j1" kv="3"/>
      <general joint="j1" gainprm="4" biastype="affine" biasprm="0 -1 -.1"/>
    </actuator>"""
    assert load_mjmodel(write_mjcf(tmp_path, extra=actuators)).mjmodel.nu == 4


def test_fixed_tendon_and_its_actuator_load(tmp_path):
    extra = """<tendon><fixed name="t" stiffness="5" damping="1" springlength="0 .2">
      <joint joint="j1" coef="2"/></fixed></tendon>
      <actuator><motor tendon="t" gear="2"/></actuator>"""
    mjm = load_mjmodel(write_mjcf(tmp_path, extra=extra)).mjmodel
    assert (mjm.ntendon, mjm.nu) == (1, 1)


def test_free_joint_below_top_level(tmp_path):
    path = write_mjcf(tmp_path, inner='<body name="c"><freejoint/><geom size=".1"/></body>')
    with pytest.raises(ModelError, match=r"model\.xml: MuJoCo cannot compile the model: .*free joint"):
        load_mjmodel(path)


# --- meshes ----------------------------------------------------------------------------------

TETRAHEDRON_OBJ = "v 0 0 0\nv .1 0 0\nv 0 .1 0\nv 0 0 .1\nf 1 3 2\nf 1 2 4\nf 1 4 3\nf 2 3 4\n"


def test_urdf_missing_meshes_warn_once_and_keep_dynamics(tmp_path):
    link = """
      <link name="{name}">
        <inertial><origin xyz="0 0 .1"/><mass value="{mass}"/>
          <inertia ixx=".01" ixy="0" ixz="0" iyy=".02" iyz="0" izz=".03"/></inertial>
        <visual><geometry><mesh filename="package://no_such_package/meshes/{name}.stl"/></geometry></visual>
        <collision><geometry><mesh filename="package://no_such_package/meshes/{name}.stl"/></geometry></collision>
      </link>"""
    path = tmp_path / "robot.urdf"
    path.write_text(textwrap.dedent(f"""
        <robot name="r">
          {link.format(name="base", mass=2.0)}
          {link.format(name="arm", mass=0.5)}
          <joint name="shoulder" type="revolute">
            <parent link="base"/><child link="arm"/><origin xyz="0 0 .2"/><axis xyz="0 1 0"/>
            <limit lower="-1" upper="1" effort="1" velocity="1"/>
          </joint>
        </robot>"""))
    with pytest.warns(UserWarning) as record:
        loaded = load_mjmodel(str(path))
    ours = [w for w in record if "mesh file(s) not found" in str(w.message)]
    assert len(ours) == 1 and str(path) in str(ours[0].message)
    mjm = loaded.mjmodel
    assert mjm.nmesh == 0 and mjm.body_mass.sum() == pytest.approx(2.5)
    assert mjm.nq == 8 and mjm.joint(0).name == "root"
    np.testing.assert_allclose(mjm.body_ipos[1:], [[0, 0, 0.1]] * 2, atol=1e-12)


def mjcf_with_mesh(tmp_path, inertial: str) -> str:
    (tmp_path / "meshes").mkdir(exist_ok=True)
    (tmp_path / "meshes" / "tet.obj").write_text(TETRAHEDRON_OBJ)
    path = tmp_path / "mesh.xml"
    path.write_text(f"""
      <mujoco><compiler meshdir="meshes"/>
        <asset><mesh name="tet" file="tet.obj"/></asset>
        <worldbody><body name="b"><freejoint/>{inertial}<geom type="mesh" mesh="tet"/></body></worldbody>
      </mujoco>""")
    return str(path)


def test_relative_mesh_paths_become_absolute(tmp_path, monkeypatch):
    loaded = load_mjmodel(mjcf_with_mesh(tmp_path, ""))
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    again = load_mjmodel_from_xml_string(loaded.xml)
    assert again.mjmodel.nmesh == 1
    assert again.mjmodel.body_mass[1] == pytest.approx(loaded.mjmodel.body_mass[1])


def test_missing_mesh_in_mjcf(tmp_path):
    explicit = load_mjmodel(mjcf_with_mesh(tmp_path, '<inertial pos="0 0 0" mass="1" diaginertia="1 1 1"/>'))
    (tmp_path / "meshes" / "tet.obj").unlink()
    with pytest.warns(UserWarning, match="1 mesh file"):
        dropped = load_mjmodel_from_xml_string(explicit.xml)
    assert dropped.mjmodel.nmesh == 0 and dropped.mjmodel.body_mass[1] == 1.0
    path = mjcf_with_mesh(tmp_path, "")
    (tmp_path / "meshes" / "tet.obj").unlink()
    with pytest.raises(ModelError, match=r"mesh 'tet' .* cannot be read and body 'b' takes its inertia"):
        load_mjmodel(path)


MISSING_FOOT = """
  <mujoco>
    <asset><texture name="skin" type="2d" file="no_such_texture.png"/>
      <material name="skin" texture="skin"/>
      <mesh name="foot" file="no_such_foot.stl"/><mesh name="shell" file="no_such_shell.stl"/></asset>
    <worldbody><geom name="floor" type="plane" size="0 0 1"/>
      <body name="pelvis" pos="0 0 1"><freejoint/>
        <inertial pos="0 0 0" mass="5" diaginertia="1 1 1"/>
        <geom type="box" size=".1 .1 .1" material="skin"/>
        <geom type="mesh" mesh="shell" contype="0" conaffinity="0"/>
        <body name="shin"><joint type="hinge"/><inertial pos="0 0 -.2" mass="1" diaginertia=".1 .1 .1"/>
          <geom type="capsule" size=".03" fromto="0 0 0 0 0 -.4"/>
          <body name="foot" pos="0 0 -.45"><joint type="hinge"/>
            <inertial pos="0 0 0" mass=".5" diaginertia=".01 .01 .01"/>
            <geom type="mesh" mesh="foot"/></body></body></body>
    </worldbody>
    <keyframe><key name="k" qpos="0 0 1 1 0 0 0 0.1 0.2"/></keyframe>
  </mujoco>"""


def test_missing_collision_mesh_names_the_body_that_loses_contact(tmp_path):
    """The foot's only collision geom is a missing mesh: the warning names 'foot' as losing
    all its collision geometry (the visual-only shell is not a contact loss); the model loads
    (a missing texture too), and with require_contact it is refused, naming the body."""
    path = tmp_path / "robot.xml"
    path.write_text(MISSING_FOOT)
    with pytest.warns(UserWarning) as record:
        loaded = load_mjmodel(str(path))
    msgs = [str(w.message) for w in record if "mesh file(s) not found" in str(w.message)]
    assert len(msgs) == 1
    assert "'foot' (all its collision geometry: no contact)" in msgs[0]
    assert "pelvis" not in msgs[0] and "dynamics unaffected" not in msgs[0]
    assert loaded.contact_lost == ("foot",)
    assert loaded.mjmodel.nmesh == 0 and loaded.mjmodel.ntex == 0
    with pytest.raises(ModelError, match=r"body 'foot' loses 1 collision geom.*--require-contact"):
        load_mjmodel(str(path), require_contact=True)


def test_fixed_base_with_a_missing_mesh(tmp_path):
    """--fixed-base compiles the model once before removing the free joint: with the mesh
    dropped first, a model with a missing mesh loads welded (its keyframe shortened)."""
    path = tmp_path / "robot.xml"
    path.write_text(MISSING_FOOT)
    with pytest.warns(UserWarning, match="mesh file"):
        loaded = load_mjmodel(str(path), fixed_base=True)
    mjm = loaded.mjmodel
    assert (mjm.nq, mjm.njnt) == (2, 2)
    np.testing.assert_allclose(mjm.key_qpos[0], [0.1, 0.2])


def test_visual_only_missing_mesh_is_not_a_contact_loss(tmp_path):
    path = tmp_path / "robot.xml"
    path.write_text(MISSING_FOOT.replace('<geom type="mesh" mesh="foot"/>',
                                         '<geom type="sphere" size=".05"/>'))
    with pytest.warns(UserWarning, match="visual only: contact and dynamics unaffected"):
        loaded = load_mjmodel(str(path), require_contact=True)
    assert loaded.contact_lost == ()


def test_relative_model_path_with_relative_meshdir(tmp_path, monkeypatch):
    """A model given by a relative path loads as ``mujoco.MjModel.from_xml_path`` loads it:
    its mesh directory is relative to the model file, wherever the command runs."""
    (tmp_path / "robot").mkdir()
    path = mjcf_with_mesh(tmp_path / "robot", "")
    monkeypatch.chdir(tmp_path)
    loaded = load_mjmodel("robot/mesh.xml")
    reference = mujoco.MjModel.from_xml_path("robot/mesh.xml")
    assert loaded.mjmodel.nmesh == 1 and loaded.source == "robot/mesh.xml"
    np.testing.assert_allclose(loaded.mjmodel.body_mass, reference.body_mass, rtol=1e-12)
    np.testing.assert_allclose(loaded.mjmodel.body_inertia, reference.body_inertia, rtol=1e-9)
    assert path.endswith("mesh.xml")


def _inertial(mass, ixx, iyy, izz, ixy=0.0, xyz="0 0 0"):
    return (f'<inertial><origin xyz="{xyz}"/><mass value="{mass}"/>'
            f'<inertia ixx="{ixx}" ixy="{ixy}" ixz="0" iyy="{iyy}" iyz="0" izz="{izz}"/>'
            f'</inertial>')


def _urdf(tmp_path, base: str, arm: str, hand: str = "", compiler: str = "") -> str:
    hand_link = hand and f"""
      <link name="hand">{hand}</link>
      <joint name="wrist" type="revolute"><parent link="arm"/><child link="hand"/>
        <origin xyz="0 0 .3"/><axis xyz="1 0 0"/>
        <limit lower="-1" upper="1" effort="1" velocity="1"/></joint>"""
    path = tmp_path / "robot.urdf"
    path.write_text(f"""<robot name="r">
      {compiler and f'<mujoco><compiler {compiler}/></mujoco>'}
      <link name="base">{base}</link>
      <link name="arm">{arm}</link>
      <joint name="shoulder" type="revolute"><parent link="base"/><child link="arm"/>
        <origin xyz="0 0 .2"/><axis xyz="0 1 0"/>
        <limit lower="-1" upper="1" effort="1" velocity="1"/></joint>{hand_link}
    </robot>""")
    return str(path)


def test_degenerate_urdf_inertias_are_repaired_with_one_warning(tmp_path):
    """A massless, inertia-less link on a joint, a tensor negative by rounding and one that
    breaks the triangle inequality by rounding: MuJoCo refuses the file as written; the
    repair loads it, names each changed link in one warning, and leaves the rest as given."""
    path = _urdf(tmp_path,
                 base=_inertial(2.0, 0.01, 0.02, 0.03, ixy=1e-17),
                 arm=_inertial(0.5, 0.001, 0.001, 0.0020000001),
                 hand=_inertial(0.0, 0.0, 0.0, 0.0))
    spec = mujoco.MjSpec.from_file(path)
    spec.compiler.fusestatic = False
    with pytest.raises(ValueError):
        spec.compile()
    with pytest.raises(ModelError, match="MuJoCo cannot compile"):
        load_mjmodel(path, repair_inertia=False)
    with pytest.warns(UserWarning, match="degenerate inertias repaired") as record:
        loaded = load_mjmodel(path)
    repairs = [w for w in record if "degenerate inertias" in str(w.message)]
    assert len(repairs) == 1
    message = str(repairs[0].message)
    assert "'arm'" in message and "'hand'" in message and "'base'" not in message
    assert set(loaded.repaired) == {"arm", "hand"}
    mjm = loaded.mjmodel
    base, arm, hand = (mjm.body(n).id for n in ("base", "arm", "hand"))
    assert mjm.body_mass[base] == 2.0
    np.testing.assert_allclose(np.sort(mjm.body_inertia[base]), [0.01, 0.02, 0.03], rtol=1e-12)
    assert mjm.body_mass[hand] == load.REPAIR_BOUNDMASS
    assert np.all(mjm.body_inertia[hand] >= load.REPAIR_BOUNDINERTIA)
    i = np.sort(mjm.body_inertia[arm])
    assert i[0] + i[1] >= i[2] * (1 - 1e-12)
    # the run file's XML re-compiles to the repaired model, without another repair
    again = load_mjmodel_from_xml_string(loaded.xml)
    np.testing.assert_allclose(again.mjmodel.body_inertia, mjm.body_inertia, rtol=1e-12)
    assert again.repaired == ()


def test_urdf_compiler_settings_are_honoured(tmp_path):
    """The file's own ``<mujoco><compiler boundmass=... balanceinertia="true"/>``: its values
    are the ones applied."""
    path = _urdf(tmp_path, base=_inertial(2.0, 0.01, 0.02, 0.03),
                 arm=_inertial(0.0, 0.0, 0.0, 0.0),
                 compiler='boundmass="0.01" boundinertia="1e-5" balanceinertia="true"')
    loaded = load_mjmodel(path, repair_inertia=False)
    arm = loaded.mjmodel.body("arm").id
    assert loaded.mjmodel.body_mass[arm] == 0.01
    np.testing.assert_allclose(loaded.mjmodel.body_inertia[arm], 1e-5)


def test_inertia_negative_beyond_rounding_is_refused(tmp_path):
    path = _urdf(tmp_path, base=_inertial(2.0, 0.01, 0.02, 0.03),
                 arm=_inertial(0.5, 0.01, 0.01, 0.01, ixy=0.02))
    with pytest.raises(ModelError, match=r"body 'arm' has an inertia tensor with a negative "
                                         r"principal moment"):
        load_mjmodel(path)


def test_dummy_link_with_an_invalid_tensor_is_repaired(tmp_path):
    """A 1 mg frame placeholder whose tensor is not positive semi-definite (products of
    inertia larger than the moments, as in a public robot's antenna link) is repaired like
    a rounding error, and the check compares the repaired model on both sides."""
    path = _urdf(tmp_path, base=_inertial(2.0, 0.01, 0.02, 0.03),
                 arm=_inertial(0.5, 0.01, 0.01, 0.01),
                 hand=_inertial(1e-6, 2.4e-8, 2.8e-8, 3.8e-8, ixy=6.1e-8))
    with pytest.warns(UserWarning, match=r"degenerate inertias repaired .*'hand'"):
        loaded = load_mjmodel(path)
    assert "hand" in loaded.repaired
    report = check_model(loaded, n_states=3, use_mjx=False)
    assert report.passed, report.errors


def _mimic_urdf(tmp_path, mimic):
    path = _urdf(tmp_path, base=_inertial(2.0, 0.01, 0.02, 0.03),
                 arm=_inertial(0.5, 0.01, 0.01, 0.01), hand=_inertial(0.1, 1e-3, 1e-3, 1e-3))
    text = open(path).read().replace('<axis xyz="1 0 0"/>', f'<axis xyz="1 0 0"/>{mimic}')
    open(path, "w").write(text)
    return path


def test_mimic_joint_loads_as_a_coupling(tmp_path):
    """A URDF ``<mimic multiplier offset>`` becomes the coupling q_f = offset + multiplier q_l."""
    path = _mimic_urdf(tmp_path, '<mimic joint="shoulder" multiplier="-0.5" offset="0.1"/>')
    mjm = load_mjmodel(path).mjmodel
    model = from_mjmodel(mjm)
    wrist, shoulder = mjm.joint("wrist").id, mjm.joint("shoulder").id
    assert model.topo.coupling_follower == (wrist,) and model.topo.coupling_leader == (shoulder,)
    np.testing.assert_array_equal(model.coupling_polycoef, [[0.1, -0.5, 0.0, 0.0, 0.0]])


def test_joint_following_two_joints_is_refused_naming_both_elements():
    xml = """<mujoco><worldbody><body><joint name="a" axis="0 1 0"/><geom size=".1"/>
      <body pos="0 0 -.5"><joint name="b" axis="0 1 0"/><geom size=".1"/>
      <body pos="0 0 -.5"><joint name="c" axis="0 1 0"/><geom size=".1"/>
      </body></body></body></worldbody>
      <equality><joint name="e1" joint1="c" joint2="a"/><joint name="e2" joint1="c" joint2="b"/>
      </equality></mujoco>"""
    with pytest.raises(ModelError, match=r"<equality><joint> 'e2' \(joint 'c' follows 'b'\): "
                                         r"joint 'c' already follows another joint"):
        load_mjmodel_from_xml_string(xml)
    cycle = xml.replace('joint1="c" joint2="b"', 'joint1="a" joint2="c"')
    with pytest.raises(ModelError, match=r"'e1' \(joint 'c' follows 'a'\): the coupled joints "
                                         r"form a cycle"):
        load_mjmodel_from_xml_string(cycle)


def test_package_dirs_resolve_package_uris(tmp_path):
    (tmp_path / "share" / "my_robot" / "meshes").mkdir(parents=True)
    (tmp_path / "share" / "my_robot" / "meshes" / "tet.obj").write_text(TETRAHEDRON_OBJ)
    mesh = '<collision><geometry><mesh filename="package://my_robot/meshes/tet.obj"/>' \
           '</geometry></collision>'
    path = _urdf(tmp_path, base=_inertial(2.0, 0.01, 0.02, 0.03) + mesh,
                 arm=_inertial(0.5, 0.01, 0.01, 0.01))
    with pytest.warns(UserWarning, match="1 mesh file"):
        assert load_mjmodel(path).mjmodel.nmesh == 0
    found = load_mjmodel(path, package_dirs=[tmp_path / "share"])
    assert found.mjmodel.nmesh == 1


def test_floor_adds_a_ground_plane(tmp_path):
    path = _urdf(tmp_path, base=_inertial(2.0, 0.01, 0.02, 0.03),
                 arm=_inertial(0.5, 0.01, 0.01, 0.01))
    mjm = load_mjmodel(path, floor=-0.25).mjmodel
    g = mjm.geom("floor").id
    assert mjm.geom_type[g] == mujoco.mjtGeom.mjGEOM_PLANE and mjm.geom_bodyid[g] == 0
    np.testing.assert_allclose(mjm.geom_pos[g], [0, 0, -0.25])
    with pytest.raises(ModelError, match="already has a geom named 'floor'"):
        load_mjmodel("humanoid", floor=0.0)
