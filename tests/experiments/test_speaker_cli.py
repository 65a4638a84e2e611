"""`python -m experiments.speaker --fast` then `augment` on the real data: the results files,
BLEU and perplexity on both val splits, and an augmented R2R file the loader reads back."""

from __future__ import annotations

import hashlib
import json
import math

import pytest

from experiments import speaker
from lrxr.data import load_r2r
from lrxr.graphs import load_graphs


@pytest.mark.slow
def test_fast_run_then_augment(data_dir, tmp_path, capsys):
    run = tmp_path / "run"
    # Instructions cut at 16 tokens and 4 updates: the smoke test's compile is what it costs.
    fast = ["--fast", "--out", str(run), "--data", str(data_dir)]
    assert speaker.main([*fast, "--token-cap", "16", "--train.iterations", "4"]) == 0
    results = json.loads((run / "speaker.json").read_text())
    for split in ("val_seen", "val_unseen"):
        quality = results["speaker"][split]
        assert quality["paths"] == 20 and quality["instructions"] == 60
        assert 0.0 <= quality["bleu4"] <= 100.0 and math.isfinite(quality["perplexity"])
    assert "BLEU-4" in (run / "speaker.md").read_text()
    assert (run / "vocab.txt").is_file() and (run / "checkpoints" / "config.json").is_file()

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
