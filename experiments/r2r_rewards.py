"""RL rewards compared on real R2R: seeds of each reward branched from one IL checkpoint.

    python -m experiments.r2r_rewards [--fast] [--out DIR] [--results DIR] [--data DIR]
        [--il-iterations 2000] [--rl-iterations 1000] [--rewards goal,ndtw,fidelity]
        [--seeds 2] [--follower.train.batch-size 64 ...]

The image-free follower of `experiments.r2r` (its `R2RConfig`: geometric features, model,
batch, IL by student forcing, RL il_weight and learning rate) trains ONE IL phase on R2R train,
kept under `--out/il/`; then, for each reward of `--rewards` (`RLConfig.reward` terms: `goal`
is SR, `fidelity` is nDTW + SR), `--seeds` RL runs branch from that checkpoint
(`lrxr.training.branching`: the same parameters and optimizer state, seed `s` with key
`fold_in(IL key, s)`, so seed `s` of every reward draws the same batches) and train
`--rl-iterations` updates as one vmapped program. Every reward's run sums all the rewards'
terms weighted one-hot (`TrainSetup.reward_weights`), so they share one compiled RL program.
Each seed, and the IL start, is scored on the whole R2R val_seen / val_unseen by the loop's
validation at its phase end (`lrxr.training.validation.validate`: the evaluator of
`experiments.r2r`).

Writes `rewards.json` (per reward and split: every metric per seed, mean and population std
over seeds; the IL start's row; wall times and RL updates/s) and `rewards.md` to `--results`
(default `--out`). Resumes by running again: a finished stage (`<out>/<stage>/result.json`) is
read back, an unfinished one continues from its latest checkpoint, and the IL checkpoint is
never retrained; a stage written with another config is an error naming its folder (the
reward list is part of every RL stage's config, as their shared program sums its terms).
"""

from __future__ import annotations

import dataclasses
import json
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Annotated

import numpy as np
import tyro

from experiments.r2r import R2RConfig
from experiments.r2r import fast_config as r2r_fast_config
from lrxr import faults
from lrxr.checkpoint import read_config
from lrxr.config import ConfigError, cli, to_dict, usage_error, writable_dir
from lrxr.data import DataError
from lrxr.data.location import NO_DATA_MESSAGE, find_data_dir
from lrxr.experiment_data import RealDataConfig, RealFiles, assemble, open_real
from lrxr.metrics_log import read_jsonl
from lrxr.tables import format_table
from lrxr.training import branch_keys, branch_seeds
from lrxr.training.loop import LoopConfig, TrainSetup, Validation, make_train, steps_done, validate
from lrxr.training.updates import REWARD_TERMS, TrainConfig

__all__ = [
    "Command",
    "RewardsConfig",
    "compare_rewards",
    "fast_config",
    "load_setup",
    "main",
    "markdown",
    "run",
    "split_statistics",
    "updates_per_second",
]

SHOWN = ("sr", "spl", "ndtw", "sdtw", "ne")  # rewards.md's columns (rewards.json has them all)
SPLITS = ("val_seen", "val_unseen")


@dataclasses.dataclass(frozen=True)
class RewardsConfig:
    """The comparison: the follower and its data (`experiments.r2r`), the two phases' lengths
    (they replace `follower.train.il/rl.iterations`), the rewards and the seeds per reward."""

    follower: R2RConfig = R2RConfig()
    il_iterations: int = 2000
    """IL updates of the one IL phase (`experiments.r2r`'s committed run: 2,000)."""
    rl_iterations: int = 1000
    """RL updates of every seed of every reward, after the IL phase."""
    rewards: str = "goal,ndtw,fidelity"
    """Comma-separated `RLConfig.reward` terms, one RL run of `seeds` seeds each."""
    seeds: int = 2
    """RL runs per reward, branched from the IL checkpoint and trained as one program."""

    def __post_init__(self):
        self.reward_names()
        if self.seeds < 1 or self.il_iterations < 0 or self.rl_iterations < 0:
            raise ConfigError(
                f"--seeds must be at least 1 (got {self.seeds}), --il-iterations and "
                f"--rl-iterations at least 0 (got {self.il_iterations}, {self.rl_iterations})"
            )

    def reward_names(self) -> tuple[str, ...]:
        """`rewards` as a tuple.

        Raises:
          ConfigError: an unknown or repeated name, or none.
        """
        names = tuple(n.strip() for n in self.rewards.split(",") if n.strip())
        unknown = [n for n in names if n not in REWARD_TERMS]
        if not names or unknown or len(set(names)) != len(names):
            raise ConfigError(
                f"--rewards {self.rewards!r}: distinct names from {', '.join(REWARD_TERMS)}"
            )
        return names


def fast_config() -> RewardsConfig:
    """A smoke run: `experiments.r2r`'s (640 training instructions, 21 paths per val split)
    with IL 20 and RL 10."""
    return RewardsConfig(follower=r2r_fast_config(), il_iterations=20, rl_iterations=10)


def _stage_configs(config: RewardsConfig) -> tuple[TrainConfig, TrainConfig]:
    """The IL run's config (one seed, no RL) and the config every reward's RL run shares."""
    train = config.follower.train
    il = dataclasses.replace(train.il, iterations=config.il_iterations)
    il_config = dataclasses.replace(
        train, seeds=1, il=il, rl=dataclasses.replace(train.rl, iterations=0)
    )
    rl = dataclasses.replace(
        train.rl, iterations=config.rl_iterations, reward="+".join(config.reward_names())
    )
    return il_config, dataclasses.replace(train, seeds=config.seeds, il=il, rl=rl)


def _loop(loop: LoopConfig) -> LoopConfig:
    """Validation only at each phase end, on the whole val splits: it is the result."""
    return dataclasses.replace(loop, eval_every=10**9, eval_max_episodes=None, summary=False)


# ----------------------------------------------------------------------------- the comparison


def split_statistics(validation: Validation) -> dict:
    """Per split: each metric per seed, its mean and population std over the seeds (one seed:
    a list of one, std 0)."""
    out = {}
    for split, (values, _, _) in validation.splits.items():
        per_seed = values if isinstance(values, list) else [values]
        found = {m: [float(v[m]) for v in per_seed] for m in per_seed[0]}
        out[split] = {
            "per_seed": found,
            "mean": {m: float(np.mean(v)) for m, v in found.items()},
            "std": {m: float(np.std(v)) for m, v in found.items()},
        }
    return out


def updates_per_second(metrics_path: Path, phase: str) -> float | None:
    """The median rate of a run's chunks of `phase` after its first, from the wall times its
    `metrics.jsonl` logs after each chunk (the first chunk's time would include compiling; a
    last, shorter chunk is left out, as it runs a whole chunk's scan); None with no such chunk."""
    records = read_jsonl(metrics_path) if metrics_path.exists() else []
    records = [r for r in records if r["phase"] == phase]
    pairs = [
        (b["step"] - a["step"], b["wall_time"] - a["wall_time"])
        for a, b in zip(records, records[1:], strict=False)
    ]
    whole = max((steps for steps, _ in pairs), default=0)
    rates = [steps / seconds for steps, seconds in pairs if steps == whole and seconds > 0]
    return float(np.median(rates)) if rates else None


def _stage_result(stage_dir: Path, run_config: dict) -> dict | None:
    """A finished stage's `result.json` (None: unfinished), after checking that it and its
    checkpoints were made by this config."""
    expected = json.loads(json.dumps(run_config))
    trained = read_config(stage_dir / "checkpoints")
    if trained is not None and trained != expected:
        raise ConfigError(
            f"{stage_dir}: its checkpoints were trained with another config; use another --out "
            f"or remove the folder"
        )
    path = stage_dir / "result.json"
    if not path.exists():
        return None
    saved = json.loads(path.read_text())
    if saved.get("config") != expected:
        raise ConfigError(
            f"{path} was written with another config; use another --out or remove the folder"
        )
    return saved


def _finish(trainer, result, setup, loop, train: TrainConfig) -> Validation:
    """The validation at the run's last step: the loop's own, or (a run resumed at its last
    step validates nothing) `validate` of the same parameters with the same keys."""
    step = steps_done(result.runner)
    validation = result.last_validation
    if validation is None or validation.step != step:
        validation = validate(step, trainer.eval_policy, result.runner.params, setup, loop, train)
    return validation


def _write_result(stage_dir: Path, summary: dict, resume_command: str | None) -> None:
    with faults.in_run(stage_dir / "checkpoints", resume_command):
        text = json.dumps(summary, indent=2, default=float)
        faults.write_atomic(stage_dir / "result.json", text, what=f"{stage_dir.name}'s result")


def compare_rewards(
    setup: TrainSetup,
    config: RewardsConfig,
    out: Path,
    *,
    shared: Mapping | None = None,
    log: Callable[[str], None] = print,
    resume_command: str | None = None,
) -> dict:
    """Trains (or reads back) the IL stage `out/il` and each reward's stage `out/rl_<reward>`.

    Args:
      setup: the data and model; `setup.validation` holds the splits every stage is scored on.
      config: the follower's training settings, schedule, rewards and seeds.
      out: the stages' folders (checkpoints, metrics.jsonl, result.json).
      shared: what else decides the runs (data, model), stored in each stage's config.
      resume_command: what a signal's stop or a failed write names as the way to continue.

    Returns:
      `{"il": IL stage summary, "rewards": {reward: stage summary}, ...}`.
    """
    rewards = config.reward_names()
    il_config, rl_config = _stage_configs(config)
    loop = _loop(config.follower.loop)
    base = {**(shared or {}), "loop": to_dict(loop)}
    il_run = {**base, "stage": "il", "train": to_dict(il_config)}
    rl_runs = {
        reward: {**base, "stage": f"rl_{reward}", "reward": reward, "train": to_dict(rl_config)}
        for reward in rewards
    }
    il_dir = out / "il"
    il_summary = _stage_result(il_dir, il_run)
    if il_summary is not None:
        log(f"il: read back from {il_dir / 'result.json'}")
    summaries = {r: _stage_result(out / f"rl_{r}", rl_runs[r]) for r in rewards}
    for reward, summary in summaries.items():
        if summary is not None:
            log(f"rl_{reward}: read back from {out / f'rl_{reward}' / 'result.json'}")
    options = dict(loop=loop, resume_command=resume_command)
    il_runner = None
    if il_summary is None or any(s is None for s in summaries.values()):
        # Trains the IL phase, continues it, or (finished) restores its last checkpoint.
        trainer = make_train(il_config, setup, il_dir, run_config=il_run, **options)
        result = trainer(resume=True)
        il_runner = result.runner
        if il_summary is None:
            validation = _finish(trainer, result, setup, loop, il_config)
            il_summary = {
                "stage": "il",
                "step": validation.step,
                "splits": split_statistics(validation),
                "train_seconds": result.seconds,
                "il_updates_per_s": updates_per_second(il_dir / "metrics.jsonl", "il"),
                "config": il_run,
            }
            _write_result(il_dir, il_summary, resume_command)
        log(f"il: {steps_done(il_runner)} updates in {il_dir}")
    keys = None if il_runner is None else branch_keys(il_runner.key, config.seeds)
    for index, reward in enumerate(rewards):
        if summaries[reward] is not None:
            continue
        stage_dir = out / f"rl_{reward}"
        one_hot = [float(i == index) for i in range(len(rewards))]
        reward_setup = dataclasses.replace(setup, reward_weights=one_hot)
        trainer = make_train(
            rl_config, reward_setup, stage_dir, run_config=rl_runs[reward], **options
        )
        log(f"rl_{reward}: {config.seeds} seeds branched from the IL step {il_summary['step']}")
        # The branch, unless a checkpoint of this stage exists (then that resumes). One seed
        # trains the unbatched program, whose runner has no seed axis.
        start = (
            branch_seeds(il_runner, keys) if config.seeds > 1 else il_runner.replace(key=keys[0])
        )
        result = trainer(resume=True, start=start)
        validation = _finish(trainer, result, reward_setup, loop, rl_config)
        summaries[reward] = {
            "stage": f"rl_{reward}",
            "reward": reward,
            "seeds": list(range(config.seeds)),
            "keys": "seed s: jax.random.fold_in(the IL checkpoint's key, s)",
            "step": validation.step,
            "splits": split_statistics(validation),
            "train_seconds": result.seconds,
            "rl_updates_per_s": updates_per_second(stage_dir / "metrics.jsonl", "rl"),
            "config": rl_runs[reward],
        }
        _write_result(stage_dir, summaries[reward], resume_command)
    return {
        "il": il_summary,
        "rewards": summaries,
        "seeds": config.seeds,
        "il_iterations": config.il_iterations,
        "rl_iterations": config.rl_iterations,
    }


# ----------------------------------------------------------------------------- results


def _cell(stats: Mapping, metric: str) -> str:
    mean, std = stats["mean"].get(metric), stats["std"].get(metric)
    return "n/a" if mean is None else f"{mean:.3f} ± {std:.3f}"


def markdown(results: Mapping) -> str:
    """Per split, the IL start and each reward as mean ± std over seeds; then every seed."""
    rows = [("IL start", 1, results["il"])] + [
        (reward, len(s["seeds"]), s) for reward, s in results["rewards"].items()
    ]
    parts = [
        f"# RL rewards on R2R: IL {results['il_iterations']} then RL "
        f"{results['rl_iterations']}, {results['seeds']} seeds per reward from one IL checkpoint",
        "",
        "SR, SPL, nDTW, SDTW as fractions, NE in metres; mean ± population std over seeds.",
        "",
    ]
    splits = list(results["il"]["splits"])
    columns = [f"{split} {m.upper()}" for split in splits for m in SHOWN]
    table = [
        {
            "RL reward": name,
            "seeds": seeds,
            **{f"{sp} {m.upper()}": _cell(s["splits"][sp], m) for sp in splits for m in SHOWN},
        }
        for name, seeds, s in rows
    ]
    parts += [format_table(table, ["RL reward", "seeds", *columns]), ""]
    per_seed = [
        {
            "RL reward": name,
            "seed": seed,
            **{
                f"{sp} {m.upper()}": s["splits"][sp]["per_seed"][m][seed]
                for sp in splits
                for m in SHOWN
            },
        }
        for name, seeds, s in rows
        for seed in range(seeds)
    ]
    parts += [format_table(per_seed, ["RL reward", "seed", *columns], title="every seed"), ""]
    return "\n".join(parts)


# ----------------------------------------------------------------------------- real data


def _first_paths(episodes, count: int | None):
    """The episodes of the first `count` reference paths, in file order (None: all)."""
    if count is None:
        return list(episodes)
    kept = set(list(dict.fromkeys(e.path_id for e in episodes))[:count])
    return [e for e in episodes if e.path_id in kept]


def load_setup(config: R2RConfig, data: Path, log: Callable[[str], None]) -> TrainSetup:
    """R2R train (its first `max_train_episodes`) and val_seen / val_unseen (their first
    `max_eval_paths` paths) with geometric features, as `experiments.r2r` reads them."""
    real = RealDataConfig(
        features="geometric",
        embeddings="random",
        max_range=config.max_range,
        line_of_sight=config.line_of_sight,
    )
    needed = {("r2r", "train"): "R2R train: the training pairs"}
    needed.update({("r2r", s): f"R2R {s}: the evaluation" for s in SPLITS})
    found = open_real(RealFiles(data, real), needed, log)
    train = found.episodes["r2r", "train"][: config.max_train_episodes]
    validation = {s: _first_paths(found.episodes["r2r", s], config.max_eval_paths) for s in SPLITS}
    return assemble(
        graphs=found.graphs,
        features=found.features,
        sources={"r2r": train},
        validation=validation,
        instructions=[e.instruction for e in train],
        policy=config.policy,
        angle_repeat=config.train.angle_repeat,
        min_word_count=config.min_word_count,
        token_cap=config.token_cap,
        log=log,
    ).setup()


def run(
    config: RewardsConfig,
    data: Path,
    out: Path,
    *,
    log: Callable[[str], None] = print,
    resume_command: str | None = None,
) -> dict:
    """Loads the real data and runs `compare_rewards` (see the module docstring)."""
    started = time.perf_counter()

    def say(message: str) -> None:
        log(f"[{time.perf_counter() - started:7.1f}s] {message}")

    setup = load_setup(config.follower, data, say)
    follower = to_dict(config.follower)
    shared = {k: v for k, v in follower.items() if k not in ("train", "loop")}
    results = compare_rewards(
        setup, config, out, shared=shared, log=say, resume_command=resume_command
    )
    results["wall_seconds"] = time.perf_counter() - started
    return results


# ----------------------------------------------------------------------------- command line


@dataclasses.dataclass(frozen=True)
class Command:
    """The command line: the comparison's flags and where things go."""

    config: Annotated[RewardsConfig, tyro.conf.arg(name="")] = RewardsConfig()
    fast: bool = False
    """A smoke run (`fast_config`: the defaults the other flags start from)."""
    out: Path = Path("runs/r2r_rewards")
    """The stages' checkpoints and logs; running again here resumes."""
    results: Path | None = None
    """Where rewards.json and rewards.md go (default `--out`)."""
    data: Path | None = None
    """The real data folder (default `$LRXR_DATA_DIR`, else ../shared/data)."""


def main(argv: Sequence[str] | None = None) -> int:
    """Parses the command line, runs the comparison, writes and prints its results."""
    args = list(sys.argv[1:] if argv is None else argv)
    default = Command(config=fast_config() if "--fast" in args else RewardsConfig())
    try:
        command = cli(
            Command,
            args,
            default=default,
            description=__doc__,
            prog="python -m experiments.r2r_rewards",
        )
    except ConfigError as err:  # `RewardsConfig.__post_init__`'s
        usage_error(str(err))
    data = command.data or find_data_dir()
    if data is None:
        usage_error(f"--data: {NO_DATA_MESSAGE}")
    out, results_dir = command.out, command.results or command.out
    resume = faults.resume_command("python -m experiments.r2r_rewards", args, out, flag=None)
    try:
        writable_dir(out)
        writable_dir(results_dir)  # before hours of training, not after
        with faults.exit_on_fault(resume=resume):
            results = run(
                command.config,
                data,
                out,
                log=lambda m: print(m, flush=True),
                resume_command=resume,
            )
            table = markdown(results)
            faults.write_results(results_dir, "rewards", results, table)
    except (ConfigError, DataError) as err:
        usage_error(str(err))
    print(table)
    return 0


if __name__ == "__main__":
    sys.exit(main())
