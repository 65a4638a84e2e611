"""The published numbers of Landmark-RxR (He et al., NeurIPS 2021), Tables 2-5, as data.

`landmark_rxr_tables.json` beside this module holds every published cell of the paper's
Tables 2, 3, 4 and 5 in percent (Table 4's LN as a count, with `ln_percent` beside it),
transcribed from the paper; its `source` names it. `published(table)` gives one table as
`{model number: {split: {metric: value}}}` under lrxr's metric names (`ln_percent` is
`ln_rate`); `TABLE5` is Table 5's rows (en-RxR val unseen). `lrxr.paper.tables` runs a
table's numbered models and writes ours beside these numbers.
"""

from __future__ import annotations

import functools
import json
from pathlib import Path
from typing import Any

__all__ = ["SOURCE", "TABLE5", "published", "transcription"]

_FILE = Path(__file__).with_name("landmark_rxr_tables.json")
_NAMES = {"ln_percent": "ln_rate"}


@functools.cache
def transcription() -> dict[str, Any]:
    """The whole transcription, as stored."""
    return json.loads(_FILE.read_text())


def published(table: str) -> dict[int, dict[str, dict[str, float]]]:
    """Table `"table2"`, `"table3"` or `"table4"` as `{number: {split: {metric: percent}}}`."""
    out = {}
    for name, row in transcription()[table]["models"].items():
        out[int(name.lstrip("#"))] = {
            split: {_NAMES.get(k, k): float(v) for k, v in row[split].items()}
            for split in ("val_seen", "val_unseen")
        }
    return out


SOURCE: str = transcription()["source"]
TABLE5: dict[str, dict[str, float]] = transcription()["table5"]["models"]
