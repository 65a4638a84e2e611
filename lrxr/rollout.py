"""Batched rollouts: observe -> policy -> action -> step, as one `lax.scan` over steps.

The one rollout that training, standard evaluation and re-initialization evaluation share: what
an action does to an episode is a *transition* (`Navigation` here, `lrxr.reinit.Reinitialization`
for the paper's evaluation), so how actions are chosen and recorded lives in one place. A policy
is a `Policy` of pure unbatched functions with explicit parameters (see `Policy`); the rollout
vmaps them over the batch, runs the teacher alongside, and records per-step logits, actions,
teacher actions and the live mask, so imitation and REINFORCE losses are functions of its output.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable
from typing import Any, Literal, NamedTuple

import jax
import jax.numpy as jnp

from lrxr import env

__all__ = [
    "REMAT_POLICY",
    "ActionMode",
    "Navigation",
    "Policy",
    "StepRecord",
    "act_batch",
    "choose_action",
    "STATIC_OPTIONS",
    "jit_rollout",
    "jit_seed_rollout",
    "rollout",
    "seed_rollout",
    "start_batch",
    "update_batch",
]

ActionMode = Literal["greedy", "sample", "teacher", "mixed"]
"""How actions are chosen: argmax (evaluation), sampled from the policy (RL and student forcing),
the teacher's (teacher forcing), or the teacher's with probability `teacher_probability` and
sampled otherwise (the mix of the two)."""


def _keep_state(params, policy_state, observation, action):
    del params, observation, action
    return policy_state


class Policy(NamedTuple):
    """A navigation policy as pure, unbatched functions with explicit parameters.

    Attributes:
      start: `(params, tokens [T] int32, length [] int32, key) -> policy_state`, any pytree
        (the key drives e.g. encoder dropout in training; deterministic policies ignore it).
      act: `(params, policy_state, observation, key) -> (policy_state, logits [K + 1])`; masked
        candidates must get `-inf` (or a very negative) logit.
      update: `(params, policy_state, observation, action [] int32) -> policy_state`, told the
        action that was actually taken (e.g. to feed its feature back); identity by default.
    """

    start: Callable[..., Any]
    act: Callable[..., tuple[Any, jax.Array]]
    update: Callable[..., Any] = _keep_state


class StepRecord(NamedTuple):
    """What the scan emits per step; the rollout returns them stacked as `[S, B, ...]`."""

    logits: jax.Array  # [S, B, K + 1] float32
    action: jax.Array  # [S, B] int32, the action taken
    teacher_action: jax.Array  # [S, B] int32
    candidate_mask: jax.Array  # [S, B, K + 1] bool
    live: jax.Array  # [S, B] bool, the episode had not finished before this step
    policy_state: Any = None  # [S, B, ...] with `record_policy_state`, else None
    node: jax.Array | None = None  # [S, B] int32, the viewpoint the step was observed at


def choose_action(key, logits, teacher, *, mode: ActionMode, teacher_probability: float = 0.5):
    """Picks one action per row of `logits` [B, K + 1] (teacher [B]) according to `mode`."""
    if mode == "greedy":
        return jnp.argmax(logits, axis=-1).astype(jnp.int32)
    if mode == "teacher":
        return teacher.astype(jnp.int32)
    key_sample, key_mix = jax.random.split(key)
    sampled = jax.random.categorical(key_sample, logits, axis=-1).astype(jnp.int32)
    if mode == "sample":
        return sampled
    if mode == "mixed":
        use_teacher = jax.random.bernoulli(key_mix, teacher_probability, teacher.shape)
        return jnp.where(use_teacher, teacher, sampled).astype(jnp.int32)
    raise ValueError(f"unknown action mode {mode!r}")


def start_batch(policy: Policy, params, tokens, length, key):
    """`policy.start` over a batch (tokens [B, T], length [B]) with one key per episode."""
    keys = jax.random.split(key, tokens.shape[0])
    return jax.vmap(policy.start, in_axes=(None, 0, 0, 0))(params, tokens, length, keys)


def act_batch(policy: Policy, params, policy_state, observation, key):
    """`policy.act` over a batch with one key per episode."""
    keys = jax.random.split(key, observation.candidate_mask.shape[0])
    return jax.vmap(policy.act, in_axes=(None, 0, 0, 0))(params, policy_state, observation, keys)


def update_batch(policy: Policy, params, policy_state, observation, action):
    """`policy.update` over a batch: each episode told the action it took."""
    return jax.vmap(policy.update, in_axes=(None, 0, 0, 0))(
        params, policy_state, observation, action
    )


REMAT_POLICY = jax.checkpoint_policies.dots_with_no_batch_dims_saveable
"""What a rematerialised rollout step keeps for the backward pass (`jax.checkpoint` policy):
the outputs of the parameter matmuls (dots without batch dimensions, e.g. the LSTM gates and the
attention queries). Everything else, above all the observed `[B, V, F + A]` panorama and
candidate features, is recomputed from the step's carry (the env state gathers its features
from the table again)."""


@dataclasses.dataclass(frozen=True)
class Navigation:
    """The plain transition: one env step per action; an episode ends at STOP or `max_steps`.

    A transition tells `rollout` what an episode's state is and how an action changes it, so
    the one scan serves standard navigation and the paper's re-initialization
    (`lrxr.reinit.Reinitialization`) alike. It is a hashable value (static under `jit`) with:

    - `horizon(batch, max_steps) -> int`: the number of scan steps (static);
    - `start(key, policy, params, graphs, batch, max_steps) -> (state [B], policy_state [B])`;
    - `env_state(state) -> EnvState [B]`: what the agent observes;
    - `finished(state) -> [B] bool`: frozen episodes get STOP;
    - `step(graphs, state, policy_state, action) -> (state, policy_state)`: one episode,
      unbatched (`rollout` vmaps it); may replace the policy state (a re-initialization).
    """

    def horizon(self, batch, max_steps: int) -> int:
        del batch
        return max_steps

    def start(self, key, policy: Policy, params, graphs, batch, max_steps: int):
        state = env.reset(graphs, batch, max_steps=max_steps)
        return state, start_batch(policy, params, batch.tokens, batch.token_length, key)

    def env_state(self, state: env.EnvState) -> env.EnvState:
        return state

    def finished(self, state: env.EnvState) -> jax.Array:
        return state.done

    def step(self, graphs, state: env.EnvState, policy_state, action):
        return env.step_episode(graphs, state, action), policy_state


def rollout(
    key,
    policy: Policy,
    params,
    graphs,
    features,
    batch,
    *,
    max_steps: int,
    mode: ActionMode = "greedy",
    teacher: env.TeacherKind = "path",
    teacher_probability: float = 0.5,
    angle_repeat: int = 32,
    remat: bool = False,
    transition=Navigation(),
    record_policy_state: bool | Callable[[Any], Any] = False,
    observation_dtype: str | None = None,
):
    """Runs a whole batch of episodes as one `lax.scan`: observe -> act -> choose -> step.

    Finished episodes freeze (their action is STOP and the transition leaves them alone).

    Args:
      max_steps: the step budget of an episode (`transition.horizon` turns it into the scan
        length; the re-initialization transition sets its own from the landmarks).
      remat: rematerialise each step in the backward pass (`jax.checkpoint` with
        `REMAT_POLICY`) instead of storing its observations: the same values and gradients,
        without the `[max_steps, B, V, F + A]` float32 residuals (hundreds of MB at training
        sizes, which cost more to write and read back than the step costs to recompute).
        Only matters under differentiation.
      transition: how actions change an episode (`Navigation`, or
        `lrxr.reinit.Reinitialization` for the paper's re-initialization evaluation).
      record_policy_state: also record the policy state each step leaves (after `act` and
        `update`, before the transition) in `StepRecord.policy_state`, for inspection (e.g.
        the attention weights of `lrxr.policy.attention_policy`); a function (hashable, e.g.
        a module-level one) records only its value of the batched state instead (e.g. the
        progress monitor's estimate, `lrxr.training.updates.progress_estimate`). Off by
        default: training and evaluation record nothing more.
      observation_dtype: the dtype of the observed `candidate_features` and `panorama`
        (`lrxr.env.observe_episode`'s `dtype`, e.g. `"bfloat16"`, which halves what a step
        reads and writes); None keeps float32 (and the compiled program of before).

    Returns:
      `(final transition state [B], StepRecord [horizon, B, ...])`; with `Navigation` the
      state is the final `EnvState`. Differentiable in `params` through the recorded logits
      (the chosen actions themselves are integers).
    """
    key_start, key_steps = jax.random.split(key)
    state, policy_state = transition.start(key_start, policy, params, graphs, batch, max_steps)
    stop = graphs.neighbors.shape[-1]
    step_batch = jax.vmap(functools.partial(transition.step, graphs))
    observe_options = dict(angle_repeat=angle_repeat, teacher=teacher)
    if observation_dtype is not None:
        observe_options["dtype"] = observation_dtype

    def one_step(carry, key_t):
        state, policy_state = carry
        key_act, key_choose = jax.random.split(key_t)
        observation = env.observe(graphs, features, transition.env_state(state), **observe_options)
        policy_state, logits = act_batch(policy, params, policy_state, observation, key_act)
        action = choose_action(
            key_choose,
            logits,
            observation.teacher_action,
            mode=mode,
            teacher_probability=teacher_probability,
        )
        live = ~transition.finished(state)
        action = jnp.where(live, action, stop)
        policy_state = update_batch(policy, params, policy_state, observation, action)
        recorded = None
        if callable(record_policy_state):
            recorded = record_policy_state(policy_state)
        elif record_policy_state:
            recorded = policy_state
        record = StepRecord(
            logits=logits,
            action=action,
            teacher_action=observation.teacher_action,
            candidate_mask=observation.candidate_mask,
            live=live,
            policy_state=recorded,
            node=transition.env_state(state).node,
        )
        return step_batch(state, policy_state, action), record

    scan = _remat_scan if remat else jax.lax.scan
    steps = transition.horizon(batch, max_steps)
    (state, _), records = scan(one_step, (state, policy_state), jax.random.split(key_steps, steps))
    return state, records


def _remat_scan(step, carry, xs):
    """`lax.scan(jax.checkpoint(step, policy=REMAT_POLICY), carry, xs)`, but the carried leaves
    that `step` passes through unchanged (an encoded instruction, say) are closed over instead
    of carried: a checkpointed step saves its inputs, so a carried constant would otherwise be
    stored once per step."""
    leaves, treedef = jax.tree.flatten(carry)
    first = jax.tree.map(lambda x: x[0], xs)
    jaxpr = jax.make_jaxpr(step)(carry, first).jaxpr
    fixed = [
        out is var
        for out, var in zip(jaxpr.outvars[: len(leaves)], jaxpr.invars[: len(leaves)], strict=True)
    ]
    constants = [leaf for leaf, keep in zip(leaves, fixed, strict=True) if keep]

    def merge(moving):
        moving, constant = iter(moving), iter(constants)
        return treedef.unflatten([next(constant) if keep else next(moving) for keep in fixed])

    @functools.partial(jax.checkpoint, policy=REMAT_POLICY)
    def moving_step(moving, x):
        new_carry, out = step(merge(moving), x)
        new_leaves = treedef.flatten_up_to(new_carry)
        return [leaf for leaf, keep in zip(new_leaves, fixed, strict=True) if not keep], out

    moving = [leaf for leaf, keep in zip(leaves, fixed, strict=True) if not keep]
    moving, outs = jax.lax.scan(moving_step, moving, xs)
    return merge(moving), outs


STATIC_OPTIONS = (
    "policy",
    "max_steps",
    "mode",
    "teacher",
    "angle_repeat",
    "remat",
    "transition",
    "record_policy_state",
    "observation_dtype",
)
"""The arguments of `rollout` that are static under `jax.jit` (one compile per value)."""

jit_rollout = jax.jit(rollout, static_argnames=STATIC_OPTIONS)
"""`rollout` under `jax.jit` (the policy and the transition are static: one compile each)."""


def seed_rollout(keys, policy: Policy, params, graphs, features, batch, **options):
    """`rollout` of `S` parameter sets over one batch, as one program.

    `keys` [S] and every leaf of `params` carry a leading seed axis (the runs of a
    `TrainConfig.seeds` training); the graphs, features and batch are shared. Returns the
    outputs of `rollout` with a leading `[S]` axis.
    """
    one = lambda key, p: rollout(key, policy, p, graphs, features, batch, **options)  # noqa: E731
    return jax.vmap(one)(keys, params)


jit_seed_rollout = jax.jit(seed_rollout, static_argnames=STATIC_OPTIONS)
"""`seed_rollout` under `jax.jit`."""
