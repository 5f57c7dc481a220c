"""Model loading: MJCF, URDF or the built-in humanoid, through MuJoCo's own compiler.

Every model is parsed into a ``mujoco.MjSpec``, adjusted there (URDF mesh URIs, URDF free base,
absolute asset paths) and compiled by ``spec.compile()``. The result is a :class:`LoadedModel`
holding the compiled ``mujoco.MjModel`` and the MJCF text of that model, so a run file can carry
its model and be re-loaded with :func:`load_mjmodel_from_xml_string`.

Choices for URDF (MuJoCo's URDF importer defaults differ):

* ``fusestatic = False``: every URDF link with a joint, mass, geometry or child links stays a
  MuJoCo body with its own name and frame. MuJoCo's URDF default (``True``) welds jointless links
  into their parents, which loses their frames and -- before a free joint exists -- merges the
  root link into the world (iCub: 27.97 kg instead of 33.06 kg).
* Frame-only links (no joint, no mass, no geometry, no children: sensor, skin and sole frames,
  174 of iCub's 213 links) become sites of the same name and pose on their parent body. They carry
  no dynamics but would make the tree 5x larger (iCub: 214 bodies instead of 40), which every
  per-body computation pays for (MJX compiles iCub in ~26 s instead of ~15 s).
* ``inertiafromgeom = False``: the URDF ``<inertial>`` values are used as given (zero mass for
  links without one), never recomputed from collision geometry. The file's own
  ``<mujoco><compiler .../></mujoco>`` settings (``balanceinertia``, ``boundmass``,
  ``boundinertia``) are honoured.
* A free joint named ``root`` is added to the root link in the spec before compiling (unless
  ``fixed_base``, or the root link is named ``world``: the URDF way of fixing a robot to the
  world); adding one after compiling fails in MuJoCo.
* ``package://`` / ``model://`` / ``file://`` mesh URIs are resolved offline with
  ``resolve_robotics_uri_py`` (``ROS_PACKAGE_PATH`` and the other ROS / Gazebo variables, the
  Python prefixes, and ``package_dirs``: ``package://NAME/x.stl`` is ``DIR/NAME/x.stl``).

Missing assets (both formats): meshes that cannot be found (or that MuJoCo cannot read) are
dropped with their geoms, with one warning. The rigid-body dynamics do not depend on them
(a body that takes its inertia from such a mesh is refused), but contact does: the warning
names every body that loses collision geometry (``all`` of it, or how many of its collision
geoms), and with ``require_contact`` a lost collision geom is an error
(:attr:`LoadedModel.contact_lost`). Visual-only meshes (contype = conaffinity = 0, in no
``<pair>``) are dropped silently apart from that warning. Texture files that are missing are
dropped too (the materials using them lose that texture): they only colour the viewer.

Degenerate inertias (both formats), which MuJoCo's compiler refuses as written and
Pinocchio accepts: dummy links of 1e-6 kg or none, zero inertia tensors, tensors whose
eigenvalues are negative by rounding, principal moments violating the triangle inequality
by rounding. With ``repair_inertia`` (the default) a tensor negative only by rounding is
rotated to its principal axes with those eigenvalues set to 0, and, where MuJoCo still
refuses the model, its own remedies apply for every setting the file leaves at MuJoCo's
default: ``balanceinertia`` and the bounds :data:`REPAIR_BOUNDMASS`,
:data:`REPAIR_BOUNDINERTIA`. One warning names each link that changed and how
(:attr:`LoadedModel.repaired`). A tensor that is negative beyond rounding is refused, except
on a dummy link (mass below :data:`REPAIR_BOUNDMASS`: a frame placeholder whose tensor is
noise), where it is repaired the same way.

Joint couplings (a URDF's ``<mimic>``, MuJoCo's ``<equality><joint>``) are held exactly
(:mod:`jaxsim.coupling`), and so are the loop closures ``<equality><connect>``, ``<weld>``
and ``<tendon>`` on fixed tendons (:mod:`jaxsim.equality`); flex and distance equalities are
refused by name. An equality that starts inactive (``active="false"``) is off, as in
MuJoCo until a program switches it on, and is not simulated.

State layout is MuJoCo's: ``qpos`` = [base position (world, m), base quaternion wxyz, joints],
``qvel`` = [base linear velocity (world, m/s), base angular velocity (local, rad/s), joints].
"""

from __future__ import annotations

import ctypes
import dataclasses
import os
import warnings
from pathlib import Path

import mujoco
import numpy as np
from resolve_robotics_uri_py import resolve_robotics_uri

from jaxsim.errors import InputError

BUILTIN_MODELS = {"humanoid": Path(__file__).resolve().parents[1] / "assets" / "humanoid.xml"}

REPAIR_BOUNDMASS = 1e-4
"""Least body mass (kg) of a repaired model (MuJoCo's ``boundmass``): 0.1 g."""
REPAIR_BOUNDINERTIA = 1e-9
"""Least principal moment (kg m²) of a repaired model (MuJoCo's ``boundinertia``): a
0.1 g sphere of 5 mm radius."""
ROUNDING_EIGENVALUE = 1e-9
"""A negative eigenvalue of an inertia tensor is rounding (clipped to 0 by a repair) when
its magnitude is below this (kg m²) or 1e-6 of the largest one."""

_MESH_EXTENSIONS = {".stl", ".obj", ".msh"}
_URI_SCHEMES = ("package://", "model://", "file://")


class ModelError(InputError):
    """A model that cannot be loaded or uses something jaxsim does not model (one-line message)."""


@dataclasses.dataclass(frozen=True, eq=False)
class LoadedModel:
    """A compiled model and where it came from.

    Attributes:
      mjmodel: the compiled ``mujoco.MjModel`` (SI units: m, kg, s, rad).
      xml: MJCF text of the compiled model (``spec.to_xml()``); asset paths in it are absolute.
      source: the file the model was read from, or ``"<string>"``.
      kind: ``"mjcf"``, ``"urdf"`` or ``"builtin"``.
      repaired: names of the bodies whose mass or inertia the inertia repair changed (see
        the module docstring), in body order.
      contact_lost: names of the bodies that lost collision geoms with a missing mesh.
      mesh_points: contact points per collision mesh that scenes built from this model use
        (:data:`jaxsim.contact.MESH_POINTS` unless the loader was told otherwise).
    """

    mjmodel: mujoco.MjModel
    xml: str
    source: str
    kind: str
    repaired: tuple[str, ...] = ()
    contact_lost: tuple[str, ...] = ()
    mesh_points: int | None = None


def load_mjmodel(source: str, fixed_base: bool = False, *, package_dirs=(),
                 repair_inertia: bool = True, floor: float | None = None,
                 require_contact: bool = False, mesh_points: int | None = None) -> LoadedModel:
    """Load and compile a model from a path to ``.xml`` (MJCF) / ``.urdf``, or ``"humanoid"``.

    Args:
      source: file path, or the name of a built-in model (``"humanoid"`` is
        ``<repo>/assets/humanoid.xml``).
      fixed_base: weld the base to the world. URDF: no free joint is added to the root link.
        MJCF: the free joint of the first free-floating body is removed, so that body is welded
        at its model pose; other free bodies stay free.
      package_dirs: folders searched for ``package://NAME/...`` mesh URIs (URDF), before the
        environment's ROS / Gazebo paths.
      repair_inertia: repair degenerate inertias (module docstring); False: MuJoCo's
        compiler error is raised as is.
      floor: add a ground plane (geom ``floor``, normal +z) at this world height (m).
      require_contact: refuse (``ModelError``) a model whose collision mesh is missing
        instead of loading it without (module docstring).
      mesh_points: contact points per collision mesh (:attr:`LoadedModel.mesh_points`);
        ``None``: :data:`jaxsim.contact.MESH_POINTS`. Must be >= 1.

    Returns:
      The :class:`LoadedModel`.

    Raises:
      ModelError: missing or unreadable file, malformed XML, a model MuJoCo refuses to compile,
        or an element jaxsim does not model (spatial tendons, fixed tendons with friction,
        armature, nonlinear or plastic springs or an actuator force range, equality
        constraints other than joint couplings (:mod:`jaxsim.coupling`) and connect, weld
        and fixed-tendon equalities (:mod:`jaxsim.equality`), joints following
        two joints, flexes, mocap bodies, actuators other than joint or tendon ones with
        fixed gain, no or affine bias and no, integrator or filter dynamics (muscles and
        user dynamics, gains and biases are refused), gravity compensation, plugins, fluid
        forces). The
        message names the file and the element.
    """
    if source in BUILTIN_MODELS:
        path, kind = BUILTIN_MODELS[source], "builtin"
        if not path.is_file():
            raise ModelError(f"built-in model '{source}' is missing: {path} not found")
    else:
        path = Path(source)
        suffix = path.suffix.lower()
        if suffix not in (".xml", ".urdf"):
            raise ModelError(
                f"{source}: unsupported model file type '{path.suffix}' "
                "(expected .xml for MJCF, .urdf, or a built-in name: "
                f"{', '.join(sorted(BUILTIN_MODELS))})"
            )
        if not path.is_file():
            raise ModelError(f"model file not found: {source}")
        kind = "urdf" if suffix == ".urdf" else "mjcf"
    try:
        spec = mujoco.MjSpec.from_file(str(path.absolute()))
    except ValueError as e:
        raise ModelError(f"{path}: malformed model file: {_one_line(e)}") from None
    if mesh_points is not None and (int(mesh_points) != mesh_points or mesh_points < 1):
        raise ModelError(f"mesh points per mesh must be an integer >= 1, got {mesh_points}")
    if kind == "urdf":
        _prepare_urdf(spec, fixed_base or _urdf_root_is_world(path),
                      [str(d) for d in package_dirs])
    lost = _prepare_assets(spec, str(path), require_contact)
    if kind != "urdf" and fixed_base:
        _remove_first_free_joint(spec, str(path))
    if floor is not None:
        _add_floor(spec, float(floor), str(path))
    loaded = _compile(spec, str(path), kind, repair_inertia)
    return dataclasses.replace(loaded, contact_lost=lost,
                               mesh_points=None if mesh_points is None else int(mesh_points))


def keyframe_qpos(mjm: mujoco.MjModel) -> np.ndarray:
    """The model's start pose (nq,): the first keyframe's ``qpos``, else ``qpos0`` (MuJoCo
    layout: positions in m, hinge angles in rad, free-joint quaternions wxyz), as a fresh
    float64 copy."""
    return np.array(mjm.key_qpos[0] if mjm.nkey else mjm.qpos0, np.float64)


def load_mjmodel_from_xml_string(xml: str) -> LoadedModel:
    """Load and compile MJCF text, e.g. the ``model_xml`` stored in a run file.

    Relative asset paths are taken relative to the current directory. Missing mesh and
    texture files are dropped as by :func:`load_mjmodel` (one warning naming the bodies that
    lose collision geometry).

    Raises:
      ModelError: as :func:`load_mjmodel`, with ``<string>`` as the file name.
    """
    try:
        spec = mujoco.MjSpec.from_string(xml)
    except ValueError as e:
        raise ModelError(f"<string>: malformed model: {_one_line(e)}") from None
    lost = _prepare_assets(spec, "<string>", False)
    return dataclasses.replace(_compile(spec, "<string>", "mjcf"), contact_lost=lost)


def _one_line(err: Exception) -> str:
    return " ".join(str(err).split())


def _prepare_urdf(spec: mujoco.MjSpec, fixed_base: bool, package_dirs: list[str]) -> None:
    """URDF adjustments in the spec before compiling (see the module docstring)."""
    spec.compiler.fusestatic = False
    spec.compiler.inertiafromgeom = mujoco.mjtInertiaFromGeom.mjINERTIAFROMGEOM_FALSE
    for mesh in spec.meshes:
        if mesh.file.startswith(_URI_SCHEMES):
            try:
                mesh.file = str(resolve_robotics_uri(mesh.file, package_dirs=package_dirs))
            except FileNotFoundError:
                pass  # left unresolved; dropped below with the other unreadable meshes
    for body in reversed(spec.bodies[1:]):  # children before parents
        if not (body.joints or body.bodies or body.geoms or body.sites or body.mass):
            body.parent.add_site(name=body.name, pos=body.pos, quat=body.quat)
            spec.delete(body)
    if not fixed_base:
        for body in spec.worldbody.bodies:
            if not body.joints:
                body.add_freejoint(name="root")


def _urdf_root_is_world(path: Path) -> bool:
    """Whether the URDF's root link is named ``world`` (the URDF way of fixing a robot to the
    world: MuJoCo merges that link into its world body, so the model has a fixed base)."""
    import xml.etree.ElementTree as ET

    try:
        root = ET.parse(path).getroot()
    except ET.ParseError:
        return False
    children = {c.get("link") for c in root.iter("child")}
    roots = [link.get("name") for link in root.findall("link") if link.get("name") not in children]
    return roots == ["world"]


def _remove_first_free_joint(spec: mujoco.MjSpec, source: str) -> None:
    """Delete the first free joint, and its coordinates from every keyframe (the spec's
    assets already prepared by :func:`_prepare_assets`: it is compiled once here)."""
    free = [j for j in spec.joints if j.type == mujoco.mjtJoint.mjJNT_FREE]
    if not free:
        return
    mjm = _compile_spec(spec, source)
    qadr, vadr = mjm.jnt_qposadr[free[0].id], mjm.jnt_dofadr[free[0].id]
    spec.delete(free[0])
    for key in spec.keys:
        if len(key.qpos) == mjm.nq:
            key.qpos = [*key.qpos[:qadr], *key.qpos[qadr + 7 :]]
        if len(key.qvel) == mjm.nv:
            key.qvel = [*key.qvel[:vadr], *key.qvel[vadr + 6 :]]


def _asset_path(spec: mujoco.MjSpec, file: str, subdir: str) -> Path:
    """Absolute path of an asset file as MuJoCo would look it up (model dir / asset dir / file)."""
    p = Path(file)
    if p.is_absolute():
        return p
    return (Path(spec.modelfiledir or os.getcwd()) / subdir / p).absolute()


def _absolutize_assets(spec: mujoco.MjSpec) -> None:
    """Rewrite mesh, height-field, skin and texture file names as absolute paths.

    This makes ``spec.to_xml()`` loadable from anywhere (e.g. from a run file).
    """
    for group, subdir in (
        (spec.meshes, spec.compiler.meshdir),
        (spec.hfields, spec.compiler.meshdir),
        (spec.skins, spec.compiler.meshdir),
        (spec.textures, spec.compiler.texturedir),
    ):
        for asset in group:
            if asset.file and not asset.file.startswith(_URI_SCHEMES):
                asset.file = str(_asset_path(spec, asset.file, subdir))
    spec.compiler.meshdir = ""
    spec.compiler.texturedir = ""


def _prepare_assets(spec: mujoco.MjSpec, source: str, require_contact: bool) -> tuple[str, ...]:
    """Absolute asset paths, then missing meshes and textures dropped (module docstring).
    Returns the names of the bodies that lost collision geoms."""
    _absolutize_assets(spec)
    lost = _drop_unreadable_meshes(spec, source, require_contact)
    _drop_missing_textures(spec)
    return lost


def _drop_missing_textures(spec: mujoco.MjSpec) -> None:
    """Delete textures whose file is missing, and their use by materials."""
    bad = {t.name for t in spec.textures if t.file and not Path(t.file).is_file()}
    if not bad:
        return
    for mat in spec.materials:
        mat.textures = ["" if name in bad else name for name in mat.textures]
    for t in [t for t in spec.textures if t.name in bad]:
        spec.delete(t)


def _geom_is_collision(spec: mujoco.MjSpec, geom) -> bool:
    """Whether MuJoCo could collide a spec geom: contype or conaffinity non-zero, or a
    geom of an explicit ``<pair>``."""
    paired = {p.geomname1 for p in spec.pairs} | {p.geomname2 for p in spec.pairs}
    return bool(geom.contype or geom.conaffinity) or (bool(geom.name) and geom.name in paired)


def _drop_unreadable_meshes(spec: mujoco.MjSpec, source: str,
                            require_contact: bool = False) -> tuple[str, ...]:
    """Drop meshes that cannot be read, with their geoms (module docstring); returns the
    names of the bodies that lost collision geoms."""
    bad = [
        m
        for m in spec.meshes
        if m.file
        and (
            m.file.startswith(_URI_SCHEMES)
            or Path(m.file).suffix.lower() not in _MESH_EXTENSIONS
            or not Path(m.file).is_file()
        )
    ]
    if not bad:
        return ()
    files = {m.name: m.file for m in bad}
    geoms = [g for g in spec.geoms if g.type == mujoco.mjtGeom.mjGEOM_MESH and g.meshname in files]
    fromgeom = spec.compiler.inertiafromgeom
    for g in geoms:
        body = g.parent
        uses_geom_inertia = fromgeom == mujoco.mjtInertiaFromGeom.mjINERTIAFROMGEOM_TRUE or (
            fromgeom == mujoco.mjtInertiaFromGeom.mjINERTIAFROMGEOM_AUTO
            and not body.explicitinertial
        )
        if uses_geom_inertia:
            raise ModelError(
                f"{source}: mesh '{g.meshname}' ({files[g.meshname]}) cannot be read and "
                f"body '{body.name}' takes its inertia from it"
            )
    # bodies losing collision geometry: how many of their collision geoms go
    losing: dict[str, tuple[int, int]] = {}
    for g in geoms:
        if not _geom_is_collision(spec, g):
            continue
        body = g.parent
        if any(s.name.startswith("contact") for s in body.sites):
            continue  # its contact* sites replace its geoms' points
        name = body.name or f"body of mesh '{g.meshname}'"
        if name not in losing:
            losing[name] = (0, sum(1 for o in body.geoms if _geom_is_collision(spec, o)))
        losing[name] = (losing[name][0] + 1, losing[name][1])
    if losing and require_contact:
        name, (n, _) = next(iter(losing.items()))
        raise ModelError(f"{source}: body '{name}' loses {n} collision geom(s) with the "
                         f"missing mesh file(s) (e.g. {bad[0].file}); a collision mesh is "
                         "required (--require-contact)")
    for g in geoms:
        spec.delete(g)
    for m in bad:
        spec.delete(m)

    def what(n, total):
        return "all its collision geometry: no contact" if n == total else (
            f"{n} of its {total} collision geoms")

    if losing:
        effect = ("collision geometry lost by " + "; ".join(
            f"'{b}' ({what(n, t)})" for b, (n, t) in losing.items())
            + " (--require-contact refuses this)")
    else:
        effect = "all of them visual only: contact and dynamics unaffected"
    warnings.warn(
        f"{source}: {len(bad)} mesh file(s) not found or unreadable (e.g. {bad[0].file}); "
        f"loaded without them ({len(geoms)} mesh geoms dropped; {effect})",
        stacklevel=4,
    )
    return tuple(losing)


def _compile_spec(spec: mujoco.MjSpec, source: str) -> mujoco.MjModel:
    try:
        return spec.compile()
    except ValueError as e:
        raise ModelError(f"{source}: MuJoCo cannot compile the model: {_one_line(e)}") from None


def _compile(spec: mujoco.MjSpec, source: str, kind: str,
             repair_inertia: bool = False) -> LoadedModel:
    if repair_inertia:
        mjm, repaired = _compile_repairing_inertia(spec, source)
    else:
        mjm, repaired = _compile_spec(spec, source), ()
    _check_supported(mjm, source, kind)
    return LoadedModel(mjmodel=mjm, xml=_to_xml_full_precision(spec), source=source, kind=kind,
                       repaired=repaired)


def _add_floor(spec: mujoco.MjSpec, height: float, source: str) -> None:
    """A ground plane ``floor`` (normal +z, at world height ``height`` m) in the world body."""
    if any(g.name == "floor" for g in spec.geoms):
        raise ModelError(f"{source}: the model already has a geom named 'floor'")
    spec.worldbody.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0, 0, 1],
                            pos=[0, 0, height], rgba=[0.8, 0.8, 0.8, 1])


def _principal(body) -> tuple[np.ndarray, np.ndarray]:
    """A spec body's declared principal moments (3,) kg m² (ascending) and the rotation
    (3, 3) from its principal axes to its inertial frame."""
    full = np.asarray(body.fullinertia, float)
    if np.all(np.isfinite(full)):
        a, b, c, ab, ac, bc = full
        return np.linalg.eigh(np.array([[a, ab, ac], [ab, b, bc], [ac, bc, c]]))
    order = np.argsort(body.inertia)
    return np.asarray(body.inertia, float)[order], np.eye(3)[:, order]


def _clip_rounding_eigenvalues(spec: mujoco.MjSpec, source: str) -> dict:
    """Rotate each full inertia tensor with an eigenvalue ≤ 0 to its principal axes, with
    the eigenvalues that are negative by rounding set to 0. Returns {body name: principal
    moments before}; a tensor negative beyond rounding is refused unless its body is a
    dummy link (mass below :data:`REPAIR_BOUNDMASS`)."""
    changed = {}
    for body in spec.bodies[1:]:
        full = np.asarray(body.fullinertia, float)
        if not (body.explicitinertial and np.all(np.isfinite(full))):
            continue
        lam, axes = _principal(body)
        if lam[0] > 0:
            continue
        rounding = lam[0] >= -max(ROUNDING_EIGENVALUE, 1e-6 * abs(lam[-1]))
        if not rounding and body.mass >= REPAIR_BOUNDMASS:
            raise ModelError(f"{source}: body '{body.name}' has an inertia tensor with a "
                             f"negative principal moment ({lam[0]:.3g} kg m^2)")
        if np.linalg.det(axes) < 0:
            axes[:, 0] = -axes[:, 0]
        q_axes = np.zeros(4)
        mujoco.mju_mat2Quat(q_axes, axes.ravel())
        q = np.zeros(4)
        mujoco.mju_mulQuat(q, np.asarray(body.iquat, float), q_axes)
        body.fullinertia = [np.nan] * 6
        body.inertia = np.maximum(lam, 0.0)
        body.iquat = q
        changed[body.name] = lam
    return changed


def _compile_repairing_inertia(spec: mujoco.MjSpec, source: str):
    """Compile with the inertia repair of the module docstring; (model, repaired names)."""
    no_geom_inertia = (spec.compiler.inertiafromgeom
                       == mujoco.mjtInertiaFromGeom.mjINERTIAFROMGEOM_FALSE)
    declared = {b.name: (float(b.mass), _principal(b)[0]) if b.explicitinertial
                else (0.0, np.zeros(3))  # no <inertial>: massless as written
                for b in spec.bodies[1:] if b.explicitinertial or no_geom_inertia}
    clipped = _clip_rounding_eigenvalues(spec, source)
    remedies = []
    try:
        mjm = spec.compile()
    except ValueError as e:
        if "inertia" not in str(e) and "mass" not in str(e):
            raise ModelError(f"{source}: MuJoCo cannot compile the model: {_one_line(e)}") \
                from None
        c = spec.compiler
        if not c.balanceinertia:
            c.balanceinertia = True
            remedies.append("balanceinertia")
        if c.boundmass == 0:
            c.boundmass = REPAIR_BOUNDMASS
            remedies.append(f"boundmass {REPAIR_BOUNDMASS:g} kg")
        if c.boundinertia == 0:
            c.boundinertia = REPAIR_BOUNDINERTIA
            remedies.append(f"boundinertia {REPAIR_BOUNDINERTIA:g} kg m^2")
        mjm = _compile_spec(spec, source)
    notes = []
    for b in range(1, mjm.nbody):
        name = mjm.body(b).name
        if name not in declared:
            continue
        mass, lam = declared[name]
        new_lam = np.sort(mjm.body_inertia[b])
        what = []
        if not np.isclose(mjm.body_mass[b], mass, rtol=1e-12, atol=0):
            what.append(f"mass {mass:.3g} -> {mjm.body_mass[b]:.3g} kg")
        if name in clipped or not np.allclose(new_lam, lam, rtol=1e-9, atol=1e-300):
            what.append(f"principal inertia {np.array2string(lam, precision=3)} -> "
                        f"{np.array2string(new_lam, precision=3)} kg m^2")
        if what:
            notes.append((name, ", ".join(what)))
    if notes:
        how = "; ".join(["negative eigenvalues set to 0"] * bool(clipped)
                        + remedies)
        warnings.warn(f"{source}: degenerate inertias repaired ({how}) on {len(notes)} "
                      f"body(ies): " + "; ".join(f"'{n}' {w}" for n, w in notes)
                      + " (jaxsim check compares the repaired model)", stacklevel=4)
    return mjm, tuple(n for n, _ in notes)


def _to_xml_full_precision(spec: mujoco.MjSpec) -> str:
    """``spec.to_xml()`` with 17 significant digits, so the XML re-compiles to the same model.

    MuJoCo writes 6 significant digits by default, which moves compiled inertias, quaternions and
    keyframes by ~1e-6 (relative). MuJoCo 4.0 has a private, exported switch for its number
    format (``_mjPRIVATE__set_xml_precision(int)``, used by its own tests); other versions
    changed that signature, so there the default precision is kept.
    """
    libraries = sorted(Path(mujoco.__file__).parent.glob("libmujoco*"))
    if not mujoco.__version__.startswith("4.0.") or not libraries:
        return spec.to_xml()
    lib = ctypes.CDLL(str(libraries[0]))
    get, set_ = lib._mjPRIVATE__get_xml_precision, lib._mjPRIVATE__set_xml_precision
    get.restype, get.argtypes = ctypes.c_int, []
    set_.restype, set_.argtypes = None, [ctypes.c_int]
    previous = get()
    set_(17)
    try:
        return spec.to_xml()
    finally:
        set_(previous)


def _name(mjm: mujoco.MjModel, obj: mujoco.mjtObj, i: int) -> str:
    name = mujoco.mj_id2name(mjm, obj, i)
    return f"'{name}'" if name else f"#{i}"


def _enum_name(enum, value: int) -> str:
    """``mjtDyn(1)`` -> ``'integrator'``."""
    return enum(int(value)).name.split("_", 1)[1].lower()


_UNSUPPORTED_TENDON_PROPERTIES = {
    "frictionloss": lambda m, i: m.tendon_frictionloss[i] != 0,
    "armature": lambda m, i: m.tendon_armature[i] != 0,
    "nonlinear stiffness": lambda m, i: np.any(m.tendon_stiffnesspoly[i] != 0),
    "nonlinear damping": lambda m, i: np.any(m.tendon_dampingpoly[i] != 0),
    "springyield": lambda m, i: m.tendon_springyield[i] != 0 or m.tendon_plasticadr[i] >= 0,
    "actuatorfrcrange": lambda m, i: bool(m.tendon_actfrclimited[i]),
}
"""What jaxsim does not model of a fixed tendon, as the file's attribute (or its effect)
names it: its test on the compiled model (``MjModel``, tendon index)."""


def _unsupported(mjm: mujoco.MjModel, kind: str = "mjcf") -> list[str]:
    """Descriptions of every element of a compiled model that jaxsim's dynamics do not model,
    named as the file writes them (``kind``: ``"urdf"`` or an MJCF kind)."""
    found = []
    for i in range(mjm.ntendon):
        adr, num = mjm.tendon_adr[i], mjm.tendon_num[i]
        fixed = all(mjm.wrap_type[adr : adr + num] == mujoco.mjtWrap.mjWRAP_JOINT)
        tendon = (f"<tendon><{'fixed' if fixed else 'spatial'}> "
                  f"{_name(mjm, mujoco.mjtObj.mjOBJ_TENDON, i)}")
        if not fixed:
            found.append(f"{tendon}: spatial tendons are not supported")
            continue
        for what, present in _UNSUPPORTED_TENDON_PROPERTIES.items():
            if present(mjm, i):
                found.append(f"{tendon} ({what}): fixed tendons are supported with stiffness, "
                             "damping, springlength and limits only")
    found += _unsupported_couplings(mjm, kind)
    for i in range(mjm.neq):
        eq_type = int(mjm.eq_type[i])
        element = (f"<equality><{_enum_name(mujoco.mjtEq, eq_type)}> "
                   f"{_name(mjm, mujoco.mjtObj.mjOBJ_EQUALITY, i)}")
        if eq_type in (mujoco.mjtEq.mjEQ_JOINT, mujoco.mjtEq.mjEQ_CONNECT, mujoco.mjtEq.mjEQ_WELD):
            continue
        if eq_type == mujoco.mjtEq.mjEQ_TENDON:
            for t in (int(mjm.eq_obj1id[i]), int(mjm.eq_obj2id[i])):
                adr, num = (mjm.tendon_adr[t], mjm.tendon_num[t]) if t >= 0 else (0, 0)
                if num and not all(mjm.wrap_type[adr : adr + num] == mujoco.mjtWrap.mjWRAP_JOINT):
                    found.append(f"{element} (on spatial tendon "
                                 f"{_name(mjm, mujoco.mjtObj.mjOBJ_TENDON, t)}): tendon "
                                 "equalities are supported on fixed tendons only")
            continue
        found.append(f"{element}: only joint, connect, weld and fixed-tendon equality "
                     "constraints are supported")
    for i in range(mjm.nflex):
        found.append(
            f"flex {_name(mjm, mujoco.mjtObj.mjOBJ_FLEX, i)} (dim {mjm.flex_dim[i]}): "
            "deformables are not supported"
        )
    for b in range(mjm.nbody):
        body = _name(mjm, mujoco.mjtObj.mjOBJ_BODY, b)
        if mjm.body_mocapid[b] >= 0:
            found.append(f"body {body} (type mocap): mocap bodies are not supported")
        if mjm.body_gravcomp[b] != 0:
            found.append(
                f"body {body} (gravcomp {mjm.body_gravcomp[b]:g}): "
                "gravity compensation is not supported"
            )
    found += _unsupported_actuators(mjm)
    if mjm.nplugin:
        found.append(f"plugin ({mjm.nplugin} instance(s)): plugins are not supported")
    if mjm.opt.density or mjm.opt.viscosity:
        found.append(
            f"option density={mjm.opt.density:g} viscosity={mjm.opt.viscosity:g}: "
            "fluid forces are not supported"
        )
    return found


_SUPPORTED_DYNAMICS = (mujoco.mjtDyn.mjDYN_NONE, mujoco.mjtDyn.mjDYN_INTEGRATOR,
                       mujoco.mjtDyn.mjDYN_FILTER, mujoco.mjtDyn.mjDYN_FILTEREXACT)

_UNSUPPORTED_ACTUATOR_PROPERTIES = {
    "damping": lambda m, i: m.actuator_damping[i] != 0,
    "dampingpoly": lambda m, i: np.any(m.actuator_dampingpoly[i] != 0),
    "armature": lambda m, i: m.actuator_armature[i] != 0,
    "delay": lambda m, i: m.actuator_delay[i] != 0 or m.actuator_historyadr[i] >= 0,
    "controls per actuator": lambda m, i: m.actuator_ctrlnum[i] != 1,
    "outputs per actuator": lambda m, i: m.actuator_outnum[i] != 1,
    "actdim": lambda m, i: m.actuator_actnum[i] > 1,
    "group disabled by option actuatorgroupdisable":
        lambda m, i: bool(m.opt.disableactuator & (1 << int(m.actuator_group[i])))
        if 0 <= m.actuator_group[i] < 31 else False,
}
"""What jaxsim does not model of an actuator besides its type, as the file's attribute
names it: its test on the compiled model (``MjModel``, actuator index)."""


def _unsupported_actuators(mjm: mujoco.MjModel) -> list[str]:
    """The actuators :mod:`jaxsim.actuator` cannot run, each named with what is unsupported:
    transmissions other than joint and tendon, activation dynamics other than
    integrator/filter/filterexact (muscle, user, ...), gains other than fixed, biases other
    than none/affine, and the attributes of :data:`_UNSUPPORTED_ACTUATOR_PROPERTIES`."""
    found = []
    supported = ("only joint- and tendon-transmission actuators with fixed gain, no or affine "
                 "bias and no, integrator, filter or filterexact dynamics (motor, position, "
                 "velocity, intvelocity, general) are supported")
    if mjm.nu and mjm.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_ACTUATION:
        found.append('option <flag actuation="disable">: disabled actuation is not supported')
    for i in range(mjm.nu):
        act = f"actuator {_name(mjm, mujoco.mjtObj.mjOBJ_ACTUATOR, i)}"
        trn, dyn = int(mjm.actuator_trntype[i]), int(mjm.actuator_dyntype[i])
        gain, bias = int(mjm.actuator_gaintype[i]), int(mjm.actuator_biastype[i])
        problems = []
        if trn not in (mujoco.mjtTrn.mjTRN_JOINT, mujoco.mjtTrn.mjTRN_TENDON):
            problems.append(f"transmission {_enum_name(mujoco.mjtTrn, trn)}")
        if dyn not in _SUPPORTED_DYNAMICS:
            problems.append(f"activation dynamics {_enum_name(mujoco.mjtDyn, dyn)}")
        if gain != mujoco.mjtGain.mjGAIN_FIXED:
            problems.append(f"gain type {_enum_name(mujoco.mjtGain, gain)}")
        if bias not in (mujoco.mjtBias.mjBIAS_NONE, mujoco.mjtBias.mjBIAS_AFFINE):
            problems.append(f"bias type {_enum_name(mujoco.mjtBias, bias)}")
        problems += [what for what, present in _UNSUPPORTED_ACTUATOR_PROPERTIES.items()
                     if present(mjm, i)]
        if problems:
            found.append(f"{act} ({', '.join(problems)}): {supported}")
    return found


def _unsupported_couplings(mjm: mujoco.MjModel, kind: str) -> list[str]:
    """The joint couplings (active joint equalities, URDF ``<mimic>``) that
    :mod:`jaxsim.coupling` cannot hold: a joint that follows two joints, and cycles."""
    joint = lambda j: _name(mjm, mujoco.mjtObj.mjOBJ_JOINT, j)

    def element(i):
        f, lead = int(mjm.eq_obj1id[i]), int(mjm.eq_obj2id[i])
        if kind == "urdf":
            return f"<mimic> on joint {joint(f)} (follows {joint(lead)})"
        follows = f"follows {joint(lead)}" if lead >= 0 else "held at a constant"
        return (f"<equality><joint> {_name(mjm, mujoco.mjtObj.mjOBJ_EQUALITY, i)} "
                f"(joint {joint(f)} {follows})")

    found, leader_of = [], {}
    for i in range(mjm.neq):
        if int(mjm.eq_type[i]) != mujoco.mjtEq.mjEQ_JOINT or not mjm.eq_active0[i]:
            continue
        f = int(mjm.eq_obj1id[i])
        if f in leader_of:
            found.append(f"{element(i)}: joint {joint(f)} already follows another joint; "
                         "a joint can follow one joint only")
            continue
        leader_of[f] = (int(mjm.eq_obj2id[i]), i)
    for f, (lead, i) in leader_of.items():
        seen = {f}
        while lead in leader_of:
            if lead in seen:
                found.append(f"{element(i)}: the coupled joints form a cycle")
                break
            seen.add(lead)
            lead = leader_of[lead][0]
    return found


def _check_supported(mjm: mujoco.MjModel, source: str, kind: str) -> None:
    found = _unsupported(mjm, kind)
    if found:
        more = f" (and {len(found) - 1} more unsupported element(s))" if len(found) > 1 else ""
        raise ModelError(f"{source}: unsupported element: {found[0]}{more}")
