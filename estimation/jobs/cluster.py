"""Mountain-method, subtractive or fuzzy c-means clustering of a point set: the ``calgraph cluster`` job.

The maths is in :mod:`calgraph.perception.mountain`; this module reads the points, runs the chosen
method, and writes the data, the mountain function of each destruction step and the centres
into the shared state (:func:`calgraph.estimation.state.layout.log_clusters`, also used by the demo).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from calgraph import datasets
from calgraph.datasets.cluster_synth import ClusterData, load_points_csv
from calgraph.estimation.errors import InputError
from calgraph.estimation.jobs import _check
from calgraph.estimation.jobs.context import LogFn, ProgressFn, RunContext
from calgraph.estimation.state.layout import log_clusters
from calgraph.estimation.state.store import SharedState
from calgraph.perception.mountain import FuzzyCMeans, MountainClustering, SubtractiveClustering

__all__ = ["cluster", "parse_bounds", "format_human", "MAX_NODES"]

#: Largest grid (nodes) the CLI builds before it asks for a coarser grid or subtractive clustering.
MAX_NODES = 2_000_000

#: choices of the options
METHODS = ("mountain", "subtractive", "fcm")
NORMS = (1, 2)
KERNELS = ("distance", "squared")
MODES = ("exact", "approx")


def _parse_floats(text: str, field: str) -> list[float]:
    try:
        vals = [float(v) for v in text.split(",") if v.strip() != ""]
    except ValueError:
        raise InputError(f"expected comma-separated numbers, got {text!r}", field=field) from None
    if not vals or not all(math.isfinite(v) for v in vals):
        raise InputError(f"expected finite comma-separated numbers, got {text!r}", field=field)
    return vals


def parse_bounds(text: str, dim: int) -> np.ndarray:
    """``"lo,hi"`` (every axis) or ``"lo1,hi1,...,los,his"`` -> (s, 2) array; InputError otherwise."""
    vals = _parse_floats(text, "bounds")
    if len(vals) == 2:
        B = np.tile(vals, (dim, 1))
    elif len(vals) == 2 * dim:
        B = np.array(vals).reshape(dim, 2)
    else:
        raise InputError(f"need 2 or {2 * dim} numbers for {dim}-D points, got {len(vals)}", field="bounds")
    bad = np.flatnonzero(B[:, 1] <= B[:, 0])
    if bad.size:
        j = int(bad[0])
        raise InputError(f"axis {j}: lo must be < hi, got lo={B[j, 0]}, hi={B[j, 1]}", field="bounds")
    return B


def _grid(text: str | None, dim: int) -> int | list[int]:
    if text is None:
        return 20 if dim <= 2 else 12 if dim == 3 else 6
    vals = _parse_floats(text, "grid")
    if not all(v == int(v) and v >= 2 for v in vals) or len(vals) not in (1, dim):
        raise InputError(f"need 1 or {dim} integer node counts >= 2, got {text!r}", field="grid")
    return int(vals[0]) if len(vals) == 1 else [int(v) for v in vals]


def _load(input: str | None, dataset: str, seed: int) -> ClusterData:
    if input is not None:
        return ClusterData(load_points_csv(input), name=str(input))
    datasets.info(dataset, kind="cluster", field="--dataset")
    data = datasets.load(dataset, seed=seed)
    if not isinstance(data, ClusterData):  # pragma: no cover - registry contract
        raise InputError(f"dataset {dataset!r} did not return points", field="dataset")
    return data


def _match_error(found: np.ndarray, truth: np.ndarray) -> dict[str, Any]:
    """Distance from each true centre to the nearest centre found (and how many were found)."""
    if found.size == 0:
        return {"true_centers": truth, "center_error_max": None, "n_true": len(truth)}
    d = np.linalg.norm(truth[:, None, :] - found[None, :, :], axis=2).min(axis=1)
    return {"true_centers": truth, "center_error_max": float(d.max()), "center_error_mean": float(d.mean())}


def cluster(
    *,
    input: str | None = None,
    dataset: str = "blobs2d",
    method: str = "mountain",
    grid: str | None = None,
    bounds: str | None = None,
    alpha: float | None = None,
    beta: float | None = None,
    delta: float | None = None,
    max_centers: int = 10,
    norm: int = 2,
    kernel: str = "distance",
    mode: str = "exact",
    ra: float = 0.3,
    fcm_m: float = 2.0,
    dump_mountain: bool = False,
    seed: int = 0,
    state: SharedState | None = None,
    log: LogFn | None = None,
    progress: ProgressFn | None = None,
) -> dict[str, Any]:
    """Cluster a point set and write the clustering into ``state``; returns the result dict.

    Parameters are the options of ``calgraph cluster``: ``input`` (a CSV of points) or ``dataset`` (of
    kind cluster); ``method`` (mountain, subtractive or fcm); for the mountain grid ``grid`` ("R" or
    "R1,R2,..." nodes per axis), ``bounds`` ("lo,hi" or per axis), ``alpha``, ``beta``, ``delta``
    (None: the scale and background rules), ``norm`` (1 or 2), ``kernel``, ``mode``; ``max_centers``;
    ``ra`` (subtractive radius, fraction of range); ``fcm_m`` (fuzzifier); ``dump_mountain`` (add
    grid_axes and mountains).
    """
    _check.exclusive("--input", input is not None, "--dataset", dataset != "blobs2d")
    _check.text(input, "--input", optional=True)
    _check.text(dataset, "--dataset")
    _check.choice(method, METHODS, "--method")
    _check.text(grid, "--grid", optional=True)
    _check.text(bounds, "--bounds", optional=True)
    alpha = _check.number(alpha, "--alpha", optional=True)
    beta = _check.number(beta, "--beta", optional=True)
    delta = _check.number(delta, "--delta", optional=True)
    max_centers = _check.integer(max_centers, "--max-centers")
    _check.choice(norm, NORMS, "--norm")
    _check.choice(kernel, KERNELS, "--kernel")
    _check.choice(mode, MODES, "--mode")
    ra = _check.number(ra, "--ra")
    fcm_m = _check.number(fcm_m, "--fcm-m")
    _check.flag(dump_mountain, "--dump-mountain")
    seed = _check.integer(seed, "--seed")
    ctx = RunContext.make(seed, state, log, progress)
    data = _load(input, dataset, ctx.seed)
    X = data.points
    if X.ndim != 2 or X.shape[0] == 0:
        raise InputError("the point set is empty", field="points")
    n, dim = X.shape
    for name, v in (("alpha", alpha), ("beta", beta), ("delta", delta)):
        if v is not None and not (math.isfinite(v) and v > 0):
            raise InputError(f"must be a finite number > 0, got {v}", field=name)
    if max_centers < 1:
        raise InputError(f"must be >= 1, got {max_centers}", field="max-centers")
    box = parse_bounds(bounds, dim) if bounds is not None else None
    result: dict[str, Any] = {"n_points": n, "dim": dim, "method": method, "input": data.name}

    if method == "subtractive":
        if dump_mountain:
            raise InputError("--dump-mountain needs --method mountain or fcm (a grid)", field="dump-mountain")
        model: Any = SubtractiveClustering(ra=ra, max_centers=max_centers).fit(X)
        result.update(centers=model.cluster_centers_, peaks=model.potentials_, ra=ra)
    else:
        grid_nodes = _grid(grid, dim)
        per_axis = [grid_nodes] * dim if isinstance(grid_nodes, int) else grid_nodes
        log10_nodes = sum(math.log10(g) for g in per_axis)  # no huge integer for a point of 10^4 columns
        nodes = math.prod(per_axis) if log10_nodes < 15 else MAX_NODES + 1
        if nodes > MAX_NODES:
            shown = str(nodes) if log10_nodes < 15 else f"about 10^{int(log10_nodes)}"
            raise InputError(
                f"a grid of {shown} nodes is too large in {dim}-D (limit {MAX_NODES}); "
                "use a smaller --grid or --method subtractive",
                field="grid",
            )
        ctx.log(f"mountain method: {n} points, {dim}-D, {nodes} nodes, {mode} mode")
        mountain = MountainClustering(
            grid_nodes,
            bounds=box,
            alpha=alpha,
            beta=beta,
            delta="auto" if delta is None else delta,
            max_centers=max_centers,
            p=norm,
            kernel=kernel,
            mode=mode,
        ).fit(X)
        model = mountain
        axes = mountain.grid_axes_ or []
        result.update(
            centers=mountain.cluster_centers_,
            peaks=mountain.peaks_,
            alpha=mountain.alpha_,
            beta=mountain.beta_,
            delta=mountain.delta_,
            norm=norm,
            kernel=kernel,
            mode=mode,
            grid_shape=[a.size for a in axes],
            stop_reason=mountain.stop_reason_,
            error_bound=mountain.error_bound_,
            relative_error_bound=mountain.relative_error_bound_,
        )
        if dump_mountain:
            result["grid_axes"] = list(axes)
            result["mountains"] = [m for m in mountain.mountains_]
        if method == "fcm":
            fcm = FuzzyCMeans(m=fcm_m, init=mountain.cluster_centers_).fit(X)
            result.update(
                mountain_centers=mountain.cluster_centers_,
                centers=fcm.cluster_centers_,
                fcm_objective=fcm.objective_,
                fcm_iterations=fcm.n_iter_,
            )
            model = fcm
    centers = np.asarray(result["centers"]).reshape(-1, dim)
    result["n_centers"] = len(centers)
    if len(centers):
        labels = np.argmin(np.linalg.norm(X[:, None, :] - centers[None], axis=2), axis=1)
        result["cluster_sizes"] = np.bincount(labels, minlength=len(centers))
    if data.centers is not None:
        result.update(_match_error(centers, data.centers))
    log_clusters(ctx.state, X, model if method != "fcm" else mountain, centers=centers)
    ctx.state.text("summary", format_human(result))
    return result


def format_human(result: dict[str, Any]) -> str:
    """The result as text: the centres with their peaks and errors (the CLI prints it; the state's summary)."""
    lines = [
        f"{result['method']}: {result['n_points']} points in {result['dim']}-D -> {result['n_centers']} centres",
    ]
    peaks = list(np.atleast_1d(result.get("peaks", [])))
    for i, c in enumerate(np.asarray(result["centers"]).reshape(-1, result["dim"])):
        pk = f"  peak {peaks[i]:.4g}" if i < len(peaks) else ""
        lines.append(f"  c{i}: ({', '.join(f'{v:.4f}' for v in c)}){pk}")
    if result.get("center_error_max") is not None:
        lines.append(f"  largest distance from a true centre to the nearest centre: {result['center_error_max']:.4f}")
    if result.get("mode") == "approx":
        lines.append(f"  approximate mountain: relative error bound {result['relative_error_bound']:.2e}")
    return "\n".join(lines)
