"""The columnar pose-graph model (issue 16.4): a graph read from a file holds its edges and poses as
arrays, behaves exactly as the list of :class:`Edge` and dict of poses it replaces, and solves to the
same numbers as the same graph rebuilt from plain Python objects."""

from __future__ import annotations

import numpy as np
import pytest

from calgraph.datasets.posegraph_io import read_g2o, read_posegraph, write_g2o
from calgraph.estimation.errors import InputError
from calgraph.estimation.posegraph.graph import Edge, EdgeArrays, EdgeList, PoseGraph, PoseMap, validate


def _chain_g2o(n: int, rng: np.random.Generator, *, shared: bool) -> str:
    """A 2-D chain with loop closures; information one of two matrices that differ only in the sign of a
    zero (``shared``), or random per edge."""
    out = [f"VERTEX_SE2 {v} {rng.normal()!r} {rng.normal()!r} {rng.uniform(-3, 3)!r}" for v in range(n)]
    pairs = [(v, v + 1) for v in range(n - 1)] + [(v, v - 5) for v in range(7, n, 9)]
    for a, b in pairs:
        z = rng.normal(size=3)
        if shared:
            w = [100.0, 0.0, 0.0, 100.0, 0.0, 400.0] if (a + b) % 3 else [100.0, -0.0, 0.0, 100.0, 0.0, 400.0]
        else:
            L = np.tril(rng.normal(size=(3, 3))) + 3 * np.eye(3)
            w = (L @ L.T)[np.triu_indices(3)].tolist()
        out.append(f"EDGE_SE2 {a} {b} {' '.join(map(repr, z.tolist()))} {' '.join(map(repr, w))}")
    return "\n".join(out) + "\n"


@pytest.fixture(params=[True, False], ids=["shared_information", "distinct_information"])
def graph_file(tmp_path, request):
    p = tmp_path / "g.g2o"
    p.write_text(_chain_g2o(300, np.random.default_rng(11), shared=request.param))
    return p


def _plain(g: PoseGraph) -> PoseGraph:
    """The same graph as plain Python objects (a list of Edge, a dict of poses), the representation before."""
    return PoseGraph(g.dim, dict(g.poses), list(g.edges), set(g.fixed))


def test_read_keeps_columns_and_they_agree_with_the_objects(graph_file):
    g = read_g2o(graph_file)
    assert isinstance(g.edges, EdgeList) and g.edges.columnar
    assert isinstance(g.poses, PoseMap) and g.poses.columnar
    E = g.edge_arrays()
    ids, P = g.pose_arrays()
    assert len(E) == len(g.edges) and len(ids) == len(g.poses) == 300
    # one edge by index: made on its own, the columns stay
    e7 = g.edges[7]
    assert g.edges.columnar and (e7.i, e7.j, e7.line) == (int(E.i[7]), int(E.j[7]), int(E.line[7]))
    assert g.edges[-1].line == int(E.line[-1])
    with pytest.raises(IndexError):
        g.edges[len(E)]
    assert list(g.poses) == ids.tolist() and g.poses.columnar  # iterating the ids keeps the columns
    # every edge and pose against the columns, read from the file's text independently
    text = [ln.split() for ln in graph_file.read_text().splitlines()]
    edge_rows = [t for t in text if t[0] == "EDGE_SE2"]
    edges = list(g.edges)
    assert not g.edges.columnar
    for e, t, r in zip(edges, edge_rows, range(len(edges)), strict=True):
        assert (e.i, e.j) == (int(t[1]), int(t[2]))
        assert e.measurement.tolist() == [float(x) for x in t[3:6]]
        W = np.zeros((3, 3))
        W[np.triu_indices(3)] = [float(x) for x in t[6:]]
        np.testing.assert_array_equal(e.information, W + np.triu(W, 1).T)
        np.testing.assert_array_equal(E.information_per_edge()[r], e.information)
    for v, pose in g.poses.items():
        t = text[v]
        assert pose.tolist() == [float(x) for x in t[2:5]]
    # the columns made from the objects are the stored ones
    F = g.edge_arrays()
    for name in ("i", "j", "measurement", "line"):
        np.testing.assert_array_equal(getattr(F, name), getattr(E, name))
    np.testing.assert_array_equal(F.information_per_edge(), E.information_per_edge())


def test_writes_through_an_edge_reach_the_graph_and_shared_matrices_are_read_only(tmp_path):
    p = tmp_path / "s.g2o"
    p.write_text(_chain_g2o(300, np.random.default_rng(2), shared=True))
    g = read_g2o(p)
    assert len(g.edge_arrays().information) == 2  # two distinct matrices for 300+ edges
    g.edges[3].measurement[0] = 42.0  # a view of the column, as before
    assert g.edges[3].measurement[0] == 42.0
    e = list(g.edges)[3]
    assert e.measurement[0] == 42.0
    with pytest.raises(ValueError, match="read-only"):
        e.information[0, 0] = 1.0
    g.edges[3] = Edge(e.i, e.j, e.measurement, np.eye(3), ("huber", 1.0), e.line)  # a list from now on
    assert g.edges[3].kernel == ("huber", 1.0)
    g.poses[0] = np.array([1.0, 2.0, 3.0])
    assert not g.poses.columnar and g.poses[0].tolist() == [1.0, 2.0, 3.0] and 0 in g.poses


def test_round_trip_is_bit_exact_with_negative_zero_kept(graph_file, tmp_path):
    """Information matrices are shared only when equal bit for bit: -0.0 and 0.0 stay apart."""
    g = read_g2o(graph_file)
    out = tmp_path / "w.g2o"
    write_g2o(g, out)
    h = read_g2o(out)
    for e, f in zip(read_g2o(graph_file).edges, h.edges, strict=True):
        assert (e.i, e.j) == (f.i, f.j)
        assert e.measurement.tobytes() == f.measurement.tobytes()
        assert e.information.tobytes() == f.information.tobytes()
    if " -0.0 " in graph_file.read_text():  # the shared case: 100 0.0 0.0 ... and 100 -0.0 0.0 ...
        assert out.read_text().count(" -0.0 ") == graph_file.read_text().count(" -0.0 ")
        assert read_g2o(out).edge_arrays().information.shape[0] == 2


def test_several_edge_tags_are_back_in_file_order_with_their_kernels(tmp_path):
    """EDGE2 (TORO) and EDGE_SE2 in one file: edges in file order; both kernel comment forms land on their edge."""
    text = (
        "VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 1 0 0\nVERTEX_SE2 2 2 0 0\nVERTEX_SE2 3 3 0 0\n"
        "EDGE_SE2 0 1 1 0 0 1 0 0 1 0 1\n"
        "# calgraph:kernel cauchy 0.5\n"
        "EDGE2 1 2 1 0 0 2 0 2 2 0 0\n"
        "EDGE_SE2 2 3 1 0 0 3 0 0 3 0 3\n"
        "# calgraph:kernel edge=2 huber 1.5\n"
    )
    p = tmp_path / "mixed.g2o"
    p.write_text(text)
    g = read_posegraph(p)
    assert [(e.i, e.j, e.line) for e in g.edges] == [(0, 1, 5), (1, 2, 7), (2, 3, 8)]
    assert [e.kernel for e in g.edges] == [None, ("cauchy", 0.5), ("huber", 1.5)]
    assert [float(e.information[0, 0]) for e in g.edges] == [1.0, 2.0, 3.0]


def test_duplicate_vertex_names_the_repeat_and_the_first_definition(tmp_path):
    p = tmp_path / "dup.g2o"
    p.write_text(
        "VERTEX_SE2 5 0 0 0\nVERTEX_SE2 1 0 0 0\nVERTEX_SE2 1 1 0 0\nVERTEX_SE2 5 2 0 0\n"
        "EDGE_SE2 5 1 1 0 0 1 0 0 1 0 1\n"
    )
    with pytest.raises(InputError, match=r"duplicate vertex id 1 \(first defined at line 2\)") as e:
        read_g2o(p)
    assert e.value.line == 3


def test_validate_on_columns_names_the_first_bad_edge(tmp_path):
    p = tmp_path / "m.g2o"
    p.write_text(
        "VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 0 0 0\n"
        "EDGE_SE2 0 1 1 0 0 1 0 0 1 0 1\nEDGE_SE2 1 9 1 0 0 1 0 0 1 0 1\nEDGE_SE2 8 0 1 0 0 1 0 0 1 0 1\n"
    )
    with pytest.raises(InputError, match="vertex 9, which has no VERTEX line") as e:
        read_g2o(p)
    assert e.value.line == 4
    g = PoseGraph(2, {0: np.zeros(3), 1: np.zeros(3)})  # plain dict and list: the same check
    g.edges = EdgeList([Edge(0, 1, np.zeros(3), np.eye(3), None, 3), Edge(7, 1, np.zeros(3), np.eye(3), None, 4)])
    with pytest.raises(InputError, match="vertex 7") as e:
        validate(g)
    assert e.value.line == 4


def test_empty_columns(tmp_path):
    E = EdgeArrays.of_edges([], 3)
    assert len(E) == 0 and E.measurement.shape == (0, 7) and E.information.shape == (0, 6, 6)
    g = PoseGraph(3)
    assert g.vertex_ids() == [] and g.edge_arrays().i.shape == (0,) and g.pose_arrays()[1].shape == (0, 7)


@pytest.mark.slow
def test_solves_to_the_same_numbers_as_plain_objects(shared_datasets):
    """sphere2500 read as columns and the same graph as a plain list and dict: identical solution and certificate."""
    from calgraph.estimation.posegraph.solve import solve_and_certify

    g = read_g2o(shared_datasets / "posegraph" / "sphere2500.g2o")
    h = _plain(read_g2o(shared_datasets / "posegraph" / "sphere2500.g2o"))
    assert g.edges.columnar and type(h.edges) is list and type(h.poses) is dict
    sa, ca = solve_and_certify(g)
    sb, cb = solve_and_certify(h)
    assert sa.final_cost == sb.final_cost and sa.iterations == sb.iterations and sa.costs == sb.costs
    for v in sb.poses:
        assert sa.poses[v].tobytes() == sb.poses[v].tobytes()
    assert (ca.certified, ca.sesync_cost, ca.stationarity) == (cb.certified, cb.sesync_cost, cb.stationarity)
