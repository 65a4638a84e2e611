"""The speaker's NNX modules: a bidirectional LSTM over a path's action features and an LSTM
decoder with attention over them that writes the instruction (Fried et al., NeurIPS 2018;
Tan et al., NAACL 2019). Unbatched, like the follower's modules; `lrxr.speaker.functional`
vmaps them."""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import nnx, struct

from lrxr.policy.kernels import attend, dropout
from lrxr.policy.modules import bidirectional_lstm
from lrxr.speaker.config import SpeakerConfig

__all__ = ["DecoderCarry", "InstructionDecoder", "PathEncoder", "Speaker", "SpeakerState"]


@struct.dataclass
class DecoderCarry:
    """The decoder's recurrent state between tokens (unbatched)."""

    hidden: jax.Array  # [H] LSTM h_{t-1}
    cell: jax.Array  # [H] LSTM c_{t-1}
    attentional: jax.Array  # [H] the last output tanh(W [h; ctx]), fed back (input feeding)


@struct.dataclass
class SpeakerState:
    """An encoded path and the decoder's carry."""

    context: jax.Array  # [S, H] encoder outputs, zeros at padded steps
    context_mask: jax.Array  # [S] bool, True at the path's moves
    carry: DecoderCarry


class PathEncoder(nnx.Module):
    """Dropout -> bidirectional LSTM over the path's action features `[S, F + A]`."""

    def __init__(self, config: SpeakerConfig, *, rngs: nnx.Rngs):
        dtype = config.compute_dtype
        half = config.hidden // 2
        self.config = config
        self.forward_cell = nnx.OptimizedLSTMCell(config.feature_size, half, dtype=dtype, rngs=rngs)
        self.backward_cell = nnx.OptimizedLSTMCell(
            config.feature_size, half, dtype=dtype, rngs=rngs
        )
        self.bridge = nnx.Linear(config.hidden, config.hidden, dtype=dtype, rngs=rngs)

    def _drop(self, x, key):
        return dropout(x, self.config.dropout, key)

    def __call__(
        self, features: jax.Array, mask: jax.Array, *, deterministic: bool, key=None
    ) -> SpeakerState:
        """Encodes `features [S, F + A]` whose `mask [S]` rows are the path's moves."""
        config = self.config
        if features.ndim != 2 or features.shape[-1] != config.feature_size:
            raise ValueError(
                f"features must be [S, {config.feature_size}] (unbatched; vmap for a batch), "
                f"got shape {features.shape}"
            )
        key_input, key_context = (None, None) if deterministic else jax.random.split(key)
        inputs = jnp.where(mask[:, None], features, 0.0).astype(config.compute_dtype)
        inputs = self._drop(inputs, key_input)
        context, (h_forward, c_forward), (h_backward, c_backward) = bidirectional_lstm(
            self.forward_cell, self.backward_cell, inputs, mask
        )
        context = self._drop(context, key_context)
        context = jnp.where(mask[:, None], context, 0.0)
        hidden = jnp.tanh(self.bridge(jnp.concatenate([h_forward, h_backward])))
        carry = DecoderCarry(
            hidden=hidden.astype(jnp.float32),
            cell=jnp.concatenate([c_forward, c_backward]).astype(jnp.float32),
            attentional=jnp.zeros((config.hidden,), jnp.float32),
        )
        return SpeakerState(context=context.astype(jnp.float32), context_mask=mask, carry=carry)


class InstructionDecoder(nnx.Module):
    """One token step: `h_t = LSTM([E y_{t-1}; o_{t-1}])`, `ctx_t = attn(W_q h_t, context)`,
    `o_t = tanh(W_o [h_t; ctx_t])` (Luong et al. 2015's input feeding), logits `W_v o_t`."""

    def __init__(self, config: SpeakerConfig, *, rngs: nnx.Rngs):
        dtype = config.compute_dtype
        hidden = config.hidden
        self.config = config
        self.embedding = nnx.Embed(config.vocab_size, config.word_dim, dtype=dtype, rngs=rngs)
        self.cell = nnx.OptimizedLSTMCell(config.word_dim + hidden, hidden, dtype=dtype, rngs=rngs)
        self.query = nnx.Linear(hidden, hidden, dtype=dtype, rngs=rngs)
        self.combine = nnx.Linear(2 * hidden, hidden, dtype=dtype, rngs=rngs)
        self.vocabulary = nnx.Linear(hidden, config.vocab_size, dtype=dtype, rngs=rngs)

    def _drop(self, x, key):
        return dropout(x, self.config.dropout, key)

    def __call__(
        self, state: SpeakerState, token: jax.Array, *, deterministic: bool, key=None
    ) -> tuple[DecoderCarry, jax.Array]:
        """Reads `token []` (the previous word, BOS first) -> `(carry, o_t [H])`; the caller
        projects `o_t` with `logits` (after the scan in teacher forcing: one matmul)."""
        dtype = self.config.compute_dtype
        key_embedding, key_output = (None, None) if deterministic else jax.random.split(key)
        carry = state.carry
        table = self.embedding.embedding[...]
        embedded = jnp.take(table, token, axis=0, mode="clip").astype(dtype)
        embedded = self._drop(embedded, key_embedding)
        lstm_input = jnp.concatenate([embedded, carry.attentional.astype(dtype)])
        (c_t, h_t), _ = self.cell(
            (carry.cell.astype(dtype), carry.hidden.astype(dtype)), lstm_input
        )
        context = state.context.astype(dtype)
        attended, _ = attend(self.query(h_t), context, context, state.context_mask)
        output = jnp.tanh(self.combine(jnp.concatenate([h_t, attended])))
        carry = DecoderCarry(
            hidden=h_t.astype(jnp.float32),
            cell=c_t.astype(jnp.float32),
            attentional=output.astype(jnp.float32),
        )
        output = self._drop(output, key_output)
        return carry, output.astype(jnp.float32)

    def logits(self, output: jax.Array) -> jax.Array:
        """`[..., H]` attentional outputs -> `[..., V]` float32 word logits."""
        return self.vocabulary(output.astype(self.config.compute_dtype)).astype(jnp.float32)


class Speaker(nnx.Module):
    """The whole speaker: `PathEncoder` + `InstructionDecoder`."""

    def __init__(self, config: SpeakerConfig, *, rngs: nnx.Rngs):
        self.config = config
        self.encoder = PathEncoder(config, rngs=rngs)
        self.decoder = InstructionDecoder(config, rngs=rngs)

    def start(self, features, mask, *, deterministic: bool, key=None) -> SpeakerState:
        return self.encoder(features, mask, deterministic=deterministic, key=key)

    def step(self, state: SpeakerState, token, *, deterministic: bool, key=None):
        carry, output = self.decoder(state, token, deterministic=deterministic, key=key)
        return state.replace(carry=carry), output
