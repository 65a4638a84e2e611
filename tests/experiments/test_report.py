"""The results tables of the README and the docs against the committed results files."""

from __future__ import annotations

import json
import shutil

import pytest

from experiments import report


def test_every_rendered_table_matches_the_committed_results_files():
    """The staleness test: a results file that changed without `python -m experiments.report`
    (or a table edited by hand) fails here, naming the page and the table."""
    assert report.check() == []


def test_every_table_a_page_asks_for_exists_and_every_table_is_shown_somewhere():
    shown = set()
    for page in report.pages():
        shown.update(m["name"] for m in report.REGION.finditer(page.read_text()))
    assert shown <= set(report.TABLES)
    assert set(report.TABLES) - shown == set()


def _site(tmp_path, body: str = "") -> tuple:
    """A README with one `speaker` region (and `body`) and a copy of the speaker's results."""
    root, results = tmp_path / "site", tmp_path / "results"
    (root / "docs").mkdir(parents=True)
    shutil.copytree(report.RESULTS / "speaker", results / "speaker")
    page = f"# x\n\n<!-- report:speaker -->\n<!-- /report:speaker -->\n{body}"
    (root / "README.md").write_text(report.render_page(page, results))
    return root, results


def test_a_changed_results_file_makes_its_table_stale(tmp_path):
    root, results = _site(tmp_path)
    assert report.check(root, results) == []
    assert "| val_seen   |     340 |     21.3 |         7.45 |" in (root / "README.md").read_text()
    path = results / "speaker" / "speaker.json"
    data = json.loads(path.read_text())
    data["speaker"]["val_seen"]["bleu4"] = 30.0
    path.write_text(json.dumps(data))
    assert report.check(root, results) == ["README.md: speaker"]


def test_a_table_edited_by_hand_is_stale(tmp_path):
    root, results = _site(tmp_path)
    readme = root / "README.md"
    readme.write_text(readme.read_text().replace("21.3", "21.4"))
    assert report.check(root, results) == ["README.md: speaker"]


def test_an_indented_marker_is_text_not_a_region(tmp_path):
    root, results = _site(tmp_path, "\n```\n    <!-- report:nothing -->\n```\n")
    assert report.check(root, results) == []


def test_an_unknown_table_names_the_page_and_line(tmp_path):
    root, results = _site(tmp_path)
    (root / "docs" / "a.md").write_text("x\n\n<!-- report:nope -->\n<!-- /report:nope -->\n")
    with pytest.raises(report.ReportError, match=r"docs/a.md:3: unknown table 'nope'"):
        report.check(root, results)


def test_a_marker_without_its_pair_is_an_error(tmp_path):
    root, results = _site(tmp_path)
    (root / "docs" / "a.md").write_text("<!-- report:speaker -->\nno end\n")
    with pytest.raises(report.ReportError, match="docs/a.md: a report marker without its pair"):
        report.check(root, results)


def test_a_missing_results_file_or_field_is_named(tmp_path):
    root, results = _site(tmp_path)
    (results / "speaker" / "speaker.json").unlink()
    with pytest.raises(report.ReportError, match=r"speaker/speaker.json: results file not found"):
        report.check(root, results)
    (results / "speaker" / "speaker.json").write_text(json.dumps({"other": 1}))
    with pytest.raises(report.ReportError, match=r"speaker/speaker.json: no field 'speaker'"):
        report.check(root, results)


def test_the_command_checks_and_renders(tmp_path, monkeypatch, capsys):
    root, results = _site(tmp_path)
    readme = root / "README.md"
    rendered = readme.read_text()
    readme.write_text(rendered.replace("21.3", "21.4"))
    monkeypatch.setattr(report, "ROOT", root)
    monkeypatch.setattr(report, "RESULTS", results)
    assert report.main(["--check"]) == 1
    assert "stale: README.md: speaker" in capsys.readouterr().err
    assert report.main([]) == 0
    assert readme.read_text() == rendered
    assert report.main(["--check"]) == 0
