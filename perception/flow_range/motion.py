"""Camera motion and the motion field: per-frame twists, rotational and translational image flow.

A static point seen along the unit ray ``d`` at range ``rho`` moves in the image by
``u = J (-omega x d) + (1/rho) J (-v) = u_rot + u_trans_unit / rho`` (see
:mod:`calgraph.perception.flow_range.estimate`), ``J = d pi / dP`` the projection Jacobian of the
camera model (:mod:`calgraph.estimation.geometry.camera`). This module holds the motion
between frame pairs, the two flow components, and the projection helpers the warped
refinement needs. Everything is a pure function of arrays.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from calgraph.estimation.errors import DegenerateError
from calgraph.estimation.geometry import (
    CameraModel,
    PinholeCamera,
    as_transform,
    invert_transform,
    transform_from_twist,
    twist_from_transform,
)
from calgraph.perception.flow_range._jit import device, kernel, prange, serial

__all__ = [
    "MIN_TRANSLATION_M",
    "CameraVelocity",
    "PairMotion",
    "motion_field",
    "pair_motions",
    "stacked_flows",
    "translation_directions",
]

#: float64, or float32 for the images the estimator works on (image noise >> 1e-7)
FloatArray = NDArray[np.floating[Any]]

#: Translations below this (metres per pair) count as zero.
MIN_TRANSLATION_M = 1e-9


@dataclass(frozen=True)
class CameraVelocity:
    """Known camera motion per frame interval, in the camera's own frame (OpenCV axes).

    ``omega`` (3,) rad per frame, ``v`` (3,) metres per frame: the body twist,
    so that the camera pose advances as ``T_world_cam(t + 1) = T_world_cam(t) exp(hat(omega, v))``.
    """

    omega: FloatArray
    v: FloatArray

    @staticmethod
    def from_poses(T_world_a: ArrayLike, T_world_b: ArrayLike) -> CameraVelocity:
        """The constant body twist ``log(T_a_b)`` that moves camera pose a onto pose b in one unit of time."""
        Ta = as_transform(T_world_a, field="T_world_cam")
        Tb = as_transform(T_world_b, field="T_world_cam")
        xi = twist_from_transform(invert_transform(Ta) @ Tb)
        return CameraVelocity(xi[:3], xi[3:])


@device
def _general_flow_at(
    J: FloatArray, d: FloatArray, omega: FloatArray, v: FloatArray, i: int, j: int
) -> tuple[Any, Any, Any, Any]:
    """Rotational and unit-inverse-range translational flow (col, row) at pixel (i, j), general camera.

    ``J`` (2, 3, H, W) (component-major), ``d`` (3, H, W); evaluated in their dtype (omega and v alike).
    """
    d0, d1, d2 = d[0, i, j], d[1, i, j], d[2, i, j]
    w0 = -(omega[1] * d2 - omega[2] * d1)  # -omega x d
    w1 = -(omega[2] * d0 - omega[0] * d2)
    w2 = -(omega[0] * d1 - omega[1] * d0)
    r0 = J[0, 0, i, j] * w0 + J[0, 1, i, j] * w1 + J[0, 2, i, j] * w2
    r1 = J[1, 0, i, j] * w0 + J[1, 1, i, j] * w1 + J[1, 2, i, j] * w2
    t0 = -(J[0, 0, i, j] * v[0] + J[0, 1, i, j] * v[1] + J[0, 2, i, j] * v[2])
    t1 = -(J[1, 0, i, j] * v[0] + J[1, 1, i, j] * v[1] + J[1, 2, i, j] * v[2])
    return r0, r1, t0, t1


@kernel
def _general_flow_kernel(J: FloatArray, d: FloatArray, omega: FloatArray, v: FloatArray, planes: int) -> FloatArray:
    """(P, 4, H, W) rotational (col, row) and translational (col, row) flow of P motions, in the dtype of ``J``;
    with ``planes`` 2 only the translational flow, (P, 2, H, W).

    ``omega``, ``v`` (P, 3) in that dtype.
    """
    h, w = d.shape[1], d.shape[2]
    n = omega.shape[0]
    out = np.empty((n, planes, h, w), dtype=J.dtype)
    for i in prange(h):
        for j in range(w):
            for p in range(n):
                r0, r1, t0, t1 = _general_flow_at(J, d, omega[p], v[p], i, j)
                if planes == 4:
                    out[p, 0, i, j] = r0
                    out[p, 1, i, j] = r1
                out[p, planes - 2, i, j] = t0
                out[p, planes - 1, i, j] = t1
    return out


@kernel
def _pinhole_flow_kernel(fsf: FloatArray, xy: FloatArray, omega: FloatArray, v: FloatArray, planes: int) -> FloatArray:
    """Pinhole special case of the flow (Longuet-Higgins & Prazdny 1980), float32, from normalised coordinates.

    ``fsf`` (3,) float32 ``(fx, skew, fy)``; ``xy`` (2, H, W) float32 ``(xn, yn) = (x/z, y/z)``;
    ``omega``, ``v`` (P, 3) float32, one row per motion. Normalised flow: rotational
    ``(xn yn wx - (1 + xn^2) wy + yn wz, (1 + yn^2) wx - xn yn wy - xn wz)``, translational
    ``(-vx + xn vz, -vy + yn vz) / Z`` with ``1/Z = sqrt(1 + xn^2 + yn^2) / range``. Returns (P, 4, H, W)
    rotational (col, row) and translational (col, row) pixel flow; with ``planes`` 2 only the translational
    flow, (P, 2, H, W).
    """
    h, w = xy.shape[1], xy.shape[2]
    n = omega.shape[0]
    out = np.empty((n, planes, h, w), dtype=np.float32)
    one = np.float32(1.0)
    fx, sk, fy = fsf[0], fsf[1], fsf[2]
    for i in prange(h):
        for j in range(w):
            xn, yn = xy[0, i, j], xy[1, i, j]
            xyn = xn * yn
            scale = np.sqrt(one + xn * xn + yn * yn)
            for p in range(n):
                wx, wy, wz = omega[p, 0], omega[p, 1], omega[p, 2]
                vx, vy, vz = v[p, 0], v[p, 1], v[p, 2]
                if planes == 4:
                    r0 = xyn * wx - (one + xn * xn) * wy + yn * wz
                    r1 = (one + yn * yn) * wx - xyn * wy - xn * wz
                    out[p, 0, i, j] = fx * r0 + sk * r1
                    out[p, 1, i, j] = fy * r1
                t0 = (xn * vz - vx) * scale
                t1 = (yn * vz - vy) * scale
                out[p, planes - 2, i, j] = fx * t0 + sk * t1
                out[p, planes - 1, i, j] = fy * t1
    return out


def motion_field(
    camera: CameraModel, shape: tuple[int, int], velocity: CameraVelocity
) -> tuple[FloatArray, FloatArray]:
    """Rotational flow and translational flow per unit inverse range, both (H, W, 2) px per frame, float64.

    The image flow of a static point at range ``rho`` along pixel p's ray is
    ``u_rot[p] + u_trans_unit[p] / rho`` (``u_trans_unit`` in px m per frame).
    Columns first: ``[..., 0]`` is the column (x) flow, ``[..., 1]`` the row (y) flow.
    Evaluated through the camera's projection Jacobian ``d pi / dP`` for either model.
    """
    d = camera.rays(shape)
    J = camera.projection_jacobian(d)
    omega = np.asarray(velocity.omega, dtype=float).reshape(3)
    v = np.asarray(velocity.v, dtype=float).reshape(3)
    Jc = np.ascontiguousarray(np.moveaxis(J, (-2, -1), (0, 1)))
    out = _general_flow_kernel(Jc, np.ascontiguousarray(np.moveaxis(d, -1, 0)), omega[None], v[None], 4)[0]
    return np.stack([out[0], out[1]], axis=-1), np.stack([out[2], out[3]], axis=-1)


@dataclass(frozen=True)
class PairMotion:
    """The motion between the reference frame and frame ``k``, and its flow components.

    ``velocity``: the body twist of the pair; ``T_k_ref`` (4, 4) maps
    reference-camera points into camera k; ``flow`` (4, H, W) float32: the (col, row)
    rotational flow and the (col, row) translational flow per unit inverse range, px, or only
    the translational flow (2, H, W) when the closed form does not run (the warped steps need no
    more). The translational flow is always ``flow[-2:]``; the pairs' flows are the slices of
    one (P, 4 or 2, H, W) array, :func:`stacked_flows`.
    """

    k: int
    velocity: CameraVelocity
    T_k_ref: FloatArray  # maps reference-camera points into camera k
    flow: FloatArray  # (4, H, W): rotational (col, row), translational per unit inverse range (col, row)


def pair_motions(
    camera: CameraModel,
    dc: FloatArray,
    J: FloatArray,
    n_frames: int,
    ref: int,
    max_gap: int,
    T_world_cam: FloatArray | None,
    velocity: CameraVelocity | None,
    *,
    rotational: bool = True,
) -> list[PairMotion]:
    """The motion and flow components of every pair (ref, k), ``0 < |k - ref| <= max_gap``, that translates.

    Parameters
    ----------
    camera
        The camera model; a :class:`PinholeCamera` takes the normalised-coordinate fast path.
    dc, J
        (3, H, W) unit rays and the projection Jacobian (2, 3, H, W) (for a
        pinhole: the normalised coordinates (2, H, W)), float32, from :func:`_rays_and_jacobian`.
    n_frames, ref, max_gap
        Number of frames, reference frame, largest frame gap of a pair.
    T_world_cam, velocity
        Exactly one: (T, 4, 4) camera poses (pair motion ``log(T_r_k)``), or the
        constant per-frame twist (pair motion ``(k - r)`` times it).
    rotational
        False: the translational flow only (see :class:`PairMotion`).

    Raises
    ------
    DegenerateError
        No pair translates by more than :data:`MIN_TRANSLATION_M`.
    """
    Tw = T_world_cam
    n = n_frames
    partners = [k for k in range(max(0, ref - max_gap), min(n, ref + max_gap + 1)) if k != ref]
    moving: list[tuple[int, CameraVelocity, FloatArray]] = []
    for k in partners:
        if Tw is not None:
            T_ref_k = invert_transform(Tw[ref]) @ Tw[k]
            xi = twist_from_transform(T_ref_k)
            vel = CameraVelocity(xi[:3], xi[3:])
        else:
            assert velocity is not None
            xi = np.concatenate([np.asarray(velocity.omega, float), np.asarray(velocity.v, float)]) * (k - ref)
            vel = CameraVelocity(xi[:3], xi[3:])
            T_ref_k = transform_from_twist(xi)
        if np.linalg.norm(vel.v) > MIN_TRANSLATION_M:
            moving.append((k, vel, T_ref_k))
    pairs: list[PairMotion] = []
    if moving:
        omega32 = np.array([np.asarray(vel.omega) for _, vel, _ in moving], dtype=np.float32)
        v32 = np.array([np.asarray(vel.v) for _, vel, _ in moving], dtype=np.float32)
        if isinstance(camera, PinholeCamera):
            fsf = np.array([camera.K[0, 0], camera.K[0, 1], camera.K[1, 1]], dtype=np.float32)
            flows = _pinhole_flow_kernel(fsf, J, omega32, v32, 4 if rotational else 2)
        else:
            flows = _general_flow_kernel(J, dc, omega32, v32, 4 if rotational else 2)
        pairs = [PairMotion(k, vel, invert_transform(T), flows[p]) for p, (k, vel, T) in enumerate(moving)]
    if not pairs:
        raise DegenerateError(
            "range from image flow",
            f"the camera does not translate between frame {ref} and frames {partners} "
            "(rotational flow does not depend on range)",
        )
    return pairs


def stacked_flows(pairs: Sequence[PairMotion]) -> FloatArray:
    """The pairs' flows as one (P, 4 or 2, H, W) array (the array :func:`pair_motions` made, else a stacked copy)."""
    base = pairs[0].flow.base
    if (
        isinstance(base, np.ndarray)
        and base.shape == (len(pairs), *pairs[0].flow.shape)
        and all(p.flow.base is base and p.flow.ctypes.data == base[i].ctypes.data for i, p in enumerate(pairs))
    ):
        return base
    return np.stack([p.flow for p in pairs])


def translation_directions(pairs: Sequence[PairMotion]) -> FloatArray:
    """(P, 3) float64: the unit translation of every pair (its focus of expansion or contraction lies along it)."""
    return np.array([p.velocity.v / np.linalg.norm(p.velocity.v) for p in pairs], dtype=np.float64).reshape(-1, 3)


@serial
def _pinhole_rays_kernel(K: FloatArray, h: int, w: int) -> tuple[FloatArray, FloatArray]:
    dc = np.empty((3, h, w), dtype=np.float32)
    xy = np.empty((2, h, w), dtype=np.float32)
    one = np.float32(1.0)
    fx, sk, cx = np.float32(K[0, 0]), np.float32(K[0, 1]), np.float32(K[0, 2])
    for i in range(h):
        yn = np.float32((i - K[1, 2]) / K[1, 1])
        for j in range(w):
            xn = ((np.float32(j) - cx) - sk * yn) / fx
            iz = one / np.sqrt(xn * xn + yn * yn + one)
            dc[0, i, j] = xn * iz
            dc[1, i, j] = yn * iz
            dc[2, i, j] = iz
            xy[0, i, j] = xn
            xy[1, i, j] = yn
    return dc, xy


@functools.lru_cache(maxsize=8)
def _pinhole_rays(K_bytes: bytes, h: int, w: int) -> tuple[FloatArray, FloatArray]:
    """:func:`_pinhole_rays_kernel` for the float64 ``K`` given as bytes, kept for later calls.

    The arrays are shared by those calls: nothing may write into them. (They are not flagged read-only:
    numba compiles a kernel once more for read-only arguments.)
    """
    return _pinhole_rays_kernel(np.frombuffer(K_bytes, dtype=np.float64).reshape(3, 3).copy(), h, w)


def _rays_and_jacobian(camera: CameraModel, shape: tuple[int, int]) -> tuple[FloatArray, FloatArray]:
    """Unit rays (3, H, W) and either the projection Jacobian (2, 3, H, W) or, for a pinhole, (xn, yn) (2, H, W).

    float32 (image noise >> 1e-7).
    """
    h, w = shape
    if isinstance(camera, PinholeCamera):
        # Normalised coordinates (xn, yn) = (x/z, y/z) stand in for the Jacobian (see _pinhole_flow_kernel).
        return _pinhole_rays(np.asarray(camera.K, dtype=np.float64).tobytes(), h, w)
    d = camera.rays(shape)
    J = np.ascontiguousarray(np.moveaxis(camera.projection_jacobian(d), (-2, -1), (0, 1)), dtype=np.float32)
    return np.ascontiguousarray(np.moveaxis(d, -1, 0), dtype=np.float32), J


#: :func:`_project_at` model codes
PINHOLE, SPHERICAL = 0, 1


def _projection(camera: CameraModel, shape: tuple[int, int]) -> tuple[int, FloatArray]:
    """The model code and parameters of :func:`_project_at` (float64): pinhole ``(fx, s, cx, fy, cy)``,
    spherical ``(theta0, dtheta, phi0, dphi)`` per column and row.

    A spherical camera needs a regular grid (:meth:`SphericalCamera.project` raises :class:`InputError` otherwise).
    """
    if isinstance(camera, PinholeCamera):
        K = camera.K
        return PINHOLE, np.array([K[0, 0], K[0, 1], K[0, 2], K[1, 1], K[1, 2]], dtype=np.float64)
    camera.project(np.array([0.0, 0.0, 1.0]))  # its grid check (theta per column, phi per row, evenly spaced)
    h, w = shape
    t_axis, p_axis = camera.theta[0], camera.phi[:, 0]
    dt = (t_axis[-1] - t_axis[0]) / (w - 1)
    dp = (p_axis[-1] - p_axis[0]) / (h - 1)
    return SPHERICAL, np.array([t_axis[0], dt, p_axis[0], dp], dtype=np.float64)


@device
def _project_at(model: int, prm: FloatArray, x: float, y: float, z: float) -> tuple[float, float]:
    """Pixel (col, row) of the camera-frame point (x, y, z), float64; NaN behind a pinhole camera.

    The projections of :class:`PinholeCamera` and :class:`SphericalCamera` (regular grid), per point.
    """
    if model == 0:
        iz = 1.0 / z
        if not z > 1e-12:
            iz = np.nan
        xn, yn = x * iz, y * iz
        return prm[0] * xn + prm[1] * yn + prm[2], prm[3] * yn + prm[4]
    theta = np.arctan2(x, z)
    phi = np.arctan2(-y, np.sqrt(x * x + z * z))
    return (theta - prm[0]) / prm[1], (phi - prm[2]) / prm[3]
