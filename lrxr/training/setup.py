"""What a training run reads and how often its host loop validates, saves and logs.

`TrainSetup` is the data, vocabulary and model a run is built from (prepared on the host) and
`LoopConfig` the cadence of the host loop. Both the loop (`lrxr.training.loop`) and the
validation it runs (`lrxr.training.validation`) take them, so they live here, below both.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from lrxr.data.batching import PaddingBudget
from lrxr.data.vocab import Vocab
from lrxr.policy import PolicyConfig

__all__ = ["LoopConfig", "TrainSetup"]


@dataclasses.dataclass(frozen=True)
class LoopConfig:
    """How often the host validates, checkpoints and logs (in iterations)."""

    eval_every: int = 2000
    save_every: int = 1000  # also saved at every validation (and so at each phase end)
    keep_last: int = 3
    best_metric: str = "val_seen/sr"  # val_unseen never chooses a checkpoint
    best_mode: str = "max"
    eval_batch_size: int = 64
    eval_max_episodes: int | None = None  # validate on a prefix of each split (faster)
    reinit_patience: int = 10
    tensorboard: bool = False
    progress: bool | None = None  # None: a bar when stderr is a terminal
    summary: bool = True  # print the validation history as a table at the end
    devices: int | None = None  # data-parallel over this many local devices (None: all)
    distributed: bool = False  # start `jax.distributed` from the environment (`lrxr.sharding`)


@dataclasses.dataclass
class TrainSetup:
    """Everything a run reads, prepared on the host.

    Attributes:
      graphs: the `GraphSet` of every scan the episodes use.
      features: a `FeatureTable` aligned with `graphs`, or None (angle features only).
      sources: training episodes by source name (e.g. "sub", "synthesized", "complete").
      weights: mixing weight of each source (a batch draws a source with this probability);
        None: every episode equally likely.
      validation: validation episodes by split name.
      vocab, budget: tokenization and the padding budget shared by all splits.
      policy_config: the model; `embeddings` optionally initialises its word embeddings.
      reward_weights: how much each `+`-joined term of the RL reward counts (default 1 each);
        runs that differ only here share one compiled RL program.
      fine_tune_weights, fine_tune_from: the mixing weights by source from iteration
        `fine_tune_from` on (IL and RL iterations counted together), e.g. the augmented
        source's set to 0 to fine-tune on the human pairs alone; None: `weights` throughout.
    """

    graphs: Any
    features: Any
    sources: Mapping[str, Sequence]
    weights: Mapping[str, float] | None
    validation: Mapping[str, Sequence]
    vocab: Vocab
    budget: PaddingBudget
    policy_config: PolicyConfig
    embeddings: np.ndarray | None = None
    reward_weights: Sequence[float] | None = None  # of `TrainConfig.rl.reward`'s terms
    fine_tune_weights: Mapping[str, float] | None = None
    fine_tune_from: int | None = None

    def __post_init__(self):
        if (self.fine_tune_weights is None) != (self.fine_tune_from is None):
            raise ValueError("TrainSetup: fine_tune_weights and fine_tune_from go together")
        if self.fine_tune_from is not None and self.fine_tune_from < 0:
            raise ValueError(f"TrainSetup.fine_tune_from must be >= 0, got {self.fine_tune_from}")
