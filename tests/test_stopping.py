"""Learning to stop during IL (issue 37): the STOP-weighted cross-entropy, the progress
monitor's target, loss and head, fine-tuning on a subset of the sources from a step on, and
the distance-walked input."""

from __future__ import annotations

import dataclasses

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest
import tiny_world
from flax import nnx

from lrxr import env
from lrxr.config import from_dict, to_dict
from lrxr.data.batching import make_batch
from lrxr.policy import PolicyConfig, init_policy, make_policy
from lrxr.rollout import StepRecord, rollout
from lrxr.synthetic import WorldConfig, generate_world
from lrxr.training import updates as train_lib
from lrxr.training.loop import episode_weights, make_train
from lrxr.training.updates import ILConfig, TrainConfig

TINY = tiny_world.TRAIN


@pytest.fixture(scope="module")
def tiny_setup(tmp_path_factory):
    world = generate_world(tmp_path_factory.mktemp("world") / "tiny", WorldConfig.tiny())
    return tiny_world.tiny_setup(world, dropout=0.1)


@pytest.fixture(scope="module")
def batch(tiny_setup):
    episodes, _ = episode_weights(tiny_setup.sources, tiny_setup.weights)
    stacked = make_batch(episodes[:8], tiny_setup.graphs, tiny_setup.vocab, tiny_setup.budget)
    return jax.device_put(stacked)


def _records(seed=0, steps=4, batch=3, slots=4):
    rng = np.random.default_rng(seed)
    mask = rng.random((steps, batch, slots)) < 0.7
    mask[..., -1] = True  # STOP is always a candidate
    logits = np.where(mask, rng.normal(size=mask.shape), -np.inf).astype(np.float32)
    teacher = np.array([rng.choice(np.flatnonzero(m)) for m in mask.reshape(-1, slots)])
    teacher = teacher.reshape(steps, batch).astype(np.int32)
    teacher[-1] = slots - 1  # some STOP targets for certain
    live = rng.random((steps, batch)) < 0.8
    return StepRecord(
        logits=jnp.asarray(logits),
        action=jnp.asarray(teacher),
        teacher_action=jnp.asarray(teacher),
        candidate_mask=jnp.asarray(mask),
        live=jnp.asarray(live),
    )


def _nll_reference(records, valid, stop_weight):
    logits = np.where(records.candidate_mask, records.logits, -1e9).astype(np.float64)
    log_p = logits - np.log(np.exp(logits - logits.max(-1, keepdims=True)).sum(-1, keepdims=True))
    log_p -= logits.max(-1, keepdims=True)
    teacher = np.asarray(records.teacher_action)
    nll = -np.take_along_axis(log_p, teacher[..., None], -1)[..., 0]
    mask = np.asarray(records.live) & np.asarray(valid)[None]
    weight = np.where(teacher == records.logits.shape[-1] - 1, stop_weight, 1.0)
    return (nll * weight * mask).sum() / mask.sum()


@pytest.mark.parametrize("stop_weight", [1.0, 0.0, 3.0])
def test_stop_weighted_cross_entropy_matches_numpy(stop_weight):
    records, valid = _records(), jnp.array([True, True, False])
    got = jax.jit(train_lib.imitation_nll, static_argnames="stop_weight")(
        records, valid, stop_weight=stop_weight
    )
    np.testing.assert_allclose(got, _nll_reference(records, valid, stop_weight), rtol=1e-5)


def test_stop_weight_one_is_exactly_the_unweighted_loss():
    records, valid = _records(seed=1), jnp.array([True, False, True])
    plain = train_lib.imitation_nll(records, valid)
    assert train_lib.imitation_nll(records, valid, stop_weight=1.0) == plain
    assert train_lib.imitation_nll(records, valid, stop_weight=2.0) != plain


def test_progress_target_is_the_normalised_distance_to_the_goal(tiny_setup, batch):
    graphs = jax.device_put(tiny_setup.graphs)
    rng = np.random.default_rng(0)
    counts = np.asarray(tiny_setup.graphs.node_count)[np.asarray(batch.scan_index)]
    node_t = (rng.random((5, 8)) * counts[None]).astype(np.int32)
    got = np.asarray(jax.jit(train_lib.progress_target)(graphs, batch, node_t))
    distances = np.asarray(tiny_setup.graphs.distances, np.float64)
    for b in range(8):
        s, path = int(batch.scan_index[b]), np.asarray(batch.path[b])
        goal = path[int(batch.path_length[b]) - 1]
        for t in range(5):
            want = 1.0 - distances[s, node_t[t, b], goal] / distances[s, path[0], goal]
            assert got[t, b] == pytest.approx(np.clip(want, -1, 1), abs=1e-5)
    starts = np.broadcast_to(np.asarray(batch.path[:, 0]), (1, 8)).astype(np.int32)
    np.testing.assert_array_equal(train_lib.progress_target(graphs, batch, starts), 0.0)


def test_progress_loss_is_the_masked_mean_squared_error():
    estimate = jnp.array([[0.5, -0.2], [0.1, 0.9]])
    target = jnp.array([[0.0, 0.0], [1.0, 1.0]])
    mask = jnp.array([[True, False], [True, True]])
    want = (0.5**2 + 0.9**2 + 0.1**2) / 3
    assert float(train_lib.progress_loss(estimate, target, mask)) == pytest.approx(want)
    assert float(train_lib.progress_loss(estimate, target, jnp.zeros((2, 2), bool))) == 0.0


def _il(params, graphdef, batch, setup, config):
    policy = make_policy(graphdef, train=True)
    graphs, features = jax.device_put(setup.graphs), jax.device_put(setup.features)
    return jax.jit(
        jax.value_and_grad(
            lambda p: train_lib.il_loss(
                p,
                jax.random.key(5),
                batch,
                policy=policy,
                graphs=graphs,
                features=features,
                config=config,
            ),
            has_aux=True,
        )
    )(params)


def test_progress_monitor_weight_zero_is_the_old_loss_and_its_gradient_reaches_the_head(
    tiny_setup, batch
):
    plain_config = tiny_setup.policy_config
    monitored_config = dataclasses.replace(plain_config, progress_monitor=True)
    graphdef, params = init_policy(jax.random.key(3), plain_config)
    m_graphdef, m_params = init_policy(jax.random.key(3), monitored_config)
    shared = nnx.to_pure_dict(m_params)
    head = shared["decoder"].pop("progress_head")
    # The head is made last: every other parameter is initialised as without it.
    chex.assert_trees_all_equal(shared, nnx.to_pure_dict(params))

    (old, _), _ = _il(params, graphdef, batch, tiny_setup, TINY)
    (zero, info), grads = _il(m_params, m_graphdef, batch, tiny_setup, TINY)
    assert zero == old and "progress" not in info
    assert float(jnp.abs(grads["decoder"]["progress_head"]["kernel"][...]).max()) == 0.0

    weighted = dataclasses.replace(TINY, il=dataclasses.replace(TINY.il, progress_weight=0.5))
    (loss, info), grads = _il(m_params, m_graphdef, batch, tiny_setup, weighted)
    assert float(info["progress"]) > 0
    assert float(loss) == pytest.approx(float(old) + 0.5 * float(info["progress"]), rel=1e-6)
    head_grad = grads["decoder"]["progress_head"]["kernel"][...]
    assert float(jnp.abs(head_grad).max()) > 0
    assert head["kernel"].shape == (plain_config.hidden, 1)


def test_a_progress_weight_needs_a_progress_monitor(tiny_setup):
    config = dataclasses.replace(TINY, il=dataclasses.replace(TINY.il, progress_weight=0.5))
    with pytest.raises(ValueError, match="policy.progress_monitor"):
        make_train(config, tiny_setup)
    with pytest.raises(ValueError, match="stop_weight"):
        ILConfig(stop_weight=-1.0)


def test_fine_tuning_weights_take_over_at_their_step(tiny_setup):
    sources = tiny_setup.sources
    episodes, weights = episode_weights(sources, {"sub": 0.5, "complete": 0.5})
    _, fine = episode_weights(sources, {"sub": 0.0, "complete": 1.0})
    stacked = make_batch(episodes, tiny_setup.graphs, tiny_setup.vocab, tiny_setup.budget)
    data = train_lib.make_train_data(stacked, weights, fine_tune_weights=fine, fine_tune_from=7)
    subs = len(sources["sub"])
    draw = jax.jit(train_lib.sample_batch, static_argnums=2)
    key = jax.random.key(0)
    before = np.asarray(draw(key, data, 256, jnp.int32(6)).path_length)
    after = np.asarray(draw(key, data, 256, jnp.int32(7)).path_length)
    index = lambda b: np.asarray(  # noqa: E731
        jax.random.choice(key, len(episodes), (256,), p=b)
    )
    assert (index(data.probabilities) < subs).mean() > 0.3  # both sources before the step
    assert (index(data.fine_tune_probabilities) >= subs).all()  # complete pairs alone after
    assert not np.array_equal(before, after)
    plain = train_lib.make_train_data(stacked, weights)
    assert plain.fine_tune_probabilities is None
    with pytest.raises(ValueError, match="needs `step`"):
        train_lib.sample_batch(key, data, 4)
    with pytest.raises(ValueError, match="go together"):
        train_lib.make_train_data(stacked, weights, fine_tune_weights=fine)


def test_walked_distance_sums_the_steps_of_the_trajectory(tiny_setup, batch):
    graphs = jax.device_put(tiny_setup.graphs)
    state = env.reset(graphs, batch, max_steps=6)
    positions = np.asarray(tiny_setup.graphs.positions, np.float64)
    walked = np.zeros(8)
    rng = np.random.default_rng(0)
    for _ in range(4):
        obs = env.observe(graphs, None, state, angle_repeat=1)
        np.testing.assert_allclose(obs.walked, walked, rtol=1e-5, atol=1e-5)
        counts = np.asarray(tiny_setup.graphs.neighbor_count)[
            np.asarray(state.scan_index), np.asarray(state.node)
        ]
        action = (rng.random(8) * counts).astype(np.int32)
        new = env.step(graphs, state, jnp.asarray(action))
        s, a, b = np.asarray(state.scan_index), np.asarray(state.node), np.asarray(new.node)
        walked += np.linalg.norm(positions[s, b] - positions[s, a], axis=-1)
        state = new
    assert walked.min() > 0


def test_the_walked_input_reaches_the_decoder(tiny_setup, batch):
    config = dataclasses.replace(tiny_setup.policy_config, walked_input=True, dropout=0.0)
    graphdef, params = init_policy(jax.random.key(0), config)
    policy = make_policy(graphdef, train=False)
    graphs, features = jax.device_put(tiny_setup.graphs), jax.device_put(tiny_setup.features)
    state = env.reset(graphs, batch, max_steps=6)
    obs = env.observe(graphs, features, state, angle_repeat=2)
    one = jax.tree.map(lambda x: x[0], obs)
    start = policy.start(params, batch.tokens[0], batch.token_length[0])
    _, near = policy.act(params, start, one.replace(walked=jnp.float32(0.0)))
    _, far = policy.act(params, start, one.replace(walked=jnp.float32(30.0)))
    assert not np.allclose(near, far)
    _, records = rollout(
        jax.random.key(1), policy, params, graphs, features, batch, max_steps=4, angle_repeat=2
    )
    assert np.isfinite(np.asarray(records.logits)[np.asarray(records.candidate_mask)]).all()


def test_added_options_stay_out_of_config_json_at_their_defaults():
    policy = PolicyConfig(vocab_size=5, feature_size=8, angle_size=4)
    assert "progress_monitor" not in to_dict(policy) and "walked_input" not in to_dict(policy)
    assert set(to_dict(TrainConfig())["il"]) == {"iterations", "forcing", "teacher_probability"}
    used = dataclasses.replace(policy, progress_monitor=True)
    assert to_dict(used)["progress_monitor"] is True
    assert from_dict(PolicyConfig, to_dict(used)) == used
    assert from_dict(PolicyConfig, to_dict(policy)) == policy
