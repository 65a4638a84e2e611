"""The one episode record every loader returns, and the one exception class for bad data.

An `Episode` is a single (instruction, trajectory) pair from any source: R2R, RxR,
Landmark-RxR (He et al., NeurIPS 2021), Fine-Grained R2R (Hong et al., EMNLP 2020) or the
synthetic world. Fine-grained sources add `sub_instructions` and `sub_paths`: the sub-paths
tile `path` (consecutive ones share their end / start viewpoint) and the end point of each
sub-path is a landmark.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

__all__ = [
    "KINDS",
    "SOURCES",
    "DataError",
    "DataWarning",
    "Episode",
    "SkippedRecord",
    "is_test_split",
]

KINDS = ("complete", "sub", "synthesized")
"""`Episode.kind`: a whole annotated instruction, one sub-instruction, or 2+ concatenated ones."""

SOURCES = ("r2r", "rxr", "landmark_rxr", "fgr2r", "synthetic")
"""`Episode.source` values used by the loaders in `lrxr.data` and by `lrxr.synthetic`."""


def is_test_split(split: str) -> bool:
    """Whether a split name is a test split (`test`, `test_standard`, ...), whose paths hold
    only the start viewpoint."""
    return split == "test" or split.startswith("test_")


@dataclass(frozen=True)
class Episode:
    """One instruction with its reference trajectory.

    Attributes:
      instruction_id: R2R / FG-R2R `f"{path_id}_{k}"` for the k-th instruction of a path;
        RxR / Landmark-RxR `str(instruction_id)`; pairs append `_sub<i>` / `_syn<i>-<j>`.
      path_id: the trajectory id of the source file.
      scan: Matterport3D scan id.
      path: viewpoint ids of the reference path; on a test split only the start viewpoint.
      heading: initial heading in radians (R2R convention, 0 faces +y, turning right grows it).
      instruction: the complete instruction text.
      sub_instructions: the sub-instructions in order, or None when the source has none.
      sub_paths: one viewpoint-id tuple per sub-instruction, tiling `path`; consecutive
        sub-paths share their end / start viewpoint; a sub-path may be a single viewpoint
        (a sub-instruction that only turns or stops). None when `sub_instructions` is None.
      split: split name (`train`, `val_seen`, `val_unseen`, `test`, ...).
      source: one of `SOURCES`.
      kind: one of `KINDS`.
      language: BCP-47 language of the instruction (RxR: `en-IN`, `en-US`, `hi-IN`, `te-IN`);
        None for the English-only R2R family.
    """

    instruction_id: str
    path_id: int
    scan: str
    path: tuple[str, ...]
    heading: float
    instruction: str
    sub_instructions: tuple[str, ...] | None
    sub_paths: tuple[tuple[str, ...], ...] | None
    split: str
    source: str
    kind: str
    language: str | None = None

    def __post_init__(self):
        if self.kind not in KINDS:
            raise ValueError(
                f"episode {self.instruction_id}: kind {self.kind!r} is not one of {KINDS}"
            )
        if self.sub_instructions is None and self.sub_paths is not None:
            raise ValueError(
                f"episode {self.instruction_id}: sub_paths need sub_instructions: both "
                "must be given, both None, or only sub_instructions (no sub-paths)"
            )

    @property
    def has_goal(self) -> bool:
        """False only for test-split episodes whose path is just the start viewpoint."""
        return len(self.path) > 1 or not is_test_split(self.split)

    @property
    def has_sub_annotations(self) -> bool:
        """Whether the episode carries sub-instructions and sub-paths."""
        return self.sub_paths is not None

    @property
    def num_edges(self) -> int:
        """Number of moves along the reference path."""
        return len(self.path) - 1


class DataError(ValueError):
    """A data file or record is malformed or inconsistent with the navigation graphs.

    The message names the file, the record id and the field. The same parts are kept as
    attributes so callers (and `errors="skip"` reports) can act on them.

    Attributes:
      file: the file the record came from (`"<episodes>"` for in-memory validation).
      record: the record id (instruction id, path id, or `"at line N"` / `"at index N"` when
        the record has no readable id); None for whole-file problems.
      field: the offending field as named in the file (`"path"`, `"chunk_view"`, ...); None
        when the problem is not tied to one field (malformed JSON, for instance).
      reason: what is wrong, in words.
      code: a short machine-readable category, used to count skipped records by reason:
        `malformed_json`, `malformed_gzip`, `malformed_literal`, `not_utf8`, `missing_field`,
        `wrong_type`, `bad_value`, `empty_instruction`, `empty_path`, `duplicate_id`,
        `count_mismatch`, `sub_paths_do_not_tile`, `unknown_scan`, `unknown_viewpoint`,
        `not_an_edge`, `file_not_found`, and `truncated` for a JSON Lines file whose end is
        damaged (record None; the reason names the last complete line).
    """

    def __init__(
        self,
        reason: str,
        *,
        file: str | None = None,
        record: str | None = None,
        field: str | None = None,
        code: str = "bad_value",
    ):
        self.file = file
        self.record = record
        self.field = field
        self.reason = reason
        self.code = code
        super().__init__(self._message())

    def _message(self) -> str:
        parts = [self.file or "<unknown file>"]
        if self.record is not None:
            parts.append(f"record {self.record}")
        if self.field is not None:
            parts.append(f"field {self.field!r}")
        parts.append(self.reason)
        return ": ".join(parts)

    def __reduce__(self):
        return (_rebuild_data_error, (self.reason, self.file, self.record, self.field, self.code))


def _rebuild_data_error(reason, file, record, field, code) -> DataError:
    return DataError(reason, file=file, record=record, field=field, code=code)


class DataWarning(UserWarning):
    """Warned by loaders in `errors="skip"` mode when bad records were skipped."""


@dataclass(frozen=True)
class SkippedRecord:
    """One record that `errors="skip"` left out, with the reason (see `DataError`)."""

    file: str | None
    record: str | None
    field: str | None
    reason: str
    code: str

    @classmethod
    def from_error(cls, error: DataError) -> SkippedRecord:
        """The record `error` names; every field is the `DataError` attribute of that name."""
        return cls(**{f.name: getattr(error, f.name) for f in fields(cls)})
