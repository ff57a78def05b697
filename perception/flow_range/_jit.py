"""The compiler settings of the per-pixel kernels (numba): parallel over image rows, cached on disk.

Every kernel of :mod:`calgraph.perception.flow_range` is compiled with :data:`kernel`:

- ``parallel=True``: the outer loop over image rows is a ``prange`` and runs on all of numba's
  threads (``numba.set_num_threads`` sets how many; default: one per core). Each pixel (or
  each row, for the reductions) is written by exactly one iteration, so the results do not
  depend on the number of threads. The rows are handed out in chunks of :data:`CHUNK_ROWS`
  (``numba.parallel_chunksize``), not split once into one block per thread: on a loaded
  machine a thread that is not scheduled would otherwise hold up the whole kernel (measured
  here at load 8 on 2 cores: 18 ms instead of 0.25 ms for a 640x480 pass).
- ``cache=True``: the machine code is written next to the module (or to numba's user cache) on
  the first call and loaded from there by later processes; a process pays the compilation
  (seconds) once per machine and kernel signature, later only the cache load.
- ``error_model="numpy"``: float division by zero gives inf/NaN like numpy, no exception.
- no ``fastmath``: IEEE semantics (NaN tests, no reassociation), so a kernel evaluates its
  expressions in the order written.
"""

from __future__ import annotations

import contextlib
import functools
from collections.abc import Callable, Iterator
from typing import Any, TypeVar

import numba

__all__ = ["CHUNK_ROWS", "MIN_PIXELS_PER_THREAD", "kernel", "serial", "device", "prange", "threads_by_image_size"]

prange = numba.prange

#: image rows per chunk of a parallel loop
CHUNK_ROWS = 8

#: pixels per thread below which an image's kernels use fewer threads (see :func:`threads_by_image_size`)
MIN_PIXELS_PER_THREAD = 1 << 17

F = TypeVar("F", bound=Callable[..., Any])


def kernel(fn: F) -> F:
    """Compile ``fn`` as a parallel per-pixel kernel (on first call, or from the cache); rows in chunks.

    The compiled dispatcher is the wrapper's ``compiled`` attribute.
    """
    compiled = numba.njit(parallel=True, cache=True, error_model="numpy", nogil=True)(fn)

    @functools.wraps(fn)
    def run(*args: Any) -> Any:
        with numba.parallel_chunksize(CHUNK_ROWS):
            return compiled(*args)

    run.compiled = compiled  # type: ignore[attr-defined]
    return run  # type: ignore[return-value]


#: decorator of a pass that runs once per camera and image size (its result is kept): single-threaded, as a
#: parallel kernel takes about twice as long to compile
serial = numba.njit(cache=True, error_model="numpy", nogil=True)

#: decorator of a helper inlined into the kernels (the per-pixel maths shared by several kernels)
device = numba.njit(cache=True, error_model="numpy", inline="always")


@contextlib.contextmanager
def _threads(n: int) -> Iterator[None]:
    before = numba.get_num_threads()
    numba.set_num_threads(max(1, min(n, before)))
    try:
        yield
    finally:
        numba.set_num_threads(before)


def threads_by_image_size(fn: F) -> F:
    """Run ``fn(frames, ...)`` (frames (..., H, W)) with at most ``H W / MIN_PIXELS_PER_THREAD`` of numba's threads.

    Each kernel ends at a barrier that waits for its slowest thread; on a small image (a coarse pyramid level,
    76,800 pixels at 320x240) a thread's share takes well under a millisecond, and on a loaded machine the
    wait for a descheduled thread takes longer than the split saves. ``numba.set_num_threads`` is local to
    the calling thread and restored on return; the results do not depend on the number of threads.
    """

    @functools.wraps(fn)
    def run(frames: Any, *args: Any, **kwargs: Any) -> Any:
        shape = getattr(frames, "shape", None)
        if shape is None or len(shape) < 2:
            return fn(frames, *args, **kwargs)
        with _threads(int(shape[-1]) * int(shape[-2]) // MIN_PIXELS_PER_THREAD):
            return fn(frames, *args, **kwargs)

    return run  # type: ignore[return-value]
