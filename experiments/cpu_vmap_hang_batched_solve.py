"""Why does the walking chunk vmapped wider than 128 hang on the CPU (``jaxsim.control.run.MAX_VMAP``)?

    python experiments/cpu_vmap_hang_batched_solve.py [--batches 128,129,256] [--timeout 60]
        [--out DIR]

Each batch size runs, in a child process with a time limit, the smallest program found
that hangs the same way: a ``lax.scan`` whose body holds eight independent batched
triangular solves (``lax.linalg.triangular_solve``, 32 x 32, float32; the walking QP's
Cholesky solves are such solves, batched by ``vmap``). On the CPU each one is jaxlib's
LAPACK FFI kernel ``lapack_strsm_ffi``; above a batch of 128 it splits the batch into
tasks on XLA's intra-op thread pool (``jax::ParallelBatchMap``) and blocks the pool
thread that runs it on a ``BlockingCounter`` until they finish. XLA's thunk executor runs
independent solves on the pool's threads at once, so every pool thread can end up
blocked waiting for tasks that only a free pool thread could run: the process sleeps in
futex waits for ever (native stacks of the hung walking chunk and of this program, by
``gdb -p PID -batch -ex "thread apply all bt"``, both show two pool threads in
``lapack_strsm_ffi`` -> ``ParallelBatchMap`` -> ``BlockingCounter::Wait``). Writes
``DIR/cpu-vmap-hang.json`` (per batch: ok or hung, seconds; command, versions, machine).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path


CHILD = """
import sys
import jax, jax.numpy as jnp
import numpy as np
batch, n, k = int(sys.argv[1]), 32, 8
rng = np.random.default_rng(0)
L = np.tril(rng.normal(size=(k, batch, n, n))).astype(np.float32) + n * np.eye(n, dtype=np.float32)
b = rng.normal(size=(batch, n, 1)).astype(np.float32)

@jax.jit
def f(L, b):
    def body(x, _):
        return sum(jax.lax.linalg.triangular_solve(L[i], jnp.sin(x + i), left_side=True,
                                                   lower=True) for i in range(k)), None
    return jax.lax.scan(body, b, None, length=20)[0]

for _ in range(5):
    jax.block_until_ready(f(L, b))
"""


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--batches", default="128,129,256")
    ap.add_argument("--timeout", type=float, default=60.0, help="seconds per batch")
    ap.add_argument("--out", default=None)
    args = ap.parse_args(argv)
    results = {}
    for batch in (int(b) for b in args.batches.split(",")):
        t0 = time.perf_counter()
        try:
            r = subprocess.run([sys.executable, "-c", CHILD, str(batch)], capture_output=True,
                               text=True, timeout=args.timeout)
            state = "ok" if r.returncode == 0 else f"failed (exit {r.returncode})"
        except subprocess.TimeoutExpired:
            state = "hung"
        results[str(batch)] = {"state": state, "seconds": time.perf_counter() - t0}
        print(f"batch {batch}: {state} ({results[str(batch)]['seconds']:.1f} s)", flush=True)
    if args.out:
        from jaxsim.bench import environment

        path = Path(args.out) / "cpu-vmap-hang.json"
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps({"question": "why a vmap wider than 128 hangs on CPU",
                                    "timeout_s": args.timeout, "results": results,
                                    "environment": environment(" ".join(["python"] + sys.argv))},
                                   indent=2) + "\n")
        print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
