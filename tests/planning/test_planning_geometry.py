"""Geometry: polygon validation, conservative inflation, visibility against GEOS."""

from __future__ import annotations

import math

import numpy as np
import pytest
import shapely
from shapely.geometry import LineString, Point, Polygon

from calgraph.datasets.planning_synth import random_map
from calgraph.estimation.errors import InputError
from calgraph.planning.geometry import ObstacleMap, as_polygon, inflate


def test_orientation_is_normalised_to_counter_clockwise():
    cw = [[0, 0], [0, 1], [1, 1], [1, 0]]
    p = as_polygon(cw)
    assert p.exterior.is_ccw
    assert p.area == pytest.approx(1.0)


@pytest.mark.parametrize(
    "verts, words",
    [
        ([[0, 0], [1, 1], [1, 0], [0, 1]], "not simple"),  # bow-tie
        ([[0, 0], [1, 0], [float("nan"), 1]], "finite"),
        ([[0, 0], [1, 0]], "at least 3"),
        ([[0, 0], [1, 0], [2, 0]], "zero area"),
    ],
)
def test_bad_polygons_are_named_errors(verts, words):
    with pytest.raises(InputError) as exc:
        as_polygon(verts, field="obstacles[3]", path="map.json")
    assert words in str(exc.value)
    assert "obstacles[3]" in str(exc.value) and "map.json" in str(exc.value)


@pytest.mark.parametrize("join", ["mitre", "round"])
def test_inflation_contains_the_disc_swept_region(join):
    """Every point at distance exactly r from the polygon (its vertices' circles, its edges' offsets) is covered."""
    poly = as_polygon([[0, 0], [4, 0], [4, 3], [2, 1], [0, 3]])  # non-convex
    r = 0.7
    grown = inflate([poly], r, join=join, quad_segs=4)
    assert len(grown) == 1
    g = grown[0].buffer(1e-9)
    ang = np.linspace(0, 2 * np.pi, 721)
    V = np.asarray(poly.exterior.coords)[:-1]
    pts = (V[:, None, :] + r * np.stack([np.cos(ang), np.sin(ang)], -1)[None]).reshape(-1, 2)
    covered = shapely.covers(g, shapely.points(pts))
    assert covered.all()
    # and no more than the exact sum with the enlarged radius (round) or the mitre limit (mitre)
    r_out = r / math.cos(math.pi / 16) if join == "round" else 5.0 * r
    assert poly.buffer(r_out + 1e-6, quad_segs=512).covers(grown[0])


def test_inflation_merges_obstacles_that_then_overlap():
    a = as_polygon([[0, 0], [1, 0], [1, 1], [0, 1]])
    b = as_polygon([[1.5, 0], [2.5, 0], [2.5, 1], [1.5, 1]])
    assert len(inflate([a, b], 0.2)) == 2
    merged = inflate([a, b], 0.3)
    assert len(merged) == 1
    assert merged[0].contains(Point(1.25, 0.5))


def test_visibility_matches_geos_on_random_generic_segments():
    d = random_map(15, seed=3, extent_m=30.0)
    polys = [as_polygon(o) for o in d["obstacles"]]
    om = ObstacleMap.from_polygons(inflate(polys, 0.0))
    rng = np.random.default_rng(7)
    union = shapely.unary_union(polys)
    pts = rng.uniform(0, 30, size=(8000, 2))
    pts = pts[~shapely.contains_xy(union, pts[:, 0], pts[:, 1])]  # planner nodes are free points
    P, Q = pts[:3000], pts[3000:6000]
    lines = shapely.linestrings(np.stack([P, Q], axis=1))
    # GEOS: the segment's interior meets the obstacles' interior
    geos = shapely.relate_pattern(lines, union, "T********")
    mine = om.blocked(P, Q)
    assert geos.sum() > 500 and (~geos).sum() > 500
    np.testing.assert_array_equal(mine, geos)


def _square(x0, y0, s=1.0):
    return as_polygon([[x0, y0], [x0 + s, y0], [x0 + s, y0 + s], [x0, y0 + s]])


@pytest.mark.parametrize(
    "p, q, blocked",
    [
        ((-1, 0), (2, 0), False),  # along the bottom edge
        ((-1, -1), (2, 2), True),  # through the diagonal
        ((-1, 1), (1, -1), False),  # touches the corner (0, 0) from outside
        ((0, 0), (1, 1), True),  # vertex to vertex through the interior
        ((0, 0), (1, 0), False),  # the edge itself
        ((0.5, 0), (0.5, -2), False),  # leaves an edge point outwards
        ((0.5, 0), (0.5, 2), True),  # leaves an edge point inwards
        ((-1, 0.5), (-0.1, 0.5), False),  # stops short
        ((-1, 0.5), (0, 0.5), False),  # ends on the boundary
    ],
)
def test_grazing_is_allowed_crossing_is_not(p, q, blocked):
    om = ObstacleMap.from_polygons([_square(0, 0)])
    assert bool(om.blocked(np.array([p], float), np.array([q], float))[0]) is blocked
    # and GEOS agrees
    geos = LineString([p, q]).relate_pattern(_square(0, 0), "T********")
    assert geos is blocked


def test_touching_corners_leave_a_passage():
    a, b = _square(0, 0), _square(1, 1)
    grown = inflate([a, b], 0.0)
    om = ObstacleMap.from_polygons(grown)
    assert not om.blocked(np.array([[0.0, 2.0]]), np.array([[2.0, 0.0]]))[0]
    assert om.blocked(np.array([[0.0, 0.0]]), np.array([[2.0, 2.0]]))[0]


def test_inside_counts_the_boundary_as_free():
    om = ObstacleMap.from_polygons([_square(0, 0)])
    assert om.inside([0.5, 0.5]) and not om.inside([1.0, 0.5]) and not om.inside([2.0, 0.5])
    assert Polygon(om.polygons[0]).area == pytest.approx(1.0)
