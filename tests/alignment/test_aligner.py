"""`lrxr.alignment.align_sub_paths`: cuts whose answer is known, monotone chained cover of any
path, clear errors, the committed weights as the val_seen fit, and real FG-R2R records."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from lrxr.alignment import (
    PROPORTIONAL_WEIGHTS,
    align_sub_paths,
    fit_fgr2r_weights,
    human_chunks,
    path_geometry,
    path_positions,
    proportional_chunks,
    same_subs_agreement,
    sentence_words,
    weight_vector,
)
from lrxr.alignment.agreement import NO_AGREEMENT
from lrxr.alignment.aligner import align_chunks, chunk_features, cut_score, fit_weights
from lrxr.data import load_fgr2r

EAST = np.pi / 2  # R2R heading of +x


def corner(turn: str) -> np.ndarray:
    """Five viewpoints east along x, then two north (`left`) or south (`right`)."""
    side = 1.0 if turn == "left" else -1.0
    east = [[2.0 * i, 0.0, 0.0] for i in range(5)]
    return np.array(east + [[8.0, side * 2.0 * j, 0.0] for j in (1, 2)])


def words(subs):
    return [len(sentence_words(s)) for s in subs]


@pytest.mark.parametrize("turn", ["left", "right"])
def test_the_turn_word_cuts_where_the_path_turns(turn):
    subs = ["walk down the long hallway", f"turn {turn} and walk to the door", "stop"]
    chunks = align_sub_paths(subs, corner(turn), EAST)
    # The path turns at viewpoint 5; word shares alone would cut at 3.
    assert proportional_chunks(words(subs), 7)[0] == [1, 3]
    assert chunks == [[1, 5], [5, 7], [7, 7]]  # "stop": one viewpoint, at the goal


def test_stairs_take_the_climbing_edges():
    positions = np.array(
        [[0, 0, 0], [2, 0, 0], [4, 0, 0], [5, 0, 0.8], [6, 0, 1.6], [7, 0, 2.4], [9, 0, 2.4]],
        np.float64,
    )
    subs = [
        "walk across the living room towards the kitchen and the big window",
        "go up the stairs",
        "stop at the top",
    ]
    climbing = {(3, 4), (4, 5), (5, 6)}  # 1-based edges

    def climbs(chunk):
        return len(climbing & {(v, v + 1) for v in range(chunk[0], chunk[1])})

    ours = align_sub_paths(subs, positions, EAST)[1]
    assert climbs(ours) >= 2 > climbs(proportional_chunks(words(subs), 7)[1])


def test_the_proportional_weights_give_the_proportional_cut():
    positions = corner("left")
    for subs in (["a b c", "d"], ["a", "b c d e f g", "h i"], ["one two", "three", "four five"]):
        assert align_sub_paths(
            subs, positions, EAST, weights=weight_vector(PROPORTIONAL_WEIGHTS)
        ) == proportional_chunks(words(subs), 7)


@pytest.mark.parametrize(
    ("subs", "positions", "message"),
    [
        ([], corner("left"), "sub_instructions is empty"),
        (["walk", " , "], corner("left"), r"sub_instructions\[1\] holds no word"),
        (["walk"], np.zeros((1, 3)), "the path has 1 viewpoint"),
        (["walk"], np.zeros((4, 2)), r"positions must be \[n, 3\]"),
    ],
)
def test_bad_input_is_a_value_error_naming_it(subs, positions, message):
    with pytest.raises(ValueError, match=message):
        align_sub_paths(subs, positions, 0.0)


def test_unknown_weight_names_are_a_value_error():
    with pytest.raises(ValueError, match="unknown aligner features"):
        weight_vector({"boundary_ofset": 1.0})


@settings(max_examples=60, deadline=None)
@given(
    st.lists(
        st.sampled_from(["walk", "turn left", "stop", "go up the stairs and wait"]),
        min_size=1,
        max_size=8,
    ),
    st.integers(2, 9),
    st.integers(0, 2**31 - 1),
)
def test_any_cut_is_monotone_chained_and_covers_the_path(subs, n, seed):
    rng = np.random.default_rng(seed)
    positions = np.cumsum(rng.normal(0, 2, (n, 3)), axis=0)
    chunks = align_sub_paths(subs, positions, float(rng.uniform(0, 2 * np.pi)))
    assert len(chunks) == len(subs)
    assert chunks[0][0] == 1 and chunks[-1][1] == n
    assert all(1 <= s <= e <= n for s, e in chunks)
    assert all(a[1] == b[0] for a, b in zip(chunks[:-1], chunks[1:], strict=True))


def test_fit_weights_is_the_averaged_perceptron():
    features = chunk_features(
        ["walk down the hall", "turn left", "stop"], path_geometry(corner("left"), EAST)
    )
    initial = weight_vector(PROPORTIONAL_WEIGHTS)
    predicted = align_chunks(features, initial)
    # The prediction as the human cut: no mistake, no update.
    np.testing.assert_array_equal(fit_weights([(features, predicted)], initial=initial), initial)
    human = [(0, 1), (1, 1), (1, 6)]
    assert predicted != human
    # One mistake on one example in one epoch: one update, and the average is that weights.
    step = cut_score(features, human) - cut_score(features, predicted)
    fitted = fit_weights([(features, human)], initial=initial, epochs=1)
    np.testing.assert_allclose(fitted, initial + step, rtol=1e-6)
    with pytest.raises(ValueError, match="needs examples"):
        fit_weights([], initial=initial)


@pytest.fixture(scope="module")
def fgr2r(data_dir, real_graphs):
    return {
        split: [
            e
            for e in load_fgr2r(data_dir / "FGR2R" / f"FGR2R_{split}.json", real_graphs)
            if e.sub_paths is not None
        ]
        for split in ("val_seen", "val_unseen")
    }


def test_the_committed_weights_are_the_val_seen_fit(fgr2r, real_graphs):
    refit = fit_fgr2r_weights(fgr2r["val_seen"], real_graphs)
    np.testing.assert_array_equal(np.round(refit, 4), weight_vector())


def test_on_real_val_unseen_records_it_beats_the_proportional_cut(fgr2r, real_graphs):
    ours = proportional = NO_AGREEMENT
    for episode in fgr2r["val_unseen"][:300]:
        human = human_chunks(episode)
        positions = path_positions(real_graphs, episode.scan, episode.path)
        chunks = align_sub_paths(episode.sub_instructions, positions, episode.heading)
        assert chunks[0][0] == 1 and chunks[-1][1] == len(episode.path)
        ours += same_subs_agreement(chunks, human)
        share = proportional_chunks(words(episode.sub_instructions), len(episode.path))
        proportional += same_subs_agreement(share, human)
    assert ours.exact > proportional.exact and ours.within_one > proportional.within_one
