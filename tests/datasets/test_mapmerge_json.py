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
