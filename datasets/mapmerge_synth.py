"""Map-integration data: a seeded synthetic stereo scene and a planar split of a gtsam landmark dataset.

Synthetic scene (:func:`make_scene`): object points on the walls and on
furniture of two adjacent rooms joined by an opening (``layout="two_rooms"``)
or along a corridor (``layout="corridor"``), seen by two sets of view points
(map A on one side, map B on the other). Each map measures every point that
lies in one of its view fields, from its nearest such view point, by
triangulating noisy stereo measurements (:mod:`calgraph.estimation.mapmerge.localmap`). Options:
``clutter`` adds points seen by one map only (moved objects), ``repeated``
adds a periodic row of identical pillars that tempts wrong matches.
The truth is ``T_a_b`` and the index pairs of common points.

Real data (:func:`load_landmark_split`): a 2-D landmark SLAM dataset shipped
in the gtsam wheel (victoriaPark_reduced_1k.g2o, cityTrees_reduced_1k.g2o) is
solved once as a whole (Pose2 odometry + relative landmark positions); the
landmarks seen from the first and from the second half of the trajectory form
maps A and B, each expressed in the frame of the first pose of its half, each
landmark the mean of that half's own measurements. The reference ``T_a_b`` is
the relative pose of the two frames in the full solution; the planar view
points face along the robot heading.
"""

from __future__ import annotations

from dataclasses import replace
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from calgraph.datasets.gtsam_data import gtsam_data_dir
from calgraph.datasets.registry import DatasetInfo, register
from calgraph.estimation.errors import InputError
from calgraph.estimation.geometry import (
    StereoParams,
    invert_transform,
    project_stereo,
    transform_from_rt,
    triangulate_stereo,
)
from calgraph.estimation.mapmerge.localmap import LocalMap, MapPair, in_view_field, observe_points

__all__ = [
    "LAYOUTS",
    "make_scene",
    "camera_pose",
    "load_landmark_split",
    "LANDMARK_FILES",
]

FloatArray = NDArray[np.float64]
LAYOUTS = ("two_rooms", "corridor")
LANDMARK_FILES = {"victoria_split": "victoriaPark_reduced_1k.g2o", "citytrees_split": "cityTrees_reduced_1k.g2o"}


def camera_pose(position: Any, yaw: float, pitch: float = 0.0) -> FloatArray:
    """``T_world_cam`` (4, 4) of a camera at ``position`` (3,) looking along heading ``yaw`` (rad, about world z)
    tilted up by ``pitch`` (rad); OpenCV axes (z forward, x right, y down), world z up."""
    fwd = np.array([np.cos(yaw) * np.cos(pitch), np.sin(yaw) * np.cos(pitch), np.sin(pitch)])
    right = np.array([np.sin(yaw), -np.cos(yaw), 0.0])
    down = np.cross(fwd, right)
    return transform_from_rt(np.column_stack([right, down, fwd]), np.asarray(position, dtype=float))


def _box_corners(center: FloatArray, size: FloatArray, yaw: float) -> FloatArray:
    s = np.array([[sx, sy, sz] for sx in (-0.5, 0.5) for sy in (-0.5, 0.5) for sz in (0.0, 1.0)]) * size
    c, si = np.cos(yaw), np.sin(yaw)
    R = np.array([[c, -si, 0], [si, c, 0], [0, 0, 1.0]])
    return s @ R.T + center


def _world_points(
    layout: str, n_points: int, repeated: bool, rng: np.random.Generator, min_spacing_m: float
) -> FloatArray:
    if layout == "two_rooms":
        L, W, H = 14.0, 6.0, 2.6
        walls = [
            ((0, 0), (0, W)),
            ((L, 0), (L, W)),
            ((0, 0), (L, 0)),
            ((0, W), (L, W)),
            ((7, 0), (7, 1.5)),
            ((7, 4.5), (7, W)),
        ]  # partition with an opening y in [1.5, 4.5]
    else:
        L, W, H = 24.0, 3.0, 2.6
        walls = [((0, 0), (0, W)), ((L, 0), (L, W)), ((0, 0), (L, 0)), ((0, W), (L, W))]
    n_wall = int(0.55 * n_points)
    n_box = max(1, (n_points - n_wall) // 8)
    lens = np.array([np.hypot(b[0] - a[0], b[1] - a[1]) for a, b in walls])
    k = rng.choice(len(walls), size=n_wall, p=lens / lens.sum())
    s = rng.uniform(0, 1, n_wall)
    a = np.array([walls[i][0] for i in k], dtype=float)
    b = np.array([walls[i][1] for i in k], dtype=float)
    xy = a + s[:, None] * (b - a)
    pts = [np.column_stack([xy, rng.uniform(0.1, H - 0.1, n_wall)])]
    for _ in range(n_box):
        c = np.array([rng.uniform(0.6, L - 0.6), rng.uniform(0.6, W - 0.6), 0.0])
        size = rng.uniform([0.3, 0.3, 0.4], [1.2, 0.8, 1.6])
        pts.append(_box_corners(c, size, rng.uniform(0, np.pi)))
    if repeated:
        # identical pillars every 1.5 m along y = 1.0 (tempting shifted matches)
        for x in np.arange(1.0, L - 0.5, 1.5):
            for z in (0.4, 1.1, 1.8):
                pts.append(np.array([[x, 1.0, z], [x + 0.4, 1.0, z], [x, 1.4, z]]))
    return _thin(np.vstack(pts), min_spacing_m)


def _thin(p: FloatArray, spacing: float) -> FloatArray:
    """Drop points closer than ``spacing`` to an earlier kept point (distinct features)."""
    if spacing <= 0:
        return p
    from scipy.spatial import cKDTree

    tree = cKDTree(p)
    keep = np.ones(len(p), dtype=bool)
    for i, j in sorted(tree.query_pairs(spacing)):
        if keep[i] and keep[j]:
            keep[j] = False
    return p[keep]


def _view_points(layout: str, side: str, k: int, rng: np.random.Generator) -> FloatArray:
    out = []
    for i in range(k):
        if layout == "two_rooms":
            x = rng.uniform(1.5, 5.0) if side == "a" else rng.uniform(9.0, 12.5)
            y = rng.uniform(1.5, 4.5)
            toward = 0.0 if side == "a" else np.pi
        else:
            x = rng.uniform(2.0, 8.0) if side == "a" else rng.uniform(12.0, 18.0)
            y = rng.uniform(1.0, 2.0)
            toward = 0.0 if side == "a" else np.pi
        yaw = toward + rng.uniform(-0.5, 0.5) if i == 0 else rng.uniform(-np.pi, np.pi)
        out.append(camera_pose([x, y, rng.uniform(1.0, 1.5)], yaw, rng.uniform(-0.1, 0.1)))
    return np.stack(out)


def make_scene(
    seed: int = 0,
    *,
    layout: str = "two_rooms",
    n_points: int = 220,
    n_views: int = 3,
    fov_deg: tuple[float, float] = (70.0, 50.0),
    range_m: tuple[float, float] = (0.5, 8.0),
    stereo: StereoParams | None = None,
    noise: bool = True,
    clutter: int = 0,
    repeated: bool = False,
    min_common: int = 10,
    max_common: int = 40,
    prior_sigma_rot_deg: float = 5.0,
    prior_sigma_trans_m: float = 0.5,
    min_spacing_m: float = 0.4,
) -> MapPair:
    """A seeded synthetic pair of adjacent stereo maps with the truth.

    Parameters
    ----------
    seed
        Everything random comes from ``numpy.random.default_rng(seed)``.
    layout
        "two_rooms" (14 m x 6 m, a partition with an opening) or "corridor" (24 m x 3 m).
    n_points
        Object points in the world (walls and furniture corners).
    n_views
        View points per map.
    fov_deg, range_m, stereo
        View field (full angles, degrees; near/far, metres) and stereo rig of both maps.
    noise
        Add stereo pixel noise (False: exact points, for tests).
    clutter
        Points per map seen by that map only (inside its view fields).
    repeated
        Add a row of identical pillars every 1.5 m.
    min_common, max_common
        View points are redrawn (same stream) until the number of common points is in this range.
    min_spacing_m
        World points closer than this to another are dropped (distinct features).
    prior_sigma_rot_deg, prior_sigma_trans_m
        Noise of the rough prior ``T_a_b`` (odometry) stored with the pair.

    Returns
    -------
    MapPair with ``true_T_a_b`` (B's frame to A's) and ``true_matches`` (M, 2).
    """
    if layout not in LAYOUTS:
        raise InputError(f"unknown layout {layout!r}; expected one of {LAYOUTS}", field="layout")
    rng = np.random.default_rng(seed)
    stereo = stereo or StereoParams()
    fov = np.asarray(fov_deg, dtype=float)
    rr_ = np.asarray(range_m, dtype=float)
    world = _world_points(layout, n_points, repeated, rng, min_spacing_m)
    for _attempt in range(200):
        Va = _view_points(layout, "a", n_views, rng)
        Vb = _view_points(layout, "b", n_views, rng)
        sa = in_view_field(world, Va, fov, rr_).any(axis=1)
        sb = in_view_field(world, Vb, fov, rr_).any(axis=1)
        if min_common <= int(np.count_nonzero(sa & sb)) <= max_common:
            break
    else:
        raise InputError(f"no view-point layout with {min_common}..{max_common} common points", field="n_points")
    T_w_a, T_w_b = Va[0], Vb[0]
    ma0, idx_a = observe_points(world, Va, T_w_a, fov, rr_, stereo, rng=rng if noise else None)
    mb0, idx_b = observe_points(world, Vb, T_w_b, fov, rr_, stereo, rng=rng if noise else None)
    pa, va, Va_map = ma0.points, ma0.point_view, ma0.view_points
    pb, vb, Vb_map = mb0.points, mb0.point_view, mb0.view_points
    T_a_w = invert_transform(T_w_a)
    n_a0, n_b0 = len(pa), len(pb)
    if clutter:
        extra = []
        for Vm in (Va_map, Vb_map):
            k = rng.integers(0, len(Vm), clutter)
            r = rng.uniform(rr_[0] + 0.5, min(rr_[1], 6.0), clutter)
            ang_h = rng.uniform(-0.45, 0.45, clutter) * np.deg2rad(fov[0])
            ang_v = rng.uniform(-0.45, 0.45, clutter) * np.deg2rad(fov[1])
            pc = np.column_stack([np.tan(ang_h), np.tan(ang_v), np.ones(clutter)])
            pc *= (r / np.linalg.norm(pc, axis=1))[:, None]
            meas = project_stereo(pc, stereo)
            if noise:
                meas = meas + rng.normal(0.0, stereo.pixel_sigma_px, meas.shape)
            pc = triangulate_stereo(meas, stereo)
            extra.append((np.einsum("nij,nj->ni", Vm[k, :3, :3], pc) + Vm[k, :3, 3], k.astype(np.int64)))
        pa, va = np.vstack([pa, extra[0][0]]), np.concatenate([va, extra[0][1]])
        pb, vb = np.vstack([pb, extra[1][0]]), np.concatenate([vb, extra[1][1]])
    # shuffle so that indices carry no information about correspondence
    perm_a, perm_b = rng.permutation(len(pa)), rng.permutation(len(pb))
    pa, va, pb, vb = pa[perm_a], va[perm_a], pb[perm_b], vb[perm_b]
    inv_a, inv_b = np.argsort(perm_a), np.argsort(perm_b)
    common, ia, ib = np.intersect1d(idx_a, idx_b, return_indices=True)
    matches = np.column_stack([inv_a[ia], inv_b[ib]]).astype(np.int64)
    matches = matches[np.argsort(matches[:, 0])]
    assert n_a0 == len(idx_a) and n_b0 == len(idx_b)
    T_a_b = T_a_w @ T_w_b
    prior = _perturb(T_a_b, np.deg2rad(prior_sigma_rot_deg), prior_sigma_trans_m, rng)
    ma = LocalMap(pa, va, Va_map, fov, rr_, stereo, "A")
    mb = LocalMap(pb, vb, Vb_map, fov, rr_, stereo, "B")
    src = f"synthetic mapmerge scene (layout={layout}, seed={seed}, clutter={clutter}, repeated={repeated})"
    return MapPair(ma, mb, prior, T_a_b, matches, src)


def _perturb(T: FloatArray, sigma_rot: float, sigma_trans: float, rng: np.random.Generator) -> FloatArray:
    w = rng.normal(0.0, sigma_rot, 3)
    th = float(np.linalg.norm(w))
    K = np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])
    R = np.eye(3) if th < 1e-12 else np.eye(3) + np.sin(th) / th * K + (1 - np.cos(th)) / th**2 * K @ K
    return transform_from_rt(T[:3, :3] @ R, T[:3, 3] + rng.normal(0.0, sigma_trans, 3))


# ----------------------------------------------------------------------------------------------
# Real data: a planar landmark dataset from the gtsam wheel, split into two adjacent submaps.


def _parse_landmark_g2o(
    path: Path,
) -> tuple[list[tuple[int, int, FloatArray, FloatArray]], list[tuple[int, int, FloatArray]]]:
    odo, lms = [], []
    with open(path, encoding="ascii") as f:
        for ln, line in enumerate(f, 1):
            t = line.split()
            if not t:
                continue
            try:
                if t[0] == "EDGE_SE2":
                    info = np.array(list(map(float, t[6:12])))
                    I = np.array(
                        [[info[0], info[1], info[2]], [info[1], info[3], info[4]], [info[2], info[4], info[5]]]
                    )
                    odo.append((int(t[1]), int(t[2]), np.array(list(map(float, t[3:6]))), I))
                elif t[0] == "LANDMARK2":
                    lms.append((int(t[1]), int(t[2]), np.array([float(t[3]), float(t[4])])))
            except (ValueError, IndexError):
                raise InputError(f"malformed {t[0]} line", path=path, line=ln) from None
    return odo, lms


def _chain_ids(odo: list[tuple[int, int, FloatArray, FloatArray]]) -> list[int]:
    """Pose ids in trajectory order (landmark ids share the id space, so pose ids have gaps)."""
    return sorted({i for i, _, _, _ in odo} | {j for _, j, _, _ in odo})


def _dead_reckoning(odo: list[tuple[int, int, FloatArray, FloatArray]]) -> dict[int, tuple[float, float, float]]:
    """Odometry-only (x, y, theta) of every pose, starting at the origin."""
    ids = _chain_ids(odo)
    out = {ids[0]: (0.0, 0.0, 0.0)}
    for i, j, z, _I in sorted(odo, key=lambda e: e[0]):
        if i in out and j not in out:
            x, y, th = out[i]
            c, s = np.cos(th), np.sin(th)
            out[j] = (
                x + c * z[0] - s * z[1],
                y + s * z[0] + c * z[1],
                float(np.arctan2(np.sin(th + z[2]), np.cos(th + z[2]))),
            )
    if len(out) != len(ids):
        raise InputError("odometry edges do not form one chain", field="EDGE_SE2")
    return out


def _solve_landmark_slam(path: Path) -> tuple[FloatArray, dict[int, FloatArray], list[tuple[int, int, FloatArray]]]:
    """Full batch solution (x, y, theta per pose in trajectory order; landmarks) of a 2-D landmark g2o file.

    The landmark measurements' pose ids are renumbered to trajectory order.
    """
    import gtsam

    odo, lms = _parse_landmark_g2o(path)
    X = gtsam.symbol_shorthand.X
    Lk = gtsam.symbol_shorthand.L
    graph = gtsam.NonlinearFactorGraph()
    init = gtsam.Values()
    ids = _chain_ids(odo)
    poses = _dead_reckoning(odo)
    graph.add(gtsam.PriorFactorPose2(X(ids[0]), gtsam.Pose2(0, 0, 0), gtsam.noiseModel.Isotropic.Sigma(3, 1e-6)))
    for i, j, z, I in odo:
        graph.add(gtsam.BetweenFactorPose2(X(i), X(j), gtsam.Pose2(*z), gtsam.noiseModel.Gaussian.Information(I)))
    for k in ids:
        init.insert(X(k), gtsam.Pose2(*poses[k]))
    lm_noise = gtsam.noiseModel.Isotropic.Sigma(2, 0.8)

    def err(meas: FloatArray, this: Any, values: Any, H: Any) -> FloatArray:
        pose = values.atPose2(this.keys()[0])
        pt = values.atPoint2(this.keys()[1])
        H1 = np.zeros((2, 3), order="F")
        H2 = np.zeros((2, 2), order="F")
        e = pose.transformTo(pt, H1, H2) - meas
        if H is not None:
            H[0] = H1
            H[1] = H2
        return e

    for i, l, z in lms:
        graph.add(gtsam.CustomFactor(lm_noise, [X(i), Lk(l)], partial(err, z)))
        if not init.exists(Lk(l)):
            init.insert(Lk(l), gtsam.Pose2(*poses[i]).transformFrom(z))
    params = gtsam.LevenbergMarquardtParams()
    params.setMaxIterations(100)
    res = gtsam.LevenbergMarquardtOptimizer(graph, init, params).optimize()
    xyt = np.array([[res.atPose2(X(k)).x(), res.atPose2(X(k)).y(), res.atPose2(X(k)).theta()] for k in ids])
    L = {l: np.asarray(res.atPoint2(Lk(l))) for l in {l for _, l, _ in lms}}
    order = {k: n for n, k in enumerate(ids)}
    return xyt, L, [(order[i], l, z) for i, l, z in lms]


def _pose2_matrix(x: float, y: float, th: float) -> FloatArray:
    return transform_from_rt(
        np.array([[np.cos(th), -np.sin(th), 0], [np.sin(th), np.cos(th), 0], [0, 0, 1.0]]), [x, y, 0.0]
    )


def load_landmark_split(name: str = "victoria_split", *, stereo: StereoParams | None = None) -> MapPair:
    """Split a gtsam-shipped 2-D landmark dataset into two adjacent planar maps (see the module docstring).

    Each map's points are the mean of its own half's measurements of each
    landmark (pose of the full solution composed with the measured relative
    position), in the frame of the first pose of the half; ``point_view`` is
    the pose that saw the landmark nearest. ``stereo`` stands in for the
    measurement model (default: a wide-baseline rig whose depth sigma at 10 m
    is about the files' 0.8 m landmark sigma).
    """
    if name not in LANDMARK_FILES:
        raise InputError(f"unknown landmark split {name!r}; expected one of {sorted(LANDMARK_FILES)}", field="dataset")
    d = gtsam_data_dir()
    if d is None or not (d / LANDMARK_FILES[name]).exists():
        raise InputError(f"gtsam Data/{LANDMARK_FILES[name]} not found", field="dataset")
    path = d / LANDMARK_FILES[name]
    xyt, L, lms = _solve_landmark_slam(path)
    n = len(xyt)
    half = n // 2
    stereo = stereo or StereoParams(baseline_m=1.0, focal_px=600.0, disparity_sigma_px=4.8)
    T_w = np.stack([_pose2_matrix(*p) for p in xyt])
    maps = []
    frames = []
    for lo, hi, label in ((0, half, "A"), (half, n, "B")):
        T_w_m = T_w[lo]
        T_m_w = invert_transform(T_w_m)
        obs: dict[int, list[tuple[int, FloatArray]]] = {}
        for i, l, z in lms:
            if lo <= i < hi:
                pw = T_w[i] @ np.array([z[0], z[1], 0.0, 1.0])
                obs.setdefault(l, []).append((i, pw[:3]))
        ids = sorted(obs)
        pts, views, ranges, bearings = [], [], [], []
        for l in ids:
            pw = np.mean([p for _, p in obs[l]], axis=0)
            i_near = min(obs[l], key=lambda o: np.linalg.norm(o[1][:2] - T_w[o[0]][:2, 3]))[0]
            pts.append((T_m_w @ np.append(pw, 1.0))[:3])
            views.append(i_near)
        for i, _l, z in lms:
            if lo <= i < hi:
                ranges.append(np.hypot(*z))
                bearings.append(abs(np.arctan2(z[1], z[0])))
        used = sorted(set(views))
        cam_of = {i: k for k, i in enumerate(used)}
        vps = np.stack([T_m_w @ T_w[i] @ camera_pose([0, 0, 0], 0.0) for i in used])
        P = np.asarray(pts)
        P[:, 2] = 0.0
        fov_h = min(179.0, float(np.rad2deg(2 * max(bearings))) + 1.0)
        m = LocalMap(
            P,
            np.array([cam_of[i] for i in views], dtype=np.int64),
            vps,
            np.array([fov_h, 30.0]),
            np.array([0.0, 1.05 * max(ranges)]),
            stereo,
            label,
            planar=True,
        )
        maps.append((m, ids))
        frames.append(T_w_m)
    (ma, ida), (mb, idb) = maps
    common = sorted(set(ida) & set(idb))
    matches = np.array([[ida.index(l), idb.index(l)] for l in common], dtype=np.int64).reshape(-1, 2)
    T_a_b = invert_transform(frames[0]) @ frames[1]
    # the odometry-only guess is the natural rough prior
    odo, _ = _parse_landmark_g2o(path)
    dr = _dead_reckoning(odo)
    ids = _chain_ids(odo)
    prior = invert_transform(_pose2_matrix(*dr[ids[0]])) @ _pose2_matrix(*dr[ids[half]])
    return MapPair(replace(ma), replace(mb), prior, T_a_b, matches, f"gtsam wheel Data/{LANDMARK_FILES[name]} split")


def _scene_loader(**kw: Any) -> MapPair:
    return make_scene(**kw)


def _register_all() -> None:
    register(
        DatasetInfo(
            name="mapmerge_rooms",
            kind="mapmerge",
            description="two adjacent stereo maps of two rooms joined by an opening (params: seed, clutter, ...)",
            units_frames="metres; points in each map's frame, view points T_map_cam (OpenCV axes)",
            source="synthetic, seeded",
            loader=partial(_scene_loader, layout="two_rooms"),
            size_fn=lambda: "about 100-150 points per map, 10-40 common",
        )
    )
    register(
        DatasetInfo(
            name="mapmerge_corridor",
            kind="mapmerge",
            description="two adjacent stereo maps along a corridor with repeated pillars (params: seed, clutter...)",
            units_frames="metres; points in each map's frame, view points T_map_cam (OpenCV axes)",
            source="synthetic, seeded",
            loader=partial(_scene_loader, layout="corridor", repeated=True),
            size_fn=lambda: "about 100 points per map",
        )
    )
    for key, fname in LANDMARK_FILES.items():
        register(
            DatasetInfo(
                name=key,
                kind="mapmerge",
                description=f"{fname} landmarks from the first vs second half of the trajectory, planar",
                units_frames="metres; each map in the frame of the first pose of its half; cameras face the heading",
                source=f"gtsam wheel Data/{fname}",
                loader=partial(load_landmark_split, key),
                available_fn=partial(lambda f: (gtsam_data_dir() or Path("/nonexistent")).joinpath(f).exists(), fname),
            )
        )


_register_all()
