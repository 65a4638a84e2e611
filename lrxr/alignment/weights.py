"""The aligner's weights: the proportional prior alone, and those fitted on FG-R2R val_seen.

`VAL_SEEN_WEIGHTS` are `records.fit_fgr2r_weights` over FG-R2R val_seen's annotated episodes
in file order, from `PROPORTIONAL_WEIGHTS`, `FIT_EPOCHS` epochs, rounded to 4 decimals
(`experiments.align` refits them and records whether the refit still gives these). They were
fitted on val_seen only: every val_seen agreement figure of the aligner is a figure on its
training data; val_unseen was never used.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from lrxr.alignment.aligner import FEATURES

__all__ = ["FIT_EPOCHS", "PROPORTIONAL_WEIGHTS", "VAL_SEEN_WEIGHTS", "weight_vector"]

FIT_EPOCHS = 10

PROPORTIONAL_WEIGHTS: dict[str, float] = {"boundary_offset": -1.0}
"""Each boundary as near as it can be to its share of the words: the proportional cut."""

VAL_SEEN_WEIGHTS: dict[str, float] = {
    "boundary_offset": 17.1252,
    "boundary_offset_sq": -14.0067,
    "length_offset": 4.1202,
    "metre_offset": 0.1272,
    "single": -15.735,
    "single_stop": 9.4328,
    "single_motion": -4.7503,
    "single_turn_only": 4.8484,
    "single_first": 2.139,
    "single_last": 15.748,
    "single_stairs": 0.1615,
    "left_at_start": 8.7074,
    "right_at_start": 4.7443,
    "around_at_start": -4.7261,
    "straight_at_start": 4.0346,
    "wrong_side_at_start": -2.2334,
    "left_inside": 4.2949,
    "right_inside": 2.4598,
    "left_at_end": 4.4069,
    "right_at_end": 3.2393,
    "unnamed_turns_inside": 0.0153,
    "stairs_share": 8.6049,
    "stairs_missing": -1.9627,
    "unnamed_stairs": -2.6613,
    "turn_word_no_turn": 1.8132,
    "ends_at_turn": 1.3498,
    "ends_at_turn_size": 4.3672,
    "one_edge": 1.679,
    "two_edges": 0.3833,
    "single_short": 0.7287,
    "single_words": -4.5655,
    "up_down_matches": -0.6854,
    "up_down_opposite": -4.3854,
}


def weight_vector(weights: Mapping[str, float] = VAL_SEEN_WEIGHTS) -> np.ndarray:
    """`[len(FEATURES)]` float64 in `FEATURES` order (0 for a feature not named).

    Raises:
      ValueError: a name that is not a feature.
    """
    unknown = sorted(set(weights) - set(FEATURES))
    if unknown:
        raise ValueError(f"unknown aligner features {unknown}; the features are {FEATURES}")
    return np.array([float(weights.get(name, 0.0)) for name in FEATURES], np.float64)
