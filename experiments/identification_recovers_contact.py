"""Does ``jaxsim tune impedance`` recover a known contact law, and how close does our
spring-damper get to MJX's soft contact?

    python experiments/identification_recovers_contact.py --out DIR [--mjx-model PATH]
        [--cases box,humanoid,slide,mjx,mjx-whole] [--jobs 1]

Runs ``jaxsim tune impedance --synthetic --case C`` for each synthetic case C (the box
drop, the humanoid drop and the slide, each fitted from 0.3x and from 3x the truth, then
checked on a held-out motion) into ``DIR/synthetic-C``, and ``jaxsim tune impedance
--against mjx --model M`` (M: MJX's own humanoid test model by default) into ``DIR/mjx``
(50 ms windows, the default) and, with ``--window inf`` (single shooting over the whole
drop), into ``DIR/mjx-whole``;
``--jobs`` of these commands run at a time, as separate processes. Each command resumes
from the checkpoint in its directory, so the experiment rerun after an interruption goes on
where it stopped. Writes ``DIR/identification-recovers-contact.json``: per case, its
command, wall time, exit status, versions and machine, and its ``summary.json`` (every
fit's relative errors, intervals, losses, iterations and times; the MJX mismatch before and
after). A rerun of some cases into the same ``DIR`` keeps the others' entries.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

CASES = ("box", "humanoid", "slide", "mjx", "mjx-whole")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", required=True)
    ap.add_argument("--mjx-model", default=None, help="MJCF for the MJX comparison "
                    "(default: mujoco/mjx/test_data/humanoid/humanoid.xml)")
    ap.add_argument("--cases", default=",".join(CASES))
    ap.add_argument("--jobs", type=int, default=1, help="commands run at a time")
    args = ap.parse_args(argv)
    cases = args.cases.split(",")
    if set(cases) - set(CASES) or args.jobs < 1:
        ap.error(f"--cases: a comma list of {', '.join(CASES)}; --jobs >= 1")
    out = Path(args.out).resolve()
    import mujoco.mjx

    model = args.mjx_model or str(Path(mujoco.mjx.__file__).parent / "test_data" / "humanoid"
                                  / "humanoid.xml")
    py = [sys.executable, "-m", "jaxsim", "tune", "impedance", "--quiet"]
    commands = {}
    for c in cases:
        if c == "mjx":
            commands[c] = py + ["--against", "mjx", "--model", model, "--out", str(out / c)]
        elif c == "mjx-whole":  # the same fit by single shooting over the whole drop
            commands[c] = py + ["--against", "mjx", "--model", model, "--window", "inf",
                                "--out", str(out / c)]
        else:
            commands[c] = py + ["--synthetic", "--case", c, "--out",
                                str(out / f"synthetic-{c}")]
    pending, running, wall, status = list(commands), {}, {}, {}
    while pending or running:
        while pending and len(running) < args.jobs:
            k = pending.pop(0)
            print("$", " ".join(commands[k]), flush=True)
            running[k] = (subprocess.Popen(commands[k], cwd=ROOT), time.perf_counter())
        time.sleep(1.0)
        for k, (proc, t0) in list(running.items()):
            if proc.poll() is not None:
                wall[k], status[k] = time.perf_counter() - t0, proc.returncode
                print(f"[{k}] exit {proc.returncode} after {wall[k]:.0f} s", flush=True)
                del running[k]
    from jaxsim.bench import environment

    path = out / "identification-recovers-contact.json"
    result = {"question": "does the fit recover a known contact law; how close to MJX?",
              "cases": {}}
    if path.exists():  # a rerun of some cases keeps the others
        result["cases"] = json.loads(path.read_text()).get("cases", {})
    env = environment(" ".join(["python"] + sys.argv))
    for k in commands:
        summary = out / (k if k.startswith("mjx") else f"synthetic-{k}") / "summary.json"
        result["cases"][k] = {
            "command": " ".join(commands[k]), "wall_s": wall[k], "exit_status": status[k],
            "environment": env,
            "summary": json.loads(summary.read_text()) if summary.exists() else None}
    path.write_text(json.dumps(result, indent=2) + "\n")
    print(f"wrote {path}")
    return 0 if all(s == 0 for s in status.values()) else 1


if __name__ == "__main__":
    sys.exit(main())
