"""Issue 37's levers for the image-free R2R follower, each run with 3 vmapped seeds and
compared with the baseline's 3 by a paired bootstrap.

    python -m experiments.r2r_levers --lever NAME [--out DIR] [--results DIR] [--data DIR]
        [--il-iterations 2000] [--rl-iterations 1500] [--seeds 3] [--fast]
        [--augmented FILE] [--fine-grained FILE] [--follower.train.batch-size 64 ...]
    python -m experiments.r2r_levers --compare [--results DIR] [--draws 4000]

`--lever NAME` trains `experiments.r2r`'s follower (its `R2RConfig`: geometric features, model,
batch, IL by student forcing then RL with the fidelity reward) at `--il-iterations` +
`--rl-iterations` with `--seeds` seeds as one vmapped program, with one lever of `LEVERS` on
(`baseline`: none), and scores it on the whole R2R val_seen / val_unseen (and FG-R2R's
re-initialization) by `experiments.r2r.run`. Checkpoints and logs go to `--out/NAME` (running
the command again resumes there); `--results/NAME` gets `episodes.json` (per seed and episode),
`r2r.json`, `r2r.md` and, last, `result.json` (per seed, mean and std of every metric, the
config), which marks the lever done: a finished lever is read back, never retrained, and a
folder made with another config is an error naming it. Seed `s` of every lever starts from the
parameters and keys of seed `s` of the baseline (`--train.seed`), so levers that change
nothing in the model or data order (the losses) are paired to the seed.

`--compare` reads `--results/baseline` and every lever's folder and writes `levers.json` and
`LEVERS.md` there: per lever, its val_unseen SR, SPL and nDTW minus the baseline's with the 95%
paired bootstrap interval (`lrxr.stats.paired_difference`: the episodes resampled together for
both runs, the seeds of each apart) and a verdict (`lrxr.stats.verdict`: helps, hurts,
inconclusive); a lever not yet run is listed as such.
"""

from __future__ import annotations

import dataclasses
import json
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Annotated, Literal, get_args

import numpy as np
import tyro

from experiments import r2r
from experiments.table3 import ALIGNED_TRAIN
from lrxr import faults, stats
from lrxr.checkpoint import read_config
from lrxr.config import ConfigError, cli, to_dict, usage_error, writable_dir
from lrxr.data import DataError
from lrxr.data.location import NO_DATA_MESSAGE, find_data_dir
from lrxr.paper.episodes import read_episodes
from lrxr.tables import format_table

__all__ = [
    "LEVERS",
    "METRICS",
    "Command",
    "Lever",
    "LeversConfig",
    "compare",
    "fast_config",
    "lever_config",
    "main",
    "markdown",
    "run_lever",
]

SPLIT = "val_unseen"
METRICS = ("sr", "spl", "ndtw")
RESULT_FILE = "result.json"
LeverName = Literal[
    "baseline",
    "augmented-finetune",
    "augmented-small",
    "stop-weight",
    "progress-monitor",
    "graph",
    "fine-grained",
]


@dataclasses.dataclass(frozen=True)
class LeversConfig:
    """The follower and schedule every lever shares, and each lever's setting."""

    follower: r2r.R2RConfig = r2r.R2RConfig()
    il_iterations: int = 2000
    """IL updates (they replace `follower.train.il.iterations`)."""
    rl_iterations: int = 1500
    """RL updates after IL (`follower.train.rl.iterations`)."""
    seeds: int = 3
    """Seeds per lever, trained as one vmapped program (`follower.train.seeds`)."""
    augmented: str = "~/runs/speaker/R2R_augmented.json"
    """The speaker's augmented pairs (`python -m experiments.speaker augment`)."""
    augmented_share: float = 0.5
    """`augmented-finetune`: the share of augmented pairs before the fine-tuning."""
    small_share: float = 0.25
    """`augmented-small`: the smaller share of augmented pairs."""
    stop_weight: float = 3.0
    """`stop-weight`: `ILConfig.stop_weight`."""
    progress_weight: float = 0.5
    """`progress-monitor`: `ILConfig.progress_weight` (Ma et al. 2019's lambda)."""
    fine_grained: str = str(ALIGNED_TRAIN)
    """The aligned R2R train file (`python -m experiments.align`)."""
    fine_grained_share: float = 0.3
    """`fine-grained`: the share of its sub pairs."""

    def __post_init__(self):
        if self.seeds < 1 or self.il_iterations < 0 or self.rl_iterations < 0:
            raise ConfigError(
                f"--seeds must be at least 1 (got {self.seeds}), --il-iterations and "
                f"--rl-iterations at least 0 (got {self.il_iterations}, {self.rl_iterations})"
            )


@dataclasses.dataclass(frozen=True)
class Lever:
    """One lever: what it is, and the follower's config with it on."""

    description: str
    apply: Callable[[r2r.R2RConfig, LeversConfig], r2r.R2RConfig]


def _il(follower: r2r.R2RConfig, **changes) -> r2r.R2RConfig:
    train = follower.train
    return dataclasses.replace(
        follower, train=dataclasses.replace(train, il=dataclasses.replace(train.il, **changes))
    )


def _augmented(follower: r2r.R2RConfig, config: LeversConfig, share: float) -> r2r.R2RConfig:
    """Augmented pairs at `share` in the IL phase, the human pairs alone from its end on."""
    return dataclasses.replace(
        follower,
        augmented=str(Path(config.augmented).expanduser()),
        augmented_share=share,
        augmented_until=config.il_iterations,
    )


LEVERS: dict[str, Lever] = {
    "baseline": Lever("experiments.r2r's follower, no lever", lambda f, c: f),
    "augmented-finetune": Lever(
        "speaker-augmented pairs at --augmented-share during IL, then the human pairs alone "
        "(RL included)",
        lambda f, c: _augmented(f, c, c.augmented_share),
    ),
    "augmented-small": Lever(
        "speaker-augmented pairs at --small-share during IL, then the human pairs alone",
        lambda f, c: _augmented(f, c, c.small_share),
    ),
    "stop-weight": Lever(
        "the STOP steps' cross-entropy weighted --stop-weight (IL terms)",
        lambda f, c: _il(f, stop_weight=c.stop_weight),
    ),
    "progress-monitor": Lever(
        "a progress monitor on the decoder state, its MSE weighted --progress-weight in IL",
        lambda f, c: _il(
            dataclasses.replace(f, policy=dataclasses.replace(f.policy, progress_monitor=True)),
            progress_weight=c.progress_weight,
        ),
    ),
    "graph": Lever(
        "graph channels (degree and spread one step away) and the distance walked as input",
        lambda f, c: dataclasses.replace(
            f, graph_channels=True, policy=dataclasses.replace(f.policy, walked_input=True)
        ),
    ),
    "fine-grained": Lever(
        "R2R train's aligned sub-instruction pairs at --fine-grained-share",
        lambda f, c: dataclasses.replace(
            f,
            fine_grained=str(Path(c.fine_grained).expanduser()),
            fine_grained_share=c.fine_grained_share,
        ),
    ),
}
assert tuple(LEVERS) == get_args(LeverName)


def lever_config(name: str, config: LeversConfig) -> r2r.R2RConfig:
    """The follower's `R2RConfig` of lever `name`: the shared schedule and seeds, no
    baselines scored, and the lever's change."""
    if name not in LEVERS:
        raise ConfigError(f"--lever {name!r}: choose from {', '.join(LEVERS)}")
    follower = config.follower
    train = follower.train
    base = dataclasses.replace(
        follower,
        baselines=False,
        train=dataclasses.replace(
            train,
            seeds=config.seeds,
            il=dataclasses.replace(train.il, iterations=config.il_iterations),
            rl=dataclasses.replace(train.rl, iterations=config.rl_iterations),
        ),
    )
    return LEVERS[name].apply(base, config)


def fast_config() -> LeversConfig:
    """A smoke run: `experiments.r2r`'s (640 training instructions, 21 paths per val split),
    IL 20 + RL 10, 2 seeds."""
    return LeversConfig(follower=r2r.fast_config(), il_iterations=20, rl_iterations=10, seeds=2)


# ----------------------------------------------------------------------------- one lever


def _statistics(results: Mapping, seeds: int) -> dict:
    """Per split, each metric of the trained agent per seed, its mean and population std."""
    out = {}
    for split, values in results["r2r"][r2r.OURS].items():
        metrics = [k for k in values if "/" not in k]
        per_seed = {
            m: [float(values[m] if seeds == 1 else values[f"{m}/seed{s}"]) for s in range(seeds)]
            for m in metrics
        }
        out[split] = {
            "per_seed": per_seed,
            "mean": {m: float(np.mean(v)) for m, v in per_seed.items()},
            "std": {m: float(np.std(v)) for m, v in per_seed.items()},
        }
    return out


def _read_back(path: Path, expected: dict) -> dict | None:
    if not path.exists():
        return None
    saved = json.loads(path.read_text())
    if saved.get("config") != expected:
        raise ConfigError(
            f"{path} was written with another config; use another --results or remove it"
        )
    return saved


def run_lever(
    name: str,
    config: LeversConfig,
    data: Path,
    out: Path,
    results: Path,
    *,
    log: Callable[[str], None] = print,
    resume_command: str | None = None,
) -> dict:
    """Trains (or reads back) lever `name` and writes its results (the module docstring);
    returns its `result.json` content."""
    follower = lever_config(name, config)
    expected = to_dict(follower)
    lever_results = results / name
    saved = _read_back(lever_results / RESULT_FILE, expected)
    if saved is not None:
        log(f"{name}: read back from {lever_results / RESULT_FILE}")
        return saved
    run_dir = out / name
    trained = read_config(run_dir / "checkpoints")
    if trained is not None and trained != expected:
        raise ConfigError(
            f"{run_dir}: its checkpoints were trained with another config; use another --out "
            "or remove the folder"
        )
    log(f"{name}: {LEVERS[name].description}")
    found = r2r.run(follower, data, run_dir, resume=True, log=log, resume_command=resume_command)
    summary = {
        "lever": name,
        "description": LEVERS[name].description,
        "seeds": found["seeds"],
        "step": found["step"],
        "splits": _statistics(found, follower.train.seeds),
        "train_seconds": found["train_seconds"],
        "wall_seconds": found["wall_seconds"],
        "config": expected,
    }
    with faults.in_run(run_dir / "checkpoints", resume_command):
        r2r.write_results(lever_results, found)
        text = json.dumps(summary, indent=2, default=float) + "\n"
        faults.write_atomic(lever_results / RESULT_FILE, text, what=f"{name}'s result")
    return summary


# ----------------------------------------------------------------------------- comparison


def _verdict(interval: stats.Interval) -> str:
    return {"holds": "helps", "reversed": "hurts", "inconclusive": "inconclusive"}[
        stats.verdict(interval, "above")
    ]


def compare(results: Path, *, draws: int = 4000, seed: int = 0) -> dict:
    """Every lever's val_unseen SR, SPL and nDTW against the baseline's, from the
    `episodes.json` files under `results` (the module docstring).

    Raises:
      FileNotFoundError: the baseline has no per-episode results.
      ValueError: a lever scored on other episodes than the baseline (naming its file).
    """
    base_path = results / "baseline" / r2r.EPISODES_FILE
    baseline = read_episodes(base_path).split(SPLIT)
    levers = {}
    for name, lever in LEVERS.items():
        if name == "baseline":
            continue
        path = results / name / r2r.EPISODES_FILE
        if not path.exists():
            levers[name] = {"description": lever.description, "missing": str(path)}
            continue
        found = read_episodes(path)
        split = found.split(SPLIT)
        if split.instruction_ids != baseline.instruction_ids:
            raise ValueError(f"{path}: {SPLIT} holds other episodes than {base_path}")
        rows = {}
        for metric in METRICS:
            a, b = split.metric(metric), baseline.metric(metric)
            interval = stats.paired_difference(a, b, draws=draws, seed=seed)
            rows[metric] = {
                "lever": a.value(),
                "baseline": b.value(),
                "lever_per_seed": a.per_seed().tolist(),
                "difference": interval.estimate,
                "low": interval.low,
                "high": interval.high,
                "verdict": _verdict(interval),
            }
        levers[name] = {
            "description": lever.description,
            "seeds": list(found.seeds),
            "step": found.step,
            "metrics": rows,
        }
    base = read_episodes(base_path)
    return {
        "split": SPLIT,
        "episodes": len(baseline.instruction_ids),
        "draws": draws,
        "seed": seed,
        "baseline": {
            "seeds": list(base.seeds),
            "step": base.step,
            **{m: baseline.metric(m).value() for m in METRICS},
            **{f"{m}_per_seed": baseline.metric(m).per_seed().tolist() for m in METRICS},
        },
        "levers": levers,
    }


def markdown(result: Mapping) -> str:
    """`LEVERS.md` from `compare`'s result: one row per lever, differences in points."""
    base = result["baseline"]
    rows = []
    for name, lever in result["levers"].items():
        row = {"lever": name}
        if "missing" in lever:
            rows.append({**row, "seeds": "not run"})
            continue
        row["seeds"] = len(lever["seeds"])
        for metric, found in lever["metrics"].items():
            label = metric.upper()
            row[f"{label}"] = f"{100 * found['lever']:.1f}"
            row[f"{label} - base [95% CI]"] = (
                f"{100 * found['difference']:+.1f} "
                f"[{100 * found['low']:+.1f}, {100 * found['high']:+.1f}] {found['verdict']}"
            )
        rows.append(row)
    columns = ["lever", "seeds"]
    for metric in METRICS:
        columns += [metric.upper(), f"{metric.upper()} - base [95% CI]"]
    described = [f"- `{name}`: {lever['description']}" for name, lever in result["levers"].items()]
    baseline = ", ".join(f"{m.upper()} {100 * base[m]:.1f}" for m in METRICS)
    return "\n".join(
        [
            "# The image-free R2R follower's levers against the baseline (issue 37)",
            "",
            "Generated by `python -m experiments.r2r_levers --compare`; do not edit by hand.",
            "",
            f"{result['split']}, {result['episodes']} episodes; the baseline "
            f"({len(base['seeds'])} seeds, step {base['step']}): {baseline}. Values in points; "
            "a difference is the lever minus the baseline with its 95% paired bootstrap "
            f"interval ({result['draws']} draws, seed {result['seed']}: the episodes resampled "
            "together for both runs, the seeds of each apart); *helps* / *hurts* when the "
            "whole interval lies above / below 0.",
            "",
            format_table(rows, columns),
            "",
            *described,
            "",
        ]
    )


# ----------------------------------------------------------------------------- command line


@dataclasses.dataclass(frozen=True)
class Command:
    """The command line: one lever to run, or the comparison."""

    config: Annotated[LeversConfig, tyro.conf.arg(name="")] = LeversConfig()
    lever: LeverName | None = None
    """The lever to train and score (`baseline`: none)."""
    compare: bool = False
    """Compare every lever run so far with the baseline (no training)."""
    fast: bool = False
    """A smoke run (`fast_config`: the defaults the other flags start from)."""
    out: Path = Path("runs/r2r_levers")
    """The levers' checkpoints and logs (`OUT/NAME`); running again here resumes."""
    results: Path = Path("experiments/results/r2r_levers")
    """Each lever's results (`RESULTS/NAME`), and `LEVERS.md` / `levers.json`."""
    data: Path | None = None
    """The real data folder (default `$LRXR_DATA_DIR`, else ../shared/data)."""
    draws: int = 4000
    """Bootstrap draws per comparison (`--compare`)."""
    bootstrap_seed: int = 0
    """The bootstrap's seed (`--compare`)."""


def _compare(command: Command) -> int:
    if command.draws < 100:
        usage_error(f"--draws must be at least 100, got {command.draws}")
    try:
        result = compare(command.results, draws=command.draws, seed=command.bootstrap_seed)
    except (FileNotFoundError, KeyError, ValueError) as err:
        usage_error(str(err).strip("'\""))
    text = markdown(result)
    with faults.exit_on_fault():
        faults.write_atomic(
            command.results / "levers.json",
            json.dumps(result, indent=2) + "\n",
            what="the comparison",
        )
        faults.write_atomic(command.results / "LEVERS.md", text, what="the comparison's table")
    print(text)
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Parses the command line, runs one lever or the comparison (the module docstring)."""
    args = list(sys.argv[1:] if argv is None else argv)
    default = Command(config=fast_config() if "--fast" in args else LeversConfig())
    try:
        command = cli(
            Command,
            args,
            default=default,
            description=__doc__,
            prog="python -m experiments.r2r_levers",
        )
    except ConfigError as err:  # `LeversConfig.__post_init__`'s
        usage_error(str(err))
    if (command.lever is None) == (not command.compare):
        usage_error("give one of --lever NAME and --compare")
    if command.compare:
        return _compare(command)
    data = command.data or find_data_dir()
    if data is None:
        usage_error(f"--data: {NO_DATA_MESSAGE}")
    started = time.perf_counter()
    resume = faults.resume_command("python -m experiments.r2r_levers", args, command.out, flag=None)
    try:
        writable_dir(command.out)
        writable_dir(command.results)  # before hours of training, not after
        with faults.exit_on_fault(resume=resume):
            summary = run_lever(
                command.lever,
                command.config,
                data,
                command.out,
                command.results,
                log=lambda m: print(m, flush=True),
                resume_command=resume,
            )
    except (ConfigError, DataError) as err:
        usage_error(str(err))
    shown = summary["splits"][SPLIT]["mean"]
    print(
        f"{command.lever}: {SPLIT} "
        + " ".join(f"{m.upper()} {shown[m]:.3f}" for m in METRICS)
        + f" ({len(summary['seeds'])} seeds; {time.perf_counter() - started:.0f}s)"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
