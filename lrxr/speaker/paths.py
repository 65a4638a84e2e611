"""What the speaker reads of a path: the follower's feature of each action along it.

A path of `n` viewpoints is `n - 1` moves. At each move the speaker sees exactly what the
follower sees when it takes that move: the candidate feature of the neighbour it moves to (the
view facing it, `F` channels, with the `A` angle features of its direction relative to the
current heading; `lrxr.env.observe_episode`). `path_features` walks the pure environment along
the path with the path teacher (which follows a reference path exactly) and gathers them, so the
speaker and the follower can never disagree about features, headings or angle encodings.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from lrxr import env
from lrxr.graphs import PAD, GraphSet

__all__ = [
    "PathBatch",
    "action_features",
    "path_batch",
    "path_features",
    "path_features_episode",
]


@struct.dataclass
class PathBatch:
    """Paths as padded arrays (host NumPy or device); `L` path positions."""

    scan_index: np.ndarray  # [B] int32, into the GraphSet
    path: np.ndarray  # [B, L] int32, node indices, PAD padded
    path_length: np.ndarray  # [B] int32, >= 1
    heading: np.ndarray  # [B] float32, radians, R2R convention

    @classmethod
    def of(cls, batch) -> PathBatch:
        """The path fields of an `lrxr.data.EpisodeBatch`."""
        return cls(
            scan_index=batch.scan_index,
            path=batch.path,
            path_length=batch.path_length,
            heading=batch.heading,
        )


def path_batch(
    paths: Sequence[tuple[str, Sequence[str], float]], graphs: GraphSet, max_path: int
) -> PathBatch:
    """`(scan, viewpoint ids, heading)` triples as a `PathBatch` of `L = max_path` positions."""
    if not paths:
        raise ValueError("path_batch needs at least one path")
    rows = np.full((len(paths), max_path), PAD, np.int32)
    for b, (scan, viewpoints, _) in enumerate(paths):
        if not 1 <= len(viewpoints) <= max_path:
            raise ValueError(f"path {b} has {len(viewpoints)} viewpoints; 1..{max_path} fit")
        rows[b, : len(viewpoints)] = [graphs.index_of(scan, v) for v in viewpoints]
    return PathBatch(
        scan_index=np.array([graphs.scan_index(s) for s, _, _ in paths], np.int32),
        path=rows,
        path_length=np.array([len(v) for _, v, _ in paths], np.int32),
        heading=np.array([h for _, _, h in paths], np.float32),
    )


def path_features_episode(
    graphs, features, scan_index, path, path_length, heading, *, angle_repeat: int
) -> tuple[jax.Array, jax.Array]:
    """The action features of one path: `(features [L - 1, F + A], mask [L - 1] bool)`.

    Row `s` is the candidate feature of move `s` (to `path[s + 1]`), as the follower observes
    it standing on `path[s]` facing the heading it arrived with; rows past the path's
    `path_length - 1` moves are zeros with a False mask.
    """
    steps = max(path.shape[0] - 1, 1)
    state = env.reset_episode(
        graphs,
        scan_index,
        path,
        path_length,
        heading,
        jnp.full((1,), path_length - 1, jnp.int32),
        jnp.ones((), jnp.int32),
        max_steps=steps,
    )

    def move(state, _):
        observation = env.observe_episode(
            graphs, features, state, angle_repeat=angle_repeat, teacher="path"
        )
        action = observation.teacher_action
        return env.step_episode(graphs, state, action), observation.candidate_features[action]

    _, rows = jax.lax.scan(move, state, None, length=steps)
    mask = jnp.arange(steps) < path_length - 1
    return jnp.where(mask[:, None], rows, 0.0), mask


@functools.partial(jax.jit, static_argnames=("angle_repeat",))
def path_features(graphs, features, paths: PathBatch, *, angle_repeat: int):
    """Batched `path_features_episode`: `(features [B, L - 1, F + A], mask [B, L - 1])`."""
    core = functools.partial(path_features_episode, graphs, features, angle_repeat=angle_repeat)
    return jax.vmap(core)(paths.scan_index, paths.path, paths.path_length, paths.heading)


def action_features(graphs, features, paths: PathBatch, *, angle_repeat: int, rows: int = 2048):
    """`path_features` of any number of paths, `rows` at a time (one compiled shape: the last
    part repeats rows), on the device: `(features [B, L - 1, F + A], mask [B, L - 1])`."""
    size = int(np.shape(paths.path_length)[0])
    device_graphs, device_features = jax.device_put(graphs), jax.device_put(features)
    parts = []
    for start in range(0, size, rows):
        index = np.arange(start, start + rows) % size
        part = jax.tree.map(lambda x, i=index: np.asarray(x)[i], paths)
        found = path_features(device_graphs, device_features, part, angle_repeat=angle_repeat)
        kept = min(rows, size - start)
        parts.append(jax.tree.map(lambda x, n=kept: x[:n], found))
    return tuple(jnp.concatenate([p[k] for p in parts]) for k in range(2))
