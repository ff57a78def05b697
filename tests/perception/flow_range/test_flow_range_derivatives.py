"""The image-noise estimate (perception.flow_range.derivatives)."""

from __future__ import annotations

import numpy as np
import pytest

from calgraph.perception.flow_range import (
    estimate_noise_sigma,
)


def test_noise_estimate_matches_the_added_noise():
    rng = np.random.default_rng(7)
    cols, rows = np.meshgrid(np.arange(200.0), np.arange(150.0))
    smooth = 0.5 + 0.2 * np.sin(cols / 9.0) * np.cos(rows / 13.0)
    assert estimate_noise_sigma(smooth + rng.normal(0, 0.02, smooth.shape)) == pytest.approx(0.02, rel=0.05)
