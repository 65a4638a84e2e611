"""Table rows that a learning-curve run (`experiments.curves`) has already trained.

A curve trains a table row with the table's own config and setup (`lrxr.paper.tables.
model_setup` / `model_train_config`) and only a longer schedule, checkpointing at every
validation. Learning rates are constant within a phase (`lrxr.training.updates.
learning_rate_schedule`) and nothing else in training reads the schedule's length, so the
curve's checkpoint at step `t` is the runner a row of `t` updates ends with (the data order is
the runner's key, and validation draws from keys of its own). `adopt_curve` copies that
checkpoint into the row's folder, where the table resumes it at its last step: it validates it
with the row's keys (the validation the curve logged at `t`) and trains nothing.

What must match, read from the curve's `config.json`: every config section that decides
training (all but `loop`, which only says when to validate and save), the training config with
the row's phase lengths, and the curve's schedule covering the row's: an IL row needs at least
as many IL updates; an RL row the same IL phase (its branch point) and at least as many RL ones.
"""

from __future__ import annotations

import json
import shutil
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

from lrxr.checkpoint import read_config
from lrxr.training.updates import TrainConfig

if TYPE_CHECKING:
    from lrxr.paper.spec import PaperModel

__all__ = ["adopt_curve", "curve_name", "curve_mismatch"]

# Sections of a run's config that say when it validates or saves, not what it trains.
_NOT_TRAINING = ("curve", "table", "model", "loop")


def curve_name(model: PaperModel) -> str:
    """The `experiments.curves` run of a row: `il<N>` for an IL row, `rl<branch>_<reward>` for
    an RL row (RL curves continue the branch's IL curve)."""
    return f"rl{model.branch}_{model.reward}" if model.reward else f"il{model.number}"


def curve_mismatch(curve: Mapping[str, Any], run: Mapping[str, Any]) -> str | None:
    """Why a curve's stored config does not train the row of `run` (a table row's config,
    `to_dict` form); None when it does, for the row's whole schedule."""
    sections = sorted((set(curve) | set(run)) - set(_NOT_TRAINING) - {"train"})
    for section in sections:
        if curve.get(section) != run.get(section):
            return f"its {section!r} config differs"
    curve_train, row_train = dict(curve["train"]), dict(run["train"])
    curve_il, row_il = curve_train["il"]["iterations"], row_train["il"]["iterations"]
    curve_rl, row_rl = curve_train["rl"]["iterations"], row_train["rl"]["iterations"]
    if row_rl and curve_il != row_il:
        return f"it branches to RL at step {curve_il}, the row at {row_il}"
    if curve_il < row_il or curve_rl < row_rl:
        return f"its schedule (IL {curve_il} + RL {curve_rl}) is shorter than the row's"
    for train in (curve_train, row_train):
        train["il"] = {**train["il"], "iterations": None}
        train["rl"] = {**train["rl"], "iterations": None}
    differing = sorted(
        k for k in curve_train.keys() | row_train.keys() if curve_train.get(k) != row_train.get(k)
    )
    if differing:
        return f"its training config differs in {', '.join(differing)}"
    return None


def adopt_curve(
    model: PaperModel,
    train: TrainConfig,
    run_config: Mapping[str, Any],
    curves: Path,
    checkpoints: Path,
    log: Callable[[str], None],
) -> Path | None:
    """Copies the row's curve checkpoint at the row's last step into `checkpoints` (which must
    not exist yet) when the curve under `curves` trained this row for at least that long;
    returns the copied checkpoint's source, or None (and says why) when there is none."""
    run = curves / curve_name(model)
    stored = read_config(run / "checkpoints")
    step = train.il.iterations + train.rl.iterations
    if stored is None:
        why = f"no curve run at {run}"
    else:
        why = curve_mismatch(stored, json.loads(json.dumps(run_config)))
    source = run / "checkpoints" / str(step)
    if why is None and not source.is_dir():
        why = f"{run} has no checkpoint at step {step}"
    if why is not None:
        log(f"model #{model.number}: not adopting {run.name}: {why}; training it")
        return None
    # Copied beside, then renamed in: an interrupted copy never looks like a checkpoint.
    partial = checkpoints.with_name(f".{checkpoints.name}.adopting")
    shutil.rmtree(partial, ignore_errors=True)
    shutil.copytree(source, partial / str(step))
    partial.rename(checkpoints)
    log(f"model #{model.number}: adopted step {step} of curve {run.name} ({source})")
    return source
