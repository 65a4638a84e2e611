"""`lrxr.alignment.split_instruction`: FG-R2R-style cuts, every word kept, clear errors, and its
agreement with FG-R2R's real sub-instructions."""

from __future__ import annotations

import ast
import json

import pytest
from hypothesis import given
from hypothesis import strategies as st

from lrxr.alignment import SplitAgreement, sentence_words, split_agreement, split_instruction
from lrxr.alignment.agreement import NO_SPLIT_AGREEMENT


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        (
            "Walk to the other end of the lobby and wait near the exit. ",
            ["Walk to the other end of the lobby", "and wait near the exit"],
        ),
        (
            "Turn left and walk to the end of the bar. Stop.",
            ["Turn left and walk to the end of the bar", "Stop"],
        ),
        (
            "Go toward the far couch, stop next to the couch, in front of the windows.",
            ["Go toward the far couch", "stop next to the couch, in front of the windows"],
        ),
        (
            "Exit the room and then turn right; wait by the chair and the sink",
            ["Exit the room", "and then turn right", "wait by the chair and the sink"],
        ),
        ("Turn around and walk out!", ["Turn around and walk out"]),
    ],
)
def test_cuts_at_sentence_ends_and_before_a_new_action(text, expected):
    assert split_instruction(text) == expected


@pytest.mark.parametrize("text", ["", "   ", ". , ;", "\n"])
def test_an_instruction_without_words_is_a_value_error(text):
    with pytest.raises(ValueError, match="holds no word"):
        split_instruction(text)


def test_a_non_string_is_a_value_error():
    with pytest.raises(ValueError, match="must be a str, got list"):
        split_instruction(["walk"])


WORDS = ["walk", "and", "then", "turn", "left", "stop", "the", "hall", "go", "into", "room"]


@given(st.lists(st.sampled_from([*WORDS, ",", ".", ";", "!"]), min_size=1, max_size=30))
def test_every_word_is_kept_in_order_and_each_sub_instruction_has_one(tokens):
    text = " ".join(tokens)
    if not sentence_words(text):
        return
    subs = split_instruction(text)
    assert all(sentence_words(s) for s in subs)
    assert [w for s in subs for w in sentence_words(s)] == sentence_words(text)


def test_split_agreement_counts_boundaries_at_the_same_word_position():
    human = [["walk", "down", "the", "hall"], ["turn", "left"], ["stop"]]
    predicted = [["walk", "down", "the", "hall", "turn", "left"], ["stop"]]
    agreement = split_agreement(predicted, human)
    assert agreement == SplitAgreement(1, 0, 1, 1, 2)
    summary = (agreement + NO_SPLIT_AGREEMENT).summary()
    assert summary["precision"] == 1.0 and summary["recall"] == 0.5
    assert summary["f1"] == pytest.approx(2 / 3)


def test_lemmatised_human_words_still_match_the_raw_words():
    # FG-R2R lemmatises: "chairs" -> "chair"; the boundary after it is the same position.
    human = [["pass", "the", "chair"], ["and", "stop"]]
    predicted = [["pass", "the", "chairs"], ["and", "stop"]]
    assert split_agreement(predicted, human).true_boundaries == 1


def test_on_real_fgr2r_val_seen_the_split_is_close_to_the_human_one(data_dir):
    records = json.loads((data_dir / "FGR2R" / "FGR2R_val_seen.json").read_text())
    total = NO_SPLIT_AGREEMENT
    for record in records:
        for text, tokens in zip(
            record["instructions"], ast.literal_eval(record["new_instructions"]), strict=False
        ):
            predicted = [sentence_words(s) for s in split_instruction(text)]
            total += split_agreement(predicted, [sentence_words(" ".join(t)) for t in tokens])
    summary = total.summary()
    # The rules were written reading val_seen: 0.673 same count, F1 0.890 (alignment.json).
    assert summary["instructions"] == 1020
    assert summary["same_count"] > 0.65 and summary["f1"] > 0.88
