"""The paired bootstrap on cases with a known answer, pooled ratios, Kendall's tau against scipy."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.stats
from hypothesis import given, settings
from hypothesis import strategies as st

from lrxr.stats import (
    Interval,
    Pooled,
    bootstrap_values,
    kendall_tau,
    paired_difference,
    tau_interval,
    verdict,
)


def _model(seed: int, seeds: int = 3, episodes: int = 200, p: float = 0.4) -> Pooled:
    rng = np.random.default_rng(seed)
    return Pooled.mean((rng.random((seeds, episodes)) < p).astype(float))


def test_identical_models_give_an_interval_around_zero_and_no_verdict():
    a = _model(0)
    difference = paired_difference(a, a, draws=2000, seed=1)
    assert difference.estimate == 0.0
    assert difference.low < 0 < difference.high  # the seeds are resampled apart
    assert verdict(difference, "above") == verdict(difference, "below") == "inconclusive"
    one_seed = Pooled.mean(a.numerator[:1])
    exact = paired_difference(one_seed, one_seed, draws=500)
    assert (exact.low, exact.high) == (0.0, 0.0)  # same episodes, the only seed: no spread


def test_a_constant_shift_is_recovered_with_its_sign():
    a = _model(0, seeds=1)
    shifted = Pooled.mean(a.numerator + 0.05)
    up = paired_difference(shifted, a, draws=1000)
    assert up.estimate == pytest.approx(0.05)
    assert (up.low, up.high) == pytest.approx((0.05, 0.05))  # paired: episode noise cancels
    assert verdict(up, "above") == "holds" and verdict(up, "below") == "reversed"
    # With seeds resampled apart the interval widens but stays around the shift.
    b = _model(1)
    down = paired_difference(Pooled.mean(b.numerator - 0.1), b, draws=2000)
    assert down.estimate == pytest.approx(-0.1)
    assert down.contains(-0.1) and down.high < 0
    assert verdict(down, "above") == "reversed" and verdict(down, "below") == "holds"


def test_the_interval_narrows_with_pairing_and_covers_a_real_gap():
    # Two models that differ on 10% of 400 shared episodes: pairing sees through the noise
    # of which episodes are easy.
    rng = np.random.default_rng(0)
    easy = rng.random(400) < 0.5
    better = easy | (rng.random(400) < 0.1)
    a, b = Pooled.mean(better.astype(float)), Pooled.mean(easy.astype(float))
    paired = paired_difference(a, b, draws=2000)
    assert paired.low > 0 and paired.contains(a.value() - b.value())
    unpaired = np.quantile(
        bootstrap_values([a], draws=2000, seed=1)[:, 0]
        - bootstrap_values([b], draws=2000, seed=2)[:, 0],
        [0.025, 0.975],
    )
    assert paired.high - paired.low < (unpaired[1] - unpaired[0]) / 2


def test_pooled_ratios_are_recomputed_from_the_resampled_sums():
    sums = np.array([[1.5, 0.5, 2.0, 0.0]])  # sub-trajectory nDTW sums of 4 episodes
    landmarks = np.array([3.0, 1.0, 2.0, 1.0])
    sa = Pooled(sums, landmarks)
    assert sa.value() == pytest.approx(4.0 / 7.0)  # pooled, not the mean of ratios
    counts = np.array([[2, 0, 1, 1], [0, 4, 0, 0], [1, 1, 1, 1]])
    seeds = np.ones((3, 1))
    expected = [(3.0 + 2.0) / (6 + 2 + 1), 2.0 / 4.0, 4.0 / 7.0]
    np.testing.assert_allclose(sa.resampled(counts, seeds), expected)
    # A count scaled to the split: the total on the episodes as drawn.
    ln = Pooled.mean([[1, 0, 3, 2]], scale=4)
    assert ln.value() == 6.0
    np.testing.assert_allclose(ln.resampled(counts, seeds), [2 + 3 + 2, 0, 6])


def test_seeds_are_resampled_per_model_and_averaged():
    per_seed = Pooled.mean([[0.0, 0.0], [1.0, 1.0]])
    assert per_seed.value() == 0.5
    values = per_seed.resampled(np.array([[1, 1]]), np.array([[2, 0]]))
    assert values.tolist() == [0.0]  # seed 0 drawn twice
    draws = bootstrap_values([per_seed], draws=4000, seed=0)[:, 0]
    assert set(np.round(draws, 6)) == {0.0, 0.5, 1.0}
    assert np.mean(draws == 0.5) == pytest.approx(0.5, abs=0.03)


def test_the_bootstrap_is_deterministic_and_checks_its_inputs():
    a, b = _model(0), _model(1)
    first = paired_difference(a, b, draws=1000, seed=7)
    assert paired_difference(a, b, draws=1000, seed=7) == first
    assert paired_difference(a, b, draws=1000, seed=8) != first
    with pytest.raises(ValueError, match="different episodes"):
        paired_difference(a, _model(2, episodes=10))
    with pytest.raises(ValueError, match="not \\[seeds, episodes\\]"):
        Pooled(np.ones((2, 3)), np.ones(4))


def test_the_verdict_reads_the_interval_against_a_threshold():
    def around(low, high):
        return Interval(0.5 * (low + high), low, high, 0.95, 100)

    assert verdict(around(0.01, 0.03), "above") == "holds"
    assert verdict(around(-0.03, -0.01), "above") == "reversed"
    assert verdict(around(-0.01, 0.03), "above") == "inconclusive"
    assert verdict(around(0.0, 0.03), "above") == "inconclusive"  # touching is not beyond
    # "No better by more than 2 points": the whole interval below the margin.
    assert verdict(around(-0.01, 0.015), "below", 0.02) == "holds"
    assert verdict(around(0.025, 0.05), "below", 0.02) == "reversed"
    assert verdict(around(0.01, 0.03), "below", 0.02) == "inconclusive"
    with pytest.raises(ValueError, match="side"):
        verdict(around(0, 1), "higher")


@settings(max_examples=60, deadline=None)
@given(
    st.integers(min_value=2, max_value=9).flatmap(
        lambda n: st.tuples(
            st.lists(st.integers(0, 4), min_size=n, max_size=n),
            st.lists(st.integers(0, 4), min_size=n, max_size=n),
        )
    )
)
def test_kendall_tau_is_scipys_tau_b_with_ties(pair):
    x, y = pair
    expected = scipy.stats.kendalltau(x, y).statistic
    found = float(kendall_tau(x, y))
    if np.isnan(expected):
        assert np.isnan(found)
    else:
        assert found == pytest.approx(expected, abs=1e-12)


def test_kendall_tau_of_orderings_and_of_many_rows():
    x = [26.7, 18.6, 24.2, 20.7]
    assert kendall_tau(x, x) == 1.0
    assert kendall_tau(x, [-v for v in x]) == -1.0
    assert kendall_tau(x, [2 * v + 1 for v in x]) == 1.0  # only the order counts
    rows = np.random.default_rng(0).random((5, 4))
    expected = [scipy.stats.kendalltau(x, r).statistic for r in rows]
    np.testing.assert_allclose(kendall_tau(x, rows), expected)


def test_tau_interval_of_well_separated_models_is_one():
    paper = [10.0, 20.0, 30.0]
    models = [Pooled.mean(np.full((2, 50), v / 100)) for v in paper]
    tau = tau_interval(paper, models, draws=500)
    assert (tau.estimate, tau.low, tau.high) == (1.0, 1.0, 1.0)
    noisy = [_model(s, p=p) for s, p in enumerate((0.3, 0.32, 0.34))]
    tau = tau_interval(paper, noisy, draws=1000)
    assert -1.0 <= tau.low <= tau.estimate <= tau.high <= 1.0 and tau.low < tau.high
    with pytest.raises(ValueError, match="3 reference values, 2 models"):
        tau_interval(paper, models[:2])


def test_tau_of_tied_models_is_undefined_without_a_warning():
    tied = [Pooled.mean(np.full((2, 20), 0.5)) for _ in range(3)]
    with np.errstate(all="raise"):
        tau = tau_interval([1.0, 2.0, 3.0], tied, draws=200)
    assert np.isnan(tau.estimate) and np.isnan(tau.low) and np.isnan(tau.high)
