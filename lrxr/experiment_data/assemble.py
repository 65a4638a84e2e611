"""An experiment's data set as one value: graphs, features, training sources, validation
splits, and the vocabulary, padding budget, policy sizes and word embeddings derived from them."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from lrxr.config import ConfigError
from lrxr.data import Episode, PaddingBudget, Vocab, build_vocab, load_word_vectors
from lrxr.policy import PolicyConfig
from lrxr.training.loop import TrainSetup

__all__ = ["DATA_FIELDS", "ExperimentData", "assemble", "data_policy"]

DATA_FIELDS = {"vocab_size": 1, "feature_size": 1, "angle_size": 0}
"""The `PolicyConfig` fields the data decides, at the values that mean "not set"."""


def data_policy(
    policy: PolicyConfig, *, vocab_size: int, feature_size: int, angle_repeat: int
) -> PolicyConfig:
    """`policy` with the sizes the data decides: the vocabulary, and the per-view features `F`
    plus the `4 * angle_repeat` angle channels appended to them.

    Raises:
      ConfigError: one of them was set to another value (e.g. on the command line).
    """
    angles = 4 * angle_repeat
    sizes = {"vocab_size": vocab_size, "feature_size": feature_size + angles, "angle_size": angles}
    for name, value in sizes.items():
        given = getattr(policy, name)
        if given not in (DATA_FIELDS[name], value):
            raise ConfigError(
                f"policy.{name} is set from the data ({value} here); leave it out (got {given})"
            )
    return dataclasses.replace(policy, **sizes)


@dataclasses.dataclass
class ExperimentData:
    """One experiment's data, loaded once on the host.

    Attributes:
      graphs: the `GraphSet` of every scan.
      features: the `FeatureTable` aligned with `graphs` (image or geometric features).
      sources: training episodes by source name (`"r2r"`, `"sub"`, `"synthesized"`, ...).
      validation: validation episodes by split name.
      vocab, budget: the one vocabulary and padding budget every split shares.
      policy_config: the follower with the data's sizes (`data_policy`).
      embeddings: `[vocab_size, word_dim]` initial word embeddings (GloVe), or None.
      notes: what was chosen or dropped while loading (printed with the results).
    """

    graphs: Any
    features: Any
    sources: dict[str, list[Episode]]
    validation: dict[str, list[Episode]]
    vocab: Vocab
    budget: PaddingBudget
    policy_config: PolicyConfig
    embeddings: np.ndarray | None = None
    notes: list[str] = dataclasses.field(default_factory=list)

    def setup(
        self,
        weights: Mapping[str, float] | None = None,
        reward_weights: Sequence[float] | None = None,
        *,
        fine_tune_weights: Mapping[str, float] | None = None,
        fine_tune_from: int | None = None,
    ) -> TrainSetup:
        """The `TrainSetup` of one run over this data (`weights`: per source; None equal;
        `fine_tune_weights` from iteration `fine_tune_from` on, see `TrainSetup`)."""
        return TrainSetup(
            graphs=self.graphs,
            features=self.features,
            sources=self.sources,
            weights=weights,
            validation=self.validation,
            vocab=self.vocab,
            budget=self.budget,
            policy_config=self.policy_config,
            embeddings=self.embeddings,
            reward_weights=reward_weights,
            fine_tune_weights=fine_tune_weights,
            fine_tune_from=fine_tune_from,
        )


def assemble(
    *,
    graphs,
    features,
    sources: Mapping[str, Sequence[Episode]],
    validation: Mapping[str, Sequence[Episode]],
    instructions: Iterable[str],
    policy: PolicyConfig,
    angle_repeat: int,
    min_word_count: int,
    token_cap: int | None = None,
    also_budget: Iterable[Episode] = (),
    word_vectors: Path | None = None,
    notes: Sequence[str] = (),
    log: Callable[[str], None] = print,
) -> ExperimentData:
    """The `ExperimentData` whose vocabulary comes from `instructions` (words seen at least
    `min_word_count` times) and whose padding budget fits every episode of `sources`,
    `validation` and `also_budget` (e.g. a test split), instructions capped at `token_cap`.

    `word_vectors` is a GloVe text file initialising the embeddings (its dimension must be
    `policy.word_dim`); words it lacks get normal rows (`lrxr.data.load_word_vectors`).

    Raises:
      ConfigError: a data-decided policy size set to another value, or GloVe vectors of
        another size than `policy.word_dim`.
    """
    vocab = build_vocab(instructions, min_count=min_word_count)
    sources = {k: list(v) for k, v in sources.items()}
    validation = {k: list(v) for k, v in validation.items()}
    everything = [e for group in (*sources.values(), *validation.values()) for e in group]
    budget = PaddingBudget.from_episodes([*everything, *also_budget], vocab, token_cap=token_cap)
    policy_config = data_policy(
        policy,
        vocab_size=len(vocab.words),
        feature_size=features.feature_size,
        angle_repeat=angle_repeat,
    )
    notes = list(notes)
    embeddings = None
    if word_vectors is not None:
        embeddings, coverage = load_word_vectors(word_vectors, vocab)
        if embeddings.shape[1] != policy_config.word_dim:
            raise ConfigError(
                f"{word_vectors}: {embeddings.shape[1]}-d word vectors, but policy.word_dim is "
                f"{policy_config.word_dim} (set --policy.word-dim {embeddings.shape[1]})"
            )
        notes.append(
            f"word embeddings from {word_vectors.name}: {coverage.found} of {coverage.total} "
            f"vocabulary words covered"
        )
    log(
        f"data: {', '.join(f'{k} {len(v)}' for k, v in sources.items())} training pairs; "
        + ", ".join(f"{k} {len(v)}" for k, v in validation.items())
        + f"; vocabulary {len(vocab.words)}; {budget}"
    )
    for note in notes:
        log(f"data: {note}")
    return ExperimentData(
        graphs=graphs,
        features=features,
        sources=sources,
        validation=validation,
        vocab=vocab,
        budget=budget,
        policy_config=policy_config,
        embeddings=embeddings,
        notes=notes,
    )
