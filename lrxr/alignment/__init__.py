"""Fine-grained pairs for any instruction dataset: sub-instructions and their sub-paths.

- `split_instruction(text)`: an instruction cut into sub-instructions in the style of FG-R2R's
  (`splitter`);
- `align_sub_paths(sub_instructions, positions, heading)`: a monotone cut of the path into one
  sub-path per sub-instruction, FG-R2R `chunk_view` ranges (`aligner`: a dynamic program over
  the proportional prior and the graph's cues, `cues`; weights in `weights`);
- `aligned_record(record, positions)`: an R2R record as an FG-R2R record (`records`);
- agreement with a human cut: `same_subs_agreement`, `word_matched_agreement`, and the
  `proportional_chunks` / `random_chunks` floors (`agreement`).
"""

from lrxr.alignment.agreement import (
    Agreement,
    SplitAgreement,
    boundaries,
    chunk_iou,
    proportional_chunks,
    random_chunks,
    same_subs_agreement,
    split_agreement,
    word_matched_agreement,
    word_positions,
)
from lrxr.alignment.aligner import FEATURES, align_sub_paths
from lrxr.alignment.cues import path_geometry, sentence_words
from lrxr.alignment.records import (
    aligned_record,
    cut_statistics,
    fit_fgr2r_weights,
    human_chunks,
    path_positions,
)
from lrxr.alignment.splitter import split_instruction
from lrxr.alignment.weights import PROPORTIONAL_WEIGHTS, VAL_SEEN_WEIGHTS, weight_vector

__all__ = [
    "FEATURES",
    "PROPORTIONAL_WEIGHTS",
    "VAL_SEEN_WEIGHTS",
    "Agreement",
    "SplitAgreement",
    "align_sub_paths",
    "aligned_record",
    "boundaries",
    "chunk_iou",
    "cut_statistics",
    "fit_fgr2r_weights",
    "human_chunks",
    "path_geometry",
    "path_positions",
    "proportional_chunks",
    "random_chunks",
    "same_subs_agreement",
    "sentence_words",
    "split_agreement",
    "split_instruction",
    "weight_vector",
    "word_matched_agreement",
    "word_positions",
]
