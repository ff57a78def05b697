"""Planar obstacle geometry for the planners: validated polygons, inflation, visibility.

Conventions
-----------
- Points are metres in the world frame, arrays of shape (N, 2).
- An obstacle boundary is a *ring*: a (K, 2) vertex array without the repeated
  closing vertex, oriented so that the obstacle material lies to the **left** of
  each directed edge ``V[i] -> V[i+1]``. Outer boundaries are therefore
  counter-clockwise and holes clockwise (shapely's ``orient(sign=1)``).
- Obstacles are closed sets whose *interior* is forbidden: a path may touch or
  run along a boundary (shortest paths graze corners) but never enter the
  interior.

Predicates and tolerance
------------------------
Every predicate is a signed distance, not a raw cross product: a point is "on"
a line when its distance to it is at most ``tol`` metres, and a direction is
"along" an edge when the sine of the angle between them is at most
``ANGLE_TOL``. ``tol`` defaults to ``1e-9`` times the map's extent (at least
``1e-9`` m), far below any physical dimension and far above float rounding of
the coordinates. The segment ``p -> q`` is refused exactly when

1. it properly crosses an edge (each segment has an endpoint strictly, i.e. by
   more than ``tol``, on either side of the other's line), or
2. it touches a vertex ``a`` (within ``tol``) and, on either side of the
   contact, its direction points strictly into the material wedge at ``a``, or
3. an endpoint lies on an edge's relative interior and the segment leaves it
   strictly into the material side.

Without a proper crossing, the segment splits at its contact points into
pieces that lie wholly inside or wholly outside each obstacle, and each piece's
side is decided locally at its contacts by (2) and (3); the test is therefore
exact up to ``tol``. It is vectorised over (segment, edge) pairs; candidate
pairs are the edges of the polygons that a shapely ``STRtree`` (GEOS
``intersects``) finds touching or crossing the segment. A polygon the segment
does not reach cannot block it, and one it reaches within rounding is
reported by GEOS because the segment then meets its edges; the decision itself
is always made by the predicates above.

Inflation
---------
A disc robot of radius ``r`` among polygons equals a point robot among their
Minkowski sums with the disc. :func:`inflate` offsets each polygon with
shapely's ``buffer`` and merges those that then touch or overlap
(``unary_union``). ``join="mitre"`` keeps sharp corners (a superset of the
exact rounded sum; with ``mitre_limit >= 1`` a clipped mitre still contains the
disc around the corner). ``join="round"`` approximates each arc by chords whose
vertices lie on the buffer circle; a chord of angle ``theta = pi / (2 *
quad_segs)`` comes within ``r' cos(theta / 2)`` of the corner, so the buffer
distance is enlarged to ``r' = r / cos(theta / 2)``: the polygon then contains
the true disc-swept region (conservative).

Outer boundary
--------------
An optional outer boundary polygon (a room's walls; free space inside it) is
modelled as one more obstacle, its *wall*: a frame box around the boundary and
every obstacle, minus the boundary polygon (:func:`boundary_wall`). The wall is
a polygon whose hole is the room, so its hole ring is oriented with the
material (outside the room) to the left, inflating it by the robot radius
shrinks the room by the same radius (conservatively, as for the obstacles),
obstacles touching the wall merge with it, and the room's reflex
(inward-pointing) vertices are convex corners of the wall: exactly the
vertices a shortest path bends at. The frame box's own corners are never
reachable from inside and are not planning nodes (:func:`frame_vertices`).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import shapely
from numpy.typing import ArrayLike, NDArray
from shapely.geometry import MultiPolygon, Polygon
from shapely.geometry.polygon import orient

from calgraph.estimation.errors import InputError

__all__ = [
    "ANGLE_TOL",
    "boundary_wall",
    "coincident",
    "frame_vertices",
    "as_polygon",
    "as_polygons",
    "inflate",
    "ObstacleMap",
    "segments_blocked",
    "rings_of",
    "ring_topology",
    "convex_corners",
    "default_tol",
    "strictly_inside",
    "tangency",
    "edges_of_groups",
]

FloatArray = NDArray[np.float64]

#: sine of the angle below which two directions count as parallel
ANGLE_TOL = 1e-9


def as_polygon(obj: Any, *, field: str = "obstacle", path: str | None = None) -> Polygon:
    """A validated, oriented shapely polygon from a shapely Polygon or a (K, 2) vertex list.

    Raises :class:`InputError` naming ``field`` (and ``path``) for non-finite
    coordinates, fewer than 3 distinct vertices, zero area or a
    self-intersecting boundary.
    """
    if isinstance(obj, Polygon):
        poly = obj
        coords = np.asarray(poly.exterior.coords, dtype=float) if not poly.is_empty else np.zeros((0, 2))
    else:
        try:
            coords = np.asarray(obj, dtype=float)
        except (TypeError, ValueError) as exc:
            raise InputError(f"expected a list of [x, y] vertices ({exc})", path=path, field=field) from None
        if coords.ndim != 2 or coords.shape[1] != 2:
            raise InputError(f"expected vertices of shape (K, 2), got {coords.shape}", path=path, field=field)
        poly = None
    if coords.size and not np.all(np.isfinite(coords)):
        raise InputError("vertex coordinates must be finite (found NaN or inf)", path=path, field=field)
    if poly is None:
        if len(coords) >= 2 and np.allclose(coords[0], coords[-1]):
            coords = coords[:-1]
        if len(np.unique(coords, axis=0)) < 3:
            raise InputError(f"a polygon needs at least 3 distinct vertices, got {len(coords)}", path=path, field=field)
        poly = Polygon(coords)
    flat = np.asarray(poly.exterior.coords, dtype=float) if not poly.is_empty else np.zeros((0, 2))
    if len(flat) < 3 or np.linalg.matrix_rank(flat - flat.mean(0), tol=1e-12 * max(1.0, np.abs(flat).max())) < 2:
        raise InputError("polygon has zero area (its vertices are collinear)", path=path, field=field)
    if not poly.is_valid:
        raise InputError(
            f"polygon is not simple ({shapely.is_valid_reason(poly)}); expected a simple polygon",
            path=path,
            field=field,
        )
    if poly.area <= 0.0:
        raise InputError("polygon has zero area", path=path, field=field)
    return orient(poly, sign=1.0)


def as_polygons(obstacles: Any, *, path: str | None = None, field: str = "obstacles") -> list[Polygon]:
    """Validated polygons from a shapely (Multi)Polygon, or a list of polygons / vertex lists."""
    if isinstance(obstacles, MultiPolygon):
        items: Sequence[Any] = list(obstacles.geoms)
    elif isinstance(obstacles, Polygon):
        items = [obstacles]
    else:
        items = list(obstacles)
    out: list[Polygon] = []
    for i, item in enumerate(items):
        if isinstance(item, MultiPolygon):
            out.extend(as_polygon(g, field=f"{field}[{i}]", path=path) for g in item.geoms)
        else:
            out.append(as_polygon(item, field=f"{field}[{i}]", path=path))
    return out


def inflate(
    polygons: Iterable[Polygon],
    radius_m: float,
    *,
    join: str = "mitre",
    quad_segs: int = 8,
    mitre_limit: float = 5.0,
) -> list[Polygon]:
    """Minkowski-expand polygons by a disc of ``radius_m`` and merge those that then touch or overlap.

    Returns oriented polygons (outer ring counter-clockwise, holes clockwise).
    The result contains the exact disc-swept region for both joins (see the
    module docstring). ``radius_m == 0`` only merges.
    """
    if not math.isfinite(radius_m) or radius_m < 0:
        raise InputError(f"robot radius must be finite and >= 0, got {radius_m}", field="robot_radius")
    if join not in ("mitre", "round"):
        raise InputError(f"join must be 'mitre' or 'round', got {join!r}", field="join")
    if mitre_limit < 1.0:
        raise InputError(f"mitre_limit must be >= 1 to stay conservative, got {mitre_limit}", field="mitre_limit")
    polys = list(polygons)
    if radius_m > 0:
        if join == "round":
            theta = math.pi / (2 * quad_segs)
            r = radius_m / math.cos(theta / 2)
            polys = [p.buffer(r, quad_segs=quad_segs, join_style="round") for p in polys]
        else:
            polys = [p.buffer(radius_m, join_style="mitre", mitre_limit=mitre_limit) for p in polys]
    merged = shapely.unary_union(polys) if polys else Polygon()
    geoms = list(merged.geoms) if isinstance(merged, MultiPolygon) else ([merged] if not merged.is_empty else [])
    return [orient(g, sign=1.0) for g in geoms]


def boundary_wall(boundary: Polygon, obstacles: Iterable[Polygon] = (), radius_m: float = 0.0) -> list[Polygon]:
    """The material outside ``boundary``: a frame box around it and ``obstacles``, minus ``boundary``.

    The box is padded by a quarter of the extent plus ``radius_m`` so that
    every obstacle lies strictly inside it and its inflation stays clear of
    the room. Returns the wall (the frame with the room as its hole) first,
    then one island per hole of ``boundary`` (a shapely Polygon with holes).
    Not inflated (pass them to :func:`inflate` with the obstacles).
    """
    geoms = [boundary, *obstacles]
    lo = np.min([g.bounds[:2] for g in geoms], axis=0)
    hi = np.max([g.bounds[2:] for g in geoms], axis=0)
    pad = 0.25 * float(np.max(hi - lo)) + radius_m + 1e-9
    frame = shapely.box(lo[0] - pad, lo[1] - pad, hi[0] + pad, hi[1] + pad)
    walls = [frame.difference(Polygon(boundary.exterior)), *(Polygon(h) for h in boundary.interiors)]
    return [orient(w, sign=1.0) for w in walls]


def frame_vertices(V: FloatArray, boundary: Polygon | None, radius_m: float = 0.0) -> NDArray[np.bool_]:
    """(N,) True for the vertices of ``V`` (N, 2) on the wall's frame box (see :func:`boundary_wall`).

    They are farther than ``radius_m`` plus half the frame's padding from the
    boundary, where no vertex of the room or of an obstacle inside it can be.
    All False without a boundary.
    """
    if boundary is None or len(V) == 0:
        return np.zeros(len(V), dtype=bool)
    lo, hi = np.asarray(boundary.bounds[:2]), np.asarray(boundary.bounds[2:])
    far = 0.1 * float(np.max(hi - lo)) + radius_m
    return np.asarray(shapely.distance(boundary, shapely.points(V)) > far)


def coincident(V: FloatArray, p: ArrayLike, tol: float) -> NDArray[np.bool_]:
    """(N,) True where the points ``V`` (N, 2) lie within ``tol`` metres of ``p`` (2,): one place for the planners."""
    q = np.asarray(p, dtype=float)
    return np.asarray(np.hypot(V[:, 0] - q[0], V[:, 1] - q[1]) <= tol) if len(V) else np.zeros(0, dtype=bool)


def rings_of(polygons: Iterable[Polygon]) -> list[FloatArray]:
    """The boundary rings of oriented polygons (material to the left), closing vertex dropped.

    Consecutive duplicate vertices are removed.
    """
    rings = []
    for p in polygons:
        p = orient(p, sign=1.0)
        for ring in [p.exterior, *p.interiors]:
            c = np.asarray(ring.coords, dtype=float)[:-1]
            keep = np.any(np.abs(c - np.roll(c, 1, axis=0)) > 0, axis=1)
            c = c[keep]
            if len(c) >= 3:
                rings.append(c)
    return rings


def ring_topology(
    rings: Sequence[FloatArray],
) -> tuple[FloatArray, NDArray[np.intp], NDArray[np.intp], NDArray[np.intp]]:
    """Stack rings into one vertex array with ring-neighbour indices.

    Parameters
    ----------
    rings
        (K_r, 2) vertex arrays (see :func:`rings_of`).

    Returns
    -------
    ``V`` (N, 2) all vertices, ring after ring; ``nxt``, ``prv`` (N,) the index
    of each vertex's successor and predecessor on its ring (vertex ``i``
    starts edge ``i -> nxt[i]``); ``ring`` (N,) the ring of each vertex.
    """
    if not rings:
        empty = np.zeros(0, dtype=np.intp)
        return np.zeros((0, 2)), empty, empty, empty
    V = np.vstack(rings)
    sizes = np.array([len(r) for r in rings])
    starts = np.cumsum(np.r_[0, sizes[:-1]])
    ring = np.repeat(np.arange(len(rings)), sizes)
    local = np.arange(len(V)) - starts[ring]
    nxt = starts[ring] + (local + 1) % sizes[ring]
    prv = starts[ring] + (local - 1) % sizes[ring]
    return V, nxt, prv, ring


def convex_corners(V: FloatArray, nxt: NDArray[np.intp], prv: NDArray[np.intp]) -> NDArray[np.bool_]:
    """(N,) True where the obstacle corner at vertex ``V[i]`` is convex (free-space angle above 180 degrees).

    The sine of the turn from edge ``V[i] -> V[nxt[i]]`` to ``V[i] -> V[prv[i]]``
    must exceed ``ANGLE_TOL`` (material to the left of each edge).
    """
    e = V[nxt] - V
    g = V[prv] - V
    ne = np.hypot(e[:, 0], e[:, 1])
    ng = np.hypot(g[:, 0], g[:, 1])
    return _cross(e[:, 0], e[:, 1], g[:, 0], g[:, 1]) / np.maximum(ne * ng, 1e-300) > ANGLE_TOL


def default_tol(V: FloatArray) -> float:
    """The default distance tolerance, metres: ``1e-9`` times the extent of the vertices ``V`` (N, 2), at least 1e-9."""
    extent = float(np.ptp(V, axis=0).max()) if len(V) else 1.0
    return 1e-9 * max(1.0, extent)


def strictly_inside(polygon: Any, x: float, y: float, tol: float) -> bool:
    """True when the point ``(x, y)`` lies in the interior of ``polygon`` by more than ``tol`` metres.

    ``polygon`` is a shapely (Multi)Polygon; its boundary counts as free.
    """
    if not bool(shapely.contains_xy(polygon, x, y)):
        return False
    return bool(polygon.boundary.distance(shapely.points(x, y)) > tol)


def edges_of_groups(ptr: NDArray[np.intp], groups: NDArray[np.intp]) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
    """Expand group ids into the positions of their members in a CSR layout.

    Parameters
    ----------
    ptr
        (G + 1,) CSR pointer: group ``i`` holds positions ``ptr[i]:ptr[i + 1]``.
    groups
        (M,) group ids (e.g. the polygon of each (segment, polygon) candidate pair).

    Returns
    -------
    ``counts`` (M,) members per entry of ``groups`` and ``positions``
    (counts.sum(),) the member positions, entry after entry (use
    ``np.repeat(x, counts)`` to expand per-entry data alongside).
    """
    counts = ptr[groups + 1] - ptr[groups]
    first = np.repeat(ptr[groups] - np.cumsum(counts) + counts, counts)
    return counts, first + np.arange(counts.sum())


def _cross(ax: FloatArray, ay: FloatArray, bx: FloatArray, by: FloatArray) -> FloatArray:
    return ax * by - ay * bx


def tangency(d: FloatArray, a: FloatArray, b: FloatArray, tol: float) -> NDArray[np.bool_]:
    """(M,) Tangency test: the line along ``d[k]`` through a vertex keeps both of its ring neighbours on one side.

    Parameters
    ----------
    d
        (M, 2) direction of the line through the vertex (any length; zero allowed).
    a, b
        (M, 2) or (2,) offsets of the vertex's successor and predecessor on its ring from the vertex, metres.
    tol
        Distance tolerance, metres: a neighbour within ``tol`` of the line counts for either side.

    Returns
    -------
    (M,) bool, False where the line separates the two neighbours (it cuts into the obstacle at the vertex).
    This is the exact form of Theorem 1 of Alexopoulos & Griffin (1992), see :mod:`calgraph.planning.vstar`.
    """
    L = np.hypot(d[:, 0], d[:, 1])
    L = np.where(L > 0, L, 1.0)
    ux, uy = d[:, 0] / L, d[:, 1] / L
    sa = _cross(ux, uy, a[..., 0], a[..., 1])
    sb = _cross(ux, uy, b[..., 0], b[..., 1])
    return ~(((sa > tol) & (sb < -tol)) | ((sa < -tol) & (sb > tol)))


def segments_blocked(
    P: FloatArray, Q: FloatArray, A: FloatArray, B: FloatArray, Z: FloatArray, tol: float
) -> NDArray[np.bool_]:
    """Pairwise test: does segment ``P[k] -> Q[k]`` enter the material next to edge ``A[k] -> B[k]``?

    Parameters
    ----------
    P, Q
        (K, 2) segment endpoints.
    A, B
        (K, 2) edge endpoints (material to the left of ``A -> B``).
    Z
        (K, 2) the vertex before ``A`` on its ring (so the material wedge at
        ``A`` runs counter-clockwise from ``B - A`` to ``Z - A``).
    tol
        Distance tolerance, metres.

    Returns
    -------
    (K,) bool: True where the pair proves the segment crosses an interior
    (proper crossing, entering the wedge at ``A``, or leaving an endpoint that
    lies inside edge ``A B`` into the material). A segment is blocked iff any
    of its pairs over all edges is True. Zero-length segments are never blocked.
    """
    dx = Q[:, 0] - P[:, 0]
    dy = Q[:, 1] - P[:, 1]
    L = np.hypot(dx, dy)
    ok = L > 0
    Ls = np.where(ok, L, 1.0)
    ux, uy = dx / Ls, dy / Ls
    ex = B[:, 0] - A[:, 0]
    ey = B[:, 1] - A[:, 1]
    Le = np.hypot(ex, ey)
    Le = np.where(Le > 0, Le, 1.0)
    fx, fy = ex / Le, ey / Le
    # signed distances of A, B from line PQ and of P, Q from line AB
    apx, apy = A[:, 0] - P[:, 0], A[:, 1] - P[:, 1]
    bpx, bpy = B[:, 0] - P[:, 0], B[:, 1] - P[:, 1]
    o1 = _cross(ux, uy, apx, apy)
    o2 = _cross(ux, uy, bpx, bpy)
    o3 = _cross(fx, fy, -apx, -apy)  # P relative to A
    qax, qay = Q[:, 0] - A[:, 0], Q[:, 1] - A[:, 1]
    o4 = _cross(fx, fy, qax, qay)
    proper = (((o1 > tol) & (o2 < -tol)) | ((o1 < -tol) & (o2 > tol))) & (
        ((o3 > tol) & (o4 < -tol)) | ((o3 < -tol) & (o4 > tol))
    )
    # contact of vertex A with the segment
    s = (apx * ux + apy * uy) / Ls  # parameter of A along PQ in [0, 1]
    ts = tol / Ls
    on = np.abs(o1) <= tol
    fwd = on & (s >= -ts) & (s < 1 - ts)  # the piece after A (direction +u) exists
    bwd = on & (s > ts) & (s <= 1 + ts)  # the piece before A (direction -u) exists
    zx = Z[:, 0] - A[:, 0]
    zy = Z[:, 1] - A[:, 1]
    Lz = np.hypot(zx, zy)
    Lz = np.where(Lz > 0, Lz, 1.0)
    gx, gy = zx / Lz, zy / Lz
    corner = _cross(fx, fy, gx, gy)  # > 0: convex corner of the obstacle
    straight_dot = fx * gx + fy * gy

    def in_wedge(vx: FloatArray, vy: FloatArray) -> NDArray[np.bool_]:
        c1 = _cross(fx, fy, vx, vy)  # v left of the outgoing edge
        c2 = _cross(vx, vy, gx, gy)  # v right of the reversed incoming edge
        convex = (c1 > ANGLE_TOL) & (c2 > ANGLE_TOL)
        # reflex corner: inside unless v lies in the closed free wedge from g to f
        free = (_cross(gx, gy, vx, vy) >= -ANGLE_TOL) & (_cross(vx, vy, fx, fy) >= -ANGLE_TOL)
        reflex = ~free
        straight = c1 > ANGLE_TOL
        is_convex = corner > ANGLE_TOL
        is_reflex = corner < -ANGLE_TOL
        is_straight = ~is_convex & ~is_reflex & (straight_dot < 0)
        # a degenerate spike (incoming edge folds back onto the outgoing one) has an empty wedge
        return np.where(is_convex, convex, np.where(is_reflex, reflex, is_straight & straight))

    wedge = (fwd & in_wedge(ux, uy)) | (bwd & in_wedge(-ux, -uy))
    # an endpoint inside edge AB (not at its vertices), leaving into the material
    tp = -(apx * fx + apy * fy) / Le  # parameter of P along AB
    tq = (qax * fx + qay * fy) / Le
    te = tol / Le
    p_on = (np.abs(o3) <= tol) & (tp > te) & (tp < 1 - te)
    q_on = (np.abs(o4) <= tol) & (tq > te) & (tq < 1 - te)
    side = _cross(fx, fy, ux, uy)
    leave = (p_on & (side > ANGLE_TOL)) | (q_on & (-side > ANGLE_TOL))
    return ok & (proper | wedge | leave)


@dataclass
class ObstacleMap:
    """Precomputed per-map structure for fast visibility tests among static obstacles.

    Build it with :meth:`from_polygons`. Arrays (N = number of vertices over all
    rings; vertex ``i`` starts edge ``i``):

    - ``V`` (N, 2) vertices, ``nxt``/``prv`` (N,) indices of ring neighbours,
      ``ring`` (N,) ring id;
    - ``convex`` (N,) True where the obstacle corner is convex (the free-space
      angle exceeds 180 degrees): the only vertices a shortest path bends at;
    - ``frame`` (N,) True for the corners of a boundary wall's frame box
      (:func:`boundary_wall`), which are no planning nodes (all False without
      a boundary); ``boundary`` the (not inflated) boundary polygon or None.
    """

    polygons: list[Polygon]
    V: FloatArray
    nxt: NDArray[np.intp]
    prv: NDArray[np.intp]
    ring: NDArray[np.intp]
    convex: NDArray[np.bool_]
    tol: float
    tree: Any = field(repr=False)
    union: Any = field(repr=False)
    poly_edges: NDArray[np.intp] = field(repr=False, default_factory=lambda: np.zeros(0, dtype=np.intp))
    poly_edge_ptr: NDArray[np.intp] = field(repr=False, default_factory=lambda: np.zeros(1, dtype=np.intp))
    n_tests: int = 0
    frame: NDArray[np.bool_] = field(default_factory=lambda: np.zeros(0, dtype=bool))
    boundary: Polygon | None = None

    @classmethod
    def from_polygons(
        cls,
        polygons: Iterable[Polygon],
        tol: float | None = None,
        *,
        boundary: Polygon | None = None,
        radius_m: float = 0.0,
    ) -> ObstacleMap:
        """Index oriented polygons (call :func:`inflate` first to merge overlapping ones).

        With an outer ``boundary`` the polygons include its inflated wall
        (:func:`boundary_wall`, grown by ``radius_m``); its frame corners are
        flagged in ``frame``.
        """
        polys = [orient(p, sign=1.0) for p in polygons]
        rings, ring_poly = [], []
        for k, p in enumerate(polys):
            for r in rings_of([p]):
                rings.append(r)
                ring_poly.append(k)
        V, nxt, prv, ring = ring_topology(rings)
        if tol is None:
            tol = default_tol(V)
        convex = convex_corners(V, nxt, prv)
        # polygon-level index: STRtree over polygons, and each polygon's edges (CSR)
        poly_of_vertex = np.asarray(ring_poly, dtype=np.intp)[ring] if len(V) else np.zeros(0, dtype=np.intp)
        poly_edges = np.argsort(poly_of_vertex, kind="stable").astype(np.intp)
        poly_edge_ptr = np.searchsorted(poly_of_vertex[poly_edges], np.arange(len(polys) + 1)).astype(np.intp)
        tree = shapely.STRtree(polys)
        union = shapely.unary_union(polys) if polys else Polygon()
        shapely.prepare(union)
        return cls(
            polys,
            V,
            nxt.astype(np.intp),
            prv.astype(np.intp),
            ring.astype(np.intp),
            convex,
            float(tol),
            tree,
            union,
            poly_edges,
            poly_edge_ptr,
            frame=frame_vertices(V, boundary, radius_m),
            boundary=boundary,
        )

    @property
    def n_vertices(self) -> int:
        return len(self.V)

    @property
    def nodes(self) -> NDArray[np.intp]:
        """Indices of the vertices the planners may use as nodes (all but the frame corners)."""
        return np.flatnonzero(~self.frame) if len(self.frame) == len(self.V) else np.arange(len(self.V))

    def wall(self) -> Polygon | None:
        """The inflated boundary wall (the polygon holding the frame corners), or None without a boundary."""
        if not self.frame.any():
            return None
        corner = shapely.points(*self.V[int(np.argmax(self.frame))])
        return next((p for p in self.polygons if p.covers(corner)), None)

    def outside_boundary(self, point: ArrayLike) -> bool:
        """True when ``point`` (2,) lies outside the (not inflated) boundary polygon by more than ``tol``."""
        if self.boundary is None:
            return False
        x, y = np.asarray(point, dtype=float)
        return bool(self.boundary.distance(shapely.points(x, y)) > self.tol)

    def inside(self, point: ArrayLike) -> bool:
        """True when ``point`` (2,) lies in the interior of an obstacle (its boundary counts as free)."""
        x, y = np.asarray(point, dtype=float)
        if self.union.is_empty:
            return False
        return strictly_inside(self.union, x, y, self.tol)

    def blocked(self, P: ArrayLike, Q: ArrayLike) -> NDArray[np.bool_]:
        """(M,) True where segment ``P[k] -> Q[k]`` crosses an obstacle interior (``P``, ``Q`` (M, 2)).

        The endpoints must be free (outside every interior or on a boundary),
        as every node of a planner is.
        """
        P = np.atleast_2d(np.asarray(P, dtype=float))
        Q = np.atleast_2d(np.asarray(Q, dtype=float))
        M = len(P)
        self.n_tests += M
        out = np.zeros(M, dtype=bool)
        if M == 0 or len(self.V) == 0:
            return out
        # Candidate pairs: edges that GEOS finds touching or crossing the segment. A pair missed
        # here is an edge the segment does not reach, which cannot block it (module docstring).
        nonzero = np.any(P != Q, axis=1)
        sel = np.flatnonzero(nonzero)
        if len(sel) == 0:
            return out
        lines = shapely.linestrings(np.stack([P[sel], Q[sel]], axis=1))
        seg_local, poly_idx = self.tree.query(lines, predicate="intersects")
        if len(seg_local) == 0:
            return out
        # expand (segment, polygon) pairs to (segment, edge of that polygon) pairs
        counts, positions = edges_of_groups(self.poly_edge_ptr, poly_idx)
        seg_idx = np.repeat(sel[seg_local], counts)
        edge_idx = self.poly_edges[positions]
        if len(seg_idx) == 0:
            return out
        hit = segments_blocked(
            P[seg_idx], Q[seg_idx], self.V[edge_idx], self.V[self.nxt[edge_idx]], self.V[self.prv[edge_idx]], self.tol
        )
        out[np.unique(seg_idx[hit])] = True
        return out

    def visible(self, p: ArrayLike, targets: ArrayLike) -> NDArray[np.bool_]:
        """(M,) True where the segment from ``p`` (2,) to ``targets[k]`` (M, 2) stays in free space."""
        T = np.atleast_2d(np.asarray(targets, dtype=float))
        P = np.broadcast_to(np.asarray(p, dtype=float), T.shape)
        return ~self.blocked(P, T)

    def tangent(self, p: ArrayLike, idx: NDArray[np.intp]) -> NDArray[np.bool_]:
        """(M,) Tangency test: both ring neighbours of vertex ``idx[k]`` lie on one side of the line ``p``-vertex.

        A neighbour on the line (within ``tol``) is compatible with either side.
        This is the exact form of the paper's Theorem 1: a shortest path can
        only pass through, or bend at, a vertex whose line of approach
        supports the obstacle locally there.
        """
        p = np.asarray(p, dtype=float)
        v = self.V[idx]
        return tangency(v - p, self.V[self.nxt[idx]] - v, self.V[self.prv[idx]] - v, self.tol)

    def tangent_from(self, u: int, targets: FloatArray) -> NDArray[np.bool_]:
        """(M,) Tangency at the departure end: the segment from vertex ``u`` to ``targets[k]`` (M, 2)
        keeps both ring neighbours of ``u`` on one side (a neighbour on the line counts for either side).
        """
        p = self.V[u]
        return tangency(targets - p, self.V[self.nxt[u]] - p, self.V[self.prv[u]] - p, self.tol)
