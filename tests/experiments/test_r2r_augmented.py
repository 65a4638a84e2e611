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
