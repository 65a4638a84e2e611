"""Imitation learning then REINFORCE, as jitted chunks of `lax.scan`ned updates.

The recipe of Landmark-RxR (He et al. 2021, section 4.2): imitation learning (IL) with student
forcing for `il.iterations` updates, then REINFORCE (Williams 1992; paper Eq. 5-6) for
`rl.iterations` updates with an episodic reward `R` and the batch-mean baseline:

    loss = -1/B sum_b sum_t log p(a_t^b) (R^b - mean_b R^b)

The shape follows `make_train(config) -> train(key)` (purejaxrl): a named `RunnerState`, module
level `il_loss` / `rl_loss` / `update` functions, and `run_chunk`, one jitted `lax.scan` over
`chunk` iterations; the host loop (`lrxr.training.loop`) only runs between chunks. The training set
lives on the device as one stacked `EpisodeBatch`; each iteration samples its batch there with
the runner's key (source mixing weights become per-episode probabilities), so the PRNG key *is*
the data-order state and a resumed run replays exactly.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Literal

import jax
import jax.numpy as jnp
import numpy as np
import optax
from flax import struct

from lrxr import metrics, rewards, sharding
from lrxr.config import added_field
from lrxr.rollout import Policy, rollout

__all__ = [
    "REWARD_TERMS",
    "Forcing",
    "ILConfig",
    "RLConfig",
    "RunnerState",
    "TrainConfig",
    "TrainData",
    "episode_reward",
    "il_loss",
    "imitation_nll",
    "progress_estimate",
    "progress_loss",
    "progress_target",
    "init_runner",
    "init_runners",
    "learning_rate_schedule",
    "make_optimizer",
    "make_train_data",
    "rl_loss",
    "run_chunk",
    "run_seeds_chunk",
    "sample_batch",
    "update",
]


Forcing = Literal["teacher", "student", "mixed"]
REWARD_TERMS = ("sr", "goal", "ndtw", "sdtw", "fidelity", "focal_soft", "focal_hard")


@dataclasses.dataclass(frozen=True)
class ILConfig:
    """Imitation learning. Paper: 100,000 iterations of student forcing.

    Two ways to teach stopping, both off by default (the loss is then exactly the paper's):
    `stop_weight` weighs the cross-entropy of the steps whose teacher action is STOP (in every
    IL term, the RL phase's `il_weight` one too), and `progress_weight` adds the self-monitoring
    agent's progress loss (Ma et al. 2019; `progress_loss`) to the IL phase, which needs a
    follower with `PolicyConfig.progress_monitor`.
    """

    iterations: int = 100_000
    forcing: Forcing = "student"
    teacher_probability: float = 0.5  # for forcing="mixed"
    stop_weight: float = added_field(1.0)
    """Weight of a STOP step's cross-entropy (1: every live step counts the same)."""
    progress_weight: float = added_field(0.0)
    """Weight of the progress monitor's mean squared error in the IL loss (0: none)."""

    def __post_init__(self):
        if not (self.stop_weight >= 0 and self.progress_weight >= 0):
            raise ValueError(
                f"il.stop_weight and il.progress_weight must be >= 0, got {self.stop_weight} "
                f"and {self.progress_weight}"
            )


@dataclasses.dataclass(frozen=True)
class RLConfig:
    """REINFORCE after IL. Paper: 20,000 iterations, pure RL (il_weight 0), k = 2 critical points.

    `reward` is one term or several joined by "+": `sr` (= `goal`), `ndtw`, `sdtw`, `fidelity`
    (nDTW + SR), `focal_soft` (Eq. 1-2), `focal_hard` (Eq. 3-4); e.g. "focal_soft+sr".
    """

    iterations: int = 20_000
    reward: str = "focal_soft"
    critical_points: int = 2
    focal_weight: float = 10.0
    entropy_weight: float = 0.0
    il_weight: float = 0.0
    learning_rate: float | None = None  # None: keep the IL learning rate


@dataclasses.dataclass(frozen=True)
class TrainConfig:
    """Optimisation and rollout settings; the defaults are the paper's."""

    seed: int = 0
    seeds: int = 1  # independent runs (seeds `seed`, `seed + 1`, ...) trained as one program
    batch_size: int = 100
    learning_rate: float = 1e-4
    grad_clip: float = 40.0
    max_steps: int = 20
    chunk: int = 100  # iterations per jitted chunk (the host runs between chunks)
    teacher: Literal["path", "shortest"] = "path"
    threshold: float = 3.0
    angle_repeat: int = 32
    remat: bool = False  # recompute rollout steps in the backward pass (`lrxr.rollout.rollout`)
    il: ILConfig = ILConfig()
    rl: RLConfig = RLConfig()

    def __post_init__(self):
        for term in self.rl.reward.split("+"):
            if term not in REWARD_TERMS:
                raise ValueError(f"rl.reward: unknown term {term!r}; choose from {REWARD_TERMS}")
        if self.chunk < 1 or self.batch_size < 1 or self.seeds < 1:
            raise ValueError("chunk, batch_size and seeds must be positive")


@struct.dataclass
class RunnerState:
    """Everything a training run carries between iterations (and saves in checkpoints)."""

    params: object  # the policy's parameter pytree
    opt_state: object  # optax state
    key: jax.Array  # [] typed PRNG key (`jax.random.key`): dropout, sampling and data order
    step: jax.Array  # [] int32, iterations done (IL and RL together)


@struct.dataclass
class TrainData:
    """The training episodes on the device, with their sampling probabilities."""

    episodes: object  # EpisodeBatch [E, ...]
    probabilities: jax.Array  # [E] float32, sums to 1
    # [T] float32: how much each term of `config.rl.reward` counts (None: 1 each). Runs that
    # differ only in these weights share one compiled RL program.
    reward_weights: jax.Array | None = None
    # [E] float32, sums to 1: the probabilities from iteration `fine_tune_from` on (speaker-
    # follower's fine-tuning on the human pairs after training on human + augmented ones);
    # None: `probabilities` throughout.
    fine_tune_probabilities: jax.Array | None = None
    fine_tune_from: jax.Array | None = None  # [] int32, the first iteration that uses them


def learning_rate_schedule(config: TrainConfig) -> optax.Schedule:
    """`learning_rate` for the IL updates, then `rl.learning_rate` (if set) for the RL ones.

    Adam's update count only grows on applied updates, so the switch happens exactly at the
    phase boundary, also after a resume.
    """
    rl_rate = (
        config.rl.learning_rate if config.rl.learning_rate is not None else config.learning_rate
    )
    return optax.join_schedules(
        [optax.constant_schedule(config.learning_rate), optax.constant_schedule(rl_rate)],
        [config.il.iterations],
    )


def make_optimizer(config: TrainConfig) -> optax.GradientTransformation:
    """Adam (paper: 1e-4) after global-norm gradient clipping."""
    return optax.chain(
        optax.clip_by_global_norm(config.grad_clip), optax.adam(learning_rate_schedule(config))
    )


def init_runner(key, params, config: TrainConfig) -> RunnerState:
    return RunnerState(
        params=params,
        opt_state=make_optimizer(config).init(params),
        key=key,
        step=jnp.zeros((), jnp.int32),
    )


def _probabilities(valid: np.ndarray, weights, what: str) -> jax.Array:
    w = valid if weights is None else np.asarray(weights, np.float64) * valid
    if w.sum() <= 0:
        raise ValueError(f"no valid training episodes to sample from ({what})")
    return jnp.asarray(w / w.sum(), jnp.float32)


def make_train_data(
    episodes_batch,
    weights: np.ndarray | None = None,
    reward_weights=None,
    *,
    fine_tune_weights: np.ndarray | None = None,
    fine_tune_from: int | None = None,
) -> TrainData:
    """Puts a stacked `EpisodeBatch` on the device; `weights` [E] (uniform by default);
    `reward_weights` [T] of the RL reward's terms; `fine_tune_weights` [E], the weights from
    iteration `fine_tune_from` on (both or neither; see `TrainData`)."""
    if (fine_tune_weights is None) != (fine_tune_from is None):
        raise ValueError("fine_tune_weights and fine_tune_from go together")
    valid = np.asarray(episodes_batch.valid, np.float64)
    fine_tune = None
    if fine_tune_weights is not None:
        fine_tune = _probabilities(valid, fine_tune_weights, "the fine-tuning weights")
    return TrainData(
        episodes=jax.device_put(episodes_batch),
        probabilities=_probabilities(valid, weights, "the weights"),
        reward_weights=None if reward_weights is None else jnp.asarray(reward_weights, jnp.float32),
        fine_tune_probabilities=fine_tune,
        fine_tune_from=None if fine_tune_from is None else jnp.asarray(fine_tune_from, jnp.int32),
    )


def sample_batch(key, data: TrainData, batch_size: int, step=None):
    """`batch_size` episodes drawn with replacement by `data.probabilities`, or from iteration
    `data.fine_tune_from` on (`step` [] int32: the iterations done) by
    `data.fine_tune_probabilities`."""
    p = data.probabilities
    if data.fine_tune_probabilities is not None:
        if step is None:
            raise ValueError("sample_batch: training data with fine-tuning weights needs `step`")
        p = jnp.where(step >= data.fine_tune_from, data.fine_tune_probabilities, p)
    index = jax.random.choice(key, p.shape[0], (batch_size,), p=p)
    return jax.tree_util.tree_map(lambda x: x[index], data.episodes)


# ----------------------------------------------------------------------------- rewards


def episode_reward(
    key,
    term_names: str,
    graphs,
    state,
    batch,
    *,
    threshold: float,
    critical_points: int,
    focal_weight: float,
    term_weights=None,
) -> jax.Array:
    """The episodic reward `[B]` of final env states against their reference paths: the sum of
    the `+`-joined terms, each times its entry of `term_weights` [T] when given."""
    table, q, r = metrics.local_distances(
        graphs.distances, batch.scan_index, state.trajectory, batch.path
    )
    args = (table, q, state.trajectory_length, r, batch.path_length)
    total = jnp.zeros(batch.path_length.shape, jnp.float32)
    needs_critical = any(t.startswith("focal") for t in term_names.split("+"))
    if needs_critical:
        critical = rewards.sample_critical_points(
            key, batch.landmark_positions, batch.landmark_count, k=critical_points
        )
    for index, term in enumerate(term_names.split("+")):
        if term in ("sr", "goal"):
            value = rewards.goal(*args, threshold=threshold)
        elif term == "ndtw":
            value = metrics.ndtw(*args, threshold=threshold)
        elif term == "sdtw":
            value = metrics.sdtw(*args, threshold=threshold)
        elif term == "fidelity":
            value = rewards.fidelity(*args, threshold=threshold)
        elif term == "focal_soft":
            mask = rewards.critical_mask(critical, batch.path.shape[-1])
            value = rewards.focal_soft(*args, mask, threshold=threshold, weight=focal_weight)
        elif term == "focal_hard":
            nodes = rewards.critical_nodes(critical, r)
            value = rewards.focal_hard(
                table, q, state.trajectory_length, nodes, critical.count, threshold=threshold
            )
        else:  # guarded by TrainConfig
            raise ValueError(term)
        weight = 1.0 if term_weights is None else term_weights[index]
        total = total + weight * value.astype(jnp.float32)
    return total


# ----------------------------------------------------------------------------- losses


def _masked_mean(x, mask):
    return (x * mask).sum() / jnp.maximum(mask.sum(), 1.0)


def _log_probs(records):
    logits = jnp.where(records.candidate_mask, records.logits, -1e9)
    return jax.nn.log_softmax(logits, axis=-1)


def _reached_goal(graphs, state, batch, threshold):
    """[B] bool: the final node lies within `threshold` of the reference goal (SR)."""
    goal = batch.path[jnp.arange(batch.path.shape[0]), batch.path_length - 1]
    return metrics.within(graphs.distances[batch.scan_index, state.node, goal], threshold)


def imitation_nll(records, valid, *, stop_weight: float = 1.0):
    """Masked cross-entropy of the teacher's actions: `[S, B]` -> scalar (per live step).

    `stop_weight` multiplies the terms of the steps whose teacher action is STOP (slot `K`);
    the sum is still divided by the live steps, so 1 is exactly the unweighted loss.
    """
    log_p = _log_probs(records)
    nll = -jnp.take_along_axis(log_p, records.teacher_action[..., None], axis=-1)[..., 0]
    mask = (records.live & valid[None, :]).astype(jnp.float32)
    if stop_weight == 1.0:
        return _masked_mean(nll, mask)
    stop = records.logits.shape[-1] - 1
    weight = jnp.where(records.teacher_action == stop, jnp.float32(stop_weight), 1.0)
    return (nll * weight * mask).sum() / jnp.maximum(mask.sum(), 1.0)


def progress_target(graphs, batch, node_t):
    """The self-monitoring agent's progress target (Ma et al. 2019, section 3.2): at each
    step, `1 - d(node_t, goal) / d(start, goal)` with `d` the shortest-path distance, clipped
    to the monitor's `[-1, 1]` (0 at the start, 1 at the goal, negative further away than the
    start).

    Args:
      graphs: the `GraphSet` (its `distances`).
      batch: the `EpisodeBatch` [B] (its scan, path and path length).
      node_t: `[S, B]` int32, the viewpoint each step was observed at (`StepRecord.node`).

    Returns:
      `[S, B]` float32.
    """
    rows = jnp.arange(batch.path.shape[0])
    goal = batch.path[rows, batch.path_length - 1]
    start_distance = graphs.distances[batch.scan_index, batch.path[:, 0], goal]  # [B]
    distance = graphs.distances[batch.scan_index[None], node_t, goal[None]]  # [S, B]
    fraction = 1.0 - distance / jnp.maximum(start_distance, 1e-6)[None]
    return jnp.clip(fraction, -1.0, 1.0).astype(jnp.float32)


def progress_loss(estimate_t, target_t, mask_t):
    """The progress monitor's loss: the mean squared error of `estimate_t` against `target_t`
    (both `[S, B]` float32) over the steps of `mask_t` (`[S, B]` bool, live steps of valid
    episodes); 0 without any."""
    error = (estimate_t.astype(jnp.float32) - target_t) ** 2
    return _masked_mean(error, mask_t.astype(jnp.float32))


def progress_estimate(policy_state):
    """What a progress-monitored IL rollout records per step: the policy state's estimate
    (`lrxr.policy.PolicyState.progress`, `[B]` float32)."""
    return policy_state.progress


def _rollout(
    key, params, batch, mode, *, policy: Policy, graphs, features, config: TrainConfig, record=False
):
    """The training rollout of one batch with `config`'s step budget, teacher and remat;
    `record` is the rollout's `record_policy_state`."""
    options = dict(
        max_steps=config.max_steps,
        mode=mode,
        teacher=config.teacher,
        teacher_probability=config.il.teacher_probability,  # used by mode="mixed" only
        angle_repeat=config.angle_repeat,
        remat=config.remat,
        record_policy_state=record,
    )
    return rollout(key, policy, params, graphs, features, batch, **options)


def il_loss(params, key, batch, *, policy: Policy, graphs, features, config: TrainConfig):
    """IL loss of one batch with teacher, student or mixed forcing: the cross-entropy of the
    teacher's actions (STOP steps weighted `il.stop_weight`) plus `il.progress_weight` times
    the progress monitor's `progress_loss` (logged as `progress`)."""
    mode = {"teacher": "teacher", "student": "sample", "mixed": "mixed"}[config.il.forcing]
    monitored = config.il.progress_weight > 0
    context = dict(policy=policy, graphs=graphs, features=features, config=config)
    record = progress_estimate if monitored else False
    state, records = _rollout(key, params, batch, mode, record=record, **context)
    loss = imitation_nll(records, batch.valid, stop_weight=config.il.stop_weight)
    info = {}
    if monitored:
        target = progress_target(graphs, batch, records.node)
        progress = progress_loss(records.policy_state, target, records.live & batch.valid[None])
        loss = loss + config.il.progress_weight * progress
        info["progress"] = progress
    success = _reached_goal(graphs, state, batch, config.threshold)
    return loss, {
        "loss": loss,
        "sr": _masked_mean(success.astype(jnp.float32), batch.valid.astype(jnp.float32)),
        "reward": jnp.zeros(()),
        **info,
    }


def rl_loss(
    params,
    key,
    batch,
    *,
    policy: Policy,
    graphs,
    features,
    config: TrainConfig,
    reward_weights=None,
):
    """REINFORCE (paper Eq. 5-6) with the batch-mean baseline, optional entropy and IL terms;
    `reward_weights` weigh the reward's terms (`TrainData.reward_weights`)."""
    key_rollout, key_critical = jax.random.split(key)
    context = dict(policy=policy, graphs=graphs, features=features, config=config)
    state, records = _rollout(key_rollout, params, batch, "sample", **context)
    valid = batch.valid.astype(jnp.float32)
    reward = episode_reward(
        key_critical,
        config.rl.reward,
        graphs,
        state,
        batch,
        threshold=config.threshold,
        critical_points=config.rl.critical_points,
        focal_weight=config.rl.focal_weight,
        term_weights=reward_weights,
    )
    baseline = _masked_mean(reward, valid)
    advantage = jax.lax.stop_gradient(reward - baseline)
    log_p = _log_probs(records)
    taken = jnp.take_along_axis(log_p, records.action[..., None], axis=-1)[..., 0]
    live = records.live.astype(jnp.float32) * valid[None, :]
    policy_term = -((taken * live).sum(0) * advantage).sum() / jnp.maximum(valid.sum(), 1.0)
    probs = jnp.exp(log_p)
    entropy = -(jnp.where(records.candidate_mask, probs * log_p, 0.0)).sum(-1)
    entropy_term = _masked_mean(entropy, live)
    loss = policy_term - config.rl.entropy_weight * entropy_term
    if config.rl.il_weight:
        nll = imitation_nll(records, batch.valid, stop_weight=config.il.stop_weight)
        loss = loss + config.rl.il_weight * nll
    success = _reached_goal(graphs, state, batch, config.threshold)
    return loss, {
        "loss": loss,
        "reward": baseline,
        "entropy": entropy_term,
        "sr": _masked_mean(success.astype(jnp.float32), valid),
    }


# ----------------------------------------------------------------------------- updates


def update(
    runner: RunnerState, active, *, phase: str, data: TrainData, config: TrainConfig, **model
):
    """One iteration: sample a batch, take a gradient step (skipped when `active` is False).

    `model` holds the losses' `policy`, `graphs` and `features`.
    """
    key, key_batch, key_loss = jax.random.split(runner.key, 3)
    batch = sharding.shard_batch(sample_batch(key_batch, data, config.batch_size, runner.step))
    if phase == "il":
        loss_fn = functools.partial(il_loss, config=config, **model)
    else:
        loss_fn = functools.partial(
            rl_loss, config=config, reward_weights=data.reward_weights, **model
        )
    grads, info = jax.grad(
        loss_fn,
        has_aux=True,
    )(runner.params, key_loss, batch)
    updates, opt_state = make_optimizer(config).update(grads, runner.opt_state, runner.params)
    params = optax.apply_updates(runner.params, updates)
    keep = lambda new, old: jax.tree_util.tree_map(  # noqa: E731
        lambda a, b: jnp.where(active, a, b), new, old
    )
    info = dict(info, grad_norm=optax.tree.norm(grads))
    new = RunnerState(
        params=keep(params, runner.params),
        opt_state=keep(opt_state, runner.opt_state),
        key=jnp.where(active, key, runner.key),
        step=runner.step + active.astype(jnp.int32),
    )
    return new, info


def _chunk(
    runner: RunnerState,
    remaining,
    *,
    phase: str,
    policy: Policy,
    graphs,
    features,
    data: TrainData,
    config: TrainConfig,
):
    model = dict(policy=policy, graphs=graphs, features=features)
    step = functools.partial(update, phase=phase, data=data, config=config, **model)

    def body(runner, i):
        active = i < remaining
        runner, info = step(runner, active)
        return runner, dict(info, active=active)

    return jax.lax.scan(body, runner, jnp.arange(config.chunk))


_CHUNK_JIT = dict(static_argnames=("phase", "policy", "config"), donate_argnums=(0,))

run_chunk = jax.jit(_chunk, **_CHUNK_JIT)
"""`config.chunk` iterations as one `lax.scan`; iterations past `remaining` are skipped.

Skipping (rather than a shorter scan) keeps one compiled program per phase whatever the phase
length. `run_chunk(runner, remaining, *, phase, policy, graphs, features, data, config)`
returns the new runner and per-iteration metrics `[chunk]`.
"""


def _seeds_chunk(runners: RunnerState, remaining, **context):
    return jax.vmap(lambda runner: _chunk(runner, remaining, **context))(runners)


run_seeds_chunk = jax.jit(_seeds_chunk, **_CHUNK_JIT)
"""`run_chunk` of `S` independent runs as one program (the purejaxrl pattern).

`runners` carries a leading seed axis `[S]` on every leaf (params, optimizer state, key,
step; see `init_runners`); the graphs, features and device-side training set are shared.
Returns the runners and per-iteration metrics `[S, chunk]`.
"""


def init_runners(keys, params, config: TrainConfig) -> RunnerState:
    """`init_runner` of `S` runs: `keys` [S] and `params` with a leading seed axis."""
    return jax.vmap(lambda key, p: init_runner(key, p, config))(keys, params)
