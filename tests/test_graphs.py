"""Navigation graphs: real-data checks against networkx, conventions, padding, errors."""

from __future__ import annotations

import json

import networkx as nx
import numpy as np
import pytest

from lrxr.graphs import PAD, GraphError, graph_from_records, load_graph, stack_graphs, to_networkx


def _record(image_id, position, unobstructed, included=True):
    pose = np.eye(4)
    pose[:3, 3] = position
    return {
        "image_id": image_id,
        "pose": pose.reshape(-1).tolist(),
        "included": included,
        "visible": unobstructed,
        "unobstructed": unobstructed,
        "height": 1.5,
    }


def _line_records():
    # a -- b -- c, plus an excluded viewpoint d joined to everything and an isolated e.
    adjacency = [
        [0, 1, 0, 1, 0],
        [1, 0, 1, 1, 0],
        [0, 1, 0, 1, 0],
        [1, 1, 1, 0, 0],
        [0, 0, 0, 0, 0],
    ]
    positions = [(0, 0, 0), (0, 2, 0), (2, 2, 1), (5, 5, 5), (9, 9, 0)]
    names = "abcde"
    return [
        _record(names[i], positions[i], [bool(x) for x in adjacency[i]], included=names[i] != "d")
        for i in range(5)
    ]


def test_small_graph_conventions():
    g = graph_from_records(_line_records(), scan="toy")
    assert g.viewpoint_ids == ("a", "b", "c", "e")
    a, b, c, e = (g.index_of(v) for v in "abce")
    assert g.neighbor_count.tolist() == [1, 2, 1, 0]
    # a -> b goes along +y: heading 0; b -> c goes along +x: heading pi/2 (turning right).
    assert g.neighbors[a, 0] == b and g.neighbor_heading[a, 0] == pytest.approx(0.0)
    slot_c = int(np.flatnonzero(g.neighbors[b] == c)[0])
    assert g.neighbor_heading[b, slot_c] == pytest.approx(np.pi / 2)
    assert g.neighbor_elevation[b, slot_c] == pytest.approx(np.arctan2(1, 2))
    assert g.distances[a, c] == pytest.approx(2 + np.sqrt(5), rel=1e-6)
    assert g.next_hop[a, c] == b and g.next_hop[c, a] == b and g.next_hop[a, a] == a
    # The isolated viewpoint is valid but unreachable; the excluded one is gone.
    assert np.isinf(g.distances[a, e]) and g.next_hop[a, e] == PAD and g.distances[e, e] == 0
    assert (g.neighbors[e] == PAD).all() and g.node_mask.all()
    with pytest.raises(KeyError, match="'d'.*toy"):
        g.index_of("d")


def test_one_way_unobstructed_is_made_symmetric():
    records = _line_records()[:3]
    for r in records:
        r["unobstructed"] = r["unobstructed"][:3]
        r["visible"] = r["visible"][:3]
    records[1]["unobstructed"] = [False, False, False]  # only a->b and c->b are listed
    g = graph_from_records(records)
    assert g.is_edge(1, 0) and g.is_edge(1, 2) and g.is_edge(0, 1)


def test_stacked_padding_and_roundtrip():
    small = graph_from_records(_line_records(), scan="small")
    records = _line_records()[:3]
    for r in records:
        r["unobstructed"] = r["unobstructed"][:3]
    tiny = graph_from_records(records, scan="tiny")
    gs = stack_graphs([small, tiny])
    assert gs.distances.shape == (2, 4, 4) and gs.max_degree == 2
    assert gs.scan_index("tiny") == 1 and gs.index_of("tiny", "c") == 2
    assert not gs.node_mask[1, 3] and np.isinf(gs.distances[1, 0, 3])
    assert gs.distances[1, 3, 3] == 0 and gs.next_hop[1, 0, 3] == PAD
    back = gs.graph("tiny")
    np.testing.assert_array_equal(back.distances, tiny.distances)
    np.testing.assert_array_equal(back.neighbors, tiny.neighbors)


@pytest.mark.parametrize(
    "content, message",
    [
        ("{not json", "malformed JSON"),
        ("[]", "non-empty list"),
        (json.dumps([{"image_id": "a", "pose": [0] * 16, "included": True}]), "unobstructed"),
        (
            json.dumps(
                [{"image_id": "a", "pose": [0] * 3, "included": True, "unobstructed": [False]}]
            ),
            "pose",
        ),
    ],
)
def test_bad_files_name_the_problem(tmp_path, content, message):
    path = tmp_path / "bad_connectivity.json"
    path.write_text(content)
    with pytest.raises(GraphError, match=message) as info:
        load_graph(path)
    assert str(path) in str(info.value)


def test_all_real_scans(real_graphs, data_dir):
    scans = (data_dir / "connectivity" / "scans.txt").read_text().split()
    assert real_graphs.num_scans == 90 and sorted(real_graphs.scans) == sorted(scans)
    # The viewpoints marked `included` in the 90 connectivity files, counted here from the files:
    # 10,567 of their 10,800 records (R2R's "10,800 panoramic views", Anderson et al. 2018).
    records = [
        json.loads((data_dir / "connectivity" / f"{scan}_connectivity.json").read_text())
        for scan in scans
    ]
    included = [sum(bool(r["included"]) for r in scan_records) for scan_records in records]
    assert sum(len(scan_records) for scan_records in records) == 10_800
    assert sum(included) == 10_567
    by_scan = dict(zip(real_graphs.scans, real_graphs.node_count.tolist(), strict=True))
    assert [by_scan[scan] for scan in scans] == included
    assert (real_graphs.neighbor_count[real_graphs.node_mask] == 0).sum() > 0  # isolated kept


def test_real_distances_match_networkx(real_graphs):
    rng = np.random.default_rng(0)
    for s in rng.choice(real_graphs.num_scans, 6, replace=False):
        g = real_graphs.graph(int(s))
        reference = nx.Graph(to_networkx(g))
        sources = rng.choice(g.num_nodes, 5, replace=False)
        for source in sources:
            lengths = nx.single_source_dijkstra_path_length(reference, int(source))
            expected = np.full(g.num_nodes, np.inf)
            for node, d in lengths.items():
                expected[node] = d
            np.testing.assert_allclose(g.distances[source], expected, rtol=1e-5, atol=1e-5)


def test_real_next_hops_walk_shortest_paths(real_graphs):
    g = (
        real_graphs.graph("8WUmhLawc2A")
        if real_graphs.has_scan("8WUmhLawc2A")
        else real_graphs.graph(0)
    )
    i, j = np.nonzero(np.isfinite(g.distances) & (g.distances > 0))
    hop = g.next_hop[i, j]
    assert (hop != PAD).all()
    slots = g.neighbors[i] == hop[:, None]
    assert slots.any(axis=1).all()  # every hop is a neighbour
    edge = (g.neighbor_distance[i] * slots).sum(axis=1)
    np.testing.assert_allclose(edge + g.distances[hop, j], g.distances[i, j], rtol=1e-4, atol=1e-4)


def test_next_slot_names_the_next_hop_in_every_scan(real_graphs):
    """`next_slot[s, i, j]` is the neighbour slot of `next_hop[s, i, j]` (one byte), and -1
    exactly where the hop is no neighbour: on the goal itself, unreachable or padded nodes."""
    hop, slot = real_graphs.next_hop, real_graphs.next_slot.astype(np.int64)
    assert real_graphs.next_slot.dtype == np.int8
    s, i, j = np.nonzero(slot >= 0)
    np.testing.assert_array_equal(real_graphs.neighbors[s, i, slot[s, i, j]], hop[s, i, j])
    s, i, j = np.nonzero(slot < 0)
    assert ((hop[s, i, j] == PAD) | (i == j)).all()
    assert (slot[:, np.arange(slot.shape[1]), np.arange(slot.shape[1])] == -1).all()


def test_real_edge_headings_match_positions(real_graphs):
    g = real_graphs.graph(3)
    for i in range(g.num_nodes):
        for k in range(int(g.neighbor_count[i])):
            delta = g.positions[g.neighbors[i, k]] - g.positions[i]
            heading = np.mod(np.arctan2(delta[0], delta[1]), 2 * np.pi)
            assert g.neighbor_heading[i, k] == pytest.approx(heading, abs=1e-5)
            assert g.neighbor_distance[i, k] == pytest.approx(np.linalg.norm(delta), rel=1e-5)
