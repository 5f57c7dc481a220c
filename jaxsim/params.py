"""Named physical parameters: the parameter files, and one traceable :func:`apply` that
sets any named parameter on a model and scene (as MJX's ``tree_replace`` sets fields by
path).

:func:`apply` takes ``{name: value}``; the values may be traced, so one compiled program
serves every value, a batch of values runs under ``vmap`` and the result is
differentiable in them. The names are of two families:

* **model parameters**, the values a parameter file's ``model`` and ``contact`` sections
  and a fit (``jaxsim tune``) set: the contact law (:data:`CONTACT_LAW_PARAMS`), joint
  parameters (:data:`JOINT_PARAMS`, ``NAME`` or ``NAME:JOINT``), ``mass:BODY`` (kg) and the
  servo gains ``kp:ACTUATOR``, ``kv:ACTUATOR`` (:data:`ACTUATOR_GAINS`); checked against a
  model by :func:`check_model_names`, read back by :func:`value_of`;
* **perturbations** (:data:`PERTURBATIONS`), the changes a sweep (``jaxsim sweep``) and
  the gain tuning's conditions make to the nominal physics: mass factors, a contact
  stiffness factor, the floor's slope, the heights of the terrain's blocks and the
  scene's shove.

Parameter files (JSON, as ``jaxsim tune`` writes and users edit) hold the sections of
:data:`FILE_SECTIONS` (:func:`load_file`, :func:`check_sections`).
"""

from __future__ import annotations

import json
from pathlib import Path

import jax.numpy as jnp
import numpy as np

from jaxsim.errors import InputError
from jaxsim.types import ACTUATOR_FIELDS, JointType, Model, Shove

FILE_SECTIONS = {
    "contact": ("stiffness", "damping", "mu_static", "mu_dynamic", "mode", "smoothing",
                "slip_smoothing"),
    "actuator": ACTUATOR_FIELDS,
    "controller": None,  # free-form: the walking controller's gains by name
    "model": None,  # model parameters by name (JOINT_PARAMS, ":JOINT" / "mass:BODY" forms)
}
"""A parameter file's sections and the names each accepts (None: checked elsewhere)."""

CONTACT_LAW_PARAMS = ("stiffness", "damping", "mu_static", "mu_dynamic")
"""Contact-law parameters a tuning job can fit (one value for every point)."""
ACTUATOR_GAINS = ("kp", "kv")
"""Servo gains by actuator, ``kp:ACTUATOR`` and ``kv:ACTUATOR`` (:func:`apply`):
``kp`` (N m/rad or N/m per unit of the actuator length) of a ``position`` or
``intvelocity`` actuator sets its gain to kp and its bias ``b1`` to −kp; ``kv``
(N m s/rad or N s/m) of a ``velocity`` actuator sets its gain to kv and ``b2`` to −kv,
of a ``position`` or ``intvelocity`` actuator ``b2`` to −kv (its damping)."""
KP_KINDS, KV_KINDS = ("position", "intvelocity"), ("velocity", "position", "intvelocity")
"""The actuator kinds (:attr:`jaxsim.types.Topology.actuator_kind`) ``kp`` and ``kv`` apply to."""
JOINT_PARAMS = ("armature", "joint_damping", "frictionloss")
"""Joint parameters: ``NAME`` sets every hinge and slide dof, ``NAME:JOINT`` one joint's dofs.
``armature`` (kg m² or kg, ``Model.dof_armature``), ``joint_damping`` (N m s/rad or N s/m,
``Model.dof_damping``), ``frictionloss`` (N m or N, the Coulomb friction of
:mod:`jaxsim.actuator`, ``ActuatorParams.coulomb``)."""
PERTURBATIONS = ("body_mass_scale", "mass_scale", "stiffness_scale", "slope",
                 "block_heights", "shove_force", "shove_direction", "shove_force_world",
                 "shove_time")
"""Perturbations of the nominal physics (:func:`apply`; besides ``mass_scale:BODY``):

* ``body_mass_scale`` (nbody,): a factor on each body's mass and inertia;
* ``mass_scale``: a factor on the mass and inertia of the robot's bodies;
* ``mass_scale:BODY``: a factor on one body's mass and inertia;
* ``stiffness_scale``: a factor on every contact point's stiffness;
* ``slope`` (rad): the floor (the terrain's first plane) tilted about world y, its normal
  ``(−sin, 0, cos)``: a positive slope rises along +x;
* ``block_heights`` (NB,) m: the top heights of the terrain's world boxes (the blocks of
  :func:`jaxsim.control.robot_scene.add_blocks`, bottoms at −0.05 m);
* the scene's one shove (:func:`one_shove`): ``shove_force`` (N, horizontal) towards
  ``shove_direction`` (rad from world +x about z; the two go together), or
  ``shove_force_world`` (3,) N in the world frame; ``shove_time`` (s) its start."""
BLOCK_BASE = 0.05
"""Depth (m) below z = 0 of the bottom of every terrain block (:func:`block_terrain`)."""


# ------------------------------------------------------------------------------------------
# parameter files
# ------------------------------------------------------------------------------------------


def load_file(path) -> dict:
    """Read a parameter file (JSON, as ``jaxsim tune`` writes and users edit): sections
    ``contact``, ``actuator``, ``controller``, ``model``, each ``{name: value}``. Unknown
    sections or names raise ``InputError`` naming them (:func:`check_sections`)."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"parameter file not found: {path}")
    try:
        data = json.loads(path.read_text())
    except json.JSONDecodeError as e:
        raise InputError(f"{path}: malformed JSON parameter file ({e.msg}, line {e.lineno})")
    check_sections(data, str(path))
    return data


def check_sections(data, source: str) -> None:
    """Check a parameter set in the parameter-file format (:func:`load_file`): a dict of
    :data:`FILE_SECTIONS`, each ``{name: value}`` with known names. ``InputError`` naming
    ``source`` and the first unknown section or name."""
    if not isinstance(data, dict):
        raise InputError(f"{source}: expected a JSON object with sections "  # noqa: TRY004
                         f"{', '.join(FILE_SECTIONS)}")
    for section, values in data.items():
        if section not in FILE_SECTIONS:
            raise InputError(f"{source}: unknown section {section!r} "
                             f"(known: {', '.join(FILE_SECTIONS)})")
        if not isinstance(values, dict):
            raise InputError(  # noqa: TRY004 (a bad file is a ValueError: exit status 2)
                f"{source}: section {section!r} must be an object of name: value")
        known = FILE_SECTIONS[section]
        for name in values:
            if known is not None and name not in known:
                raise InputError(f"{source}: unknown {section} parameter {name!r} "
                                 f"(known: {', '.join(known)})")
            if section == "model" and not _is_model_param_name(name):
                raise InputError(f"{source}: unknown model parameter {name!r} (known: "
                                 f"{', '.join(JOINT_PARAMS)}, NAME:JOINT, mass:BODY, "
                                 "kp:ACTUATOR, kv:ACTUATOR)")


def _is_model_param_name(name: str) -> bool:
    head, _, tail = name.partition(":")
    return (head in JOINT_PARAMS) or (head in ("mass",) + ACTUATOR_GAINS and bool(tail))


# ------------------------------------------------------------------------------------------
# names against a model
# ------------------------------------------------------------------------------------------


def actuator_gain_target(model: Model, name: str) -> int:
    """The actuator a servo gain ``kp:ACTUATOR`` / ``kv:ACTUATOR`` (:data:`ACTUATOR_GAINS`)
    sets; ``InputError`` naming an unknown actuator or one of another kind
    (:attr:`jaxsim.types.Topology.actuator_kind`)."""
    head, _, tail = name.partition(":")
    topo = model.topo
    if tail not in topo.actuator_names:
        raise InputError(f"parameter {name!r}: no actuator named {tail!r}; actuators: "
                         f"{', '.join(topo.actuator_names) or 'none'}")
    a = topo.actuator_names.index(tail)
    kinds = KP_KINDS if head == "kp" else KV_KINDS
    if topo.actuator_kind[a] not in kinds:
        raise InputError(f"parameter {name!r}: actuator {tail!r} is a {topo.actuator_kind[a]} "
                         f"actuator; {head} applies to {', '.join(kinds)} actuators")
    return a


def joint_param_dofs(model: Model, name: str) -> np.ndarray:
    """The dofs (indices into ``qvel``) a joint parameter ``name`` (:data:`JOINT_PARAMS`,
    optionally ``:JOINT``) sets: every hinge and slide dof, or the named joint's dofs.
    ``InputError`` naming an unknown joint or parameter."""
    head, _, joint = name.partition(":")
    if head not in JOINT_PARAMS:
        raise InputError(f"unknown joint parameter {name!r} (known: {', '.join(JOINT_PARAMS)})")
    topo = model.topo
    if joint:
        try:
            j = topo.joint_id(joint)
        except KeyError as e:
            raise InputError(f"parameter {name!r}: {e.args[0]}") from None
        jt = JointType(topo.joint_type[j])
        return np.arange(topo.joint_dadr[j], topo.joint_dadr[j] + jt.nv)
    dofs = [topo.joint_dadr[j] for j, t in enumerate(topo.joint_type)
            if t in (JointType.HINGE, JointType.SLIDE)]
    if not dofs:
        raise InputError(f"parameter {name!r}: the model has no hinge or slide joint")
    return np.asarray(dofs, dtype=int)


def check_model_names(model: Model, scene, names) -> None:
    """Raise ``InputError`` naming the first of ``names`` that is not a model parameter
    :func:`apply` can set on ``model``/``scene`` (a :class:`jaxsim.integrate.Scene`):
    unknown names, joints, bodies or actuators, a contact parameter of a scene without
    contact points, ``frictionloss`` without actuator parameters, or a servo gain of an
    actuator it does not apply to. Perturbations (:data:`PERTURBATIONS`) are not model
    parameters: a parameter file or a fit cannot set them."""
    for name in names:
        head, _, tail = name.partition(":")
        if name in CONTACT_LAW_PARAMS:
            if scene.contact is None:
                raise InputError(f"parameter {name!r}: the model has no contact points")
        elif head in JOINT_PARAMS:
            joint_param_dofs(model, name)
            if head == "frictionloss" and scene.actuator is None:
                raise InputError(f"parameter {name!r}: the scene has no actuator parameters")
        elif head == "mass" and tail:
            try:
                b = model.topo.body_id(tail)
            except KeyError as e:
                raise InputError(f"parameter {name!r}: {e.args[0]}") from None
            if b == 0:
                raise InputError(f"parameter {name!r}: the world body has no mass")
        elif head in ACTUATOR_GAINS and tail:
            actuator_gain_target(model, name)
        else:
            raise InputError(f"unknown parameter {name!r} (known: "
                             f"{', '.join(CONTACT_LAW_PARAMS + JOINT_PARAMS)}, NAME:JOINT, "
                             f"mass:BODY, kp:ACTUATOR, kv:ACTUATOR)")


def value_of(model: Model, scene, name: str) -> float:
    """The current value of model parameter ``name`` (:func:`check_model_names`' names) in
    ``model``/``scene``: a contact value's mean over the points, a joint parameter's mean
    over its dofs, a body's mass (kg), a servo gain."""
    head, _, tail = name.partition(":")
    if head in ACTUATOR_GAINS and tail:
        a = actuator_gain_target(model, name)
        if head == "kp" or model.topo.actuator_kind[a] == "velocity":
            return float(np.asarray(model.actuator_gain)[a])
        return float(-np.asarray(model.actuator_bias)[a, 2])
    if name in CONTACT_LAW_PARAMS:
        return float(np.mean(np.asarray(getattr(scene.contact, name))))
    if head in JOINT_PARAMS:
        dofs = joint_param_dofs(model, name)
        leaf = {"armature": model.dof_armature, "joint_damping": model.dof_damping,
                "frictionloss": None if scene.actuator is None else scene.actuator.coulomb}[head]
        return float(np.mean(np.asarray(leaf)[dofs]))
    return float(np.asarray(model.body_mass)[model.topo.body_id(tail)])


def known(name: str) -> bool:
    """Whether :func:`apply` sets parameter ``name`` (a model parameter or a perturbation;
    bodies, joints and actuators are not checked)."""
    head, _, tail = name.partition(":")
    return (name in CONTACT_LAW_PARAMS or name in PERTURBATIONS or head in JOINT_PARAMS
            or (head in ("mass", "mass_scale") + ACTUATOR_GAINS and bool(tail)))


# ------------------------------------------------------------------------------------------
# setting them
# ------------------------------------------------------------------------------------------


def one_shove(body: int, duration: float, dtype) -> Shove:
    """A scene's single shove (:class:`jaxsim.types.Shove`) on body index ``body``'s origin,
    of zero force at t = 0 for ``duration`` s (``dtype`` leaves): :func:`apply`'s shove
    names then set its force and start."""
    return Shove(body=jnp.asarray([body], jnp.int32), force=jnp.zeros((1, 3), dtype),
                 point=jnp.zeros((1, 3), dtype), start=jnp.zeros((1,), dtype),
                 duration=jnp.full((1,), duration, dtype))


def block_terrain(terrain, heights):
    """``terrain`` (:class:`jaxsim.types.Terrain`) with its world boxes spanning z ∈
    [−:data:`BLOCK_BASE`, h] (world, m) at top heights ``heights`` (NB,) m; traceable in
    ``heights``."""
    centre = terrain.box_center.at[:, 2].set(0.5 * (heights - BLOCK_BASE))
    half = terrain.box_half.at[:, 2].set(0.5 * (heights + BLOCK_BASE))
    return terrain.replace(box_center=centre, box_half=half)


def apply(model: Model, scene, values: dict, robot_bodies=None):
    """``(model, scene)`` with parameters set by name (``scene`` a
    :class:`jaxsim.integrate.Scene`; values may be traced: the result is differentiable in
    them and needs no recompilation):

    * contact law (:data:`CONTACT_LAW_PARAMS`): the value for every contact point;
    * joints (:data:`JOINT_PARAMS`, ``NAME`` or ``NAME:JOINT``): the value on every hinge
      and slide dof, or on the named joint's dofs;
    * ``mass:BODY``: the body's mass (kg), its inertia tensor scaled by the same factor
      (the body's shape and density distribution stay; its CoM stays);
    * ``kp:ACTUATOR``, ``kv:ACTUATOR``: servo gains (:data:`ACTUATOR_GAINS`);
    * the perturbations of :data:`PERTURBATIONS`: mass factors (``mass_scale`` on
      ``robot_bodies``, default every body but the world), ``stiffness_scale``, ``slope``,
      ``block_heights`` (:func:`block_terrain`) and the scene's shove (``scene.shoves``,
      one shove: :func:`one_shove`).

    Set values come before factors: the mass factors multiply a ``mass:BODY`` mass
    (``body_mass_scale``, then ``mass_scale``, then each ``mass_scale:BODY``), and
    ``stiffness_scale`` a ``stiffness`` value. Model parameter names are checked by
    :func:`check_model_names`; an unknown name raises ``InputError``."""
    contact_changes, armature, damping, coulomb = {}, model.dof_armature, model.dof_damping, None
    mass, inertia = model.body_mass, model.body_inertia
    gain, bias = model.actuator_gain, model.actuator_bias
    terrain, shove_changes = scene.terrain, {}
    for name, value in values.items():
        head, _, tail = name.partition(":")
        if name in CONTACT_LAW_PARAMS:
            old = getattr(scene.contact, name)
            contact_changes[name] = jnp.broadcast_to(jnp.asarray(value, jnp.result_type(old)),
                                                     jnp.shape(old))
        elif head in JOINT_PARAMS:
            dofs = joint_param_dofs(model, name)
            if head == "armature":
                armature = jnp.asarray(armature).at[dofs].set(value)
            elif head == "joint_damping":
                damping = jnp.asarray(damping).at[dofs].set(value)
            else:
                coulomb = jnp.asarray(scene.actuator.coulomb if coulomb is None else coulomb
                                      ).at[dofs].set(value)
        elif head == "mass" and tail:
            b = model.topo.body_id(tail)
            ratio = value / jnp.asarray(model.body_mass)[b]
            mass = jnp.asarray(mass).at[b].set(value)
            inertia = jnp.asarray(inertia).at[b].multiply(ratio)
        elif head in ACTUATOR_GAINS and tail:
            a = actuator_gain_target(model, name)
            if head == "kp" or model.topo.actuator_kind[a] == "velocity":
                gain = jnp.asarray(gain).at[a].set(value)
            bias = jnp.asarray(bias).at[a, 1 if head == "kp" else 2].set(-value)
        elif name == "slope":
            n0 = jnp.stack([-jnp.sin(value), 0.0 * value, jnp.cos(value)])
            terrain = terrain.replace(normal=terrain.normal.at[0].set(
                n0.astype(terrain.normal.dtype)))
        elif name == "block_heights":
            terrain = block_terrain(terrain, value)
        elif name == "shove_force_world":
            shove_changes["force"] = jnp.reshape(value, (1, 3))
        elif name == "shove_time":
            shove_changes["start"] = jnp.reshape(value, (1,))
        elif not (name in ("body_mass_scale", "mass_scale", "stiffness_scale",
                           "shove_force", "shove_direction")
                  or (head == "mass_scale" and tail)):
            raise InputError(f"unknown parameter {name!r}")
    scale = _mass_scale(model, values, robot_bodies)
    if scale is not None:
        mass, inertia = mass * scale, inertia * scale[:, None, None]
    if ("shove_force" in values) != ("shove_direction" in values):
        raise InputError("parameters 'shove_force' and 'shove_direction' go together")
    if "shove_force" in values:
        if "shove_force_world" in values:
            raise InputError("parameters 'shove_force' and 'shove_force_world' both set the "
                             "shove's force")
        mag, ang = values["shove_force"], values["shove_direction"]
        shove_changes["force"] = jnp.stack([mag * jnp.cos(ang), mag * jnp.sin(ang),
                                            0.0 * mag])[None]
    if "stiffness_scale" in values:
        contact_changes["stiffness"] = (contact_changes.get("stiffness", scene.contact.stiffness)
                                        * values["stiffness_scale"])
    model = model.replace(dof_armature=armature, dof_damping=damping, body_mass=mass,
                          body_inertia=inertia, actuator_gain=gain, actuator_bias=bias)
    if contact_changes:
        scene = scene.replace(contact=scene.contact.replace(**contact_changes))
    if coulomb is not None:
        scene = scene.replace(actuator=scene.actuator.replace(coulomb=coulomb))
    if terrain is not scene.terrain:
        scene = scene.replace(terrain=terrain)
    if shove_changes:
        sh = scene.shoves
        if sh is None:
            raise InputError("shove parameters: the scene has no shove (one_shove adds one)")
        scene = scene.replace(shoves=sh.replace(**{
            k: v.astype(getattr(sh, k).dtype) for k, v in shove_changes.items()}))
    return model, scene


def _mass_scale(model: Model, values: dict, robot_bodies):
    """(nbody,) factor on each body's mass and inertia from :func:`apply`'s mass factors
    (``body_mass_scale``, then ``mass_scale`` on ``robot_bodies``, then each
    ``mass_scale:BODY`` in ``values``' order), or None when there are none."""
    names = [n for n in values if n.partition(":")[0] == "mass_scale"]
    if "body_mass_scale" not in values and not names:
        return None
    if "body_mass_scale" in values:
        scale = jnp.asarray(values["body_mass_scale"])
    else:
        scale = jnp.ones(model.topo.nbody, model.body_mass.dtype)
    if "mass_scale" in values:
        robot = np.zeros(model.topo.nbody, bool)
        robot[list(range(1, model.topo.nbody) if robot_bodies is None else robot_bodies)] = True
        scale = jnp.where(robot, scale * values["mass_scale"], scale)
    for n in names:
        if n != "mass_scale":
            scale = scale.at[model.topo.body_id(n.partition(":")[2])].multiply(values[n])
    return scale
