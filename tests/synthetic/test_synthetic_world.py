"""The written synthetic world: real formats through the real loaders, determinism, the cache."""

from __future__ import annotations

import json
import time
from pathlib import Path

import h5py
import numpy as np
import pytest

import lrxr.synthetic.files as files_module
from lrxr.config import ConfigError, from_dict, to_dict
from lrxr.synthetic import (
    MANIFEST,
    SPLITS,
    WorldConfig,
    WorldFiles,
    build_world,
    default_world_dir,
    generate_world,
    load_manifest,
)
from lrxr.synthetic.layout import CAMERA_HEIGHT, FLOOR_HEIGHT


@pytest.fixture(scope="module")
def tiny_dir(tmp_path_factory) -> Path:
    return generate_world(tmp_path_factory.mktemp("worlds") / "tiny", WorldConfig.tiny())


def _file_bytes(root: Path) -> dict[str, bytes]:
    return {
        str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()
    }


def test_tiny_world_generates_fast(tmp_path):
    start = time.perf_counter()
    generate_world(tmp_path / "w", WorldConfig.tiny(seed=5))
    assert time.perf_counter() - start < 2.0


def test_same_seed_same_bytes_other_seed_differs(tmp_path, tiny_dir):
    again = generate_world(tmp_path / "again", WorldConfig.tiny())
    a, b = _file_bytes(tiny_dir), _file_bytes(again)
    assert a.keys() == b.keys()
    for name in a:
        assert a[name] == b[name], name
    other = _file_bytes(generate_world(tmp_path / "other", WorldConfig.tiny(seed=1)))
    assert other[MANIFEST] != a[MANIFEST]
    assert other["features.hdf5"] != a["features.hdf5"]
    assert other["LandmarkRxR_train.json"] != a["LandmarkRxR_train.json"]


def test_files_pass_the_real_loaders(tiny_dir):
    from lrxr.data import load_landmark_rxr, load_r2r, validate_episodes
    from lrxr.features import load_hdf5
    from lrxr.graphs import load_graph, load_graphs

    files = WorldFiles(tiny_dir)
    manifest = load_manifest(tiny_dir)
    scans = (files.connectivity_dir / "scans.txt").read_text().split()
    assert scans == list(manifest["houses"])
    graphs = load_graphs(files.connectivity_dir)
    assert sorted(graphs.scans) == sorted(scans)
    world = build_world(WorldConfig.tiny())
    for house in world.houses:
        g = load_graph(files.connectivity_dir / f"{house.scan}_connectivity.json")
        assert g.viewpoint_ids == house.layout.viewpoint_ids
        np.testing.assert_allclose(g.positions, house.layout.positions, atol=1e-5)
        assert int(g.neighbor_count.sum()) == 2 * len(house.layout.edges)
        assert np.isfinite(g.distances).all()  # connected
    for split in SPLITS:
        episodes = load_landmark_rxr(files.landmark_rxr(split), graphs=graphs)
        assert len(episodes) == manifest["counts"]["episodes"][split]
        assert validate_episodes(episodes, graphs) == episodes
        for e in episodes:
            assert e.split == split and e.language == "en-US"
            assert e.sub_paths is not None and len(e.sub_paths) == len(e.sub_instructions)
            assert e.instruction == " ".join(e.sub_instructions)
        r2r = load_r2r(files.r2r(split), graphs=graphs)
        assert len(r2r) == world.config.r2r_instructions * world.config.r2r_paths(split)
        ids = {h.scan: h.layout.viewpoint_ids for h in world.houses}
        expected = {tuple(ids[e.scan][v] for v in e.path) for e in world.r2r_episodes[split]}
        assert {e.path for e in r2r} == expected
        assert {e.scan for e in r2r} <= set(world.scans(split))
    table = load_hdf5(files.features, graphs)
    assert table.features.shape[1:] == (36, world.config.feature_size)
    house = world.houses[0]
    s = graphs.scan_index(house.scan)
    np.testing.assert_array_equal(table.features[table.row_index[s, 3]], house.features[3])


def test_connectivity_height_is_the_cameras_above_its_floor(tmp_path):
    # Houses with stairs: the upper floor is where a z mistaken for a height shows.
    config = WorldConfig.tiny(stairs_prob=1.0)
    root = generate_world(tmp_path / "stairs", config)
    layouts = {h.scan: h.layout for h in build_world(config).houses}
    assert any(layout.num_floors == 2 for layout in layouts.values())
    for scan, layout in layouts.items():
        path = WorldFiles(root).connectivity_dir / f"{scan}_connectivity.json"
        for v, r in enumerate(json.loads(path.read_text())):
            # `height` is the camera's height above its floor (Matterport3D's field): about
            # 1.5 m (2 cm sd of noise). The pose's z minus it is the floor's z: 0 or
            # FLOOR_HEIGHT in a room, between them on the stairs.
            assert r["height"] == pytest.approx(CAMERA_HEIGHT, abs=0.1), (scan, v)
            room = layout.rooms[layout.room_of[v]]
            floor_z = r["pose"][11] - r["height"]
            if room.type == "staircase":
                assert -1e-3 <= floor_z <= FLOOR_HEIGHT + 1e-3, (scan, v)
            else:
                assert floor_z == pytest.approx(FLOOR_HEIGHT * room.floor, abs=1e-3), (scan, v)


def test_file_formats(tiny_dir):
    files = WorldFiles(tiny_dir)
    manifest = load_manifest(tiny_dir)
    scan = next(iter(manifest["houses"]))
    records = json.loads((files.connectivity_dir / f"{scan}_connectivity.json").read_text())
    n = len(records)
    for r in records:
        assert set(r) == {"image_id", "pose", "included", "visible", "unobstructed", "height"}
        assert len(r["image_id"]) == 32 and len(r["pose"]) == 16
        assert len(r["visible"]) == len(r["unobstructed"]) == n
        assert r["pose"][12:] == [0.0, 0.0, 0.0, 1.0]
    unobstructed = np.array([r["unobstructed"] for r in records])
    visible = np.array([r["visible"] for r in records])
    assert (unobstructed == unobstructed.T).all()
    assert not (unobstructed & ~visible).any()  # navigable implies visible
    record = json.loads(files.landmark_rxr("train").read_text())[0]
    assert set(record) == {
        "split",
        "instruction_id",
        "annotator_id",
        "language",
        "path_id",
        "scan",
        "path",
        "heading",
        "instruction",
        "timed_instruction",
        "edit_distance",
        "sub_instructions",
        "sub_paths",
    }
    r2r = json.loads(files.r2r("val_seen").read_text())[0]
    assert set(r2r) == {"distance", "scan", "path_id", "path", "heading", "instructions"}
    assert len(r2r["instructions"]) == 3
    with h5py.File(files.features) as f:
        key = next(iter(f))
        assert f[key].shape == (36, 64) and f[key].dtype == np.float32
        assert key.split("_", 1)[0] in manifest["houses"]
    assert manifest["config"] == to_dict(WorldConfig.tiny())
    assert manifest["config_hash"] == WorldConfig.tiny().hash()
    house = manifest["houses"][scan]
    assert len(house["viewpoints"]) == n
    named = [v["object"] for v in house["viewpoints"].values() if v["object"]]
    assert sorted(named) == sorted(o["name"] for o in house["objects"])


def test_cache_reuses_matching_world(tmp_path, monkeypatch):
    out = generate_world(tmp_path / "w", WorldConfig.tiny())
    before = _file_bytes(out)

    def fail(config):
        raise AssertionError("a matching world must be reused, not rebuilt")

    monkeypatch.setattr(files_module, "build_world", fail)
    assert generate_world(out, WorldConfig.tiny()) == out
    monkeypatch.undo()
    # Another config regenerates in place; overwrite=True rebuilds even a matching world.
    generate_world(out, WorldConfig.tiny(seed=3))
    assert load_manifest(out)["seed"] == 3
    assert generate_world(out, WorldConfig.tiny(), overwrite=True) == out
    assert _file_bytes(out) == before
    # A world with a file missing is not a match.
    (out / "R2R_val_seen.json").unlink()
    generate_world(out, WorldConfig.tiny())
    assert (out / "R2R_val_seen.json").exists()


def test_crash_leaves_no_half_world(tmp_path, monkeypatch):
    def crash(world, out_dir):
        (Path(out_dir) / "connectivity").mkdir(parents=True)
        (Path(out_dir) / "connectivity" / "half.json").write_text("[")
        raise RuntimeError("disk full")

    monkeypatch.setattr(files_module, "write_world", crash)
    with pytest.raises(RuntimeError, match="disk full"):
        generate_world(tmp_path / "w", WorldConfig.tiny())
    assert list(tmp_path.iterdir()) == []


def test_refuses_to_replace_a_foreign_folder(tmp_path):
    foreign = tmp_path / "mine"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("keep me")
    with pytest.raises(FileExistsError, match="not a synthetic world"):
        generate_world(foreign, WorldConfig.tiny())
    assert (foreign / "notes.txt").read_text() == "keep me"


def test_default_dir_and_config(monkeypatch, tmp_path):
    monkeypatch.setenv("LRXR_CACHE_DIR", str(tmp_path))
    config = WorldConfig.tiny()
    assert default_world_dir(config) == tmp_path / "worlds" / config.hash()
    assert from_dict(WorldConfig, to_dict(config)) == config
    assert WorldConfig().hash() != config.hash()
    assert WorldConfig(seed=1).hash() != WorldConfig().hash()
    with pytest.raises(ValueError, match="train_houses"):
        WorldConfig(train_houses=0)
    with pytest.raises(ValueError, match="path_edges"):
        WorldConfig(path_edges=(6, 4))
    with pytest.raises(ValueError, match="feature_size"):
        WorldConfig(feature_size=16)
    with pytest.raises(ConfigError, match="unknown config key 'seeds'; WorldConfig has"):
        from_dict(WorldConfig, {"seeds": 1})
    with pytest.raises(FileNotFoundError, match="no world manifest"):
        load_manifest(tmp_path)


def test_cache_keys_stay_put():
    """The world cache is keyed by the config hash: a change here orphans every cached world
    and moves the quickstart's numbers (bump `VERSION` when the generated files change)."""
    assert WorldConfig().hash() == "2a7b905c9e876ba4"
    assert WorldConfig.tiny().hash() == "a238dbee971a1910"
    fast = WorldConfig(
        train_houses=6,
        unseen_houses=2,
        train_instructions=600,
        val_seen_instructions=60,
        val_unseen_instructions=60,
    )
    assert fast.hash() == "b505cfd848638d70"
