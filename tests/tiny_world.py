"""The tiny synthetic world as a `TrainSetup`, and the tiny schedule trained on it: what the
training tests and their workers train (importable from a test module and from a script in
`tests/`)."""

from __future__ import annotations

from pathlib import Path

from lrxr.data import PaddingBudget, build_vocab, complete_pairs, load_landmark_rxr, sub_pairs
from lrxr.features import load_hdf5
from lrxr.graphs import load_graphs
from lrxr.policy import PolicyConfig
from lrxr.synthetic import WorldFiles
from lrxr.training.loop import LoopConfig, TrainSetup
from lrxr.training.updates import ILConfig, RLConfig, TrainConfig

__all__ = ["LOOP", "TRAIN", "tiny_setup"]

# Two IL chunks and one RL chunk; the loop saves and validates only at the phase ends (10, 15).
TRAIN = TrainConfig(
    batch_size=8,
    learning_rate=3e-3,
    max_steps=8,
    chunk=5,
    angle_repeat=2,
    il=ILConfig(iterations=10),
    rl=RLConfig(iterations=5, reward="focal_soft"),
)
LOOP = LoopConfig(eval_every=1000, eval_batch_size=8, progress=False)


def tiny_setup(world: Path, **policy) -> TrainSetup:
    """Sub and complete pairs of the world's train split (equally weighted), its first 8
    val_unseen episodes, and the small policy (`policy` overrides, e.g. `dropout=0.1`)."""
    files = WorldFiles(world)
    graphs = load_graphs(files.connectivity_dir)
    features = load_hdf5(files.features, graphs)
    train_eps = load_landmark_rxr(files.landmark_rxr("train"), graphs)
    val = load_landmark_rxr(files.landmark_rxr("val_unseen"), graphs)[:8]
    vocab = build_vocab([e.instruction for e in train_eps], min_count=1)
    sources = {"sub": sub_pairs(train_eps, graphs=graphs), "complete": complete_pairs(train_eps)}
    budget = PaddingBudget.from_episodes([*sources["sub"], *sources["complete"], *val], vocab)
    sizes = dict(vocab_size=len(vocab.words), feature_size=features.feature_size + 8, angle_size=8)
    return TrainSetup(
        graphs=graphs,
        features=features,
        sources=sources,
        weights={"sub": 1.0, "complete": 1.0},
        validation={"val_unseen": val},
        vocab=vocab,
        budget=budget,
        policy_config=PolicyConfig.small(**sizes, **policy),
    )
