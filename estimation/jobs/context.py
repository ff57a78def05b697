"""What a job function gets besides its parameters: the shared state, the seed, and output callbacks."""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from typing import Any, TypeVar

import numpy as np

from calgraph.estimation.state.store import SharedState

__all__ = ["RunContext", "LogFn", "ProgressFn"]

T = TypeVar("T")

#: ``log(message)``: one line of progress or diagnostics (the CLI prints it on stderr; the result goes to stdout)
LogFn = Callable[[str], None]
#: ``progress(iterable, *, total=None, desc="")``: wraps an iterable, e.g. in a tqdm bar
ProgressFn = Callable[..., Iterable[Any]]


@dataclass
class RunContext:
    """A job run's context: ``state`` to write into, ``seed``, and the ``log`` / ``progress`` callbacks.

    Without callbacks the run is silent (``quiet``) and ``progress`` passes the iterable through.
    """

    state: SharedState = field(default_factory=SharedState)
    seed: int = 0
    log_fn: LogFn | None = None
    progress_fn: ProgressFn | None = None

    @classmethod
    def make(
        cls,
        seed: int = 0,
        state: SharedState | None = None,
        log: LogFn | None = None,
        progress: ProgressFn | None = None,
    ) -> RunContext:
        """The context of a job function called with these keyword arguments (a fresh state if None)."""
        return cls(state=state if state is not None else SharedState(), seed=seed, log_fn=log, progress_fn=progress)

    @property
    def quiet(self) -> bool:
        """True when nobody listens to :meth:`log`."""
        return self.log_fn is None

    def rng(self, stream: int = 0) -> np.random.Generator:
        """A generator from the run's seed (``stream`` separates independent uses)."""
        return np.random.default_rng([self.seed, stream])

    def log(self, message: str) -> None:
        """Human output: passed to the ``log`` callback, if any."""
        if self.log_fn is not None:
            self.log_fn(message)

    def progress(self, iterable: Iterable[T], *, total: int | None = None, desc: str = "") -> Iterator[T]:
        """``iterable`` wrapped by the ``progress`` callback (as is without one)."""
        if self.progress_fn is None:
            yield from iterable
        else:
            yield from self.progress_fn(iterable, total=total, desc=desc)
