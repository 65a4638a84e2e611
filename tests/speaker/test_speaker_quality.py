"""BLEU-4 through sacrebleu with several references per path, and grouping by path."""

from __future__ import annotations

import pytest
import sacrebleu

from lrxr.data import Episode
from lrxr.speaker.quality import corpus_bleu, group_by_path, reference_text


def test_bleu_of_known_cases():
    references = [["walk past the table and stop .", "go past the table ."], ["turn left ."]]
    assert corpus_bleu(["go past the table .", "turn left ."], references) == pytest.approx(100.0)
    # One matching reference of several is enough for full credit per n-gram.
    hypotheses = ["walk past the table and stop .", "turn right ."]
    expected = sacrebleu.corpus_bleu(
        hypotheses,
        [["walk past the table and stop .", "turn left ."], ["go past the table .", None]],
        tokenize="none",
    ).score
    assert corpus_bleu(hypotheses, references) == pytest.approx(expected)
    assert 0.0 < expected < 100.0
    assert corpus_bleu(["stairs"], [["walk past the table ."]]) == 0.0
    with pytest.raises(ValueError, match="at least one reference"):
        corpus_bleu(["a"], [[]])


def _episode(path_id, k, text):
    return Episode(
        instruction_id=f"{path_id}_{k}",
        path_id=path_id,
        scan="s",
        path=("a", "b"),
        heading=0.0,
        instruction=text,
        sub_instructions=None,
        sub_paths=None,
        split="val_seen",
        source="r2r",
        kind="complete",
    )


def test_group_by_path_keeps_file_order_and_every_reference():
    episodes = [
        _episode(7, 0, "Go LEFT."),
        _episode(3, 0, "Stop"),
        _episode(7, 1, "Turn, then stop"),
    ]
    paths, references = group_by_path(episodes)
    assert [p.path_id for p in paths] == [7, 3]
    assert references == [["go left .", "turn , then stop"], ["stop"]]
    assert reference_text("Don’t stop!") == "don't stop !"
