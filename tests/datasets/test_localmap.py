import json

import numpy as np
import pytest

from calgraph.datasets.localmap import in_view_field, observe_points, read_mapmerge_json, write_mapmerge_json
from calgraph.datasets.mapmerge_synth import camera_pose, make_scene
from calgraph.estimation.errors import InputError
from calgraph.estimation.geometry import StereoParams, project_stereo, stereo_covariance_cam, triangulate_stereo

STEREO = StereoParams(baseline_m=0.12, focal_px=700.0, disparity_sigma_px=0.2)


@pytest.mark.parametrize("p_cam", [[0.3, -0.2, 2.0], [1.0, 0.5, 4.0], [-1.5, 0.8, 6.0]])
def test_covariance_matches_monte_carlo_of_triangulated_noisy_disparities(p_cam):
    rng = np.random.default_rng(1)
    p = np.array([p_cam], dtype=float)
    meas = project_stereo(p, STEREO)
    noisy = meas + rng.normal(0.0, STEREO.pixel_sigma_px, (200000, 3))
    tri = triangulate_stereo(noisy, STEREO)
    emp = np.cov(tri.T)
    C = stereo_covariance_cam(p, STEREO)[0]
    # first order is exact to O(sigma_d / d)^2; at these depths d >= 14 px, sigma_d = 0.2 px
    assert np.allclose(np.sqrt(np.diag(emp)), np.sqrt(np.diag(C)), rtol=0.03)
    assert np.abs(emp - C).max() <= 0.05 * np.abs(C).max()
    # depth sigma = Z^2 sigma_d / (f b)
    assert np.sqrt(C[2, 2]) == pytest.approx(float(STEREO.depth_sigma_m(p_cam[2])), rel=1e-12)
    # long axis along the viewing ray
    w, V = np.linalg.eigh(C)
    ray = p[0] / np.linalg.norm(p[0])
    assert abs(V[:, -1] @ ray) > 0.99
    assert w[-1] > 50 * w[-2]


def test_triangulation_inverts_projection():
    p = np.array([[0.4, -0.3, 3.0], [-2.0, 1.0, 7.5]])
    assert np.allclose(triangulate_stereo(project_stereo(p, STEREO), STEREO), p, atol=1e-12)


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


def test_json_round_trip(tmp_path):
    pair = make_scene(2)
    f = tmp_path / "maps.json"
    write_mapmerge_json(f, pair)
    back = read_mapmerge_json(f)
    assert np.allclose(back.map_a.points, pair.map_a.points)
    assert np.array_equal(back.map_b.point_view, pair.map_b.point_view)
    assert np.allclose(back.map_b.view_points, pair.map_b.view_points, atol=1e-12)
    assert np.allclose(back.map_a.covariances(), pair.map_a.covariances(), rtol=1e-9)
    assert np.allclose(back.prior_T_a_b, pair.prior_T_a_b, atol=1e-12)
    assert back.map_a.stereo == pair.map_a.stereo


def _doc():
    T = np.eye(4).tolist()
    m = {
        "points": [[0, 0, 2.0], [1, 0, 3.0], [0, 1, 4.0]],
        "point_view": [0, 0, 0],
        "view_points": [T],
        "fov_deg": [70, 50],
        "range_m": [0.5, 8],
    }
    return {"maps": [m, json.loads(json.dumps(m))]}


@pytest.mark.parametrize(
    "mutate, field",
    [
        (lambda d: d["maps"].pop(), "maps"),
        (lambda d: d["maps"][0].pop("points"), "maps[0].points"),
        (lambda d: d["maps"][1]["points"][1].__setitem__(2, float("nan")), "maps[1].points"),
        (lambda d: d["maps"][0].__setitem__("point_view", [0, 0]), "maps[0].point_view"),
        (lambda d: d["maps"][0].__setitem__("point_view", [0, 0, 3]), "maps[0].point_view"),
        (lambda d: d["maps"][0].__setitem__("fov_deg", [70]), "maps[0].fov_deg"),
        (lambda d: d["maps"][1].__setitem__("range_m", [5, 1]), "maps[1].range_m"),
        (lambda d: d["maps"][0].__setitem__("stereo", {"baseline_m": -1}), "maps[0].stereo.baseline_m"),
        (lambda d: d.__setitem__("prior_T_a_b", [[1, 0], [0, 1]]), "prior_T_a_b"),
        (lambda d: d["maps"][0]["points"].__setitem__(0, [0, 0, -2.0]), "maps[0].points"),
    ],
)
def test_bad_json_names_file_and_field(tmp_path, mutate, field):
    d = _doc()
    mutate(d)
    f = tmp_path / "bad.json"
    f.write_text(json.dumps(d).replace("NaN", "NaN"))
    with pytest.raises(InputError) as e:
        read_mapmerge_json(f)
    assert str(f) in str(e.value) and f"[{field}]" in str(e.value)


def test_not_json_reports_line(tmp_path):
    f = tmp_path / "x.json"
    f.write_text('{"maps": [\n  oops]}')
    with pytest.raises(InputError, match=r"x\.json:2"):
        read_mapmerge_json(f)
