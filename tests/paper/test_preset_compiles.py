"""The `--paper` preset's training programs lower and compile at the paper's sizes, on abstract
inputs (nothing the size of the real data set is allocated; nothing trains)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import jax
import numpy as np
import pytest
from flax import nnx

from experiments import table3
from lrxr.data import PaddingBudget, build_vocab, load_landmark_rxr, make_batch
from lrxr.experiment_data import data_policy
from lrxr.features import RESNET_FEATURE_SIZE, allocate_table
from lrxr.graphs import load_graphs
from lrxr.paper.tables import paper_config
from lrxr.policy import make_policy
from lrxr.policy.modules import Follower
from lrxr.training.updates import init_runner, make_train_data, run_chunk

FIXTURES = Path(__file__).resolve().parents[1] / "fixtures" / "episodes"
VOCAB = 4_000  # about en-RxR's English vocabulary at min count 2
EPISODES = 50_000  # about the Landmark-RxR sub + syn + co training pairs


def _abstract(tree, leading: int | None = None):
    """`jax.ShapeDtypeStruct`s of a pytree's arrays, the leading axis set to `leading`."""

    def spec(x):
        shape = x.shape if leading is None else (leading, *x.shape[1:])
        return jax.ShapeDtypeStruct(shape, x.dtype)

    return jax.tree.map(spec, tree)


@pytest.mark.slow
def test_paper_preset_il_and_rl_programs_compile():
    config = paper_config()
    assert (config.train.batch_size, config.train.learning_rate) == (100, 1e-4)
    assert (config.train.il.iterations, config.train.rl.iterations) == (100_000, 20_000)
    assert (config.train.il.forcing, config.train.rl.focal_weight) == ("student", 10.0)
    assert (config.train.rl.critical_points, config.loop.reinit_patience) == (2, 10)
    assert (config.real.features, config.real.embeddings) == ("image", "glove")
    assert (config.policy.word_dim, config.policy.hidden) == (300, 512)

    graphs = load_graphs(FIXTURES / "connectivity")
    episodes = load_landmark_rxr(FIXTURES / "landmark_rxr" / "LandmarkRxR_val_seen.json", graphs)
    vocab = build_vocab([e.instruction for e in episodes], min_count=1)
    budget = PaddingBudget(max_tokens=160, max_path=36, max_landmarks=12)
    batch = make_batch(episodes, graphs, vocab, budget)
    policy_config = data_policy(
        config.policy,
        vocab_size=VOCAB,
        feature_size=RESNET_FEATURE_SIZE,
        angle_repeat=config.train.angle_repeat,
    )
    follower = nnx.eval_shape(lambda: Follower(policy_config, rngs=nnx.Rngs(0)))
    graphdef, params = nnx.split(follower, nnx.Param)
    features = allocate_table(graphs, feature_size=RESNET_FEATURE_SIZE)
    rewards = table3.TABLE.rl_rewards  # the table's RL rows weigh these terms one-hot
    train = dataclasses.replace(
        config.train, rl=dataclasses.replace(config.train.rl, reward="+".join(rewards))
    )
    data = make_train_data(batch, reward_weights=np.eye(len(rewards))[3])
    inputs = dict(
        policy=make_policy(graphdef, train=True),
        graphs=graphs,
        features=_abstract(features),
        data=dataclasses.replace(
            _abstract(data, leading=EPISODES), reward_weights=_abstract(data.reward_weights)
        ),
        config=train,
    )
    runner = jax.eval_shape(lambda p: init_runner(jax.random.key(0), p, train), params)
    for phase in ("il", "rl"):
        compiled = run_chunk.lower(runner, np.int32(1), phase=phase, **inputs).compile()
        assert compiled is not None
