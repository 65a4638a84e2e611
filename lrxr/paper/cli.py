"""A paper table's command line (`python -m experiments.table2`, `experiments.table3`): the
config's flags, the presets, `--models`, `--out`, `--curves`, `--results`, `--rescore` and
`--aligned`, and usage errors as one line."""

from __future__ import annotations

import argparse
import dataclasses
import functools
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Annotated

import tyro

from lrxr import faults
from lrxr.config import ConfigError, cli, usage_error, writable_dir
from lrxr.data import DataError
from lrxr.data.location import NO_DATA_MESSAGE, find_data_dir
from lrxr.features import FeatureError
from lrxr.graphs import GraphError
from lrxr.paper.spec import TableConfig, TableSpec, fast_config, paper_config, parse_models
from lrxr.paper.tables import run_table

__all__ = ["Command", "main"]


# ----------------------------------------------------------------------------- command line


@dataclasses.dataclass(frozen=True)
class Command:
    """A table's command line: the config's flags (no prefix) and what to run."""

    config: Annotated[TableConfig, tyro.conf.arg(name="")] = TableConfig()
    data_dir: Path | None = None
    """The real data folder of `--data real` (default `$LRXR_DATA_DIR`, else ../shared/data)."""
    models: str | None = None
    """Comma-separated model numbers (default: all); an RL model's IL branch is added."""
    seeds: int | None = None
    """Seeds trained together as one vmapped program (default: `--train.seeds`)."""
    fast: bool = False
    """A smoke run of the whole table: a tiny world, model and schedule (the defaults the
    other flags start from)."""
    paper: bool = False
    """The paper's settings on real data (`paper_config`; the defaults the other flags start
    from): image features, GloVe-300, the paper-size follower, 100,000 IL + 20,000 RL."""
    out: Path | None = None
    """The output folder (default `runs/<table>[-fast]`); an interrupted table resumes there:
    finished models are read back, the others continue from their last checkpoint."""
    curves: Path | None = None
    """A folder of `experiments.curves` runs (its `--out`): a row that a curve there trained
    with this table's config, for at least the row's schedule, adopts the curve's checkpoint at
    the row's last step instead of training (`lrxr.paper.adopt`)."""
    results: Path | None = None
    """A folder (in the repository, say) that gets a copy of each finished model's
    `result.json` and `episodes.json` as soon as they exist, and of the table's JSON, Markdown
    and figure; the checkpoints stay in `--out`. A model finished there but not in `--out`
    (another machine's run) is read back from it, not retrained."""
    rescore: Path | None = None
    """Another `--out` of this table, with its checkpoints: score its finished models on this
    run's validation splits, training nothing (say, on a larger val_unseen:
    `--world.unseen-houses 20 --world.val-unseen-instructions 1000`). Their config must be
    this one apart from the world's unseen houses and val_unseen instructions and
    `--loop.eval-batch-size` and `--loop.eval-max-episodes`."""
    aligned: Path | None = None
    """The aligned training file of a `--data` value that reads one (Table 3's `r2r-aligned`:
    R2R train in FG-R2R's format, `python -m experiments.align`; default: where that command
    writes it)."""


def start_config(spec: TableSpec, args: Sequence[str]) -> TableConfig:
    """The config the flags `args` apply to: the preset's (`--fast`, `--paper`, else
    `TableConfig()`), through the `preset` of the table's `--data` option when `args` names
    one (`TableSpec.data_options`)."""
    fast, paper = "--fast" in args, "--paper" in args
    if fast and paper:
        usage_error("--fast and --paper are two presets; choose one")
    default = fast_config() if fast else paper_config() if paper else TableConfig()
    peek = argparse.ArgumentParser(add_help=False)
    peek.add_argument("--data")
    data = peek.parse_known_args(args)[0].data
    option = spec.data_options.get(data)
    if option is None:
        return default
    return option.preset(default, "fast" if fast else "paper" if paper else "default")


def main(spec: TableSpec, argv: Sequence[str] | None, *, description: str) -> int:
    """Parses a table's command line, runs it and prints its Markdown table."""
    args = list(sys.argv[1:] if argv is None else argv)
    default = start_config(spec, args)
    command = cli(
        Command,
        args,
        default=Command(config=default),
        description=description,
        prog=f"python -m experiments.{spec.name}",
    )
    config = command.config
    if command.seeds is not None:
        if command.seeds < 1:
            usage_error(f"--seeds must be at least 1, got {command.seeds}")
        config = dataclasses.replace(
            config, train=dataclasses.replace(config.train, seeds=command.seeds)
        )
    preset = "-fast" if command.fast else "-paper" if command.paper else ""
    real = "" if config.data == "synthetic" else f"-{config.data}"
    out = command.out or Path("runs") / f"{spec.name}{real}{preset}"
    data_dir = None
    if config.data != "synthetic":
        data_dir = command.data_dir or find_data_dir()
        if data_dir is None:
            usage_error(f"--data-dir: {NO_DATA_MESSAGE}")
    option = spec.data_options.get(config.data)
    aligned = command.aligned or (option.default_aligned if option is not None else None)
    readers = [name for name, o in spec.data_options.items() if o.default_aligned is not None]
    if command.aligned is not None and config.data not in readers:
        with_data = f"--data {' or '.join(readers)}" if readers else "no --data value"
        usage_error(f"--aligned: {spec.name} reads an aligned file with {with_data}")
    # A table resumes by running again in the same folder: finished models are read back.
    resume = faults.resume_command(f"python -m experiments.{spec.name}", args, out, flag=None)
    try:
        numbers = parse_models(spec, command.models)
        writable_dir(out)
        if command.results is not None:
            writable_dir(command.results)
        with faults.exit_on_fault(resume=resume):
            say = functools.partial(print, flush=True)
            summary = run_table(
                spec,
                config,
                numbers,
                out,
                data_dir=data_dir,
                log=say,
                resume_command=resume,
                curves=command.curves,
                results=command.results,
                rescore=command.rescore,
                aligned=aligned,
            )
    except (ConfigError, DataError, FeatureError, GraphError) as err:
        usage_error(str(err))
    print()
    print((out / f"{spec.name}.md").read_text())
    print(f"wall time {summary['wall_time_s']:.0f}s; outputs in {out}/")
    return 0
