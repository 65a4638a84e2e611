"""Standard and re-initialization evaluation: oracle agents on real data and a hand-made line."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from lrxr import baselines, evaluation, metrics, reinit, rollout
from lrxr.data import load_fgr2r, load_r2r
from lrxr.data.batching import PaddingBudget, make_batch
from lrxr.data.episode import Episode
from lrxr.data.vocab import build_vocab
from lrxr.graphs import graph_from_records, stack_graphs
from lrxr.rollout import Policy


@pytest.fixture(scope="module")
def fgr2r_val_seen(data_dir, real_graphs):
    episodes = load_fgr2r(data_dir / "FGR2R" / "FGR2R_val_seen.json", real_graphs)
    episodes = [e for e in episodes if e.sub_paths is not None]
    vocab = build_vocab([e.instruction for e in episodes], min_count=1)
    return episodes, vocab, PaddingBudget.from_episodes(episodes, vocab, token_cap=80)


def test_teacher_is_perfect_on_r2r(data_dir, real_graphs):
    episodes = load_r2r(data_dir / "R2R" / "R2R_val_seen.json", real_graphs)[:512]
    vocab = build_vocab([e.instruction for e in episodes], min_count=1)
    budget = PaddingBudget.from_episodes(episodes, vocab, token_cap=80)
    for kind in ("path", "shortest"):
        result = evaluation.evaluate(
            jax.random.key(0),
            baselines.teacher_policy,
            None,
            real_graphs,
            None,
            episodes,
            vocab,
            budget,
            batch_size=256,
            teacher=kind,
        )
        assert result.metrics["sr"] == 1.0 and result.metrics["ndtw"] == pytest.approx(1.0)
        assert result.metrics["spl"] == pytest.approx(1.0, abs=1e-5)
        assert result.trajectories[0] == list(episodes[0].path)


def test_teacher_never_loses_a_landmark_on_fgr2r(real_graphs, fgr2r_val_seen):
    episodes, vocab, budget = fgr2r_val_seen
    result = evaluation.evaluate_reinit(
        jax.random.key(0),
        baselines.teacher_policy,
        None,
        real_graphs,
        None,
        episodes,
        vocab,
        budget,
        batch_size=256,
    )
    assert result.metrics["ln"] == 0 and result.metrics["goal_rate"] == 1.0
    assert 0 < result.metrics["sa"] <= 1 and result.metrics["ssa"] == result.metrics["sa"]


def _expected_stop_failures(graphs, episode, threshold=3.0):
    """Always-STOP under the re-initialization rules, counted by hand."""
    g = graphs.graph(episode.scan)
    landmarks = [g.index_of(sub[-1]) for sub in episode.sub_paths]
    here = g.index_of(episode.path[0])
    failures = 0
    for i, landmark in enumerate(landmarks):
        if g.distances[here, landmark] < threshold:
            continue  # reached where it stands (for the last one: stopped within reach)
        failures += 1
        here = landmark
        del i
    return failures


def test_always_stop_fails_exactly_the_far_landmarks(real_graphs, fgr2r_val_seen):
    episodes, vocab, budget = fgr2r_val_seen
    episodes = episodes[:300]
    result = evaluation.evaluate_reinit(
        jax.random.key(0),
        baselines.stop_policy,
        None,
        real_graphs,
        None,
        episodes,
        vocab,
        budget,
        batch_size=128,
    )
    expected = np.array([_expected_stop_failures(real_graphs, e) for e in episodes])
    np.testing.assert_array_equal(result.per_episode["failures"], expected)
    assert expected.sum() > 0


def test_reinit_per_episode_sums_pool_back_to_the_split_metrics(real_graphs, fgr2r_val_seen):
    # A random walker: partial nDTW and some failures, so that every sum is non-trivial.
    episodes, vocab, budget = fgr2r_val_seen
    result = evaluation.evaluate_reinit(
        jax.random.key(3),
        baselines.uniform_random_policy,
        None,
        real_graphs,
        None,
        episodes[:200],
        vocab,
        budget,
        batch_size=128,
        mode="sample",
    )
    per, pooled = result.per_episode, result.metrics
    assert {len(v) for v in per.values()} == {200}
    np.testing.assert_array_equal(per["landmarks"], [len(e.sub_paths) for e in episodes[:200]])
    landmarks = per["landmarks"].sum()
    assert per["sub_ndtw_sum"].sum() / landmarks == pytest.approx(pooled["sa"], rel=1e-6)
    assert per["sub_sdtw_sum"].sum() / landmarks == pytest.approx(pooled["ssa"], rel=1e-6)
    assert per["failures"].sum() == pooled["ln"] > 0
    assert per["failures"].sum() / landmarks == pytest.approx(pooled["ln_rate"])
    assert landmarks == pooled["landmarks"]
    assert 0 < pooled["ssa"] < pooled["sa"] < 1


def test_random_walker_matches_the_published_random_baseline(data_dir, real_graphs):
    episodes = load_r2r(data_dir / "R2R" / "R2R_val_unseen.json", real_graphs)
    vocab = build_vocab([e.instruction for e in episodes[:50]], min_count=1)
    budget = PaddingBudget.from_episodes(episodes, vocab, token_cap=80)
    result = evaluation.evaluate(
        jax.random.key(1),
        baselines.straight_walker_policy(5),
        None,
        real_graphs,
        None,
        episodes,
        vocab,
        budget,
        batch_size=512,
    )
    # Anderson et al. (2018) report 16% for their RandomAgent on val_unseen.
    assert 0.10 <= result.metrics["sr"] <= 0.22
    assert result.metrics["tl"] > 0


# ---------------------------------------------------------------- a line of viewpoints, 4 m apart


@pytest.fixture(scope="module")
def line():
    names = [f"v{i}" for i in range(7)]
    records = []
    for i, name in enumerate(names):
        pose = np.eye(4)
        pose[1, 3] = 4.0 * i
        row = [abs(i - j) == 1 for j in range(7)]
        records.append(
            {
                "image_id": name,
                "pose": pose.reshape(-1).tolist(),
                "included": True,
                "visible": row,
                "unobstructed": row,
                "height": 1.5,
            }
        )
    graphs = stack_graphs([graph_from_records(records, scan="line")])
    episode = Episode(
        instruction_id="line_0",
        path_id=0,
        scan="line",
        path=tuple(names),
        heading=0.0,
        instruction="a b c",
        sub_instructions=("go a", "go b", "go c"),
        sub_paths=(tuple(names[0:3]), tuple(names[2:5]), tuple(names[4:7])),
        split="val",
        source="synthetic",
        kind="complete",
    )
    vocab = build_vocab(["go a go b go c"], min_count=1)
    return graphs, episode, vocab, PaddingBudget(max_tokens=8, max_path=7, max_landmarks=3)


def _first_slot_act(params, state, observation, key):
    del params, key
    size = observation.candidate_mask.shape[-1]
    return state, jnp.where(jnp.arange(size) == 0, 0.0, -jnp.inf)


def test_budget_exhaustion_places_the_agent_at_each_landmark(line):
    graphs, episode, vocab, budget = line
    # Slot 0 is the lower-numbered neighbour: the agent shuffles back and forth near its start
    # and never comes within 3 m of the next landmark, 8 m ahead.
    shuffler = Policy(start=baselines.teacher_policy.start, act=_first_slot_act)
    batch = make_batch([episode], graphs, vocab, budget)
    record = reinit.reinit_rollout(
        jax.random.key(0), shuffler, None, jax.device_put(graphs), None, batch
    )
    assert int(record.failures[0]) == 3 and record.failed[0].tolist() == [True] * 3
    nodes, labels = np.asarray(record.nodes[0]), np.asarray(record.labels[0])
    count = int(record.count[0])
    # Each segment: the start (or placement at the failed landmark), then ten moves down the
    # line, shuffling between nodes 1 and 0 once there.
    segments = [nodes[:count][labels[:count] == i].tolist() for i in range(3)]
    assert segments[0] == [0, 1, 0, 1, 0, 1, 0, 1, 0, 1, 0]
    assert segments[1] == [2, 1, 0, 1, 0, 1, 0, 1, 0, 1, 0]
    assert segments[2] == [4, 3, 2, 1, 0, 1, 0, 1, 0, 1, 0]
    assert record.failure_node[0].tolist() == [0, 0, 0]


def _instruction_clock(slot_of):
    """A policy whose state is `[instruction length, actions since it started]`; it always takes
    `slot_of(size)` and writes its state into that action's logit (`100 * length + actions`),
    so the rollout's logits show which instruction each action was chosen under."""

    def start(params, tokens, length, key=None):
        del params, tokens, key
        return jnp.stack([length, jnp.zeros((), jnp.int32)])

    def act(params, state, observation, key):
        del params, key
        size = observation.candidate_mask.shape[-1]
        clock = (100 * state[0] + state[1]).astype(jnp.float32)
        return state.at[1].add(1), jnp.where(jnp.arange(size) == slot_of(size), clock, -jnp.inf)

    return Policy(start=start, act=act)


@pytest.mark.parametrize(
    ("slot_of", "actions_per_landmark"),
    [(lambda size: 0, 10), (lambda size: size - 1, 1)],
    ids=["budget_exhausted", "stopped_early"],
)
def test_a_placed_agent_restarts_from_the_remaining_instructions(
    line, slot_of, actions_per_landmark
):
    # Both failures (ten actions without reaching the landmark, or a STOP before the last one)
    # place the agent and restart its state from SI_{i+1} .. SI_n, whose lengths are 6, 4, 2.
    graphs, episode, vocab, budget = line
    batch = make_batch([episode], graphs, vocab, budget)
    _, steps = rollout.jit_rollout(
        jax.random.key(0),
        _instruction_clock(slot_of),
        None,
        jax.device_put(graphs),
        None,
        batch,
        max_steps=0,
        transition=reinit.Reinitialization(),
    )
    size = steps.logits.shape[-1]
    taken = np.asarray(steps.logits[:, 0, :]).max(axis=-1)
    expected = [100 * n + k for n in (6, 4, 2) for k in range(actions_per_landmark)]
    assert taken[: len(expected)].tolist() == expected, size
    assert np.asarray(steps.action[: len(expected), 0]).tolist() == [slot_of(size)] * len(expected)


def test_teacher_on_the_line_reaches_every_landmark(line):
    graphs, episode, vocab, budget = line
    result = evaluation.evaluate_reinit(
        jax.random.key(0), baselines.teacher_policy, None, graphs, None, [episode], vocab, budget
    )
    assert result.metrics["ln"] == 0 and result.metrics["goal_rate"] == 1.0
    # Landmarks are 8 m apart, beyond the 3 m radius: each sub-trajectory is its sub-path.
    assert result.extra["segments"][0] == [list(p) for p in episode.sub_paths]
    assert result.metrics["sa"] == pytest.approx(1.0)


def test_trajectory_metrics_of_a_known_walk(line):
    graphs, _, _, _ = line
    distances = jax.device_put(graphs.distances)
    prediction = jnp.array([[0, 1, 2, 3, -1]])
    reference = jnp.array([[0, 1, 2, 3, 4]])
    values = metrics.trajectory_metrics(
        distances, jnp.array([0]), prediction, jnp.array([4]), reference, jnp.array([5])
    )
    assert float(values["ne"][0]) == pytest.approx(4.0)
    assert float(values["sr"][0]) == 0.0 and float(values["osr"][0]) == 0.0
    assert float(values["tl"][0]) == pytest.approx(12.0)
