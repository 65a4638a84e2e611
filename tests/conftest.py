"""Shared fixtures: where the real data lives, and whether its absence is a failure."""

from __future__ import annotations

import collections
import os
import shutil
import tempfile
from pathlib import Path

import pytest

# Tests check results, not speed: compiling dominates this suite on a 2-core CPU, and these flags
# make it cheap. XLA's cheapest backend optimisation roughly halves it; the legacy (non-MLIR)
# fusion emitters and the plain scheduler cut the CPU seconds of the sharding module's
# compile-bound workers from 230 to 131, with the same numbers; skipping LLVM's expensive
# passes and compiling each module in one piece (no codegen threads fighting the other
# worker for the 2 cores) take 3-7% off the CPU seconds of a compile-bound test run beside
# another. Set XLA_FLAGS to override.
os.environ.setdefault(
    "XLA_FLAGS",
    "--xla_backend_optimization_level=0 --xla_cpu_use_fusion_emitters=false"
    " --xla_cpu_enable_concurrency_optimized_scheduler=false"
    " --xla_llvm_disable_expensive_passes=true --xla_cpu_parallel_codegen_split_count=1",
)

# Compiling dominates this suite, and many tests (and the processes they start: sharding
# workers, notebook kernels, pytest-xdist workers) build the same programs. One persistent
# compilation cache per test run serves them all; it is a fresh folder each run (so nothing
# leaks between runs) unless JAX_COMPILATION_CACHE_DIR is already set, and the run that made
# it removes it. Set before JAX is imported, inherited by every subprocess.
_OWN_CACHE = "JAX_COMPILATION_CACHE_DIR" not in os.environ
if _OWN_CACHE:
    os.environ["JAX_COMPILATION_CACHE_DIR"] = tempfile.mkdtemp(prefix="lrxr-test-jax-cache-")
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0.2")

# After XLA_FLAGS is set: importing lrxr imports jax.
import jax  # noqa: E402

from lrxr.data.location import NO_DATA_MESSAGE, find_data_dir  # noqa: E402
from lrxr.graphs import load_graphs  # noqa: E402

# The environment reaches JAX only if nothing imported it first (a plugin may have).
jax.config.update("jax_compilation_cache_dir", os.environ["JAX_COMPILATION_CACHE_DIR"])
jax.config.update(
    "jax_persistent_cache_min_compile_time_secs",
    float(os.environ["JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"]),
)


@pytest.fixture(scope="session")
def data_dir() -> Path:
    """The real-data folder; skips (or fails under LRXR_REQUIRE_DATA=1) when it is absent."""
    found = find_data_dir()
    if found is None:
        if os.environ.get("LRXR_REQUIRE_DATA") == "1":
            pytest.fail(NO_DATA_MESSAGE + " and LRXR_REQUIRE_DATA=1 makes this a failure")
        pytest.skip(NO_DATA_MESSAGE)
    return found


@pytest.fixture(scope="session")
def real_graphs(data_dir):
    """All 90 real scans as one `GraphSet` (loaded once per test session)."""
    return load_graphs(data_dir / "connectivity")


def pytest_collection_modifyitems(config, items):
    """Modules with the most `slow` tests first (collection order otherwise): pytest-xdist hands
    whole modules to its workers in this order, so the long ones start early on different
    workers and the short ones fill in behind them."""
    slow = collections.Counter(item.path for item in items if item.get_closest_marker("slow"))
    items.sort(key=lambda item: -slow[item.path])


def pytest_unconfigure(config):
    if _OWN_CACHE:
        shutil.rmtree(os.environ["JAX_COMPILATION_CACHE_DIR"], ignore_errors=True)
