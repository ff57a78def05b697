"""``calgraph range``: JSON keys, --save-range, npz input, named errors."""

from __future__ import annotations

import numpy as np
import pytest

from calgraph.datasets.flow_synth import make_sequence
from calgraph.estimation.state.rerun_sink import read_entity_rows


@pytest.fixture(scope="module")
def seq():
    return make_sequence("planes", seed=0)


def test_dataset_run_json_and_saved_range(cli, tmp_path, seq):
    r = cli("range", "--dataset", "flow_planes", "--json", "--save-range", "r.npy", "--out", "r.rrd")
    assert r.code == 0, r.stderr
    out = r.json
    for key in ("valid_fraction", "median_range_m", "time_s"):
        assert key in out
    saved = np.load(tmp_path / "r.npy")
    assert saved.shape == (120, 160)
    assert np.mean(np.isfinite(saved)) == pytest.approx(out["valid_fraction"])
    assert np.nanmedian(saved) == pytest.approx(out["median_range_m"])
    # The saved range is the range of the first frame: compare with the renderer's exact range.
    ok = np.isfinite(saved)
    assert np.median(np.abs(saved[ok] - seq.range_m[0][ok]) / seq.range_m[0][ok]) < 0.03
    assert not (tmp_path / "r.npy.partial").exists()
    rows = read_entity_rows(tmp_path / "r.rrd")
    assert rows["/perception/range/points_world"] == 1
    assert rows["/perception/range/camera/range"] == 1
    assert rows["/perception/range/frames"] == 5


def test_npz_input_matches_the_dataset_run(cli, tmp_path, seq):
    np.savez(tmp_path / "seq.npz", **seq.arrays())
    a = cli("range", "--input", "seq.npz", "--json", "--save-range", "a.npy")
    b = cli("range", "--dataset", "flow_planes", "--json", "--save-range", "b.npy")
    assert a.code == 0 and b.code == 0, a.stderr + b.stderr
    np.testing.assert_array_equal(np.load(tmp_path / "a.npy"), np.load(tmp_path / "b.npy"))
    assert a.json["median_rel_error"] == pytest.approx(b.json["median_rel_error"])


def test_spherical_npz_input(cli, tmp_path):
    s = make_sequence("spheres", model="spherical", width=96, height=72, frames=3, seed=1)
    np.savez(tmp_path / "sph.npz", **s.arrays())
    r = cli("range", "--input", "sph.npz", "--json")
    assert r.code == 0, r.stderr
    assert r.json["model"] == "spherical" and r.json["median_rel_error"] < 0.05


def _write(tmp_path, name, **arrays):
    np.savez(tmp_path / name, **arrays)
    return name


@pytest.mark.parametrize(
    "change, code, words",
    [
        (lambda a: a.pop("K"), 2, "'K'"),
        (lambda a: a.pop("T_world_cam"), 2, "T_world_cam"),
        (lambda a: a.update(T_world_cam=a["T_world_cam"][:3]), 2, "T_world_cam"),
        (lambda a: a.update(frames=a["frames"][:1], T_world_cam=a["T_world_cam"][:1]), 2, "at least 2 frames"),
        (lambda a: a["frames"].__setitem__((2, 5, 6), np.inf), 2, "non-finite"),
        (lambda a: a.update(theta=np.zeros((120, 160))), 2, "not both"),
        (
            lambda a: a.update(range=a.pop("range_m")),
            2,
            "[range]: unknown key 'range' (did you mean 'range_m'?); accepted",
        ),
        (lambda a: a.update(T_world_cam=np.stack([np.eye(4)] * 5)), 3, "translate"),
    ],
)
def test_bad_input_exits_with_a_named_error(cli, tmp_path, seq, change, code, words):
    arrays = {k: v.copy() for k, v in seq.arrays().items()}
    change(arrays)
    name = _write(tmp_path, "bad.npz", **arrays)
    r = cli("range", "--input", name, "--json")
    assert r.code == code
    assert words in r.json["error"]


def test_missing_file_and_wrong_kind_of_dataset(cli, tmp_path):
    r = cli("range", "--input", "nope.npz", "--json")
    assert r.code == 2 and "nope.npz" in r.json["error"]
    (tmp_path / "adir.npz").mkdir()
    r = cli("range", "--input", "adir.npz", "--json")
    assert r.code == 2 and "adir.npz: is a directory" in r.json["error"]
    r = cli("range", "--dataset", "w100", "--json")
    assert r.code == 2 and "not a range" in r.json["error"]


@pytest.mark.parametrize(
    ("content", "words"),
    [
        (b"", "empty.npz: empty file; expected an .npz archive"),
        (b"\x93NUMPY\x01\x00v\x00{'descr': '<f8', ", "a single .npy array; expected an .npz archive"),
        (b"not a zip at all", "not an .npz file (not a zip archive)"),
        (b"PK\x03\x04 truncated zip", "not an .npz file (not a zip archive)"),
    ],
    ids=["empty", "npy", "text", "truncated-zip"],
)
def test_files_that_are_not_npz_archives_are_named_input_errors(cli, tmp_path, content, words):
    # these raised EOFError / TypeError / a pickle message before
    (tmp_path / "empty.npz").write_bytes(content)
    r = cli("range", "--input", "empty.npz", "--json")
    assert r.code == 2, r.stderr
    assert r.json["error"].startswith("empty.npz: ") and words.removeprefix("empty.npz: ") in r.json["error"]
    assert "Traceback" not in r.stderr


def test_a_real_npy_file_and_a_too_long_name(cli, tmp_path):
    np.save(tmp_path / "plain.npy", np.zeros(3))
    (tmp_path / "plain.npy").rename(tmp_path / "plain.npz")
    r = cli("range", "--input", "plain.npz", "--json")
    assert r.code == 2 and "a single .npy array" in r.json["error"]
    r = cli("range", "--input", "x" * 300 + ".npz", "--json")
    assert r.code == 2 and "file name too long" in r.json["error"]
