"""`python -m experiments.align` end to end on a tiny real-format data set (three real scans,
their real R2R and FG-R2R records), and its one-line errors."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from experiments.align import MARKERS, main, parse, render_tables
from lrxr.data import load_fgr2r
from lrxr.graphs import load_graphs

SCANS = ("gZ6f7yhEvPG", "GdvgFV5R1Z5", "8194nk5LbLH")  # tests/real_fixture.py's


@pytest.fixture(scope="module")
def tiny(data_dir, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("tiny")
    for folder in ("connectivity", "R2R", "FGR2R"):
        (out / folder).mkdir()
    for scan in SCANS:
        name = f"{scan}_connectivity.json"
        shutil.copy(data_dir / "connectivity" / name, out / "connectivity" / name)
    for source, split in [("R2R", s) for s in ("train", "val_seen", "val_unseen")] + [
        ("FGR2R", "val_seen"),
        ("FGR2R", "val_unseen"),
    ]:
        name = f"{source}_{split}.json"
        records = json.loads((data_dir / source / name).read_text())
        (out / source / name).write_text(json.dumps([r for r in records if r["scan"] in SCANS]))
    return out


def test_writes_fgr2r_files_results_and_the_docs_tables(tiny, tmp_path):
    results, train = tmp_path / "results", tmp_path / "cache" / "FGR2R_train.json"
    page = tmp_path / "page.md"
    page.write_text(f"# Page\n\n{MARKERS[0]}\nstale table\n{MARKERS[1]}\n\nafter\n")
    argv = ["--data", str(tiny), "--out", str(results), "--train-file", str(train)]
    assert main([*argv, "--docs", str(page)]) == 0
    stored = json.loads((results / "alignment.json").read_text())
    graphs = load_graphs(tiny / "connectivity")
    for split in ("train", "val_seen", "val_unseen"):
        file = train if split == "train" else results / f"FGR2R_{split}.json"
        episodes = load_fgr2r(file, graphs)
        r2r = json.loads((tiny / "R2R" / f"R2R_{split}.json").read_text())
        assert len(episodes) == sum(len(r["instructions"]) for r in r2r) > 0
        assert all(e.sub_paths is not None for e in episodes)
        assert stored["aligned"][split]["statistics"]["instructions"] == len(episodes)
    unseen = stored["agreement"]["val_unseen"]
    assert set(unseen) == {
        "aligner",
        "proportional",
        "random",
        "split_aligner",
        "split_proportional",
        "splitter",
    }
    assert unseen["aligner"]["boundaries"] == unseen["proportional"]["boundaries"] > 0
    text = page.read_text()
    assert "stale table" not in text and text.endswith("after\n")
    assert "| val_unseen" in text and (results / "ALIGNMENT.md").read_text().count("| val_") >= 6
    assert "sha256 " + stored["aligned"]["train"]["sha256"] in (results / "COMMAND.md").read_text()


def test_the_same_run_writes_the_same_files(tiny, tmp_path):
    for name in ("a", "b"):
        argv = ["--data", str(tiny), "--out", str(tmp_path / name)]
        assert main([*argv, "--train-file", str(tmp_path / name / "t" / "FGR2R_train.json")]) == 0
    for name in ("FGR2R_val_seen.json", "FGR2R_val_unseen.json", "t/FGR2R_train.json"):
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes()


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--train-file", "{tmp}/train.json"], "--train-file: must be named FGR2R_train.json"),
        (["--docs", "{tmp}/missing.md"], "--docs: no file"),
    ],
)
def test_bad_arguments_exit_2_naming_the_option(argv, message, tiny, tmp_path, capsys):
    argv = [a.format(tmp=tmp_path) for a in argv]
    with pytest.raises(SystemExit) as info:
        parse(["--data", str(tiny), "--out", str(tmp_path / "out"), *argv])
    assert info.value.code == 2
    assert message in capsys.readouterr().err


def test_a_data_folder_without_r2r_is_an_error_naming_the_file(tmp_path, capsys):
    (tmp_path / "connectivity").mkdir()
    with pytest.raises(SystemExit):
        parse(["--data", str(tmp_path), "--out", str(tmp_path / "out")])
    assert "--data: no R2R_train.json under" in capsys.readouterr().err


RESULTS = Path(__file__).resolve().parents[2] / "experiments" / "results" / "alignment"
DOCS = Path(__file__).resolve().parents[2] / "docs" / "alignment.md"


def test_the_committed_pages_render_the_committed_json():
    tables = render_tables(json.loads((RESULTS / "alignment.json").read_text()))
    assert tables in (RESULTS / "ALIGNMENT.md").read_text()
    page = DOCS.read_text()
    assert f"{MARKERS[0]}\n\n{tables}\n\n{MARKERS[1]}" in page
