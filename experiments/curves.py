"""Learning curves of the paper tables' models: where training converges, and so the schedule
the tables run at.

    python -m experiments.curves [--il-models 9,13] [--rl-rewards focal_soft,sr] [--seeds 3]
                                 [--every 250] [--window 1000] [--min-gain 0.01]
                                 [--il-cap 3000] [--rl-cap 1500] [--fast]
                                 [--out ~/runs/curves] [--results DIR]
                                 [--data r2r-aligned [--aligned FILE] [--data-dir DIR]]

Each IL model of `--il-models` (Table 3's rows: #9 co, #13 sub + syn + co) trains with the
table's config (`lrxr.paper.tables.TableConfig`: the synthetic world, the CPU follower, 3 seeds
as one vmapped program) and is validated every `--every` updates on val_seen and val_unseen. It
stops when the seed-mean val_seen SR has not improved by `--min-gain` (1 point) over the last
`--window` (1,000) updates, or at `--il-cap`. Then the RL rewards of `--rl-rewards` (#17's soft
focal, #15's goal) continue #13 from its IL checkpoint at the IL schedule, under the same rule
(capped at `--rl-cap`). Only val_seen decides when a curve stops; val_unseen is only reported.

The schedule a curve gives is its stop step minus the window: past it the best val_seen SR
gained less than `min_gain`. The tables use one schedule for every row (as the paper does): the
longest IL schedule of the IL curves and the longest RL schedule of the RL curves.

Checkpoints (every validation, all kept, so RL can branch from any of them) go to `--out`
(default `runs/curves`); each finished curve is written to `--results` as `<name>.json` at
once, with `curves.json`, `curves.md` and `curves.png` (SR, nDTW, SA and LN against updates for
both splits) once all are there. A run stopped at any point continues from where it was, and a
finished curve is read back, never retrained. A table run with `--curves <out>` adopts these
checkpoints for the rows the curves trained (`lrxr.paper.adopt`) instead of training them again.

`--data r2r-aligned` trains the curves on Table 3's real-R2R reading (`experiments.table3`:
aligned R2R train, R2R val with FG-R2R's sub-paths, `table3.r2r_aligned_config`'s follower), so
that `table3 --data r2r-aligned --curves <out>` adopts them.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Literal

import numpy as np

from experiments import table3
from lrxr import faults, plots
from lrxr.checkpoint import Checkpointer
from lrxr.config import ConfigError, cli, to_dict, usage_error, writable_dir
from lrxr.data.location import NO_DATA_MESSAGE, find_data_dir
from lrxr.experiment_data import ExperimentData
from lrxr.paper.adopt import curve_name
from lrxr.paper.tables import (
    DataRequest,
    PaperModel,
    TableConfig,
    fast_config,
    model_setup,
    model_train_config,
)
from lrxr.tables import format_table
from lrxr.training.loop import initial_runner, make_train

__all__ = ["Curve", "CurvesCommand", "plateau", "run_curves", "schedule_of"]

METRICS = ("sr", "ndtw", "sa", "ln")
SELECTION = "val_seen/sr"  # the only metric that stops a curve


def plateau(steps: Sequence[int], values: Sequence[float], window: int, min_gain: float):
    """The first validation step `t` at which the best value so far exceeds the best up to
    `t - window` by less than `min_gain` (None if no step does yet).

    Steps before the curve's first `window` updates never stop it: their "best before" would be
    the untrained start."""
    steps, values = np.asarray(steps), np.asarray(values, dtype=float)
    for i, t in enumerate(steps):
        if t - window < steps[0]:
            continue
        before = values[steps <= t - window]
        if before.size and values[: i + 1].max() - before.max() < min_gain:
            return int(t)
    return None


@dataclasses.dataclass(frozen=True)
class Curve:
    """One learning curve: its validations and where its rule stopped it.

    Attributes:
      name: `il9`, `il13`, `rl13_focal_soft`, ...
      start: the update it starts from (0 for IL, the IL schedule for RL).
      records: one per validation: `step` and every `split/metric` value (seed means, and
        `split/metric/seed<s>` per seed).
      stop: the step the rule stopped it at; None when it ran to the cap.
      cap: the last step it was allowed.
      seconds: training and validation time of this process's part of it.
    """

    name: str
    start: int
    records: tuple[dict, ...]
    stop: int | None
    cap: int
    window: int
    seconds: float

    @property
    def schedule(self) -> int:
        """Updates (counted from `start`) after which the best val_seen SR gains less than
        `min_gain`: the stop step minus the window, or the whole length when capped."""
        end = self.cap if self.stop is None else self.stop - self.window
        return end - self.start

    def to_json(self) -> dict:
        return {**dataclasses.asdict(self), "schedule": self.schedule}

    @classmethod
    def from_json(cls, saved: Mapping) -> Curve:
        """The curve `to_json` wrote (its `schedule` is derived, so not read back)."""
        fields = {k: v for k, v in saved.items() if k != "schedule"}
        return cls(**{**fields, "records": tuple(fields["records"])})


def schedule_of(curves: Sequence[Curve]) -> int:
    """One schedule for several curves: the longest (every row gets as far as the slowest)."""
    return max(c.schedule for c in curves)


@dataclasses.dataclass(frozen=True)
class CurvesCommand:
    """`python -m experiments.curves`: which curves, their rule and caps."""

    il_models: str = "9,13"
    """Comma-separated IL model numbers of Table 3 (their pairs: `experiments.table3`)."""
    rl_rewards: str = "focal_soft,sr"
    """RL rewards continuing #13 (empty: none)."""
    branch: int = 13
    """The IL model the RL curves continue."""
    seeds: int = 3
    every: int = 250
    """Updates between validations (and checkpoints)."""
    window: int = 1000
    min_gain: float = 0.01
    """A curve stops when the best val_seen SR rose by less than this over `window` updates."""
    il_cap: int = 3000
    rl_cap: int = 1500
    fast: bool = False
    """A smoke run: the tables' `--fast` world, model and a tiny rule."""
    out: Path = Path("runs/curves")
    """Checkpoints and metrics logs (keep it outside the repository)."""
    results: Path | None = None
    """Where the curves' JSON, Markdown and figure go (default: `out`)."""
    data: Literal["synthetic", "r2r-aligned"] = "synthetic"
    """The synthetic world, or Table 3's aligned R2R (`experiments.table3`)."""
    aligned: Path = table3.ALIGNED_TRAIN
    """With `--data r2r-aligned`: the aligned R2R train file (`python -m experiments.align`)."""
    data_dir: Path | None = None
    """With `--data r2r-aligned`: the real data folder (default `$LRXR_DATA_DIR`, else
    ../shared/data)."""

    def table_config(self) -> TableConfig:
        """The table config the curves train with: the table's, or its `--fast` preset's."""
        config = fast_config() if self.fast else TableConfig()
        if self.data == "synthetic":
            return config
        return table3.r2r_aligned_config(config, "fast" if self.fast else "default")

    def request(self, pairs: frozenset[str]) -> DataRequest:
        """What `table3.load` is asked for: `pairs` of the synthetic world or the real data."""
        if self.data == "synthetic":
            return DataRequest(data_dir=None, pairs=pairs)
        data_dir = self.data_dir or find_data_dir()
        if data_dir is None:
            raise ConfigError(f"--data-dir: {NO_DATA_MESSAGE}")
        return DataRequest(data_dir=data_dir, pairs=pairs, aligned=self.aligned)


def _train_curve(
    name: str,
    model: PaperModel,
    data: ExperimentData,
    config: TableConfig,
    command: CurvesCommand,
    phase_lengths: tuple[int, int],
    start_from: Path | None,
    log: Callable[[str], None],
) -> Curve:
    """Trains one curve in validation-sized pieces, stopping when `plateau` says so."""
    il_end, rl_end = phase_lengths
    # The table's own setup and config for the row (RL: the table's one-hot reward sum, so
    # every RL curve shares one compiled program), at this curve's phase lengths.
    setup = model_setup(model, table3.TABLE, data)
    train = model_train_config(model, table3.TABLE, config.train)
    train = dataclasses.replace(
        train,
        seeds=command.seeds,
        il=dataclasses.replace(train.il, iterations=il_end),
        rl=dataclasses.replace(train.rl, iterations=rl_end),
    )
    loop = dataclasses.replace(
        config.loop,
        eval_every=command.every,
        save_every=command.every,
        keep_last=10**6,  # every validation's checkpoint: RL branches from any of them
        best_metric=SELECTION,
        progress=False,
        summary=False,
    )
    run_dir = command.out / name
    run_config = {"curve": name, **to_dict(dataclasses.replace(config, train=train, loop=loop))}
    trainer = make_train(train, setup, run_dir, loop=loop, run_config=run_config)
    start = None
    first = 0
    if rl_end:
        first = il_end
        if not (run_dir / "checkpoints").exists():
            start = _runner_at(trainer, train, start_from, il_end)
    cap = il_end + rl_end
    started = time.perf_counter()
    records: list[dict] = []
    stop = None
    for stop_at in range(first + command.every, cap + 1, command.every):
        result = trainer(resume=True, stop_at=stop_at, start=start)
        start = None  # only the first piece starts from the branch
        records = [r for r in result.history if r["step"] > first]
        steps = [first] + [r["step"] for r in records]
        sr = [-np.inf] + [r[SELECTION] for r in records]  # the start never counts as best
        log(f"{name}: step {records[-1]['step']} {SELECTION}={records[-1][SELECTION]:.3f}")
        stop = plateau(steps, sr, command.window, command.min_gain)
        if stop is not None:
            break
    return Curve(
        name=name,
        start=first,
        records=tuple(records),
        stop=stop,
        cap=cap,
        window=command.window,
        seconds=time.perf_counter() - started,
    )


def _runner_at(trainer, train, branch_dir: Path, step: int):
    """The branch curve's runner at `step` (its checkpoint there), to continue with RL."""
    checkpointer = Checkpointer(branch_dir / "checkpoints")
    if step not in checkpointer.all_steps():
        raise ConfigError(
            f"{branch_dir}: no checkpoint at step {step} (has {checkpointer.all_steps()})"
        )
    template = initial_runner(train, trainer.initial_params)
    return checkpointer.restore(step, template).state


def _read_or_train(path: Path, train: Callable[[], Curve], log) -> Curve:
    """A finished curve is read back from its result file; otherwise trained and written."""
    if path.exists():
        log(f"{path.stem}: read back from {path}")
        return Curve.from_json(json.loads(path.read_text()))
    curve = train()
    text = json.dumps(curve.to_json(), indent=1, default=float)
    faults.write_atomic(path, text, what=f"the {curve.name} curve")
    return curve


def run_curves(command: CurvesCommand, config: TableConfig, log=print) -> dict:
    """The IL curves, the IL schedule, then the RL curves from the branch at that schedule;
    writes every curve's JSON as it finishes and the summary files at the end."""
    results = command.results or command.out
    results.mkdir(parents=True, exist_ok=True)
    il_models = [int(n) for n in command.il_models.split(",") if n.strip()]
    rewards = [r for r in command.rl_rewards.split(",") if r.strip()]
    if rewards and command.branch not in il_models:
        raise ConfigError(f"--branch {command.branch} must be one of --il-models")
    pairs = frozenset(p for n in il_models for p in table3.TABLE.model(n).pairs)
    data: ExperimentData = table3.load(config, command.request(pairs), log)
    curves: dict[str, Curve] = {}
    for number in il_models:
        model = table3.TABLE.model(number)
        name = curve_name(model)
        curves[name] = _read_or_train(
            results / f"{name}.json",
            lambda model=model, name=name: _train_curve(
                name, model, data, config, command, (command.il_cap, 0), None, log
            ),
            log,
        )
    il_schedule = schedule_of(list(curves.values()))
    rows = {m.reward: m for m in table3.TABLE.models if m.branch == command.branch}
    for reward in rewards:
        if reward not in rows:
            raise ConfigError(
                f"--rl-rewards {reward!r}: the RL rows from #{command.branch} have "
                f"{', '.join(r for r in rows if r)}"
            )
        name = curve_name(rows[reward])
        curves[name] = _read_or_train(
            results / f"{name}.json",
            lambda model=rows[reward], name=name: _train_curve(
                name,
                model,
                data,
                config,
                command,
                (il_schedule, command.rl_cap),
                command.out / curve_name(table3.TABLE.model(command.branch)),
                log,
            ),
            log,
        )
    rl_curves = [c for c in curves.values() if c.start > 0]
    summary = {
        "il_schedule": il_schedule,
        "rl_schedule": schedule_of(rl_curves) if rl_curves else None,
        "rule": {
            "metric": SELECTION,
            "window": command.window,
            "min_gain": command.min_gain,
            "every": command.every,
            "il_cap": command.il_cap,
            "rl_cap": command.rl_cap,
        },
        "seeds": command.seeds,
        "curves": {name: c.to_json() for name, c in curves.items()},
    }
    faults.write_atomic(
        results / "curves.json", json.dumps(summary, indent=1, default=float), what="the curves"
    )
    faults.write_atomic(results / "curves.md", markdown(summary), what="the curves' table")
    draw(curves, results / "curves.png")
    return summary


def markdown(summary: Mapping) -> str:
    """The stop step and schedule of every curve, and each validation's seed means."""
    rule = summary["rule"]
    lines = [
        "# Learning curves: where the tables' training converges",
        "",
        f"Rule: a curve stops when the seed-mean {rule['metric']} has not improved by "
        f"{100 * rule['min_gain']:.0f} point over {rule['window']} updates (validated every "
        f"{rule['every']}; caps: IL {rule['il_cap']}, RL {rule['rl_cap']} updates from the IL "
        f"schedule). {summary['seeds']} seeds.",
        "",
        f"**Schedule for the tables: IL {summary['il_schedule']} updates, RL "
        f"{summary['rl_schedule']} updates.**",
        "",
    ]
    rows = []
    for name, curve in summary["curves"].items():
        stop = curve["stop"]
        rows.append(
            {
                "curve": name,
                "from": curve["start"],
                "stopped at": "cap " + str(curve["cap"]) if stop is None else stop,
                "schedule": curve["schedule"],
                "best val_seen SR": max(100 * r[SELECTION] for r in curve["records"]),
                "minutes": curve["seconds"] / 60,
            }
        )
    lines += [format_table(rows, list(rows[0]), title="Curves"), ""]
    for name, curve in summary["curves"].items():
        table = [
            {"step": r["step"]}
            | {
                f"{split} {m}": r[f"{split}/{m}"] if m == "ln" else 100 * r[f"{split}/{m}"]
                for split in ("val_seen", "val_unseen")
                for m in METRICS
                if f"{split}/{m}" in r
            }
            for r in curve["records"]
        ]
        lines += [format_table(table, list(table[0]), title=name), ""]
    return "\n".join(lines)


def draw(curves: Mapping[str, Curve], path: Path) -> Path:
    """SR, nDTW, SA and LN against updates: a line per curve and split (seed mean) with the
    seeds' range as a band."""
    plt = plots.pyplot()
    fig = plt.figure(figsize=(14, 3.6))
    axes = fig.subplots(1, len(METRICS))
    for ax, metric in zip(axes, METRICS, strict=True):
        for name, curve in curves.items():
            for split, style in (("val_seen", "-"), ("val_unseen", "--")):
                key = f"{split}/{metric}"
                records = [r for r in curve.records if key in r]
                if not records:
                    continue
                scale = 1 if metric == "ln" else 100
                steps = [r["step"] for r in records]
                mean = [scale * r[key] for r in records]
                seeds = sorted(k for k in records[0] if k.startswith(key + "/seed"))
                (line,) = ax.plot(steps, mean, style, label=f"{name} {split}")
                if seeds:
                    per_seed = np.array([[scale * r[k] for k in seeds] for r in records])
                    ax.fill_between(
                        steps, per_seed.min(1), per_seed.max(1), color=line.get_color(), alpha=0.15
                    )
        ax.set_xlabel("updates")
        ax.set_title(metric.upper() if metric != "ndtw" else "nDTW")
    axes[0].legend(fontsize=6)
    fig.tight_layout()
    return plots.save_figure(fig, path)


def main(argv: Sequence[str] | None = None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    command = cli(CurvesCommand, args, description=__doc__, prog="python -m experiments.curves")
    config = command.table_config()
    try:
        writable_dir(command.out)
        resume = faults.resume_command("python -m experiments.curves", args, command.out, flag=None)
        with faults.exit_on_fault(resume=resume):
            say = functools.partial(print, flush=True)
            summary = run_curves(command, config, log=say)
    except ConfigError as err:
        usage_error(str(err))
    results = command.results or command.out
    print((results / "curves.md").read_text())
    print(f"schedule: IL {summary['il_schedule']}, RL {summary['rl_schedule']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
