"""The synthetic world as an experiment's data: generated (or reused from the cache) and opened
with the real-data loaders."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from lrxr.features import FeatureTable, load_hdf5
from lrxr.graphs import GraphSet, load_graphs
from lrxr.synthetic import WorldConfig, WorldFiles, default_world_dir, generate_world

__all__ = ["open_world"]


def open_world(
    world: WorldConfig, log: Callable[[str], None]
) -> tuple[Path, WorldFiles, GraphSet, FeatureTable]:
    """`(root, WorldFiles, graphs, features)` of the synthetic world `world` (generated, or
    reused from the cache)."""
    root = generate_world(default_world_dir(world), world)
    files = WorldFiles(root)
    log(f"world: {root}")
    graphs = load_graphs(files.connectivity_dir)
    return root, files, graphs, load_hdf5(files.features, graphs)
