"""Episodes -> fixed-shape padded arrays for jitted code (host side).

`make_batch` turns a list of `Episode`s into an `EpisodeBatch` whose shapes depend only on the
batch size and a `PaddingBudget` (`T` tokens, `L` path positions, `M` landmarks), so a training
step compiles once. Training draws its episodes on the device with the runner key
(`lrxr.training`), so no host-side data order is kept here.

Landmarks follow Landmark-RxR (He et al., NeurIPS 2021, Sec. 3): an episode's sub-paths tile its
path, consecutive ones sharing their end/start viewpoint, and the end of each sub-path is a
landmark. Sub-path `i` (0-based) with `n_j` viewpoints per sub-path ends at path position
`sum_{j <= i} (n_j - 1)`.

Padding: node indices and landmark positions use `lrxr.graphs.PAD` (-1), token ids use
`lrxr.data.vocab.PAD_ID` (0). Rows added to reach a fixed batch size are copies of the first row
with `valid=False`, so they always point at a real scan and node, and have `path_length >= 1`,
`landmark_count >= 1` and `token_length >= 1`; jitted code may run them and mask the results.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

import numpy as np
from flax import struct

from lrxr.data.episode import DataError, Episode
from lrxr.data.vocab import PAD_ID, Vocab
from lrxr.graphs import PAD, GraphSet

__all__ = ["EpisodeBatch", "PaddingBudget", "make_batch", "split_batch", "unbatch"]


@dataclasses.dataclass(frozen=True)
class PaddingBudget:
    """The static sizes of every `EpisodeBatch` (one compile per budget and batch size).

    Attributes:
        max_tokens: `T`, tokens of the complete instruction (longer ones are truncated).
        max_path: `L`, viewpoints of a reference path (a longer path is an error).
        max_landmarks: `M`, landmarks (sub-paths) per episode (more is an error).
    """

    max_tokens: int
    max_path: int
    max_landmarks: int

    def __post_init__(self):
        for name in ("max_tokens", "max_path", "max_landmarks"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 1:
                raise ValueError(f"PaddingBudget.{name} must be a positive int, got {value!r}")
            object.__setattr__(self, name, int(value))

    @classmethod
    def from_episodes(
        cls,
        episodes: Sequence[Episode],
        vocab: Vocab,
        *,
        token_multiple: int = 8,
        token_cap: int | None = None,
    ) -> PaddingBudget:
        """The smallest budget that holds every episode without truncation.

        Args:
            episodes: the episodes to hold (e.g. all splits that share a compiled step).
            vocab: the vocabulary (only its tokenizer matters for the lengths).
            token_multiple: round `max_tokens` up to a multiple of this (8 suits accelerators).
            token_cap: an upper bound on `max_tokens` (R2R code uses 80); longer instructions are
                then truncated by `make_batch`. Applied after rounding.
        """
        if not episodes:
            raise ValueError("PaddingBudget.from_episodes needs at least one episode")
        if token_multiple < 1:
            raise ValueError(f"token_multiple must be >= 1, got {token_multiple}")
        max_tokens = max_path = max_landmarks = 1
        for episode in episodes:
            segments = _token_segments(episode, vocab)
            max_tokens = max(max_tokens, sum(len(s) for s in segments))
            max_path = max(max_path, len(episode.path))
            max_landmarks = max(max_landmarks, len(segments))
        max_tokens = token_multiple * math.ceil(max_tokens / token_multiple)
        if token_cap is not None:
            max_tokens = min(max_tokens, token_cap)
        return cls(max_tokens=max_tokens, max_path=max_path, max_landmarks=max_landmarks)


@struct.dataclass
class EpisodeBatch:
    """A batch of episodes as padded arrays (NumPy on the host; the caller moves it to a device).

    `B` rows, `T` tokens, `L` path positions and `M` landmarks, the last three from the
    `PaddingBudget`. Landmark slots `i >= landmark_count[b]` hold PAD positions and spans and
    all-PAD_ID suffixes of length 0.
    """

    tokens: np.ndarray  # [B, T] int32, complete instruction, PAD_ID padded
    token_length: np.ndarray  # [B] int32, >= 1
    scan_index: np.ndarray  # [B] int32, into the GraphSet
    path: np.ndarray  # [B, L] int32, node indices, PAD padded
    path_length: np.ndarray  # [B] int32, >= 1
    heading: np.ndarray  # [B] float32, radians, R2R convention
    landmark_positions: np.ndarray  # [B, M] int32, index into `path` of each sub-path end, PAD
    landmark_count: np.ndarray  # [B] int32, >= 1
    sub_token_start: np.ndarray  # [B, M] int32, span of sub-instruction i in `tokens`, PAD
    sub_token_end: np.ndarray  # [B, M] int32, exclusive end; spans clipped to token_length
    suffix_tokens: np.ndarray  # [B, M, T] int32, tokens of sub-instructions i.. n joined
    suffix_length: np.ndarray  # [B, M] int32, >= 1 for i < landmark_count, else 0
    valid: np.ndarray  # [B] bool, False for rows added to reach a fixed batch size

    @property
    def batch_size(self) -> int:
        return self.tokens.shape[0]


def _field_error(episode: Episode, field: str, message: str, code: str = "bad_value") -> DataError:
    return DataError(
        f"{message} (scan {episode.scan!r})",
        file="<episodes>",
        record=episode.instruction_id,
        field=field,
        code=code,
    )


def _token_segments(episode: Episode, vocab: Vocab) -> list[list[int]]:
    """Token ids of each sub-instruction (or the one instruction, also when there are no
    sub-paths to align them with); each non-empty."""
    if episode.sub_paths is None:
        ids = vocab.encode_ids(episode.instruction)
        if not ids:
            raise _field_error(
                episode, "instruction", f"no tokens in {episode.instruction!r}", "empty_instruction"
            )
        return [ids]
    if not episode.sub_instructions:
        raise _field_error(
            episode, "sub_instructions", "empty tuple (use None for none)", "count_mismatch"
        )
    segments = []
    for i, text in enumerate(episode.sub_instructions):
        ids = vocab.encode_ids(text)
        if not ids:
            raise _field_error(
                episode, f"sub_instructions[{i}]", f"no tokens in {text!r}", "empty_instruction"
            )
        segments.append(ids)
    return segments


def _landmark_positions(episode: Episode) -> list[int]:
    """Path index of the end of each sub-path; the last path index when there are none."""
    path = episode.path
    if episode.sub_paths is None:
        return [len(path) - 1]
    if len(episode.sub_paths) != len(episode.sub_instructions):
        raise _field_error(
            episode,
            "sub_paths",
            f"{len(episode.sub_paths)} sub-paths for "
            f"{len(episode.sub_instructions)} sub-instructions",
            "count_mismatch",
        )
    positions = []
    end = 0
    for i, sub_path in enumerate(episode.sub_paths):
        if not sub_path:
            raise _field_error(
                episode, f"sub_paths[{i}]", "empty sub-path", "sub_paths_do_not_tile"
            )
        if sub_path[0] != path[end]:
            raise _field_error(
                episode,
                f"sub_paths[{i}]",
                f"starts at {sub_path[0]!r}, but the "
                f"tiling of the path is at position {end} ({path[end]!r})",
                "sub_paths_do_not_tile",
            )
        if tuple(sub_path) != tuple(path[end : end + len(sub_path)]):
            raise _field_error(
                episode,
                f"sub_paths[{i}]",
                f"does not follow the path from position {end}",
                "sub_paths_do_not_tile",
            )
        end += len(sub_path) - 1
        positions.append(end)
    if end != len(path) - 1:
        raise _field_error(
            episode,
            "sub_paths",
            f"the sub-paths cover positions 0..{end} of a path of {len(path)} viewpoints",
            "sub_paths_do_not_tile",
        )
    return positions


def _encode_row(
    episode: Episode, graphs: GraphSet, vocab: Vocab, budget: PaddingBudget
) -> dict[str, np.ndarray]:
    t, l, m = budget.max_tokens, budget.max_path, budget.max_landmarks
    if not episode.path:
        raise _field_error(
            episode, "path", "no viewpoints (even the test split has the start)", "empty_path"
        )
    if len(episode.path) > l:
        raise _field_error(
            episode, "path", f"{len(episode.path)} viewpoints, more than the budget's max_path={l}"
        )
    try:
        scan_index = graphs.scan_index(episode.scan)
    except KeyError as e:
        raise _field_error(episode, "scan", str(e.args[0]), "unknown_scan") from None
    path = np.full((l,), PAD, np.int32)
    for i, viewpoint in enumerate(episode.path):
        try:
            path[i] = graphs.index_of(episode.scan, viewpoint)
        except KeyError as e:
            raise _field_error(
                episode, "path", f"position {i}: {e.args[0]}", "unknown_viewpoint"
            ) from None

    positions = _landmark_positions(episode)
    segments = _token_segments(episode, vocab)
    if len(positions) > m:
        raise _field_error(
            episode,
            "sub_paths",
            f"{len(positions)} landmarks, more than the budget's max_landmarks={m}",
        )
    landmarks = np.full((m,), PAD, np.int32)
    landmarks[: len(positions)] = positions

    complete = [i for s in segments for i in s][:t]
    tokens = np.full((t,), PAD_ID, np.int32)
    tokens[: len(complete)] = complete
    lengths = np.array([len(s) for s in segments])
    starts = np.concatenate([[0], np.cumsum(lengths)[:-1]])
    sub_start = np.full((m,), PAD, np.int32)
    sub_end = np.full((m,), PAD, np.int32)
    sub_start[: len(segments)] = np.minimum(starts, len(complete))
    sub_end[: len(segments)] = np.minimum(starts + lengths, len(complete))

    suffix_tokens = np.full((m, t), PAD_ID, np.int32)
    suffix_length = np.zeros((m,), np.int32)
    tail: list[int] = []
    for i in range(len(segments) - 1, -1, -1):
        tail = segments[i] + tail
        suffix = tail[:t]
        suffix_tokens[i, : len(suffix)] = suffix
        suffix_length[i] = len(suffix)

    return dict(
        tokens=tokens,
        token_length=np.int32(len(complete)),
        scan_index=np.int32(scan_index),
        path=path,
        path_length=np.int32(len(episode.path)),
        heading=np.float32(episode.heading),
        landmark_positions=landmarks,
        landmark_count=np.int32(len(positions)),
        sub_token_start=sub_start,
        sub_token_end=sub_end,
        suffix_tokens=suffix_tokens,
        suffix_length=suffix_length,
        valid=np.True_,
    )


def make_batch(
    episodes: Sequence[Episode],
    graphs: GraphSet,
    vocab: Vocab,
    budget: PaddingBudget,
    batch_size: int | None = None,
) -> EpisodeBatch:
    """Pads episodes into an `EpisodeBatch` of shapes fixed by `budget` and `batch_size`.

    Tokens: with sub-instructions, each is tokenized and encoded on its own and the complete
    instruction is their concatenation (the `instruction` text is then not used), so
    `tokens[b, sub_token_start[b, i]:sub_token_end[b, i]]` is exactly sub-instruction `i`.
    Without sub-instructions, `instruction` is encoded and there is one landmark (the last path
    position) whose span is the whole instruction. No `<bos>` / `<eos>` markers are added.
    Truncation: a complete instruction longer than `T` keeps its first `T` tokens; spans are
    clipped to the kept tokens (a sub-instruction cut off entirely gets an empty span at
    `token_length`). Each suffix `suffix_tokens[b, i]` (sub-instructions `i, ..., n-1` joined,
    0-based, so `i = 0` is the complete instruction) is truncated to `T` on its own, so it can
    hold words truncated from `tokens`; without truncation it equals
    `tokens[b, sub_token_start[b, i]:token_length[b]]`.

    Args:
        episodes: one or more episodes (`batch_size` at most).
        graphs: the `GraphSet` giving scan and node indices.
        vocab: the vocabulary.
        budget: `T`, `L`, `M`.
        batch_size: `B`; rows past `len(episodes)` are copies of the first row with
            `valid=False`. None: `B = len(episodes)`.

    Raises:
        DataError: naming the instruction id and field of an episode whose path is longer than
            `budget.max_path`, that has more landmarks than `budget.max_landmarks`, whose scan
            or viewpoints are not in `graphs`, whose sub-paths do not tile its path, or whose
            instruction (or a sub-instruction) has no tokens.
    """
    episodes = list(episodes)
    if not episodes:
        raise ValueError("make_batch needs at least one episode")
    if batch_size is None:
        batch_size = len(episodes)
    if len(episodes) > batch_size:
        raise ValueError(f"{len(episodes)} episodes do not fit batch_size={batch_size}")
    rows = [_encode_row(e, graphs, vocab, budget) for e in episodes]
    fields = {k: np.stack([r[k] for r in rows]) for k in rows[0]}
    pad = batch_size - len(rows)
    if pad:
        fields = {k: np.concatenate([v, np.repeat(v[:1], pad, axis=0)]) for k, v in fields.items()}
        fields["valid"][len(rows) :] = False
    return EpisodeBatch(**fields)


def unbatch(batch: EpisodeBatch) -> list[dict[str, object]]:
    """The valid rows of a batch with padding removed (for inspection, tests and evaluation).

    Each row is a dict: `tokens [token_length]`, `scan_index`, `path [path_length]`, `heading`,
    `landmark_positions [landmark_count]`, `sub_token_spans` (list of `(start, end)`) and
    `suffix_tokens` (list of arrays, one per landmark).
    """
    rows = []
    for b in np.flatnonzero(np.asarray(batch.valid)):
        count = int(batch.landmark_count[b])
        rows.append(
            dict(
                tokens=np.asarray(batch.tokens[b, : int(batch.token_length[b])]),
                scan_index=int(batch.scan_index[b]),
                path=np.asarray(batch.path[b, : int(batch.path_length[b])]),
                heading=float(batch.heading[b]),
                landmark_positions=np.asarray(batch.landmark_positions[b, :count]),
                sub_token_spans=[
                    (int(batch.sub_token_start[b, i]), int(batch.sub_token_end[b, i]))
                    for i in range(count)
                ],
                suffix_tokens=[
                    np.asarray(batch.suffix_tokens[b, i, : int(batch.suffix_length[b, i])])
                    for i in range(count)
                ],
            )
        )
    return rows


def split_batch(batch: EpisodeBatch, num_splits: int) -> list[EpisodeBatch]:
    """Splits the batch axis into `num_splits` equal batches (e.g. micro-batches or devices)."""
    size = batch.batch_size
    if num_splits < 1 or size % num_splits:
        raise ValueError(f"batch of {size} rows does not split into {num_splits} equal parts")
    step = size // num_splits
    fields = {f.name: getattr(batch, f.name) for f in dataclasses.fields(batch)}
    return [
        EpisodeBatch(**{k: v[i * step : (i + 1) * step] for k, v in fields.items()})
        for i in range(num_splits)
    ]
