"""The notebooks run top to bottom in a fresh kernel, and their stored outputs are up to date.

Each notebook is executed in its fast mode (`LRXR_NOTEBOOK_FAST=1`) by `notebooks/execute.py`
(nbclient); every cell must show the kinds of output it stored (printed text, figures), and the
text it prints in the cells that are not tagged `mode-dependent` must equal the stored text,
which `python notebooks/execute.py` writes (full mode). Notebooks 01-03 read the real data, so
that text comparison needs it: through the `data_dir` fixture, skipped without it and failed
under `LRXR_REQUIRE_DATA=1` (the run and the kinds are tested either way, on the synthetic
world). Notebook 04 tags every cell `mode-dependent` (it trains for longer in full mode), so
the kinds are what it is checked against.
"""

from __future__ import annotations

import difflib
import importlib.util
from pathlib import Path

import nbformat
import pytest

HERE = Path(__file__).resolve().parents[1] / "notebooks"
_spec = importlib.util.spec_from_file_location("notebook_execute", HERE / "execute.py")
runner = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(runner)

EXPECTED = [
    "01_graphs_and_data.ipynb",
    "02_environment_and_reinit.ipynb",
    "03_rewards_and_metrics.ipynb",
    "04_train_and_inspect.ipynb",
]
MAX_BYTES = 1_000_000


def test_the_four_notebooks_are_there():
    assert [p.name for p in runner.NOTEBOOKS] == EXPECTED


@pytest.mark.parametrize("name", EXPECTED)
def test_stored_notebook_is_small_executed_in_full_mode_and_without_errors(name):
    path = HERE / name
    assert path.stat().st_size < MAX_BYTES, f"{name} is {path.stat().st_size:,} bytes"
    notebook = nbformat.read(path, as_version=4)
    code = [c for c in notebook.cells if c.cell_type == "code"]
    assert all(c.execution_count is not None for c in code), f"{name} has unexecuted cells"
    outputs = [o for c in code for o in c.outputs]
    assert not [o for o in outputs if o.output_type == "error"], f"{name} stored an error"
    printed = "".join(o.get("text", "") for o in outputs)
    assert "mode: fast" not in printed, f"{name} was stored from a fast-mode run"


NEEDS_DATA = EXPECTED[:3]
"""The notebooks whose stored outputs were computed on the real data (04 trains on the synthetic
world wherever it runs)."""


def output_kinds(notebook: nbformat.NotebookNode) -> list[tuple[int, set[str]]]:
    """`(cell index, kinds)` of every code cell: "stdout" if it printed, and the MIME types it
    displayed or returned. What a cell shows, whichever mode ran it (stderr, where warnings and
    progress go, left out)."""
    kinds = []
    for index, cell in enumerate(notebook.cells):
        if cell.cell_type != "code":
            continue
        found = set()
        for output in cell.get("outputs", []):
            if output.output_type == "stream" and output.name == "stdout":
                found.add("stdout")
            elif output.output_type in ("display_data", "execute_result"):
                found.update(output.data)
        kinds.append((index, found))
    return kinds


@pytest.mark.slow
@pytest.mark.extended
@pytest.mark.parametrize("name", EXPECTED)
def test_notebook_runs_in_fast_mode_and_matches_its_stored_outputs(name, request):
    path = HERE / name
    executed = runner.execute(path, fast=True)
    stored_notebook = nbformat.read(path, as_version=4)
    # Every cell shows what it stored (its text, its figures), in either mode and on any data.
    shown = output_kinds(stored_notebook)
    assert any(kinds for _, kinds in shown), f"{name} stored no output"
    assert output_kinds(executed) == shown, f"{name} shows other kinds of output than it stored"
    compared = runner.text_outputs(executed)
    if name in NEEDS_DATA:
        request.getfixturevalue("data_dir")  # skips, or fails under LRXR_REQUIRE_DATA=1
        assert [text for _, text in compared if text], f"{name} has no output to compare"
    stored = dict(runner.text_outputs(stored_notebook))
    for index, text in compared:
        if text != stored.get(index):
            diff = "\n".join(
                difflib.unified_diff(
                    stored.get(index, "").splitlines(),
                    text.splitlines(),
                    "stored",
                    "now",
                    lineterm="",
                )
            )
            pytest.fail(
                f"{name} cell {index} prints something else than its stored output: re-run "
                f"`python notebooks/execute.py notebooks/{name}`\n{diff}"
            )
