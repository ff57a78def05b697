"""Exact image derivatives of a textured plane under known camera motion: the reference for the flow-range tests."""

from __future__ import annotations

import numpy as np

H, W = 90, 120


def _hat(w):
    return np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])


def _plane_image(rays_cam, t, omega, v, waves):
    """Intensity seen along camera rays (..., 3) at time t (complex-safe), and the true range at t = 0.

    The camera starts at the world origin and moves to first order in t
    (R = I + t hat(omega), c = t v): the same derivative at t = 0 as the
    exponential motion. The scene is the plane n . X = 3 with a sum-of-
    sinusoids texture on the world point.
    """
    n = np.array([0.1, -0.3, 1.0]) / np.linalg.norm([0.1, -0.3, 1.0])
    R = np.eye(3) + t * _hat(omega)
    c = t * v
    dw = rays_cam @ R.T
    lam = (3.0 - n @ c) / (dw @ n)
    X = c + lam[..., None] * dw
    intensity = sum(A * np.sin(X @ k + ph) for k, ph, A in waves)
    return intensity, (lam * np.sqrt(np.sum(rays_cam * rays_cam, axis=-1))).real


def _exact_derivatives(rays_fn, omega, v, seed=0):
    """Ix, Iy, It by complex-step differentiation (exact to rounding) and the true range."""
    rng = np.random.default_rng(seed)
    waves = [(rng.normal(size=3) * 4.0, rng.uniform(0, 6), rng.uniform(0.5, 1.0)) for _ in range(4)]
    cols, rows = np.meshgrid(np.arange(W, dtype=float), np.arange(H, dtype=float))
    h = 1e-30

    def img(dc=0.0, dr=0.0, dt=0.0):
        return _plane_image(rays_fn(cols + dc, rows + dr), dt, omega, v, waves)

    Ix = img(dc=1j * h)[0].imag / h
    Iy = img(dr=1j * h)[0].imag / h
    It = img(dt=1j * h)[0].imag / h
    return Ix, Iy, It, img()[1]


OMEGA = np.array([0.01, -0.02, 0.005])
V = np.array([0.05, 0.02, 0.03])
