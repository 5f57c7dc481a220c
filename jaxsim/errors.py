"""The one error type for bad input.

:class:`InputError` is what every validation in jaxsim raises when the input is wrong — a
command line, a model file, a parameter file, a run file, a sweep or tuning definition, a
value out of range (a negative stiffness, an unknown body name) — found before the work
starts. The command line reports it as one line naming the problem, exit status 2. Any
other exception is a bug: the command line lets it through as a traceback (exit 1).

The specific kinds (``load.ModelError``, ``runfile.RunFileError``,
``sweep.definition.SweepInputError``, ``tune.TuneInputError``, ``cli.options.UsageError``)
subclass it. It is a ``ValueError`` so that code catching ``ValueError`` keeps working.
"""

from __future__ import annotations


class InputError(ValueError):
    """Bad input, found before the work starts (a one-line message naming the problem)."""


class UnknownNameError(InputError, KeyError):
    """A body, joint, site or actuator name the model does not have (also a ``KeyError``,
    for lookups that catch one)."""

    __str__ = Exception.__str__  # the message as given, not KeyError's quoted repr
