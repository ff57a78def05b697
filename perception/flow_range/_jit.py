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

import functools
from collections.abc import Callable
from typing import Any, TypeVar

import numba

__all__ = ["CHUNK_ROWS", "kernel", "device", "prange"]

prange = numba.prange

#: image rows per chunk of a parallel loop
CHUNK_ROWS = 8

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


#: decorator of a helper inlined into the kernels (the per-pixel maths shared by several kernels)
device = numba.njit(cache=True, error_model="numpy", inline="always")
