"""Landmark-RxR loader (lrxr/data/landmark_rxr.py) on fixtures in the exact format."""

from __future__ import annotations

import gzip
import json
from pathlib import Path

import pytest

from lrxr.data import EN_RXR, DataError, load_landmark_rxr, tiling_problem
from lrxr.graphs import load_graphs

FIXTURES = Path(__file__).resolve().parents[1] / "fixtures" / "episodes"
FILE = FIXTURES / "landmark_rxr" / "LandmarkRxR_val_seen.json"


@pytest.fixture(scope="module")
def graphs():
    return load_graphs(FIXTURES / "connectivity")


def test_sub_instructions_and_sub_paths(graphs):
    episodes = load_landmark_rxr(FILE, graphs)
    assert [e.instruction_id for e in episodes] == ["201", "202", "203"]
    first = episodes[0]
    assert first.sub_instructions == (
        "Walk forward past the sofa,",
        "then turn left",
        "and stop at the door.",
    )
    assert first.sub_paths == (("a0", "a1", "a2"), ("a2", "a3"), ("a3", "a4"))
    assert (first.source, first.kind, first.language, first.split) == (
        "landmark_rxr",
        "complete",
        "en-US",
        "val_seen",
    )
    # a single-viewpoint sub-path (turn in place) at the end
    assert episodes[1].sub_paths == (("b0", "b1", "b2"), ("b2",))
    for e in episodes:
        assert tiling_problem(e.path, e.sub_paths) is None
        assert len(e.sub_instructions) == len(e.sub_paths)


def test_language_filter():
    assert [e.instruction_id for e in load_landmark_rxr(FILE, languages="en-IN")] == ["202"]
    assert len(load_landmark_rxr(FILE, languages=EN_RXR)) == 3


def test_gzipped_json_loads_too(tmp_path):
    path = tmp_path / "LandmarkRxR_val_seen.json.gz"
    path.write_bytes(gzip.compress(FILE.read_bytes()))
    assert load_landmark_rxr(path) == load_landmark_rxr(FILE)


def test_other_field_names_are_mapped_or_listed(graphs, tmp_path):
    records = json.loads(FILE.read_text())
    for record in records:
        record["landmark_paths"] = record.pop("sub_paths")
    path = tmp_path / "LandmarkRxR_val_seen.json"
    path.write_text(json.dumps(records))
    with pytest.raises(DataError, match="missing field; the record has .*landmark_paths") as info:
        load_landmark_rxr(path, graphs)
    assert (info.value.field, info.value.code) == ("sub_paths", "missing_field")
    mapped = load_landmark_rxr(path, graphs, fields={"sub_paths": "landmark_paths"})
    assert mapped == load_landmark_rxr(FILE, graphs)
