"""What the follower's throughput levers (issue 34) must keep: the length-grouped batch encoder
gives `vmap` of the unbatched one, and the hash dropout keeps its rate and draws new masks per
step, layer and seed."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from flax import nnx
from hypothesis import given, settings
from hypothesis import strategies as st

from lrxr.env import Observation
from lrxr.policy import PolicyConfig, init_policy, make_policy
from lrxr.policy.kernels import byte_dropout, dropout
from lrxr.policy.modules import bidirectional_lstm, grouped_bidirectional_lstm
from lrxr.rollout import Policy, start_batch

CONFIG = PolicyConfig.small(dropout=0.3)


def cells(seed: int, inputs: int = 6, hidden: int = 5):
    rngs = nnx.Rngs(seed)
    return nnx.split(
        (
            nnx.OptimizedLSTMCell(inputs, hidden, rngs=rngs),
            nnx.OptimizedLSTMCell(inputs, hidden, rngs=rngs),
        )
    )


def padded_inputs(key, batch: int, steps: int, lengths, size: int = 6):
    lengths = jnp.asarray(lengths, jnp.int32)
    mask = jnp.arange(steps)[None] < lengths[:, None]
    x = jax.random.normal(key, (batch, steps, size))
    return jnp.where(mask[..., None], x, 0.0), mask, lengths


def random_observation(key, slots: int = 6, views: int = 36):
    """An `Observation` with random features and mask (all the policy reads)."""
    key_candidates, key_mask, key_panorama = jax.random.split(key, 3)
    features = jax.random.normal(key_candidates, (slots, CONFIG.feature_size)).at[-1].set(0.0)
    mask = jax.random.bernoulli(key_mask, 0.6, (slots,)).at[-1].set(True)
    zeros = jnp.zeros((slots,))
    return Observation(
        candidate_nodes=jnp.full((slots,), -1, jnp.int32),
        candidate_mask=mask,
        candidate_heading=zeros,
        candidate_elevation=zeros,
        candidate_features=features,
        panorama=jax.random.normal(key_panorama, (views, CONFIG.feature_size)),
        teacher_action=jnp.zeros((), jnp.int32),
    )


def weighted_sum(tree):
    """A loss that weighs every output element differently (so a permuted row would show)."""
    return sum(
        (leaf * jnp.cos(jnp.arange(leaf.size).reshape(leaf.shape))).sum()
        for leaf in jax.tree.leaves(tree)
    )


@settings(max_examples=6, deadline=None)
@given(
    batch=st.integers(1, 13),
    steps=st.integers(1, 30),
    chunk=st.sampled_from([1, 3, 8]),
    groups=st.sampled_from([1, 2, 4]),
    seed=st.integers(0, 2**16),
)
def test_grouped_lstm_equals_the_unbatched_one_with_its_gradient(batch, steps, chunk, groups, seed):
    """Rows in any order and of any length (the skipped chunks are padding for their group):
    the values of `vmap(bidirectional_lstm)` exactly, its gradient to float tolerance."""
    graphdef, state = cells(seed % 7)
    lengths = jax.random.randint(jax.random.key(seed), (batch,), 1, steps + 1)
    x, mask, lengths = padded_inputs(jax.random.key(seed + 1), batch, steps, lengths)

    def reference(state, x):
        forward, backward = nnx.merge(graphdef, state)
        return jax.vmap(lambda xs, ms: bidirectional_lstm(forward, backward, xs, ms))(x, mask)

    def grouped(state, x):
        forward, backward = nnx.merge(graphdef, state)
        return grouped_bidirectional_lstm(forward, backward, x, lengths, groups=groups, chunk=chunk)

    expected, got = jax.jit(reference)(state, x), jax.jit(grouped)(state, x)
    for a, b in zip(jax.tree.leaves(expected), jax.tree.leaves(got), strict=True):
        np.testing.assert_allclose(b, a, rtol=1e-6, atol=1e-6)

    def gradient(f):
        return jax.jit(jax.grad(lambda s, x: weighted_sum(f(s, x)), argnums=(0, 1)))(state, x)

    grads = [gradient(reference), gradient(grouped)]
    for a, b in zip(jax.tree.leaves(grads[0]), jax.tree.leaves(grads[1]), strict=True):
        np.testing.assert_allclose(b, a, rtol=1e-5, atol=1e-6)


def test_grouped_lstm_skips_the_chunks_past_each_group():
    """With the lengths one value for the program, the chunks a group does not need are a real
    branch: its outputs there are zeros even where the inputs are not (a select would keep the
    masked computation, which also outputs zeros, so the inputs are made non-zero past the
    lengths and the mask is what the skip leaves out)."""
    graphdef, state = cells(3)
    forward, backward = nnx.merge(graphdef, state)
    lengths = jnp.array([2, 3, 20, 24], jnp.int32)
    x = jax.random.normal(jax.random.key(0), (4, 24, 6))  # not zeroed at padding
    program = jax.jit(
        lambda x, l: grouped_bidirectional_lstm(forward, backward, x, l, groups=2, chunk=4)
    )
    text = program.lower(x, lengths).as_text()
    assert "stablehlo.case" in text or "stablehlo.if" in text  # the skip is a branch
    outputs, _, _ = program(x, lengths)
    assert float(jnp.abs(outputs[:2, 4:]).max()) == 0.0  # the short group's chunks 1-5 skipped
    assert float(jnp.abs(outputs[2:, :20]).min(axis=-1).max()) > 0.0


@pytest.mark.parametrize("train", [False, True])
def test_start_batch_is_the_vmapped_start(train):
    """The follower's batched start (the rollout's and re-initialization's) gives each episode
    what its own `start` gives with the same key: the same dropout masks, the same state."""
    graphdef, params = init_policy(jax.random.key(1), CONFIG)
    policy = make_policy(graphdef, train=train)
    batch, steps = 7, 19
    lengths = jnp.array([3, 19, 1, 8, 12, 5, 19], jnp.int32)
    tokens = jax.random.randint(jax.random.key(2), (batch, steps), 1, CONFIG.vocab_size)
    tokens = jnp.where(jnp.arange(steps)[None] < lengths[:, None], tokens, 0)
    key = jax.random.key(3)
    plain = Policy(start=policy.start, act=policy.act, update=policy.update)  # no start_batch
    expected = jax.jit(lambda p: start_batch(plain, p, tokens, lengths, key))(params)
    got = jax.jit(lambda p: start_batch(policy, p, tokens, lengths, key))(params)
    for a, b in zip(jax.tree.leaves(expected), jax.tree.leaves(got), strict=True):
        np.testing.assert_allclose(b, a, rtol=1e-6, atol=1e-6)


def test_hash_dropout_keeps_its_rate_and_draws_new_masks_per_step_layer_and_seed():
    """`dropout` drops round(256 rate) / 256 of the elements; another key (the next step's, the
    next layer's or another seed's) gives another mask; no key or rate 0 leaves `x` alone."""
    x = jnp.ones((64, 512))
    for rate in (0.2, 0.5):
        masks = [
            np.asarray(dropout(x, rate, k)) != 0 for k in jax.random.split(jax.random.key(0), 4)
        ]
        for mask in masks:
            assert abs((1 - mask.mean()) - round(256 * rate) / 256) < 0.01
        for a, b in zip(masks, masks[1:], strict=False):
            assert (a != b).mean() > 0.2  # independent masks differ in 2 r (1 - r) of them
    seeds = [np.asarray(dropout(x, 0.5, jax.random.key(s))) != 0 for s in (0, 1)]
    assert (seeds[0] != seeds[1]).mean() > 0.4
    assert dropout(x, 0.5, None) is x and dropout(x, 0.0, jax.random.key(0)) is x
    np.testing.assert_array_equal(
        dropout(x, 0.3, jax.random.key(5)), byte_dropout(jax.random.key(5), x, 0.3)
    )


def test_train_mode_steps_draw_their_own_dropout():
    """Two decoder steps of one state with different keys (consecutive steps of a rollout)
    give different logits in train mode and the eval-mode ones without dropout."""
    graphdef, params = init_policy(jax.random.key(4), CONFIG)
    train, evaluate = make_policy(graphdef, train=True), make_policy(graphdef, train=False)
    tokens = jax.random.randint(jax.random.key(5), (9,), 1, CONFIG.vocab_size)
    state = evaluate.start(params, tokens, jnp.int32(9))
    observation = random_observation(jax.random.key(6))
    step_keys = jax.random.split(jax.random.key(7), 2)
    logits = [train.act(params, state, observation, k)[1] for k in step_keys]
    valid = np.asarray(observation.candidate_mask).copy()
    valid[-1] = True
    assert not np.allclose(np.asarray(logits[0])[valid], np.asarray(logits[1])[valid])
    again = train.act(params, state, observation, step_keys[0])[1]
    np.testing.assert_array_equal(again, logits[0])
