"""Training checkpoints with orbax: the last k plus the best, verified restores, corrupt fallback.

A checkpoint at step ``s`` is one orbax ``CheckpointManager`` step folder ``<dir>/<s>/`` with two
items:

* ``state``: the training pytree (params, optimizer state, PRNG keys, counters), written with
  ``ocp.args.StandardSave``. Typed PRNG keys (``jax.random.key``) are stored as their
  ``jax.random.key_data`` and re-wrapped on restore with the template's implementation; raw
  ``uint32`` keys (``jax.random.PRNGKey``) are ordinary arrays.
* ``meta``: JSON (``ocp.args.JsonSave``) with the step, the data-order state (whatever dict the
  input pipeline needs to continue exactly: epoch, permutation seed, cursor), the config dict, the
  metrics, the shape/dtype spec of ``state`` and a SHA-256 digest of its bytes.

The run's config is also written as ``<dir>/config.json`` beside the step folders (the brax
habit), so a folder of checkpoints says how it was made without any code.

Retention: orbax's ``AnyPreservationPolicy(LatestN(k), BestN(n=1))`` keeps the ``keep_last``
newest checkpoints and, in addition, the single best one by ``best_metric`` (checkpoints saved
without that metric never count as best). Saves are synchronous (``enable_async_checkpointing=
False``) so that a save has finished, or failed, when :meth:`Checkpointer.save` returns.

Restores check the template against the saved spec first: a template of the wrong shape is a
:class:`TemplateMismatchError` (a bug in the caller), never mistaken for corruption. A checkpoint
whose files are missing, truncated or unreadable, or whose restored bytes do not match the saved
digest, is corrupt: :meth:`Checkpointer.restore_latest` then warns, naming the step, moves the
folder to ``<dir>/corrupt/`` (so the step can be written again by the resumed run) and falls back to
the previous checkpoint. Unfinished saves (orbax ``*.orbax-checkpoint-tmp-*`` folders) are
skipped and moved the same way.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import json
import logging
import math
import os
import re
import shutil
import warnings
from collections.abc import Mapping
from pathlib import Path
from typing import Any, Literal, NamedTuple

import jax
import numpy as np
import orbax.checkpoint as ocp
from orbax.checkpoint import checkpoint_managers

from lrxr.metrics_log import decode_metrics, json_safe

__all__ = [
    "CheckpointCorruptError",
    "Checkpointer",
    "Restored",
    "TemplateMismatchError",
    "read_config",
]

PyTree = Any


class _UnrankedSaveFilter(logging.Filter):
    """Drops orbax's warning for a save without the tracked metric: most saves in a training
    run carry none (only validation steps do), which `BestN` handles as intended."""

    def filter(self, record: logging.LogRecord) -> bool:
        return "did not provide metrics" not in record.getMessage()


@contextlib.contextmanager
def _quiet_unranked_saves():
    logger = logging.getLogger("absl")
    quiet = _UnrankedSaveFilter()
    logger.addFilter(quiet)
    try:
        yield
    finally:
        logger.removeFilter(quiet)

FORMAT_VERSION = 1
CONFIG_FILE = "config.json"
CORRUPT_DIR = "corrupt"
_TMP_STEP = re.compile(r"^(\d+)\.orbax-checkpoint-tmp")
# Errors a damaged step folder produces in orbax / tensorstore / json. Anything else (device OOM,
# interrupts) is re-raised rather than taken as corruption.
_CORRUPTION_ERRORS = (OSError, ValueError, KeyError, EOFError)


class CheckpointCorruptError(RuntimeError):
    """A checkpoint could not be read back intact (missing or damaged files, digest mismatch)."""


class TemplateMismatchError(ValueError):
    """The restore template does not have the saved state's structure, shapes or dtypes."""


class Restored(NamedTuple):
    """What a restore returns.

    Attributes:
      step: the checkpoint's step.
      state: the restored pytree, with the template's structure (typed keys re-wrapped).
      data_state: the data-order state dict given to :meth:`Checkpointer.save`.
      config: the config dict saved with this checkpoint (None if none was given).
      metrics: the metrics saved with it (non-finite values as floats).
    """

    step: int
    state: PyTree
    data_state: dict[str, Any]
    config: dict[str, Any] | None
    metrics: dict[str, Any]


# ---------------------------------------------------------------------------------------------
# Pytree helpers


def _is_typed_key(leaf: Any) -> bool:
    dtype = getattr(leaf, "dtype", None)
    return dtype is not None and jax.dtypes.issubdtype(dtype, jax.dtypes.prng_key)


def _key_impl(leaf: Any) -> Any:
    """The PRNG implementation of a typed key array or of a typed-key ShapeDtypeStruct."""
    if isinstance(leaf, jax.Array):
        return jax.random.key_impl(leaf)
    impl = getattr(leaf.dtype, "_impl", None)  # ShapeDtypeStruct(dtype=key<impl>)
    if impl is None:  # pragma: no cover - depends on JAX internals
        raise TemplateMismatchError("cannot tell the PRNG implementation of an abstract typed "
                                    "key; pass a concrete key (e.g. jax.random.key(0)) instead")
    return impl


def _leaf_spec(leaf: Any) -> list[Any]:
    """``[shape, dtype]`` of a leaf as it is given (typed keys keep their key<impl> dtype)."""
    if hasattr(leaf, "shape") and hasattr(leaf, "dtype"):
        return [list(leaf.shape), str(leaf.dtype)]
    return [[], type(leaf).__name__]


def _spec(tree: PyTree) -> list[list[Any]]:
    leaves, _ = jax.tree_util.tree_flatten_with_path(tree)
    return [[jax.tree_util.keystr(path), *_leaf_spec(leaf)] for path, leaf in leaves]


def _to_storable(tree: PyTree) -> PyTree:
    """Typed PRNG keys -> their uint32 key data; everything else unchanged."""
    return jax.tree.map(lambda x: jax.random.key_data(x) if _is_typed_key(x) else x, tree)


def _abstract(leaf: Any) -> Any:
    """The restore target of one template leaf (typed keys as their key-data shape)."""
    if _is_typed_key(leaf):
        data = jax.eval_shape(jax.random.key_data, leaf)
        sharding = getattr(leaf, "sharding", None)
        return jax.ShapeDtypeStruct(data.shape, data.dtype, sharding=sharding)
    if isinstance(leaf, jax.Array):
        return jax.ShapeDtypeStruct(leaf.shape, leaf.dtype, sharding=leaf.sharding)
    return leaf  # ShapeDtypeStruct, numpy arrays and Python scalars are valid targets as they are


def _wrap_keys(restored: PyTree, template: PyTree) -> PyTree:
    def wrap(data: Any, like: Any) -> Any:
        if _is_typed_key(like):
            return jax.random.wrap_key_data(data, impl=_key_impl(like))
        return data

    return jax.tree.map(wrap, restored, template)


def _digest(tree: PyTree) -> str:
    """SHA-256 over every leaf's path, dtype, shape and bytes (storable form, on the host)."""
    h = hashlib.sha256()
    leaves, _ = jax.tree_util.tree_flatten_with_path(jax.device_get(tree))
    for path, leaf in leaves:
        array = np.asarray(leaf)
        h.update(jax.tree_util.keystr(path).encode())
        if array.ndim == 0:  # by value: a Python scalar may come back as a 0-d array
            h.update(f"|{array.item()!r}|".encode())
        else:
            h.update(f"|{array.dtype.str}|{array.shape}|".encode())
            h.update(np.ascontiguousarray(array).tobytes())
    return h.hexdigest()


def _config_dict(config: Any) -> dict[str, Any] | None:
    if config is None:
        return None
    if dataclasses.is_dataclass(config) and not isinstance(config, type):
        from lrxr.config import to_dict

        config = to_dict(config)
    if not isinstance(config, Mapping):
        raise TypeError(f"config must be a dataclass or a mapping, got {type(config).__name__}")
    return json_safe(config)


def _write_json_atomic(path: Path, data: Any) -> None:
    tmp = path.with_name(path.name + ".tmp")
    with tmp.open("w", encoding="utf-8") as f:
        json.dump(data, f, indent=2, sort_keys=True, allow_nan=False)
        f.write("\n")
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def read_config(directory: str | os.PathLike) -> dict[str, Any] | None:
    """The ``config.json`` beside a folder's checkpoints, or None when there is none."""
    path = Path(directory) / CONFIG_FILE
    if not path.exists():
        return None
    return json.loads(path.read_text(encoding="utf-8"))


# ---------------------------------------------------------------------------------------------
# The checkpointer


class Checkpointer:
    """Saves and restores training state in one folder, keeping the last k and the best.

    Example::

        ckpt = Checkpointer(run_dir / "checkpoints", keep_last=3, best_metric="val_unseen/spl",
                            config=config)
        restored = ckpt.restore_latest(runner_state)  # None on a fresh run
        ...
        ckpt.save(step, runner_state, data_state={"epoch": 2, "cursor": 4096},
                  metrics={"val_unseen/spl": 0.31, "loss": 1.2})

    Args:
      directory: the checkpoint folder (created if needed).
      keep_last: how many of the newest checkpoints to keep (>= 1).
      best_metric: the metrics key that ranks checkpoints; the best one is kept beyond the last
        ``keep_last``. None: keep only the newest.
      best_mode: ``"max"`` (higher is better, e.g. SR, SPL, nDTW) or ``"min"`` (e.g. loss).
      config: the run's config (a dataclass or a mapping); written to ``config.json`` now and stored
        in each checkpoint's metadata.
      quarantine: move corrupt or unfinished step folders to ``<directory>/corrupt/`` when a restore
        skips them (default). With False they stay in place, and saving that step again raises.
        A step whose orbax metrics file is unreadable is always moved, with a warning, when the
        folder is opened: orbax cannot list the folder otherwise.
    """

    def __init__(self, directory: str | os.PathLike, *, keep_last: int = 3,
                 best_metric: str | None = None, best_mode: Literal["max", "min"] = "max",
                 config: Any = None, quarantine: bool = True):
        if isinstance(keep_last, bool) or not isinstance(keep_last, int) or keep_last < 1:
            raise ValueError(f"keep_last must be an integer >= 1, got {keep_last!r}")
        if best_mode not in ("max", "min"):
            raise ValueError(f"best_mode must be 'max' or 'min', got {best_mode!r}")
        self.directory = Path(directory).absolute()
        self.directory.mkdir(parents=True, exist_ok=True)
        self.keep_last = keep_last
        self.best_metric = best_metric
        self.best_mode = best_mode
        self.quarantine = quarantine
        self.config = _config_dict(config)
        if self.config is not None:
            _write_json_atomic(self.directory / CONFIG_FILE, self.config)

        policies: list[Any] = [checkpoint_managers.LatestN(n=keep_last)]
        best_fn = None
        if best_metric is not None:
            best_fn = self._rank
            policies.append(checkpoint_managers.BestN(
                get_metric_fn=best_fn, reverse=(best_mode == "min"), n=1,
                keep_checkpoints_without_metrics=False))
        self._options = ocp.CheckpointManagerOptions(
            preservation_policy=checkpoint_managers.AnyPreservationPolicy(policies),
            best_fn=best_fn, best_mode=best_mode,
            enable_async_checkpointing=False,
            create=True,
        )
        self._manager = self._open_manager()

    def _open_manager(self) -> ocp.CheckpointManager:
        """Opens orbax's manager; a step whose metrics file is unreadable (orbax cannot list the
        folder then) is moved aside with a warning first."""
        try:
            return ocp.CheckpointManager(self.directory, options=self._options,
                                         item_names=("state", "meta"))
        except _CORRUPTION_ERRORS:
            bad = []
            for path in sorted(self.directory.iterdir()):
                metrics_file = path / "metrics" / "metrics"
                if path.name.isdigit() and metrics_file.is_file():
                    try:
                        json.loads(metrics_file.read_text(encoding="utf-8"))
                    except (ValueError, UnicodeDecodeError):
                        bad.append(path)
            if not bad:
                raise
            for path in bad:
                where = self._quarantine(path, reload=False)
                warnings.warn(f"checkpoint step {path.name} in {self.directory} has an unreadable "
                              f"metrics file; skipped it{where}", RuntimeWarning, stacklevel=3)
            return ocp.CheckpointManager(self.directory, options=self._options,
                                         item_names=("state", "meta"))

    # -- queries -------------------------------------------------------------------------------

    def _rank(self, metrics: Mapping[str, Any]) -> float:
        """The ranking value; a missing or NaN metric ranks worst."""
        worst = -math.inf if self.best_mode == "max" else math.inf
        try:
            value = float(metrics[self.best_metric])
        except (KeyError, TypeError, ValueError):
            return worst
        return worst if math.isnan(value) else value

    def all_steps(self) -> list[int]:
        """Steps of the checkpoints on disk, ascending."""
        return sorted(self._manager.all_steps())

    def latest_step(self) -> int | None:
        """The newest step, or None."""
        steps = self.all_steps()
        return steps[-1] if steps else None

    def best_step(self) -> int | None:
        """The best step by ``best_metric`` (None without ``best_metric`` or without candidates)."""
        if self.best_metric is None:
            return None
        ranked = self._ranked_steps()
        return ranked[0] if ranked else None

    def _ranked_steps(self) -> list[int]:
        """Steps that carry the best metric, best first (ties: the newer first)."""
        scored = []
        for step in self.all_steps():
            try:
                metrics = self._manager.metrics(step)
            except _CORRUPTION_ERRORS:
                continue  # an unreadable metrics file: not a candidate
            if isinstance(metrics, Mapping) and self.best_metric in metrics:
                scored.append((self._rank(metrics), step))
        sign = -1.0 if self.best_mode == "max" else 1.0
        return [step for _, step in sorted(scored, key=lambda sv: (sign * sv[0], -sv[1]))]

    # -- save ----------------------------------------------------------------------------------

    def save(self, step: int, state: PyTree, *, data_state: Mapping[str, Any] | None = None,
             metrics: Mapping[str, Any] | None = None, config: Any = None) -> Path:
        """Writes a checkpoint at ``step`` and returns when it is on disk.

        Args:
          step: the training step (> every step already saved here).
          state: the pytree to save (arrays, typed or raw PRNG keys, Python scalars).
          data_state: JSON-able data-order state needed to resume the input pipeline exactly.
          metrics: scalar metrics; ``metrics[best_metric]`` (when present and finite) ranks this
            checkpoint for "best".
          config: overrides the checkpointer's config for this checkpoint's metadata.

        Returns:
          The step folder.

        Raises:
          ValueError: a negative step, or one not after the latest saved step.
          TypeError: metadata that cannot be written as JSON.
        """
        if isinstance(step, bool) or not isinstance(step, int | np.integer) or step < 0:
            raise ValueError(f"step must be a non-negative integer, got {step!r}")
        step = int(step)
        latest = self.latest_step()
        if latest is not None and step <= latest:
            raise ValueError(f"cannot save step {step}: the latest checkpoint in {self.directory} "
                             f"is step {latest} (steps must increase)")
        metrics = {str(k): _metric_value(k, v) for k, v in (metrics or {}).items()}
        storable = _to_storable(state)
        meta = json_safe({
            "format": FORMAT_VERSION,
            "step": step,
            "data_state": dict(data_state or {}),
            "config": _config_dict(config) if config is not None else self.config,
            "metrics": metrics,
            "state_spec": _spec(state),
            "state_digest": _digest(storable),
        })
        rank_metrics = None
        if self.best_metric is not None and self.best_metric in metrics:
            value = metrics[self.best_metric]
            if math.isfinite(value):
                rank_metrics = {self.best_metric: float(value)}
        with _quiet_unranked_saves():
            self._manager.save(
                step,
                args=ocp.args.Composite(state=ocp.args.StandardSave(storable),
                                        meta=ocp.args.JsonSave(meta)),
                metrics=rank_metrics,
                force=True,
            )
        self._manager.wait_until_finished()
        return self.directory / str(step)

    # -- restore -------------------------------------------------------------------------------

    def restore(self, step: int, template: PyTree) -> Restored:
        """Restores the checkpoint at ``step`` into the structure of ``template``.

        Args:
          step: a step in :meth:`all_steps`.
          template: a pytree like the saved state: concrete arrays (their shardings are used) or
            ``jax.ShapeDtypeStruct``s, e.g. ``jax.eval_shape(init, key)``.

        Raises:
          FileNotFoundError: no checkpoint at ``step``.
          TemplateMismatchError: the template's leaves (paths, shapes, dtypes) differ from the
            saved state's.
          CheckpointCorruptError: the checkpoint is damaged (cause chained).
        """
        if step not in self._manager.all_steps():
            raise FileNotFoundError(f"no checkpoint at step {step} in {self.directory} "
                                    f"(steps: {self.all_steps()})")
        try:
            meta = self._manager.restore(
                step, args=ocp.args.Composite(meta=ocp.args.JsonRestore()))["meta"]
            if not isinstance(meta, Mapping) or meta.get("step") != step:
                raise CheckpointCorruptError(f"step {step}: metadata is missing or names another "
                                             f"step ({type(meta).__name__})")
        except _CORRUPTION_ERRORS as err:
            raise CheckpointCorruptError(f"step {step}: unreadable metadata: {err}") from err
        _check_template(step, meta.get("state_spec"), template)
        target = jax.tree.map(_abstract, template)
        try:
            storable = self._manager.restore(
                step, args=ocp.args.Composite(state=ocp.args.StandardRestore(target)))["state"]
        except _CORRUPTION_ERRORS as err:
            raise CheckpointCorruptError(f"step {step}: unreadable state: {err}") from err
        if _digest(storable) != meta.get("state_digest"):
            raise CheckpointCorruptError(f"step {step}: restored state does not match the digest "
                                         "saved with it")
        return Restored(
            step=step,
            state=_wrap_keys(storable, template),
            data_state=dict(meta.get("data_state") or {}),
            config=meta.get("config"),
            metrics=decode_metrics(meta.get("metrics") or {}),
        )

    def restore_latest(self, template: PyTree) -> Restored | None:
        """Restores the newest intact checkpoint; None when the folder has none.

        Corrupt checkpoints and unfinished saves newer than the one restored are skipped with a
        ``RuntimeWarning`` naming each skipped step (and moved to ``corrupt/`` unless
        ``quarantine=False``).

        Raises:
          TemplateMismatchError: the template does not fit (not treated as corruption).
          CheckpointCorruptError: checkpoints exist but none could be restored.
        """
        restored = self._restore_first(sorted(self._manager.all_steps(), reverse=True), template,
                                       what="latest")
        floor = restored.step if restored is not None else -1
        for tmp_step, path in self._unfinished():
            if tmp_step > floor:
                where = self._quarantine(path)
                warnings.warn(f"checkpoint step {tmp_step} in {self.directory} is an unfinished "
                              f"save ({path.name}); skipped it{where}", RuntimeWarning,
                              stacklevel=2)
        return restored

    def restore_best(self, template: PyTree) -> Restored | None:
        """Restores the best intact checkpoint by ``best_metric``; None when none carries it.

        A corrupt best is skipped with a warning for the next best.

        Raises:
          ValueError: the checkpointer has no ``best_metric``.
          TemplateMismatchError, CheckpointCorruptError: as :meth:`restore_latest`.
        """
        if self.best_metric is None:
            raise ValueError("restore_best needs Checkpointer(best_metric=...)")
        return self._restore_first(self._ranked_steps(), template, what="best")

    def _restore_first(self, steps: list[int], template: PyTree, *,
                       what: str) -> Restored | None:
        failures = []
        for step in steps:
            try:
                return self.restore(step, template)
            except CheckpointCorruptError as err:
                failures.append(f"{step}: {err.__cause__ or err}")
                where = self._quarantine(self.directory / str(step))
                warnings.warn(f"{what} checkpoint step {step} in {self.directory} is corrupt or "
                              f"partial ({err}); skipped it{where}", RuntimeWarning, stacklevel=3)
        if failures:
            raise CheckpointCorruptError(f"no intact checkpoint in {self.directory}; "
                                         + "; ".join(failures))
        return None

    # -- housekeeping --------------------------------------------------------------------------

    def _unfinished(self) -> list[tuple[int, Path]]:
        found = []
        for path in self.directory.iterdir():
            match = _TMP_STEP.match(path.name)
            if match and path.is_dir():
                found.append((int(match.group(1)), path))
        return sorted(found)

    def _quarantine(self, path: Path, *, reload: bool = True) -> str:
        """Moves a bad step folder aside; returns a phrase for the warning."""
        if not path.exists() or (not self.quarantine and reload):
            return ""
        target_dir = self.directory / CORRUPT_DIR
        target_dir.mkdir(exist_ok=True)
        target = target_dir / path.name
        n = 1
        while target.exists():
            target = target_dir / f"{path.name}.{n}"
            n += 1
        shutil.move(str(path), str(target))
        if reload:
            self._manager.reload()
        return f" and moved it to {target}"

    def close(self) -> None:
        """Waits for pending work and releases orbax's resources."""
        self._manager.wait_until_finished()
        self._manager.close()

    def __enter__(self) -> Checkpointer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _metric_value(name: Any, value: Any) -> float | int:
    if isinstance(value, bool):
        return int(value)
    if isinstance(value, int | float):
        return value
    shape = getattr(value, "shape", None)
    if shape is not None and int(np.prod(shape)) == 1:
        return np.asarray(value).reshape(()).item()
    raise TypeError(f"checkpoint metric {name!r} must be a scalar number, got {value!r}")


def _check_template(step: int, saved_spec: Any, template: PyTree) -> None:
    if not isinstance(saved_spec, list):
        raise CheckpointCorruptError(f"step {step}: metadata has no state spec")
    saved = {entry[0]: entry[1:] for entry in saved_spec}
    given = {entry[0]: entry[1:] for entry in _spec(template)}
    problems = []
    for path in sorted(set(saved) | set(given)):
        if path not in given:
            problems.append(f"{path or '<root>'} missing from the template")
        elif path not in saved:
            problems.append(f"{path or '<root>'} not in the checkpoint")
        elif not _spec_fits(saved[path], given[path]):
            problems.append(f"{path or '<root>'}: saved {saved[path]}, template {given[path]}")
    if not problems:
        return
    raise TemplateMismatchError(f"template does not fit checkpoint step {step}: "
                                + "; ".join(problems[:5])
                                + (f" (+{len(problems) - 5} more)" if len(problems) > 5 else ""))


_PYTHON_SCALAR_KINDS = {"bool": "b", "int": "iu", "float": "f", "complex": "c"}


def _spec_fits(saved: list[Any], given: list[Any]) -> bool:
    """Same shape and dtype; a Python scalar fits a 0-d array of its kind (``jax.eval_shape``)."""
    (saved_shape, saved_dtype), (given_shape, given_dtype) = saved, given
    if saved_shape != given_shape:
        return False
    if saved_dtype == given_dtype:
        return True
    for python, other in ((saved_dtype, given_dtype), (given_dtype, saved_dtype)):
        if python in _PYTHON_SCALAR_KINDS and other not in _PYTHON_SCALAR_KINDS:
            try:
                return np.dtype(other).kind in _PYTHON_SCALAR_KINDS[python]
            except TypeError:
                return False
    return False
