"""The host side of training: chunks, validation, checkpoints, logs and resume.

`make_train(config, setup, out_dir)` returns a `Trainer`; calling it runs the schedule. Each call
of the jitted `lrxr.training.updates.run_chunk` runs `config.chunk` updates on the device; between
chunks the host logs the chunk's mean metrics (JSON Lines, optional TensorBoard, a progress bar),
validates every `eval_every` iterations and at the end of each phase (standard metrics, and
re-initialization metrics for splits with sub-paths), and saves orbax checkpoints at every
validation and every `save_every` iterations (keeping the last `keep_last` and the best by
`best_metric`). With `resume=True` a run picks up from the newest intact checkpoint in `out_dir`
(and says which step) and, because the runner's PRNG key drives both the data order and every
sample, ends with exactly the parameters of an uninterrupted run.

Faults (`lrxr.faults`): SIGTERM (a scheduler's preemption) or SIGINT (Ctrl-C) stops the run at
the end of the chunk in flight with a checkpoint of that step, one line saying how to resume,
and `Stopped` (exit status 143 / 130); every process of a distributed run agrees on the stop
at each chunk boundary, so all stop at the same step and save it together. A failed write is a
`WriteFault` naming the file, the last complete checkpoint step and the resume command.
"""

from __future__ import annotations

import contextlib
import dataclasses
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from lrxr import faults, sharding
from lrxr.checkpoint import Checkpointer
from lrxr.data.batching import PaddingBudget, make_batch
from lrxr.data.vocab import Vocab
from lrxr.metrics_log import MetricsLogger, Progress
from lrxr.policy import PolicyConfig, init_policy, make_policy
from lrxr.rollout import Policy
from lrxr.training.updates import (
    RunnerState,
    TrainConfig,
    init_runner,
    init_runners,
    make_train_data,
    run_chunk,
    run_seeds_chunk,
)
from lrxr.training.validation import (  # re-exported: the loop's validation, as before
    SUMMARY_METRICS,
    Validation,
    evaluate_split,
    logged_validations,
    seed_mean,
    summary_table,
    validate,
    validation_key,
)

__all__ = [
    "SUMMARY_METRICS",
    "LoopConfig",
    "TrainResult",
    "TrainSetup",
    "Trainer",
    "Validation",
    "chunk_means",
    "episode_weights",
    "evaluate_split",
    "initial_runner",
    "logged_validations",
    "make_train",
    "seed_keys",
    "seed_mean",
    "stack_seeds",
    "steps_done",
    "summary_table",
    "validate",
    "validation_key",
]


@dataclasses.dataclass(frozen=True)
class LoopConfig:
    """How often the host validates, checkpoints and logs (in iterations)."""

    eval_every: int = 2000
    save_every: int = 1000  # also saved at every validation (and so at each phase end)
    keep_last: int = 3
    best_metric: str = "val_seen/sr"  # val_unseen never chooses a checkpoint
    best_mode: str = "max"
    eval_batch_size: int = 64
    eval_max_episodes: int | None = None  # validate on a prefix of each split (faster)
    reinit_patience: int = 10
    tensorboard: bool = False
    progress: bool | None = None  # None: a bar when stderr is a terminal
    summary: bool = True  # print the validation history as a table at the end
    devices: int | None = None  # data-parallel over this many local devices (None: all)
    distributed: bool = False  # start `jax.distributed` from the environment (`lrxr.sharding`)


@dataclasses.dataclass
class TrainSetup:
    """Everything a run reads, prepared on the host.

    Attributes:
      graphs: the `GraphSet` of every scan the episodes use.
      features: a `FeatureTable` aligned with `graphs`, or None (angle features only).
      sources: training episodes by source name (e.g. "sub", "synthesized", "complete").
      weights: mixing weight of each source (a batch draws a source with this probability);
        None: every episode equally likely.
      validation: validation episodes by split name.
      vocab, budget: tokenization and the padding budget shared by all splits.
      policy_config: the model; `embeddings` optionally initialises its word embeddings.
      reward_weights: how much each `+`-joined term of the RL reward counts (default 1 each);
        runs that differ only here share one compiled RL program.
    """

    graphs: Any
    features: Any
    sources: Mapping[str, Sequence]
    weights: Mapping[str, float] | None
    validation: Mapping[str, Sequence]
    vocab: Vocab
    budget: PaddingBudget
    policy_config: PolicyConfig
    embeddings: np.ndarray | None = None
    reward_weights: Sequence[float] | None = None  # of `TrainConfig.rl.reward`'s terms


@dataclasses.dataclass
class TrainResult:
    runner: RunnerState
    graphdef: Any
    history: list[dict]  # one record per validation: step, phase, "split/metric" values
    # (a resumed run's starts with those its metrics log holds from before its checkpoint)
    best_step: int | None
    out_dir: Path | None
    seconds: float
    # The last validation this call ran, with its per-episode records (None: it ran none, as
    # when a run resumes at its last step; `validate` scores those parameters again).
    last_validation: Validation | None = None


@dataclasses.dataclass(frozen=True)
class Trainer:
    """What `make_train` builds: the run function and the model it trains.

    Calling it runs (or continues) the schedule: `trainer(key=None, *, resume=True,
    stop_at=None, start=None) -> TrainResult`. With `TrainConfig.seeds = S > 1` the runner,
    `initial_params` and the result's runner carry a leading seed axis `[S]` (a given `key`
    must be `[S]` keys too), and every logged, validated and saved metric is the mean over the
    seeds with each seed's value beside it (`seed_mean`).
    """

    run: Callable[..., TrainResult]
    graphdef: Any  # nnx.GraphDef of the follower
    initial_params: Any  # its parameters before training
    eval_policy: Policy  # the deterministic (dropout-free) policy, for evaluation

    def __call__(self, key=None, *, resume: bool = True, stop_at: int | None = None, start=None):
        return self.run(key, resume=resume, stop_at=stop_at, start=start)


def episode_weights(sources: Mapping[str, Sequence], weights: Mapping[str, float] | None):
    episodes, per_episode = [], []
    for name, items in sources.items():
        items = list(items)
        if not items:
            continue
        w = 1.0 if weights is None else float(weights.get(name, 0.0))
        if w < 0:
            raise ValueError(f"weights[{name!r}] must be >= 0, got {w}")
        episodes.extend(items)
        per_episode.extend([w if weights is None else w / len(items)] * len(items))
    if weights is not None:
        unknown = set(weights) - set(sources)
        if unknown:
            raise ValueError(f"weights name sources that do not exist: {sorted(unknown)}")
    return episodes, np.asarray(per_episode)


def make_train(
    config: TrainConfig,
    setup: TrainSetup,
    out_dir: str | Path | None = None,
    *,
    loop: LoopConfig = LoopConfig(),
    run_config: Any = None,
    resume_command: str | None = None,
) -> Trainer:
    """Builds the `Trainer` of one run: `trainer(key=None, *, resume=True, stop_at=None)`.

    Args:
      config: optimisation, IL and RL settings (static for the jitted chunks).
      setup: data, vocabulary and model (see `TrainSetup`).
      out_dir: where checkpoints (`checkpoints/`), `metrics.jsonl` and `config.json` go;
        None trains in memory only (no resume).
      loop: validation / checkpoint / logging cadence.
      run_config: the whole experiment config to store in `config.json` (default `config`).
      resume_command: the command that continues this run, named when a signal stops it or a
        write fails (default: a `make_train` call on `out_dir`).
    """
    out = Path(out_dir) if out_dir is not None else None
    if loop.distributed:
        sharding.initialize()
    mesh = sharding.make_mesh(loop.devices)
    sharding.check_batch(config.batch_size, mesh, "batch_size")
    sharding.check_batch(loop.eval_batch_size, mesh, "loop.eval_batch_size")
    if sharding.is_writer():
        print(sharding.describe(mesh), flush=True)
    seeds = config.seeds
    made = [
        init_policy(
            jax.random.key(config.seed + s + 1), setup.policy_config, embeddings=setup.embeddings
        )
        for s in range(seeds)
    ]
    graphdef = made[0][0]
    initial_params = made[0][1] if seeds == 1 else stack_seeds([p for _, p in made])
    train_policy = make_policy(graphdef, train=True)
    eval_policy = make_policy(graphdef, train=False)
    terms = config.rl.reward.split("+")
    if setup.reward_weights is not None and len(setup.reward_weights) != len(terms):
        raise ValueError(
            f"reward_weights: {len(setup.reward_weights)} weights for the {len(terms)} terms "
            f"of rl.reward {config.rl.reward!r}"
        )
    episodes, weights = episode_weights(setup.sources, setup.weights)
    batch = make_batch(episodes, setup.graphs, setup.vocab, setup.budget)
    data = make_train_data(batch, weights, setup.reward_weights)
    device_graphs = jax.device_put(setup.graphs)
    features = jax.device_put(setup.features) if setup.features is not None else None
    data, device_graphs, features = sharding.replicate((data, device_graphs, features), mesh)
    phases = [("il", config.il.iterations), ("rl", config.rl.iterations)]
    total = sum(n for _, n in phases)

    # The seed picks keys and initial parameters, never the program: one compile serves them all.
    program_config = dataclasses.replace(config, seed=0, seeds=1)
    chunk_context = dict(
        policy=train_policy,
        graphs=device_graphs,
        features=features,
        data=data,
        config=program_config,
    )

    # One seed runs the unbatched program (the checkpoints of single runs keep their layout);
    # several run `run_seeds_chunk`, whose batched matmuls round a little differently.
    chunk_fn = run_chunk if seeds == 1 else run_seeds_chunk
    multi = None if seeds == 1 else seeds  # the `seeds=` of evaluation and `chunk_means`

    checkpoints = out / "checkpoints" if out is not None else None
    resume_text = resume_command or f"make_train(..., out_dir={str(out)!r})(resume=True)"

    def train(
        key=None, *, resume: bool = True, stop_at: int | None = None, start=None
    ) -> TrainResult:
        """Runs (or continues) the whole schedule; `stop_at` stops early at that iteration
        (rounded up to a chunk), as a crash would: without saving (what resumes is the last
        checkpoint written before it). `start` is a `RunnerState` to begin from when there is
        no checkpoint to resume (e.g. another run's IL-phase end, to branch RL runs from one
        IL phase); its `step` decides where the schedule picks up.

        With an `out_dir`, SIGTERM and SIGINT stop the run at the end of the chunk in flight
        (after a validation due at that step), with a checkpoint of that step: `Stopped`, a
        `SystemExit` of status 143 / 130. A failed write is a `WriteFault` naming the last
        complete checkpoint step and the resume command."""
        signals = faults.stop_signals() if out is not None else contextlib.nullcontext()
        with faults.in_run(checkpoints, resume_text), signals as stop:
            return schedule(key, resume, stop_at, start, stop or faults.StopRequest())

    def schedule(key, resume, stop_at, start, stop: faults.StopRequest) -> TrainResult:
        """The body of `train`: resume, the chunks of each phase, validation and saves."""
        started = time.perf_counter()
        if start is not None:
            runner = jax.tree.map(jnp.copy, start)  # `run_chunk` donates its runner
        else:  # a copy: the chunks donate the runner, and the trainer may be called again
            runner = initial_runner(config, jax.tree.map(jnp.copy, initial_params), key)
        # Committed to its device(s), as a restored runner is: `jit` keys on committedness, so
        # a fresh and a resumed run then share one compiled chunk instead of compiling twice.
        if mesh.size > 1:
            runner = sharding.replicate(runner, mesh)
        else:
            runner = jax.device_put(runner, mesh.devices.flat[0])
        checkpointer = logger = None
        if out is not None:
            checkpointer = Checkpointer(
                checkpoints,
                keep_last=loop.keep_last,
                best_metric=loop.best_metric,
                best_mode=loop.best_mode,
                config=run_config if run_config is not None else config,
            )
            restored = checkpointer.restore_latest(runner) if resume else None
            if restored is not None:
                runner = restored.state
                print(f"resuming from checkpoint step {restored.step} in {checkpoints}", flush=True)
            elif resume:
                # A branched run names its start (the seeds of a seed axis share one step).
                first = None if start is None else int(np.asarray(start.step).flat[0])
                begin = "starting fresh" if first is None else f"starting from step {first}"
                print(f"no checkpoint in {checkpoints}: {begin}", flush=True)
            if sharding.is_writer():  # the other processes of a distributed run log nothing
                logger = MetricsLogger(
                    out / "metrics.jsonl",
                    resume_step=steps_done(runner) if resume else None,
                    overwrite=not resume,
                    tensorboard=loop.tensorboard,
                )
        history: list[dict] = []
        if out is not None and resume:  # the validations logged before its checkpoint
            history = logged_validations(out / "metrics.jsonl", steps_done(runner))
        progress = Progress(
            total=total,
            desc="train",
            initial=steps_done(runner),
            disable=None if loop.progress is None else not loop.progress,
        )
        validations: list[Validation] = []  # the last one goes to the result

        def evaluate_now(step: int, phase: str):
            """`validate` at `step`, as `"split/metric"` values."""
            validation = validate(
                step, eval_policy, runner.params, setup, loop, config, device_graphs
            )
            validations[:] = [validation]
            values = validation.values()
            record = {"step": step, "phase": phase, **values}
            history.append(record)
            if logger is not None:
                logger.log(step, values, phase=f"{phase}/eval")
            shown = {k: v for k, v in values.items() if k.endswith(("/sr", "/spl", "/sa"))}
            progress.write(
                f"step {step} ({phase}) " + " ".join(f"{k}={v:.3f}" for k, v in shown.items())
            )
            return values

        halt: faults.Stopped | None = None  # a signal's stop
        early = False  # `stop_at` reached
        try:
            phase_start = 0
            for phase, iterations in phases:
                phase_end = phase_start + iterations
                step = steps_done(runner)
                while step < phase_end and halt is None and not early:
                    remaining = np.int32(phase_end - step)
                    runner, info = chunk_fn(runner, remaining, phase=phase, **chunk_context)
                    means = chunk_means(sharding.to_host(info), multi)
                    new_step = steps_done(runner)
                    progress.update(
                        new_step - step, loss=means["loss"], reward=means["reward"], sr=means["sr"]
                    )
                    if logger is not None:
                        logger.log(new_step, means, phase=phase)
                    crossed_eval = (new_step // loop.eval_every) > (step // loop.eval_every)
                    crossed_save = (new_step // loop.save_every) > (step // loop.save_every)
                    step = new_step
                    values = None
                    if crossed_eval or step == phase_end:
                        values = evaluate_now(step, phase)
                    # Every process stops at the same step (one tiny all-gather per chunk).
                    signum = sharding.process_max(stop.signal or 0)
                    if checkpointer is not None and (values is not None or crossed_save or signum):
                        checkpointer.save(step, runner, metrics=values)
                    halt = faults.Stopped(step, signum) if signum else None
                    early = stop_at is not None and step >= stop_at
                phase_start = phase_end
        except BaseException:
            _close(progress, logger, checkpointer, quietly=True)  # keep the error on its way
            raise
        _close(progress, logger)
        if halt is not None:
            _close(checkpointer)
            if sharding.is_writer():
                print(
                    f"stopped at step {halt.step} ({halt.signal.name}): resume with {resume_text}",
                    flush=True,
                )
            raise halt
        if history and loop.summary and not early:
            print(summary_table(history), flush=True)
        last = validations[-1] if validations else None
        return _result(runner, graphdef, history, checkpointer, out, started, last)

    return Trainer(
        run=sharding.on_mesh(mesh, train),
        graphdef=graphdef,
        initial_params=initial_params,
        eval_policy=eval_policy,
    )


def stack_seeds(trees: Sequence[Any]):
    """`S` pytrees of one structure as one with a leading seed axis."""
    return jax.tree.map(lambda *leaves: jnp.stack(leaves), *trees)


def initial_runner(config: TrainConfig, params, key=None) -> RunnerState:
    """The runner a run of `config` starts from with `params` (from `make_train`): one seed's
    `init_runner`, or with `config.seeds > 1` the `init_runners` of `seed_keys`; `key` (`[S]`
    keys for several seeds) replaces the default."""
    if config.seeds == 1:
        return init_runner(jax.random.key(config.seed) if key is None else key, params, config)
    return init_runners(seed_keys(config) if key is None else key, params, config)


def seed_keys(config: TrainConfig) -> jax.Array:
    """The `[S]` runner keys of a `config.seeds` run: seed `s` starts from the key a single
    run with `seed = config.seed + s` starts from (and from its initial parameters)."""
    return jnp.stack([jax.random.key(config.seed + s) for s in range(config.seeds)])


def steps_done(runner: RunnerState) -> int:
    """Iterations done (the seeds of a multi-seed runner step together)."""
    return int(np.asarray(runner.step).reshape(-1)[0])


def chunk_means(info: Mapping[str, np.ndarray], seeds: int | None) -> dict[str, float]:
    """A chunk's mean metrics over its active iterations (`info` from `run_chunk`; with
    `seeds`, `[S, chunk]` arrays from `run_seeds_chunk`, reported by `seed_mean`)."""
    info = dict(info)
    active = info.pop("active")
    if seeds is None:
        return {k: float(np.mean(v[active])) for k, v in info.items()}
    return seed_mean(
        [{k: float(np.mean(v[s][active[s]])) for k, v in info.items()} for s in range(seeds)]
    )


def _close(*resources, quietly: bool = False) -> None:
    """Closes each resource that is not None; `quietly` drops their errors (for when another
    error is already on its way out, which is the one to report)."""
    for resource in resources:
        if resource is None:
            continue
        if quietly:
            with contextlib.suppress(Exception):
                resource.close()
        else:
            resource.close()


def _result(runner, graphdef, history, checkpointer, out, started, last) -> TrainResult:
    best = checkpointer.best_step() if checkpointer is not None else None
    if checkpointer is not None:
        checkpointer.close()
    return TrainResult(
        runner=runner,
        graphdef=graphdef,
        history=history,
        best_step=best,
        out_dir=out,
        seconds=time.perf_counter() - started,
        last_validation=last,
    )
