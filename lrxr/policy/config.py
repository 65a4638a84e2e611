"""`PolicyConfig`: the sizes and regularisation of the follower (`lrxr.policy`)."""

from __future__ import annotations

import dataclasses
from typing import Any

import jax.numpy as jnp

from lrxr.config import added_field

__all__ = ["WALKED_SCALE", "PolicyConfig"]

WALKED_SCALE = 10.0
"""Metres per unit of the walked-distance input (`PolicyConfig.walked_input`): R2R's
reference paths are about 10 m long."""


@dataclasses.dataclass(frozen=True, kw_only=True)
class PolicyConfig:
    """Sizes and regularisation of the follower; defaults are the paper's (BabyWalk) model.

    Attributes:
        vocab_size: number of token ids (`lrxr.data.vocab`; id 0 is padding).
        word_dim: word-embedding size (300, GloVe).
        hidden: LSTM hidden size `H` of the decoder and of the context (`H / 2` per encoder
            direction, so it must be even).
        visual_hidden: size the visual MLP `g` projects view and candidate features to.
        feature_size: per-view feature size `F + A` (2048 ResNet + 128 angle features).
        angle_size: trailing angle channels `A` of each feature, spared by `feature_dropout`.
        dropout: dropout rate on embeddings, context, inside `g` and on `h_t` (train mode).
        feature_dropout: dropout rate on the raw visual channels (EnvDrop uses 0.3).
        freeze_embeddings: stop gradients into the word embeddings (BabyWalk freezes GloVe).
        project_panorama: keys of the visual attention are `g(I_v)` (True, BabyWalk); False
            compares a query projected to `F + A` with the raw view features (EnvDrop-style),
            skipping `g` on the 36 views, which dominates a step's cost at the default sizes
            (`2 V (F + A) D_v` FLOPs, about 160 M per episode-step).
        project_candidates: action logits are `g(u_k) . W_a [x~_t; h_t]` (True, BabyWalk);
            False scores EnvDrop-style (Tan et al., NAACL 2019): `u_k . W_a [x~_t; h_t]` with
            `W_a` projecting the query to `F + A` and the raw candidate features `u_k`
            (STOP's learned feature lives in that raw space), so `g` never sees the
            candidates. With both `project_*` flags False the model has no `g` at all.
        action_embedding: what the LSTM reads of the previous action. 0 (BabyWalk): its whole
            `F + A` feature `a_{t-1}`. `E > 0` (R2R-EnvDrop's `AttnDecoderLSTM`, E = 64):
            `tanh(W_e a^angle_{t-1})` `[E]` of its `A` angle channels only, dropped out
            like the other hidden activations. This shrinks the LSTM input from
            `H + 2 (F + A)` to `H + F + A + E` (the largest matrix of a step at the
            default sizes).
        scale_logits: divide the action scores by `sqrt(d)`, `d` the size of their keys
            (`visual_hidden`, or `F + A` with `project_candidates=False`), as scaled
            dot-product attention does; off (the paper's scoring) by default. Unscaled,
            default-size models start with an IL loss near 6 where `log(K + 1)` is about 2.
        progress_monitor: a progress head on the decoder state (Ma et al. 2019's
            self-monitoring agent): `p_t = tanh(w . h_t + b)`, kept in
            `PolicyState.progress`, estimates how far along its path the agent is (trained by
            `ILConfig.progress_weight`; it does not change the actions). Off by default: the
            parameters and the policy state are those of before.
        walked_input: the LSTM also reads the distance walked so far
            (`Observation.walked`, in units of `WALKED_SCALE` metres), an agent-state input
            for learning when to stop. Off by default.
        dtype: compute dtype name (`"float32"`, `"bfloat16"`); parameters stay float32 and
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
    scale_logits: bool = False
    progress_monitor: bool = added_field(False)
    walked_input: bool = added_field(False)
    dtype: str = "float32"

    def __post_init__(self):
        for name in ("vocab_size", "word_dim", "hidden", "visual_hidden", "feature_size"):
            value = getattr(self, name)
            if not isinstance(value, int) or value <= 0:
                raise ValueError(f"PolicyConfig.{name} must be a positive int, got {value!r}")
        if not isinstance(self.action_embedding, int) or self.action_embedding < 0:
            raise ValueError(
                f"PolicyConfig.action_embedding must be an int >= 0, got {self.action_embedding!r}"
            )
        if self.hidden % 2:
            raise ValueError(
                f"PolicyConfig.hidden must be even (two encoder directions), got {self.hidden}"
            )
        if not 0 <= self.angle_size < self.feature_size:
            raise ValueError(
                f"PolicyConfig.angle_size must be in [0, feature_size), got "
                f"{self.angle_size} with feature_size {self.feature_size}"
            )
        if self.action_embedding and not self.angle_size:
            raise ValueError(
                "PolicyConfig.action_embedding embeds the angle channels, so it "
                "needs angle_size > 0"
            )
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
    def small(
        cls, *, vocab_size: int = 64, feature_size: int = 24, angle_size: int = 8, **overrides: Any
    ) -> PolicyConfig:
        """A tiny model for CPU quick-starts and tests (same architecture, small sizes)."""
        sizes = dict(word_dim=16, hidden=32, visual_hidden=32)
        sizes.update(overrides)
        return cls(vocab_size=vocab_size, feature_size=feature_size, angle_size=angle_size, **sizes)

    @property
    def compute_dtype(self) -> jnp.dtype:
        return jnp.dtype(self.dtype)

    @property
    def previous_action_size(self) -> int:
        """Size `P` of `PolicyState.previous_feature`: `F + A`, or `A` when embedded."""
        return self.angle_size if self.action_embedding else self.feature_size
