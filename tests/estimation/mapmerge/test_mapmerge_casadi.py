import numpy as np
import pytest

from calgraph.estimation import mapmerge as mm


@pytest.mark.slow
def test_factor_graph_equals_casadi_optimum(noisy_scene):
    p = noisy_scene
    m = mm.match_maps(p.map_a, p.map_b)
    T0 = m.T_a_b @ np.array([[1, -0.01, 0, 0.05], [0.01, 1, 0, -0.03], [0, 0, 1, 0.02], [0, 0, 0, 1.0]])
    T0[:3, :3] = np.linalg.svd(T0[:3, :3])[0] @ np.linalg.svd(T0[:3, :3])[2]
    for robust in ("huber", "none"):
        est = mm.estimate_transform(p.map_a, p.map_b, m.matches, T0, robust=robust)
        c = mm.cross_check_casadi(p.map_a, p.map_b, m.matches, est, T0)
        assert c["rot_diff_deg"] < 1e-6 and c["trans_diff_m"] < 1e-7 and c["landmark_diff_m"] < 1e-6
        assert c["cost_casadi"] == pytest.approx(c["cost_gtsam"], rel=1e-6)
