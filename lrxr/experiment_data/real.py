"""The real data set's files: where each lives under one data folder, what it is for, and the
loaders that read them for an experiment.

    DIR/connectivity/<scan>_connectivity.json     Matterport3D graphs (every experiment)
    DIR/R2R/R2R_<split>.json                       R2R (Table 2: R2R pairs, validation)
    DIR/FGR2R/FGR2R_<split>.json                   Fine-Grained R2R (experiments.r2r)
    DIR/RxR/rxr_<split>_guide.jsonl.gz             RxR guide annotations, English kept
                                                   (Table 2: co pairs)
    DIR/LandmarkRxR/LandmarkRxR_<split>.json       Landmark-RxR (Table 2: sub pairs; Tables
                                                   3 / 4: sub, syn, co pairs and validation)
    DIR/features/ResNet-152-imagenet.tsv           36 x 2048 per viewpoint (EnvDrop TSV, or
                                                   an .hdf5 / .h5 file: `features_file`)
    DIR/glove/glove.6B.300d.txt                    GloVe-300 word vectors (`glove_file`)

`require` checks that every file a run needs exists before anything is loaded: the missing ones
are one `ConfigError` line naming each file and what it is for. A file that exists but is
malformed is one `ConfigError` line too: the loader's message (file, record, field) and what the
file is for, still before training starts.
"""

from __future__ import annotations

import contextlib
import dataclasses
from collections.abc import Callable, Iterator, Mapping
from pathlib import Path
from typing import Any, Literal

from lrxr.config import ConfigError, added_field
from lrxr.data import EN_RXR, DataError, Episode, load_fgr2r, load_landmark_rxr, load_r2r, load_rxr
from lrxr.features import (
    FeatureError,
    geometric_features,
    load_hdf5,
    load_tsv,
    load_visibility,
)
from lrxr.graphs import GraphError, load_graphs

__all__ = [
    "RealDataConfig",
    "RealFiles",
    "RealSet",
    "en_rxr",
    "load_features",
    "open_real",
    "require",
]


@dataclasses.dataclass(frozen=True)
class RealDataConfig:
    """Which optional inputs a real-data run uses, and where they are under the data folder.

    Attributes:
      features: `"image"` reads `features_file` (an error when it is missing), `"geometric"`
        computes `lrxr.features.geometric_features` from the graphs (no images), `"auto"`
        uses the file when it exists and geometric features otherwise.
      features_file: the TSV (`.tsv`) or HDF5 (`.hdf5`, `.h5`) file, relative to the data
        folder (or absolute).
      embeddings: `"glove"` initialises the word embeddings from `glove_file` (an error when
        it is missing), `"random"` does not, `"auto"` uses the file when it exists.
      glove_file: the GloVe text file (plain or gzipped), relative to the data folder.
      landmark_fields: Landmark-RxR field names as `documented=found` pairs, for files whose
        fields are named otherwise (e.g. `sub_paths=landmark_paths`).
      max_range: metres, `geometric_features`.
      line_of_sight: geometric features count only viewpoints the connectivity files mark
        visible.
      graph_channels: geometric features also describe the viewpoints one step away
        (`lrxr.features.GRAPH_CHANNELS`: their degree and spread).
    """

    features: Literal["auto", "image", "geometric"] = "auto"
    features_file: str = "features/ResNet-152-imagenet.tsv"
    embeddings: Literal["auto", "glove", "random"] = "auto"
    glove_file: str = "glove/glove.6B.300d.txt"
    landmark_fields: tuple[str, ...] = ()
    max_range: float = 10.0
    line_of_sight: bool = True
    graph_channels: bool = added_field(False)

    def field_map(self) -> dict[str, str]:
        """`landmark_fields` as `{documented: found}` (a `ConfigError` for a malformed pair)."""
        pairs = {}
        for item in self.landmark_fields:
            documented, sep, found = item.partition("=")
            if not sep or not documented or not found:
                raise ConfigError(
                    f"--real.landmark-fields {item!r}: expected documented=found, e.g. "
                    "sub_paths=landmark_paths"
                )
            pairs[documented] = found
        return pairs


@dataclasses.dataclass(frozen=True)
class RealFiles:
    """The paths of the real data set under `root` (see the module docstring)."""

    root: Path
    config: RealDataConfig = RealDataConfig()

    @property
    def connectivity(self) -> Path:
        return self.root / "connectivity"

    def r2r(self, split: str) -> Path:
        return self.root / "R2R" / f"R2R_{split}.json"

    def fgr2r(self, split: str) -> Path:
        return self.root / "FGR2R" / f"FGR2R_{split}.json"

    def rxr(self, split: str) -> Path:
        return self.root / "RxR" / f"rxr_{split}_guide.jsonl.gz"

    def landmark_rxr(self, split: str) -> Path:
        return self.root / "LandmarkRxR" / f"LandmarkRxR_{split}.json"

    @property
    def features(self) -> Path:
        return self.root / self.config.features_file

    @property
    def glove(self) -> Path:
        return self.root / self.config.glove_file

    def uses_images(self) -> bool:
        """Whether the run reads `features` (`"auto"`: when the file exists)."""
        mode = self.config.features
        return mode == "image" or (mode == "auto" and self.features.is_file())

    def uses_glove(self) -> bool:
        """Whether the run reads `glove` (`"auto"`: when the file exists)."""
        mode = self.config.embeddings
        return mode == "glove" or (mode == "auto" and self.glove.is_file())

    def shared_inputs(self) -> dict[Path, str]:
        """The graphs and the feature and GloVe files this config reads, with what each is for."""
        needed = {self.connectivity: "the Matterport3D connectivity graphs"}
        if self.uses_images():
            needed[self.features] = "the image features, 36 x 2048 per viewpoint"
        if self.uses_glove():
            needed[self.glove] = "the GloVe-300 word vectors of the embedding"
        return needed


def require(needed: Mapping[Path, str]) -> None:
    """Raises one `ConfigError` naming every missing path of `needed` and what it is for."""
    missing = [f"{path} ({why})" for path, why in needed.items() if not path.exists()]
    if missing:
        raise ConfigError(f"missing data: {'; '.join(missing)}")


def load_features(files: RealFiles, graphs, log: Callable[[str], None]):
    """The image features of `files` (TSV or HDF5 by extension) when the config uses them,
    else geometric features from the graphs; returns `(FeatureTable, note)`."""
    if files.uses_images():
        path = files.features
        loader = load_hdf5 if path.suffix in (".hdf5", ".h5") else load_tsv
        log(f"features: {path}")
        return loader(path, graphs), f"image features from {path.name}"
    config = files.config
    visible = load_visibility(files.connectivity, graphs) if config.line_of_sight else None
    note = (
        f"geometric features (no images: {files.features} not used); "
        f"max range {config.max_range} m{', line of sight' if visible is not None else ''}"
    )
    if config.graph_channels:
        note += ", with the graph channels (degree and spread one step away)"
    features = geometric_features(
        graphs, max_range=config.max_range, visible=visible, graph_channels=config.graph_channels
    )
    return features, note


def en_rxr(path: Path, graphs) -> tuple[list[Episode], str]:
    """The English (en-RxR) records of an RxR guide file and a note of how many were dropped."""
    everything = load_rxr(path, graphs)
    english = [e for e in everything if e.language in EN_RXR]
    note = (
        f"{path.name}: {len(english)} English records kept, "
        f"{len(everything) - len(english)} other-language records dropped"
    )
    return english, note


@dataclasses.dataclass
class RealSet:
    """What `open_real` read: the graphs, features, episodes by `(kind, split)`, notes."""

    graphs: Any
    features: Any
    episodes: dict[tuple[str, str], list[Episode]]
    notes: list[str]


KINDS = ("r2r", "fgr2r", "rxr", "landmark_rxr")
"""The episode files `open_real` reads, by the `RealFiles` method that names them."""


def open_real(
    files: RealFiles,
    needed: Mapping[tuple[str, str], str],
    log: Callable[[str], None],
    elsewhere: Mapping[tuple[str, str], Path] | None = None,
) -> RealSet:
    """Checks that the graphs, the features and GloVe files the config uses and every
    `(kind, split)` episode file of `needed` (with what each is for) exist (`require`), then
    loads them: graphs, features (`load_features`), episodes validated on the graphs; RxR
    keeps its English records (`en_rxr`), Landmark-RxR renames `config.landmark_fields`.
    `elsewhere` gives the path of a `needed` file that is not in the data folder (say, R2R
    train aligned by `experiments.align`, in FG-R2R's format: `("fgr2r", "train")`).

    Raises:
      ConfigError: one line naming every missing file and what it is for, or the first
        malformed one (the loader's file / record / field message and what it is for).
    """
    unknown = sorted({kind for kind, _ in needed} - set(KINDS))
    if unknown:
        raise ValueError(f"unknown episode files {unknown}; choose from {KINDS}")
    if stray := sorted(set(elsewhere or {}) - set(needed)):
        raise ValueError(f"elsewhere names files that are not needed: {stray}")
    paths = {key: getattr(files, key[0])(key[1]) for key in needed} | dict(elsewhere or {})
    require({**files.shared_inputs(), **{paths[key]: why for key, why in needed.items()}})
    fields = files.config.field_map()
    log(f"data: {files.root}")
    shared = files.shared_inputs()
    with _purpose(shared[files.connectivity]):
        graphs = load_graphs(files.connectivity)
    with _purpose(shared.get(files.features, "geometric features")):
        features, note = load_features(files, graphs, log)
    notes = [note]
    episodes = {}
    for (kind, split), path in paths.items():
        with _purpose(needed[kind, split]):
            if kind == "rxr":
                episodes[kind, split], dropped = en_rxr(path, graphs)
                notes.append(dropped)
            elif kind == "landmark_rxr":
                episodes[kind, split] = load_landmark_rxr(path, graphs, fields=fields or None)
            else:
                episodes[kind, split] = {"r2r": load_r2r, "fgr2r": load_fgr2r}[kind](path, graphs)
    return RealSet(graphs=graphs, features=features, episodes=episodes, notes=notes)


@contextlib.contextmanager
def _purpose(why: str) -> Iterator[None]:
    """Re-raises a malformed file's one-line error as a `ConfigError` that adds what the file
    is for."""
    try:
        yield
    except (DataError, FeatureError, GraphError) as error:
        raise ConfigError(f"{error} (in {why})") from None
