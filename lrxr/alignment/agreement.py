"""Agreement of a cut of paths into sub-paths with a human one (FG-R2R's `chunk_view`).

Chunks are FG-R2R's: `[start, end]`, 1-based inclusive viewpoint indices into the path, one per
sub-instruction, consecutive chunks sharing a viewpoint. A *boundary* is the shared viewpoint of
two consecutive chunks (the `end` of every chunk but the last): an instruction of K
sub-instructions has K - 1. On the same sub-instructions (`same_subs_agreement`), boundary k of
the prediction is compared with boundary k of the annotation: *exact* when they are the same
viewpoint, *within one* when they are at most one viewpoint apart; the *IoU* of sub-instruction
k is |A & B| / |A | B| of the two chunks as sets of viewpoint indices.

On other sub-instructions (`word_matched_agreement`, e.g. `split_instruction`'s), boundaries are
matched by word position. The words of an instruction are `cues.sentence_words` of its
sub-instructions, concatenated; a boundary's word position is the number of words before it.
The two word sequences can differ (FG-R2R's tokens are lemmatised: "chair" for "chairs"), so the
predicted positions are first mapped onto the human words through the matching blocks of
`difflib.SequenceMatcher` over the words' first four letters: a position maps to where the
word after it matched, else one past where the word before it matched, else to the position
before it (so positions never decrease). A human
boundary is *exact* / *within one* when a predicted boundary sits at its word position and at
the same viewpoint / at most one viewpoint away; a human boundary with no predicted boundary at
its word position is a miss. The IoU of a human sub-instruction is that of its chunk with the
span from the first start to the last end of the predicted chunks of its words.
"""

from __future__ import annotations

import difflib
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

__all__ = [
    "Agreement",
    "SplitAgreement",
    "boundaries",
    "chunk_iou",
    "proportional_chunks",
    "random_chunks",
    "same_subs_agreement",
    "split_agreement",
    "word_matched_agreement",
    "word_positions",
]

Chunks = Sequence[Sequence[int]]


class Agreement(NamedTuple):
    """Counts summed over instructions (`+` adds them); `summary()` gives the rates."""

    boundaries: int
    exact: int
    within_one: int
    sub_paths: int
    iou_sum: float

    def __add__(self, other: Agreement) -> Agreement:  # type: ignore[override]
        return Agreement(*(a + b for a, b in zip(self, other, strict=True)))

    def summary(self) -> dict[str, float | int]:
        """`boundaries`, `exact`, `within_one` (shares of the boundaries), `sub_paths`, `iou`."""
        return {
            "boundaries": self.boundaries,
            "exact": self.exact / max(self.boundaries, 1),
            "within_one": self.within_one / max(self.boundaries, 1),
            "sub_paths": self.sub_paths,
            "iou": self.iou_sum / max(self.sub_paths, 1),
        }


NO_AGREEMENT = Agreement(0, 0, 0, 0, 0.0)


def boundaries(chunks: Chunks) -> np.ndarray:
    """`[K - 1]` int: the 1-based viewpoint where each chunk but the last ends."""
    return np.array([int(c[1]) for c in chunks[:-1]], np.int64)


def chunk_iou(a: Sequence[int], b: Sequence[int]) -> float:
    """IoU of two `[start, end]` chunks as sets of viewpoint indices."""
    overlap = max(0, min(a[1], b[1]) - max(a[0], b[0]) + 1)
    return overlap / ((a[1] - a[0] + 1) + (b[1] - b[0] + 1) - overlap)


def _chunks_from_ends(ends: Sequence[int], num_viewpoints: int) -> list[list[int]]:
    ends = [int(e) for e in ends] + [num_viewpoints]
    return [[start, end] for start, end in zip([1, *ends[:-1]], ends, strict=True)]


def proportional_chunks(word_counts: Sequence[int], num_viewpoints: int) -> list[list[int]]:
    """The proportional cut: boundary k at `1 + round(c_k (n - 1))`, `c_k` the share of the
    words in the first k + 1 sub-instructions (numpy's round, half to even)."""
    counts = np.asarray(word_counts, np.float64)
    shares = np.cumsum(counts)[:-1] / counts.sum()
    return _chunks_from_ends(1 + np.round(shares * (num_viewpoints - 1)), num_viewpoints)


def random_chunks(rng: np.random.Generator, num_subs: int, num_viewpoints: int) -> list[list[int]]:
    """A random monotone cut: the K - 1 boundaries drawn uniformly (with repeats) from the
    path's viewpoints and sorted."""
    ends = np.sort(rng.integers(1, num_viewpoints + 1, size=num_subs - 1))
    return _chunks_from_ends(ends, num_viewpoints)


def same_subs_agreement(predicted: Chunks, human: Chunks) -> Agreement:
    """Agreement of two cuts of one path for the same sub-instructions (module docstring)."""
    if len(predicted) != len(human):
        raise ValueError(f"{len(predicted)} predicted chunks but {len(human)} human ones")
    gap = np.abs(boundaries(predicted) - boundaries(human))
    ious = [chunk_iou(p, h) for p, h in zip(predicted, human, strict=True)]
    return Agreement(gap.size, int((gap == 0).sum()), int((gap <= 1).sum()), len(ious), sum(ious))


def word_positions(sub_words: Sequence[Sequence[str]]) -> np.ndarray:
    """`[K - 1]` word positions of the boundaries between sub-instructions (given as words)."""
    return np.cumsum([len(w) for w in sub_words])[:-1]


def _position_map(words: Sequence[str], onto: Sequence[str]) -> np.ndarray:
    """`[len(words) + 1]`: position p of `words` as a (non-decreasing) position of `onto`."""
    matcher = difflib.SequenceMatcher(
        None, [w[:4] for w in words], [w[:4] for w in onto], autojunk=False
    )
    matched = np.full(len(words), -1, np.int64)
    for a, b, size in matcher.get_matching_blocks():
        matched[a : a + size] = np.arange(b, b + size)
    positions = np.full(len(words) + 1, -1, np.int64)
    positions[: len(words)] = matched
    after_previous = np.concatenate([[0], np.where(matched >= 0, matched + 1, -1)])
    positions = np.where(positions >= 0, positions, after_previous)
    return np.maximum.accumulate(np.maximum(positions, 0))


def word_matched_agreement(
    predicted_words: Sequence[Sequence[str]],
    predicted: Chunks,
    human_words: Sequence[Sequence[str]],
    human: Chunks,
) -> Agreement:
    """Agreement of a cut for other sub-instructions with the human cut (module docstring).

    Args:
      predicted_words: the words of each predicted sub-instruction.
      predicted: their chunks.
      human_words: the words of each human sub-instruction.
      human: their chunks.
    """
    flat_human = [w for sub in human_words for w in sub]
    mapping = _position_map([w for sub in predicted_words for w in sub], flat_human)
    predicted_positions = mapping[word_positions(predicted_words)]
    viewpoint_at = dict(
        zip(predicted_positions.tolist(), boundaries(predicted).tolist(), strict=True)
    )
    exact = within_one = 0
    for position, viewpoint in zip(word_positions(human_words), boundaries(human), strict=True):
        found = viewpoint_at.get(int(position))
        if found is not None:
            exact += found == viewpoint
            within_one += abs(found - viewpoint) <= 1
    # The predicted sub-instruction of each human word: how many predicted boundaries precede it.
    owner = np.searchsorted(np.sort(predicted_positions), np.arange(len(flat_human)), "right")
    iou_sum, start = 0.0, 0
    for words, chunk in zip(human_words, human, strict=True):
        owners = owner[start : start + len(words)] if words else owner[start : start + 1]
        start += len(words)
        span = [predicted[int(owners.min())][0], predicted[int(owners.max())][1]]
        iou_sum += chunk_iou(span, chunk)
    return Agreement(len(human) - 1, exact, within_one, len(human), iou_sum)


class SplitAgreement(NamedTuple):
    """Counts of a splitter against human sub-instructions, summed over instructions."""

    instructions: int
    same_count: int
    true_boundaries: int  # predicted boundaries at a human boundary's word position
    predicted_boundaries: int
    human_boundaries: int

    def __add__(self, other: SplitAgreement) -> SplitAgreement:  # type: ignore[override]
        return SplitAgreement(*(a + b for a, b in zip(self, other, strict=True)))

    def summary(self) -> dict[str, float | int]:
        """`instructions`, `same_count` (share), boundary `precision`, `recall` and `f1`."""
        precision = self.true_boundaries / max(self.predicted_boundaries, 1)
        recall = self.true_boundaries / max(self.human_boundaries, 1)
        return {
            "instructions": self.instructions,
            "same_count": self.same_count / max(self.instructions, 1),
            "precision": precision,
            "recall": recall,
            "f1": 2 * precision * recall / max(precision + recall, 1e-12),
        }


NO_SPLIT_AGREEMENT = SplitAgreement(0, 0, 0, 0, 0)


def split_agreement(
    predicted_words: Sequence[Sequence[str]], human_words: Sequence[Sequence[str]]
) -> SplitAgreement:
    """A split of one instruction against the human one: same number of sub-instructions, and
    boundaries at the same word position (mapped as in `word_matched_agreement`)."""
    mapping = _position_map(
        [w for sub in predicted_words for w in sub], [w for sub in human_words for w in sub]
    )
    predicted = set(mapping[word_positions(predicted_words)].tolist())
    human = set(word_positions(human_words).tolist())
    return SplitAgreement(
        1,
        int(len(predicted_words) == len(human_words)),
        len(predicted & human),
        len(predicted_words) - 1,
        len(human_words) - 1,
    )
