"""Run files (``RUN.npz``, ``trajectory.npz``): the on-disk record other tools read.

Layout (MuJoCo state layout; a leading batch axis B comes before T when batched):

====================  ==================  ==============================================
key                   shape               meaning
====================  ==================  ==============================================
``schema``            ()                  integer format version (:data:`SCHEMA`)
``model_xml``         ()                  MJCF text of the model that ran (self-contained)
``settings``          ()                  optional: how the run was made, JSON
                                          (:func:`jaxsim.settings.record`)
``time``              (T,)                s, float64, exact: start + step index × dt
``qpos``/``qvel``     (T, nq)/(T, nv)     MuJoCo layout
``ctrl``              (T, nu)             optional: actuator commands held from each sample
                                          to the next
``act``               (T, na)             optional: actuator activations (MuJoCo ``act``)
``com``               (T, 3)              whole-body CoM, m, world
``momentum``          (T, 6)              linear (kg m/s) then angular about the origin
``energy``            (T,)                kinetic + gravitational potential, J
``contact_force``     (T, P, 3)           N, world, on the robot's point
``contact_pos``       (T, P, 3)           m, world, contact location
``max_penetration``   (T,)                optional: the deepest contact point, m (>= 0)
``diverged``          () or (B,)          bool
``first_bad_step``    () or (B,)          physics step of divergence, -1 if none
``diverged_reason``   () or (B,)          optional: why (``jaxsim.divergence.DIVERGED_REASONS``)
walking runs add ``zmp`` (T, 2), ``zmp_ref`` (T, 2), ``com_ref`` (T, 3), ``footsteps`` (S, 4).
====================  ==================  ==============================================

Writes are atomic (a temporary file in the same directory, then a rename): a failed run
leaves nothing half-written.
"""

from __future__ import annotations

import json
import os
import tempfile
import zipfile
import zlib
from pathlib import Path

import numpy as np
from jaxsim.errors import InputError

SCHEMA = 1

REQUIRED = ("schema", "model_xml", "time", "qpos", "qvel", "com", "momentum", "energy",
            "contact_force", "contact_pos", "diverged", "first_bad_step")
WALKING = ("zmp", "zmp_ref", "com_ref", "footsteps")

# trailing shape per per-step key (None: any size, checked for consistency across keys)
_TRAILING = {"time": (), "qpos": ("nq",), "qvel": ("nv",), "ctrl": ("nu",), "act": ("na",),
             "com": (3,),
             "momentum": (6,), "energy": (), "contact_force": ("P", 3), "contact_pos": ("P", 3),
             "max_penetration": (),
             "zmp": (2,), "zmp_ref": (2,), "com_ref": (3,)}


class RunFileError(InputError):
    """A run file that is missing keys or has inconsistent shapes (message names them)."""


def write_run(path, arrays: dict) -> Path:
    """Validate ``arrays`` (see module table; ``schema`` is filled in) and write them to
    ``path`` (.npz) atomically. Returns the path."""
    arrays = dict(arrays)
    arrays.setdefault("schema", np.asarray(SCHEMA))
    validate(arrays, source=str(path))
    return atomic_write(path, lambda tmp: np.savez_compressed(
        tmp, **{k: np.asarray(v) for k, v in arrays.items()}))


def atomic_write(path, write) -> Path:
    """Write ``path`` whole or not at all: ``write(tmp)`` fills a temporary file in the same
    folder (its name ends with ``path``'s suffix), which then replaces ``path``. The file
    gets the mode of any newly created file under the user's umask (0666 & ~umask), not
    the temporary file's 0600. Returns ``path``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".tmp" + path.suffix)
    os.close(fd)
    try:
        write(tmp)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return path


def read_run(path) -> dict:
    """Load and validate a run file; returns a dict of numpy arrays (``model_xml`` as str).

    Raises :class:`RunFileError` naming the missing key or the mismatched shape."""
    arrays = read_arrays(path)
    validate(arrays, source=str(path))
    arrays["model_xml"] = str(arrays["model_xml"])
    return arrays


def read_arrays(path) -> dict:
    """Every array of the ``.npz`` file ``path`` (no pickled objects), without checking the
    layout; :class:`RunFileError` when the file is missing, not a zip archive, damaged or
    truncated."""
    path = Path(path)
    if not path.is_file():
        raise RunFileError(f"run file not found: {path}")
    with open(path, "rb") as f:
        magic = f.read(4)
    if magic not in (b"PK\x03\x04", b"PK\x05\x06"):  # a zip archive (empty or not)
        raise RunFileError(f"{path}: not an .npz run file (not a zip archive)")
    try:
        with np.load(path, allow_pickle=False) as f:
            arrays = {k: f[k] for k in f.files}
    except (OSError, ValueError, EOFError, zipfile.BadZipFile, zlib.error) as e:
        raise RunFileError(f"{path}: not a readable .npz run file (damaged or truncated: "
                           f"{e})") from None
    return arrays


def check_schema(value, source: str = "<run>") -> None:
    """:class:`RunFileError` unless ``value`` (a file's ``schema``) is the integer
    :data:`SCHEMA`."""
    schema = np.asarray(value)
    if schema.shape != () or schema.dtype.kind not in "iu":
        raise RunFileError(f"{source}: 'schema' must be an integer version, got "
                           f"{schema.dtype} {schema.shape}")
    if int(schema) != SCHEMA:
        raise RunFileError(f"{source}: schema {int(schema)} is not supported (expected "
                           f"{SCHEMA})")


def validate(arrays: dict, source: str = "<run>") -> None:
    """Check required keys, the schema version and that all per-step arrays agree on the
    batch and time axes and on nq, nv, P."""
    missing = [k for k in REQUIRED if k not in arrays]
    if missing:
        raise RunFileError(f"{source}: missing key(s) {', '.join(missing)}")
    check_schema(arrays["schema"], source)
    time = np.asarray(arrays["time"])
    if time.ndim not in (1, 2):
        raise RunFileError(f"{source}: 'time' must be (T,) or (B, T), got {time.shape}")
    lead = time.shape
    sizes: dict = {}
    for key, trailing in _TRAILING.items():
        if key not in arrays:
            continue
        shape = np.asarray(arrays[key]).shape
        if shape[:len(lead)] != lead or len(shape) != len(lead) + len(trailing):
            raise RunFileError(f"{source}: '{key}' has shape {shape}, expected "
                               f"{lead + tuple(trailing)} (leading axes from 'time')")
        for dim, want in zip(shape[len(lead):], trailing):
            if isinstance(want, str):
                if sizes.setdefault(want, dim) != dim:
                    raise RunFileError(f"{source}: '{key}' has {want}={dim}, other arrays "
                                       f"have {want}={sizes[want]}")
            elif dim != want:
                raise RunFileError(f"{source}: '{key}' has shape {shape}, expected last "
                                   f"axes {tuple(trailing)}")
    batch = lead[:-1]
    for key in ("diverged", "first_bad_step"):
        if np.asarray(arrays[key]).shape != batch:
            raise RunFileError(f"{source}: '{key}' has shape {np.asarray(arrays[key]).shape}, "
                               f"expected {batch}")
    if "settings" in arrays:
        settings_of(arrays, source)
    if "footsteps" in arrays and np.asarray(arrays["footsteps"]).shape[-1:] != (4,):
        raise RunFileError(f"{source}: 'footsteps' must be (S, 4): x, y, z, yaw")


def settings_of(arrays: dict, source: str = "<run>") -> dict | None:
    """The run's settings record (:func:`jaxsim.settings.record`) from its ``settings``
    key, or ``None`` when the file does not record them; :class:`RunFileError` when the
    key is not a JSON object."""
    if "settings" not in arrays:
        return None
    raw = np.asarray(arrays["settings"])
    if raw.shape != () or raw.dtype.kind not in "US":
        raise RunFileError(f"{source}: 'settings' must be a JSON string, got {raw.dtype} "
                           f"{raw.shape}")
    text = raw.item()
    try:
        record = json.loads(text.decode("utf-8", "replace") if isinstance(text, bytes)
                            else text)
    except json.JSONDecodeError as e:
        raise RunFileError(f"{source}: 'settings' is not valid JSON ({e})") from None
    if not isinstance(record, dict):
        raise RunFileError(f"{source}: 'settings' must be a JSON object")
    return record
