"""`SpeakerConfig`: the sizes and regularisation of the speaker (`lrxr.speaker`)."""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp

__all__ = ["SpeakerConfig"]


@dataclasses.dataclass(frozen=True, kw_only=True)
class SpeakerConfig:
    """Sizes and regularisation of the speaker; the defaults suit a CPU run on R2R.

    `vocab_size` and `feature_size` are decided by the data (the follower's vocabulary and its
    per-view features plus angle features); 1 means "not set yet".

    Attributes:
        vocab_size: number of token ids (`lrxr.data.vocab`: id 0 pads, 2 / 3 are BOS / EOS).
        feature_size: per-step action feature size `F + A` (the follower's candidate features).
        word_dim: word-embedding size of the decoder.
        hidden: LSTM size `H` of the decoder and of the encoder's context (`H / 2` per
            encoder direction, so it must be even).
        dropout: dropout on the action features, the context, the word embeddings and the
            decoder's attentional output (train mode).
        dtype: compute dtype name; parameters stay float32 and logits are float32.
    """

    vocab_size: int = 1
    feature_size: int = 1
    word_dim: int = 128
    hidden: int = 256
    dropout: float = 0.3
    dtype: str = "float32"

    def __post_init__(self):
        for name in ("vocab_size", "feature_size", "word_dim", "hidden"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value <= 0:
                raise ValueError(f"SpeakerConfig.{name} must be a positive int, got {value!r}")
        if self.hidden % 2:
            raise ValueError(
                f"SpeakerConfig.hidden must be even (two encoder directions), got {self.hidden}"
            )
        if not 0.0 <= self.dropout < 1.0:
            raise ValueError(f"SpeakerConfig.dropout must be in [0, 1), got {self.dropout!r}")
        try:
            dtype = jnp.dtype(self.dtype)
        except TypeError as error:
            raise ValueError(f"SpeakerConfig.dtype {self.dtype!r} is not a dtype") from error
        if not jnp.issubdtype(dtype, jnp.floating):
            raise ValueError(f"SpeakerConfig.dtype must be a float dtype, got {self.dtype!r}")

    @property
    def compute_dtype(self) -> jnp.dtype:
        return jnp.dtype(self.dtype)
