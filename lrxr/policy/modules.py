"""The follower's NNX modules: instruction encoder, visual MLP, co-grounding decoder, `Follower`.

The architecture and its departures from BabyWalk are described in `lrxr.policy`.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
from flax import nnx, struct

from lrxr.policy.config import WALKED_SCALE, PolicyConfig
from lrxr.policy.kernels import (
    attend,
    drop_visual,
    dropout,
    masked_softmax,
    positional_encoding,
    raw_scores,
    split_visual,
)

__all__ = [
    "CoGroundingDecoder",
    "Follower",
    "InstructionEncoder",
    "PolicyState",
    "StepOutput",
    "VisualMLP",
    "bidirectional_lstm",
]


@struct.dataclass
class PolicyState:
    """Per-episode decoder state (unbatched; `vmap` for a batch)."""

    context: jax.Array  # [T, H] encoder outputs, zeros at padding
    context_mask: jax.Array  # [T] bool, True at the instruction's tokens
    hidden: jax.Array  # [H] LSTM h_{t-1}
    cell: jax.Array  # [H] LSTM c_{t-1}
    previous_feature: jax.Array  # [P] feature of the last committed action (its A angle
    #                              channels with action_embedding), zeros at first
    progress: jax.Array | None = None  # [] float32, the progress monitor's estimate of the
    #                                    last step (0 at first); None without a monitor


class StepOutput(NamedTuple):
    """What one decoder step computes (`act` keeps the carry and logits)."""

    hidden: jax.Array  # [H]
    cell: jax.Array  # [H]
    logits: jax.Array  # [K + 1] float32, -inf at masked candidates
    text_attention: jax.Array  # [T] weights over the instruction tokens
    visual_attention: jax.Array  # [V] weights over the panorama views
    progress: jax.Array | None = None  # [] float32 in [-1, 1] with a progress monitor


def bidirectional_lstm(forward_cell, backward_cell, inputs: jax.Array, mask: jax.Array):
    """Runs two LSTM cells over the valid prefix of `inputs [T, D]` (`mask [T]` bool), forward
    and backward, as two `lax.scan`s.

    Padded steps leave the carry as it was, so the backward pass starts from zeros at the last
    valid step and the forward one stops there: each direction's final state is the one at the
    true sequence end, never at the padding. The follower's instruction encoder and the
    speaker's path encoder (`lrxr.speaker`) share it.

    Returns:
        `(outputs [T, 2 H'], (h_fwd, c_fwd), (h_bwd, c_bwd))` with `H'` the cells' size and
        outputs zero at padded steps.
    """

    def run(cell, reverse):
        zeros = jnp.zeros((cell.hidden_features,), inputs.dtype)

        def body(carry, step):
            x_t, valid_t = step
            new_carry, h_t = cell(carry, x_t)
            carry = jax.tree.map(lambda new, old: jnp.where(valid_t, new, old), new_carry, carry)
            return carry, jnp.where(valid_t, h_t, 0.0)

        return jax.lax.scan(body, (zeros, zeros), (inputs, mask), reverse=reverse)

    (c_forward, h_forward), out_forward = run(forward_cell, reverse=False)
    (c_backward, h_backward), out_backward = run(backward_cell, reverse=True)
    outputs = jnp.concatenate([out_forward, out_backward], axis=-1)
    return outputs, (h_forward, c_forward), (h_backward, c_backward)


class InstructionEncoder(nnx.Module):
    """Word embeddings -> bidirectional LSTM over one padded instruction (RCM / EnvDrop)."""

    def __init__(self, config: PolicyConfig, *, rngs: nnx.Rngs):
        dtype = config.compute_dtype
        half = config.hidden // 2
        self.config = config
        self.embedding = nnx.Embed(config.vocab_size, config.word_dim, dtype=dtype, rngs=rngs)
        self.forward_cell = nnx.OptimizedLSTMCell(config.word_dim, half, dtype=dtype, rngs=rngs)
        self.backward_cell = nnx.OptimizedLSTMCell(config.word_dim, half, dtype=dtype, rngs=rngs)
        self.bridge = nnx.Linear(config.hidden, config.hidden, dtype=dtype, rngs=rngs)

    def __call__(
        self,
        tokens: jax.Array,
        length: jax.Array,
        *,
        deterministic: bool,
        key: jax.Array | None = None,
    ):
        """Encodes `tokens [T]` whose first `length` entries are the instruction.

        Returns:
            `(context [T, H], mask [T] bool, (h_0 [H], c_0 [H]))`; context rows past `length`
            are zeros, and each direction's final state is the one at the true sequence end.
        """
        if tokens.ndim != 1:
            raise ValueError(
                f"tokens must be [T] (unbatched; vmap for a batch), got shape {tokens.shape}"
            )
        key_embedding, key_context = (None, None) if deterministic else jax.random.split(key)
        num_tokens = tokens.shape[0]
        mask = jnp.arange(num_tokens) < length  # [T]
        table = self.embedding.embedding[...]
        if self.config.freeze_embeddings:
            table = jax.lax.stop_gradient(table)
        # Clipped ids and zeroed padding keep garbage (or PAD = -1) tokens from reaching the
        # LSTM, where a NaN would poison the gradient even behind the mask.
        embedded = jnp.take(table, tokens, axis=0, mode="clip")
        embedded = jnp.where(mask[:, None], embedded, 0.0).astype(self.config.compute_dtype)
        embedded = dropout(embedded, self.config.dropout, key_embedding)

        context, (h_forward, c_forward), (h_backward, c_backward) = bidirectional_lstm(
            self.forward_cell, self.backward_cell, embedded, mask
        )  # [T, H]
        context = dropout(context, self.config.dropout, key_context)
        context = jnp.where(mask[:, None], context, 0.0)
        hidden = jnp.tanh(self.bridge(jnp.concatenate([h_forward, h_backward])))
        cell = jnp.concatenate([c_forward, c_backward])
        return context, mask, (hidden, cell)


class VisualMLP(nnx.Module):
    """`g`: LayerNorm -> Linear(F, D_v) -> LayerNorm -> Dropout -> ReLU (BabyWalk, BN -> LN)."""

    def __init__(self, config: PolicyConfig, *, rngs: nnx.Rngs):
        dtype = config.compute_dtype
        self.input_norm = nnx.LayerNorm(config.feature_size, dtype=dtype, rngs=rngs)
        self.linear = nnx.Linear(config.feature_size, config.visual_hidden, dtype=dtype, rngs=rngs)
        self.output_norm = nnx.LayerNorm(config.visual_hidden, dtype=dtype, rngs=rngs)
        self.rate = config.dropout

    def __call__(
        self, features: jax.Array, *, deterministic: bool, key: jax.Array | None = None
    ) -> jax.Array:
        hidden = self.output_norm(self.linear(self.input_norm(features)))
        hidden = dropout(hidden, self.rate, None if deterministic else key)
        return jax.nn.relu(hidden)


class CoGroundingDecoder(nnx.Module):
    """One co-grounding decoder step (BabyWalk's `CogroundDecoderLSTM`, panoramic vision)."""

    def __init__(self, config: PolicyConfig, *, rngs: nnx.Rngs):
        dtype = config.compute_dtype
        hidden, features = config.hidden, config.feature_size
        self.config = config
        self.text_query = nnx.Linear(hidden, hidden, dtype=dtype, rngs=rngs)
        visual_keys = config.visual_hidden if config.project_panorama else features
        self.visual_query = nnx.Linear(hidden, visual_keys, dtype=dtype, rngs=rngs)
        uses_g = config.project_panorama or config.project_candidates
        self.visual_mlp = VisualMLP(config, rngs=rngs) if uses_g else None
        previous = config.action_embedding or features
        self.action_embedding = (
            nnx.Linear(config.angle_size, config.action_embedding, dtype=dtype, rngs=rngs)
            if config.action_embedding
            else None
        )
        walked = 1 if config.walked_input else 0
        self.cell = nnx.OptimizedLSTMCell(
            hidden + features + previous + walked, hidden, dtype=dtype, rngs=rngs
        )
        action_keys = config.visual_hidden if config.project_candidates else features
        self.action_query = nnx.Linear(2 * hidden, action_keys, dtype=dtype, rngs=rngs)
        self.stop_feature = nnx.Param(jax.random.normal(rngs.params(), (features,)))
        # Made last, so the other parameters are initialised as without it.
        self.progress_head = (
            nnx.Linear(hidden, 1, dtype=dtype, rngs=rngs) if config.progress_monitor else None
        )

    def candidate_table(self, candidate_features: jax.Array) -> jax.Array:
        """`[K + 1, F + A]` candidate features with the STOP row (slot K) the learned feature."""
        features = candidate_features.astype(self.config.compute_dtype)
        return features.at[-1].set(self.stop_feature[...].astype(features.dtype))

    def __call__(
        self, state: PolicyState, observation, *, deterministic: bool, key: jax.Array | None = None
    ) -> StepOutput:
        """Runs one step from `state` on `observation` (see the module docstring)."""
        config = self.config
        dtype = config.compute_dtype
        candidates = observation.candidate_features
        panorama = observation.panorama
        if candidates.ndim != 2 or candidates.shape[-1] != config.feature_size:
            raise ValueError(
                f"candidate_features must be [K + 1, {config.feature_size}], got {candidates.shape}"
            )
        if panorama.ndim != 2 or panorama.shape[-1] != config.feature_size:
            raise ValueError(f"panorama must be [V, {config.feature_size}], got {panorama.shape}")
        if observation.candidate_mask.shape != candidates.shape[:1]:
            raise ValueError(
                f"candidate_mask must be [{candidates.shape[0]}], got "
                f"{observation.candidate_mask.shape}"
            )
        key_action = None
        if not deterministic and config.action_embedding:
            key, key_action = jax.random.split(key)
        keys = (None,) * 5 if deterministic else jax.random.split(key, 5)
        key_panorama, key_candidates, key_g_panorama, key_g_candidates, key_hidden = keys

        h_tm1 = state.hidden.astype(dtype)
        c_tm1 = state.cell.astype(dtype)
        context = state.context.astype(dtype)
        text_keys = context + positional_encoding(*context.shape).astype(dtype)
        text, text_weights = attend(self.text_query(h_tm1), text_keys, context, state.context_mask)

        # Feature dropout on the raw visual channels only (EnvDrop), whole or split from the
        # angle channels (the EnvDrop-style scoring never joins the two again).
        visual_dropout = (config.angle_size, config.feature_dropout)

        visual_query = self.visual_query(h_tm1)
        if config.project_panorama:
            panorama = panorama.astype(dtype)
            panorama = drop_visual(panorama, *visual_dropout, key_panorama)
            panorama_keys = self.visual_mlp(
                panorama, deterministic=deterministic, key=key_g_panorama
            )  # [V, D_v]
            vision, visual_weights = attend(visual_query, panorama_keys, panorama, None)
        else:  # keys are the raw [V, F + A] views
            panorama = panorama.astype(dtype)
            visual, angles = split_visual(panorama, *visual_dropout, key_panorama)
            visual_weights = masked_softmax(raw_scores(visual_query, visual, angles), None)
            vision = jnp.concatenate([visual_weights @ visual, visual_weights @ angles])

        previous = state.previous_feature.astype(dtype)
        if self.action_embedding is not None:
            previous = jnp.tanh(self.action_embedding(previous))  # [E]
            previous = dropout(previous, config.dropout, key_action)
        inputs = [text, vision, previous]
        if config.walked_input:
            inputs.append((observation.walked / WALKED_SCALE).astype(dtype)[None])
        lstm_input = jnp.concatenate(inputs)
        (c_t, h_t), _ = self.cell((c_tm1, h_tm1), lstm_input)
        progress = None
        if self.progress_head is not None:  # on the undropped state (the carry's)
            progress = jnp.tanh(self.progress_head(h_t)[0]).astype(jnp.float32)

        h_t_dropped = dropout(h_t, config.dropout, key_hidden)
        selector = self.action_query(jnp.concatenate([text, h_t_dropped]))  # [D_v] or [F + A]
        if config.project_candidates:
            table = self.candidate_table(candidates)
            table = drop_visual(table, *visual_dropout, key_candidates)
            candidate_keys = self.visual_mlp(
                table, deterministic=deterministic, key=key_g_candidates
            )  # [K + 1, D_v]
            scores = candidate_keys @ selector
        else:  # keys are the raw [K + 1, F + A] candidates; STOP's row apart, so the gradient
            # into the learned STOP feature is one [F + A] row, not a [K + 1, F + A] table.
            key_stop = None if deterministic else jax.random.fold_in(key_candidates, 1)
            moves = candidates[:-1].astype(dtype)
            moves = split_visual(moves, *visual_dropout, key_candidates)
            stop = self.stop_feature[...].astype(dtype)
            stop = split_visual(stop, *visual_dropout, key_stop)
            scores = jnp.concatenate(
                [raw_scores(selector, *moves), raw_scores(selector, *stop)[None]]
            )
        scores = scores.astype(jnp.float32)
        if config.scale_logits:
            scores = scores * selector.shape[-1] ** -0.5
        valid = observation.candidate_mask.astype(bool).at[-1].set(True)  # STOP is always valid
        logits = jnp.where(valid, scores, -jnp.inf)
        return StepOutput(
            hidden=h_t.astype(jnp.float32),
            cell=c_t.astype(jnp.float32),
            logits=logits,
            text_attention=text_weights.astype(jnp.float32),
            visual_attention=visual_weights.astype(jnp.float32),
            progress=progress,
        )


class Follower(nnx.Module):
    """The whole agent: `InstructionEncoder` + `CoGroundingDecoder`."""

    def __init__(self, config: PolicyConfig, *, rngs: nnx.Rngs):
        self.config = config
        self.encoder = InstructionEncoder(config, rngs=rngs)
        self.decoder = CoGroundingDecoder(config, rngs=rngs)

    def start(
        self,
        tokens: jax.Array,
        length: jax.Array,
        *,
        deterministic: bool,
        key: jax.Array | None = None,
    ) -> PolicyState:
        """Encodes an instruction into the initial `PolicyState`."""
        context, mask, (hidden, cell) = self.encoder(
            tokens, length, deterministic=deterministic, key=key
        )
        return PolicyState(
            context=context.astype(jnp.float32),
            context_mask=mask,
            hidden=hidden.astype(jnp.float32),
            cell=cell.astype(jnp.float32),
            previous_feature=jnp.zeros((self.config.previous_action_size,), jnp.float32),
            progress=jnp.zeros((), jnp.float32) if self.config.progress_monitor else None,
        )

    def step(
        self, state: PolicyState, observation, *, deterministic: bool, key: jax.Array | None = None
    ) -> StepOutput:
        return self.decoder(state, observation, deterministic=deterministic, key=key)

    def commit(self, state: PolicyState, observation, action: jax.Array) -> PolicyState:
        """Records the chosen `action` slot: its candidate feature becomes `a_{t-1}`.

        With `action_embedding` only its `A` angle channels are kept (all the LSTM reads).
        """
        table = self.decoder.candidate_table(observation.candidate_features)
        chosen = table[action, -self.config.previous_action_size :]
        return state.replace(previous_feature=chosen.astype(jnp.float32))
