"""The follower's stateless kernels: attention, positional encoding, hash-based feature dropout
and the EnvDrop-style scoring of raw features (Tan et al., NAACL 2019).

Everything here is a pure function of arrays (and a PRNG key for dropout), unbatched like the
modules in `lrxr.policy.modules` that call it.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp

__all__ = [
    "attend",
    "byte_dropout",
    "drop_visual",
    "dropout",
    "hash_bits",
    "masked_softmax",
    "mix32",
    "positional_encoding",
    "raw_scores",
    "split_visual",
]


def positional_encoding(length: int, dim: int) -> jax.Array:
    """Sinusoidal positional encoding (Vaswani et al., 2017, Sec. 3.5), `[length, dim]` float32.

    `PE[t, 2i] = sin(t / 10000^(2i / dim))` and `PE[t, 2i + 1] = cos(...)`, as in BabyWalk's
    co-grounding decoder.
    """
    position = jnp.arange(length, dtype=jnp.float32)[:, None]
    rate = jnp.exp(jnp.arange(0, dim, 2, dtype=jnp.float32) * (-math.log(10000.0) / dim))
    angles = position * rate  # [length, ceil(dim / 2)]
    encoding = jnp.stack([jnp.sin(angles), jnp.cos(angles)], axis=-1).reshape(length, -1)
    return encoding[:, :dim]


def masked_softmax(scores: jax.Array, mask: jax.Array | None) -> jax.Array:
    """Softmax over the last axis restricted to `mask`; all-masked rows give zeros, never NaN."""
    if mask is None:
        return jax.nn.softmax(scores, axis=-1)
    lowest = jnp.finfo(scores.dtype).min
    weights = jax.nn.softmax(jnp.where(mask, scores, lowest), axis=-1)
    return jnp.where(mask, weights, 0.0)


def attend(
    query: jax.Array, keys: jax.Array, values: jax.Array, mask: jax.Array | None
) -> tuple[jax.Array, jax.Array]:
    """Dot-product attention of a query `[D]` over `keys [N, D]`: (`[E]`, weights `[N]`)."""
    weights = masked_softmax(keys @ query, mask)
    return weights @ values, weights


def mix32(x: jax.Array) -> jax.Array:
    """`lowbias32` (C. Wellons' hash prospector): a uint32 bijection with full avalanche."""
    x = x ^ (x >> 16)
    x = x * jnp.uint32(0x7FEB352D)
    x = x ^ (x >> 15)
    x = x * jnp.uint32(0x846CA68B)
    return x ^ (x >> 16)


def hash_bits(key: jax.Array, shape: tuple[int, ...]) -> jax.Array:
    """Pseudo-random uint32 words of `shape`: a keyed hash of each element's flat index.

    The key's first and last data words `k_0, k_1` (`jax.random.key_data`; the keys a
    caller passes are fresh `split` outputs, so uniformly random) key two rounds of
    `mix32` over the index, `mix(mix(i ^ k_0) + k_1)`: a counter-based generator like
    `jax.random.bits` itself (a pure function of the key, under `vmap` and `jit`), with a
    fifth of threefry's arithmetic and fused into its consumer. On CPU, threefry was the largest
    non-matmul cost of an IL update at EnvDrop's sizes (6.5 M dropout draws a step).
    """
    data = jax.random.key_data(key).reshape(-1).astype(jnp.uint32)
    index = jnp.arange(math.prod(shape), dtype=jnp.uint32).reshape(shape)
    return mix32(mix32(index ^ data[0]) + data[-1])


def byte_dropout(key: jax.Array, x: jax.Array, rate: float) -> jax.Array:
    """Inverted dropout whose keep mask compares one random byte per element with the rate.

    The byte is the top one of the element's `hash_bits` word, so the rate is quantised
    to a multiple of 1/256 (0.3 becomes 77/256 = 0.3008, and the kept values are scaled by the
    exact `256 / (256 - 77)`).
    """
    threshold = round(rate * 256)
    if threshold == 0:
        return x
    keep = (hash_bits(key, x.shape) >> 24) >= threshold
    return jnp.where(keep, x * (256 / (256 - threshold)), 0).astype(x.dtype)


def dropout(x: jax.Array, rate: float, key: jax.Array | None) -> jax.Array:
    """`byte_dropout` at `rate`, or `x` itself without a key (evaluation) or at rate 0.

    Every dropout of the follower and the speaker is this one: the hash draws a fifth of the
    integer arithmetic of `nnx.Dropout`'s threefry bits and fuses into the op that consumes the
    mask, which on a CPU was a tenth of an update's op time.
    """
    if key is None or rate == 0.0:
        return x
    return byte_dropout(key, x, rate)


def drop_visual(features: jax.Array, angle_size: int, rate: float, key: jax.Array | None):
    """Feature dropout at `rate` on the visual channels `[..., :F]` only (EnvDrop), the trailing
    `angle_size` angle channels untouched; none when `key` is None (evaluation)."""
    if key is None or rate == 0.0:
        return features
    return jnp.concatenate(split_visual(features, angle_size, rate, key), axis=-1)


def split_visual(features: jax.Array, angle_size: int, rate: float, key: jax.Array | None):
    """`(visual [..., F] with feature dropout, angles [..., A])`, never concatenated back (the
    EnvDrop-style scoring reads the two through `raw_scores`); no dropout when `key` is None."""
    split = features.shape[-1] - angle_size
    visual, angles = features[..., :split], features[..., split:]
    return dropout(visual, rate, key), angles


def raw_scores(query: jax.Array, visual: jax.Array, angles: jax.Array) -> jax.Array:
    """`[visual, angles] @ query` for `query [F + A]`, one dot per channel group.

    The EnvDrop-style attention and action scoring read the raw features through this, so the
    dropped-out `[N, F + A]` features are never materialised as one array (a copy of a
    `[B, 36, F + A]` float32 tensor per step, kept again for the backward pass).
    """
    split = visual.shape[-1]
    return visual @ query[:split] + angles @ query[split:]
