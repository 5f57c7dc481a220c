"""Do the robot descriptions people have load, and are their dynamics right?

Every URDF of the ``example-robot-data`` package (a test extra): loaded as ``jaxsim check``
loads it (inertia repair on, the package's own folder for ``package://`` meshes), then
checked against MuJoCo C and Pinocchio at ``--states`` random states (MJX is left out to
keep the survey short; ``jaxsim check MODEL`` adds it). Writes one JSON row per file: how
it loaded (as written, repaired and which bodies, or refused and why) and the largest
relative error of the check. ``python experiments/public_urdfs_load_and_check.py --out
experiments/results/cpu/public-urdfs.json``.
"""

from __future__ import annotations

import argparse
import importlib.metadata
import json
import sys
import warnings
from pathlib import Path



def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", required=True, help="JSON file to write")
    p.add_argument("--states", type=int, default=3, help="random states per model (3)")
    a = p.parse_args(argv)
    import jax

    jax.config.update("jax_enable_x64", True)
    from jaxsim.bench.timing import environment
    from jaxsim.check import check_model
    from jaxsim.load import ModelError, load_mjmodel

    robots = Path(importlib.metadata.distribution("example-robot-data").locate_file(
        "cmeel.prefix/share/example-robot-data/robots"))
    rows = []
    for path in sorted(robots.glob("*/*/*.urdf")):
        row = {"urdf": str(path.relative_to(robots))}
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            try:
                as_written = load_mjmodel(str(path), package_dirs=[robots.parent],
                                          repair_inertia=False)
                row["loads_as_written"] = True
                del as_written
            except ModelError:
                row["loads_as_written"] = False
            try:
                loaded = load_mjmodel(str(path), package_dirs=[robots.parent])
            except ModelError as e:
                row.update(status="refused", why=str(e).split(": ", 1)[1])
                rows.append(row)
                print(row["urdf"], "refused", flush=True)
                continue
            row.update(repaired=list(loaded.repaired), nv=int(loaded.mjmodel.nv))
            if loaded.mjmodel.nv == 0:
                row["status"] = "no joints"
            else:
                report = check_model(loaded, n_states=a.states, use_mjx=False)
                row.update(status="pass" if report.passed else "fail",
                           max_error=max(report.errors.values()), errors=report.errors)
        rows.append(row)
        print(row["urdf"], row["status"], row.get("max_error"), flush=True)
    summary = {"files": len(rows),
               "loaded": sum(r["status"] != "refused" for r in rows),
               "loaded_as_written": sum(r["loads_as_written"] for r in rows),
               "pass": sum(r["status"] == "pass" for r in rows),
               "fail": sum(r["status"] == "fail" for r in rows),
               "refused": sum(r["status"] == "refused" for r in rows)}
    out = {"experiment": "public_urdfs_load_and_check",
           "package": f"example-robot-data {importlib.metadata.version('example-robot-data')}",
           "summary": summary, "rows": rows,
           "env": environment("python experiments/public_urdfs_load_and_check.py "
                              + " ".join(argv if argv is not None else sys.argv[1:]))}
    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    Path(a.out).write_text(json.dumps(out, indent=1) + "\n")
    print(json.dumps(summary))
    return 0 if summary["fail"] == 0 else 1


if __name__ == "__main__":
    raise SystemExit(main())
