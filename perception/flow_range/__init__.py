"""Closed-form range from image flow with known camera motion (Raviv & Albus 1992).

The maths and the estimator's steps are documented in :mod:`.estimate`. Modules:

- ``motion``: camera velocity, pair motions, the motion field (rotational and translational flow).
- ``derivatives``: Gaussian smoothing and gradients, window sums, the image-noise estimate.
- ``closed_form``: the closed form per pixel and windowed, per pair, fused over pairs.
- ``refine``: warped Gauss-Newton steps of the inverse range.
- ``pyramid``: the coarse level (frames, camera) and the upsampled start value.
- ``result``: :class:`RangeResult`, the :class:`Invalid` reason codes, inverse-variance fusion, masks.
- ``estimate``: input checks and :func:`range_from_flow`, the steps in order.
- ``points``: range image -> world points (:func:`range_to_points`).
- ``_jit``: the compiler settings of the per-pixel kernels (numba, parallel over image rows, cached
  on disk; at most one thread per :data:`MIN_PIXELS_PER_THREAD` pixels of an image). Every per-pixel
  pass is such a kernel, fused across the arithmetic of a step (about 7 parallel regions per pyramid
  level); the neighbourhood filters (smoothing, gradients, window sums), the pyramid and the Lanczos
  warp are OpenCV's. The numpy code the kernels replaced is kept only as the tests' reference
  (``tests/perception/flow_range/numpy_reference.py``).

Camera models are :mod:`calgraph.estimation.geometry.camera`'s.
"""

from calgraph.perception.flow_range._jit import MIN_PIXELS_PER_THREAD
from calgraph.perception.flow_range.closed_form import inverse_range_from_derivatives
from calgraph.perception.flow_range.derivatives import estimate_noise_sigma
from calgraph.perception.flow_range.estimate import range_from_flow
from calgraph.perception.flow_range.motion import CameraVelocity, motion_field
from calgraph.perception.flow_range.points import range_to_points
from calgraph.perception.flow_range.result import Invalid, RangeResult, fuse_inverse_range

__all__ = [
    "MIN_PIXELS_PER_THREAD",
    "CameraVelocity",
    "Invalid",
    "RangeResult",
    "motion_field",
    "inverse_range_from_derivatives",
    "estimate_noise_sigma",
    "fuse_inverse_range",
    "range_from_flow",
    "range_to_points",
]
