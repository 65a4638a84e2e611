"""`lrxr.alignment.agreement`: boundaries, IoU, the proportional and random floors (the
issue's measured floor reproduced on real FG-R2R), and boundaries matched by word position."""

from __future__ import annotations

import numpy as np
import pytest

from lrxr.alignment import (
    Agreement,
    boundaries,
    chunk_iou,
    human_chunks,
    proportional_chunks,
    random_chunks,
    same_subs_agreement,
    sentence_words,
    word_matched_agreement,
)
from lrxr.alignment.agreement import NO_AGREEMENT
from lrxr.data import load_fgr2r


def test_boundaries_and_iou_of_hand_made_chunks():
    human = [[1, 3], [3, 3], [3, 6]]
    predicted = [[1, 2], [2, 4], [4, 6]]
    assert boundaries(human).tolist() == [3, 3]
    assert chunk_iou([1, 3], [1, 2]) == pytest.approx(2 / 3)
    assert chunk_iou([3, 3], [2, 4]) == pytest.approx(1 / 3)
    assert chunk_iou([1, 2], [4, 6]) == 0.0
    agreement = same_subs_agreement(predicted, human)
    assert agreement[:4] == (2, 0, 2, 3)
    assert agreement.iou_sum == pytest.approx(2 / 3 + 1 / 3 + 3 / 4)
    with pytest.raises(ValueError, match="2 predicted chunks but 3 human ones"):
        same_subs_agreement(predicted[:2], human)


def test_proportional_and_random_cuts_are_chained_covers():
    assert proportional_chunks([2, 2], 5) == [[1, 3], [3, 5]]
    assert proportional_chunks([1, 1, 1, 1], 2) == [[1, 1], [1, 1], [1, 2], [2, 2]]  # half to even
    first = random_chunks(np.random.default_rng(3), 4, 6)
    assert first == random_chunks(np.random.default_rng(3), 4, 6)
    assert first[0][0] == 1 and first[-1][1] == 6
    assert all(a[1] == b[0] and a[0] <= a[1] for a, b in zip(first[:-1], first[1:], strict=True))


def test_same_words_match_as_the_same_sub_instructions():
    words = [["walk", "down"], ["turn", "left"], ["stop"]]
    human, predicted = [[1, 3], [3, 4], [4, 4]], [[1, 2], [2, 4], [4, 4]]
    assert word_matched_agreement(words, predicted, words, human) == same_subs_agreement(
        predicted, human
    )


def test_a_merged_sub_instruction_misses_its_boundary_and_spans_both_chunks():
    human_words = [["walk", "down", "the", "hall"], ["turn", "left"], ["stop"]]
    human = [[1, 3], [3, 4], [4, 4]]
    merged = [["walk", "down", "the", "hall", "turn", "left"], ["stop"]]
    agreement = word_matched_agreement(merged, [[1, 4], [4, 4]], human_words, human)
    assert agreement[:4] == (2, 1, 1, 3)  # the boundary after "hall" has no prediction
    # Both of the first two human sub-instructions get the merged chunk [1, 4].
    assert agreement.iou_sum == pytest.approx(3 / 4 + 2 / 4 + 1)


def test_summary_rates():
    summary = (Agreement(4, 1, 3, 5, 2.5) + NO_AGREEMENT).summary()
    assert summary == {
        "boundaries": 4,
        "exact": 0.25,
        "within_one": 0.75,
        "sub_paths": 5,
        "iou": 0.5,
    }


def test_the_issues_proportional_floor_on_real_fgr2r(data_dir, real_graphs):
    # Issue 35: 42% exact / 86% within one on val_unseen's 6,132 boundaries, 41% / 86% seen.
    expected = {"val_unseen": (6132, 0.42, 0.86), "val_seen": (2755, 0.41, 0.86)}
    for split, (count, exact, within_one) in expected.items():
        total = NO_AGREEMENT
        for episode in load_fgr2r(data_dir / "FGR2R" / f"FGR2R_{split}.json", real_graphs):
            if episode.sub_paths is None:
                continue
            counts = [len(sentence_words(t)) for t in episode.sub_instructions]
            cut = proportional_chunks(counts, len(episode.path))
            total += same_subs_agreement(cut, human_chunks(episode))
        summary = total.summary()
        assert summary["boundaries"] == count
        assert round(summary["exact"], 2) == exact and round(summary["within_one"], 2) == within_one
