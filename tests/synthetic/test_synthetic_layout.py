"""House plans of the synthetic world: connected graphs, spacing, degree, stairs, ids."""

from __future__ import annotations

import re

import numpy as np
import pytest
import scipy.sparse
import scipy.sparse.csgraph
from hypothesis import given, settings
from hypothesis import strategies as st

from lrxr.synthetic.layout import (
    FLOOR_HEIGHT,
    ROOM_TYPES,
    check_layout,
    generate_layout,
    random_scan_id,
)
from lrxr.synthetic.sight import line_of_sight, march, room_at


def _layout(seed: int, **kw):
    rng = np.random.default_rng(seed)
    return generate_layout(rng, scan=random_scan_id(rng), **kw)


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 10_000))
def test_graph_connected_spacing_and_degree(seed):
    layout = _layout(seed)
    adjacency = layout.adjacency()
    count, _ = scipy.sparse.csgraph.connected_components(scipy.sparse.csr_matrix(adjacency))
    assert count == 1
    assert 4 <= len([r for r in layout.rooms if r.type != "staircase"]) <= 8
    assert 15 <= layout.num_viewpoints <= 100
    assert adjacency.sum(1).max() <= 8
    assert not adjacency.diagonal().any()
    # Neighbouring viewpoints are 1.5-3 m apart (jittered grid); no edge is longer than 3.5 m
    # horizontally.
    d = np.linalg.norm(layout.positions[:, None, :2] - layout.positions[None, :, :2], axis=-1)
    np.fill_diagonal(d, np.inf)
    nearest = d.min(1)
    assert nearest.min() >= 1.2 and nearest.max() <= 3.2
    assert 1.5 <= np.median(nearest) <= 3.0
    lengths = layout.edge_lengths()
    assert lengths.min() >= 1.2 and lengths.max() <= 3.6
    # Every viewpoint lies inside its own room.
    np.testing.assert_array_equal(room_at(layout, layout.positions[:, :2]), layout.room_of)


def test_rooms_types_and_ids():
    layout = _layout(3)
    assert re.fullmatch(r"[A-Za-z0-9]{11}", layout.scan)
    assert all(re.fullmatch(r"[0-9a-f]{32}", v) for v in layout.viewpoint_ids)
    assert len(set(layout.viewpoint_ids)) == layout.num_viewpoints
    types = {r.type for r in layout.rooms}
    assert types <= set(ROOM_TYPES)
    assert {"kitchen", "bathroom", "bedroom"} <= types
    # Rooms never overlap from above.
    for a in layout.rooms:
        for b in layout.rooms[a.index + 1 :]:
            ax0, ay0, ax1, ay1 = a.bounds
            bx0, by0, bx1, by1 = b.bounds
            assert min(ax1, bx1) - max(ax0, bx0) <= 1e-9 or min(ay1, by1) - max(ay0, by0) <= 1e-9


def test_stairs_chain_rises_one_floor():
    seeds = [s for s in range(60) if _layout(s, stairs_prob=1.0).num_floors == 2][:3]
    assert seeds, "stairs_prob=1 must give two-floor houses"
    for seed in seeds:
        layout = _layout(seed, stairs_prob=1.0)
        floor_z = layout.positions[:, 2] - layout.heights
        stair = next(r.index for r in layout.rooms if r.type == "staircase")
        on_stairs = np.flatnonzero(layout.room_of == stair)
        assert len(on_stairs) == 2
        assert np.all((floor_z[on_stairs] > 0.3) & (floor_z[on_stairs] < FLOOR_HEIGHT - 0.3))
        assert set(np.round(floor_z[layout.room_of != stair], 6)) == {0.0, FLOOR_HEIGHT}
        # The only edges between floors go through the staircase, each rising under 2 m.
        dz = np.abs(np.diff(floor_z[layout.edges], axis=1)[:, 0])
        assert dz.max() < 2.0
        ground, upper = floor_z < 0.1, floor_z > FLOOR_HEIGHT - 0.1
        a, b = layout.edges.T
        assert not np.any((ground[a] & upper[b]) | (upper[a] & ground[b]))
        # Removing the staircase disconnects the floors.
        keep = layout.room_of != stair
        sub = layout.adjacency()[np.ix_(keep, keep)]
        count, _ = scipy.sparse.csgraph.connected_components(scipy.sparse.csr_matrix(sub))
        assert count == 2


def test_rays_stop_at_walls_and_pass_doors():
    layout = _layout(5)
    hub = layout.rooms[0]
    door = next(d for d in layout.doors if d.rooms[0] == hub.index)  # hub -> side room, wall y
    side = layout.rooms[door.rooms[1]]
    cx, wall_y = door.center
    up = 1.0 if side.center[1] > wall_y else -1.0
    origin, target = np.array([cx, wall_y - 0.5 * up]), np.array([cx, wall_y + 0.5 * up])
    assert room_at(layout, np.stack([origin, target])).tolist() == [hub.index, side.index]
    assert line_of_sight(layout, origin[None], target[None])[0]
    rays = march(layout, origin[None], np.array([[0.0, up]]), np.array([0.9]))
    assert rays.crossing_room.tolist() == [side.index]
    assert rays.reach[0] == pytest.approx(0.9)
    # Beside the opening the wall blocks both the view and the ray.
    x0, _, x1, _ = side.bounds
    x = x0 + 0.3 if cx - x0 > 1.05 else x1 - 0.3
    beside_o, beside_t = np.array([x, origin[1]]), np.array([x, target[1]])
    assert room_at(layout, np.stack([beside_o, beside_t])).tolist() == [hub.index, side.index]
    assert not line_of_sight(layout, beside_o[None], beside_t[None])[0]
    rays = march(layout, beside_o[None], np.array([[0.0, up]]), np.array([0.9]))
    assert rays.crossing_room.size == 0
    assert rays.reach[0] == pytest.approx(0.5, abs=0.06)


def test_check_layout_rejects_disconnected():
    layout = _layout(7)
    import dataclasses

    broken = dataclasses.replace(layout, edges=layout.edges[1:2])
    with pytest.raises(ValueError, match="components"):
        check_layout(broken)
