"""Dataset statistics in the columns of Table 1 of the Landmark-RxR paper (He et al., 2021).

Per split: the number of instructions, of trajectories, the average number of edges per
trajectory and the average number of words per instruction (plus the number of
sub-instructions, for the fine-grained sources).

Words are counted with `count_words`, a deliberately simple tokenizer independent of the
training vocabulary: runs of letters / digits / combining marks (Unicode-aware, so Hindi and
Telugu words in RxR stay whole), with an apostrophe inside a word kept (`don't` is one word);
all other punctuation and whitespace separate words. `count_tokens` also counts each
punctuation mark as a token; R2R's published "29 words per instruction" (Anderson et al.,
2018) is this count (29.4 on R2R train, against 26.3 words).

Print the table for the real R2R and FG-R2R files with
`python -c "from lrxr.data.statistics import main; main()" [DATA_DIR] [--json PATH]` (default:
`lrxr.data.location.find_data_dir()`: `$LRXR_DATA_DIR`, else `../shared/data` beside the
repository). `python -m lrxr.data.statistics` works too, with a harmless runpy warning since
`lrxr.data` imports it.
"""

from __future__ import annotations

import dataclasses
import json
import math
import re
import sys
import unicodedata
from collections.abc import Mapping, Sequence
from pathlib import Path

from lrxr import faults
from lrxr.data.episode import Episode
from lrxr.data.fgr2r import load_fgr2r
from lrxr.data.location import DATA_DIR_ENV, NO_DATA_MESSAGE, find_data_dir
from lrxr.data.r2r import load_r2r
from lrxr.tables import format_table

__all__ = [
    "STATISTICS_HEADERS",
    "SplitStatistics",
    "count_tokens",
    "count_words",
    "dataset_statistics",
    "format_statistics_table",
    "main",
    "split_statistics",
]

# Python's `\w` misses combining marks (Devanagari / Telugu vowel signs are categories Mn /
# Mc), which would split Hindi and Telugu words; add those of the Basic Multilingual Plane.
_MARKS = re.escape(
    "".join(
        chr(c) for c in range(0x300, 0x10000) if unicodedata.category(chr(c)) in ("Mn", "Mc", "Me")
    )
)
_LETTER = rf"(?:[^\W_]|[{_MARKS}])"
_WORD_PATTERN = rf"{_LETTER}+(?:'{_LETTER}+)*"
_WORD = re.compile(_WORD_PATTERN)
_TOKEN = re.compile(rf"{_WORD_PATTERN}|[^\w\s{_MARKS}]|_")


def count_words(text: str) -> int:
    """Words in `text`: punctuation and whitespace separate them (module docstring)."""
    return len(_WORD.findall(text))


def count_tokens(text: str) -> int:
    """Words plus punctuation marks in `text` (module docstring)."""
    return len(_TOKEN.findall(text))


@dataclasses.dataclass(frozen=True)
class SplitStatistics:
    """One row of Table 1.

    Attributes:
      split: the split name (the key given to `dataset_statistics`).
      instructions: number of episodes.
      trajectories: number of distinct trajectories, i.e. distinct `(path_id, path)` (for
        complete episodes this is the number of distinct path ids).
      avg_edges: mean number of edges (moves) per trajectory, over trajectories with a goal;
        NaN when none has one (a test split holds only start viewpoints).
      avg_words: mean words per instruction (`count_words`).
      avg_tokens: mean words and punctuation marks per instruction (`count_tokens`).
      sub_instructions: total number of sub-instructions (0 without sub-annotations).
    """

    split: str
    instructions: int
    trajectories: int
    avg_edges: float
    avg_words: float
    avg_tokens: float
    sub_instructions: int


def split_statistics(split: str, episodes: Sequence[Episode]) -> SplitStatistics:
    """The Table 1 row of one split."""
    trajectories: dict[tuple[int, tuple[str, ...]], Episode] = {}
    for episode in episodes:
        trajectories.setdefault((episode.path_id, episode.path), episode)
    with_goal = [e.num_edges for e in trajectories.values() if e.has_goal]
    words = [count_words(e.instruction) for e in episodes]
    tokens = [count_tokens(e.instruction) for e in episodes]
    return SplitStatistics(
        split=split,
        instructions=len(episodes),
        trajectories=len(trajectories),
        avg_edges=sum(with_goal) / len(with_goal) if with_goal else math.nan,
        avg_words=sum(words) / len(words) if words else math.nan,
        avg_tokens=sum(tokens) / len(tokens) if tokens else math.nan,
        sub_instructions=sum(
            len(e.sub_instructions) for e in episodes if e.sub_instructions is not None
        ),
    )


def dataset_statistics(episodes_by_split: Mapping[str, Sequence[Episode]]) -> list[SplitStatistics]:
    """Table 1 rows, one per split, in the mapping's order.

    Args:
      episodes_by_split: split name (any label, e.g. `"FG-R2R val_seen"`) -> episodes.
    """
    return [split_statistics(split, list(eps)) for split, eps in episodes_by_split.items()]


STATISTICS_HEADERS = {
    "split": "split",
    "instructions": "instructions",
    "trajectories": "trajectories",
    "avg_edges": "avg edges / trajectory",
    "avg_words": "avg words / instruction",
    "avg_tokens": "avg tokens / instruction",
    "sub_instructions": "sub-instructions",
}
"""The columns of `format_statistics_table`: `SplitStatistics` field -> header."""


def format_statistics_table(rows: Sequence[SplitStatistics]) -> str:
    """The rows as a Markdown table (counts with thousands separators, `-` for an undefined
    average)."""
    table = [
        {
            k: None if isinstance(v, float) and math.isnan(v) else v
            for k, v in dataclasses.asdict(r).items()
        }
        for r in rows
    ]
    return format_table(
        table,
        list(STATISTICS_HEADERS),
        headers=STATISTICS_HEADERS,
        float_format=".2f",
        int_format=",",
    )


def main(argv: Sequence[str] | None = None) -> int:
    """Prints Table 1 statistics of the real R2R and FG-R2R splits found under a data dir;
    `--json PATH` also writes them there (NaN as null), e.g. for the docs' renderer."""
    argv = list(sys.argv[1:] if argv is None else argv)
    json_path = None
    if "--json" in argv:
        at = argv.index("--json")
        if at + 1 >= len(argv):
            print("--json needs a PATH", file=sys.stderr)
            return 2
        json_path = Path(argv[at + 1])
        del argv[at : at + 2]
    data_dir = Path(argv[0]) if argv else find_data_dir()
    if data_dir is None:
        print(f"{NO_DATA_MESSAGE}, or pass DATA_DIR", file=sys.stderr)
        return 1
    splits = {}
    for split in ("train", "val_seen", "val_unseen", "test"):
        file = data_dir / "R2R" / f"R2R_{split}.json"
        if file.exists():
            splits[f"R2R {split}"] = load_r2r(file)
    for split in ("val_seen", "val_unseen"):
        file = data_dir / "FGR2R" / f"FGR2R_{split}.json"
        if file.exists():
            splits[f"FG-R2R {split}"] = load_fgr2r(file)
    if not splits:
        print(
            f"no R2R or FG-R2R files under {data_dir} (set {DATA_DIR_ENV} or pass DATA_DIR)",
            file=sys.stderr,
        )
        return 1
    rows = dataset_statistics(splits)
    print(format_statistics_table(rows))
    if json_path is not None:
        records = [
            {k: None if isinstance(v, float) and math.isnan(v) else v for k, v in r.items()}
            for r in map(dataclasses.asdict, rows)
        ]
        faults.write_atomic(json_path, json.dumps(records, indent=1) + "\n", what="statistics")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
