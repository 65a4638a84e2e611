"""`geometric_features(..., graph_channels=True)` on the real Matterport3D graphs against a
plain loop over viewpoints and their neighbours."""

from __future__ import annotations

import math

import numpy as np
import pytest

from lrxr.features import (
    GEOMETRIC_CHANNELS,
    GRAPH_CHANNELS,
    NUM_VIEWS,
    geometric_features,
    view_index,
)


@pytest.fixture(scope="module")
def tables(real_graphs):
    plain = geometric_features(real_graphs)
    extended = geometric_features(real_graphs, graph_channels=True)
    return plain, extended


def _reference(graphs, s: int) -> np.ndarray:
    """`[n, 36, 2]` degree and spread one step away, per view, by loops over neighbours."""
    n = int(graphs.node_count[s])
    positions = np.asarray(graphs.positions[s], np.float64)
    neighbors = [
        [int(j) for j in graphs.neighbors[s, i, : graphs.neighbor_count[s, i]] if j != i]
        for i in range(n)
    ]
    degree = [len(js) for js in neighbors]
    spread = [
        float(np.mean([np.linalg.norm(positions[k] - positions[j]) for k in neighbors[j]]))
        if neighbors[j]
        else 0.0
        for j in range(n)
    ]
    sums = np.zeros((n, NUM_VIEWS, 2))
    counts = np.zeros((n, NUM_VIEWS))
    for i in range(n):
        for j in neighbors[i]:
            dx, dy, dz = positions[j] - positions[i]
            heading = math.atan2(dx, dy) % (2 * math.pi)
            elevation = math.atan2(dz, math.hypot(dx, dy))
            h = int(math.floor(heading / (math.pi / 6) + 0.5)) % 12
            e = min(max(int(math.floor(elevation / (math.pi / 6) + 0.5)) + 1, 0), 2)
            view = 12 * e + h
            sums[i, view] += (degree[j], spread[j])
            counts[i, view] += 1
    return sums / np.maximum(counts, 1)[..., None]


def test_graph_channels_match_a_loop_over_neighbours_on_real_scans(real_graphs, tables):
    plain, extended = tables
    base = len(GEOMETRIC_CHANNELS)
    assert extended.feature_size == base + len(GRAPH_CHANNELS) == plain.feature_size + 2
    # The first channels are the plain table's, exactly.
    np.testing.assert_array_equal(extended.features[..., :base], plain.features)
    checked = 0
    for s in range(0, real_graphs.num_scans, 9):  # 10 of the 90 scans
        n = int(real_graphs.node_count[s])
        got = extended.features[extended.row_index[s, :n]][..., base:]
        np.testing.assert_allclose(got, _reference(real_graphs, s), rtol=1e-5, atol=1e-4)
        checked += n
    assert checked > 500


def test_a_candidate_sees_its_own_degree_where_it_has_its_view_alone(real_graphs, tables):
    """The env's candidate feature is the view facing the candidate (`view_index` of its
    heading and elevation): where no other neighbour shares that view, channel 10 is that
    neighbour's degree; that holds for most candidates of the real graphs."""
    _, extended = tables
    degree_channel = len(GEOMETRIC_CHANNELS)
    alone = total = 0
    for s in range(0, real_graphs.num_scans, 15):
        n = int(real_graphs.node_count[s])
        for i in range(n):
            k = int(real_graphs.neighbor_count[s, i])
            views = np.asarray(
                view_index(
                    real_graphs.neighbor_heading[s, i, :k], real_graphs.neighbor_elevation[s, i, :k]
                )
            )
            row = extended.features[extended.row_index[s, i]]
            for slot in range(k):
                total += 1
                if (views == views[slot]).sum() == 1:
                    alone += 1
                    j = real_graphs.neighbors[s, i, slot]
                    assert row[views[slot], degree_channel] == real_graphs.neighbor_count[s, j]
    assert alone / total > 0.6, (alone, total)
