"""The follower's check of a speaker: a trained follower's SR, SPL and nDTW on the speaker's
instructions for the val paths beside its scores on the human ones (speaker-follower's sanity
check: instructions a follower cannot follow are poor training data, whatever their BLEU).

The follower is restored from its run folder (`checkpoints/` and their `config.json`, as
`experiments.r2r` and the paper tables on real R2R write them), with its vocabulary rebuilt as
it was trained; every instruction set is scored with the same key and padding budget, in the
run's own evaluation batches.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import jax

from lrxr import evaluation
from lrxr.checkpoint import Checkpointer, read_config
from lrxr.config import ConfigError, from_dict
from lrxr.data import PaddingBudget, build_vocab
from lrxr.experiment_data import data_policy
from lrxr.policy import PolicyConfig, init_policy, make_policy
from lrxr.speaker.quality import group_by_path
from lrxr.training.loop import initial_runner
from lrxr.training.updates import TrainConfig

__all__ = ["follower_check"]


def follower_check(
    follower_dir: Path, real, episodes, hypotheses, max_range, line_of_sight, log=print
) -> dict:
    """SR, SPL and nDTW of a trained follower (a run folder of `experiments.r2r` or of a paper
    table on real R2R: `checkpoints/` with its `config.json`) on the human val instructions and
    on the speaker's, one per path (`hypotheses[split][path_id]`), for each split of
    `hypotheses` (`episodes[split]` holds its human instructions).

    The follower's vocabulary is rebuilt as it was (all of R2R train, its `min_word_count`) and
    its geometric features must be the speaker's (`max_range`, `line_of_sight`)."""
    saved = read_config(follower_dir / "checkpoints")
    if saved is None or "policy" not in saved or "train" not in saved:
        raise ConfigError(f"--follower {follower_dir}: no follower checkpoints/config.json")
    features = saved.get("real", saved)  # the tables keep them under "real"
    for name, used in (("max_range", max_range), ("line_of_sight", line_of_sight)):
        if name in features and features[name] != used:
            raise ConfigError(
                f"--follower {follower_dir}: trained with {name}={features[name]}, the speaker's "
                f"features use {used} (set --{name.replace('_', '-')})"
            )
    train = from_dict(TrainConfig, saved["train"], key="train.")
    instructions = [e.instruction for e in real.episodes["r2r", "train"]]
    vocab = build_vocab(instructions, min_count=saved.get("min_word_count", 5))
    # The saved policy leaves the data's sizes unset; a wrong vocabulary or feature size then
    # shows as a template mismatch on restore.
    policy_config = data_policy(
        from_dict(PolicyConfig, saved["policy"], key="policy."),
        vocab_size=len(vocab),
        feature_size=real.features.feature_size,
        angle_repeat=train.angle_repeat,
    )
    graphdef, params = init_policy(jax.random.key(0), policy_config)
    template = initial_runner(train, params)
    best_metric = saved.get("loop", {}).get("best_metric")
    with Checkpointer(follower_dir / "checkpoints", best_metric=best_metric) as checkpointer:
        restored = (checkpointer.restore_best(template) if best_metric else None) or (
            checkpointer.restore_latest(template)
        )
    if restored is None:
        raise ConfigError(f"--follower {follower_dir}: no checkpoint to restore")
    log(f"follower: step {restored.step} of {follower_dir}")
    policy = make_policy(graphdef, train=False)
    groups = {}
    for split in hypotheses:
        human = episodes[split]
        paths, _ = group_by_path(human)
        spoken = [
            dataclasses.replace(
                p, instruction=hypotheses[split][p.path_id], instruction_id=f"{p.path_id}_speaker"
            )
            for p in paths
        ]
        groups[split] = {"human": human, "speaker": spoken}
    # One budget and the run's own evaluation batch for every group: one compiled rollout.
    everything = [e for by in groups.values() for group in by.values() for e in group]
    budget = PaddingBudget.from_episodes(everything, vocab, token_cap=saved.get("token_cap", 80))
    batch_size = saved.get("loop", {}).get("eval_batch_size", 256)
    results = {}
    for split, by in groups.items():
        for name, group in by.items():
            result = evaluation.evaluate(
                jax.random.key(100),
                policy,
                restored.state.params,
                real.graphs,
                real.features,
                group,
                vocab,
                budget,
                max_steps=train.max_steps,
                batch_size=batch_size,
                threshold=train.threshold,
                teacher=train.teacher,
                angle_repeat=train.angle_repeat,
            )
            values = {k: result.metrics[k] for k in ("sr", "spl", "ndtw")}
            results.setdefault(split, {})[name] = {**values, "instructions": len(group)}
    return {"run": str(follower_dir), "step": restored.step, "splits": results}
