"""Fine-Grained R2R (Hong et al., "Sub-Instruction Aware Vision-and-Language Navigation",
EMNLP 2020) episodes: `FGR2R_<split>.json`.

Each record is an R2R record plus
  - `new_instructions`: a string holding a Python literal; per instruction, a list of
    sub-instructions, each a list of (lemmatised, lower-case) tokens. It is parsed with
    `ast.literal_eval`, which accepts literals only and never runs code.
  - `chunk_view`: per instruction, one `[start, end]` range per sub-instruction, 1-based and
    inclusive, into `path`. Consecutive chunks share their end / start viewpoint; a chunk may be
    a single viewpoint (`[5, 5]`: a sub-instruction that only turns or stops).

Each instruction becomes one `Episode` (id `f"{path_id}_{k}"`, `source="fgr2r"`) whose
`instruction` is the original R2R text, `sub_instructions` the token lists joined by single
spaces and `sub_paths` the chunks cut from `path`.

The test split (`FGR2R_test.json`, R2R's test paths: only the start viewpoint) has
`new_instructions` but no `chunk_view`: in a file where no record has `chunk_view`, episodes
keep their sub-instructions with `sub_paths=None`. In a file where some record has it, every
record must (a record without it is a `missing_field` error), and it is checked as below.

The annotations are aligned with `instructions` by position. The real val_seen file has one
path (path_id 757) with four R2R instructions but fine-grained annotations for only the first
three; such trailing instructions load as complete-only episodes (`sub_instructions=None`),
the same as R2R. Annotations for more instructions than exist, or `new_instructions` and
`chunk_view` of different lengths, are `count_mismatch` errors.
"""

from __future__ import annotations

import ast
from collections.abc import Callable

from lrxr.data.episode import DataError
from lrxr.data.r2r import R2RRecord, SubAnnotations, r2r_style_loader

__all__ = ["load_fgr2r"]

_FIELDS = {
    "instruction": "instructions",
    "sub_instructions": "new_instructions",
    "sub_paths": "chunk_view",
}


def _parse_annotations(record: R2RRecord, *, chunks: bool = True) -> tuple[list, list | None]:
    """The record-level `new_instructions` literal and `chunk_view` list, length-checked
    (`chunks=False`: a split without `chunk_view`, None in its place)."""
    reader = record.reader
    literal = reader.text("new_instructions")
    try:
        new_instructions = ast.literal_eval(literal)
    except SyntaxError as e:
        raise reader.error(
            "new_instructions", f"not a Python literal ({e.msg})", "malformed_literal"
        ) from None
    except (ValueError, TypeError, MemoryError, RecursionError) as e:
        raise reader.error(
            "new_instructions",
            f"not a Python literal (it holds something other than literals: {type(e).__name__})",
            "malformed_literal",
        ) from None
    if not isinstance(new_instructions, list):
        raise reader.error(
            "new_instructions",
            "expected a list literal (one entry per "
            f"instruction), got {type(new_instructions).__name__}",
            "wrong_type",
        )
    chunk_view = reader.items("chunk_view") if chunks else None
    if chunk_view is not None and len(new_instructions) != len(chunk_view):
        raise reader.error(
            "chunk_view",
            f"{len(chunk_view)} chunk_view entries but "
            f"{len(new_instructions)} new_instructions entries",
            "count_mismatch",
        )
    if len(new_instructions) > len(record.instructions):
        raise reader.error(
            "new_instructions",
            f"{len(new_instructions)} annotated instructions "
            f"but only {len(record.instructions)} instructions",
            "count_mismatch",
        )
    return new_instructions, chunk_view


def _sub_annotations(record: R2RRecord, k: int, tokens, chunks, *, file: str):
    """Sub-instruction texts and sub-paths of instruction k (raises `DataError`); sub-paths
    None when `chunks` is None (a split without `chunk_view`)."""

    def error(field, reason, code):
        return DataError(reason, file=file, record=f"{record.path_id}_{k}", field=field, code=code)

    if not isinstance(tokens, list) or not all(
        isinstance(sub, list) and all(isinstance(t, str) for t in sub) for sub in tokens
    ):
        raise error(
            "new_instructions", f"new_instructions[{k}] must be a list of token lists", "wrong_type"
        )
    texts = tuple(" ".join(sub) for sub in tokens)
    if chunks is None:
        return texts, None
    if not isinstance(chunks, list):
        raise error(
            "chunk_view", f"chunk_view[{k}] must be a list of [start, end] ranges", "wrong_type"
        )
    if len(tokens) != len(chunks):
        raise error(
            "chunk_view",
            f"{len(tokens)} sub-instructions but {len(chunks)} chunks",
            "count_mismatch",
        )
    n = len(record.path)
    sub_paths = []
    for i, chunk in enumerate(chunks):
        if (
            not isinstance(chunk, list)
            or len(chunk) != 2
            or not all(isinstance(c, int) and not isinstance(c, bool) for c in chunk)
        ):
            raise error(
                "chunk_view",
                f"chunk_view[{k}][{i}] must be an integer pair [start, end], got {chunk!r}",
                "wrong_type",
            )
        start, end = chunk
        if not 1 <= start <= end <= n:
            raise error(
                "chunk_view",
                f"chunk_view[{k}][{i}] = {chunk} is not a 1-based "
                f"inclusive range into a path of {n} viewpoints",
                "bad_value",
            )
        sub_paths.append(record.path[start - 1 : end])
    return texts, tuple(sub_paths)


def _annotations(records: list) -> Callable[[R2RRecord], SubAnnotations]:
    """The annotation reader of a file: with sub-paths unless no record has `chunk_view`."""
    chunks = any(isinstance(raw, dict) and "chunk_view" in raw for raw in records)

    def of_record(record: R2RRecord) -> SubAnnotations:
        """The record's annotations (raises `DataError`), per instruction; trailing
        instructions without annotations have none (see the module docstring)."""
        new_instructions, chunk_view = _parse_annotations(record, chunks=chunks)

        def sub_annotations(k: int):
            if k >= len(new_instructions):
                return None, None
            return _sub_annotations(
                record,
                k,
                new_instructions[k],
                None if chunk_view is None else chunk_view[k],
                file=record.reader.file,
            )

        return sub_annotations

    return of_record


load_fgr2r = r2r_style_loader(
    source="fgr2r",
    fields=_FIELDS,
    annotations=_annotations,
    module=__name__,
    doc="""Loads `FGR2R_<split>.json` into one `Episode` per instruction, with sub-annotations.

    Args: as `lrxr.data.load_r2r`; `split` is read by default from the file name
    `FGR2R_<split>.json`.

    Returns:
      Episodes in file order (`source="fgr2r"`, `kind="complete"`); see the module docstring
      for instructions without fine-grained annotations.
    """,
)
