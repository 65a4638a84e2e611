"""What the follower's throughput lever (issue 34) must keep: the hash dropout keeps its rate and
draws new masks per step, layer and seed."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from lrxr.env import Observation
from lrxr.policy import PolicyConfig, init_policy, make_policy
from lrxr.policy.kernels import byte_dropout, dropout

CONFIG = PolicyConfig.small(dropout=0.3)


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
