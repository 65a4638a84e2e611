"""Real data without images: the follower on R2R with geometric panorama features.

    python -m experiments.r2r [--fast] [--out DIR] [--resume] [--results DIR]
                              [--export DIR] [--train.il.iterations N ...]

Trains the paper's follower on R2R train (14,039 real instructions) with
`lrxr.features.geometric_features` (the connectivity graph's geometry per view, with the files'
line-of-sight flags) and 8x angle features, IL (student forcing) then REINFORCE with the
fidelity reward; evaluates R2R val_seen / val_unseen with SR, OSR, NE, TL, SPL, nDTW, SDTW and
CLS, and FG-R2R val_seen / val_unseen with the re-initialization metrics, beside the
learning-free baselines (shortest-path teacher, always-STOP, Anderson et al.'s random straight
walker) scored by the same evaluator, and the published anchors (`ANCHORS`). Writes
`r2r.json` and `r2r.md` to `--results` (and the checkpoints, `metrics.jsonl` and
`config.json` to `--out`).

`--augmented FILE` adds R2R-format training pairs (the speaker's back-translated paths,
`python -m experiments.speaker augment`), drawn with probability `--augmented-share` (0.5);
their paths must lie in R2R train's scans. `--augmented-until STEP` draws them only before
iteration STEP (IL and RL counted together) and from there on fine-tunes on the human pairs
alone, as speaker-follower does. `--fine-grained FILE` adds the sub-instruction / sub-path
pairs of an FG-R2R-format file of R2R train (`python -m experiments.align` writes one),
drawn with probability `--fine-grained-share` (0.3).

`--train.seeds S` trains `S` seeds (`--train.seed`, +1, ...) as one vmapped program; every
metric is then their mean, with each seed's value beside it (`"sr/seed0"`, ...), and the
export writes one folder per seed. The trained agent's per-episode results on R2R val_seen /
val_unseen (per seed: SR, SPL, nDTW, SDTW, `lrxr.paper.episodes`'s layout) go to
`episodes.json` beside `r2r.json`, for `lrxr.stats.paired_difference` between two runs
(`experiments.r2r_levers --compare`). The other levers of issue 37 are config options too:
`--train.il.stop-weight W` and `--train.il.progress-weight W` with
`--policy.progress-monitor` (learning to stop, `lrxr.training.updates`), `--graph-channels`
(`lrxr.features.GRAPH_CHANNELS`) and `--policy.walked-input` (the distance walked so far).

`--export DIR` also writes the R2R test-server submission of the trained agent for all 4,173
test instructions (`submit_test.json`) and the same for val_seen / val_unseen, each checked by
`lrxr.evaluate` (format and edges; the val files are scored and must give exactly the
evaluator's numbers). With `--resume` on a finished run it trains nothing more.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

import jax
import tyro

from lrxr import baselines, faults, sharding
from lrxr.config import ConfigError, added_field, config_dict
from lrxr.data import DataError, load_fgr2r, load_r2r, sub_pairs
from lrxr.data.location import NO_DATA_MESSAGE, find_data_dir
from lrxr.evaluate import evaluate_predictions, write_submission
from lrxr.evaluation import evaluate_reinit
from lrxr.experiment_data import RealDataConfig, RealFiles, RealSet, assemble, open_real
from lrxr.paper.episodes import episode_record, format_record
from lrxr.policy import PolicyConfig, count_parameters
from lrxr.tables import format_table
from lrxr.training import ILConfig, LoopConfig, RLConfig, TrainConfig, TrainSetup, make_train
from lrxr.training.loop import evaluate_split, seed_mean, steps_done

__all__ = [
    "ANCHORS",
    "EPISODES_FILE",
    "OURS",
    "R2RConfig",
    "fast_config",
    "fine_tuning",
    "main",
    "run",
    "training_sources",
    "write_results",
]

OURS = "lrxr (geometric, IL+RL)"
EPISODES_FILE = "episodes.json"

STANDARD = ("sr", "osr", "ne", "tl", "spl", "ndtw", "sdtw", "cls")
REINIT = ("sa", "ssa", "ln", "ln_rate")

ANCHORS = (
    # (agent, features, source, val_seen SR, val_unseen SR, other metrics as "split/metric")
    ("random agent", "none", "Anderson et al. 2018, Table 2", 0.159, 0.163, {}),
    ("seq2seq, student forcing", "ResNet", "Anderson et al. 2018, Table 2", 0.386, 0.218, {}),
    (
        "speaker-follower (greedy)",
        "ResNet",
        "Fried et al. 2018, repository README",
        0.664,
        0.355,
        {},
    ),
    (
        "R2R-EnvDrop, no augmentation",
        "ResNet",
        "Tan et al. 2019, R2R-EnvDrop README",
        0.584,
        0.458,
        {},
    ),
    (
        "Landmark-RxR #1 (R2R only)",
        "ResNet",
        "He et al. 2021, Table 2",
        0.539,
        0.330,
        {
            "val_seen/ndtw": 0.567,
            "val_seen/sdtw": 0.440,
            "val_unseen/ndtw": 0.312,
            "val_unseen/sdtw": 0.191,
        },
    ),
    ("Landmark-RxR #6", "ResNet", "He et al. 2021, Table 2", None, 0.401, {}),
)
"""Published results on R2R val_seen / val_unseen (SR as a fraction) shown beside ours."""


@dataclasses.dataclass(frozen=True)
class R2RConfig:
    """The image-free R2R follower: sizes, schedule and evaluation."""

    policy: PolicyConfig = PolicyConfig(
        vocab_size=1, word_dim=128, hidden=256, visual_hidden=64, feature_size=1, angle_size=0
    )
    train: TrainConfig = TrainConfig(
        batch_size=64,
        learning_rate=1e-3,
        max_steps=20,
        chunk=50,
        angle_repeat=8,
        il=ILConfig(iterations=2000, forcing="student"),
        rl=RLConfig(iterations=600, reward="fidelity", il_weight=0.5, learning_rate=2e-4),
    )
    loop: LoopConfig = LoopConfig(
        eval_every=1000,
        save_every=200,
        best_metric="val_seen/sr",
        eval_batch_size=256,
        eval_max_episodes=500,
    )
    min_word_count: int = 5
    token_cap: int = 80
    max_range: float = 10.0  # metres, `geometric_features`
    line_of_sight: bool = True  # count only viewpoints the connectivity files say are visible
    max_train_episodes: int | None = None  # a prefix of R2R train (None: all 14,039)
    # The first N reference paths (all their instructions) of each val / test split in the final
    # evaluation and the export (None: all), so a prefix is itself a valid split file.
    max_eval_paths: int | None = None
    augmented: str | None = None
    """Extra training pairs in the R2R format (`python -m experiments.speaker augment`);
    their paths must lie in R2R train's scans."""
    augmented_share: float = 0.5
    """With `augmented`: the share of training samples drawn from it (the rest: R2R train)."""
    augmented_until: int | None = added_field(None)
    """With `augmented`: the iteration (IL and RL counted together) from which batches draw no
    augmented pairs, the fine-tuning on the human ones (None: augmented pairs to the end)."""
    fine_grained: str | None = added_field(None)
    """An FG-R2R-format file of R2R train (`python -m experiments.align`): its sub-instruction
    / sub-path pairs join the training set; its paths must lie in R2R train's scans."""
    fine_grained_share: float = added_field(0.3)
    """With `fine_grained`: the share of training samples drawn from its pairs."""
    graph_channels: bool = added_field(False)
    """Geometric features with `lrxr.features.GRAPH_CHANNELS` (degree and spread of the
    viewpoints one step away)."""
    baselines: bool = added_field(True)
    """Also score the learning-free baselines (the same in every run)."""


def fast_config() -> R2RConfig:
    """A smoke run: a few hundred training instructions and a few updates."""
    base = R2RConfig()
    return dataclasses.replace(
        base,
        train=dataclasses.replace(
            base.train,
            chunk=10,
            il=ILConfig(iterations=20),
            rl=dataclasses.replace(base.train.rl, iterations=10),
        ),
        # Evaluation batches of 64: the prefix splits hold 63 instructions (21 paths).
        loop=dataclasses.replace(
            base.loop, eval_every=1000, eval_max_episodes=64, eval_batch_size=64
        ),
        max_train_episodes=640,
        max_eval_paths=21,
    )


R2R_SPLITS = {
    "train": "the R2R training pairs",
    "val_seen": "validation and evaluation",
    "val_unseen": "validation and evaluation",
    "test": "the test-server export",
}
FGR2R_SPLITS = {"val_seen": "re-initialization", "val_unseen": "re-initialization"}


def _files(data: Path, config: R2RConfig) -> RealFiles:
    """The real files, with geometric features (no images) and no GloVe."""
    real = RealDataConfig(
        features="geometric",
        embeddings="random",
        max_range=config.max_range,
        line_of_sight=config.line_of_sight,
        graph_channels=config.graph_channels,
    )
    return RealFiles(data, real)


def _splits(real: RealSet, config: R2RConfig):
    r2r = {split: real.episodes["r2r", split] for split in R2R_SPLITS}
    fgr2r = {
        split: [e for e in real.episodes["fgr2r", split] if e.sub_paths is not None]
        for split in FGR2R_SPLITS
    }
    r2r["train"] = r2r["train"][: config.max_train_episodes]
    for split in ("val_seen", "val_unseen", "test"):
        r2r[split] = _first_paths(r2r[split], config.max_eval_paths)
    fgr2r = {s: _first_paths(e, config.max_eval_paths) for s, e in fgr2r.items()}
    return r2r, fgr2r


def training_sources(config: R2RConfig, graphs, r2r: dict, log=print, *, train_scans=None):
    """`(sources, weights)` of the follower's training set: R2R train, with `config.augmented`
    the augmented pairs drawn with probability `config.augmented_share`, and with
    `config.fine_grained` its sub pairs drawn with probability `config.fine_grained_share`
    (weights None: R2R train alone). `train_scans`: the scans an added path may lie in
    (default: those of `r2r["train"]`; a prefix run passes the whole split's).

    Raises:
      ConfigError: a share outside (0, 1) or shares that leave R2R train nothing, a
        fine-tuning step without augmented pairs, or a path of an added file in a scan that is
        not one of R2R train's (naming the file, the instruction and the scan), so no
        val_unseen or test house ever becomes training data.
    """
    sources = {"r2r": r2r["train"]}
    if config.augmented is None and config.augmented_until is not None:
        raise ConfigError("--augmented-until fine-tunes after augmented pairs: give --augmented")
    if config.augmented is None and config.fine_grained is None:
        return sources, None
    shares = {}
    if config.augmented is not None:
        shares["augmented"] = ("--augmented-share", config.augmented_share)
    if config.fine_grained is not None:
        shares["fine_grained"] = ("--fine-grained-share", config.fine_grained_share)
    for flag, share in shares.values():
        if not 0.0 < share < 1.0:
            raise ConfigError(f"{flag} must be in (0, 1), got {share}")
    rest = 1.0 - sum(share for _, share in shares.values())
    if rest <= 0.0:
        flags = " + ".join(flag for flag, _ in shares.values())
        raise ConfigError(f"{flags} must stay below 1 (R2R train's share), got {1.0 - rest}")
    if train_scans is None:
        train_scans = {e.scan for e in r2r["train"]}
    if config.augmented is not None:
        augmented = load_r2r(config.augmented, graphs)
        _check_scans(config.augmented, augmented, train_scans)
        log(f"data: {len(augmented)} augmented pairs from {config.augmented}")
        sources["augmented"] = augmented
    if config.fine_grained is not None:
        annotated = load_fgr2r(config.fine_grained, graphs)
        _check_scans(config.fine_grained, annotated, train_scans)
        pairs = sub_pairs(annotated, graphs=graphs)
        log(f"data: {len(pairs)} fine-grained sub pairs from {config.fine_grained}")
        sources["fine_grained"] = pairs
    return sources, {"r2r": rest, **{name: share for name, (_, share) in shares.items()}}


def fine_tuning(config: R2RConfig, weights) -> tuple[dict | None, int | None]:
    """`(fine_tune_weights, fine_tune_from)` of the `TrainSetup`: with
    `config.augmented_until`, `weights` without the augmented pairs from that iteration on
    (the other sources keep their ratio); else `(None, None)`.

    Raises:
      ConfigError: a negative step.
    """
    if config.augmented_until is None:
        return None, None
    if config.augmented_until < 0:
        raise ConfigError(f"--augmented-until must be >= 0, got {config.augmented_until}")
    return {**weights, "augmented": 0.0}, config.augmented_until


def _check_scans(path, episodes, train_scans) -> None:
    for episode in episodes:
        if episode.scan not in train_scans:
            raise ConfigError(
                f"{path}: instruction {episode.instruction_id} is in scan "
                f"{episode.scan}, which is not an R2R train scan"
            )


def _first_paths(episodes, count: int | None):
    """The episodes of the first `count` reference paths, in file order (None: all)."""
    if count is None:
        return episodes
    kept = set(list(dict.fromkeys(e.path_id for e in episodes))[:count])
    return [e for e in episodes if e.path_id in kept]


def _agents(trainer, params):
    return {
        OURS: (trainer.eval_policy, params),
        "shortest path (teacher)": (baselines.teacher_policy, None),
        "always STOP": (baselines.stop_policy, None),
        "random straight walker": (baselines.straight_walker_policy(5), None),
    }


def results_markdown(results: dict) -> str:
    """The R2R table (ours, baselines, anchors) and the FG-R2R re-initialization table."""
    rows = []
    for agent, splits in results["r2r"].items():
        rows.append(
            {
                "agent": agent,
                "features": results["features"].get(agent, "none"),
                **{
                    f"{s} {m.upper()}": splits[s][m]
                    for s in splits
                    for m in ("sr", "spl", "ndtw", "tl")
                },
            }
        )
    for agent, features, source, seen, unseen, other in ANCHORS:
        rows.append(
            {
                "agent": f"{agent} ({source})",
                "features": features,
                "val_seen SR": seen,
                "val_unseen SR": unseen,
                **{f"{k.replace('/', ' ')[:-4]}{k[-4:].upper()}": v for k, v in other.items()},
            }
        )
    columns = [
        "agent",
        "features",
        *[
            f"{s} {m.upper()}"
            for s in ("val_seen", "val_unseen")
            for m in ("sr", "spl", "ndtw", "tl")
        ],
    ]
    reinit_rows = [
        {"agent": agent, **{f"{s} {m.upper()}": splits[s][m] for s in splits for m in REINIT}}
        for agent, splits in results["fgr2r"].items()
    ]
    reinit_columns = [
        "agent",
        *[f"{s} {m.upper()}" for s in ("val_seen", "val_unseen") for m in REINIT],
    ]
    full = ["agent", *[f"{s} {m.upper()}" for s in ("val_seen", "val_unseen") for m in STANDARD]]
    full_rows = [
        {"agent": agent, **{f"{s} {m.upper()}": splits[s][m] for s in splits for m in STANDARD}}
        for agent, splits in results["r2r"].items()
    ]
    return "\n\n".join(
        [
            "## R2R val (SR, SPL, nDTW as fractions; TL in metres)",
            format_table(rows, columns),
            "## All standard metrics (NE and TL in metres)",
            format_table(full_rows, full),
            "## FG-R2R re-initialization (SA, SSA; LN failures; LN_RATE per landmark)",
            format_table(reinit_rows, reinit_columns),
        ]
    )


def export(setup: TrainSetup, config: R2RConfig, data: Path, out: Path, evaluated: dict) -> dict:
    """The trained agent's R2R submissions in `out`, each checked by `lrxr.evaluate`.

    `evaluated` maps each split to `(episodes, EvalResult)`: the val splits' results of the
    final evaluation (not recomputed) and the test split's. Returns, per split, its instruction
    count and errors and, for the val splits, whether `lrxr.evaluate`'s scores of the exported
    file equal the evaluator's exactly.
    """
    out.mkdir(parents=True, exist_ok=True)
    report = {}
    for split, (episodes, result) in evaluated.items():
        reference = _files(data, config).r2r(split)
        if config.max_eval_paths is not None:  # the evaluated paths, as their own split file
            paths = json.loads(reference.read_text())[: config.max_eval_paths]
            reference = out / f"R2R_{split}.json"
            faults.write_atomic(reference, json.dumps(paths), what="the evaluated split")
        path = out / f"submit_{split}.json"
        count = write_submission(path, result, episodes, setup.graphs)
        checked = evaluate_predictions(
            path, reference, _files(data, config).connectivity, threshold=config.train.threshold
        )
        entry = {"file": str(path), "instructions": count, "errors": len(checked.errors)}
        if split != "test":
            entry["identical_to_evaluator"] = all(
                checked.metrics[m] == result.metrics[m] for m in STANDARD
            )
            entry["metrics"] = checked.metrics
        report[split] = entry
    return report


def run(
    config: R2RConfig,
    data: Path,
    out: Path,
    *,
    resume: bool = False,
    export_dir=None,
    log=print,
    resume_command: str | None = None,
) -> dict:
    """Trains and evaluates (see the module docstring); returns the results dictionary.
    `resume_command` is what a signal's stop or a failed write names as the way to continue."""
    started = time.perf_counter()
    if config.loop.distributed:  # before anything touches a device
        sharding.initialize()

    def say(message: str) -> None:
        log(f"[{time.perf_counter() - started:7.1f}s] {message}")

    needed = {("r2r", s): f"R2R {s}: {why}" for s, why in R2R_SPLITS.items()}
    needed.update({("fgr2r", s): f"FG-R2R {s}: {why}" for s, why in FGR2R_SPLITS.items()})
    real = open_real(_files(data, config), needed, say)
    graphs, features = real.graphs, real.features
    r2r, fgr2r = _splits(real, config)
    all_train = {e.scan for e in real.episodes["r2r", "train"]}
    sources, weights = training_sources(config, graphs, r2r, say, train_scans=all_train)
    # The test split and FG-R2R share the budget (instructions capped at `token_cap` tokens).
    data_set = assemble(
        graphs=graphs,
        features=features,
        sources=sources,
        validation={s: r2r[s] for s in ("val_seen", "val_unseen")},
        instructions=[e.instruction for e in r2r["train"]],
        policy=config.policy,
        angle_repeat=config.train.angle_repeat,
        min_word_count=config.min_word_count,
        token_cap=config.token_cap,
        also_budget=[e for group in (r2r["test"], *fgr2r.values()) for e in group],
        log=say,
    )
    say(f"data: FG-R2R val_seen {len(fgr2r['val_seen'])}, val_unseen {len(fgr2r['val_unseen'])}")
    fine_tune_weights, fine_tune_from = fine_tuning(config, weights)
    setup = data_set.setup(
        weights=weights, fine_tune_weights=fine_tune_weights, fine_tune_from=fine_tune_from
    )
    vocab, budget = data_set.vocab, data_set.budget
    trainer = make_train(
        config.train,
        setup,
        out,
        loop=config.loop,
        run_config=config,
        resume_command=resume_command,
    )
    seeds = None if config.train.seeds == 1 else config.train.seeds
    say(
        f"model: {count_parameters(trainer.initial_params) // config.train.seeds:,} parameters"
        f"{f' per seed, {seeds} seeds' if seeds else ''}; IL {config.train.il.iterations} + RL "
        f"{config.train.rl.iterations} updates at batch {config.train.batch_size}"
    )
    result = trainer(resume=resume)
    say(f"trained in {result.seconds:.0f}s; evaluating every split")

    key = jax.random.key(config.train.seed + 100)
    device_graphs = jax.device_put(graphs)
    # Navigation is scored on R2R; FG-R2R (the same val paths) adds only re-initialization.
    # Re-initialization batches no larger than the FG-R2R splits need (rounded up to a multiple
    # of the mesh's devices, which must divide a batch): a prefix run's padding rows would still
    # run every step of the 80-step horizon. Full splits keep `eval_batch_size`.
    devices = sharding.make_mesh(config.loop.devices).size
    largest = max(len(episodes) for episodes in fgr2r.values())
    reinit_options = dict(
        patience=config.loop.reinit_patience,
        threshold=config.train.threshold,
        batch_size=min(config.loop.eval_batch_size, devices * -(-largest // devices)),
        teacher=config.train.teacher,
        angle_repeat=config.train.angle_repeat,
        device_graphs=device_graphs,
    )
    results: dict = {"r2r": {}, "fgr2r": {}, "features": {}}
    ours = {}  # split -> (episodes, standard EvalResult) of the trained agent, for the export
    scored = {}  # split -> evaluate_split's result of the trained agent, for episodes.json
    agents = _agents(trainer, result.runner.params)
    if not config.baselines:
        agents = {name: agent for name, agent in agents.items() if agent[1] is not None}
    for agent, (policy, params) in agents.items():
        results["features"][agent] = "geometric" if params is not None else "none"
        agent_seeds = seeds if params is not None else None  # learned agents carry the seeds
        for split in ("val_seen", "val_unseen"):
            values, standard, _ = evaluate_split(
                key,
                policy,
                params,
                setup,
                config.loop,
                config.train,
                r2r[split],
                device_graphs,
                seeds=agent_seeds,
            )
            results["r2r"].setdefault(agent, {})[split] = _seed_values(values)
            if agent == OURS:
                ours[split] = (r2r[split], standard)
                scored[split] = (values, standard, None)
            reinit = evaluate_reinit(
                key,
                policy,
                params,
                graphs,
                features,
                fgr2r[split],
                vocab,
                budget,
                seeds=agent_seeds,
                **reinit_options,
            )
            reinit_values = [r.metrics for r in reinit] if agent_seeds else reinit.metrics
            results["fgr2r"].setdefault(agent, {})[split] = _seed_values(reinit_values)
    il_history = [h for h in result.history if h["phase"] == "il"]
    step = steps_done(result.runner)
    train_seeds = [config.train.seed + s for s in range(config.train.seeds)]
    results.update(
        anchors=[
            dict(
                zip(
                    ("agent", "features", "source", "val_seen_sr", "val_unseen_sr", "other"),
                    a,
                    strict=True,
                )
            )
            for a in ANCHORS
        ],
        after_il=il_history[-1] if il_history else None,
        history=result.history,
        seeds=train_seeds,
        step=step,
        train_seconds=result.seconds,
        wall_seconds=time.perf_counter() - started,
        config=config_dict(config),
        # Popped by `write_results` into `episodes.json`.
        episodes=episode_record(OURS, train_seeds, step, scored),
    )
    if export_dir is not None:
        _, test, _ = evaluate_split(
            key,
            trainer.eval_policy,
            result.runner.params,
            setup,
            config.loop,
            config.train,
            r2r["test"],
            device_graphs,
            seeds=seeds,
        )
        ours["test"] = (r2r["test"], test)
        if seeds is None:
            results["export"] = export(setup, config, data, export_dir, ours)
        else:  # one submission per seed
            results["export"] = {
                f"seed{s}": export(
                    setup,
                    config,
                    data,
                    export_dir / f"seed{s}",
                    {split: (e, r[s]) for split, (e, r) in ours.items()},
                )
                for s in range(seeds)
            }
        say(f"submissions in {export_dir}: {results['export']}")
    say("done")
    return results


def _seed_values(values):
    """One evaluation's metrics, or with several seeds their `seed_mean`."""
    return seed_mean(values) if isinstance(values, list) else values


def write_results(results_dir: Path, results: dict) -> str:
    """Writes `episodes.json` (popped from `results`), then `r2r.json` and `r2r.md`, to
    `results_dir` (created if needed); returns the Markdown.

    Raises:
      WriteFault: the folder cannot be created or a file cannot be written.
    """
    record = results.pop("episodes")
    with faults.writing("the results folder", results_dir):
        results_dir.mkdir(parents=True, exist_ok=True)
    text = format_record(record)
    faults.write_atomic(results_dir / EPISODES_FILE, text, what="the per-episode results")
    table = results_markdown(results)
    faults.write_results(results_dir, "r2r", results, table)
    return table


def main(argv=None) -> int:
    """The command line (see the module docstring)."""
    parser = argparse.ArgumentParser(add_help=False)
    parser.add_argument("--fast", action="store_true")
    parser.add_argument("--out", type=Path)
    parser.add_argument("--results", type=Path)
    parser.add_argument("--resume", action="store_true")
    parser.add_argument("--data", type=Path)
    parser.add_argument("--export", type=Path)
    known, rest = parser.parse_known_args(argv)
    config = tyro.cli(
        R2RConfig,
        default=fast_config() if known.fast else R2RConfig(),
        args=rest,
        description=__doc__,
    )
    data = known.data or find_data_dir()
    if data is None:
        print(f"experiments.r2r: --data: {NO_DATA_MESSAGE}", file=sys.stderr)
        return 2
    stamp = time.strftime("%Y%m%d-%H%M%S")
    out = known.out or Path("runs") / f"r2r-{'fast-' if known.fast else ''}{stamp}"
    results_dir = known.results or out
    args = sys.argv[1:] if argv is None else argv
    command = faults.resume_command("python -m experiments.r2r", args, out)
    try:
        with faults.exit_on_fault(out / "checkpoints", command):
            results = run(
                config,
                data,
                out,
                resume=known.resume,
                export_dir=known.export,
                log=lambda m: print(m, flush=True),
                resume_command=command,
            )
    except (ConfigError, DataError) as err:
        print(f"experiments.r2r: {err}", file=sys.stderr)
        return 2
    if not sharding.is_writer():  # one writer in a distributed run (`--loop.distributed`)
        return 0
    with faults.exit_on_fault(out / "checkpoints", command):
        table = write_results(results_dir, results)
    print(table)
    return 0


if __name__ == "__main__":
    sys.exit(main())
