"""Variance component estimation of the measurement sigmas."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from handeye_sim import make_session

from calgraph.datasets.handeye_synth import make_random_session
from calgraph.estimation.errors import InputError
from calgraph.estimation.geometry import pose_error
from calgraph.estimation.handeye import calibrate, estimate_sigmas
from calgraph.estimation.handeye.data import HandEyeData, HandEyeSigmas


def test_variance_components_recover_the_noise_level() -> None:
    # data with 0.3 deg / 3 mm on hand and camera, told the default 0.1 deg / 1 mm: the
    # rotation and translation factors bring the sigmas back to the truth
    r, t = np.deg2rad(0.3), 3e-3
    rot, trans = [], []
    for seed in range(4):
        data = make_session(300 + seed, 25, sigmas=HandEyeSigmas(r, t, r, t))
        est = estimate_sigmas(replace(data, sigmas=HandEyeSigmas()))
        assert est.converged
        rot.append(est.sigmas.cam_rot_rad / r)
        trans.append(est.sigmas.cam_trans_m / t)
    assert abs(np.mean(rot) - 1) < 0.1 and abs(np.mean(trans) - 1) < 0.1


# pixels and hand poses simulated with noise far from the defaults (0.1 deg, 1 mm, 0.5 px):
# hands 4x noisier, pixels 0.6x
_TRUE = HandEyeSigmas(np.deg2rad(0.4), 4e-3, np.deg2rad(0.1), 1e-3, 1e-3, 0.3)


def _pixel_session(seed: int, n: int = 10) -> HandEyeData:
    data = make_random_session(n, sigmas=_TRUE, seed=seed, measurement="pixels")
    return replace(data, sigmas=HandEyeSigmas())  # told the defaults


def test_sources_recover_hand_and_pixel_noise_within_their_standard_errors() -> None:
    # each group's variance factor is a chi2 over r_g degrees of freedom: the estimated sigma's
    # relative standard error is about sqrt(1 / (2 r_g)); every estimate is within 3 of them and
    # the pooled log-ratio of the seeds within 3 standard errors of the mean
    logs: dict[str, list[float]] = {"hand_rot": [], "hand_trans": [], "pixel": []}
    ses: dict[str, list[float]] = {k: [] for k in logs}
    for seed in range(4):
        est = estimate_sigmas(_pixel_session(40 + seed), "reprojection")  # auto: sources for pixels
        assert est.converged and est.groups == "sources"
        s = est.sigmas
        got = {
            "hand_rot": s.hand_rot_rad / _TRUE.hand_rot_rad,
            "hand_trans": s.hand_trans_m / _TRUE.hand_trans_m,
            "pixel": s.pixel_px / _TRUE.pixel_px,
        }
        for g, ratio in got.items():
            se = np.sqrt(1.0 / (2.0 * est.redundancy[g]))
            assert abs(np.log(ratio)) < 3 * se, (seed, g, ratio, se)
            logs[g].append(float(np.log(ratio)))
            ses[g].append(float(se))
        # the camera-pose sigmas do not enter a pixel solve and are left as given
        assert s.cam_rot_rad == HandEyeSigmas().cam_rot_rad
    for g in logs:
        assert abs(np.mean(logs[g])) < 3 * np.sqrt(np.mean(np.square(ses[g])) / len(logs[g])), g


def test_calibrate_with_estimated_noise_is_as_accurate_as_with_the_true_noise() -> None:
    # X error over seeds (RMS of the rotation angle and of the translation) with the estimated
    # sigmas is within 10 % of the error with the simulated (true) sigmas
    est_err, true_err = [], []
    for seed in range(6):
        data = _pixel_session(60 + seed, n=12)
        assert data.truth is not None
        res = calibrate(data, residual="reprojection", estimate_noise="auto", covariance=False)
        assert res.noise_estimate is not None and res.sigmas == res.noise_estimate.sigmas
        ref = calibrate(replace(data, sigmas=_TRUE), residual="reprojection", covariance=False)
        est_err.append(pose_error(res.X, data.truth.X))
        true_err.append(pose_error(ref.X, data.truth.X))
    e, t = np.array(est_err), np.array(true_err)
    ratio = np.sqrt(np.mean(e**2, axis=0)) / np.sqrt(np.mean(t**2, axis=0))
    assert np.all(ratio < 1.10), ratio


def test_calibrate_estimate_noise_is_the_solve_with_the_estimated_sigmas() -> None:
    data = _pixel_session(7)
    est = estimate_sigmas(data, "reprojection", groups="sources")
    a = calibrate(data, residual="reprojection", estimate_noise="sources", covariance=False)
    b = calibrate(replace(data, sigmas=est.sigmas), residual="reprojection", covariance=False)
    assert np.allclose(a.X, b.X, atol=1e-12) and a.sigmas == est.sigmas
    assert calibrate(data, residual="reprojection", covariance=False).sigmas == HandEyeSigmas()


def test_rot_trans_for_pixels_is_one_common_factor() -> None:
    # one group: hand and pixel sigmas scaled alike, so their ratio stays the default one
    est = estimate_sigmas(_pixel_session(8), "reprojection", groups="rot_trans")
    s, d = est.sigmas, HandEyeSigmas()
    assert est.converged and set(est.redundancy) == {"all"}
    k = s.pixel_px / d.pixel_px
    assert np.isclose(s.hand_rot_rad / d.hand_rot_rad, k) and np.isclose(s.hand_trans_m / d.hand_trans_m, k)


def test_noise_grouping_errors() -> None:
    data = make_session(5, 12)
    with pytest.raises(InputError, match="cannot be told apart"):
        estimate_sigmas(data, "pose", groups="sources")
    with pytest.raises(InputError, match="unknown sigma groups"):
        calibrate(data, estimate_noise="bogus")
    with pytest.raises(InputError, match="closed form"):
        calibrate(data, method="park", estimate_noise="auto")


@pytest.mark.slow
def test_hand_axes_recover_anisotropic_hand_noise_and_the_x_accuracy() -> None:
    # hand pose errors with per-axis sigmas (hand frame) far from isotropic: 0.1 / 0.5 / 0.3 deg,
    # 1 / 5 / 2 mm; each estimated axis sigma within 3 of its standard errors sqrt(1 / (2 r_g)),
    # and the X error (RMS over the seeds) within 20 % of the solve with the true covariances,
    # and lower than with isotropic per-source sigmas ("sources")
    from calgraph.estimation.geometry.lie import transform_from_twist

    axes = np.array([np.deg2rad(0.1), np.deg2rad(0.5), np.deg2rad(0.3), 1e-3, 5e-3, 2e-3])
    n = 12
    err: dict[str, list[tuple[float, float]]] = {"hand_axes": [], "true": [], "sources": []}
    for seed in range(4):
        d = make_random_session(n, sigmas=HandEyeSigmas(0, 0, 0, 0, 0, 0.3), seed=seed, measurement="pixels")
        assert d.truth is not None
        rng = np.random.default_rng(100 + seed)
        H = np.stack([h @ transform_from_twist(rng.normal(size=6) * axes) for h in d.truth.T_base_hand])
        d = replace(d, T_base_hand=H, sigmas=HandEyeSigmas())
        res = calibrate(d, residual="reprojection", estimate_noise="hand_axes", covariance=False)
        est = res.noise_estimate
        assert est is not None and est.converged and est.hand_axes is not None
        for a, g in enumerate(("hand_rx", "hand_ry", "hand_rz", "hand_tx", "hand_ty", "hand_tz")):
            se = np.sqrt(1.0 / (2.0 * est.redundancy[g]))
            assert abs(np.log(est.hand_axes[a] / axes[a])) < 3 * se, (seed, g, est.hand_axes[a] / axes[a])
        assert abs(np.log(res.sigmas.pixel_px / 0.3)) < 3 * np.sqrt(1.0 / (2.0 * est.redundancy["pixel"]))
        ref = calibrate(
            replace(d, sigmas=replace(d.sigmas, pixel_px=0.3)),
            residual="reprojection",
            hand_covariances=np.tile(np.diag(axes**2), (n, 1, 1)),
            covariance=False,
        )
        iso = calibrate(d, residual="reprojection", estimate_noise="sources", covariance=False)
        for k, r in (("hand_axes", res), ("true", ref), ("sources", iso)):
            err[k].append(pose_error(r.X, d.truth.X))
    rms = {k: np.sqrt(np.mean(np.square(v), axis=0)) for k, v in err.items()}
    assert np.all(rms["hand_axes"] < 1.2 * rms["true"]), (rms["hand_axes"], rms["true"])
    assert np.all(rms["hand_axes"] < rms["sources"]), (rms["hand_axes"], rms["sources"])


def test_hand_axes_and_given_hand_covariances_conflict() -> None:
    data = _pixel_session(9, n=6)
    covs = np.tile(np.eye(6) * 1e-6, (6, 1, 1))
    with pytest.raises(InputError, match="replaces the given hand covariances"):
        calibrate(data, residual="reprojection", estimate_noise="hand_axes", hand_covariances=covs)
    with pytest.raises(InputError, match="cannot be told apart"):
        estimate_sigmas(make_session(5, 12), "pose", groups="hand_axes")
