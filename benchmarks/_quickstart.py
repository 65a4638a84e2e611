"""The quickstart's training setup for the benchmarks: its world, data, model and config
(`experiments.quickstart`), and a compiled parameter initialisation."""

from __future__ import annotations

import jax
from flax import nnx

from experiments import quickstart
from lrxr.data import PaddingBudget, build_vocab, complete_pairs, sub_pairs
from lrxr.data.batching import make_batch
from lrxr.policy import Follower, PolicyConfig, init_policy
from lrxr.training import updates as train_lib

__all__ = ["init_params", "quickstart_data"]


def quickstart_data():
    """The quickstart's world, data, policy and training config (`experiments.quickstart`)."""
    config = quickstart.QuickstartConfig()
    _, graphs, features, splits = quickstart.load_world(config, log=lambda message: None)
    train = splits["train"]
    sources = {"sub": sub_pairs(train, graphs=graphs), "complete": complete_pairs(train)}
    vocab = build_vocab([e.instruction for e in train], min_count=config.min_word_count)
    episodes = [e for group in sources.values() for e in group]
    budget = PaddingBudget.from_episodes(episodes, vocab)
    data = train_lib.make_train_data(make_batch(episodes, graphs, vocab, budget))
    policy = quickstart.data_policy(config, len(vocab.words), features.feature_size)
    return config, jax.device_put(graphs), jax.device_put(features), data, policy


def init_params(key, config: PolicyConfig):
    """`(graphdef, params)` with a compiled initialisation (eager NNX init is slow on CPU)."""
    graphdef = nnx.split(nnx.eval_shape(lambda: Follower(config, rngs=nnx.Rngs(0))), nnx.Param)[0]
    params = jax.jit(lambda k: init_policy(k, config)[1])(key)
    return graphdef, params
