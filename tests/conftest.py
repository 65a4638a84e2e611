"""Shared fixtures: where the real data lives, and whether its absence is a failure."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

# Tests check results, not speed: XLA's cheapest backend optimisation roughly halves the compile
# time that dominates this suite on a 2-core CPU. Set XLA_FLAGS yourself to override.
os.environ.setdefault("XLA_FLAGS", "--xla_backend_optimization_level=0")

REPO_ROOT = Path(__file__).resolve().parents[1]


def find_data_dir() -> Path | None:
    """`$LRXR_DATA_DIR`, else `../shared/data` beside the repository; None when neither exists."""
    candidates = [os.environ.get("LRXR_DATA_DIR"), REPO_ROOT.parent / "shared" / "data"]
    for candidate in candidates:
        if candidate and (Path(candidate) / "connectivity").is_dir():
            return Path(candidate)
    return None


@pytest.fixture(scope="session")
def data_dir() -> Path:
    """The real-data folder; skips (or fails under LRXR_REQUIRE_DATA=1) when it is absent."""
    found = find_data_dir()
    if found is None:
        reason = ("real data not found: set LRXR_DATA_DIR or place it at ../shared/data "
                  "(connectivity/, R2R/, FGR2R/)")
        if os.environ.get("LRXR_REQUIRE_DATA") == "1":
            pytest.fail(reason + " and LRXR_REQUIRE_DATA=1 makes this a failure")
        pytest.skip(reason)
    return found


@pytest.fixture(scope="session")
def real_graphs(data_dir):
    """All 90 real scans as one `GraphSet` (loaded once per test session)."""
    from lrxr.graphs import load_graphs

    return load_graphs(data_dir / "connectivity")
