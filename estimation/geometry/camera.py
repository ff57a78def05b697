"""Camera models: the one home of pinhole (with OpenCV plumb-bob distortion) and spherical projection.

Frames: camera frame with OpenCV axes (x right, y down, z forward), metres; pixels ``(u, v)`` =
``(col, row)`` with pixel centres at integer indices. Distortion ``(k1, k2, p1, p2, k3)`` as in
OpenCV's ``projectPoints`` (Brown-Conrady); ``k3 = 0`` is exactly gtsam's ``Cal3DS2``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from calgraph.estimation.errors import InputError

__all__ = [
    "CameraModel",
    "distortion5",
    "PinholeCamera",
    "SphericalCamera",
    "camera_model",
    "project_points",
    "project_points_with_jacobian",
    "INTRINSICS",
    "intrinsics_jacobian",
]

FloatArray = NDArray[np.float64]


def distortion5(dist: ArrayLike | None) -> FloatArray:
    """``(k1, k2, p1, p2, k3)`` from a distortion vector of any length up to 5 (zero-padded)."""
    d = np.zeros(5)
    if dist is not None:
        dd = np.asarray(dist, dtype=float).reshape(-1)
        d[: min(5, dd.size)] = dd[:5]
    return d


def project_points(points_cam: ArrayLike, K: ArrayLike, dist: ArrayLike | None) -> FloatArray:
    """Project camera-frame points to pixels, pinhole + OpenCV plumb-bob distortion.

    Parameters
    ----------
    points_cam
        (M, 3) points in the camera frame (z forward), metres.
    K
        (3, 3) intrinsics.
    dist
        (5,) ``(k1, k2, p1, p2, k3)`` (shorter vectors are zero-padded; None for none).

    Returns
    -------
    (M, 2) pixel coordinates ``(u, v)``; NaN for points with ``z <= 0``.
    """
    P = np.asarray(points_cam, dtype=float).reshape(-1, 3)
    K = np.asarray(K, dtype=float)
    k1, k2, p1, p2, k3 = distortion5(dist)
    z = P[:, 2]
    ok = z > 0
    with np.errstate(divide="ignore", invalid="ignore"):
        x = np.where(ok, P[:, 0] / np.where(ok, z, 1.0), np.nan)
        y = np.where(ok, P[:, 1] / np.where(ok, z, 1.0), np.nan)
    r2 = x * x + y * y
    radial = 1 + k1 * r2 + k2 * r2 * r2 + k3 * r2 * r2 * r2
    xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    u = K[0, 0] * xd + K[0, 1] * yd + K[0, 2]
    v = K[1, 1] * yd + K[1, 2]
    return np.stack([u, v], axis=1)


def project_points_with_jacobian(
    p_cam: FloatArray, K: FloatArray, dist: FloatArray | None
) -> tuple[FloatArray, FloatArray]:
    """Pixels (M, 2) of (M, 3) camera-frame points and ``d pixel / d p`` (M, 2, 3): the model of :func:`project_points`.

    For optimisation: depths are clamped at 1e-9 m instead of giving NaN, so a
    solver step that puts a point behind the camera sees a large but finite residual.
    """
    k1, k2, p1, p2, k3 = distortion5(dist)
    z = np.maximum(p_cam[:, 2], 1e-9)
    x, y = p_cam[:, 0] / z, p_cam[:, 1] / z
    r2 = x * x + y * y
    rad = 1 + k1 * r2 + k2 * r2**2 + k3 * r2**3
    drad = k1 + 2 * k2 * r2 + 3 * k3 * r2**2  # d rad / d r2
    xd = x * rad + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * rad + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    dxd_dx = rad + x * drad * 2 * x + 2 * p1 * y + p2 * 6 * x
    dxd_dy = x * drad * 2 * y + 2 * p1 * x + p2 * 2 * y
    dyd_dx = y * drad * 2 * x + p1 * 2 * x + 2 * p2 * y
    dyd_dy = rad + y * drad * 2 * y + p1 * 6 * y + 2 * p2 * x
    fx, s, cx, fy, cy = K[0, 0], K[0, 1], K[0, 2], K[1, 1], K[1, 2]
    u = np.stack([fx * xd + s * yd + cx, fy * yd + cy], axis=1)
    m = p_cam.shape[0]
    Jd = np.zeros((m, 2, 2))  # d u / d (x, y)
    Jd[:, 0, 0] = fx * dxd_dx + s * dyd_dx
    Jd[:, 0, 1] = fx * dxd_dy + s * dyd_dy
    Jd[:, 1, 0] = fy * dyd_dx
    Jd[:, 1, 1] = fy * dyd_dy
    Jn = np.zeros((m, 2, 3))  # d (x, y) / d p
    Jn[:, 0, 0] = 1 / z
    Jn[:, 1, 1] = 1 / z
    Jn[:, 0, 2] = -x / z
    Jn[:, 1, 2] = -y / z
    return u, np.einsum("mij,mjk->mik", Jd, Jn)


#: order of the intrinsics in :func:`intrinsics_jacobian` (px; distortion unitless), skew not included
INTRINSICS = ("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3")


def intrinsics_jacobian(p_cam: FloatArray, K: FloatArray, dist: FloatArray | None) -> FloatArray:
    """``d pixel / d (fx, fy, cx, cy, k1, k2, p1, p2, k3)`` (M, 2, 9) of (M, 3) camera-frame points.

    The model of :func:`project_points_with_jacobian` (same depth clamp); the skew ``K[0, 1]`` is
    held at its value (the fx column then includes nothing of it).
    """
    k1, k2, p1, p2, k3 = distortion5(dist)
    z = np.maximum(p_cam[:, 2], 1e-9)
    x, y = p_cam[:, 0] / z, p_cam[:, 1] / z
    r2 = x * x + y * y
    r4 = r2 * r2
    r6 = r4 * r2
    rad = 1 + k1 * r2 + k2 * r4 + k3 * r6
    xd = x * rad + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * rad + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    fx, s, fy = K[0, 0], K[0, 1], K[1, 1]
    m = p_cam.shape[0]
    # d (xd, yd) / d (k1, k2, p1, p2, k3)
    Dx = np.stack([x * r2, x * r4, 2 * x * y, r2 + 2 * x * x, x * r6], axis=1)
    Dy = np.stack([y * r2, y * r4, r2 + 2 * y * y, 2 * x * y, y * r6], axis=1)
    J = np.zeros((m, 2, 9))
    J[:, 0, 0] = xd
    J[:, 1, 1] = yd
    J[:, 0, 2] = 1.0
    J[:, 1, 3] = 1.0
    J[:, 0, 4:] = fx * Dx + s * Dy
    J[:, 1, 4:] = fy * Dy
    return J


@dataclass(frozen=True)
class PinholeCamera:
    """Pinhole intrinsics (px) with OpenCV plumb-bob distortion ``(k1, k2, p1, p2, k3)``.

    Default: 1280 x 720 px, f = 700 px, close to the st_handeye camera; ``k3 = 0``
    so the model is also exactly gtsam's ``Cal3DS2``. :meth:`from_K` builds an
    undistorted camera from a (3, 3) matrix (the range-from-flow model).
    """

    fx: float = 700.0
    fy: float = 700.0
    cx: float = 640.0
    cy: float = 360.0
    width: int = 1280
    height: int = 720
    dist: tuple[float, float, float, float, float] = field(default=(-0.17, 0.03, 2e-4, -1e-4, 0.0))
    skew: float = 0.0

    @classmethod
    def from_K(
        cls,
        K: ArrayLike,
        width: int = 0,
        height: int = 0,
        dist: tuple[float, float, float, float, float] = (0.0, 0.0, 0.0, 0.0, 0.0),
    ) -> PinholeCamera:
        """Camera of a (3, 3) intrinsic matrix ``[[fx, s, cx], [0, fy, cy], [0, 0, 1]]`` (no validation)."""
        Km = np.asarray(K, dtype=float)
        return cls(
            fx=float(Km[0, 0]),
            fy=float(Km[1, 1]),
            cx=float(Km[0, 2]),
            cy=float(Km[1, 2]),
            width=width,
            height=height,
            dist=dist,
            skew=float(Km[0, 1]),
        )

    @property
    def K(self) -> FloatArray:
        """(3, 3) intrinsic matrix."""
        return np.array([[self.fx, self.skew, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    def _undistorted(self, what: str) -> None:
        if any(self.dist):
            raise InputError(f"{what} is defined for an undistorted camera, dist is {self.dist}", field="dist")

    def rays(self, shape: tuple[int, int]) -> FloatArray:
        """Unit ray of every pixel, (H, W, 3), camera frame (undistorted cameras only)."""
        self._undistorted("rays")
        h, w = shape
        cols, rows = np.meshgrid(np.arange(w, dtype=float), np.arange(h, dtype=float))
        pix = np.stack([cols, rows, np.ones_like(cols)], axis=-1)
        d = pix @ np.linalg.inv(self.K).T
        return d / np.linalg.norm(d, axis=-1, keepdims=True)

    def projection_jacobian(self, rays: FloatArray) -> FloatArray:
        """``d(col, row)/dP`` at ``P = rays`` (H, W, 2, 3); multiply by 1/range for a point at that range."""
        self._undistorted("projection_jacobian")
        x, y, z = rays[..., 0], rays[..., 1], rays[..., 2]
        Jn = np.zeros(rays.shape[:-1] + (2, 3))
        Jn[..., 0, 0] = 1.0 / z
        Jn[..., 0, 2] = -x / z**2
        Jn[..., 1, 1] = 1.0 / z
        Jn[..., 1, 2] = -y / z**2
        return np.einsum("ij,...jk->...ik", self.K[:2, :2], Jn)

    def project(self, P: FloatArray) -> FloatArray:
        """Pixel ``(col, row)`` (..., 2) of camera-frame points ``P`` (..., 3); NaN behind the camera."""
        P = np.asarray(P, dtype=float)
        return project_points(P.reshape(-1, 3), self.K, self.dist).reshape(P.shape[:-1] + (2,))


@dataclass(frozen=True)
class SphericalCamera:
    """Spherical image: pixel ``(row, col)`` looks along azimuth ``theta[row, col]`` and elevation ``phi[row, col]``.

    Ray ``d = (cos(phi) sin(theta), -sin(phi), cos(phi) cos(theta))`` in the
    OpenCV camera frame (theta positive to the right, phi positive up; the
    optical axis is theta = phi = 0). ``theta``, ``phi`` (H, W) radians,
    smooth in the pixel indices (e.g. a regular grid).
    """

    theta: FloatArray
    phi: FloatArray

    def rays(self, shape: tuple[int, int]) -> FloatArray:
        """Unit ray of every pixel, (H, W, 3), camera frame."""
        if self.theta.shape != tuple(shape):
            raise InputError(f"theta/phi have shape {self.theta.shape}, frames have {tuple(shape)}", field="theta")
        t, p = self.theta, self.phi
        return np.stack([np.cos(p) * np.sin(t), -np.sin(p), np.cos(p) * np.cos(t)], axis=-1)

    def projection_jacobian(self, rays: FloatArray) -> FloatArray:
        """``d(col, row)/dP`` at ``P = rays`` (H, W, 2, 3), through the local angle-to-pixel Jacobian."""
        x, y, z = rays[..., 0], rays[..., 1], rays[..., 2]
        s2 = x**2 + z**2
        s = np.sqrt(s2)
        with np.errstate(divide="ignore", invalid="ignore"):
            A = np.zeros(rays.shape[:-1] + (2, 3))
            A[..., 0, 0] = z / s2
            A[..., 0, 2] = -x / s2
            A[..., 1, 0] = x * y / s
            A[..., 1, 1] = -s
            A[..., 1, 2] = z * y / s
            # M = d(theta, phi)/d(col, row); pixel flow = M^-1 (angle flow).
            M = np.empty(rays.shape[:-1] + (2, 2))
            M[..., 0, 0] = np.gradient(self.theta, axis=1)
            M[..., 0, 1] = np.gradient(self.theta, axis=0)
            M[..., 1, 0] = np.gradient(self.phi, axis=1)
            M[..., 1, 1] = np.gradient(self.phi, axis=0)
            det = M[..., 0, 0] * M[..., 1, 1] - M[..., 0, 1] * M[..., 1, 0]
            Minv = (
                np.stack([np.stack([M[..., 1, 1], -M[..., 0, 1]], -1), np.stack([-M[..., 1, 0], M[..., 0, 0]], -1)], -2)
                / det[..., None, None]
            )
        return np.einsum("...ij,...jk->...ik", Minv, A)

    def project(self, P: FloatArray) -> FloatArray:
        """Pixel ``(col, row)`` (..., 2) of camera-frame points ``P`` (..., 3).

        Needs a regular grid (theta linear in the column only, phi linear in
        the row only); raises :class:`InputError` otherwise.
        """
        t, p = self.theta, self.phi
        h, w = t.shape
        t_axis, p_axis = t[0], p[:, 0]
        regular = (
            np.allclose(t, t_axis[None, :], atol=1e-12)
            and np.allclose(p, p_axis[:, None], atol=1e-12)
            and np.allclose(np.diff(t_axis), t_axis[1] - t_axis[0], rtol=1e-6, atol=1e-12)
            and np.allclose(np.diff(p_axis), p_axis[1] - p_axis[0], rtol=1e-6, atol=1e-12)
        )
        if not regular:
            raise InputError("warping needs a regular theta/phi grid (theta per column, phi per row)", field="theta")
        x, y, z = P[..., 0], P[..., 1], P[..., 2]
        theta = np.arctan2(x, z)
        phi = np.arctan2(-y, np.sqrt(x**2 + z**2))
        col = (theta - t_axis[0]) / ((t_axis[-1] - t_axis[0]) / (w - 1))
        row = (phi - p_axis[0]) / ((p_axis[-1] - p_axis[0]) / (h - 1))
        return np.stack([col, row], axis=-1)


CameraModel = PinholeCamera | SphericalCamera


def camera_model(
    K: ArrayLike | None = None, theta: ArrayLike | None = None, phi: ArrayLike | None = None
) -> CameraModel:
    """Validated camera model from ``K`` (3, 3), or from ``theta`` and ``phi`` (H, W) or axes ((W,), (H,)), radians.

    Raises :class:`InputError` naming the field for a bad shape, non-finite
    values, a singular ``K`` or an angle grid that does not vary.
    """
    if K is not None:
        if theta is not None or phi is not None:
            raise InputError("give either K (pinhole) or theta and phi (spherical), not both", field="K")
        Km = np.asarray(K, dtype=float)
        if Km.shape != (3, 3) or not np.all(np.isfinite(Km)):
            raise InputError(f"K must be a finite 3x3 matrix, got shape {Km.shape}", field="K")
        if not np.allclose(Km[2], [0.0, 0.0, 1.0]) or Km[1, 0] != 0 or Km[0, 0] <= 0 or Km[1, 1] <= 0:
            raise InputError("K must be [[fx, s, cx], [0, fy, cy], [0, 0, 1]] with fx, fy > 0", field="K")
        return PinholeCamera.from_K(Km)
    if theta is None or phi is None:
        raise InputError("a camera needs K (pinhole) or both theta and phi (spherical)", field="K")
    t = np.asarray(theta, dtype=float)
    p = np.asarray(phi, dtype=float)
    if t.ndim == 1 and p.ndim == 1:
        t, p = np.meshgrid(t, p)
    if t.ndim != 2 or t.shape != p.shape:
        raise InputError(
            f"theta and phi must both be (H, W) (or (W,) and (H,)), got {t.shape} and {p.shape}", field="phi"
        )
    if min(t.shape) < 3:
        raise InputError(f"theta/phi grids need at least 3x3 pixels, got {t.shape}", field="theta")
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(p))):
        raise InputError("theta and phi must be finite", field="theta")
    if np.any(np.abs(p) >= np.pi / 2):
        raise InputError("phi must lie strictly inside (-pi/2, pi/2) (the poles have no azimuth)", field="phi")
    cam = SphericalCamera(t, p)
    J = cam.projection_jacobian(cam.rays(t.shape))
    if not np.all(np.isfinite(J)):
        raise InputError(
            "theta/phi grid is singular somewhere (angles do not change with the pixel index)", field="theta"
        )
    return cam
