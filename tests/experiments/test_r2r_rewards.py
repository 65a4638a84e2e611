"""`experiments.r2r_rewards` on the tiny synthetic world: one IL stage, each reward's seeds
branched from it, every row finite, a rerun read back without training, an interrupted reward
resumed from its checkpoint to the same result, and the IL phase never retrained.

(The real `--fast` run takes minutes on a 2-core CPU, compiling the R2R-size follower; its
`load_setup` is `experiments.r2r`'s loading, tested there.)"""

from __future__ import annotations

import dataclasses
import json
import math
import shutil

import pytest
import tiny_world

from experiments import r2r, r2r_rewards
from lrxr.config import ConfigError
from lrxr.synthetic import WorldConfig, generate_world
from lrxr.training import loop as loop_module

REWARDS = ("goal", "ndtw", "fidelity")


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    world = generate_world(tmp_path_factory.mktemp("world") / "tiny", WorldConfig.tiny())
    setup = tiny_world.tiny_setup(world)
    # R2R-like validation (no sub-paths: standard metrics only, as on R2R val).
    val = [dataclasses.replace(e, sub_paths=None) for e in setup.validation["val_unseen"]]
    return dataclasses.replace(setup, validation={"val_unseen": val})


def _config(**changes):
    # IL 5 (one chunk), RL 10 (two chunks, a checkpoint after each).
    follower = dataclasses.replace(
        r2r.R2RConfig(),
        train=tiny_world.TRAIN,
        loop=dataclasses.replace(tiny_world.LOOP, save_every=5),
    )
    values = dict(
        follower=follower, il_iterations=5, rl_iterations=10, seeds=2, rewards=",".join(REWARDS)
    )
    return r2r_rewards.RewardsConfig(**{**values, **changes})


def _no_training(monkeypatch, *names):
    def refuse(*args, **kwargs):
        raise AssertionError("trained")

    for name in names:
        monkeypatch.setattr(loop_module, name, refuse)


@pytest.mark.slow
def test_rewards_from_one_il_checkpoint_read_back_and_resume(setup, tmp_path, monkeypatch):
    config, out = _config(), tmp_path / "run"
    results = r2r_rewards.compare_rewards(setup, config, out, log=print)
    assert set(results["rewards"]) == set(REWARDS)
    assert results["il"]["step"] == 5
    for reward, summary in results["rewards"].items():
        assert summary["step"] == 15 and summary["seeds"] == [0, 1]
        stats = summary["splits"]["val_unseen"]
        for metric in r2r_rewards.SHOWN:
            values = stats["per_seed"][metric]
            assert len(values) == 2 and all(math.isfinite(v) for v in values), (reward, metric)
            assert math.isfinite(stats["mean"][metric]) and stats["std"][metric] >= 0
    table = r2r_rewards.markdown(results)
    assert "IL start" in table and all(f"| {r} " in table for r in REWARDS)
    # The seeds of one branch are two runs, not one scored twice: they differ only through
    # their RL updates (with the RL loss zeroed, both score the same and this fails).
    assert any(
        len(set(s["splits"]["val_unseen"]["per_seed"]["ndtw"])) == 2
        for s in results["rewards"].values()
    )

    # Everything finished: read back, nothing trained (or even built).
    _no_training(monkeypatch, "run_chunk", "run_seeds_chunk", "make_train")
    again = r2r_rewards.compare_rewards(setup, config, out, log=print)
    assert json.dumps(again, default=float) == json.dumps(results, default=float)
    monkeypatch.undo()

    # One reward stopped after its first RL chunk: it resumes from that checkpoint and ends
    # where it ended uninterrupted; the IL phase (the single-seed `run_chunk`) is not retrained.
    stage = out / "rl_ndtw"
    (stage / "result.json").unlink()
    shutil.rmtree(stage / "checkpoints" / "15")
    _no_training(monkeypatch, "run_chunk")
    resumed = r2r_rewards.compare_rewards(setup, config, out, log=print)
    assert resumed["rewards"]["ndtw"]["splits"] == results["rewards"]["ndtw"]["splits"]
    monkeypatch.undo()

    # Another config in the same folder is an error naming the stage, not a silent mix.
    with pytest.raises(ConfigError, match="il.*another config"):
        r2r_rewards.compare_rewards(setup, _config(il_iterations=6), out, log=print)


def test_rewards_are_checked():
    assert _config(rewards="sr, fidelity").reward_names() == ("sr", "fidelity")
    for bad in ("goal,goal", "goal,speed", ""):
        with pytest.raises(ConfigError, match="--rewards"):
            _config(rewards=bad)
    with pytest.raises(ConfigError, match="--seeds"):
        _config(seeds=0)
