"""`python -m experiments.r2r --fast` on the real data: every row and metric is there and finite,
and the exported submissions pass `lrxr.evaluate` with exactly the evaluator's numbers."""

from __future__ import annotations

import dataclasses
import json
import math

import pytest

from experiments import r2r


@pytest.mark.slow
def test_fast_run_tables_and_round_tripping_export(data_dir, tmp_path):
    # Batch 16, not the fast run's 64: a quarter of the training time, and every row, metric and
    # export checked below is there at any batch size.
    fast = r2r.fast_config()
    config = dataclasses.replace(fast, train=dataclasses.replace(fast.train, batch_size=16))
    results = r2r.run(config, data_dir, tmp_path / "run", export_dir=tmp_path / "export", log=print)
    agents = {"lrxr (geometric, IL+RL)", "shortest path (teacher)", "always STOP"}
    assert agents < set(results["r2r"]) and agents < set(results["fgr2r"])
    for agent, splits in results["r2r"].items():
        for split in ("val_seen", "val_unseen"):
            for metric in r2r.STANDARD:
                assert math.isfinite(splits[split][metric]), (agent, split, metric)
            reinit = results["fgr2r"][agent][split]
            assert all(math.isfinite(reinit[m]) for m in r2r.REINIT), (agent, split)
    assert results["r2r"]["shortest path (teacher)"]["val_unseen"]["sr"] == 1.0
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
