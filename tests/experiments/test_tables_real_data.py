"""`table2` / `table3 --data real --fast` and `table3 --data r2r-aligned --fast` end to end on a
tiny data set in the real formats (`tests/real_fixture.py`), and the one-line errors for missing
files."""

from __future__ import annotations

import dataclasses
import json
import math

import pytest
from real_fixture import write_aligned_train, write_real_dataset
from untrained import record_trainers

from experiments import claims, table2, table3
from lrxr.config import ConfigError
from lrxr.experiment_data import RealDataConfig
from lrxr.paper import tables
from lrxr.paper.tables import DataRequest, fast_config

FLAGS = ["--fast", "--seeds", "1", "--data", "real", "--real.features", "image"]
GLOVE = ["--real.embeddings", "glove", "--policy.word-dim", "300"]


@pytest.fixture(scope="module")
def real_dir(data_dir, tmp_path_factory):
    return write_real_dataset(data_dir, tmp_path_factory.mktemp("real"))


def _check(out, name, numbers, metrics):
    saved = json.loads((out / f"{name}.json").read_text())
    assert [int(n) for n in saved["results"]] == list(numbers)
    for number, result in saved["results"].items():
        for split in ("val_seen", "val_unseen"):
            for metric in metrics:
                value = result["splits"][split]["mean"][metric]
                assert math.isfinite(value), (number, split, metric)
    markdown = (out / f"{name}.md").read_text()
    assert "n/a" not in markdown  # every paper cell is filled
    assert (out / f"{name}.png").stat().st_size > 10_000
    return saved, markdown


@pytest.mark.slow
def test_table3_real_fast_trains_evaluates_and_writes(real_dir, tmp_path, monkeypatch):
    out = tmp_path / "table3"
    args = [*FLAGS, *GLOVE, "--data-dir", str(real_dir), "--models", "7", "--out", str(out)]
    built = record_trainers(monkeypatch, tables)
    assert table3.main(table3.TABLE, args, description="") == 0
    metrics = ("ndtw", "sdtw", "sr", "sa", "ssa", "ln", "ln_rate")
    saved, markdown = _check(out, "table3", (7,), metrics)  # RL rows: test_paper_tables.py
    # It learns: #7 against its own untrained start on val_seen (the fixture's 2 episodes, in
    # the training houses). Measured (2-core CPU): nDTW 0.31 -> 0.74 before issue 34's hash
    # dropout and 0.31 -> 0.46 with it, navigation error 4.1 -> 1.6 m before; a zeroed IL loss or
    # detached logits stay at the start. (val_unseen, 30 episodes
    # in houses never seen, barely moves in 20 updates: nDTW 0.26 -> 0.33.)
    (model7,) = built
    start = model7.untrained()
    trained = saved["results"]["7"]["splits"]["val_seen"]["mean"]
    assert trained["ndtw"] >= start["val_seen/ndtw"] + 0.1, (start["val_seen/ndtw"], trained)
    assert trained["ne"] <= start["val_seen/ne"] - 1.0, (start["val_seen/ne"], trained)
    assert "| #7  | sub " in markdown and "49.4" in markdown  # #7's published val_unseen SA
    assert any("image features from ResNet-152-imagenet.tsv" in n for n in saved["notes"])
    assert any("word embeddings from glove.6B.300d.txt" in n for n in saved["notes"])


@pytest.mark.slow
def test_table2_real_fast_reads_rxr_english_only(real_dir, tmp_path):
    out = tmp_path / "table2"
    args = [*FLAGS, "--real.embeddings", "random", "--data-dir", str(real_dir), "--models", "5"]
    args += ["--out", str(out)]
    assert table2.main(table2.TABLE, args, description="") == 0
    saved, markdown = _check(out, "table2", (5,), ("ndtw", "sdtw", "sr"))
    assert "| #5  | R2R + sub + co " in markdown
    # 27 R2R train instructions as guide records, every third one Hindi.
    assert (
        "rxr_train_guide.jsonl.gz: 18 English records kept, 9 other-language records dropped"
        in (saved["notes"])
    )


@pytest.mark.slow
def test_table3_on_aligned_r2r_trains_evaluates_and_claims_read_it(real_dir, tmp_path, capsys):
    aligned = write_aligned_train(real_dir, tmp_path / "FGR2R_train.json")
    out, results = tmp_path / "table3", tmp_path / "results"
    args = ["--fast", "--seeds", "2", "--data", "r2r-aligned", "--aligned", str(aligned)]
    args += ["--data-dir", str(real_dir), "--models", "9,11", "--out", str(out)]
    assert table3.main(table3.TABLE, [*args, "--results", str(results)], description="") == 0
    metrics = ("ndtw", "sdtw", "sr", "sa", "ssa", "ln", "ln_rate")
    saved, markdown = _check(results, "table3", (9, 11), metrics)
    assert saved["data"] == f"r2r-aligned ({real_dir})"
    # The pairs of R2R train's 27 instructions, aligned: R2R's own texts as the complete pairs.
    r2r_train = json.loads((real_dir / "R2R" / "R2R_train.json").read_text())
    assert sum(len(r["instructions"]) for r in r2r_train) == 27
    assert any(n.startswith("aligned R2R train: FGR2R_train.json (sha256 ") for n in saved["notes"])
    assert any("27 instructions, 27 with sub-paths" in n for n in saved["notes"])
    assert any("geometric features" in n for n in saved["notes"])
    assert "val_unseen SR (paper, Landmark-RxR)" in markdown and "another dataset" in markdown
    config = saved["results"]["11"]["config"]
    assert config["data"] == "r2r-aligned" and config["real"]["embeddings"] == "random"
    # Validation is FG-R2R val's records, scored on R2R's paths and FG-R2R's human sub-paths.
    human = json.loads((real_dir / "FGR2R" / "FGR2R_val_unseen.json").read_text())
    first = f"{human[0]['path_id']}_0"
    for number in (9, 11):
        episodes = json.loads((results / f"model{number}" / "episodes.json").read_text())
        unseen = episodes["splits"]["val_unseen"]
        assert unseen["instruction_ids"][0] == first
        assert unseen["landmarks"][0] == len(human[0]["chunk_view"][0])
        assert len(unseen["per_seed"]["sr"]) == 2
    capsys.readouterr()
    verdicts = tmp_path / "claims"
    assert claims.main(["--table3", str(results), "--out", str(verdicts), "--draws", "100"]) == 0
    found = {c["name"]: c for c in json.loads((verdicts / "claims.json").read_text())["claims"]}
    judged = found["sub-and-complete"]
    assert judged["verdict"] in ("holds", "reversed", "inconclusive")
    assert [c["metric"] for c in judged["comparisons"]] == ["sr", "ssa", "ln"]
    with pytest.raises(SystemExit) as info:  # Table 2 has no aligned R2R reading
        table2.main(table2.TABLE, args, description="")
    assert info.value.code == 2
    assert "--aligned: table2 reads an aligned file with no --data value" in capsys.readouterr().err


def _without(real_dir, tmp_path, *missing):
    """A data folder with every folder of `real_dir` but `missing`."""
    for folder in real_dir.iterdir():
        if folder.name not in missing:
            (tmp_path / folder.name).symlink_to(folder)
    return tmp_path


def test_a_missing_file_is_one_error_naming_it_before_loading(real_dir, tmp_path, capsys):
    data = _without(real_dir, tmp_path, "RxR", "features", "glove")
    with pytest.raises(SystemExit) as info:
        table2.main(
            table2.TABLE,
            [
                "--fast",
                "--data",
                "real",
                "--data-dir",
                str(data),
                "--models",
                "3",
                "--out",
                str(tmp_path / "o"),
            ],
            description="",
        )
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1
    assert f"{data}/RxR/rxr_train_guide.jsonl.gz (en-RxR train guide annotations" in err
    # The paper preset requires the image features and GloVe; #1 needs only R2R.
    with pytest.raises(SystemExit):
        table2.main(
            table2.TABLE,
            ["--paper", "--data-dir", str(data), "--models", "1", "--out", str(tmp_path / "p")],
            description="",
        )
    err = capsys.readouterr().err
    assert "ResNet-152-imagenet.tsv (the image features, 36 x 2048 per viewpoint)" in err
    assert "glove.6B.300d.txt (the GloVe-300 word vectors of the embedding)" in err
    config = fast_config()
    request = DataRequest(data_dir=data, pairs=frozenset({"r2r"}))
    loaded = table2.load(config, request, log=lambda message: None)
    assert list(loaded.sources) == ["r2r"] and loaded.embeddings is None
    assert loaded.features.feature_size == 10  # geometric features: no image file here
    bad = RealDataConfig(landmark_fields=("sub_paths",))
    with pytest.raises(ConfigError, match="expected documented=found"):
        bad.field_map()


def test_a_malformed_file_is_one_error_naming_record_field_and_purpose(real_dir, tmp_path):
    data = _without(real_dir, tmp_path, "LandmarkRxR")
    records = json.loads((real_dir / "LandmarkRxR" / "LandmarkRxR_train.json").read_text())
    del records[1]["sub_paths"]
    (data / "LandmarkRxR").mkdir()
    (data / "LandmarkRxR" / "LandmarkRxR_train.json").write_text(json.dumps(records))
    request = DataRequest(data_dir=data, pairs=frozenset({"sub"}))
    config = dataclasses.replace(fast_config(), real=RealDataConfig(embeddings="random"))
    with pytest.raises(ConfigError) as info:
        table2.load(config, request, log=lambda message: None)
    message = str(info.value)
    assert "\n" not in message
    assert f"LandmarkRxR_train.json: record {records[1]['instruction_id']}: field 'sub_paths'" in (
        message
    )
    assert message.endswith("(in Landmark-RxR train: the sub pairs of #2, #5, #6)")
