"""The section 6.2 claims on synthetic results folders whose verdicts are known in advance."""

from __future__ import annotations

import json

import numpy as np
import pytest

from experiments import claims
from lrxr import stats
from lrxr.paper.episodes import format_record

EPISODES, SEEDS = 200, 2


def _record(table: str, model: int, swap: dict[int, int]) -> dict:
    """A model's episodes.json whose val_unseen metrics are the paper's (those of model
    `swap[model]` instead, when given) up to episode noise that every model shares, so that
    paired differences are the paper's exactly and the bootstrap interval is a point."""
    source = swap.get(model, model)
    rng = np.random.default_rng(0)  # the same episodes and noise for every model
    noise = rng.uniform(-0.1, 0.1, EPISODES)
    landmarks = rng.integers(1, 5, EPISODES)

    def paper(metric):
        return claims.paper_value(table, source, metric) / 100

    per_seed = {m: [np.round(paper(m) + noise, 6).tolist()] * SEEDS for m in ("ndtw", "sdtw")}
    per_seed["sr"] = per_seed["spl"] = [np.round(paper("sr") + noise, 6).tolist()] * SEEDS
    split = {"instruction_ids": [f"{i}_0" for i in range(EPISODES)], "per_seed": per_seed}
    if table == "table3":
        for field, metric in (("sub_ndtw_sum", "sa"), ("sub_sdtw_sum", "ssa")):
            sums = np.round(landmarks * (paper(metric) + noise), 6).tolist()
            per_seed[field] = [sums] * SEEDS
        # A total of LN / 10 failures, filled from the first episode on: more losses in total
        # means at least as many on every episode.
        total = round(claims.paper_value(table, source, "ln") / 10)
        failures = [total // EPISODES + (i < total % EPISODES) for i in range(EPISODES)]
        per_seed["failures"] = [failures] * SEEDS
        split["landmarks"] = landmarks.tolist()
    return {"model": model, "step": 1, "seeds": list(range(SEEDS)), "splits": {"val_unseen": split}}


def _folder(path, table: str, models, swap=None):
    for model in models:
        (path / f"model{model}").mkdir(parents=True)
        text = format_record(_record(table, model, swap or {}))
        (path / f"model{model}" / "episodes.json").write_text(text)
    return path


@pytest.fixture(scope="module")
def paper_like(tmp_path_factory):
    """Both tables with exactly the paper's numbers."""
    root = tmp_path_factory.mktemp("paper_like")
    return {
        "table2": _folder(root / "table2", "table2", range(1, 7)),
        "table3": _folder(root / "table3", "table3", range(7, 19)),
    }


def _row(markdown: str, pair: str, metric: str) -> list[str]:
    """The cells after `a - b` and `metric` of the first row of CLAIMS.md that has them."""
    for line in markdown.splitlines():
        cells = [c.strip() for c in line.strip("|").split("|")]
        if cells[:2] == [pair, metric]:
            return cells[2:]
    raise AssertionError(f"no row {pair} {metric}")


def _by_name(result):
    return {c["name"]: c for c in result["claims"]}


def test_the_claims_cite_the_papers_tables_except_where_the_text_differs():
    differing = {}
    for claim in claims.CLAIMS:
        for comparison in claim.comparisons:
            cited = claims.CITED.get(comparison)
            paper = claims.paper_difference(claim.table, comparison)
            if cited is not None and abs(cited - paper) > 1e-6:
                differing[comparison] = (cited, paper)
    # The text's "SSA improving 3.5%" against Table 4's 47.1 - 43.8.
    assert differing == {claims.Comparison(11, 9, "ssa"): (3.5, pytest.approx(3.3))}
    assert claims.paper_difference("table2", claims.Comparison(6, 1, "sr")) == pytest.approx(7.1)
    assert claims.paper_difference("table3", claims.Comparison(11, 9, "ln")) == -700
    assert len(claims.CLAIMS) == 8 and all(c.comparisons for c in claims.CLAIMS)
    (sub_and_co,) = [c for c in claims.CLAIMS if c.name == "sub-and-complete"]
    assert sub_and_co.paper_differences() == {
        claims.Comparison(11, 9, "sr"): pytest.approx(5.5),
        claims.Comparison(11, 9, "ssa"): pytest.approx(3.3),
        claims.Comparison(11, 9, "ln"): -700.0,
    }


def test_the_papers_own_numbers_make_every_claim_hold(paper_like, tmp_path):
    result = claims.compute(paper_like, draws=300)
    assert {c["name"]: c["verdict"] for c in result["claims"]} == {
        c.name: "holds" for c in claims.CLAIMS
    }
    for claim in result["claims"]:
        for c in claim["comparisons"]:
            ours = c["ours"]
            if c["metric"] != "ln":  # shared noise: exactly the paper's difference, every draw
                assert ours["estimate"] == pytest.approx(c["paper"], abs=1e-3)
                assert ours["low"] == pytest.approx(ours["high"], abs=1e-3)
            assert np.sign(ours["estimate"]) == np.sign(c["paper"])
    for row in result["orderings"]:
        assert row["missing"] == [] and row["tau"]["estimate"] == pytest.approx(1.0), row
    # The CLI writes both files; the same seed gives the same numbers.
    out = tmp_path / "claims"
    args = ["--table2", str(paper_like["table2"]), "--table3", str(paper_like["table3"])]
    assert claims.main([*args, "--out", str(out), "--draws", "300"]) == 0
    assert json.loads((out / "claims.json").read_text()) == json.loads(json.dumps(result))
    markdown = (out / "CLAIMS.md").read_text()
    assert markdown.index("Kendall's tau") < markdown.index("## The claims")
    assert _row(markdown, "#6 - #1", "SR") == [
        "> 0",
        "+7.1",
        "+7.1",
        "+7.1",
        "[+7.1, +7.1]",
        "holds",
        "",  # to decide: only an inconclusive comparison needs more data
    ]
    assert _row(markdown, "#11 - #9", "SSA")[1:3] == ["+3.3", "+3.5"]
    assert _row(markdown, "#4 - #1", "SR")[0] == "< 2"
    paper_claims, hypotheses = markdown.split("## Hypotheses (not the paper's claims)")
    assert "do not edit by hand" in paper_claims and "not run" not in paper_claims
    assert "**not run**: missing" in hypotheses and "model19/episodes.json" in hypotheses


def test_a_hypothesis_row_is_judged_like_a_claim_without_paper_numbers(tmp_path):
    # #19 (hard focal + goal) scores as the paper's #18 does and our #18 as its #17: #19 loses
    # fewer landmarks and succeeds more; the other way round, both comparisons reverse.
    for swap, verdict in (({18: 17, 19: 18}, "holds"), ({19: 17}, "reversed")):
        folder = _folder(tmp_path / verdict, "table3", [18, 19], swap=swap)
        result = claims.compute({"table3": folder}, draws=200)
        hypothesis, more_subs = result["hypotheses"]
        assert hypothesis["name"] == "goal-term-for-hard-focal"
        assert more_subs["verdict"] == "not run"
        assert more_subs["missing"] == ["no --table3-sub4 folder given"]
        assert hypothesis["verdict"] == verdict
        assert all(c["paper"] is None for c in hypothesis["comparisons"])
        markdown = claims.render(result, "cmd")
        assert _row(markdown, "#19 - #18", "LN")[1:3] == ["", ""]  # no paper, no text


def test_the_four_sub_instruction_world_is_its_own_folder(tmp_path):
    # Its #8 and #9 score as the paper's (#8 beats #9 on every metric), or swapped; the
    # default world's folder never stands in for it.
    for swap, verdict in (({}, "holds"), ({8: 9, 9: 8}, "reversed")):
        folder = _folder(tmp_path / verdict, "table3", [8, 9], swap=swap)
        result = claims.compute({"table3": tmp_path / "absent", "table3_sub4": folder}, draws=200)
        more_subs = {c["name"]: c for c in result["hypotheses"]}[
            "synthesized-pairs-with-four-sub-instructions"
        ]
        assert more_subs["verdict"] == verdict
        metrics = [c["metric"] for c in more_subs["comparisons"]]
        assert metrics == list(claims.EVERY_METRIC)
        assert _by_name(result)["synthesized-pairs"]["verdict"] == "not run"
    out = tmp_path / "out"
    assert claims.main(["--table3-sub4", str(folder), "--out", str(out), "--draws", "200"]) == 0
    markdown = (out / "CLAIMS.md").read_text()
    assert "synthesized-pairs-with-four-sub-instructions" in markdown
    assert _row(markdown, "#8 - #9", "SR")[-2] == "reversed"


def test_a_swapped_pair_of_models_reverses_what_it_should(tmp_path):
    # Our #8 scores the paper's #7 and our #7 the paper's #8.
    folders = {
        "table3": _folder(tmp_path / "table3", "table3", range(7, 19), swap={7: 8, 8: 7}),
        "table2": None,
    }
    found = _by_name(claims.compute(folders, draws=300))
    syn = found["synthesized-pairs"]
    assert syn["verdict"] == "reversed"
    verdicts = {(c["b"], c["metric"]): c["verdict"] for c in syn["comparisons"]}
    assert all(verdicts[7, m] == "reversed" for m in claims.EVERY_METRIC)
    # The paper's #7 against its #9: worse but on SA and SSA (49.4 > 48.0, 44.1 > 43.8).
    assert {m: verdicts[9, m] for m in claims.EVERY_METRIC} == {
        "ndtw": "reversed",
        "sdtw": "reversed",
        "sr": "reversed",
        "sa": "holds",
        "ssa": "holds",
        "ln": "reversed",
    }
    assert found["joint-granularity"]["verdict"] == "holds"  # #13 beats both either way
    assert found["sub-and-complete"]["verdict"] == "holds"  # #7 and #8 play no part
    for name in ("co-pairs-on-r2r", "sub-pairs-on-r2r"):
        assert found[name]["verdict"] == "not run"
        assert found[name]["missing"] == ["no --table2 folder given"]


def test_identical_models_are_inconclusive_and_no_better_holds(tmp_path):
    # Every Table 2 model scores the paper's #1: no claim can be told apart from zero, and
    # "#4 no better than #1" holds (a difference of exactly 0, below the 2-point margin).
    swap = {n: 1 for n in range(1, 7)}
    folders = {"table2": _folder(tmp_path / "t2", "table2", range(1, 7), swap=swap)}
    found = _by_name(claims.compute(folders, draws=300))
    assert found["sub-pairs-on-r2r"]["verdict"] == "inconclusive"
    assert found["co-pairs-on-r2r"]["verdict"] == "holds"
    (comparison,) = found["co-pairs-on-r2r"]["comparisons"]
    assert comparison["ours"]["estimate"] == 0.0 and comparison["threshold"] == 2.0
    assert found["joint-granularity"]["missing"] == ["no --table3 folder given"]
    taus = [r["tau"] for r in claims.compute(folders, draws=300)["orderings"] if "tau" in r]
    assert taus and all(t["estimate"] is None and t["low"] is None for t in taus)  # all tied


def test_missing_models_are_named_and_bad_files_are_errors(tmp_path, capsys):
    table3 = _folder(tmp_path / "table3", "table3", [*range(7, 14), 14, 15, 16])
    found = claims.compute({"table3": table3}, draws=200)
    soft = _by_name(found)["soft-focal-reward"]
    assert soft["verdict"] == "not run"
    assert soft["missing"] == [str(table3 / "model17" / "episodes.json")]
    assert _by_name(found)["joint-granularity"]["verdict"] == "holds"
    rl = [r for r in found["orderings"] if r["models"][0] == 14]
    assert all("tau" not in r and len(r["missing"]) == 2 for r in rl)
    out = tmp_path / "out"
    assert claims.main(["--table3", str(table3), "--out", str(out), "--draws", "200"]) == 0
    markdown = (out / "CLAIMS.md").read_text()
    assert f"**not run**: missing {table3 / 'model17' / 'episodes.json'}" in markdown
    assert "**not run**: no --table2 folder given" in markdown
    capsys.readouterr()

    # Another model's episodes: the file and the split are named.
    record = _record("table3", 7, {})
    record["splits"]["val_unseen"]["instruction_ids"][0] = "other_0"
    (table3 / "model7" / "episodes.json").write_text(format_record(record))
    with pytest.raises(SystemExit) as exit_info:
        claims.main(["--table3", str(table3), "--out", str(out)])
    assert exit_info.value.code == 2
    assert "model7/episodes.json" in capsys.readouterr().err
    record["splits"]["val_unseen"]["per_seed"]["sr"] = [[1.0]]
    (table3 / "model7" / "episodes.json").write_text(format_record(record))
    with pytest.raises(SystemExit):
        claims.main(["--table3", str(table3), "--out", str(out)])
    assert "val_unseen/sr has shape (1, 1), expected (2, 200)" in capsys.readouterr().err


def test_a_partial_campaign_shows_the_comparisons_and_the_order_of_what_ran(tmp_path):
    # The IL rows the real-R2R campaign runs first, scored as the paper's: every claim that
    # needs #10-#12 stays "not run", but its comparisons among #7, #8, #9, #13 are computed.
    ran = (7, 8, 9, 13)
    table3 = _folder(tmp_path / "table3", "table3", ran)
    result = claims.compute({"table3": table3}, draws=200)
    syn = _by_name(result)["synthesized-pairs"]
    assert syn["verdict"] == "not run"
    assert syn["missing"] == [str(table3 / "model12" / "episodes.json")]
    computed = [c for c in syn["comparisons"] if "verdict" in c]
    assert {c["b"] for c in computed} == {7, 9}
    # The paper's own #8 against #7 and #9 (exact differences, so each verdict is the sign).
    for c in computed:
        expected = "holds" if (c["paper"] > 0) == (c["side"] == "above") else "reversed"
        assert c["verdict"] == expected, c
    assert syn["partial"] == {"verdict": "holds", "run": 12}  # the paper's #8 beats both
    assert "partial" not in _by_name(result)["soft-focal-reward"]  # no RL row ran
    il = [r for r in result["orderings"] if r["models"][0] == 7]
    assert all("tau" not in r and r["partial"]["models"] == list(ran) for r in il)
    assert all(r["partial"]["tau"]["estimate"] == pytest.approx(1.0) for r in il)
    markdown = claims.render(result, "cmd")
    assert "#7, #8, #9, #13 (4 of 7)" in markdown
    assert "say **holds**; the claim needs them all" in markdown
    assert _row(markdown, "#8 - #9", "SR")[-2:] == ["holds", ""]
    # Swapped (#8 scores as the paper's #9 and back): the partial verdict turns.
    swapped = _folder(tmp_path / "swapped", "table3", ran, swap={8: 9, 9: 8})
    found = _by_name(claims.compute({"table3": swapped}, draws=200))["synthesized-pairs"]
    assert found["verdict"] == "not run" and found["partial"]["verdict"] == "reversed"


def test_data_to_decide_scales_the_interval_by_the_square_root_of_the_data():
    interval = stats.Interval(estimate=1.0, low=-1.0, high=3.0, level=0.95, draws=100)
    assert claims.data_to_decide(interval, 0.0) == pytest.approx(4.0)  # half-width 2, gap 1
    below = stats.Interval(estimate=-0.5, low=-2.0, high=1.0, level=0.95, draws=100)
    assert claims.data_to_decide(below, 0.0) == pytest.approx(9.0)
    assert claims.data_to_decide(below, 2.0) == pytest.approx(1.0)  # already off the threshold
    assert claims.data_to_decide(interval, 1.0) is None
