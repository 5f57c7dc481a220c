"""``jaxsim bench``: the benchmark tables against MJX, MuJoCo C and Pinocchio
(:mod:`jaxsim.bench`)."""

from __future__ import annotations

from jaxsim.cli.options import positive_float, positive_int


def add_parser(sub) -> None:
    """Add ``jaxsim bench`` and its flags to the subcommands ``sub``."""
    s = sub.add_parser("bench", help="benchmarks against MJX, MuJoCo C and Pinocchio")
    s.add_argument("--table", action="append", metavar="NAME",
                   help="table to run (repeatable; default all, each in its own process)")
    s.add_argument("--out", default="runs/bench", metavar="DIR",
                   help="results directory, one JSON per table (runs/bench)")
    s.add_argument("--batches", help="comma-separated batch sizes (default per table)")
    s.add_argument("--steps", type=positive_int, help="physics steps per timed call")
    s.add_argument("--seconds", type=positive_float,
                   help="standing: simulated seconds per timed call, the same at every "
                   "batch (1)")
    s.add_argument("--threads", type=positive_int, default=1,
                   help="threads compiling batch sizes at once (contended compile times)")
    s.add_argument("--budget", type=positive_float, default=2.0,
                   help="seconds of repeated calls per measurement (2)")
    s.add_argument("--timeout", type=positive_float, help="per-table time limit (s)")
    s.add_argument("--total", type=positive_float, help="time limit of all tables (s)")
    s.add_argument("--models", help="throughput-ours and standing models, comma-separated: "
                   "humanoid, mjx-humanoid or model paths (default humanoid,mjx-humanoid)")
    s.add_argument("--mjx-variants", help="throughput-mjx variants, comma-separated: "
                   "default, no-constraints (default both)")
    s.add_argument("--no-mjx-gradient", action="store_true", help="skip MJX's gradient")
    s.add_argument("--quick", action="store_true", help="tiny smoke run")
    s.add_argument("--report", nargs="?", const=True, default=None, metavar="FILE.md",
                   help="print the markdown of --out's JSON; with a markdown file (e.g. "
                   "BENCHMARKS.md), re-render its marked tables in place from the JSON "
                   "they name (paths relative to the current folder)")
    s.set_defaults(func=cmd_bench)


def cmd_bench(args) -> int:
    """``jaxsim bench``: run, or report, the benchmark tables
    (:func:`jaxsim.bench.bench_command`)."""
    from jaxsim import xla_flags

    xla_flags.apply_host_devices()  # before the first JAX computation: one device per core
    from jaxsim.bench import bench_command

    return bench_command(args)
