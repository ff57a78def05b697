"""Executors: where tasks run (in this process, in local worker processes, on a Dask cluster)."""

from __future__ import annotations

import contextlib
import os
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from typing import Any

from calgraph.estimation.batch.spec import Task
from calgraph.estimation.errors import InputError

__all__ = ["EXECUTORS", "WORKER_ENV"]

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


def _iter_processes(
    tasks: Sequence[Task], fn: Callable[[Task], dict[str, Any]], workers: int
) -> Iterator[dict[str, Any]]:
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor, as_completed

    # spawn: fresh interpreters (no inherited threads or locks) that read WORKER_ENV at start-up;
    # the pool starts its processes during the submits, inside the environment block.
    with ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn")) as pool:
        with _environ(WORKER_ENV):
            futures = {pool.submit(fn, t): t for t in tasks}
        try:
            for fut in as_completed(futures):
                exc = fut.exception()
                yield _lost(futures[fut], exc) if exc is not None else fut.result()
        finally:
            for fut in futures:
                fut.cancel()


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
) -> Iterator[dict[str, Any]]:
    from dask.distributed import as_completed

    with _dask_client(workers, scheduler, processes) as client:
        futures = {client.submit(fn, t, key=f"calgraph-task-{t.task_id}", pure=False): t for t in tasks}
        try:
            for fut in as_completed(list(futures)):
                if fut.status == "error":
                    yield _lost(futures[fut], fut.exception())
                else:
                    yield fut.result()
        finally:
            client.cancel(list(futures))
