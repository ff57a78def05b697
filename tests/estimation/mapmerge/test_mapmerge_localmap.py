import numpy as np

from calgraph.datasets.mapmerge_synth import camera_pose
from calgraph.estimation.geometry import StereoParams
from calgraph.estimation.mapmerge.localmap import in_view_field, observe_points

STEREO = StereoParams(baseline_m=0.12, focal_px=700.0, disparity_sigma_px=0.2)


def test_in_view_field_matches_explicit_angle_test():
    rng = np.random.default_rng(3)
    V = np.stack(
        [camera_pose(rng.uniform(-1, 1, 3), rng.uniform(-np.pi, np.pi), rng.uniform(-0.3, 0.3)) for _ in range(4)]
    )
    P = rng.uniform(-8, 8, (400, 3))
    fov, rng_m = np.array([70.0, 50.0]), np.array([0.5, 6.0])
    got = in_view_field(P, V, fov, rng_m)
    for n, p in enumerate(P):
        for k, T in enumerate(V):
            c = T[:3, :3].T @ (p - T[:3, 3])
            r = np.linalg.norm(c)
            inside = (
                c[2] > 0
                and abs(np.degrees(np.arctan2(c[0], c[2]))) <= 35.0
                and abs(np.degrees(np.arctan2(c[1], c[2]))) <= 25.0
                and 0.5 <= r <= 6.0
            )
            assert got[n, k] == inside


def test_observe_points_noise_free_is_exact_in_the_map_frame():
    rng = np.random.default_rng(0)
    world = rng.uniform([0, 0, 0], [8, 6, 2.5], (300, 3))
    cams = np.stack([camera_pose([2, 3, 1.2], 0.0), camera_pose([3, 2, 1.2], 1.0)])
    m, idx = observe_points(world, cams, cams[0], [70, 50], [0.5, 8.0], STEREO)
    T_w_m = cams[0]
    back = m.points @ T_w_m[:3, :3].T + T_w_m[:3, 3]
    assert len(idx) > 20 and np.allclose(back, world[idx], atol=1e-10)
    assert np.allclose(m.view_points[0], np.eye(4), atol=1e-12)
    assert np.all(m.points_cam()[:, 2] > 0)
