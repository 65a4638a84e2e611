"""Geometric panoramic features computed from the connectivity graph alone (no images).

They let real R2R episodes be trained and evaluated on machines without the ResNet features: each
of the 36 views of a viewpoint describes the other viewpoints lying in that direction (how many,
how near, how far, up or down, how walkable) and the navigable neighbours in it. A viewpoint `j`
lies in view `view_index(heading(i -> j), elevation(i -> j))` of viewpoint `i`: the views partition
all directions into 30-degree heading sectors (+-15 degrees around `h * 30deg`) and three elevation
bands (below -15 degrees, between, above +15 degrees), the same buckets the environment uses to pick
the view facing a candidate, so a neighbour's candidate feature always sees that neighbour.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from lrxr.features.table import FeatureError, FeatureTable, allocate_table
from lrxr.features.views import NUM_VIEWS, view_bucket
from lrxr.graphs import GraphError, GraphSet, read_connectivity

__all__ = [
    "DEFAULT_MAX_RANGE",
    "GEOMETRIC_CHANNELS",
    "GRAPH_CHANNELS",
    "geometric_features",
    "load_visibility",
]

GEOMETRIC_CHANNELS = (
    "count",
    "fraction",
    "nearest_distance",
    "nearest_depth",
    "farthest_fraction",
    "mean_height_change",
    "mean_straightness",
    "navigable_count",
    "navigable_distance",
    "navigable_height_change",
)
"""Names of the channels of `geometric_features`, in order (see its docstring)."""

GRAPH_CHANNELS = ("navigable_degree", "navigable_spread")
"""The channels `geometric_features(..., graph_channels=True)` appends (see its docstring)."""

DEFAULT_MAX_RANGE = 10.0
"""Metres; about 85% of the `visible` viewpoint pairs of the Matterport3D scans lie within it."""


def geometric_features(
    graphs: GraphSet,
    *,
    max_range: float = DEFAULT_MAX_RANGE,
    visible: np.ndarray | None = None,
    graph_channels: bool = False,
    dtype: np.dtype | type = np.float32,
) -> FeatureTable:
    """Per-view geometry of every viewpoint, `[R + 1, 36, 10]` (12 with `graph_channels`).

    For viewpoint `i`, the *counted* viewpoints are the other included viewpoints `j` of its scan
    with Euclidean distance `d_ij <= max_range` and, when `visible` is given, `visible[s, i, j]`
    (the connectivity files' line-of-sight flags, see `load_visibility`; without them walls are
    ignored). The *navigable* ones are its graph neighbours (whatever their range or visibility).
    `dz_ij` is the height of `j` minus that of `i`. Empty views have all channels 0. Channels:

    0. `count`: number of counted viewpoints in the view.
    1. `fraction`: `count` over the number counted in all 36 views (0 when none at all).
    2. `nearest_distance`: metres to the nearest counted viewpoint in the view (a coarse depth).
    3. `nearest_depth`: `1 / (1 + nearest_distance)`, in (0, 1], near objects large.
    4. `farthest_fraction`: distance to the farthest counted viewpoint over `max_range`, (0, 1].
    5. `mean_height_change`: mean `dz_ij` (metres) of the counted viewpoints (other floors).
    6. `mean_straightness`: mean of `d_ij / geodesic_ij` over the counted viewpoints: 1 when the
       graph path there is a straight line, small for detours (around walls, via stairs), 0 for
       unreachable ones.
    7. `navigable_count`: number of navigable neighbours in the view.
    8. `navigable_distance`: metres to the nearest navigable neighbour in the view.
    9. `navigable_height_change`: mean `dz_ij` of the navigable neighbours in the view (stairs).

    With `graph_channels` (`GRAPH_CHANNELS`), how open the viewpoints one step away are:

    10. `navigable_degree`: mean degree (navigable neighbours) of the navigable neighbours in
        the view.
    11. `navigable_spread`: mean over the navigable neighbours `j` in the view of the mean
        Euclidean distance from `j` to its own neighbours (metres).

    A candidate's feature is the view facing it, so channels 8-11 are that candidate's step
    length, height change, degree and spread whenever no other neighbour shares its view
    (their means over the neighbours of the view otherwise).

    Vectorised NumPy over all node pairs of a scan (a loop over scans only); all 90 Matterport3D
    scans take about a second.

    Args:
      graphs: the scans.
      max_range: metres, > 0 (keyword-only, like the rest).
      visible: optional `[S, N, N]` bool, `visible[s, i, j]`: `j` can be seen from `i`.
      dtype: float32 or float16.

      graph_channels: append `GRAPH_CHANNELS` (off by default: the table of before).

    Returns:
      A `FeatureTable` with `F = len(GEOMETRIC_CHANNELS)` (`+ len(GRAPH_CHANNELS)`).
    """
    if not max_range > 0 or not np.isfinite(max_range):
        raise FeatureError(f"max_range must be a positive finite number of metres, got {max_range}")
    s_count, n_max = graphs.num_scans, graphs.max_nodes
    if visible is not None:
        visible = np.asarray(visible)
        if visible.shape != (s_count, n_max, n_max) or visible.dtype != bool:
            raise FeatureError(
                f"visible must be a bool array of shape {(s_count, n_max, n_max)} "
                f"(scans, nodes, nodes), got {visible.dtype} {visible.shape}"
            )
    size = len(GEOMETRIC_CHANNELS) + (len(GRAPH_CHANNELS) if graph_channels else 0)
    table = allocate_table(graphs, feature_size=size, dtype=dtype)
    for s in range(s_count):
        n = int(graphs.node_count[s])
        if n == 0:
            continue
        channels = _scan_channels(
            positions=np.asarray(graphs.positions[s, :n], np.float64),
            neighbors=np.asarray(graphs.neighbors[s, :n]),
            geodesic=np.asarray(graphs.distances[s, :n, :n], np.float64),
            visible=None if visible is None else visible[s, :n, :n],
            max_range=max_range,
            graph_channels=graph_channels,
        )
        table.features[table.row_index[s, :n]] = channels
    return table


def _scan_channels(
    *, positions, neighbors, geodesic, visible, max_range, graph_channels=False
) -> np.ndarray:
    """`[n, 36, C]` channels of one scan (see `geometric_features`)."""
    n = positions.shape[0]
    delta = positions[None, :, :] - positions[:, None, :]  # [n, n, 3], i -> j
    horizontal = np.hypot(delta[..., 0], delta[..., 1])
    distance = np.sqrt(horizontal**2 + delta[..., 2] ** 2)
    heading = np.mod(np.arctan2(delta[..., 0], delta[..., 1]), 2 * np.pi)
    elevation = np.arctan2(delta[..., 2], horizontal)
    # Flat (viewpoint, view) bucket of every pair.
    bucket = np.arange(n)[:, None] * NUM_VIEWS + view_bucket(heading, elevation, np)
    other = ~np.eye(n, dtype=bool)
    counted = other & (distance <= max_range)
    if visible is not None:
        counted &= visible
    navigable = np.zeros((n, n), bool)
    rows, slots = np.nonzero(neighbors >= 0)
    navigable[rows, neighbors[rows, slots]] = True
    navigable &= other
    with np.errstate(divide="ignore", invalid="ignore"):
        straightness = np.where(
            np.isfinite(geodesic) & (geodesic > 0), np.minimum(distance / geodesic, 1.0), 0.0
        )

    size = n * NUM_VIEWS

    def total(mask, weights=None):
        return np.bincount(bucket[mask], None if weights is None else weights[mask], minlength=size)

    def extreme(mask, ufunc, fill):
        out = np.full(size, fill)
        ufunc.at(out, bucket[mask], distance[mask])
        return out

    count = total(counted)
    safe = np.maximum(count, 1)
    per_node = count.reshape(n, NUM_VIEWS).sum(axis=1)
    fraction = count / np.repeat(np.maximum(per_node, 1), NUM_VIEWS)
    nearest = extreme(counted, np.minimum, np.inf)
    has = count > 0
    nearest = np.where(has, nearest, 0.0)
    nearest_depth = np.where(has, 1.0 / (1.0 + nearest), 0.0)
    farthest = extreme(counted, np.maximum, 0.0) / max_range
    height = total(counted, delta[..., 2]) / safe
    straight = total(counted, straightness) / safe

    nav_count = total(navigable)
    nav_has = nav_count > 0
    nav_nearest = np.where(nav_has, extreme(navigable, np.minimum, np.inf), 0.0)
    nav_height = total(navigable, delta[..., 2]) / np.maximum(nav_count, 1)

    planes = [
        count,
        fraction,
        nearest,
        nearest_depth,
        farthest,
        height,
        straight,
        nav_count,
        nav_nearest,
        nav_height,
    ]
    if graph_channels:
        degree = navigable.sum(axis=1).astype(np.float64)  # [n]
        spread = (navigable * distance).sum(axis=1) / np.maximum(degree, 1)  # [n]
        per_view = np.maximum(nav_count, 1)
        planes.append(total(navigable, np.broadcast_to(degree[None, :], (n, n))) / per_view)
        planes.append(total(navigable, np.broadcast_to(spread[None, :], (n, n))) / per_view)
    channels = np.stack(planes, axis=-1)
    return channels.reshape(n, NUM_VIEWS, len(planes))


def load_visibility(connectivity_dir: str | os.PathLike, graphs: GraphSet) -> np.ndarray:
    """The connectivity files' `visible` flags, aligned with `graphs` (the GraphSet drops them).

    Args:
      connectivity_dir: folder of `<scan>_connectivity.json` files.
      graphs: the scans (their included viewpoints) to align with.

    Returns:
      `[S, N, N]` bool, `visible[s, i, j]`: viewpoint `j` can be seen from viewpoint `i`
      (not necessarily symmetric); False for padded nodes and on the diagonal.

    Raises:
      FeatureError: a file is missing or malformed (checked by `lrxr.graphs.read_connectivity`,
        as `load_graph` checks it), lacks a viewpoint of the graphs or its `visible` flags.
    """
    root = Path(connectivity_dir)
    n_max = graphs.max_nodes
    out = np.zeros((graphs.num_scans, n_max, n_max), bool)
    for s, scan in enumerate(graphs.scans):
        path = root / f"{scan}_connectivity.json"
        try:
            records = read_connectivity(path)
        except GraphError as e:
            raise FeatureError(str(e)) from None
        position = {str(r.get("image_id")): k for k, r in enumerate(records)}
        ids = graphs.viewpoint_ids[s]
        try:
            index = np.array([position[vp] for vp in ids], np.int64)
        except KeyError as e:
            raise FeatureError(
                f"{path}: viewpoint {e.args[0]!r} of the graphs is not in the file"
            ) from None
        try:
            flags = np.array([records[k]["visible"] for k in index], bool)
        except KeyError:
            raise FeatureError(f"{path}: a viewpoint record has no field 'visible'") from None
        if flags.ndim != 2 or flags.shape[1] != len(records):
            raise FeatureError(
                f"{path}: field 'visible' must list {len(records)} flags per viewpoint"
            )
        n = len(ids)
        out[s, :n, :n] = flags[:, index]
        out[s, np.arange(n), np.arange(n)] = False
    return out
