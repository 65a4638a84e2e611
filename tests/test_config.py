"""Tests for lrxr.config: typed overrides, dict round trips, the --set command line."""

from __future__ import annotations

import dataclasses
import json
import math
from typing import Literal

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from lrxr.config import (
    ConfigError,
    add_cli,
    describe,
    flatten,
    from_dict,
    override,
    parse_cli,
    parse_value,
    replace_path,
    to_dict,
)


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
    weights: dict[str, float] = dataclasses.field(default_factory=lambda: {"sub": 1.0})
    steps: list[int] = dataclasses.field(default_factory=lambda: [1, 2])
    extra: ILConfig | None = None

    def __post_init__(self):
        if self.seed < 0:
            raise ValueError(f"seed must be >= 0, got {self.seed}")


def test_override_parses_by_field_type_and_leaves_original_alone():
    base = Config()
    cfg = override(base, ["seed=3", "name=abc", "jit=false", "il.iters=1e3", "il.lr=3e-4",
                          "il.feedback=mix", "rl.rewards=goal,fidelity", "rl.entropy=0.01",
                          "rl.clip=(-2, 2.5)", 'weights={"sub": 0.5, "complete": 2}',
                          "steps=[3,4,5]", "rl.iters=1_000"])
    assert isinstance(cfg, Config) and isinstance(cfg.il, ILConfig)
    assert cfg.seed == 3 and cfg.name == "abc" and cfg.jit is False
    assert cfg.il.iters == 1000 and type(cfg.il.iters) is int
    assert cfg.il.lr == pytest.approx(3e-4) and cfg.il.feedback == "mix"
    assert cfg.rl.rewards == ("goal", "fidelity")
    assert cfg.rl.entropy == pytest.approx(0.01)
    assert cfg.rl.clip == (-2.0, 2.5) and all(type(x) is float for x in cfg.rl.clip)
    assert cfg.weights == {"sub": 0.5, "complete": 2.0}
    assert cfg.steps == [3, 4, 5] and cfg.rl.iters == 1000
    assert base == Config()  # untouched


def test_override_special_values():
    cfg = override(Config(rl=RLConfig(entropy=0.1)), ["rl.entropy=None", "rl.rewards=()"])
    assert cfg.rl.entropy is None and cfg.rl.rewards == ()
    cfg = override(Config(), ['rl.rewards=["a,b", "c"]', "il.lr=inf", "jit=YES"])
    assert cfg.rl.rewards == ("a,b", "c") and math.isinf(cfg.il.lr) and cfg.jit is True
    assert override(Config(), ["name= spaced "]).name == "spaced"
    assert override(Config(), ["name="]).name == ""
    assert override(Config(), ["extra=none"]).extra is None
    assert override(Config(), ["extra.iters=3"]).extra == ILConfig(iters=3)  # None -> defaults
    assert override(Config(), ["seed=3", "seed=4"]).seed == 4  # later wins


@pytest.mark.parametrize(
    ("assignment", "message"),
    [
        ("il.iter=3", "unknown config key 'il.iter'; did you mean 'il.iters'"),
        ("nope=3", "unknown config key 'nope'"),
        ("seed", "expected key=value"),
        ("seed=abc", "bad value 'abc' for seed (int)"),
        ("seed=1.5", "bad value '1.5' for seed (int)"),
        ("jit=maybe", "expected a boolean"),
        ("il.feedback=student", "expected one of ['teacher', 'sample', 'mix']"),
        ("il.lr=fast", "bad value 'fast' for il.lr (float)"),
        ("rl.clip=1,2,3", "expected 2 comma-separated elements, got 3"),
        ("weights=[1]", "expected a mapping"),
        ("weights={bad json", "expected a JSON object"),
        ("il=3", "'il' is a section"),
        ("seed.x=1", "'seed' is a value, not a section"),
        ("seed=-1", "rejected by the config: seed must be >= 0"),
        ("il..iters=1", "malformed config key"),
    ],
)
def test_override_errors_name_the_key_or_value(assignment, message):
    with pytest.raises(ConfigError) as info:
        override(Config(), [assignment])
    assert message in str(info.value)


def test_override_rejects_a_bare_string():
    with pytest.raises(ConfigError, match="list of 'key=value'"):
        override(Config(), "seed=1")


def test_parse_value_direct():
    assert parse_value(tuple[int, ...], "1, 2,3") == (1, 2, 3)
    assert parse_value(int | None, "null") is None
    assert parse_value(int | str, "x") == "x"
    assert parse_value(int | str, "7") == 7
    assert parse_value(Literal[1, 2], "2") == 2
    assert parse_value(int, "0x10") == 16
    with pytest.raises(ConfigError, match="for k"):
        parse_value(Literal[1, 2], "3", key="k")


def test_flatten_and_describe():
    flat = flatten(Config())
    assert list(flat)[:6] == ["seed", "name", "jit", "il.iters", "il.lr", "il.feedback"]
    assert flat["rl.rewards"] == ("ndtw", "goal") and flat["extra"] is None
    text = describe(Config())
    assert "il.iters: int = 100000" in text
    assert "rl.rewards: tuple[str, ...] = ndtw,goal" in text
    assert "il.feedback: Literal['teacher', 'sample', 'mix'] = sample" in text


def _as_cli_text(value):
    if isinstance(value, tuple | list):
        return "[" + ",".join(json.dumps(v) for v in value) + "]"
    if isinstance(value, dict):
        return json.dumps(value)
    return str(value)


def test_every_default_value_survives_format_and_parse():
    cfg = Config(extra=ILConfig(iters=7))
    assignments = [f"{k}={_as_cli_text(v)}" for k, v in flatten(cfg).items()]
    assert override(Config(), assignments) == cfg


configs = st.builds(
    Config,
    seed=st.integers(0, 2**40),
    name=st.text(max_size=8),
    jit=st.booleans(),
    il=st.builds(ILConfig, iters=st.integers(0, 10**9),
                 lr=st.floats(allow_nan=False) | st.just(math.inf),
                 feedback=st.sampled_from(["teacher", "sample", "mix"])),
    rl=st.builds(RLConfig, rewards=st.lists(st.text(max_size=4), max_size=3).map(tuple),
                 entropy=st.none() | st.floats(-1, 1),
                 clip=st.tuples(st.floats(-5, 0), st.floats(0, 5))),
    weights=st.dictionaries(st.text(max_size=4), st.floats(0, 10), max_size=3),
    steps=st.lists(st.integers(-5, 5), max_size=3),
    extra=st.none() | st.builds(ILConfig, iters=st.integers(0, 5)),
)


@settings(max_examples=40, deadline=None)
@given(configs)
def test_to_dict_from_dict_round_trip_through_json(cfg):
    data = json.loads(json.dumps(to_dict(cfg)))
    back = from_dict(Config, data)
    assert back == cfg
    assert type(back.rl.rewards) is tuple and type(back.steps) is list


def test_from_dict_defaults_and_errors():
    assert from_dict(Config, {}) == Config()
    assert from_dict(Config, {"il": {"iters": 5}}).il == ILConfig(iters=5)
    assert from_dict(Config, {"il": {"lr": "nan"}}).il.lr != from_dict(Config, {}).il.lr
    with pytest.raises(ConfigError, match="unknown config key 'il.iter'"):
        from_dict(Config, {"il": {"iter": 5}})
    assert from_dict(Config, {"il": {"iter": 5}, "zzz": 1}, strict=False) == Config()
    with pytest.raises(ConfigError, match="seed: expected an int, got 'a'"):
        from_dict(Config, {"seed": "a"})
    with pytest.raises(ConfigError, match="seed: expected an int, got the bool"):
        from_dict(Config, {"seed": True})
    with pytest.raises(ConfigError, match=r"rl.rewards\[1\]: expected a str"):
        from_dict(Config, {"rl": {"rewards": ["a", 2]}})
    with pytest.raises(ConfigError, match="il.feedback: 'x' is not one of"):
        from_dict(Config, {"il": {"feedback": "x"}})
    with pytest.raises(ConfigError, match="il: expected a ILConfig section"):
        from_dict(Config, {"il": 3})
    with pytest.raises(ConfigError, match="dataclass type"):
        from_dict(Config(), {})


def test_replace_path_type_checks():
    cfg = replace_path(Config(), "rl.rewards", ["a"])
    assert cfg.rl.rewards == ("a",)
    with pytest.raises(ConfigError, match="il.iters: expected an int"):
        replace_path(Config(), "il.iters", "10")


def test_parse_cli_set_scheme(capsys):
    argv = ["--set", "il.iters=10", "rl.iters=5", "--set", "il.iters=11", "name=x=y"]
    cfg = parse_cli(argv, Config())
    assert cfg.il.iters == 11 and cfg.rl.iters == 5 and cfg.name == "x=y"
    assert parse_cli([], Config()) == Config()
    with pytest.raises(SystemExit):
        parse_cli(["--set", "il.iters=ten"], Config())
    assert "bad value 'ten' for il.iters (int)" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        parse_cli(["--help"], Config())
    assert "rl.entropy: float | None = None" in capsys.readouterr().out


def test_add_cli_with_other_options():
    import argparse

    parser = argparse.ArgumentParser()
    parser.add_argument("--out", default="o")
    add_cli(parser, Config())
    args = parser.parse_args(["--out", "d", "--set", "seed=2"])
    assert args.out == "d" and override(Config(), args.overrides).seed == 2
