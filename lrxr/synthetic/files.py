"""A synthetic world on disk: the real file formats, the manifest and a cache keyed by config.

`generate_world(out_dir, config)` writes the world of `build_world(config)` (or reuses a cached
copy whose manifest matches the config) as the files the real-data loaders read:

    world.json                           manifest: version, config and its hash, counts, plan of
                                         every house (rooms, doors, viewpoint -> room / object)
    connectivity/<scan>_connectivity.json  Matterport3D connectivity records, one per viewpoint
    connectivity/scans.txt               every scan, one per line
    LandmarkRxR_<split>.json             RxR guide records + sub_instructions + sub_paths: the
                                         Landmark / RxR-style family
    R2R_<split>.json                     R2R records of the R2R-style family: paths of their own
                                         (4-6 edges), `r2r_instructions` terse wordings each
    features.hdf5                        one float32 dataset [36, F] per `<scan>_<viewpoint>`

The two instruction families are two domains over the same houses and nouns, as RxR and R2R
are (the paper's Table 2): Landmark-style instructions are long, one sub-instruction per
landmark with turns, distances and objects passed ("Turn left, walk about 4 meters and walk into
the kitchen and walk to the fridge."); R2R-style ones are a few short sentences over short
paths ("Hang a left into the kitchen. Halt at the fridge."); `lrxr.synthetic.domain` measures
the gap on a written world. Files are byte-identical for one config; a world is written to a
temporary folder and renamed into place, so a crash never leaves half a world behind.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import os
import shutil
import uuid
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from lrxr.synthetic.episodes import SyntheticEpisode
from lrxr.synthetic.features import CONCEPTS
from lrxr.synthetic.layout import Layout
from lrxr.synthetic.objects import object_of_viewpoint
from lrxr.synthetic.sight import line_of_sight
from lrxr.synthetic.world import SPLITS, VERSION, House, World, WorldConfig, build_world

__all__ = [
    "MANIFEST",
    "WorldFiles",
    "default_world_dir",
    "generate_world",
    "load_manifest",
    "manifest",
    "summary",
    "write_world",
]

MANIFEST = "world.json"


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
        records.append(
            {
                "image_id": layout.viewpoint_ids[v],
                "pose": [1.0, 0.0, 0.0, x, 0.0, 1.0, 0.0, y, 0.0, 0.0, 1.0, z, 0.0, 0.0, 0.0, 1.0],
                "included": True,
                "visible": visible[v].tolist(),
                "unobstructed": adjacency[v].tolist(),
                "height": float(layout.heights[v]),
            }
        )
    return records


def _house_manifest(house: House) -> dict[str, Any]:
    layout = house.layout
    anchored = object_of_viewpoint(layout, house.objects)
    return {
        "split": house.split,
        "rooms": [
            {"index": r.index, "type": r.type, "floor": r.floor, "bounds": list(r.bounds)}
            for r in layout.rooms
        ],
        "doors": [
            {"rooms": list(d.rooms), "center": list(d.center), "width": d.width}
            for d in layout.doors
        ],
        "viewpoints": {
            vid: {
                "room": layout.rooms[layout.room_of[v]].type,
                "room_index": int(layout.room_of[v]),
                "object": house.objects[anchored[v]].name if anchored[v] >= 0 else None,
            }
            for v, vid in enumerate(layout.viewpoint_ids)
        },
        "objects": [
            {
                "name": o.name,
                "room_index": o.room,
                "viewpoint": layout.viewpoint_ids[o.viewpoint],
                "position": list(o.position),
            }
            for o in house.objects
        ],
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
    eps, r2r = world.episodes, world.r2r_episodes
    return {
        "houses": {
            "train": len(world.scans("train")),
            "val_unseen": len(world.scans("val_unseen")),
        },
        "viewpoints": sum(h.layout.num_viewpoints for h in world.houses),
        "edges": sum(len(h.layout.edges) for h in world.houses),
        "objects": sum(len(h.objects) for h in world.houses),
        "two_floor_houses": sum(h.layout.num_floors > 1 for h in world.houses),
        "episodes": {s: len(eps[s]) for s in SPLITS},
        "sub_paths": {s: sum(len(e.landmarks) for e in eps[s]) for s in SPLITS},
        "mean_edges": {s: float(np.mean([len(e.path) - 1 for e in eps[s]])) for s in SPLITS},
        "r2r_paths": {s: len(r2r[s]) for s in SPLITS},
        "r2r_instructions": {s: sum(len(e.instructions) for e in r2r[s]) for s in SPLITS},
        "r2r_mean_edges": {s: float(np.mean([len(e.path) - 1 for e in r2r[s]])) for s in SPLITS},
    }


def manifest(world: World) -> dict[str, Any]:
    """The `world.json` content of a world."""
    return {
        "version": VERSION,
        "seed": world.config.seed,
        "config_hash": world.config.hash(),
        "config": dataclasses.asdict(world.config),
        "counts": _counts(world),
        "splits": {s: list(world.scans(s)) for s in SPLITS},
        "feature_size": world.config.feature_size,
        "feature_concepts": list(CONCEPTS),
        "feature_basis": (
            world.config.feature_basis
            if world.config.feature_basis == "channels"
            else world.basis.tolist()
        ),
        "houses": {h.scan: _house_manifest(h) for h in world.houses},
    }


def write_world(world: World, out_dir: str | os.PathLike) -> None:
    """Writes a world's files (see the module docstring) into `out_dir` (created if needed)."""
    out = Path(out_dir)
    (out / "connectivity").mkdir(parents=True, exist_ok=True)
    for house in world.houses:
        _write_json(
            out / "connectivity" / f"{house.scan}_connectivity.json",
            _connectivity_records(house.layout),
        )
    (out / "connectivity" / "scans.txt").write_text("".join(f"{s}\n" for s in world.scans()))
    instruction_id = 0
    for split in SPLITS:
        records = []
        for episode in world.episodes[split]:
            records.append(_landmark_record(world, episode, instruction_id))
            instruction_id += 1
        _write_json(out / f"LandmarkRxR_{split}.json", records, indent=1)
        _write_json(
            out / f"R2R_{split}.json",
            [_r2r_record(world, e) for e in world.r2r_episodes[split]],
            indent=1,
        )
    with h5py.File(out / "features.hdf5", "w", libver="earliest", track_order=False) as f:
        for house in world.houses:
            for v, vid in enumerate(house.layout.viewpoint_ids):
                f.create_dataset(
                    f"{house.scan}_{vid}",
                    data=house.features[v],
                    dtype=np.float32,
                    track_times=False,
                )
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
        return (
            self.manifest,
            self.connectivity_dir / "scans.txt",
            self.features,
            *(self.landmark_rxr(s) for s in SPLITS),
            *(self.r2r(s) for s in SPLITS),
        )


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
        raise FileNotFoundError(
            f"{path}: no world manifest (not a synthetic world folder)"
        ) from None


def _matches(world_dir: Path, config: WorldConfig) -> bool:
    try:
        found = load_manifest(world_dir)
    except (FileNotFoundError, json.JSONDecodeError):
        return False
    files = WorldFiles(world_dir)
    scans = found.get("houses", {})
    return (
        found.get("version") == VERSION
        and found.get("config_hash") == config.hash()
        and all(p.exists() for p in files.all())
        and all((files.connectivity_dir / f"{s}_connectivity.json").exists() for s in scans)
    )


def default_world_dir(config: WorldConfig | None = None) -> Path:
    """`$LRXR_CACHE_DIR/worlds/<hash>`, else `~/.cache/lrxr/worlds/<hash>`."""
    config = config or WorldConfig()
    base = os.environ.get("LRXR_CACHE_DIR")
    root = Path(base) if base else Path.home() / ".cache" / "lrxr"
    return root / "worlds" / config.hash()


def generate_world(
    out_dir: str | os.PathLike | None = None,
    config: WorldConfig | None = None,
    *,
    overwrite: bool = False,
) -> Path:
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
        raise FileExistsError(
            f"{out} exists and is not a synthetic world folder; refusing to replace it"
        )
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
    lines = [
        f"synthetic world seed={world.config.seed} hash={world.config.hash()}: "
        f"{c['houses']['train']} train + {c['houses']['val_unseen']} unseen houses, "
        f"{c['viewpoints']} viewpoints, {c['edges']} edges, {c['objects']} objects"
    ]
    for s in SPLITS:
        lines.append(
            f"  {s}: {c['episodes'][s]} episodes, {c['sub_paths'][s]} sub-paths, "
            f"{c['mean_edges'][s]:.1f} edges per path; R2R-style {c['r2r_paths'][s]} paths, "
            f"{c['r2r_instructions'][s]} instructions, {c['r2r_mean_edges'][s]:.1f} edges per path"
        )
    return "\n".join(lines)
