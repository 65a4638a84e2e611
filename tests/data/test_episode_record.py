"""The Episode record, DataError and SkippedRecord (lrxr/data/episode.py)."""

from __future__ import annotations

import pickle

import pytest

from lrxr.data import DataError, Episode, SkippedRecord, is_test_split


def make_episode(**changes) -> Episode:
    fields = dict(
        instruction_id="5_0",
        path_id=5,
        scan="s",
        path=("a", "b"),
        heading=0.5,
        instruction="go",
        sub_instructions=None,
        sub_paths=None,
        split="train",
        source="r2r",
        kind="complete",
    )
    fields.update(changes)
    return Episode(**fields)


def test_episode_is_frozen_and_hashable():
    episode = make_episode()
    with pytest.raises(AttributeError):
        episode.scan = "other"
    assert hash(episode) == hash(make_episode())
    assert episode.language is None


@pytest.mark.parametrize(
    ("split", "path", "has_goal"),
    [
        ("test", ("a",), False),
        ("test_standard", ("a",), False),
        ("test", ("a", "b"), True),
        ("val_seen", ("a",), True),
        ("train", ("a", "b", "c"), True),
        ("testing_ground", ("a",), True),
    ],
)
def test_has_goal(split, path, has_goal):
    assert make_episode(split=split, path=path).has_goal is has_goal


def test_is_test_split():
    assert is_test_split("test") and is_test_split("test_challenge")
    assert not is_test_split("val_unseen") and not is_test_split("tests")


def test_num_edges_and_sub_annotations():
    episode = make_episode(
        path=("a", "b", "c"), sub_instructions=("x", "y"), sub_paths=(("a", "b"), ("b", "c"))
    )
    assert episode.num_edges == 2
    assert episode.has_sub_annotations
    assert not make_episode().has_sub_annotations


def test_bad_kind_and_half_annotations_are_rejected():
    with pytest.raises(ValueError, match="kind"):
        make_episode(kind="partial")
    with pytest.raises(ValueError, match="both"):
        make_episode(sub_paths=(("a",),))
    # Sub-instructions without sub-paths (FG-R2R test) are an episode, not one with landmarks.
    assert not make_episode(sub_instructions=("x",)).has_sub_annotations


def test_data_error_names_file_record_field():
    error = DataError(
        "empty instruction",
        file="R2R_train.json",
        record="5_1",
        field="instructions",
        code="empty_instruction",
    )
    assert isinstance(error, ValueError)
    assert str(error) == "R2R_train.json: record 5_1: field 'instructions': empty instruction"
    assert (error.file, error.record, error.field, error.reason, error.code) == (
        "R2R_train.json",
        "5_1",
        "instructions",
        "empty instruction",
        "empty_instruction",
    )
    copy = pickle.loads(pickle.dumps(error))
    assert str(copy) == str(error) and copy.code == error.code


def test_data_error_without_record_or_field():
    error = DataError("malformed JSON (x)", file="f.json", code="malformed_json")
    assert str(error) == "f.json: malformed JSON (x)"
    assert error.record is None and error.field is None


def test_skipped_record_from_error():
    error = DataError("bad", file="f", record="1", field="path", code="not_an_edge")
    assert SkippedRecord.from_error(error) == SkippedRecord("f", "1", "path", "bad", "not_an_edge")
