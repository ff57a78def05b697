"""Next-best stations for hand/eye calibration: which joint configurations to record next.

Given a partial session (or none), the robot (a pinocchio model from a URDF, with its joint limits)
and the current estimate of ``X`` and ``Y`` (the board's pose), propose the next ``K`` stations that
most reduce the covariance of ``X``, each reachable (inside the joint limits, by forward kinematics),
with every board corner projecting into the image, and the board not too oblique.

Information. The estimator's model is linearised at ``(X, Y)`` (the one-stage graph with errors in
variables, :mod:`calgraph.estimation.handeye.residuals`): station i contributes the whitened
Jacobian ``J_i = [J_XY | J_H]`` of its measurement rows and its hand prior rows
(:func:`calgraph.estimation.handeye.observability.stacked_jacobian`). Its hand pose enters no other
factor, so eliminating it leaves the 12x12 information on ``(X, Y)``::

    L_i = A - B D^-1 B^T,    [[A, B], [B^T, D]] = J_i^T J_i

and the session's information is the sum of the ``L_i`` (exactly the information gtsam's
``Marginals`` inverts, at the same linearisation point). A weak planning prior on ``X`` and ``Y``
(``prior_rot_deg``, ``prior_trans_m``; what a CAD drawing tells) keeps the sum invertible while the
session leaves a direction unobservable. The covariance of ``X`` is the top-left 6x6 block of its
inverse. Criteria (greedy, one station at a time):

- ``"D"``: maximise ``-log det cov_X`` (unit free: the gain is the same in any units);
- ``"E"``: minimise the largest eigenvalue of ``cov_X`` with rotation in degrees and translation
  in millimetres (the worst combined direction, 1 deg weighted like 1 mm).

Candidates: camera views of the board sampled in task space (distance, tilt from the board normal,
roll; seeded), turned into hand poses through ``X`` and ``Y`` and into joint configurations by
damped least-squares inverse kinematics started from joint configurations sampled uniformly inside
the limits; then perturbed in joint space. Every candidate is re-checked by forward kinematics
(:func:`check_station`), so a proposal is feasible by construction of the check, not of the sampler.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from calgraph.estimation.errors import DegenerateError, InputError
from calgraph.estimation.geometry import (
    PinholeCamera,
    invert_transform,
    project_points,
    rotation_about,
    transform_from_rt,
)
from calgraph.estimation.handeye.data import SETUPS, HandEyeData, HandEyeSigmas
from calgraph.estimation.handeye.options import CRITERIA, ROBOT_NAMES

__all__ = [
    "CRITERIA",
    "ROBOT_NAMES",
    "Robot",
    "load_robot",
    "Candidates",
    "StationCheck",
    "check_station",
    "sample_candidates",
    "inverse_kinematics",
    "station_information",
    "session_information",
    "x_covariance",
    "criterion_value",
    "StationPlan",
    "plan_stations",
    "linearisation_point",
    "simulate_session",
    "example_truth",
    "camera_from_intrinsics",
]

FloatArray = NDArray[np.float64]


_DEG = np.degrees(1.0)


# ---------------------------------------------------------------------------------------------
# the robot
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Robot:
    """A fixed-base arm: pinocchio ``model``, the ``hand_frame`` whose pose is ``T_base_hand``.

    ``chain`` holds the configuration indices of the joints that move the hand frame; the other
    joints (fingers) are kept at ``q_rest``. Joint limits are the model's (radians or metres);
    ``urdf`` is the file the model was read from.
    """

    model: Any
    hand_frame: str
    source: str
    chain: tuple[int, ...]
    q_rest: FloatArray = field(repr=False)
    urdf: str = ""

    @property
    def n_joints(self) -> int:
        return int(self.model.nq)

    @property
    def q_min(self) -> FloatArray:
        return np.asarray(self.model.lowerPositionLimit, dtype=float)

    @property
    def q_max(self) -> FloatArray:
        return np.asarray(self.model.upperPositionLimit, dtype=float)

    @property
    def joint_names(self) -> list[str]:
        """Names of the configuration entries, in order (one per joint: revolute/prismatic only)."""
        return [str(n) for n in list(self.model.names)[1:]]

    @property
    def frame_id(self) -> int:
        return int(self.model.getFrameId(self.hand_frame))

    def fk(self, q: ArrayLike) -> FloatArray:
        """(4, 4) ``T_base_hand`` at joints ``q`` (nq,), or (N, 4, 4) for (N, nq)."""
        import pinocchio as pin

        Q = np.asarray(q, dtype=float)
        data = self.model.createData()
        fid = self.frame_id
        out = []
        for qi in np.atleast_2d(Q):
            pin.framesForwardKinematics(self.model, data, qi)
            out.append(np.asarray(data.oMf[fid].homogeneous, dtype=float))
        return out[0] if Q.ndim == 1 else np.stack(out)

    def lowest_point(self, q: ArrayLike) -> float:
        """Lowest z (base frame) of the chain's joint origins and the hand frame at ``q``, metres."""
        import pinocchio as pin

        data = self.model.createData()
        pin.framesForwardKinematics(self.model, data, np.asarray(q, dtype=float))
        joints = [int(j) for j in self.model.supports[int(self.model.frames[self.frame_id].parentJoint)] if int(j) > 0]
        zs = [float(data.oMi[j].translation[2]) for j in joints]
        return min([*zs, float(data.oMf[self.frame_id].translation[2])])

    def within_limits(self, q: ArrayLike, tol: float = 1e-9) -> bool:
        qq = np.asarray(q, dtype=float)
        return bool(np.all(qq >= self.q_min - tol) and np.all(qq <= self.q_max + tol))


def load_robot(urdf: str | Path | None = None, *, robot: str | None = None, hand_frame: str | None = None) -> Robot:
    """The arm of a URDF file (``urdf``) or an arm of example-robot-data by name (``robot``).

    ``hand_frame`` defaults to ``tool0`` when the model has it, else the model's last frame.
    Raises InputError (naming ``--urdf``, ``--robot`` or ``--hand-frame``) for a file pinocchio
    cannot read, an unknown name or frame, a floating or continuous joint, or infinite limits.
    """
    import pinocchio as pin

    if (urdf is None) == (robot is None):
        raise InputError("give exactly one of a URDF file or a robot name", field="--urdf")
    if urdf is not None:
        p = Path(urdf)
        if not p.is_file():
            raise InputError("no such file", path=p, field="--urdf")
        try:
            model = pin.buildModelFromUrdf(str(p))
        except (ValueError, RuntimeError) as exc:
            raise InputError(f"pinocchio cannot read the URDF: {exc}", path=p, field="--urdf") from None
        source, field_, urdf_file = str(p), "--urdf", p
    else:
        assert robot is not None
        if robot not in ROBOT_NAMES:
            raise InputError(f"unknown robot {robot!r}; expected one of {ROBOT_NAMES}", field="--robot")
        try:
            from example_robot_data.robots_loader import ROBOTS
        except ImportError:
            raise InputError(
                "the packaged arms need example-robot-data (pip install example-robot-data-loaders)", field="--robot"
            ) from None
        urdf_path = _erd_urdf(ROBOTS[robot])
        model = pin.buildModelFromUrdf(str(urdf_path))
        source, field_, urdf_file = f"example-robot-data:{robot} ({urdf_path.name})", "--robot", urdf_path
    if model.nq != model.nv:
        raise InputError(
            "only fixed-base arms of revolute and prismatic joints are supported (continuous or floating joint found)",
            field=field_,
        )
    lo, hi = np.asarray(model.lowerPositionLimit), np.asarray(model.upperPositionLimit)
    if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi)) and np.all(lo <= hi)):
        raise InputError("every joint needs finite limits (lower <= upper)", field=field_)
    frames = [str(f.name) for f in model.frames]
    if hand_frame is None:
        hand_frame = "tool0" if "tool0" in frames else frames[-1]
    if hand_frame not in frames:
        raise InputError(f"no frame {hand_frame!r} in the model (have e.g. {frames[-5:]})", field="--hand-frame")
    fid = model.getFrameId(hand_frame)
    parent = int(model.frames[fid].parentJoint)
    support = [int(j) for j in model.supports[parent] if int(j) > 0]
    chain = tuple(int(model.idx_qs[j]) for j in support if int(model.nqs[j]) == 1)
    if not chain:
        raise InputError(f"no joint moves the frame {hand_frame!r}", field="--hand-frame")
    q_rest = np.clip(np.zeros(model.nq), lo, hi)
    return Robot(model=model, hand_frame=hand_frame, source=source, chain=chain, q_rest=q_rest, urdf=str(urdf_file))


def _erd_urdf(loader: Any) -> Path:
    """The URDF file of an example-robot-data loader class (without building its meshes)."""
    from example_robot_data.utils import getModelPath

    sub = Path(loader.path) / loader.urdf_subpath / loader.urdf_filename
    return Path(getModelPath(str(sub))) / sub


# ---------------------------------------------------------------------------------------------
# feasibility: joint limits, board in view, obliqueness
# ---------------------------------------------------------------------------------------------
def _camera_target(setup: str, X: FloatArray, Y: FloatArray, H: FloatArray) -> FloatArray:
    """``T_cam_target`` predicted at hand pose ``H``: ``X^-1 A^-1 Y`` (``A = H`` eye-in-hand, ``H^-1`` eye-to-hand)."""
    Ainv = invert_transform(H) if setup == "eye_in_hand" else H
    return invert_transform(X) @ Ainv @ Y


@dataclass(frozen=True)
class StationCheck:
    """Why a configuration is or is not a usable station."""

    within_limits: bool
    in_view: bool
    tilt_deg: float
    above_floor: bool
    ok: bool


def check_station(
    robot: Robot,
    q: ArrayLike,
    *,
    setup: str,
    X: FloatArray,
    Y: FloatArray,
    board_points: FloatArray,
    camera: PinholeCamera,
    max_tilt_deg: float,
    max_off_axis_deg: float = 60.0,
    floor_z: float | None = None,
) -> StationCheck:
    """Check joints ``q``: inside the limits; by forward kinematics and projection, every board
    corner in front of the camera and inside the image (and less than ``max_off_axis_deg`` off
    the optical axis, where a strong distortion model folds back); the angle between the optical
    axis and the board normal (target z) at most ``max_tilt_deg``, camera on the board's front
    (-z) side; with ``floor_z``, every joint origin of the chain, the hand and the camera above
    that height (metres, base frame: a table the arm stands on)."""
    qq = np.asarray(q, dtype=float)
    limits = robot.within_limits(qq)
    B = _camera_target(setup, X, Y, robot.fk(qq))
    pc = board_points @ B[:3, :3].T + B[:3, 3]
    in_front = bool(np.all(pc[:, 2] > 1e-6))
    in_view = False
    if in_front:
        uv = project_points(pc, camera.K, np.asarray(camera.dist, dtype=float))
        off = np.linalg.norm(pc[:, :2], axis=1) / pc[:, 2]
        in_view = bool(
            np.all(np.isfinite(uv))
            and np.all((uv[:, 0] >= 0) & (uv[:, 0] < camera.width) & (uv[:, 1] >= 0) & (uv[:, 1] < camera.height))
            and np.all(off < np.tan(np.radians(max_off_axis_deg)))
        )
    tilt = float(np.degrees(np.arccos(np.clip(B[2, 2], -1.0, 1.0))))
    above = True
    if floor_z is not None:
        T_base_cam = robot.fk(qq) @ X if setup == "eye_in_hand" else X
        above = robot.lowest_point(qq) > floor_z and float(T_base_cam[2, 3]) > floor_z
    return StationCheck(limits, in_view, tilt, above, bool(limits and in_view and above and tilt <= max_tilt_deg))


# ---------------------------------------------------------------------------------------------
# candidates
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Candidates:
    """Feasible stations: joints (C, nq), hand poses (C, 4, 4), board tilt (C,) degrees."""

    q: FloatArray
    T_base_hand: FloatArray
    tilt_deg: FloatArray
    tried: int = 0

    def __len__(self) -> int:
        return int(self.q.shape[0])

    def subset(self, idx: ArrayLike) -> Candidates:
        i = np.asarray(idx, dtype=int)
        return Candidates(self.q[i], self.T_base_hand[i], self.tilt_deg[i], self.tried)


def inverse_kinematics(
    robot: Robot, T: FloatArray, q0: FloatArray, *, tol: float = 1e-9, max_iter: int = 100
) -> FloatArray | None:
    """Joints reaching hand pose ``T`` (damped least squares on ``log6(FK^-1 T)``, chain joints only), or None."""
    import pinocchio as pin

    model = robot.model
    data = model.createData()
    fid = robot.frame_id
    target = pin.SE3(T[:3, :3], T[:3, 3])
    q = q0.copy()
    cols = np.asarray(robot.chain)
    lo, hi = robot.q_min, robot.q_max
    for _ in range(max_iter):
        pin.framesForwardKinematics(model, data, q)
        err_se3 = data.oMf[fid].actInv(target)
        err = pin.log6(err_se3).vector
        if np.linalg.norm(err) < tol:
            return q if robot.within_limits(q) else None
        J = pin.Jlog6(err_se3) @ pin.computeFrameJacobian(model, data, q, fid, pin.LOCAL)[:, cols]
        step = J.T @ np.linalg.solve(J @ J.T + 1e-8 * np.eye(6), err)
        n = float(np.linalg.norm(step))
        if n > 0.5:
            step *= 0.5 / n
        q[cols] = np.clip(q[cols] + step, lo[cols], hi[cols])
    return None


def _look_at_view(
    rng: np.random.Generator, center: FloatArray, distance_m: tuple[float, float], max_tilt: float, spread: float
) -> FloatArray:
    """A random ``T_target_cam``: camera on the board's -z side looking at a point near the centre."""
    tilt = max_tilt * np.sqrt(rng.uniform())
    az = rng.uniform(0, 2 * np.pi)
    aim = center + np.r_[rng.uniform(-spread, spread, 2), 0.0]
    direction = np.array([np.sin(tilt) * np.cos(az), np.sin(tilt) * np.sin(az), -np.cos(tilt)])
    pos = aim + rng.uniform(*distance_m) * direction
    z = (aim - pos) / np.linalg.norm(aim - pos)
    up = np.array([0.0, 1.0, 0.0]) if abs(z[1]) < 0.9 else np.array([1.0, 0.0, 0.0])
    x = np.cross(up, z)
    x /= np.linalg.norm(x)
    R = np.stack([x, np.cross(z, x), z], axis=1) @ rotation_about([0, 0, 1], rng.uniform(-np.pi, np.pi))
    return transform_from_rt(R, pos)


def sample_candidates(
    robot: Robot,
    *,
    setup: str,
    X: FloatArray,
    Y: FloatArray,
    board_points: FloatArray,
    camera: PinholeCamera,
    n: int = 300,
    rng: np.random.Generator,
    max_tilt_deg: float = 50.0,
    distance_m: tuple[float, float] = (0.3, 0.8),
    joint_jitter_rad: float = 0.15,
    max_tries: int | None = None,
    floor_z: float | None = None,
) -> Candidates:
    """``n`` feasible stations (seeded by ``rng``), each checked by :func:`check_station`.

    Half come from task-space views (inverse kinematics from a joint configuration drawn
    uniformly inside the limits), half from joint-space perturbations (``N(0, joint_jitter_rad^2)``
    on the chain joints, clipped to the limits) of stations already found. Raises DegenerateError
    when none is found within ``max_tries`` (default ``40 n``) attempts.
    """
    if setup not in SETUPS:
        raise InputError(f"setup must be one of {SETUPS}, got {setup!r}", field="setup")
    center = board_points.mean(axis=0)
    spread = 0.15 * float(np.max(np.ptp(board_points, axis=0)))
    max_tries = 40 * n if max_tries is None else max_tries
    cols = np.asarray(robot.chain)
    lo, hi = robot.q_min, robot.q_max
    qs: list[FloatArray] = []
    Hs: list[FloatArray] = []
    tilts: list[float] = []
    kw: dict[str, Any] = dict(
        setup=setup, X=X, Y=Y, board_points=board_points, camera=camera, max_tilt_deg=max_tilt_deg, floor_z=floor_z
    )
    tries = 0
    while len(qs) < n and tries < max_tries:
        tries += 1
        if qs and rng.uniform() < 0.5:
            q = qs[int(rng.integers(len(qs)))].copy()
            q[cols] = np.clip(q[cols] + rng.normal(0.0, joint_jitter_rad, cols.size), lo[cols], hi[cols])
        else:
            V = _look_at_view(rng, center, distance_m, np.radians(max_tilt_deg), spread)  # T_target_cam
            C = invert_transform(V)
            H = Y @ V @ invert_transform(X) if setup == "eye_in_hand" else X @ C @ invert_transform(Y)
            q0 = robot.q_rest.copy()
            q0[cols] = rng.uniform(lo[cols], hi[cols])
            found = inverse_kinematics(robot, H, q0)
            if found is None:
                continue
            q = found
        chk = check_station(robot, q, **kw)
        if chk.ok:
            qs.append(q)
            Hs.append(robot.fk(q))
            tilts.append(chk.tilt_deg)
    if not qs:
        raise DegenerateError(
            "reachable stations",
            f"no configuration in {tries} tries reaches a view of the whole board within the limits",
        )
    return Candidates(np.stack(qs), np.stack(Hs), np.asarray(tilts), tries)


# ---------------------------------------------------------------------------------------------
# information
# ---------------------------------------------------------------------------------------------
def _schur_hand(J: FloatArray) -> FloatArray:
    """(12, 12) information on ``(X, Y)`` of one station's whitened rows ``J`` (r, 18) with its hand eliminated."""
    info = J.T @ J
    A, B, D = info[:12, :12], info[:12, 12:], info[12:, 12:]
    return A - B @ np.linalg.solve(D, B.T)


def station_information(
    setup: str,
    X: FloatArray,
    Y: FloatArray,
    T_base_hand: FloatArray,
    *,
    residual: str = "pose",
    sigmas: HandEyeSigmas | None = None,
    board_points: FloatArray | None = None,
    camera: PinholeCamera | None = None,
    hand_covariance: FloatArray | None = None,
) -> FloatArray:
    """(12, 12) Fisher information on ``(xi_X, xi_Y)`` of a new station at hand pose ``T_base_hand``.

    The measurement is the one predicted at ``(X, Y)`` (zero residual): a camera pose (``"pose"``),
    every board point in the camera frame (``"position"``) or every corner's pixel
    (``"reprojection"``, with ``camera``); the hand pose is eliminated (errors in variables).
    """
    from calgraph.estimation.handeye.observability import stacked_jacobian

    sig = HandEyeSigmas() if sigmas is None else sigmas
    H = np.asarray(T_base_hand, dtype=float)[None]
    B = _camera_target(setup, X, Y, H[0])
    kw: dict[str, Any] = {}
    if residual == "pose":
        kw["T_cam_target"] = B[None]
    else:
        if board_points is None:
            raise InputError(f"the {residual} residual needs the board points", field="board")
        pc = board_points @ B[:3, :3].T + B[:3, 3]
        kw["target_points"] = board_points
        if residual == "position":
            kw["observed_points"] = pc[None]
        else:
            if camera is None:
                raise InputError("the reprojection residual needs the camera intrinsics", field="camera")
            kw["pixels"] = project_points(pc, camera.K, np.asarray(camera.dist, dtype=float))[None]
            kw.update(K=camera.K, dist=np.asarray(camera.dist, dtype=float), image_size=(camera.width, camera.height))
    one = HandEyeData(setup=setup, T_base_hand=H, sigmas=sig, **kw)
    covs = None if hand_covariance is None else np.asarray(hand_covariance, dtype=float)[None]
    _, J = stacked_jacobian(one, X, Y, residual, with_hands=True, hand_covariances=covs)
    return _schur_hand(J)


def session_information(
    data: HandEyeData,
    X: FloatArray,
    Y: FloatArray,
    *,
    residual: str = "pose",
    T_base_hand: FloatArray | None = None,
) -> FloatArray:
    """(N, 12, 12) information on ``(xi_X, xi_Y)`` of each recorded station, hand eliminated.

    Evaluated at ``(X, Y)`` and hand poses ``T_base_hand`` (default: the measured ones; pass
    :attr:`HandEyeResult.T_base_hand` to linearise where the estimator did), with the measurements.
    """
    from calgraph.estimation.handeye.observability import stacked_jacobian

    H = np.asarray(data.T_base_hand if T_base_hand is None else T_base_hand, dtype=float)
    lin = replace(data, T_base_hand=H)
    out = []
    for i in range(data.n_stations):
        _, J = stacked_jacobian(lin.stations(slice(i, i + 1)), X, Y, residual, with_hands=True)
        out.append(_schur_hand(J))
    return np.stack(out) if out else np.zeros((0, 12, 12))


def _prior_information(prior_rot_deg: float, prior_trans_m: float) -> FloatArray:
    s = np.array([np.radians(prior_rot_deg)] * 3 + [prior_trans_m] * 3)
    return np.diag(np.concatenate([1.0 / s**2, 1.0 / s**2]))


def x_covariance(information: FloatArray) -> FloatArray:
    """(..., 6, 6) covariance of ``xi_X`` (rad, m) from (..., 12, 12) information on ``(xi_X, xi_Y)``."""
    return np.asarray(np.linalg.inv(information)[..., :6, :6], dtype=np.float64)


def camera_from_intrinsics(K: ArrayLike, image_size: tuple[int, int], dist: ArrayLike | None) -> PinholeCamera:
    """A :class:`PinholeCamera` of ``K`` (3, 3), ``(width, height)`` px and plumb-bob ``dist`` (<= 5, zero-padded)."""
    d = np.zeros(5) if dist is None else np.pad(np.asarray(dist, dtype=float).ravel(), (0, 5))[:5]
    d5 = (float(d[0]), float(d[1]), float(d[2]), float(d[3]), float(d[4]))
    return PinholeCamera.from_K(K, int(image_size[0]), int(image_size[1]), dist=d5)


_SCALE = np.array([_DEG] * 3 + [1e3] * 3)


def criterion_value(cov_X: FloatArray, criterion: str) -> FloatArray:
    """The criterion to maximise, of (..., 6, 6) covariances of X: ``-log det`` (D) or ``-lambda_max`` in deg/mm (E)."""
    if criterion == "D":
        sign, logdet = np.linalg.slogdet(cov_X)
        return np.where(sign > 0, -logdet, -np.inf)
    if criterion == "E":
        S = cov_X * _SCALE[:, None] * _SCALE[None, :]
        return -np.linalg.eigvalsh(S)[..., -1]
    raise InputError(f"unknown criterion {criterion!r}; expected one of {CRITERIA}", field="--criterion")


def _sigmas(cov_X: FloatArray) -> tuple[FloatArray, FloatArray]:
    d = np.sqrt(np.diag(cov_X))
    return _DEG * d[:3], d[3:]


# ---------------------------------------------------------------------------------------------
# the plan
# ---------------------------------------------------------------------------------------------
@dataclass
class StationPlan:
    """Proposed stations, best first, and what they are predicted to do to the 1-sigma of X.

    Attributes
    ----------
    q
        (K, nq) joint configurations (the model's units: rad, m), in recording order.
    T_base_hand, T_cam_target
        (K, 4, 4) their hand poses (forward kinematics) and predicted board poses in the camera.
    gains
        (K,) increase of the criterion by each station, given the session and the stations before it.
    sigma_rot_deg_before, sigma_trans_m_before
        (3,) 1-sigma of X (own axes) from the session (and the planning prior).
    sigma_rot_deg_after, sigma_trans_m_after
        (K, 3) the same after adding the first 1..K proposals.
    tilt_deg
        (K,) angle between the optical axis and the board normal.
    n_candidates
        Feasible candidates the proposals were chosen from.
    X, Y, setup
        The linearisation point and the setup.
    degenerate_session
        True when the session alone leaves X unobservable (linearised with the prior; see
        :func:`linearisation_point`).
    """

    q: FloatArray
    T_base_hand: FloatArray
    T_cam_target: FloatArray
    gains: FloatArray
    criterion: str
    sigma_rot_deg_before: FloatArray
    sigma_trans_m_before: FloatArray
    sigma_rot_deg_after: FloatArray
    sigma_trans_m_after: FloatArray
    tilt_deg: FloatArray
    n_candidates: int
    joint_names: list[str]
    X: FloatArray
    Y: FloatArray
    setup: str
    degenerate_session: bool = False


def _greedy(
    base: FloatArray, infos: FloatArray, k: int, criterion: str
) -> tuple[list[int], list[float], list[FloatArray]]:
    """Greedy selection of ``k`` of the candidate informations ``infos`` (C, 12, 12) added to ``base``."""
    total = base.copy()
    left = np.ones(infos.shape[0], dtype=bool)
    picks: list[int] = []
    gains: list[float] = []
    covs: list[FloatArray] = []
    current = float(criterion_value(x_covariance(total), criterion))
    for _ in range(min(k, infos.shape[0])):
        idx = np.flatnonzero(left)
        vals = criterion_value(x_covariance(total[None] + infos[idx]), criterion)
        j = int(idx[int(np.argmax(vals))])
        best = float(np.max(vals))
        picks.append(j)
        gains.append(best - current)
        current = best
        total = total + infos[j]
        covs.append(x_covariance(total))
        left[j] = False
    return picks, gains, covs


def linearisation_point(
    data: HandEyeData,
    residual: str,
    *,
    X_guess: FloatArray | None = None,
    prior_rot_deg: float = 30.0,
    prior_trans_m: float = 0.5,
) -> tuple[FloatArray, FloatArray, FloatArray | None, bool]:
    """``(X, Y, T_base_hand, degenerate)`` to linearise at.

    An observable session: the graph's solution (:func:`calibrate`). A session that leaves X
    unobservable (e.g. all rotations about one axis): the graph's solution with the planning prior
    on X centred at ``X_guess`` (the CAD mount; default the closed form's rotation with zero
    translation), which pins the unobservable directions at the guess and leaves the rest to the data.
    """
    import gtsam

    from calgraph.estimation.handeye.consistency import mean_pose, predicted_Y
    from calgraph.estimation.handeye.graph import (
        X_KEY,
        Y_KEY,
        build_graph,
        calibrate,
        camera_poses_from_points,
        hand_key,
        initial_guess,
    )
    from calgraph.estimation.solve import optimize

    try:
        res = calibrate(data, residual=residual, covariance=False)
        return res.X, res.Y, res.T_base_hand, False
    except DegenerateError:
        pass
    if X_guess is None:
        X0, _ = initial_guess(data, residual)
        Xg = X0.copy()
        Xg[:3, 3] = 0.0
    else:
        Xg = np.asarray(X_guess, dtype=float)
    poses = data
    if data.T_cam_target is None:
        poses = replace(data, T_cam_target=camera_poses_from_points(data, residual))
    Yg = mean_pose(predicted_Y(poses, Xg))
    graph, initial = build_graph(data, Xg, Yg, residual=residual)
    s = np.array([np.radians(prior_rot_deg)] * 3 + [prior_trans_m] * 3)
    graph.add(gtsam.PriorFactorPose3(X_KEY, gtsam.Pose3(Xg), gtsam.noiseModel.Diagonal.Sigmas(s)))
    v = optimize(graph, initial).values
    H = np.stack([v.atPose3(hand_key(i)).matrix() for i in range(data.n_stations)])
    return v.atPose3(X_KEY).matrix(), v.atPose3(Y_KEY).matrix(), H, True


def plan_stations(
    robot: Robot,
    *,
    session: HandEyeData | None = None,
    X: FloatArray | None = None,
    Y: FloatArray | None = None,
    X_guess: FloatArray | None = None,
    setup: str | None = None,
    k: int = 5,
    residual: str | None = None,
    criterion: str = "D",
    camera: PinholeCamera | None = None,
    board_points: FloatArray | None = None,
    sigmas: HandEyeSigmas | None = None,
    candidates: Candidates | None = None,
    n_candidates: int = 300,
    max_tilt_deg: float = 50.0,
    distance_m: tuple[float, float] = (0.3, 0.8),
    prior_rot_deg: float = 30.0,
    prior_trans_m: float = 0.5,
    joint_sigma_rad: float | None = None,
    floor_z: float | None = None,
    seed: int = 0,
) -> StationPlan:
    """Propose the ``k`` next stations that most reduce the covariance of X (greedy, D or E criterion).

    Parameters
    ----------
    robot
        The arm (:func:`load_robot`).
    session
        The stations recorded so far, or None to plan from scratch (then ``X``, ``Y``, ``setup``
        are required: e.g. the CAD mount and the board's pose in the base).
    X, Y
        Where to linearise; default: :func:`linearisation_point` of the session.
    X_guess
        A nominal X (e.g. the CAD mount) for a session that leaves X unobservable (see
        :func:`linearisation_point`).
    residual
        The estimator's residual the information is computed for (default ``reprojection`` when
        the session has pixels, else ``pose``).
    camera, board_points
        Intrinsics and board corners for the visibility check (and the pixel information);
        default: the session's ``K``/``dist``/``image_size`` and ``target_points``.
    candidates
        A candidate set to choose from (re-checked); default :func:`sample_candidates` with
        ``n_candidates``, ``max_tilt_deg``, ``distance_m`` and ``seed``.
    prior_rot_deg, prior_trans_m
        1-sigma of the planning prior on X and Y (only matters where the session leaves a direction
        unobservable; the estimate uses no prior).
    floor_z
        Keep the arm and the camera above this height (see :func:`check_station`).
    joint_sigma_rad
        Joint noise of the arm: each candidate's hand covariance through the arm's Jacobian
        instead of the session's isotropic hand sigmas.
    """
    if criterion not in CRITERIA:
        raise InputError(f"unknown criterion {criterion!r}; expected one of {CRITERIA}", field="--criterion")
    if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or k < 1:
        raise InputError(f"expected an integer >= 1, got {k!r}", field="--k")
    if session is None:
        if X is None or Y is None or setup is None:
            raise InputError("without a session, X, Y and the setup are required", field="--input")
        setup_ = setup
    else:
        setup_ = session.setup
        if setup is not None and setup != setup_:
            raise InputError(f"the session is {setup_}, not {setup}", field="--setup")
    if residual is None:
        residual = "reprojection" if session is not None and session.pixels is not None else "pose"
    T_lin = None
    degenerate = False
    if X is None or Y is None:
        assert session is not None
        X_, Y_, T_lin, degenerate = linearisation_point(
            session, residual, X_guess=X_guess, prior_rot_deg=prior_rot_deg, prior_trans_m=prior_trans_m
        )
        X = X_ if X is None else X
        Y = Y_ if Y is None else Y
    assert X is not None and Y is not None
    if camera is None:
        if session is None or session.K is None or session.image_size is None:
            raise InputError("the visibility check needs the camera intrinsics and image size", field="--camera-info")
        camera = camera_from_intrinsics(session.K, session.image_size, session.dist)
    if board_points is None:
        if session is None or session.target_points is None:
            raise InputError("the visibility check needs the board's corners", field="--board")
        board_points = np.asarray(session.target_points, dtype=float)
    sig = sigmas if sigmas is not None else (session.sigmas if session is not None else HandEyeSigmas())
    base = _prior_information(prior_rot_deg, prior_trans_m)
    if session is not None and session.n_stations:
        base = base + session_information(session, X, Y, residual=residual, T_base_hand=T_lin).sum(axis=0)
    kw: dict[str, Any] = dict(
        setup=setup_, X=X, Y=Y, board_points=board_points, camera=camera, max_tilt_deg=max_tilt_deg, floor_z=floor_z
    )
    rng = np.random.default_rng([seed, 18])
    if candidates is None:
        candidates = sample_candidates(robot, n=n_candidates, rng=rng, distance_m=distance_m, **kw)
    else:
        ok = [i for i in range(len(candidates)) if check_station(robot, candidates.q[i], **kw).ok]
        if not ok:
            raise DegenerateError(
                "reachable stations", "no given candidate is within the limits with the board in view"
            )
        candidates = candidates.subset(ok)
    infos = np.stack(
        [
            station_information(
                setup_,
                X,
                Y,
                candidates.T_base_hand[i],
                residual=residual,
                sigmas=sig,
                board_points=board_points,
                camera=camera,
                hand_covariance=None
                if joint_sigma_rad is None
                else _joint_cov(robot, candidates.q[i], joint_sigma_rad),
            )
            for i in range(len(candidates))
        ]
    )
    picks, gains, covs = _greedy(base, infos, k, criterion)
    r0, t0 = _sigmas(x_covariance(base))
    after = [_sigmas(c) for c in covs]
    H = candidates.T_base_hand[picks]
    return StationPlan(
        q=candidates.q[picks],
        T_base_hand=H,
        T_cam_target=np.stack([_camera_target(setup_, X, Y, h) for h in H]),
        gains=np.asarray(gains),
        criterion=criterion,
        sigma_rot_deg_before=r0,
        sigma_trans_m_before=t0,
        sigma_rot_deg_after=np.stack([a[0] for a in after]),
        sigma_trans_m_after=np.stack([a[1] for a in after]),
        tilt_deg=candidates.tilt_deg[picks],
        n_candidates=len(candidates),
        joint_names=robot.joint_names,
        X=np.asarray(X, dtype=float),
        Y=np.asarray(Y, dtype=float),
        setup=setup_,
        degenerate_session=degenerate,
    )


def _joint_cov(robot: Robot, q: FloatArray, joint_sigma_rad: float) -> FloatArray:
    """(6, 6) hand pose covariance (rotation first, hand frame) of joint noise at ``q``; chain joints only."""
    import pinocchio as pin

    data = robot.model.createData()
    J = pin.computeFrameJacobian(robot.model, data, q, robot.frame_id, pin.LOCAL)[:, list(robot.chain)]
    J = np.vstack([J[3:], J[:3]])
    return J @ J.T * joint_sigma_rad**2 + 1e-18 * np.eye(6)


# ---------------------------------------------------------------------------------------------
# simulation: what the robot would record at given joints
# ---------------------------------------------------------------------------------------------
def simulate_session(
    robot: Robot,
    q: ArrayLike,
    *,
    setup: str,
    X: FloatArray,
    Y: FloatArray,
    board: Any,
    camera: PinholeCamera,
    rng: np.random.Generator,
    sigmas: HandEyeSigmas | None = None,
    measurement: str = "pixels",
) -> HandEyeData:
    """A noisy session recorded at joints ``q`` (N, nq) with ground truth ``X``, ``Y``.

    True hand poses are the forward kinematics of ``q``; the measurements are those of
    :func:`calgraph.datasets.handeye_synth.session_from_views` (``board``: a
    :class:`~calgraph.perception.chessboard.Chessboard`), and ``joints`` holds ``q``.
    """
    from calgraph.datasets.handeye_synth import session_from_views

    Q = np.atleast_2d(np.asarray(q, dtype=float))
    H = robot.fk(Q).reshape(-1, 4, 4)
    V = np.stack([invert_transform(_camera_target(setup, X, Y, h)) for h in H])
    return session_from_views(
        V,
        setup=setup,
        X=X,
        Y=Y,
        rng=rng,
        sigmas=HandEyeSigmas() if sigmas is None else sigmas,
        measurement=measurement,
        board=board,
        camera=camera,
        true_hand=H,
        joints=Q,
        source=f"simulated on {robot.source}",
    )


def example_truth(rng: np.random.Generator) -> tuple[FloatArray, FloatArray]:
    """A plausible eye-in-hand truth for a UR-sized arm: ``X = T_hand_cam`` and ``Y = T_base_target``.

    The camera looks along the flange's z axis, turned by up to 10 deg about a random axis and
    offset by up to 5 cm across and 2-8 cm along it; the board lies on the table (z = 0, facing
    up: its z axis points down, away from the camera above it) 0.35-0.55 m in front of the base,
    within 0.15 m to the side, at a random yaw.
    """
    axis = rng.normal(size=3)
    R_X = rotation_about(axis / np.linalg.norm(axis), np.radians(rng.uniform(0.0, 10.0)))
    X = transform_from_rt(R_X, np.r_[rng.uniform(-0.05, 0.05, 2), rng.uniform(0.02, 0.08)])
    R_Y = rotation_about([0, 0, 1], rng.uniform(-np.pi, np.pi)) @ rotation_about([1, 0, 0], np.pi)
    Y = transform_from_rt(R_Y, [rng.uniform(0.35, 0.55), rng.uniform(-0.15, 0.15), 0.0])
    return X, Y
