"""Evaluation: the standard metrics of complete instructions and the re-initialization metrics.

Standard evaluation runs a policy greedily until STOP or `max_steps` and scores each trajectory
against its reference with SR, OSR, NE, TL, SPL, nDTW, SDTW and CLS
(`lrxr.metrics.trajectory_metrics`). Re-initialization evaluation (He et al. 2021,
"Landmark-RxR", section 4.1; the rules are in `lrxr.reinit`) reports SA, the mean nDTW of each
predicted sub-trajectory against its reference sub-path, SSA the mean SDTW of the same (pooled
over all sub-trajectories of a split), and LN, the total number of failures, also as a fraction
of the landmarks.

Both are host loops over fixed-size batches around one jitted rollout (`lrxr.rollout`), so all
batches of a split share one compiled program.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import jax
import numpy as np

from lrxr import env, metrics, reinit, sharding
from lrxr.data.batching import make_batch
from lrxr.rollout import Policy, jit_rollout, jit_seed_rollout

__all__ = ["REINIT_METRICS", "STANDARD_METRICS", "EvalResult", "evaluate", "evaluate_reinit"]

STANDARD_METRICS = ("sr", "osr", "ne", "tl", "spl", "ndtw", "sdtw", "cls")
REINIT_METRICS = ("sa", "ssa", "ln", "ln_rate")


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


def _rollouts(agent, data, *, batch_size: int = 64, seeds: int | None = None, **options):
    """`(episodes, EpisodeBatch, final transition states)` per fixed-size chunk of episodes.

    `agent` is `(key, policy, params)` (one key per batch is split from `key`), `data`
    `(graphs, device_graphs, features, episodes, vocab, budget)`; every batch has the same
    shape, so the one jitted rollout compiles once. With `seeds=S`, `params` carries a leading
    seed axis and the `S` agents run as one program (`lrxr.rollout.seed_rollout`); the final
    states come as a list of one state per seed (one element without `seeds`). `options` go to
    `lrxr.rollout.rollout`.
    """
    key, policy, params = agent
    graphs, device_graphs, features, episodes, vocab, budget = data
    episodes = list(episodes)
    starts = range(0, len(episodes), batch_size)
    for key_batch, start in zip(jax.random.split(key, max(1, len(starts))), starts, strict=False):
        chunk = episodes[start : start + batch_size]
        batch = make_batch(chunk, graphs, vocab, budget, batch_size=batch_size)
        keys = key_batch if seeds is None else jax.random.split(key_batch, seeds)
        placed = sharding.rollout_inputs(keys, params, device_graphs, features, batch)
        if seeds is None:
            final, _ = jit_rollout(placed[0], policy, *placed[1:], **options)
            yield chunk, batch, [sharding.gather_outputs(final)]
        else:
            final, _ = jit_seed_rollout(placed[0], policy, *placed[1:], **options)
            final = sharding.gather_outputs(final)
            yield chunk, batch, [jax.tree.map(lambda x, s=s: x[s], final) for s in range(seeds)]


def _scored(batches, scores, seeds: int | None):
    """Feeds each batch's final state of seed `s` to `scores[s]`; their `EvalResult`s (a list
    with `seeds`, else the one)."""
    for chunk, batch, finals in batches:
        for score, final in zip(scores, finals, strict=True):
            score.add(chunk, batch, final)
    results = [score.result() for score in scores]
    return results if seeds is not None else results[0]


def _viewpoints(graphs, scan_index, nodes, length) -> list[str]:
    ids = graphs.viewpoint_ids[int(scan_index)]
    return [ids[int(n)] for n in nodes[: int(length)]]


class _StandardScores:
    """Accumulates the standard metrics of one agent over a split's batches."""

    def __init__(self, graphs, device_graphs, threshold: float):
        self.graphs, self.device_graphs, self.threshold = graphs, device_graphs, threshold
        self.records: dict[str, list[np.ndarray]] = {name: [] for name in STANDARD_METRICS}
        self.ids: list[str] = []
        self.trajectories: list[list[str]] = []

    def add(self, chunk, batch, state) -> None:
        values = metrics.trajectory_metrics(
            self.device_graphs.distances,
            batch.scan_index,
            state.trajectory,
            state.trajectory_length,
            batch.path,
            batch.path_length,
            threshold=self.threshold,
        )
        for name in STANDARD_METRICS:
            self.records[name].append(np.asarray(values[name])[: len(chunk)])
        trajectory = np.asarray(state.trajectory)
        length = np.asarray(state.trajectory_length)
        for row, episode in enumerate(chunk):
            self.ids.append(episode.instruction_id)
            self.trajectories.append(
                _viewpoints(self.graphs, batch.scan_index[row], trajectory[row], length[row])
            )

    def result(self) -> EvalResult:
        per_episode = {k: np.concatenate(v) if v else np.zeros(0) for k, v in self.records.items()}
        summary = {k: float(v.mean()) if v.size else float("nan") for k, v in per_episode.items()}
        return EvalResult(summary, per_episode, self.ids, self.trajectories)


def evaluate(
    key,
    policy: Policy,
    params,
    graphs,
    features,
    episodes: Sequence,
    vocab,
    budget,
    *,
    batch_size: int = 64,
    max_steps: int = 20,
    mode: str = "greedy",
    teacher: env.TeacherKind = "path",
    threshold: float = 3.0,
    angle_repeat: int = 32,
    device_graphs=None,
    seeds: int | None = None,
):
    """Standard evaluation of complete instructions (one compile for all batches).

    Args:
      key: PRNG key (used by sampling policies and `mode="sample"`).
      policy, params: the agent (`params=None` for the baselines).
      graphs: a `GraphSet`.
      features: a `FeatureTable` or None (angle features only).
      episodes: `Episode`s with goals; `vocab`, `budget`: for `make_batch`.
      batch_size: episodes per rollout (the last batch is padded).
      max_steps, mode, teacher, angle_repeat: of `lrxr.rollout.rollout`.
      threshold: the success radius in metres.
      device_graphs: `graphs` already on the device (saves a transfer per call).
      seeds: `params` holds `seeds` parameter sets on a leading axis (a `TrainConfig.seeds`
        run); they are scored in one rollout per batch.

    Returns:
      An `EvalResult`, or with `seeds` a list of one per parameter set.
    """
    device_graphs = jax.device_put(graphs) if device_graphs is None else device_graphs
    data = (graphs, device_graphs, features, episodes, vocab, budget)
    options = dict(max_steps=max_steps, mode=mode, teacher=teacher, angle_repeat=angle_repeat)
    scores = [_StandardScores(graphs, device_graphs, threshold) for _ in range(seeds or 1)]
    batches = _rollouts((key, policy, params), data, batch_size=batch_size, seeds=seeds, **options)
    return _scored(batches, scores, seeds)


class _ReinitScores:
    """Accumulates the re-initialization metrics of one agent over a split's batches."""

    def __init__(self, graphs, device_graphs, threshold: float):
        self.graphs, self.device_graphs, self.threshold = graphs, device_graphs, threshold
        self.sub_ndtw, self.sub_sdtw, self.failures, self.landmarks, self.goals = [], [], [], [], []
        self.ndtw_sums, self.sdtw_sums = [], []
        self.ids, self.trajectories, self.segments, self.failure_log = [], [], [], []

    def add(self, chunk, batch, final) -> None:
        graphs = self.graphs
        record = jax.device_get(
            reinit.score(self.device_graphs, batch, final, threshold=self.threshold)
        )
        n = len(chunk)
        mask = record.sub_mask[:n]
        self.sub_ndtw.append(record.sub_ndtw[:n][mask])
        self.sub_sdtw.append(record.sub_sdtw[:n][mask])
        # Per-episode sums (zero beyond the mask), so that SA / SSA pool again from episodes.
        self.ndtw_sums.append(record.sub_ndtw[:n].sum(axis=1, dtype=np.float64))
        self.sdtw_sums.append(record.sub_sdtw[:n].sum(axis=1, dtype=np.float64))
        self.failures.append(record.failures[:n])
        self.landmarks.append(batch.landmark_count[:n])
        self.goals.append(record.reached_goal[:n])
        for row, episode in enumerate(chunk):
            s = batch.scan_index[row]
            count = int(record.count[row])
            nodes, labels = record.nodes[row][:count], record.labels[row][:count]
            self.ids.append(episode.instruction_id)
            segment_ids = [
                _viewpoints(graphs, s, nodes[labels == i], int((labels == i).sum()))
                for i in range(int(batch.landmark_count[row]))
            ]
            self.segments.append(segment_ids)
            walk = [v for i, seg in enumerate(segment_ids) for v in (seg if i == 0 else seg[1:])]
            self.trajectories.append(walk)
            failed = np.flatnonzero(record.failed[row])
            self.failure_log.append(
                [
                    (int(i), graphs.viewpoint_ids[int(s)][int(record.failure_node[row, i])])
                    for i in failed
                ]
            )

    def result(self) -> EvalResult:
        ndtw_all = np.concatenate(self.sub_ndtw) if self.sub_ndtw else np.zeros(0)
        sdtw_all = np.concatenate(self.sub_sdtw) if self.sub_sdtw else np.zeros(0)
        fail_all = np.concatenate(self.failures) if self.failures else np.zeros(0, int)
        per_landmarks = _joined(self.landmarks, int)
        landmarks = int(per_landmarks.sum())
        summary = {
            "sa": float(ndtw_all.mean()) if ndtw_all.size else float("nan"),
            "ssa": float(sdtw_all.mean()) if sdtw_all.size else float("nan"),
            "ln": float(fail_all.sum()),
            "ln_rate": float(fail_all.sum() / landmarks) if landmarks else float("nan"),
            "landmarks": float(landmarks),
            "goal_rate": float(np.concatenate(self.goals).mean()) if self.goals else float("nan"),
        }
        per_episode = {
            "failures": fail_all,
            "landmarks": per_landmarks,
            "sub_ndtw_sum": _joined(self.ndtw_sums, float),
            "sub_sdtw_sum": _joined(self.sdtw_sums, float),
        }
        return EvalResult(
            summary,
            per_episode,
            self.ids,
            self.trajectories,
            extra={"segments": self.segments, "failures": self.failure_log},
        )


def _joined(parts: list[np.ndarray], dtype) -> np.ndarray:
    return np.concatenate(parts) if parts else np.zeros(0, dtype)


def evaluate_reinit(
    key,
    policy: Policy,
    params,
    graphs,
    features,
    episodes,
    vocab,
    budget,
    *,
    patience=10,
    **options,
):
    """Re-initialization evaluation of episodes with sub-instructions and sub-paths.

    Args:
      key, policy, params, graphs, features, episodes, vocab, budget: as in `evaluate`.
      patience: actions allowed per landmark (the paper's pi = 10).
      **options: `threshold` (3 m), and `batch_size`, `mode`, `teacher`, `angle_repeat`,
        `device_graphs`, `seeds` as in `evaluate` (no `max_steps`: the horizon is
        `M * patience`).

    Returns:
      An `EvalResult` (with `seeds`, a list of one per parameter set) whose `metrics` are
      `sa`, `ssa` (pooled over sub-trajectories), `ln` (total failures), `ln_rate` (failures
      per landmark), `landmarks`, and `goal_rate` (episodes whose last landmark was reached by
      STOP). `extra["segments"]` holds, per episode, the predicted sub-trajectories (viewpoint
      ids) and `extra["failures"]` the failed landmark indices with the viewpoints where each
      failure happened (for plots). `per_episode` holds, per episode, `failures`, `landmarks`
      (its sub-trajectories) and `sub_ndtw_sum` / `sub_sdtw_sum` (the sums of its
      sub-trajectories' nDTW / SDTW): SA is `sub_ndtw_sum.sum() / landmarks.sum()`, so a
      resample of episodes pools exactly as the split does (`lrxr.stats`).
    """
    rules = reinit.Reinitialization(patience=patience, threshold=options.pop("threshold", 3.0))
    device_graphs = options.pop("device_graphs", None)
    device_graphs = jax.device_put(graphs) if device_graphs is None else device_graphs
    seeds = options.get("seeds")
    data = (graphs, device_graphs, features, episodes, vocab, budget)
    scores = [_ReinitScores(graphs, device_graphs, rules.threshold) for _ in range(seeds or 1)]
    batches = _rollouts((key, policy, params), data, max_steps=0, transition=rules, **options)
    return _scored(batches, scores, seeds)
