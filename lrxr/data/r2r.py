"""Room-to-Room (Anderson et al., CVPR 2018) episodes: `R2R_<split>.json`.

The file is a JSON list of path records
`{distance, scan, path_id, path: [viewpoint ids], heading (radians), instructions: [3 strings]}`
(a few paths have 4 instructions). Each instruction becomes one `Episode` with id
`f"{path_id}_{k}"`. The test split has no reference path beyond the start viewpoint (and no
`distance`): its episodes load for inference with `has_goal == False`.
"""

from __future__ import annotations

import os
import re
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path

from lrxr.data.episode import DataError, Episode
from lrxr.data.files import read_json_list
from lrxr.data.validation import (
    ErrorPolicy,
    FieldReader,
    PathChecker,
    check_structure,
    named_loader,
    read_path_fields,
    record_label,
)

__all__ = [
    "R2RRecord",
    "SubAnnotations",
    "instruction_text",
    "load_r2r",
    "parse_r2r_record",
    "r2r_style_loader",
    "split_from_filename",
]

_SPLIT_PATTERN = re.compile(r"^(?:R2R|FGR2R)_(?P<split>.+?)\.json(?:\.gz)?$", re.IGNORECASE)


def split_from_filename(path: str | os.PathLike) -> str:
    """The split of `R2R_<split>.json` / `FGR2R_<split>.json`; `DataError` for other names."""
    match = _SPLIT_PATTERN.match(Path(path).name)
    if match is None:
        raise DataError(
            "cannot read the split from the file name (expected R2R_<split>.json "
            "or FGR2R_<split>.json); pass split=...",
            file=str(path),
            field="split",
            code="bad_value",
        )
    return match["split"]


@dataclass(frozen=True)
class R2RRecord:
    """The path-level fields of one R2R-style record, checked (see `parse_r2r_record`)."""

    reader: FieldReader
    path_id: int
    scan: str
    path: tuple[str, ...]
    heading: float
    instructions: tuple[object, ...]  # raw entries; each is checked when its episode is built


def parse_r2r_record(
    raw: object, index: int, *, file: str, seen: set[int], checker: PathChecker | None
) -> R2RRecord:
    """Checks the path-level fields of an R2R / FG-R2R record (raises `DataError`).

    Args:
      raw: the parsed JSON record.
      index: its position in the file (names records without a readable `path_id`).
      file: the file name for messages.
      seen: path ids met so far in this file; a repeated one is a `duplicate_id` error.
      checker: checks the path on the graphs when given.
    """
    reader = FieldReader(raw, file=file, record=record_label(raw, "path_id", f"at index {index}"))
    path_id, scan, path, heading = read_path_fields(reader)
    reader.number("distance", required=False)
    instructions = reader.items("instructions")
    if not instructions:
        raise reader.error("instructions", "no instructions", "empty_instruction")
    if path_id in seen:
        raise reader.error("path_id", f"duplicate path_id {path_id}", "duplicate_id")
    seen.add(path_id)
    if checker is not None:
        checker.check(scan, path, file=file, record=reader.record)
    return R2RRecord(
        reader=reader,
        path_id=path_id,
        scan=scan,
        path=path,
        heading=heading,
        instructions=tuple(instructions),
    )


def instruction_text(record: R2RRecord, k: int) -> str:
    """The k-th instruction string of a record; `DataError` naming `<path_id>_<k>` if ill-typed."""
    text = record.instructions[k]
    if not isinstance(text, str):
        raise DataError(
            f"instructions[{k}] must be a string, got {type(text).__name__}",
            file=record.reader.file,
            record=f"{record.path_id}_{k}",
            field="instructions",
            code="wrong_type",
        )
    return text


SubAnnotations = Callable[[int], tuple[tuple[str, ...] | None, tuple[tuple[str, ...], ...] | None]]
"""Instruction index k -> its `(sub_instructions, sub_paths)`, `(None, None)` for none."""


def _no_sub_annotations(record: R2RRecord) -> SubAnnotations:
    """The `annotations` of a format without sub-annotations (R2R)."""
    return lambda k: (None, None)


def r2r_style_loader(
    *,
    source: str,
    fields: Mapping[str, str],
    annotations: Callable[[list], Callable[[R2RRecord], SubAnnotations]] | None = None,
    module: str,
    doc: str,
) -> Callable[..., list[Episode]]:
    """The loader of one R2R-style format: `load_r2r`, `lrxr.data.fgr2r.load_fgr2r`.

    Args:
      source: `Episode.source`; the loader is named `load_<source>`.
      fields: `Episode` attribute -> file field names for messages (see `check_structure`).
      annotations: given the file's raw records, the function that reads a checked record's
        sub-annotations (a `DataError` skips the whole record) and returns their
        `SubAnnotations` (a `DataError` there skips one instruction); the file decides, as
        FG-R2R's test split has no sub-paths at all. None: no sub-annotations.
      module: the module the loader is defined in (`__name__` there).
      doc: the loader's docstring.

    Returns:
      `load(path, graphs=None, errors="raise", report=None, *, split=None)`: one episode per
      instruction, in file order, `kind="complete"`.
    """

    def load(
        path: str | os.PathLike,
        graphs=None,
        errors: str = "raise",
        report: list | None = None,
        *,
        split: str | None = None,
    ) -> list[Episode]:
        file = str(path)
        split = split if split is not None else split_from_filename(path)
        policy = ErrorPolicy(errors, report, file)
        checker = PathChecker(graphs) if graphs is not None else None
        seen: set[int] = set()
        episodes = []
        records = read_json_list(path)
        sub_annotations_of = annotations(records) if annotations else _no_sub_annotations
        for index, raw in enumerate(records):
            with policy.guard():
                record = parse_r2r_record(raw, index, file=file, seen=seen, checker=checker)
                sub_annotations = sub_annotations_of(record)
                for k in range(len(record.instructions)):
                    with policy.guard():
                        subs, sub_paths = sub_annotations(k)
                        episode = Episode(
                            instruction_id=f"{record.path_id}_{k}",
                            path_id=record.path_id,
                            scan=record.scan,
                            path=record.path,
                            heading=record.heading,
                            instruction=instruction_text(record, k),
                            sub_instructions=subs,
                            sub_paths=sub_paths,
                            split=split,
                            source=source,
                            kind="complete",
                        )
                        check_structure(episode, file=file, fields=fields)
                        episodes.append(episode)
        policy.finish(stacklevel=3)
        return episodes

    return named_loader(load, source=source, module=module, doc=doc)


load_r2r = r2r_style_loader(
    source="r2r",
    fields={"instruction": "instructions"},
    module=__name__,
    doc="""Loads `R2R_<split>.json` into one `Episode` per instruction.

    Args:
      path: the JSON file.
      graphs: optional `lrxr.graphs.GraphSet`; when given, every path must be a walk over
        navigable edges of its scan (see `lrxr.data.validation`).
      errors: `"raise"` (first bad record raises `DataError`) or `"skip"` (bad records are
        left out, with a `DataWarning` counting them by reason).
      report: optional list that receives a `SkippedRecord` per skipped record or instruction.
      split: the split name; by default read from the file name `R2R_<split>.json`.

    Returns:
      Episodes in file order, `source="r2r"`, `kind="complete"`, no sub-annotations.
    """,
)
