"""Trajectory error metrics (ATE, RPE) and marginal covariances for pose graphs.

ATE/RPE follow Sturm et al., "A benchmark for the evaluation of RGB-D SLAM
systems", IROS 2012 (Sec. VI), with the conventions of evo (M. Grupp,
github.com/MichaelGrupp/evo), so that the numbers equal ``evo_ape``/``evo_rpe``
on the same pairs:

- :func:`associate` pairs timestamped trajectories (evo's ``associate_trajectories``:
  nearest stamp within ``max_diff``, default 0.01 s, optional offset), one to one.
- :func:`ate` is the RMSE of ``||t_gt_i - (s R t_est_i + t)||`` after a least-squares
  alignment of the positions (:func:`alignment`: Umeyama 1991, SE(3), Sim(3) or none).
- :func:`rpe` compares relative motions ``E = (Q_i^-1 Q_j)^-1 (P_i^-1 P_j)`` over the pairs of
  :func:`relative_pairs` (a delta in frames or metres; evo's default consecutive pairs, or all
  pairs), optionally after the Sim(3) scale correction; rigid alignment does not change it.

All poses are ``T_world_body`` (4, 4) (or model poses, see :func:`as_transforms`), metres and
radians. A pose graph has no timestamps: ``calgraph posegraph`` gives its vertices, in increasing
id order, the stamps of a ``--stamps`` file, or pairs them with a TUM ground truth line by line.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from calgraph.estimation.errors import InputError
from calgraph.estimation.geometry import rotation_angle, umeyama
from calgraph.estimation.posegraph.graph import pose_matrix
from calgraph.estimation.posegraph.options import ALIGNMENTS, DELTA_UNITS

__all__ = [
    "ALIGNMENTS",
    "DELTA_UNITS",
    "TrajectoryError",
    "alignment",
    "as_transforms",
    "associate",
    "ate",
    "marginal_covariances",
    "relative_pairs",
    "rpe",
]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class TrajectoryError:
    """Error statistics (metres, or radians for rotations): RMSE, mean, median, max, the alignment used, and
    ``count``, how many poses (ATE) or pose pairs (RPE) they summarise."""

    rmse: float
    mean: float
    median: float
    max: float
    rot_rmse_rad: float
    T_gt_est: FloatArray
    scale: float
    count: int = 0

    @property
    def rot_rmse_deg(self) -> float:
        return float(np.degrees(self.rot_rmse_rad))


def as_transforms(poses: ArrayLike | dict[int, Any]) -> FloatArray:
    """(n, 4, 4) SE(3) transforms from model poses (n, 3) / (n, 7), a dict id -> pose (id order) or (n, 4, 4)."""
    if isinstance(poses, dict):
        poses = np.stack([np.asarray(poses[k], dtype=float) for k in sorted(poses)])
    P = np.asarray(poses, dtype=float)
    if P.ndim == 3 and P.shape[1:] == (4, 4):
        return P.copy()
    if P.ndim != 2 or P.shape[1] not in (3, 7):
        raise InputError(f"expected poses (n, 3), (n, 7) or (n, 4, 4), got {P.shape}", field="poses")
    out = np.tile(np.eye(4), (len(P), 1, 1))
    for k, p in enumerate(P):
        M = pose_matrix(p)
        if P.shape[1] == 3:
            out[k, :2, :2] = M[:2, :2]
            out[k, :2, 3] = M[:2, 2]
        else:
            out[k] = M
    return out


def _stats(err: FloatArray, rot: FloatArray, T: FloatArray, s: float) -> TrajectoryError:
    if err.size == 0:
        raise InputError("no poses or pose pairs to compare", field="ground_truth")
    return TrajectoryError(
        float(np.sqrt(np.mean(err**2))),
        float(np.mean(err)),
        float(np.median(err)),
        float(np.max(err)),
        float(np.sqrt(np.mean(rot**2))),
        T,
        s,
        int(err.size),
    )


def _pair(
    estimate: ArrayLike | dict[int, Any], ground_truth: ArrayLike | dict[int, Any]
) -> tuple[FloatArray, FloatArray]:
    E, G = as_transforms(estimate), as_transforms(ground_truth)
    if E.shape != G.shape:
        raise InputError(
            f"estimate has {len(E)} poses, ground truth {len(G)}; pair them first (associate)", field="ground_truth"
        )
    return E, G


def alignment(
    estimate: ArrayLike | dict[int, Any], ground_truth: ArrayLike | dict[int, Any], *, align: str = "se3"
) -> tuple[FloatArray, float]:
    """``(T_gt_est (4, 4), scale)`` minimising ``sum_i ||t_gt_i - (s R t_est_i + t)||^2`` over positions.

    ``align``: "se3" (Umeyama, s = 1), "sim3" (Umeyama with scale) or "none" (identity). Poses
    that all lie in z = 0 are aligned in the plane (a rotation about z), the rest in 3-D.
    """
    E, G = _pair(estimate, ground_truth)
    if align == "none":
        return np.eye(4), 1.0
    if align not in ALIGNMENTS:
        raise InputError(f"unknown alignment {align!r}; expected se3, sim3 or none", field="align")
    planar = np.allclose(E[:, 2, 3], 0) and np.allclose(G[:, 2, 3], 0)
    sl = slice(0, 2) if planar else slice(0, 3)
    a = umeyama(G[:, sl, 3], E[:, sl, 3], with_scale=align == "sim3")
    return a.T_a_b, float(a.scale)


def ate(
    estimate: ArrayLike | dict[int, Any], ground_truth: ArrayLike | dict[int, Any], *, align: str = "se3"
) -> TrajectoryError:
    """Absolute trajectory error of ``estimate`` against ``ground_truth`` (same length, corresponding poses).

    After :func:`alignment` (``align`` "se3", "sim3" for monocular estimates, or "none"), the
    error of pose i is ``||t_gt_i - (s R t_est_i + t)||`` (metres; evo's APE translation part)
    and its rotation error ``angle(R_gt_i^T R R_est_i)`` (radians). Poses: model poses (n, 3) /
    (n, 7), (n, 4, 4) ``T_world_body`` or a dict id -> pose (id order); pair timestamped
    trajectories first with :func:`associate`.
    """
    E, G = _pair(estimate, ground_truth)
    T, s = alignment(E, G, align=align)
    p = s * (E[:, :3, 3] @ T[:3, :3].T) + T[:3, 3]
    err = np.linalg.norm(p - G[:, :3, 3], axis=1)
    rot = np.array([rotation_angle(g[:3, :3].T @ T[:3, :3] @ e[:3, :3]) for g, e in zip(G, E, strict=True)])
    return _stats(err, rot, T, s)


def rpe(
    estimate: ArrayLike | dict[int, Any],
    ground_truth: ArrayLike | dict[int, Any],
    *,
    delta: float = 1,
    delta_unit: str = "frames",
    all_pairs: bool = False,
    correct_scale: bool = False,
    rel_delta_tol: float = 0.1,
) -> TrajectoryError:
    """Relative pose error, as evo's ``evo_rpe``: translation (m) and rotation (rad) statistics.

    Over the pairs of :func:`relative_pairs` (``delta`` frames or metres, consecutive pairs by
    default as in evo, or ``all_pairs``), ``E_ij = (Q_i^-1 Q_j)^-1 (P_i^-1 P_j)`` with ``Q`` the
    ground truth and ``P`` the estimate (both (4, 4) ``T_world_body``); the error is
    ``||t(E_ij)||`` and the rotation error ``angle(R(E_ij))``. Rigid alignment cannot change it.
    ``correct_scale``: first scale the estimate's positions by the Sim(3) Umeyama scale (evo's
    ``--correct_scale``, for monocular estimates); the pairs in metres are then measured on the
    scaled estimate, and ``scale``/``T_gt_est`` of the result are that alignment's.
    """
    E, G = _pair(estimate, ground_truth)
    T, s = alignment(E, G, align="sim3") if correct_scale else (np.eye(4), 1.0)
    if correct_scale:
        E = E.copy()
        E[:, :3, 3] *= s
    pairs = relative_pairs(E, delta, unit=delta_unit, all_pairs=all_pairs, rel_delta_tol=rel_delta_tol)
    if not pairs:
        raise InputError(
            f"no pose pairs {delta} {delta_unit} apart in {len(E)} poses; use a smaller --delta", field="delta"
        )
    inv = np.linalg.inv
    rel = [inv(inv(G[i]) @ G[j]) @ (inv(E[i]) @ E[j]) for i, j in pairs]
    err = np.array([np.linalg.norm(r[:3, 3]) for r in rel])
    rot = np.array([rotation_angle(r[:3, :3]) for r in rel])
    return _stats(err, rot, T, s)


def associate(
    stamps_est: ArrayLike,
    stamps_ref: ArrayLike,
    *,
    max_diff: float = 0.01,
    offset: float = 0.0,
) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
    """Pair the poses of two trajectories by timestamp, as evo's ``associate_trajectories``.

    The shorter trajectory (the estimate when both are equally long) is the query: each of its
    stamps takes the nearest stamp of the other within ``max_diff`` (the first on a tie), the
    estimate's stamps shifted by ``offset`` (``t_est + offset ~ t_ref``, evo's ``--t_offset``).
    One to one: where two query stamps would take the same partner (possible only when
    ``max_diff`` exceeds half the stamp spacing, or with duplicate stamps) the nearer pair is kept
    (the earlier one on a tie) and the other dropped; evo keeps both and so uses one pose twice.
    Everywhere else the pairs are evo's.

    Parameters
    ----------
    stamps_est, stamps_ref
        (n,) and (m,) timestamps in seconds, each non-decreasing (as evo requires).
    max_diff
        Largest accepted ``|t_est + offset - t_ref|``, seconds (evo's ``--t_max_diff``, default 0.01).
    offset
        Seconds added to the estimate's stamps.

    Returns
    -------
    (idx_est, idx_ref)
        (k,) index arrays, increasing along the query trajectory; ``k >= 1``.

    Raises
    ------
    InputError
        Stamps that are not finite or decrease, negative ``max_diff``, or no pair at all.
    """
    te = np.asarray(stamps_est, dtype=float).reshape(-1) + float(offset)
    tr = np.asarray(stamps_ref, dtype=float).reshape(-1)
    if not (np.isfinite(max_diff) and max_diff >= 0):
        raise InputError(f"the largest time difference must be a non-negative number of seconds, got {max_diff}")
    for name, t in (("estimate", te), ("ground_truth", tr)):
        if t.size == 0 or not np.all(np.isfinite(t)):
            raise InputError(f"{name} timestamps must be finite and at least one", field=name)
        bad = np.flatnonzero(np.diff(t) < 0)
        if bad.size:
            k = int(bad[0]) + 1
            raise InputError(
                f"{name} timestamps decrease at pose {k} ({t[k - 1]!r} then {t[k]!r}); expected non-decreasing",
                field=name,
            )
    est_is_query = len(te) <= len(tr)
    q, c = (te, tr) if est_is_query else (tr, te)
    # nearest candidate; the first index of the nearest value, as np.argmin over |c - q_i| gives
    j = np.searchsorted(c, q, side="left")
    hi = np.minimum(j, len(c) - 1)
    lo = np.searchsorted(c, c[np.maximum(j - 1, 0)], side="left")
    d_hi, d_lo = np.abs(c[hi] - q), np.abs(c[lo] - q)
    pick = np.where((d_lo <= d_hi) & (j > 0), lo, hi)
    diff = np.abs(c[pick] - q)
    iq = np.flatnonzero(diff <= max_diff)
    ic = pick[iq]
    if iq.size:
        # one to one: per partner keep the nearest query (stable sort: the earlier one on a tie)
        order = np.lexsort((iq, diff[iq], ic))
        first = np.ones(order.size, dtype=bool)
        first[1:] = ic[order][1:] != ic[order][:-1]
        keep = np.sort(order[first])
        iq, ic = iq[keep], ic[keep]
    if iq.size == 0:
        raise InputError(
            f"no timestamps of the estimate and the ground truth match within {max_diff} s "
            f"(offset {offset} s; estimate {te[0] - offset:.6f}..{te[-1] - offset:.6f} s, "
            f"ground truth {tr[0]:.6f}..{tr[-1]:.6f} s)",
            field="ground_truth",
        )
    return (iq, ic) if est_is_query else (ic, iq)


def relative_pairs(
    estimate: ArrayLike | dict[int, Any],
    delta: float = 1,
    *,
    unit: str = "frames",
    all_pairs: bool = False,
    rel_delta_tol: float = 0.1,
) -> list[tuple[int, int]]:
    """Index pairs ``(i, j)`` over which :func:`rpe` compares motions, as evo's ``id_pairs_from_delta``.

    ``unit="frames"``: consecutive pairs ``(0, d), (d, 2d), ...`` (evo's default), or with
    ``all_pairs`` every ``(i, i + d)``. ``unit="m"`` (path length along the estimate's positions):
    consecutive pairs between the poses where the distance travelled since the last chosen pose
    first reaches ``delta`` (as in evo, the first chosen pose is the first that reaches it, not
    pose 0); with ``all_pairs``, for each ``i`` the ``j > i`` whose path length from ``i`` is
    nearest ``delta``, kept if within ``rel_delta_tol * delta``.
    """
    E = as_transforms(estimate)
    n = len(E)
    if unit == "frames":
        d = int(delta)
        if d != delta or d < 1:
            raise InputError(f"a delta in frames must be a positive integer, got {delta}", field="delta")
        if all_pairs:
            return [(i, i + d) for i in range(n - d)]
        ids = range(0, n, d)
        return list(zip(ids, ids[1:], strict=False))
    if unit != "m":
        raise InputError(f"unknown delta unit {unit!r}; expected frames or m", field="delta_unit")
    if not (np.isfinite(delta) and delta > 0):
        raise InputError(f"a delta in metres must be positive, got {delta}", field="delta")
    steps = np.linalg.norm(np.diff(E[:, :3, 3], axis=0), axis=1)
    if all_pairs:
        path = np.concatenate([[0.0], np.cumsum(steps)])
        tol = rel_delta_tol * delta
        out = []
        for i in range(n - 1):
            ahead = path[i + 1 :] - path[i]
            k = int(np.argmin(np.abs(ahead - delta)))
            if abs(ahead[k] - delta) <= tol:
                out.append((i, i + 1 + k))
        return out
    chosen, run = [], 0.0
    for i, s in enumerate(np.concatenate([[0.0], steps])):
        run += float(s)
        if run >= delta:
            chosen.append(i)
            run = 0.0
    return list(zip(chosen, chosen[1:], strict=False))


def marginal_covariances(graph: Any, values: Any, keys: list[int]) -> dict[int, FloatArray]:
    """Marginal covariances of the poses ``keys`` at ``values`` (gtsam.Marginals, Cholesky).

    In gtsam's tangent order: Pose2 ``(x, y, theta)``; Pose3 ``(rx, ry, rz, x, y, z)``
    (rotation first, body frame). The graph must be gauge-fixed (have a prior).
    """
    import gtsam

    m = gtsam.Marginals(graph, values)
    return {k: np.asarray(m.marginalCovariance(int(k)), dtype=float) for k in keys}
