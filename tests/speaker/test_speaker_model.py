"""The speaker's loss and decoder: shapes, masking, determinism, one compiled scan."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from lrxr.data.vocab import BOS_ID, EOS_ID, PAD_ID
from lrxr.speaker import (
    NEVER_WRITTEN,
    SpeakerConfig,
    decode,
    init_speaker,
    sequence_nll,
    speaker_loss,
    teacher_forcing,
)


@pytest.fixture(scope="module")
def model(small_r2r):
    config = SpeakerConfig(
        vocab_size=len(small_r2r.vocab),
        feature_size=int(small_r2r.data.features.shape[-1]),
        word_dim=16,
        hidden=32,
    )
    return init_speaker(jax.random.key(0), config)


def test_teacher_forcing_shifts_and_marks():
    inputs, targets, mask = teacher_forcing(jnp.array([7, 8, 9, 0, 0]), jnp.int32(3))
    np.testing.assert_array_equal(inputs, [BOS_ID, 7, 8, 9, 0, 0])
    np.testing.assert_array_equal(targets, [7, 8, 9, EOS_ID, PAD_ID, PAD_ID])
    np.testing.assert_array_equal(mask, [True, True, True, True, False, False])


def test_shapes_and_a_loss_near_uniform_at_start(small_r2r, model):
    graphdef, params = model
    data = small_r2r.data
    size, steps, width = data.features.shape
    assert steps == small_r2r.budget.max_path - 1 and data.tokens.shape[0] == size
    nll, mask = sequence_nll(
        graphdef,
        params,
        data.features[0],
        data.feature_mask[0],
        data.tokens[0],
        data.token_length[0],
    )
    assert nll.shape == mask.shape == (small_r2r.budget.max_tokens + 1,)
    assert int(mask.sum()) == int(data.token_length[0]) + 1
    loss, info = jax.jit(lambda p, k: speaker_loss(p, k, data, graphdef=graphdef))(
        params, jax.random.key(1)
    )
    assert loss.shape == () and np.isfinite(loss)
    assert int(info["count"]) == int(jnp.sum(data.token_length + 1))
    assert abs(float(loss) - np.log(len(small_r2r.vocab))) < 0.5  # an untrained softmax


def test_padding_changes_nothing(small_r2r, model):
    """Garbage in padded token positions and padded path steps leaves the loss unchanged, and so
    does padding to more tokens."""
    graphdef, params = model
    data = small_r2r.data
    loss = speaker_loss(params, None, data, graphdef=graphdef)[0]
    rng = np.random.default_rng(0)
    positions = np.arange(data.tokens.shape[1])[None, :] >= np.asarray(data.token_length)[:, None]
    noisy_tokens = np.where(positions, rng.integers(4, len(small_r2r.vocab), data.tokens.shape), 0)
    noise = rng.normal(size=data.features.shape).astype(np.float32)
    noisy = data.replace(
        tokens=jnp.where(positions, noisy_tokens, data.tokens),
        features=jnp.where(data.feature_mask[..., None], data.features, noise),
    )
    longer = data.replace(tokens=jnp.pad(data.tokens, ((0, 0), (0, 8))))
    for other in (noisy, longer):
        np.testing.assert_allclose(
            speaker_loss(params, None, other, graphdef=graphdef)[0], loss, rtol=1e-6
        )
    # An invalid row counts for nothing.
    assert np.isclose(
        speaker_loss(
            params, None, data.replace(valid=data.valid.at[0].set(False)), graphdef=graphdef
        )[1]["count"],
        int(jnp.sum(data.token_length + 1)) - int(data.token_length[0]) - 1,
    )


def _scans_of_length(jaxpr, length):
    found = 0
    for eqn in jaxpr.eqns:
        if eqn.primitive.name == "scan" and eqn.params["length"] == length:
            found += 1
        for value in eqn.params.values():
            inner = getattr(value, "jaxpr", None)
            if inner is not None:
                found += _scans_of_length(getattr(inner, "jaxpr", inner), length)
    return found


def test_decoding_is_deterministic_one_scan_and_one_compile(small_r2r, model):
    graphdef, params = model
    data = small_r2r.data
    max_len = 23  # no other scan of the program has this length
    args = (graphdef, params, data.features, data.feature_mask)
    before = decode._cache_size()
    greedy = decode(*args, jax.random.key(1), mode="greedy", max_len=max_len)
    again = decode(*args, jax.random.key(2), mode="greedy", max_len=max_len)
    np.testing.assert_array_equal(greedy.tokens, again.tokens)  # greedy ignores the key
    shifted = jax.tree.map(lambda x: x * 1.01, params)
    decode(
        graphdef,
        shifted,
        data.features,
        data.feature_mask,
        jax.random.key(3),
        mode="greedy",
        max_len=max_len,
    )
    assert decode._cache_size() == before + 1  # new keys and parameters: no new compile

    first = decode(*args, jax.random.key(5), mode="sample", max_len=max_len)
    second = decode(*args, jax.random.key(5), mode="sample", max_len=max_len)
    other = decode(*args, jax.random.key(6), mode="sample", max_len=max_len)
    np.testing.assert_array_equal(first.tokens, second.tokens)
    assert not np.array_equal(first.tokens, other.tokens)
    # A row's sample does not depend on the rows beside it.
    alone = decode(
        graphdef,
        params,
        data.features[:4],
        data.feature_mask[:4],
        jax.random.key(5),
        mode="sample",
        max_len=max_len,
    )
    np.testing.assert_array_equal(alone.tokens, first.tokens[:4])

    jaxpr = jax.make_jaxpr(
        lambda p, f, m, k: decode.__wrapped__(graphdef, p, f, m, k, mode="sample", max_len=max_len)
    )(params, data.features, data.feature_mask, jax.random.key(0))
    assert _scans_of_length(jaxpr.jaxpr, max_len) == 1

    for found in (greedy, first):
        tokens = np.asarray(found.tokens)
        assert tokens.shape == (data.size, max_len)
        assert not np.isin(tokens[:, 0], [EOS_ID, PAD_ID]).any()  # every text has a word
        for row, length in zip(tokens, np.asarray(found.length), strict=True):
            ended = np.flatnonzero(row == EOS_ID)
            if ended.size:
                assert ended[0] == length and (row[length + 1 :] == PAD_ID).all()
            else:
                assert length == max_len
            assert not np.isin(row[:length], NEVER_WRITTEN).any()
