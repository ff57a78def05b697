"""Every stage's entity layout: entity paths, colours, blueprint views and the writers.

The writers take a :class:`~calgraph.estimation.state.store.SharedState` and write its typed records
(never Rerun); the Rerun sink (:mod:`calgraph.estimation.state.rerun_sink`) turns the records into
Rerun log calls. Importing this module is cheap: it imports no Rerun, gtsam or CasADi.

Entity tree (the first path component is one of :data:`~calgraph.estimation.state.store.ROOTS`):

- ``world/...``        3-D scene: robot, camera and target frames, maps, point clouds
  (:func:`log_world`: ``world/objects_true``, ``world/base/{true,odometry,optimised}``,
  ``world/map/merged``, ``world/base`` per pose)
- ``calibration/...``  hand/eye stations, estimated transforms, residual series (:func:`log_handeye`)
- ``posegraph/...``    initial and optimised trajectories, loop closures, cost series (:func:`log_posegraph`)
- ``mapmerge/...``     the two maps, view fields, matches, the merged map (:func:`log_mapmerge`)
- ``planning/...``     obstacles, explored edges and paths (2-D, x/y in metres) (:func:`log_plan`)
- ``perception/...``   images, range images, mountain functions, cluster centres
  (:func:`log_range` under ``perception/range``, :func:`log_clusters` under ``perception/cluster``)
- ``summary``          text summary of the run

Timelines: ``step`` (sequence: station, iteration or frame index) on every
write, and ``time`` (duration, simulated seconds) where the writer set one.

Blueprints: :data:`VIEWS` holds each recording job's views (the first large on the left, the rest
stacked on the right; the jobs in :data:`GRID` lay theirs out in an even grid).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from calgraph.estimation.geometry import CameraModel, PinholeCamera, camera_model, planar_pose_matrix
from calgraph.estimation.state.store import Calibration, Camera, Covariances, Image, RangeImage, SharedState

if TYPE_CHECKING:
    from calgraph.estimation.demo import DemoResult
    from calgraph.estimation.handeye import HandEyeResult
    from calgraph.estimation.handeye.data import HandEyeData
    from calgraph.estimation.handeye.planning import StationPlan
    from calgraph.estimation.mapmerge import LocalMap, MergeResult
    from calgraph.estimation.posegraph import PoseGraph, PoseGraphSolution
    from calgraph.perception.flow_range import RangeResult
    from calgraph.planning.problem import MovingProblem, PlanResult, StaticProblem

__all__ = [
    "View",
    "VIEWS",
    "GRID",
    "frames_of",
    "handeye_summary_markdown",
    "log_handeye",
    "log_handeye_plan",
    "log_range",
    "log_clusters",
    "log_mapmerge",
    "log_plan",
    "log_posegraph",
    "log_world",
]


@dataclass(frozen=True)
class View:
    """One view of the blueprint: ``kind`` in {"3d", "2d", "series", "text"} rooted at ``origin``."""

    kind: str
    origin: str
    name: str | None = None


#: recording job -> its blueprint views
VIEWS: dict[str, list[View]] = {
    "demo": [
        View("3d", "world", "3-D world"),
        View("3d", "calibration", "hand/eye stations"),
        View("2d", "perception/range/A/camera", "range image (area A)"),
        View("2d", "perception/cluster/A/mountain", "mountain function (area A)"),
        View("2d", "planning", "plans"),
        View("3d", "mapmerge", "map integration"),
        View("series", "posegraph", "pose-graph cost"),
        View("text", "summary", "summary"),
    ],
    "range": [
        View("3d", "perception/range", name="range: world points and camera"),
        View("2d", "perception/range/camera", name="range image"),
        View("2d", "perception/range/frames", name="frames"),
    ],
    "cluster": [
        View("2d", "perception/cluster", name="points and centres"),
        View("2d", "perception/cluster/mountain", name="mountain function per destruction step"),
        View("text", "summary"),
    ],
    "handeye": [
        View("3d", "calibration", "hand/eye"),
        View("series", "calibration/residuals", "station residuals"),
        View("text", "calibration/summary", "summary"),
    ],
    "handeye-plan": [
        View("3d", "calibration/plan", "proposed stations"),
        View("series", "calibration/plan/sigma", "predicted 1-sigma of X"),
        View("text", "calibration/plan/summary", "summary"),
    ],
    "posegraph": [
        View("3d", "posegraph", name="pose graph"),
        View("series", "posegraph/cost", name="cost per iteration"),
    ],
    "plan": [View("2d", "planning")],
    "mapmerge": [View("3d", "mapmerge", "maps and merged map"), View("text", "summary", "summary")],
}

#: jobs whose blueprint is an even grid of their views
GRID: frozenset[str] = frozenset({"demo"})


# --------------------------------------------------------------------------- hand/eye (calibration/...)

_DEFAULT_K = np.array([[600.0, 0.0, 320.0], [0.0, 600.0, 240.0], [0.0, 0.0, 1.0]])


def frames_of(setup: str) -> dict[str, str]:
    """What X and Y are for a setup."""
    if setup == "eye_in_hand":
        return {"X": "T_hand_cam", "Y": "T_base_target"}
    return {"X": "T_base_cam", "Y": "T_hand_target"}


def log_handeye(state: SharedState, data: HandEyeData, result: HandEyeResult, prefix: str = "calibration") -> None:
    """Write a calibration into the shared state.

    Entities (eye-in-hand; eye-to-hand swaps which frame moves): ``{prefix}/base`` the robot base;
    ``{prefix}/base/hand`` the (estimated, else measured) hand pose per station on the ``step``
    timeline; ``X`` as a Calibration record with its covariance ellipsoid and the camera frustum
    (Pinhole) under it; ``Y`` (the target) with its points; the measured target pose per
    station; per-station residuals as Scalars under ``{prefix}/residuals`` (and ``outlier``, 1 for the
    stations of ``result.outliers``); with pixels, per station the detected corners in the camera's
    image (``{X}/camera/corners``, coloured green to red by their residual, red at 3 pixel sigmas) and
    each corner's residual (predicted minus detected) drawn 20x as a segment
    (``{X}/camera/corner_residuals_x20``); a summary text.
    """
    H = result.T_base_hand if result.T_base_hand is not None else np.asarray(data.T_base_hand, dtype=float)
    K = np.asarray(data.K, dtype=float) if data.K is not None else _DEFAULT_K
    w, h = data.image_size if data.image_size is not None else (int(2 * K[0, 2]), int(2 * K[1, 2]))
    base = f"{prefix}/base"
    state.set_time(step=0)
    state.pose(base, np.eye(4), parent="world", axis_length_m=0.2)
    if data.setup == "eye_in_hand":
        x_path, y_path = f"{base}/hand/X", f"{base}/target"
    else:
        x_path, y_path = f"{base}/X", f"{base}/hand/target"
    x_parent, y_parent = x_path.rsplit("/", 1)[0], y_path.rsplit("/", 1)[0]
    state.write(Calibration(x_path, result.X, result.cov_X, parent=x_parent, child="camera"))
    state.write(Camera(f"{x_path}/camera", K, int(w), int(h), np.eye(4)))
    state.write(Calibration(y_path, result.Y, result.cov_Y, parent=y_parent, child="target"))
    if data.target_points is not None:
        state.points(f"{y_path}/points", np.asarray(data.target_points, dtype=float), radii_m=0.003)
    state.strips(f"{base}/hand_path", [H[:, :3, 3]], radius_m=0.002)
    flagged = {o.station for o in result.outliers}
    for i in range(data.n_stations):
        state.set_time(step=i)
        state.pose(f"{base}/hand", H[i], parent=base, axis_length_m=0.08)
        state.pose(f"{base}/hand_measured", np.asarray(data.T_base_hand[i]), parent=base, axis_length_m=0.04)
        if data.T_cam_target is not None:
            state.pose(f"{x_path}/camera/target_measured", np.asarray(data.T_cam_target[i]), parent=f"{x_path}/camera")
        if data.observed_points is not None:
            seen = np.all(np.isfinite(data.observed_points[i]), axis=1)
            state.points(f"{x_path}/camera/observed_points", data.observed_points[i][seen], radii_m=0.002)
        for key, value in result.station_residuals[i].items():
            state.scalar(f"{prefix}/residuals/{key}", value)
        state.scalar(f"{prefix}/residuals/outlier", float(i in flagged))
        if result.corner_residuals is not None and data.pixels is not None:
            seen = np.all(np.isfinite(data.pixels[i]), axis=1)
            u, r = np.asarray(data.pixels[i], dtype=float)[seen], result.corner_residuals[i][seen]
            level = np.clip(np.linalg.norm(r, axis=1) / (3.0 * data.sigmas.pixel_px), 0.0, 1.0)
            colors = np.stack([255 * level, 255 * (1 - level), np.zeros_like(level)], axis=1).astype(np.uint8)
            state.points(f"{x_path}/camera/corners", u, colors=colors, radii_m=2.0)  # radii in px here
            segments = [np.stack([a, a + 20.0 * b]) for a, b in zip(u, r, strict=True)]
            state.strips(f"{x_path}/camera/corner_residuals_x20", segments)
    state.text(f"{prefix}/summary", handeye_summary_markdown(data, result))


def log_handeye_plan(
    state: SharedState,
    plan: StationPlan,
    board_points: ArrayLike,
    K: ArrayLike,
    image_size: tuple[int, int],
    session_hands: ArrayLike | None = None,
    prefix: str = "calibration/plan",
) -> None:
    """Write proposed stations into the shared state.

    Entities: ``{prefix}/base`` the robot base; ``{prefix}/base/board`` the board (Y, eye-in-hand)
    with its corners; ``{prefix}/base/session`` the recorded hand poses (grey path);
    ``{prefix}/base/hand`` the proposed hand pose per station on the ``step`` timeline (1-based,
    0 is the session) with the camera frustum under ``hand/X/camera``; the predicted 1-sigma of X
    (largest axis, deg and mm) as Scalars under ``{prefix}/sigma``; a summary text.
    """
    base = f"{prefix}/base"
    K_ = np.asarray(K, dtype=float)
    state.set_time(step=0)
    state.pose(base, np.eye(4), parent="world", axis_length_m=0.2)
    pts = np.asarray(board_points, dtype=float)
    if plan.setup == "eye_in_hand":
        state.pose(f"{base}/board", plan.Y, parent=base, axis_length_m=0.05)
        state.points(f"{base}/board/points", pts, radii_m=0.003)
    H = None if session_hands is None else np.asarray(session_hands, dtype=float)
    if H is not None and len(H):
        state.strips(f"{base}/session", [H[:, :3, 3]], radius_m=0.002, colors=_GREY)
    state.scalar(f"{prefix}/sigma/rot_deg", float(np.max(plan.sigma_rot_deg_before)))
    state.scalar(f"{prefix}/sigma/trans_mm", float(1e3 * np.max(plan.sigma_trans_m_before)))
    state.strips(f"{base}/proposed_path", [plan.T_base_hand[:, :3, 3]], radius_m=0.002, colors=_ORANGE)
    for i, H_i in enumerate(plan.T_base_hand):
        state.set_time(step=i + 1)
        state.pose(f"{base}/hand", H_i, parent=base, axis_length_m=0.08)
        if plan.setup == "eye_in_hand":
            state.pose(f"{base}/hand/X", plan.X, parent=f"{base}/hand", axis_length_m=0.03)
            state.write(Camera(f"{base}/hand/X/camera", K_, int(image_size[0]), int(image_size[1]), np.eye(4)))
        state.scalar(f"{prefix}/sigma/rot_deg", float(np.max(plan.sigma_rot_deg_after[i])))
        state.scalar(f"{prefix}/sigma/trans_mm", float(1e3 * np.max(plan.sigma_trans_m_after[i])))
    lines = [
        f"### Proposed stations ({plan.setup}, criterion {plan.criterion}, {len(plan.gains)} of "
        f"{plan.n_candidates} feasible candidates)",
        f"1-sigma of X now: rot {np.round(plan.sigma_rot_deg_before, 4).tolist()} deg, "
        f"trans {np.round(1e3 * plan.sigma_trans_m_before, 3).tolist()} mm",
    ]
    for i in range(len(plan.gains)):
        lines.append(
            f"after station {i + 1}: rot {np.round(plan.sigma_rot_deg_after[i], 4).tolist()} deg, "
            f"trans {np.round(1e3 * plan.sigma_trans_m_after[i], 3).tolist()} mm"
        )
    state.text(f"{prefix}/summary", "\n\n".join(lines))


def handeye_summary_markdown(data: HandEyeData, result: HandEyeResult) -> str:
    """A short markdown summary: X, Y, 1-sigma, solver statistics."""
    fr = frames_of(data.setup)
    lines = [f"### Hand/eye calibration ({data.setup}, {data.n_stations} stations, {result.method}/{result.residual})"]
    for name, T in (("X", result.X), ("Y", result.Y)):
        lines.append(f"**{name} = {fr[name]}** (m)\n```\n{np.array2string(T, precision=5, suppress_small=True)}\n```")
    if result.sigma_rot_deg is not None and result.sigma_trans_m is not None:
        lines.append(
            f"1-sigma X: rot {np.round(result.sigma_rot_deg, 4).tolist()} deg, "
            f"trans {np.round(1e3 * result.sigma_trans_m, 3).tolist()} mm"
        )
    lines.append(f"iterations {result.iterations}, final cost {result.final_cost:.6g}")
    if result.K is not None and result.dist is not None:
        K, d = result.K, result.dist
        lines.append(
            f"refined intrinsics: fx {K[0, 0]:.3f}, fy {K[1, 1]:.3f}, cx {K[0, 2]:.3f}, cy {K[1, 2]:.3f} px; "
            f"distortion {np.round(d[:5], 5).tolist()}"
        )
    for out in result.outliers:
        lines.append(f"outlier station {out.name} ({out.residual}), kept in the solve: {out.reason}")
    if result.observability is not None:
        o = result.observability
        lines.append(f"observability: rank {o.rank}/{o.n_params}, condition {o.condition_number:.3g}")
        for w in o.weak:
            lines.append(f"weakly observable: {w}")
    return "\n\n".join(lines)


# --------------------------------------------------------------------------- range from flow (perception/range/...)


def _gray_u8(img: np.ndarray) -> np.ndarray:
    lo, hi = np.percentile(img, [0.5, 99.5])
    return np.clip((img - lo) / max(hi - lo, 1e-12) * 255.0, 0, 255).astype(np.uint8)


def log_range(
    state: SharedState,
    frames: ArrayLike,
    result: RangeResult,
    K: CameraModel | ArrayLike,
    T_world_cam: ArrayLike,
    prefix: str = "perception/range",
) -> np.ndarray:
    """Write a range estimate into the shared state; returns the world points (N, 3).

    Records: every frame as an image (``{prefix}/frames``, step = frame
    index), the camera trajectory (``{prefix}/trajectory``), the reference
    camera with its range image and confidence (``{prefix}/camera``, a
    :class:`RangeImage`), and the valid pixels as a world point cloud
    (``{prefix}/points_world``, grey from the reference image).

    ``K`` is a (3, 3) pinhole matrix or a camera model (spherical: no pinhole
    is logged); ``T_world_cam`` (T, 4, 4) the pose of every frame.
    """
    from calgraph.perception.flow_range import range_to_points

    f = np.asarray(frames, dtype=float)
    T = np.asarray(T_world_cam, dtype=float)
    cam = K if isinstance(K, CameraModel) else camera_model(K=K)
    lo, hi = np.percentile(f, [0.5, 99.5])
    for t in range(f.shape[0]):
        state.set_time(step=t)
        state.write(Image(f"{prefix}/frames", _gray_u8(f[t]) if hi > lo else f[t]))
    state.set_time(step=result.ref)
    state.strips(f"{prefix}/trajectory", [T[:, :3, 3]])
    T_ref = T[result.ref]
    state.write(
        RangeImage(
            f"{prefix}/camera",
            result.range_m,
            cam.K if isinstance(cam, PinholeCamera) else None,
            T_ref,
            confidence=result.confidence,
        )
    )
    state.write(Image(f"{prefix}/camera/image", _gray_u8(f[result.ref])))
    pts = range_to_points(result.range_m, cam, T_ref)
    gray = _gray_u8(f[result.ref])[np.isfinite(result.range_m)]
    state.points(f"{prefix}/points_world", pts, colors=np.repeat(gray[:, None], 3, axis=1), radii_m=0.01)
    return pts


# --------------------------------------------------------------------------- clustering (perception/cluster/...)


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
      an :class:`~calgraph.estimation.state.store.Image` at step k (image row = node index along y,
      column = node index along x, so row 0 is the lowest y);
    - ``{prefix}/centers``: the centres (``centers`` if given, else ``model.cluster_centers_``),
      labelled c0, c1, ... in selection order, at the last step.

    ``model`` is a fitted :class:`~calgraph.perception.mountain.MountainClustering`,
    :class:`~calgraph.perception.mountain.SubtractiveClustering` or
    :class:`~calgraph.perception.mountain.FuzzyCMeans`.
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


# --------------------------------------------------------------------------- map integration (mapmerge/...)

_COLORS = {
    "a": np.array([230, 120, 40], dtype=np.uint8),
    "b": np.array([40, 140, 230], dtype=np.uint8),
    "overlap": np.array([240, 220, 40], dtype=np.uint8),
    "match": np.array([40, 200, 80], dtype=np.uint8),
    "merged": np.array([200, 200, 200], dtype=np.uint8),
}


def _frustum_strips(
    m: LocalMap, T_frame_map: NDArray[np.float64], far_m: float | None = None
) -> list[NDArray[np.float64]]:
    """Outline of each view field (near and far rectangles and the four edges), in the frame ``T_frame_map``."""
    near, far = float(m.range_m[0]), float(far_m if far_m is not None else m.range_m[1])
    th, tv = np.tan(np.deg2rad(m.fov_deg) / 2.0)
    strips = []
    for T in m.view_points:
        Tf = T_frame_map @ T

        def rect(z: float, Tf: NDArray[np.float64] = Tf) -> NDArray[np.float64]:
            c = np.array([[-th, -tv], [th, -tv], [th, tv], [-th, tv], [-th, -tv]]) * z
            p = np.column_stack([c, np.full(5, z)])
            return p @ Tf[:3, :3].T + Tf[:3, 3]

        rn, rf = rect(max(near, 0.05)), rect(far)
        strips.append(rn)
        strips.append(rf)
        for k in range(4):
            strips.append(np.vstack([rn[k], rf[k]]))
    return strips


def log_mapmerge(
    state: SharedState, map_a: LocalMap, map_b: LocalMap, result: MergeResult, prefix: str = "mapmerge"
) -> None:
    """Write both maps, view fields (frustum outlines), the overlap, matches and the merged map into ``state``.

    Everything is drawn in map A's frame: map B moved by the estimated ``T_a_b``.
    """
    T = result.T_a_b
    pb = map_b.points @ T[:3, :3].T + T[:3, 3]
    state.points(
        f"{prefix}/map_a/points", map_a.points, colors=np.tile(_COLORS["a"], (map_a.n_points, 1)), radii_m=0.03
    )
    state.points(f"{prefix}/map_b/points", pb, colors=np.tile(_COLORS["b"], (map_b.n_points, 1)), radii_m=0.03)
    state.strips(f"{prefix}/map_a/view_fields", _frustum_strips(map_a, np.eye(4)), colors=_COLORS["a"], radius_m=0.005)
    state.strips(f"{prefix}/map_b/view_fields", _frustum_strips(map_b, T), colors=_COLORS["b"], radius_m=0.005)
    ov = np.vstack([map_a.points[result.overlap_a], pb[result.overlap_b]])
    if len(ov):
        state.points(f"{prefix}/overlap", ov, colors=np.tile(_COLORS["overlap"], (len(ov), 1)), radii_m=0.05)
    M = result.matches
    if len(M):
        state.strips(
            f"{prefix}/matches",
            [np.vstack([map_a.points[i], pb[j]]) for i, j in M],
            colors=_COLORS["match"],
            radius_m=0.01,
        )
    mg = result.merged
    state.points(
        f"{prefix}/merged/points", mg.points, colors=np.tile(_COLORS["merged"], (len(mg.points), 1)), radii_m=0.02
    )
    state.write(Covariances(f"{prefix}/merged/covariances", mg.points, mg.covariances, n_sigma=3.0))
    state.pose(f"{prefix}/T_a_b", T, parent=prefix, axis_length_m=0.5)


# --------------------------------------------------------------------------- planning (planning/...)

_ORANGE = np.array([[255, 140, 0]], dtype=np.uint8)
_GREY = np.array([[140, 140, 140]], dtype=np.uint8)
_BLUE = np.array([[70, 130, 230]], dtype=np.uint8)
_GREEN = np.array([[40, 200, 90]], dtype=np.uint8)
_LIGHT = np.array([[200, 200, 200]], dtype=np.uint8)


def _ring(coords: Any) -> np.ndarray:
    return np.asarray(coords, dtype=float)


def log_plan(
    state: SharedState,
    problem: StaticProblem | MovingProblem,
    result: PlanResult,
    prefix: str = "planning",
    *,
    frames: int = 120,
) -> None:
    """Write a plan into the shared state.

    Entities (2-D, metres): ``{prefix}/obstacles`` (closed strips; for moving
    problems at time 0), ``{prefix}/boundary`` (the outer boundary polygon, when
    given), ``{prefix}/obstacles_inflated`` (grown by the robot radius, with the
    boundary shrunk by it; static problems with a radius), ``{prefix}/explored`` (segments
    the search found free), ``{prefix}/path``, ``{prefix}/start_goal``. For a
    moving problem with a path, ``{prefix}/scene/obstacles`` and
    ``{prefix}/scene/robot`` are animated on the ``time`` timeline over
    ``frames`` samples up to the arrival time.
    """
    from calgraph.planning.problem import MovingProblem

    if isinstance(problem, MovingProblem):
        rings = [o.polygon_at(0.0) for o in problem.obstacles]
    else:
        rings = [_ring(p.exterior.coords)[:-1] for p in problem.obstacles]
    if rings:
        state.strips(f"{prefix}/obstacles", rings, closed=True, colors=_GREY)
    if problem.boundary is not None:
        walls = [_ring(r.coords)[:-1] for r in [problem.boundary.exterior, *problem.boundary.interiors]]
        state.strips(f"{prefix}/boundary", walls, closed=True, colors=_GREY)
    inflated = result.extra.get("obstacles_inflated")
    if inflated and problem.robot_radius_m > 0:
        state.strips(f"{prefix}/obstacles_inflated", [_ring(r) for r in inflated], closed=True, colors=_LIGHT)
    if len(result.explored):
        state.strips(f"{prefix}/explored", list(result.explored), colors=_BLUE, radius_m=0.02)
    state.points(
        f"{prefix}/start_goal", np.vstack([problem.start, problem.goal]), colors=_GREEN, labels=["start", "goal"]
    )
    if result.found and len(result.path) >= 2:
        state.strips(f"{prefix}/path", [result.path[:, :2]], colors=_ORANGE, radius_m=0.08)
    summary = f"**{result.algorithm}**: " + (
        f"found, length {result.length:.3f} m"
        + (f", arrival {result.arrival_time:.3f} s" if result.arrival_time is not None else "")
        if result.found
        else f"no path ({result.reason})"
    )
    summary += f"; {result.expanded} expanded, {result.visibility_tests} visibility tests"
    state.text(f"{prefix}/summary", summary)
    if isinstance(problem, MovingProblem) and result.found and result.path.shape[1] == 3:
        path = result.path
        t_end = float(path[-1, 2])
        for t in np.linspace(0.0, t_end, frames):
            state.set_time(time_s=float(t))
            state.strips(f"{prefix}/scene/obstacles", [o.polygon_at(float(t)) for o in problem.obstacles], closed=True)
            xy = np.array([[np.interp(t, path[:, 2], path[:, 0]), np.interp(t, path[:, 2], path[:, 1])]])
            state.points(f"{prefix}/scene/robot", xy, colors=_ORANGE, radii_m=max(problem.robot_radius_m, 0.2))


# --------------------------------------------------------------------------- pose graphs (posegraph/...)


def log_posegraph(
    state: SharedState,
    graph: PoseGraph,
    initial: dict[int, np.ndarray],
    result: PoseGraphSolution,
    prefix: str = "posegraph",
) -> None:
    """Record a solved pose graph: trajectories, loop closures, rejected closures, cost per iteration.

    Entities: ``{prefix}/initial/trajectory`` and ``{prefix}/optimised/trajectory``
    (line strips through the positions in id order), ``{prefix}/optimised/loop_closures``
    (one segment per non-odometry inlier edge), ``{prefix}/optimised/rejected`` (GNC
    outliers), ``{prefix}/cost`` (Scalars, one per iteration on the step timeline).
    """
    ids = sorted(result.poses)

    def pos(poses: dict[int, np.ndarray]) -> dict[int, np.ndarray]:
        if graph.dim == 2:
            return {v: np.array([poses[v][0], poses[v][1], 0.0]) for v in ids}
        return {v: np.asarray(poses[v][:3], dtype=float) for v in ids}

    p0, p1 = pos(initial), pos(result.poses)
    for k, c in enumerate([result.initial_cost, *result.costs]):
        state.set_time(step=k)
        state.scalar(f"{prefix}/cost", c)
    state.strips(
        f"{prefix}/initial/trajectory", [np.stack([p0[v] for v in ids])], colors=np.array([[150, 150, 150]], np.uint8)
    )
    state.strips(
        f"{prefix}/optimised/trajectory", [np.stack([p1[v] for v in ids])], colors=np.array([[30, 120, 220]], np.uint8)
    )
    loops = [
        np.stack([p1[e.i], p1[e.j]])
        for e, ok in zip(graph.edges, result.inliers, strict=True)
        if ok and abs(e.j - e.i) != 1
    ]
    if loops:
        state.strips(f"{prefix}/optimised/loop_closures", loops, colors=np.array([[240, 160, 30]], np.uint8))
    bad = [np.stack([p1[e.i], p1[e.j]]) for e, ok in zip(graph.edges, result.inliers, strict=True) if not ok]
    if bad:
        state.strips(f"{prefix}/optimised/rejected", bad, colors=np.array([[220, 30, 30]], np.uint8))


# --------------------------------------------------------------------------- the demo's world (world/...)


def log_world(state: SharedState, result: DemoResult) -> None:
    """The 3-D world view: true objects, the base's true, odometry and optimised paths, the merged map."""
    from calgraph.estimation.demo import map_in_world, odometry_poses, optimised_poses

    world = result.world
    state.set_time(step=0)
    state.points("world/objects_true", world.objects_center_m, radii_m=world.object_radius_m)
    odom = odometry_poses(world)
    lift = np.zeros((len(odom), 1))
    state.strips("world/base/true", [np.c_[world.base_true[:, :2], lift]], radius_m=0.01)
    state.strips("world/base/odometry", [np.c_[odom[:, :2], lift]], radius_m=0.01)
    opt = optimised_poses(result.posegraph, len(odom))
    state.strips("world/base/optimised", [np.c_[opt[:, :2], lift]], radius_m=0.01)
    state.points("world/map/merged", map_in_world(result.merge, result.posegraph), radii_m=0.05)
    for k, p in enumerate(opt):
        state.set_time(step=k)
        state.pose("world/base", planar_pose_matrix(p), axis_length_m=0.3)
