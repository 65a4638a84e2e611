"""The PyTorch peer of `benchmarks/train_step.py` is honest: the model registers exactly the
parameter shapes `_peer_shapes` lists (whose size against lrxr's `envdrop` row
`test_peer_shapes.py` checks without torch), and an update that learns (finite losses that go
down on a fixed batch). Needs torch (`pip install -e .[bench]`); skipped without it."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip(
    "torch", reason="the PyTorch peer needs torch, which only the bench extra installs"
)

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))

import torch_envdrop  # noqa: E402
from _peer import peer_config  # noqa: E402
from _peer_shapes import PeerConfig, parameter_count, parameter_shapes  # noqa: E402
from _sizes import SIZES  # noqa: E402

R2R_VOCAB = 992  # the R2R train vocabulary the benchmark builds (the embeddings scale with it)


def test_peer_registers_the_listed_shapes_at_the_envdrop_size_and_a_tiny_one():
    for config in (peer_config(SIZES["envdrop"], R2R_VOCAB), _tiny()):
        model, _ = torch_envdrop.make_peer(config)
        registered = {name: tuple(p.shape) for name, p in model.named_parameters()}
        assert registered == parameter_shapes(config)
        assert torch_envdrop.count_parameters(model) == parameter_count(config)


def _tiny(**overrides):
    sizes = dict(word_dim=8, hidden=16, visual_size=24, angle_size=8, action_embedding=4)
    return PeerConfig(vocab_size=20, **{**sizes, **overrides})


def _batch(config, seed=0):
    lengths = np.random.default_rng(seed).integers(1, 10, 6)
    return torch_envdrop.random_batch(
        config, lengths, steps=4, views=5, candidates=4, tokens=10, seed=seed
    )


def test_peer_losses_are_finite_and_decrease_on_a_fixed_batch():
    config = _tiny(dropout=0.0, feature_dropout=0.0, learning_rate=1e-2)
    model, optimizer = torch_envdrop.make_peer(config)
    batch = _batch(config)
    losses = [torch_envdrop.update(model, optimizer, batch) for _ in range(15)]
    assert np.all(np.isfinite(losses))
    assert losses[-1] < 0.7 * losses[0], losses


def test_peer_with_dropout_gives_finite_losses_and_times_updates():
    config = _tiny()
    model, optimizer = torch_envdrop.make_peer(config)
    batch = _batch(config, seed=1)
    assert batch.candidate_mask[..., -1].all()
    assert batch.candidate_mask.gather(-1, batch.teacher[..., None]).all()
    wall, cpu = torch_envdrop.time_updates(model, optimizer, batch, 2)
    assert wall > 0 and cpu >= 0
