"""Monotone alignment of sub-instructions to sub-paths: a dynamic program over chunk scores.

A cut of a path of n viewpoints into K sub-paths is K 0-based ranges `[s_k, e_k]` with
`s_0 = 0`, `e_{K-1} = n - 1` and `s_{k+1} = e_k` (consecutive sub-paths share a viewpoint;
`s_k = e_k` is a one-viewpoint sub-path, a sub-instruction that only turns or stops). Its score
is the sum over sub-instructions of `w . phi(k, s_k, e_k)`, a linear score of the features
`FEATURES` of sub-instruction k taking that range; `align_chunks` returns the best cut
(a Viterbi pass over `[K, n, n]` scores, O(K n^2)).

The features compare the proportional prior (a sub-instruction's share of the words against
its share of the viewpoints and metres) with what the graph shows: the turn words of a
sub-instruction against the path's turns where its sub-path starts, inside it and where it
ends, "stairs" against edges that climb, "stop" / "wait" against a one-viewpoint sub-path.
The weights are learnt by the averaged structured perceptron (Collins, EMNLP 2002) with
loss-augmented decoding over human-annotated cuts (`fit_weights`).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from lrxr.alignment.cues import (
    CUES,
    STAIR_RISE,
    TURN_THRESHOLDS,
    PathGeometry,
    cue_vector,
    path_geometry,
    sentence_words,
)
from lrxr.alignment.features import FEATURES
from lrxr.alignment.weights import weight_vector

__all__ = [
    "FEATURES",
    "align_chunks",
    "align_sub_paths",
    "chunk_features",
    "cut_score",
    "fit_weights",
]

_CUE = {name: i for i, name in enumerate(CUES)}


def _turn_classes(turn: np.ndarray) -> dict[str, np.ndarray]:
    """`[n]` 0/1 per class of the turn at each viewpoint; none at the last viewpoint."""
    side, back = TURN_THRESHOLDS
    real = np.arange(turn.size) < turn.size - 1
    magnitude = np.abs(turn)
    classes = {
        "left": (turn < -side) & (magnitude <= back),
        "right": (turn > side) & (magnitude <= back),
        "around": magnitude > back,
        "straight": magnitude <= side,
    }
    return {name: (value & real).astype(np.float32) for name, value in classes.items()}


def chunk_features(sub_instructions: Sequence[str], geometry: PathGeometry) -> np.ndarray:
    """`[K, n, n, len(FEATURES)]` float32 features of sub-instruction k on range `[s, e]`
    (zero where `s > e`).

    Args:
      sub_instructions: the K texts, in order.
      geometry: the path's `lrxr.alignment.cues.path_geometry`.
    """
    n = geometry.turn.size
    counts = np.array([max(1, len(sentence_words(t))) for t in sub_instructions], np.float64)
    share = counts / counts.sum()
    cumulative = np.cumsum(share)
    smoothed = np.cumsum(counts + 2) / (counts + 2).sum()
    cues = np.stack([cue_vector(t) for t in sub_instructions])  # [K, C]
    k = np.arange(len(sub_instructions))[:, None, None]
    s = np.arange(n)[None, :, None]
    e = np.arange(n)[None, None, :]
    single = (s == e).astype(np.float32)
    metres = np.concatenate([[0.0], np.cumsum(geometry.length)])
    climbing = np.abs(geometry.rise) > STAIR_RISE
    stairs_before = np.concatenate([[0.0], np.cumsum(climbing)])
    turns = _turn_classes(geometry.turn)

    def inside(values):
        """How many of `values` lie strictly between s and e."""
        before = np.concatenate([[0.0], np.cumsum(values)])
        return np.maximum(before[e] - before[np.minimum(s + 1, n)], 0.0)

    def cue(name):
        return cues[:, _CUE[name]][:, None, None]

    last = (k == len(sub_instructions) - 1).astype(np.float32)
    first = (k == 0).astype(np.float32)
    motion, stop = cue("motion"), cue("stop")
    named_turn = np.maximum.reduce([cue("left"), cue("right"), cue("around")])
    turn_word = np.maximum(named_turn, cue("turn"))
    any_turn = turns["left"] + turns["right"] + turns["around"]
    climbs = stairs_before[e] - stairs_before[s]
    heights = np.concatenate([[0.0], np.cumsum(geometry.rise)])
    rise = heights[e] - heights[s]
    total_climbs = max(1.0, stairs_before[-1])
    start_turn = any_turn[s]
    end_turn = np.where(e < n - 1, any_turn[e], 0.0)
    features = {
        "boundary_offset": (1 - last) * np.abs(e - cumulative[:, None, None] * (n - 1)),
        "boundary_offset_sq": (1 - last) * (e - cumulative[:, None, None] * (n - 1)) ** 2,
        "boundary_signed_offset": (1 - last) * (e - cumulative[:, None, None] * (n - 1)),
        "boundary_place": (1 - last) * e / (n - 1),
        "length_offset": np.abs(e - s - share[:, None, None] * (n - 1)),
        "metre_offset": np.abs(
            (metres[e] - metres[s]) / max(metres[-1], 1e-6) - share[:, None, None]
        ),
        "single": single,
        "single_stop": single * stop,
        "single_motion": single * motion,
        "single_turn_only": single * turn_word * (1 - motion),
        "single_first": single * first,
        "single_last": single * last,
        "single_stairs": single * cue("stairs"),
        "left_at_start": cue("left") * turns["left"][s],
        "right_at_start": cue("right") * turns["right"][s],
        "around_at_start": cue("around") * turns["around"][s],
        "straight_at_start": cue("straight") * turns["straight"][s],
        "wrong_side_at_start": cue("left") * turns["right"][s] + cue("right") * turns["left"][s],
        "left_inside": cue("left") * np.minimum(inside(turns["left"]), 1.0),
        "right_inside": cue("right") * np.minimum(inside(turns["right"]), 1.0),
        "left_at_end": cue("left") * np.where(e < n - 1, turns["left"][e], 0.0),
        "right_at_end": cue("right") * np.where(e < n - 1, turns["right"][e], 0.0),
        "unnamed_turns_inside": (1 - turn_word) * inside(any_turn),
        "stairs_share": cue("stairs") * climbs / total_climbs,
        "stairs_missing": cue("stairs") * (climbs == 0) * (stairs_before[-1] > 0),
        "unnamed_stairs": (1 - np.maximum.reduce([cue("stairs"), cue("up"), cue("down")])) * climbs,
        "turn_word_no_turn": named_turn * ((start_turn + end_turn + inside(any_turn)) == 0),
        "ends_at_turn": (1 - last) * end_turn,
        "ends_at_turn_size": (1 - last)
        * np.where(e < n - 1, np.abs(geometry.turn[e]) / np.pi, 0.0),
        "one_edge": (e == s + 1).astype(np.float32),
        "two_edges": (e == s + 2).astype(np.float32),
        "single_short": single * (counts <= 3)[:, None, None],
        "single_words": single * np.log(counts)[:, None, None],
        "up_down_matches": cue("up") * (rise > STAIR_RISE) + cue("down") * (rise < -STAIR_RISE),
        "up_down_opposite": cue("up") * (rise < -STAIR_RISE) + cue("down") * (rise > STAIR_RISE),
        "first_one_edge": first * (e == s + 1),
        "last_one_edge": last * (e == s + 1),
        "smoothed_offset": (1 - last) * np.abs(e - smoothed[:, None, None] * (n - 1)),
        "long_words_edges": cue("far") * (e - s),
    }
    assert tuple(features) == FEATURES  # one expression per named feature
    stacked = np.stack(np.broadcast_arrays(*(features[f] for f in FEATURES)), axis=-1)
    return np.where((s <= e)[..., None], stacked, 0.0).astype(np.float32)


def _viterbi(scores: np.ndarray) -> list[tuple[int, int]]:
    """The best monotone cut of `[K, n, n]` chunk scores (ties: the earlier boundary)."""
    num_subs, n, _ = scores.shape
    valid = np.triu(np.ones((n, n), bool))
    scores = np.where(valid, scores, -np.inf)
    best = np.full(n, -np.inf)
    best[0] = 0.0
    back = np.zeros((num_subs, n), np.int64)
    for k in range(num_subs):
        total = best[:, None] + scores[k]  # [start, end]
        back[k] = np.argmax(total, axis=0)
        best = total[back[k], np.arange(n)]
    ends = [n - 1]
    for k in range(num_subs - 1, 0, -1):
        ends.append(int(back[k, ends[-1]]))
    ends = ends[::-1]
    starts = [0, *ends[:-1]]
    return list(zip(starts, ends, strict=True))


def align_chunks(features: np.ndarray, weights: np.ndarray) -> list[tuple[int, int]]:
    """The best cut: K 0-based inclusive `(start, end)` ranges, monotone and chained.

    Args:
      features: `[K, n, n, F]` from `chunk_features`.
      weights: `[F]` weights of `FEATURES`.
    """
    return _viterbi(features @ np.asarray(weights, np.float32))


def cut_score(features: np.ndarray, cut: Sequence[tuple[int, int]]) -> np.ndarray:
    """`[F]` summed features of a cut (0-based inclusive ranges)."""
    return sum(features[k, s, e] for k, (s, e) in enumerate(cut))


def fit_weights(
    examples: Sequence[tuple[np.ndarray, Sequence[tuple[int, int]]]],
    *,
    initial: np.ndarray,
    epochs: int = 10,
    margin: float = 0.0,
) -> np.ndarray:
    """Averaged structured-perceptron weights (deterministic: examples in the given order).

    Args:
      examples: `(chunk_features, human cut)` pairs, the cut as 0-based inclusive ranges.
      initial: `[F]` starting weights (e.g. the proportional prior alone).
      epochs: passes over `examples`.
      margin: loss-augmented decoding (Taskar et al., NeurIPS 2003): while fitting, a cut scores
        `margin` more for each boundary it puts off the human one, so the weights learn to
        beat the human cut's rivals by a margin that grows with their error.

    Returns:
      `[F]` float64 weights: the average of the weights after every example of every epoch.

    Raises:
      ValueError: no examples, or fewer than one epoch.
    """
    if not examples or epochs < 1:
        raise ValueError(
            f"fit_weights needs examples and epochs >= 1 (got {len(examples)} "
            f"examples, {epochs} epochs)"
        )
    weights = np.asarray(initial, np.float64).copy()
    total = np.zeros_like(weights)
    steps = 0
    for _ in range(epochs):
        for features, cut in examples:
            ends = np.array([e for _, e in cut])
            # Loss-augmented decoding: every boundary off the human one earns `margin`.
            loss = margin * (np.arange(features.shape[2])[None, :] != ends[:, None])
            loss[-1] = 0.0
            predicted = _viterbi(features @ weights + loss[:, None, :])
            if predicted != list(map(tuple, cut)):
                weights += cut_score(features, cut) - cut_score(features, predicted)
            total += weights
            steps += 1
    return total / steps


def align_sub_paths(
    sub_instructions: Sequence[str],
    positions,
    heading: float,
    *,
    weights: np.ndarray | None = None,
) -> list[list[int]]:
    """One sub-path per sub-instruction: FG-R2R `chunk_view` ranges of the best cut.

    Args:
      sub_instructions: the K sub-instructions of one instruction, in order (texts).
      positions: `[n, 3]` positions of the path's viewpoints (metres, z up), n >= 2.
      heading: the episode's initial heading (radians, R2R convention).
      weights: `[len(FEATURES)]`, default `lrxr.alignment.weights.VAL_SEEN_WEIGHTS`.

    Returns:
      K `[start, end]` ranges, 1-based and inclusive: the first starts at 1, the last ends at n,
      each starts where the one before ends.

    Raises:
      ValueError: no sub-instruction, one without words, or a path of fewer than 2 viewpoints.
    """
    if not sub_instructions:
        raise ValueError("sub_instructions is empty: an instruction needs at least one")
    for k, text in enumerate(sub_instructions):
        if not isinstance(text, str) or not sentence_words(text):
            raise ValueError(f"sub_instructions[{k}] holds no word: {text!r}")
    positions = np.asarray(positions, np.float64)
    if positions.ndim != 2 or positions.shape[1] != 3:
        raise ValueError(f"positions must be [n, 3], got shape {positions.shape}")
    if positions.shape[0] < 2:
        raise ValueError(
            f"the path has {positions.shape[0]} viewpoint(s): a path to cut needs at least 2"
        )
    weights = weight_vector() if weights is None else np.asarray(weights, np.float64)
    features = chunk_features(sub_instructions, path_geometry(positions, heading))
    return [[s + 1, e + 1] for s, e in align_chunks(features, weights)]
