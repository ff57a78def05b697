"""The hand-poses file (16 or 7 numbers per image) and the OpenCV form of the camera-info reader."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from calgraph.datasets.hand_poses import read_hand_poses, write_hand_poses
from calgraph.datasets.handeye_real import read_camera_info
from calgraph.estimation.errors import InputError
from calgraph.estimation.geometry import rotation_about, transform_from_rt


def test_both_forms_commas_comments_and_blank_lines(tmp_path: Path) -> None:
    p = tmp_path / "poses.txt"
    # 90 deg about z: q = (0, 0, sin 45, cos 45); R maps x -> y (closed form)
    s = float(np.sqrt(0.5))
    p.write_text(
        "# image  pose\n"
        "\n"
        "a.png 0 -1 0 0.1  1 0 0 0.2  0 0 1 0.3  0 0 0 1   # 16 numbers\n"
        f"b.png, 0.1, 0.2, 0.3, 0, 0, {s!r}, {s!r}\n"
        f"c.png\t0.5 -0.25 1.0 1 0 0 0\n"
    )
    poses = read_hand_poses(p)
    assert [n for n, _ in poses] == ["a.png", "b.png", "c.png"]
    expected = np.array([[0, -1, 0, 0.1], [1, 0, 0, 0.2], [0, 0, 1, 0.3], [0, 0, 0, 1.0]])
    np.testing.assert_allclose(poses[0][1], expected, atol=1e-15)
    np.testing.assert_allclose(poses[1][1], expected, atol=1e-15)
    # qx = 1: 180 deg about x
    np.testing.assert_allclose(poses[2][1], [[1, 0, 0, 0.5], [0, -1, 0, -0.25], [0, 0, -1, 1.0], [0, 0, 0, 1]])


def test_write_then_read_is_exact(tmp_path: Path) -> None:
    rng = np.random.default_rng(3)
    poses = [
        (f"{i:03d}.jpg", transform_from_rt(rotation_about(rng.normal(size=3), 1.0), rng.normal(size=3)))
        for i in range(5)
    ]
    write_hand_poses(tmp_path / "p.txt", poses)
    back = read_hand_poses(tmp_path / "p.txt")
    assert [n for n, _ in back] == [n for n, _ in poses]
    for (_, a), (_, b) in zip(poses, back, strict=True):
        np.testing.assert_allclose(b, a, rtol=0, atol=1e-15)


@pytest.mark.parametrize(
    ("text", "line", "match"),
    [
        ("a.png 1 2 3\n", 1, "16 numbers .* or 7 .* got 3"),
        ("# c\na.png 0 0 0 0 0 0 1\nb.png 0 0 0 0 0 0 x\n", 3, "not a number"),
        ("a.png 0 0 0 0 0 0 2\n", 1, "norm 2"),
        ("a.png 0 0 0 0 0 0 1\n\na.png 0 0 0 0 0 0 1\n", 3, "already given on line 1"),
        ("a.png 2 0 0 0 0 1 0 0 0 0 1 0 0 0 0 1\n", 1, "orthonormal"),
        ("a.png 1 0 0 0 0 1 0 0 0 0 1 0 0 0 1 1\n", 1, "last row"),
        ("a.png 0 0 nan 0 0 0 1\n", 1, "finite"),
    ],
)
def test_bad_lines_name_file_and_line(tmp_path: Path, text: str, line: int, match: str) -> None:
    p = tmp_path / "poses.txt"
    p.write_text(text)
    with pytest.raises(InputError, match=match) as ei:
        read_hand_poses(p)
    assert ei.value.path == str(p)
    assert ei.value.line == line
    assert f"poses.txt:{line}" in str(ei.value)


def test_empty_file_and_missing_file(tmp_path: Path) -> None:
    p = tmp_path / "poses.txt"
    p.write_text("# nothing\n\n")
    with pytest.raises(InputError, match="no hand poses"):
        read_hand_poses(p)
    with pytest.raises(InputError):
        read_hand_poses(tmp_path / "absent.txt")


def test_opencv_calibration_yaml_written_by_cv_filestorage(tmp_path: Path) -> None:
    cv2 = pytest.importorskip("cv2")
    K = np.array([[612.5, 0.0, 321.25], [0.0, 611.0, 239.5], [0.0, 0.0, 1.0]])
    dist = np.array([[-0.21], [0.05], [1e-3], [-2e-4], [0.01]])
    p = tmp_path / "calib.yaml"
    fs = cv2.FileStorage(str(p), cv2.FILE_STORAGE_WRITE)  # OpenCV's own writer, as its calibration sample
    fs.write("image_width", 640)
    fs.write("image_height", 480)
    fs.write("camera_matrix", K)
    fs.write("distortion_coefficients", dist)
    fs.release()
    assert "!!opencv-matrix" in p.read_text()
    ci = read_camera_info(p)
    np.testing.assert_array_equal(ci.K, K)
    np.testing.assert_array_equal(ci.dist, dist.ravel())
    assert ci.image_size == (640, 480)
    fs = cv2.FileStorage(str(p), cv2.FILE_STORAGE_WRITE)  # the cameraMatrix / distCoeffs spelling
    fs.write("image_width", 640)
    fs.write("image_height", 480)
    fs.write("cameraMatrix", K)
    fs.write("distCoeffs", dist[:4])
    fs.release()
    ci = read_camera_info(p)
    np.testing.assert_array_equal(ci.K, K)
    np.testing.assert_array_equal(ci.dist, dist.ravel()[:4])
