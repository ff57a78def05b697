"""Seeded hand/eye sessions for the estimator tests, built directly from the model equation.

``Y = A_i X B_i`` (see :mod:`calgraph.estimation.handeye.data`) with random X, Y and hand poses; noise
is a right perturbation ``T_meas = T_true Exp(n)``. The data side's generators live in
``datasets/``; this module only makes small inputs with known truth for the estimator tests.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from calgraph.estimation.geometry import invert_transform, so3_exp, transform_from_rt, transform_from_twist
from calgraph.estimation.handeye.data import HandEyeData, HandEyeSigmas, HandEyeTruth

FloatArray = NDArray[np.float64]


def exp_se3(xi: FloatArray) -> FloatArray:
    """(4, 4) exponential of a 6-vector (rotation first), as gtsam's Pose3.Expmap."""
    return transform_from_twist(xi)


def random_pose(rng: np.random.Generator, rot: float = np.pi, trans: float = 0.5) -> FloatArray:
    w = rng.normal(size=3)
    w *= rng.uniform(0, rot) / np.linalg.norm(w)
    return transform_from_rt(so3_exp(w), rng.uniform(-trans, trans, size=3))


def chessboard(rows: int = 5, cols: int = 6, square_m: float = 0.03) -> FloatArray:
    g = np.stack(np.meshgrid(np.arange(cols), np.arange(rows)), axis=-1).reshape(-1, 2) * square_m
    return np.column_stack([g - g.mean(axis=0), np.zeros(len(g))])


def make_session(
    seed: int = 0,
    n: int = 12,
    *,
    setup: str = "eye_in_hand",
    sigmas: HandEyeSigmas | None = None,
    noise: bool = True,
    hand_rot_rad: float = 0.6,
    K: FloatArray | None = None,
) -> HandEyeData:
    """A session whose camera looks at the target from about 0.5 m in every station."""
    rng = np.random.default_rng(seed)
    sig = sigmas or HandEyeSigmas()
    X = random_pose(rng, rot=np.pi, trans=0.1)
    # target in front of the camera: choose B_i first (target 0.4-0.6 m along camera z)
    H_true, B_true = [], []
    Y = random_pose(rng, rot=np.pi, trans=1.0)
    for _ in range(n):
        w = rng.normal(size=3)
        w *= rng.uniform(0.1, hand_rot_rad) / np.linalg.norm(w)
        B = transform_from_rt(so3_exp(w), np.array([*rng.uniform(-0.05, 0.05, 2), rng.uniform(0.4, 0.6)]))
        # Y = A X B  ->  A = Y B^-1 X^-1
        A = Y @ invert_transform(B) @ invert_transform(X)
        H = A if setup == "eye_in_hand" else invert_transform(A)
        H_true.append(H)
        B_true.append(B)
    H_true_a = np.stack(H_true)
    B_true_a = np.stack(B_true)

    def noisy(T: FloatArray, sr: float, st: float) -> FloatArray:
        if not noise:
            return T.copy()
        return T @ exp_se3(np.concatenate([rng.normal(0, sr, 3), rng.normal(0, st, 3)]))

    Hm = np.stack([noisy(h, sig.hand_rot_rad, sig.hand_trans_m) for h in H_true_a])
    Bm = np.stack([noisy(b, sig.cam_rot_rad, sig.cam_trans_m) for b in B_true_a])
    q = chessboard()
    pc = np.einsum("nij,mj->nmi", B_true_a[:, :3, :3], q) + B_true_a[:, None, :3, 3]
    obs = pc + (rng.normal(0, sig.point_m, pc.shape) if noise else 0.0)
    Kmat = np.array([[600.0, 0, 320], [0, 600.0, 240], [0, 0, 1]]) if K is None else K
    dist = np.array([-0.1, 0.02, 0.001, -0.0005, 0.0])
    from calgraph.estimation.geometry import project_points_with_jacobian

    pix = np.stack([project_points_with_jacobian(p, Kmat, dist)[0] for p in pc])
    pix = pix + (rng.normal(0, sig.pixel_px, pix.shape) if noise else 0.0)
    return HandEyeData(
        setup=setup,
        T_base_hand=Hm,
        T_cam_target=Bm,
        target_points=q,
        observed_points=obs,
        pixels=pix,
        K=Kmat,
        dist=dist,
        image_size=(640, 480),
        sigmas=sig,
        truth=HandEyeTruth(X=X, Y=Y, T_base_hand=H_true_a),
        source=f"tests.handeye_sim(seed={seed})",
    )
