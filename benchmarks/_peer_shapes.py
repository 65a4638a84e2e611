"""The PyTorch peer (`torch_envdrop`) without torch: its config, the shape of every parameter
tensor its `PeerModel` registers, and the random inputs of one update as NumPy arrays.

So the peer's honesty checks run where torch is not installed (CI): its size against lrxr's
`envdrop` row from these shapes, and the inputs' masks and teacher actions; with torch,
`tests/benchmarks/test_torch_envdrop.py` also checks that the model registers exactly these
shapes and that its update learns.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

__all__ = ["PeerConfig", "parameter_count", "parameter_shapes", "random_arrays"]


@dataclasses.dataclass(frozen=True, kw_only=True)
class PeerConfig:
    """Sizes of the peer; the defaults are the `envdrop` row's (`vocab_size` from the data)."""

    vocab_size: int
    word_dim: int = 256
    hidden: int = 512
    visual_size: int = 2048
    angle_size: int = 128
    action_embedding: int = 64
    dropout: float = 0.5
    feature_dropout: float = 0.3
    learning_rate: float = 1e-4
    grad_clip: float = 40.0

    @property
    def feature_size(self) -> int:
        return self.visual_size + self.angle_size


def _linear(name: str, inputs: int, outputs: int) -> dict[str, tuple[int, ...]]:
    """`nn.Linear(inputs, outputs)`: a weight `[outputs, inputs]` and a bias."""
    return {f"{name}.weight": (outputs, inputs), f"{name}.bias": (outputs,)}


def _lstm(name: str, inputs: int, hidden: int, suffix: str = "") -> dict[str, tuple[int, ...]]:
    """One LSTM layer (or `nn.LSTMCell`): the four gates stacked, `[4 hidden, ...]`, and two
    biases, as PyTorch registers them (`suffix`: `_l0`, `_l0_reverse`, or none for a cell)."""
    gates = 4 * hidden
    return {
        f"{name}.weight_ih{suffix}": (gates, inputs),
        f"{name}.weight_hh{suffix}": (gates, hidden),
        f"{name}.bias_ih{suffix}": (gates,),
        f"{name}.bias_hh{suffix}": (gates,),
    }


def parameter_shapes(config: PeerConfig) -> dict[str, tuple[int, ...]]:
    """`{name: shape}` of every parameter `PeerModel(config)` registers (its module docstring
    lists the layers): `H` hidden, `F + A` the feature size, `E` the action embedding."""
    hidden, features = config.hidden, config.feature_size
    half = hidden // 2  # each direction of the bidirectional encoder
    return {
        "stop_feature": (features,),
        "embedding.weight": (config.vocab_size, config.word_dim),
        **_lstm("encoder", config.word_dim, half, "_l0"),
        **_lstm("encoder", config.word_dim, half, "_l0_reverse"),
        **_linear("bridge", hidden, hidden),
        **_linear("text_query", hidden, hidden),
        **_linear("visual_query", hidden, features),
        **_linear("action_embedding", config.angle_size, config.action_embedding),
        **_lstm("cell", hidden + features + config.action_embedding, hidden),
        **_linear("action_query", 2 * hidden, features),
    }


def parameter_count(config: PeerConfig) -> int:
    """The number of parameters of `PeerModel(config)`."""
    return sum(math.prod(shape) for shape in parameter_shapes(config).values())


def random_arrays(
    config: PeerConfig,
    lengths: np.ndarray,
    *,
    steps: int,
    views: int = 36,
    candidates: int,
    tokens: int,
    seed: int = 0,
) -> dict[str, np.ndarray]:
    """Random inputs of one update (`torch_envdrop.PeerBatch`'s fields, as arrays): `lengths
    [B]` are the instruction lengths and `candidates` is `K + 1` (moves and STOP)."""
    rng = np.random.default_rng(seed)
    batch = len(lengths)
    lengths = np.clip(np.asarray(lengths, np.int64), 1, tokens)
    ids = rng.integers(1, config.vocab_size, (batch, tokens))
    ids[np.arange(tokens)[None, :] >= lengths[:, None]] = 0
    features = config.feature_size
    panorama = rng.random((steps, batch, views, features), np.float32)
    table = rng.random((steps, batch, candidates, features), np.float32)
    table[:, :, -1] = 0
    moves = rng.integers(1, candidates, (steps, batch))  # at least one move, STOP apart
    mask = np.arange(candidates)[None, None, :] < moves[..., None]
    mask[..., -1] = True
    table[~mask] = 0
    teacher = np.minimum((rng.random((steps, batch)) * (moves + 1)).astype(np.int64), moves)
    teacher = np.where(teacher == moves, candidates - 1, teacher)  # the last choice is STOP
    names = ("tokens", "lengths", "panorama", "candidates", "candidate_mask", "teacher")
    return dict(zip(names, (ids, lengths, panorama, table, mask, teacher), strict=True))
