"""End to end on a tiny synthetic world: world -> loaders -> IL -> RL -> evaluation -> files."""

from __future__ import annotations

import dataclasses
import json
import math

import chex
import jax
import pytest

from experiments import quickstart
from lrxr.checkpoint import Checkpointer, read_config
from lrxr.config import from_dict
from lrxr.synthetic import WorldConfig
from lrxr.training.updates import ILConfig, RLConfig


@pytest.mark.slow
def test_tiny_quickstart_runs_end_to_end(tmp_path, monkeypatch):
    monkeypatch.setenv("LRXR_CACHE_DIR", str(tmp_path / "cache"))
    base = quickstart.QuickstartConfig()
    config = dataclasses.replace(
        base,
        world=WorldConfig.tiny(),
        policy=dataclasses.replace(base.policy, word_dim=16, hidden=32, visual_hidden=32),
        train=dataclasses.replace(
            base.train,
            batch_size=8,
            chunk=4,
            max_steps=14,
            angle_repeat=2,
            il=ILConfig(iterations=4),
            rl=RLConfig(iterations=4, reward="focal_soft"),
        ),
        loop=dataclasses.replace(base.loop, eval_batch_size=16, progress=False),
        min_word_count=1,
    )
    out = tmp_path / "run"
    summary = quickstart.run(config, out, log=lambda message: None)

    saved = json.loads((out / "metrics.json").read_text())
    for split in ("val_seen", "val_unseen"):
        for agent in ("lrxr (IL+RL)", "teacher", "random"):
            values = saved["results"][split][agent]
            for name in quickstart.TABLE_METRICS:
                assert math.isfinite(values[name]), (split, agent, name)
        assert saved["results"][split]["teacher"]["sr"] == 1.0
    assert (out / "quickstart.png").stat().st_size > 10_000
    assert (out / "metrics.jsonl").exists()

    # The checkpoint on disk reloads to the trained parameters.
    runner = summary["train_result"].runner
    with Checkpointer(out / "checkpoints") as checkpointer:
        restored = checkpointer.restore_latest(runner)
    assert restored.step == 8
    chex.assert_trees_all_equal(
        jax.device_get(restored.state.params), jax.device_get(runner.params)
    )
    # config.json (and metrics.json) hold the run's config, with the sizes the data decided.
    setup = summary["setup"]
    filled = dataclasses.replace(config, policy=setup.policy_config)
    assert setup.policy_config.vocab_size == len(setup.vocab.words) > 1
    assert from_dict(quickstart.QuickstartConfig, read_config(out / "checkpoints")) == filled
    assert from_dict(quickstart.QuickstartConfig, saved["config"]) == filled
    table = quickstart.results_table(saved["results"])
    assert "val_unseen" in table and "SSA" in table
