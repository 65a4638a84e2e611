"""The one table printer of lrxr: results, statistics and benchmarks as Markdown pipe tables.

Built on `tabulate`; Markdown so that the README and the committed results can paste what a
run prints.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from typing import Any

from tabulate import tabulate

__all__ = ["format_table"]


def _plain(value: Any) -> Any:
    """A 0-d numpy / JAX array as its Python number; anything else as it is."""
    if hasattr(value, "dtype") and getattr(value, "shape", None) == ():
        return value.item()
    return value


def _is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def _cell(value: Any, float_format: str | Callable[[float], str], int_format: str) -> str:
    if value is None:
        return "-"
    if isinstance(value, int) and not isinstance(value, bool):
        return format(value, int_format)
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        return float_format(value) if callable(float_format) else format(value, float_format)
    return str(value)


def format_table(
    rows: Sequence[Mapping[str, Any]],
    columns: Sequence[str] | None = None,
    *,
    title: str | None = None,
    float_format: str | Callable[[float], str] = ".3f",
    headers: Mapping[str, str] | None = None,
    int_format: str = "",
    right: Sequence[str] = (),
) -> str:
    """Renders rows as a Markdown pipe table: number columns right-aligned, text left-aligned.

    Example:
        >>> print(format_table([{"split": "val_seen", "SR": 0.5123}], ["split", "SR"]))
        | split    |    SR |
        |:---------|------:|
        | val_seen | 0.512 |

    Args:
      rows: one mapping per row; a missing key or None shows as `-`.
      columns: the keys to show, in order; default: every key, in first-seen order.
      title: an optional line above the table.
      float_format: a `format` spec for floats, or a function from a float to its text (e.g. a
        precision that depends on the value). NaN shows as `nan`.
      headers: display names for some columns (default: the key).
      int_format: a `format` spec for ints, e.g. `","` for thousands separators.
      right: columns to right-align even though they hold text (numbers already formatted,
        e.g. `"61.2 ± 4.2"`).

    Returns:
      The table as one string without a trailing newline.
    """
    if columns is None:
        columns = list(dict.fromkeys(key for row in rows for key in row))
    columns = list(columns)
    if not columns:
        raise ValueError("format_table needs at least one column")
    names = [(headers or {}).get(c, str(c)) for c in columns]
    values = [[_plain(row.get(c)) for c in columns] for row in rows]
    align = [
        "right"
        if columns[i] in right or all(_is_number(r[i]) or r[i] is None for r in values)
        else "left"
        for i in range(len(columns))
    ]
    cells = [[_cell(v, float_format, int_format) for v in r] for r in values]
    table = tabulate(cells, headers=names, tablefmt="pipe", colalign=align, disable_numparse=True)
    return table if title is None else f"{title}\n{table}"
