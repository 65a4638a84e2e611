"""Helpers shared by the benchmark scripts: data location, timing, tables, JSON output."""

from __future__ import annotations

import json
import os
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[1]


def data_dir() -> Path:
    """`$LRXR_DATA_DIR` or `../shared/data`; exits with a clear message when neither exists."""
    for candidate in (os.environ.get("LRXR_DATA_DIR"), REPO_ROOT.parent / "shared" / "data"):
        if candidate and (Path(candidate) / "connectivity").is_dir():
            return Path(candidate)
    sys.exit("real data not found: set LRXR_DATA_DIR or place it at ../shared/data")


def best_time(fn: Callable[[], object], *, repeats: int = 3, min_time: float = 0.0) -> float:
    """Best wall time of `repeats` calls (each repeated until `min_time` has passed)."""
    best = float("inf")
    for _ in range(repeats):
        calls, start = 0, time.perf_counter()
        while True:
            fn()
            calls += 1
            elapsed = time.perf_counter() - start
            if elapsed >= min_time:
                break
        best = min(best, elapsed / calls)
    return best


def print_table(rows: Sequence[dict], columns: Sequence[str]) -> None:
    def fmt(v):
        if isinstance(v, float):
            return f"{v:,.4g}" if abs(v) < 1e4 else f"{v:,.0f}"
        return str(v)

    cells = [[fmt(r.get(c, "")) for c in columns] for r in rows]
    widths = [max(len(c), *(len(row[i]) for row in cells)) for i, c in enumerate(columns)]
    print("  ".join(c.ljust(w) for c, w in zip(columns, widths, strict=True)))
    print("  ".join("-" * w for w in widths))
    for row in cells:
        print("  ".join(v.ljust(w) for v, w in zip(row, widths, strict=True)))


def write_json(path: str | None, rows: Sequence[dict]) -> None:
    if path:
        Path(path).write_text(json.dumps(list(rows), indent=2))
        print(f"wrote {path}")
