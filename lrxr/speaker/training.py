"""Training the speaker: teacher-forced cross-entropy on (path, instruction) pairs, as jitted
chunks of `lax.scan`ned Adam updates (the follower's shape: `lrxr.training.updates`).

The training set lives on the device as one `SpeakerData` (the paths' action features,
computed once by `lrxr.speaker.paths`, and the instructions' tokens); every update samples
its batch there with the runner's key, so the key is the data-order state and a resumed run
replays exactly. The host loop (`train_speaker`) runs between chunks: it logs the chunk's mean
loss to `metrics.jsonl`, measures the validation perplexity every `eval_every` updates, and
saves orbax checkpoints (`lrxr.checkpoint.Checkpointer`, the best by val_seen perplexity:
val_unseen chooses nothing).
SIGTERM / SIGINT stop it at the next chunk boundary after a checkpoint (`lrxr.faults`).
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import math
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import optax
from flax import nnx, struct

from lrxr import faults
from lrxr.checkpoint import Checkpointer
from lrxr.config import ConfigError
from lrxr.metrics_log import MetricsLogger
from lrxr.speaker.config import SpeakerConfig
from lrxr.speaker.functional import init_speaker, speaker_loss
from lrxr.speaker.paths import PathBatch, action_features
from lrxr.training.updates import RunnerState
from lrxr.training.validation import logged_validations

__all__ = [
    "SpeakerData",
    "SpeakerTrainConfig",
    "SpeakerTrainResult",
    "bucket_by_length",
    "evaluate_nll",
    "initial_runner",
    "make_optimizer",
    "restore_speaker",
    "run_chunk",
    "sample_rows",
    "speaker_data",
    "train_speaker",
    "update",
]


@dataclasses.dataclass(frozen=True)
class SpeakerTrainConfig:
    """Optimisation and loop settings of the speaker."""

    seed: int = 0
    batch_size: int = 64
    learning_rate: float = 1e-3
    grad_clip: float = 5.0
    iterations: int = 20_000
    chunk: int = 50  # updates per jitted chunk (the host runs between chunks)
    eval_every: int = 1000
    save_every: int = 500
    keep_last: int = 2
    eval_batch_size: int = 256
    # Training rows in this many groups of about equal size by instruction length, each cut to
    # its longest instruction; an update draws its batch from one group (chosen in proportion
    # to its size, so every row stays equally likely), and its token scan is that group's
    # length, not the padding budget's. Each group is one branch of the compiled update.
    length_buckets: int = 1

    def __post_init__(self):
        names = ("batch_size", "chunk", "eval_every", "save_every", "keep_last", "length_buckets")
        for name in names:
            if getattr(self, name) < 1:
                raise ValueError(f"SpeakerTrainConfig.{name} must be >= 1")
        if self.iterations < 0:
            raise ValueError("SpeakerTrainConfig.iterations must be >= 0")


@struct.dataclass
class SpeakerData:
    """(path, instruction) pairs as arrays; `E` rows, `S = L - 1` moves, `T` tokens."""

    features: jax.Array  # [E, S, F + A] float32, action features, zeros past the moves
    feature_mask: jax.Array  # [E, S] bool, True at the path's moves
    tokens: jax.Array  # [E, T] int32, the instruction without markers, PAD_ID padded
    token_length: jax.Array  # [E] int32
    valid: jax.Array  # [E] bool, False for rows added to fill a batch

    @property
    def size(self) -> int:
        return self.tokens.shape[0]


def speaker_data(graphs, features, batch, *, angle_repeat: int, rows: int = 2048) -> SpeakerData:
    """The `SpeakerData` of an `lrxr.data.EpisodeBatch`: its paths' action features (computed
    `rows` episodes at a time, one compiled shape) and its tokens, on the device."""
    found, mask = action_features(
        graphs, features, PathBatch.of(batch), angle_repeat=angle_repeat, rows=rows
    )
    return SpeakerData(
        features=found,
        feature_mask=mask,
        tokens=jnp.asarray(batch.tokens),
        token_length=jnp.asarray(batch.token_length),
        valid=jnp.asarray(batch.valid),
    )


def bucket_by_length(data: SpeakerData, buckets: int) -> tuple[SpeakerData, ...]:
    """The valid rows of `data` in `buckets` groups of about equal size by `token_length`
    (shortest first), each group's tokens cut to its longest instruction (host side)."""
    host = jax.tree.map(np.asarray, data)
    rows = np.flatnonzero(host.valid)
    if len(rows) < buckets:
        raise ValueError(f"{len(rows)} valid rows cannot fill {buckets} length buckets")
    rows = rows[np.argsort(host.token_length[rows], kind="stable")]
    groups = []
    for part in np.array_split(rows, buckets):
        group = jax.tree.map(lambda x, i=part: x[i], host)
        longest = int(group.token_length.max())
        groups.append(jax.device_put(group.replace(tokens=group.tokens[:, :longest])))
    return tuple(groups)


def sample_rows(key, data: SpeakerData, batch_size: int) -> SpeakerData:
    """`batch_size` rows drawn uniformly with replacement among the valid ones."""
    p = data.valid.astype(jnp.float32)
    index = jax.random.choice(key, data.size, (batch_size,), p=p / jnp.sum(p))
    return jax.tree.map(lambda x: x[index], data)


def make_optimizer(config: SpeakerTrainConfig) -> optax.GradientTransformation:
    """Adam after global-norm gradient clipping."""
    return optax.chain(
        optax.clip_by_global_norm(config.grad_clip), optax.adam(config.learning_rate)
    )


def update(runner: RunnerState, active, *, graphdef, data: tuple[SpeakerData, ...], config):
    """One update: pick a length bucket of `data` by its size, sample a batch in it, take an
    Adam step (skipped when `active` is False)."""
    key, key_bucket, key_batch, key_loss = jax.random.split(runner.key, 4)
    loss_grad = jax.value_and_grad(functools.partial(speaker_loss, graphdef=graphdef), has_aux=True)

    def branch(bucket: SpeakerData):
        return lambda params: loss_grad(
            params, key_loss, sample_rows(key_batch, bucket, config.batch_size)
        )

    branches = [branch(bucket) for bucket in data]
    if len(branches) == 1:
        (loss, info), grads = branches[0](runner.params)
    else:
        sizes = jnp.stack([jnp.sum(bucket.valid) for bucket in data]).astype(jnp.float32)
        chosen = jax.random.choice(key_bucket, len(data), p=sizes / jnp.sum(sizes))
        (loss, info), grads = jax.lax.switch(chosen, branches, runner.params)
    updates, opt_state = make_optimizer(config).update(grads, runner.opt_state, runner.params)
    params = optax.apply_updates(runner.params, updates)
    keep = lambda new, old: jax.tree.map(lambda a, b: jnp.where(active, a, b), new, old)  # noqa: E731
    new = RunnerState(
        params=keep(params, runner.params),
        opt_state=keep(opt_state, runner.opt_state),
        key=jnp.where(active, key, runner.key),
        step=runner.step + active.astype(jnp.int32),
    )
    return new, {"loss": loss, "grad_norm": optax.tree.norm(grads), "active": active}


@functools.partial(jax.jit, static_argnames=("graphdef", "config"), donate_argnums=(0,))
def run_chunk(runner: RunnerState, remaining, *, graphdef, data: tuple[SpeakerData, ...], config):
    """`config.chunk` updates as one `lax.scan` over the length buckets `data`; those past
    `remaining` are skipped (one compiled program whatever the schedule's length). Returns the
    runner and `[chunk]` info."""
    step = functools.partial(update, graphdef=graphdef, data=data, config=config)
    return jax.lax.scan(
        lambda runner, i: step(runner, i < remaining), runner, jnp.arange(config.chunk)
    )


@functools.partial(jax.jit, static_argnames=("graphdef",))
def _batch_nll(params, batch: SpeakerData, *, graphdef):
    _, info = speaker_loss(params, None, batch, graphdef=graphdef)
    return info["nll"], info["count"]


def evaluate_nll(graphdef, params, data: SpeakerData, *, batch_size: int) -> dict[str, float]:
    """Teacher-forced `nll` (mean per target token, `<eos>` included) and `perplexity`
    `exp(nll)` of every valid row of `data`, without dropout, `batch_size` rows per call."""
    total, count = 0.0, 0
    for start in range(0, data.size, batch_size):
        index = np.arange(start, start + batch_size)
        clipped = np.minimum(index, data.size - 1)
        part = jax.tree.map(lambda x, i=clipped: x[i], data)
        part = part.replace(valid=part.valid & jnp.asarray(index < data.size))
        nll, n = _batch_nll(params, part, graphdef=graphdef)
        total, count = total + float(nll), count + int(n)
    mean = total / max(count, 1)
    return {"nll": mean, "perplexity": math.exp(mean), "tokens": count}


@dataclasses.dataclass
class SpeakerTrainResult:
    """A finished (or resumed-and-finished) speaker run."""

    graphdef: nnx.GraphDef
    params: Any
    history: list[dict]  # one record per validation: step and "split/metric" values
    seconds: float  # wall time of this call
    updates_per_second: float  # over this call's chunks after the first (compile excluded)
    updates: int = 0  # updates this call ran (0: a finished run resumed)


def initial_runner(config: SpeakerTrainConfig, model: SpeakerConfig):
    """`(graphdef, RunnerState)` a run of `config` starts from: what `train_speaker` trains
    and the structure `restore_speaker` restores into."""
    graphdef, params = init_speaker(jax.random.key(config.seed + 1), model)
    runner = RunnerState(
        params=params,
        opt_state=make_optimizer(config).init(params),
        key=jax.random.key(config.seed),
        step=jnp.zeros((), jnp.int32),
    )
    return graphdef, runner


def train_speaker(
    config: SpeakerTrainConfig,
    model: SpeakerConfig,
    data: SpeakerData,
    validation: Mapping[str, SpeakerData],
    out_dir: str | Path | None = None,
    *,
    resume: bool = False,
    run_config: Any = None,
    best_metric: str | None = "val_seen/perplexity",
    resume_command: str | None = None,
    log: Callable[[str], None] = print,
) -> SpeakerTrainResult:
    """Trains a speaker for `config.iterations` updates (see the module docstring).

    Args:
      config: optimisation and loop settings (static for the jitted chunk).
      model: the speaker's sizes (with the data's `vocab_size` and `feature_size`).
      data: the training pairs (`speaker_data`).
      validation: split name -> pairs whose perplexity is measured every `eval_every`
        updates and at the end.
      out_dir: where `checkpoints/` (with `config.json`) and `metrics.jsonl` go; None trains
        in memory.
      resume: continue from the latest checkpoint in `out_dir` (a fresh start when none);
        without it, an `out_dir` that already holds checkpoints is a `ConfigError`.
      run_config: the experiment config stored in `config.json` (default `config`).
      best_metric: the validation value that ranks checkpoints (lower is better).
      resume_command: the command named when a signal stops the run.
    """
    started = time.perf_counter()
    graphdef, runner = initial_runner(config, model)
    runner = jax.device_put(runner, jax.devices()[0])  # committed, like a restored one
    out = Path(out_dir) if out_dir is not None else None
    run = _SpeakerRun(graphdef, config, validation, log)
    if out is not None:
        runner = run.open(out, runner, resume, run_config=run_config, best_metric=best_metric)
    first_step = int(runner.step)
    signals = faults.stop_signals() if out is not None else contextlib.nullcontext()
    resume_text = resume_command or f"train_speaker(..., out_dir={str(out)!r}, resume=True)"
    try:
        with faults.in_run(out / "checkpoints" if out else None, resume_text), signals as stop:
            runner = run.schedule(runner, data, stop, resume_text)
    finally:
        for resource in (run.logger, run.checkpointer):
            if resource is not None:
                resource.close()
    return SpeakerTrainResult(
        graphdef=graphdef,
        params=runner.params,
        history=run.history,
        seconds=time.perf_counter() - started,
        updates_per_second=(
            run.timed_updates / run.timed_seconds if run.timed_seconds else float("nan")
        ),
        updates=int(runner.step) - first_step,
    )


class _SpeakerRun:
    """The host side of one `train_speaker` call: outputs, validations and the chunk loop."""

    def __init__(self, graphdef, config: SpeakerTrainConfig, validation, log: Callable):
        self.graphdef = graphdef
        self.config = config
        self.validation = validation
        self.log = log
        self.checkpointer: Checkpointer | None = None
        self.logger: MetricsLogger | None = None
        self.history: list[dict] = []
        # This call's chunks after its first (which compiles), for `updates_per_second`.
        self.timed_updates, self.timed_seconds = 0, 0.0

    def open(self, out: Path, runner, resume: bool, *, run_config, best_metric) -> RunnerState:
        """Opens the checkpointer and metrics log in `out`; with `resume`, the runner of the
        latest checkpoint (returned) and the validations logged up to it. Without `resume`, a
        folder that already holds checkpoints is a `ConfigError`."""
        config = self.config
        self.checkpointer = Checkpointer(
            out / "checkpoints",
            keep_last=config.keep_last,
            best_metric=best_metric,
            best_mode="min",
            config=run_config if run_config is not None else config,
        )
        if not resume and self.checkpointer.latest_step() is not None:
            self.checkpointer.close()
            raise ConfigError(
                f"{out / 'checkpoints'} already holds a run (step "
                f"{self.checkpointer.latest_step()}): resume it, or train into another folder"
            )
        restored = self.checkpointer.restore_latest(runner) if resume else None
        if restored is not None:
            runner = restored.state
            self.log(f"resuming from checkpoint step {restored.step} in {out / 'checkpoints'}")
        self.logger = MetricsLogger(
            out / "metrics.jsonl",
            resume_step=int(runner.step) if resume else None,
            overwrite=not resume,
        )
        # A resumed run's history starts with the validations it logged up to its checkpoint,
        # so it is the uninterrupted run's (and a finished run resumed, e.g. to score it again,
        # keeps it).
        if resume:
            logged = logged_validations(out / "metrics.jsonl", int(runner.step))
            self.history = [{k: v for k, v in r.items() if k != "phase"} for r in logged]
        return runner

    def schedule(self, runner, data: SpeakerData, stop, resume_text: str) -> RunnerState:
        """The chunks up to `config.iterations`, then a last validation if none ran at the
        final step; a stop signal ends it at a chunk boundary with `Stopped`."""
        config = self.config
        # Only what an update reads is static: runs that differ in their schedule, loop or
        # seed (a resumed run given more iterations) share one compiled chunk.
        program = dataclasses.replace(
            config, seed=0, iterations=0, eval_every=1, save_every=1, keep_last=1, eval_batch_size=1
        )
        buckets = bucket_by_length(data, config.length_buckets)
        step = int(runner.step)
        first = True  # this call's first chunk compiles: kept out of the timing
        while step < config.iterations:
            tick = time.perf_counter()
            runner, info = run_chunk(
                runner,
                np.int32(config.iterations - step),
                graphdef=self.graphdef,
                data=buckets,
                config=program,
            )
            info = jax.device_get(info)
            new_step = int(runner.step)
            if not first:
                self.timed_updates += new_step - step
                self.timed_seconds += time.perf_counter() - tick
            first = False
            self._after_chunk(runner, info, step, new_step, stop, resume_text)
            step = new_step
        if self.validation and (not self.history or self.history[-1]["step"] < step):
            self.validate(runner, step)  # none logged at this step by this call
        return runner

    def _after_chunk(self, runner, info, step: int, new_step: int, stop, resume_text: str):
        """Logs a chunk's mean loss and runs the validation, checkpoint and stop it makes
        due."""
        config = self.config
        active = info.pop("active")
        means = {k: float(np.mean(v[active])) for k, v in info.items()}
        if self.logger is not None:
            self.logger.log(new_step, means, phase="speaker")
        crossed = lambda every: new_step // every > step // every  # noqa: E731
        values = None
        if crossed(config.eval_every) or new_step == config.iterations:
            values = self.validate(runner, new_step)
        else:
            self.log(f"step {new_step} loss={means['loss']:.3f}")
        signum = stop.signal if stop is not None else None
        if self.checkpointer is not None and (values or crossed(config.save_every) or signum):
            self.checkpointer.save(new_step, runner, metrics=values)
        if signum:
            self.log(f"stopped at step {new_step}: resume with {resume_text}")
            raise faults.Stopped(new_step, signum)

    def validate(self, runner, step: int) -> dict[str, float]:
        """The perplexity of every validation split at `step`, logged and kept in the
        history."""
        values = {}
        for split, pairs in self.validation.items():
            found = evaluate_nll(
                self.graphdef, runner.params, pairs, batch_size=self.config.eval_batch_size
            )
            values.update({f"{split}/{k}": v for k, v in found.items() if k != "tokens"})
        self.history.append({"step": step, **values})
        if self.logger is not None:
            self.logger.log(step, values, phase="speaker/eval")
        self.log(f"step {step} " + " ".join(f"{k}={v:.3f}" for k, v in values.items()))
        return values


def restore_speaker(
    checkpoints: str | Path,
    model: SpeakerConfig,
    config: SpeakerTrainConfig,
    *,
    best: bool = True,
    best_metric: str = "val_seen/perplexity",
):
    """The speaker saved in a `checkpoints` folder of `train_speaker`: `(graphdef, params,
    step)`, the best checkpoint by its validation metric (`best=False`: the latest).

    Raises:
      FileNotFoundError: the folder holds no checkpoint.
    """
    graphdef, template = initial_runner(config, model)
    with Checkpointer(
        checkpoints, keep_last=config.keep_last, best_metric=best_metric, best_mode="min"
    ) as checkpointer:
        restored = (checkpointer.restore_best(template) if best else None) or (
            checkpointer.restore_latest(template)
        )
    if restored is None:
        raise FileNotFoundError(f"no speaker checkpoint in {checkpoints}")
    return graphdef, restored.state.params, restored.step
