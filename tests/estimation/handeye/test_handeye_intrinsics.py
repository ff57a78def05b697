"""Intrinsics as variables of the reprojection graph, the outlier-station report, per-corner residuals."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from calgraph.datasets.handeye_synth import make_random_session
from calgraph.estimation.errors import InputError
from calgraph.estimation.geometry import pose_error
from calgraph.estimation.geometry.lie import transform_from_twist
from calgraph.estimation.handeye import calibrate
from calgraph.estimation.handeye.intrinsics import intrinsics_from_vector, intrinsics_vector
from calgraph.estimation.handeye.residuals import reprojection_residual_intrinsics
from calgraph.estimation.state import SharedState


def _perturbed(data):  # type: ignore[no-untyped-def]
    K = np.array(data.K)
    K[0, 0] *= 1.02
    K[1, 1] *= 0.985
    K[0, 2] += 15.0
    K[1, 2] -= 12.0
    dist = np.array(data.dist)
    dist[0] += 0.04  # k2 and k3 are left: one session of board views fixes them only to about 0.06
    return replace(data, K=K, dist=dist)


def test_reprojection_jacobians_match_finite_differences() -> None:
    """Jacobians w.r.t. X, Y, the hand pose (right perturbations) and the 9 intrinsics vs central differences."""
    data = make_random_session(3, "eye_in_hand", seed=5, measurement="pixels")
    assert data.truth is not None and data.pixels is not None and data.target_points is not None
    X, Y, H = data.truth.X, data.truth.Y, data.T_base_hand[1]
    seen = np.all(np.isfinite(data.pixels[1]), axis=1)
    q, u = data.target_points[seen], data.pixels[1][seen]
    K, dist = np.asarray(data.K), np.array([-0.2, 0.05, 1e-3, -2e-3, 0.01])
    for setup in ("eye_in_hand", "eye_to_hand"):
        r0, jx, jy, jh, jk = reprojection_residual_intrinsics(setup, X, Y, H, q, u, K, dist)

        def f(Xp, Yp, Hp, v, setup=setup):  # type: ignore[no-untyped-def]
            Kp, dp = intrinsics_from_vector(v, K, dist)
            return reprojection_residual_intrinsics(setup, Xp, Yp, Hp, q, u, Kp, dp)[0]

        v0 = intrinsics_vector(K, dist)
        for J, which in ((jx, 0), (jy, 1), (jh, 2)):
            num = np.zeros_like(J)
            for k in range(6):
                e = np.zeros(6)
                e[k] = 1e-6
                args_p = [X, Y, H]
                args_m = [X, Y, H]
                args_p[which] = args_p[which] @ transform_from_twist(e)
                args_m[which] = args_m[which] @ transform_from_twist(-e)
                num[:, k] = (f(*args_p, v0) - f(*args_m, v0)) / 2e-6
            np.testing.assert_allclose(J, num, atol=2e-3 * np.abs(num).max())
        num = np.zeros_like(jk)
        for k in range(9):
            h = 1e-4 * max(1.0, abs(v0[k]))
            vp, vm = v0.copy(), v0.copy()
            vp[k] += h
            vm[k] -= h
            num[:, k] = (f(X, Y, H, vp) - f(X, Y, H, vm)) / (2 * h)
        np.testing.assert_allclose(jk, num, rtol=1e-5, atol=1e-6 * np.abs(num).max())
        assert np.all(np.isfinite(r0))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_refine_intrinsics_recovers_perturbed_intrinsics(seed: int) -> None:
    """Simulated corners, truth known; camera info off by 2 % (fx), 1.5 % (fy), 15 / 12 px (cx / cy), 0.04 (k1)."""
    data = make_random_session(25, measurement="pixels", seed=seed)
    assert data.truth is not None and data.K is not None
    bad = _perturbed(data)
    ref = calibrate(bad, residual="reprojection", refine_intrinsics=True)
    plain = calibrate(bad, residual="reprojection")
    assert ref.K is not None and ref.dist is not None and ref.cov_intrinsics is not None
    truth, start, est = (
        intrinsics_vector(data.K, data.dist),
        intrinsics_vector(bad.K, bad.dist),
        intrinsics_vector(ref.K, ref.dist),
    )
    sig = np.sqrt(np.diag(ref.cov_intrinsics))
    assert np.all(np.abs(est - truth) < 4.0 * sig)  # consistent with the reported covariance
    moved = np.abs(start - truth) > 0
    assert np.all(np.abs(est - truth)[moved] < 0.3 * np.abs(start - truth)[moved])  # most of the error removed
    rot_ref, trans_ref = pose_error(ref.X, data.truth.X)
    rot_plain, trans_plain = pose_error(plain.X, data.truth.X)
    assert rot_ref < 0.5 * rot_plain and trans_ref < 0.5 * trans_plain
    assert plain.K is None and plain.cov_intrinsics is None


def test_refine_intrinsics_with_exact_intrinsics_keeps_them_within_their_sigma() -> None:
    data = make_random_session(20, measurement="pixels", seed=7)
    ref = calibrate(data, residual="reprojection", refine_intrinsics=True)
    assert ref.K is not None and ref.cov_intrinsics is not None
    z = (intrinsics_vector(ref.K, ref.dist) - intrinsics_vector(data.K, data.dist)) / np.sqrt(
        np.diag(ref.cov_intrinsics)
    )
    assert np.all(np.abs(z) < 4.0)


def test_refine_intrinsics_needs_the_reprojection_graph() -> None:
    data = make_random_session(8, measurement="pixels", seed=1)
    with pytest.raises(InputError, match="reprojection"):
        calibrate(data, residual="pose", refine_intrinsics=True)
    with pytest.raises(InputError, match="reprojection"):
        calibrate(data, residual="reprojection", method="tsai", refine_intrinsics=True)
    with pytest.raises(InputError, match="intrinsics sigmas"):
        calibrate(data, residual="reprojection", refine_intrinsics=True, intrinsics_sigmas=np.ones(4))


@pytest.mark.parametrize("residual", ["reprojection", "pose"])
def test_corrupted_station_is_flagged_and_kept(residual: str) -> None:
    """One station with a gross camera error (5 deg, 20 mm): flagged, reported with its residual, not dropped."""
    for seed in (3, 4, 5, 6):
        data = make_random_session(15, seed=seed, n_outliers=1, measurement="pixels")
        assert data.truth is not None and data.truth.outliers is not None
        bad = int(np.flatnonzero(data.truth.outliers)[0])
        for robust in (None, "huber", "cauchy"):
            res = calibrate(data, residual=residual, robust=robust)
            assert res.outliers and res.outliers[0].station == bad  # the worst flagged is the corrupted one
            o = res.outliers[0]
            assert o.ratio_to_median > 4 and str(bad) == o.name and "median" in o.reason
            # anything else flagged (a 1-in-1000 noise draw) is far below it
            assert all(other.ratio_to_median < o.ratio_to_median / 5 for other in res.outliers[1:])
            assert len(res.station_residuals) == 15  # kept in the solve
            if robust is not None:
                assert o.robust_weight is not None and o.robust_weight < 0.05
    clean = make_random_session(15, seed=3, measurement="pixels")
    assert calibrate(clean, residual=residual).outliers == []


def test_corner_residuals_in_result_recording_and_job(tmp_path) -> None:  # type: ignore[no-untyped-def]
    from calgraph.estimation.jobs.handeye import handeye
    from calgraph.estimation.state.layout import log_handeye

    data = make_random_session(6, seed=2, measurement="pixels")
    res = calibrate(data, residual="reprojection", refine_intrinsics=True)
    assert res.corner_residuals is not None and data.pixels is not None
    assert res.corner_residuals.shape == data.pixels.shape
    np.testing.assert_array_equal(np.isnan(res.corner_residuals), np.isnan(data.pixels))
    rms = [np.sqrt(np.nanmean(np.sum(r**2, axis=1))) for r in res.corner_residuals]
    assert res.T_base_hand is not None
    state = SharedState()
    log_handeye(state, data, res)
    paths = {w.record.path for w in state.writes_under("calibration")}
    assert any(p.endswith("camera/corners") for p in paths) and any("corner_residuals" in p for p in paths)
    assert "calibration/residuals/outlier" in paths
    assert all(np.isfinite(rms))
    path = tmp_path / "s.json"
    from calgraph.datasets.handeye_json import save_handeye_json

    save_handeye_json(data, path)
    out = handeye(input=str(path), residual="reprojection", refine_intrinsics=True)
    assert out["intrinsics"]["names"][0] == "fx" and len(out["intrinsics"]["refined"]) == 9
    assert out["outlier_stations"] == []
    json.dumps(out, default=lambda v: np.asarray(v).tolist())
    with pytest.raises(InputError, match="cross-check"):
        handeye(input=str(path), residual="reprojection", refine_intrinsics=True, cross_check=True)
