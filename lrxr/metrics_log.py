"""Training logs: JSON Lines metrics (with TensorBoard beside them) and a progress bar.

Named `metrics_log` rather than `logging` so that `import logging` inside the package and in user
scripts always means the standard library.

The metrics file is the run's record: one JSON object per line and per log call,

    {"step": 1200, "phase": "il", "wall_time": 1718000000.1, "metrics": {"loss": 1.9, "sr": 0.4}}

written in append mode and flushed after every record, so a run that crashes keeps everything
logged so far. Resuming from a checkpoint at step `s` passes `resume_step=s`: records with
`step > s` (logged after that checkpoint, and about to be logged again) are dropped first, so the
file reads as one uninterrupted run. A failed write (a full disk) is a `lrxr.faults.WriteFault`
naming the file; what was logged before it stays. Non-finite metric values are written as the
strings `"nan"`, `"inf"` and `"-inf"` (strict JSON that `jq` and other readers accept) and
`read_jsonl` turns them back into floats.

The file is read back through the shared JSON Lines reader of `lrxr.data.files`. The rest is
the libraries': TensorBoard event files through `tensorboardX` and the progress bar through
`tqdm`. (The one table printer is `lrxr.tables.format_table`.)
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import sys
import time
import warnings
from collections import deque
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import IO, Any

from tensorboardX import SummaryWriter
from tqdm.auto import tqdm

from lrxr import faults
from lrxr.data.episode import DataError
from lrxr.data.files import iter_jsonl

__all__ = [
    "MetricsLogger",
    "Progress",
    "decode_metrics",
    "json_safe",
    "read_jsonl",
    "scalar_metrics",
    "truncate_jsonl",
]

_NON_FINITE_TEXT = {"nan": math.nan, "inf": math.inf, "-inf": -math.inf}


# ---------------------------------------------------------------------------------------------
# JSON and scalar helpers


def json_safe(obj: Any) -> Any:
    """Converts `obj` to strict-JSON types.

    Numpy and JAX scalars and arrays become Python numbers and (nested) lists, tuples become
    lists, mapping keys become strings, and non-finite floats become `"nan"`, `"inf"` or
    `"-inf"`.

    Raises:
      TypeError: an object with no JSON form (the message names its type).
    """
    if obj is None or isinstance(obj, bool | str | int):
        return obj
    if isinstance(obj, float):
        if math.isfinite(obj):
            return obj
        return "nan" if math.isnan(obj) else ("inf" if obj > 0 else "-inf")
    if isinstance(obj, Mapping):
        return {str(k): json_safe(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [json_safe(v) for v in obj]
    if hasattr(obj, "dtype") and hasattr(obj, "tolist"):  # numpy / jax arrays and scalars
        return json_safe(obj.tolist())
    raise TypeError(f"cannot write a {type(obj).__name__} as JSON: {obj!r}")


def decode_metrics(metrics: Mapping[str, Any]) -> dict[str, Any]:
    """Inverse of the non-finite encoding: `"nan"`, `"inf"`, `"-inf"` back to floats."""
    return {k: _NON_FINITE_TEXT.get(v, v) if isinstance(v, str) else v for k, v in metrics.items()}


def _scalar(name: str, value: Any) -> float | int | bool:
    """A metric value as a Python number; rejects arrays with more than one element."""
    if isinstance(value, bool | int | float):
        return value
    shape = getattr(value, "shape", None)
    if shape is not None:
        if tuple(shape) not in ((), (1,)):
            raise ValueError(
                f"metric {name!r} must be a scalar, got an array of shape {tuple(shape)}"
            )
        item = value.reshape(()).item() if hasattr(value, "reshape") else value.item()
        if isinstance(item, bool | int | float):
            return item
    raise TypeError(f"metric {name!r} must be a number, got {type(value).__name__}: {value!r}")


def scalar_metrics(metrics: Mapping[Any, Any]) -> dict[str, float | int | bool]:
    """`metrics` with string names and Python-number values (0-d / 1-element arrays fetched).

    Raises:
      ValueError: an array of more than one element (the message names the metric).
      TypeError: a value that is not a number.
    """
    return {str(name): _scalar(str(name), value) for name, value in metrics.items()}


# ---------------------------------------------------------------------------------------------
# Reading and truncating


def _read_lines(path: Path) -> tuple[list[dict[str, Any]], bool]:
    """Parsed records of a JSONL file and whether a torn final line was dropped.

    Read with the shared line reader (`lrxr.data.files.iter_jsonl`): a torn last line (a write
    cut by a crash) is the reader's `truncated` end and is dropped; any other bad line is an
    error naming the line, as it would be for a data file read with `errors="raise"`.
    """
    records: list[dict[str, Any]] = []
    torn = False
    for number, record in iter_jsonl(path):
        if isinstance(record, DataError):
            if record.code == "truncated":
                torn = True
                continue
            raise ValueError(f"{path}:{number}: not a JSON record ({record.reason})")
        if not isinstance(record, dict):
            raise ValueError(
                f"{path}:{number}: expected a JSON object, got {type(record).__name__}"
            )
        records.append(record)
    return records, torn


def read_jsonl(path: str | os.PathLike, *, phase: str | None = None) -> list[dict[str, Any]]:
    """Reads a metrics file written by `MetricsLogger`.

    Args:
      path: the `.jsonl` file.
      phase: when given, only records of that phase.

    Returns:
      The records in file order, with non-finite metric values decoded back to floats. A torn
      final line (a crash in the middle of a write) is skipped with a warning.

    Raises:
      FileNotFoundError: no such file.
      ValueError: a line other than the last is not a JSON object (the message names the line).
    """
    path = Path(path)
    records, torn = _read_lines(path)
    if torn:
        warnings.warn(f"{path}: skipped a truncated final line", RuntimeWarning, stacklevel=2)
    for record in records:
        if isinstance(record.get("metrics"), Mapping):
            record["metrics"] = decode_metrics(record["metrics"])
    if phase is not None:
        records = [r for r in records if r.get("phase") == phase]
    return records


def truncate_jsonl(path: str | os.PathLike, max_step: int) -> int:
    """Drops every record with `step > max_step` (and a torn final line), atomically.

    Returns:
      How many records were dropped; 0 (and nothing written) when the file does not exist.
    """
    path = Path(path)
    if not path.exists():
        return 0
    records, torn = _read_lines(path)
    kept = [r for r in records if not (isinstance(r.get("step"), int) and r["step"] > max_step)]
    dropped = len(records) - len(kept)
    if dropped or torn:
        text = "".join(json.dumps(record, allow_nan=False) + "\n" for record in kept)
        faults.write_atomic(path, text, what="the metrics log")
    return dropped


# ---------------------------------------------------------------------------------------------
# The logger


class MetricsLogger:
    """Appends one JSON record per `log` call; optionally mirrors scalars to TensorBoard.

    Example:
        ```python
        with MetricsLogger(run_dir / "metrics.jsonl", resume_step=restored_step) as log:
            log.log(step, {"loss": loss, "reward": reward}, phase="rl")
        ```

    Args:
      path: the `.jsonl` file (parent folders are created).
      resume_step: when resuming from a checkpoint at this step, records with a larger step are
        dropped before appending. None: keep the file as it is (a torn final line is repaired)
        and append.
      overwrite: start an empty file (a fresh run in a reused folder).
      tensorboard: False (default) for none; True for `tensorboardX` event files in
        `<path's folder>/tensorboard`; or that folder.
    """

    def __init__(
        self,
        path: str | os.PathLike,
        *,
        resume_step: int | None = None,
        overwrite: bool = False,
        tensorboard: bool | str | os.PathLike = False,
    ):
        self.path = Path(path)
        if overwrite and resume_step is not None:
            raise ValueError("overwrite=True and resume_step are contradictory")
        self.dropped = 0
        with self._writing():
            self.path.parent.mkdir(parents=True, exist_ok=True)
            if overwrite:
                faults.write_atomic(self.path, "", what="the metrics log")
            elif resume_step is not None:
                self.dropped = truncate_jsonl(self.path, resume_step)
            elif self.path.exists():
                truncate_jsonl(self.path, max_step=sys.maxsize)  # only repairs a torn final line
            self._file: IO[str] | None = self.path.open("a", encoding="utf-8")
        self._tb: SummaryWriter | None = None
        if tensorboard is not False and tensorboard is not None:
            logdir = self.path.parent / "tensorboard" if tensorboard is True else Path(tensorboard)
            self._tb = SummaryWriter(logdir=str(logdir))

    def _writing(self):
        return faults.writing("the metrics log", self.path)

    @property
    def tensorboard_enabled(self) -> bool:
        """Whether scalars also go to TensorBoard event files."""
        return self._tb is not None

    def log(
        self,
        step: int,
        metrics: Mapping[str, Any],
        *,
        phase: str = "train",
        wall_time: float | None = None,
    ) -> dict[str, Any]:
        """Writes one record and flushes it.

        Args:
          step: the training iteration (a Python or numpy integer).
          metrics: scalar metrics by name: Python numbers, numpy scalars or 0-d / 1-element
            JAX arrays (fetched to the host here).
          phase: e.g. `"il"`, `"rl"`, `"il/eval"`; TensorBoard tags are `phase/name`.
          wall_time: seconds since the epoch; default now.

        Returns:
          The record as written (non-finite values encoded as strings).

        Raises:
          ValueError: a non-scalar metric, a negative / non-integer step, or a closed logger.
          TypeError: a metric that is not a number.
          WriteFault: the write failed (the records before it stay in the file).
        """
        if self._file is None:
            raise ValueError(f"MetricsLogger for {self.path} is closed")
        if isinstance(step, bool) or not isinstance(_scalar("step", step), int) or int(step) < 0:
            raise ValueError(f"step must be a non-negative integer, got {step!r}")
        values = scalar_metrics(metrics)
        wall_time = time.time() if wall_time is None else float(wall_time)
        record = {
            "step": int(step),
            "phase": str(phase),
            "wall_time": wall_time,
            "metrics": json_safe(values),
        }
        with self._writing():
            self._file.write(json.dumps(record, allow_nan=False) + "\n")
            self._file.flush()
        if self._tb is not None:
            for name, value in values.items():
                self._tb.add_scalar(
                    f"{phase}/{name}", float(value), global_step=int(step), walltime=wall_time
                )
        return record

    def flush(self) -> None:
        """Flushes the file (and TensorBoard) and asks the OS to write it to disk."""
        if self._file is not None:
            with self._writing():
                self._file.flush()
                os.fsync(self._file.fileno())
        if self._tb is not None:
            self._tb.flush()

    def close(self) -> None:
        """Flushes and closes; the files are closed even when the flush fails (`WriteFault`).
        Further `log` calls raise."""
        try:
            self.flush()
        finally:
            file, self._file = self._file, None
            tb, self._tb = self._tb, None
            if file is not None:
                with contextlib.suppress(OSError):  # the unwritten rest of a failed flush
                    file.close()
            if tb is not None:
                tb.close()

    def __enter__(self) -> MetricsLogger:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# ---------------------------------------------------------------------------------------------
# Progress bar


class Progress:
    """A `tqdm` bar for the host loop between jitted chunks, showing e.g. loss, reward, recent SR.

    Example:
        ```python
        with Progress(total=iterations, initial=start_step, desc="IL") as bar:
            for chunk in ...:
                bar.update(chunk_size, loss=loss, reward=reward, sr=sr)
        ```

    Args:
      total: the iteration count.
      desc: the bar's label.
      initial: the starting count (a resumed run).
      disable: True hides the bar; None (default) hides it when `file` is not a terminal (CI logs,
        redirected output), as `tqdm` does. Counts and postfix values are kept either way.
      file: the stream (default `sys.stderr`); `write` prints there too.
      smooth: postfix names shown as a mean over the last `window` updates ("recent SR"); others
        show their latest value.
      window: the number of updates averaged for `smooth` names.
    """

    def __init__(
        self,
        total: int | None = None,
        *,
        desc: str | None = None,
        initial: int = 0,
        disable: bool | None = None,
        file: IO[str] | None = None,
        smooth: Iterable[str] = ("sr",),
        window: int = 10,
    ):
        if window < 1:
            raise ValueError(f"window must be >= 1, got {window}")
        self._file = sys.stderr if file is None else file
        self._bar = tqdm(
            total=total,
            desc=desc,
            initial=initial,
            file=self._file,
            disable=disable,
            dynamic_ncols=True,
        )
        self.disabled: bool = self._bar.disable
        self.n = int(initial)
        self.postfix: dict[str, Any] = {}
        self._recent = {name: deque(maxlen=window) for name in smooth}

    def update(self, n: int = 1, **postfix: Any) -> None:
        """Advances by `n` and shows the given values (scalars; arrays are fetched here)."""
        self.n += int(n)
        for name, value in postfix.items():
            number = _scalar(name, value)
            if name in self._recent:
                self._recent[name].append(float(number))
                number = sum(self._recent[name]) / len(self._recent[name])
            self.postfix[name] = number
        self._bar.set_postfix(self.postfix, refresh=False)
        self._bar.update(int(n))

    def write(self, message: str) -> None:
        """Prints a line above the bar (or plainly when the bar is hidden)."""
        self._bar.write(message, file=self._file)

    def close(self) -> None:
        """Closes the bar."""
        self._bar.close()

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
