import json

import numpy as np
import pytest

from calgraph.datasets.mapmerge_json import read_mapmerge_json, write_mapmerge_json
from calgraph.datasets.mapmerge_synth import make_scene
from calgraph.estimation.errors import InputError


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


@pytest.mark.parametrize(
    "mutate, field, words",
    [
        # the case: the rig given once at the top level instead of inside each map
        (
            lambda d: d.__setitem__("stereo", {"baseline_m": 0.3}),
            "stereo",
            "'stereo' does not belong at the top level: it belongs inside each map (maps[0], maps[1]); "
            "accepted at the top level: maps, prior_T_a_b, gravity_aligned",
        ),
        (lambda d: d.__setitem__("focal_px", 500), "focal_px", "belongs inside each map's stereo object"),
        (lambda d: d["maps"][1].__setitem__("prior_T_a_b", np.eye(4).tolist()), "maps[1].prior_T_a_b", "top level"),
        (lambda d: d["maps"][0].__setitem__("focal_px", 500), "maps[0].focal_px", "inside the map's stereo object"),
        (
            lambda d: d["maps"][0].__setitem__("stereo", {"range_m": [0, 1]}),
            "maps[0].stereo.range_m",
            "belongs in the map itself (maps[0])",
        ),
        (
            lambda d: d["maps"][0].__setitem__("stereo", {"focal": 500}),
            "maps[0].stereo.focal",
            "unknown key 'focal' (did you mean 'focal_px'?); "
            "accepted in maps[0].stereo: baseline_m, focal_px, disparity_sigma_px",
        ),
        (
            lambda d: d["maps"][1].__setitem__("colour", "red"),
            "maps[1].colour",
            "unknown key 'colour'; accepted in maps[1]: points, point_view, view_points, fov_deg, range_m, stereo",
        ),
        (lambda d: d.__setitem__("prior", None), "prior", "unknown key 'prior'"),
    ],
)
def test_unknown_and_misplaced_keys_name_their_path(tmp_path, mutate, field, words):
    d = _doc()
    mutate(d)
    f = tmp_path / "bad.json"
    f.write_text(json.dumps(d))
    with pytest.raises(InputError) as e:
        read_mapmerge_json(f)
    assert e.value.field == field and e.value.path == str(f)
    assert words in str(e.value)


def test_top_level_stereo_is_not_silently_the_default_rig(tmp_path):
    # Inside each map the same rig is read; at the top level it is refused rather than ignored.
    d = _doc()
    for m in d["maps"]:
        m["stereo"] = {"baseline_m": 0.3, "focal_px": 900.0, "disparity_sigma_px": 0.25}
    f = tmp_path / "good.json"
    f.write_text(json.dumps(d))
    pair = read_mapmerge_json(f)
    assert (pair.map_a.stereo.baseline_m, pair.map_b.stereo.focal_px) == (0.3, 900.0)
    d = _doc()
    d["stereo"] = {"baseline_m": 0.3, "focal_px": 900.0, "disparity_sigma_px": 0.25}
    f.write_text(json.dumps(d))
    with pytest.raises(InputError, match="belongs inside each map"):
        read_mapmerge_json(f)
