"""The paper's navigation agent: an RCM-style co-grounding encoder-decoder, in Flax NNX.

Landmark-RxR (He et al., NeurIPS 2021) trains the BabyWalk follower (Zhu et al., ACL 2020), an
RCM-style (Wang et al., CVPR 2019) encoder-decoder with co-grounding attention (Ma et al., ICLR
2019):

* Encoder (:class:`InstructionEncoder`): word embeddings (300-d, optionally GloVe) -> a
  bidirectional LSTM with ``hidden / 2`` units per direction -> the context ``x_{1..T}`` ``[T, H]``
  and the decoder's initial state ``h_0 = tanh(W [h_fwd; h_bwd])``, ``c_0 = [c_fwd; c_bwd]``. The
  backward direction starts at each instruction's true last token, never at the padding.
* Decoder step (:class:`CoGroundingDecoder`), given ``h_{t-1}``:
  ``x~_t = sum_j softmax_j((x_j + PE_j) . W_x h_{t-1}) x_j`` (textual attention, sinusoidal
  positional encoding on the keys only), ``v~_t = sum_v softmax_v(g(I_v) . W_v h_{t-1}) I_v``
  (visual attention over the 36 views, keys projected by the MLP ``g``),
  ``h_t, c_t = LSTM([x~_t; v~_t; a_{t-1}], (h_{t-1}, c_{t-1}))`` with ``a_{t-1}`` the feature of
  the previous action (zeros at the first step), and action logits
  ``l_{t,k} = g(u_k) . W_a [x~_t; h_t]`` over the candidates ``u_k``, where STOP's ``u_K`` is a
  learned feature vector. Masked candidates get ``-inf``. ``PolicyConfig.project_panorama`` and
  ``project_candidates`` (both True here) switch either attention to the cheaper EnvDrop form
  that dots a query projected to ``F + A`` with the raw features, skipping ``g``, and
  ``PolicyConfig.action_embedding = E`` (0 here) feeds the LSTM EnvDrop's previous-action input
  instead of ``a_{t-1}``: ``tanh(W_e a^angle_{t-1})``, an ``E``-d embedding of its angle channels.

Departures from the PyTorch original: ``g`` normalises with LayerNorm where BabyWalk uses
BatchNorm1d (the policy is an unbatched pure function that callers ``vmap``, so it has no batch
statistics); the bidirectional encoder is the RCM / EnvDrop one (BabyWalk's own is one-way); and
the visual attention looks at the 36-view panorama (BabyWalk's co-grounding decoder looks at the
navigable candidates only).

Dropout (``PolicyConfig.dropout``, 0.5 as in BabyWalk / EnvDrop) acts in train mode on the word
embeddings, on the context, inside ``g``, on the previous-action embedding (if any) and on
``h_t`` before the action scorer (the recurrent carry keeps the undropped ``h_t``);
``feature_dropout`` (0 here, 0.3 in EnvDrop) drops channels of the raw visual features, never the
trailing angle features, with masks from a keyed integer hash (:func:`byte_dropout`).

Functional interface (``docs/architecture.md``, evaluation and training use it): build with
``graphdef, params = init_policy(key, config)`` (``nnx.split`` once) and
``policy = make_policy(graphdef, train=...)``; every function re-merges the module from the
explicit ``params`` inside the caller's ``jit`` / ``vmap`` / ``lax.scan``. All are unbatched:

* ``policy.start(params, tokens [T] int32, length [] int32, key=None) -> PolicyState`` encodes an
  instruction (re-initialization calls it again with the suffix instruction). In train mode the
  key (embedding / context dropout) is required.
* ``policy.act(params, state, observation, key) -> (state, logits [K + 1])`` runs one decoder step;
  the returned state holds the new LSTM carry. In eval mode the key is unused (may be None).
* ``policy.update(params, state, observation, action [] int32) -> state`` records the action the
  caller chose (greedy, sampled or teacher) from the logits of *that same* observation: it sets
  ``state.previous_feature`` to that candidate's feature (the learned STOP feature for slot K;
  only its angle channels with ``action_embedding``), which the next ``act`` feeds to the LSTM.
  A rollout step is therefore::

      state, logits = policy.act(params, state, obs, key_act)
      action = choose(logits)
      state = policy.update(params, state, obs, action)

  ``Policy`` is the shared :class:`lrxr.rollout.Policy` (``update`` defaults to the identity for
  policies without action memory); ``lrxr.rollout.rollout`` already runs exactly this loop.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
from flax import nnx, struct

from lrxr.rollout import Policy

__all__ = [
    "CoGroundingDecoder",
    "Follower",
    "InstructionEncoder",
    "Policy",
    "PolicyConfig",
    "PolicyState",
    "StepOutput",
    "count_parameters",
    "init_policy",
    "make_policy",
    "byte_dropout",
    "hash_bits",
    "masked_softmax",
    "positional_encoding",
]


# ----------------------------------------------------------------------------------------------
# Configuration and state
# ----------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True, kw_only=True)
class PolicyConfig:
    """Sizes and regularisation of the follower; defaults are the paper's (BabyWalk) model.

    Attributes:
        vocab_size: number of token ids (``lrxr.data.vocab``; id 0 is padding).
        word_dim: word-embedding size (300, GloVe).
        hidden: LSTM hidden size ``H`` of the decoder and of the context (``H / 2`` per encoder
            direction, so it must be even).
        visual_hidden: size the visual MLP ``g`` projects view and candidate features to.
        feature_size: per-view feature size ``F + A`` (2048 ResNet + 128 angle features).
        angle_size: trailing angle channels ``A`` of each feature, spared by ``feature_dropout``.
        dropout: dropout rate on embeddings, context, inside ``g`` and on ``h_t`` (train mode).
        feature_dropout: dropout rate on the raw visual channels (EnvDrop uses 0.3).
        freeze_embeddings: stop gradients into the word embeddings (BabyWalk freezes GloVe).
        project_panorama: keys of the visual attention are ``g(I_v)`` (True, BabyWalk); False
            compares a query projected to ``F + A`` with the raw view features (EnvDrop-style),
            skipping ``g`` on the 36 views, which dominates a step's cost at the default sizes
            (``2 V (F + A) D_v`` FLOPs, about 160 M per episode-step).
        project_candidates: action logits are ``g(u_k) . W_a [x~_t; h_t]`` (True, BabyWalk);
            False scores EnvDrop-style (Tan et al., NAACL 2019): ``u_k . W_a [x~_t; h_t]`` with
            ``W_a`` projecting the query to ``F + A`` and the raw candidate features ``u_k``
            (STOP's learned feature lives in that raw space), so ``g`` never sees the
            candidates. With both ``project_*`` flags False the model has no ``g`` at all.
        action_embedding: what the LSTM reads of the previous action. 0 (BabyWalk): its whole
            ``F + A`` feature ``a_{t-1}``. ``E > 0`` (R2R-EnvDrop's ``AttnDecoderLSTM``, E = 64):
            ``tanh(W_e a^angle_{t-1})`` ``[E]`` of its ``A`` angle channels only, dropped out
            like the other hidden activations. This shrinks the LSTM input from
            ``H + 2 (F + A)`` to ``H + F + A + E`` (the largest matrix of a step at the
            default sizes).
        dtype: compute dtype name (``"float32"``, ``"bfloat16"``); parameters stay float32 and
            logits are float32.
    """

    vocab_size: int
    word_dim: int = 300
    hidden: int = 512
    visual_hidden: int = 1024
    feature_size: int = 2048 + 128
    angle_size: int = 128
    dropout: float = 0.5
    feature_dropout: float = 0.0
    freeze_embeddings: bool = False
    project_panorama: bool = True
    project_candidates: bool = True
    action_embedding: int = 0
    dtype: str = "float32"

    def __post_init__(self):
        for name in ("vocab_size", "word_dim", "hidden", "visual_hidden", "feature_size"):
            value = getattr(self, name)
            if not isinstance(value, int) or value <= 0:
                raise ValueError(f"PolicyConfig.{name} must be a positive int, got {value!r}")
        if not isinstance(self.action_embedding, int) or self.action_embedding < 0:
            raise ValueError(f"PolicyConfig.action_embedding must be an int >= 0, got "
                             f"{self.action_embedding!r}")
        if self.hidden % 2:
            raise ValueError(f"PolicyConfig.hidden must be even (two encoder directions), "
                             f"got {self.hidden}")
        if not 0 <= self.angle_size < self.feature_size:
            raise ValueError(f"PolicyConfig.angle_size must be in [0, feature_size), got "
                             f"{self.angle_size} with feature_size {self.feature_size}")
        if self.action_embedding and not self.angle_size:
            raise ValueError("PolicyConfig.action_embedding embeds the angle channels, so it "
                             "needs angle_size > 0")
        for name in ("dropout", "feature_dropout"):
            rate = getattr(self, name)
            if not 0.0 <= rate < 1.0:
                raise ValueError(f"PolicyConfig.{name} must be in [0, 1), got {rate!r}")
        try:
            dtype = jnp.dtype(self.dtype)
        except TypeError as error:
            raise ValueError(f"PolicyConfig.dtype {self.dtype!r} is not a dtype") from error
        if not jnp.issubdtype(dtype, jnp.floating):
            raise ValueError(f"PolicyConfig.dtype must be a float dtype, got {self.dtype!r}")

    @classmethod
    def small(cls, *, vocab_size: int = 64, feature_size: int = 24, angle_size: int = 8,
              **overrides: Any) -> PolicyConfig:
        """A tiny model for CPU quick-starts and tests (same architecture, small sizes)."""
        sizes = dict(word_dim=16, hidden=32, visual_hidden=32)
        sizes.update(overrides)
        return cls(vocab_size=vocab_size, feature_size=feature_size, angle_size=angle_size,
                   **sizes)

    @property
    def compute_dtype(self) -> jnp.dtype:
        return jnp.dtype(self.dtype)

    @property
    def previous_action_size(self) -> int:
        """Size ``P`` of ``PolicyState.previous_feature``: ``F + A``, or ``A`` when embedded."""
        return self.angle_size if self.action_embedding else self.feature_size


@struct.dataclass
class PolicyState:
    """Per-episode decoder state (unbatched; ``vmap`` for a batch)."""

    context: jax.Array           # [T, H] encoder outputs, zeros at padding
    context_mask: jax.Array      # [T] bool, True at the instruction's tokens
    hidden: jax.Array            # [H] LSTM h_{t-1}
    cell: jax.Array              # [H] LSTM c_{t-1}
    previous_feature: jax.Array  # [P] feature of the last committed action (its A angle
    #                              channels with action_embedding), zeros at first


class StepOutput(NamedTuple):
    """What one decoder step computes (``act`` keeps the carry and logits)."""

    hidden: jax.Array             # [H]
    cell: jax.Array               # [H]
    logits: jax.Array             # [K + 1] float32, -inf at masked candidates
    text_attention: jax.Array     # [T] weights over the instruction tokens
    visual_attention: jax.Array   # [V] weights over the panorama views


# ----------------------------------------------------------------------------------------------
# Kernels
# ----------------------------------------------------------------------------------------------


def positional_encoding(length: int, dim: int) -> jax.Array:
    """Sinusoidal positional encoding (Vaswani et al., 2017, Sec. 3.5), ``[length, dim]`` float32.

    ``PE[t, 2i] = sin(t / 10000^(2i / dim))`` and ``PE[t, 2i + 1] = cos(...)``, as in BabyWalk's
    co-grounding decoder.
    """
    position = jnp.arange(length, dtype=jnp.float32)[:, None]
    rate = jnp.exp(jnp.arange(0, dim, 2, dtype=jnp.float32) * (-math.log(10000.0) / dim))
    angles = position * rate                                   # [length, ceil(dim / 2)]
    encoding = jnp.stack([jnp.sin(angles), jnp.cos(angles)], axis=-1).reshape(length, -1)
    return encoding[:, :dim]


def masked_softmax(scores: jax.Array, mask: jax.Array | None) -> jax.Array:
    """Softmax over the last axis restricted to ``mask``; all-masked rows give zeros, never NaN."""
    if mask is None:
        return jax.nn.softmax(scores, axis=-1)
    lowest = jnp.finfo(scores.dtype).min
    weights = jax.nn.softmax(jnp.where(mask, scores, lowest), axis=-1)
    return jnp.where(mask, weights, 0.0)


def _attend(query: jax.Array, keys: jax.Array, values: jax.Array,
            mask: jax.Array | None) -> tuple[jax.Array, jax.Array]:
    """Dot-product attention of a query ``[D]`` over ``keys [N, D]``: (``[E]``, weights ``[N]``)."""
    weights = masked_softmax(keys @ query, mask)
    return weights @ values, weights


def _mix32(x: jax.Array) -> jax.Array:
    """``lowbias32`` (C. Wellons' hash prospector): a uint32 bijection with full avalanche."""
    x = x ^ (x >> 16)
    x = x * jnp.uint32(0x7FEB352D)
    x = x ^ (x >> 15)
    x = x * jnp.uint32(0x846CA68B)
    return x ^ (x >> 16)


def hash_bits(key: jax.Array, shape: tuple[int, ...]) -> jax.Array:
    """Pseudo-random uint32 words of ``shape``: a keyed hash of each element's flat index.

    The key's first and last data words ``k_0, k_1`` (``jax.random.key_data``; the keys a
    caller passes are fresh ``split`` outputs, so uniformly random) key two rounds of
    :func:`_mix32` over the index, ``mix(mix(i ^ k_0) + k_1)``: a counter-based generator like
    ``jax.random.bits`` itself (a pure function of the key, under ``vmap`` and ``jit``), with a
    fifth of threefry's arithmetic and fused into its consumer. On CPU, threefry was the largest
    non-matmul cost of an IL update at EnvDrop's sizes (6.5 M dropout draws a step).
    """
    data = jax.random.key_data(key).reshape(-1).astype(jnp.uint32)
    index = jnp.arange(math.prod(shape), dtype=jnp.uint32).reshape(shape)
    return _mix32(_mix32(index ^ data[0]) + data[-1])


def byte_dropout(key: jax.Array, x: jax.Array, rate: float) -> jax.Array:
    """Inverted dropout whose keep mask compares one random byte per element with the rate.

    The byte is the top one of the element's :func:`hash_bits` word, so the rate is quantised
    to a multiple of 1/256 (0.3 becomes 77/256 = 0.3008, and the kept values are scaled by the
    exact ``256 / (256 - 77)``).
    """
    threshold = round(rate * 256)
    if threshold == 0:
        return x
    keep = (hash_bits(key, x.shape) >> 24) >= threshold
    return jnp.where(keep, x * (256 / (256 - threshold)), 0).astype(x.dtype)


def _drop_visual(dropout: nnx.Dropout, features: jax.Array, angle_size: int, *,
                 deterministic: bool, key: jax.Array | None) -> jax.Array:
    """Feature dropout on the visual channels ``[..., :F]`` only (EnvDrop), angles untouched."""
    if deterministic or dropout.rate == 0.0:
        return features
    visual, angles = _split_visual(dropout, features, angle_size, deterministic=deterministic,
                                   key=key)
    return jnp.concatenate([visual, angles], axis=-1)


def _split_visual(dropout: nnx.Dropout, features: jax.Array, angle_size: int, *,
                  deterministic: bool, key: jax.Array | None) -> tuple[jax.Array, jax.Array]:
    """``(visual [..., F] with feature dropout, angles [..., A])``, never concatenated back."""
    split = features.shape[-1] - angle_size
    visual, angles = features[..., :split], features[..., split:]
    if not deterministic and dropout.rate > 0.0:
        visual = byte_dropout(key, visual, dropout.rate)
    return visual, angles


def _raw_scores(query: jax.Array, visual: jax.Array, angles: jax.Array) -> jax.Array:
    """``[visual, angles] @ query`` for ``query [F + A]``, one dot per channel group.

    The EnvDrop-style attention and action scoring read the raw features through this, so the
    dropped-out ``[N, F + A]`` features are never materialised as one array (a copy of a
    ``[B, 36, F + A]`` float32 tensor per step, kept again for the backward pass).
    """
    split = visual.shape[-1]
    return visual @ query[:split] + angles @ query[split:]


# ----------------------------------------------------------------------------------------------
# Modules
# ----------------------------------------------------------------------------------------------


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
        self.dropout = nnx.Dropout(config.dropout)

    def __call__(self, tokens: jax.Array, length: jax.Array, *, deterministic: bool,
                 key: jax.Array | None = None):
        """Encodes ``tokens [T]`` whose first ``length`` entries are the instruction.

        Returns:
            ``(context [T, H], mask [T] bool, (h_0 [H], c_0 [H]))``; context rows past ``length``
            are zeros, and each direction's final state is the one at the true sequence end.
        """
        if tokens.ndim != 1:
            raise ValueError(f"tokens must be [T] (unbatched; vmap for a batch), got shape "
                             f"{tokens.shape}")
        key_embedding, key_context = (None, None) if deterministic else jax.random.split(key)
        num_tokens = tokens.shape[0]
        mask = jnp.arange(num_tokens) < length                         # [T]
        table = self.embedding.embedding[...]
        if self.config.freeze_embeddings:
            table = jax.lax.stop_gradient(table)
        # Clipped ids and zeroed padding keep garbage (or PAD = -1) tokens from reaching the
        # LSTM, where a NaN would poison the gradient even behind the mask.
        embedded = jnp.take(table, tokens, axis=0, mode="clip")
        embedded = jnp.where(mask[:, None], embedded, 0.0).astype(self.config.compute_dtype)
        embedded = self.dropout(embedded, deterministic=deterministic, rngs=key_embedding)

        def run(cell, reverse):
            half = self.config.hidden // 2
            zeros = jnp.zeros((half,), embedded.dtype)

            def body(carry, inputs):
                x_t, valid_t = inputs
                new_carry, h_t = cell(carry, x_t)
                # Padded steps leave the carry as it was: the backward pass (reverse=True) thus
                # starts from zeros at token length - 1, the forward one stops there.
                carry = jax.tree.map(lambda new, old: jnp.where(valid_t, new, old),
                                     new_carry, carry)
                return carry, jnp.where(valid_t, h_t, 0.0)

            return jax.lax.scan(body, (zeros, zeros), (embedded, mask), reverse=reverse)

        (c_forward, h_forward), out_forward = run(self.forward_cell, reverse=False)
        (c_backward, h_backward), out_backward = run(self.backward_cell, reverse=True)
        context = jnp.concatenate([out_forward, out_backward], axis=-1)     # [T, H]
        context = self.dropout(context, deterministic=deterministic, rngs=key_context)
        context = jnp.where(mask[:, None], context, 0.0)
        hidden = jnp.tanh(self.bridge(jnp.concatenate([h_forward, h_backward])))
        cell = jnp.concatenate([c_forward, c_backward])
        return context, mask, (hidden, cell)


class VisualMLP(nnx.Module):
    """``g``: LayerNorm -> Linear(F, D_v) -> LayerNorm -> Dropout -> ReLU (BabyWalk, BN -> LN)."""

    def __init__(self, config: PolicyConfig, *, rngs: nnx.Rngs):
        dtype = config.compute_dtype
        self.input_norm = nnx.LayerNorm(config.feature_size, dtype=dtype, rngs=rngs)
        self.linear = nnx.Linear(config.feature_size, config.visual_hidden, dtype=dtype,
                                 rngs=rngs)
        self.output_norm = nnx.LayerNorm(config.visual_hidden, dtype=dtype, rngs=rngs)
        self.dropout = nnx.Dropout(config.dropout)

    def __call__(self, features: jax.Array, *, deterministic: bool,
                 key: jax.Array | None = None) -> jax.Array:
        hidden = self.output_norm(self.linear(self.input_norm(features)))
        hidden = self.dropout(hidden, deterministic=deterministic, rngs=key)
        return jax.nn.relu(hidden)


class CoGroundingDecoder(nnx.Module):
    """One co-grounding decoder step (BabyWalk's ``CogroundDecoderLSTM``, panoramic vision)."""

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
            if config.action_embedding else None)
        self.cell = nnx.OptimizedLSTMCell(hidden + features + previous, hidden, dtype=dtype,
                                          rngs=rngs)
        action_keys = config.visual_hidden if config.project_candidates else features
        self.action_query = nnx.Linear(2 * hidden, action_keys, dtype=dtype, rngs=rngs)
        self.stop_feature = nnx.Param(jax.random.normal(rngs.params(), (features,)))
        self.hidden_dropout = nnx.Dropout(config.dropout)
        self.feature_dropout = nnx.Dropout(config.feature_dropout)

    def candidate_table(self, candidate_features: jax.Array) -> jax.Array:
        """``[K + 1, F + A]`` candidate features with the STOP row (slot K) the learned feature."""
        features = candidate_features.astype(self.config.compute_dtype)
        return features.at[-1].set(self.stop_feature[...].astype(features.dtype))

    def __call__(self, state: PolicyState, observation, *, deterministic: bool,
                 key: jax.Array | None = None) -> StepOutput:
        """Runs one step from ``state`` on ``observation`` (see the module docstring)."""
        config = self.config
        dtype = config.compute_dtype
        candidates = observation.candidate_features
        panorama = observation.panorama
        if candidates.ndim != 2 or candidates.shape[-1] != config.feature_size:
            raise ValueError(f"candidate_features must be [K + 1, {config.feature_size}], got "
                             f"{candidates.shape}")
        if panorama.ndim != 2 or panorama.shape[-1] != config.feature_size:
            raise ValueError(f"panorama must be [V, {config.feature_size}], got {panorama.shape}")
        if observation.candidate_mask.shape != candidates.shape[:1]:
            raise ValueError(f"candidate_mask must be [{candidates.shape[0]}], got "
                             f"{observation.candidate_mask.shape}")
        key_action = None
        if not deterministic and config.action_embedding:
            key, key_action = jax.random.split(key)
        keys = (None,) * 5 if deterministic else jax.random.split(key, 5)
        key_panorama, key_candidates, key_g_panorama, key_g_candidates, key_hidden = keys

        h_tm1 = state.hidden.astype(dtype)
        c_tm1 = state.cell.astype(dtype)
        context = state.context.astype(dtype)
        text_keys = context + positional_encoding(*context.shape).astype(dtype)
        text, text_weights = _attend(self.text_query(h_tm1), text_keys, context,
                                     state.context_mask)

        visual_query = self.visual_query(h_tm1)
        if config.project_panorama:
            panorama = _drop_visual(self.feature_dropout, panorama.astype(dtype),
                                    config.angle_size, deterministic=deterministic,
                                    key=key_panorama)
            panorama_keys = self.visual_mlp(panorama, deterministic=deterministic,
                                            key=key_g_panorama)                   # [V, D_v]
            vision, visual_weights = _attend(visual_query, panorama_keys, panorama, None)
        else:  # keys are the raw [V, F + A] views
            visual, angles = _split_visual(self.feature_dropout, panorama.astype(dtype),
                                           config.angle_size, deterministic=deterministic,
                                           key=key_panorama)
            visual_weights = masked_softmax(_raw_scores(visual_query, visual, angles), None)
            vision = jnp.concatenate([visual_weights @ visual, visual_weights @ angles])

        previous = state.previous_feature.astype(dtype)
        if self.action_embedding is not None:
            previous = jnp.tanh(self.action_embedding(previous))                  # [E]
            previous = self.hidden_dropout(previous, deterministic=deterministic,
                                           rngs=key_action)
        lstm_input = jnp.concatenate([text, vision, previous])
        (c_t, h_t), _ = self.cell((c_tm1, h_tm1), lstm_input)

        h_t_dropped = self.hidden_dropout(h_t, deterministic=deterministic, rngs=key_hidden)
        selector = self.action_query(jnp.concatenate([text, h_t_dropped]))   # [D_v] or [F + A]
        if config.project_candidates:
            table = _drop_visual(self.feature_dropout, self.candidate_table(candidates),
                                 config.angle_size, deterministic=deterministic,
                                 key=key_candidates)
            candidate_keys = self.visual_mlp(table, deterministic=deterministic,
                                             key=key_g_candidates)                # [K + 1, D_v]
            scores = candidate_keys @ selector
        else:  # keys are the raw [K + 1, F + A] candidates; STOP's row apart, so the gradient
            # into the learned STOP feature is one [F + A] row, not a [K + 1, F + A] table.
            key_stop = None if deterministic else jax.random.fold_in(key_candidates, 1)
            moves = _split_visual(self.feature_dropout, candidates[:-1].astype(dtype),
                                  config.angle_size, deterministic=deterministic,
                                  key=key_candidates)
            stop = _split_visual(self.feature_dropout, self.stop_feature[...].astype(dtype),
                                 config.angle_size, deterministic=deterministic, key=key_stop)
            scores = jnp.concatenate([_raw_scores(selector, *moves),
                                      _raw_scores(selector, *stop)[None]])
        scores = scores.astype(jnp.float32)
        valid = observation.candidate_mask.astype(bool).at[-1].set(True)  # STOP is always valid
        logits = jnp.where(valid, scores, -jnp.inf)
        return StepOutput(hidden=h_t.astype(jnp.float32), cell=c_t.astype(jnp.float32),
                          logits=logits, text_attention=text_weights.astype(jnp.float32),
                          visual_attention=visual_weights.astype(jnp.float32))


class Follower(nnx.Module):
    """The whole agent: :class:`InstructionEncoder` + :class:`CoGroundingDecoder`."""

    def __init__(self, config: PolicyConfig, *, rngs: nnx.Rngs):
        self.config = config
        self.encoder = InstructionEncoder(config, rngs=rngs)
        self.decoder = CoGroundingDecoder(config, rngs=rngs)

    def start(self, tokens: jax.Array, length: jax.Array, *, deterministic: bool,
              key: jax.Array | None = None) -> PolicyState:
        """Encodes an instruction into the initial :class:`PolicyState`."""
        context, mask, (hidden, cell) = self.encoder(tokens, length, deterministic=deterministic,
                                                     key=key)
        return PolicyState(context=context.astype(jnp.float32), context_mask=mask,
                           hidden=hidden.astype(jnp.float32), cell=cell.astype(jnp.float32),
                           previous_feature=jnp.zeros((self.config.previous_action_size,),
                                                      jnp.float32))

    def step(self, state: PolicyState, observation, *, deterministic: bool,
             key: jax.Array | None = None) -> StepOutput:
        return self.decoder(state, observation, deterministic=deterministic, key=key)

    def commit(self, state: PolicyState, observation, action: jax.Array) -> PolicyState:
        """Records the chosen ``action`` slot: its candidate feature becomes ``a_{t-1}``.

        With ``action_embedding`` only its ``A`` angle channels are kept (all the LSTM reads).
        """
        table = self.decoder.candidate_table(observation.candidate_features)
        chosen = table[action, -self.config.previous_action_size:]
        return state.replace(previous_feature=chosen.astype(jnp.float32))


# ----------------------------------------------------------------------------------------------
# Functional boundary
# ----------------------------------------------------------------------------------------------


def init_policy(key: jax.Array, config: PolicyConfig, *,
                embeddings: Any | None = None) -> tuple[nnx.GraphDef, nnx.State]:
    """Builds a :class:`Follower` and splits it once into ``(graphdef, params)``.

    Args:
        key: PRNG key for the parameter initialisation.
        config: model sizes.
        embeddings: optional ``[vocab_size, word_dim]`` matrix (e.g. GloVe rows aligned with the
            vocabulary) copied into the word embeddings.

    Returns:
        The static graph definition (for :func:`make_policy`) and the ``nnx.Param`` state, a
        pytree to optimise, checkpoint and pass to ``start`` / ``act`` / ``update``.
    """
    if embeddings is not None:
        matrix = jnp.asarray(embeddings, dtype=jnp.float32)
        expected = (config.vocab_size, config.word_dim)
        if matrix.shape != expected:
            raise ValueError(f"embeddings must have shape {expected} (vocab_size, word_dim), got "
                             f"{matrix.shape}")
        if not bool(jnp.all(jnp.isfinite(matrix))):
            raise ValueError("embeddings contain NaN or inf")

    model = Follower(config, rngs=nnx.Rngs(params=key))
    if embeddings is not None:
        model.encoder.embedding.embedding[...] = matrix
    return nnx.split(model, nnx.Param)


def count_parameters(params: Any) -> int:
    """Number of scalar parameters in a params pytree (works on ``jax.ShapeDtypeStruct`` too)."""
    return sum(math.prod(leaf.shape) for leaf in jax.tree.leaves(params))


@functools.lru_cache(maxsize=64)
def make_policy(graphdef: nnx.GraphDef, *, train: bool) -> Policy:
    """The :class:`Policy` functions of a split :class:`Follower` (see the module docstring).

    Args:
        graphdef: from :func:`init_policy` (static; no arrays are closed over).
        train: dropout on (keys required) or off (deterministic; keys ignored).
    """
    deterministic = not train

    def start(params, tokens, length, key=None) -> PolicyState:
        if train and key is None:
            raise ValueError("a train-mode policy needs start(params, tokens, length, key) for "
                             "encoder dropout; use make_policy(..., train=False) to evaluate")
        model = nnx.merge(graphdef, params)
        return model.start(jnp.asarray(tokens), jnp.asarray(length),
                           deterministic=deterministic, key=key)

    def act(params, policy_state, observation, key=None):
        if train and key is None:
            raise ValueError("a train-mode policy needs a PRNG key in act for dropout")
        model = nnx.merge(graphdef, params)
        out = model.step(policy_state, observation, deterministic=deterministic, key=key)
        return policy_state.replace(hidden=out.hidden, cell=out.cell), out.logits

    def update(params, policy_state, observation, action):
        model = nnx.merge(graphdef, params)
        return model.commit(policy_state, observation, jnp.asarray(action))

    return Policy(start=start, act=act, update=update)
