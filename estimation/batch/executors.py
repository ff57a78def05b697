"""Executors: where tasks run (in this process, in local worker processes, on a Dask cluster)."""

from __future__ import annotations

import collections
import contextlib
import os
import signal
import statistics
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from typing import Any

from calgraph.estimation.batch.spec import Task
from calgraph.estimation.errors import InputError

__all__ = ["EXECUTORS", "WORKER_ENV", "MAX_LOSSES", "ChunkSizer", "run_chunk"]

EXECUTORS = ("inprocess", "processes", "dask")


def _iter_inprocess(tasks: Sequence[Task], fn: Callable[[Task], dict[str, Any]]) -> Iterator[dict[str, Any]]:
    for t in tasks:
        yield fn(t)


def _lost(task: Task, exc: BaseException) -> dict[str, Any]:
    """Record of a task whose worker died (the executor, not the task, raised)."""
    return {
        "task_id": task.task_id,
        "job": task.job,
        "params": task.params,
        "seed": task.seed,
        "repetition": task.repetition,
        "status": "error",
        "error": {"type": type(exc).__name__, "message": str(exc) or repr(exc)},
        "time_s": None,
        "finished_at": time.time(),
        "worker": None,
    }


#: environment of local worker processes: one BLAS/OpenMP thread each, so N workers use N cores
#: (what Dask's nanny does for its workers too).
WORKER_ENV = {"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}


@contextlib.contextmanager
def _environ(values: Mapping[str, str]) -> Iterator[None]:
    old = {k: os.environ.get(k) for k in values}
    os.environ.update(values)
    try:
        yield
    finally:
        for k, v in old.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


class ChunkSizer:
    """How many tasks go into the next chunk sent to a worker.

    Tasks of a few milliseconds cost more to schedule (pickling, a round trip to the worker, for Dask
    the scheduler's bookkeeping) than to run, so they are sent in chunks that each hold about
    ``target_s`` of work, estimated from the median time of the tasks finished so far. The first
    ``workers`` chunks hold one task each (to measure); no chunk is larger than a share of what is
    left (``remaining / (2 workers)``), so the last chunks still spread over all workers.

    Parameters
    ----------
    workers
        Number of workers the chunks are spread over.
    target_s
        Wanted work per chunk, seconds.
    fixed
        A fixed chunk size instead (``None``: adaptive).
    """

    def __init__(self, workers: int, target_s: float = 0.25, fixed: int | None = None) -> None:
        if fixed is not None and fixed < 1:
            raise InputError(f"expected a chunk size >= 1, got {fixed}", field="--chunk-size")
        self.workers = workers
        self.target_s = target_s
        self.fixed = fixed
        self._times: list[float] = []
        self._handed = 0

    def observe(self, records: Sequence[Mapping[str, Any]]) -> None:
        """Learn from finished records (their ``time_s``)."""
        self._times.extend(float(r["time_s"]) for r in records if isinstance(r.get("time_s"), (int, float)))

    def size(self, remaining: int) -> int:
        """Size of the next chunk when ``remaining`` tasks are left to hand out (>= 1)."""
        self._handed += 1
        if self.fixed is not None:
            return max(1, min(self.fixed, remaining))
        if not self._times or self._handed <= self.workers:
            return 1
        per_task = max(statistics.median(self._times), 1e-6)
        share = max(1, -(-remaining // (2 * self.workers)))
        return max(1, min(int(self.target_s / per_task), share, remaining))


def run_chunk(fn: Callable[[Task], dict[str, Any]], tasks: Sequence[Task]) -> list[dict[str, Any]]:
    """Run tasks one after another in a worker and return their records (what a chunk does)."""
    return [fn(t) for t in tasks]


def _ignore_sigint() -> None:
    """Worker initialiser: Ctrl-C goes to the parent alone, which then stops the workers."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


#: how many times a task may be lost with a dying worker before it is recorded as an error
MAX_LOSSES = 3


def _worker_died(task: Task, losses: int) -> dict[str, Any]:
    exc = RuntimeError(
        f"the worker process died {losses} times while running this task (the last time alone on its worker): "
        "the task itself ends its process (a crash in native code, os._exit, or the memory limit)"
    )
    rec = _lost(task, exc)
    rec["error"]["type"] = "WorkerDied"
    return rec


class _Chunks:
    """The tasks not yet handed out, with the ones lost to a dead worker first, and their loss counts.

    A task lost once is a suspect: suspects go out one at a time, alone on the workers, so a task that
    kills its worker cannot take others with it, and one lost :data:`MAX_LOSSES` times is given up.
    """

    def __init__(self, tasks: Sequence[Task], sizer: ChunkSizer) -> None:
        self.fresh: collections.deque[Task] = collections.deque(tasks)
        self.suspects: collections.deque[Task] = collections.deque()
        self.losses: collections.Counter[str] = collections.Counter()
        self.sizer = sizer

    def __bool__(self) -> bool:
        return bool(self.fresh or self.suspects)

    def take(self, in_flight: int) -> list[Task] | None:
        """The next chunk, or None when nothing may be handed out now."""
        if self.suspects:
            return [self.suspects.popleft()] if in_flight == 0 else None
        if not self.fresh:
            return None
        n = self.sizer.size(len(self.fresh))
        return [self.fresh.popleft() for _ in range(n)]

    def put_back(self, chunk: Sequence[Task]) -> None:
        """Return a chunk that was never sent (the pool broke first), without counting a loss."""
        for t in reversed(chunk):
            (self.suspects if self.losses[t.task_id] else self.fresh).appendleft(t)

    def lost(self, chunk: Sequence[Task]) -> list[dict[str, Any]]:
        """Put a lost chunk back; return the error records of the tasks given up."""
        given_up = []
        for t in chunk:
            self.losses[t.task_id] += 1
            if self.losses[t.task_id] >= MAX_LOSSES:
                given_up.append(_worker_died(t, self.losses[t.task_id]))
            else:
                self.suspects.append(t)
        return given_up


def _stop_pool(pool: Any) -> None:
    """Stop a ProcessPoolExecutor now: cancel what is queued, end its processes, reap them."""
    processes = list(getattr(pool, "_processes", {}).values())  # no public way before Python 3.14
    pool.shutdown(wait=False, cancel_futures=True)
    for proc in processes:
        if proc.is_alive():
            proc.terminate()
    for proc in processes:
        proc.join(timeout=5)
        if proc.is_alive():
            proc.kill()
            proc.join(timeout=5)


def _iter_processes(
    tasks: Sequence[Task], fn: Callable[[Task], dict[str, Any]], workers: int, chunk_size: int | None = None
) -> Iterator[dict[str, Any]]:
    import multiprocessing as mp
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
    from concurrent.futures.process import BrokenProcessPool

    chunks = _Chunks(tasks, ChunkSizer(workers, fixed=chunk_size))
    while chunks:
        # spawn: fresh interpreters (no inherited threads or locks) that read WORKER_ENV at start-up;
        # the pool starts its processes during the first submits, inside the environment block.
        pool = ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn"), initializer=_ignore_sigint)
        in_flight: dict[Any, list[Task]] = {}
        try:
            broken = False
            while (chunks or in_flight) and not broken:
                with _environ(WORKER_ENV):
                    while len(in_flight) < 2 * workers and (chunk := chunks.take(len(in_flight))) is not None:
                        try:
                            in_flight[pool.submit(run_chunk, fn, chunk)] = chunk
                        except BrokenProcessPool:
                            chunks.put_back(chunk)
                            broken = True
                            break
                if broken:
                    break
                done, _ = wait(list(in_flight), return_when=FIRST_COMPLETED)
                for fut in done:
                    chunk = in_flight.pop(fut)
                    exc = fut.exception()
                    if exc is None:
                        records = fut.result()
                        chunks.sizer.observe(records)
                        yield from records
                    elif isinstance(exc, BrokenProcessPool):
                        broken = True
                        yield from chunks.lost(chunk)
                    else:  # the chunk could not be sent or its result not returned (pickling)
                        for t in chunk:
                            yield _lost(t, exc)
            if broken:  # every chunk still in flight went down with the pool: hand them out again
                wait(list(in_flight), timeout=30)  # the pool fails them all at once; let it finish doing so
                for fut, chunk in list(in_flight.items()):
                    if fut.done() and fut.exception() is None:
                        yield from fut.result()
                    else:
                        yield from chunks.lost(chunk)
                in_flight.clear()
        finally:
            _stop_pool(pool)


@contextlib.contextmanager
def _dask_client(workers: int, scheduler: str | None, processes: bool) -> Iterator[Any]:
    try:
        from dask.distributed import Client, LocalCluster
    except ImportError as exc:
        raise InputError("the dask executor needs dask.distributed: pip install 'calgraph[dist]'") from exc
    if scheduler:
        try:
            client = Client(scheduler, timeout=10)
        except OSError as exc:
            raise InputError(f"cannot reach the Dask scheduler at {scheduler}: {exc}", field="--scheduler") from exc
        with client:
            yield client
        return
    with (
        LocalCluster(
            n_workers=workers,
            threads_per_worker=1,
            processes=processes,
            protocol="tcp://",  # also for threads (processes=False), so the scheduler is on loopback TCP
            host="127.0.0.1",
            dashboard_address=None,
            silence_logs=40,  # logging.ERROR
        ) as cluster,
        Client(cluster) as client,
    ):
        yield client


def _iter_dask(
    tasks: Sequence[Task],
    fn: Callable[[Task], dict[str, Any]],
    workers: int,
    scheduler: str | None,
    processes: bool,
    chunk_size: int | None = None,
) -> Iterator[dict[str, Any]]:
    from dask.distributed import wait

    with _dask_client(workers, scheduler, processes) as client:
        n_workers = max(1, len(client.scheduler_info().get("workers", {})) or workers)
        chunks = _Chunks(tasks, ChunkSizer(n_workers, fixed=chunk_size))
        in_flight: dict[Any, list[Task]] = {}
        try:
            while chunks or in_flight:
                while len(in_flight) < 2 * n_workers and (chunk := chunks.take(len(in_flight))) is not None:
                    key = f"calgraph-chunk-{chunk[0].task_id}-{len(chunk)}-{chunks.losses[chunk[0].task_id]}"
                    in_flight[client.submit(run_chunk, fn, chunk, key=key, pure=False)] = chunk
                done = wait(list(in_flight), return_when="FIRST_COMPLETED").done
                for fut in done:
                    chunk = in_flight.pop(fut)
                    if fut.status == "error":
                        # run_task never raises, so an error here is the chunk's worker dying
                        # (KilledWorker once Dask's own retries are used up) or a pickling failure
                        exc = fut.exception()
                        if type(exc).__name__ == "KilledWorker":
                            yield from chunks.lost(chunk)
                        else:
                            for t in chunk:
                                yield _lost(t, exc)
                    else:
                        records = fut.result()
                        chunks.sizer.observe(records)
                        yield from records
        finally:
            client.cancel(list(in_flight))
