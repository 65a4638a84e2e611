"""`python -m experiments.speaker --fast` then `augment` on the real data: the results files,
BLEU and perplexity on both val splits, the follower's check, and an augmented R2R file the
loader reads back."""

from __future__ import annotations

import hashlib
import json
import math

import jax
import pytest

from experiments import r2r, speaker
from lrxr.checkpoint import Checkpointer
from lrxr.config import ConfigError
from lrxr.data import Vocab, build_vocab, load_r2r
from lrxr.experiment_data import data_policy
from lrxr.graphs import load_graphs
from lrxr.policy import init_policy
from lrxr.speaker.follower_check import follower_check
from lrxr.training.loop import initial_runner


def _follower_run(folder, real):
    """An untrained follower's run folder as `experiments.r2r` writes it: one checkpoint, with
    the run's config beside it (the policy's data-decided sizes left unset)."""
    config = r2r.fast_config()
    vocab = build_vocab([e.instruction for e in real.episodes["r2r", "train"]], min_count=5)
    policy = data_policy(
        config.policy,
        vocab_size=len(vocab),
        feature_size=real.features.feature_size,
        angle_repeat=config.train.angle_repeat,
    )
    _, params = init_policy(jax.random.key(3), policy)
    with Checkpointer(folder / "checkpoints", config=config) as checkpointer:
        checkpointer.save(0, initial_runner(config.train, params))
    return folder


@pytest.mark.slow
def test_fast_run_then_augment(data_dir, tmp_path, capsys):
    run = tmp_path / "run"
    # Instructions cut at 16 tokens and 4 updates: the smoke test's compile is what it costs.
    fast = ["--fast", "--out", str(run), "--data", str(data_dir)]
    real, *_ = speaker.load_data(data_dir, speaker.fast_config(), ("train",), print)
    follower = _follower_run(tmp_path / "follower", real)
    check = ["--follower", str(follower)]
    assert speaker.main([*fast, "--token-cap", "16", "--train.iterations", "4", *check]) == 0
    results = json.loads((run / "speaker.json").read_text())
    for split in ("val_seen", "val_unseen"):
        quality = results["speaker"][split]
        assert quality["paths"] == 20 and quality["instructions"] == 60
        assert 0.0 <= quality["bleu4"] <= 100.0 and math.isfinite(quality["perplexity"])
    # It learns: untrained (the same run at learning rate 0), the speaker guesses the next word
    # about uniformly, a perplexity of the vocabulary's size (239.9 and 238.4 with its 239
    # words); 4 updates bring it to 202.4 and 200.8 (measured, 2-core CPU). A zeroed loss or
    # detached logits stay at the start; the bound is 0.92 of the vocabulary (220).
    words = len(Vocab.load(run / "vocab.txt"))
    for split in ("val_seen", "val_unseen"):
        assert results["speaker"][split]["perplexity"] < 0.92 * words, (split, words)
    markdown = (run / "speaker.md").read_text()
    assert "BLEU-4" in markdown and f"## The follower ({follower}, step 0)" in markdown
    # The follower's check: its scores on the 3 human instructions of each path and on the
    # speaker's one.
    assert results["follower"]["step"] == 0
    for split in ("val_seen", "val_unseen"):
        scored = results["follower"]["splits"][split]
        assert scored["human"]["instructions"] == 60 and scored["speaker"]["instructions"] == 20
        assert all(0.0 <= scored[kind]["sr"] <= 1.0 for kind in ("human", "speaker"))
    # A follower that saw other geometric features is refused by name, before anything runs.
    with pytest.raises(ConfigError, match="max_range=10.0, the speaker's features use 5.0"):
        follower_check(follower, real, {}, {}, max_range=5.0, line_of_sight=True)
    assert (run / "vocab.txt").is_file() and (run / "checkpoints" / "config.json").is_file()
    # Resumed when finished (to score it again): nothing trains, and the results keep the
    # training record and validation history the first call wrote.
    capsys.readouterr()
    assert speaker.main([*fast, "--token-cap", "16", "--train.iterations", "4", "--resume"]) == 0
    assert f"training record read back from {run / 'speaker.json'}" in capsys.readouterr().out
    again = json.loads((run / "speaker.json").read_text())
    for key in ("train_seconds", "history", "speaker", "evaluated_step"):
        assert again[key] == results[key], key
    rate = [again["updates_per_second"], results["updates_per_second"]]
    assert rate[0] == rate[1] or all(math.isnan(r) for r in rate)
    assert "follower" not in again

    file = tmp_path / "R2R_augmented.json"
    augment = ["augment", "--speaker", str(run), "--file", str(file), "--count", "40"]
    assert speaker.main([*augment, "--data", str(data_dir)]) == 0
    digest = hashlib.sha256(file.read_bytes()).hexdigest()
    assert f"sha256 {digest}" in capsys.readouterr().out
    records = json.loads(file.read_text())
    train = {r["scan"] for r in json.loads((data_dir / "R2R" / "R2R_train.json").read_text())}
    assert len(records) == 40 and {r["scan"] for r in records} <= train
    episodes = load_r2r(file, load_graphs(data_dir / "connectivity"))
    assert len(episodes) == 40 and all(e.instruction for e in episodes)
