"""A tiny real data set in exactly the real formats (`lrxr.experiment_data.real`'s layout): three
real Matterport3D scans with their real R2R and FG-R2R val records, and RxR guide, Landmark-RxR,
feature TSV and GloVe files written from those records (importable from a test module and a
script in `tests/`); `write_aligned_train` aligns its R2R train as `experiments.align` does.
"""

from __future__ import annotations

import base64
import csv
import gzip
import json
import shutil
from pathlib import Path

import numpy as np

from lrxr import alignment
from lrxr.data import tokenize
from lrxr.features import TSV_FIELDS
from lrxr.graphs import load_graphs

__all__ = ["SCANS", "write_aligned_train", "write_real_dataset"]

# The smallest real scans with R2R paths: two training houses (train, val_seen), one unseen.
SCANS = {"train": ("gZ6f7yhEvPG", "GdvgFV5R1Z5"), "val_unseen": ("8194nk5LbLH",)}
SPLITS = {"train": SCANS["train"], "val_seen": SCANS["train"], "val_unseen": SCANS["val_unseen"]}
LANGUAGES = ("en-US", "en-IN", "hi-IN")  # every third guide record is not English
GLOVE_DIM = 300
FEATURE_SIZE = 2048


def _r2r(source: Path, out: Path) -> dict[str, list[dict]]:
    records = {}
    for split, scans in SPLITS.items():
        found = json.loads((source / "R2R" / f"R2R_{split}.json").read_text())
        records[split] = [r for r in found if r["scan"] in scans]
        (out / "R2R" / f"R2R_{split}.json").write_text(json.dumps(records[split]))
    return records


def _fgr2r(source: Path, out: Path) -> None:
    """The real FG-R2R val records (human sub-paths) of the fixture's val scans."""
    for split in ("val_seen", "val_unseen"):
        found = json.loads((source / "FGR2R" / f"FGR2R_{split}.json").read_text())
        kept = [r for r in found if r["scan"] in SPLITS[split]]
        (out / "FGR2R" / f"FGR2R_{split}.json").write_text(json.dumps(kept))


def write_aligned_train(data: Path, path: Path) -> Path:
    """R2R train of the data set under `data` split and aligned by `lrxr.alignment` into an
    FG-R2R-format file at `path` (what `python -m experiments.align` writes); returns `path`."""
    graphs = load_graphs(data / "connectivity")
    records = json.loads((data / "R2R" / "R2R_train.json").read_text())
    aligned = [
        alignment.aligned_record(r, alignment.path_positions(graphs, r["scan"], r["path"]))
        for r in records
    ]
    path.write_text(json.dumps(aligned))
    return path


def _guide_records(split: str, records: list[dict]) -> list[dict]:
    """One RxR guide record per R2R instruction, in RxR's fields."""
    guides = []
    for record in records:
        for text in record["instructions"]:
            language = LANGUAGES[len(guides) % len(LANGUAGES)]
            words = text.split() if language != "hi-IN" else ["सीधे", "चलें"]
            guides.append(
                {
                    "split": split,
                    "instruction_id": 1000 + len(guides),
                    "annotator_id": len(guides) % 7,
                    "language": language,
                    "path_id": record["path_id"],
                    "scan": record["scan"],
                    "path": record["path"],
                    "heading": record["heading"],
                    "instruction": " ".join(words),
                    "timed_instruction": [
                        {"word": w, "start_time": i * 0.5, "end_time": i * 0.5 + 0.4}
                        for i, w in enumerate(words)
                    ],
                    "edit_distance": None,
                }
            )
    return guides


def _landmark(guide: dict) -> dict:
    """A Landmark-RxR record: the guide record cut into sentence sub-instructions, each with the
    sub-path between evenly spaced landmarks (consecutive sub-paths share their end / start)."""
    sentences = [s.strip() + "." for s in guide["instruction"].split(".") if s.strip()]
    path = guide["path"]
    count = max(1, min(len(sentences), len(path) - 1))
    subs = sentences[: count - 1] + [" ".join(sentences[count - 1 :])]
    ends = np.linspace(0, len(path) - 1, count + 1).round().astype(int)
    sub_paths = [path[a : b + 1] for a, b in zip(ends[:-1], ends[1:], strict=True)]
    return {**guide, "sub_instructions": subs, "sub_paths": sub_paths}


def _features(scans, source: Path, out: Path, rng) -> None:
    with open(out, "w", newline="") as f:
        writer = csv.DictWriter(f, delimiter="\t", fieldnames=list(TSV_FIELDS))
        for scan in scans:
            viewpoints = json.loads((source / f"{scan}_connectivity.json").read_text())
            for viewpoint in viewpoints:
                if not viewpoint["included"]:
                    continue
                panorama = rng.random((36, FEATURE_SIZE), dtype=np.float32)
                writer.writerow(
                    {
                        "scanId": scan,
                        "viewpointId": viewpoint["image_id"],
                        "image_w": 640,
                        "image_h": 480,
                        "vfov": 60,
                        "features": base64.b64encode(panorama.tobytes()).decode("ascii"),
                    }
                )


def write_real_dataset(source: Path, out: Path) -> Path:
    """Writes the data set under `out` (from the real data folder `source`) and returns `out`."""
    rng = np.random.default_rng(0)
    for folder in ("connectivity", "R2R", "FGR2R", "RxR", "LandmarkRxR", "features", "glove"):
        (out / folder).mkdir(parents=True, exist_ok=True)
    scans = sorted({s for group in SCANS.values() for s in group})
    for scan in scans:
        name = f"{scan}_connectivity.json"
        shutil.copy(source / "connectivity" / name, out / "connectivity" / name)
    (out / "connectivity" / "scans.txt").write_text("\n".join(scans) + "\n")
    _fgr2r(source, out)
    words = set()
    for split, records in _r2r(source, out).items():
        guides = _guide_records(split, records)
        with gzip.open(out / "RxR" / f"rxr_{split}_guide.jsonl.gz", "wt", encoding="utf-8") as f:
            f.writelines(json.dumps(g, ensure_ascii=False) + "\n" for g in guides)
        english = [g for g in guides if g["language"] != "hi-IN"]
        landmark = [_landmark(g) for g in english]
        (out / "LandmarkRxR" / f"LandmarkRxR_{split}.json").write_text(json.dumps(landmark))
        words.update(w for g in english for w in tokenize(g["instruction"]))
    _features(scans, source / "connectivity", out / "features" / "ResNet-152-imagenet.tsv", rng)
    with open(out / "glove" / "glove.6B.300d.txt", "w") as f:
        for word in sorted(words)[::2]:  # half the words: the others start random
            values = " ".join(f"{v:.5f}" for v in rng.normal(0, 0.4, GLOVE_DIM))
            f.write(f"{word} {values}\n")
    return out
