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
from dataclasses import dataclass
from pathlib import Path

from lrxr.data.episode import DataError, Episode
from lrxr.data.validation import (
    ErrorPolicy,
    FieldReader,
    PathChecker,
    check_structure,
    read_json_list,
    record_label,
)

_SPLIT_PATTERN = re.compile(r"^(?:R2R|FGR2R)_(?P<split>.+?)\.json(?:\.gz)?$", re.IGNORECASE)


def split_from_filename(path: str | os.PathLike) -> str:
    """The split of `R2R_<split>.json` / `FGR2R_<split>.json`; `DataError` for other names."""
    match = _SPLIT_PATTERN.match(Path(path).name)
    if match is None:
        raise DataError("cannot read the split from the file name (expected R2R_<split>.json "
                        "or FGR2R_<split>.json); pass split=...", file=str(path),
                        field="split", code="bad_value")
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


def parse_r2r_record(raw: object, index: int, *, file: str, seen: set[int],
                     checker: PathChecker | None) -> R2RRecord:
    """Checks the path-level fields of an R2R / FG-R2R record (raises `DataError`).

    Args:
      raw: the parsed JSON record.
      index: its position in the file (names records without a readable `path_id`).
      file: the file name for messages.
      seen: path ids met so far in this file; a repeated one is a `duplicate_id` error.
      checker: checks the path on the graphs when given.
    """
    reader = FieldReader(raw, file=file, record=record_label(raw, "path_id", f"at index {index}"))
    path_id = reader.integer("path_id")
    scan = reader.text("scan")
    if not scan:
        raise reader.error("scan", "empty scan id", "bad_value")
    path = reader.viewpoints("path")
    heading = float(reader.number("heading"))
    reader.number("distance", required=False)
    instructions = reader.items("instructions")
    if not instructions:
        raise reader.error("instructions", "no instructions", "empty_instruction")
    if path_id in seen:
        raise reader.error("path_id", f"duplicate path_id {path_id}", "duplicate_id")
    seen.add(path_id)
    if checker is not None:
        checker.check(scan, path, file=file, record=reader.record)
    return R2RRecord(reader=reader, path_id=path_id, scan=scan, path=path, heading=heading,
                     instructions=tuple(instructions))


def instruction_text(record: R2RRecord, k: int) -> str:
    """The k-th instruction string of a record; `DataError` naming `<path_id>_<k>` if ill-typed."""
    text = record.instructions[k]
    if not isinstance(text, str):
        raise DataError(f"instructions[{k}] must be a string, got {type(text).__name__}",
                        file=record.reader.file, record=f"{record.path_id}_{k}",
                        field="instructions", code="wrong_type")
    return text


def load_r2r(path: str | os.PathLike, graphs=None, errors: str = "raise",
             report: list | None = None, *, split: str | None = None) -> list[Episode]:
    """Loads `R2R_<split>.json` into one `Episode` per instruction.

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
    """
    file = str(path)
    split = split if split is not None else split_from_filename(path)
    policy = ErrorPolicy(errors, report, file)
    checker = PathChecker(graphs) if graphs is not None else None
    seen: set[int] = set()
    episodes = []
    for index, raw in enumerate(read_json_list(path)):
        try:
            record = parse_r2r_record(raw, index, file=file, seen=seen, checker=checker)
        except DataError as e:
            policy.fail(e)
            continue
        for k in range(len(record.instructions)):
            try:
                episode = Episode(
                    instruction_id=f"{record.path_id}_{k}", path_id=record.path_id,
                    scan=record.scan, path=record.path, heading=record.heading,
                    instruction=instruction_text(record, k), sub_instructions=None,
                    sub_paths=None, split=split, source="r2r", kind="complete")
                check_structure(episode, file=file, fields={"instruction": "instructions"})
            except DataError as e:
                policy.fail(e)
                continue
            episodes.append(episode)
    policy.finish()
    return episodes
