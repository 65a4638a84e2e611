"""The R2R follower's training setup for the benchmarks: `experiments.r2r`'s model (1.19M
parameters), R2R train with its geometric features (no images) and its training config."""

from __future__ import annotations

import jax

from experiments import r2r
from lrxr.data.batching import make_batch
from lrxr.experiment_data import assemble, open_real
from lrxr.training import updates as train_lib

__all__ = ["r2r_data"]


def r2r_data(root):
    """`(config, graphs, features, data, policy)` of `experiments.r2r` on the data in `root`:
    the same vocabulary, padding budget (80-token cap) and policy sizes as its training."""
    config = r2r.R2RConfig()
    needed = {("r2r", split): f"R2R {split}" for split in ("train", "val_seen", "val_unseen")}
    real = open_real(r2r._files(root, config), needed, log=lambda message: None)
    train = real.episodes["r2r", "train"]
    data_set = assemble(
        graphs=real.graphs,
        features=real.features,
        sources={"r2r": train},
        validation={s: real.episodes["r2r", s] for s in ("val_seen", "val_unseen")},
        instructions=[e.instruction for e in train],
        policy=config.policy,
        angle_repeat=config.train.angle_repeat,
        min_word_count=config.min_word_count,
        token_cap=config.token_cap,
        log=lambda message: None,
    )
    batch = make_batch(train, data_set.graphs, data_set.vocab, data_set.budget)
    data = train_lib.make_train_data(batch)
    graphs, features = jax.device_put(data_set.graphs), jax.device_put(data_set.features)
    return config, graphs, features, data, data_set.policy_config
