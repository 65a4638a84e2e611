"""The speaker's functional boundary: `init_speaker` splits it once; the teacher-forced loss and
the decoder are pure functions of `(params, ...)` that re-merge it inside their `jit`.

Token conventions are the follower's vocabulary's (`lrxr.data.vocab`): the decoder reads
`<bos>` first and must write `<eos>` after the last word; `<pad>` positions after it are masked
out of the loss. An instruction of `n` tokens (as `make_batch` encodes it, without markers) is
`n + 1` predictions: its words, then `<eos>`.
"""

from __future__ import annotations

import functools
from typing import Literal, NamedTuple

import jax
import jax.numpy as jnp
from flax import nnx

from lrxr.data.vocab import BOS_ID, EOS_ID, PAD_ID, UNK_ID
from lrxr.speaker.config import SpeakerConfig
from lrxr.speaker.modules import Speaker

__all__ = [
    "NEVER_WRITTEN",
    "Decoded",
    "DecodeMode",
    "decode",
    "decode_episode",
    "init_speaker",
    "sequence_nll",
    "speaker_loss",
    "teacher_forcing",
]

DecodeMode = Literal["greedy", "sample"]

NEVER_WRITTEN = (PAD_ID, BOS_ID, UNK_ID)
"""Ids the decoder never writes: padding, the start marker, and `<unk>` (it would end up in an
R2R file as the literal text `<unk>`)."""


def init_speaker(key: jax.Array, config: SpeakerConfig) -> tuple[nnx.GraphDef, nnx.State]:
    """Builds a `Speaker` and splits it once into `(graphdef, params)` (the `nnx.Param` state)."""
    for name in ("vocab_size", "feature_size"):
        if getattr(config, name) == 1:
            raise ValueError(f"SpeakerConfig.{name} is decided by the data; it is still unset (1)")
    return nnx.split(Speaker(config, rngs=nnx.Rngs(params=key)), nnx.Param)


def teacher_forcing(tokens: jax.Array, length: jax.Array):
    """The decoder's inputs, targets and mask for one instruction `tokens [T]` of `length` ids.

    Returns:
        `(inputs [T + 1], targets [T + 1], mask [T + 1] bool)`: inputs are `<bos>` then the
        words, targets the words then `<eos>` at position `length`; mask is True up to and
        including it.
    """
    inputs = jnp.concatenate([jnp.full((1,), BOS_ID, tokens.dtype), tokens])
    targets = jnp.concatenate([tokens, jnp.full((1,), PAD_ID, tokens.dtype)]).at[length].set(EOS_ID)
    mask = jnp.arange(tokens.shape[0] + 1) <= length
    return inputs, targets, mask


def sequence_nll(
    graphdef, params, features, feature_mask, tokens, length, key=None
) -> tuple[jax.Array, jax.Array]:
    """Teacher-forced `-log p(target_t)` of one instruction: `(nll [T + 1], mask [T + 1])`.

    With a `key`, dropout is on (training); without, the model is deterministic. `nll` is zero
    where `mask` is False, so padding never reaches the loss.
    """
    train = key is not None
    model = nnx.merge(graphdef, params)
    inputs, targets, mask = teacher_forcing(tokens, length)
    key_encoder, key_decoder = jax.random.split(key) if train else (None, None)
    state = model.start(features, feature_mask, deterministic=not train, key=key_encoder)
    keys = jax.random.split(key_decoder, inputs.shape[0]) if train else None

    def body(state, step):
        token, key_t = step
        return model.step(state, token, deterministic=not train, key=key_t)

    _, outputs = jax.lax.scan(body, state, (inputs, keys))  # [T + 1, H]
    log_probs = jax.nn.log_softmax(model.decoder.logits(outputs), axis=-1)  # [T + 1, V]
    nll = -jnp.take_along_axis(log_probs, targets[:, None], axis=-1)[:, 0]
    return jnp.where(mask, nll, 0.0), mask


def speaker_loss(params, key, batch, *, graphdef):
    """Mean teacher-forced cross-entropy per target token over a batch (valid rows only).

    `batch` is a `lrxr.speaker.training.SpeakerData` of `B` rows; `key` None evaluates without
    dropout. Returns `(loss, info)` with `info` the summed `nll` and the token `count`.
    """
    rows = batch.tokens.shape[0]
    keys = jax.random.split(key, rows) if key is not None else None
    nll_fn = functools.partial(sequence_nll, graphdef, params)
    nll, mask = jax.vmap(nll_fn)(
        batch.features, batch.feature_mask, batch.tokens, batch.token_length, keys
    )
    weight = mask & batch.valid[:, None]
    total = jnp.sum(jnp.where(weight, nll, 0.0))
    count = jnp.sum(weight)
    return total / jnp.maximum(count, 1), {"nll": total, "count": count}


class Decoded(NamedTuple):
    """Decoded instructions."""

    tokens: jax.Array  # [..., max_len] int32, the words then <eos>, PAD_ID after it
    length: jax.Array  # [...] int32, words before <eos> (max_len when none was written)


def decode_episode(
    graphdef, params, features, feature_mask, key, *, mode: DecodeMode, max_len: int
) -> Decoded:
    """Writes one instruction for one path, one `lax.scan` over `max_len` token positions.

    `mode="greedy"` takes the most likely word (the key is unused); `"sample"` draws each word
    from the softmax with `fold_in(key, t)`. Ids in `NEVER_WRITTEN` are never written, nor
    `<eos>` first (every instruction has a word); after `<eos>` the row writes `PAD_ID`.
    """
    if mode not in ("greedy", "sample"):
        raise ValueError(f"decode mode must be 'greedy' or 'sample', got {mode!r}")
    model = nnx.merge(graphdef, params)
    state = model.start(features, feature_mask, deterministic=True)
    vocab_size = model.config.vocab_size
    banned = jnp.zeros((vocab_size,), bool).at[jnp.array(NEVER_WRITTEN)].set(True)

    def body(carry, t):
        state, previous, done = carry
        state, output = model.step(state, previous, deterministic=True)
        logits = model.decoder.logits(output)
        logits = jnp.where(
            banned | ((t == 0) & (jnp.arange(vocab_size) == EOS_ID)), -jnp.inf, logits
        )
        if mode == "greedy":
            token = jnp.argmax(logits).astype(jnp.int32)
        else:
            token = jax.random.categorical(jax.random.fold_in(key, t), logits).astype(jnp.int32)
        token = jnp.where(done, PAD_ID, token)
        return (state, token, done | (token == EOS_ID)), token

    start = (state, jnp.int32(BOS_ID), jnp.zeros((), bool))
    (_, _, done), tokens = jax.lax.scan(body, start, jnp.arange(max_len))
    words = jnp.sum((tokens != PAD_ID) & (tokens != EOS_ID)).astype(jnp.int32)
    return Decoded(tokens=tokens, length=words)


@functools.partial(jax.jit, static_argnames=("graphdef", "mode", "max_len"))
def decode(graphdef, params, features, feature_mask, key, *, mode: DecodeMode, max_len: int):
    """`decode_episode` for a batch `features [B, S, F + A]`, `feature_mask [B, S]`: one
    compiled program whose token loop is a single `lax.scan` over the whole batch. Row `b`
    samples with `fold_in(key, b)`, so a row's words do not depend on the batch around it."""
    rows = jnp.arange(features.shape[0])
    keys = jax.vmap(lambda b: jax.random.fold_in(key, b))(rows)
    core = functools.partial(decode_episode, graphdef, params, mode=mode, max_len=max_len)
    return jax.vmap(core)(features, feature_mask, keys)
