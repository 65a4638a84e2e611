"""Feature providers: one call turns a `GraphSet` into its `FeatureTable`.

Experiment configs name a provider (a small frozen dataclass of settings, no arrays); the training
and evaluation code calls it once on the host. The synthetic world (a later issue) plugs in its own
by implementing the same `FeatureProvider` protocol.
"""

from __future__ import annotations

import dataclasses
import os
from typing import Protocol, runtime_checkable

import numpy as np

from lrxr.features.geometric import DEFAULT_MAX_RANGE, geometric_features, load_visibility
from lrxr.features.loaders import RESNET_FEATURE_SIZE, load_hdf5, load_tsv
from lrxr.features.table import FeatureError, FeatureTable, concatenate_tables
from lrxr.graphs import GraphSet


@runtime_checkable
class FeatureProvider(Protocol):
    """Anything that builds the panoramic `FeatureTable` of a `GraphSet`."""

    def __call__(self, graphs: GraphSet) -> FeatureTable: ...


@dataclasses.dataclass(frozen=True)
class TsvFeatures:
    """The R2R TSV (`ResNet-152-imagenet.tsv`), see `load_tsv`."""

    path: str | os.PathLike
    dtype: np.dtype | type = np.float16
    feature_size: int = RESNET_FEATURE_SIZE
    missing: str = "error"

    def __call__(self, graphs: GraphSet) -> FeatureTable:
        return load_tsv(self.path, graphs, dtype=self.dtype, feature_size=self.feature_size,
                        missing=self.missing)


@dataclasses.dataclass(frozen=True)
class Hdf5Features:
    """An HDF5 file of `<scan>_<viewpoint>` datasets, see `load_hdf5`."""

    path: str | os.PathLike
    dtype: np.dtype | type = np.float16
    feature_size: int | None = None
    missing: str = "error"

    def __call__(self, graphs: GraphSet) -> FeatureTable:
        return load_hdf5(self.path, graphs, dtype=self.dtype, feature_size=self.feature_size,
                         missing=self.missing)


@dataclasses.dataclass(frozen=True)
class GeometricFeatures:
    """Image-free geometric features, see `geometric_features`.

    With `connectivity_dir`, the connectivity files' `visible` flags restrict the counted
    viewpoints to those in line of sight (`load_visibility`); without it, walls are ignored.
    """

    max_range: float = DEFAULT_MAX_RANGE
    connectivity_dir: str | os.PathLike | None = None
    dtype: np.dtype | type = np.float32

    def __call__(self, graphs: GraphSet) -> FeatureTable:
        visible = (None if self.connectivity_dir is None
                   else load_visibility(self.connectivity_dir, graphs))
        return geometric_features(graphs, max_range=self.max_range, visible=visible,
                                  dtype=self.dtype)


@dataclasses.dataclass(frozen=True)
class ConcatenatedFeatures:
    """Several providers' tables concatenated along `F` (e.g. visual ++ geometric)."""

    providers: tuple[FeatureProvider, ...]
    dtype: np.dtype | type | None = None

    def __call__(self, graphs: GraphSet) -> FeatureTable:
        if not self.providers:
            raise FeatureError("ConcatenatedFeatures needs at least one provider")
        return concatenate_tables(*(p(graphs) for p in self.providers), dtype=self.dtype)
