"""`experiments.r2r --augmented`: extra R2R-format pairs join R2R train at their share, and a
path outside R2R train's scans is refused before anything trains."""

from __future__ import annotations

import dataclasses
import json

import pytest

from experiments import r2r
from lrxr.config import ConfigError
from lrxr.data import load_r2r
from lrxr.graphs import load_graphs


def _records(episodes, first_id):
    return [
        {
            "distance": 10.0,
            "scan": e.scan,
            "path_id": first_id + i,
            "path": list(e.path),
            "heading": 0.0,
            "instructions": ["walk past the table and stop at the door"],
        }
        for i, e in enumerate(episodes)
    ]


@pytest.fixture(scope="module")
def real(data_dir):
    graphs = load_graphs(data_dir / "connectivity")
    splits = {
        s: load_r2r(data_dir / "R2R" / f"R2R_{s}.json", graphs) for s in ("train", "val_unseen")
    }
    return graphs, splits


def test_augmented_pairs_join_r2r_train_at_their_share(real, tmp_path):
    graphs, splits = real
    path = tmp_path / "R2R_augmented.json"
    path.write_text(json.dumps(_records(splits["train"][:6], 1_000_000)))
    config = dataclasses.replace(r2r.R2RConfig(), augmented=str(path), augmented_share=0.3)
    sources, weights = r2r.training_sources(config, graphs, {"train": splits["train"]}, log=print)
    assert sources["r2r"] is splits["train"]
    assert [e.path for e in sources["augmented"]] == [e.path for e in splits["train"][:6]]
    assert weights == pytest.approx({"r2r": 0.7, "augmented": 0.3})
    plain = r2r.training_sources(r2r.R2RConfig(), graphs, {"train": splits["train"]})
    assert plain == ({"r2r": splits["train"]}, None)


def test_an_augmented_path_in_an_unseen_scan_is_refused(real, tmp_path):
    graphs, splits = real
    path = tmp_path / "R2R_augmented.json"
    unseen = splits["val_unseen"][0]
    path.write_text(json.dumps(_records(splits["train"][:2] + [unseen], 7)))
    config = dataclasses.replace(r2r.R2RConfig(), augmented=str(path))
    with pytest.raises(ConfigError, match=rf"{path}: instruction 9_0 is in scan {unseen.scan}"):
        r2r.training_sources(config, graphs, {"train": splits["train"]})
    bad_share = dataclasses.replace(config, augmented_share=1.0)
    with pytest.raises(ConfigError, match="--augmented-share must be in"):
        r2r.training_sources(bad_share, graphs, {"train": splits["train"]})


def _fgr2r_records(episodes, first_id):
    """FG-R2R records of `episodes`' paths: two sub-instructions, the path cut in two."""
    records = []
    for i, e in enumerate(episodes):
        middle = max(1, len(e.path) // 2)
        records.append(
            {
                **_records([e], first_id + i)[0],
                "new_instructions": str([[["walk", "past", "the", "table"], ["stop"]]]),
                "chunk_view": [[[1, middle + 1], [middle + 1, len(e.path)]]],
            }
        )
    return records


def test_fine_grained_sub_pairs_join_at_their_share_and_fine_tuning_drops_augmented(real, tmp_path):
    graphs, splits = real
    fine = tmp_path / "FGR2R_train.json"
    fine.write_text(json.dumps(_fgr2r_records(splits["train"][:5], 2_000_000)))
    augmented = tmp_path / "R2R_augmented.json"
    augmented.write_text(json.dumps(_records(splits["train"][:3], 1_000_000)))
    config = dataclasses.replace(
        r2r.R2RConfig(),
        augmented=str(augmented),
        augmented_share=0.2,
        augmented_until=1500,
        fine_grained=str(fine),
        fine_grained_share=0.3,
    )
    sources, weights = r2r.training_sources(config, graphs, {"train": splits["train"]})
    assert weights == pytest.approx({"r2r": 0.5, "augmented": 0.2, "fine_grained": 0.3})
    pairs = sources["fine_grained"]
    assert len(pairs) == 10 and {p.kind for p in pairs} == {"sub"}
    first = splits["train"][0]
    middle = len(first.path) // 2
    assert list(pairs[0].path) == list(first.path[: middle + 1])
    assert list(pairs[1].path) == list(first.path[middle:])
    assert pairs[1].instruction == "stop"
    fine_tune, start = r2r.fine_tuning(config, weights)
    assert start == 1500 and fine_tune == {"r2r": 0.5, "augmented": 0.0, "fine_grained": 0.3}
    assert r2r.fine_tuning(r2r.R2RConfig(), None) == (None, None)
    too_much = dataclasses.replace(config, augmented_share=0.5, fine_grained_share=0.5)
    with pytest.raises(ConfigError, match="must stay below 1"):
        r2r.training_sources(too_much, graphs, {"train": splits["train"]})
    alone = dataclasses.replace(r2r.R2RConfig(), augmented_until=10)
    with pytest.raises(ConfigError, match="give --augmented"):
        r2r.training_sources(alone, graphs, {"train": splits["train"]})


def test_a_fine_grained_path_in_an_unseen_scan_is_refused(real, tmp_path):
    graphs, splits = real
    fine = tmp_path / "FGR2R_train.json"
    unseen = splits["val_unseen"][0]
    fine.write_text(json.dumps(_fgr2r_records([splits["train"][0], unseen], 5)))
    config = dataclasses.replace(r2r.R2RConfig(), fine_grained=str(fine))
    with pytest.raises(ConfigError, match=rf"{fine}: instruction 6_0 is in scan {unseen.scan}"):
        r2r.training_sources(config, graphs, {"train": splits["train"]})
    # A prefix run checks against the whole split's scans: a train path outside the prefix's
    # scans is accepted.
    prefix = {"train": splits["train"][:1]}
    other = next(e for e in splits["train"] if e.scan != splits["train"][0].scan)
    fine.write_text(json.dumps(_fgr2r_records([other], 5)))
    with pytest.raises(ConfigError, match="not an R2R train scan"):
        r2r.training_sources(config, graphs, prefix)
    every = {e.scan for e in splits["train"]}
    sources, _ = r2r.training_sources(config, graphs, prefix, train_scans=every)
    assert {p.scan for p in sources["fine_grained"]} == {other.scan}
