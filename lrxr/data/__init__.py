"""Episodes for Vision-and-Language Navigation: one record type, one loader per format,
training pairs, validation, statistics, vocabulary and batching (host side).

Loaders (`path, graphs=None, errors="raise", report=None`) return `list[Episode]`:
`load_r2r`, `load_rxr` (JSON Lines, optionally gzipped; `languages=`, en-RxR is `EN_RXR`),
`load_landmark_rxr` and `load_fgr2r`. Bad data raises `DataError`, naming file, record and
field; `errors="skip"` keeps the good records and reports the rest.
"""

from lrxr.data.batching import EpisodeBatch, PaddingBudget, make_batch
from lrxr.data.episode import (
    KINDS,
    SOURCES,
    DataError,
    DataWarning,
    Episode,
    SkippedRecord,
    is_test_split,
)
from lrxr.data.fgr2r import load_fgr2r
from lrxr.data.landmark_rxr import load_landmark_rxr
from lrxr.data.pairs import (
    MultitaskSampler,
    complete_pairs,
    mix_sources,
    sub_pairs,
    synthesized_pairs,
)
from lrxr.data.r2r import load_r2r
from lrxr.data.rxr import EN_RXR, load_rxr
from lrxr.data.statistics import (
    SplitStatistics,
    count_words,
    dataset_statistics,
    format_statistics_table,
)
from lrxr.data.validation import check_path_on_graphs, tiling_problem, validate_episodes
from lrxr.data.vocab import Vocab, build_vocab, load_word_vectors, tokenize

__all__ = [
    "EN_RXR",
    "KINDS",
    "SOURCES",
    "DataError",
    "DataWarning",
    "Episode",
    "EpisodeBatch",
    "MultitaskSampler",
    "PaddingBudget",
    "SkippedRecord",
    "SplitStatistics",
    "Vocab",
    "build_vocab",
    "check_path_on_graphs",
    "complete_pairs",
    "count_words",
    "dataset_statistics",
    "format_statistics_table",
    "is_test_split",
    "load_fgr2r",
    "load_landmark_rxr",
    "load_r2r",
    "load_rxr",
    "load_word_vectors",
    "make_batch",
    "mix_sources",
    "sub_pairs",
    "synthesized_pairs",
    "tiling_problem",
    "tokenize",
    "validate_episodes",
]
