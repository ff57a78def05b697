"""Range image -> world points (perception.flow_range.points)."""

from __future__ import annotations

import numpy as np

from calgraph.datasets.flow_synth import make_sequence
from calgraph.estimation.geometry import transform_from_twist
from calgraph.perception.flow_range import (
    range_to_points,
)


def test_range_to_points_lands_on_the_scene_planes(planes):
    # The true range of the first frame, lifted to world points, lies on the three planes of the scene.
    pts = range_to_points(planes.range_m[0], planes.K, planes.T_world_cam[0])
    assert pts.shape == (120 * 160, 3)
    planes_nd = [((0, -1, 0), -1.0), ((0, 0, -1), -6.0), (np.array([0.95, 0, -0.31]) / np.hypot(0.95, 0.31), None)]
    dists = []
    for n, c in planes_nd:
        n = np.asarray(n, float)
        c = n @ np.array([-1.2, 0.0, 2.5]) if c is None else c
        dists.append(np.abs(pts @ n - c))
    assert np.max(np.min(dists, axis=0)) < 1e-9
    # And from a moved camera: the world points of frame 3 lie on the same planes.
    pts3 = range_to_points(planes.range_m[3], planes.K, planes.T_world_cam[3])
    d3 = [
        np.abs(pts3 @ np.asarray(n, float) - (n @ np.array([-1.2, 0.0, 2.5]) if c is None else c)) for n, c in planes_nd
    ]
    assert np.max(np.min(d3, axis=0)) < 1e-9


def test_scene_placed_in_a_world_frame_gives_points_in_that_frame(planes):
    T_world_scene = transform_from_twist([0.1, -0.4, 0.2, 3.0, -1.0, 0.5])
    moved = make_sequence("planes", seed=0, frames=3, T_world_scene=T_world_scene)
    np.testing.assert_array_equal(moved.frames, planes.frames[:3])
    pts_scene = range_to_points(planes.range_m[0], planes.K, planes.T_world_cam[0])
    pts_world = range_to_points(moved.range_m[0], moved.K, moved.T_world_cam[0])
    np.testing.assert_allclose(pts_world, pts_scene @ T_world_scene[:3, :3].T + T_world_scene[:3, 3], atol=1e-9)
