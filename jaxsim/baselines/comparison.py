"""Our quantities against a baseline's: the relative error per key."""

from __future__ import annotations

import numpy as np


def compare(ours: dict, theirs: dict) -> dict[str, float]:
    """Relative error per common key: ‖ours − theirs‖_F / max(‖theirs‖_F, 1e-9).

    Keys ending in ``quat`` hold quaternions (..., 4), compared up to sign: per row the nearer of
    ``q`` and ``-q`` is used.
    """
    errors = {}
    for key in ours.keys() & theirs.keys():
        a, b = np.asarray(ours[key], float), np.asarray(theirs[key], float)
        if key.endswith("quat"):
            flip = np.linalg.norm(a - b, axis=-1) > np.linalg.norm(a + b, axis=-1)
            a = np.where(flip[..., None], -a, a)
        errors[key] = float(np.linalg.norm(a - b) / max(np.linalg.norm(b), 1e-9))
    return errors
