"""FG-R2R records from R2R ones, and the human cuts and path positions of loaded episodes.

`aligned_record` turns one R2R record into an FG-R2R record: the R2R fields unchanged, plus
`new_instructions` (a string holding a Python literal, as FG-R2R stores it: per instruction, a
list of sub-instructions, each a list of lower-case words) and `chunk_view` (per instruction,
one 1-based inclusive `[start, end]` range per sub-instruction). `lrxr.data.load_fgr2r` reads
it back with its path checks.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from lrxr.alignment.aligner import align_sub_paths, chunk_features, fit_weights
from lrxr.alignment.cues import path_geometry, sentence_words
from lrxr.alignment.splitter import split_instruction
from lrxr.alignment.weights import FIT_EPOCHS, FIT_MARGIN, PROPORTIONAL_WEIGHTS, weight_vector

__all__ = [
    "aligned_record",
    "cut_statistics",
    "fgr2r_examples",
    "fit_fgr2r_weights",
    "human_chunks",
    "path_positions",
]


def path_positions(graphs, scan: str, path: Sequence[str]) -> np.ndarray:
    """`[n, 3]` float32 positions of a path's viewpoints in a `GraphSet`."""
    graph = graphs.graph(scan)
    return graph.positions[[graph.index_of(v) for v in path]]


def human_chunks(episode) -> list[list[int]]:
    """The `chunk_view` of a loaded FG-R2R `Episode`, rebuilt from its chained `sub_paths`.

    Raises:
      ValueError: the episode has no sub-paths, or they do not tile its path end to end.
    """
    if not episode.sub_paths:
        raise ValueError(f"episode {episode.instruction_id} has no sub-paths")
    chunks, start = [], 1
    for sub_path in episode.sub_paths:
        end = start + len(sub_path) - 1
        if tuple(episode.path[start - 1 : end]) != tuple(sub_path):
            raise ValueError(
                f"episode {episode.instruction_id}: sub-path {len(chunks)} does not continue "
                "the one before it along the path"
            )
        chunks.append([start, end])
        start = end
    if chunks[-1][1] != len(episode.path):
        raise ValueError(f"episode {episode.instruction_id}: the sub-paths stop before the goal")
    return chunks


def fgr2r_examples(episodes, graphs) -> list[tuple[np.ndarray, list[tuple[int, int]]]]:
    """`(chunk_features, human cut as 0-based ranges)` of annotated FG-R2R episodes, in order:
    the examples of `aligner.fit_weights`."""
    examples = []
    for episode in episodes:
        geometry = path_geometry(
            path_positions(graphs, episode.scan, episode.path), episode.heading
        )
        cut = [(s - 1, e - 1) for s, e in human_chunks(episode)]
        examples.append((chunk_features(episode.sub_instructions, geometry), cut))
    return examples


def fit_fgr2r_weights(episodes, graphs) -> np.ndarray:
    """`aligner.fit_weights` on annotated FG-R2R episodes (in their order), from
    `weights.PROPORTIONAL_WEIGHTS` with `weights.FIT_EPOCHS` and `weights.FIT_MARGIN`."""
    return fit_weights(
        fgr2r_examples(episodes, graphs),
        initial=weight_vector(PROPORTIONAL_WEIGHTS),
        epochs=FIT_EPOCHS,
        margin=FIT_MARGIN,
    )


def aligned_record(
    record: dict,
    positions: np.ndarray,
    *,
    split: Callable[[str], list[str]] = split_instruction,
    weights: np.ndarray | None = None,
) -> dict:
    """The FG-R2R record of an R2R record: each instruction split and aligned.

    Args:
      record: an R2R record (`path`, `heading`, `instructions`, ...).
      positions: `[len(path), 3]` positions of its path (`path_positions`).
      split: the sub-instruction splitter.
      weights: the aligner's weights (default: its own).
    """
    new_instructions, chunk_view = [], []
    for text in record["instructions"]:
        subs = split(text)
        new_instructions.append([sentence_words(s) for s in subs])
        chunk_view.append(align_sub_paths(subs, positions, record["heading"], weights=weights))
    return {**record, "new_instructions": repr(new_instructions), "chunk_view": chunk_view}


def cut_statistics(episodes) -> dict[str, float | int]:
    """Sub-instructions per instruction and sub-path lengths of annotated episodes.

    Returns:
      `instructions`, `sub_instructions_mean`, `sub_instructions_max`, `words_per_sub_mean`,
      `sub_path_edges_mean`, `single_viewpoint_share` (of the sub-paths).
    """
    counts = np.array([len(e.sub_paths) for e in episodes])
    edges = np.array([len(p) - 1 for e in episodes for p in e.sub_paths])
    words = np.array([len(sentence_words(t)) for e in episodes for t in e.sub_instructions])
    return {
        "instructions": len(episodes),
        "sub_instructions_mean": float(counts.mean()),
        "sub_instructions_max": int(counts.max()),
        "words_per_sub_mean": float(words.mean()),
        "sub_path_edges_mean": float(edges.mean()),
        "single_viewpoint_share": float((edges == 0).mean()),
    }
