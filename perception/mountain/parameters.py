"""The parameter rule: kernel rates ``alpha``, ``beta`` and stop ratio ``delta`` from the data's scale."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from calgraph.estimation.errors import DegenerateError
from calgraph.perception.mountain.checks import _as_points, _check_norm, _kernel_exponent, _positive

__all__ = ["ScaleParameters", "suggest_parameters"]

# ----------------------------------------------------------------------------- parameter rule


@dataclass(frozen=True)
class ScaleParameters:
    """alpha, beta, delta from the data's scale (see :func:`suggest_parameters`)."""

    alpha: float
    beta: float
    delta: float
    radius: float
    background: float


def _kernel_integral(alpha: float, s: int, p: int, q: int) -> float:
    """``int_{R^s} exp(-alpha ||x||_p^q) dx`` in closed form."""
    if p == 2:
        surface = 2.0 * math.pi ** (s / 2) / math.gamma(s / 2)  # area of the unit (s-1)-sphere
        # int_0^inf exp(-alpha r^q) r^(s-1) dr = Gamma(s/q) / (q alpha^(s/q))
        return surface * math.gamma(s / q) / (q * alpha ** (s / q))
    # p = 1: the cross-polytope ||x||_1 <= r has volume (2r)^s / s!
    return (2.0**s / math.gamma(s)) * math.gamma(s / q) / (q * alpha ** (s / q))


def suggest_parameters(
    points: ArrayLike,
    *,
    bandwidth_factor: float = 1.0,
    p: int = 2,
    kernel: str = "distance",
    squash: float | None = None,
    background_factor: float = 2.0,
) -> ScaleParameters:
    """A documented rule for alpha, beta, delta from the data's scale.

    - bandwidth: Scott's rule ``h = bandwidth_factor * mean_j(std_j) * n^(-1/(s+4))``;
    - ``alpha``: the kernel ``exp(-alpha d^q)``, seen as a density, gets the per-axis standard
      deviation h: ``alpha = sqrt(s+1)/h`` (p=2, paper's kernel ``exp(-alpha d)``, whose per-axis
      variance is ``(s+1)/alpha^2``), ``sqrt(2)/h`` (p=1: a Laplace density per axis),
      ``1/(2 h^2)`` (squared kernel: a Gaussian of std h; used for p=1 too, as an approximation);
      ``radius = 1 / alpha^(1/q)`` is where a point's kernel falls to 1/e;
    - ``beta = alpha / squash^q``: the destruction reaches ``squash`` times farther, so the
      next centre is not on the shoulder of the last one. Default ``squash``: 1.5 for the
      squared kernel (Chiu's ``rb = 1.5 ra``); 3 for the paper's kernel, whose cusp at d = 0
      removes too little of a blob's (rounded) mountain at 1.5 (measured on seeded blobs:
      split blobs at 1.5, none at 3);
    - ``delta``: a peak must stand ``background_factor`` times above the mountain that the
      same n points would raise if spread uniformly over the bounding box,
      ``M_bg = n * int K / vol(box)`` (closed-form kernel integral); so
      ``delta = M*_1 / (background_factor * M_bg)``. That needs M*_1, so
      :meth:`MountainClustering.fit` resolves it (``delta="auto"``); here ``background`` is
      ``M_bg`` and ``delta`` the value for the largest possible ``M*_1 = n``.
    """
    P = _as_points(points)
    _check_norm(p, kernel)
    q = _kernel_exponent(kernel)
    n, s = P.shape
    std = P.std(axis=0)
    if not (std > 0).any():
        raise DegenerateError("cluster scale", "all points coincide")
    h = _positive(bandwidth_factor, "bandwidth_factor") * float(std[std > 0].mean()) * n ** (-1.0 / (s + 4))
    if q == 2:
        alpha = 1.0 / (2.0 * h * h)
    else:
        alpha = (math.sqrt(s + 1.0) if p == 2 else math.sqrt(2.0)) / h
    squash = (1.5 if q == 2 else 3.0) if squash is None else _positive(squash, "squash")
    beta = alpha / squash**q
    radius = alpha ** (-1.0 / q)
    span = P.max(axis=0) - P.min(axis=0)
    volume = float(np.prod(np.where(span > 0, span, radius)))
    background = n * _kernel_integral(alpha, s, p, q) / volume
    delta = n / (_positive(background_factor, "background_factor") * background)
    return ScaleParameters(alpha, beta, max(delta, 1.0), radius, background)
