from dataclasses import replace

import numpy as np

from calgraph.estimation import mapmerge as mm
from calgraph.estimation.mapmerge.matching import _pair_values, _threshold_factor


def test_evaluation_functions_and_variable_threshold_closed_form():
    d = np.array([0.0, 0.1, 0.2, 0.3, 0.5])
    eps = np.full(5, 0.3)
    ov = np.array([True, True, True, True, False])
    fixed = _pair_values(mm.MatchConfig(evaluation="fixed", search="all"), d, eps, ov)
    gradual = _pair_values(mm.MatchConfig(evaluation="gradual", search="all"), d, eps, ov)
    assert fixed.tolist() == [1.0, 1.0, 1.0, 0.0, 0.0]
    assert np.allclose(gradual, [1.0, 1 - 1 / 9, 1 - 4 / 9, 0.0, 0.0])
    in_overlap = _pair_values(mm.MatchConfig(evaluation="fixed", search="overlap"), d, np.full(5, 1.0), ov)
    assert in_overlap.tolist() == [1.0, 1.0, 1.0, 1.0, 0.0]
    cfg = mm.MatchConfig(threshold="variable", r0_m=4.0)
    # both points at r0: factor 1; both at 2 r0: factor 4 (depth sigma grows with r^2)
    assert np.allclose(_threshold_factor(cfg, np.array([4.0, 8.0]), np.array([4.0, 8.0])), [1.0, 4.0])
    assert np.allclose(_threshold_factor(replace(cfg, threshold="fixed"), np.array([8.0]), np.array([2.0])), 1.0)
