"""Paired bootstrap statistics over models scored on the same episodes.

Every table metric of a model trained with `S` seeds and scored on `E` episodes is a ratio of
per-episode sums (`Pooled`): SR, SPL, nDTW and SDTW are means over episodes, SA and SSA pool
the sub-trajectories' nDTW / SDTW (the sum over episodes divided by their landmarks), LN is the
split's failure count. A draw of the bootstrap (Efron & Tibshirani 1993, the percentile
interval) resamples

- the episodes: `E` of them with replacement, **the same draw for every model**, since all are
  scored on the same episodes (what makes the comparison paired);
- the seeds: `S` of each model's seeds with replacement, **independently per model**, since the
  seeds of two models are separate trainings. (Seed `s` of every table model starts from the
  same initial parameters, so pairing seeds by index would be defensible too; resampling them
  apart is the conservative choice: it keeps the whole seed-to-seed spread.)

and recomputes each model's metric from the resampled sums, so a pooled ratio stays the
split's ratio and not a mean of per-episode ratios. From the draws: `paired_difference`
(model a minus model b), `kendall_tau` and `tau_interval` (how well our models' order agrees
with the paper's), and `verdict` (is an interval on the claimed side of a threshold).
Deterministic: every function that draws takes a `seed` for `np.random.default_rng`.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator, Sequence
from typing import Literal

import numpy as np

__all__ = [
    "Interval",
    "Pooled",
    "Verdict",
    "bootstrap_values",
    "kendall_tau",
    "paired_difference",
    "tau_interval",
    "verdict",
]

# Draws are processed in blocks of about this many episode counts (memory, not results).
_BLOCK_CELLS = 1_000_000


@dataclasses.dataclass(frozen=True)
class Pooled:
    """A metric of `S` seeds over `E` episodes as a ratio of sums.

    Seed `s`'s value is `scale * numerator[s].sum() / denominator.sum()`; the model's is the
    mean over its seeds (what `result.json` reports).

    Attributes:
      numerator: [S, E] each seed's per-episode sum (a metric value, or a sum over the
        episode's sub-trajectories).
      denominator: [E] what each episode counts for (1 for a mean, its landmarks for SA).
      scale: a constant factor (the split's episodes, for a count such as LN).
    """

    numerator: np.ndarray  # [S, E]
    denominator: np.ndarray  # [E]
    scale: float = 1.0

    def __post_init__(self):
        numerator = np.atleast_2d(np.asarray(self.numerator, dtype=float))
        denominator = np.asarray(self.denominator, dtype=float)
        if numerator.ndim != 2 or denominator.shape != numerator.shape[1:]:
            raise ValueError(
                f"Pooled: numerator {numerator.shape} is not [seeds, episodes] of the "
                f"denominator's {denominator.shape} episodes"
            )
        object.__setattr__(self, "numerator", numerator)
        object.__setattr__(self, "denominator", denominator)

    @classmethod
    def mean(cls, values, *, scale: float = 1.0) -> Pooled:
        """The mean over episodes of `values` ([S, E] or [E]), times `scale`."""
        values = np.atleast_2d(np.asarray(values, dtype=float))
        return cls(values, np.ones(values.shape[1]), scale)

    @property
    def seeds(self) -> int:
        return self.numerator.shape[0]

    @property
    def episodes(self) -> int:
        return self.numerator.shape[1]

    def per_seed(self) -> np.ndarray:
        """[S] each seed's value on all episodes."""
        return self.scale * self.numerator.sum(axis=1) / self.denominator.sum()

    def value(self) -> float:
        return float(self.per_seed().mean())

    def resampled(self, episode_counts: np.ndarray, seed_counts: np.ndarray) -> np.ndarray:
        """[D] the value on `D` resamples: `episode_counts` [D, E] and `seed_counts` [D, S]
        say how often each episode and seed was drawn."""
        numerators = episode_counts @ self.numerator.T  # [D, S]
        denominators = episode_counts @ self.denominator  # [D]
        per_seed = self.scale * numerators / denominators[:, None]
        return (seed_counts * per_seed).sum(axis=1) / self.seeds


def _counts(rng: np.random.Generator, n: int, draws: int) -> np.ndarray:
    """[draws, n] how often each of `n` items is drawn in `n` draws with replacement."""
    return rng.multinomial(n, np.full(n, 1.0 / n), size=draws)


def _blocks(rng, episodes: int, seeds: Sequence[int], draws: int) -> Iterator[tuple]:
    """Blocks of `(episode counts [d, E], [seed counts [d, S_m] per model])`, `draws` in all."""
    size = max(1, _BLOCK_CELLS // episodes)
    for start in range(0, draws, size):
        d = min(size, draws - start)
        yield _counts(rng, episodes, d), [_counts(rng, s, d) for s in seeds]


def bootstrap_values(models: Sequence[Pooled], *, draws: int = 4000, seed: int = 0) -> np.ndarray:
    """[draws, M] each model's metric on each resample (episodes shared, seeds per model).

    Raises:
      ValueError: the models are not scored on the same number of episodes.
    """
    episodes = {m.episodes for m in models}
    if len(episodes) != 1:
        raise ValueError(f"bootstrap_values: models scored on different episodes ({episodes})")
    rng = np.random.default_rng(seed)
    out = []
    for episode_counts, seed_counts in _blocks(
        rng, episodes.pop(), [m.seeds for m in models], draws
    ):
        out.append(
            np.stack(
                [m.resampled(episode_counts, c) for m, c in zip(models, seed_counts, strict=True)],
                axis=1,
            )
        )
    return np.concatenate(out)


@dataclasses.dataclass(frozen=True)
class Interval:
    """An estimate with its bootstrap percentile interval."""

    estimate: float
    low: float
    high: float
    level: float
    draws: int

    def contains(self, value: float) -> bool:
        return self.low <= value <= self.high


def _interval(estimate: float, samples: np.ndarray, level: float) -> Interval:
    tail = (1.0 - level) / 2.0
    if np.isnan(samples).all():  # e.g. Kendall's tau of rankings that are all ties
        return Interval(float(estimate), np.nan, np.nan, level, len(samples))
    low, high = np.nanquantile(samples, [tail, 1.0 - tail])
    return Interval(float(estimate), float(low), float(high), level, len(samples))


def paired_difference(
    a: Pooled, b: Pooled, *, draws: int = 4000, seed: int = 0, level: float = 0.95
) -> Interval:
    """`a`'s metric minus `b`'s, with its paired bootstrap interval (the module docstring)."""
    values = bootstrap_values([a, b], draws=draws, seed=seed)
    return _interval(a.value() - b.value(), values[:, 0] - values[:, 1], level)


def kendall_tau(x, y) -> np.ndarray:
    """Kendall's tau-b (ties in either ranking corrected for, as `scipy.stats.kendalltau`)
    between `x` [N] and each row of `y` [..., N]; NaN where a ranking is all ties.

    tau-b = sum_{i<j} sgn(x_i - x_j) sgn(y_i - y_j) / sqrt(n_x n_y), with n_x, n_y the pairs
    not tied in x, in y (Kendall 1945)."""
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    i, j = np.triu_indices(x.shape[-1], k=1)
    sx = np.sign(x[..., i] - x[..., j])
    sy = np.sign(y[..., i] - y[..., j])
    with np.errstate(invalid="ignore", divide="ignore"):
        return (sx * sy).sum(-1) / np.sqrt(np.abs(sx).sum(-1) * np.abs(sy).sum(-1))


def tau_interval(
    reference, models: Sequence[Pooled], *, draws: int = 4000, seed: int = 0, level: float = 0.95
) -> Interval:
    """Kendall's tau between `reference` [M] (the paper's values) and our `M` models' metric,
    with the bootstrap interval of our models' values resampled (the paper's are fixed)."""
    if len(reference) != len(models):
        raise ValueError(f"tau_interval: {len(reference)} reference values, {len(models)} models")
    observed = np.array([m.value() for m in models])
    values = bootstrap_values(models, draws=draws, seed=seed)
    return _interval(float(kendall_tau(reference, observed)), kendall_tau(reference, values), level)


Verdict = Literal["holds", "reversed", "inconclusive"]


def verdict(interval: Interval, side: Literal["above", "below"], threshold: float = 0.0) -> Verdict:
    """Whether an interval supports the claim "the difference is `side` `threshold`".

    `holds`: the whole interval is on the claimed side (strictly); `reversed`: the whole
    interval is on the other side; `inconclusive`: it contains the threshold."""
    if side not in ("above", "below"):
        raise ValueError(f"verdict: side must be 'above' or 'below', got {side!r}")
    above, below = interval.low > threshold, interval.high < threshold
    if above or below:
        return "holds" if above == (side == "above") else "reversed"
    return "inconclusive"
