"""What the commands share on their command lines: the parser class and its one-line
usage errors, the argument types (positive, finite, port, window), and the model-loading
and run-settings flags with the :class:`jaxsim.settings.RunSettings` they give.

Building a parser imports no JAX: the settings and the model are imported only when a
command runs.
"""

from __future__ import annotations

import argparse
import math

from jaxsim.errors import InputError


class UsageError(InputError):
    """A bad command line or input: reported as one line, exit status 2."""


class Parser(argparse.ArgumentParser):
    """The parser of ``jaxsim`` and of every subcommand: a bad command line raises
    :class:`UsageError` (one line, exit status 2) instead of printing the usage."""

    def error(self, message):  # one line, exit 2 (argparse would print the usage too)
        raise UsageError(f"{self.prog}: {message}")


def positive_int(text: str) -> int:
    """An integer > 0 (counts: rollouts, states, iterations, steps)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}")
    if value <= 0:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {value}")
    return value


def port(text: str) -> int:
    """A TCP port number, 1-65535."""
    value = positive_int(text)
    if value > 65535:
        raise argparse.ArgumentTypeError(f"expected a port number 1-65535, got {value}")
    return value


def finite_float(text: str, where: str = "", accept=lambda v: True) -> float:
    """A finite number (``where`` names the extra condition ``accept`` checks, e.g. "> 0")."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}")
    if not (math.isfinite(value) and accept(value)):
        raise argparse.ArgumentTypeError(f"expected a finite number{where}, got {text}")
    return value


def nonneg_float(text: str) -> float:
    """A finite number >= 0 (contact stiffness, damping, friction, noise)."""
    return finite_float(text, " >= 0", lambda v: v >= 0)


def positive_float(text: str) -> float:
    """A finite number > 0 (durations, steps, tolerances)."""
    return finite_float(text, " > 0", lambda v: v > 0)


def window_length(text: str) -> float:
    """A window length (s): a number > 0, or ``inf`` for one window over everything."""
    if text.strip().lower() in ("inf", "infinity"):
        return float("inf")
    return positive_float(text)


INTEGRATOR_CHOICES = ("euler", "implicit", "rk4", "rk4-mjx")
"""The ``--integrator`` choices (:data:`jaxsim.integrate.INTEGRATORS`, listed here so that
building the parser imports no JAX)."""


def load_model(source: str, args=None):
    """The model ``source`` (a path or ``humanoid``) with the loading options of the parsed
    command line ``args`` (:func:`add_model_options`, :func:`jaxsim.settings.load`)."""
    from jaxsim import settings

    return settings.load(run_settings(args), source)


def run_settings(args):
    """The :class:`jaxsim.settings.RunSettings` of the parsed command line ``args``
    (:func:`add_settings_options`; ``None``: every default)."""
    from jaxsim import settings

    return settings.from_args(args if args is not None else argparse.Namespace())


def scenario_params(args) -> dict:
    """The parameter-file sections of a scenario command (``--params``), the contact flags
    merged in."""
    return run_settings(args).params


def add_model_options(s, *, fixed_base: bool = True, floor: bool = False) -> None:
    """Add to parser ``s`` the loading options a command that reads a robot model takes;
    ``fixed_base`` adds the base weld, ``floor`` the ground plane."""
    s.add_argument("--package-path", action="append", metavar="DIR",
                   help="folder holding package://NAME/... URDF assets as DIR/NAME/... "
                        "(repeatable; searched before ROS_PACKAGE_PATH)")
    s.add_argument("--no-inertia-repair", action="store_true",
                   help="refuse degenerate inertias instead of repairing them")
    s.add_argument("--require-contact", action="store_true",
                   help="refuse a model whose collision mesh file is missing (default: a "
                        "warning naming the bodies that lose contact)")
    s.add_argument("--mesh-points", type=positive_int, default=None, metavar="N",
                   help="contact points per collision mesh: its convex hull's vertices, "
                        "farthest-point subsampled to N (16)")
    if fixed_base:
        s.add_argument("--fixed-base", action="store_true",
                       help="weld the model's base to the world (arms)")
    if floor:
        s.add_argument("--floor", type=finite_float, nargs="?", const=0.0, default=None,
                       metavar="HEIGHT", help="add a ground plane at this height (m; 0); "
                       "simulate starts a floating model standing on it")


def add_settings_options(s, *, physics: bool, start_pose: bool, fixed_base: bool) -> None:
    """Add to parser ``s`` the flags of :class:`jaxsim.settings.RunSettings` (one set, shared
    by every command that simulates): the parameter file and contact values always; with
    ``physics`` the integrator, step, saved-frame interval, precision and gravity; with
    ``start_pose`` the floor and the start-pose options; with ``fixed_base`` the base weld;
    and the model's loading options (:func:`add_model_options`)."""
    from jaxsim import settings

    s.add_argument("--params", metavar="FILE", help="parameter file (JSON) from jaxsim tune")
    s.add_argument("--stiffness", type=nonneg_float, help="contact K (N/m per point)")
    s.add_argument("--damping", type=nonneg_float, help="contact D (N s/m per point)")
    s.add_argument("--mu-static", type=nonneg_float, help="static friction coefficient")
    s.add_argument("--mu-dynamic", type=nonneg_float, help="dynamic friction coefficient")
    if physics:
        s.add_argument("--integrator", choices=INTEGRATOR_CHOICES, default=None,
                       help=f"{settings.DEFAULT_INTEGRATOR} (default: stiff contact stays stable at "
                            "a model's own step), euler, rk4 or rk4-mjx")
        s.add_argument("--dt", type=positive_float, default=None,
                       help="physics step (s; default: the model's timestep)")
        s.add_argument("--save-dt", type=positive_float, default=None,
                       help="time between saved frames (s; default every step)")
        s.add_argument("--x64", action="store_true", help="run in float64")
        s.add_argument("--no-gravity", action="store_true")
    if start_pose:
        s.add_argument("--clamp-initial-pose", action="store_true",
                       help="move joints that start outside their range onto it")
        s.add_argument("--keep-initial-pose", action="store_true",
                       help="start a floating base whose contact points are in the ground "
                            "where it is (default: lifted onto the ground, with a warning)")
    add_model_options(s, fixed_base=fixed_base, floor=start_pose)
