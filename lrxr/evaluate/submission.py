"""Writing lrxr trajectories as an R2R submission (the test server's and `lrxr.evaluate`'s input).

The R2R format is a JSON list of `{"instr_id": "<path_id>_<k>", "trajectory": [[viewpoint,
heading, elevation], ...]}`. Each trajectory starts at the episode's start viewpoint, with the
episode's start heading and elevation 0; every later entry is the viewpoint a move reached,
with the heading and elevation of that move in radians in the R2R convention (heading 0 faces
+y and grows turning right, `atan2(dx, dy)`; elevation `atan2(dz, horizontal distance)`), i.e.
the agent faces the way it went. Every move must be a navigable edge: the headings are the
graph's own per-edge tables (`lrxr.graphs.NavGraph.neighbor_heading`).
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence

import numpy as np

from lrxr import faults
from lrxr.data.episode import Episode
from lrxr.evaluation import EvalResult
from lrxr.graphs import GraphSet

__all__ = ["submission_records", "write_submission"]


def _trajectory(episode: Episode, walk: Sequence[str], graphs: GraphSet) -> list[list]:
    """The `[[viewpoint, heading, elevation], ...]` of one walk (raises `ValueError`)."""
    name = episode.instruction_id
    if not walk or walk[0] != episode.path[0]:
        raise ValueError(
            f"instruction {name}: the trajectory must start at the episode's start "
            f"viewpoint {episode.path[0]!r}, got {list(walk[:1])}"
        )
    s = graphs.scan_index(episode.scan)
    entries = [[walk[0], float(episode.heading), 0.0]]
    here = graphs.index_of(episode.scan, walk[0])
    for i, viewpoint in enumerate(walk[1:], start=1):
        node = graphs.index_of(episode.scan, viewpoint)
        slots = np.flatnonzero(graphs.neighbors[s, here, : graphs.neighbor_count[s, here]] == node)
        if slots.size == 0:
            raise ValueError(
                f"instruction {name}: step {i} ({walk[i - 1]!r} -> {viewpoint!r}) "
                f"is not a navigable edge of scan {episode.scan!r}"
            )
        k = int(slots[0])
        entries.append(
            [
                viewpoint,
                float(graphs.neighbor_heading[s, here, k]),
                float(graphs.neighbor_elevation[s, here, k]),
            ]
        )
        here = node
    return entries


def submission_records(
    instruction_ids: Sequence[str],
    trajectories: Sequence[Sequence[str]],
    episodes: Sequence[Episode],
    graphs: GraphSet,
) -> list[dict]:
    """R2R submission records of walks given as viewpoint ids.

    Args:
      instruction_ids: one id per walk (`EvalResult.instruction_ids`).
      trajectories: the walks, viewpoint ids (`EvalResult.trajectories`), no repeats needed.
      episodes: the episodes evaluated (for scans, start viewpoints and start headings); extra
        episodes are fine.
      graphs: the `GraphSet` the walks were made on.

    Raises:
      ValueError: an id not among `episodes`, or a walk that does not start at its episode's
        start or leaves the graph's edges.
    """
    if len(instruction_ids) != len(trajectories):
        raise ValueError(
            f"{len(instruction_ids)} instruction ids for {len(trajectories)} trajectories"
        )
    by_id = {e.instruction_id: e for e in episodes}
    records = []
    for instruction_id, walk in zip(instruction_ids, trajectories, strict=True):
        if instruction_id not in by_id:
            raise ValueError(f"instruction {instruction_id}: not among the given episodes")
        records.append(
            {
                "instr_id": instruction_id,
                "trajectory": _trajectory(by_id[instruction_id], walk, graphs),
            }
        )
    return records


def write_submission(
    path: str | os.PathLike, result: EvalResult, episodes: Sequence[Episode], graphs: GraphSet
) -> int:
    """Writes `result`'s trajectories as an R2R submission file; returns the record count.

    Args:
      path: the JSON file to write.
      result: an `lrxr.evaluation.evaluate` result (its `instruction_ids` and `trajectories`).
      episodes, graphs: as for `submission_records`.
    """
    records = submission_records(result.instruction_ids, result.trajectories, episodes, graphs)
    faults.write_atomic(path, json.dumps(records), what="the submission")
    return len(records)
