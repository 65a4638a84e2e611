"""The paper tables as smoke runs: every row and metric present and finite, per-episode results
that pool back to them, resume, bad options."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from untrained import record_trainers

from experiments import claims, curves, table2, table3
from lrxr.config import ConfigError
from lrxr.paper import tables
from lrxr.paper.episodes import read_episodes
from lrxr.paper.tables import model_setup, parse_models

TABLE3_METRICS = ("ndtw", "sdtw", "sr", "sa", "ssa", "ln", "ln_rate")


def _check_results(path, numbers, metrics, seeds):
    saved = json.loads(path.read_text())
    assert [int(n) for n in saved["results"]] == list(numbers)
    for number, result in saved["results"].items():
        for split in ("val_seen", "val_unseen"):
            stats = result["splits"][split]
            for metric in metrics:
                values = stats["per_seed"][metric]
                assert len(values) == seeds, (number, split, metric)
                assert all(math.isfinite(v) for v in values), (number, split, metric)
                assert stats["mean"][metric] == pytest.approx(sum(values) / seeds)
                assert math.isfinite(stats["std"][metric])
    return saved


def _check_episodes(out, saved, metrics, seeds, landmarks):
    """Each model's episodes.json pools back to its result.json, seed by seed."""
    for number, result in saved["results"].items():
        episodes = read_episodes(out / f"model{number}" / "episodes.json")
        assert episodes.model == int(number) and episodes.step == result["step"]
        assert list(episodes.seeds) == result["seeds"] and len(episodes.seeds) == seeds
        for split in ("val_seen", "val_unseen"):
            found = episodes.split(split)
            assert 0 < len(found.instruction_ids) <= 16  # fast_config's eval_max_episodes
            assert (found.landmarks is not None) == landmarks
            for metric in metrics:
                expected = result["splits"][split]["per_seed"][metric]
                per_seed = found.metric(metric).per_seed()
                assert per_seed == pytest.approx(expected, abs=1e-6), (number, split, metric)


@pytest.mark.slow
def test_table3_fast_runs_every_model_then_reads_them_back(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("LRXR_CACHE_DIR", str(tmp_path / "cache"))
    out, published = tmp_path / "table3", tmp_path / "published"
    args = ["--fast", "--out", str(out), "--results", str(published)]
    assert table3.main(table3.TABLE, args, description="") == 0
    saved = _check_results(out / "table3.json", range(7, 19), TABLE3_METRICS, seeds=2)
    # --results holds a copy of every result file and no checkpoint.
    copied = sorted(str(p.relative_to(published)) for p in published.rglob("*") if p.is_file())
    expected = [
        f"model{n}/{name}" for n in range(7, 19) for name in ("episodes.json", "result.json")
    ]
    assert copied == sorted(expected + ["table3.json", "table3.md", "table3.png"])
    for name in copied:
        assert (published / name).read_bytes() == (out / name).read_bytes(), name
    # On a machine without the checkpoints folder, the copies are the results: nothing trains.
    capsys.readouterr()
    elsewhere = ["--fast", "--out", str(tmp_path / "elsewhere"), "--results", str(published)]
    assert table3.main(table3.TABLE, [*elsewhere, "--models", "7,17"], description="") == 0
    printed = capsys.readouterr().out
    for number in (7, 13, 17):
        assert f"model #{number}: read back from {published / f'model{number}'}" in printed
    assert "starting fresh" not in printed and "resuming" not in printed
    _check_episodes(out, saved, TABLE3_METRICS, seeds=2, landmarks=True)
    # The RL rows continue #13's IL phase: they start where it stopped.
    assert {saved["results"][str(n)]["branch"] for n in range(14, 19)} == {13}
    il_steps = saved["results"]["13"]["step"]
    assert all(saved["results"][str(n)]["step"] > il_steps for n in range(14, 19))
    markdown = (out / "table3.md").read_text()
    for number in range(7, 19):
        assert f"| #{number} " in markdown
    assert "Table 4" in markdown and "val_unseen LN %" in markdown
    assert (out / "table3.png").stat().st_size > 10_000
    capsys.readouterr()

    # Run again for two models: #17 (and its IL branch #13) are read back, not retrained, and
    # #17, whose episodes.json is gone, scores its last checkpoint again, exactly. #7, without
    # either file (stopped before writing them), resumes at its last step: no training, and
    # the same files.
    written = {n: (out / f"model{n}" / "episodes.json").read_text() for n in (7, 17)}
    result7 = json.loads((out / "model7" / "result.json").read_text())
    for number in written:
        (out / f"model{number}" / "episodes.json").unlink()
    (out / "model7" / "result.json").unlink()
    args = ["--fast", "--out", str(out), "--models", "7,17"]
    assert table3.main(table3.TABLE, args, description="") == 0
    printed = capsys.readouterr().out
    for number in (13, 17):
        assert f"model #{number}: read back from" in printed
    assert printed.count("scoring its last checkpoint") == 1
    assert printed.count(f"resuming from checkpoint step {result7['step']}") == 1
    assert "starting fresh" not in printed
    for number, text in written.items():
        assert (out / f"model{number}" / "episodes.json").read_text() == text
    again = json.loads((out / "model7" / "result.json").read_text())
    assert {**again, "train_seconds": 0} == {**result7, "train_seconds": 0}
    _check_results(out / "table3.json", (7, 13, 17), TABLE3_METRICS, seeds=2)

    # The claims read the files as written: a verdict for every Table 3 claim.
    found = claims.compute({"table3": out}, draws=200)
    for claim in found["claims"]:
        expected = {"table3": {"holds", "reversed", "inconclusive"}, "table2": {"not run"}}
        assert claim["verdict"] in expected[claim["table"]], claim["name"]
    assert all("tau" in row for row in found["orderings"] if row["table"] == "table3")

    # Another config in the same folder is refused rather than mixed in.
    with pytest.raises(SystemExit) as exit_info:
        table3.main(table3.TABLE, [*args, "--train.il.iterations", "30"], description="")
    assert exit_info.value.code == 2
    assert "written with another config" in capsys.readouterr().err

    # --rescore: the finished checkpoints scored on a val_unseen of twice the houses and
    # episodes, training nothing. The first unseen house and its episodes are the same, so the
    # old split is the new one's first half, scored exactly as before; val_seen is unchanged.
    rescored = tmp_path / "rescored"
    bigger = ["--world.unseen-houses", "2", "--world.val-unseen-instructions", "20"]
    more = [*bigger, "--loop.eval-max-episodes", "40", "--rescore", str(out)]
    rescore_args = ["--fast", "--out", str(rescored), "--models", "7,17", *more]
    assert table3.main(table3.TABLE, rescore_args, description="") == 0
    printed = capsys.readouterr().out
    assert printed.count("checkpoint of") == 3  # #7, #13 (#17's branch), #17
    assert "starting fresh" not in printed and "resuming" not in printed
    for number in (7, 13, 17):
        assert not (rescored / f"model{number}" / "checkpoints").exists()
        before = read_episodes(out / f"model{number}" / "episodes.json")
        after = read_episodes(rescored / f"model{number}" / "episodes.json")
        assert after.step == before.step
        old, new = before.split("val_unseen"), after.split("val_unseen")
        assert len(new.instruction_ids) == 2 * len(old.instruction_ids) == 20
        assert new.instruction_ids[:10] == old.instruction_ids
        for name, values in old.per_seed.items():
            np.testing.assert_allclose(new.per_seed[name][:, :10], values, atol=1e-6)
            seen = after.split("val_seen").per_seed[name]
            np.testing.assert_allclose(seen, before.split("val_seen").per_seed[name], atol=1e-6)
        result = json.loads((rescored / f"model{number}" / "result.json").read_text())
        assert result["rescored_from"] == str(out / f"model{number}")
        assert result["config"]["world"]["unseen_houses"] == 2
    # Read back when run again; a source trained with another config is refused by name.
    assert table3.main(table3.TABLE, rescore_args, description="") == 0
    assert capsys.readouterr().out.count("read back from") == 3
    elsewhere = ["--fast", "--models", "7", *bigger, "--out", str(tmp_path / "r2")]
    with pytest.raises(SystemExit):
        table3.main(table3.TABLE, [*elsewhere, "--rescore", str(rescored)], description="")
    assert "is not finished in" in capsys.readouterr().err
    longer = [*elsewhere, "--rescore", str(out), "--train.il.iterations", "30"]
    with pytest.raises(SystemExit):
        table3.main(table3.TABLE, longer, description="")
    assert "trained with another config (its train differ" in capsys.readouterr().err

    # A hypothesis row trains only when named: from its branch's IL end, marked in the table.
    hypothesis = ["--fast", "--out", str(out), "--models", "19"]
    assert table3.main(table3.TABLE, hypothesis, description="") == 0
    printed = capsys.readouterr().out
    assert "model #13: read back from" in printed
    assert f"model19/checkpoints: starting from step {il_steps}" in printed
    row = json.loads((out / "model19" / "result.json").read_text())
    assert (row["reward"], row["branch"]) == ("focal_hard+sr", 13)
    assert row["step"] == saved["results"]["17"]["step"]
    markdown = (out / "table3.md").read_text()
    assert "| #19 (hypothesis) " in markdown and "- #19 (hypothesis): " in markdown


@pytest.mark.slow
def test_curves_fast_train_il_then_rl_from_its_checkpoint_then_read_back(
    tmp_path, monkeypatch, capsys
):
    # The table's --fast shapes and schedule (IL 20, RL 10, 2 seeds): after the table3 test
    # in this module, the same compiled programs serve it.
    monkeypatch.setenv("LRXR_CACHE_DIR", str(tmp_path / "cache"))
    out, results = tmp_path / "runs", tmp_path / "curves"
    args = ["--fast", "--il-models", "13", "--rl-rewards", "focal_soft", "--seeds", "2"]
    args += ["--every", "10", "--window", "20", "--il-cap", "20", "--rl-cap", "10"]
    args += ["--out", str(out), "--results", str(results)]
    assert curves.main(args) == 0
    saved = json.loads((results / "curves.json").read_text())
    assert (saved["il_schedule"], saved["rl_schedule"]) == (20, 10)  # capped
    il, rl = saved["curves"]["il13"], saved["curves"]["rl13_focal_soft"]
    assert [r["step"] for r in il["records"]] == [10, 20]
    assert [r["step"] for r in rl["records"]] == [30] and rl["start"] == 20
    for record in il["records"] + rl["records"]:
        for split in ("val_seen", "val_unseen"):
            for metric in curves.METRICS:
                values = [record[f"{split}/{metric}/seed{s}"] for s in range(2)]
                assert record[f"{split}/{metric}"] == pytest.approx(sum(values) / 2)
    assert (results / "curves.png").stat().st_size > 10_000
    assert (
        "Schedule for the tables: IL 20 updates, RL 10 updates"
        in (results / "curves.md").read_text()
    )
    capsys.readouterr()
    assert curves.main(args) == 0  # finished curves are read back, not retrained
    printed = capsys.readouterr().out
    assert "il13: read back" in printed and "rl13_focal_soft: read back" in printed

    # The table adopts the curves' checkpoints for #13 (IL 20) and #17 (RL 10 from it): no
    # training, and each row's validation is the one its curve logged at that step. Trained
    # instead, the rows end with exactly the same results.
    table = ["--fast", "--models", "17"]
    adopted, trained = tmp_path / "adopted", tmp_path / "trained"
    assert (
        table3.main(
            table3.TABLE, [*table, "--curves", str(out), "--out", str(adopted)], description=""
        )
        == 0
    )
    printed = capsys.readouterr().out
    assert "adopted step 20 of curve il13" in printed
    assert "adopted step 30 of curve rl13_focal_soft" in printed
    assert "starting fresh" not in printed
    assert table3.main(table3.TABLE, [*table, "--out", str(trained)], description="") == 0
    by_adoption = json.loads((adopted / "table3.json").read_text())["results"]
    by_training = json.loads((trained / "table3.json").read_text())["results"]
    for number, curve in (("13", il), ("17", rl)):
        assert by_adoption[number]["adopted_from"].endswith(
            f"{curve['name']}/checkpoints/{curve['records'][-1]['step']}"
        )
        assert by_training[number]["adopted_from"] is None
        assert by_adoption[number]["splits"] == by_training[number]["splits"], number
        record = curve["records"][-1]
        for split, stats in by_adoption[number]["splits"].items():
            for metric, per_seed in stats["per_seed"].items():
                logged = [record[f"{split}/{metric}/seed{s}"] for s in range(2)]
                assert per_seed == logged, (number, split, metric)


@pytest.mark.slow
def test_table2_fast_has_every_model_and_the_paper_numbers(tmp_path, monkeypatch):
    monkeypatch.setenv("LRXR_CACHE_DIR", str(tmp_path / "cache"))
    out = tmp_path / "table2"
    args = ["--fast", "--out", str(out), "--seeds", "3"]
    built = record_trainers(monkeypatch, tables)
    assert table2.main(table2.TABLE, args, description="") == 0
    saved = _check_results(out / "table2.json", range(1, 7), ("ndtw", "sdtw", "sr"), seeds=3)
    # It learns: #1 (R2R pairs) against the untrained start of its 3 seeds on val_seen.
    # Measured (2-core CPU): navigation error 10.8 m untrained -> 6.2 / 6.7 / 6.3 m per seed,
    # SR 0.06 -> 0.31 (seed mean) before issue 34's hash dropout, and 7.6 m (seed mean, std
    # 1.5), SR 0.06 -> 0.14 with it; a zeroed IL loss or detached logits stay at the start.
    # (Its val_unseen house, and the other rows at this --fast size, move less or not at all.)
    (model1,) = [b for b in built if {n for n, w in b.setup.weights.items() if w} == {"r2r"}]
    start = model1.untrained()
    seen = saved["results"]["1"]["splits"]["val_seen"]
    assert seen["mean"]["ne"] <= start["val_seen/ne"] - 2.0, (start["val_seen/ne"], seen)
    assert seen["mean"]["sr"] >= start["val_seen/sr"] + 0.05, (start["val_seen/sr"], seen)
    _check_episodes(out, saved, ("ndtw", "sdtw", "sr", "spl"), seeds=3, landmarks=False)
    found = claims.compute({"table2": out}, draws=200)
    verdicts = {c["name"]: c["verdict"] for c in found["claims"] if c["table"] == "table2"}
    assert set(verdicts) == {"co-pairs-on-r2r", "sub-pairs-on-r2r"}
    assert set(verdicts.values()) <= {"holds", "reversed", "inconclusive"}
    markdown = (out / "table2.md").read_text()
    assert "56.7" in markdown and "40.1" in markdown  # #1's and #6's published numbers
    assert (out / "table2.png").stat().st_size > 10_000


def test_a_joined_reward_weighs_each_of_its_terms_and_keeps_the_rows_program():
    class Data:
        sources = {"sub": [1], "synthesized": [1], "complete": [1]}

        def setup(self, **kwargs):
            return kwargs

    spec = table3.TABLE
    # #19's terms are already the table's: the RL rows keep their one summed reward.
    assert spec.rl_rewards == ("ndtw", "sr", "fidelity", "focal_soft", "focal_hard")
    assert model_setup(spec.model(19), spec, Data())["reward_weights"] == [0, 1, 0, 0, 1]
    assert model_setup(spec.model(18), spec, Data())["reward_weights"] == [0, 0, 0, 0, 1]
    assert model_setup(spec.model(13), spec, Data())["reward_weights"] is None
    assert 19 in spec.hypotheses and 19 not in table3.PAPER


def test_models_option_adds_branches_and_names_the_valid_models(capsys):
    assert parse_models(table3.TABLE, "17,8") == [8, 13, 17]
    assert parse_models(table3.TABLE, None) == list(range(7, 19))  # the paper's rows
    assert parse_models(table3.TABLE, "19") == [13, 19]  # a hypothesis row, when named
    for bad in ("7,99", "seven", ","):
        with pytest.raises(ConfigError, match="has models 7,8,9,10,11,12,13,14,15,16,17,18,19"):
            parse_models(table3.TABLE, bad)
    with pytest.raises(SystemExit) as exit_info:
        table2.main(table2.TABLE, ["--fast", "--models", "9"], description="")
    assert exit_info.value.code == 2
    assert "table2 has models 1,2,3,4,5,6" in capsys.readouterr().err
