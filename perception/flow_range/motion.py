"""Camera motion and the motion field: per-frame twists, rotational and translational image flow.

A static point seen along the unit ray ``d`` at range ``rho`` moves in the image by
``u = J (-omega x d) + (1/rho) J (-v) = u_rot + u_trans_unit / rho`` (see
:mod:`calgraph.perception.flow_range.estimate`), ``J = d pi / dP`` the projection Jacobian of the
camera model (:mod:`calgraph.estimation.geometry.camera`). This module holds the motion
between frame pairs, the two flow components, and the projection helpers the warped
refinement needs. Everything is a pure function of arrays.
"""

from __future__ import annotations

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

__all__ = ["MIN_TRANSLATION_M", "CameraVelocity", "PairMotion", "motion_field", "pair_motions", "foe_sine"]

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


def _flow_components(
    J: FloatArray, d: FloatArray, omega: FloatArray, v: FloatArray
) -> tuple[tuple[FloatArray, FloatArray], tuple[FloatArray, FloatArray]]:
    """Rotational and unit-inverse-range translational flow as contiguous (col, row) component images.

    ``J`` is (2, 3, H, W) (component-major), ``d`` (3, H, W).
    """
    w0 = -(omega[1] * d[2] - omega[2] * d[1])  # -omega x d
    w1 = -(omega[2] * d[0] - omega[0] * d[2])
    w2 = -(omega[0] * d[1] - omega[1] * d[0])
    rot = (J[0, 0] * w0 + J[0, 1] * w1 + J[0, 2] * w2, J[1, 0] * w0 + J[1, 1] * w1 + J[1, 2] * w2)
    trans = (-(J[0, 0] * v[0] + J[0, 1] * v[1] + J[0, 2] * v[2]), -(J[1, 0] * v[0] + J[1, 1] * v[1] + J[1, 2] * v[2]))
    return rot, trans


def _pinhole_flow_components(
    K: FloatArray, xn: FloatArray, yn: FloatArray, omega: FloatArray, v: FloatArray
) -> tuple[tuple[FloatArray, FloatArray], tuple[FloatArray, FloatArray]]:
    """Pinhole special case of :func:`_flow_components` in normalised coordinates (Longuet-Higgins & Prazdny 1980).

    Normalised flow: rotational ``(xn yn wx - (1 + xn^2) wy + yn wz, (1 + yn^2) wx - xn yn wy - xn wz)``,
    translational ``(-vx + xn vz, -vy + yn vz) / Z`` with ``1/Z = sqrt(1 + xn^2 + yn^2) / range``.
    """
    wx, wy, wz = (np.float32(c) for c in omega)
    vx, vy, vz = (np.float32(c) for c in v)
    xy = xn * yn
    r0 = xy * wx - (1.0 + xn * xn) * wy + yn * wz
    r1 = (1.0 + yn * yn) * wx - xy * wy - xn * wz
    scale = np.sqrt(1.0 + xn * xn + yn * yn)
    t0 = (xn * vz - vx) * scale
    t1 = (yn * vz - vy) * scale
    fx, sk, fy = np.float32(K[0, 0]), np.float32(K[0, 1]), np.float32(K[1, 1])
    return (fx * r0 + sk * r1, fy * r1), (fx * t0 + sk * t1, fy * t1)


def motion_field(
    camera: CameraModel, shape: tuple[int, int], velocity: CameraVelocity
) -> tuple[FloatArray, FloatArray]:
    """Rotational flow and translational flow per unit inverse range, both (H, W, 2) px per frame.

    The image flow of a static point at range ``rho`` along pixel p's ray is
    ``u_rot[p] + u_trans_unit[p] / rho`` (``u_trans_unit`` in px m per frame).
    Columns first: ``[..., 0]`` is the column (x) flow, ``[..., 1]`` the row (y) flow.
    """
    d = camera.rays(shape)
    J = camera.projection_jacobian(d)
    omega = np.asarray(velocity.omega, dtype=float).reshape(3)
    v = np.asarray(velocity.v, dtype=float).reshape(3)
    Jc = np.ascontiguousarray(np.moveaxis(J, (-2, -1), (0, 1)))
    rot, trans = _flow_components(Jc, np.ascontiguousarray(np.moveaxis(d, -1, 0)), omega, v)
    return np.stack(rot, axis=-1), np.stack(trans, axis=-1)


@dataclass(frozen=True)
class PairMotion:
    """The motion between the reference frame and frame ``k``, and its flow components.

    ``velocity``: the body twist of the pair; ``T_k_ref`` (4, 4) maps
    reference-camera points into camera k; ``rot`` and ``trans``: the (col, row)
    rotational flow and translational flow per unit inverse range, each (H, W) px.
    """

    k: int
    velocity: CameraVelocity
    T_k_ref: FloatArray  # maps reference-camera points into camera k
    rot: tuple[FloatArray, FloatArray]  # (col, row) rotational flow, each (H, W)
    trans: tuple[FloatArray, FloatArray]  # (col, row) translational flow per unit inverse range


def pair_motions(
    camera: CameraModel,
    dc: FloatArray,
    J: FloatArray,
    n_frames: int,
    ref: int,
    max_gap: int,
    T_world_cam: FloatArray | None,
    velocity: CameraVelocity | None,
) -> list[PairMotion]:
    """The motion and flow components of every pair (ref, k), ``0 < |k - ref| <= max_gap``, that translates.

    Parameters
    ----------
    camera
        The camera model; a :class:`PinholeCamera` takes the normalised-coordinate fast path.
    dc, J
        (3, H, W) unit rays and the projection Jacobian (2, 3, H, W) (for a
        pinhole: the normalised coordinates (2, H, W)), from :func:`rays_and_jacobian`.
    n_frames, ref, max_gap
        Number of frames, reference frame, largest frame gap of a pair.
    T_world_cam, velocity
        Exactly one: (T, 4, 4) camera poses (pair motion ``log(T_r_k)``), or the
        constant per-frame twist (pair motion ``(k - r)`` times it).

    Raises
    ------
    DegenerateError
        No pair translates by more than :data:`MIN_TRANSLATION_M`.
    """
    Tw = T_world_cam
    n = n_frames
    partners = [k for k in range(max(0, ref - max_gap), min(n, ref + max_gap + 1)) if k != ref]
    pairs: list[PairMotion] = []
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
        if np.linalg.norm(vel.v) <= MIN_TRANSLATION_M:
            continue
        if isinstance(camera, PinholeCamera):
            rot, trans = _pinhole_flow_components(camera.K, J[0], J[1], np.asarray(vel.omega), np.asarray(vel.v))
        else:
            rot, trans = _flow_components(J, dc, np.asarray(vel.omega, np.float32), np.asarray(vel.v, np.float32))
        pairs.append(PairMotion(k, vel, invert_transform(T_ref_k), rot, trans))
    if not pairs:
        raise DegenerateError(
            "range from image flow",
            f"the camera does not translate between frame {ref} and frames {partners} "
            "(rotational flow does not depend on range)",
        )
    return pairs


def foe_sine(dc: FloatArray, pairs: Sequence[PairMotion]) -> FloatArray:
    """(H, W) the largest, over the pairs, sine of the angle between each ray and the pair's translation.

    ``dc`` (3, H, W) unit rays. Near 0: the ray points at the focus of expansion (or contraction) of every pair.
    """
    h, w = dc.shape[1:]
    sin_foe_best = np.zeros((h, w), dtype=np.float32)
    for pair in pairs:
        vhat = pair.velocity.v / np.linalg.norm(pair.velocity.v)
        cos_foe = np.abs(dc[0] * vhat[0] + dc[1] * vhat[1] + dc[2] * vhat[2])
        sin_foe_best = np.fmax(sin_foe_best, np.sqrt(np.clip(1.0 - cos_foe * cos_foe, 0.0, None)))
    return sin_foe_best


def _rays_and_jacobian(camera: CameraModel, shape: tuple[int, int]) -> tuple[FloatArray, FloatArray]:
    """Unit rays (3, H, W) and either the projection Jacobian (2, 3, H, W) or, for a pinhole, (xn, yn) (2, H, W)."""
    h, w = shape
    if isinstance(camera, PinholeCamera):
        # Normalised coordinates (xn, yn) = (x/z, y/z) stand in for the rays; J is not needed (see _Flows).
        K = camera.K
        yn = np.repeat(((np.arange(h) - K[1, 2]) / K[1, 1]).astype(np.float32)[:, None], w, axis=1)
        xn = ((np.arange(w, dtype=np.float32) - np.float32(K[0, 2]))[None, :] - np.float32(K[0, 1]) * yn) / np.float32(
            K[0, 0]
        )
        iz = 1.0 / np.sqrt(xn * xn + yn * yn + 1.0)
        return np.stack([xn * iz, yn * iz, iz]), np.stack([xn, yn])
    d = camera.rays(shape)
    J = np.ascontiguousarray(np.moveaxis(camera.projection_jacobian(d), (-2, -1), (0, 1)))
    return np.ascontiguousarray(np.moveaxis(d, -1, 0)), J


def _project_components(
    camera: CameraModel, x: FloatArray, y: FloatArray, z: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Pixel (col, row) of camera-frame points given as component images; NaN behind a pinhole camera."""
    if isinstance(camera, PinholeCamera):
        K = camera.K
        with np.errstate(divide="ignore", invalid="ignore"):
            iz = np.where(z > 1e-12, 1.0 / z, np.nan)
        xn, yn = x * iz, y * iz
        return K[0, 0] * xn + K[0, 1] * yn + K[0, 2], K[1, 1] * yn + K[1, 2]
    pix = camera.project(np.stack([x, y, z], axis=-1))
    return pix[..., 0], pix[..., 1]
