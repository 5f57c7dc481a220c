"""The ``jaxsim`` command (also ``python -m jaxsim``): the subcommands, their flags and outputs.

Each command is one module holding its flags (``add_parser``) beside its ``cmd_*``:
:mod:`~jaxsim.cli.info`, :mod:`~jaxsim.cli.check`, :mod:`~jaxsim.cli.simulate`,
:mod:`~jaxsim.cli.walk`, :mod:`~jaxsim.cli.push`, :mod:`~jaxsim.cli.tune` (impedance,
gains), :mod:`~jaxsim.cli.sweep`, :mod:`~jaxsim.cli.view` and :mod:`~jaxsim.cli.bench`;
the argument types and the shared model and run-settings flags are in
:mod:`jaxsim.cli.options`, the ``--out`` checks and the scenario outputs in
:mod:`jaxsim.cli.outputs`.

Every user error (missing or malformed model, unsupported element, bad flag value, an
output path that cannot be written) is a :class:`jaxsim.errors.InputError`, found before
the work starts: one line on stderr, exit status 2, no traceback, and nothing written.
Any other exception is a bug and propagates (a traceback, exit status 1).
"""

from __future__ import annotations

import argparse
import re
import sys

from jaxsim.cli import bench, check, info, push, simulate, sweep, tune, view, walk
from jaxsim.cli.options import Parser, UsageError
from jaxsim.errors import InputError

__all__ = ["UsageError", "build_parser", "main"]

COMMANDS = (info, check, simulate, walk, push, tune, sweep, view, bench)
"""The command modules, in the order ``jaxsim --help`` lists them."""


def build_parser() -> argparse.ArgumentParser:
    """The ``jaxsim`` parser: the global flags and every command's (its ``add_parser``)."""
    p = Parser(prog="jaxsim", description="JAX floating-base robot simulator")
    p.add_argument("--no-compile-cache", action="store_true",
                   help="compile every program afresh and store none (the persistent "
                   "compilation cache, by default in ~/.cache/jaxsim/xla or "
                   "$JAXSIM_COMPILE_CACHE, is otherwise on)")
    sub = p.add_subparsers(dest="command", required=True, parser_class=Parser)
    for command in COMMANDS:
        command.add_parser(sub)
    return p


_NUMBER = re.compile(r"^-(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?$|^-(inf|infinity|nan)$", re.I)


def _negative_values(argv: list) -> list:
    """``--flag -1e5`` as ``--flag=-1e5``: argparse takes a token that starts with ``-`` and
    is not a plain decimal (``-1e5``, ``-inf``) for an option, so a negative number given
    as a flag's value would be refused as a missing argument instead of by the flag's own
    check (which names the flag and the value)."""
    out = []
    for tok in argv:
        if (out and _NUMBER.match(tok) and out[-1].startswith("--") and "=" not in out[-1]):
            out[-1] = f"{out[-1]}={tok}"
        else:
            out.append(tok)
    return out


def main(argv=None) -> int:
    """Run the ``jaxsim`` command line ``argv`` (default ``sys.argv[1:]``); returns the exit
    status: 0 done, 1 a check failed, 2 a usage or input error (one line on stderr)."""
    from jaxsim import compile_cache, xla_flags

    xla_flags.apply()
    from jaxsim.tune import TuneDiverged

    try:
        args = build_parser().parse_args(_negative_values(
            sys.argv[1:] if argv is None else list(argv)))
        if args.func is not bench.cmd_bench:  # benchmarks time the compilation itself
            if not args.no_compile_cache:
                compile_cache.enable()
            compile_cache.start_clock()
        return args.func(args)
    except (InputError, TuneDiverged) as e:
        msg = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        print(f"jaxsim: error: {msg}", file=sys.stderr)
        return 2

