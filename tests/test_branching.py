"""Branching seeds from one runner: shared state, own keys, and each seed its single run."""

from __future__ import annotations

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest
import tiny_world

from lrxr.data.batching import make_batch
from lrxr.policy import init_policy, make_policy
from lrxr.synthetic import WorldConfig, generate_world
from lrxr.training import branch_keys, branch_seeds, rekey
from lrxr.training.loop import episode_weights
from lrxr.training.updates import init_runner, make_train_data, run_chunk, run_seeds_chunk

TINY = tiny_world.TRAIN


@pytest.fixture(scope="module")
def chunk_context(tmp_path_factory):
    """What `run_chunk` trains on: the tiny world's training set and policy (with dropout, so
    the key decides more than the batch), and a runner to branch from."""
    world = generate_world(tmp_path_factory.mktemp("world") / "tiny", WorldConfig.tiny())
    setup = tiny_world.tiny_setup(world, dropout=0.1)
    graphdef, params = init_policy(jax.random.key(1), setup.policy_config)
    episodes, weights = episode_weights(setup.sources, setup.weights)
    batch = make_batch(episodes, setup.graphs, setup.vocab, setup.budget)
    context = dict(
        policy=make_policy(graphdef, train=True),
        graphs=jax.device_put(setup.graphs),
        features=jax.device_put(setup.features),
        data=make_train_data(batch, weights),
        config=TINY,
    )
    return context, init_runner(jax.random.key(5), params, TINY)


def _copy(tree):
    return jax.tree.map(jnp.copy, tree)  # the chunks donate their runner


def test_branch_keys_are_deterministic_distinct_and_not_the_checkpoints():
    key = jax.random.key(3)
    keys = branch_keys(key, 3)
    assert keys.shape == (3,)
    data = jax.random.key_data(keys)
    np.testing.assert_array_equal(data, jax.random.key_data(branch_keys(key, 3)))
    np.testing.assert_array_equal(data[1], jax.random.key_data(jax.random.fold_in(key, 1)))
    assert len({tuple(row) for row in np.asarray(data)}) == 3
    assert not any((row == np.asarray(jax.random.key_data(key))).all() for row in data)
    with pytest.raises(ValueError, match="seeds must be at least 1"):
        branch_keys(key, 0)


def test_branch_shares_the_state_and_rekey_changes_only_keys(chunk_context):
    _, runner = chunk_context
    keys = branch_keys(runner.key, 2)
    branched = jax.jit(branch_seeds)(runner, keys)  # pure: jits as it runs
    shared = (branched.params, branched.opt_state, branched.step)
    for s in range(2):
        chex.assert_trees_all_equal(
            jax.tree.map(lambda x, s=s: x[s], shared),
            (runner.params, runner.opt_state, runner.step),
        )
    np.testing.assert_array_equal(jax.random.key_data(branched.key), jax.random.key_data(keys))
    fresh = branch_keys(jax.random.key(9), 2)
    again = rekey(branched, fresh)
    np.testing.assert_array_equal(jax.random.key_data(again.key), jax.random.key_data(fresh))
    chex.assert_trees_all_equal(again.params, branched.params)
    with pytest.raises(ValueError, match="runner.key: branch_seeds takes a single-seed"):
        branch_seeds(branched, keys)
    with pytest.raises(ValueError, match=r"runner.key: rekey needs a runner of 3 seeds"):
        rekey(branched, branch_keys(runner.key, 3))
    with pytest.raises(ValueError, match="keys: expected"):
        branch_seeds(runner, jnp.zeros((2, 2), jnp.uint32))


@pytest.mark.slow
def test_branched_seeds_diverge_and_each_is_its_single_run(chunk_context):
    """Trained together, the seeds of one branch drift apart (their own batches, dropout and
    sampled actions), and seed `s` ends where a single run from the same runner with key
    `keys[s]` ends (to the float tolerance of batched matmuls, as tests/test_training.py)."""
    context, runner = chunk_context
    keys = branch_keys(runner.key, 2)
    remaining = np.int32(TINY.chunk)
    branched, info = run_seeds_chunk(
        branch_seeds(_copy(runner), _copy(keys)), remaining, phase="rl", **context
    )
    assert np.asarray(branched.step).tolist() == [TINY.chunk] * 2
    seed0, seed1 = (jax.tree.map(lambda x, s=s: np.asarray(x[s]), branched.params) for s in (0, 1))
    pairs = zip(jax.tree.leaves(seed0), jax.tree.leaves(seed1), strict=True)
    drift = max(np.abs(a - b).max() for a, b in pairs)
    assert drift > 1e-3, drift  # well above the 1e-4 tolerance below
    assert not np.array_equal(info["reward"][0], info["reward"][1])
    for s, params in enumerate((seed0, seed1)):
        alone, alone_info = run_chunk(
            _copy(runner).replace(key=keys[s]), remaining, phase="rl", **context
        )
        chex.assert_trees_all_close(params, jax.device_get(alone.params), atol=1e-4)
        np.testing.assert_allclose(info["reward"][s], alone_info["reward"], atol=1e-5)
