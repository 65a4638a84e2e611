"""Tests for lrxr.config: the tyro command line, dict round trips, the CLI error helpers."""

from __future__ import annotations

import dataclasses
import json
import math
import os
import select
import shutil
import signal
import tempfile
import warnings
from pathlib import Path
from typing import Literal

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from lrxr.config import ConfigError, cli, from_dict, to_dict, usage_error, writable_dir


@dataclasses.dataclass(frozen=True)
class ILConfig:
    iters: int = 100_000
    lr: float = 1e-4
    feedback: Literal["teacher", "sample", "mix"] = "sample"


@dataclasses.dataclass(frozen=True)
class RLConfig:
    iters: int = 20_000
    rewards: tuple[str, ...] = ("ndtw", "goal")
    entropy: float | None = None
    clip: tuple[float, float] = (-1.0, 1.0)


@dataclasses.dataclass(frozen=True)
class Config:
    seed: int = 0
    name: str = "run"
    jit: bool = True
    il: ILConfig = dataclasses.field(default_factory=ILConfig)
    rl: RLConfig = dataclasses.field(default_factory=RLConfig)
    steps: list[int] = dataclasses.field(default_factory=lambda: [1, 2])
    extra: ILConfig | None = None

    def __post_init__(self):
        if self.seed < 0:
            raise ValueError(f"seed must be >= 0, got {self.seed}")


def test_cli_parses_by_field_type_and_leaves_the_default_alone():
    base = Config()
    cfg = cli(
        Config,
        [
            "--seed",
            "3",
            "--name",
            "abc",
            "--no-jit",
            "--il.iters",
            "1000",
            "--il.lr",
            "3e-4",
            "--il.feedback",
            "mix",
            "--rl.rewards",
            "goal",
            "fidelity",
            "--rl.entropy",
            "0.01",
            "--rl.clip",
            "-2",
            "2.5",
            "--steps",
            "3",
            "4",
            "5",
            "--rl.iters",
            "1_000",
        ],
        default=base,
    )
    assert isinstance(cfg, Config) and isinstance(cfg.il, ILConfig)
    assert cfg.seed == 3 and cfg.name == "abc" and cfg.jit is False
    assert cfg.il.iters == 1000 and type(cfg.il.iters) is int
    assert cfg.il.lr == pytest.approx(3e-4) and cfg.il.feedback == "mix"
    assert cfg.rl.rewards == ("goal", "fidelity")
    assert cfg.rl.entropy == pytest.approx(0.01)
    assert cfg.rl.clip == (-2.0, 2.5) and all(type(x) is float for x in cfg.rl.clip)
    assert cfg.steps == [3, 4, 5] and cfg.rl.iters == 1000
    assert base == Config()  # untouched
    assert cli(Config, [], default=base) == base


def test_cli_special_values():
    cfg = cli(
        Config,
        ["--rl.entropy", "None", "--il.lr", "inf", "--seed", "3", "--seed", "4"],
        default=Config(rl=RLConfig(entropy=0.1)),
    )
    assert cfg.rl.entropy is None and math.isinf(cfg.il.lr)
    assert cfg.seed == 4  # later wins
    assert cli(Config, ["--name", ""]).name == ""
    assert cli(Config, ["--rl.rewards"]).rl.rewards == ()


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--il.iter", "3"], "--il.iter"),
        (["--nope", "3"], "--nope"),
        (["--seed", "abc"], "--seed"),
        (["--seed", "1.5"], "--seed"),
        (["--il.feedback", "student"], "'teacher', 'sample', 'mix'"),
        (["--il.lr", "fast"], "--il.lr"),
        (["--rl.clip", "1", "2", "3"], "3"),
        (["--seed", "-1"], "seed must be >= 0"),
    ],
)
def test_cli_errors_name_the_option_and_exit_2(argv, message, capsys):
    with pytest.raises(SystemExit) as info:
        cli(Config, argv)
    assert info.value.code == 2
    err = " ".join(capsys.readouterr().err.replace("│", " ").split())  # tyro wraps in a box
    assert message in err


def test_cli_help_lists_every_key_with_its_type_and_default(capsys):
    with pytest.raises(SystemExit) as info:
        cli(Config, ["--help"], default=Config(seed=7))
    assert info.value.code == 0
    out = capsys.readouterr().out
    for text in (
        "--seed INT",
        "(default: 7)",
        "--il.iters INT",
        "--rl.entropy {None}|FLOAT",
        "--il.feedback {teacher,sample,mix}",
        "--rl.rewards [STR [STR ...]]",
        "--no-jit",
    ):
        assert text in out, text


configs = st.builds(
    Config,
    seed=st.integers(0, 2**40),
    name=st.text(max_size=8),
    jit=st.booleans(),
    il=st.builds(
        ILConfig,
        iters=st.integers(0, 10**9),
        lr=st.floats(allow_nan=False) | st.just(math.inf),
        feedback=st.sampled_from(["teacher", "sample", "mix"]),
    ),
    rl=st.builds(
        RLConfig,
        rewards=st.lists(st.text(max_size=4), max_size=3).map(tuple),
        entropy=st.none() | st.floats(-1, 1),
        clip=st.tuples(st.floats(-5, 0), st.floats(0, 5)),
    ),
    steps=st.lists(st.integers(-5, 5), max_size=3),
    extra=st.none() | st.builds(ILConfig, iters=st.integers(0, 5)),
)


@settings(max_examples=40, deadline=None)
@given(configs)
def test_to_dict_from_dict_round_trip_through_json(cfg):
    data = json.loads(json.dumps(to_dict(cfg)))
    assert data == to_dict(cfg) and data["rl"]["clip"] == list(cfg.rl.clip)
    back = from_dict(Config, data)
    assert back == cfg
    assert type(back.rl.rewards) is tuple and type(back.steps) is list


def test_from_dict_defaults_and_errors():
    assert from_dict(Config, {}) == Config()
    assert from_dict(Config, {"il": {"iters": 5}}).il == ILConfig(iters=5)
    assert math.isnan(from_dict(Config, {"il": {"lr": "nan"}}).il.lr)  # as json_safe writes it
    assert from_dict(Config, {"il": {"lr": 2}}).il.lr == 2.0
    assert from_dict(Config, {"extra": {"iters": 3}}).extra == ILConfig(iters=3)
    assert from_dict(Config, {"extra": None}).extra is None
    with pytest.raises(ConfigError, match="unknown config key 'il.iter'; ILConfig has"):
        from_dict(Config, {"il": {"iter": 5}})
    with pytest.raises(ConfigError, match="unknown config key 'zzz'"):
        from_dict(Config, {"zzz": 1})
    with pytest.raises(ConfigError, match="seed: expected int, got 'a'"):
        from_dict(Config, {"seed": "a"})
    with pytest.raises(ConfigError, match="seed: expected int, got True"):
        from_dict(Config, {"seed": True})
    with pytest.raises(ConfigError, match=r"rl.rewards\[1\]: expected str, got 2"):
        from_dict(Config, {"rl": {"rewards": ["a", 2]}})
    with pytest.raises(ConfigError, match="rl.clip: expected 2 elements, got 3"):
        from_dict(Config, {"rl": {"clip": [1, 2, 3]}})
    with pytest.raises(ConfigError, match=r"il.feedback: expected Literal\['teacher', 'sample'"):
        from_dict(Config, {"il": {"feedback": "x"}})
    with pytest.raises(ConfigError, match="il: expected a mapping, got 3"):
        from_dict(Config, {"il": 3})
    with pytest.raises(ConfigError, match="Config: seed must be >= 0"):
        from_dict(Config, {"seed": -1})


def test_writable_dir(tmp_path):
    assert writable_dir(tmp_path / "a" / "b") == tmp_path / "a" / "b"
    assert (tmp_path / "a" / "b").is_dir()
    (tmp_path / "file").write_text("x")
    with pytest.raises(ConfigError, match=f"cannot create the folder {tmp_path / 'file'}"):
        writable_dir(tmp_path / "file")
    with pytest.raises(ConfigError, match="cannot create the folder .*file/sub: Not a directory"):
        writable_dir(tmp_path / "file" / "sub")


NOBODY = 65534
"""The unprivileged uid (and gid) a root test process drops to, so that folder modes apply."""

CHILD_TIMEOUT_S = 30


def _config_error_without_root(function, *args) -> str | None:
    """The `ConfigError` message of `function(*args)` (None if it returns), run where a folder's
    mode is obeyed: here when this process is not root, else in a forked child that first
    drops to uid `NOBODY` (root writes in read-only folders, and CI runs as root)."""
    if os.geteuid() != 0:
        try:
            function(*args)
        except ConfigError as err:
            return str(err)
        return None
    read, write = os.pipe()
    # Python warns that a fork beside JAX's threads may deadlock: the child only calls
    # `function` (os and pathlib calls) and `os._exit`, never JAX, and is killed if it hangs.
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        pid = os.fork()
    if pid == 0:  # the child: report through the pipe, never return into pytest
        try:
            os.close(read)
            os.setgid(NOBODY)
            os.setuid(NOBODY)
            try:
                function(*args)
                report = "returned"
            except ConfigError as err:
                report = f"error:{err}"
            os.write(write, report.encode())
        finally:
            os._exit(0)
    os.close(write)
    ready, _, _ = select.select([read], [], [], CHILD_TIMEOUT_S)
    if not ready:
        os.kill(pid, signal.SIGKILL)
    with os.fdopen(read) as pipe:
        report = pipe.read() if ready else ""
    os.waitpid(pid, 0)
    assert report, f"the unprivileged child reported nothing in {CHILD_TIMEOUT_S} s"
    return None if report == "returned" else report.removeprefix("error:")


@pytest.fixture
def reachable_dir():
    """A fresh folder every uid can reach (pytest's own tmp folders are their owner's only)."""
    base = Path(tempfile.mkdtemp(prefix="lrxr-test-modes-"))
    base.chmod(0o755)
    yield base
    for folder in base.rglob("*"):
        if folder.is_dir():
            folder.chmod(0o755)
    shutil.rmtree(base)


def test_writable_dir_read_only_folder_and_parent(reachable_dir):
    base = reachable_dir
    locked = base / "locked"
    locked.mkdir(mode=0o555)
    # Created but not writable, and not creatable inside.
    message = _config_error_without_root(writable_dir, locked)
    assert message == f"cannot write in the folder {locked}: permission denied"
    message = _config_error_without_root(writable_dir, locked / "run")
    assert message == f"cannot create the folder {locked / 'run'}: Permission denied"
    # A writable folder passes in the same conditions: what fails above is the mode.
    open_folder = base / "open"
    open_folder.mkdir(mode=0o777)
    open_folder.chmod(0o777)
    assert _config_error_without_root(writable_dir, open_folder / "run") is None


def test_usage_error_is_one_line_with_status_2(capsys, monkeypatch):
    monkeypatch.setattr("sys.argv", [str(Path("x") / "prog.py")])
    with pytest.raises(SystemExit) as info:
        usage_error("--out: cannot create the folder /nope")
    assert info.value.code == 2
    assert capsys.readouterr().err == "prog.py: error: --out: cannot create the folder /nope\n"
