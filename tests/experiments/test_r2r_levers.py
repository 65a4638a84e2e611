"""`python -m experiments.r2r_levers`: each lever changes what it names and nothing else; a
`--fast` baseline and lever with 2 vmapped seeds each write per-seed per-episode results, a
finished lever is read back, and `--compare` gives the paired bootstrap of their files."""

from __future__ import annotations

import json

import numpy as np
import pytest

from experiments import r2r_levers
from lrxr.config import to_dict
from lrxr.metrics_log import read_jsonl
from lrxr.paper.episodes import read_episodes
from lrxr.stats import paired_difference


def _changes(a, b, prefix=""):
    """The dotted keys where two `to_dict` configs differ."""
    out = set()
    for key in set(a) | set(b):
        x, y = a.get(key), b.get(key)
        if isinstance(x, dict) and isinstance(y, dict):
            out |= _changes(x, y, f"{prefix}{key}.")
        elif x != y:
            out.add(prefix + key)
    return out


EXPECTED = {
    "baseline": set(),
    "augmented-finetune": {"augmented", "augmented_until"},
    "augmented-small": {"augmented", "augmented_share", "augmented_until"},
    "stop-weight": {"train.il.stop_weight"},
    "progress-monitor": {"policy.progress_monitor", "train.il.progress_weight"},
    "graph": {"graph_channels", "policy.walked_input"},
    "fine-grained": {"fine_grained"},  # at the default share, 0.3
}


def test_each_lever_changes_what_it_names_and_nothing_else():
    config = r2r_levers.LeversConfig()
    base = r2r_levers.lever_config("baseline", config)
    assert base.train.seeds == 3 and not base.baselines
    assert (base.train.il.iterations, base.train.rl.iterations) == (2000, 1500)
    for name, fields in EXPECTED.items():
        found = r2r_levers.lever_config(name, config)
        assert _changes(to_dict(base), to_dict(found)) == fields, name
    augmented = r2r_levers.lever_config("augmented-finetune", config)
    assert augmented.augmented_until == 2000 and augmented.augmented_share == 0.5
    assert r2r_levers.lever_config("augmented-small", config).augmented_share == 0.25
    assert r2r_levers.lever_config("stop-weight", config).train.il.stop_weight == 3.0
    assert set(EXPECTED) == set(r2r_levers.LEVERS)


SMALL = [
    "--fast",
    "--il-iterations",
    "4",
    "--rl-iterations",
    "0",
    "--follower.train.chunk",
    "2",
    "--follower.train.batch-size",
    "8",
    "--follower.policy.hidden",
    "32",
    "--follower.policy.word-dim",
    "16",
    "--follower.policy.visual-hidden",
    "16",
    "--follower.max-train-episodes",
    "64",
    "--follower.max-eval-paths",
    "7",
    "--follower.loop.progress",
    "False",
]


def _first_il_chunk(run_dir):
    return next(r for r in read_jsonl(run_dir / "metrics.jsonl") if r["phase"] == "il")["metrics"]


@pytest.mark.slow
def test_fast_levers_write_per_episode_results_and_compare_by_paired_bootstrap(
    data_dir, tmp_path, capsys
):
    out, results = tmp_path / "out", tmp_path / "results"
    where = ["--out", str(out), "--results", str(results), "--data", str(data_dir)]
    for lever in ("baseline", "progress-monitor"):
        assert r2r_levers.main([*SMALL, *where, "--lever", lever]) == 0
    summaries = {
        lever: json.loads((results / lever / "result.json").read_text())
        for lever in ("baseline", "progress-monitor")
    }
    episodes = {lever: read_episodes(results / lever / "episodes.json") for lever in summaries}
    for lever, summary in summaries.items():
        assert summary["seeds"] == [0, 1] and summary["step"] == 4
        split = episodes[lever].split("val_unseen")
        assert split.per_seed["sr"].shape == (2, len(split.instruction_ids)) == (2, 21)
        # result.json's per-seed values are the per-episode means.
        np.testing.assert_allclose(
            summary["splits"]["val_unseen"]["per_seed"]["ndtw"],
            split.per_seed["ndtw"].mean(axis=1),
            atol=1e-5,
        )
    lever_config = summaries["progress-monitor"]["config"]
    assert lever_config["policy"]["progress_monitor"] is True
    assert lever_config["train"]["il"]["progress_weight"] == 0.5
    assert "progress_monitor" not in summaries["baseline"]["config"]["policy"]
    # Wired: the same seeds, batches and initial parameters, so the lever's first IL chunk
    # costs the baseline's cross-entropy plus its weight times the progress loss it logs.
    base, lever = (_first_il_chunk(out / name) for name in ("baseline", "progress-monitor"))
    assert "progress" not in base and lever["progress"] > 0.01
    assert lever["loss"] - base["loss"] == pytest.approx(0.5 * lever["progress"], rel=0.2)
    assert lever["progress/seed0"] != lever["progress/seed1"]

    capsys.readouterr()
    assert r2r_levers.main([*SMALL, *where, "--lever", "baseline"]) == 0
    assert "baseline: read back from" in capsys.readouterr().out

    assert r2r_levers.main(["--compare", "--results", str(results), "--draws", "300"]) == 0
    compared = json.loads((results / "levers.json").read_text())
    table = (results / "LEVERS.md").read_text()
    assert compared["episodes"] == 21 and compared["baseline"]["seeds"] == [0, 1]
    for name, row in compared["levers"].items():
        assert ("missing" in row) == (name != "progress-monitor"), name
    for metric in r2r_levers.METRICS:
        found = compared["levers"]["progress-monitor"]["metrics"][metric]
        a = episodes["progress-monitor"].split("val_unseen").metric(metric)
        b = episodes["baseline"].split("val_unseen").metric(metric)
        interval = paired_difference(a, b, draws=300, seed=0)
        assert (found["difference"], found["low"], found["high"]) == pytest.approx(
            (interval.estimate, interval.low, interval.high)
        )
        per_seed = [summaries[n]["splits"]["val_unseen"]["mean"][metric] for n in summaries]
        assert found["difference"] == pytest.approx(per_seed[1] - per_seed[0], abs=1e-5)
        assert found["low"] <= found["difference"] <= found["high"]
    assert "| progress-monitor " in table and "| stop-weight " in table and "not run" in table
