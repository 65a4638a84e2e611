"""Landmark-RxR (He et al., "Landmark-RxR: Solving Vision-and-Language Navigation with
Fine-Grained Alignment Supervision", NeurIPS 2021): `LandmarkRxR_<split>.json`.

A JSON list (optionally gzipped) of RxR guide records (see `lrxr.data.rxr`) that also carry
  - `sub_instructions`: the instruction split into sub-instructions (list of strings);
  - `sub_paths`: one viewpoint-id list per sub-instruction, tiling `path`: consecutive
    sub-paths share their end / start viewpoint and the end of each is a landmark.
Each record is one `Episode` with id `str(instruction_id)` and `source="landmark_rxr"`.
"""

from __future__ import annotations

import os
from collections.abc import Iterable

from lrxr.data.episode import DataError, Episode
from lrxr.data.rxr import language_filter, parse_guide_record, skipped_by_language
from lrxr.data.validation import ErrorPolicy, PathChecker, read_json_list


def load_landmark_rxr(path: str | os.PathLike, graphs=None, errors: str = "raise",
                      report: list | None = None, *,
                      languages: str | Iterable[str] | None = None) -> list[Episode]:
    """Loads `LandmarkRxR_<split>.json` into episodes with sub-instructions and sub-paths.

    Args:
      path: the JSON file.
      graphs: optional `lrxr.graphs.GraphSet` to validate scans, viewpoints and edges against.
      errors: `"raise"` or `"skip"` (see `lrxr.data.validation`).
      report: optional list receiving a `SkippedRecord` per skipped record.
      languages: keep only these languages; None keeps all; en-RxR is
        `lrxr.data.EN_RXR = ("en-IN", "en-US")`.

    Returns:
      Episodes in file order (`source="landmark_rxr"`, `kind="complete"`).
    """
    file = str(path)
    chosen = language_filter(languages)
    policy = ErrorPolicy(errors, report, file)
    checker = PathChecker(graphs) if graphs is not None else None
    seen: set[str] = set()
    episodes = []
    for index, raw in enumerate(read_json_list(path)):
        if skipped_by_language(raw, chosen):
            continue
        try:
            episode = parse_guide_record(raw, f"at index {index}", file=file, seen=seen,
                                         checker=checker, source="landmark_rxr",
                                         sub_fields=True)
        except DataError as e:
            policy.fail(e)
            continue
        episodes.append(episode)
    policy.finish()
    return episodes
