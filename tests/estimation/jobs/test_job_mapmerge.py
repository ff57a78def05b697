import json

import numpy as np
import pytest

from calgraph.datasets.mapmerge_json import write_mapmerge_json
from calgraph.datasets.mapmerge_synth import make_scene
from calgraph.estimation.state.rerun_sink import read_entity_rows


@pytest.fixture(scope="module")
def noisy_scene():
    return make_scene(1)


@pytest.mark.slow
def test_cli_json_recording_and_exit_codes(cli, tmp_path, noisy_scene):
    f = tmp_path / "maps.json"
    write_mapmerge_json(f, noisy_scene)
    out = tmp_path / "mm.rrd"
    r = cli("mapmerge", "--input", str(f), "--cross-check", "--out", str(out), "--json")
    assert r.code == 0, r.stderr
    j = r.json
    assert np.array(j["T_a_b"]).shape == (4, 4)
    got = {tuple(m) for m in j["matches"]}
    assert got == {tuple(m) for m in noisy_scene.true_matches.tolist()}
    assert j["sigma_rot_deg"] > 0 and j["sigma_trans_m"] > 0
    assert j["cross_check"]["rot_diff_deg"] < 1e-6
    rows = read_entity_rows(out)
    for e in (
        "/mapmerge/map_a/points",
        "/mapmerge/map_b/view_fields",
        "/mapmerge/matches",
        "/mapmerge/overlap",
        "/mapmerge/merged/covariances",
        "/mapmerge/merged/points",
    ):
        assert rows.get(e, 0) >= 1, e
    # NaN in the file: exit 2; degenerate (collinear) maps: exit 3
    d = json.loads(f.read_text())
    d["maps"][0]["points"][0][0] = None
    (tmp_path / "nan.json").write_text(json.dumps(d))
    assert cli("mapmerge", "--input", str(tmp_path / "nan.json"), "--json").code == 2
    line = {
        "points": [[x, 0.0, 4.0] for x in np.linspace(-1, 1, 6)],
        "point_view": [0] * 6,
        "view_points": [np.eye(4).tolist()],
        "fov_deg": [90, 70],
        "range_m": [0.5, 8],
    }
    (tmp_path / "line.json").write_text(json.dumps({"maps": [line, line]}))
    r = cli("mapmerge", "--input", str(tmp_path / "line.json"), "--json")
    assert r.code == 3 and "error" in r.json
    assert cli("mapmerge", "--dataset", "nonexistent").code == 2


def test_cli_sweep_reports_freedom(cli):
    r = cli("mapmerge", "--dataset", "mapmerge_rooms", "--scene-seed", "2", "--sweep", "--json")
    assert r.code == 0, r.stderr
    j = r.json
    lo, hi = j["threshold_range_m"]
    assert j["freedom_of_threshold"] == pytest.approx(hi / lo) and hi > lo
