"""Configs at the edge: a `tyro` command line over the frozen dataclasses, `config.json` back.

`cli` turns a nested config into flags (`--train.il.iterations 2000 --policy.hidden 256`) with
a typed `--help`; `to_dict` is what `config.json` holds and `from_dict` reads it back. A field
made with `added_field` (an option added after results were recorded) is left out of `to_dict`
while it holds its default, so a config that does not use it writes exactly the dictionary it
wrote before the field existed, and runs and results recorded then still compare equal.
"""

import contextlib
import copy
import dataclasses
import json
import os
import sys
import types
import typing
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, Literal, NoReturn, TypeVar

import tyro

__all__ = [
    "ConfigError",
    "added_field",
    "cli",
    "config_dict",
    "from_dict",
    "to_dict",
    "usage_error",
    "writable_dir",
]

T = TypeVar("T")

_OMIT_DEFAULT = "lrxr.omit_default"


def added_field(default: Any) -> Any:
    """A dataclass field with an immutable `default` that `to_dict` / `config_dict` leave
    out while it holds that default (see the module docstring)."""
    return dataclasses.field(default=default, metadata={_OMIT_DEFAULT: True})


def config_dict(config: Any) -> Any:
    """`dataclasses.asdict(config)` without the `added_field`s at their defaults (other values
    are copied as `asdict` copies them)."""
    if dataclasses.is_dataclass(config) and not isinstance(config, type):
        out = {}
        for field in dataclasses.fields(config):
            value = getattr(config, field.name)
            if field.metadata.get(_OMIT_DEFAULT) and value == field.default:
                continue
            out[field.name] = config_dict(value)
        return out
    if isinstance(config, tuple) and hasattr(config, "_fields"):  # a NamedTuple
        return type(config)(*(config_dict(v) for v in config))
    if isinstance(config, list | tuple):
        return type(config)(config_dict(v) for v in config)
    if isinstance(config, dict):
        return type(config)((config_dict(k), config_dict(v)) for k, v in config.items())
    return copy.deepcopy(config)


class ConfigError(ValueError):
    """A config key does not exist, or a value does not fit its field."""


def cli(cls: type[T], args: Sequence[str] | None = None, **options: Any) -> T:
    """`--section.field VALUE` flags (`None`: `sys.argv[1:]`) into a `cls` by `tyro.cli`, with its
    `options` (`default`, `description`); tyro names the option at fault and exits with status 2
    on a bad flag or value, a `Literal` outside its choices, a `__post_init__` ValueError."""
    return tyro.cli(cls, args=args, **options)


def usage_error(message: str) -> NoReturn:
    """Prints `<program>: error: message` on stderr and exits with status 2, as argparse does."""
    print(f"{Path(sys.argv[0]).name}: error: {message}", file=sys.stderr)
    raise SystemExit(2)


def writable_dir(path: Path) -> Path:
    """`path`, created if needed; a `ConfigError` naming it when it cannot be created or written."""
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise ConfigError(f"cannot create the folder {path}: {err.strerror or err}") from None
    if not os.access(path, os.W_OK | os.X_OK):
        raise ConfigError(f"cannot write in the folder {path}: permission denied")
    return path


def to_dict(config: Any) -> dict[str, Any]:
    """`config_dict(config)` in JSON types (tuples as lists): what `config.json` holds."""
    return json.loads(json.dumps(config_dict(config)))


def from_dict(cls: type[T], data: Any, *, key: str = "") -> T:
    """A `cls` from a nested dict (`to_dict`, a loaded `config.json`); missing fields default.

    Raises a `ConfigError` naming the dotted key of an unknown key, a value not of its field's type
    (lists are read as tuples, "nan" / "inf" / "-inf" as floats) or a section's own error.
    """
    if not isinstance(data, Mapping):
        raise ConfigError(f"{key.rstrip('.') or cls.__name__}: expected a mapping, got {data!r}")
    hints = typing.get_type_hints(cls)
    names = [f.name for f in dataclasses.fields(cls) if f.init]
    if unknown := [name for name in data if name not in names]:
        raise ConfigError(f"unknown config key {key + unknown[0]!r}; {cls.__name__} has {names}")
    values = {name: _value(hints[name], data[name], key + name) for name in names if name in data}
    try:
        return cls(**values)
    except (TypeError, ValueError) as err:
        raise ConfigError(f"{key.rstrip('.') or cls.__name__}: {err}") from None


def _value(tp: Any, value: Any, key: str) -> Any:
    """`value` checked against the annotation `tp` (and converted from its JSON form)."""
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if dataclasses.is_dataclass(tp):
        return from_dict(tp, value, key=key + ".")
    if origin in (typing.Union, types.UnionType):
        for option in args:
            with contextlib.suppress(ConfigError):
                return _value(option, value, key)
    elif origin is Literal and any(value == a and type(value) is type(a) for a in args):
        return value
    elif origin in (tuple, list) and isinstance(value, list | tuple):
        fixed = origin is tuple and args[-1:] != (Ellipsis,)
        if fixed and len(args) != len(value):
            raise ConfigError(f"{key}: expected {len(args)} elements, got {len(value)}")
        items = [_value(args[i if fixed else 0], v, f"{key}[{i}]") for i, v in enumerate(value)]
        return tuple(items) if origin is tuple else items
    elif tp is float and (value in ("nan", "inf", "-inf") or type(value) is int):  # `json_safe`
        return float(value)
    elif tp is Any or (origin is None and type(value) is tp):
        return value
    name = tp.__name__ if isinstance(tp, type) else str(tp).replace("typing.", "")
    raise ConfigError(f"{key}: expected {name}, got {value!r}")
