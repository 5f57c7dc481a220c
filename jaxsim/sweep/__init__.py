"""Batched parameter sweeps (``jaxsim sweep``): drop, walk and push over many rollouts.

A sweep is a **definition** (:func:`make_definition`: scenario, model, grids or random
samples over named parameters, fixed values, horizon, terrain) that expands into N
parameter **points** (:func:`sweep_points`, the order of ``results.csv``). Every point is
one rollout of one compiled program: the parameter values enter as an array leaf (one row
per rollout), so a new value never recompiles (:data:`TRACES` counts the traces).

Parameters (:func:`parameters`, ``jaxsim sweep --list-params``): the contact law
(``stiffness`` N/m, ``damping`` N s/m, ``mu_static``, ``mu_dynamic``: the value on every
point, as ``jaxsim simulate``'s flags), every :class:`~jaxsim.control.wbc.WBCGains` field
by name (walk, push; a vector gain gets the value on every axis), the gait
(:data:`jaxsim.control.plan.GAIT_KEYS`, walk), ``mass_scale`` (every robot link's mass
and inertia, physics only: the controller plans with the nominal model) and
``mass_scale:BODY`` (one body), ``block_height`` (m, the highest of the uneven blocks, which start
under the third step; the others keep their ratios), ``slope`` (rad, the floor plane tilted about world y, rising
along +x), a shove on the torso (``shove_force`` N, horizontal, for
:data:`SHOVE_DURATION` s from ``shove_time`` s, towards ``shove_direction`` rad from +x),
initial-velocity ``noise`` (rad/s, m/s: σ of a per-rollout standard normal draw seeded by
the sweep's seed and the rollout's index), and for ``drop`` the release ``drop_height`` (m).

Scenarios: ``drop`` (the model at rest released ``drop_height`` above its start, zero
torque, with ``jaxsim simulate``'s settings: the same flags, defaults and checks through
one :class:`jaxsim.settings.RunSettings`, so the implicit integrator at the model's own
timestep unless ``--integrator``/``--dt`` say otherwise, and the same stable-step
warning; logged every physics step), ``walk`` (the walking controller of
:mod:`jaxsim.control.run`, ``jaxsim walk``'s gait and gains, flat or uneven terrain,
200 Hz logs) and ``push`` (``jaxsim push``'s walk to a free box and push); walk and push
run the controller's own physics and refuse the physics flags. Metrics per rollout
(:data:`METRICS`: a drop's :data:`DROP_COLUMNS`, no ZMP or tracking; the walking
scenarios' :data:`METRIC_COLUMNS`, then the scenario's own) are computed inside the
program from the logs, so only scalars leave the device. So is each rollout's health
(:func:`jaxsim.divergence.divergence_reason`: non-finite state, energy growth and the
velocity bound of a passive system, a contact point sunk below the floor): a rollout that fails
it is ``diverged``, its reason in ``results.csv``'s :data:`REASON_COLUMN`, and its chunk
goes on. Every chunk, ``chunks.json`` and ``summary.json`` carry the settings record of
the run files (:func:`jaxsim.settings.record`).

Execution: rollouts run in chunks (``vmap``; :func:`run_rows` runs one), the batch axis of
each chunk sharded over the local devices (a 1-D ``Mesh``, ``NamedSharding``); the chunk
size (process 0's estimate, or ``--chunk-size``) is recorded in ``DIR/chunks.json`` and
every finished chunk is written to ``DIR/chunks/`` atomically, so a rerun splits alike
and skips what is there; with several processes (``jax.distributed``) each takes every
``process_count``-th chunk on its own devices and process 0 merges.

Modules: :mod:`~jaxsim.sweep.definition` (parameters, grids, checks, configs),
:mod:`~jaxsim.sweep.scenarios` (the traced rollouts and their metrics),
:mod:`~jaxsim.sweep.execution` (chunks, devices, processes, resuming) and
:mod:`~jaxsim.sweep.outputs` (table, summary, plots, run files).
"""

from jaxsim.sweep.definition import (CHUNK_DIR, DEFINITION_FILE, DROP_COLUMNS, METRICS,
                                     METRIC_COLUMNS, REASON_COLUMN, SCENARIOS,
                                     SweepInputError, definition_from_args, list_params,
                                     make_definition, parameters, run_settings, sweep_points)
from jaxsim.sweep.execution import (LOCK_FILE, acquire_sweep_lock, check_out_dir_holds,
                                    check_sweep_fits, chunk_size, chunks_of,
                                    initialize_processes, memory_estimate, prepare_out_dir,
                                    process_share, run_rows, run_sweep)
from jaxsim.sweep.scenarios import TRACES, build_program, program_values, rollout_noise

__all__ = ["CHUNK_DIR", "DEFINITION_FILE", "DROP_COLUMNS", "LOCK_FILE", "METRICS",
           "METRIC_COLUMNS", "REASON_COLUMN", "SCENARIOS", "TRACES", "run_settings",
           "SweepInputError", "acquire_sweep_lock", "build_program", "check_out_dir_holds",
           "check_sweep_fits", "chunk_size", "memory_estimate",
           "chunks_of", "definition_from_args", "initialize_processes", "list_params",
           "make_definition", "parameters", "prepare_out_dir", "process_share",
           "program_values", "rollout_noise", "run_rows", "run_sweep", "sweep_points"]
