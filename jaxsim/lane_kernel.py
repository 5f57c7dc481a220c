"""The forward rollout as one GPU kernel: :func:`jaxsim.lane_step.step_rows` inside a
Pallas (Triton) kernel, one environment per thread, the state held on chip for all the
steps of a call.

Each program of the grid takes ``block`` lanes (environments). It loads their state once
(rows of coordinates, lanes contiguous: one coalesced block load), runs ``n_steps`` steps of the lane
step in a loop whose carry is the state's rows — the step's intermediates never leave
the chip — and writes the final state back. The model, the scene and the controller
(:class:`jaxsim.lane_step.JointPD`) travel as one parameter vector read by constant
offsets, so changing a number (a mass, a gain, a stiffness) does not recompile.

Only the forward rollout runs here: gradients go through :func:`jaxsim.integrate.rollout`
(XLA), whose step the kernel's step equals (``tests/test_lane_step.py``). On a machine
without a GPU, ``interpret=True`` runs the same kernel in Pallas' interpreter.

Divergence is flagged as in :func:`jaxsim.integrate.rollout`: a lane whose state turns
non-finite or exceeds :data:`jaxsim.integrate.DIVERGENCE_LIMIT` keeps its last good state
and reports the step.

Compile time is the open problem. The kernel for MJX's humanoid (about 27 k operations
per step) lowers to Triton IR in 7 s, but Triton's own passes are slow on a kernel this
large: its coalescing pass gathers, for every tensor load and store, the operations
connected to it (``multiRootGetSlice``), computing a whole backward and forward slice of
each operation it gathers. The constants and parameter reads that the loop body uses
connect every operation of the step, so each load or store costs time quadratic in the
kernel's size. That is why the state is read with one load and written with one store;
the quadratic term of those two remains. Compiled for sm_90 with the ``triton``
package (3.9, on a 2-core CPU, from the IR this module lowers to), the humanoid's kernel
compiled in 450 s: 147 s in the passes to Triton's GPU dialect (135 s of it coalescing),
77 s in the lowering to LLVM, the rest in PTX generation and ptxas. A box's kernel (4.5 k
operations) compiled in 48 s. On an H200 the
humanoid's kernel had not compiled after 9 minutes, back when the state was loaded row by
row. So the kernel has not yet run on a GPU. In Pallas' interpreter on a CPU it is checked
on the box (``tests/test_lane_step.py``). Next steps: split the step into a few stage
kernels (the quadratic pass then runs on each part), or emit the unrolled step to a
compiler without that pass."""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from jaxsim import lane_step
from jaxsim.errors import InputError
from jaxsim.integrate import DIVERGENCE_LIMIT
from jaxsim.lane_step import JointPD, LaneState, Rows
from jaxsim.types import Model, Scene


class ParamView:
    """A model or scene array inside the kernel: a view with the array's ``shape`` of the
    parameter vector ``ref`` (a kernel reference or any 1-D array) from ``offset`` on;
    indexing every axis with constants reads one scalar, fewer axes give a view."""

    def __init__(self, ref, offset: int, shape: tuple, dtype):
        self.ref, self.offset, self.shape, self.dtype = ref, offset, shape, dtype
        self.ndim = len(shape)

    def __getitem__(self, idx):
        idx = idx if isinstance(idx, tuple) else (idx,)
        offset = self.offset
        for i, n in enumerate(idx):
            offset += int(n) * int(np.prod(self.shape[i + 1:], dtype=int))
        rest = self.shape[len(idx):]
        if not rest:
            return self.ref[offset]
        return ParamView(self.ref, offset, rest, self.dtype)


def pack_params(tree, dtype):
    """Every array leaf of ``tree`` (a model, scene and controller) in one vector:
    ``(vector (N,) of ``dtype`` padded to a power of two, treedef, [(offset, shape)] per
    leaf)``; :class:`ParamView` reads it back by the same offsets."""
    leaves, treedef = jax.tree_util.tree_flatten(tree)
    parts, layout, offset = [], [], 0
    for x in leaves:
        x = jnp.asarray(x)
        layout.append((offset, tuple(x.shape)))
        parts.append(x.astype(dtype).ravel())
        offset += x.size
    size = 1 << max(offset - 1, 0).bit_length()
    parts.append(jnp.zeros(size - offset, dtype))
    return jnp.concatenate(parts), treedef, layout


def _row_layout(model: Model, P: int):
    """Row offsets of the packed state: qpos, qvel, time, anchor (3P), material (3P),
    active (P), diverged, first bad step; and the padded row count."""
    nq, nv = model.topo.nq, model.topo.nv
    names = (("qpos", nq), ("qvel", nv), ("time", 1), ("anchor", 3 * P),
             ("material", 3 * P), ("active", P), ("diverged", 1), ("first_bad", 1))
    out, r = {}, 0
    for name, n in names:
        out[name] = (r, n)
        r += n
    return out, 1 << (r - 1).bit_length()


def _pack_state(lanes: LaneState, layout, n_rows: int, dtype):
    P = lanes.active.shape[0]
    L = lanes.qvel.shape[-1]
    parts = [lanes.qpos, lanes.qvel, lanes.time[None], lanes.anchor.reshape(3 * P, L),
             lanes.material.reshape(3 * P, L), lanes.active.astype(dtype),
             jnp.zeros((1, L), dtype), jnp.full((1, L), -1.0, dtype)]
    x = jnp.concatenate([jnp.asarray(p, dtype) for p in parts])
    return jnp.concatenate([x, jnp.zeros((n_rows - x.shape[0], L), dtype)])


def _unpack_state(x, layout, P: int):
    take = lambda name: x[layout[name][0]:sum(layout[name])]
    L = x.shape[-1]
    lanes = LaneState(take("qpos"), take("qvel"), take("time")[0],
                      take("anchor").reshape(P, 3, L), take("material").reshape(P, 3, L),
                      take("active") > 0.5)
    return lanes, take("diverged")[0] > 0.5, take("first_bad")[0].astype(jnp.int32)


def rollout(model: Model, scene: Scene, lanes: LaneState, pd: JointPD, n_steps: int, dt: float,
            integrator: str = "implicit", *, block: int = 64, num_warps: int = 2,
            interpret: bool = False):
    """``n_steps`` steps of ``dt`` s of every lane under the joint PD ``pd``, in one kernel
    launch (module docstring). ``lanes`` as :func:`jaxsim.lane_step.to_lanes` gives them
    (L lanes; padded here to a multiple of ``block``, a power of two); ``num_warps`` is
    Triton's warps per program. Returns ``(final LaneState, diverged (L,) bool,
    first_bad_step (L,) int32, -1 where none)``, as :func:`jaxsim.integrate.rollout`'s
    state and health. Raises :class:`~jaxsim.errors.InputError` for a model or scene the
    lane step does not cover (:func:`jaxsim.lane_step.unsupported`)."""
    reason = lane_step.unsupported(model, scene, integrator)
    if reason is not None:
        raise InputError(f"the fused rollout does not cover {reason}")
    if block & (block - 1):
        raise InputError(f"block={block}: use a power of two")
    dtype = lanes.qvel.dtype
    P = lanes.active.shape[0]
    L = lanes.qvel.shape[-1]
    layout, n_rows = _row_layout(model, P)
    x = _pack_state(lanes, layout, n_rows, dtype)
    Lp = -(-L // block) * block
    if Lp != L:  # padding lanes repeat lane 0 (finite, discarded)
        x = jnp.concatenate([x, jnp.broadcast_to(x[:, :1], (n_rows, Lp - L))], axis=1)
    theta, treedef, leaf_layout = pack_params((model, scene, pd), dtype)
    out = _call(treedef, tuple(leaf_layout), tuple(sorted(layout.items())), n_rows, P,
                n_steps, float(dt), integrator, block, num_warps, interpret, x, theta)
    return _unpack_state(out[:, :L], layout, P)


@functools.partial(jax.jit, static_argnums=tuple(range(11)))
def _call(treedef, leaf_layout, layout_items, n_rows, P, n_steps, dt, integrator, block,
          num_warps, interpret, x, theta):
    from jax.experimental import pallas as pl
    from jax.experimental.pallas import triton as plgpu

    layout = dict(layout_items)
    Lp = x.shape[1]
    dtype = x.dtype

    def kernel(x_ref, theta_ref, o_ref):
        views = [ParamView(theta_ref, off, shape, dtype) for off, shape in leaf_layout]
        model, scene, pd = jax.tree_util.tree_unflatten(treedef, views)
        # one load and one store of the whole block: Triton's coalescing pass walks the
        # kernel's whole dependency slice once per tensor load or store, so a load per row
        # made its compile time quadratic in the step's size
        x = x_ref[...]
        row_id = jax.lax.broadcasted_iota(jnp.int32, x.shape, 0)
        row = lambda name, i=0: jnp.sum(
            jnp.where(row_id == layout[name][0] + i, x, 0.0), axis=0)
        nq, nv = model.topo.nq, model.topo.nv
        rows = Rows(tuple(row("qpos", i) for i in range(nq)),
                    tuple(row("qvel", i) for i in range(nv)), row("time"),
                    tuple(tuple(row("anchor", 3 * i + c) for c in range(3)) for i in range(P)),
                    tuple(tuple(row("material", 3 * i + c) for c in range(3))
                          for i in range(P)),
                    tuple(row("active", i) > 0.5 for i in range(P)))
        carry = (rows, row("diverged") > 0.5, row("first_bad"))

        def body(k, carry):
            st, bad, first = carry
            new, _ = lane_step.step_rows(model, scene, st, pd, dt, integrator)
            largest = functools.reduce(jnp.maximum, [jnp.abs(v) for v in new.qpos + new.qvel])
            now = ~(largest <= DIVERGENCE_LIMIT) & ~bad
            bad = bad | now
            first = jnp.where(now, jnp.asarray(k, dtype), first)
            new = jax.tree_util.tree_map(lambda a, b: jnp.where(bad, a, b), st, new)
            return new, bad, first

        rows, bad, first = jax.lax.fori_loop(0, n_steps, body, carry)
        values = {"qpos": rows.qpos, "qvel": rows.qvel, "time": (rows.time,),
                  "anchor": [c for a in rows.anchor for c in a],
                  "material": [c for m in rows.material for c in m],
                  "active": [a.astype(dtype) for a in rows.active],
                  "diverged": (bad.astype(dtype),), "first_bad": (first,)}
        out = x  # rows past the state (padding) pass through
        for name, vals in values.items():
            for i, v in enumerate(vals):
                out = jnp.where(row_id == layout[name][0] + i, v[None, :], out)
        o_ref[...] = out

    spec = pl.BlockSpec((n_rows, block), lambda i: (0, i))
    return pl.pallas_call(
        kernel, out_shape=jax.ShapeDtypeStruct(x.shape, dtype), grid=(Lp // block,),
        in_specs=[spec, pl.BlockSpec(theta.shape, lambda i: (0,))], out_specs=spec,
        compiler_params=plgpu.CompilerParams(num_warps=num_warps, num_stages=1),
        interpret=interpret)(x, theta)
