"""Training checkpoints: orbax's `CheckpointManager`, plus what it does not do for us.

orbax owns the step folders `<dir>/<step>/`: it writes each one atomically (a save cut short stays
a `<step>.orbax-checkpoint-tmp-*` folder, which the next manager on the folder removes:
`cleanup_tmp_directories`), lists them, and keeps the `keep_last` newest plus the single best by
`best_metric` (its `LatestN` / `BestN` preservation policies, which replace the deprecated
`max_to_keep`; `best_fn` / `best_mode` rank them; a checkpoint saved without the metric is never
the best). Saves are synchronous, so a save has finished, or failed, when `Checkpointer.save`
returns; a failed write (a full disk, an unwritable folder) is a `lrxr.faults.WriteFault` naming
the step, and the folder keeps every step saved before it. This module adds four things:

- `config.json` beside the step folders (the brax habit): the run's config dataclass as
  `lrxr.config.config_dict`, so a folder of checkpoints says how it was made (`read_config`).
- Typed PRNG keys (`jax.random.key`) in the saved pytree: stored as their `jax.random.key_data`
  and re-wrapped on restore with the template's implementation. Raw `uint32` keys
  (`jax.random.PRNGKey`) are ordinary arrays. The pytree side of this and the next point lives
  in `lrxr.checkpoint_tree`.
- A clear error when a template does not fit: each step has a `meta` item (JSON) beside its
  `state` item with the step, the metrics, every leaf's path, shape and dtype, and a SHA-256 digest
  of the state's bytes. A template whose leaves differ is a `TemplateMismatchError` naming them
  (a bug in the caller, never taken for corruption).
- Falling back to the previous step: a step whose files are missing, truncated or unreadable, or
  whose restored bytes do not match the digest, is corrupt. `Checkpointer.restore_latest` then
  warns, naming the step, moves its folder to `<dir>/corrupt/` (kept for inspection, and out of the
  way so the resumed run can write that step again) and restores the one before.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import math
import os
import shutil
import warnings
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any, Literal, NamedTuple

import jax
import numpy as np
import orbax.checkpoint as ocp
from orbax.checkpoint import checkpoint_managers

from lrxr import faults
from lrxr.checkpoint_tree import (
    CheckpointCorruptError,
    TemplateMismatchError,
    check_template,
    restore_target,
    to_storable,
    tree_digest,
    tree_spec,
    wrap_keys,
)
from lrxr.config import config_dict
from lrxr.metrics_log import decode_metrics, json_safe, scalar_metrics

__all__ = [
    "CONFIG_FILE",
    "CheckpointCorruptError",
    "Checkpointer",
    "Restored",
    "TemplateMismatchError",
    "read_config",
]

PyTree = Any

_FORMAT_VERSION = 2
CONFIG_FILE = "config.json"
_CORRUPT_DIR = "corrupt"
_ITEMS = ("state", "meta")
# Errors a damaged step folder produces in orbax / tensorstore / json. Anything else (device OOM,
# interrupts) is re-raised rather than taken as corruption.
_CORRUPTION_ERRORS = (OSError, ValueError, KeyError, EOFError)


class Restored(NamedTuple):
    """What a restore returns.

    Attributes:
      step: the checkpoint's step.
      state: the restored pytree, with the template's structure (typed keys re-wrapped).
      metrics: the metrics given to `Checkpointer.save` (non-finite values as floats).
    """

    step: int
    state: PyTree
    metrics: dict[str, Any]


class _QuietSave(logging.Filter):
    """Drops two of orbax's log records during a save: the warning for a save without the
    ranking metric (most saves of a training run carry none, only validation steps do, which
    `BestN` handles as intended), and the traceback its writer threads log before the save
    raises their error (a `WriteFault` then says it in one line)."""

    def filter(self, record: logging.LogRecord) -> bool:
        message = record.getMessage()
        return "did not provide metrics" not in message and "raised an exception" not in message


_ABSL_LOGGER = logging.getLogger("absl")  # orbax logs through absl


# ---------------------------------------------------------------------------------------------
# config.json


def _config_dict(config: Any) -> dict[str, Any]:
    if dataclasses.is_dataclass(config) and not isinstance(config, type):
        config = config_dict(config)  # `dataclasses.asdict` without unused added fields
    if not isinstance(config, Mapping):
        raise TypeError(f"config must be a dataclass or a mapping, got {type(config).__name__}")
    return dict(config)


def _write_config(path: Path, config: Mapping[str, Any]) -> None:
    """Writes `config.json` atomically (tuples become lists; non-finite floats `NaN` /
    `Infinity`, which `json.loads` reads back)."""
    try:
        text = json.dumps(config, indent=2) + "\n"
    except TypeError as err:
        raise TypeError(f"{path}: the config cannot be written as JSON ({err})") from err
    faults.write_atomic(path, text, what="the run's config")


def read_config(directory: str | os.PathLike) -> dict[str, Any] | None:
    """The `config.json` beside a folder's checkpoints, or None when there is none."""
    path = Path(directory) / CONFIG_FILE
    if not path.exists():
        return None
    return json.loads(path.read_text(encoding="utf-8"))


# ---------------------------------------------------------------------------------------------
# The checkpointer


class Checkpointer:
    """Saves and restores training state in one folder, keeping the last k and the best.

    Example:
        ```python
        ckpt = Checkpointer(run_dir / "checkpoints", keep_last=3, best_metric="val_unseen/spl",
                            config=config)
        restored = ckpt.restore_latest(runner_state)  # None on a fresh run
        ...
        ckpt.save(step, runner_state, metrics={"val_unseen/spl": 0.31, "loss": 1.2})
        ```

    Args:
      directory: the checkpoint folder (created if needed).
      keep_last: how many of the newest checkpoints to keep (>= 1).
      best_metric: the metrics key that ranks checkpoints; the best one is kept beyond the last
        `keep_last`. None: keep only the newest.
      best_mode: `"max"` (higher is better, e.g. SR, SPL, nDTW) or `"min"` (e.g. loss).
      config: the run's config (a dataclass or a mapping), written to `config.json` now.
    """

    def __init__(
        self,
        directory: str | os.PathLike,
        *,
        keep_last: int = 3,
        best_metric: str | None = None,
        best_mode: Literal["max", "min"] = "max",
        config: Any = None,
    ):
        if isinstance(keep_last, bool) or not isinstance(keep_last, int) or keep_last < 1:
            raise ValueError(f"keep_last must be an integer >= 1, got {keep_last!r}")
        if best_mode not in ("max", "min"):
            raise ValueError(f"best_mode must be 'max' or 'min', got {best_mode!r}")
        self.directory = Path(directory).absolute()
        with faults.writing("the checkpoint folder", self.directory):
            self.directory.mkdir(parents=True, exist_ok=True)
        self.best_metric = best_metric
        if config is not None and jax.process_index() == 0:  # one writer in a distributed run
            _write_config(self.directory / CONFIG_FILE, _config_dict(config))
        policies: list[Any] = [checkpoint_managers.LatestN(n=keep_last)]
        best_fn: Callable[[Mapping[str, Any]], float] | None = None
        if best_metric is not None:
            # A checkpoint saved while another metric ranked them lacks this one: it ranks
            # last (orbax would raise a bare KeyError), and `best_step` says None if it tops.
            worst = -math.inf if best_mode == "max" else math.inf

            def best_fn(metrics: Mapping[str, Any]) -> float:
                return float(metrics.get(best_metric, worst))

            policies.append(
                checkpoint_managers.BestN(
                    get_metric_fn=best_fn,
                    reverse=best_mode == "min",
                    n=1,
                    keep_checkpoints_without_metrics=False,
                )
            )
        self._options = ocp.CheckpointManagerOptions(
            preservation_policy=checkpoint_managers.AnyPreservationPolicy(policies),
            best_fn=best_fn,
            best_mode=best_mode,
            keep_checkpoints_without_metrics=False,
            cleanup_tmp_directories=True,
            enable_async_checkpointing=False,
        )
        with faults.writing("the checkpoint folder", self.directory):
            self._manager = self._open_manager()

    def _open_manager(self) -> ocp.CheckpointManager:
        """orbax's manager; a step whose orbax metrics file is unreadable (orbax cannot list the
        folder then) is moved aside with a warning first."""
        try:
            return ocp.CheckpointManager(self.directory, options=self._options, item_names=_ITEMS)
        except _CORRUPTION_ERRORS:
            bad = [
                path
                for path in sorted(self.directory.iterdir())
                if path.name.isdigit() and not _json_readable(path / "metrics" / "metrics")
            ]
            if not bad:
                raise
            for path in bad:
                warnings.warn(
                    f"checkpoint step {path.name} in {self.directory} has an unreadable "
                    f"metrics file; skipped it and moved it to {self._move_aside(path)}",
                    RuntimeWarning,
                    stacklevel=3,
                )
            return ocp.CheckpointManager(self.directory, options=self._options, item_names=_ITEMS)

    def all_steps(self) -> list[int]:
        """Steps of the checkpoints on disk, ascending."""
        return sorted(self._manager.all_steps())

    def latest_step(self) -> int | None:
        """The newest step, or None."""
        return self._manager.latest_step()

    def best_step(self) -> int | None:
        """The best step by `best_metric` (ties: the newer); None without `best_metric` or when no
        checkpoint carries it."""
        if self.best_metric is None:
            return None
        step = self._manager.best_step()
        if step is None or self.best_metric not in (self._manager.metrics(step) or {}):
            return None
        return step

    def save(self, step: int, state: PyTree, metrics: Mapping[str, Any] | None = None) -> Path:
        """Writes a checkpoint at `step` and returns when it is on disk.

        Args:
          step: the training step (> every step already saved here).
          state: the pytree to save (arrays, typed or raw PRNG keys, Python scalars).
          metrics: scalar metrics by name; `metrics[best_metric]` (when present and finite) ranks
            this checkpoint for "best".

        Returns:
          The step folder.

        Raises:
          ValueError: a negative step, one not after the latest saved step, or a metric that is
            an array of more than one element.
          TypeError: a metric that is not a number.
          WriteFault: the write failed (e.g. no space left); the step is not saved.
        """
        if isinstance(step, bool) or not isinstance(step, int | np.integer) or step < 0:
            raise ValueError(f"step must be a non-negative integer, got {step!r}")
        step = int(step)
        values = scalar_metrics(metrics or {})
        storable = to_storable(state)
        meta = {
            "format": _FORMAT_VERSION,
            "step": step,
            "metrics": json_safe(values),
            "state_spec": tree_spec(state),
            "state_digest": tree_digest(storable),
        }
        ranks = {name: float(v) for name, v in values.items() if _finite_number(v)}
        quiet = _QuietSave()
        _ABSL_LOGGER.addFilter(quiet)
        try:
            with faults.writing(f"the checkpoint of step {step}", self.directory / str(step)):
                saved = self._manager.save(
                    step,
                    args=ocp.args.Composite(
                        state=ocp.args.StandardSave(storable), meta=ocp.args.JsonSave(meta)
                    ),
                    # Every finite metric, so a later `best_metric` can rank this step too.
                    metrics=ranks or None,
                )
        finally:
            _ABSL_LOGGER.removeFilter(quiet)
        if not saved:  # orbax skips a step at or before the latest
            raise ValueError(
                f"cannot save step {step}: the latest checkpoint in {self.directory} "
                f"is step {self.latest_step()} (steps must increase)"
            )
        return self.directory / str(step)

    def restore(self, step: int, template: PyTree) -> Restored:
        """Restores the checkpoint at `step` into the structure of `template`.

        Args:
          step: a step in `all_steps()`.
          template: a pytree like the saved state: concrete arrays (their shardings are used) or
            `jax.ShapeDtypeStruct`s, e.g. `jax.eval_shape(init, key)`.

        Raises:
          FileNotFoundError: no checkpoint at `step`.
          TemplateMismatchError: the template's leaves (paths, shapes, dtypes) differ from the
            saved state's.
          CheckpointCorruptError: the checkpoint is damaged (cause chained).
        """
        if step not in self._manager.all_steps():
            raise FileNotFoundError(
                f"no checkpoint at step {step} in {self.directory} (steps: {self.all_steps()})"
            )
        try:
            meta = self._manager.restore(
                step, args=ocp.args.Composite(meta=ocp.args.JsonRestore())
            )["meta"]
        except _CORRUPTION_ERRORS as err:
            raise CheckpointCorruptError(f"step {step}: unreadable metadata: {err}") from err
        if not isinstance(meta, Mapping) or meta.get("step") != step:
            raise CheckpointCorruptError(f"step {step}: metadata is missing or names another step")
        check_template(step, meta.get("state_spec"), template)
        target = jax.tree.map(restore_target, template)
        try:
            storable = self._manager.restore(
                step, args=ocp.args.Composite(state=ocp.args.StandardRestore(target))
            )["state"]
        except _CORRUPTION_ERRORS as err:
            raise CheckpointCorruptError(f"step {step}: unreadable state: {err}") from err
        if tree_digest(storable) != meta.get("state_digest"):
            raise CheckpointCorruptError(
                f"step {step}: restored state does not match the digest saved with it"
            )
        return Restored(
            step=step,
            state=wrap_keys(storable, template),
            metrics=decode_metrics(meta.get("metrics") or {}),
        )

    def restore_latest(self, template: PyTree) -> Restored | None:
        """Restores the newest intact checkpoint; None when the folder has none.

        A corrupt or partial newer step is skipped with a `RuntimeWarning` naming it, and moved to
        `corrupt/`.

        Raises:
          TemplateMismatchError: the template does not fit (not treated as corruption).
          CheckpointCorruptError: checkpoints exist but none could be restored.
        """
        return self._restore_first(self.latest_step, template, what="latest")

    def restore_best(self, template: PyTree) -> Restored | None:
        """Restores the best intact checkpoint by `best_metric`; None when none carries it.

        A corrupt best is skipped (and moved) with a warning for the next best.

        Raises:
          ValueError: the checkpointer has no `best_metric`.
          TemplateMismatchError, CheckpointCorruptError: as `restore_latest`.
        """
        if self.best_metric is None:
            raise ValueError("restore_best needs Checkpointer(best_metric=...)")
        # Checkpoints ranked by other metrics (an older lrxr kept only the one it ranked by):
        # say so, rather than let the caller's fallback to the latest pass unnoticed.
        if self.best_step() is None and (
            carried := {n for step in self.all_steps() for n in self._manager.metrics(step) or {}}
        ):
            warnings.warn(
                f"no checkpoint in {self.directory} carries {self.best_metric!r} (they carry "
                f"{sorted(carried)}): there is no best to restore",
                RuntimeWarning,
                stacklevel=2,
            )
        return self._restore_first(self.best_step, template, what="best")

    def _restore_first(
        self, pick: Callable[[], int | None], template: PyTree, *, what: str
    ) -> Restored | None:
        """Restores `pick()`, moving corrupt steps aside and picking again until one restores."""
        failures = []
        while (step := pick()) is not None:
            try:
                return self.restore(step, template)
            except CheckpointCorruptError as err:
                failures.append(f"{step}: {err.__cause__ or err}")
                moved = self._move_aside(self.directory / str(step))
                self._manager.reload()
                warnings.warn(
                    f"{what} checkpoint step {step} in {self.directory} is corrupt or "
                    f"partial ({err}); skipped it and moved it to {moved}",
                    RuntimeWarning,
                    stacklevel=3,
                )
        if failures:
            raise CheckpointCorruptError(
                f"no intact checkpoint in {self.directory}; " + "; ".join(failures)
            )
        return None

    def _move_aside(self, path: Path) -> Path:
        """Moves a bad step folder to `corrupt/<step>` (`<step>.<n>` when taken); returns where."""
        target = self.directory / _CORRUPT_DIR / path.name
        target.parent.mkdir(exist_ok=True)
        n = 1
        while target.exists():
            target, n = target.with_name(f"{path.name}.{n}"), n + 1
        shutil.move(str(path), str(target))
        return target

    def close(self) -> None:
        """Waits for pending work and releases orbax's resources."""
        self._manager.wait_until_finished()
        self._manager.close()

    def __enter__(self) -> Checkpointer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _json_readable(path: Path) -> bool:
    """Whether `path` is missing or holds valid JSON (orbax reads it when it lists the folder)."""
    try:
        json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        return True
    except (ValueError, UnicodeDecodeError):
        return False
    return True


def _finite_number(value: Any) -> bool:
    """Whether a metric can rank checkpoints (orbax's metrics file: finite numbers, no flags)."""
    return not isinstance(value, bool) and isinstance(value, int | float) and math.isfinite(value)
