"""The end-to-end demo as a short composition of the public API.

Each stage is a function from the previous stages' results to its own, and
writes what it did into the shared state through the writers of
:mod:`calgraph.estimation.state.layout` (so the Rerun sink records it).
Nothing here is special-purpose maths: every stage calls the library
function a user would call. :func:`run_demo` strings them together; copy it
to build your own pipeline.

Story (see :mod:`calgraph.datasets.demo_world`): calibrate the hand camera; at each
view point measure range from image flow and turn it into a point cloud;
cluster the clouds into object centres (the local maps); merge the two
areas' maps; close the loop in the base's pose graph; plan among the merged
map's objects, then among walking people.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from calgraph.datasets.demo_world import DemoConfig, DemoWorld, capture_view, make_demo_world
from calgraph.estimation.errors import DegenerateError
from calgraph.estimation.geometry import (
    StereoParams,
    camera_model,
    compose_planar,
    invert_transform,
    planar_pose_from_matrix,
    planar_pose_matrix,
    pose_error,
    relative_planar,
    umeyama,
)
from calgraph.estimation.handeye import HandEyeResult, calibrate
from calgraph.estimation.handeye.casadi import casadi_handeye
from calgraph.estimation.mapmerge import LocalMap, MatchConfig, MergeResult, merge_maps
from calgraph.estimation.posegraph import PoseGraph, PoseGraphSolution, ate, marginal_covariances, solve_posegraph
from calgraph.estimation.state.layout import (
    log_clusters,
    log_handeye,
    log_mapmerge,
    log_plan,
    log_posegraph,
    log_range,
    log_world,
)
from calgraph.estimation.state.store import SharedState
from calgraph.perception.flow_range import range_from_flow, range_to_points
from calgraph.perception.mountain import MountainClustering
from calgraph.perception.pointcloud import fit_sphere, fit_sphere_multistart, seen_through, voxel_downsample
from calgraph.planning.estar import plan_moving
from calgraph.planning.problem import MovingObstacle, MovingProblem, PlanResult, StaticProblem
from calgraph.planning.verify import moving_path_collisions
from calgraph.planning.vstar import plan_static

__all__ = [
    "StageReport",
    "AreaMap",
    "DemoResult",
    "calibrate_stage",
    "perception_stage",
    "clustering_stage",
    "mapmerge_stage",
    "posegraph_stage",
    "closure_drift_covariance",
    "odometry_chain_covariance",
    "planning_stage",
    "run_demo",
    "map_in_world",
    "optimised_poses",
    "summary_markdown",
]

FloatArray = NDArray[np.float64]

#: A small-area map holds what its view points see within this range (metres): far objects are
#: measured too coarsely by range from flow to be worth matching.
MAP_RANGE_M = (0.3, 4.5)


@dataclass
class StageReport:
    """One row of the demo's summary: what the stage found and its error against the simulated truth.

    ``metrics``: numbers (floats), and for clustering also ``objects``, one dict per found centre
    (its area, ``center_m`` in the area's map frame, the nearest true object and ``error_m``).
    """

    stage: str
    key_result: str
    error: str
    metrics: dict[str, Any]
    time_s: float


@dataclass
class AreaMap:
    """One area's measurements: world points from range images, per view, in the area's map frame.

    ``T_map_cam`` (V, 4, 4) the reference camera of each view (estimated: odometry and the
    calibrated X); ``points`` (N, 3) and ``point_view`` (N,) the object points (above the floor);
    ``T_world_map_true`` (4, 4) the true pose of the map frame (for evaluation only); after
    clustering, ``local_map`` its object centres, ``center_truth`` (M,) the index of the true
    object nearest each centre and ``center_error_m`` (M,) its distance from it (for evaluation only).
    """

    name: str
    views: NDArray[np.int64]
    T_map_cam: FloatArray
    points: FloatArray
    point_view: NDArray[np.int64]
    T_world_map_true: FloatArray
    range_rel_errors: FloatArray
    valid_fractions: list[float]
    local_map: LocalMap | None = None
    center_truth: NDArray[np.int64] | None = None
    center_error_m: FloatArray | None = None


@dataclass
class DemoResult:
    """Everything the demo computed, and one :class:`StageReport` per stage."""

    world: DemoWorld
    handeye: HandEyeResult
    areas: list[AreaMap]
    merge: MergeResult
    posegraph: PoseGraphSolution
    static_plan: PlanResult
    moving_plan: PlanResult
    reports: list[StageReport] = field(default_factory=list)


def _no_progress(iterable: Iterable[Any], *, total: int | None = None, desc: str = "") -> Iterable[Any]:
    """The default ``progress``: the iterable as is."""
    return iterable


def _timed(fn: Callable[[], Any]) -> tuple[Any, float]:
    t0 = time.perf_counter()
    out = fn()
    return out, time.perf_counter() - t0


# --------------------------------------------------------------------------- 1. hand/eye


def calibrate_stage(world: DemoWorld, state: SharedState) -> tuple[HandEyeResult, StageReport]:
    """One-stage hand/eye calibration of the arm session, cross-checked in CasADi."""
    t0 = time.perf_counter()
    result = calibrate(world.handeye, method="graph")
    assert result.X_init is not None and result.Y_init is not None
    check = casadi_handeye(world.handeye, result.X_init, result.Y_init, reference=(result.X, result.final_cost))
    log_handeye(state, world.handeye, result, prefix="calibration")
    rot, trans = pose_error(result.X, world.X_true)
    metrics = {
        "rot_err_deg": float(np.degrees(rot)),
        "trans_err_mm": 1e3 * trans,
        "sigma_rot_deg": float(np.max(result.sigma_rot_deg)) if result.sigma_rot_deg is not None else float("nan"),
        "sigma_trans_mm": 1e3 * float(np.max(result.sigma_trans_m))
        if result.sigma_trans_m is not None
        else float("nan"),
        "casadi_rot_diff_deg": check.rot_diff_deg,
        "casadi_trans_diff_mm": 1e3 * check.trans_diff_m,
    }
    report = StageReport(
        "hand/eye",
        f"X from {world.handeye.n_stations} stations, 1-sigma {metrics['sigma_rot_deg']:.3f} deg / "
        f"{metrics['sigma_trans_mm']:.2f} mm; CasADi agrees to {metrics['casadi_rot_diff_deg']:.1e} deg",
        f"{metrics['rot_err_deg']:.3f} deg / {metrics['trans_err_mm']:.2f} mm",
        metrics,
        time.perf_counter() - t0,
    )
    return result, report


# --------------------------------------------------------------------------- 2. perception


def odometry_poses(world: DemoWorld) -> FloatArray:
    """(P, 3) base poses integrated from odometry, starting at the true first pose."""
    poses = [world.base_true[0]]
    for d in world.base_odom:
        poses.append(compose_planar(poses[-1], d))
    return np.array(poses)


def perception_stage(
    world: DemoWorld,
    X_est: FloatArray,
    state: SharedState,
    *,
    progress: Callable[..., Iterable[Any]] = _no_progress,
    max_rel_std: float = 0.05,
    max_range_m: float = MAP_RANGE_M[1],
) -> tuple[list[AreaMap], StageReport]:
    """Range from image flow at every view point; object points in each area's map frame.

    Area A's map frame is the odometry frame (the base's first pose); area B's is the base pose
    at its first view point, as the robot's odometry sees it (only odometry since then counts).
    """
    t0 = time.perf_counter()
    odom = odometry_poses(world)
    cam = camera_model(K=world.K)
    areas = []
    step = 0
    for name, views in (("A", world.views_a), ("B", world.views_b)):
        origin = odom[views[0]] if name == "B" else odom[0]
        T_world_map_true = planar_pose_matrix(world.base_true[views[0]] if name == "B" else world.base_true[0])
        T_map_cams, pts, pv, rel, valid = [], [], [], [], []
        desc = f"range from flow, area {name}: {len(views)} views"
        for v, k in enumerate(progress(views, total=len(views), desc=desc)):
            cap = capture_view(world, int(k))
            T_map_base = planar_pose_matrix(relative_planar(origin, odom[k]))
            T_map_cam = np.array([T_map_base @ Th @ X_est for Th in cap.T_base_hand])
            res = range_from_flow(cap.frames, cam, T_world_cam=T_map_cam)
            ok = res.valid & np.isfinite(cap.range_true)
            rel.append(np.abs(res.range_m[ok] - cap.range_true[ok]) / cap.range_true[ok])
            valid.append(res.valid_fraction)
            state.set_time(step=step)
            log_range(state, cap.frames, res, world.K, T_map_cam, prefix=f"perception/range/{name}")
            # keep confident ranges only (relative std below max_rel_std), then the points above the floor
            rng_m = np.where((res.rel_std < max_rel_std) & (res.range_m < max_range_m), res.range_m, np.nan)
            p = range_to_points(rng_m, cam, T_map_cam[0])
            keep = (p[:, 2] > 0.08) & (p[:, 2] < 2.5 * world.object_radius_m)
            pts.append(p[keep])
            pv.append(np.full(int(keep.sum()), v, dtype=np.int64))
            T_map_cams.append(T_map_cam[0])
            step += 1
        areas.append(
            AreaMap(
                name,
                np.asarray(views, dtype=np.int64),
                np.array(T_map_cams),
                np.vstack(pts),
                np.concatenate(pv),
                T_world_map_true,
                np.concatenate(rel),
                valid,
            )
        )
    all_rel = np.concatenate([a.range_rel_errors for a in areas])
    metrics = {
        "median_rel_range_err": float(np.median(all_rel)),
        "p90_rel_range_err": float(np.percentile(all_rel, 90)),
        "valid_fraction": float(np.mean([v for a in areas for v in a.valid_fractions])),
        "object_points": float(sum(len(a.points) for a in areas)),
    }
    report = StageReport(
        "range from flow",
        f"{sum(len(a.views) for a in areas)} views, {metrics['valid_fraction']:.0%} pixels valid, "
        f"{int(metrics['object_points'])} object points",
        f"median {100 * metrics['median_rel_range_err']:.1f}% of range (p90 {100 * metrics['p90_rel_range_err']:.1f}%)",
        metrics,
        time.perf_counter() - t0,
    )
    return areas, report


# --------------------------------------------------------------------------- 3. clustering


def clustering_stage(
    world: DemoWorld,
    areas: list[AreaMap],
    state: SharedState,
    *,
    min_points: int = 100,
    max_misfit_m: float = 0.08,
    max_see_through: float = 0.15,
    max_height_off_r: float = 0.5,
) -> StageReport:
    """Mountain method (seeding FCM) on each area's object points: the object centres become its map.

    A sphere fit is kept when ``min_points`` raw points lie on it, their median distance from its surface is
    at most ``max_misfit_m``, its centre is within ``max_height_off_r`` radii of the height of an object
    standing on the floor, and the cameras see through it for at most ``max_see_through`` of its points.
    """
    t0 = time.perf_counter()
    errors = []
    found = []
    objects: list[dict[str, Any]] = []
    fov = world.fov_deg()
    r = world.object_radius_m
    for a in areas:
        # one point per 5 cm voxel, so near and far objects weigh alike; then the mountain method
        vox_pts, vox_of_point = voxel_downsample(a.points, 0.05)
        # a Gaussian kernel about the objects' size on a 10 cm grid; stop when a peak falls below
        # 1/15 of the first (objects seen from several views raise far higher peaks than those seen once)
        # The objects stand on the floor: cluster in the plane (x, y), where the mountain function is
        # an image a person can read, then fit each object in 3-D.
        plane = vox_pts[:, :2]
        lo, hi = plane.min(axis=0), plane.max(axis=0)
        n_nodes = tuple(int(v) for v in np.maximum(np.ceil((hi - lo) / 0.1).astype(int) + 1, 2))
        alpha = 1.0 / (2.0 * world.object_radius_m**2)
        c = MountainClustering(
            n_nodes, alpha=alpha, beta=alpha / 2.0**2, kernel="squared", delta=None, max_centers=40
        ).fit(plane)
        labels = c.predict(plane)
        counts = np.bincount(labels, minlength=len(c.cluster_centers_))
        keep = np.flatnonzero(counts >= 30)
        # Each mountain peak (in order of height) seeds a multi-start sphere fit on the voxel points
        # not yet explained by an earlier sphere: the start whose sphere explains the most points wins,
        # so two touching objects under one peak give one of them (the other is tried next, on the
        # points left). Then the centre is refitted on the raw points of that sphere's surface.
        free = np.ones(len(vox_pts), dtype=bool)
        centre_list: list[FloatArray] = []
        view_list: list[int] = []
        for j in keep:
            for _ in range(2):  # a peak can hide two touching objects
                near = free & (np.linalg.norm(vox_pts[:, :2] - c.cluster_centers_[j], axis=1) < 2 * r)
                if near.sum() < 10:
                    break
                start = np.r_[c.cluster_centers_[j], np.median(vox_pts[near, 2])]
                fit = fit_sphere_multistart(vox_pts[free], r, start, inlier_m=0.05, loss_scale_m=0.05)
                if fit is None:
                    break
                on_vox = np.flatnonzero(free)[fit.inliers]
                sel = np.isin(vox_of_point, on_vox)
                if sel.sum() < min_points:  # a few stray range outliers, not an object
                    break
                centre = fit_sphere(a.points[sel], r, center0=fit.center, loss_scale_m=0.05)
                # the points this sphere explains (its surface and anything inside) are taken
                free &= np.linalg.norm(vox_pts - centre, axis=1) > r + 0.05
                # two spheres of radius r cannot be closer than 2r: a second centre that close is the
                # same object split in two (centres come in order of mountain height, so the first stays)
                if any(np.linalg.norm(centre - q) < 2 * r for q in centre_list):
                    continue
                # a cluster that is not a sphere of that radius (floor noise, range outliers) fits badly
                misfit = float(np.median(np.abs(np.linalg.norm(a.points[sel] - centre, axis=1) - r)))
                if misfit > max_misfit_m:
                    continue
                # the objects stand on the floor: a sphere whose centre is more than max_height_off_r radii
                # above or below the height r is a fit to stray points, not an object
                if abs(centre[2] - r) > max_height_off_r * r:
                    continue
                # a sphere that the cameras see through is not there (a fit to stray points between
                # two objects): the rays of the points behind it would have ended on its surface.
                # Tested with a sphere of 0.8 r, so that a centre a few cm off still passes.
                through = seen_through(a.points, a.T_map_cam[a.point_view, :3, 3], centre, 0.8 * r).sum()
                if through > max_see_through * sel.sum():
                    continue
                centre_list.append(centre)
                view_list.append(int(np.bincount(a.point_view[sel]).argmax()))
        if not centre_list:
            raise DegenerateError(
                f"the object map of area {a.name}",
                f"clustering found no object (of {len(keep)} mountain peaks with >= 30 points, none gave a sphere "
                f"of radius {r} m fitted by >= {min_points} points within {max_misfit_m} m)",
            )
        centres = np.array(centre_list).reshape(-1, 3)
        views = np.array(view_list, dtype=np.int64)
        log_clusters(state, plane, c, prefix=f"perception/cluster/{a.name}", centers=centres[:, :2])
        # Objects stand on the floor and the base moves in the plane: a planar map (points on z = 0,
        # cameras levelled at their heading) lets map integration solve
        # for the 3 planar degrees of freedom, which coplanar object centres determine far better than 6.
        a.local_map = LocalMap(
            points=np.c_[centres[:, :2], np.zeros(len(centres))],
            point_view=views,
            view_points=np.array([_levelled(T) for T in a.T_map_cam]),
            fov_deg=np.array(fov),
            range_m=np.array(MAP_RANGE_M),
            stereo=StereoParams(baseline_m=2.0, focal_px=float(world.K[0, 0]), disparity_sigma_px=6.0),
            name=a.name,
            planar=True,
        )
        true_in_map = (
            invert_transform(a.T_world_map_true) @ np.c_[world.objects_center_m, np.ones(len(world.objects_center_m))].T
        ).T[:, :3]
        d = np.linalg.norm(centres[:, None, :] - true_in_map[None, :, :], axis=2)
        nearest = d.argmin(axis=1)
        e = d[np.arange(len(centres)), nearest]
        a.center_truth = nearest.astype(np.int64)
        a.center_error_m = e
        errors.append(e)
        found.append(len(centres))
        objects += [
            {
                "area": a.name,
                "center_m": [float(v) for v in centres[i]],
                "true_object": int(nearest[i]),
                "error_m": float(e[i]),
            }
            for i in range(len(centres))
        ]
        # the centre error of every object, in the recording: each centre labelled with its error
        state.set_time(step=0)
        state.points(
            f"perception/cluster/{a.name}/objects",
            centres,
            radii_m=r,
            labels=[f"c{i}: {100 * e[i]:.1f} cm from object {nearest[i]}" for i in range(len(centres))],
        )
        for i in range(len(centres)):
            state.scalar(f"perception/cluster/{a.name}/center_error_m/c{i}", float(e[i]))
    err = np.concatenate(errors)
    metrics: dict[str, Any] = {
        "centers": float(sum(found)),
        "median_center_err_m": float(np.median(err)),
        "max_center_err_m": float(err.max()),
        # centres farther than one radius from every true object: not an object (a fit to stray points)
        "spurious_centers": float((err > r).sum()),
        "objects": objects,
    }
    report = StageReport(
        "clustering",
        f"{found[0]} + {found[1]} object centres (mountain method, sphere fits)",
        f"median {100 * metrics['median_center_err_m']:.1f} cm to the nearest true object centre",
        metrics,
        time.perf_counter() - t0,
    )
    return report


def _levelled(T_map_cam: FloatArray) -> FloatArray:
    """The camera at the same floor position and heading, optical axis horizontal (OpenCV axes, z = 0)."""
    z = T_map_cam[:3, 2].copy()
    yaw = np.arctan2(z[1], z[0])
    R = np.column_stack([[np.sin(yaw), -np.cos(yaw), 0.0], [0.0, 0.0, -1.0], [np.cos(yaw), np.sin(yaw), 0.0]])
    T = np.eye(4)
    T[:3, :3] = R
    T[:2, 3] = T_map_cam[:2, 3]
    return T


# --------------------------------------------------------------------------- 4. map integration


def mapmerge_stage(world: DemoWorld, areas: list[AreaMap], state: SharedState) -> tuple[MergeResult, StageReport]:
    """Merge area B's map into area A's through their overlapping view fields (odometry as a rough prior)."""
    t0 = time.perf_counter()
    a, b = areas
    assert a.local_map is not None and b.local_map is not None
    odom = odometry_poses(world)
    # odometry's rough prior on T_a_b: the base pose at B's first view in the frame of A (the first pose)
    prior = planar_pose_matrix(relative_planar(odom[0], odom[world.views_b[0]]))
    # The hypotheses are gated loosely around the prior (5 sigma of the heading odometry accumulates up
    # to B's first view); the merge is then accepted only if it is consistent with the prior under both
    # covariances, the odometry chain's and the estimate's own (chi-square, 3 dof, 99.9 %).
    n_steps = int(world.views_b[0])
    gate_rot_deg = float(np.degrees(5.0 * world.odom_sigma[2] * np.sqrt(n_steps)))
    # the fixed match threshold: half the least distance between two objects of the world, so a centre
    # (good to a few cm) falls within it of one object only, however far the prior put it
    c = world.config
    eps0 = 0.5 * (c.object_spacing_m - 2 * c.object_jitter_m)
    cfg = MatchConfig(
        threshold="fixed", eps0_m=eps0, prior_gate_rot_deg=gate_rot_deg, prior_gate_trans_m=0.6, min_matches=3
    )
    result = merge_maps(a.local_map, b.local_map, cfg, prior_T_a_b=prior)
    C_prior = odometry_chain_covariance(world, 0, int(world.views_b[0]))
    d = _planar_log(prior, result.T_a_b)
    prior_nees = float(d @ np.linalg.solve(C_prior + _closure_covariance(result), d))
    if prior_nees > 16.27:
        raise DegenerateError(
            "the transform T_a_b",
            f"the estimate from {len(result.matches)} common points is {np.degrees(abs(d[2])):.1f} deg / "
            f"{np.linalg.norm(d[:2]):.2f} m from the odometry prior: Mahalanobis distance^2 {prior_nees:.1f} under "
            "both covariances, above the chi-square 99.9 % bound 16.27 (3 dof)",
        )
    log_mapmerge(state, a.local_map, b.local_map, result, prefix="mapmerge")
    T_true = invert_transform(a.T_world_map_true) @ b.T_world_map_true
    rot, trans = pose_error(result.T_a_b, T_true)
    prot, ptrans = pose_error(prior, T_true)
    # a match is wrong when its two centres are nearest to different true objects, or when either centre is
    # farther than one radius from every true object (a fit to stray points, not an object)
    ta, tb, ea, eb = a.center_truth, b.center_truth, a.center_error_m, b.center_error_m
    r = world.object_radius_m
    if ta is not None and tb is not None and ea is not None and eb is not None:
        wrong = sum(int(ta[i] != tb[j] or ea[i] > r or eb[j] > r) for i, j in result.matches)
    else:
        wrong = -1
    metrics = {
        "matches": float(len(result.matches)),
        "wrong_matches": float(wrong),
        "prior_nees": prior_nees,
        "rot_err_deg": float(np.degrees(rot)),
        "trans_err_m": trans,
        "sigma_rot_deg": result.estimate.sigma_rot_deg,
        "sigma_trans_m": result.estimate.sigma_trans_m,
        "prior_rot_err_deg": float(np.degrees(prot)),
        "prior_trans_err_m": ptrans,
    }
    report = StageReport(
        "map integration",
        f"{len(result.matches)} common points, merged map of {len(result.merged.points)} points",
        f"T_a_b {metrics['rot_err_deg']:.2f} deg / {100 * trans:.1f} cm (odometry prior "
        f"{metrics['prior_rot_err_deg']:.2f} deg / {100 * ptrans:.1f} cm)",
        metrics,
        time.perf_counter() - t0,
    )
    return result, report


# --------------------------------------------------------------------------- 5. pose graph


def _planar_log(T_ref: FloatArray, T: FloatArray) -> FloatArray:
    """(3,) ``(x, y, theta)`` tangent of ``T_ref^-1 T`` (both (4, 4) planar), gtsam's Pose2 order, first order."""
    a, b = planar_pose_from_matrix(T_ref), planar_pose_from_matrix(T)
    return relative_planar(a, b)


def _chain_perturbations(
    world: DemoWorld, origin: int, views: NDArray[np.int64], n_samples: int, rng: np.random.Generator
) -> FloatArray:
    """(S, V, 3, 3) planar maps ``E = T_map_view' T_map_view^-1`` of odometry noise along the chain from
    base pose ``origin`` to each view: how a point seen from a view moves in the map frame when the
    odometry increments since the map's origin are off by their 1-sigma noise (sampled).

    All samples' chains are composed at once (the same operations as :func:`compose_planar`, on arrays)."""
    last = int(views.max())
    incs = world.base_odom[origin:last]
    noise = rng.normal(0.0, 1.0, (n_samples, len(incs), 3)) * world.odom_sigma
    nominal = [np.zeros(3)]
    for d in incs:
        nominal.append(compose_planar(nominal[-1], d))
    at = np.asarray(views, dtype=np.int64) - origin
    pose = np.zeros((n_samples, 3))
    chain = np.empty((len(incs) + 1, n_samples, 3))
    chain[0] = pose
    for k in range(len(incs)):
        b = incs[k] + noise[:, k]
        c, s = np.cos(pose[:, 2]), np.sin(pose[:, 2])
        yaw = np.arctan2(np.sin(pose[:, 2] + b[:, 2]), np.cos(pose[:, 2] + b[:, 2]))
        pose = np.stack([pose[:, 0] + c * b[:, 0] - s * b[:, 1], pose[:, 1] + s * b[:, 0] + c * b[:, 1], yaw], axis=1)
        chain[k + 1] = pose
    Tn_inv = np.linalg.inv(_planar3(np.array([nominal[int(i)] for i in at])))  # (V, 3, 3)
    Tp = _planar3(chain[at].transpose(1, 0, 2))  # (S, V, 3, 3)
    return Tp @ Tn_inv


def _planar3(p: FloatArray) -> FloatArray:
    """(..., 3, 3) homogeneous 2-D transforms of planar poses ``p`` (..., 3) ``(x, y, yaw)``."""
    c, s = np.cos(p[..., 2]), np.sin(p[..., 2])
    T = np.zeros((*p.shape[:-1], 3, 3))
    T[..., 0, 0], T[..., 0, 1], T[..., 0, 2] = c, -s, p[..., 0]
    T[..., 1, 0], T[..., 1, 1], T[..., 1, 2] = s, c, p[..., 1]
    T[..., 2, 2] = 1.0
    return T


def odometry_chain_covariance(world: DemoWorld, i: int, j: int) -> FloatArray:
    """(3, 3) first-order covariance of the odometry pose ``j`` relative to pose ``i`` (Pose2 tangent at pose j).

    Each increment's noise is additive in its ``(x, y, yaw)`` (``world.odom_sigma``); propagated with
    the planar adjoints of the poses along the chain.
    """
    P = np.zeros(3)
    S = np.zeros((3, 3))
    Jm = np.array([[0.0, -1.0], [1.0, 0.0]])
    for d in world.base_odom[i:j]:
        P = compose_planar(P, d)
        G = np.eye(3)
        c, s = np.cos(d[2]), np.sin(d[2])
        G[:2, :2] = [[c, s], [-s, c]]  # additive (x, y) noise of the increment, in its end frame
        A = np.eye(3)
        c, s = np.cos(P[2]), np.sin(P[2])
        A[:2, :2] = [[c, -s], [s, c]]
        A[:2, 2] = -Jm @ P[:2]
        S += (A @ G) @ np.diag(world.odom_sigma**2) @ (A @ G).T
    # left perturbation (in i's frame) -> right perturbation (at pose j): Ad(P)^-1
    A = np.eye(3)
    c, s = np.cos(P[2]), np.sin(P[2])
    A[:2, :2] = [[c, -s], [s, c]]
    A[:2, 2] = -Jm @ P[:2]
    Ai = np.linalg.inv(A)
    return Ai @ S @ Ai.T


def closure_drift_covariance(
    world: DemoWorld, areas: list[AreaMap], merge: MergeResult, *, n_samples: int = 300, seed: int = 0
) -> FloatArray:
    """(3, 3) covariance of ``T_a_b`` (Pose2 tangent ``x, y, theta``) from the odometry drift *within* each area.

    Each map's object centres were placed from its views' odometry poses, which drift from the map's
    origin step by step. Monte Carlo: sample the odometry noise of both areas' chains, move every matched
    centre with the perturbation of the view it was seen from, refit ``T_a_b`` to the moved pairs
    (Umeyama, planar) and take the spread of the refits about the unperturbed fit. Map integration's own
    covariance (from the point noise) does not hold this; the loop closure adds both.
    """
    a, b = areas
    assert a.local_map is not None and b.local_map is not None
    M = merge.matches
    if len(M) < 2:
        return np.zeros((3, 3))
    rng = np.random.default_rng([seed, 8200])
    pa = a.local_map.points[M[:, 0], :2]
    pb = b.local_map.points[M[:, 1], :2]
    va = a.local_map.point_view[M[:, 0]]
    vb = b.local_map.point_view[M[:, 1]]
    Ea = _chain_perturbations(world, 0, np.asarray(world.views_a), n_samples, rng)
    Eb = _chain_perturbations(world, int(world.views_b[0]), np.asarray(world.views_b), n_samples, rng)
    T0 = umeyama(np.c_[pa, np.zeros(len(pa))], np.c_[pb, np.zeros(len(pb))]).T_a_b
    xi = np.empty((n_samples, 3))
    for s in range(n_samples):
        qa = np.einsum("nij,nj->ni", Ea[s, va], np.c_[pa, np.ones(len(pa))])[:, :2]
        qb = np.einsum("nij,nj->ni", Eb[s, vb], np.c_[pb, np.ones(len(pb))])[:, :2]
        T = umeyama(np.c_[qa, np.zeros(len(qa))], np.c_[qb, np.zeros(len(qb))]).T_a_b
        xi[s] = _planar_log(T0, T)
    return np.cov(xi.T)


def _closure_covariance(merge: MergeResult) -> FloatArray:
    """Map integration's covariance of ``T_a_b`` as Pose2 ``(x, y, theta)``."""
    C = merge.estimate.covariance
    if C.shape == (6, 6):  # Pose3 tangent (rx, ry, rz, tx, ty, tz) -> planar (x, y, yaw)
        idx = [3, 4, 2]
        C = C[np.ix_(idx, idx)]
    return np.asarray(C, dtype=float)


def posegraph_stage(
    world: DemoWorld, merge: MergeResult, state: SharedState, areas: list[AreaMap] | None = None
) -> tuple[PoseGraphSolution, StageReport]:
    """The base's odometry plus the loop closure from map integration, optimised in 2-D.

    The closure's covariance is map integration's plus the drift of the views within each area
    (:func:`closure_drift_covariance`, when ``areas`` are given). Reported against the truth: ATE
    before and after, the closure's NEES under both covariances, and the predicted 1-sigma of the
    optimised trajectory's ATE (from the pose marginals).
    """
    t0 = time.perf_counter()
    odom = odometry_poses(world)
    g = PoseGraph(dim=2)
    g.poses = {k: odom[k].copy() for k in range(len(odom))}
    g.fixed = {0}
    info_odom = np.diag(1.0 / world.odom_sigma**2)
    for k, d in enumerate(world.base_odom):
        g.add_edge(k, k + 1, d, info_odom)
    # Loop closure: pose of B's map frame (base pose at B's first view) in A's frame (= world).
    b0 = int(world.views_b[0])
    meas = planar_pose_from_matrix(merge.T_a_b)
    C_merge = _closure_covariance(merge)
    C_drift = closure_drift_covariance(world, areas, merge, seed=world.config.seed) if areas else np.zeros((3, 3))
    C = C_merge + C_drift
    g.add_edge(0, b0, meas, np.linalg.inv(C))
    sol = solve_posegraph(g, init="file")
    log_posegraph(state, g, g.poses, sol, prefix="posegraph")
    truth = np.array([planar_pose_matrix(p) for p in world.base_true])
    est = np.array([planar_pose_matrix(p) for p in optimised_poses(sol, len(odom))])
    before = ate(np.array([planar_pose_matrix(p) for p in odom]), truth, align="none")
    after = ate(est, truth, align="none")
    # NEES of the closure against the true relative pose of the two map frames
    T_true = planar_pose_matrix(relative_planar(world.base_true[0], world.base_true[b0]))
    e = _planar_log(merge.T_a_b, T_true)
    nees = float(e @ np.linalg.solve(C, e))
    nees_merge = float(e @ np.linalg.solve(C_merge, e))
    # the optimised trajectory's predicted ATE: RMS over poses of the marginal position 1-sigma
    assert sol.problem is not None
    marg = marginal_covariances(sol.problem.graph, sol.values, list(range(len(odom))))
    sigma_ate = float(np.sqrt(np.mean([np.trace(marg[k][:2, :2]) for k in range(len(odom))])))
    metrics = {
        "ate_before_m": before.rmse,
        "ate_after_m": after.rmse,
        "ate_sigma_m": sigma_ate,
        "ate_worse_m": after.rmse - before.rmse,
        "closure_nees": nees,
        "closure_nees_merge_cov": nees_merge,
        "closure_sigma_trans_m": float(np.sqrt(np.linalg.eigvalsh(C[:2, :2]).max())),
        "closure_sigma_rot_deg": float(np.degrees(np.sqrt(C[2, 2]))),
        "final_cost": sol.final_cost,
    }
    report = StageReport(
        "pose graph",
        f"{len(odom)} poses, {len(g.edges)} edges (1 loop closure from the merged map, NEES {nees:.1f})",
        f"ATE {100 * after.rmse:.1f} cm (odometry alone {100 * before.rmse:.1f} cm; predicted 1-sigma "
        f"{100 * sigma_ate:.1f} cm)",
        metrics,
        time.perf_counter() - t0,
    )
    return sol, report


# --------------------------------------------------------------------------- 6. planning


def _disc(center: FloatArray, radius: float, sides: int = 12) -> FloatArray:
    """A regular polygon that contains the disc (circumscribed), (sides, 2)."""
    a = np.arange(sides) * 2 * np.pi / sides
    r = radius / np.cos(np.pi / sides)
    return center[None, :2] + r * np.c_[np.cos(a), np.sin(a)]


def planning_stage(
    world: DemoWorld, merge: MergeResult, posegraph: PoseGraphSolution, state: SharedState
) -> tuple[PlanResult, PlanResult, StageReport]:
    """V*GRAPH among the merged map's objects (checked against VGRAPH and the true objects), then E*GRAPH
    among walking people."""
    t0 = time.perf_counter()
    cfg = world.config
    margin = 0.15  # perceived centres are good to a few cm; keep a margin above that
    obstacles = [_disc(p, world.object_radius_m + margin) for p in map_in_world(merge, posegraph)]
    obstacles += list(world.walls)
    problem = StaticProblem.make(obstacles, world.start_xy, world.goal_xy, robot_radius_m=cfg.robot_radius_m)
    vstar = plan_static(problem, algorithm="vstar")
    vgraph = plan_static(problem, algorithm="vgraph")
    log_plan(state, problem, vstar, prefix="planning/static")
    # true clearance: distance from the path to every true object surface, minus the robot radius
    P = vstar.path
    clear = np.inf
    for c in world.objects_center_m[:, :2]:
        for k in range(len(P) - 1):
            a, b = P[k], P[k + 1]
            t = np.clip(np.dot(c - a, b - a) / max(np.dot(b - a, b - a), 1e-300), 0.0, 1.0)
            clear = min(clear, float(np.linalg.norm(a + t * (b - a) - c)) - world.object_radius_m - cfg.robot_radius_m)
    moving_obs = [MovingObstacle.constant(o) for o in obstacles] + [
        MovingObstacle.constant(sq, v) for sq, v in world.people
    ]
    mproblem = MovingProblem(
        moving_obs, world.start_xy, world.goal_xy, (cfg.robot_speed_mps,), True, cfg.robot_radius_m, "demo"
    )
    estar = plan_moving(mproblem)
    log_plan(state, mproblem, estar, prefix="planning/moving")
    hits: list[tuple[float, int]] = []
    if estar.found:
        from calgraph.planning.geometry import inflate

        inflated = [
            MovingObstacle(inflate([o.polygon], cfg.robot_radius_m)[0], o.times, o.offsets, o.final_velocity)
            for o in moving_obs
        ]
        hits = moving_path_collisions(inflated, estar.path, dt_s=1e-2)
    metrics = {
        "length_m": vstar.length,
        "vgraph_length_m": vgraph.length,
        "true_clearance_m": clear,
        "estar_arrival_s": float(estar.arrival_time) if estar.arrival_time is not None else float("nan"),
        "estar_collisions": float(len(hits)),
    }
    report = StageReport(
        "planning",
        f"V*GRAPH {vstar.length:.2f} m (VGRAPH {vgraph.length:.2f} m, {vstar.expanded} vs {vgraph.expanded} "
        f"expanded); E*GRAPH arrives at {metrics['estar_arrival_s']:.1f} s among {len(world.people)} people",
        f"clearance to true objects {100 * clear:.0f} cm; {len(hits)} collisions with people",
        metrics,
        time.perf_counter() - t0,
    )
    return vstar, estar, report


# --------------------------------------------------------------------------- the pipeline


def run_demo(
    config: DemoConfig | None = None,
    state: SharedState | None = None,
    *,
    progress: Callable[..., Iterable[Any]] = _no_progress,
) -> DemoResult:
    """Run every stage on the seeded demo world; each writes into ``state``.

    ``progress(iterable, *, total, desc)`` wraps the loops over the view points of each area (e.g. in a
    progress bar; :class:`~calgraph.estimation.jobs.RunContext`'s ``progress`` fits).
    """
    from threadpoolctl import threadpool_limits

    # The demo's matrices are small (N x 3 by 3 x k): BLAS threads only add their synchronisation,
    # which on a loaded machine costs several times the product itself (measured in docs/benchmarks.md).
    with threadpool_limits(limits=1, user_api="blas"):
        return _run_demo(config, state, progress)


def _run_demo(
    config: DemoConfig | None, state: SharedState | None, progress: Callable[..., Iterable[Any]]
) -> DemoResult:
    state = state or SharedState()
    world = make_demo_world(config)
    reports = []
    handeye, r = calibrate_stage(world, state)
    reports.append(r)
    areas, r = perception_stage(world, handeye.X, state, progress=progress)
    reports.append(r)
    reports.append(clustering_stage(world, areas, state))
    merge, r = mapmerge_stage(world, areas, state)
    reports.append(r)
    pg, r = posegraph_stage(world, merge, state, areas)
    reports.append(r)
    vstar, estar, r = planning_stage(world, merge, pg, state)
    reports.append(r)
    result = DemoResult(world, handeye, areas, merge, pg, vstar, estar, reports)
    log_world(state, result)
    state.text("summary", summary_markdown(reports))
    return result


def optimised_poses(posegraph: PoseGraphSolution, n_poses: int) -> FloatArray:
    """(P, 3) optimised base poses ``(x, y, yaw)``, in id order."""
    return np.array([posegraph.poses[k] for k in range(n_poses)])


def map_in_world(merge: MergeResult, posegraph: PoseGraphSolution) -> FloatArray:
    """(N, 3) merged map points in the world frame.

    The merged map lives in area A's map frame, the base's first pose; the pose graph keeps that
    pose fixed, so its optimised pose puts the map in the world.
    """
    T_world_a = planar_pose_matrix(posegraph.poses[0])
    return merge.merged.points @ T_world_a[:3, :3].T + T_world_a[:3, 3]


def summary_markdown(reports: list[StageReport]) -> str:
    """The stage table as markdown."""
    lines = ["| stage | key result | error vs truth | time |", "| --- | --- | --- | --- |"]
    lines += [f"| {r.stage} | {r.key_result} | {r.error} | {r.time_s:.1f} s |" for r in reports]
    return "\n".join(lines)
