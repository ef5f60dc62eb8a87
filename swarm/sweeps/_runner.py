"""Where the runs run: in this process, in local worker processes, or on a Dask cluster.

Jobs go in chunks to the workers; each worker runs its chunk through the batched engine
(:func:`engine`) and sends back each run's summary (a small dict), never the arrays. Local
workers are a :class:`concurrent.futures.ProcessPoolExecutor` with the spawn context (no
fork of a process holding numba's threads); a cluster is Dask distributed (``--cluster
tcp://HOST:8786`` or ``DASK_SCHEDULER_ADDRESS``), the same futures API.
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import logging
import math
import multiprocessing
import os
import re
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

from swarm.config.scenario import ConfigError
from swarm.sweeps._grid import Job

# (run id, summary or None, error text or None)
Outcome = tuple[str, dict[str, Any] | None, str | None]
CONNECT_TIMEOUT_S = 30.0
_ADDRESS = re.compile(r"(tcp|tls|ws|wss|inproc|ucx)://\S+")


def _run_each(jobs, solver=None, *, progress=None, traces=True):
    """One run per job, as :func:`swarm.api.dispatch` does (faulted with rules)."""
    from swarm.sim import faulted, inprocess

    out = []
    for i, (sc, rules) in enumerate(jobs):
        rules = list(rules)
        out.append(faulted.run(sc, solver, rules=rules) if rules else inprocess.run(sc, solver))
        if progress is not None:
            progress(i + 1, len(jobs))
    return out


def engine() -> Callable[..., list]:
    """``run_batch(jobs, solver, *, progress, traces)``: :func:`swarm.sim.batch.run_batch`
    when it is installed, else one :func:`swarm.sim.inprocess.run` /
    :func:`swarm.sim.faulted.run` per job (the same results, one after the other)."""
    try:
        from swarm.sim.batch import run_batch
    except ModuleNotFoundError as exc:
        if exc.name != "swarm.sim.batch":
            raise
        return _run_each
    return run_batch


_ready = False


def _worker_setup() -> None:
    """Kernels settled once per process; a worker's log notices (safe mode, once per UAV and
    run) are not the sweep's output."""
    global _ready
    if not _ready:
        from swarm.runtime import jit

        jit.ensure_built()
        _ready = True


@contextlib.contextmanager
def _quiet():
    log = logging.getLogger("swarm")
    level = log.level
    log.setLevel(logging.ERROR)
    try:
        yield
    finally:
        log.setLevel(level)


def run_chunk(jobs: Sequence[Job], solver: str | None, record_dir: str | None) -> list[Outcome]:
    """Run a chunk of jobs (in a worker): each run's summary, or its error as text. With
    ``record_dir`` each run's outputs are written to ``<record_dir>/<run id>.mcap``."""
    _worker_setup()
    run_batch = engine()
    traces = record_dir is not None  # the network traces go to recordings; summaries skip them
    with _quiet():
        try:
            results: list | None = run_batch(
                [(j.scenario, j.rules) for j in jobs], solver, traces=traces
            )
        except Exception:  # one bad run must not cost the chunk: each on its own below
            results = None
        out: list[Outcome] = []
        for i, job in enumerate(jobs):
            try:
                res = (
                    results[i]
                    if results is not None
                    else run_batch([(job.scenario, job.rules)], solver, traces=traces)[0]
                )
                summary = res.summary()
                if record_dir is not None:
                    from swarm.recording.outputs import write_mcap

                    write_mcap(res, Path(record_dir) / f"{job.run_id}.mcap")
                out.append((job.run_id, summary, None))
            except Exception as exc:
                out.append((job.run_id, None, f"{type(exc).__name__}: {exc}"))
    return out


def chunks(jobs: Sequence[Job], slots: int, max_size: int = 256) -> list[list[Job]]:
    """About four chunks per worker slot (an even finish; the batched engine runs a chunk's
    runs of one structure in lockstep, so larger is faster), at most ``max_size`` jobs."""
    if not jobs:
        return []
    size = max(1, min(max_size, math.ceil(len(jobs) / (4 * max(slots, 1)))))
    return [list(jobs[i : i + size]) for i in range(0, len(jobs), size)]


def cluster_address(cluster: str | None) -> str | None:
    """``--cluster`` or, without it, ``DASK_SCHEDULER_ADDRESS``; None: local workers."""
    address = cluster or os.environ.get("DASK_SCHEDULER_ADDRESS") or None
    if address is not None and not _ADDRESS.fullmatch(address):
        raise ConfigError(
            f"--cluster {address!r}: expected a Dask scheduler address such as tcp://HOST:8786"
        )
    return address


def execute(
    jobs: Sequence[Job],
    solver: str | None,
    *,
    workers: int,
    cluster: str | None,
    record_dir: Path | None,
) -> Iterator[list[Outcome]]:
    """The outcomes of every job, a chunk at a time as chunks finish (in any order)."""
    rec = None if record_dir is None else str(record_dir)
    if not jobs:
        return
    if cluster is not None:
        yield from _on_dask(jobs, solver, cluster, rec)
    elif workers <= 1:
        for chunk in chunks(jobs, 1):
            yield run_chunk(chunk, solver, rec)
    else:
        ctx = multiprocessing.get_context("spawn")
        with cf.ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as pool:
            futures = [pool.submit(run_chunk, c, solver, rec) for c in chunks(jobs, workers)]
            try:
                for fut in cf.as_completed(futures):
                    yield fut.result()
            except BaseException:  # Ctrl-C or a dead worker: what is done is kept
                for fut in futures:
                    fut.cancel()
                raise


def _on_dask(jobs, solver, address: str, rec: str | None) -> Iterator[list[Outcome]]:
    try:
        from distributed import Client, as_completed
    except ImportError:
        raise ConfigError(
            "--cluster: needs Dask distributed (pip install 'swarm[cluster]')"
        ) from None
    try:
        client = Client(address, timeout=CONNECT_TIMEOUT_S)
    except (OSError, TimeoutError) as exc:
        raise ConfigError(f"--cluster {address!r}: cannot reach the scheduler: {exc}") from None
    with client:
        slots = max(sum(client.nthreads().values()), 1)
        futures = [
            client.submit(run_chunk, c, solver, rec, pure=False) for c in chunks(jobs, slots)
        ]
        try:
            for fut in as_completed(futures):
                yield fut.result()
        finally:
            client.cancel([f for f in futures if not f.done()])
