"""The synthetic Landmark world: generation from a seed, files in the real formats, and a cache.

`build_world(config)` makes the whole world in memory, deterministically from `config.seed`;
`generate_world(out_dir, config)` writes it (or reuses a cached copy whose manifest matches the
config) as the files the real-data loaders read:

    world.json                           manifest: version, config and its hash, counts, plan of
                                         every house (rooms, doors, viewpoint -> room / object)
    connectivity/<scan>_connectivity.json  Matterport3D connectivity records, one per viewpoint
    connectivity/scans.txt               every scan, one per line
    LandmarkRxR_<split>.json             RxR guide records + sub_instructions + sub_paths
    R2R_<split>.json                     the same paths as R2R records, `r2r_instructions` wordings
    features.hdf5                        one float32 dataset [36, F] per `<scan>_<viewpoint>`

Splits: `train` (paths in the training houses), `val_seen` (other paths in the training houses)
and `val_unseen` (paths in houses never seen in training). Files are byte-identical for one
config; a world is written to a temporary folder and renamed into place, so a crash never leaves
half a world behind.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import json
import os
import shutil
import uuid
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from lrxr.synthetic.episodes import PathIndex, SyntheticEpisode, candidate_paths, make_episode
from lrxr.synthetic.features import (
    CONCEPTS,
    FEATURE_BASES,
    concept_activations,
    feature_basis,
    panorama_features,
)
from lrxr.synthetic.layout import Layout, generate_layout, line_of_sight, random_scan_id
from lrxr.synthetic.objects import PlacedObject, object_of_viewpoint, place_objects

VERSION = 2
"""Generator version, part of the config hash: bump it whenever the generated files change, so a
changed generator never reuses a cached world of an older one."""

SPLITS = ("train", "val_seen", "val_unseen")
MANIFEST = "world.json"

# Independent random streams: changing one part of the config leaves the others' draws alone.
_LAYOUT, _EPISODES, _FEATURES, _BASIS = range(4)
_UNSEEN_OFFSET = 1_000_000  # house index offset of unseen houses


@dataclasses.dataclass(frozen=True)
class WorldConfig:
    """Everything that determines a synthetic world. The defaults train a small agent on a CPU
    in minutes; `WorldConfig.tiny()` is for tests.

    Attributes:
      seed: the world's seed.
      train_houses / unseen_houses: houses of the train (and val_seen) and val_unseen splits.
      train_instructions / val_seen_instructions / val_unseen_instructions: episodes per split
        (one Landmark-RxR record each).
      rooms_per_house: inclusive range of rooms per house (hubs included, staircase not).
      stairs_prob: probability that a house has a second floor reached by stairs.
      spacing: target distance between neighbouring viewpoints, metres.
      path_edges: inclusive range of edges on a reference path.
      rooms_on_path: inclusive range of rooms a reference path passes through.
      sub_paths: inclusive range of sub-paths per path.
      r2r_instructions: wordings per path in the R2R files (1-3).
      feature_size: feature channels `F`.
      feature_noise: standard deviation of the Gaussian feature noise.
      feature_basis: `"channels"` (concept c in channel c) or `"random"` (fixed random directions).
      object_decay: distance scale of object visibility, `exp(-d / object_decay)`, metres.
    """

    seed: int = 0
    train_houses: int = 12
    unseen_houses: int = 4
    train_instructions: int = 2000
    val_seen_instructions: int = 200
    val_unseen_instructions: int = 200
    rooms_per_house: tuple[int, int] = (4, 8)
    stairs_prob: float = 0.3
    spacing: float = 2.0
    path_edges: tuple[int, int] = (4, 12)
    rooms_on_path: tuple[int, int] = (2, 4)
    sub_paths: tuple[int, int] = (2, 4)
    r2r_instructions: int = 3
    feature_size: int = 64
    feature_noise: float = 0.08
    feature_basis: str = "channels"
    object_decay: float = 2.5

    def __post_init__(self):
        for name in ("train_houses", "unseen_houses", "train_instructions",
                     "val_seen_instructions", "val_unseen_instructions"):
            if getattr(self, name) < 1:
                raise ValueError(f"WorldConfig.{name} must be >= 1, got {getattr(self, name)}")
        for name in ("rooms_per_house", "path_edges", "rooms_on_path", "sub_paths"):
            value = tuple(getattr(self, name))
            if len(value) != 2 or value[0] > value[1] or value[0] < 1:
                raise ValueError(f"WorldConfig.{name} must be a range (lo, hi), 1 <= lo <= hi, "
                                 f"got {value}")
            object.__setattr__(self, name, (int(value[0]), int(value[1])))
        if self.sub_paths[0] < 2:
            raise ValueError(f"WorldConfig.sub_paths must start at >= 2, got {self.sub_paths}")
        if not 1 <= self.r2r_instructions <= 3:
            raise ValueError(f"WorldConfig.r2r_instructions must be 1..3, got "
                             f"{self.r2r_instructions}")
        if self.feature_basis not in FEATURE_BASES:
            raise ValueError(f"WorldConfig.feature_basis must be one of {FEATURE_BASES}, got "
                             f"{self.feature_basis!r}")
        if self.feature_basis == "channels" and self.feature_size < len(CONCEPTS):
            raise ValueError(f"WorldConfig.feature_size must be >= {len(CONCEPTS)} with the "
                             f"'channels' basis, got {self.feature_size}")
        if not 0 <= self.stairs_prob <= 1:
            raise ValueError(f"WorldConfig.stairs_prob must be in [0, 1], got {self.stairs_prob}")
        if self.spacing <= 0 or self.feature_noise < 0 or self.object_decay <= 0:
            raise ValueError("WorldConfig.spacing and object_decay must be > 0, feature_noise >= 0")

    @classmethod
    def tiny(cls, seed: int = 0, **overrides: Any) -> WorldConfig:
        """A world for tests: 2 training houses, 1 unseen, about 50 episodes."""
        values = dict(seed=seed, train_houses=2, unseen_houses=1, train_instructions=30,
                      val_seen_instructions=10, val_unseen_instructions=10)
        values.update(overrides)
        return cls(**values)

    def to_dict(self) -> dict[str, Any]:
        return {k: list(v) if isinstance(v, tuple) else v
                for k, v in dataclasses.asdict(self).items()}

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> WorldConfig:
        fields = {f.name for f in dataclasses.fields(cls)}
        unknown = set(values) - fields
        if unknown:
            raise ValueError(f"unknown WorldConfig fields: {sorted(unknown)}")
        return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in values.items()})

    def hash(self) -> str:
        """16 hex digits identifying this config and the generator version."""
        text = json.dumps({"version": VERSION, "config": self.to_dict()}, sort_keys=True)
        return hashlib.sha256(text.encode()).hexdigest()[:16]


@dataclasses.dataclass(frozen=True, eq=False)
class House:
    """One generated house. `N` viewpoints, `V` = 36 views, `F` features."""

    split: str  # "train" (train and val_seen paths) or "val_unseen"
    layout: Layout
    objects: tuple[PlacedObject, ...]
    features: np.ndarray  # [N, V, F] float32

    @property
    def scan(self) -> str:
        return self.layout.scan


@dataclasses.dataclass(frozen=True, eq=False)
class World:
    """A whole synthetic world in memory (see `build_world`)."""

    config: WorldConfig
    houses: tuple[House, ...]
    episodes: dict[str, tuple[SyntheticEpisode, ...]]  # split -> episodes
    basis: np.ndarray  # [C, F] concept -> feature map shared by every house

    def house(self, scan: str) -> House:
        for h in self.houses:
            if h.scan == scan:
                return h
        raise KeyError(f"scan {scan!r} is not a house of this world")

    def scans(self, split: str | None = None) -> tuple[str, ...]:
        """Every scan, or the scans whose houses hold a split's episodes."""
        if split is None:
            return tuple(h.scan for h in self.houses)
        if split not in SPLITS:
            raise KeyError(f"unknown split {split!r}; splits are {SPLITS}")
        kind = "val_unseen" if split == "val_unseen" else "train"
        return tuple(h.scan for h in self.houses if h.split == kind)


def _rng(config: WorldConfig, stream: int, index: int) -> np.random.Generator:
    return np.random.default_rng([config.seed, stream, index])


def _share(total: int, parts: int) -> list[int]:
    base, extra = divmod(total, parts)
    return [base + (1 if i < extra else 0) for i in range(parts)]


def build_world(config: WorldConfig | None = None) -> World:
    """Generates a world in memory, deterministically from `config.seed`."""
    config = config or WorldConfig()
    basis = feature_basis(_rng(config, _BASIS, 0), feature_size=config.feature_size,
                          kind=config.feature_basis)
    house_indices = ([("train", i) for i in range(config.train_houses)]
                     + [("val_unseen", _UNSEEN_OFFSET + i) for i in range(config.unseen_houses)])
    houses, scans = [], set()
    for split, i in house_indices:
        rng = _rng(config, _LAYOUT, i)
        scan = random_scan_id(rng)
        while scan in scans:
            scan = random_scan_id(rng)
        scans.add(scan)
        layout = generate_layout(rng, scan=scan, rooms_per_house=config.rooms_per_house,
                                 stairs_prob=config.stairs_prob, spacing=config.spacing)
        objects = place_objects(rng, layout)
        activations = concept_activations(layout, objects, object_decay=config.object_decay)
        features = panorama_features(_rng(config, _FEATURES, i), activations, basis,
                                     noise=config.feature_noise)
        houses.append(House(split=split, layout=layout, objects=objects, features=features))

    episodes: dict[str, list[SyntheticEpisode]] = {s: [] for s in SPLITS}
    path_id = 0
    train = [(h, i) for h, (_, i) in zip(houses, house_indices, strict=True) if h.split == "train"]
    unseen = [(h, i) for h, (_, i) in zip(houses, house_indices, strict=True)
              if h.split == "val_unseen"]
    plans = [("val_seen", train, config.val_seen_instructions),
             ("train", train, config.train_instructions),
             ("val_unseen", unseen, config.val_unseen_instructions)]
    pools: dict[str, list] = {}
    for split, group, total in plans:
        for (house, i), count in zip(group, _share(total, len(group)), strict=True):
            if house.scan not in pools:
                index = PathIndex.build(house.layout, house.objects)
                candidates = candidate_paths(index, path_edges=config.path_edges,
                                             rooms_on_path=config.rooms_on_path)
                rng = _rng(config, _EPISODES, i)
                order = rng.permutation(len(candidates))
                pools[house.scan] = (index, rng, [candidates[k] for k in order])
            index, rng, pool = pools[house.scan]
            if split == "val_seen":
                if len(pool) <= count:
                    raise ValueError(f"house {house.scan} has {len(pool)} admissible paths, too "
                                     f"few for {count} val_seen paths and some train paths")
                chosen, pools[house.scan] = pool[:count], (index, rng, pool[count:])
            else:
                if not pool:
                    raise ValueError(f"house {house.scan} has no admissible path; widen "
                                     f"path_edges or rooms_on_path")
                # More episodes than distinct paths: paths repeat with new headings and wording.
                chosen = [pool[k % len(pool)] for k in range(count)]
            for path in chosen:
                episodes[split].append(make_episode(
                    rng, index, path, split=split, path_id=path_id,
                    variants=config.r2r_instructions, sub_paths=config.sub_paths))
                path_id += 1
    return World(config=config, houses=tuple(houses),
                 episodes={s: tuple(episodes[s]) for s in SPLITS}, basis=basis)


def _connectivity_records(layout: Layout) -> list[dict[str, Any]]:
    n = layout.num_viewpoints
    adjacency = layout.adjacency()
    xy = layout.positions[:, :2]
    ii, jj = np.triu_indices(n, 1)
    close = np.linalg.norm(layout.positions[ii] - layout.positions[jj], axis=-1) <= 10.0
    visible = np.zeros((n, n), bool)
    seen = line_of_sight(layout, xy[ii[close]], xy[jj[close]])
    visible[ii[close][seen], jj[close][seen]] = True
    visible |= visible.T
    records = []
    for v in range(n):
        x, y, z = (float(c) for c in layout.positions[v])
        records.append({
            "image_id": layout.viewpoint_ids[v],
            "pose": [1.0, 0.0, 0.0, x, 0.0, 1.0, 0.0, y, 0.0, 0.0, 1.0, z, 0.0, 0.0, 0.0, 1.0],
            "included": True,
            "visible": visible[v].tolist(),
            "unobstructed": adjacency[v].tolist(),
            "height": float(layout.heights[v]),
        })
    return records


def _house_manifest(house: House) -> dict[str, Any]:
    layout = house.layout
    anchored = object_of_viewpoint(layout, house.objects)
    return {
        "split": house.split,
        "rooms": [{"index": r.index, "type": r.type, "floor": r.floor, "bounds": list(r.bounds)}
                  for r in layout.rooms],
        "doors": [{"rooms": list(d.rooms), "center": list(d.center), "width": d.width}
                  for d in layout.doors],
        "viewpoints": {
            vid: {"room": layout.rooms[layout.room_of[v]].type,
                  "room_index": int(layout.room_of[v]),
                  "object": house.objects[anchored[v]].name if anchored[v] >= 0 else None}
            for v, vid in enumerate(layout.viewpoint_ids)},
        "objects": [{"name": o.name, "room_index": o.room,
                     "viewpoint": layout.viewpoint_ids[o.viewpoint], "position": list(o.position)}
                    for o in house.objects],
    }


def _landmark_record(world: World, episode: SyntheticEpisode, instruction_id: int) -> dict:
    ids = world.house(episode.scan).layout.viewpoint_ids
    return {
        "split": episode.split,
        "instruction_id": instruction_id,
        "annotator_id": 0,
        "language": "en-US",
        "path_id": episode.path_id,
        "scan": episode.scan,
        "path": [ids[v] for v in episode.path],
        "heading": episode.heading,
        "instruction": episode.instruction(0),
        "timed_instruction": [],
        "edit_distance": 0.0,
        "sub_instructions": list(episode.sub_instructions),
        "sub_paths": [[ids[v] for v in sub] for sub in episode.sub_paths],
    }


def _r2r_record(world: World, episode: SyntheticEpisode) -> dict:
    ids = world.house(episode.scan).layout.viewpoint_ids
    return {
        "distance": round(episode.distance, 2),
        "scan": episode.scan,
        "path_id": episode.path_id,
        "path": [ids[v] for v in episode.path],
        "heading": episode.heading,
        "instructions": [episode.instruction(k) for k in range(len(episode.instructions))],
    }


def _write_json(path: Path, obj: Any, indent: int | None = None) -> None:
    with open(path, "w") as f:
        json.dump(obj, f, indent=indent)
        f.write("\n")


def _counts(world: World) -> dict[str, Any]:
    eps = world.episodes
    return {
        "houses": {"train": len(world.scans("train")),
                   "val_unseen": len(world.scans("val_unseen"))},
        "viewpoints": sum(h.layout.num_viewpoints for h in world.houses),
        "edges": sum(len(h.layout.edges) for h in world.houses),
        "objects": sum(len(h.objects) for h in world.houses),
        "two_floor_houses": sum(h.layout.num_floors > 1 for h in world.houses),
        "episodes": {s: len(eps[s]) for s in SPLITS},
        "r2r_instructions": {s: sum(len(e.instructions) for e in eps[s]) for s in SPLITS},
        "sub_paths": {s: sum(len(e.landmarks) for e in eps[s]) for s in SPLITS},
        "mean_edges": {s: float(np.mean([len(e.path) - 1 for e in eps[s]])) for s in SPLITS},
    }


def manifest(world: World) -> dict[str, Any]:
    """The `world.json` content of a world."""
    return {
        "version": VERSION,
        "seed": world.config.seed,
        "config_hash": world.config.hash(),
        "config": world.config.to_dict(),
        "counts": _counts(world),
        "splits": {s: list(world.scans(s)) for s in SPLITS},
        "feature_size": world.config.feature_size,
        "feature_concepts": list(CONCEPTS),
        "feature_basis": (world.config.feature_basis if world.config.feature_basis == "channels"
                          else world.basis.tolist()),
        "houses": {h.scan: _house_manifest(h) for h in world.houses},
    }


def write_world(world: World, out_dir: str | os.PathLike) -> None:
    """Writes a world's files (see the module docstring) into `out_dir` (created if needed)."""
    out = Path(out_dir)
    (out / "connectivity").mkdir(parents=True, exist_ok=True)
    for house in world.houses:
        _write_json(out / "connectivity" / f"{house.scan}_connectivity.json",
                    _connectivity_records(house.layout))
    (out / "connectivity" / "scans.txt").write_text("".join(f"{s}\n" for s in world.scans()))
    instruction_id = 0
    for split in SPLITS:
        records = []
        for episode in world.episodes[split]:
            records.append(_landmark_record(world, episode, instruction_id))
            instruction_id += 1
        _write_json(out / f"LandmarkRxR_{split}.json", records, indent=1)
        _write_json(out / f"R2R_{split}.json",
                    [_r2r_record(world, e) for e in world.episodes[split]], indent=1)
    with h5py.File(out / "features.hdf5", "w", libver="earliest", track_order=False) as f:
        for house in world.houses:
            for v, vid in enumerate(house.layout.viewpoint_ids):
                f.create_dataset(f"{house.scan}_{vid}", data=house.features[v],
                                 dtype=np.float32, track_times=False)
    _write_json(out / MANIFEST, manifest(world), indent=1)


@dataclasses.dataclass(frozen=True)
class WorldFiles:
    """Paths of a written world's files."""

    root: Path

    @property
    def manifest(self) -> Path:
        return self.root / MANIFEST

    @property
    def connectivity_dir(self) -> Path:
        return self.root / "connectivity"

    @property
    def features(self) -> Path:
        return self.root / "features.hdf5"

    def landmark_rxr(self, split: str) -> Path:
        return self.root / f"LandmarkRxR_{_check_split(split)}.json"

    def r2r(self, split: str) -> Path:
        return self.root / f"R2R_{_check_split(split)}.json"

    def all(self) -> tuple[Path, ...]:
        """Every file a complete world has."""
        return (self.manifest, self.connectivity_dir / "scans.txt", self.features,
                *(self.landmark_rxr(s) for s in SPLITS), *(self.r2r(s) for s in SPLITS))


def _check_split(split: str) -> str:
    if split not in SPLITS:
        raise KeyError(f"unknown split {split!r}; splits are {SPLITS}")
    return split


def load_manifest(world_dir: str | os.PathLike) -> dict[str, Any]:
    """The parsed `world.json` of a written world."""
    path = Path(world_dir) / MANIFEST
    try:
        with open(path) as f:
            return json.load(f)
    except FileNotFoundError:
        raise FileNotFoundError(f"{path}: no world manifest (not a synthetic world folder)"
                                ) from None


def _matches(world_dir: Path, config: WorldConfig) -> bool:
    try:
        found = load_manifest(world_dir)
    except (FileNotFoundError, json.JSONDecodeError):
        return False
    files = WorldFiles(world_dir)
    scans = found.get("houses", {})
    return (found.get("version") == VERSION and found.get("config_hash") == config.hash()
            and all(p.exists() for p in files.all())
            and all((files.connectivity_dir / f"{s}_connectivity.json").exists() for s in scans))


def default_world_dir(config: WorldConfig | None = None) -> Path:
    """`$LRXR_CACHE_DIR/worlds/<hash>`, else `~/.cache/lrxr/worlds/<hash>`."""
    config = config or WorldConfig()
    base = os.environ.get("LRXR_CACHE_DIR")
    root = Path(base) if base else Path.home() / ".cache" / "lrxr"
    return root / "worlds" / config.hash()


def generate_world(out_dir: str | os.PathLike | None = None, config: WorldConfig | None = None,
                   *, overwrite: bool = False) -> Path:
    """Writes the world of `config` to `out_dir` unless a matching one is already there.

    Args:
      out_dir: the world folder (default: `default_world_dir(config)`).
      config: the world's config (default: `WorldConfig()`).
      overwrite: regenerate even when the folder holds a matching world.

    Returns:
      The world folder. A folder holding a world of another config is replaced; a non-empty
      folder that is not a world is never touched (`FileExistsError`).
    """
    config = config or WorldConfig()
    out = Path(out_dir) if out_dir is not None else default_world_dir(config)
    if not overwrite and _matches(out, config):
        return out
    if out.exists() and any(out.iterdir()) and not (out / MANIFEST).exists():
        raise FileExistsError(f"{out} exists and is not a synthetic world folder; refusing to "
                              f"replace it")
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.parent / f".{out.name}.tmp-{os.getpid()}-{uuid.uuid4().hex[:8]}"
    try:
        write_world(build_world(config), tmp)
        if out.exists():
            old = out.parent / f".{out.name}.old-{os.getpid()}-{uuid.uuid4().hex[:8]}"
            os.rename(out, old)
            os.rename(tmp, out)
            shutil.rmtree(old, ignore_errors=True)
        else:
            try:
                os.rename(tmp, out)
            except OSError:
                # Another process finished the same world first: keep theirs if it matches.
                if not _matches(out, config):
                    raise
    finally:
        with contextlib.suppress(FileNotFoundError):
            shutil.rmtree(tmp)
    return out


def summary(world: World) -> str:
    """A few lines of counts for logs."""
    c = _counts(world)
    lines = [f"synthetic world seed={world.config.seed} hash={world.config.hash()}: "
             f"{c['houses']['train']} train + {c['houses']['val_unseen']} unseen houses, "
             f"{c['viewpoints']} viewpoints, {c['edges']} edges, {c['objects']} objects"]
    for s in SPLITS:
        lines.append(f"  {s}: {c['episodes'][s]} episodes, {c['sub_paths'][s]} sub-paths, "
                     f"{c['mean_edges'][s]:.1f} edges per path")
    return "\n".join(lines)

