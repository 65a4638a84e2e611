"""Training logs: JSON Lines metrics, optional TensorBoard, a tqdm progress bar, summary tables.

Named ``metrics_log`` rather than ``logging`` so that ``import logging`` inside the package and in
user scripts always means the standard library.

The metrics file is the run's record: one JSON object per line and per log call,

    {"step": 1200, "phase": "il", "wall_time": 1718000000.1, "metrics": {"loss": 1.9, "sr": 0.4}}

written in append mode and flushed after every record, so a run that crashes keeps everything
logged so far. Resuming from a checkpoint at step ``s`` passes ``resume_step=s``: records with
``step > s`` (logged after that checkpoint, and about to be logged again) are dropped first, so the
file reads as one uninterrupted run. Non-finite metric values are written as the strings
``"nan"``, ``"inf"`` and ``"-inf"`` (strict JSON that ``jq`` and other readers accept) and
:func:`read_jsonl` turns them back into floats.
"""

from __future__ import annotations

import json
import math
import os
import sys
import time
import warnings
from collections import deque
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import IO, Any

__all__ = [
    "MetricsLogger",
    "Progress",
    "decode_metrics",
    "format_table",
    "json_safe",
    "read_jsonl",
    "truncate_jsonl",
]

_NON_FINITE_TEXT = {"nan": math.nan, "inf": math.inf, "-inf": -math.inf}
_TENSORBOARD_WARNED = False


# ---------------------------------------------------------------------------------------------
# JSON helpers


def _float_text(value: float) -> float | str:
    if math.isnan(value):
        return "nan"
    if math.isinf(value):
        return "inf" if value > 0 else "-inf"
    return value


def json_safe(obj: Any) -> Any:
    """Converts ``obj`` to strict-JSON types.

    Numpy and JAX scalars and arrays become Python numbers and (nested) lists, tuples become
    lists, mapping keys become strings, and non-finite floats become ``"nan"``, ``"inf"`` or
    ``"-inf"``. Dataclasses are not converted here (use :func:`lrxr.config.to_dict` first).

    Raises:
      TypeError: an object with no JSON form (the message names its type).
    """
    if obj is None or isinstance(obj, bool | str):
        return obj
    if isinstance(obj, int):
        return int(obj)
    if isinstance(obj, float):
        return _float_text(obj)
    if isinstance(obj, Mapping):
        return {str(k): json_safe(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [json_safe(v) for v in obj]
    if hasattr(obj, "dtype") and hasattr(obj, "tolist"):  # numpy / jax arrays and scalars
        return json_safe(obj.tolist())
    if hasattr(obj, "item") and hasattr(obj, "dtype"):
        return json_safe(obj.item())
    raise TypeError(f"cannot write a {type(obj).__name__} as JSON: {obj!r}")


def _scalar(name: str, value: Any) -> float | int | bool:
    """A metric value as a Python number; rejects arrays with more than one element."""
    if isinstance(value, bool | int | float):
        return value
    shape = getattr(value, "shape", None)
    if shape is not None:
        if tuple(shape) not in ((), (1,)):
            raise ValueError(f"metric {name!r} must be a scalar, got an array of shape "
                             f"{tuple(shape)}")
        item = value.reshape(()).item() if hasattr(value, "reshape") else value.item()
        if isinstance(item, bool | int | float):
            return item
    raise TypeError(f"metric {name!r} must be a number, got {type(value).__name__}: {value!r}")


def decode_metrics(metrics: Mapping[str, Any]) -> dict[str, Any]:
    """Inverse of the non-finite encoding: ``"nan"``, ``"inf"``, ``"-inf"`` back to floats."""
    return {k: _NON_FINITE_TEXT.get(v, v) if isinstance(v, str) else v for k, v in metrics.items()}


# ---------------------------------------------------------------------------------------------
# Reading and truncating


def _read_lines(path: Path) -> tuple[list[dict[str, Any]], bool]:
    """Parsed records of a JSONL file and whether a torn final line was dropped."""
    text = path.read_text(encoding="utf-8")
    lines = text.split("\n")
    records: list[dict[str, Any]] = []
    torn = False
    for number, line in enumerate(lines, start=1):
        if not line.strip():
            continue
        try:
            record = json.loads(line)
        except json.JSONDecodeError as err:
            if number == len(lines):  # the last line has no newline: a write cut by a crash
                torn = True
                continue
            raise ValueError(f"{path}:{number}: not a JSON record ({err})") from err
        if not isinstance(record, dict):
            raise ValueError(
                f"{path}:{number}: expected a JSON object, got {type(record).__name__}")
        records.append(record)
    return records, torn


def read_jsonl(path: str | os.PathLike, *, phase: str | None = None) -> list[dict[str, Any]]:
    """Reads a metrics file written by :class:`MetricsLogger`.

    Args:
      path: the ``.jsonl`` file.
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
    """Drops every record with ``step > max_step`` (and a torn final line), atomically.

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
        tmp = path.with_name(path.name + ".tmp")
        with tmp.open("w", encoding="utf-8") as f:
            for record in kept:
                f.write(json.dumps(record, allow_nan=False) + "\n")
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    return dropped


# ---------------------------------------------------------------------------------------------
# TensorBoard


class _TensorBoard:
    """Scalar writer over tensorboardX, or tensorboard's own event writer (no TensorFlow)."""

    def __init__(self, logdir: Path):
        logdir.mkdir(parents=True, exist_ok=True)
        self._tbx = None
        self._writer = None
        try:
            from tensorboardX import SummaryWriter
        except ImportError:
            from tensorboard.compat.proto import event_pb2, summary_pb2
            from tensorboard.summary.writer.event_file_writer import EventFileWriter

            self._event_pb2, self._summary_pb2 = event_pb2, summary_pb2
            self._writer = EventFileWriter(str(logdir))
        else:
            self._tbx = SummaryWriter(logdir=str(logdir))

    def scalars(self, step: int, wall_time: float, values: Mapping[str, float]) -> None:
        if self._tbx is not None:
            for tag, value in values.items():
                self._tbx.add_scalar(tag, value, global_step=step, walltime=wall_time)
            return
        summary = self._summary_pb2.Summary(value=[
            self._summary_pb2.Summary.Value(tag=tag, simple_value=value)
            for tag, value in values.items()])
        self._writer.add_event(self._event_pb2.Event(wall_time=wall_time, step=step,
                                                     summary=summary))

    def flush(self) -> None:
        (self._tbx or self._writer).flush()

    def close(self) -> None:
        (self._tbx or self._writer).close()


def _tensorboard_available() -> bool:
    import importlib.util

    return any(importlib.util.find_spec(name) is not None for name in ("tensorboardX",
                                                                      "tensorboard"))


# ---------------------------------------------------------------------------------------------
# The logger


class MetricsLogger:
    """Appends one JSON record per :meth:`log` call; optionally mirrors scalars to TensorBoard.

    Example::

        with MetricsLogger(run_dir / "metrics.jsonl", resume_step=restored_step) as log:
            log.log(step, {"loss": loss, "reward": reward}, phase="rl")

    Args:
      path: the ``.jsonl`` file (parent folders are created).
      resume_step: when resuming from a checkpoint at this step, records with a larger step are
        dropped before appending. ``None``: keep the file as it is and append.
      overwrite: start an empty file (a fresh run in a reused folder).
      tensorboard: ``False`` (default) for none; ``True`` for event files in
        ``<path's folder>/tensorboard``; or a folder. Needs ``tensorboardX`` or ``tensorboard``;
        without either, a one-time warning is given and only the JSON file is written.
    """

    def __init__(self, path: str | os.PathLike, *, resume_step: int | None = None,
                 overwrite: bool = False, tensorboard: bool | str | os.PathLike = False):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        if overwrite and resume_step is not None:
            raise ValueError("overwrite=True and resume_step are contradictory")
        self.dropped = 0
        if overwrite:
            self.path.write_text("", encoding="utf-8")
        elif resume_step is not None:
            self.dropped = truncate_jsonl(self.path, resume_step)
        elif self.path.exists():
            truncate_jsonl(self.path, max_step=sys.maxsize)  # only repairs a torn final line
        self._file: IO[str] | None = self.path.open("a", encoding="utf-8")
        self._tb: _TensorBoard | None = None
        if tensorboard is not False and tensorboard is not None:
            logdir = (self.path.parent / "tensorboard" if tensorboard is True
                      else Path(tensorboard))
            if _tensorboard_available():
                self._tb = _TensorBoard(logdir)
            else:
                _warn_no_tensorboard()

    @property
    def tensorboard_enabled(self) -> bool:
        """Whether scalars also go to TensorBoard event files."""
        return self._tb is not None

    def log(self, step: int, metrics: Mapping[str, Any], *, phase: str = "train",
            wall_time: float | None = None) -> dict[str, Any]:
        """Writes one record and flushes it.

        Args:
          step: the training iteration (a Python or numpy integer).
          metrics: scalar metrics by name: Python numbers, numpy scalars or 0-d / 1-element
            JAX arrays (fetched to the host here).
          phase: e.g. ``"il"``, ``"rl"``, ``"val_seen"``; TensorBoard tags are ``phase/name``.
          wall_time: seconds since the epoch; default now.

        Returns:
          The record as written (non-finite values encoded as strings).

        Raises:
          ValueError: a non-scalar metric, or a negative / non-integer step.
          TypeError: a metric that is not a number.
        """
        if self._file is None:
            raise ValueError(f"MetricsLogger for {self.path} is closed")
        if isinstance(step, bool) or not isinstance(_scalar("step", step), int) or int(step) < 0:
            raise ValueError(f"step must be a non-negative integer, got {step!r}")
        values = {str(name): _scalar(str(name), value) for name, value in metrics.items()}
        wall_time = time.time() if wall_time is None else float(wall_time)
        record = {"step": int(step), "phase": str(phase), "wall_time": wall_time,
                  "metrics": json_safe(values)}
        self._file.write(json.dumps(record, allow_nan=False) + "\n")
        self._file.flush()
        if self._tb is not None:
            self._tb.scalars(int(step), wall_time, {f"{phase}/{k}": float(v)
                                                   for k, v in values.items()})
        return record

    def flush(self) -> None:
        """Flushes the file (and TensorBoard) and asks the OS to write it to disk."""
        if self._file is not None:
            self._file.flush()
            os.fsync(self._file.fileno())
        if self._tb is not None:
            self._tb.flush()

    def close(self) -> None:
        """Flushes and closes; further :meth:`log` calls raise."""
        if self._file is not None:
            self.flush()
            self._file.close()
            self._file = None
        if self._tb is not None:
            self._tb.close()
            self._tb = None

    def __enter__(self) -> MetricsLogger:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _warn_no_tensorboard() -> None:
    global _TENSORBOARD_WARNED
    if not _TENSORBOARD_WARNED:
        _TENSORBOARD_WARNED = True
        warnings.warn("TensorBoard logging was requested but neither tensorboardX nor tensorboard "
                      "is installed (pip install tensorboardX); writing JSON Lines only",
                      RuntimeWarning, stacklevel=3)


# ---------------------------------------------------------------------------------------------
# Progress bar


def _postfix_text(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:.4g}"
    return str(value)


class Progress:
    """A tqdm bar for the host loop between jitted chunks, showing e.g. loss, reward, recent SR.

    Example::

        with Progress(total=config.il_iterations, initial=start_step, desc="IL") as bar:
            for chunk in ...:
                bar.update(chunk_size, loss=loss, reward=reward, sr=sr)

    Args:
      total: the iteration count of the phase.
      desc: the bar's label.
      initial: the starting count (a resumed run).
      disable: ``True`` hides the bar; ``None`` (default) hides it when ``file`` is not a terminal
        (CI logs, redirected output). Counts and postfix values are kept either way.
      file: the stream (default ``sys.stderr``).
      smooth: postfix names shown as a mean over the last ``window`` updates ("recent SR");
        others show their latest value.
      window: the number of updates averaged for ``smooth`` names.
    """

    def __init__(self, total: int | None = None, *, desc: str | None = None, initial: int = 0,
                 disable: bool | None = None, file: IO[str] | None = None,
                 smooth: Iterable[str] = ("sr",), window: int = 10):
        from tqdm.auto import tqdm

        if window < 1:
            raise ValueError(f"window must be >= 1, got {window}")
        stream = sys.stderr if file is None else file
        if disable is None:
            isatty = getattr(stream, "isatty", None)
            disable = not (callable(isatty) and isatty())
        self.disabled = bool(disable)
        self.n = int(initial)
        self.total = total
        self.postfix: dict[str, Any] = {}
        self._smooth = frozenset(smooth)
        self._history: dict[str, deque[float]] = {}
        self._window = window
        self._bar = tqdm(total=total, desc=desc, initial=initial, file=stream,
                         disable=self.disabled, dynamic_ncols=True)

    def update(self, n: int = 1, **postfix: Any) -> None:
        """Advances by ``n`` and shows the given values (scalars; arrays are fetched here)."""
        self.n += int(n)
        for name, value in postfix.items():
            number = _scalar(name, value)
            if name in self._smooth:
                history = self._history.setdefault(name, deque(maxlen=self._window))
                history.append(float(number))
                number = sum(history) / len(history)
            self.postfix[name] = number
        if not self.disabled:
            self._bar.set_postfix({k: _postfix_text(v) for k, v in self.postfix.items()},
                                  refresh=False)
        self._bar.update(int(n))

    def write(self, message: str) -> None:
        """Prints a line above the bar (or plainly when the bar is hidden)."""
        if self.disabled:
            print(message, file=sys.stderr)
        else:
            self._bar.write(message)

    def close(self) -> None:
        self._bar.close()

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# ---------------------------------------------------------------------------------------------
# Tables


def _cell(value: Any, float_format: str) -> tuple[str, bool]:
    """Cell text and whether it is numeric (right-aligned)."""
    if value is None:
        return "-", False
    if isinstance(value, bool):
        return str(value), False
    if isinstance(value, int):
        return str(value), True
    if isinstance(value, float):
        if math.isnan(value):
            return "nan", True
        return format(value, float_format), True
    if hasattr(value, "dtype") and getattr(value, "shape", None) == ():
        return _cell(value.item(), float_format)
    return str(value), False


def format_table(rows: Sequence[Mapping[str, Any]], columns: Sequence[str] | None = None, *,
                 headers: Mapping[str, str] | None = None, float_format: str = ".3f",
                 title: str | None = None) -> str:
    """Renders rows as an aligned plain-text table (numbers right-aligned, text left-aligned).

    Example::

        >>> print(format_table([{"split": "val_seen", "SR": 0.5123}], ["split", "SR"]))
        split    |    SR
        ---------+------
        val_seen | 0.512

    Args:
      rows: one mapping per row; a missing key shows as ``-``.
      columns: the keys to show, in order; default: every key, in first-seen order.
      headers: display names for some columns (default: the key).
      float_format: a ``format`` spec for floats (ints print as they are).
      title: an optional line above the table.

    Returns:
      The table as one string without a trailing newline.
    """
    if columns is None:
        seen: dict[str, None] = {}
        for row in rows:
            seen.update(dict.fromkeys(row))
        columns = list(seen)
    columns = list(columns)
    if not columns:
        raise ValueError("format_table needs at least one column")
    headers = dict(headers or {})
    names = [headers.get(c, str(c)) for c in columns]
    cells = [[_cell(row.get(c), float_format) for c in columns] for row in rows]
    widths = [max([len(n)] + [len(r[i][0]) for r in cells]) for i, n in enumerate(names)]
    numeric = [bool(cells) and all(r[i][1] or r[i][0] == "-" for r in cells)
               for i in range(len(columns))]

    def line(texts: Sequence[str]) -> str:
        parts = [t.rjust(w) if num else t.ljust(w)
                 for t, w, num in zip(texts, widths, numeric, strict=True)]
        return " | ".join(parts).rstrip()

    out = [] if title is None else [title]
    out.append(line(names))
    out.append("-+-".join("-" * w for w in widths))
    out.extend(line([text for text, _ in r]) for r in cells)
    return "\n".join(out)
