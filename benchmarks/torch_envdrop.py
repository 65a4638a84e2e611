"""The PyTorch peer of `train_step.py`'s `envdrop` row: one R2R-EnvDrop-style IL update.

The model is the one lrxr's `envdrop` size builds (`PolicyConfig(word_dim=256,
project_panorama=False, project_candidates=False, action_embedding=64, feature_dropout=0.3)`),
written the way common PyTorch VLN code writes it (R2R-EnvDrop, Tan et al., NAACL 2019):

- encoder: word embedding (dropout 0.5) -> bidirectional `nn.LSTM` (H / 2 = 256 per direction)
  over a `pack_padded_sequence` of the true instruction lengths (EnvDrop's `EncoderLSTM`), the
  context padded back to the budget's `T` positions (dropout 0.5), `h_0 = tanh(W [h_fwd; h_bwd])`
  and `c_0 = [c_fwd; c_bwd]`;
- decoder, per step (batched over the episodes): text attention of `W_q h_{t-1}` over the
  context (plus the sinusoidal positions, as lrxr's co-grounding keys); visual attention of
  `W_v h_{t-1}` `[F + A]` over the 36 raw views with feature dropout 0.3 on their `F = 2048`
  visual channels (EnvDrop's `drop_env`); the previous action as `tanh(W_e angle_{t-1})` `[64]`
  (dropout 0.5); an `nn.LSTMCell(H + (F + A) + 64 -> H = 512)`; candidate scores
  `u_k . W_a [text; dropout(h_t)]` over the raw candidate features (feature dropout 0.3 again)
  and a learned STOP feature; masked logits;
- update: 20 steps with student forcing (the action taken is sampled from the logits, its angle
  features fed back), cross-entropy on the teacher actions (mean over the steps and episodes),
  `clip_grad_norm_(40)`, `Adam(1e-4)`.

`PeerConfig`, the parameter shapes and the random inputs live in `_peer_shapes` (no torch), so
the peer's size and inputs are checked where torch is not installed.

Inputs are random tensors of the lrxr row's shapes, made once by `random_batch` before timing:
the tokens (with true lengths drawn from the R2R data), per step the `[B, 36, F + A]` panorama,
the `[B, K + 1, F + A]` candidates and their mask, and the teacher actions. So the PyTorch side
times only the model's forward, backward and optimizer step, not the data (EnvDrop's own loop
also reads its features from a host array and converts them to tensors every step, which this
leaves out); the lrxr side's update includes sampling its batch on the device, the environment
(observation gathers from the feature table, teacher, env steps) and the rollout's bookkeeping.
"""

from __future__ import annotations

import dataclasses
import math
import time

import numpy as np
import torch
from _peer_shapes import PeerConfig, random_arrays
from torch import nn
from torch.nn.utils.rnn import pack_padded_sequence, pad_packed_sequence

__all__ = [
    "PeerBatch",
    "PeerConfig",
    "PeerModel",
    "count_parameters",
    "make_peer",
    "random_batch",
    "time_updates",
    "update",
]


@dataclasses.dataclass
class PeerBatch:
    """One update's inputs, as tensors (made before timing)."""

    tokens: torch.Tensor  # [B, T] int64, 0 past the length
    lengths: torch.Tensor  # [B] int64 (CPU), >= 1
    panorama: torch.Tensor  # [S, B, V, F + A] float32
    candidates: torch.Tensor  # [S, B, K + 1, F + A] float32, the STOP slot K zeros
    candidate_mask: torch.Tensor  # [S, B, K + 1] bool, STOP always True
    teacher: torch.Tensor  # [S, B] int64, a valid slot


def _positional_encoding(length: int, dim: int) -> torch.Tensor:
    """Sinusoidal positions `[length, dim]` (as `lrxr.policy.kernels.positional_encoding`)."""
    position = torch.arange(length, dtype=torch.float32)[:, None]
    rate = torch.exp(torch.arange(0, dim, 2, dtype=torch.float32) * (-math.log(10000.0) / dim))
    angles = position * rate
    return torch.stack([torch.sin(angles), torch.cos(angles)], dim=-1).reshape(length, -1)[:, :dim]


class PeerModel(nn.Module):
    """The EnvDrop-style encoder-decoder (see the module docstring)."""

    def __init__(self, config: PeerConfig):
        super().__init__()
        hidden, features = config.hidden, config.feature_size
        self.config = config
        self.embedding = nn.Embedding(config.vocab_size, config.word_dim, padding_idx=0)
        self.encoder = nn.LSTM(config.word_dim, hidden // 2, batch_first=True, bidirectional=True)
        self.bridge = nn.Linear(hidden, hidden)
        self.text_query = nn.Linear(hidden, hidden)
        self.visual_query = nn.Linear(hidden, features)
        self.action_embedding = nn.Linear(config.angle_size, config.action_embedding)
        self.cell = nn.LSTMCell(hidden + features + config.action_embedding, hidden)
        self.action_query = nn.Linear(2 * hidden, features)
        self.stop_feature = nn.Parameter(torch.randn(features))
        self.drop = nn.Dropout(config.dropout)
        self.feature_drop = nn.Dropout(config.feature_dropout)

    def encode(self, tokens: torch.Tensor, lengths: torch.Tensor):
        """`(context [B, T, H], mask [B, T], h_0 [B, H], c_0 [B, H])`."""
        embedded = self.drop(self.embedding(tokens))
        packed = pack_padded_sequence(embedded, lengths, batch_first=True, enforce_sorted=False)
        output, (h_n, c_n) = self.encoder(packed)
        context, _ = pad_packed_sequence(output, batch_first=True, total_length=tokens.shape[1])
        context = self.drop(context)
        mask = torch.arange(tokens.shape[1])[None, :] < lengths[:, None]
        hidden = torch.tanh(self.bridge(torch.cat([h_n[0], h_n[1]], dim=-1)))
        return context, mask, hidden, torch.cat([c_n[0], c_n[1]], dim=-1)

    def _split(self, features: torch.Tensor):
        """`(visual [..., F] with feature dropout, angles [..., A])`."""
        split = self.config.visual_size
        return self.feature_drop(features[..., :split]), features[..., split:]

    def step(self, h, c, text_keys, context, mask, previous, panorama, candidates, valid):
        """One decoder step: `(h_t, c_t, logits [B, K + 1])`."""
        split = self.config.visual_size
        scores = torch.bmm(text_keys, self.text_query(h)[:, :, None])[..., 0]
        weights = torch.softmax(scores.masked_fill(~mask, -torch.inf), dim=-1)
        text = torch.bmm(weights[:, None], context)[:, 0]  # [B, H]

        query = self.visual_query(h)  # [B, F + A]
        visual, angles = self._split(panorama)
        scores = visual @ query[:, :split, None] + angles @ query[:, split:, None]
        weights = torch.softmax(scores[..., 0], dim=-1)[:, None]  # [B, 1, V]
        vision = torch.cat([torch.bmm(weights, visual), torch.bmm(weights, angles)], -1)[:, 0]

        embedded = self.drop(torch.tanh(self.action_embedding(previous)))
        h, c = self.cell(torch.cat([text, vision, embedded], dim=-1), (h, c))
        selector = self.action_query(torch.cat([text, self.drop(h)], dim=-1))  # [B, F + A]
        moves_visual, moves_angles = self._split(candidates[:, :-1])
        stop_visual, stop_angles = self._split(self.stop_feature.expand(h.shape[0], -1))
        move_scores = (
            moves_visual @ selector[:, :split, None] + moves_angles @ selector[:, split:, None]
        )[..., 0]
        stop_scores = (stop_visual * selector[:, :split]).sum(-1) + (
            stop_angles * selector[:, split:]
        ).sum(-1)
        logits = torch.cat([move_scores, stop_scores[:, None]], dim=-1)
        return h, c, logits.masked_fill(~valid, -torch.inf)

    def forward(self, batch: PeerBatch) -> torch.Tensor:
        """The student-forcing IL loss of `batch` (mean cross-entropy of the teacher actions)."""
        context, mask, h, c = self.encode(batch.tokens, batch.lengths)
        text_keys = context + _positional_encoding(*context.shape[1:])
        angle_size = self.config.angle_size
        previous = context.new_zeros(context.shape[0], angle_size)
        rows = torch.arange(context.shape[0])
        losses = []
        for t in range(batch.panorama.shape[0]):
            valid = batch.candidate_mask[t]
            h, c, logits = self.step(
                h, c, text_keys, context, mask, previous, batch.panorama[t], batch.candidates[t],
                valid,
            )  # fmt: skip
            losses.append(nn.functional.cross_entropy(logits, batch.teacher[t]))
            with torch.no_grad():
                action = torch.multinomial(torch.softmax(logits, dim=-1), 1)[:, 0]
            stop = self.stop_feature[-angle_size:].expand(len(rows), 1, angle_size)
            table = torch.cat([batch.candidates[t][:, :-1, -angle_size:], stop], dim=1)
            previous = table[rows, action]  # [B, A]
        return torch.stack(losses).mean()


def count_parameters(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())


def make_peer(config: PeerConfig, *, seed: int = 0):
    """`(model, optimizer)`: the peer in train mode and its Adam."""
    torch.manual_seed(seed)
    model = PeerModel(config).train()
    return model, torch.optim.Adam(model.parameters(), lr=config.learning_rate)


def random_batch(config: PeerConfig, lengths: np.ndarray, **shapes) -> PeerBatch:
    """Random inputs of the lrxr row's shapes as tensors: `_peer_shapes.random_arrays(config,
    lengths, **shapes)` (`lengths [B]` the instruction lengths, `candidates` is `K + 1`)."""
    arrays = random_arrays(config, lengths, **shapes)
    return PeerBatch(**{name: torch.from_numpy(array) for name, array in arrays.items()})


def update(model: PeerModel, optimizer: torch.optim.Optimizer, batch: PeerBatch) -> float:
    """One IL update: loss, backward, `clip_grad_norm_`, Adam step; returns the loss."""
    optimizer.zero_grad(set_to_none=True)
    loss = model(batch)
    loss.backward()
    nn.utils.clip_grad_norm_(model.parameters(), model.config.grad_clip)
    optimizer.step()
    return float(loss.detach())


def time_updates(model, optimizer, batch: PeerBatch, iterations: int) -> tuple[float, float]:
    """`(seconds, cpu_seconds)` of `iterations` back-to-back updates on `batch`."""
    start, start_cpu = time.perf_counter(), time.process_time()
    for _ in range(iterations):
        loss = update(model, optimizer, batch)
        if not math.isfinite(loss):
            raise RuntimeError(f"PyTorch peer: non-finite loss {loss}")
    return time.perf_counter() - start, time.process_time() - start_cpu
