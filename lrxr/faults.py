"""Faults during a long run: a failed write as one line, SIGTERM and SIGINT as a clean stop.

Writes. A run writes checkpoints, `metrics.jsonl`, `config.json`, results and figures, every one
inside `writing(what, path)` (`write_atomic` for whole files). It turns the `OSError` of a full
disk, an unwritable folder or a file that cannot be replaced (or the errno orbax's tensorstore
reports inside a `ValueError`) into a `WriteFault` naming what was written where. The training
loop and the commands add the last complete checkpoint step and the command that resumes
(`in_run`), and a command's `exit_on_fault` prints the fault as one line and exits with status 1.
Nothing written before is damaged: whole files are replaced atomically, the metrics log is only
appended to (a torn last line is dropped on resume), and orbax names a checkpoint's folder
`<step>` only once all of it is written, so `--resume` never picks a half-written one.

Signals. Schedulers (Slurm, Kubernetes, spot machines) send SIGTERM some seconds before they
kill a job, and Ctrl-C sends SIGINT. Inside `stop_signals` the first of them is recorded in a
`StopRequest` for the training loop, which finishes the chunk in flight, saves a checkpoint at
that step and raises `Stopped`: a `SystemExit` with the conventional status 128 + the signal
(143, 130). The first signal restores the default actions, so a second one stops at once.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import shlex
import signal
import sys
import threading
from collections.abc import Iterator, Sequence
from pathlib import Path

__all__ = [
    "STOP_SIGNALS",
    "StopRequest",
    "Stopped",
    "WriteFault",
    "exit_on_fault",
    "in_run",
    "last_complete_step",
    "os_error",
    "resume_command",
    "stop_signals",
    "write_atomic",
    "write_results",
    "writing",
]

STOP_SIGNALS = (signal.SIGTERM, signal.SIGINT)
# How tensorstore (orbax's array writer) reports the errno of a failed write in its message.
_OS_ERROR_CODE = re.compile(r"os_error_code='?(\d+)")


# ---------------------------------------------------------------------------------------------
# Writes


def os_error(err: BaseException) -> OSError | None:
    """The `OSError` behind `err`: `err` itself, or one made from the errno that tensorstore
    names in a `ValueError`'s message (orbax checkpoint writes); None for anything else."""
    if isinstance(err, OSError):
        return err
    found = _OS_ERROR_CODE.search(str(err)) if isinstance(err, ValueError) else None
    if found is None:
        return None
    code = int(found.group(1))
    return OSError(code, os.strerror(code))


class WriteFault(Exception):
    """A write that failed, as one line: what, where, why, and (within a run) the last complete
    checkpoint step and the command that resumes.

    Attributes:
      what: e.g. `"the metrics log"`, `"the checkpoint of step 400"`.
      path: the file or folder being written.
      cause: the `OSError` (its `errno` says why: `errno.ENOSPC`, `errno.EACCES`, ...).
      checkpoints: the run's checkpoint folder, when known.
      last_step: the newest complete checkpoint step in it (None: none yet).
      resume: the command that continues the run, when known.
    """

    def __init__(
        self,
        what: str,
        path: str | os.PathLike,
        cause: OSError,
        *,
        checkpoints: Path | None = None,
        resume: str | None = None,
    ):
        super().__init__(what, str(path), cause)
        self.what, self.path, self.cause = what, Path(path), cause
        self.checkpoints = checkpoints
        self.last_step = last_complete_step(checkpoints) if checkpoints is not None else None
        self.resume = resume

    def in_run(self, checkpoints: Path | None, resume: str | None) -> WriteFault:
        """This fault with its run's checkpoint folder and resume command."""
        return WriteFault(self.what, self.path, self.cause, checkpoints=checkpoints, resume=resume)

    def __str__(self) -> str:
        reason = self.cause.strerror or str(self.cause)
        parts = [f"cannot write {self.what} {self.path}: {reason}"]
        if self.checkpoints is not None:
            parts.append(
                f"the last complete checkpoint is step {self.last_step} in {self.checkpoints}"
                if self.last_step is not None
                else f"no complete checkpoint in {self.checkpoints} yet"
            )
        if self.resume is not None:
            parts.append(f"resume with {self.resume}")
        return "; ".join(parts)


@contextlib.contextmanager
def writing(what: str, path: str | os.PathLike) -> Iterator[None]:
    """Within: a failed write (see `os_error`) raises a `WriteFault` naming `what` and `path`;
    other errors pass unchanged. Every write of a run goes through here."""
    try:
        yield
    except WriteFault:
        raise
    except Exception as err:
        cause = os_error(err)
        if cause is None:
            raise
        raise WriteFault(what, path, cause) from err


def write_atomic(path: str | os.PathLike, data: str | bytes, *, what: str) -> Path:
    """Writes `data` to `path` through `<path>.tmp` and `os.replace`: `path` holds its old or its
    new content, never part of one, and a failed write removes the temporary file.

    Raises:
      WriteFault: the write failed (full disk, unwritable folder, `path` cannot be replaced).
    """
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    with writing(what, path):
        try:
            with open(tmp, "wb") as f:
                f.write(data.encode("utf-8") if isinstance(data, str) else data)
                f.flush()
                os.fsync(f.fileno())
            os.replace(tmp, path)
        except BaseException:
            with contextlib.suppress(OSError):
                tmp.unlink()
            raise
    return path


def write_results(folder: str | os.PathLike, stem: str, results, table: str) -> None:
    """An experiment's results in `folder` (created if needed): `<stem>.json` (`results`, with
    numpy scalars as floats) and `<stem>.md` (`table`), each through `write_atomic`.

    Raises:
      WriteFault: the folder cannot be created or a file cannot be written.
    """
    folder = Path(folder)
    with writing("the results folder", folder):
        folder.mkdir(parents=True, exist_ok=True)
    text = json.dumps(results, indent=2, default=float)
    write_atomic(folder / f"{stem}.json", text, what="the results")
    write_atomic(folder / f"{stem}.md", table + "\n", what="the results table")


def last_complete_step(checkpoints: str | os.PathLike) -> int | None:
    """The newest complete checkpoint step in a folder of orbax step folders (orbax renames a
    step's folder to `<step>` only once it is all written); None when there is none."""
    try:
        steps = [int(p.name) for p in Path(checkpoints).iterdir() if p.name.isdigit()]
    except OSError:
        return None
    return max(steps, default=None)


@contextlib.contextmanager
def in_run(checkpoints: Path | None, resume: str | None) -> Iterator[None]:
    """Within: a `WriteFault` that does not yet name its run gets the last complete checkpoint in
    `checkpoints` and the `resume` command."""
    try:
        yield
    except WriteFault as fault:
        if fault.checkpoints is not None or fault.resume is not None:
            raise
        raise fault.in_run(checkpoints, resume) from fault.__cause__


@contextlib.contextmanager
def exit_on_fault(checkpoints: Path | None = None, resume: str | None = None) -> Iterator[None]:
    """For a command: a `WriteFault` inside ends the program with its one line on stderr
    (`<program>: error: cannot write ...`) and status 1, instead of a traceback."""
    try:
        with in_run(checkpoints, resume):
            yield
    except WriteFault as fault:
        print(f"{Path(sys.argv[0]).name}: error: {fault}", file=sys.stderr, flush=True)
        raise SystemExit(1) from None


def resume_command(
    prog: str, argv: Sequence[str], out: str | os.PathLike, *, flag: str | None = "--resume"
) -> str:
    """The command line that continues a run: `prog` and `argv` with `--out out` (in place of a
    given one) and `flag` (for a command that needs one to resume)."""
    kept: list[str] = []
    skip = False
    for arg in argv:
        if skip:
            skip = False
        elif arg == "--out":
            skip = True
        elif not arg.startswith("--out=") and arg != flag:
            kept.append(arg)
    return " ".join([prog, shlex.join([*kept, "--out", str(out), *([flag] if flag else [])])])


# ---------------------------------------------------------------------------------------------
# Signals


class StopRequest:
    """The stop signal `stop_signals` caught first (`signal`, None until one arrives)."""

    def __init__(self) -> None:
        self.signal: int | None = None


class Stopped(SystemExit):
    """A run stopped by a signal after saving its checkpoint at `step`; as a `SystemExit` its
    status is 128 + the signal number (143 for SIGTERM, 130 for SIGINT), what a shell reports
    for a process the signal ended, so schedulers read it as a preemption."""

    def __init__(self, step: int, signum: int):
        super().__init__(128 + int(signum))
        self.step = int(step)
        self.signal = signal.Signals(signum)


@contextlib.contextmanager
def stop_signals(signals: Sequence[int] = STOP_SIGNALS) -> Iterator[StopRequest]:
    """Within: the first of `signals` is recorded in the yielded `StopRequest` (the training loop
    stops at its next chunk boundary) and restores the default actions, so that a second signal
    ends the process at once; on exit the previous handlers are back. Outside the main thread,
    where Python cannot install handlers, nothing is caught."""
    request = StopRequest()
    if threading.current_thread() is not threading.main_thread():
        yield request
        return

    def record(signum, frame) -> None:
        request.signal = signum
        for s in signals:
            signal.signal(s, signal.SIG_DFL)

    previous = {s: signal.signal(s, record) for s in signals}
    try:
        yield request
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler if handler is not None else signal.SIG_DFL)
