"""Inverse-variance fusion (perception.flow_range.result)."""

from __future__ import annotations

import numpy as np
import pytest

from calgraph.perception.flow_range import (
    fuse_inverse_range,
)


def test_fuse_inverse_range_is_the_inverse_variance_mean():
    a, b = np.array([[0.5, 0.2]]), np.array([[0.4, np.nan]])
    sa, sb = np.array([[0.1, 0.1]]), np.array([[0.2, 0.2]])
    fused, std = fuse_inverse_range([a, b], [sa, sb])
    assert fused[0, 0] == pytest.approx((0.5 / 0.01 + 0.4 / 0.04) / (1 / 0.01 + 1 / 0.04))
    assert std[0, 0] == pytest.approx((1 / 0.01 + 1 / 0.04) ** -0.5)
    assert fused[0, 1] == pytest.approx(0.2) and std[0, 1] == pytest.approx(0.1)
