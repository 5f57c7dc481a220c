"""Why does a batched program with several independent solves in flight hang on the CPU
above a batch of 128, and do LAPACK calls of at most ``jaxsim.spd.LAPACK_CHUNK`` matrices
(``jaxsim.spd`` method ``"step"``) lift it?

    python experiments/cpu_vmap_hang_batched_solve.py [--batches 128,129,256,1024]
        [--methods cholesky,step] [--timeout 60] [--out DIR]

Each batch size and solve method runs, in a child process with a time limit, the smallest
program found that hangs the way the walking controller vmapped wider than 128 did: a
``lax.scan`` whose body holds eight independent batched Cholesky solves
(``jaxsim.spd.factored_solve``, 32 x 32, float32; the walking QP's solves are such solves,
batched by ``vmap``). By ``"cholesky"`` each is one library call on the whole batch:
jaxlib's LAPACK FFI kernel of a triangular solve (``lapack_strsm_ffi``), which above a
batch of 128 splits the batch into tasks on XLA's intra-op thread pool
(``jax::ParallelBatchMap``) and blocks the pool thread that runs it on a
``BlockingCounter`` until they finish. XLA's thunk executor runs independent solves on
the pool's threads at once, so every pool thread can end up blocked waiting for tasks
that only a free pool thread could run: the process sleeps in futex waits for ever
(native stacks of the hung walking chunk and of this program, by ``gdb -p PID -batch -ex
"thread apply all bt"``, both show two pool threads in ``lapack_strsm_ffi`` ->
``ParallelBatchMap`` -> ``BlockingCounter::Wait``). By ``"step"`` the batch is solved in
calls of at most ``LAPACK_CHUNK`` matrices, which LAPACK runs on the calling thread.
Writes ``DIR/cpu-vmap-hang.json`` (per method and batch: ok or hung, seconds; command,
versions, machine).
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
from jaxsim import spd
batch, method, n, k = int(sys.argv[1]), sys.argv[2], 32, 8
rng = np.random.default_rng(0)
L = np.tril(rng.normal(size=(k, batch, n, n))).astype(np.float32) + n * np.eye(n, dtype=np.float32)
b = rng.normal(size=(batch, n)).astype(np.float32)
solve = jax.vmap(lambda L, b: spd.factored_solve(L, b, method))

@jax.jit
def f(L, b):
    def body(x, _):
        return sum(solve(L[i], jnp.sin(x + i)) for i in range(k)), None
    return jax.lax.scan(body, b, None, length=20)[0]

for _ in range(5):
    jax.block_until_ready(f(L, b))
"""


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--batches", default="128,129,256,1024")
    ap.add_argument("--methods", default="cholesky,step",
                    help="jaxsim.spd solve methods, comma-separated")
    ap.add_argument("--timeout", type=float, default=60.0, help="seconds per run")
    ap.add_argument("--out", default=None)
    args = ap.parse_args(argv)
    results = {}
    for method in args.methods.split(","):
        results[method] = {}
        for batch in (int(b) for b in args.batches.split(",")):
            t0 = time.perf_counter()
            try:
                r = subprocess.run([sys.executable, "-c", CHILD, str(batch), method],
                                   capture_output=True, text=True, timeout=args.timeout)
                state = "ok" if r.returncode == 0 else f"failed (exit {r.returncode})"
            except subprocess.TimeoutExpired:
                state = "hung"
            seconds = time.perf_counter() - t0
            results[method][str(batch)] = {"state": state, "seconds": seconds}
            print(f"{method} batch {batch}: {state} ({seconds:.1f} s)", flush=True)
    if args.out:
        from jaxsim.bench import environment

        path = Path(args.out) / "cpu-vmap-hang.json"
        path.parent.mkdir(parents=True, exist_ok=True)
        question = ("why a vmap wider than 128 hangs on the CPU, and whether LAPACK calls "
                    "of at most LAPACK_CHUNK matrices lift it")
        path.write_text(json.dumps({"question": question, "timeout_s": args.timeout,
                                    "results": results,
                                    "environment": environment(" ".join(["python"] + sys.argv))},
                                   indent=2) + "\n")
        print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
