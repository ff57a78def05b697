"""``calgraph cluster``: JSON contents, mountain dump layout, recording, bad input."""

from __future__ import annotations

import math

import numpy as np
import pytest

from calgraph.datasets.cluster_synth import EXAMPLES_DIR, load_points_csv, make_blobs
from calgraph.estimation.errors import InputError
from calgraph.estimation.state import Image, SharedState
from calgraph.estimation.state.layout import log_clusters
from calgraph.estimation.state.rerun_sink import read_entity_rows
from calgraph.perception.mountain import MountainClustering


def write_csv(path, rows, header="x,y"):
    path.write_text(header + "\n" + "\n".join(",".join(str(v) for v in r) for r in rows) + "\n")
    return str(path)


def test_json_has_centres_and_peaks_of_the_mountain_method(cli, tmp_path):
    X = make_blobs(n_clusters=3, n_per_cluster=60, seed=2).points
    f = write_csv(tmp_path / "pts.csv", X)
    r = cli("cluster", "--input", f, "--grid", "15", "--alpha", "20", "--beta", "10", "--max-centers", "3", "--json")
    assert r.code == 0, r.stderr
    out = r.json
    ref = MountainClustering(15, alpha=20.0, beta=10.0, delta="auto", max_centers=3).fit(load_points_csv(f))
    np.testing.assert_allclose(out["centers"], ref.cluster_centers_, rtol=1e-12)
    np.testing.assert_allclose(out["peaks"], ref.peaks_, rtol=1e-12)
    assert out["peaks"] == sorted(out["peaks"], reverse=True)
    assert "mountains" not in out


def test_dump_mountain_is_indexed_by_axis_along_coordinate(cli, tmp_path):
    """grid '4,6': mountains[k] is 4 x 6, and entry [i][j] is M at (x_i, y_j), checked by brute force."""
    rng = np.random.default_rng(0)
    X = rng.random((30, 2)) * [2.0, 1.0]
    f = write_csv(tmp_path / "pts.csv", X)
    argv = ["--grid", "4,6", "--alpha", "3", "--beta", "3", "--max-centers", "2", "--delta", "1e9"]
    r = cli("cluster", "--input", f, *argv, "--json", "--dump-mountain")
    assert r.code == 0, r.stderr
    out = r.json
    ax, ay = out["grid_axes"]
    assert len(ax) == 4 and len(ay) == 6
    assert ax[0] == pytest.approx(X[:, 0].min()) and ax[-1] == pytest.approx(X[:, 0].max())
    assert len(out["mountains"]) == len(out["centers"]) == 2
    M1 = out["mountains"][0]
    assert len(M1) == 4 and all(len(row) == 6 for row in M1)
    for i in range(4):
        for j in range(6):
            ref = sum(math.exp(-3.0 * math.hypot(x - ax[i], y - ay[j])) for x, y in X)
            assert M1[i][j] == pytest.approx(ref, rel=1e-12)
    # the first centre is the argmax node of mountains[0]
    i, j = np.unravel_index(np.argmax(np.array(M1)), (4, 6))
    assert out["centers"][0] == pytest.approx([ax[i], ay[j]])


@pytest.mark.parametrize("method", ["subtractive", "fcm"])
def test_other_methods_find_the_blobs_of_a_registered_dataset(cli, method):
    r = cli("cluster", "--dataset", "blobs2d", "--method", method, "--json")
    assert r.code == 0, r.stderr
    out = r.json
    assert out["n_centers"] == 4
    assert out["center_error_max"] < 0.03
    if method == "fcm":
        J = out["fcm_objective"]
        assert all(b <= a * (1 + 1e-12) for a, b in zip(J, J[1:], strict=False))


def test_recording_has_points_mountain_images_and_centres(cli, tmp_path):
    r = cli("cluster", "--dataset", "blobs2d", "--out", "c.rrd", "--json")
    assert r.code == 0, r.stderr
    rows = read_entity_rows(tmp_path / "c.rrd")
    assert "/perception/cluster/points" in rows and "/perception/cluster/centers" in rows
    assert rows["/perception/cluster/mountain"] >= r.json["n_centers"]


def test_log_clusters_writes_one_image_per_destruction_step():
    X = make_blobs(n_clusters=3, n_per_cluster=40, seed=1).points
    model = MountainClustering(9, alpha=15.0, beta=8.0, delta=None, max_centers=3).fit(X)
    state = SharedState()
    log_clusters(state, X, model, prefix="perception/test")
    images = [w for w in state.writes_under("perception/test/mountain") if isinstance(w.record, Image)]
    assert [w.step for w in images] == [0, 1, 2]
    # image row = y node, column = x node
    np.testing.assert_array_equal(images[1].record.image, model.mountains_[1].T)
    assert state.latest["perception/test/centers"].record.points.shape == (3, 2)


def test_example_csv_loads():
    X = load_points_csv(EXAMPLES_DIR / "cluster_example.csv")
    assert X.shape == (60, 2)


@pytest.mark.parametrize(
    "content,line",
    [("x,y\n0.1,0.2\n0.3,abc\n", 3), ("x,y\n0.1,0.2\n0.3\n", 3), ("0.1,0.2\n# c\nnan,0.1\n", 3)],
)
def test_csv_errors_name_file_and_line(tmp_path, content, line):
    f = tmp_path / "bad.csv"
    f.write_text(content)
    with pytest.raises(InputError) as exc:
        load_points_csv(f)
    assert exc.value.line == line and exc.value.path == str(f)


@pytest.mark.parametrize(
    "extra,content",
    [
        ((), "x,y\n"),  # empty point set
        ((), "x,y\n0.1,0.2\nnan,0.3\n"),
        (("--alpha", "0"), "0,0\n1,1\n"),
        (("--beta", "-2"), "0,0\n1,1\n"),
        (("--bounds", "0,1,1,0"), "0,0\n1,1\n"),
        (("--bounds", "0,1,2"), "0,0\n1,1\n"),
        (("--bounds", "a,b"), "0,0\n1,1\n"),
        (("--grid", "1"), "0,0\n1,1\n"),
        (("--method", "subtractive", "--dump-mountain"), "0,0\n1,1\n"),
    ],
)
def test_bad_input_exits_2_with_one_line(cli, tmp_path, extra, content):
    f = tmp_path / "p.csv"
    f.write_text(content)
    r = cli("cluster", "--input", str(f), *extra)
    assert r.code == 2, r.stderr
    assert r.stderr.strip().count("\n") == 0 and "Traceback" not in r.stderr


def test_missing_file_and_wrong_dataset_kind_exit_2(cli):
    assert cli("cluster", "--input", "nope.csv").code == 2
    assert cli("cluster", "--dataset", "pose3example").code == 2
