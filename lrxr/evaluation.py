"""Evaluation: standard metrics of complete instructions and the re-initialization mechanism.

Standard evaluation runs a policy greedily until STOP or `max_steps` and scores each trajectory
against its reference with SR, OSR, NE, TL, SPL, nDTW, SDTW and CLS (`lrxr.metrics`).

Re-initialization evaluation (He et al. 2021, "Landmark-RxR", section 4.1) follows an episode's
landmarks `L_1..L_n` (the end points of its sub-paths). The agent starts with the complete
instruction. Navigating to `L_i` (i < n) succeeds as soon as the agent is within `threshold`
(3 m, graph distance, strictly less) of it, within `patience` (pi = 10) actions since the last
landmark event; navigating to `L_n` succeeds when the agent STOPs within `threshold` of it within
`patience` actions. On a failure at `L_i` the agent is placed at `L_i` facing along the reference
path, its instruction becomes `SI_{i+1} .. SI_n`, its recurrent state is restarted, and the Loss
Number grows by one; a failure at `L_n` ends the episode. Corner cases, as decided here:

- a landmark already within `threshold` of where the agent stands (at the start, after a move,
  or after being placed; FG-R2R has single-viewpoint chunks) counts as reached at once;
- several landmarks reached by one move are passed in order, each a landmark event;
- STOP while the target is `L_i` with i < n is a failure at `L_i`;
- every action (a move, STOP, or a refused invalid action) spends one step of the budget, and
  the budget restarts at every landmark event, re-initializations included.

Metrics: SA is the mean nDTW of each predicted sub-trajectory against its reference sub-path,
SSA the mean SDTW of the same (pooled over all sub-trajectories of a split); LN is the total
number of failures, also given as a fraction of the landmarks. A predicted sub-trajectory runs
from the landmark event that opened it (the node where the agent stood, or was placed) to the
node where it reached `L_i` or failed.

Everything per step is one jitted `lax.scan`; the suffix instructions are encoded once up front
(`policy.start` on `EpisodeBatch.suffix_tokens`) so a re-initialization only selects a state.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from lrxr import env, metrics
from lrxr.graphs import PAD
from lrxr.rollout import Policy, act_batch, choose_action, jit_rollout, update_batch

__all__ = [
    "EvalResult",
    "Policy",
    "ReinitRecord",
    "evaluate",
    "evaluate_reinit",
    "local_distances",
    "reinit_rollout",
    "trajectory_metrics",
]

STANDARD_METRICS = ("sr", "osr", "ne", "tl", "spl", "ndtw", "sdtw", "cls")
REINIT_METRICS = ("sa", "ssa", "ln", "ln_rate")


# ----------------------------------------------------------------------------- scoring


def local_distances(distances, scan_index, prediction, reference):
    """Per-episode distance tables over just the nodes two trajectories visit.

    A full `[B, N, N]` gather would copy `N^2` floats per episode; the metric kernels only ever
    look up distances between predicted and reference nodes, so each episode gets the table of
    the union of its `P + L` nodes and trajectories renumbered into it.

    Args:
      distances: `[S, N, N]` geodesic distances of a `GraphSet`.
      scan_index: `[B]` int32.
      prediction: `[B, P]` int32 node indices (PAD allowed; padded entries map to node 0).
      reference: `[B, L]` int32.

    Returns:
      `(table [B, P + L, P + L], prediction' [B, P], reference' [B, L])`.
    """
    nodes = jnp.concatenate([prediction, reference], axis=-1)
    nodes = jnp.where(nodes == PAD, 0, nodes)

    def one(s, n):
        return distances[s][n[:, None], n[None, :]]

    table = jax.vmap(one)(scan_index, nodes)
    b, p = prediction.shape
    l = reference.shape[-1]
    renumbered_p = jnp.broadcast_to(jnp.arange(p, dtype=jnp.int32), (b, p))
    renumbered_r = jnp.broadcast_to(jnp.arange(p, p + l, dtype=jnp.int32), (b, l))
    return table, renumbered_p, renumbered_r


@functools.partial(jax.jit, static_argnames=("threshold",))
def trajectory_metrics(distances, scan_index, prediction, prediction_length, reference,
                       reference_length, *, threshold: float = 3.0) -> dict[str, jax.Array]:
    """The standard VLN metrics of a batch of trajectories, each `[B]`.

    Keys: `sr` success, `osr` oracle success, `ne` navigation error (m), `tl` trajectory length
    (m), `spl`, `ndtw`, `sdtw`, `cls`.
    """
    table, q, r = local_distances(distances, scan_index, prediction, reference)
    args = (table, q, prediction_length, r, reference_length)
    return {
        "sr": metrics.success(*args, threshold=threshold).astype(jnp.float32),
        "osr": metrics.oracle_success(*args, threshold=threshold).astype(jnp.float32),
        "ne": metrics.navigation_error(*args),
        "tl": metrics.path_length(table, q, prediction_length),
        "spl": metrics.spl(*args, threshold=threshold),
        "ndtw": metrics.ndtw(*args, threshold=threshold),
        "sdtw": metrics.sdtw(*args, threshold=threshold),
        "cls": metrics.cls(*args, threshold=threshold),
    }


# ----------------------------------------------------------------------------- results


@dataclass
class EvalResult:
    """Aggregated metrics (means over the valid episodes) plus per-episode records."""

    metrics: dict[str, float]
    per_episode: dict[str, np.ndarray]  # metric name -> [E]
    instruction_ids: list[str]
    trajectories: list[list[str]]  # viewpoint ids per episode
    extra: dict[str, Any] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.instruction_ids)


def _keyed_batches(key, episodes, graphs, vocab, budget, batch_size):
    """`(key, episodes, EpisodeBatch)` per fixed-size chunk of `episodes` (one key each)."""
    from lrxr.data.batching import make_batch

    episodes = list(episodes)
    starts = range(0, len(episodes), batch_size)
    for key_batch, start in zip(jax.random.split(key, max(1, len(starts))), starts,
                                strict=False):
        chunk = episodes[start:start + batch_size]
        yield key_batch, chunk, make_batch(chunk, graphs, vocab, budget, batch_size=batch_size)


def _viewpoints(graphs, scan_index, nodes, length) -> list[str]:
    ids = graphs.viewpoint_ids[int(scan_index)]
    return [ids[int(n)] for n in nodes[: int(length)]]


def evaluate(key, policy: Policy, params, graphs, features, episodes: Sequence, vocab, budget,
             *, batch_size: int = 64, max_steps: int = 20, mode: str = "greedy",
             teacher: env.TeacherKind = "path", threshold: float = 3.0,
             angle_repeat: int = 32, device_graphs=None) -> EvalResult:
    """Standard evaluation of complete instructions (one compile for all batches).

    Args:
      key: PRNG key (used by sampling policies and `mode="sample"`).
      policy, params: the agent (`params=None` for the baselines).
      graphs: a `GraphSet` (ideally already on the device: `jax.device_put(graphs)`).
      features: a `FeatureTable` or None (angle features only).
      episodes: `Episode`s with goals; `vocab`, `budget`: for `make_batch`.
      device_graphs: `graphs` already on the device (saves a transfer per call).
    """
    device_graphs = jax.device_put(graphs) if device_graphs is None else device_graphs
    records: dict[str, list[np.ndarray]] = {name: [] for name in STANDARD_METRICS}
    ids, trajectories = [], []
    for key_batch, chunk, batch in _keyed_batches(key, episodes, graphs, vocab, budget,
                                                  batch_size):
        state, _ = jit_rollout(key_batch, policy, params, device_graphs, features, batch,
                               max_steps=max_steps, mode=mode, teacher=teacher,
                               angle_repeat=angle_repeat)
        values = trajectory_metrics(device_graphs.distances, batch.scan_index, state.trajectory,
                                    state.trajectory_length, batch.path, batch.path_length,
                                    threshold=threshold)
        n = len(chunk)
        for name in STANDARD_METRICS:
            records[name].append(np.asarray(values[name])[:n])
        trajectory = np.asarray(state.trajectory)
        length = np.asarray(state.trajectory_length)
        for row, episode in enumerate(chunk):
            ids.append(episode.instruction_id)
            trajectories.append(_viewpoints(graphs, batch.scan_index[row], trajectory[row],
                                            length[row]))
    per_episode = {k: np.concatenate(v) if v else np.zeros(0) for k, v in records.items()}
    summary = {k: float(v.mean()) if v.size else float("nan") for k, v in per_episode.items()}
    return EvalResult(summary, per_episode, ids, trajectories)


# ----------------------------------------------------------------------------- re-initialization


@struct.dataclass
class ReinitState:
    """One episode of the re-initialization rollout. `Q` buffer positions, `M` landmarks."""

    env_state: env.EnvState
    policy_state: Any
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


def _append(rs: ReinitState, node, label, when) -> ReinitState:
    room = rs.count < rs.nodes.shape[0]
    write = when & room
    return rs.replace(
        nodes=jnp.where(write, rs.nodes.at[rs.count].set(node), rs.nodes),
        labels=jnp.where(write, rs.labels.at[rs.count].set(label), rs.labels),
        count=rs.count + write.astype(jnp.int32))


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
        return rs.replace(target=rs.target + event.astype(jnp.int32),
                          budget_used=jnp.where(event, 0, rs.budget_used))

    return jax.lax.fori_loop(0, landmarks.shape[0], body, rs)


def _fail(graphs, rs: ReinitState, initial_states, when) -> ReinitState:
    """A failure at the current target: count it, then place the agent or end the episode."""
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
    slot = env._slot_of(graphs, es.scan_index, node, next_node)
    heading = jnp.where(slot >= 0, graphs.neighbor_heading[es.scan_index, node,
                                                           jnp.maximum(slot, 0)], es.heading)
    placed = env.place_episode(graphs, es, node, heading, position)
    new_target = jnp.clip(rs.target + 1, 0, m - 1)
    restarted = jax.tree_util.tree_map(lambda s: s[new_target], initial_states)
    rs = rs.replace(
        env_state=jax.tree_util.tree_map(lambda a, b: jnp.where(place, a, b), placed, es),
        policy_state=jax.tree_util.tree_map(lambda a, b: jnp.where(place, a, b), restarted,
                                            rs.policy_state),
        failures=rs.failures + when.astype(jnp.int32),
        failed=failed, failure_node=failure_node,
        finished=rs.finished | (when & final),
        budget_used=jnp.where(place, 0, rs.budget_used))
    rs = _append(rs, node, rs.target + 1, place)
    return rs.replace(target=rs.target + place.astype(jnp.int32))


def _reinit_step(graphs, rs: ReinitState, action, initial_states, *, patience: int,
                 threshold: float) -> ReinitState:
    """One action of one episode under the re-initialization rules (module docstring)."""
    es = rs.env_state
    stop = graphs.neighbors.shape[-1]
    live = ~rs.finished
    is_stop = action == stop
    landmarks = _landmark_nodes(es)
    target_node = landmarks[jnp.clip(rs.target, 0, landmarks.shape[0] - 1)]
    final = rs.target >= es.landmark_count - 1
    near = metrics.within(graphs.distances[es.scan_index, es.node, target_node], threshold)
    goal = live & is_stop & final & near
    rs = rs.replace(finished=rs.finished | goal, reached_goal=rs.reached_goal | goal)
    rs = _fail(graphs, rs, initial_states, live & is_stop & ~goal)

    move = live & ~is_stop
    moved = env.step_episode(graphs, es, action)
    rs = rs.replace(
        env_state=jax.tree_util.tree_map(lambda a, b: jnp.where(move, a, b), moved,
                                         rs.env_state),
        budget_used=rs.budget_used + move.astype(jnp.int32))
    rs = _append(rs, rs.env_state.node, rs.target, move & (moved.node != es.node))
    target_before = rs.target
    rs = _pass_reached_landmarks(graphs, rs, threshold)
    out_of_budget = move & (rs.target == target_before) & (rs.budget_used >= patience)
    rs = _fail(graphs, rs, initial_states, out_of_budget)
    return _pass_reached_landmarks(graphs, rs, threshold)


def _sub_trajectory_scores(graphs, record_nodes, record_labels, reference, landmark_positions,
                           landmark_count, scan_index, threshold):
    """nDTW and SDTW of each predicted sub-trajectory against its reference sub-path."""
    m = landmark_positions.shape[-1]
    q = record_nodes.shape[-1]
    length = reference.shape[-1]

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
        lambda n, lab, r, p, sc: jax.vmap(lambda i: one(n, lab, r, p, sc, i))(ids))(
        record_nodes, record_labels, reference, landmark_positions, scan_index)
    flat = lambda x: x.reshape(-1, *x.shape[2:])  # noqa: E731
    table, qq, rr = local_distances(graphs.distances, flat(s), flat(pred), flat(sub))
    args = (table, qq, jnp.maximum(flat(pred_len), 1), rr, jnp.maximum(flat(sub_len), 1))
    ndtw = metrics.ndtw(*args, threshold=threshold).reshape(pred_len.shape)
    sdtw = metrics.sdtw(*args, threshold=threshold).reshape(pred_len.shape)
    mask = ids[None, :] < landmark_count[:, None]
    return jnp.where(mask, ndtw, 0.0), jnp.where(mask, sdtw, 0.0), mask


@functools.partial(jax.jit, static_argnames=("policy", "patience", "threshold", "teacher",
                                             "angle_repeat", "mode"))
def reinit_rollout(key, policy: Policy, params, graphs, features, batch, *, patience: int = 10,
                   threshold: float = 3.0, teacher: env.TeacherKind = "path",
                   angle_repeat: int = 32, mode: str = "greedy") -> ReinitRecord:
    """The re-initialization rollout of a batch (see the module docstring), one jitted scan."""
    m = batch.landmark_positions.shape[-1]
    steps = m * patience
    buffer = steps + 2 * m + 1
    b, t = batch.tokens.shape
    # Every suffix instruction encoded once: [B, M, ...] policy states.
    flat_tokens = batch.suffix_tokens.reshape(b * m, t)
    flat_length = jnp.maximum(batch.suffix_length.reshape(b * m), 1)
    key_start, key = jax.random.split(key)
    initial = jax.vmap(policy.start, in_axes=(None, 0, 0, 0))(
        params, flat_tokens, flat_length, jax.random.split(key_start, b * m))
    initial = jax.tree_util.tree_map(lambda x: x.reshape(b, m, *x.shape[1:]), initial)

    es = env.reset(graphs, batch, max_steps=steps + m + 1)
    nodes = jnp.full((b, buffer), PAD, jnp.int32).at[:, 0].set(es.node)
    rs = ReinitState(
        env_state=es,
        policy_state=jax.tree_util.tree_map(lambda x: x[:, 0], initial),
        target=jnp.zeros((b,), jnp.int32), budget_used=jnp.zeros((b,), jnp.int32),
        failures=jnp.zeros((b,), jnp.int32), finished=jnp.zeros((b,), bool),
        reached_goal=jnp.zeros((b,), bool), nodes=nodes,
        labels=jnp.zeros((b, buffer), jnp.int32).at[:, 1:].set(-1),
        count=jnp.ones((b,), jnp.int32), failed=jnp.zeros((b, m), bool),
        failure_node=jnp.full((b, m), PAD, jnp.int32))
    rs = jax.vmap(functools.partial(_pass_reached_landmarks, graphs, threshold=threshold))(rs)
    stop = graphs.neighbors.shape[-1]

    def one_step(rs, key_t):
        key_act, key_choose = jax.random.split(key_t)
        observation = env.observe(graphs, features, rs.env_state, angle_repeat=angle_repeat,
                                  teacher=teacher)
        policy_state, logits = act_batch(policy, params, rs.policy_state, observation, key_act)
        action = choose_action(key_choose, logits, observation.teacher_action, mode=mode)
        action = jnp.where(rs.finished, stop, action)
        policy_state = update_batch(policy, params, policy_state, observation, action)
        rs = rs.replace(policy_state=policy_state)
        step = functools.partial(_reinit_step, graphs, patience=patience, threshold=threshold)
        return jax.vmap(step)(rs, action, initial), None

    rs, _ = jax.lax.scan(one_step, rs, jax.random.split(key, steps))
    sub_ndtw, sub_sdtw, sub_mask = _sub_trajectory_scores(
        graphs, rs.nodes, rs.labels, batch.path, batch.landmark_positions, batch.landmark_count,
        batch.scan_index, threshold)
    return ReinitRecord(nodes=rs.nodes, labels=rs.labels, count=rs.count, failures=rs.failures,
                        failed=rs.failed, failure_node=rs.failure_node,
                        reached_goal=rs.reached_goal, sub_ndtw=sub_ndtw, sub_sdtw=sub_sdtw,
                        sub_mask=sub_mask)


def evaluate_reinit(key, policy: Policy, params, graphs, features, episodes: Sequence, vocab,
                    budget, *, batch_size: int = 64, patience: int = 10, threshold: float = 3.0,
                    teacher: env.TeacherKind = "path", angle_repeat: int = 32,
                    mode: str = "greedy", device_graphs=None) -> EvalResult:
    """Re-initialization evaluation of episodes with sub-instructions and sub-paths.

    `metrics`: `sa`, `ssa` (pooled over sub-trajectories), `ln` (total failures), `ln_rate`
    (failures per landmark), `landmarks`, and `goal_rate` (episodes whose last landmark was
    reached by STOP). `extra["segments"]` holds, per episode, the predicted sub-trajectories
    (viewpoint ids) and `extra["failures"]` the failed landmark indices with the viewpoints
    where each failure happened (for plots). `device_graphs`: as in `evaluate`.
    """
    device_graphs = jax.device_put(graphs) if device_graphs is None else device_graphs
    sub_ndtw, sub_sdtw, failures, landmark_total, goals = [], [], [], [], []
    ids, trajectories, segments, failure_log = [], [], [], []
    for key_batch, chunk, batch in _keyed_batches(key, episodes, graphs, vocab, budget,
                                                  batch_size):
        record = jax.device_get(reinit_rollout(
            key_batch, policy, params, device_graphs, features, batch, patience=patience,
            threshold=threshold, teacher=teacher, angle_repeat=angle_repeat, mode=mode))
        n = len(chunk)
        mask = record.sub_mask[:n]
        sub_ndtw.append(record.sub_ndtw[:n][mask])
        sub_sdtw.append(record.sub_sdtw[:n][mask])
        failures.append(record.failures[:n])
        landmark_total.append(batch.landmark_count[:n])
        goals.append(record.reached_goal[:n])
        for row, episode in enumerate(chunk):
            s = batch.scan_index[row]
            count = int(record.count[row])
            nodes, labels = record.nodes[row][:count], record.labels[row][:count]
            ids.append(episode.instruction_id)
            segment_ids = [
                _viewpoints(graphs, s, nodes[labels == i], int((labels == i).sum()))
                for i in range(int(batch.landmark_count[row]))]
            segments.append(segment_ids)
            walk = [v for i, seg in enumerate(segment_ids) for v in (seg if i == 0 else seg[1:])]
            trajectories.append(walk)
            failed = np.flatnonzero(record.failed[row])
            failure_log.append([
                (int(i), graphs.viewpoint_ids[int(s)][int(record.failure_node[row, i])])
                for i in failed])
    ndtw_all = np.concatenate(sub_ndtw) if sub_ndtw else np.zeros(0)
    sdtw_all = np.concatenate(sub_sdtw) if sub_sdtw else np.zeros(0)
    fail_all = np.concatenate(failures) if failures else np.zeros(0, int)
    landmarks = int(np.concatenate(landmark_total).sum()) if landmark_total else 0
    summary = {
        "sa": float(ndtw_all.mean()) if ndtw_all.size else float("nan"),
        "ssa": float(sdtw_all.mean()) if sdtw_all.size else float("nan"),
        "ln": float(fail_all.sum()),
        "ln_rate": float(fail_all.sum() / landmarks) if landmarks else float("nan"),
        "landmarks": float(landmarks),
        "goal_rate": float(np.concatenate(goals).mean()) if goals else float("nan"),
    }
    return EvalResult(summary, {"failures": fail_all}, ids, trajectories,
                      extra={"segments": segments, "failures": failure_log})
