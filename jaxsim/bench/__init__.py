"""Benchmarks: jaxsim against MJX, MuJoCo C and Pinocchio (``jaxsim bench``; BENCHMARKS.md).

The harness sits outside the simulator: nothing in ``jaxsim`` imports it except the
``bench`` command. Modules: :mod:`~jaxsim.bench.timing` (timing, compilation, cost and the
environment record), :mod:`~jaxsim.bench.workloads` (what is simulated, ours and MJX's),
one per kind of table (:mod:`~jaxsim.bench.standing`, the benchmark against MJX with
the robot on its feet; :mod:`~jaxsim.bench.gradients`; :mod:`~jaxsim.bench.throughput`,
passive robots and the walking controller; :mod:`~jaxsim.bench.kernels`),
:mod:`~jaxsim.bench.markdown` (the tables of BENCHMARKS.md, rendered from JSON) and
:mod:`~jaxsim.bench.driver` (running tables and the command).

Every ``table_*`` function measures one table in the current process and returns a JSON-able
dict ``{"table", "env", "config", "rows"}``; :func:`run_tables` runs several, each in its own
process (``python -m jaxsim bench --table NAME``), and writes one JSON file per table.

Measurement rules (all tables):

* Device work is timed after a warm-up call with ``jax.block_until_ready``; the figure is the
  median over repeats (at least ``min_repeats``, more while they fit ``budget_s``). Compile
  time is ``first call - steady call`` for ``jax.jit`` functions (``compile_table``), or the
  ``lower().compile()`` time for ahead-of-time compiled ones (the throughput tables, which
  may compile several sizes at once in threads: those compile times are then contended and
  only indicative).
* Inputs differ per environment: every batch is a set of perturbed initial states
  (``sigma`` noise on every position and velocity coordinate), never one state repeated.
* The standing and gradient tables: both simulators on MJX's humanoid under the same joint
  PD from the same states (:mod:`~jaxsim.bench.standing`). The throughput tables: zero
  motor command, so the robots fall during long calls (no comparison of simulators).
* Ours: float32 unless stated, soft contact (``mode="hard"``, K, D per point), the scene of
  :func:`jaxsim.sim.build_scene` (joint-limit springs, motor friction). MJX: the model
  file's own solver settings and timestep; "no constraints" sets ``mjDSBL_CONSTRAINT`` (no
  contacts, no joint limits: the smooth-dynamics bound).
* Throughput = ``batch * steps / wall time`` (steps/s) and ``steps/s * dt`` (simulated
  seconds per wall second, summed over environments).
"""

from jaxsim.bench.driver import TABLE_FUNCTIONS, TABLES, bench_command, run_table, run_tables
from jaxsim.bench.kernels import mujoco_kernels, ours_kernels, pinocchio_kernels
from jaxsim.bench.markdown import report
from jaxsim.bench.timing import (compile_aot, cost_of, environment, hlo_kernel_counts,
                                 kernel_profile, time_calls, time_compiled)
from jaxsim.bench.workloads import final_heights, gradient_problem, ours_batch, ours_setup

__all__ = ["TABLES", "TABLE_FUNCTIONS", "bench_command", "run_table", "run_tables",
           "mujoco_kernels", "ours_kernels", "pinocchio_kernels", "report", "compile_aot", "cost_of", "environment",
           "hlo_kernel_counts", "kernel_profile", "time_calls", "time_compiled",
           "final_heights", "gradient_problem", "ours_batch", "ours_setup"]
