"""The one way jaxsim writes a pytree: subclass :class:`PyTreeNode`.

A subclass is a frozen dataclass registered with JAX: every field is an array leaf
(``jax.grad``, ``jax.vmap`` and ``jax.jit`` see through it; a new value never recompiles)
except those declared with :func:`static_field`, which are part of the tree's structure
(hashable Python values: names, index tuples, modes; a new value compiles anew).
``replace`` returns a copy with some fields changed. Each type documents its fields in an
"Attributes:" section with units and frames.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax

_STATIC = "static"


def static_field(**kwargs) -> Any:
    """A dataclass field that is pytree metadata, not a leaf (``dataclasses.field``'s
    keywords, e.g. ``default=()``)."""
    return dataclasses.field(metadata={_STATIC: True}, **kwargs)


class PyTreeNode:
    """Base class of jaxsim's pytrees (see the module docstring)."""

    def __init_subclass__(cls, **kwargs):
        super().__init_subclass__(**kwargs)
        dataclasses.dataclass(frozen=True)(cls)
        fields = dataclasses.fields(cls)
        jax.tree_util.register_dataclass(
            cls, data_fields=[f.name for f in fields if not f.metadata.get(_STATIC)],
            meta_fields=[f.name for f in fields if f.metadata.get(_STATIC)])

    def replace(self, **changes):
        """A copy with the fields ``changes`` replaced."""
        return dataclasses.replace(self, **changes)
