"""Augmented paths (Fried et al., NeurIPS 2018, Sec. 3.3; R2R-EnvDrop's back-translation):
shortest paths sampled between viewpoints of the training scans, labelled by the speaker,
written in the R2R file format.

Sampling (host, NumPy, seeded): every ordered pair `(start, goal)` of a training scan whose
shortest path (geodesic, as R2R's are: `GraphSet.next_hop`) has `min_edges..max_edges` edges is
a candidate, except pairs that start and end where an excluded path (R2R train, and any other
split given, e.g. val_seen) starts and ends, which also rules out every path equal to an
excluded one; `count` of them are drawn without replacement, so the set has no duplicates (R2R's
61 training scans hold 176,776 candidates once train and val_seen are excluded). Paths are kept
in scan order; each gets a uniform random start heading (rounded to 3 decimals, as R2R's) and
its geodesic `distance` in metres (2 decimals).

Labelling: each path gets `instructions_per_path` instructions drawn by the speaker's sampled
decoding (`lrxr.speaker.decode`, `mode="sample"`), as back-translation does.
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path

import jax
import numpy as np

from lrxr import faults
from lrxr.data import Episode, Vocab
from lrxr.graphs import GraphSet
from lrxr.speaker.paths import action_features, path_batch
from lrxr.speaker.quality import speak

__all__ = [
    "FIRST_PATH_ID",
    "hop_counts",
    "label_paths",
    "sample_paths",
    "shortest_path",
    "write_r2r",
]

FIRST_PATH_ID = 1_000_000
"""`path_id` of the first augmented path: above every R2R split's ids (R2R's are < 8,000)."""


def hop_counts(next_hop: np.ndarray, reachable: np.ndarray) -> np.ndarray:
    """Edges on the shortest path of every pair `[N, N]` int32 (-1 where unreachable).

    Walks every pair's path at once along `next_hop` (one gather per edge of the longest path).
    """
    size = next_hop.shape[0]
    goals = np.broadcast_to(np.arange(size)[None, :], (size, size))
    here = np.broadcast_to(np.arange(size)[:, None], (size, size)).copy()
    hops = np.zeros((size, size), np.int32)
    for _ in range(size):
        moving = reachable & (here != goals)
        if not moving.any():
            break
        here = np.where(moving, next_hop[here, goals], here)
        hops += moving
    return np.where(reachable, hops, -1)


def shortest_path(next_hop: np.ndarray, start: int, goal: int) -> list[int]:
    """Node indices of the shortest path from `start` to `goal` (both included)."""
    path = [start]
    while path[-1] != goal:
        path.append(int(next_hop[path[-1], goal]))
        if len(path) > next_hop.shape[0]:
            raise ValueError(f"no path from node {start} to node {goal}")
    return path


def sample_paths(
    graphs: GraphSet,
    scans: Iterable[str],
    *,
    count: int,
    exclude: Sequence[Episode] = (),
    forbidden_scans: Iterable[str] = (),
    min_edges: int = 4,
    max_edges: int = 6,
    seed: int = 0,
    first_path_id: int = FIRST_PATH_ID,
) -> list[dict]:
    """`count` shortest paths of `min_edges..max_edges` edges in `scans`, as R2R records with
    no instructions yet (`instructions: []`); see the module docstring.

    Args:
      graphs: the `GraphSet` holding `scans`.
      scans: the scans to sample in (the training scans).
      count: how many paths.
      exclude: episodes whose start-goal pairs (so also paths) must not be sampled.
      forbidden_scans: scans that must not be among `scans` (val_unseen and test): a
        `ValueError` names them if they are.
      seed: the NumPy generator's seed; the same arguments give the same paths.

    Raises:
      ValueError: a forbidden scan among `scans`, or fewer candidate paths than `count`.
    """
    scans = sorted(set(scans))
    leaked = sorted(set(scans) & set(forbidden_scans))
    if leaked:
        raise ValueError(f"scans {leaked} are forbidden (val / test scans) but were given")
    if not 1 <= min_edges <= max_edges:
        raise ValueError(f"need 1 <= min_edges <= max_edges, got {min_edges}, {max_edges}")
    excluded_ends = {(e.scan, e.path[0], e.path[-1]) for e in exclude}
    pool = []  # (scan position, start, goal) rows
    for position, scan in enumerate(scans):
        graph = graphs.graph(scan)
        ids = graph.viewpoint_ids
        real = graph.node_mask
        reachable = np.isfinite(graph.distances) & real[:, None] & real[None, :]
        hops = hop_counts(graph.next_hop, reachable)
        starts, goals = np.nonzero((hops >= min_edges) & (hops <= max_edges))
        keep = np.array(
            [
                (scan, ids[i], ids[j]) not in excluded_ends
                for i, j in zip(starts, goals, strict=True)
            ],
            bool,
        )
        starts, goals = starts[keep], goals[keep]
        pool.append(np.stack([np.full_like(starts, position), starts, goals], axis=1))
    pool = np.concatenate(pool) if pool else np.zeros((0, 3), np.int64)
    if len(pool) < count:
        raise ValueError(
            f"only {len(pool)} shortest paths of {min_edges}-{max_edges} edges in these "
            f"{len(scans)} scans (after exclusions); {count} were asked for"
        )
    rng = np.random.default_rng(seed)
    chosen = pool[np.sort(rng.choice(len(pool), size=count, replace=False))]
    headings = np.round(rng.uniform(0.0, 2 * np.pi, size=count), 3)
    records = []
    for k, (position, start, goal) in enumerate(chosen):
        scan = scans[position]
        graph = graphs.graph(scan)
        path = tuple(graph.viewpoint_ids[i] for i in shortest_path(graph.next_hop, start, goal))
        records.append(
            {
                "distance": round(float(graph.distances[start, goal]), 2),
                "scan": scan,
                "path_id": first_path_id + k,
                "path": list(path),
                "heading": float(headings[k]),
                "instructions": [],
            }
        )
    return records


def label_paths(
    key,
    records: Sequence[dict],
    graphs: GraphSet,
    features,
    graphdef,
    params,
    vocab: Vocab,
    *,
    angle_repeat: int,
    max_len: int,
    max_path: int,
    instructions_per_path: int = 1,
    batch_size: int = 256,
    log: Callable[[str], None] | None = None,
) -> list[dict]:
    """The records with `instructions_per_path` sampled speaker instructions each (new dicts;
    instruction `k` of every path is drawn with `fold_in(key, k)`); `log` hears of the progress."""
    paths = path_batch([(r["scan"], r["path"], r["heading"]) for r in records], graphs, max_path)
    found, mask = action_features(graphs, features, paths, angle_repeat=angle_repeat)
    labelled = [dict(r, instructions=[]) for r in records]
    for k in range(instructions_per_path):
        texts = speak(
            jax.random.fold_in(key, k),
            graphdef,
            params,
            found,
            mask,
            vocab,
            mode="sample",
            max_len=max_len,
            batch_size=batch_size,
            log=log,
        )
        for record, text in zip(labelled, texts, strict=True):
            record["instructions"].append(text)
    return labelled


def write_r2r(path: str | os.PathLike, records: Sequence[dict]) -> str:
    """Writes `records` as an R2R JSON file (atomically); returns the file's SHA-256 hex."""
    data = json.dumps(list(records)).encode()
    faults.write_atomic(Path(path), data, what="the augmented paths")
    return hashlib.sha256(data).hexdigest()
