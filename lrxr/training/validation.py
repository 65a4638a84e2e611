"""Validation during training: scoring every validation split at a step, and its records.

`validate(step, ...)` scores a run's parameters with the keys of the validation at `step`, so
that parameters restored from a checkpoint score exactly as they did when the checkpoint was
written; `evaluate_split` is the scoring of one split (standard metrics, plus the
re-initialization metrics where every episode has sub-paths). With several seeds on a leading
parameter axis, one rollout per batch scores them all and the values are `seed_mean`'s. The
loop (`lrxr.training.loop`) calls these at its validation steps; experiments call them to score
finished checkpoints the same way.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import jax
import numpy as np

from lrxr import evaluation, sharding
from lrxr.metrics_log import read_jsonl
from lrxr.tables import format_table
from lrxr.training.setup import LoopConfig, TrainSetup
from lrxr.training.updates import TrainConfig

__all__ = [
    "SUMMARY_METRICS",
    "Validation",
    "evaluate_split",
    "logged_validations",
    "seed_mean",
    "summary_table",
    "validate",
    "validation_key",
]


@dataclasses.dataclass(frozen=True)
class Validation:
    """One validation of every split at a step.

    Attributes:
      step: the iterations done when it ran.
      splits: per split, `evaluate_split`'s `(values, standard, reinit)` (lists of one per
        seed with `TrainConfig.seeds > 1`), whose `EvalResult.per_episode` hold the records.
    """

    step: int
    splits: dict[str, tuple]

    def values(self) -> dict[str, float]:
        """Every split's metrics as `"split/metric"` values (with several seeds their means,
        and each seed's under `"split/metric/seed<s>"`): what the loop logs and checkpoints."""
        out: dict[str, float] = {}
        for split, (found, _, _) in self.splits.items():
            found = seed_mean(found) if isinstance(found, list) else found
            out.update({f"{split}/{k}": v for k, v in found.items()})
        return out


def evaluate_split(
    key,
    policy,
    params,
    setup: TrainSetup,
    loop: LoopConfig,
    config: TrainConfig,
    episodes,
    device_graphs=None,
    seeds: int | None = None,
):
    """Standard metrics of `episodes` and, when every one has sub-paths, the
    re-initialization metrics too, evaluated as in training.

    With `seeds`, `params` holds that many parameter sets on a leading axis (scored in one
    rollout per batch) and each of the three results is a list with one entry per set.

    Returns:
      `(metrics by name, standard EvalResult, re-initialization EvalResult or None)`.
    """
    common = dict(
        batch_size=loop.eval_batch_size,
        threshold=config.threshold,
        teacher=config.teacher,
        angle_repeat=config.angle_repeat,
        device_graphs=device_graphs,
        seeds=seeds,
    )
    args = (key, policy, params, setup.graphs, setup.features, episodes, setup.vocab, setup.budget)
    mesh = sharding.make_mesh(loop.devices)
    standard = sharding.on_mesh(mesh, evaluation.evaluate)(
        *args, max_steps=config.max_steps, **common
    )
    reinit = None
    if all(e.sub_paths is not None for e in episodes):
        reinit = sharding.on_mesh(mesh, evaluation.evaluate_reinit)(
            *args, patience=loop.reinit_patience, **common
        )
    standards = standard if seeds is not None else [standard]
    if reinit is None:
        reinits = [None] * len(standards)
    else:
        reinits = reinit if seeds is not None else [reinit]
    values = [
        {**s.metrics, **(r.metrics if r is not None else {})}
        for s, r in zip(standards, reinits, strict=True)
    ]
    return (values if seeds is not None else values[0]), standard, reinit


def validation_key(config: TrainConfig, step: int) -> jax.Array:
    """The key of the validation at `step` (split `i` of `setup.validation` folds in `i`)."""
    return jax.random.fold_in(jax.random.fold_in(jax.random.key(config.seed), 7), step)


def validate(
    step: int,
    policy,
    params,
    setup: TrainSetup,
    loop: LoopConfig,
    config: TrainConfig,
    device_graphs=None,
) -> Validation:
    """`evaluate_split` of every validation split (its first `loop.eval_max_episodes`) with
    the keys of the validation at `step`: what the loop validates, so that parameters restored
    from a checkpoint score exactly as they did when it was written. `params` carries a seed
    axis when `config.seeds > 1`."""
    key = validation_key(config, step)
    seeds = None if config.seeds == 1 else config.seeds
    splits = {}
    for i, (split, episodes) in enumerate(setup.validation.items()):
        episodes = list(episodes)[: loop.eval_max_episodes]
        if episodes:
            agent = (jax.random.fold_in(key, i), policy, params)
            splits[split] = evaluate_split(
                *agent, setup, loop, config, episodes, device_graphs, seeds=seeds
            )
    return Validation(step=step, splits=splits)


def seed_mean(values: Sequence[Mapping[str, float]]) -> dict[str, float]:
    """The metrics of `S` runs as their mean under each name plus each run's value under
    `"<name>/seed<s>"` (what a `TrainConfig.seeds` run logs, validates and saves)."""
    out = {k: float(np.mean([v[k] for v in values])) for k in values[0]}
    for s, v in enumerate(values):
        out.update({f"{k}/seed{s}": float(x) for k, x in v.items()})
    return out


def logged_validations(path: Path, up_to: int) -> list[dict]:
    """The validations of a run's metrics log (`path`) up to step `up_to`, as
    `TrainResult.history` records: where a resumed run's history starts, so that it is the
    uninterrupted run's (one stopped at its last step has no validation left to run). A step
    and phase logged twice (a finished run resumed and validated again) count once, as last
    logged."""
    if not path.exists():
        return []
    found = {}
    for r in read_jsonl(path):
        if r["phase"].endswith("/eval") and r["step"] <= up_to:
            phase = r["phase"].removesuffix("/eval")
            found[r["step"], phase] = {"step": r["step"], "phase": phase, **r["metrics"]}
    return list(found.values())


SUMMARY_METRICS = ("sr", "spl", "ndtw", "sdtw", "sa", "ssa", "ln")


def summary_table(history: Sequence[Mapping[str, Any]]) -> str:
    """The validations of a run as one row per (step, split), with a column for each of
    `SUMMARY_METRICS` that some validation measured (R2R-style splits have no SA / SSA / LN)."""
    measured = [m for m in SUMMARY_METRICS if any(k.endswith(f"/{m}") for r in history for k in r)]
    rows = []
    for record in history:
        splits = sorted({k.split("/")[0] for k in record if "/" in k})
        for split in splits:
            rows.append(
                {
                    "step": record["step"],
                    "phase": record["phase"],
                    "split": split,
                    **{m.upper(): record.get(f"{split}/{m}", float("nan")) for m in measured},
                }
            )
    return format_table(
        rows,
        ["step", "phase", "split", *[m.upper() for m in measured]],
        title="validation during training",
    )
