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
from lrxr.data.batching import make_batch
from lrxr.metrics_log import MetricsLogger, Progress
from lrxr.policy import init_policy, make_policy
from lrxr.rollout import Policy
from lrxr.training.setup import LoopConfig, TrainSetup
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
    mesh = _start_mesh(config, loop)
    graphdef, initial_params = _init_followers(config, setup)
    _check_reward_weights(config, setup)
    if config.il.progress_weight > 0 and not setup.policy_config.progress_monitor:
        raise ValueError(
            f"il.progress_weight {config.il.progress_weight} trains a progress monitor: the "
            "follower needs policy.progress_monitor"
        )
    program = _Program(
        config=config,
        setup=setup,
        loop=loop,
        mesh=mesh,
        graphdef=graphdef,
        initial_params=initial_params,
        eval_policy=make_policy(graphdef, train=False),
        chunk=_chunk_function(config),
        chunk_context=_chunk_context(config, setup, mesh, make_policy(graphdef, train=True)),
        phases=(("il", config.il.iterations), ("rl", config.rl.iterations)),
        out=out,
        run_config=run_config if run_config is not None else config,
        resume_text=resume_command or f"make_train(..., out_dir={str(out)!r})(resume=True)",
    )
    return Trainer(
        run=sharding.on_mesh(mesh, program.train),
        graphdef=graphdef,
        initial_params=initial_params,
        eval_policy=program.eval_policy,
    )


def _start_mesh(config: TrainConfig, loop: LoopConfig):
    """The device mesh of the run (after `jax.distributed` when `loop.distributed`), with
    both batch sizes checked against it; the writer process names it."""
    if loop.distributed:
        sharding.initialize()
    mesh = sharding.make_mesh(loop.devices)
    sharding.check_batch(config.batch_size, mesh, "batch_size")
    sharding.check_batch(loop.eval_batch_size, mesh, "loop.eval_batch_size")
    if sharding.is_writer():
        print(sharding.describe(mesh), flush=True)
    return mesh


def _init_followers(config: TrainConfig, setup: TrainSetup):
    """The follower's graph definition and initial parameters: seed `s` initialises from key
    `config.seed + s + 1`; with several seeds the parameters carry a leading seed axis."""
    made = [
        init_policy(
            jax.random.key(config.seed + s + 1), setup.policy_config, embeddings=setup.embeddings
        )
        for s in range(config.seeds)
    ]
    params = made[0][1] if config.seeds == 1 else stack_seeds([p for _, p in made])
    return made[0][0], params


def _check_reward_weights(config: TrainConfig, setup: TrainSetup) -> None:
    terms = config.rl.reward.split("+")
    if setup.reward_weights is not None and len(setup.reward_weights) != len(terms):
        raise ValueError(
            f"reward_weights: {len(setup.reward_weights)} weights for the {len(terms)} terms "
            f"of rl.reward {config.rl.reward!r}"
        )


def _chunk_function(config: TrainConfig) -> Callable:
    """One seed runs the unbatched program (the checkpoints of single runs keep their layout);
    several run `run_seeds_chunk`, whose batched matmuls round a little differently."""
    return run_chunk if config.seeds == 1 else run_seeds_chunk


def _chunk_context(config: TrainConfig, setup: TrainSetup, mesh, train_policy) -> dict:
    """The keyword arguments of every chunk: the policy, and the graphs, features and training
    data on the mesh's devices."""
    episodes, weights = episode_weights(setup.sources, setup.weights)
    fine_tune = None
    if setup.fine_tune_weights is not None:  # the same episodes, in the same order
        _, fine_tune = episode_weights(setup.sources, setup.fine_tune_weights)
    batch = make_batch(episodes, setup.graphs, setup.vocab, setup.budget)
    data = make_train_data(
        batch,
        weights,
        setup.reward_weights,
        fine_tune_weights=fine_tune,
        fine_tune_from=setup.fine_tune_from,
    )
    device_graphs = jax.device_put(setup.graphs)
    features = jax.device_put(setup.features) if setup.features is not None else None
    data, device_graphs, features = sharding.replicate((data, device_graphs, features), mesh)
    return dict(
        policy=train_policy,
        graphs=device_graphs,
        features=features,
        data=data,
        # The seed picks keys and initial parameters, never the program: one compile serves
        # them all.
        config=dataclasses.replace(config, seed=0, seeds=1),
    )


@dataclasses.dataclass(frozen=True)
class _Program:
    """What `make_train` prepares once and every call of its trainer runs."""

    config: TrainConfig
    setup: TrainSetup
    loop: LoopConfig
    mesh: Any
    graphdef: Any
    initial_params: Any
    eval_policy: Policy
    chunk: Callable  # `run_chunk` or `run_seeds_chunk`
    chunk_context: dict  # its keyword arguments
    phases: tuple[tuple[str, int], ...]  # (name, iterations), in order
    out: Path | None
    run_config: Any  # what `config.json` stores
    resume_text: str  # the command that resumes this run

    @property
    def checkpoints(self) -> Path | None:
        return self.out / "checkpoints" if self.out is not None else None

    @property
    def total(self) -> int:
        return sum(n for _, n in self.phases)

    @property
    def seeds(self) -> int | None:
        """The `seeds=` of evaluation and `chunk_means` (None: one seed)."""
        return None if self.config.seeds == 1 else self.config.seeds

    def train(
        self, key=None, *, resume: bool = True, stop_at: int | None = None, start=None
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
        signals = faults.stop_signals() if self.out is not None else contextlib.nullcontext()
        with faults.in_run(self.checkpoints, self.resume_text), signals as stop:
            run = _Run(self, stop_at=stop_at, stop=stop or faults.StopRequest())
            run.open(key, resume=resume, start=start)
            return run.schedule()


class _Run:
    """One call of a trainer: its runner, outputs and validation history, from the first
    runner (fresh, branched or resumed) through the chunks of each phase to the stop."""

    def __init__(self, program: _Program, *, stop_at: int | None, stop: faults.StopRequest):
        self.program = program
        self.loop = program.loop
        self.stop_at = stop_at
        self.stop = stop
        self.started = time.perf_counter()
        self.runner: RunnerState | None = None
        self.checkpointer: Checkpointer | None = None
        self.logger: MetricsLogger | None = None
        self.progress: Progress | None = None
        self.history: list[dict] = []
        self.last_validation: Validation | None = None
        self.halt: faults.Stopped | None = None  # a signal's stop
        self.early = False  # `stop_at` reached

    def open(self, key, *, resume: bool, start) -> None:
        """The first runner, the checkpointer and the metrics log (with `resume`, from the
        newest checkpoint and the validations logged before it), and the progress bar."""
        program = self.program
        self.runner = self._first_runner(key, start)
        if program.out is not None:
            self._open_outputs(resume, start)
        if program.out is not None and resume:  # the validations logged before its checkpoint
            self.history = logged_validations(program.out / "metrics.jsonl", self._step())
        self.progress = Progress(
            total=program.total,
            desc="train",
            initial=self._step(),
            disable=None if self.loop.progress is None else not self.loop.progress,
        )

    def _first_runner(self, key, start) -> RunnerState:
        program = self.program
        if start is not None:
            runner = jax.tree.map(jnp.copy, start)  # `run_chunk` donates its runner
        else:  # a copy: the chunks donate the runner, and the trainer may be called again
            params = jax.tree.map(jnp.copy, program.initial_params)
            runner = initial_runner(program.config, params, key)
        # Committed to its device(s), as a restored runner is: `jit` keys on committedness, so
        # a fresh and a resumed run then share one compiled chunk instead of compiling twice.
        if program.mesh.size > 1:
            return sharding.replicate(runner, program.mesh)
        return jax.device_put(runner, program.mesh.devices.flat[0])

    def _open_outputs(self, resume: bool, start) -> None:
        """The checkpointer (resuming from its newest intact checkpoint, and saying which) and,
        on the writer process, the metrics logger."""
        program, checkpoints = self.program, self.program.checkpoints
        self.checkpointer = Checkpointer(
            checkpoints,
            keep_last=self.loop.keep_last,
            best_metric=self.loop.best_metric,
            best_mode=self.loop.best_mode,
            config=program.run_config,
        )
        restored = self.checkpointer.restore_latest(self.runner) if resume else None
        if restored is not None:
            self.runner = restored.state
            print(f"resuming from checkpoint step {restored.step} in {checkpoints}", flush=True)
        elif resume:
            # A branched run names its start (the seeds of a seed axis share one step).
            first = None if start is None else int(np.asarray(start.step).flat[0])
            begin = "starting fresh" if first is None else f"starting from step {first}"
            print(f"no checkpoint in {checkpoints}: {begin}", flush=True)
        if sharding.is_writer():  # the other processes of a distributed run log nothing
            self.logger = MetricsLogger(
                program.out / "metrics.jsonl",
                resume_step=self._step() if resume else None,
                overwrite=not resume,
                tensorboard=self.loop.tensorboard,
            )

    def schedule(self) -> TrainResult:
        """The chunks of each phase, then the stop: a signal's `Stopped`, or the result."""
        try:
            phase_start = 0
            for phase, iterations in self.program.phases:
                phase_end = phase_start + iterations
                step = self._step()
                while step < phase_end and self.halt is None and not self.early:
                    step = self._chunk(phase, step, phase_end)
                phase_start = phase_end
        except BaseException:
            _close(self.progress, self.logger, self.checkpointer, quietly=True)  # keep the error
            raise
        _close(self.progress, self.logger)
        if self.halt is not None:
            self._stop_on_signal()
        if self.history and self.loop.summary and not self.early:
            print(summary_table(self.history), flush=True)
        return _result(
            self.runner,
            self.program.graphdef,
            self.history,
            self.checkpointer,
            self.program.out,
            self.started,
            self.last_validation,
        )

    def _chunk(self, phase: str, step: int, phase_end: int) -> int:
        """One chunk of updates, its log line, and the validation, checkpoint and stop it makes
        due: validation every `eval_every` iterations and at the phase end, a checkpoint at each
        validation, every `save_every` iterations and on a stop signal. Returns the new step."""
        program, loop = self.program, self.loop
        remaining = np.int32(phase_end - step)
        self.runner, info = program.chunk(
            self.runner, remaining, phase=phase, **program.chunk_context
        )
        means = chunk_means(sharding.to_host(info), program.seeds)
        new_step = self._step()
        self.progress.update(
            new_step - step, loss=means["loss"], reward=means["reward"], sr=means["sr"]
        )
        if self.logger is not None:
            self.logger.log(new_step, means, phase=phase)
        crossed_eval = (new_step // loop.eval_every) > (step // loop.eval_every)
        crossed_save = (new_step // loop.save_every) > (step // loop.save_every)
        values = None
        if crossed_eval or new_step == phase_end:
            values = self._validate(new_step, phase)
        # Every process stops at the same step (one tiny all-gather per chunk).
        signum = sharding.process_max(self.stop.signal or 0)
        if self.checkpointer is not None and (values is not None or crossed_save or signum):
            self.checkpointer.save(new_step, self.runner, metrics=values)
        self.halt = faults.Stopped(new_step, signum) if signum else None
        self.early = self.stop_at is not None and new_step >= self.stop_at
        return new_step

    def _validate(self, step: int, phase: str) -> dict[str, float]:
        """`validate` at `step`, logged, shown and kept in the history; its `"split/metric"`
        values."""
        program = self.program
        validation = validate(
            step,
            program.eval_policy,
            self.runner.params,
            program.setup,
            self.loop,
            program.config,
            program.chunk_context["graphs"],
        )
        self.last_validation = validation
        values = validation.values()
        self.history.append({"step": step, "phase": phase, **values})
        if self.logger is not None:
            self.logger.log(step, values, phase=f"{phase}/eval")
        shown = {k: v for k, v in values.items() if k.endswith(("/sr", "/spl", "/sa"))}
        self.progress.write(
            f"step {step} ({phase}) " + " ".join(f"{k}={v:.3f}" for k, v in shown.items())
        )
        return values

    def _stop_on_signal(self):
        """Closes the checkpointer, says how to resume and raises the signal's `Stopped`."""
        _close(self.checkpointer)
        if sharding.is_writer():
            print(
                f"stopped at step {self.halt.step} ({self.halt.signal.name}): resume with "
                f"{self.program.resume_text}",
                flush=True,
            )
        raise self.halt

    def _step(self) -> int:
        return steps_done(self.runner)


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
