"""Gathers and scatters with indices fixed by the model (NumPy arrays known at trace time),
written as slices, broadcasts and concatenations instead of XLA ``gather``/``scatter``.

``x[idx]`` with an index array lowers to a ``gather`` whose derivative in reverse mode is
a ``scatter-add``; ``x.at[idx].add(v)`` lowers to a ``scatter`` in the forward pass too. On
the GPU every scatter is a kernel of its own that XLA does not fuse with its neighbours.
The model's index sets are mostly runs (consecutive dofs of a joint, children of one
parent), so the same selection is a concatenation of a few contiguous slices and
broadcasts of single rows. Those transpose into pads, slices and sums, which fuse. Index
sets of many runs (tree-level node order against MuJoCo's depth-first order) stay one
gather, of distinct rows, declared unique (:func:`_unique_gather`).

Both functions index along axis 0 (under ``vmap`` the batch axis is added in front and
is left alone). They are exact: the same values and derivatives as ``x[idx]`` and
``x.at[idx].add(v)``/``.set(v)``, in forward and reverse mode and to any order.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

MAX_RUNS = 4
"""Index sets with more runs than this stay one XLA gather (:func:`_unique_gather`): the
transpose of a concatenation of many pieces is a sum of as many padded copies, which XLA
fuses into its consumers and recomputes there (a 25-row permutation made the reverse pass
of forward kinematics ten times slower on the CPU)."""


def _runs(idx: np.ndarray) -> list[tuple[int, int, int]]:
    """``idx`` (1-D) as runs ``(start, length, step)``, step 1 (consecutive rows) or 0 (one
    row repeated); a lone index is a run of length 1."""
    runs = []
    i, n = 0, len(idx)
    while i < n:
        j = i + 1
        step = int(idx[j] - idx[i]) if j < n else 1
        if step not in (0, 1):
            step = 1
        else:
            while j < n and idx[j] - idx[j - 1] == step:
                j += 1
        runs.append((int(idx[i]), j - i, step))
        i = j
    return runs


def _unique_gather(x: jax.Array, flat: np.ndarray) -> jax.Array:
    """``x[flat]`` as one gather of distinct rows, declared unique (so its transpose is a
    scatter-add without colliding updates), then, where ``flat`` repeats rows (the dofs of a
    multi-dof joint share a node), those rows in the repeating pattern (by :func:`take`'s
    slices when the pattern is a few runs, else one plain gather), so that the backward
    pass needs no scatter of colliding rows."""
    rows, first, where = np.unique(flat, return_index=True, return_inverse=True)
    order = np.argsort(first)  # distinct rows in order of first appearance
    rows = rows[order]
    rank = np.empty_like(order)
    rank[order] = np.arange(order.size)
    out = jnp.asarray(x).at[rows].get(unique_indices=True, mode="promise_in_bounds",
                                      indices_are_sorted=bool(np.all(np.diff(rows) > 0)))
    if rows.size == flat.size:
        return out
    pattern = rank[where.reshape(-1)]
    return take(out, pattern) if len(_runs(pattern)) <= MAX_RUNS else out[pattern]


def take(x: jax.Array, idx) -> jax.Array:
    """``x[idx]`` for a static integer array ``idx`` (any shape, values in ``[0, len(x))``),
    shape ``idx.shape + x.shape[1:]``, built from slices and broadcasts of ``x``."""
    idx = np.asarray(idx, dtype=np.int64)
    flat = idx.reshape(-1)
    n = x.shape[0]
    if flat.size and (flat.min() < 0 or flat.max() >= n):
        raise IndexError(f"take: index out of range for axis 0 of size {n}")
    if flat.size == n and np.array_equal(flat, np.arange(n)):
        out = x
    elif flat.size == 0:
        out = jnp.zeros((0,) + x.shape[1:], x.dtype)
    elif len(runs := _runs(flat)) > MAX_RUNS:
        out = _unique_gather(x, flat)
    else:
        pieces = []
        for start, length, step in runs:
            row = jax.lax.slice_in_dim(x, start, start + (length if step else 1), axis=0)
            pieces.append(row if step else jnp.broadcast_to(row, (length,) + x.shape[1:]))
        out = pieces[0] if len(pieces) == 1 else jnp.concatenate(pieces, axis=0)
    return out.reshape(idx.shape + x.shape[1:])


def _inverse(idx: np.ndarray, n: int) -> list[np.ndarray]:
    """For ``n`` target rows, layers of positions into ``idx`` (``len(idx)`` where a row is
    not hit): layer ``k`` holds each row's ``k``-th occurrence in ``idx``."""
    layers = []
    seen = np.zeros(n, dtype=np.int64)
    for pos, row in enumerate(idx):
        k = seen[row]
        if k == len(layers):
            layers.append(np.full(n, len(idx), dtype=np.int64))
        layers[k][row] = pos
        seen[row] += 1
    return layers


def put(base: jax.Array, idx, values: jax.Array, *, add: bool = False) -> jax.Array:
    """``base.at[idx].set(values)`` (or ``.add`` with ``add=True``) for a static integer
    array ``idx`` (any shape; ``values`` of shape ``idx.shape + base.shape[1:]``), built
    from :func:`take` of ``values`` and a static row mask. With ``set``, ``idx`` must not
    repeat a row (XLA leaves the winner of repeated sets unspecified)."""
    idx = np.asarray(idx, dtype=np.int64)
    flat = idx.reshape(-1)
    n = base.shape[0]
    if flat.size == 0:
        return base
    if flat.min() < 0 or flat.max() >= n:
        raise IndexError(f"put: index out of range for axis 0 of size {n}")
    if not add and len(np.unique(flat)) != flat.size:
        raise ValueError("put: repeated rows in a set")
    tail = base.shape[1:]
    vals = jnp.reshape(values, (flat.size,) + tail).astype(base.dtype)
    padded = jnp.concatenate([vals, jnp.zeros((1,) + tail, base.dtype)], axis=0)
    layers = _inverse(flat, n)
    scattered = take(padded, layers[0])
    for layer in layers[1:]:
        scattered = scattered + take(padded, layer)
    if add:
        return base + scattered
    hit = np.zeros(n, dtype=bool)
    hit[flat] = True
    return jnp.where(hit.reshape((n,) + (1,) * len(tail)), scattered, base)
