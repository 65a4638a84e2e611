"""`lrxr.alignment.records`: R2R records as FG-R2R records that `load_fgr2r` reads back, the
human cuts of loaded episodes, and cut statistics (on the small format fixtures)."""

from __future__ import annotations

import ast
import dataclasses
import json
from pathlib import Path

import pytest

from lrxr.alignment import aligned_record, cut_statistics, human_chunks, path_positions
from lrxr.data import load_fgr2r
from lrxr.graphs import load_graphs

FIXTURES = Path(__file__).resolve().parents[1] / "fixtures" / "episodes"


@pytest.fixture(scope="module")
def graphs():
    return load_graphs(FIXTURES / "connectivity")


def test_human_chunks_are_the_files_chunk_view(graphs):
    path = FIXTURES / "fgr2r" / "FGR2R_val_seen.json"
    records = {r["path_id"]: r for r in json.loads(path.read_text())}
    for episode in load_fgr2r(path, graphs):
        if episode.sub_paths is None:
            continue
        k = int(episode.instruction_id.split("_")[1])
        assert human_chunks(episode) == records[episode.path_id]["chunk_view"][k]


def test_human_chunks_refuse_sub_paths_that_do_not_tile_the_path(graphs):
    episode = next(e for e in load_fgr2r(FIXTURES / "fgr2r" / "FGR2R_val_seen.json", graphs))
    with pytest.raises(ValueError, match="has no sub-paths"):
        human_chunks(dataclasses.replace(episode, sub_paths=None))
    with pytest.raises(ValueError, match="stop before the goal"):
        human_chunks(dataclasses.replace(episode, sub_paths=episode.sub_paths[:-1]))


def test_aligned_records_load_back_with_the_path_checks(graphs, tmp_path):
    r2r = json.loads((FIXTURES / "fgr2r" / "FGR2R_val_seen.json").read_text())
    r2r = [{k: v for k, v in r.items() if k not in ("new_instructions", "chunk_view")} for r in r2r]
    aligned = [aligned_record(r, path_positions(graphs, r["scan"], r["path"])) for r in r2r]
    literal = ast.literal_eval(aligned[0]["new_instructions"])
    assert literal[0] == [
        ["walk", "past", "the", "sofa"],
        ["turn", "left"],
        ["stop", "at", "the", "door"],
    ]
    out = tmp_path / "FGR2R_val_seen.json"
    out.write_text(json.dumps(aligned))
    episodes = load_fgr2r(out, graphs)
    assert len(episodes) == sum(len(r["instructions"]) for r in r2r)
    assert all(e.sub_paths is not None for e in episodes)
    assert [e.instruction for e in episodes] == [t for r in r2r for t in r["instructions"]]
    statistics = cut_statistics(episodes)
    assert statistics["instructions"] == len(episodes)
    count = sum(len(e.sub_paths) for e in episodes)
    assert statistics["sub_instructions_mean"] == pytest.approx(count / len(episodes))
    edges = [len(p) - 1 for e in episodes for p in e.sub_paths]
    assert statistics["sub_path_edges_mean"] == pytest.approx(sum(edges) / len(edges))
    assert statistics["single_viewpoint_share"] == pytest.approx(edges.count(0) / len(edges))
