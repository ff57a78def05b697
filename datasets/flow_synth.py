"""Seeded synthetic image sequences with exact range: textured planes and spheres seen by a moving camera.

Rendering is analytic ray casting: every pixel is supersampled on an
``s x s`` sub-pixel grid (box filter, anti-aliased), each sample ray is
intersected in closed form with the scene's planes and spheres, and the
nearest hit is shaded with a smooth band-limited solid texture (a sum of
sinusoids of the world point, one wave set per object, so it moves with the
surface). Ground-truth range is the exact distance from the camera centre
along each pixel-centre ray. Noise is additive white Gaussian, seeded.

Frames: world = camera 0 of the sequence (or placed by ``T_world_scene``), OpenCV axes (x right, y down, z
forward), metres; the camera moves with a constant body twist per frame
(``T_world_cam[k] = exp(k hat(xi))``) scaled so that the median
translational image motion is ``pixel_motion`` pixels per frame.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from functools import lru_cache, partial

import numpy as np
from numpy.typing import ArrayLike, NDArray

from calgraph.datasets.registry import DatasetInfo, register
from calgraph.estimation.errors import InputError
from calgraph.estimation.geometry import as_transform, transform_from_twist

__all__ = [
    "Plane",
    "Sphere",
    "FlowScene",
    "FlowSequence",
    "scene",
    "textured_scene",
    "render",
    "make_sequence",
    "SCENES",
]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class Plane:
    """The plane ``normal . X = normal . point`` (world frame, metres)."""

    point: tuple[float, float, float]
    normal: tuple[float, float, float]


@dataclass(frozen=True)
class Sphere:
    """A sphere (world frame, metres)."""

    center: tuple[float, float, float]
    radius: float


@dataclass(frozen=True)
class FlowScene:
    """Objects and their textures: ``wave_k[i]`` (M, 3) rad/m, ``wave_phase[i]`` (M,), ``wave_amp[i]`` (M,)."""

    objects: tuple[Plane | Sphere, ...]
    wave_k: tuple[FloatArray, ...]
    wave_phase: tuple[FloatArray, ...]
    wave_amp: tuple[FloatArray, ...]


@dataclass(frozen=True)
class FlowSequence:
    """A rendered sequence with exact ground truth.

    ``frames`` (T, H, W) intensity (about 0..1), ``T_world_cam`` (T, 4, 4),
    ``range_m`` (T, H, W) true range along each pixel-centre ray (metres).
    Pinhole: ``K`` (3, 3), ``theta = phi = None``; spherical: ``K = None``,
    ``theta``, ``phi`` (H, W) radians (see :class:`calgraph.estimation.geometry.SphericalCamera`).
    ``omega``, ``v``: the per-frame body twist (rad, m).
    """

    frames: FloatArray
    T_world_cam: FloatArray
    range_m: FloatArray
    K: FloatArray | None
    theta: FloatArray | None
    phi: FloatArray | None
    noise_sigma: float
    omega: FloatArray
    v: FloatArray
    name: str

    def arrays(self) -> dict[str, FloatArray]:
        """The arrays of the ``calgraph range --input`` npz format (plus ``range_m`` as truth)."""
        out = {"frames": self.frames, "T_world_cam": self.T_world_cam, "range_m": self.range_m}
        if self.K is not None:
            out["K"] = self.K
        else:
            assert self.theta is not None and self.phi is not None
            out["theta"] = self.theta
            out["phi"] = self.phi
        return out


def _waves(rng: np.random.Generator, n: int = 6) -> tuple[FloatArray, FloatArray, FloatArray]:
    # Wavelengths 0.15..0.6 m: at 1.5 m and f = 150 px the shortest is ~15 px per period (band-limited).
    direction = rng.normal(size=(n, 3))
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    wavelength = rng.uniform(0.15, 0.6, size=n)
    k = direction * (2.0 * np.pi / wavelength)[:, None]
    amp = rng.uniform(0.5, 1.0, size=n)
    amp *= 0.4 / amp.sum()
    return k, rng.uniform(0.0, 2.0 * np.pi, size=n), amp


def scene(name: str, seed: int = 0) -> FlowScene:
    """The named scene ("planes" or "spheres"); ``seed`` draws the textures."""
    rng = np.random.default_rng([seed, 5100])
    if name == "planes":
        objects: tuple[Plane | Sphere, ...] = (
            Plane((0.0, 1.0, 0.0), (0.0, -1.0, 0.0)),  # ground, 1 m below the first camera
            Plane((0.0, 0.0, 6.0), (0.0, 0.0, -1.0)),  # back wall
            Plane((-1.2, 0.0, 2.5), (0.95, 0.0, -0.31)),  # slanted wall on the left
        )
    elif name == "spheres":
        objects = (
            Plane((0.0, 1.0, 0.0), (0.0, -1.0, 0.0)),
            Plane((0.0, 0.0, 5.0), (0.0, 0.0, -1.0)),
            Sphere((-0.55, 0.1, 2.6), 0.6),
            Sphere((0.75, -0.2, 3.3), 0.55),
            Sphere((0.15, 0.55, 1.9), 0.3),
        )
    else:
        raise InputError(f"unknown scene {name!r}; known: {', '.join(SCENES)}", field="scene")
    ks, phases, amps = zip(*(_waves(rng) for _ in objects), strict=True)
    return FlowScene(objects, tuple(ks), tuple(phases), tuple(amps))


SCENES = ("planes", "spheres")


def _cast(sc: FlowScene, origin: FloatArray, dirs: FloatArray, *, shade: bool = True) -> tuple[FloatArray, FloatArray]:
    """Nearest hit of unit rays ``dirs`` (N, 3) from ``origin`` (3,): (intensity (N,), range (N,), inf on a miss).

    ``shade=False`` skips the texture (the intensity is 0.5 everywhere).
    """
    best_t = np.full(len(dirs), np.inf)
    best_i = np.full(len(dirs), -1)
    with np.errstate(divide="ignore", invalid="ignore"):
        for i, obj in enumerate(sc.objects):
            if isinstance(obj, Plane):
                n = np.asarray(obj.normal, dtype=float)
                n = n / np.linalg.norm(n)
                t = (n @ np.asarray(obj.point, dtype=float) - n @ origin) / (dirs @ n)
                t = np.where(np.isfinite(t) & (t > 1e-9), t, np.inf)
                closer = t < best_t
                best_t[closer] = t[closer]
                best_i[closer] = i
                continue
            # a sphere: only the rays whose line meets it (discriminant >= 0) can hit it
            oc = origin - np.asarray(obj.center, dtype=float)
            b = dirs @ oc
            disc = b**2 - (oc @ oc - obj.radius**2)
            idx = np.flatnonzero(disc >= 0)
            if len(idx) == 0:
                continue
            sq = np.sqrt(disc[idx])
            t_near, t_far = -b[idx] - sq, -b[idx] + sq
            t = np.where(t_near > 1e-9, t_near, t_far)
            t = np.where(np.isfinite(t) & (t > 1e-9), t, np.inf)
            closer = t < best_t[idx]
            best_t[idx[closer]] = t[closer]
            best_i[idx[closer]] = i
    intensity = np.full(len(dirs), 0.5)
    if not shade:
        return intensity, best_t
    X = origin + dirs * np.where(np.isfinite(best_t), best_t, 0.0)[:, None]
    for i in range(len(sc.objects)):
        m = best_i == i
        if m.any():
            phase = X[m] @ sc.wave_k[i].T + sc.wave_phase[i]
            intensity[m] = 0.5 + np.sin(phase) @ sc.wave_amp[i]
    return intensity, best_t


def _pinhole_rays(K: FloatArray, cols: FloatArray, rows: FloatArray) -> FloatArray:
    pix = np.stack([cols, rows, np.ones_like(cols)], axis=-1)
    d = pix @ np.linalg.inv(K).T
    return d / np.linalg.norm(d, axis=-1, keepdims=True)


@lru_cache(maxsize=16)
def _pinhole_grid_rays(K_bytes: bytes, h: int, w: int, dc: float, dr: float) -> FloatArray:
    """Unit rays (H, W, 3), camera frame, through every pixel offset by ``(dc, dr)``; cached (read-only).

    A sequence renders the same sub-pixel rays for every frame; only the camera pose changes.
    """
    K = np.frombuffer(K_bytes, dtype=float).reshape(3, 3)
    cols, rows = np.meshgrid(np.arange(w, dtype=float), np.arange(h, dtype=float))
    d = _pinhole_rays(K, cols + dc, rows + dr)
    d.flags.writeable = False
    return d


def _sphere_rays(theta: FloatArray, phi: FloatArray) -> FloatArray:
    return np.stack([np.cos(phi) * np.sin(theta), -np.sin(phi), np.cos(phi) * np.cos(theta)], axis=-1)


def render(
    sc: FlowScene,
    T_world_cam: FloatArray,
    shape: tuple[int, int],
    *,
    K: FloatArray | None = None,
    theta_axis: FloatArray | None = None,
    phi_axis: FloatArray | None = None,
    supersample: int = 3,
) -> tuple[FloatArray, FloatArray]:
    """One noise-free image (H, W) and its exact range (H, W) from camera pose ``T_world_cam`` (4, 4).

    Pinhole with ``K``, or spherical on the regular grid ``theta_axis`` (W,) x
    ``phi_axis`` (H,). Each pixel averages ``supersample**2`` sub-pixel rays.
    """
    h, w = shape
    R, c = T_world_cam[:3, :3], T_world_cam[:3, 3]
    offsets = (np.arange(supersample) + 0.5) / supersample - 0.5

    def rays(dc: float, dr: float) -> FloatArray:
        if K is not None:
            return _pinhole_grid_rays(np.asarray(K, dtype=float).tobytes(), h, w, dc, dr)
        assert theta_axis is not None and phi_axis is not None
        dth = (theta_axis[-1] - theta_axis[0]) / (w - 1)
        dph = (phi_axis[-1] - phi_axis[0]) / (h - 1)
        th, ph = np.meshgrid(theta_axis + dc * dth, phi_axis + dr * dph)
        return _sphere_rays(th, ph)

    acc = np.zeros(h * w)
    for dr in offsets:
        for dc in offsets:
            dirs = rays(float(dc), float(dr)).reshape(-1, 3) @ R.T
            acc += _cast(sc, c, dirs)[0]
    image = (acc / supersample**2).reshape(h, w)
    # the range along the pixel-centre rays needs no texture
    _, rng_c = _cast(sc, c, rays(0.0, 0.0).reshape(-1, 3) @ R.T, shade=False)
    return image, rng_c.reshape(h, w)


def make_sequence(
    scene_name: str = "planes",
    *,
    model: str = "pinhole",
    width: int = 160,
    height: int = 120,
    frames: int = 5,
    noise_sigma: float = 0.005,
    pixel_motion: float = 1.0,
    supersample: int = 3,
    focal_px: float | None = None,
    T_world_scene: ArrayLike | None = None,
    seed: int = 0,
    progress: Callable[[Iterable[int]], Iterable[int]] | None = None,
) -> FlowSequence:
    """Render a seeded sequence of ``frames`` images of a named scene with exact range.

    Parameters
    ----------
    scene_name
        "planes" (ground, back wall, slanted wall) or "spheres" (three spheres before a wall).
    model
        "pinhole" (``K`` with ``fx = fy = focal_px``, principal point at the
        centre) or "spherical" (regular theta/phi grid with the same field of view).
    width, height
        Image size in pixels.
    frames
        Number of frames (>= 2).
    noise_sigma
        Std of additive white Gaussian noise (intensity about 0..1).
    pixel_motion
        Median translational image motion between consecutive frames, pixels.
    supersample
        Sub-pixel rays per axis (anti-aliasing).
    focal_px
        Focal length; default ``0.95 * width`` (about a 55 degree horizontal field of view).
    T_world_scene
        (4, 4) where the scene (whose frame is the first camera's) sits in the
        caller's world; the returned ``T_world_cam`` are ``T_world_scene @ T_scene_cam``.
        The images do not change. Default identity.
    seed
        Texture and noise seed.
    progress
        Wraps the loop over the frames being rendered (e.g. in a progress bar); None: no wrapping.
    """
    if frames < 2:
        raise InputError(f"need at least 2 frames, got {frames}", field="frames")
    if width < 16 or height < 16:
        raise InputError(f"image must be at least 16x16, got {width}x{height}", field="width")
    if not (noise_sigma >= 0 and pixel_motion > 0 and supersample >= 1):
        raise InputError("need noise_sigma >= 0, pixel_motion > 0, supersample >= 1", field="noise_sigma")
    if model not in ("pinhole", "spherical"):
        raise InputError(f"model must be 'pinhole' or 'spherical', got {model!r}", field="model")
    sc = scene(scene_name, seed)
    f = float(focal_px) if focal_px is not None else 0.95 * width
    K = np.array([[f, 0.0, (width - 1) / 2.0], [0.0, f, (height - 1) / 2.0], [0.0, 0.0, 1.0]])
    theta_axis = phi_axis = None
    if model == "spherical":
        half_w = math.atan((width - 1) / 2.0 / f)
        half_h = math.atan((height - 1) / 2.0 / f)
        theta_axis = np.linspace(-half_w, half_w, width)
        phi_axis = np.linspace(half_h, -half_h, height)  # row 0 looks up
    # Motion direction: mostly forward with some sideways and downward drift (focus of expansion in the
    # image), plus a small rotation; scaled to ``pixel_motion`` from the exact first-frame range.
    v_dir = np.array([0.3, 0.1, 1.0]) / np.linalg.norm([0.3, 0.1, 1.0])
    omega = np.array([0.0015, -0.002, 0.001]) * pixel_motion
    _, rng0 = render(
        sc,
        np.eye(4),
        (height, width),
        K=K if model == "pinhole" else None,
        theta_axis=theta_axis,
        phi_axis=phi_axis,
        supersample=1,
    )
    if model == "pinhole":
        d = _pinhole_rays(K, *np.meshgrid(np.arange(width, dtype=float), np.arange(height, dtype=float)))
        speed_px = np.linalg.norm(_pinhole_trans_flow(K, d, v_dir), axis=-1)
    else:
        assert theta_axis is not None and phi_axis is not None
        th, ph = np.meshgrid(theta_axis, phi_axis)
        d = _sphere_rays(th, ph)
        step = abs(theta_axis[1] - theta_axis[0])
        speed_px = np.linalg.norm(v_dir - d * (d @ v_dir)[..., None], axis=-1) / step
    median_flow_per_m = float(np.median(speed_px / rng0))
    v = v_dir * (pixel_motion / median_flow_per_m)
    xi = np.concatenate([omega, v])
    Ts = np.stack([transform_from_twist(k * xi) for k in range(frames)])
    rng = np.random.default_rng([seed, 5101])
    images = np.empty((frames, height, width))
    ranges = np.empty((frames, height, width))
    for k in progress(range(frames)) if progress is not None else range(frames):
        img, rk = render(
            sc,
            Ts[k],
            (height, width),
            K=K if model == "pinhole" else None,
            theta_axis=theta_axis,
            phi_axis=phi_axis,
            supersample=supersample,
        )
        images[k] = img + (rng.normal(0.0, noise_sigma, img.shape) if noise_sigma > 0 else 0.0)
        ranges[k] = rk
    theta = phi = None
    if model == "spherical":
        assert theta_axis is not None and phi_axis is not None
        theta, phi = np.meshgrid(theta_axis, phi_axis)
    if T_world_scene is not None:
        Ts = np.einsum("ij,kjl->kil", as_transform(T_world_scene, field="T_world_scene"), Ts)
    return FlowSequence(
        frames=images,
        T_world_cam=Ts,
        range_m=ranges,
        K=K if model == "pinhole" else None,
        theta=theta,
        phi=phi,
        noise_sigma=float(noise_sigma),
        omega=omega,
        v=v,
        name=f"flow_{scene_name}",
    )


def _pinhole_trans_flow(K: FloatArray, d: FloatArray, v_dir: FloatArray) -> FloatArray:
    """Translational pixel flow per unit inverse range for unit velocity ``v_dir`` (H, W, 2)."""
    x, y, z = d[..., 0], d[..., 1], d[..., 2]
    u = (-v_dir[0] + x / z * v_dir[2]) / z
    w = (-v_dir[1] + y / z * v_dir[2]) / z
    return np.stack([K[0, 0] * u + K[0, 1] * w, K[1, 1] * w], axis=-1)


def _register() -> None:
    for name, what in (
        ("planes", "ground, back wall and a slanted wall"),
        ("spheres", "three spheres before a wall, on a ground plane"),
    ):
        register(
            DatasetInfo(
                name=f"flow_{name}",
                kind="range",
                description=f"Rendered image sequence of {what}, known camera motion, exact range "
                "(params: model=pinhole|spherical, width, height, frames, noise_sigma, pixel_motion, seed)",
                units_frames="intensity about 0..1; metres; T_world_cam (OpenCV camera axes), world = first camera",
                source="synthetic, seeded (datasets/flow_synth.py)",
                loader=partial(make_sequence, name),
                size_fn=lambda: "5 frames, 160x120 px (default)",
            )
        )


_register()


def textured_scene(objects: tuple[Plane | Sphere, ...], seed: int = 0) -> FlowScene:
    """A :class:`FlowScene` of the given objects with seeded band-limited textures (one wave set each)."""
    rng = np.random.default_rng([seed, 5102])
    ks, phases, amps = zip(*(_waves(rng) for _ in objects), strict=True)
    return FlowScene(tuple(objects), tuple(ks), tuple(phases), tuple(amps))
