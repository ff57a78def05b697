"""``calgraph cluster``: mountain-method, subtractive or fuzzy c-means clustering of a point set.

The maths is in :mod:`perception.mountain`; this module reads the points, runs the chosen
method, and writes the data, the mountain function of each destruction step and the centres
into the shared state (:func:`log_clusters`, also used by the end-to-end demo).
"""

from __future__ import annotations

import argparse
import math
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from calgraph import datasets
from calgraph.datasets.cluster_synth import ClusterData, load_points_csv
from calgraph.estimation.cli import JobContext
from calgraph.estimation.errors import InputError
from calgraph.estimation.recording import View
from calgraph.estimation.state import Image, SharedState
from calgraph.perception.mountain import FuzzyCMeans, MountainClustering, SubtractiveClustering

HELP = "cluster a point set: the mountain method (Yager & Filev), subtractive clustering, or FCM"
VIEWS = [
    View("2d", "perception/cluster", name="points and centres"),
    View("2d", "perception/cluster/mountain", name="mountain function per destruction step"),
    View("text", "summary"),
]

#: Largest grid (nodes) the CLI builds before it asks for a coarser grid or subtractive clustering.
MAX_NODES = 2_000_000


def add_arguments(p: argparse.ArgumentParser) -> None:
    src = p.add_mutually_exclusive_group()
    src.add_argument("--input", metavar="POINTS.csv", help="CSV of points, one per row (optional header)")
    src.add_argument(
        "--dataset",
        default="blobs2d",
        metavar="NAME",
        help="a registered dataset of kind 'cluster' (see datasets list) (default blobs2d)",
    )
    p.add_argument(
        "--method", choices=["mountain", "subtractive", "fcm"], default="mountain", help="(default mountain)"
    )
    p.add_argument(
        "--grid", default=None, help="nodes per axis R, or R1,R2,... (default 20 in 1-2-D, 12 in 3-D, 6 above)"
    )
    p.add_argument("--bounds", default=None, help="grid box lo,hi (all axes) or lo1,hi1,lo2,hi2,... (default: data)")
    p.add_argument("--alpha", type=float, default=None, help="mountain rate alpha > 0 (default: scale rule)")
    p.add_argument("--beta", type=float, default=None, help="destruction rate beta > 0 (default: scale rule)")
    p.add_argument("--delta", type=float, default=None, help="stop when M*_1/M*_k > delta (default: background rule)")
    p.add_argument("--max-centers", type=int, default=10, help="at most K centres (default 10)")
    p.add_argument("--norm", type=int, choices=[1, 2], default=2, help="p-norm of the distance (default 2)")
    p.add_argument(
        "--kernel",
        choices=["distance", "squared"],
        default="distance",
        help="exponent uses the distance (paper, default) or its square",
    )
    p.add_argument("--mode", choices=["exact", "approx"], default="exact", help="mountain evaluation (default exact)")
    p.add_argument("--ra", type=float, default=0.3, help="subtractive: neighbourhood radius, fraction of range")
    p.add_argument("--fcm-m", type=float, default=2.0, help="FCM fuzzifier m > 1 (default 2)")
    p.add_argument("--dump-mountain", action="store_true", help="add grid_axes and mountains to the JSON")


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


def _load(args: argparse.Namespace, seed: int) -> ClusterData:
    if args.input is not None:
        return ClusterData(load_points_csv(args.input), name=str(args.input))
    d = datasets.info(args.dataset)
    if d.kind != "cluster":
        raise InputError(f"dataset {args.dataset!r} is of kind {d.kind!r}, expected 'cluster'", field="dataset")
    data = datasets.load(args.dataset, seed=seed)
    if not isinstance(data, ClusterData):  # pragma: no cover - registry contract
        raise InputError(f"dataset {args.dataset!r} did not return points", field="dataset")
    return data


def _match_error(found: np.ndarray, truth: np.ndarray) -> dict[str, Any]:
    """Distance from each true centre to the nearest centre found (and how many were found)."""
    if found.size == 0:
        return {"true_centers": truth, "center_error_max": None, "n_true": len(truth)}
    d = np.linalg.norm(truth[:, None, :] - found[None, :, :], axis=2).min(axis=1)
    return {"true_centers": truth, "center_error_max": float(d.max()), "center_error_mean": float(d.mean())}


def run(args: argparse.Namespace, ctx: JobContext) -> dict[str, Any]:
    data = _load(args, ctx.seed)
    X = data.points
    if X.ndim != 2 or X.shape[0] == 0:
        raise InputError("the point set is empty", field="points")
    n, dim = X.shape
    for name in ("alpha", "beta", "delta"):
        v = getattr(args, name)
        if v is not None and not (math.isfinite(v) and v > 0):
            raise InputError(f"must be a finite number > 0, got {v}", field=name)
    if args.max_centers < 1:
        raise InputError(f"must be >= 1, got {args.max_centers}", field="max-centers")
    bounds = parse_bounds(args.bounds, dim) if args.bounds is not None else None
    result: dict[str, Any] = {"n_points": n, "dim": dim, "method": args.method, "input": data.name}

    if args.method == "subtractive":
        if args.dump_mountain:
            raise InputError("--dump-mountain needs --method mountain or fcm (a grid)", field="dump-mountain")
        model: Any = SubtractiveClustering(ra=args.ra, max_centers=args.max_centers).fit(X)
        result.update(centers=model.cluster_centers_, peaks=model.potentials_, ra=args.ra)
    else:
        grid = _grid(args.grid, dim)
        nodes = grid**dim if isinstance(grid, int) else int(np.prod(grid))
        if nodes > MAX_NODES:
            raise InputError(
                f"a grid of {nodes} nodes is too large in {dim}-D; use a smaller --grid or --method subtractive",
                field="grid",
            )
        ctx.log(f"mountain method: {n} points, {dim}-D, {nodes} nodes, {args.mode} mode")
        mountain = MountainClustering(
            grid,
            bounds=bounds,
            alpha=args.alpha,
            beta=args.beta,
            delta="auto" if args.delta is None else args.delta,
            max_centers=args.max_centers,
            p=args.norm,
            kernel=args.kernel,
            mode=args.mode,
        ).fit(X)
        model = mountain
        axes = mountain.grid_axes_ or []
        result.update(
            centers=mountain.cluster_centers_,
            peaks=mountain.peaks_,
            alpha=mountain.alpha_,
            beta=mountain.beta_,
            delta=mountain.delta_,
            norm=args.norm,
            kernel=args.kernel,
            mode=args.mode,
            grid_shape=[a.size for a in axes],
            stop_reason=mountain.stop_reason_,
            error_bound=mountain.error_bound_,
            relative_error_bound=mountain.relative_error_bound_,
        )
        if args.dump_mountain:
            result["grid_axes"] = list(axes)
            result["mountains"] = [m for m in mountain.mountains_]
        if args.method == "fcm":
            fcm = FuzzyCMeans(m=args.fcm_m, init=mountain.cluster_centers_).fit(X)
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
    log_clusters(ctx.state, X, model if args.method != "fcm" else mountain, centers=centers)
    ctx.state.text("summary", format_human(result))
    return result


def log_clusters(
    state: SharedState,
    points: ArrayLike,
    model: Any,
    prefix: str = "perception/cluster",
    *,
    centers: ArrayLike | None = None,
) -> None:
    """Write a clustering into the shared state.

    - ``{prefix}/points``: the data (first 3 coordinates; 1-D data padded with zeros), step 0;
    - ``{prefix}/mountain``: for 2-D grids, the mountain function before destruction step k as
      an :class:`~estimation.state.Image` at step k (image row = node index along y, column =
      node index along x, so row 0 is the lowest y);
    - ``{prefix}/centers``: the centres (``centers`` if given, else ``model.cluster_centers_``),
      labelled c0, c1, ... in selection order, at the last step.

    ``model`` is a fitted :class:`~perception.mountain.MountainClustering`,
    :class:`~perception.mountain.SubtractiveClustering` or :class:`~perception.mountain.FuzzyCMeans`.
    """
    X = np.asarray(points, dtype=float)
    C = np.asarray(model.cluster_centers_ if centers is None else centers, dtype=float).reshape(-1, X.shape[1])

    def view(P: np.ndarray) -> np.ndarray:
        if P.shape[1] in (2, 3):
            return P
        if P.shape[1] == 1:
            return np.hstack([P, np.zeros_like(P)])
        return P[:, :3]

    state.set_time(step=0)
    state.points(f"{prefix}/points", view(X), radii_m=None)
    mountains = getattr(model, "mountains_", None)
    axes = getattr(model, "grid_axes_", None)
    k = 0
    if mountains is not None and axes is not None and len(axes) == 2:
        for k, M in enumerate(mountains):
            state.set_time(step=k)
            state.write(Image(f"{prefix}/mountain", np.asarray(M, dtype=float).T.copy()))
            state.scalar(f"{prefix}/peak", float(model.peaks_[k]))
    state.set_time(step=k)
    if len(C):
        state.points(f"{prefix}/centers", view(C), labels=[f"c{i}" for i in range(len(C))])


def format_human(result: dict[str, Any]) -> str:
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
