"""The paper's re-initialization mechanism as a rollout transition (He et al. 2021, sec. 4.1).

An episode follows its landmarks `L_1..L_n` (the end points of its sub-paths). The agent starts
with the complete instruction. Navigating to `L_i` (i < n) succeeds as soon as the agent is
within `threshold` (3 m, graph distance, strictly less) of it, within `patience` (pi = 10)
actions since the last landmark event; navigating to `L_n` succeeds when the agent STOPs within
`threshold` of it within `patience` actions. On a failure at `L_i` the agent is placed at `L_i`
facing along the reference path, its instruction becomes `SI_{i+1} .. SI_n`, its recurrent state
is restarted, and the Loss Number grows by one; a failure at `L_n` ends the episode. Corner
cases, as decided here:

- a landmark already within `threshold` of where the agent stands (at the start, after a move,
  or after being placed; FG-R2R has single-viewpoint chunks) counts as reached at once;
- several landmarks reached by one move are passed in order, each a landmark event;
- STOP while the target is `L_i` with i < n is a failure at `L_i`;
- every action (a move, STOP, or a refused invalid action) spends one step of the budget, and
  the budget restarts at every landmark event, re-initializations included.

A predicted sub-trajectory runs from the landmark event that opened it (the node where the agent
stood, or was placed) to the node where it reached `L_i` or failed; `reinit_rollout` scores each
with nDTW and SDTW against its reference sub-path (the paper's SA and SSA).

`Reinitialization` is a transition of `lrxr.rollout.rollout`: the one scan observes, acts and
chooses; this module only says what an action does. The suffix instructions are encoded once up
front (`policy.start` on `EpisodeBatch.suffix_tokens`), so a re-initialization only selects a
state.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
from flax import struct

from lrxr import env, metrics
from lrxr.graphs import PAD
from lrxr.rollout import Policy, jit_rollout

__all__ = ["ReinitRecord", "ReinitState", "Reinitialization", "reinit_rollout", "score"]


@struct.dataclass
class ReinitState:
    """One episode of the re-initialization rollout. `Q` buffer positions, `M` landmarks."""

    env_state: env.EnvState
    suffix_states: Any  # policy states [M, ...] of the instructions SI_{i+1} .. SI_n, i = 0..M-1
    target: jax.Array  # [] int32, 0-based index of the landmark being navigated to
    budget_used: jax.Array  # [] int32, actions since the last landmark event
    failures: jax.Array  # [] int32, the Loss Number so far
    finished: jax.Array  # [] bool
    reached_goal: jax.Array  # [] bool, stopped within the threshold of L_n
    nodes: jax.Array  # [Q] int32, visited nodes; each landmark event opens a new segment
    labels: jax.Array  # [Q] int32, the segment (landmark index) of each buffer position
    count: jax.Array  # [] int32, buffer positions used
    failed: jax.Array  # [M] bool, failure at landmark i
    failure_node: jax.Array  # [M] int32, where the agent stood when it failed at i; PAD


class ReinitRecord(NamedTuple):
    """Per-episode results of `reinit_rollout`, each with a leading `[B]`."""

    nodes: jax.Array  # [B, Q] int32
    labels: jax.Array  # [B, Q] int32
    count: jax.Array  # [B] int32
    failures: jax.Array  # [B] int32
    failed: jax.Array  # [B, M] bool
    failure_node: jax.Array  # [B, M] int32
    reached_goal: jax.Array  # [B] bool
    sub_ndtw: jax.Array  # [B, M] float32, nDTW of each predicted sub-trajectory
    sub_sdtw: jax.Array  # [B, M] float32
    sub_mask: jax.Array  # [B, M] bool, the landmark exists


def _landmark_nodes(state: env.EnvState) -> jax.Array:
    positions = jnp.clip(state.landmark_positions, 0, state.reference.shape[0] - 1)
    return state.reference[positions]


def _select(when, new, old):
    return jax.tree_util.tree_map(lambda a, b: jnp.where(when, a, b), new, old)


def _append(rs: ReinitState, node, label, when) -> ReinitState:
    room = rs.count < rs.nodes.shape[0]
    write = when & room
    return rs.replace(
        nodes=jnp.where(write, rs.nodes.at[rs.count].set(node), rs.nodes),
        labels=jnp.where(write, rs.labels.at[rs.count].set(label), rs.labels),
        count=rs.count + write.astype(jnp.int32),
    )


def _pass_reached_landmarks(graphs, rs: ReinitState, threshold: float) -> ReinitState:
    """Passes every intermediate landmark within the threshold of the agent, in order."""
    landmarks = _landmark_nodes(rs.env_state)
    last = rs.env_state.landmark_count - 1

    def body(_, rs):
        es = rs.env_state
        target_node = landmarks[jnp.clip(rs.target, 0, landmarks.shape[0] - 1)]
        near = metrics.within(graphs.distances[es.scan_index, es.node, target_node], threshold)
        event = ~rs.finished & (rs.target < last) & near
        rs = _append(rs, es.node, rs.target + 1, event)
        return rs.replace(
            target=rs.target + event.astype(jnp.int32),
            budget_used=jnp.where(event, 0, rs.budget_used),
        )

    return jax.lax.fori_loop(0, landmarks.shape[0], body, rs)


def _fail(graphs, rs: ReinitState, when):
    """A failure at the current target: count it, then place the agent or end the episode.

    Returns `(rs, restart)`: `restart` [] int32 is the suffix instruction a placed agent restarts
    from, -1 where it is not placed (the caller selects the state once per step: see `step`).
    """
    es = rs.env_state
    landmarks = _landmark_nodes(es)
    m = landmarks.shape[0]
    target = jnp.clip(rs.target, 0, m - 1)
    final = rs.target >= es.landmark_count - 1
    failed = rs.failed.at[target].set(rs.failed[target] | when)
    failure_node = jnp.where(when, rs.failure_node.at[target].set(es.node), rs.failure_node)
    place = when & ~final
    node = landmarks[target]
    position = es.landmark_positions[target]
    next_node = es.reference[jnp.clip(position + 1, 0, es.reference.shape[0] - 1)]
    slot = env.neighbor_slot(graphs, es.scan_index, node, next_node)
    heading = jnp.where(
        slot >= 0, graphs.neighbor_heading[es.scan_index, node, jnp.maximum(slot, 0)], es.heading
    )
    placed = env.place_episode(graphs, es, node, heading, position)
    restart = jnp.where(place, jnp.clip(rs.target + 1, 0, m - 1), -1)
    rs = rs.replace(
        env_state=_select(place, placed, es),
        failures=rs.failures + when.astype(jnp.int32),
        failed=failed,
        failure_node=failure_node,
        finished=rs.finished | (when & final),
        budget_used=jnp.where(place, 0, rs.budget_used),
    )
    rs = _append(rs, node, rs.target + 1, place)
    return rs.replace(target=rs.target + place.astype(jnp.int32)), restart


@dataclasses.dataclass(frozen=True)
class Reinitialization:
    """The re-initialization transition (module docstring) for `lrxr.rollout.rollout`.

    Attributes:
      patience: actions allowed per landmark (the paper's pi = 10).
      threshold: success radius in metres (3 m).
    """

    patience: int = 10
    threshold: float = 3.0

    def horizon(self, batch, max_steps: int) -> int:
        """`M * patience` actions: enough for every landmark's budget, whatever `max_steps`."""
        del max_steps
        return batch.landmark_positions.shape[-1] * self.patience

    def start(self, key, policy: Policy, params, graphs, batch, max_steps: int):
        b, m = batch.landmark_positions.shape
        t = batch.tokens.shape[-1]
        # Every suffix instruction encoded once: [B, M, ...] policy states.
        flat_tokens = batch.suffix_tokens.reshape(b * m, t)
        flat_length = jnp.maximum(batch.suffix_length.reshape(b * m), 1)
        suffix = jax.vmap(policy.start, in_axes=(None, 0, 0, 0))(
            params, flat_tokens, flat_length, jax.random.split(key, b * m)
        )
        suffix = jax.tree_util.tree_map(lambda x: x.reshape(b, m, *x.shape[1:]), suffix)
        steps = self.horizon(batch, max_steps)
        buffer = steps + 2 * m + 1
        es = env.reset(graphs, batch, max_steps=steps + m + 1)
        rs = ReinitState(
            env_state=es,
            suffix_states=suffix,
            target=jnp.zeros((b,), jnp.int32),
            budget_used=jnp.zeros((b,), jnp.int32),
            failures=jnp.zeros((b,), jnp.int32),
            finished=jnp.zeros((b,), bool),
            reached_goal=jnp.zeros((b,), bool),
            nodes=jnp.full((b, buffer), PAD, jnp.int32).at[:, 0].set(es.node),
            labels=jnp.zeros((b, buffer), jnp.int32).at[:, 1:].set(-1),
            count=jnp.ones((b,), jnp.int32),
            failed=jnp.zeros((b, m), bool),
            failure_node=jnp.full((b, m), PAD, jnp.int32),
        )
        rs = jax.vmap(functools.partial(_pass_reached_landmarks, graphs, threshold=self.threshold))(
            rs
        )
        return rs, jax.tree_util.tree_map(lambda x: x[:, 0], suffix)

    def env_state(self, rs: ReinitState) -> env.EnvState:
        return rs.env_state

    def finished(self, rs: ReinitState) -> jax.Array:
        return rs.finished

    def step(self, graphs, rs: ReinitState, policy_state, action):
        """One action of one episode under the re-initialization rules."""
        es = rs.env_state
        stop = graphs.neighbors.shape[-1]
        live = ~rs.finished
        is_stop = action == stop
        landmarks = _landmark_nodes(es)
        target_node = landmarks[jnp.clip(rs.target, 0, landmarks.shape[0] - 1)]
        final = rs.target >= es.landmark_count - 1
        near = metrics.within(graphs.distances[es.scan_index, es.node, target_node], self.threshold)
        goal = live & is_stop & final & near
        rs = rs.replace(finished=rs.finished | goal, reached_goal=rs.reached_goal | goal)
        rs, restart_at_stop = _fail(graphs, rs, live & is_stop & ~goal)

        move = live & ~is_stop
        moved = env.step_episode(graphs, es, action)
        rs = rs.replace(
            env_state=_select(move, moved, rs.env_state),
            budget_used=rs.budget_used + move.astype(jnp.int32),
        )
        rs = _append(rs, rs.env_state.node, rs.target, move & (moved.node != es.node))
        target_before = rs.target
        rs = _pass_reached_landmarks(graphs, rs, self.threshold)
        out_of_budget = move & (rs.target == target_before) & (rs.budget_used >= self.patience)
        rs, restart_out_of_budget = _fail(graphs, rs, out_of_budget)
        # A step is a STOP or a move, so at most one of the two failures placed the agent: one
        # gather and select of the `[T, H]` suffix state per step, not one per failure check.
        restart = jnp.maximum(restart_at_stop, restart_out_of_budget)
        restarted = jax.tree_util.tree_map(lambda s: s[jnp.maximum(restart, 0)], rs.suffix_states)
        policy_state = _select(restart >= 0, restarted, policy_state)
        return _pass_reached_landmarks(graphs, rs, self.threshold), policy_state


def _sub_trajectory_scores(graphs, rs: ReinitState, batch, threshold):
    """nDTW and SDTW of each predicted sub-trajectory against its reference sub-path."""
    m = batch.landmark_positions.shape[-1]
    q = rs.nodes.shape[-1]
    length = batch.path.shape[-1]

    def one(nodes, labels, ref, positions, s, i):
        mask = labels == i
        index = jnp.nonzero(mask, size=q, fill_value=0)[0]
        pred = jnp.where(jnp.arange(q) < mask.sum(), nodes[index], PAD)
        start = jnp.where(i > 0, positions[jnp.maximum(i - 1, 0)], 0)
        end = positions[i]
        span = jnp.arange(length)
        sub = jnp.where(span <= end - start, ref[jnp.clip(start + span, 0, length - 1)], PAD)
        return pred, mask.sum(), sub, end - start + 1, s

    ids = jnp.arange(m)
    pred, pred_len, sub, sub_len, s = jax.vmap(
        lambda n, lab, r, p, sc: jax.vmap(lambda i: one(n, lab, r, p, sc, i))(ids)
    )(rs.nodes, rs.labels, batch.path, batch.landmark_positions, batch.scan_index)

    def flat(x):
        return x.reshape(-1, *x.shape[2:])

    table, qq, rr = metrics.local_distances(graphs.distances, flat(s), flat(pred), flat(sub))
    args = (table, qq, jnp.maximum(flat(pred_len), 1), rr, jnp.maximum(flat(sub_len), 1))
    ndtw = metrics.ndtw(*args, threshold=threshold).reshape(pred_len.shape)
    sdtw = metrics.sdtw(*args, threshold=threshold).reshape(pred_len.shape)
    mask = ids[None, :] < batch.landmark_count[:, None]
    return jnp.where(mask, ndtw, 0.0), jnp.where(mask, sdtw, 0.0), mask


@functools.partial(jax.jit, static_argnames=("threshold",))
def score(graphs, batch, final: ReinitState, *, threshold: float = 3.0) -> ReinitRecord:
    """The `ReinitRecord` of a finished re-initialization rollout: what `final` recorded, and
    the nDTW / SDTW of every predicted sub-trajectory (the paper's SA / SSA terms)."""
    sub_ndtw, sub_sdtw, sub_mask = _sub_trajectory_scores(graphs, final, batch, threshold)
    recorded = {name: getattr(final, name) for name in ReinitRecord._fields[:7]}
    return ReinitRecord(**recorded, sub_ndtw=sub_ndtw, sub_sdtw=sub_sdtw, sub_mask=sub_mask)


def reinit_rollout(
    key, policy: Policy, params, graphs, features, batch, *, rules=Reinitialization(), **options
) -> ReinitRecord:
    """The re-initialization rollout of a batch (module docstring), scored per sub-trajectory.

    The one jitted `lrxr.rollout.jit_rollout` with `rules` as its transition, then `score`.

    Args:
      rules: the `Reinitialization` (patience, threshold).
      **options: the rollout's `teacher`, `angle_repeat` and `mode` (greedy by default).
    """
    final, _ = jit_rollout(
        key, policy, params, graphs, features, batch, max_steps=0, transition=rules, **options
    )
    return score(graphs, batch, final, threshold=rules.threshold)
