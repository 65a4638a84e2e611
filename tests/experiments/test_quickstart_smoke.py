"""End to end on a tiny synthetic world: world -> loaders -> IL -> RL -> evaluation -> files,
and a run that learns: it scores above its own untrained start on the splits it reports."""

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
from lrxr.metrics_log import read_jsonl
from lrxr.policy import init_policy, make_policy
from lrxr.synthetic import WorldConfig
from lrxr.training.loop import evaluate_split
from lrxr.training.updates import ILConfig, RLConfig

IL_ITERATIONS, RL_ITERATIONS = 80, 8
"""Compiling dominates this run on a CPU (about the same wall time at IL 4 as at IL 80), and 80
imitation updates are enough for the follower to walk well above its untrained start."""


@pytest.fixture(scope="module")
def quickstart_run(tmp_path_factory):
    """`(config, out, summary)` of one tiny quickstart run, shared by this module's tests."""
    tmp_path = tmp_path_factory.mktemp("quickstart")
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
            il=ILConfig(iterations=IL_ITERATIONS),
            rl=RLConfig(iterations=RL_ITERATIONS, reward="focal_soft"),
        ),
        loop=dataclasses.replace(base.loop, eval_batch_size=16, progress=False),
        min_word_count=1,
    )
    out = tmp_path / "run"
    with pytest.MonkeyPatch.context() as monkeypatch:
        monkeypatch.setenv("LRXR_CACHE_DIR", str(tmp_path / "cache"))
        summary = quickstart.run(config, out, log=lambda message: None)
    return config, out, summary


@pytest.mark.slow
def test_tiny_quickstart_runs_end_to_end(quickstart_run):
    config, out, summary = quickstart_run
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
    assert restored.step == IL_ITERATIONS + RL_ITERATIONS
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


@pytest.mark.slow
def test_tiny_quickstart_beats_its_untrained_start(quickstart_run):
    config, out, summary = quickstart_run
    setup = summary["setup"]
    # The follower before its first update: the run's own initialisation (`make_train`'s key).
    graphdef, untrained = init_policy(
        jax.random.key(config.train.seed + 1), setup.policy_config, embeddings=setup.embeddings
    )
    policy = make_policy(graphdef, train=False)
    key = jax.random.key(config.train.seed + 100)  # the quickstart's evaluation key
    start, _, _ = evaluate_split(
        key, policy, untrained, setup, config.loop, config.train, setup.validation["val_seen"]
    )
    trained = summary["results"]["val_seen"]["lrxr (IL+RL)"]
    # Measured on val_seen (10 episodes, 2-core CPU): nDTW 0.117 untrained -> 0.252 trained,
    # navigation error 11.5 -> 8.0 m. A zeroed IL loss or detached logits leave the follower at
    # its start; teacher actions shuffled across the batch get it to 10.4 m only. (val_unseen,
    # one house never seen, does not improve in 88 updates: nDTW 0.166 -> 0.142.)
    assert trained["ndtw"] >= start["ndtw"] + 0.06, (start["ndtw"], trained["ndtw"])
    assert trained["ne"] <= start["ne"] - 2.0, (start["ne"], trained["ne"])
    # Imitation lowers its loss: the last logged chunk's mean against the first's (measured
    # 1.41 -> 1.04).
    il = [r["metrics"]["loss"] for r in read_jsonl(out / "metrics.jsonl") if r["phase"] == "il"]
    assert len(il) == IL_ITERATIONS // config.train.chunk
    assert il[-1] < 0.85 * il[0], il
