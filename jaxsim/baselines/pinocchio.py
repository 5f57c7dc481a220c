"""Baseline dynamics from Pinocchio, in MuJoCo's layout: a Pinocchio model built from the
compiled MuJoCo model's arrays, or parsed by Pinocchio from the URDF itself (an independent
baseline), and its quantities of one state (keys as
:func:`jaxsim.baselines.mujoco_c.mujoco_baseline`)."""

from __future__ import annotations

import weakref

import mujoco
import numpy as np

from jaxsim.baselines.layout import (bias_pinocchio_to_mujoco, joint_name,
                                     mujoco_to_pinocchio_state, pinocchio_layout,
                                     rotation_matrix, skew, velocity_map)
from jaxsim.errors import InputError
from jaxsim.model import inertial_frames

_FREE, _BALL = int(mujoco.mjtJoint.mjJNT_FREE), int(mujoco.mjtJoint.mjJNT_BALL)
_HINGE = int(mujoco.mjtJoint.mjJNT_HINGE)

_pinocchio_models: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _quat_wxyz(rotation: np.ndarray) -> np.ndarray:
    """Unit quaternion wxyz of a rotation matrix (3, 3)."""
    q = np.empty(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(rotation).ravel())
    return q


def pinocchio_model_from_mjmodel(mjm: mujoco.MjModel):
    """Build a ``pinocchio.Model`` equal to a compiled MuJoCo model, from its arrays.

    Bodies are taken in MuJoCo order. Each MuJoCo joint becomes one Pinocchio joint, named as in
    MuJoCo (unnamed joint ``j``: ``"joint{j}"``): free -> FreeFlyer, ball -> Spherical, hinge ->
    RevoluteUnaligned, slide -> PrismaticUnaligned, with its frame at the joint anchor
    ``jnt_pos`` and the body frame at ``-jnt_pos`` from it, reproducing MuJoCo's rotation about
    the anchor. Several joints of one body are chained; the intermediate joints carry no inertia.
    Hinge and slide coordinates are ``q_mj - qpos0`` (MuJoCo rotates / translates by that).
    The body inertia (``body_mass``, ``body_ipos``, ``body_inertia`` in the ``body_iquat``
    frame) goes on the body's last joint (on the parent's for jointless bodies), armature into
    ``model.armature``, gravity from ``opt.gravity``. Every MuJoCo body ``b > 0`` gets a BODY
    frame with its name (``"body{b}"`` if unnamed) at its MuJoCo body frame.
    """
    import pinocchio as pin

    model = pin.Model()
    ipos, iquat = inertial_frames(mjm)
    model.gravity = pin.Motion(np.concatenate([mjm.opt.gravity, np.zeros(3)]))
    # per MuJoCo body: the Pinocchio joint it moves with, the body frame in that joint, its frame
    body_joint, body_placement, body_frame = [0], [pin.SE3.Identity()], [0]
    for b in range(1, mjm.nbody):
        parent = mjm.body_parentid[b]
        placement = body_placement[parent] * pin.SE3(
            rotation_matrix(mjm.body_quat[b]), mjm.body_pos[b].copy()
        )
        joint = body_joint[parent]
        for j in range(mjm.body_jntadr[b], mjm.body_jntadr[b] + mjm.body_jntnum[b]):
            jtype, anchor = int(mjm.jnt_type[j]), mjm.jnt_pos[j].copy()
            if jtype == _FREE:
                jmodel, anchor = pin.JointModelFreeFlyer(), np.zeros(3)
                placement = pin.SE3.Identity()  # MuJoCo ignores the body pose of free bodies
            elif jtype == _BALL:
                jmodel = pin.JointModelSpherical()
            elif jtype == _HINGE:
                jmodel = pin.JointModelRevoluteUnaligned(mjm.jnt_axis[j].copy())
            else:
                jmodel = pin.JointModelPrismaticUnaligned(mjm.jnt_axis[j].copy())
            joint = model.addJoint(
                joint, jmodel, placement * pin.SE3(np.eye(3), anchor), joint_name(mjm, j)
            )
            placement = pin.SE3(np.eye(3), -anchor)
        principal = rotation_matrix(iquat[b])
        inertia_at_com = principal @ np.diag(mjm.body_inertia[b]) @ principal.T
        model.appendBodyToJoint(
            joint, pin.Inertia(float(mjm.body_mass[b]), ipos[b].copy(), inertia_at_com),
            placement,
        )
        name = mjm.body(b).name or f"body{b}"
        frame = model.addBodyFrame(name, joint, placement, body_frame[parent])
        body_joint.append(joint)
        body_placement.append(placement)
        body_frame.append(frame)
    model.armature = mjm.dof_armature.copy()  # joints were added in MuJoCo's dof order
    return model


def urdf_with_inertias(urdf: str, mjm: mujoco.MjModel, links) -> str:
    """The URDF text of the file ``urdf`` with the ``<inertial>`` of each link in ``links``
    replaced by the compiled model's body of that name (mass kg, CoM and tensor in the link
    frame, kg m²): the URDF of a model whose inertias :func:`jaxsim.load.load_mjmodel`
    repaired, for a baseline that parses URDF itself."""
    import xml.etree.ElementTree as ET

    tree = ET.parse(urdf)
    by_name = {link.get("name"): link for link in tree.getroot().iter("link")}
    ipos, iquat = inertial_frames(mjm)
    for name in links:
        b = mjm.body(name).id
        rot = np.zeros(9)
        mujoco.mju_quat2Mat(rot, iquat[b])
        rot = rot.reshape(3, 3)
        tensor = rot @ np.diag(mjm.body_inertia[b]) @ rot.T
        link = by_name[name]
        for old in link.findall("inertial"):
            link.remove(old)
        inertial = ET.SubElement(link, "inertial")
        ET.SubElement(inertial, "origin", xyz=" ".join(repr(float(x)) for x in ipos[b]),
                      rpy="0 0 0")
        ET.SubElement(inertial, "mass", value=repr(float(mjm.body_mass[b])))
        ET.SubElement(inertial, "inertia", **{
            k: repr(float(tensor[i, j])) for k, (i, j) in (
                ("ixx", (0, 0)), ("ixy", (0, 1)), ("ixz", (0, 2)), ("iyy", (1, 1)),
                ("iyz", (1, 2)), ("izz", (2, 2)))})
    return ET.tostring(tree.getroot(), encoding="unicode")


def _pinocchio_setup(mjm: mujoco.MjModel, urdf: str | None, repaired=()):
    """Cached (model, data, layout, body frame ids) for ``mjm`` and its optional URDF source
    (with the inertias of the ``repaired`` links taken from ``mjm``)."""
    import pinocchio as pin

    per_model = _pinocchio_models.setdefault(mjm, {})
    key = (urdf, tuple(repaired))
    if key not in per_model:
        if urdf is None:
            model = pinocchio_model_from_mjmodel(mjm)
        else:
            free = any(int(t) == _FREE for t in mjm.jnt_type)
            text = urdf_with_inertias(urdf, mjm, repaired) if repaired else None
            build = (lambda *a: pin.buildModelFromXML(text, *a)) if text else (
                lambda *a: pin.buildModelFromUrdf(urdf, *a))
            model = build(pin.JointModelFreeFlyer()) if free else build()
            model.gravity = pin.Motion(np.concatenate([mjm.opt.gravity, np.zeros(3)]))
        frames = []
        for b in range(1, mjm.nbody):
            name = mjm.body(b).name or f"body{b}"
            if not model.existFrame(name, pin.FrameType.BODY):
                raise InputError(f"body '{name}' has no Pinocchio body frame")
            frames.append(model.getFrameId(name, pin.FrameType.BODY))
        per_model[key] = (model, model.createData(), pinocchio_layout(mjm, model), frames)
    return per_model[key]


def pinocchio_baseline(
    mjm: mujoco.MjModel, qpos: np.ndarray, qvel: np.ndarray, urdf: str | None = None,
    repaired=(),
) -> dict:
    """Baseline quantities (keys as :func:`jaxsim.baselines.mujoco_c.mujoco_baseline`) from
    Pinocchio, in MuJoCo's layout.

    Args:
      mjm: the compiled model; its bodies and joints are matched to Pinocchio's by name.
      qpos, qvel: the state, MuJoCo layout.
      urdf: path of the URDF ``mjm`` was loaded from. Given, Pinocchio parses the URDF itself
        (``buildModelFromUrdf``, with a free-flyer root when ``mjm`` has a free joint), an
        independent baseline; else the Pinocchio model is :func:`pinocchio_model_from_mjmodel`.
      repaired: links of the URDF whose inertias the loader repaired
        (:attr:`jaxsim.load.LoadedModel.repaired`): Pinocchio parses the URDF with those
        links' inertials replaced by ``mjm``'s (:func:`urdf_with_inertias`), so that both
        sides model the same bodies.

    The Pinocchio model is built once per ``mjm`` object and ``urdf`` (cached, like the MJX
    functions). Uses ``crba`` (symmetrized), ``nonLinearEffects``, ``computeGeneralizedGravity``,
    ``centerOfMass`` (plus any mass fixed to the universe, which MuJoCo's ``subtree_com[0]``
    counts), body frame placements and ``LOCAL_WORLD_ALIGNED`` frame Jacobians moved to each
    body's centre of mass as MuJoCo places it (:func:`jaxsim.model.inertial_frames`).
    """
    import pinocchio as pin

    model, data, layout, frames = _pinocchio_setup(mjm, urdf, repaired)
    ipos, _ = inertial_frames(mjm)
    qpos, qvel = np.asarray(qpos, float), np.asarray(qvel, float)
    q, v = mujoco_to_pinocchio_state(layout, qpos, qvel)
    t = velocity_map(layout, qpos)
    mass_matrix_pin = pin.crba(model, data, q)
    mass_matrix_pin = np.triu(mass_matrix_pin) + np.triu(mass_matrix_pin, 1).T
    bias_pin = pin.nonLinearEffects(model, data, q, v).copy()
    gravity_pin = pin.computeGeneralizedGravity(model, data, q).copy()

    com_moving = pin.centerOfMass(model, data, q).copy()
    mass_moving, fixed = data.mass[0], model.inertias[0]
    com = (mass_moving * com_moving + fixed.mass * fixed.lever) / (mass_moving + fixed.mass)

    pin.computeJointJacobians(model, data, q)
    pin.updateFramePlacements(model, data)
    fk_pos, fk_quat = np.zeros((mjm.nbody, 3)), np.zeros((mjm.nbody, 4))
    fk_quat[0, 0] = 1.0
    jacobian = np.zeros((mjm.nbody - 1, 6, mjm.nv))
    for b, fid in enumerate(frames, start=1):
        placement = data.oMf[fid]
        fk_pos[b] = placement.translation
        fk_quat[b] = _quat_wxyz(placement.rotation)
        # (6, nv); Pinocchio's Python binding returns a one-dof model's Jacobian as (6,)
        j_frame = pin.getFrameJacobian(model, data, fid, pin.LOCAL_WORLD_ALIGNED).reshape(6, -1)
        offset = placement.rotation @ ipos[b]
        j_com = np.vstack([j_frame[:3] - skew(offset) @ j_frame[3:], j_frame[3:]])
        jacobian[b - 1] = j_com @ t.T
    return {
        "mass_matrix": t @ mass_matrix_pin @ t.T,
        "bias_forces": bias_pinocchio_to_mujoco(layout, qpos, qvel, bias_pin, mass_matrix_pin),
        "gravity_forces": t @ gravity_pin,
        "com": com,
        "fk_pos": fk_pos,
        "fk_quat": fk_quat,
        "jacobian": jacobian,
    }
