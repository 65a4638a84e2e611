"""The names of the aligner's features, in the order of its weight vector: one module that
`lrxr.alignment.aligner` (which computes them) and `lrxr.alignment.weights` (which names their
weights) both read, so neither imports the other's."""

from __future__ import annotations

__all__ = ["FEATURES"]

FEATURES = (
    "boundary_offset",  # |e - cumulative word share * (n - 1)|, all but the last
    "boundary_offset_sq",
    "boundary_signed_offset",  # e - cumulative word share * (n - 1), all but the last
    "boundary_place",  # e / (n - 1), all but the last
    "length_offset",  # |e - s - word share * (n - 1)|
    "metre_offset",  # |metres share - word share|
    "single",  # e == s
    "single_stop",
    "single_motion",
    "single_turn_only",  # a turn word and no motion word
    "single_first",
    "single_last",
    "single_stairs",
    "left_at_start",
    "right_at_start",
    "around_at_start",
    "straight_at_start",
    "wrong_side_at_start",
    "left_inside",
    "right_inside",
    "left_at_end",
    "right_at_end",
    "unnamed_turns_inside",
    "stairs_share",  # "stairs": the share of the path's climbing edges in the sub-path
    "stairs_missing",  # "stairs" but no climbing edge
    "unnamed_stairs",  # climbing edges without "stairs", "up" or "down"
    "turn_word_no_turn",  # a turn word, no turn at the start, inside or at the end
    "ends_at_turn",  # the path turns where the sub-path ends (all but the last)
    "ends_at_turn_size",  # |turn| / pi there
    "one_edge",  # e == s + 1
    "two_edges",
    "single_short",  # e == s and at most three words
    "single_words",  # e == s times log(words)
    "up_down_matches",  # "up" on a rising or "down" on a falling sub-path
    "up_down_opposite",
    "first_one_edge",
    "last_one_edge",
    "smoothed_offset",  # |e - cumulative share of (words + 2) * (n - 1)|, all but the last
    "long_words_edges",  # "until", "end", "all the way", "down the hall": edges of the sub-path
)
