"""Varied, seeded scenes for benchmarking map integration (written for the association work of issue 14).

Unlike :func:`calgraph.datasets.mapmerge_synth.make_scene` (one two-room layout), every scene of
:func:`make_merge_scene` draws from its seed:

- the **layout**: ``rooms`` (a random rectangle split by partitions with openings), ``hall`` (an
  open floor with boxes and poles), ``corridor`` (long and narrow) or ``yard`` (trees and poles,
  no walls);
- the **view points**: 2-4 per map, positions on either side of the area, headings spread around
  the direction of the other map, heights 0.8-1.8 m, pitch +-0.15 rad;
- the **sensor**: field of view, far range, stereo baseline, focal length and disparity noise;
- the **number of common points** (6-40 unless given): world points seen by both maps beyond it
  are removed, so exactly that many lie in the overlap;
- **clutter**: points seen by one map only (moved objects), part of them inside the overlapping
  view field;
- **repeated structure**: a row of identical 3-point features at a period of 1-2.5 m across the
  area (tempting shifted matches);
- the **prior** ``T_a_b`` (odometry): a stated covariance (rotation 0.5-5 deg, translation
  0.05-0.5 m, 1 sigma, in gtsam's Pose3 tangent: ``T_prior = T_true Exp(xi)``, rotation first)
  and an error drawn from it, kept within 3 sigma per axis (``prior_outlier=True``: 4-8 sigma on
  one axis instead);
- **levelled maps** (``gravity_aligned``): both map frames have z up (rotation about z only
  between them, a 4-DOF ``T_a_b``), else each map's frame is its first camera (a full 6-DOF
  ``T_a_b``).

The truth is ``true_T_a_b`` (B's frame to A's) and ``true_matches`` (index pairs of the same world
point). Everything random comes from ``numpy.random.default_rng(seed)``.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from calgraph.datasets.mapmerge_synth import camera_pose
from calgraph.estimation.errors import InputError
from calgraph.estimation.geometry import StereoParams, invert_transform, so3_exp, transform_from_rt
from calgraph.estimation.mapmerge.localmap import MapPair, in_view_field, observe_points

__all__ = ["SCENE_LAYOUTS", "MergeScene", "make_merge_scene"]

FloatArray = NDArray[np.float64]
SCENE_LAYOUTS = ("rooms", "hall", "corridor", "yard")


@dataclass(frozen=True)
class MergeScene:
    """A generated scene: the :class:`MapPair` (with prior, its covariance and the truth) and what was drawn.

    ``params`` holds the drawn settings (layout, views, sensor, clutter, prior sigmas, the repeated
    row's period along world x ``repeat_period_m``, map A's frame in the world ``world_T_a``, ...);
    ``n_common`` is the number of true common points (all of them in the overlapping view field);
    ``prior_sigmas`` the prior's error in units of its stated sigma, per axis (6,).
    """

    pair: MapPair
    n_common: int
    prior_sigmas: FloatArray
    params: dict[str, Any] = field(default_factory=dict)


def _wall_points(
    walls: list[tuple[tuple[float, float], tuple[float, float]]], n: int, h: float, rng: Any
) -> FloatArray:
    lens = np.array([np.hypot(b[0] - a[0], b[1] - a[1]) for a, b in walls])
    k = rng.choice(len(walls), size=n, p=lens / lens.sum())
    s = rng.uniform(0, 1, n)
    a = np.array([walls[i][0] for i in k], dtype=float)
    b = np.array([walls[i][1] for i in k], dtype=float)
    xy = a + s[:, None] * (b - a)
    return np.column_stack([xy, rng.uniform(0.1, h - 0.1, n)])


def _boxes(n: int, L: float, W: float, rng: Any) -> FloatArray:
    out = []
    for _ in range(n):
        c = np.array([rng.uniform(0.6, L - 0.6), rng.uniform(0.6, W - 0.6), 0.0])
        size = rng.uniform([0.3, 0.3, 0.4], [1.4, 0.9, 1.8])
        s = np.array([[sx, sy, sz] for sx in (-0.5, 0.5) for sy in (-0.5, 0.5) for sz in (0.0, 1.0)]) * size
        yaw = rng.uniform(0, np.pi)
        R = np.array([[np.cos(yaw), -np.sin(yaw), 0], [np.sin(yaw), np.cos(yaw), 0], [0, 0, 1.0]])
        out.append(s @ R.T + c)
    return np.vstack(out) if out else np.zeros((0, 3))


def _poles(n: int, L: float, W: float, rng: Any) -> FloatArray:
    out = []
    for _ in range(n):
        c = rng.uniform([0.5, 0.5], [L - 0.5, W - 0.5])
        for z in np.sort(rng.uniform(0.2, 3.0, rng.integers(2, 5))):
            out.append([c[0] + rng.normal(0, 0.05), c[1] + rng.normal(0, 0.05), z])
    return np.asarray(out, dtype=float).reshape(-1, 3)


def _world(layout: str, density: float, rng: Any) -> tuple[FloatArray, float, float]:
    """World points (N, 3) of the layout and the area's length and width (m)."""
    if layout == "rooms":
        L, W, H = rng.uniform(10, 20), rng.uniform(5, 10), rng.uniform(2.4, 3.2)
        walls = [((0, 0), (0, W)), ((L, 0), (L, W)), ((0, 0), (L, 0)), ((0, W), (L, W))]
        for x in np.sort(rng.uniform(0.3 * L, 0.7 * L, rng.integers(1, 3))):
            lo, hi = sorted(rng.uniform(0.15 * W, 0.85 * W, 2))
            hi = max(hi, lo + 1.5)
            walls += [((x, 0), (x, lo)), ((x, min(hi, W)), (x, W))]
        n_wall = int(density * 2.0 * (L + W))
        pts = [_wall_points(walls, n_wall, H, rng), _boxes(int(density * L * W / 25), L, W, rng)]
    elif layout == "hall":
        L, W, H = rng.uniform(14, 24), rng.uniform(10, 16), rng.uniform(3, 5)
        walls = [((0, 0), (0, W)), ((L, 0), (L, W)), ((0, 0), (L, 0)), ((0, W), (L, W))]
        pts = [
            _wall_points(walls, int(density * 1.2 * (L + W)), H, rng),
            _boxes(int(density * L * W / 30), L, W, rng),
            _poles(int(density * L * W / 40), L, W, rng),
        ]
    elif layout == "corridor":
        L, W, H = rng.uniform(20, 32), rng.uniform(2.5, 4.0), rng.uniform(2.4, 3.0)
        walls = [((0, 0), (0, W)), ((L, 0), (L, W)), ((0, 0), (L, 0)), ((0, W), (L, W))]
        pts = [_wall_points(walls, int(density * 2.2 * L), H, rng), _boxes(int(density * L / 8), L, W, rng)]
    elif layout == "yard":
        L, W = rng.uniform(16, 26), rng.uniform(10, 18)
        pts = [_poles(int(density * L * W / 5), L, W, rng), _boxes(int(density * L * W / 40), L, W, rng)]
    else:
        raise InputError(f"unknown layout {layout!r}; expected one of {SCENE_LAYOUTS}", field="layout")
    return np.vstack(pts), float(L), float(W)


def _repeated_row(L: float, W: float, rng: Any) -> tuple[FloatArray, float]:
    period = rng.uniform(1.0, 2.5)
    y = rng.uniform(0.3 * W, 0.7 * W)
    out = []
    for x in np.arange(rng.uniform(0.5, period), L - 0.5, period):
        for z in (0.5, 1.2, 1.9):
            out.append([[x, y, z], [x + 0.35, y, z], [x, y + 0.35, z]])
    return np.asarray(out, dtype=float).reshape(-1, 3), float(period)


def _thin(p: FloatArray, spacing: float) -> FloatArray:
    from scipy.spatial import cKDTree

    keep = np.ones(len(p), dtype=bool)
    for i, j in sorted(cKDTree(p).query_pairs(spacing)):
        if keep[i] and keep[j]:
            keep[j] = False
    return p[keep]


def _views(side: str, k: int, L: float, W: float, rng: Any) -> FloatArray:
    out = []
    for _ in range(k):
        if side == "a":
            x, toward = rng.uniform(0.08 * L, 0.42 * L), 0.0
        else:
            x, toward = rng.uniform(0.58 * L, 0.92 * L), np.pi
        y = rng.uniform(0.2 * W, 0.8 * W)
        yaw = toward + rng.normal(0.0, 0.8)
        out.append(camera_pose([x, y, rng.uniform(0.8, 1.8)], yaw, rng.uniform(-0.15, 0.15)))
    return np.stack(out)


def _levelled(T_world_cam: FloatArray) -> FloatArray:
    """A frame at the camera's position with z up and x along the camera's horizontal heading."""
    f = T_world_cam[:3, 2]
    yaw = np.arctan2(f[1], f[0])
    R = np.array([[np.cos(yaw), -np.sin(yaw), 0], [np.sin(yaw), np.cos(yaw), 0], [0, 0, 1.0]])
    return transform_from_rt(R, T_world_cam[:3, 3])


def _draw(value: Any, draw: Any) -> Any:
    return draw() if value is None else value


def make_merge_scene(
    seed: int,
    *,
    layout: str | None = None,
    n_common: int | None = None,
    n_views: int | None = None,
    density: float | None = None,
    clutter: int | None = None,
    repeated: bool | None = None,
    gravity_aligned: bool | None = None,
    prior_sigma_rot_deg: float | None = None,
    prior_sigma_trans_m: float | None = None,
    prior_outlier: bool = False,
    noise: bool = True,
    max_attempts: int = 300,
) -> MergeScene:
    """A seeded pair of adjacent stereo maps; every argument left None is drawn from the seed.

    Parameters
    ----------
    seed
        Seed of everything random.
    layout
        One of :data:`SCENE_LAYOUTS`.
    n_common
        Exact number of world points seen by both maps (drawn in 6..40).
    n_views
        View points per map (2..4).
    density
        Feature density (points per metre of wall, scaled per layout; 2..5); ~10 gives maps of
        about 500 points.
    clutter
        Points per map seen by that map only (0..25); about half of them inside the overlap.
    repeated
        Add a row of identical features (drawn with probability 0.4).
    gravity_aligned
        Levelled map frames (z up; drawn with probability 0.5).
    prior_sigma_rot_deg, prior_sigma_trans_m
        Stated 1-sigma of the prior (0.5..5 deg, 0.05..0.5 m).
    prior_outlier
        Draw the prior's error at 4-8 sigma on one axis (a prior that lies about its accuracy).
    noise
        Stereo pixel noise on the measurements.

    Raises
    ------
    InputError
        A bad layout, or no view-point layout with enough common points in ``max_attempts`` draws.
    """
    rng = np.random.default_rng(seed)
    layout = _draw(layout, lambda: str(rng.choice(SCENE_LAYOUTS)))
    if layout not in SCENE_LAYOUTS:
        raise InputError(f"unknown layout {layout!r}; expected one of {SCENE_LAYOUTS}", field="layout")
    n_common = int(_draw(n_common, lambda: int(rng.integers(6, 41))))
    n_views = int(_draw(n_views, lambda: int(rng.integers(2, 5))))
    density = float(_draw(density, lambda: float(rng.uniform(2.0, 5.0))))
    clutter = int(_draw(clutter, lambda: int(rng.integers(0, 26))))
    repeated = bool(_draw(repeated, lambda: bool(rng.uniform() < 0.4)))
    gravity_aligned = bool(_draw(gravity_aligned, lambda: bool(rng.uniform() < 0.5)))
    s_rot = float(_draw(prior_sigma_rot_deg, lambda: float(rng.uniform(0.5, 5.0))))
    s_tr = float(_draw(prior_sigma_trans_m, lambda: float(rng.uniform(0.05, 0.5))))
    fov = np.array([rng.uniform(60, 90), rng.uniform(45, 65)])
    rr = np.array([0.5, rng.uniform(6.0, 12.0)])
    stereo = StereoParams(
        baseline_m=float(rng.uniform(0.1, 0.3)),
        focal_px=float(rng.uniform(500, 900)),
        disparity_sigma_px=float(rng.uniform(0.1, 0.3)),
    )
    world, L, W = _world(layout, density, rng)
    period = 0.0
    if repeated:
        row, period = _repeated_row(L, W, rng)
        world = np.vstack([world, row])
    world = _thin(world, 0.25)
    for _attempt in range(max_attempts):
        Va = _views("a", n_views, L, W, rng)
        Vb = _views("b", n_views, L, W, rng)
        both = in_view_field(world, Va, fov, rr).any(axis=1) & in_view_field(world, Vb, fov, rr).any(axis=1)
        if np.count_nonzero(both) >= n_common:
            break
    else:
        raise InputError(f"no view-point layout with {n_common} common points", field="n_common")
    common = np.flatnonzero(both)
    drop = rng.choice(common, len(common) - n_common, replace=False)
    world = np.delete(world, drop, axis=0)
    # clutter: moved objects, seen by one map only; about half inside the overlapping view field
    extra_a: list[tuple[FloatArray, bool]] = []
    extra_b: list[tuple[FloatArray, bool]] = []
    lo, hi = world.min(axis=0) - 1.0, world.max(axis=0) + 1.0
    for extra, V, Vo in ((extra_a, Va, Vb), (extra_b, Vb, Va)):
        want_in = clutter // 2
        for _ in range(200):
            if len(extra) >= clutter:
                break
            c = rng.uniform(lo, hi, (64, 3))
            mine = np.asarray(in_view_field(c, V, fov, rr).any(axis=1), dtype=bool)
            other = np.asarray(in_view_field(c, Vo, fov, rr).any(axis=1), dtype=bool)
            n_in = sum(1 for e in extra if e[1])
            for p, o in zip(c[mine], other[mine], strict=True):
                if len(extra) >= clutter:
                    break
                if o and n_in < want_in:
                    extra.append((p, True))
                    n_in += 1
                elif not o and len(extra) - n_in < clutter - want_in:
                    extra.append((p, False))
    T_w_a = _levelled(Va[0]) if gravity_aligned else Va[0]
    T_w_b = _levelled(Vb[0]) if gravity_aligned else Vb[0]
    noise_rng = rng if noise else None
    pts_a = np.vstack([world] + [e[0][None] for e in extra_a])
    pts_b = np.vstack([world] + [e[0][None] for e in extra_b])
    ma, idx_a = observe_points(pts_a, Va, T_w_a, fov, rr, stereo, rng=noise_rng, name="A")
    mb, idx_b = observe_points(pts_b, Vb, T_w_b, fov, rr, stereo, rng=noise_rng, name="B")
    # clutter has indices >= len(world) and never matches; shuffle so indices carry no information
    perm_a, perm_b = rng.permutation(ma.n_points), rng.permutation(mb.n_points)
    ma = replace(ma, points=ma.points[perm_a], point_view=ma.point_view[perm_a])
    mb = replace(mb, points=mb.points[perm_b], point_view=mb.point_view[perm_b])
    idx_a, idx_b = idx_a[perm_a], idx_b[perm_b]
    ia = {int(w): n for n, w in enumerate(idx_a) if w < len(world)}
    matches = np.array(
        sorted((ia[int(w)], n) for n, w in enumerate(idx_b) if w < len(world) and int(w) in ia), dtype=np.int64
    ).reshape(-1, 2)
    T_a_b = invert_transform(T_w_a) @ T_w_b
    sig = np.array([np.deg2rad(s_rot)] * 3 + [s_tr] * 3)
    free = np.array([2, 3, 4, 5]) if gravity_aligned else np.arange(6)
    if gravity_aligned:
        sig[:2] = np.deg2rad(0.05)  # levelled: roll and pitch known to an IMU's accuracy
    while True:
        z = np.zeros(6)
        z[free] = rng.normal(0.0, 1.0, len(free))
        if prior_outlier:
            k = int(rng.choice(free))
            z[k] = rng.choice([-1.0, 1.0]) * rng.uniform(4.0, 8.0)
            if np.max(np.abs(np.delete(z, k))) <= 3.0:
                break
        elif np.max(np.abs(z)) <= 3.0:
            break
    xi = z * sig
    prior = T_a_b @ transform_from_rt(so3_exp(xi[:3]), xi[3:])
    src = f"mapmerge_scenes(seed={seed}, layout={layout}, n_common={n_common}, gravity_aligned={gravity_aligned})"
    pair = MapPair(ma, mb, prior, T_a_b, matches, src, prior_cov=np.diag(sig**2), gravity_aligned=gravity_aligned)
    params = {
        "layout": layout,
        "n_views": n_views,
        "density": density,
        "clutter": clutter,
        "repeated": repeated,
        "repeat_period_m": period,
        "world_T_a": T_w_a,
        "gravity_aligned": gravity_aligned,
        "prior_sigma_rot_deg": s_rot,
        "prior_sigma_trans_m": s_tr,
        "prior_outlier": prior_outlier,
        "fov_deg": fov.tolist(),
        "far_m": float(rr[1]),
        "stereo": stereo,
    }
    return MergeScene(pair, len(matches), z, params)
