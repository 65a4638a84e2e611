"""The aligner's weights: the proportional prior alone, and those fitted on FG-R2R val_seen.

`VAL_SEEN_WEIGHTS` are `records.fit_fgr2r_weights` over FG-R2R val_seen's annotated episodes
in file order, from `PROPORTIONAL_WEIGHTS`, `FIT_EPOCHS` epochs with margin `FIT_MARGIN` (chosen
by 5-fold cross-validation within val_seen), rounded to 4 decimals
(`experiments.align` refits them and records whether the refit still gives these). They were
fitted on val_seen only: every val_seen agreement figure of the aligner is a figure on its
training data; val_unseen was never used.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from lrxr.alignment.features import FEATURES

__all__ = ["FIT_EPOCHS", "FIT_MARGIN", "PROPORTIONAL_WEIGHTS", "VAL_SEEN_WEIGHTS", "weight_vector"]

FIT_EPOCHS = 10
FIT_MARGIN = 20.0

PROPORTIONAL_WEIGHTS: dict[str, float] = {"boundary_offset": -1.0}
"""Each boundary as near as it can be to its share of the words: the proportional cut."""

VAL_SEEN_WEIGHTS: dict[str, float] = {
    "boundary_offset": 9.7384,
    "boundary_offset_sq": -14.6444,
    "boundary_signed_offset": 5.8176,
    "boundary_place": 4.4353,
    "length_offset": 13.1627,
    "metre_offset": -14.7673,
    "single": -31.5976,
    "single_stop": 21.739,
    "single_motion": -16.7437,
    "single_turn_only": 2.5548,
    "single_first": 9.4144,
    "single_last": 38.0935,
    "single_stairs": -4.0954,
    "left_at_start": 24.2719,
    "right_at_start": 10.4697,
    "around_at_start": -4.9529,
    "straight_at_start": 10.6486,
    "wrong_side_at_start": -8.8676,
    "left_inside": 9.3012,
    "right_inside": 5.7244,
    "left_at_end": 10.0786,
    "right_at_end": 13.7094,
    "unnamed_turns_inside": 1.8948,
    "stairs_share": 18.6637,
    "stairs_missing": -5.2785,
    "unnamed_stairs": -5.1803,
    "turn_word_no_turn": 5.3572,
    "ends_at_turn": 3.8629,
    "ends_at_turn_size": 18.292,
    "one_edge": 4.2018,
    "two_edges": 2.6275,
    "single_short": 4.6983,
    "single_words": -5.1023,
    "up_down_matches": -4.2981,
    "up_down_opposite": -17.0093,
    "first_one_edge": 2.1438,
    "last_one_edge": 17.2296,
    "smoothed_offset": -5.4651,
    "long_words_edges": 4.5029,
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
