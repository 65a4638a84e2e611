"""The paper's tables as runs of named models: the runner behind `experiments.table2` and
`experiments.table3`.

A table is a list of `PaperModel`s (the paper's numbered rows: which training pairs, which RL
reward, whose IL phase an RL row continues) and a `TableConfig` (data, model, schedule, seeds).
The data is the synthetic world (`--data synthetic`, the default) or the real files under
`--data-dir` (`--data real`, laid out as `lrxr.experiment_data.real` documents), loaded by
`lrxr.experiment_data`; only the files the chosen models need are read, and a missing one is
one error naming it and what it is for, before anything trains. `--paper` is the paper's
settings on real data (`paper_config`).

`run_table` trains each requested model with `TrainConfig.seeds` seeds as one vmapped program
(`lrxr.training.updates.run_seeds_chunk`), scores the `S` parameter sets of its last
validation in one rollout per batch, and writes

    <out>/model<N>/          checkpoints, metrics.jsonl, result.json (per seed, mean, std)
                             and episodes.json (its last validation per episode and seed,
                             `lrxr.paper.episodes`: what `lrxr.stats` compares models on)
    <out>/<table>.json       every model's result
    <out>/<table>.md         the paper's layout, ours beside the paper's published numbers
    <out>/<table>.png        the val_unseen metrics per model, bars with the spread over seeds

Every model trains on one device-side training set holding the pairs of all the chosen models,
its own pairs weighted 1 and the others 0: the same shapes for every row, so the IL rows share
one compiled program. RL rows start from the IL-phase end of the row they branch from (trained once
per seed, then branched), continuing its optimizer state and learning-rate schedule exactly as
one IL-then-RL run would. An interrupted table resumes: a finished model's `result.json` is read
back (if its config matches), an unfinished one resumes from its latest checkpoint. A finished
model without `episodes.json` (run before the file existed, or stopped between the two writes)
gets it by scoring its last checkpoint exactly as its last validation did, never by retraining.
"""

from __future__ import annotations

import dataclasses
import json
import time
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from lrxr import faults, plots
from lrxr.checkpoint import Checkpointer
from lrxr.config import ConfigError, to_dict
from lrxr.experiment_data import ExperimentData
from lrxr.paper.adopt import adopt_curve
from lrxr.paper.episodes import episode_record, format_record
from lrxr.paper.spec import (
    EPISODES_FILE,
    PAIR_NAMES,
    DataOption,
    DataRequest,
    PaperModel,
    TableConfig,
    TableSpec,
    fast_config,
    paper_config,
    parse_models,
)
from lrxr.policy import count_parameters
from lrxr.tables import format_table
from lrxr.training.loop import (
    TrainSetup,
    Validation,
    initial_runner,
    make_train,
    validate,
)
from lrxr.training.updates import TrainConfig

__all__ = [
    "DataOption",
    "DataRequest",
    "EPISODES_FILE",
    "METRIC_NAMES",
    "PAIR_NAMES",
    "PaperModel",
    "RESCORE_FREE",
    "TableConfig",
    "TableSpec",
    "draw",
    "fast_config",
    "markdown_table",
    "model_setup",
    "model_train_config",
    "paper_config",
    "parse_models",
    "run_table",
    "seed_statistics",
]


# ----------------------------------------------------------------------------- one model


def model_train_config(model: PaperModel, spec: TableSpec, train: TrainConfig) -> TrainConfig:
    """IL rows stop after IL. RL rows all sum every RL reward of the table, weighted one-hot
    by `model_setup` (the same sum for each: one compiled RL program serves all rows)."""
    if model.reward is None:
        return dataclasses.replace(train, rl=dataclasses.replace(train.rl, iterations=0))
    return dataclasses.replace(
        train, rl=dataclasses.replace(train.rl, reward="+".join(spec.rl_rewards))
    )


def _il_pairs(model: PaperModel, spec: TableSpec) -> tuple[str, ...]:
    """The pairs a model trains on: its own, or its IL branch's for an RL row."""
    return spec.model(model.branch).pairs if model.branch else model.pairs


def model_setup(model: PaperModel, spec: TableSpec, data: ExperimentData) -> TrainSetup:
    """The `TrainSetup` of one row: its (IL branch's) pairs weighted 1 and the others 0, and
    for an RL row its reward (each term of a `+`-joined one) weighted 1 among the table's
    reward terms."""
    pairs = _il_pairs(model, spec)
    missing = [p for p in pairs if not data.sources.get(p)]
    if missing:
        raise ConfigError(f"model #{model.number}: no training pairs of {missing}")
    return data.setup(
        weights={name: float(name in pairs) for name in data.sources},
        reward_weights=None
        if model.reward is None
        else [float(r in model.reward.split("+")) for r in spec.rl_rewards],
    )


def _branch_start(trainer, config: TrainConfig, branch_dir: Path):
    """The runner at the IL-phase end of the branch model (its latest checkpoint)."""
    template = initial_runner(config, trainer.initial_params)  # its structure only
    with Checkpointer(branch_dir / "checkpoints") as checkpointer:
        restored = checkpointer.restore_latest(template)
    if restored is None or restored.step != config.il.iterations:
        found = None if restored is None else restored.step
        raise ConfigError(
            f"{branch_dir}: no IL-phase checkpoint at step {config.il.iterations} (found {found})"
        )
    return restored.state


def _last_checkpoint(trainer, config: TrainConfig, setup, loop, model_dir: Path, step: int):
    """`validate` of the parameters in a finished model's last checkpoint (at `step`)."""
    template = initial_runner(config, trainer.initial_params)  # its structure only
    with Checkpointer(model_dir / "checkpoints") as checkpointer:
        restored = checkpointer.restore_latest(template)
    if restored is None or restored.step != step:
        found = None if restored is None else restored.step
        raise ConfigError(
            f"{model_dir}: result.json is of step {step} but the last checkpoint is {found}; "
            f"its per-episode results cannot be recomputed (remove the folder to retrain)"
        )
    return validate(step, trainer.eval_policy, restored.state.params, setup, loop, config)


def _write_episodes(model: PaperModel, config: TrainConfig, validation: Validation, path: Path):
    seeds = [config.seed + s for s in range(config.seeds)]
    record = episode_record(model.number, seeds, validation.step, validation.splits)
    faults.write_atomic(path, format_record(record), what=f"model #{model.number}'s episodes")


def seed_statistics(values: Mapping[str, float], splits, seeds: int) -> dict:
    """Per split and metric (every `"split/metric"` of `values`): the per-seed values, their
    mean and (population) std, from a validation record of a `seeds`-seed run
    (`lrxr.training.validation.seed_mean` keys)."""
    metrics = sorted({k.split("/")[1] for k in values if k.count("/") == 1})
    out: dict[str, dict] = {}
    for split in splits:
        per_seed, mean, std = {}, {}, {}
        for metric in metrics:
            name = f"{split}/{metric}"
            if name not in values:
                continue
            found = (
                [values[f"{name}/seed{s}"] for s in range(seeds)] if seeds > 1 else [values[name]]
            )
            per_seed[metric] = [float(v) for v in found]
            mean[metric] = float(np.mean(found))
            std[metric] = float(np.std(found))
        out[split] = {"per_seed": per_seed, "mean": mean, "std": std}
    return out


def _run_config(model: PaperModel, spec: TableSpec, config: TableConfig, train) -> dict:
    """What a model's `result.json` and checkpoints record as its config."""
    run_config = {"table": spec.name, "model": dataclasses.asdict(model), **to_dict(config)}
    run_config["train"] = to_dict(train)
    return run_config


def _read_back(model: PaperModel, result_path: Path, run_config: Mapping, log) -> dict:
    """A finished model's `result.json`, refused when written with another config."""
    saved = json.loads(result_path.read_text())
    if saved.get("config") != json.loads(json.dumps(run_config)):
        raise ConfigError(
            f"{result_path} was written with another config; use another folder or remove it"
        )
    log(f"model #{model.number}: read back from {result_path}")
    return saved


def _train_model(
    model,
    spec,
    config,
    data,
    out: Path,
    log,
    resume_command=None,
    curves: Path | None = None,
    results: Path | None = None,
) -> dict:
    train_config = model_train_config(model, spec, config.train)
    model_dir = out / f"model{model.number}"
    run_config = _run_config(model, spec, config, train_config)
    result_path, episodes_path = model_dir / "result.json", model_dir / EPISODES_FILE
    published = None if results is None else results / f"model{model.number}"
    if (
        not result_path.exists()
        and published is not None
        and all((published / name).exists() for name in ("result.json", EPISODES_FILE))
    ):  # finished on another machine (its --out is gone): the copy is the result
        result_path, episodes_path = published / "result.json", published / EPISODES_FILE
    saved = None
    if result_path.exists():
        saved = _read_back(model, result_path, run_config, log)
        if episodes_path.exists():
            return saved
    setup = model_setup(model, spec, data)
    trainer = make_train(
        train_config,
        setup,
        model_dir,
        loop=config.loop,
        run_config=run_config,
        resume_command=resume_command,
    )
    if saved is not None:  # finished before its episodes were written: score, not retrain
        log(f"model #{model.number}: scoring its last checkpoint for {episodes_path}")
        validation = _last_checkpoint(
            trainer, train_config, setup, config.loop, model_dir, saved["step"]
        )
        with faults.in_run(model_dir / "checkpoints", resume_command):
            _write_episodes(model, train_config, validation, episodes_path)
        return saved
    start = adopted = None
    if curves is not None and not (model_dir / "checkpoints").exists():
        adopted = adopt_curve(
            model, train_config, run_config, curves, model_dir / "checkpoints", log
        )
    if model.branch and not (model_dir / "checkpoints").exists():
        start = _branch_start(trainer, train_config, out / f"model{model.branch}")
    log(
        f"model #{model.number} ({model.label}{', RL ' + model.reward if model.reward else ''}): "
        f"{train_config.seeds} seeds of "
        f"{count_parameters(trainer.initial_params) // train_config.seeds:,} parameters"
    )
    result = trainer(resume=True, start=start)
    step = train_config.il.iterations + train_config.rl.iterations
    validation = result.last_validation
    if validation is None or validation.step != step:  # resumed at its last step
        validation = validate(
            step, trainer.eval_policy, result.runner.params, setup, config.loop, train_config
        )
    # An adopted checkpoint has no validation logged in this folder: its values are these.
    last = result.history[-1] if result.history else {"step": step, **validation.values()}
    summary = {
        "model": model.number,
        "label": model.label,
        "pairs": list(model.pairs),
        "reward": model.reward,
        "branch": model.branch,
        "seeds": [train_config.seed + s for s in range(train_config.seeds)],
        "step": last["step"],
        "splits": seed_statistics(last, data.validation, train_config.seeds),
        "train_seconds": result.seconds,
        "adopted_from": None if adopted is None else str(adopted),
        "config": run_config,
    }
    with faults.in_run(model_dir / "checkpoints", resume_command):
        # The episodes first: result.json marks the model finished.
        _write_episodes(model, train_config, validation, episodes_path)
        text = json.dumps(summary, indent=2, default=float)
        faults.write_atomic(result_path, text, what=f"model #{model.number}'s result")
    return summary


# A rescored model may differ from its source only in these config entries: the world's unseen
# houses and val_unseen instructions (the generator draws them after, and apart from, the train
# and val_seen houses, so the training data and the vocabulary stay the same), and how the
# evaluation is batched and how much of each split it scores (the last checkpoint is scored,
# so nothing that validation chose during training changes).
RESCORE_FREE = (
    ("world", "unseen_houses"),
    ("world", "val_unseen_instructions"),
    ("loop", "eval_batch_size"),
    ("loop", "eval_max_episodes"),
)


def _without(config: Mapping, paths) -> dict:
    config = json.loads(json.dumps(config))
    for section, name in paths:
        config.get(section, {}).pop(name, None)
    return config


def _rescore_model(model, spec, config, data, out: Path, source: Path, log) -> dict:
    """Scores the last checkpoint of `source/model<N>` (a finished model of another `--out`) on
    this config's validation splits and writes its `result.json` and `episodes.json` into
    `out/model<N>`, training nothing; read back when both exist."""
    train_config = model_train_config(model, spec, config.train)
    run_config = _run_config(model, spec, config, train_config)
    model_dir, source_dir = out / f"model{model.number}", source / f"model{model.number}"
    result_path, episodes_path = model_dir / "result.json", model_dir / EPISODES_FILE
    if result_path.exists() and episodes_path.exists():
        return _read_back(model, result_path, run_config, log)
    source_result = source_dir / "result.json"
    if not source_result.exists() or not (source_dir / "checkpoints").is_dir():
        raise ConfigError(
            f"--rescore: model #{model.number} is not finished in {source} "
            f"(no {source_result} or no checkpoints beside it)"
        )
    found = json.loads(source_result.read_text())
    theirs, ours = _without(found["config"], RESCORE_FREE), _without(run_config, RESCORE_FREE)
    if theirs != ours:
        differ = sorted(k for k in set(theirs) | set(ours) if theirs.get(k) != ours.get(k))
        raise ConfigError(
            f"--rescore: {source_result} was trained with another config (its "
            f"{', '.join(differ)} differ from this run's); only "
            f"{', '.join('.'.join(p) for p in RESCORE_FREE)} may change"
        )
    setup = model_setup(model, spec, data)
    trainer = make_train(train_config, setup, None, loop=config.loop)
    log(f"model #{model.number}: scoring the step-{found['step']} checkpoint of {source_dir}")
    validation = _last_checkpoint(
        trainer, train_config, setup, config.loop, source_dir, found["step"]
    )
    summary = {
        **{k: found[k] for k in ("model", "label", "pairs", "reward", "branch", "seeds")},
        "step": validation.step,
        "splits": seed_statistics(validation.values(), data.validation, train_config.seeds),
        "train_seconds": found["train_seconds"],
        "adopted_from": found.get("adopted_from"),
        "rescored_from": str(source_dir),
        "config": run_config,
    }
    with faults.writing("the model's folder", model_dir):
        model_dir.mkdir(parents=True, exist_ok=True)
    _write_episodes(model, train_config, validation, episodes_path)
    text = json.dumps(summary, indent=2, default=float)
    faults.write_atomic(result_path, text, what=f"model #{model.number}'s result")
    return summary


# ----------------------------------------------------------------------------- the table


def _cell(stats: Mapping | None, metric: str) -> str:
    if not stats or metric not in stats["mean"]:
        return "n/a"
    mean, std = stats["mean"][metric], stats["std"][metric]
    if metric == "ln":
        return f"{mean:.1f} ± {std:.1f}"
    return f"{100 * mean:.1f} ± {100 * std:.1f}"


def _paper_cell(spec: TableSpec, number: int, split: str, metric: str) -> str:
    value = spec.paper.get(number, {}).get(split, {}).get(metric)
    return "n/a" if value is None else f"{value:.1f}"


METRIC_NAMES = {
    "ndtw": "nDTW",
    "sdtw": "SDTW",
    "sr": "SR",
    "spl": "SPL",
    "sa": "SA",
    "ssa": "SSA",
    "ln": "LN",
    "ln_rate": "LN %",
}


def markdown_table(
    spec: TableSpec, results: Mapping[int, Mapping], splits, paper_label: str = "paper"
) -> str:
    """The results in the paper's layouts: per model, each split's metrics as mean ± std over
    seeds (percent, LN a count), each beside the paper's published number ("n/a" where none
    is available to us) in a column marked `paper_label`."""
    parts = [f"# {spec.title}", ""]
    for heading, metrics in spec.layouts:
        columns = ["#", "pairs", "RL reward"]
        rows = []
        for number, result in results.items():
            model = spec.model(number)
            mark = " (hypothesis)" if number in spec.hypotheses else ""
            row = {"#": f"#{number}{mark}", "pairs": model.label, "RL reward": model.reward or "-"}
            for split in splits:
                for metric in metrics:
                    name = f"{split} {METRIC_NAMES[metric]}"
                    row[name] = _cell(result["splits"].get(split), metric)
                    row[f"{name} ({paper_label})"] = _paper_cell(spec, number, split, metric)
            rows.append(row)
        columns += [c for c in rows[0] if c not in columns] if rows else []
        parts += [format_table(rows, columns, title=heading), ""]
    tested = [f"- #{n} (hypothesis): {text}" for n, text in spec.hypotheses.items() if n in results]
    parts += [*tested, ""] if tested else []
    return "\n".join(parts)


def draw(spec: TableSpec, results: Mapping[int, Mapping], split: str, path: Path) -> Path:
    """One panel per `spec.figure_metrics`: a bar per model at the mean over seeds, the std as
    an error bar and each seed as a dot."""
    metrics = spec.figure_metrics
    fig = plots.pyplot().figure(figsize=(2.2 + 0.5 * len(results) * len(metrics), 3.6))
    axes = np.atleast_1d(fig.subplots(1, len(metrics)))
    for ax, metric in zip(axes, metrics, strict=True):
        values = {}
        for number, result in results.items():
            found = result["splits"].get(split, {}).get("per_seed", {}).get(metric, [])
            values[f"#{number}"] = [v if metric == "ln" else 100 * v for v in found]
        plots.plot_spread(
            values, ylabel=METRIC_NAMES[metric], title=f"{split} {METRIC_NAMES[metric]}", ax=ax
        )
    fig.tight_layout()
    return plots.save_figure(fig, path)


def run_table(
    spec: TableSpec,
    config: TableConfig,
    numbers: Sequence[int],
    out: Path,
    *,
    data_dir: Path | None = None,
    log=print,
    resume_command: str | None = None,
    curves: Path | None = None,
    results: Path | None = None,
    rescore: Path | None = None,
    aligned: Path | None = None,
) -> dict:
    """Trains (or reads back) the models `numbers` of `spec` into `out` and writes the table's
    JSON, Markdown and figure; returns the JSON summary. `data_dir` is the real data folder
    (with any `config.data` but `"synthetic"`), `aligned` the aligned training file of a
    `spec.data_options` entry that reads one; `resume_command` is what a signal's stop or a
    failed write names as the way to continue; `curves` a folder of `experiments.curves` runs whose
    checkpoints rows they trained adopt instead of training (`lrxr.paper.adopt`); `results` a
    folder that gets a copy of every result file (not the checkpoints) as soon as it exists,
    and whose finished models are read back when `out` lacks them; `rescore` another table's
    `out` whose finished models are scored on this config's validation splits instead of
    training (`RESCORE_FREE` says what may differ from their config)."""
    started = time.perf_counter()
    out.mkdir(parents=True, exist_ok=True)

    def say(message: str) -> None:
        log(f"[{time.perf_counter() - started:7.1f}s] {message}")

    if (config.data != "synthetic") != (data_dir is not None):
        raise ConfigError(f"--data {config.data} with data folder {data_dir}")
    option = spec.data_options.get(config.data)
    if config.data not in ("synthetic", "real") and option is None:
        raise ConfigError(f"{spec.name} has no --data {config.data}")
    pairs = frozenset(p for n in numbers for p in _il_pairs(spec.model(n), spec))
    request = DataRequest(data_dir=data_dir, pairs=pairs, aligned=aligned)
    data = spec.load(config, request, say)
    found = {}
    for n in numbers:
        if rescore is not None:
            found[n] = _rescore_model(spec.model(n), spec, config, data, out, rescore, say)
        else:
            found[n] = _train_model(
                spec.model(n), spec, config, data, out, say, resume_command, curves, results
            )
        if results is not None and (out / f"model{n}" / "result.json").exists():
            _publish(out / f"model{n}", results / f"model{n}", ("result.json", EPISODES_FILE))
    splits = list(data.validation)
    summary = {
        "table": spec.name,
        "models": list(numbers),
        "seeds": config.train.seeds,
        "data": config.data if data_dir is None else f"{config.data} ({data_dir})",
        "results": {str(n): r for n, r in found.items()},
        "paper": {str(n): v for n, v in spec.paper.items()},
        "notes": data.notes,
        "wall_time_s": time.perf_counter() - started,
    }
    text = json.dumps(summary, indent=2, default=float)
    faults.write_atomic(out / f"{spec.name}.json", text, what="the table's results")
    paper_label = "paper" if option is None else option.paper_label
    markdown = markdown_table(spec, found, splits, paper_label)
    notes = data.notes if option is None else [*data.notes, option.paper_note]
    if notes:
        markdown += "\n" + "\n".join(f"- {note}" for note in notes) + "\n"
    faults.write_atomic(out / f"{spec.name}.md", markdown, what="the table")
    draw(spec, found, splits[-1], out / f"{spec.name}.png")
    say(f"wrote {out / spec.name}.json, .md and .png")
    if results is not None:
        _publish(out, results, [f"{spec.name}.{suffix}" for suffix in ("json", "md", "png")])
        say(f"copied the result files to {results}")
    return summary


def _publish(source: Path, target: Path, names: Sequence[str]) -> None:
    """Copies the files `names` of `source` into `target` (created), each atomically."""
    with faults.writing("the results folder", target):
        target.mkdir(parents=True, exist_ok=True)
    for name in names:
        data = (source / name).read_bytes()
        faults.write_atomic(target / name, data, what=f"the copy of {source / name}")
