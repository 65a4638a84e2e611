"""Trajectory helpers shared by the metric and reward tests."""

from __future__ import annotations

import numpy as np

PAD = -1


def pad(paths, width, fill=PAD):
    """Node-index paths -> `([B, width] int32 padded with `fill`, [B] lengths)`."""
    out = np.full((len(paths), width), fill, np.int32)
    for b, p in enumerate(paths):
        out[b, : len(p)] = p
    return out, np.array([len(p) for p in paths], np.int32)


def random_walk(graph, rng, length, jump=0.1):
    """A walk along edges; with probability `jump` a step teleports to any node."""
    n = graph.neighbor_count.shape[0]
    node = int(rng.integers(n))
    walk = [node]
    while len(walk) < length:
        count = int(graph.neighbor_count[node])
        if count == 0 or rng.random() < jump:
            node = int(rng.integers(n))
        else:
            node = int(graph.neighbors[node, rng.integers(count)])
        walk.append(node)
    return walk
