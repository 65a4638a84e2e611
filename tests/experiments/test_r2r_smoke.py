"""`python -m experiments.r2r --fast` on the real data: every row and metric is there and finite,
the trained follower reaches goals its untrained start does not, and the exported submissions
pass `lrxr.evaluate` with exactly the evaluator's numbers."""

from __future__ import annotations

import dataclasses
import json
import math

import pytest

from experiments import r2r

UNTRAINED = "lrxr untrained (its initial parameters)"


@pytest.mark.slow
def test_fast_run_tables_and_round_tripping_export(data_dir, tmp_path, monkeypatch):
    # Batch 16, not the fast run's 64: a quarter of the training time, and every row, metric and
    # export checked below is there at any batch size.
    fast = r2r.fast_config()
    config = dataclasses.replace(fast, train=dataclasses.replace(fast.train, batch_size=16))
    # The follower before its first update scored beside the trained one, by the same compiled
    # programs (first: the trained agent's scores are the ones exported).
    baselines = r2r._agents
    monkeypatch.setattr(
        r2r,
        "_agents",
        lambda trainer, params: {
            UNTRAINED: (trainer.eval_policy, trainer.initial_params),
            **baselines(trainer, params),
        },
    )
    results = r2r.run(config, data_dir, tmp_path / "run", export_dir=tmp_path / "export", log=print)
    ours = "lrxr (geometric, IL+RL)"
    agents = {ours, UNTRAINED, "shortest path (teacher)", "always STOP"}
    assert agents < set(results["r2r"]) and agents < set(results["fgr2r"])
    for agent, splits in results["r2r"].items():
        for split in ("val_seen", "val_unseen"):
            for metric in r2r.STANDARD:
                assert math.isfinite(splits[split][metric]), (agent, split, metric)
            reinit = results["fgr2r"][agent][split]
            assert all(math.isfinite(reinit[m]) for m in r2r.REINIT), (agent, split)
    assert results["r2r"]["shortest path (teacher)"]["val_unseen"]["sr"] == 1.0
    # It learns: the untrained follower stops at once (SR 0, 2 m walked) and the trained one
    # reaches goals. Measured on the 63 episodes of each split (2-core CPU): SR 0 -> 0.21 / 0.14,
    # navigation error 10.1 -> 8.0 m / 10.3 -> 8.8 m. A zeroed IL loss or detached logits stay
    # at the start; the margins are under half the measured gains.
    for split in ("val_seen", "val_unseen"):
        start, trained = (results["r2r"][agent][split] for agent in (UNTRAINED, ours))
        assert trained["sr"] >= start["sr"] + 0.06, (split, start["sr"], trained["sr"])
        assert trained["ne"] <= start["ne"] - 0.6, (split, start["ne"], trained["ne"])
    assert results["fgr2r"]["shortest path (teacher)"]["val_seen"]["ln"] == 0.0
    export = results["export"]
    assert all(entry["errors"] == 0 for entry in export.values()), export
    assert export["val_seen"]["identical_to_evaluator"]
    assert export["val_unseen"]["identical_to_evaluator"]
    test = json.loads((tmp_path / "export" / "submit_test.json").read_text())
    assert len(test) == export["test"]["instructions"] > 0
    assert all(len(entry["trajectory"][0]) == 3 for entry in test)
    table = r2r.results_markdown(results)
    assert "R2R-EnvDrop" in table and "FG-R2R re-initialization" in table
