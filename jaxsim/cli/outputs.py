"""The commands' ``--out`` paths, checked before any work starts (one line, exit status 2,
nothing created), and the outputs the scenario commands (walk, push) write there."""

from __future__ import annotations

import json

from jaxsim.cli.options import UsageError


def check_out_file(path: str, suffix: str):
    """``--out FILE``: refused (one line) unless it names a ``suffix`` file that is not a
    directory, in a writable folder (:func:`check_writable_folder`), and is writable when
    it exists; checked before any work starts. Returns it as a :class:`pathlib.Path`."""
    import os
    from pathlib import Path

    p = Path(path)
    if p.suffix != suffix:
        raise UsageError(f"--out must name a {suffix} file, got {path!r}")
    if p.exists() and p.is_dir():
        raise UsageError(f"--out {path!r} is a directory")
    check_writable_folder(p.parent, path)
    if p.exists() and not os.access(p, os.W_OK):
        raise UsageError(f"--out {path!r} cannot be written (no write permission)")
    return p


def check_writable_folder(folder, path: str) -> None:
    """Refuse ``--out path`` (one line) unless ``folder`` (or, while it does not exist, its
    nearest existing parent) is a writable directory; creates nothing."""
    import os

    probe = folder
    while not probe.exists():
        probe = probe.parent
    if not probe.is_dir() or not os.access(probe, os.W_OK | os.X_OK):
        raise UsageError(f"--out {path!r} cannot be written ({probe} is not a writable "
                         f"directory)")


def check_out_dir(path: str):
    """``--out DIR``: refused (one line) when it is a file, or when it (or, while it does
    not exist, its nearest existing parent) is not a writable directory; checked before
    any work starts and creates nothing (the job creates the directory when it writes).
    Returns it as a :class:`pathlib.Path`."""
    from pathlib import Path

    p = Path(path)
    if p.exists() and not p.is_dir():
        raise UsageError(f"--out {path!r} exists and is not a directory")
    check_writable_folder(p, path)
    return p


def write_scenario_outputs(out_dir, arrays: dict, summary: dict, plot) -> None:
    """Write trajectory.npz, summary.json and the plots into ``out_dir``
    (:func:`jaxsim.control.plots.save_run`); print the summary and where everything is."""
    from jaxsim import compile_cache
    from jaxsim.control.plots import save_run

    summary = {**summary, **compile_cache.timings()}
    paths = save_run(out_dir, arrays, summary, plot)
    print(json.dumps(summary, indent=2))
    print(f"trajectory: {paths['trajectory']}")
    print(f"summary:    {paths['summary']}")
    for p in paths["plots"]:
        print(f"plot:       {p}")
    print(f"view it: jaxsim view {paths['trajectory']}")
