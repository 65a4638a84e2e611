"""Fine-Grained R2R loader (lrxr/data/fgr2r.py): fixtures, and the real validation splits."""

from __future__ import annotations

import ast
import json
from pathlib import Path

import pytest

from lrxr.data import (
    PaddingBudget,
    build_vocab,
    load_fgr2r,
    load_r2r,
    make_batch,
    sub_pairs,
    synthesized_pairs,
    tiling_problem,
)
from lrxr.data.validation import validate_episodes
from lrxr.graphs import load_graphs

FIXTURES = Path(__file__).resolve().parents[1] / "fixtures" / "episodes"
FILE = FIXTURES / "fgr2r" / "FGR2R_val_seen.json"
REAL_PATHS = {"val_seen": 340, "val_unseen": 783}  # ../shared/data/README.md


@pytest.fixture(scope="module")
def graphs():
    return load_graphs(FIXTURES / "connectivity")


def test_sub_instructions_from_the_literal_and_sub_paths_from_chunks(graphs):
    episodes = load_fgr2r(FILE, graphs)
    assert [e.instruction_id for e in episodes] == ["7_0", "7_1", "7_2", "8_0", "8_1", "8_2", "8_3"]
    first = episodes[0]
    assert first.instruction == "Walk past the sofa, turn left. Stop at the door. "
    assert first.sub_instructions == ("walk past the sofa", "turn left", "stop at the door")
    # chunk_view [[1, 3], [3, 4], [4, 5]]: 1-based inclusive ranges into the path
    assert first.sub_paths == (("a0", "a1", "a2"), ("a2", "a3"), ("a3", "a4"))
    assert (first.source, first.kind, first.split) == ("fgr2r", "complete", "val_seen")
    assert episodes[2].sub_paths == (("a0", "a1", "a2", "a3", "a4"),)
    # single-viewpoint chunk [3, 3]
    assert episodes[3].sub_paths == (("b0", "b1", "b2"), ("b2",))
    assert episodes[3].sub_instructions == ("walk down the corridor", "and stop")


def test_instructions_without_annotations_load_complete_only(graphs):
    last = load_fgr2r(FILE, graphs)[-1]
    assert last.instruction_id == "8_3"
    assert last.instruction == "Follow the corridor to its end."
    assert last.sub_instructions is None and last.sub_paths is None


def test_literal_is_never_executed(tmp_path):
    marker = tmp_path / "executed"
    records = json.loads(FILE.read_text())
    records[0]["new_instructions"] = f"open({str(marker)!r}, 'w')"
    path = tmp_path / "FGR2R_val_seen.json"
    path.write_text(json.dumps(records))
    with pytest.raises(ValueError, match="not a Python literal"):
        load_fgr2r(path)
    assert not marker.exists()


# ----------------------------------------------------------------------------- real data


@pytest.mark.parametrize("split", list(REAL_PATHS))
def test_real_counts_match_r2r(split, data_dir, real_graphs):
    episodes = load_fgr2r(data_dir / "FGR2R" / f"FGR2R_{split}.json", real_graphs)
    assert len({e.path_id for e in episodes}) == REAL_PATHS[split]
    r2r = load_r2r(data_dir / "R2R" / f"R2R_{split}.json")
    assert [(e.instruction_id, e.heading) for e in episodes] == [
        (e.instruction_id, e.heading) for e in r2r
    ]
    # One known discrepancy between the releases: FG-R2R's val_seen path 4554 starts one
    # viewpoint earlier than R2R's (its chunk_view indexes that 7-viewpoint path).
    different = {e.path_id for e, r in zip(episodes, r2r, strict=True) if e.path != r.path}
    assert different == ({4554} if split == "val_seen" else set())
    for e, r in zip(episodes, r2r, strict=True):
        if e.path != r.path:
            assert e.path[1:] == r.path
    # The R2R mirror fixes a few typos ("he" -> "the") that FG-R2R's copy keeps.
    differing = sum(a.instruction != b.instruction for a, b in zip(episodes, r2r, strict=True))
    assert differing <= 0.01 * len(r2r)


@pytest.mark.parametrize("split", list(REAL_PATHS))
def test_real_chunks_tile_their_paths(split, data_dir):
    """On the raw records, independent of the loader: every chunk list tiles its path."""
    records = json.loads((data_dir / "FGR2R" / f"FGR2R_{split}.json").read_text())
    chunks_seen = 0
    for record in records:
        path = record["path"]
        tokens = ast.literal_eval(record["new_instructions"])
        assert len(tokens) == len(record["chunk_view"])
        for subs, chunks in zip(tokens, record["chunk_view"], strict=True):
            assert len(subs) == len(chunks)
            sub_paths = [path[s - 1 : e] for s, e in chunks]
            assert all(1 <= s <= e <= len(path) for s, e in chunks)
            assert tiling_problem(path, sub_paths) is None, (record["path_id"], chunks)
            chunks_seen += len(chunks)
    assert chunks_seen > 3000


def test_real_annotation_gap_is_only_path_757(data_dir):
    """Documented in lrxr/data/fgr2r.py: one real path has an unannotated 4th instruction."""
    gaps = {}
    for split in REAL_PATHS:
        for e in load_fgr2r(data_dir / "FGR2R" / f"FGR2R_{split}.json"):
            if e.sub_instructions is None:
                gaps[(split, e.instruction_id)] = e
    assert list(gaps) == [("val_seen", "757_3")]


def test_real_pairs_are_valid_episodes(data_dir, real_graphs):
    episodes = load_fgr2r(data_dir / "FGR2R" / "FGR2R_val_unseen.json")
    subs = sub_pairs(episodes, graphs=real_graphs)
    synthesized = synthesized_pairs(episodes, graphs=real_graphs)
    assert len(subs) == sum(len(e.sub_instructions) for e in episodes)
    assert validate_episodes(subs + synthesized, real_graphs) == subs + synthesized


def _test_split(records):
    """FGR2R_test.json's shape: R2R test records (the start viewpoint only, no distance) with
    `new_instructions` and no `chunk_view`."""
    out = []
    for record in records:
        record = {k: v for k, v in record.items() if k not in ("chunk_view", "distance")}
        out.append({**record, "path": record["path"][:1]})
    return out


def test_test_split_without_chunk_view_keeps_sub_instructions(graphs, tmp_path):
    path = tmp_path / "FGR2R_test.json"
    path.write_text(json.dumps(_test_split(json.loads(FILE.read_text()))))
    episodes = load_fgr2r(path, graphs)
    assert [e.instruction_id for e in episodes] == ["7_0", "7_1", "7_2", "8_0", "8_1", "8_2", "8_3"]
    first = episodes[0]
    assert first.split == "test" and first.path == ("a0",) and not first.has_goal
    assert first.sub_instructions == ("walk past the sofa", "turn left", "stop at the door")
    assert all(e.sub_paths is None for e in episodes)
    assert sub_pairs(episodes, graphs=graphs) == []  # no sub-paths, no sub pairs
    # Batched like R2R test episodes: the complete instruction, one landmark (the start).
    vocab = build_vocab([e.instruction for e in episodes], min_count=1)
    batch = make_batch(episodes, graphs, vocab, PaddingBudget.from_episodes(episodes, vocab))
    assert batch.landmark_count.tolist() == [1] * len(episodes)
    assert batch.token_length[0] == len(vocab.encode_ids(first.instruction))


def test_a_record_with_chunk_view_is_still_checked(graphs, tmp_path):
    records = _test_split(json.loads(FILE.read_text()))
    records[1]["chunk_view"] = [[[1, 9]]]  # out of range of the 1-viewpoint path
    path = tmp_path / "FGR2R_test.json"
    path.write_text(json.dumps(records))
    with pytest.raises(ValueError, match="chunk_view") as info:
        load_fgr2r(path, graphs)
    assert info.value.field == "chunk_view"
