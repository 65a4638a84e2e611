"""Tests for lrxr.features: views and angles, tables and gathers, loaders, geometric features."""

from __future__ import annotations

import base64
import csv
import json
import math
import time

import h5py
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from lrxr.features import (
    GEOMETRIC_CHANNELS,
    NUM_VIEWS,
    SINCOS_ACCURATE_RANGE,
    TSV_FIELDS,
    FeatureError,
    FeatureTable,
    MissingFeaturesWarning,
    allocate_table,
    angle_features,
    check_table,
    concatenate_tables,
    gather_panorama,
    gather_view,
    geometric_features,
    load_hdf5,
    load_tsv,
    load_visibility,
    panorama_angles,
    sincos,
    stack_rows,
    table_rows,
    view_index,
)
from lrxr.graphs import PAD, graph_from_records, load_graphs, stack_graphs

CH = {name: k for k, name in enumerate(GEOMETRIC_CHANNELS)}


def _records(positions, edges, ids=None, included=None, visible=None):
    """Connectivity records (the Matterport3DSimulator JSON format) for hand-built graphs."""
    n = len(positions)
    ids = ids or [f"vp{k:02d}" for k in range(n)]
    unobstructed = np.zeros((n, n), bool)
    for i, j in edges:
        unobstructed[i, j] = unobstructed[j, i] = True
    visible = np.ones((n, n), bool) if visible is None else np.asarray(visible)
    out = []
    for k, (x, y, z) in enumerate(positions):
        out.append(
            {
                "image_id": ids[k],
                "pose": [1, 0, 0, x, 0, 1, 0, y, 0, 0, 1, z, 0, 0, 0, 1],
                "included": True if included is None else bool(included[k]),
                "visible": [bool(v) for v in visible[k]],
                "unobstructed": [bool(v) for v in unobstructed[k]],
                "height": 1.5,
            }
        )
    return out


# A star around the origin: +y 2 m, +x 3 m, behind and up (elevation 45 deg), left and down.
STAR_POSITIONS = [(0, 0, 0), (0, 2, 0), (3, 0, 0), (0, -2, 2), (-2, 0, -1.5)]
STAR_VIEWS = {1: 12, 2: 15, 3: 30, 4: 9}  # neighbour -> view of the origin facing it


@pytest.fixture(scope="module")
def graphs():
    """Two small scans of different sizes (so the second has padded nodes)."""
    star = graph_from_records(
        _records(STAR_POSITIONS, [(0, 1), (0, 2), (0, 3), (0, 4)]), scan="star"
    )
    line = graph_from_records(_records([(0, 0, 0), (0, 2, 0)], [(0, 1)]), scan="line")
    return stack_graphs([star, line])


def _random_panoramas(graphs, feature_size, seed=0):
    rng = np.random.default_rng(seed)
    return {
        (scan, vp): rng.normal(size=(NUM_VIEWS, feature_size)).astype(np.float32)
        for s, scan in enumerate(graphs.scans)
        for vp in graphs.viewpoint_ids[s]
    }


def _write_tsv(path, panoramas, transform=None):
    """Writes panoramas like Matterport3DSimulator's precompute_img_features.py (csv, \\r\\n)."""
    with open(path, "w", newline="") as f:
        writer = csv.DictWriter(f, delimiter="\t", fieldnames=list(TSV_FIELDS))
        for (scan, vp), feats in panoramas.items():
            row = {
                "scanId": scan,
                "viewpointId": vp,
                "image_w": 640,
                "image_h": 480,
                "vfov": 60,
                "features": base64.b64encode(feats.tobytes()).decode("ascii"),
            }
            writer.writerow(transform(row) if transform else row)


# ---------------------------------------------------------------- views and angles


def test_view_index_conventions():
    deg = math.radians
    cases = [
        ((0.0, 0.0), 12),
        ((deg(90), 0.0), 15),
        ((deg(180), 0.0), 18),
        ((deg(270), 0.0), 21),
        ((-deg(90), 0.0), 21),
        ((deg(359.9), 0.0), 12),
        ((deg(14.9), 0.0), 12),
        ((deg(15.1), 0.0), 13),
        ((0.0, -deg(30)), 0),
        ((0.0, deg(30)), 24),
        ((deg(30), -deg(14.9)), 13),
        ((deg(30), -deg(15.1)), 1),
        ((0.0, deg(80)), 24),
        ((deg(4 * 360 + 60), 0.0), 14),
    ]
    heading = np.array([c[0][0] for c in cases], np.float32)
    elevation = np.array([c[0][1] for c in cases], np.float32)
    expected = np.array([c[1] for c in cases])
    np.testing.assert_array_equal(view_index(heading, elevation), expected)
    np.testing.assert_array_equal(jax.jit(view_index)(heading, elevation), expected)
    assert view_index(heading, elevation).dtype == jnp.int32


def test_view_index_of_hand_built_neighbours(graphs):
    star = graphs.graph("star")
    for k in range(int(star.neighbor_count[0])):
        j = int(star.neighbors[0, k])
        v = int(view_index(star.neighbor_heading[0, k], star.neighbor_elevation[0, k]))
        assert v == STAR_VIEWS[j], (j, v)


def test_panorama_angles_round_trip():
    heading, elevation = panorama_angles()
    assert heading.shape == elevation.shape == (NUM_VIEWS,)
    np.testing.assert_array_equal(view_index(heading, elevation), np.arange(NUM_VIEWS))
    np.testing.assert_allclose(np.degrees(heading[[0, 3, 15, 35]]), [0, 90, 90, 330], atol=1e-4)
    np.testing.assert_allclose(np.degrees(elevation[[0, 11, 12, 24]]), [-30, -30, 0, 30], atol=1e-4)


def test_angle_features_layout_and_jit():
    h, e = 0.7, -0.3
    reference = np.array([math.sin(h), math.cos(h), math.sin(e), math.cos(e)] * 32)  # EnvDrop
    np.testing.assert_allclose(angle_features(h, e), reference, rtol=1e-6)
    batch_h = jnp.array([[0.0, h], [1.0, 2.0]])
    out = jax.jit(angle_features, static_argnames="repeat")(batch_h, e, repeat=3)
    assert out.shape == (2, 2, 12) and out.dtype == jnp.float32
    np.testing.assert_allclose(out[0, 0, :4], [0, 1, math.sin(e), math.cos(e)], atol=1e-7)
    np.testing.assert_allclose(out[0, 1], reference[:12], rtol=1e-6)
    with pytest.raises(ValueError, match="repeat"):
        angle_features(h, e, repeat=0)


def test_sincos_matches_float64_reference():
    rng = np.random.default_rng(0)
    x = np.concatenate(
        [
            rng.uniform(-2 * np.pi, 2 * np.pi, 200_000),
            rng.uniform(-100, 100, 50_000),
            rng.uniform(-SINCOS_ACCURATE_RANGE, SINCOS_ACCURATE_RANGE, 50_000),
            np.arange(-64, 65) * np.pi / 4,
            [0.0, -0.0, 1e-30, -1e-30, 1e-4, SINCOS_ACCURATE_RANGE],
        ]
    ).astype(np.float32)
    exact = x.astype(np.float64)
    for run in (sincos, jax.jit(sincos)):  # op by op and fused (where products may become FMAs)
        sin, cos = run(x)
        assert sin.dtype == cos.dtype == jnp.float32
        np.testing.assert_allclose(sin, np.sin(exact), rtol=0, atol=1e-7)
        np.testing.assert_allclose(cos, np.cos(exact), rtol=0, atol=1e-7)
        assert np.all(np.abs(sin) <= 1) and np.all(np.abs(cos) <= 1)
        tiny = np.abs(x) < 1e-3  # sin x ~ x: relative accuracy near zero too
        np.testing.assert_allclose(sin[tiny], np.sin(exact[tiny]), rtol=2e-7)


def test_sincos_nan_shapes_and_vmap():
    sin, cos = sincos(jnp.array([np.nan, 0.5]))
    assert np.isnan(sin[0]) and np.isnan(cos[0])
    batch = jnp.linspace(-4, 4, 24).reshape(2, 3, 4)
    s_vmap, c_vmap = jax.vmap(sincos)(batch)
    s_all, c_all = sincos(batch)
    np.testing.assert_array_equal(s_vmap, s_all)
    np.testing.assert_array_equal(c_vmap, c_all)
    assert sincos(1.0)[0].shape == ()


# ---------------------------------------------------------------- tables and gathers


def test_table_layout(graphs):
    row_index, total = table_rows(graphs)
    assert total == 7
    np.testing.assert_array_equal(row_index, [[0, 1, 2, 3, 4], [5, 6, 7, 7, 7]])
    table = allocate_table(graphs, feature_size=3, dtype=np.float16)
    assert table.features.shape == (8, NUM_VIEWS, 3) and table.dtype == np.float16
    check_table(table, graphs)
    with pytest.raises(FeatureError, match="float16 or float32"):
        allocate_table(graphs, feature_size=3, dtype=np.int32)


def test_check_table_rejects_bad_tables(graphs):
    table = allocate_table(graphs, feature_size=2)
    table.features[-1, 0, 0] = 1.0
    with pytest.raises(FeatureError, match="padding row"):
        check_table(table, graphs)
    other = stack_graphs([graphs.graph("line")])
    with pytest.raises(FeatureError, match="row_index"):
        check_table(allocate_table(other, feature_size=2), graphs)


def test_gather_under_jit_and_vmap(graphs):
    rng = np.random.default_rng(1)
    table = allocate_table(graphs, feature_size=4)
    table.features[:-1] = rng.normal(size=table.features[:-1].shape)
    device_table = jax.device_put(table)
    got = jax.jit(gather_panorama)(device_table, 1, 1)
    np.testing.assert_array_equal(got, table.features[6])
    scans = jnp.array([0, 0, 1, 1, 1, 0])
    nodes = jnp.array([4, 0, 1, 3, PAD, PAD])  # (1, 3) is a padded node
    batched = jax.jit(jax.vmap(gather_panorama, in_axes=(None, 0, 0)))(device_table, scans, nodes)
    assert batched.shape == (6, NUM_VIEWS, 4)
    np.testing.assert_array_equal(batched[:3], table.features[[4, 0, 6]])
    np.testing.assert_array_equal(batched[3:], 0.0)
    np.testing.assert_array_equal(gather_panorama(table, scans, nodes), batched)  # broadcasting
    views = jnp.array([0, 35, 12, 12, 3, 7])
    one_view = jax.jit(jax.vmap(gather_view, in_axes=(None, 0, 0, 0)))(table, scans, nodes, views)
    np.testing.assert_array_equal(one_view, batched[jnp.arange(6), views])


def test_concatenate_tables(graphs):
    a = allocate_table(graphs, feature_size=2, dtype=np.float16)
    b = geometric_features(graphs)
    a.features[:-1] = 1.0
    c = concatenate_tables(a, b)
    assert c.feature_size == 2 + len(GEOMETRIC_CHANNELS) and c.dtype == np.float32
    np.testing.assert_array_equal(c.features[..., :2], a.features)
    np.testing.assert_array_equal(c.features[..., 2:], b.features)
    check_table(c, graphs)
    assert concatenate_tables(a, b, dtype=np.float16).dtype == np.float16
    other = allocate_table(stack_graphs([graphs.graph("line")]), feature_size=2)
    with pytest.raises(FeatureError, match="row_index"):
        concatenate_tables(a, other)


def test_stack_rows(graphs):
    rows = [np.full((5, NUM_VIEWS, 2), 1.0), np.full((2, NUM_VIEWS, 2), 2.0)]
    table = stack_rows(rows, graphs)
    assert table.panorama(graphs, "line", "vp01")[0, 0] == 2.0
    np.testing.assert_array_equal(table.features[-1], 0.0)
    with pytest.raises(FeatureError, match="'line'"):
        stack_rows([rows[0], rows[0]], graphs)


# ---------------------------------------------------------------- TSV


def test_tsv_round_trip(graphs, tmp_path):
    panoramas = _random_panoramas(graphs, 16)
    extra = dict(panoramas)
    extra[("otherscan", "vpx")] = np.ones((NUM_VIEWS, 16), np.float32)  # not in graphs: skipped
    path = tmp_path / "feats.tsv"
    _write_tsv(path, extra)
    assert path.read_bytes().count(b"\r\n") == len(extra)
    table = load_tsv(path, graphs, feature_size=16)
    check_table(table, graphs)
    assert table.dtype == np.float32
    for (scan, vp), feats in panoramas.items():
        np.testing.assert_array_equal(table.panorama(graphs, scan, vp), feats)
    half = load_tsv(path, graphs, feature_size=16, dtype=np.float16)
    assert half.dtype == np.float16
    np.testing.assert_array_equal(half.features, table.features.astype(np.float16))


def test_tsv_accepts_python3_bytes_repr_and_header(graphs, tmp_path):
    panoramas = _random_panoramas(graphs, 4)
    path = tmp_path / "feats.tsv"

    def as_repr(row):
        return {**row, "features": "b'" + row["features"] + "'"}

    _write_tsv(path, panoramas, as_repr)
    path.write_bytes(b"\t".join(f.encode() for f in TSV_FIELDS) + b"\r\n" + path.read_bytes())
    table = load_tsv(path, graphs, feature_size=4)
    np.testing.assert_array_equal(
        table.panorama(graphs, "star", "vp03"), panoramas[("star", "vp03")]
    )


@pytest.mark.parametrize("cut", [1, 2, 1000])
def test_tsv_truncated_file(graphs, tmp_path, cut):
    path = tmp_path / "feats.tsv"
    _write_tsv(path, _random_panoramas(graphs, 16))
    data = path.read_bytes()
    path.write_bytes(data[: len(data) - 2 - cut])  # cut inside the last line's features
    with pytest.raises(FeatureError, match=r"feats\.tsv:7 \(line_vp01\): field 'features'"):
        load_tsv(path, graphs, feature_size=16)


def test_tsv_line_truncated_before_features(graphs, tmp_path):
    path = tmp_path / "feats.tsv"
    _write_tsv(path, _random_panoramas(graphs, 4))
    lines = path.read_bytes().split(b"\r\n")
    lines[2] = lines[2][:15]  # "star\tvp02\t640\t4"
    path.write_bytes(b"\r\n".join(lines))
    with pytest.raises(FeatureError, match=r":3: expected 6 tab-separated fields.*truncated"):
        load_tsv(path, graphs, feature_size=4)
    lines = [line + b"\tmore" for line in path.read_bytes().split(b"\r\n")]
    path.write_bytes(b"\r\n".join(lines))
    with pytest.raises(FeatureError, match=r":1 \(star_vp00\): expected 6 .* got 7"):
        load_tsv(path, graphs, feature_size=4)


def test_tsv_wrong_shape(graphs, tmp_path):
    path = tmp_path / "feats.tsv"
    _write_tsv(path, _random_panoramas(graphs, 8))
    with pytest.raises(FeatureError, match=r":1 \(star_vp00\).*float32 \[36, 8\].*\[36, 16\]"):
        load_tsv(path, graphs, feature_size=16)
    panoramas = {k: v[:35] for k, v in _random_panoramas(graphs, 16).items()}
    _write_tsv(path, panoramas)
    with pytest.raises(FeatureError, match=r"2240 bytes, expected \[36, 16\]"):
        load_tsv(path, graphs, feature_size=16)


def test_tsv_bad_fields(graphs, tmp_path):
    path = tmp_path / "feats.tsv"
    panoramas = _random_panoramas(graphs, 4)

    def corrupt(row):
        if row["viewpointId"] == "vp02":
            return {**row, "features": "*" + row["features"][1:]}
        return row

    _write_tsv(path, panoramas, corrupt)
    with pytest.raises(FeatureError, match=r":3 \(star_vp02\): field 'features' is not valid"):
        load_tsv(path, graphs, feature_size=4)
    _write_tsv(path, panoramas, lambda row: {**row, "image_w": "wide"})
    with pytest.raises(FeatureError, match=r":1 \(star_vp00\): field 'image_w' is not a number"):
        load_tsv(path, graphs, feature_size=4)
    bad = dict(panoramas)
    bad[("star", "vp01")] = np.full((NUM_VIEWS, 4), np.nan, np.float32)
    _write_tsv(path, bad)
    with pytest.raises(FeatureError, match="star_vp01.*non-finite"):
        load_tsv(path, graphs, feature_size=4)
    big = dict(panoramas)
    big[("star", "vp01")] = np.full((NUM_VIEWS, 4), 1e6, np.float32)
    _write_tsv(path, big)
    with pytest.raises(FeatureError, match="out of float16 range"):
        load_tsv(path, graphs, feature_size=4, dtype=np.float16)
    with pytest.raises(FeatureError, match="not found"):
        load_tsv(tmp_path / "nope.tsv", graphs)


def test_tsv_duplicate_and_missing(graphs, tmp_path):
    panoramas = _random_panoramas(graphs, 4)
    path = tmp_path / "feats.tsv"
    _write_tsv(path, panoramas)
    lines = path.read_bytes().split(b"\r\n")
    path.write_bytes(b"\r\n".join(lines[:3] + lines[1:]))
    with pytest.raises(FeatureError, match=r":4 \(star_vp01\): duplicate"):
        load_tsv(path, graphs, feature_size=4)
    del panoramas[("star", "vp03")]
    _write_tsv(path, panoramas)
    with pytest.raises(FeatureError, match=r"1 of 7 viewpoints .*star_vp03.*missing='zeros'"):
        load_tsv(path, graphs, feature_size=4)
    with pytest.warns(MissingFeaturesWarning, match="1 of 7"):
        table = load_tsv(path, graphs, feature_size=4, missing="zeros")
    np.testing.assert_array_equal(table.panorama(graphs, "star", "vp03"), 0.0)
    np.testing.assert_array_equal(
        table.panorama(graphs, "line", "vp00"), panoramas[("line", "vp00")]
    )
    with pytest.raises(ValueError, match="missing"):
        load_tsv(path, graphs, feature_size=4, missing="skip")


# ---------------------------------------------------------------- HDF5


def _write_hdf5(path, panoramas):
    with h5py.File(path, "w") as f:
        for (scan, vp), feats in panoramas.items():
            f.create_dataset(f"{scan}_{vp}", data=feats)


def test_hdf5_round_trip(graphs, tmp_path):
    panoramas = _random_panoramas(graphs, 24)
    path = tmp_path / "feats.h5"
    _write_hdf5(path, {**panoramas, ("zzz", "vp"): np.ones((NUM_VIEWS, 5), np.float32)})
    table = load_hdf5(path, graphs)
    assert table.feature_size == 24
    check_table(table, graphs)
    for (scan, vp), feats in panoramas.items():
        np.testing.assert_array_equal(table.panorama(graphs, scan, vp), feats)
    half = load_hdf5(path, graphs, dtype=np.float16)
    assert half.dtype == np.float16
    np.testing.assert_array_equal(half.features, table.features.astype(np.float16))


def test_hdf5_errors(graphs, tmp_path):
    panoramas = _random_panoramas(graphs, 6)
    path = tmp_path / "feats.h5"
    wrong = dict(panoramas)
    wrong[("line", "vp00")] = np.zeros((NUM_VIEWS, 5), np.float32)
    _write_hdf5(path, wrong)
    with pytest.raises(
        FeatureError,
        match=r"dataset 'line_vp00' has shape \(36, 5\), expected "
        r"\(36, 6\)",
    ):
        load_hdf5(path, graphs)
    with pytest.raises(FeatureError, match=r"'star_vp00' has shape \(36, 6\), expected \(36, 5\)"):
        load_hdf5(path, graphs, feature_size=5)
    flat = {k: v.reshape(-1) for k, v in panoramas.items()}
    _write_hdf5(path, flat)
    with pytest.raises(FeatureError, match=r"'star_vp00' has shape \(216,\)"):
        load_hdf5(path, graphs)
    partial = {k: v for k, v in panoramas.items() if k != ("line", "vp01")}
    _write_hdf5(path, partial)
    with pytest.raises(FeatureError, match="1 of 7 viewpoints.*line_vp01"):
        load_hdf5(path, graphs)
    with pytest.warns(MissingFeaturesWarning):
        table = load_hdf5(path, graphs, missing="zeros")
    np.testing.assert_array_equal(table.panorama(graphs, "line", "vp01"), 0.0)
    _write_hdf5(path, {("x", "y"): panoramas[("star", "vp00")]})
    with pytest.raises(FeatureError, match="no dataset for any viewpoint"):
        load_hdf5(path, graphs)
    (tmp_path / "junk.h5").write_bytes(b"not hdf5")
    with pytest.raises(FeatureError, match="not a readable HDF5"):
        load_hdf5(tmp_path / "junk.h5", graphs)


# ---------------------------------------------------------------- geometric


def test_geometric_neighbour_ahead(graphs):
    table = geometric_features(graphs)
    assert table.features.shape == (8, NUM_VIEWS, len(GEOMETRIC_CHANNELS))
    check_table(table, graphs)
    s = graphs.scan_index("line")
    near = table.features[table.row_index[s, 0], :, CH["nearest_distance"]]
    expected = np.zeros(NUM_VIEWS)
    expected[12] = 2.0
    np.testing.assert_allclose(near, expected, rtol=1e-6)
    back = table.features[table.row_index[s, 1]]
    np.testing.assert_allclose(back[:, CH["nearest_distance"]], np.eye(NUM_VIEWS)[18] * 2.0)
    # From vp01 (0, 2, 0), vp00 (0, 0, 0) lies 2 m straight behind (view 18), is its one counted
    # viewpoint (2 <= max_range 10) and its one neighbour, on the same floor, by the 2 m edge:
    d, dz, geodesic, max_range = 2.0, 0.0, 2.0, 10.0
    by_hand = {
        "count": 1,
        "fraction": 1 / 1,  # the one counted viewpoint of all 36 views is in this one
        "nearest_distance": d,
        "nearest_depth": 1 / (1 + d),  # 1/3
        "farthest_fraction": d / max_range,  # 0.2
        "mean_height_change": dz,
        "mean_straightness": d / geodesic,  # 1: the graph path is the straight line
        "navigable_count": 1,
        "navigable_distance": d,
        "navigable_height_change": dz,
    }
    assert list(by_hand) == list(GEOMETRIC_CHANNELS)
    np.testing.assert_allclose(back[18], list(by_hand.values()), rtol=1e-6)
    np.testing.assert_array_equal(np.delete(back, 18, axis=0), 0.0)


def test_geometric_star_views(graphs):
    table = geometric_features(graphs, max_range=3.5)
    origin = table.features[table.row_index[0, 0]]
    nav = origin[:, CH["navigable_count"]]
    assert nav.sum() == 4
    for j, v in STAR_VIEWS.items():
        assert nav[v] == 1
        np.testing.assert_allclose(
            origin[v, CH["navigable_distance"]], np.linalg.norm(STAR_POSITIONS[j]), rtol=1e-6
        )
        np.testing.assert_allclose(
            origin[v, CH["navigable_height_change"]], STAR_POSITIONS[j][2], rtol=1e-6, atol=1e-7
        )
    # (0, -2, 2) is 2.83 m away, (-2, 0, -1.5) 2.5 m: all within 3.5 m; the stairs view sees +2 m.
    assert origin[:, CH["count"]].sum() == 4
    np.testing.assert_allclose(origin[30, CH["mean_height_change"]], 2.0, rtol=1e-6)
    # From vp01 (0, 2, 0), vp02 (3, 0, 0) is 3.6 m away: out of range, but the graph path is 2 + 3.
    vp01 = table.features[table.row_index[0, 1]]
    assert vp01[:, CH["count"]].sum() == 2  # the origin and vp03 (0, -2, 2), 4.47 m > 3.5: no
    np.testing.assert_allclose(vp01[:, CH["fraction"]].sum(), 1.0, rtol=1e-6)


def _reference_channels(positions, adjacency, geodesic, visible, max_range):
    """Plain per-pair loops, independent of the vectorised code."""
    n = len(positions)
    out = np.zeros((n, NUM_VIEWS, len(GEOMETRIC_CHANNELS)))
    for i in range(n):
        buckets = {v: [] for v in range(NUM_VIEWS)}
        total = 0
        for j in range(n):
            if i == j:
                continue
            dx, dy, dz = (positions[j] - positions[i]).tolist()
            d = math.sqrt(dx * dx + dy * dy + dz * dz)
            heading_deg = math.degrees(math.atan2(dx, dy)) % 360
            elevation_deg = math.degrees(math.atan2(dz, math.hypot(dx, dy)))
            h = int((heading_deg + 15) // 30) % 12
            e = 0 if elevation_deg < -15 else (2 if elevation_deg >= 15 else 1)
            counted = d <= max_range and (visible is None or visible[i, j])
            total += counted
            g = geodesic[i, j]
            straight = min(d / g, 1.0) if np.isfinite(g) and g > 0 else 0.0
            buckets[12 * e + h].append((counted, bool(adjacency[i, j]), d, dz, straight))
        for v, items in buckets.items():
            seen = [it for it in items if it[0]]
            nav = [it for it in items if it[1]]
            if seen:
                near = min(it[2] for it in seen)
                out[i, v, :7] = [
                    len(seen),
                    len(seen) / total,
                    near,
                    1 / (1 + near),
                    max(it[2] for it in seen) / max_range,
                    np.mean([it[3] for it in seen]),
                    np.mean([it[4] for it in seen]),
                ]
            if nav:
                out[i, v, 7:] = [len(nav), min(it[2] for it in nav), np.mean([it[3] for it in nav])]
    return out


@settings(max_examples=8, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), use_visible=st.booleans())
def test_geometric_matches_reference(seed, use_visible):
    rng = np.random.default_rng(seed)
    scans = []
    for n in (rng.integers(2, 14), rng.integers(2, 14)):
        positions = np.column_stack([rng.uniform(0, 8, (n, 2)), rng.choice([0.0, 0.3, 3.0], n)])
        edges = [(i, j) for i in range(n) for j in range(i + 1, n) if rng.random() < 0.3]
        scans.append(graph_from_records(_records(positions.tolist(), edges), scan=f"s{len(scans)}"))
    graphs = stack_graphs(scans)
    visible = rng.random((2, graphs.max_nodes, graphs.max_nodes)) < 0.7 if use_visible else None
    table = geometric_features(graphs, max_range=6.0, visible=visible)
    for s, g in enumerate(scans):
        n = g.num_nodes
        adjacency = np.zeros((n, n), bool)
        for i in range(n):
            adjacency[i, g.neighbors[i, : g.neighbor_count[i]]] = True
        reference = _reference_channels(
            g.positions.astype(np.float64),
            adjacency,
            g.distances.astype(np.float64),
            None if visible is None else visible[s, :n, :n],
            6.0,
        )
        np.testing.assert_allclose(
            table.features[table.row_index[s, :n]], reference, rtol=1e-5, atol=1e-6
        )
    np.testing.assert_array_equal(table.features[-1], 0.0)


def test_geometric_argument_errors(graphs):
    with pytest.raises(FeatureError, match="max_range"):
        geometric_features(graphs, max_range=0.0)
    with pytest.raises(FeatureError, match="visible"):
        geometric_features(graphs, visible=np.ones((2, 5, 4), bool))


def test_load_visibility_aligns_with_included_viewpoints(tmp_path):
    positions = [(0, 0, 0), (0, 2, 0), (5, 5, 0), (0, 4, 0)]
    visible = np.array([[0, 1, 1, 0], [1, 0, 1, 1], [1, 1, 0, 1], [1, 1, 1, 0]], bool)
    records = _records(
        positions, [(0, 1), (1, 3)], included=[True, True, False, True], visible=visible
    )
    (tmp_path / "sc_connectivity.json").write_text(json.dumps(records))
    graphs = load_graphs(tmp_path)
    vis = load_visibility(tmp_path, graphs)
    np.testing.assert_array_equal(vis[0], [[0, 1, 0], [1, 0, 1], [1, 1, 0]])
    with_vis = geometric_features(graphs, visible=vis)
    plain = geometric_features(graphs)
    counts = with_vis.features[:-1, :, CH["count"]].sum(axis=1)
    np.testing.assert_array_equal(counts, [1, 2, 2])
    np.testing.assert_array_equal(plain.features[:-1, :, CH["count"]].sum(axis=1), [2, 2, 2])
    # Navigable neighbours do not depend on visibility.
    np.testing.assert_array_equal(
        with_vis.features[..., CH["navigable_count"]], plain.features[..., CH["navigable_count"]]
    )
    with pytest.raises(FeatureError, match="not found"):
        load_visibility(tmp_path / "nowhere", graphs)


def test_visual_and_geometric_tables_concatenate(graphs, tmp_path):
    path = tmp_path / "feats.h5"
    _write_hdf5(path, _random_panoramas(graphs, 3))
    table = concatenate_tables(load_hdf5(path, graphs), geometric_features(graphs))
    assert isinstance(table, FeatureTable)
    assert table.feature_size == 3 + len(GEOMETRIC_CHANNELS)
    np.testing.assert_array_equal(table.features[..., 3:], geometric_features(graphs).features)


# ---------------------------------------------------------------- real data


def test_geometric_features_of_all_real_scans(real_graphs, data_dir):
    start = time.perf_counter()
    table = geometric_features(real_graphs)
    seconds = time.perf_counter() - start
    total = int(real_graphs.node_count.sum())
    assert real_graphs.num_scans == 90
    assert table.features.shape == (total + 1, NUM_VIEWS, len(GEOMETRIC_CHANNELS))
    assert np.isfinite(table.features).all()
    assert seconds < 10.0, f"geometric features of 90 scans took {seconds:.1f} s"
    check_table(table, real_graphs)
    mask = np.asarray(real_graphs.node_mask)
    rows = table.row_index[mask]
    nav = table.features[rows, :, CH["navigable_count"]].sum(axis=1)
    np.testing.assert_array_equal(nav, real_graphs.neighbor_count[mask])
    fraction = table.features[rows, :, CH["fraction"]].sum(axis=1)
    has_any = table.features[rows, :, CH["count"]].sum(axis=1) > 0
    np.testing.assert_allclose(fraction[has_any], 1.0, rtol=1e-5)
    depth = table.features[rows, :, CH["nearest_depth"]]
    assert (depth >= 0).all() and (depth <= 1).all()

    visible = load_visibility(data_dir / "connectivity", real_graphs)
    seen = geometric_features(real_graphs, visible=visible)
    assert np.isfinite(seen.features).all()
    assert (seen.features[..., CH["count"]] <= table.features[..., CH["count"]]).all()
    assert seen.features[..., CH["count"]].sum() < table.features[..., CH["count"]].sum()
    # The candidate view of every edge sees its neighbour: gather it under jit for one scan.
    s = 0
    g = real_graphs.graph(s)
    i, k = np.nonzero(g.neighbors >= 0)
    views = view_index(g.neighbor_heading[i, k], g.neighbor_elevation[i, k])
    got = jax.jit(gather_view)(table, jnp.full(i.shape, s), jnp.asarray(i), views)
    assert (got[:, CH["navigable_count"]] >= 1).all()
