"""Room-Across-Room (Ku et al., EMNLP 2020) guide annotations: `rxr_<split>_guide.jsonl[.gz]`.

JSON Lines, optionally gzipped (detected by the gzip magic bytes or a `.gz` name), read line by
line with `lrxr.data.files.iter_jsonl`, one guide record per line:
`{split, instruction_id, annotator_id, language, path_id, scan, path, heading, instruction,
timed_instruction, edit_distance}`. The fields an `Episode` needs (`split`, `instruction_id`,
`language`, `path_id`, `scan`, `path`, `heading`, `instruction`) are required; `annotator_id`
(integer), `timed_instruction` (list) and `edit_distance` (number or null) are type-checked when
present. Each record is one `Episode` with id `str(instruction_id)`.

RxR is multilingual (`en-IN`, `en-US`, `hi-IN`, `te-IN`); `languages=EN_RXR` keeps the English
part, "en-RxR", as used for Landmark-RxR.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable, Mapping
from typing import Any

from lrxr.data import validation
from lrxr.data.episode import DataError, Episode
from lrxr.data.files import iter_jsonl

__all__ = [
    "EN_RXR",
    "language_filter",
    "guide_loader",
    "load_rxr",
    "parse_guide_record",
    "skipped_by_language",
]

EN_RXR = ("en-IN", "en-US")
"""The languages of en-RxR, the English part of RxR."""


def language_filter(languages: str | Iterable[str] | None) -> frozenset[str] | None:
    """`languages` as a set (None keeps every language); a lone string is one language."""
    if languages is None:
        return None
    if isinstance(languages, str):
        return frozenset([languages])
    chosen = frozenset(languages)
    if not chosen or not all(isinstance(x, str) for x in chosen):
        raise ValueError(f"languages must be None, a string or strings, got {languages!r}")
    return chosen


def skipped_by_language(raw: object, chosen: frozenset[str] | None) -> bool:
    """Whether a record is filtered out by language (never for an unreadable language)."""
    if chosen is None or not isinstance(raw, dict):
        return False
    language = raw.get("language")
    return isinstance(language, str) and language not in chosen


def parse_guide_record(
    raw: object,
    fallback: str,
    *,
    file: str,
    seen: set[str],
    checker: validation.PathChecker | None,
    source: str = "rxr",
    sub_fields: bool = False,
) -> Episode:
    """One RxR guide record (plus Landmark-RxR sub-fields when `sub_fields`) as an `Episode`.

    Args:
      raw: the parsed JSON record.
      fallback: the record's name when its `instruction_id` is unreadable (`"at line 3"`).
      file: the file name for messages.
      seen: instruction ids met so far; a repeated one is a `duplicate_id` error.
      checker: checks the path on the graphs when given.
      source: `Episode.source`.
      sub_fields: also read `sub_instructions` (list of strings) and `sub_paths` (list of
        viewpoint-id lists) and check that they tile the path.

    Raises:
      DataError: naming the file, record and field of the first problem.
    """
    reader = validation.FieldReader(
        raw, file=file, record=validation.record_label(raw, "instruction_id", fallback)
    )
    instruction_id = reader.id("instruction_id")
    texts = {name: reader.text(name) for name in ("split", "language")}
    where = validation.read_path_fields(reader)
    texts["instruction"] = reader.text("instruction")
    reader.integer("annotator_id", required=False)
    reader.items("timed_instruction", required=False)
    reader.number("edit_distance", required=False, nullable=True)
    sub_instructions, sub_paths = _read_sub_fields(reader) if sub_fields else (None, None)
    if instruction_id in seen:
        raise reader.error(
            "instruction_id", f"duplicate instruction_id {instruction_id}", "duplicate_id"
        )
    seen.add(instruction_id)
    episode = Episode(
        instruction_id=instruction_id,
        **where._asdict(),
        **texts,
        sub_instructions=sub_instructions,
        sub_paths=sub_paths,
        source=source,
        kind="complete",
    )
    validation.check_structure(episode, file=file)
    if checker is not None:
        checker.check(where.scan, where.path, file=file, record=instruction_id)
    return episode


def _read_sub_fields(
    reader: validation.FieldReader,
) -> tuple[tuple[str, ...], tuple[tuple[str, ...], ...]]:
    """A Landmark-RxR record's `sub_instructions` and `sub_paths`, type-checked (their tiling of
    the path is checked with the episode)."""
    raw_subs = reader.items("sub_instructions")
    for i, text in enumerate(raw_subs):
        if not isinstance(text, str):
            raise reader.error(
                "sub_instructions",
                f"sub_instructions[{i}] must be a string, got {type(text).__name__}",
                "wrong_type",
            )
    raw_paths = reader.items("sub_paths")
    for i, sub in enumerate(raw_paths):
        if not isinstance(sub, list) or not all(isinstance(v, str) and v for v in sub):
            raise reader.error(
                "sub_paths",
                f"sub_paths[{i}] must be a list of viewpoint-id strings",
                "wrong_type",
            )
    return tuple(raw_subs), tuple(tuple(sub) for sub in raw_paths)


def guide_loader(
    *,
    read: Callable[[str | os.PathLike], Iterable[tuple[int, Any]]],
    position: str,
    source: str,
    sub_fields: bool = False,
    module: str,
    doc: str,
) -> Callable[..., list[Episode]]:
    """The loader of one RxR-style format: `load_rxr`, `lrxr.data.landmark_rxr.load_landmark_rxr`.

    Args:
      read: the file reader, yielding `(number, parsed record or DataError)` pairs (e.g.
        `iter_jsonl`); called after the arguments are checked.
      position: what the number counts (`"line"`, `"index"`): a record whose id is unreadable
        is named `f"at {position} {number}"`.
      source: `Episode.source`; the loader is named `load_<source>`.
      sub_fields: as for `parse_guide_record`.
      module: the module the loader is defined in (`__name__` there).
      doc: the loader's docstring.

    Returns:
      `load(path, graphs=None, errors="raise", report=None, *, languages=None, fields=None)`:
      the episodes of the kept languages, in file order. `fields` maps documented field names
      to the names a file uses instead (`{"sub_paths": "landmark_paths"}`); a record that
      lacks a documented field names the fields it has.
    """

    def load(
        path: str | os.PathLike,
        graphs=None,
        errors: str = "raise",
        report: list | None = None,
        *,
        languages: str | Iterable[str] | None = None,
        fields: Mapping[str, str] | None = None,
    ) -> list[Episode]:
        file = str(path)
        documented = {found: name for name, found in (fields or {}).items()}
        chosen = language_filter(languages)
        policy = validation.ErrorPolicy(errors, report, file)
        checker = validation.PathChecker(graphs) if graphs is not None else None
        seen: set[str] = set()
        episodes = []
        for number, raw in read(path):
            if isinstance(raw, DataError):
                policy.fail(raw)
                continue
            if skipped_by_language(raw, chosen):
                continue
            if documented and isinstance(raw, dict):
                raw = {documented.get(k, k): v for k, v in raw.items()}
            with policy.guard():
                try:
                    episode = parse_guide_record(
                        raw,
                        f"at {position} {number}",
                        file=file,
                        seen=seen,
                        checker=checker,
                        source=source,
                        sub_fields=sub_fields,
                    )
                except DataError as error:
                    raise _with_fields_found(error, raw) from None
                episodes.append(episode)
        policy.finish(stacklevel=3)
        return episodes

    return validation.named_loader(load, source=source, module=module, doc=doc)


def _with_fields_found(error: DataError, raw: object) -> DataError:
    """A `missing_field` error that also lists the record's fields (others pass unchanged)."""
    if error.code != "missing_field" or not isinstance(raw, dict):
        return error
    reason = (
        f"{error.reason}; the record has {', '.join(sorted(map(str, raw)))} (other names: "
        f"fields={{{error.field!r}: <name>}})"
    )
    return DataError(
        reason, file=error.file, record=error.record, field=error.field, code=error.code
    )


load_rxr = guide_loader(
    read=iter_jsonl,
    position="line",
    source="rxr",
    module=__name__,
    doc="""Loads an RxR guide file (`rxr_<split>_guide.jsonl` or `.jsonl.gz`).

    Args:
      path: the JSON Lines file, plain or gzipped.
      graphs: optional `lrxr.graphs.GraphSet` to validate scans, viewpoints and edges against.
      errors: `"raise"` or `"skip"` (see `lrxr.data.validation`). A line that is not UTF-8
        or not JSON is a bad record like an invalid one; a file whose end is damaged (a cut
        or corrupt gzip stream, a partial last line) raises naming the last complete line,
        or under `"skip"` keeps the records before the damage and says so in the warning.
      report: optional list receiving a `SkippedRecord` per skipped record.
      languages: keep only these languages (a string or strings); None keeps all. en-RxR is
        `EN_RXR = ("en-IN", "en-US")`. Filtered-out records are not validated.
      fields: documented field name -> the name this file uses for it, e.g.
        `{"instruction": "text"}`; None: the documented names.

    Returns:
      Episodes in file order (`source="rxr"`, `kind="complete"`, split from each record).
    """,
)
