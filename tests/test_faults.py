"""Faults: a failed write is one line naming the file, and stop signals are caught cleanly."""

from __future__ import annotations

import errno
import json
import os
import signal
import sys
from pathlib import Path

import numpy as np
import pytest

from lrxr import faults


def test_write_atomic_replaces_the_file_and_leaves_no_temporary(tmp_path):
    path = tmp_path / "results.json"
    path.write_text("old")
    assert faults.write_atomic(path, '{"sr": 0.5}', what="the results") == path
    assert path.read_text() == '{"sr": 0.5}'
    assert [p.name for p in tmp_path.iterdir()] == ["results.json"]


def test_a_file_that_cannot_be_replaced_is_a_fault_naming_it(tmp_path):
    taken = tmp_path / "metrics.json"
    taken.mkdir()  # a folder where the file goes: os.replace cannot put a file there
    with pytest.raises(faults.WriteFault) as caught:
        faults.write_atomic(taken, "{}", what="the results")
    fault = caught.value
    assert fault.cause.errno == errno.EISDIR and fault.path == taken
    assert str(fault) == f"cannot write the results {taken}: Is a directory"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["metrics.json"]  # no temporary left


def test_a_folder_that_cannot_be_written_is_a_fault_and_the_old_file_stays(tmp_path):
    """A folder that is not one (root writes anywhere, so a permission test would not fail)."""
    blocker = tmp_path / "run"
    blocker.write_text("not a folder")
    with pytest.raises(faults.WriteFault, match=r"cannot write the figure .*: Not a directory"):
        faults.write_atomic(blocker / "quickstart.png", b"png", what="the figure")
    assert blocker.read_text() == "not a folder"


def test_write_results_writes_the_json_and_the_table_in_a_new_folder(tmp_path):
    folder = tmp_path / "results" / "r2r"
    faults.write_results(folder, "r2r", {"sr": np.float32(0.5)}, "| sr |\n|---|\n| 0.5 |")
    assert json.loads((folder / "r2r.json").read_text()) == {"sr": 0.5}
    assert (folder / "r2r.md").read_text() == "| sr |\n|---|\n| 0.5 |\n"
    blocker = tmp_path / "taken"
    blocker.write_text("not a folder")
    with pytest.raises(faults.WriteFault, match=r"cannot write the results folder .*taken"):
        faults.write_results(blocker, "r2r", {}, "")
    assert blocker.read_text() == "not a folder"


def test_orbax_write_errors_give_their_errno():
    """tensorstore reports a failed checkpoint write as a ValueError with the errno inside."""
    message = "RESOURCE_EXHAUSTED: Failed to write 973103 bytes to file 14 [os_error_code='28']"
    assert faults.os_error(ValueError(message)).errno == errno.ENOSPC
    assert faults.os_error(ValueError("a bad shape")) is None
    assert faults.os_error(KeyError("os_error_code='28'")) is None


def test_a_fault_in_a_run_names_the_last_complete_step_and_how_to_resume(tmp_path, capsys):
    checkpoints = tmp_path / "checkpoints"
    for name in ("5", "10", "15.orbax-checkpoint-tmp", "corrupt"):
        (checkpoints / name).mkdir(parents=True)
    assert faults.last_complete_step(checkpoints) == 10
    assert faults.last_complete_step(tmp_path / "nothing") is None
    full = OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
    resume = "python -m experiments.quickstart --out x"
    with pytest.raises(SystemExit) as caught, faults.exit_on_fault(checkpoints, resume):
        raise faults.WriteFault("the results", tmp_path / "metrics.json", full)
    assert caught.value.code == 1
    lines = capsys.readouterr().err.splitlines()
    assert lines == [
        f"{Path(sys.argv[0]).name}: error: cannot write the results {tmp_path}/metrics.json: "
        f"No space left on device; the last complete checkpoint is step 10 in {checkpoints}; "
        "resume with python -m experiments.quickstart --out x"
    ]
    fault = faults.WriteFault("the figure", tmp_path / "a.png", full).in_run(tmp_path, None)
    assert str(fault).endswith(f"; no complete checkpoint in {tmp_path} yet")


def test_resume_command_sets_out_and_the_resume_flag_once():
    argv = ["--fast", "--out", "runs/a", "--resume", "--train.il.iterations", "20"]
    assert (
        faults.resume_command("python -m experiments.quickstart", argv, Path("runs/b c"))
        == "python -m experiments.quickstart --fast --train.il.iterations 20 --out 'runs/b c' "
        "--resume"
    )
    assert (
        faults.resume_command("python -m experiments.table3", ["--out=x"], "x", flag=None)
        == "python -m experiments.table3 --out x"
    )


def test_the_first_signal_is_recorded_and_a_second_would_stop_at_once():
    before = {s: signal.getsignal(s) for s in faults.STOP_SIGNALS}
    with faults.stop_signals() as stop:
        assert stop.signal is None
        os.kill(os.getpid(), signal.SIGTERM)
        assert stop.signal == signal.SIGTERM
        # The default actions are back: a second SIGTERM or Ctrl-C ends the process at once.
        assert all(signal.getsignal(s) == signal.SIG_DFL for s in faults.STOP_SIGNALS)
    assert {s: signal.getsignal(s) for s in faults.STOP_SIGNALS} == before


@pytest.mark.parametrize(("signum", "code"), [(signal.SIGTERM, 143), (signal.SIGINT, 130)])
def test_a_stop_exits_with_the_conventional_status(signum, code):
    stopped = faults.Stopped(40, signum)
    assert isinstance(stopped, SystemExit) and stopped.code == code
    assert (stopped.step, stopped.signal) == (40, signum)
