"""Running a sweep: chunks sized from the memory per rollout, sharded over the local devices,
written atomically (a rerun skips them), shared between processes (``jax.distributed``)."""

from __future__ import annotations

import json
import os
import sys
import tempfile
import time as _time
import zipfile
import zlib
from pathlib import Path

import numpy as np

from jaxsim import compile_cache
from jaxsim.sweep import outputs
from jaxsim.sweep.definition import (CHUNK_DIR, CHUNKING_FILE, DEFINITION_FILE, METRICS,
                                     REASON_CODE, SweepInputError, available_host_bytes,
                                     host_bytes_estimate, sweep_points)
from jaxsim.sweep.scenarios import Program, build_program, program_values, rollout_noise


def device_mesh():
    """A 1-D ``Mesh`` named ``"batch"`` over this process's devices."""
    import jax
    from jax.sharding import Mesh

    return Mesh(np.asarray(jax.local_devices()), ("batch",))


def chunk_size(program: Program, n_rollouts: int, n_devices: int,
               memory_bytes: int) -> tuple[int, str]:
    """Rollouts per chunk and why: as many as a quarter of ``memory_bytes`` holds at the
    program's estimate per rollout, at most ``n_rollouts``; a multiple of ``n_devices``
    (the shards are equal)."""
    fit = max(1, memory_bytes // 4 // max(program.bytes_per_rollout, 1))
    n, why = min(fit, n_rollouts), (f"~{program.bytes_per_rollout / 1e6:.2f} MB per "
                                    f"rollout, a quarter of {memory_bytes / 1e9:.1f} GB")
    if n == n_rollouts and n < fit:
        why += f"; all {n_rollouts} rollouts fit"
    return max(n_devices, -(-n // n_devices) * n_devices), why


def _memory_bytes(device) -> int:
    """The device's memory limit (bytes), or the host's available memory for a device
    that does not say (the CPU)."""
    stats = device.memory_stats() if hasattr(device, "memory_stats") else None
    if stats and stats.get("bytes_limit"):
        return int(stats["bytes_limit"])
    return available_host_bytes()


def chunks_of(n: int, size: int) -> list[tuple[int, int]]:
    """Rollouts ``0..n-1`` as consecutive ``(start, stop)`` ranges of ``size`` (the last
    one shorter)."""
    return [(a, min(a + size, n)) for a in range(0, n, size)]


def process_share(chunks: list, process_index: int, process_count: int) -> list:
    """The chunks process ``process_index`` of ``process_count`` runs: every
    ``process_count``-th, starting at its index (together they cover every chunk once)."""
    return chunks[process_index::process_count]


def _compiled(program: Program, mesh):
    """The chunk program: ``vmap`` of the rollout, the batch axis sharded over ``mesh``
    (one per program and mesh)."""
    import jax
    from jax.sharding import NamedSharding, PartitionSpec

    key = tuple(d.id for d in mesh.devices.ravel())
    if key not in program.compiled:
        batch = NamedSharding(mesh, PartitionSpec("batch"))
        whole = NamedSharding(mesh, PartitionSpec())
        program.compiled[key] = jax.jit(jax.vmap(program.rollout, in_axes=(None, 0, 0)),
                                        in_shardings=(whole, batch, batch),
                                        out_shardings=batch)
    return program.compiled[key]


def run_rows(program: Program, rows: np.ndarray, eps: np.ndarray, size: int,
             mesh=None) -> dict:
    """Metrics ``{name: (n,)}`` in the program's precision (and the divergence reason's
    index, :data:`~jaxsim.sweep.definition.REASON_CODE`) of ``n <= size`` rollouts:
    ``rows`` (n, P) their parameter values in the program's order
    (:func:`~jaxsim.sweep.scenarios.program_values`), ``eps`` (n, nv) their standard
    normal draws; one chunk of ``size`` rollouts (padded with copies of the last, dropped
    from the result) through the program's compiled chunk, its batch axis sharded over
    ``mesh`` (default :func:`device_mesh`). Chunks of one size and mesh reuse one
    compilation."""
    import jax
    import jax.numpy as jnp
    from jax.sharding import NamedSharding, PartitionSpec

    mesh = device_mesh() if mesh is None else mesh
    n = len(rows)
    if not 0 < n <= size:
        raise ValueError(f"run_rows: {n} rows for a chunk of {size}")
    pad = size - n
    vals = np.concatenate([rows, np.repeat(rows[-1:], pad, 0)])
    eps = np.concatenate([eps, np.repeat(eps[-1:], pad, 0)])
    base = jax.device_put(program.base, NamedSharding(mesh, PartitionSpec()))
    res = _compiled(program, mesh)(base, jnp.asarray(vals, program.dtype),
                                   jnp.asarray(eps, program.dtype))
    return {k: np.asarray(v, program.dtype)[:n] for k, v in res.items()}


def _chunk_path(out: Path, start: int, stop: int) -> Path:
    return out / CHUNK_DIR / f"rollouts-{start:07d}-{stop:07d}.npz"


def _atomic_write(path: Path, write) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name + ".", suffix=".tmp")
    os.close(fd)
    try:
        write(tmp)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def _save_npz(path, arrays: dict) -> None:
    with open(path, "wb") as f:
        np.savez(f, **arrays)


def _done(out: Path, n: int, metrics) -> np.ndarray:
    """(n,) bool: rollouts whose chunk file exists and reads back whole, with every one of
    ``metrics`` for each of its rollouts. A damaged chunk file (truncated, not an archive,
    unreadable, a metric missing or short) is named on stderr and removed, so its
    rollouts are run again."""
    done = np.zeros(n, bool)
    for p in (out / CHUNK_DIR).glob("rollouts-*-*.npz"):
        a, b = (int(x) for x in p.stem.split("-")[1:3])
        try:
            with np.load(p, allow_pickle=False) as f:
                arrays = {k: f[k] for k in f.files}
            short = [k for k in metrics if k not in arrays or arrays[k].shape != (b - a,)]
            if short:
                raise ValueError(f"no {b - a} values of {short[0]!r}")
        except (OSError, ValueError, EOFError, zipfile.BadZipFile, zlib.error) as e:
            print(f"sweep: chunk file {p} is damaged ({type(e).__name__}: {e}); its "
                  f"rollouts {a}-{b} run again", file=sys.stderr)
            p.unlink(missing_ok=True)
            continue
        done[a:b] = True
    return done


def _load_results(out: Path, n: int, metrics) -> dict:
    res = {k: np.full(n, np.nan) for k in metrics}
    for p in sorted((out / CHUNK_DIR).glob("rollouts-*-*.npz")):
        a, b = (int(x) for x in p.stem.split("-")[1:3])
        with np.load(p) as f:
            for k in metrics:
                res[k][a:b] = f[k]
    return res


def definition_text(defn: dict) -> str:
    """The definition as ``sweep.json`` stores it (sorted keys: equal sweeps, equal text)."""
    return json.dumps(defn, indent=2, sort_keys=True) + "\n"


def check_out_dir_holds(out: Path, defn: dict, overwrite: bool) -> bool:
    """Whether ``out`` holds another sweep (a ``sweep.json`` of another definition); raises
    :class:`SweepInputError` for one unless ``overwrite``. Writes nothing."""
    path = Path(out) / DEFINITION_FILE
    other = path.exists() and path.read_text() != definition_text(defn)
    if other and not overwrite:
        raise SweepInputError(f"{out} holds another sweep (its {DEFINITION_FILE} differs "
                              f"from these arguments): use another --out or --overwrite")
    return other


def prepare_out_dir(out: Path, defn: dict, overwrite: bool) -> None:
    """Store the definition in ``out`` (``sweep.json``); refuse another sweep's directory
    unless ``overwrite``, which removes its chunks, chunk size, table, summary and run
    files."""
    if check_out_dir_holds(out, defn, overwrite):
        for sub in (CHUNK_DIR, "trajectories"):
            for p in (out / sub).glob("*"):
                p.unlink()
        for name in ("results.csv", "summary.json", CHUNKING_FILE):
            (out / name).unlink(missing_ok=True)
    out.mkdir(parents=True, exist_ok=True)
    text = definition_text(defn)
    _atomic_write(out / DEFINITION_FILE, lambda tmp: Path(tmp).write_text(text))


def _chunking(out: Path, pid: int, requested: int | None, estimate, say,
              facts: dict) -> tuple[int, str]:
    """The sweep's chunk size and why, the same in every process and every rerun:
    ``requested`` where given (the same command line everywhere); else process 0's
    ``estimate()``, or the size recorded in ``DIR/chunks.json`` by an earlier run of this
    sweep (so that a resumed sweep computes the same chunks), recorded there for the
    other processes, which wait for it, with ``facts`` (the device count, precision and
    settings record: what else the rows' rounding depends on). A ``requested`` size other
    than that of the chunks already written is refused (:class:`SweepInputError`)."""
    path = out / CHUNKING_FILE
    if requested is not None:
        if path.exists() and any((out / CHUNK_DIR).glob("rollouts-*-*.npz")):
            had = json.loads(path.read_text())["chunk_size"]
            if had != requested:
                raise SweepInputError(f"{out} holds chunks of {had} rollouts of this sweep: "
                                      f"resume with --chunk-size {had} (or without it), or "
                                      f"use another --out")
        size, why = requested, "--chunk-size"
    elif pid != 0:
        _wait_for(path.exists, f"process 0 to write {CHUNKING_FILE}", say)
        rec = json.loads(path.read_text())
        return rec["chunk_size"], rec["reason"]
    elif path.exists():
        rec = json.loads(path.read_text())
        return rec["chunk_size"], f"{rec['reason']}; recorded in {CHUNKING_FILE}"
    else:
        size, why = estimate()
    if pid == 0:
        text = json.dumps({"chunk_size": size, "reason": why, **facts}, indent=2) + "\n"
        _atomic_write(path, lambda tmp: Path(tmp).write_text(text))
    return size, why


def run_sweep(loaded, defn: dict, out_dir, *, overwrite: bool = False, progress: bool = True,
              chunk: int | None = None, after_chunk=None, say=None) -> dict | None:
    """Run a checked definition into ``out_dir``: the chunks not yet there (this process's
    share), then (process 0) ``results.csv``, ``summary.json``, plots and the saved
    trajectories. ``chunk``: rollouts per chunk (default: the size an earlier run of this
    sweep recorded in ``chunks.json``, else process 0's :func:`chunk_size`; each device
    count pads a chunk to a multiple of itself);
    ``after_chunk(start, stop)`` is called after each chunk is written; ``say`` prints a
    line (default stderr). Returns the summary (``None`` on processes other than 0)."""
    import jax

    say = say or (lambda s: print(s, file=sys.stderr))
    out = Path(out_dir)
    pid = jax.process_index()
    program = build_program(loaded, defn)  # (its input errors before anything is written)
    check_sweep_fits(program, defn, out, chunk, jax.default_backend(),
                     _memory_bytes(jax.local_devices()[0]))
    if pid != 0:
        return _run_sweep(program, defn, out, overwrite, progress, chunk, after_chunk, say)
    check_out_dir_holds(out, defn, overwrite)
    lock = acquire_sweep_lock(out)
    try:
        return _run_sweep(program, defn, out, overwrite, progress, chunk, after_chunk, say)
    finally:
        lock.unlink(missing_ok=True)


def memory_estimate(program: Program, defn: dict, chunk: int | None) -> dict:
    """Bytes a sweep takes (estimates) before it allocates them: ``tables`` on the host
    (points, program rows, results, ``results.csv``:
    :func:`~jaxsim.sweep.definition.host_bytes_estimate`), ``trajectory`` (the host
    arrays of one saved trajectory, made one at a time; 0 without
    ``--save-trajectories``), ``trajectory_files`` (the disk of all of them) and ``chunk``
    (the device memory of a ``chunk`` of rollouts, 0 when the size is left to
    :func:`chunk_size`)."""
    names, _ = program_values(defn)
    n = len(sweep_points(defn)[1])
    k = min(defn["save_trajectories"], n)
    return {"tables": host_bytes_estimate(n, len(names), len(METRICS[defn["scenario"]]) + 1),
            "trajectory": program.trajectory_bytes if k else 0,
            "trajectory_files": k * program.trajectory_bytes,
            "chunk": (chunk or 0) * program.bytes_per_rollout}


def check_sweep_fits(program: Program, defn: dict, out: Path, chunk: int | None,
                     backend: str, device_bytes: int) -> None:
    """Refuse (:class:`SweepInputError`, naming the estimate and the limit) a sweep whose
    :func:`memory_estimate` does not fit before anything is written: its host parts (and,
    on the CPU, its chunk) above half the host memory available
    (:func:`jaxsim.sim.available_host_bytes`), a requested ``chunk`` above half the
    device's memory ``device_bytes``, or its trajectory files above the free disk of
    ``out``."""
    import shutil

    need = memory_estimate(program, defn, chunk)
    host = need["tables"] + need["trajectory"] + (need["chunk"] if backend == "cpu" else 0)
    have = available_host_bytes()
    gb = lambda b: f"{b / 1e9:.3g} GB"
    if host > have // 2:
        raise SweepInputError(
            f"this sweep needs ~{gb(host)} of host memory (tables {gb(need['tables'])}, one "
            f"saved trajectory {gb(need['trajectory'])}, chunk "
            f"{gb(need['chunk'] if backend == 'cpu' else 0)}); the limit is half of the "
            f"{gb(have)} available here: use fewer rollouts, a shorter --duration, a smaller "
            f"--chunk-size or fewer --save-trajectories")
    if backend != "cpu" and need["chunk"] > device_bytes // 2:
        raise SweepInputError(
            f"--chunk-size {chunk}: ~{gb(need['chunk'])} of device memory; the limit is half "
            f"of the device's {gb(device_bytes)}: use a smaller --chunk-size or leave it out")
    folder = Path(out)
    while not folder.exists() and folder != folder.parent:
        folder = folder.parent
    free = shutil.disk_usage(folder).free
    if need["trajectory_files"] > free:
        raise SweepInputError(
            f"--save-trajectories {defn['save_trajectories']}: ~"
            f"{gb(need['trajectory_files'])} of run files; {folder} has {gb(free)} free")


LOCK_FILE = "sweep.lock"
"""The file a sweep's process 0 holds in its ``--out`` folder while it writes there: JSON
``{"pid": ..., "host": ...}`` of its owner."""


def acquire_sweep_lock(out: Path) -> Path:
    """Create ``out/sweep.lock`` for this process (``out`` is made if missing); returns its
    path. Refuses (:class:`SweepInputError`, naming the owner) a folder whose lock belongs
    to a live process on this host, or to a process on another host (which cannot be
    checked from here); a lock left by a process of this host that is gone is taken over,
    with one line saying so."""
    import socket

    out.mkdir(parents=True, exist_ok=True)
    path = out / LOCK_FILE
    me = json.dumps({"pid": os.getpid(), "host": socket.gethostname()})
    for _ in range(2):
        try:
            fd = os.open(path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
        except FileExistsError:
            try:
                owner = json.loads(path.read_text())
                pid, host = int(owner["pid"]), str(owner["host"])
            except (OSError, ValueError, KeyError, TypeError):
                pid, host = None, None
            if host is not None and host != socket.gethostname():
                raise SweepInputError(f"{out} is being written by process {pid} on {host} "
                                      f"({LOCK_FILE}); wait for it, use another --out, or "
                                      f"delete {path} if that sweep is gone") from None
            if pid is not None and _alive(pid):
                raise SweepInputError(f"{out} is being written by another sweep (process "
                                      f"{pid}, {LOCK_FILE}); wait for it or use another "
                                      f"--out") from None
            print(f"sweep: {path} was left by process {pid}, which is gone; taking it over",
                  file=sys.stderr)
            path.unlink(missing_ok=True)
            continue
        with os.fdopen(fd, "w") as f:
            f.write(me + "\n")
        return path
    raise SweepInputError(f"{out}: could not take {LOCK_FILE} (another sweep is starting "
                          f"there)")


def _alive(pid: int) -> bool:
    """Whether a process ``pid`` exists on this host."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _run_sweep(program, defn: dict, out: Path, overwrite: bool, progress: bool, chunk,
               after_chunk, say) -> dict | None:
    """:func:`run_sweep` after its checks (process 0 holds the folder's lock)."""
    import jax

    pid, pcount = jax.process_index(), jax.process_count()
    text = definition_text(defn)
    if pid == 0:
        prepare_out_dir(out, defn, overwrite)
    else:  # process 0 clears another sweep's chunks before it writes this definition
        path = out / DEFINITION_FILE
        _wait_for(lambda: path.exists() and path.read_text() == text,
                  f"process 0 to write this sweep's {DEFINITION_FILE}", say)
    names, values = sweep_points(defn)
    _, program_rows = program_values(defn)
    n = len(values)
    metrics = METRICS[defn["scenario"]] + (REASON_CODE,)
    for note in program.notes:
        say(f"jaxsim: warning: {note}")
    mesh = device_mesh()
    ndev = mesh.devices.size
    facts = {"device_count": ndev, "process_count": pcount,
             "precision": str(np.dtype(program.dtype)), "settings": program.record}
    size, why = _chunking(out, pid, chunk, lambda: chunk_size(
        program, n, ndev, _memory_bytes(jax.local_devices()[0])), say, facts)
    settings_text = np.asarray(json.dumps(program.record))
    # every process splits all rollouts the same way, then skips what is already written
    done = _done(out, n, metrics)
    mine = [(a, b) for a, b in process_share(chunks_of(n, size), pid, pcount)
            if not done[a:b].all()]
    say(f"sweep: {n} rollouts of {defn['scenario']}, {int(done.sum())} done before; chunks of "
        f"{size} ({why}) over {ndev} device(s), process {pid} of {pcount} runs "
        f"{len(mine)} chunk(s)")
    bar = None
    if progress and mine:
        from tqdm import tqdm

        bar = tqdm(total=sum(b - a for a, b in mine), unit="rollout", desc="sweep",
                   file=sys.stderr, bar_format="{l_bar}{bar}| {n_fmt}/{total_fmt} "
                   "[{elapsed}<{remaining} left, {rate_noinv_fmt}]")
    t_start = _time.perf_counter()
    first = None
    for a, b in mine:
        t0 = _time.perf_counter()
        eps = rollout_noise(defn["seed"], a, b, program.nv)
        res = run_rows(program, program_rows[a:b], eps, -(-size // ndev) * ndev, mesh)
        _atomic_write(_chunk_path(out, a, b),
                      lambda tmp: _save_npz(tmp, dict(res, settings=settings_text)))
        if first is None:
            first = (b - a, _time.perf_counter() - t0)
        if bar is not None:
            bar.update(b - a)
        if after_chunk is not None:
            after_chunk(a, b)
    if bar is not None:
        bar.close()
    own_wall = _time.perf_counter() - t_start
    if pid != 0:
        return None
    _wait_for(lambda: _done(out, n, metrics).all(), "the other processes' chunks", say)
    wall = _time.perf_counter() - t_start
    ran = n - int(done.sum())  # by every process
    results = _load_results(out, n, metrics)
    status = outputs.rollout_status(results)
    table = outputs.results_csv(names, values, results, status,
                                float64=np.dtype(program.dtype) == np.float64)
    _atomic_write(out / "results.csv", lambda tmp: Path(tmp).write_text(table))
    own = sum(b - a for a, b in mine)
    steady = (own - first[0]) / (own_wall - first[1]) if first and own > first[0] else None
    timing = {"wall_time_s": wall, "rollouts_run": ran,
              "first_chunk_s": first[1] if first else None,
              "process0_rollouts_per_s_after_first_chunk": steady,
              "chunk_size": size, "chunk_size_reason": why, "sim_seconds": program.sim_seconds,
              "devices": [str(d) for d in jax.devices()], "device_count": jax.device_count(),
              "processes": pcount, **compile_cache.timings()}
    summary = outputs.summarize(defn, names, values, results, status, timing,
                                record=program.record)
    saved = outputs.save_trajectories(program, defn, program_rows, results, status, out)
    summary["trajectories"] = [str(p) for p in saved]
    plots = outputs.plot_sweep(names, values, results, status, out, defn["scenario"],
                               log=defn["log"])
    summary["plots"] = [str(p) for p in plots]
    _atomic_write(out / "summary.json",
                  lambda tmp: Path(tmp).write_text(json.dumps(summary, indent=2) + "\n"))
    return summary


def _wait_for(ready, what: str, say, poll_s: float = 1.0) -> None:
    """Poll ``ready()`` every ``poll_s`` s (saying once what it waits for)."""
    if not ready():
        say(f"sweep: waiting for {what}")
    while not ready():
        _time.sleep(poll_s)


def initialize_processes(args) -> None:
    """``jax.distributed.initialize`` when a coordinator is given (``--coordinator`` /
    ``JAXSIM_COORDINATOR``, ``--num-processes`` / ``JAXSIM_NUM_PROCESSES``,
    ``--process-id`` / ``JAXSIM_PROCESS_ID``); nothing for one process."""
    addr = args.coordinator or os.environ.get("JAXSIM_COORDINATOR")
    if not addr:
        return
    import jax

    count = args.num_processes or int(os.environ.get("JAXSIM_NUM_PROCESSES", "0"))
    pid = args.process_id if args.process_id is not None else int(
        os.environ.get("JAXSIM_PROCESS_ID", "-1"))
    if count < 1 or not 0 <= pid < count:
        raise SweepInputError("--coordinator needs --num-processes N >= 1 and --process-id "
                              "in 0..N-1")
    jax.distributed.initialize(coordinator_address=addr, num_processes=count, process_id=pid)
