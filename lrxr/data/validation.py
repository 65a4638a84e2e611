"""Checks on episode records: field types, sub-path tiling, the graphs, and the error policy.

Every problem becomes a `DataError` naming the file, the record id and the field. The loaders
run the structural checks always and the graph checks when given a `GraphSet`;
`validate_episodes` runs both on already-built episodes.

Checks (with the `DataError.code` each gives):
  - the file is readable JSON / JSON Lines / gzip and UTF-8 (`lrxr.data.files`:
    `malformed_json`, `malformed_gzip`, `not_utf8`, `truncated`);
  - required fields exist and have the right types (`missing_field`, `wrong_type`);
  - instructions and sub-instructions are not empty (`empty_instruction`), paths are not
    empty (`empty_path`);
  - as many sub-instructions as sub-paths (`count_mismatch`), and the sub-paths tile the path:
    the first starts at the path's start, each next starts where the previous ended, and
    together they walk exactly the path (`sub_paths_do_not_tile`);
  - with graphs: the scan is known (`unknown_scan`), every path viewpoint is an included
    viewpoint of that scan (`unknown_viewpoint`; a `GraphSet` holds only included viewpoints,
    so "absent" and "not included" read the same), and consecutive viewpoints are joined by a
    navigable edge (`not_an_edge`).

`errors="skip"` keeps the good records, warns (`DataWarning`) with the number skipped per
reason and appends one `SkippedRecord` per skipped record to a caller's `report` list. A
JSON Lines file whose end is damaged (`truncated`) keeps the complete lines before the damage;
the warning says after which line the file is cut. Problems of a whole file (missing file,
malformed JSON document, corrupt gzip of a JSON document, a `.gz` file that is not gzip)
always raise: there is no good record to return.
"""

from __future__ import annotations

import math
import warnings
from collections import Counter
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from typing import Any, NamedTuple

import numpy as np

from lrxr.data.episode import DataError, DataWarning, Episode, SkippedRecord

__all__ = [
    "ERROR_MODES",
    "ErrorPolicy",
    "FieldReader",
    "PathChecker",
    "PathFields",
    "check_path_on_graphs",
    "check_structure",
    "named_loader",
    "read_path_fields",
    "record_label",
    "tiling_problem",
    "validate_episodes",
]

ERROR_MODES = ("raise", "skip")


# ----------------------------------------------------------------------------- the loaders


def named_loader(
    load: Callable[..., list[Episode]], *, source: str, module: str, doc: str
) -> Callable[..., list[Episode]]:
    """`load` as the public loader of one format: `<module>.load_<source>`, documented by `doc`.

    The format families' factories (`lrxr.data.r2r.r2r_style_loader`,
    `lrxr.data.rxr.guide_loader`) make the loaders; the name and module are those the loader is
    imported (and pickled) by.
    """
    load.__name__ = load.__qualname__ = f"load_{source}"
    load.__module__ = module
    load.__doc__ = doc
    return load


# ----------------------------------------------------------------------------- the error policy


class ErrorPolicy:
    """What a loader does with a bad record: raise it, or skip it and remember why.

    Args:
      errors: `"raise"` (the first bad record raises its `DataError`) or `"skip"`.
      report: an optional list; in skip mode each skipped record is appended as a
        `SkippedRecord` when `finish` runs.
      file: the file name used in the warning.
    """

    def __init__(self, errors: str = "raise", report: list | None = None, file: str | None = None):
        if errors not in ERROR_MODES:
            raise ValueError(f"errors must be one of {ERROR_MODES}, got {errors!r}")
        if report is not None and not isinstance(report, list):
            raise TypeError(f"report must be a list or None, got {type(report).__name__}")
        self.errors = errors
        self.report = report
        self.file = file
        self.skipped: list[DataError] = []

    def fail(self, error: DataError) -> None:
        """Raises `error` in raise mode; records it in skip mode."""
        if self.errors == "raise":
            raise error
        self.skipped.append(error)

    @contextmanager
    def guard(self) -> Iterator[None]:
        """Runs a `with` block whose `DataError` goes to `fail`: raised, or recorded and the
        rest of the block skipped (so `with policy.guard(): out.append(build())` keeps the good)."""
        try:
            yield
        except DataError as e:
            self.fail(e)

    def finish(self, *, stacklevel: int = 3) -> None:
        """Warns with the skip counts by reason and fills the report (skip mode only).

        A `truncated` error (a JSON Lines file cut after some line) is not a record: the
        warning states it apart, e.g. `f: truncated after line 300 (...); skipped 2 bad
        record(s): 1 malformed_json, 1 not_utf8`; it still goes to the report.

        Args:
          stacklevel: as for `warnings.warn`; the default names the caller of the function
            that calls `finish`, i.e. the user of a loader.
        """
        if not self.skipped:
            return
        if self.report is not None:
            self.report.extend(SkippedRecord.from_error(e) for e in self.skipped)
        parts = [e.reason for e in self.skipped if e.code == "truncated"]
        records = [e for e in self.skipped if e.code != "truncated"]
        if records:
            counts = Counter(e.code for e in records)
            by_reason = ", ".join(f"{n} {code}" for code, n in sorted(counts.items()))
            parts.append(f"skipped {len(records)} bad record(s): {by_reason}")
        warnings.warn(
            f"{self.file or '<episodes>'}: {'; '.join(parts)}", DataWarning, stacklevel=stacklevel
        )


# ----------------------------------------------------------------------------- field checks


class FieldReader:
    """Typed access to one record's fields, raising `DataError`s that name file/record/field."""

    def __init__(self, raw: Any, *, file: str, record: str):
        self.file = file
        self.record = record
        if not isinstance(raw, dict):
            raise self.error(
                None, f"expected a JSON object, got {type(raw).__name__}", "wrong_type"
            )
        self.raw = raw

    def error(self, field: str | None, reason: str, code: str) -> DataError:
        return DataError(reason, file=self.file, record=self.record, field=field, code=code)

    def get(self, field: str, *, required: bool = True) -> Any:
        if field not in self.raw:
            if required:
                raise self.error(field, "missing field", "missing_field")
            return None
        return self.raw[field]

    def _typed(self, field, check, expected, required):
        value = self.get(field, required=required)
        if value is None and not required:
            return None
        if not check(value):
            raise self.error(field, f"expected {expected}, got {_describe(value)}", "wrong_type")
        return value

    def text(self, field: str, *, required: bool = True) -> str | None:
        return self._typed(field, lambda v: isinstance(v, str), "a string", required)

    def integer(self, field: str, *, required: bool = True) -> int | None:
        return self._typed(field, _is_int, "an integer", required)

    def number(self, field: str, *, required: bool = True, nullable: bool = False):
        if nullable and field in self.raw and self.raw[field] is None:
            return None
        return self._typed(field, _is_number, "a finite number", required)

    def items(self, field: str, *, required: bool = True) -> list | None:
        return self._typed(field, lambda v: isinstance(v, list), "a list", required)

    def id(self, field: str) -> str:
        """An id field that is an integer or a non-empty string, as a string."""
        value = self._typed(
            field,
            lambda v: _is_int(v) or (isinstance(v, str) and v != ""),
            "an integer or non-empty string id",
            True,
        )
        return str(value)

    def viewpoints(self, field: str) -> tuple[str, ...]:
        """A non-empty list of viewpoint-id strings."""
        value = self.items(field)
        if not value:
            raise self.error(field, "empty path", "empty_path")
        for i, v in enumerate(value):
            if not isinstance(v, str) or not v:
                raise self.error(
                    field,
                    f"{field}[{i}] must be a viewpoint-id string, got {_describe(v)}",
                    "wrong_type",
                )
        return tuple(value)


def _is_int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _is_number(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


def _describe(v: Any) -> str:
    text = repr(v)
    if len(text) > 40:
        text = text[:37] + "..."
    return f"{type(v).__name__} {text}"


def record_label(raw: Any, id_field: str, fallback: str) -> str:
    """A record's id for messages: its id field when readable, else `fallback`."""
    if isinstance(raw, dict):
        value = raw.get(id_field)
        if _is_int(value) or (isinstance(value, str) and value):
            return str(value)
    return fallback


class PathFields(NamedTuple):
    """The trajectory fields that R2R and RxR records share, named as in `Episode`."""

    path_id: int
    scan: str
    path: tuple[str, ...]
    heading: float


def read_path_fields(reader: FieldReader) -> PathFields:
    """The `path_id`, `scan` (non-empty), `path` and `heading` of a record, read in that order
    (raises `DataError`)."""
    path_id = reader.integer("path_id")
    scan = reader.text("scan")
    if not scan:
        raise reader.error("scan", "empty scan id", "bad_value")
    path = reader.viewpoints("path")
    heading = float(reader.number("heading"))
    return PathFields(path_id, scan, path, heading)


# ----------------------------------------------------------------------------- structure


def tiling_problem(path: Sequence[str], sub_paths: Sequence[Sequence[str]]) -> str | None:
    """Why `sub_paths` do not tile `path` (None when they do).

    Tiling: every sub-path is non-empty, the first starts at `path[0]`, each next one starts at
    the previous one's end viewpoint, and the sub-paths joined at those shared viewpoints give
    exactly `path`. Single-viewpoint sub-paths (turn / stop sub-instructions) are allowed.
    """
    if not sub_paths:
        return "no sub-paths"
    position = 0  # index into `path` of the current sub-path's start
    for i, sub in enumerate(sub_paths):
        if len(sub) == 0:
            return f"sub-path {i} is empty"
        end = position + len(sub) - 1
        if end >= len(path) or tuple(sub) != tuple(path[position : end + 1]):
            if i == 0:
                return (
                    f"sub-path 0 does not start the path (path starts at {path[0]!r}, "
                    f"sub-path 0 is {list(sub)})"
                )
            return (
                f"sub-path {i} {list(sub)} does not continue the path from position "
                f"{position} (path {list(path)})"
            )
        position = end
    if position != len(path) - 1:
        return f"sub-paths end at path position {position} but the path has {len(path)} viewpoints"
    return None


_DEFAULT_FIELDS = {
    "instruction": "instruction",
    "path": "path",
    "scan": "scan",
    "sub_instructions": "sub_instructions",
    "sub_paths": "sub_paths",
}


def check_structure(
    episode: Episode, *, file: str | None = None, fields: Mapping[str, str] | None = None
) -> None:
    """Raises `DataError` when an episode is structurally inconsistent (no graphs needed).

    Args:
      episode: the episode.
      file: its file, for the message.
      fields: how `Episode` attribute names map to the source file's field names (FG-R2R
        names its sub-paths `chunk_view`), so messages name the field as it is in the file.
    """
    names = {**_DEFAULT_FIELDS, **(fields or {})}

    def error(attr, reason, code):
        return DataError(
            reason, file=file, record=episode.instruction_id, field=names[attr], code=code
        )

    if not episode.instruction.strip():
        raise error("instruction", "empty instruction", "empty_instruction")
    if not episode.path:
        raise error("path", "empty path", "empty_path")
    if episode.sub_instructions is None:
        return
    subs, sub_paths = episode.sub_instructions, episode.sub_paths
    for i, text in enumerate(subs):
        if not text.strip():
            raise error("sub_instructions", f"sub-instruction {i} is empty", "empty_instruction")
    if sub_paths is None:  # sub-instructions without sub-paths (FG-R2R test)
        return
    if len(subs) != len(sub_paths):
        raise error(
            "sub_instructions",
            f"{len(subs)} sub-instructions but {len(sub_paths)} sub-paths",
            "count_mismatch",
        )
    problem = tiling_problem(episode.path, sub_paths)
    if problem is not None:
        raise error("sub_paths", problem, "sub_paths_do_not_tile")


def check_path_on_graphs(
    scan: str,
    path: Sequence[str],
    graphs,
    *,
    file: str | None = None,
    record: str | None = None,
    scan_field: str = "scan",
    path_field: str = "path",
) -> None:
    """Raises `DataError` unless `path` is a walk over navigable edges of `scan` in `graphs`.

    Args:
      scan: the scan id.
      path: viewpoint ids.
      graphs: a `lrxr.graphs.GraphSet`.
      file, record, scan_field, path_field: what the message names.
    """
    if not graphs.has_scan(scan):
        raise DataError(
            f"unknown scan {scan!r} (not among the {graphs.num_scans} loaded scans)",
            file=file,
            record=record,
            field=scan_field,
            code="unknown_scan",
        )
    s = graphs.scan_index(scan)
    nodes = []
    for i, viewpoint in enumerate(path):
        if not graphs.has_viewpoint(scan, viewpoint):
            raise DataError(
                f"{path_field}[{i}] = {viewpoint!r} is not an included viewpoint of scan {scan!r}",
                file=file,
                record=record,
                field=path_field,
                code="unknown_viewpoint",
            )
        nodes.append(graphs.index_of(scan, viewpoint))
    neighbors = np.asarray(graphs.neighbors[s])
    counts = np.asarray(graphs.neighbor_count[s])
    for i, (a, b) in enumerate(zip(nodes[:-1], nodes[1:], strict=True)):
        if not np.any(neighbors[a, : counts[a]] == b):
            raise DataError(
                f"{path_field}[{i}] -> {path_field}[{i + 1}] ({path[i]!r} -> "
                f"{path[i + 1]!r}) is not a navigable edge of scan {scan!r}",
                file=file,
                record=record,
                field=path_field,
                code="not_an_edge",
            )


class PathChecker:
    """`check_path_on_graphs` with a cache, so paths shared by several instructions (three per
    R2R path, one per language in RxR) are checked once. Failures are re-raised each time."""

    def __init__(self, graphs):
        self.graphs = graphs
        self._checked: dict[tuple[str, tuple[str, ...]], DataError | None] = {}

    def check(
        self,
        scan: str,
        path: Sequence[str],
        *,
        file: str | None,
        record: str | None,
        scan_field: str = "scan",
        path_field: str = "path",
    ) -> None:
        key = (scan, tuple(path))
        if key not in self._checked:
            try:
                check_path_on_graphs(
                    scan,
                    path,
                    self.graphs,
                    file=file,
                    record=record,
                    scan_field=scan_field,
                    path_field=path_field,
                )
                self._checked[key] = None
            except DataError as e:
                self._checked[key] = e
        error = self._checked[key]
        if error is not None:
            raise DataError(
                error.reason, file=file, record=record, field=error.field, code=error.code
            )


def validate_episodes(
    episodes: Iterable[Episode],
    graphs=None,
    *,
    errors: str = "raise",
    report: list | None = None,
    file: str = "<episodes>",
) -> list[Episode]:
    """Checks built episodes: structure always, the graphs when given; returns the good ones.

    Args:
      episodes: episodes from any loader or pair builder.
      graphs: an optional `lrxr.graphs.GraphSet` to check scans, viewpoints and edges against.
      errors: `"raise"` raises the first `DataError`; `"skip"` drops bad episodes, warns with
        the counts by reason and appends `SkippedRecord`s to `report`.
      report: optional list for the skip details.
      file: the name used in messages (episodes do not remember their file).

    Returns:
      The episodes that passed, in their input order.
    """
    policy = ErrorPolicy(errors, report, file)
    checker = PathChecker(graphs) if graphs is not None else None
    good = []
    for episode in episodes:
        with policy.guard():
            check_structure(episode, file=file)
            if checker is not None:
                checker.check(episode.scan, episode.path, file=file, record=episode.instruction_id)
            good.append(episode)
    policy.finish()
    return good
