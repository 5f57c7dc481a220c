"""Run the benchmark tables (each in its own process) and write their JSON into a results dir.

    python experiments/bench.py --out runs/bench-cpu                     # every table
    python experiments/bench.py --out runs/bench-gpu --threads 12 --table throughput-mjx \
        --table throughput-ours                                          # some tables
    python experiments/bench.py --out runs/bench-gpu --report-file runs/bench-gpu.md

Takes the flags of ``jaxsim bench`` (``python -m jaxsim bench --help``) plus
``--report-file FILE``: also write the markdown of every JSON in ``--out`` to FILE (the
tables of BENCHMARKS.md). On the GPU machine run it from the checkout with
``PYTHONPATH=$PWD`` (see BENCHMARKS.md for the exact commands used).
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def main(argv: list[str]) -> int:
    from jaxsim import bench
    from jaxsim.cli import main as cli_main

    report_file = None
    if "--report-file" in argv:
        i = argv.index("--report-file")
        report_file = argv[i + 1]
        argv = argv[:i] + argv[i + 2:]
    rc = cli_main(["bench", *argv])
    if report_file:
        out = "runs/bench"
        if "--out" in argv:
            out = argv[argv.index("--out") + 1]
        Path(report_file).write_text(bench.report(out))
        print(f"wrote {report_file}")
    return rc


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
