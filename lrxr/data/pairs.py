"""Training pairs from fine-grained annotations, and a weighted multitask mixture.

Landmark-RxR (He et al., NeurIPS 2021, Sec. 4) trains on three kinds of pairs cut from
instructions annotated with sub-instructions and sub-paths:
  - sub pairs: one sub-instruction with its sub-path;
  - synthesized pairs: 2 or more consecutive sub-instructions of one instruction joined, with
    the concatenated sub-path;
  - complete pairs: the whole instruction and path;
and mixes them (with other sources) as a multitask training set.

Headings: a pair that starts at the beginning of the path keeps the episode's heading. A pair
that starts later begins where the agent arrives after the previous sub-instructions, so with
`graphs` given its heading is that of the last move into its start viewpoint (R2R convention,
`atan2(dx, dy)` from the graph positions); without `graphs` it inherits the episode's heading.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable, Iterator, Mapping, Sequence

import numpy as np

from lrxr.data.episode import Episode


def sub_path_offsets(sub_paths: Sequence[Sequence[str]]) -> list[int]:
    """Index into the path of each sub-path's first viewpoint (sub-paths share end points)."""
    offsets, position = [], 0
    for sub in sub_paths:
        offsets.append(position)
        position += len(sub) - 1
    return offsets


def _start_heading(episode: Episode, position: int, graphs) -> float:
    if position == 0 or graphs is None:
        return episode.heading
    s = graphs.scan_index(episode.scan)
    a = graphs.index_of(episode.scan, episode.path[position - 1])
    b = graphs.index_of(episode.scan, episode.path[position])
    dx, dy = np.asarray(graphs.positions[s, b, :2]) - np.asarray(graphs.positions[s, a, :2])
    return float(math.atan2(dx, dy) % (2 * math.pi))


def _annotated(episodes: Iterable[Episode], what: str) -> Iterator[Episode]:
    for episode in episodes:
        if episode.kind != "complete":
            raise ValueError(f"{what} expects complete episodes; {episode.instruction_id} has "
                             f"kind {episode.kind!r}")
        if episode.has_sub_annotations:
            yield episode


def _window(episode: Episode, first: int, last: int, *, instruction_id: str, kind: str,
            graphs) -> Episode:
    """The pair made of sub-instructions `first..last` (inclusive) of an episode."""
    offsets = sub_path_offsets(episode.sub_paths)
    start = offsets[first]
    end = offsets[last] + len(episode.sub_paths[last])
    subs = episode.sub_instructions[first:last + 1]
    return dataclasses.replace(
        episode,
        instruction_id=instruction_id,
        path=episode.path[start:end],
        heading=_start_heading(episode, start, graphs),
        instruction=" ".join(subs),
        sub_instructions=subs,
        sub_paths=episode.sub_paths[first:last + 1],
        kind=kind,
    )


def sub_pairs(episodes: Iterable[Episode], *, graphs=None) -> list[Episode]:
    """One `kind="sub"` episode per sub-instruction / sub-path (id `f"{id}_sub{i}"`).

    Args:
      episodes: complete episodes; those without sub-annotations (R2R, or FG-R2R instructions
        without fine-grained labels) contribute nothing.
      graphs: optional `GraphSet` for the headings of pairs that start mid-path (module doc).

    Returns:
      The sub pairs, each with `sub_instructions` / `sub_paths` holding its single sub-pair
      (so its one landmark is the end of its path).
    """
    pairs = []
    for episode in _annotated(episodes, "sub_pairs"):
        for i in range(len(episode.sub_instructions)):
            pairs.append(_window(episode, i, i, instruction_id=f"{episode.instruction_id}_sub{i}",
                                 kind="sub", graphs=graphs))
    return pairs


def synthesized_pairs(episodes: Iterable[Episode], lengths: Sequence[int] = (2, 3), *,
                      graphs=None, include_complete: bool = False) -> list[Episode]:
    """Concatenations of consecutive sub pairs of one instruction (`kind="synthesized"`).

    For each annotated episode with `n` sub-instructions and each `length` in `lengths`, every
    window of `length` consecutive sub-instructions `i .. i + length - 1` gives one pair with
    id `f"{id}_syn{i}-{i + length - 1}"`, instruction the sub-instructions joined by spaces,
    path the joined sub-paths, and `sub_instructions` / `sub_paths` those of the window (the
    re-initialization evaluation and landmark metrics use them).

    Args:
      episodes: complete episodes; those without sub-annotations contribute nothing.
      lengths: window lengths, each an integer >= 2.
      graphs: optional `GraphSet` for the headings of pairs that start mid-path (module doc).
      include_complete: also emit the window covering all `n` sub-instructions (by default it
        is left out: it is the complete pair).

    Returns:
      The synthesized pairs, grouped by episode, then by length, then by start.
    """
    lengths = tuple(lengths)
    if not lengths or not all(isinstance(n, int) and not isinstance(n, bool) and n >= 2
                              for n in lengths):
        raise ValueError(f"lengths must be integers >= 2, got {lengths!r}")
    pairs = []
    for episode in _annotated(episodes, "synthesized_pairs"):
        n = len(episode.sub_instructions)
        for length in lengths:
            if length > n or (length == n and not include_complete):
                continue
            for first in range(n - length + 1):
                last = first + length - 1
                pairs.append(_window(
                    episode, first, last, instruction_id=f"{episode.instruction_id}_syn{first}-"
                    f"{last}", kind="synthesized", graphs=graphs))
    return pairs


def complete_pairs(episodes: Iterable[Episode]) -> list[Episode]:
    """The complete (instruction, path) training pairs, sub-annotations kept.

    Raises:
      ValueError: for an episode that is not `kind="complete"` or has no goal (test split):
        neither is a complete training pair.
    """
    pairs = []
    for episode in episodes:
        if episode.kind != "complete":
            raise ValueError(f"complete_pairs expects complete episodes; "
                             f"{episode.instruction_id} has kind {episode.kind!r}")
        if not episode.has_goal:
            raise ValueError(f"episode {episode.instruction_id} ({episode.split}) has no goal "
                             "and cannot be a training pair")
        pairs.append(episode)
    return pairs


def _seed_sequence(key_or_seed) -> np.random.SeedSequence:
    """A NumPy seed from an int, or from a JAX PRNG key (typed or raw `uint32[2]`)."""
    if isinstance(key_or_seed, bool):
        raise TypeError("key_or_seed must be an int seed or a JAX PRNG key, got a bool")
    if isinstance(key_or_seed, int | np.integer):
        if key_or_seed < 0:
            raise ValueError(f"seed must be non-negative, got {key_or_seed}")
        return np.random.SeedSequence(int(key_or_seed))
    dtype = getattr(key_or_seed, "dtype", None)
    if dtype is None:
        raise TypeError(f"key_or_seed must be an int seed or a JAX PRNG key, got "
                        f"{type(key_or_seed).__name__}")
    import jax

    if jax.dtypes.issubdtype(dtype, jax.dtypes.prng_key):
        key_or_seed = jax.random.key_data(key_or_seed)
    data = np.asarray(key_or_seed)
    if data.dtype != np.uint32:
        raise TypeError(f"a raw PRNG key must be uint32, got {data.dtype}")
    return np.random.SeedSequence(data.ravel().tolist())


class MultitaskSampler:
    """An endless, deterministic stream of episodes drawn from weighted sources.

    Each draw picks a source with probability proportional to its weight, then that source's
    next episode in a shuffled order; a source is reshuffled each time it is used up, so every
    episode of a source is seen once per pass. The stream depends only on the seed (or JAX
    key), the sources (by sorted name) and the weights: not on dict order, nor on how the
    draws are grouped (`sample(4)` equals four `next` calls). Host-side NumPy
    (`numpy.random.Generator`); the device never sees it.

    Args:
      key_or_seed: an int seed or a JAX PRNG key.
      sources: name -> episodes, e.g. `{"sub": sub_pairs(eps), "complete": complete_pairs(eps)}`.
      weights: name -> non-negative weight, same names as `sources`, positive sum; a source
        with positive weight must be non-empty.

    Attributes:
      counts: name -> episodes drawn from that source so far.
    """

    def __init__(self, key_or_seed, sources: Mapping[str, Sequence[Episode]],
                 weights: Mapping[str, float]):
        if set(sources) != set(weights):
            raise ValueError(f"sources {sorted(sources)} and weights {sorted(weights)} must "
                             "name the same sources")
        self.names = tuple(sorted(sources))
        if not self.names:
            raise ValueError("no sources to mix")
        p = np.array([float(weights[name]) for name in self.names])
        if not np.all(np.isfinite(p)) or np.any(p < 0) or p.sum() <= 0:
            raise ValueError(f"weights must be finite, non-negative and not all zero: "
                             f"{dict(weights)}")
        for name, w in zip(self.names, p, strict=True):
            if w > 0 and len(sources[name]) == 0:
                raise ValueError(f"source {name!r} has weight {w} but no episodes")
        self.probabilities = p / p.sum()
        self._cdf = np.cumsum(self.probabilities)
        self._sources = {name: list(sources[name]) for name in self.names}
        # One generator for the source choices and one per source for its shuffles, so the
        # stream does not depend on how draws are grouped into `sample` calls.
        seeds = _seed_sequence(key_or_seed).spawn(len(self.names) + 1)
        self._rng = np.random.default_rng(seeds[0])
        self._shuffle_rng = {name: np.random.default_rng(seed)
                             for name, seed in zip(self.names, seeds[1:], strict=True)}
        self._order = {name: np.zeros(0, np.int64) for name in self.names}
        self._cursor = dict.fromkeys(self.names, 0)
        self.counts = dict.fromkeys(self.names, 0)

    def _take(self, name: str, m: int) -> list[Episode]:
        episodes = self._sources[name]
        taken = []
        while len(taken) < m:
            if self._cursor[name] >= len(self._order[name]):
                self._order[name] = self._shuffle_rng[name].permutation(len(episodes))
                self._cursor[name] = 0
            c = self._cursor[name]
            chunk = self._order[name][c:c + m - len(taken)]
            self._cursor[name] = c + len(chunk)
            taken.extend(episodes[i] for i in chunk)
        self.counts[name] += m
        return taken

    def sample(self, n: int) -> list[Episode]:
        """The next `n` episodes of the stream."""
        if n < 0:
            raise ValueError(f"n must be non-negative, got {n}")
        u = self._rng.random(n)
        choice = np.minimum(np.searchsorted(self._cdf, u, side="right"), len(self.names) - 1)
        out: list[Episode | None] = [None] * n
        for s, name in enumerate(self.names):
            slots = np.flatnonzero(choice == s)
            for slot, episode in zip(slots, self._take(name, len(slots)), strict=True):
                out[slot] = episode
        return out

    def __iter__(self) -> MultitaskSampler:
        return self

    def __next__(self) -> Episode:
        return self.sample(1)[0]


def mix_sources(key_or_seed, sources: Mapping[str, Sequence[Episode]],
                weights: Mapping[str, float], n: int) -> list[Episode]:
    """`n` episodes of a weighted multitask mixture (the first `n` of a `MultitaskSampler`).

    Example: the paper's mixture of sub, synthesized and complete pairs,
    `mix_sources(0, {"sub": s, "syn": y, "complete": c}, {"sub": 1, "syn": 1, "complete": 1},
    n=len(c) * 3)`.
    """
    return MultitaskSampler(key_or_seed, sources, weights).sample(n)
