"""Freedom of threshold: the ratio of the largest to the smallest ``eps0`` that still yields the true matching."""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from calgraph.estimation.errors import DegenerateError
from calgraph.estimation.mapmerge.config import FloatArray, MatchConfig
from calgraph.estimation.mapmerge.hypotheses import HypothesisSet, _prep, generate_hypotheses
from calgraph.estimation.mapmerge.localmap import LocalMap
from calgraph.estimation.mapmerge.matching import select_matching, threshold_cap

__all__ = ["SweepResult", "freedom_from_success", "is_true_matching", "threshold_sweep"]


@dataclass(frozen=True)
class SweepResult:
    """Outcome of a threshold sweep: the grid (m), which thresholds gave the true matching, the range and freedom.

    ``threshold_range_m`` is ``[lo, hi]`` of the longest run of consecutive
    successes on the grid (None if none); ``freedom = hi / lo`` (0 if none).
    """

    eps_grid_m: FloatArray
    success: NDArray[np.bool_]
    threshold_range_m: tuple[float, float] | None
    freedom: float


def freedom_from_success(eps_grid: ArrayLike, success: ArrayLike) -> tuple[tuple[float, float] | None, float]:
    """The longest run of consecutive successes on a sorted grid: ``([lo, hi], hi / lo)``, or ``(None, 0)``."""
    g = np.asarray(eps_grid, dtype=float)
    s = np.asarray(success, dtype=bool)
    best: tuple[int, int] | None = None
    start = None
    for k in range(len(s) + 1):
        if k < len(s) and s[k]:
            start = k if start is None else start
        elif start is not None:
            if best is None or (k - 1 - start) > (best[1] - best[0]):
                best = (start, k - 1)
            start = None
    if best is None:
        return None, 0.0
    lo, hi = float(g[best[0]]), float(g[best[1]])
    return (lo, hi), hi / lo


def is_true_matching(matches: ArrayLike, truth: ArrayLike) -> bool:
    """Both match lists hold the same set of ``(i, j)`` pairs."""
    a = {tuple(r) for r in np.asarray(matches, dtype=np.int64).reshape(-1, 2).tolist()}
    b = {tuple(r) for r in np.asarray(truth, dtype=np.int64).reshape(-1, 2).tolist()}
    return a == b


def threshold_sweep(
    map_a: LocalMap,
    map_b: LocalMap,
    true_matches: ArrayLike,
    cfg: MatchConfig | None = None,
    *,
    eps_grid_m: ArrayLike | None = None,
    prior_T_a_b: ArrayLike | None = None,
    hypotheses: HypothesisSet | None = None,
    progress: Callable[..., Iterable[Any]] | None = None,
) -> SweepResult:
    """Sweep ``eps0`` over a log grid; report where the search still returns exactly ``true_matches``.

    The hypotheses (and their mutual-nearest pairs) do not depend on the
    threshold, so they are generated once (or passed in, to share them between
    configurations) and only the evaluation and refinement run per threshold. ``progress(iterable, *,
    total, desc)`` wraps the loop over the thresholds (e.g. in a progress bar).
    """
    cfg = (cfg or MatchConfig()).validate()
    grid = np.geomspace(0.01, 3.0, 33) if eps_grid_m is None else np.sort(np.asarray(eps_grid_m, dtype=float))
    cap = threshold_cap(replace(cfg, eps0_m=float(grid[-1])), map_a, map_b)
    hyps = hypotheses or generate_hypotheses(map_a, map_b, cfg, prior_T_a_b=prior_T_a_b, cap_m=cap)
    prepared = (_prep(map_a, hyps.planar), _prep(map_b, hyps.planar))
    ok = np.zeros(len(grid), dtype=bool)
    steps: Iterable[tuple[int, Any]] = enumerate(grid)
    if progress is not None:
        steps = progress(steps, total=len(grid), desc=f"threshold sweep: {len(grid)} values of eps0")
    for k, eps in steps:
        c = replace(cfg, eps0_m=float(eps))
        try:
            m = select_matching(hyps, map_a, map_b, c, cap_m=cap, _prepared=prepared)
        except DegenerateError:
            continue
        ok[k] = is_true_matching(m.matches, true_matches)
    rng_, fr = freedom_from_success(grid, ok)
    return SweepResult(grid, ok, rng_, fr)
