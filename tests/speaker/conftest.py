"""A small real R2R set for the speaker tests: three training scans, 48 of their train
instructions, geometric features (loaded once per module that asks)."""

from __future__ import annotations

import dataclasses

import pytest
from speaker_fixture import ANGLE_REPEAT, SCANS

from lrxr.data import PaddingBudget, build_vocab, load_r2r, make_batch
from lrxr.features import geometric_features
from lrxr.graphs import load_graphs
from lrxr.speaker.training import speaker_data


@dataclasses.dataclass
class SmallR2R:
    graphs: object
    features: object
    episodes: list
    vocab: object
    budget: object
    data: object  # SpeakerData of `episodes`


@pytest.fixture(scope="module")
def small_r2r(data_dir) -> SmallR2R:
    graphs = load_graphs(data_dir / "connectivity", scans=SCANS)
    train = [e for e in load_r2r(data_dir / "R2R" / "R2R_train.json") if e.scan in SCANS]
    episodes = train[:48]
    vocab = build_vocab([e.instruction for e in train], min_count=1)
    budget = PaddingBudget.from_episodes(episodes, vocab, token_cap=40)
    features = geometric_features(graphs)
    batch = make_batch(episodes, graphs, vocab, budget)
    data = speaker_data(graphs, features, batch, angle_repeat=ANGLE_REPEAT, rows=64)
    return SmallR2R(graphs, features, episodes, vocab, budget, data)
