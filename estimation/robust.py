"""Robust kernels (m-estimators): one vocabulary for every estimator and its CasADi cross-check.

A kernel is named by a string from :data:`KERNELS` with a width ``k`` in whitened units (the
residual divided by its sigma); ``None`` (or ``"none"`` at the command line) is plain least
squares. The costs are gtsam's ``noiseModel.mEstimator`` losses of the whitened residual norm
``e``: Huber ``e^2/2`` for ``e <= k`` else ``k e - k^2/2``; Cauchy ``k^2/2 log(1 + e^2/k^2)``;
Geman-McClure ``k^2 e^2 / (2 (k^2 + e^2))``; Tukey ``k^2/6 (1 - (1 - e^2/k^2)^3)`` for ``e <= k``
else ``k^2/6``. Each estimator accepts the subset of kernels it supports.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from calgraph.estimation.errors import InputError

__all__ = ["DEFAULT_WIDTH", "KERNELS", "casadi_cost", "check_kernel", "check_width", "m_estimator", "robust_noise"]

KERNELS = ("huber", "cauchy", "gemanmcclure", "tukey")

#: default widths (whitened units): Huber and Cauchy at 95 % efficiency under Gaussian noise,
#: Geman-McClure c = 1, Tukey at 95 % efficiency
DEFAULT_WIDTH = {"huber": 1.345, "cauchy": 2.3849, "gemanmcclure": 1.0, "tukey": 4.6851}


def check_kernel(name: str | None, allowed: Sequence[str] = KERNELS, *, field: str = "--robust") -> str | None:
    """The kernel name, or None for none (``None`` or ``"none"``); :class:`InputError` naming ``field`` otherwise."""
    if name is None or name == "none":
        return None
    if name not in allowed:
        raise InputError(f"unknown robust kernel {name!r}; expected one of {tuple(allowed)} or none", field=field)
    return name


def check_width(k: float | None, *, field: str = "--robust-k") -> float | None:
    """A kernel width: None (the default) or a finite number > 0; :class:`InputError` naming ``field`` otherwise."""
    if k is None:
        return None
    kf = float(k)
    if not (kf > 0 and kf < float("inf")):
        raise InputError(f"a robust kernel width must be a finite number > 0, got {k!r}", field=field)
    return kf


def _width(kernel: str, k: float | None) -> float:
    """The width to use: ``k`` checked, or the kernel's default when None."""
    width = check_width(k, field="robust width")
    return DEFAULT_WIDTH[kernel] if width is None else width


def m_estimator(name: str, k: float | None = None) -> Any:
    """The gtsam ``noiseModel.mEstimator`` of kernel ``name`` with width ``k`` (its default when None)."""
    import gtsam

    width = _width(check_kernel(name) or "", k)
    me = gtsam.noiseModel.mEstimator
    return {"huber": me.Huber, "cauchy": me.Cauchy, "gemanmcclure": me.GemanMcClure, "tukey": me.Tukey}[name].Create(
        width
    )


def robust_noise(base: Any, name: str | None, k: float | None = None) -> Any:
    """``base`` (a gtsam noise model) wrapped in kernel ``name`` of width ``k``; ``base`` itself for no kernel."""
    import gtsam

    kernel = check_kernel(name)
    if kernel is None:
        return base
    return gtsam.noiseModel.Robust.Create(m_estimator(kernel, k), base)


def casadi_cost(e2: Any, name: str | None, k: float | None = None) -> Any:
    """gtsam's m-estimator cost ``rho`` (CasADi expression) of a factor whose squared whitened residual is ``e2``."""
    import casadi as ca

    kernel = check_kernel(name)
    if kernel is None:
        return 0.5 * e2
    w = _width(kernel, k)
    if kernel == "huber":
        return ca.if_else(e2 <= w * w, 0.5 * e2, w * ca.sqrt(e2 + 1e-300) - 0.5 * w * w, True)
    if kernel == "cauchy":
        return 0.5 * w * w * ca.log(1 + e2 / (w * w))
    if kernel == "gemanmcclure":
        return 0.5 * w * w * e2 / (w * w + e2)
    u = 1 - e2 / (w * w)
    return ca.if_else(e2 <= w * w, w * w / 6 * (1 - u * u * u), w * w / 6, True)
