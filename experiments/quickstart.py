"""The quickstart: lrxr's whole job on the embedded synthetic Landmark world, on a laptop CPU.

    python -m experiments.quickstart [--fast] [--out DIR] [--resume] [--shuffle-instructions]
                                     [--train.il.iterations 2000 --policy.hidden 256 ...]

It generates (or reuses) the default synthetic world, loads it with the same loaders as real
data (connectivity JSON, `LandmarkRxR_<split>.json`, HDF5 features), trains the follower with
imitation learning (student forcing) and then REINFORCE with the soft focal reward on sub +
synthesized + complete pairs, evaluates val_seen and val_unseen with the standard and the
re-initialization metrics next to the teacher and a random agent, prints the results table, and
saves the checkpoint, `metrics.json` and `quickstart.png` in the output folder it names at the end.

`--shuffle-instructions` gives every training and validation episode another episode's
instruction: the language ablation. Every value of `QuickstartConfig` is a flag (`--help` lists
them with their types and defaults), e.g. `--train.il.iterations 200 --policy.hidden 64`;
`--fast` changes the defaults they start from. `--resume` continues the run in `--out` with the
config saved in its `checkpoints/config.json`, and flags given alongside override saved values.
`policy.vocab_size`, `policy.feature_size` and `policy.angle_size` come from the data.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import random
import sys
import time
from pathlib import Path
from typing import Annotated

import jax
import numpy as np
import tyro

from lrxr import baselines, faults, plots, sharding
from lrxr.checkpoint import read_config
from lrxr.config import ConfigError, cli, config_dict, from_dict, usage_error, writable_dir
from lrxr.data import complete_pairs, load_landmark_rxr, sub_pairs, synthesized_pairs
from lrxr.experiment_data import DATA_FIELDS as DATA_FIELDS  # what `data_policy` fills
from lrxr.experiment_data import assemble, open_world
from lrxr.experiment_data import data_policy as _data_policy
from lrxr.metrics_log import read_jsonl
from lrxr.policy import PolicyConfig, count_parameters
from lrxr.presets import CPU_POLICY, CPU_TRAIN, CPU_WORLD
from lrxr.synthetic import WorldConfig
from lrxr.tables import format_table
from lrxr.training.loop import LoopConfig, TrainSetup, evaluate_split, make_train
from lrxr.training.updates import ILConfig, TrainConfig

TABLE_METRICS = ("sr", "ndtw", "sdtw", "spl", "sa", "ssa", "ln")


@dataclasses.dataclass(frozen=True)
class QuickstartConfig:
    """Everything one quickstart run depends on (saved as its `config.json`)."""

    world: WorldConfig = CPU_WORLD
    policy: PolicyConfig = CPU_POLICY
    """The follower: the paper's architecture at CPU-sized widths. `vocab_size`, `feature_size`
    and `angle_size` are filled from the data (vocabulary, features, `train.angle_repeat`)."""
    train: TrainConfig = CPU_TRAIN
    loop: LoopConfig = LoopConfig(eval_every=500, best_metric="val_seen/sr", eval_batch_size=100)
    weights: tuple[float, float, float] = (1.0, 1.0, 1.0)  # sub, synthesized, complete
    min_word_count: int = 2
    shuffle_instructions: bool = False


def fast_config() -> QuickstartConfig:
    """About a minute: a smaller world and a few hundred updates."""
    base = QuickstartConfig()
    return dataclasses.replace(
        base,
        world=dataclasses.replace(
            base.world,
            train_houses=6,
            unseen_houses=2,
            train_instructions=600,
            val_seen_instructions=60,
            val_unseen_instructions=60,
        ),
        train=dataclasses.replace(
            base.train,
            il=ILConfig(iterations=100),
            rl=dataclasses.replace(base.train.rl, iterations=25),
        ),
        loop=dataclasses.replace(base.loop, eval_every=100),
    )


@dataclasses.dataclass(frozen=True)
class Command:
    """The quickstart's command line: the config's flags (no prefix) and how to run it."""

    config: Annotated[QuickstartConfig, tyro.conf.arg(name="")] = QuickstartConfig()
    fast: bool = False
    """About a minute: a smaller world and a few hundred updates (the other flags' defaults)."""
    out: Path | None = None
    """The output folder (default `runs/quickstart-[fast-]<date>-<time>`)."""
    resume: bool = False
    """Continue the run in `--out` from its latest checkpoint, with its saved `config.json`."""


def data_policy(config: QuickstartConfig, vocab_size: int, feature_size: int) -> PolicyConfig:
    """`config.policy` with the sizes the data decides (`lrxr.experiment_data.data_policy`).

    Raises:
      ConfigError: one of them was set to another value (e.g. on the command line).
    """
    return _data_policy(
        config.policy,
        vocab_size=vocab_size,
        feature_size=feature_size,
        angle_repeat=config.train.angle_repeat,
    )


def shuffled(episodes, seed: int):
    """Episodes whose instructions (and sub-instructions) come from other episodes.

    Sub-instruction lists are only swapped between episodes with the same number of sub-paths,
    so the re-initialization metrics stay defined.
    """
    rng = random.Random(seed)
    by_count: dict[int, list[int]] = {}
    for i, e in enumerate(episodes):
        by_count.setdefault(len(e.sub_paths or ()), []).append(i)
    out = list(episodes)
    for indices in by_count.values():
        donors = indices[:]
        rng.shuffle(donors)
        for target, donor in zip(indices, donors, strict=True):
            d = episodes[donor]
            out[target] = dataclasses.replace(
                episodes[target], instruction=d.instruction, sub_instructions=d.sub_instructions
            )
    return out


def load_world(config: QuickstartConfig, log):
    root, files, graphs, features = open_world(config.world, log)
    splits = {
        s: load_landmark_rxr(files.landmark_rxr(s), graphs)
        for s in ("train", "val_seen", "val_unseen")
    }
    if config.shuffle_instructions:
        splits = {
            s: shuffled(e, seed=config.train.seed + i) for i, (s, e) in enumerate(splits.items())
        }
    return root, graphs, features, splits


def training_setup(config: QuickstartConfig, log):
    """`(config, setup, world root, splits)` of a quickstart run: the world, its sub +
    synthesized + complete training pairs mixed by `config.weights`, and `config` with the
    policy sizes the data decides (what `config.json` saves)."""
    root, graphs, features, splits = load_world(config, log)
    train_eps = splits["train"]
    sources = {
        "sub": sub_pairs(train_eps, graphs=graphs),
        "synthesized": synthesized_pairs(train_eps, graphs=graphs),
        "complete": complete_pairs(train_eps),
    }
    data = assemble(
        graphs=graphs,
        features=features,
        sources=sources,
        validation={"val_seen": splits["val_seen"], "val_unseen": splits["val_unseen"]},
        instructions=[e.instruction for e in train_eps],
        policy=config.policy,
        angle_repeat=config.train.angle_repeat,
        min_word_count=config.min_word_count,
        log=log,
    )
    config = dataclasses.replace(config, policy=data.policy_config)
    setup = data.setup(weights=dict(zip(sources, config.weights, strict=True)))
    return config, setup, root, splits


def results_table(results: dict) -> str:
    rows = []
    for split, agents in results.items():
        for agent, values in agents.items():
            rows.append(
                {
                    "split": split,
                    "agent": agent,
                    **{m.upper(): values.get(m, float("nan")) for m in TABLE_METRICS},
                }
            )
    return format_table(rows, ["split", "agent", *[m.upper() for m in TABLE_METRICS]])


def draw(out: Path, setup: TrainSetup, root: Path, episodes, reinit_result) -> Path:
    manifest = json.loads((root / "world.json").read_text())
    fig = plots.pyplot().figure(figsize=(16, 5.2))
    axes = fig.subplots(1, 3, gridspec_kw={"width_ratios": [1, 1, 1.1]})
    plots.plot_learning_curves(read_jsonl(out / "metrics.jsonl"), axes=axes[:2])
    # The val_unseen episode with the most re-initializations shows the mechanism best.
    failures = reinit_result.extra["failures"]
    index = int(np.argmax([len(f) for f in failures]))
    episode = episodes[index]
    plots.plot_episode(
        setup.graphs.graph(episode.scan),
        episode.path,
        [p[-1] for p in episode.sub_paths],
        reinit_result.extra["segments"][index],
        failures=failures[index],
        rooms=manifest["houses"][episode.scan]["rooms"],
        ax=axes[2],
        title=f"val_unseen {episode.instruction_id}: {len(failures[index])} re-initialization(s)",
    )
    fig.tight_layout()
    return plots.save_figure(fig, out / "quickstart.png")


def run(
    config: QuickstartConfig,
    out: Path,
    *,
    resume: bool = False,
    log=print,
    resume_command: str | None = None,
) -> dict:
    """The whole quickstart into `out`; returns the `metrics.json` summary plus, under the keys
    `"train_result"` and `"setup"`, the trained runner and the data it used. `resume_command`
    is what a signal's stop or a failed write names as the way to continue."""
    started = time.perf_counter()

    def say(message: str) -> None:
        log(f"[{time.perf_counter() - started:6.1f}s] {message}")

    if config.loop.distributed:  # before anything touches a device
        sharding.initialize()
    out.mkdir(parents=True, exist_ok=True)
    config, setup, root, splits = training_setup(config, say)
    train = make_train(
        config.train,
        setup,
        out,
        loop=config.loop,
        run_config=config,
        resume_command=resume_command,
    )
    say(
        f"model: {count_parameters(train.initial_params):,} parameters; "
        f"IL {config.train.il.iterations} + RL {config.train.rl.iterations} iterations at "
        f"batch {config.train.batch_size}"
    )
    result = train(resume=resume)
    say(f"trained in {result.seconds:.0f}s; evaluating")

    key = jax.random.key(config.train.seed + 100)
    agents = {
        "lrxr (IL+RL)": (train.eval_policy, result.runner.params),
        "teacher": (baselines.teacher_policy, None),
        "random": (baselines.straight_walker_policy(5), None),
    }
    results: dict[str, dict[str, dict[str, float]]] = {}
    reinit_unseen = None
    for split in ("val_seen", "val_unseen"):
        results[split] = {}
        for name, (policy, params) in agents.items():
            values, _, reinit = evaluate_split(
                key, policy, params, setup, config.loop, config.train, splits[split]
            )
            results[split][name] = values
            if split == "val_unseen" and name.startswith("lrxr"):
                reinit_unseen = reinit
    il_end = [h for h in result.history if h["phase"] == "il"]
    il_sr = il_end[-1]["val_unseen/sr"] if il_end else float("nan")
    rl_sr = results["val_unseen"]["lrxr (IL+RL)"]["sr"]
    plot_path = out / "quickstart.png"
    if sharding.is_writer():  # one writer in a distributed run (`--loop.distributed`)
        draw(out, setup, root, splits["val_unseen"], reinit_unseen)
    summary = {
        "results": results,
        "il_phase_val_unseen_sr": il_sr,
        "rl_phase_val_unseen_sr": rl_sr,
        "wall_time_s": time.perf_counter() - started,
        "best_step": result.best_step,
        "world": str(root),
        "plot": str(plot_path),
        "config": config_dict(config),
        "history": result.history,
    }
    if sharding.is_writer():
        text = json.dumps(summary, indent=2, default=float)
        faults.write_atomic(out / "metrics.json", text, what="the results")
    return {**summary, "train_result": result, "setup": setup}


def parse(argv: list[str] | None = None) -> tuple[QuickstartConfig, Path, bool]:
    """The config, output folder and resume flag of a command line; exits with status 2 and a
    one-line message naming the option, file or folder at fault."""
    # `--fast`, `--out` and `--resume` decide the defaults every other flag starts from.
    first = argparse.ArgumentParser(add_help=False, allow_abbrev=False, exit_on_error=False)
    first.add_argument("--fast", action=argparse.BooleanOptionalAction, default=False)
    first.add_argument("--out", type=Path)
    first.add_argument("--resume", action=argparse.BooleanOptionalAction, default=False)
    try:
        known, _ = first.parse_known_args(sys.argv[1:] if argv is None else argv)
    except argparse.ArgumentError:  # e.g. `--out` without a folder: tyro says so below
        known, _ = first.parse_known_args([])
    default = fast_config() if known.fast else QuickstartConfig()
    if known.resume and known.out is None:
        usage_error("--resume needs --out DIR, the folder of the run to continue")
    saved = read_config(known.out / "checkpoints") if known.resume else None
    if saved is not None:
        try:
            default = from_dict(QuickstartConfig, saved)
        except ConfigError as err:
            usage_error(f"{known.out / 'checkpoints' / 'config.json'}: {err}")
    if known.resume:
        print(
            f"--resume: the config in {known.out}/checkpoints/config.json, then the flags"
            if saved is not None
            else f"--resume: no config.json in {known.out}/checkpoints; a fresh run",
            flush=True,
        )
    command = cli(
        Command,
        argv,
        default=Command(config=default),
        description=__doc__,
        prog="python -m experiments.quickstart",
    )
    stamp = time.strftime("%Y%m%d-%H%M%S")
    out = command.out or Path("runs") / f"quickstart-{'fast-' if command.fast else ''}{stamp}"
    try:
        writable_dir(out)
    except ConfigError as err:
        usage_error(f"--out: {err}")
    return command.config, out, command.resume


def main(argv: list[str] | None = None) -> int:
    config, out, resume = parse(argv)
    args = sys.argv[1:] if argv is None else argv
    command = faults.resume_command("python -m experiments.quickstart", args, out)
    try:
        with faults.exit_on_fault(out / "checkpoints", command):
            summary = run(
                config,
                out,
                resume=resume,
                log=lambda m: print(m, flush=True),
                resume_command=command,
            )
    except ConfigError as err:
        usage_error(str(err))
    results = summary["results"]
    print()
    print(results_table(results))
    print()
    print(
        f"val_unseen SR after IL: {summary['il_phase_val_unseen_sr']:.3f}, after RL: "
        f"{summary['rl_phase_val_unseen_sr']:.3f}; random agent: "
        f"{results['val_unseen']['random']['sr']:.3f}"
    )
    print(
        f"wall time {summary['wall_time_s']:.0f}s; outputs in {out}/ (checkpoints/, "
        f"metrics.json, metrics.jsonl, {Path(summary['plot']).name})"
    )
    return 0


if __name__ == "__main__":
    # Compiled programs are reused across runs (the second quickstart starts much faster).
    jax.config.update(
        "jax_compilation_cache_dir",
        os.environ.get("LRXR_JAX_CACHE", str(Path.home() / ".cache/lrxr/jax")),
    )
    sys.exit(main())
