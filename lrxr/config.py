"""Typed frozen-dataclass configs: dotted overrides, dict round trips and a command line.

Experiment configs in lrxr are (nested) frozen dataclasses, e.g.
``ExperimentConfig(train=TrainConfig(il_iterations=100_000, ...), policy=PolicyConfig(...))``.
This module turns them into something the edge of a program can drive, without any library code
ever seeing strings:

* :func:`override` applies ``"section.field=value"`` assignments, parsing each value by the field's
  annotated type (``int``, ``float``, ``bool``, ``str``, ``tuple[...]``, ``list[...]``,
  ``dict[...]``, ``Optional[...]``, unions, ``Literal[...]`` choices, nested dataclasses), and
  names the key or value at fault when something is wrong.
* :func:`to_dict` / :func:`from_dict` round-trip a config through JSON types (the ``config.json``
  written beside checkpoints); :func:`from_dict` type-checks every value, so an edited or stale
  ``config.json`` fails loudly instead of running with the wrong type.
* :func:`add_cli` / :func:`parse_cli` give every program the same command-line scheme:

      python -m experiments.quickstart --set train.il_iterations=100 train.lr=3e-4 \\
          --set policy.hidden_size=64

  ``--set`` takes one or more ``KEY=VALUE`` pairs and may be repeated; later assignments win. The
  ``--help`` text lists every key with its type and default. There are no per-field flags: one
  scheme for every value, the same strings :func:`override` takes in code and tests.

Value syntax on the command line: booleans ``true/false/yes/no/on/off/1/0``; ``none``/``null``
for an ``Optional`` field; sequences as ``1,2,3`` (or ``(1,2,3)``, ``[1,2,3]``, ``()`` for empty;
string elements cannot contain commas unless written as a JSON list, ``["a,b","c"]``); mappings as
JSON objects, ``{"sub": 0.5, "complete": 0.5}``; integers also as ``1e5`` or ``100_000``.
"""

from __future__ import annotations

import argparse
import dataclasses
import difflib
import json
import math
import types
import typing
from collections.abc import Iterable, Mapping, Sequence
from typing import Any, Literal, TypeVar, Union

__all__ = [
    "ConfigError",
    "add_cli",
    "describe",
    "flatten",
    "from_dict",
    "override",
    "parse_cli",
    "parse_value",
    "replace_path",
    "to_dict",
]

T = TypeVar("T")

_NONE_WORDS = frozenset({"none", "null"})
_TRUE_WORDS = frozenset({"true", "yes", "on", "1", "t", "y"})
_FALSE_WORDS = frozenset({"false", "no", "off", "0", "f", "n"})
_NON_FINITE = {"nan": math.nan, "inf": math.inf, "+inf": math.inf, "-inf": -math.inf,
               "infinity": math.inf, "+infinity": math.inf, "-infinity": -math.inf}


class ConfigError(ValueError):
    """A config key does not exist, or a value does not fit its field's type."""


# ---------------------------------------------------------------------------------------------
# Introspection


def _is_config(obj: Any) -> bool:
    return dataclasses.is_dataclass(obj) and not isinstance(obj, type)


def _field_types(cls: type) -> dict[str, Any]:
    """Resolved annotations of a dataclass type (handles ``from __future__ import annotations``)."""
    try:
        hints = typing.get_type_hints(cls)
    except Exception as err:  # pragma: no cover - an unresolvable annotation is a bug in cls
        raise ConfigError(f"cannot resolve the type annotations of {cls.__name__}: {err}") from err
    return {f.name: hints.get(f.name, Any) for f in dataclasses.fields(cls) if f.init}


def _type_name(tp: Any) -> str:
    if isinstance(tp, type):
        return tp.__name__
    return str(tp).replace("typing.", "")


def _is_union(origin: Any) -> bool:
    return origin is Union or origin is types.UnionType


def _section_type(tp: Any) -> type | None:
    """The dataclass type of a nested section (also through ``Optional``), else None."""
    if isinstance(tp, type) and dataclasses.is_dataclass(tp):
        return tp
    if _is_union(typing.get_origin(tp)):
        inner = [a for a in typing.get_args(tp) if a is not type(None)]
        if len(inner) == 1:
            return _section_type(inner[0])
    return None


def flatten(config: Any, *, prefix: str = "") -> dict[str, Any]:
    """Every leaf value of a config under its dotted key, in field order.

    Args:
      config: a dataclass instance (nested dataclass fields become dotted prefixes).
      prefix: prepended to every key (used in the recursion).

    Returns:
      ``{"train.il_iterations": 100000, ...}``; a nested section that is ``None`` appears as one
      key with value ``None``.
    """
    if not _is_config(config):
        raise ConfigError(f"expected a dataclass config, got {type(config).__name__}")
    out: dict[str, Any] = {}
    for f in dataclasses.fields(config):
        value = getattr(config, f.name)
        key = f"{prefix}{f.name}"
        if _is_config(value):
            out.update(flatten(value, prefix=key + "."))
        else:
            out[key] = value
    return out


def _flat_types(cls: type, prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for name, tp in _field_types(cls).items():
        section = _section_type(tp)
        if section is not None:
            out.update(_flat_types(section, prefix=f"{prefix}{name}."))
        else:
            out[f"{prefix}{name}"] = tp
    return out


def describe(config: Any) -> str:
    """One line per key: ``dotted.key: type = default``; used as the ``--help`` epilog."""
    types_by_key = _flat_types(type(config))
    lines = []
    for key, value in flatten(config).items():
        tp = types_by_key.get(key)
        type_text = _type_name(tp) if tp is not None else "section"
        lines.append(f"  {key}: {type_text} = {_format_value(value)}")
    return "\n".join(lines)


def _format_value(value: Any) -> str:
    if isinstance(value, tuple):
        return ",".join(_format_value(v) for v in value) if value else "()"
    if isinstance(value, Mapping):
        return json.dumps(_to_json_types(value))
    return str(value)


# ---------------------------------------------------------------------------------------------
# Parsing strings by type


def parse_value(tp: Any, text: str, *, key: str = "value") -> Any:
    """Parses a command-line string into a value of type ``tp``.

    Args:
      tp: the annotated type (``int``, ``float``, ``bool``, ``str``, ``tuple[int, ...]``,
        ``list[str]``, ``dict[str, float]``, ``Optional[...]``, a union, ``Literal[...]``).
      text: the string to parse.
      key: the dotted key, only for error messages.

    Returns:
      The parsed value.

    Raises:
      ConfigError: the text does not parse as ``tp``; the message names ``key`` and the type.
    """
    try:
        return _parse(tp, text.strip())
    except ConfigError as err:
        raise ConfigError(f"bad value {text!r} for {key} ({_type_name(tp)}): {err}") from None


def _parse(tp: Any, text: str) -> Any:
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if tp is Any:
        return _parse_any(text)
    if tp is type(None):
        if text.lower() in _NONE_WORDS:
            return None
        raise ConfigError("expected none")
    if _is_union(origin):
        if type(None) in args and text.lower() in _NONE_WORDS:
            return None
        errors = []
        for option in (a for a in args if a is not type(None)):
            try:
                return _parse(option, text)
            except ConfigError as err:
                errors.append(str(err))
        raise ConfigError("; ".join(errors))
    if origin is Literal:
        for choice in args:
            try:
                parsed = _parse(type(choice), text)
            except ConfigError:
                continue
            if parsed == choice and type(parsed) is type(choice):
                return choice
        raise ConfigError(f"expected one of {list(args)}")
    if tp is bool:
        low = text.lower()
        if low in _TRUE_WORDS:
            return True
        if low in _FALSE_WORDS:
            return False
        raise ConfigError("expected a boolean (true/false/yes/no/on/off/1/0)")
    if tp is int:
        return _parse_int(text)
    if tp is float:
        low = text.lower()
        if low in _NON_FINITE:
            return _NON_FINITE[low]
        try:
            return float(text)
        except ValueError:
            raise ConfigError("expected a float") from None
    if tp is str:
        return text
    if origin in (tuple, list, Sequence) or tp in (tuple, list):
        return _parse_sequence(tp, text)
    if origin in (dict, Mapping) or tp is dict:
        try:
            data = json.loads(text)
        except json.JSONDecodeError as err:
            raise ConfigError(f"expected a JSON object: {err}") from None
        return _coerce(tp, data, "value")
    if _section_type(tp) is not None:
        raise ConfigError("this key is a section; set its fields instead, e.g. key.field=...")
    raise ConfigError(f"unsupported field type {_type_name(tp)}")


def _parse_int(text: str) -> int:
    try:
        return int(text, 0)  # also 0x.., 0b.., 1_000
    except ValueError:
        pass
    try:
        as_float = float(text)  # 1e5, 010
    except ValueError:
        raise ConfigError("expected an integer") from None
    if math.isfinite(as_float) and as_float.is_integer():
        return int(as_float)
    raise ConfigError("expected an integer")


def _parse_any(text: str) -> Any:
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text


def _split_elements(text: str) -> list[str]:
    if text.startswith("[") and text.endswith("]"):
        try:
            data = json.loads(text)
        except json.JSONDecodeError:
            data = None
        if isinstance(data, list):
            return [d if isinstance(d, str) else json.dumps(d) for d in data]
    if text[:1] in "([" and text[-1:] in ")]":
        text = text[1:-1].strip()
    if not text:
        return []
    return [part.strip() for part in text.split(",")]


def _parse_sequence(tp: Any, text: str) -> tuple | list:
    origin = typing.get_origin(tp) or tp
    args = typing.get_args(tp)
    parts = _split_elements(text)
    if origin is tuple and args and not (len(args) == 2 and args[1] is Ellipsis):
        if len(parts) != len(args):
            raise ConfigError(f"expected {len(args)} comma-separated elements, got {len(parts)}")
        return tuple(_parse(a, p) for a, p in zip(args, parts, strict=True))
    element = args[0] if args else Any
    values = [_parse(element, p) for p in parts]
    return list(values) if origin is list else tuple(values)


# ---------------------------------------------------------------------------------------------
# Coercing JSON-like values by type (from_dict and replace_path)


def _coerce(tp: Any, value: Any, key: str, strict: bool = True) -> Any:
    """Checks (and converts from JSON types) ``value`` against ``tp``; raises ConfigError."""
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if tp is Any:
        return value
    if tp is type(None):
        if value is None:
            return None
        raise ConfigError(f"{key}: expected None, got {value!r}")
    if _is_union(origin):
        if value is None and type(None) in args:
            return None
        errors = []
        for option in (a for a in args if a is not type(None)):
            try:
                return _coerce(option, value, key, strict)
            except ConfigError as err:
                errors.append(str(err))
        raise ConfigError(
            f"{key}: {value!r} fits no type of {_type_name(tp)} ({'; '.join(errors)})")
    if origin is Literal:
        for choice in args:
            if value == choice and type(value) is type(choice):
                return choice
        raise ConfigError(f"{key}: {value!r} is not one of {list(args)}")
    section = _section_type(tp)
    if section is not None:
        if isinstance(value, section):
            return value
        if isinstance(value, Mapping):
            return _from_dict(section, value, prefix=key + ".", strict=strict)
        raise ConfigError(f"{key}: expected a {section.__name__} section (a mapping), got "
                          f"{type(value).__name__}")
    if tp is bool:
        if isinstance(value, bool | _np_bool()):
            return bool(value)
        raise ConfigError(f"{key}: expected a bool, got {value!r}")
    if tp is int:
        if isinstance(value, bool):
            raise ConfigError(f"{key}: expected an int, got the bool {value!r}")
        if isinstance(value, int) or _is_np_integer(value):
            return int(value)
        if isinstance(value, float) and value.is_integer():
            return int(value)
        raise ConfigError(f"{key}: expected an int, got {value!r}")
    if tp is float:
        if isinstance(value, bool):
            raise ConfigError(f"{key}: expected a float, got the bool {value!r}")
        if isinstance(value, int | float) or _is_np_number(value):
            return float(value)
        if isinstance(value, str) and value.lower() in _NON_FINITE:
            return _NON_FINITE[value.lower()]
        raise ConfigError(f"{key}: expected a float, got {value!r}")
    if tp is str:
        if isinstance(value, str):
            return value
        raise ConfigError(f"{key}: expected a str, got {value!r}")
    if origin in (tuple, list, Sequence) or tp in (tuple, list):
        if isinstance(value, str) or not isinstance(value, Sequence):
            raise ConfigError(f"{key}: expected a sequence, got {value!r}")
        seq_origin = origin or tp
        if seq_origin is tuple and args and not (len(args) == 2 and args[1] is Ellipsis):
            if len(value) != len(args):
                raise ConfigError(f"{key}: expected {len(args)} elements, got {len(value)}")
            return tuple(_coerce(a, v, f"{key}[{i}]", strict)
                         for i, (a, v) in enumerate(zip(args, value, strict=True)))
        element = args[0] if args else Any
        items = [_coerce(element, v, f"{key}[{i}]", strict) for i, v in enumerate(value)]
        return items if seq_origin is list else tuple(items)
    if origin in (dict, Mapping) or tp is dict:
        if not isinstance(value, Mapping):
            raise ConfigError(f"{key}: expected a mapping, got {value!r}")
        key_t, val_t = args if args else (Any, Any)
        out = {}
        for k, v in value.items():
            if isinstance(k, str) and key_t not in (str, Any):
                ck = parse_value(key_t, k, key=f"{key} key")  # JSON object keys are strings
            else:
                ck = _coerce(key_t, k, f"{key} key", strict)
            out[ck] = _coerce(val_t, v, f"{key}[{k!r}]", strict)
        return out
    if isinstance(tp, type):
        if isinstance(value, tp):
            return value
        raise ConfigError(f"{key}: expected {tp.__name__}, got {type(value).__name__}")
    raise ConfigError(f"{key}: unsupported field type {_type_name(tp)}")


def _np_bool() -> type:
    import numpy as np

    return np.bool_


def _is_np_integer(value: Any) -> bool:
    import numpy as np

    return isinstance(value, np.integer)


def _is_np_number(value: Any) -> bool:
    import numpy as np

    return isinstance(value, np.integer | np.floating)


# ---------------------------------------------------------------------------------------------
# Public operations


def _unknown_key(key: str, known: Iterable[str]) -> ConfigError:
    close = difflib.get_close_matches(key, list(known), n=3, cutoff=0.6)
    hint = f"; did you mean {', '.join(repr(c) for c in close)}?" if close else ""
    return ConfigError(f"unknown config key {key!r}{hint}")


def _resolve(config: Any, path: str) -> tuple[list[tuple[Any, str]], Any]:
    """Walks a dotted path: ([(owner, field_name), ...], annotated type of the leaf)."""
    if not path or any(not part for part in path.split(".")):
        raise ConfigError(f"malformed config key {path!r}")
    chain: list[tuple[Any, str]] = []
    node = config
    tp: Any = None
    parts = path.split(".")
    for i, name in enumerate(parts):
        if node is None and i > 0 and _section_type(tp) is not None:
            node = _default_section(_section_type(tp), ".".join(parts[:i]))
        if not _is_config(node):
            prefix = ".".join(parts[:i])
            raise ConfigError(f"config key {path!r}: {prefix!r} is a value, not a section")
        field_types = _field_types(type(node))
        if name not in field_types:
            raise _unknown_key(path, flatten(config).keys())
        tp = field_types[name]
        chain.append((node, name))
        node = getattr(node, name)
    return chain, tp


def _default_section(cls: type, key: str) -> Any:
    """A ``None`` optional section being set field by field starts from its defaults."""
    try:
        return cls()
    except TypeError as err:
        raise ConfigError(f"config section {key!r} is None and {cls.__name__} has no defaults "
                          f"to start from: {err}") from err


def _rebuild(chain: list[tuple[Any, str]], value: Any) -> Any:
    for owner, name in reversed(chain):
        value = dataclasses.replace(owner, **{name: value})
    return value


def replace_path(config: T, path: str, value: Any) -> T:
    """A copy of ``config`` with the field at dotted ``path`` set to an already-typed ``value``.

    The value is checked against the field's annotation (tuples from lists are accepted, as in
    :func:`from_dict`). Nested dataclasses are rebuilt with :func:`dataclasses.replace`, so each
    section's ``__post_init__`` validation runs again.

    Raises:
      ConfigError: unknown key, or a value of the wrong type.
    """
    chain, tp = _resolve(config, path)
    return _rebuild(chain, _coerce(tp, value, path))


def override(config: T, assignments: Iterable[str]) -> T:
    """Applies ``"dotted.key=value"`` strings to a frozen dataclass config.

    Args:
      config: a (nested) dataclass instance; it is not modified.
      assignments: strings such as ``"train.il_iterations=100"``, ``"policy.dropout=0.5"``,
        ``"data.splits=train,val_seen"``, ``"eval.metric=ndtw"``; applied left to right.

    Returns:
      A new config of the same type.

    Raises:
      ConfigError: an assignment without ``=``, an unknown key (with close matches suggested), a
        value that does not parse as the field's type, a ``Literal`` value outside its choices, or
        a section's own ``__post_init__`` rejecting the result.
    """
    if isinstance(assignments, str):
        raise ConfigError("override() takes a list of 'key=value' strings, not one string")
    for assignment in assignments:
        key, sep, text = assignment.partition("=")
        key = key.strip()
        if not sep:
            raise ConfigError(f"expected key=value, got {assignment!r}")
        chain, tp = _resolve(config, key)
        if _section_type(tp) is not None and text.strip().lower() not in _NONE_WORDS:
            raise ConfigError(f"config key {key!r} is a section; set its fields, e.g. "
                              f"{key}.<field>=...")
        value = parse_value(tp, text, key=key)
        try:
            config = _rebuild(chain, value)
        except (TypeError, ValueError) as err:
            if isinstance(err, ConfigError):
                raise
            raise ConfigError(f"{key}={text!r} rejected by the config: {err}") from err
    return config


def _to_json_types(value: Any) -> Any:
    """A config value in JSON types: dataclasses -> dicts, tuples -> lists, numpy -> Python."""
    if _is_config(value):
        return {f.name: _to_json_types(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, Mapping):
        return {k: _to_json_types(v) for k, v in value.items()}
    if isinstance(value, tuple | list):
        return [_to_json_types(v) for v in value]
    if hasattr(value, "item") and hasattr(value, "dtype"):  # numpy / jax scalar
        return value.item()
    return value


def to_dict(config: Any) -> dict[str, Any]:
    """A nested dict of JSON types (non-finite floats stay floats); inverse of :func:`from_dict`."""
    if not _is_config(config):
        raise ConfigError(f"expected a dataclass config, got {type(config).__name__}")
    return _to_json_types(config)


def _from_dict(cls: type, data: Mapping[str, Any], *, prefix: str, strict: bool = True) -> Any:
    if not isinstance(data, Mapping):
        raise ConfigError(f"{prefix.rstrip('.') or cls.__name__}: expected a mapping, got "
                          f"{type(data).__name__}")
    field_types = _field_types(cls)
    unknown = [k for k in data if k not in field_types]
    if unknown and strict:
        known = [prefix + name for name in field_types]
        raise _unknown_key(prefix + unknown[0], known)
    kwargs = {}
    for name, tp in field_types.items():
        if name in data:
            kwargs[name] = _coerce(tp, data[name], prefix + name, strict)
    try:
        return cls(**kwargs)
    except TypeError as err:
        raise ConfigError(f"cannot build {cls.__name__} from {sorted(data)}: {err}") from err


def from_dict(cls: type[T], data: Mapping[str, Any], *, strict: bool = True) -> T:
    """Builds a config of type ``cls`` from a nested dict (e.g. a loaded ``config.json``).

    Missing fields take their defaults; every present value is type-checked (lists become tuples
    for tuple fields, ``"inf"``/``"nan"`` strings are accepted for floats).

    Args:
      cls: the dataclass type.
      data: nested mapping as produced by :func:`to_dict`.
      strict: when True (default), unknown keys are an error; when False they are ignored (to read
        configs written by an older or newer version).

    Raises:
      ConfigError: unknown key (strict), wrong type, or a required field missing.
    """
    if not (isinstance(cls, type) and dataclasses.is_dataclass(cls)):
        raise ConfigError(f"from_dict needs a dataclass type, got {cls!r}")
    return _from_dict(cls, data, prefix="", strict=strict)


def add_cli(parser: argparse.ArgumentParser, config: Any) -> argparse.ArgumentParser:
    """Adds the ``--set KEY=VALUE [KEY=VALUE ...]`` option, listing every key in ``--help``.

    Args:
      parser: an argparse parser; it gets one option, ``--set`` (destination ``overrides``).
      config: the default config, whose keys, types and defaults are listed in the help.

    Returns:
      The same parser.
    """
    parser.add_argument(
        "--set", dest="overrides", metavar="KEY=VALUE", nargs="+", action="extend", default=[],
        help="override config values, e.g. --set train.il_iterations=100 policy.dropout=0.3 "
             "(repeatable; later wins). Keys:\n" + describe(config))
    if parser.formatter_class is argparse.HelpFormatter:
        parser.formatter_class = argparse.RawTextHelpFormatter
    return parser


def parse_cli(argv: Sequence[str] | None, default_config: T, *,
              parser: argparse.ArgumentParser | None = None) -> T:
    """Parses ``argv`` (``--set`` assignments) into a config; exits with usage on a bad value.

    Args:
      argv: the arguments (``None``: ``sys.argv[1:]``).
      default_config: the config the overrides apply to.
      parser: an existing parser with other options; :func:`add_cli` is applied to it. Use
        ``add_cli`` plus :func:`override` directly when you also need the other parsed options.

    Returns:
      The overridden config.
    """
    parser = add_cli(parser or argparse.ArgumentParser(), default_config)
    args = parser.parse_args(argv)
    try:
        return override(default_config, args.overrides)
    except ConfigError as err:
        parser.error(str(err))
        raise  # pragma: no cover - parser.error exits
