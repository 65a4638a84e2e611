"""The PyTorch peer of `train_step.py`'s `envdrop` IL row (`torch_envdrop`, the same model as
R2R-EnvDrop writes it): its config from a `Size`, a timer called right after each timed lrxr
chunk (so both sides see the same machine load), and the two paired rows (`paired_s`,
`vs_pytorch`). torch is optional (`pip install -e .[bench]`): without it `torch_envdrop` is None."""

from __future__ import annotations

import os

import numpy as np
from _peer_shapes import PeerConfig
from _sizes import (
    ENVDROP_S_PER_UPDATE,
    MAX_STEPS,
    MAX_TOKENS,
    PAPER_IL_EPISODES_PER_S,
    Size,
)

from lrxr.policy import PolicyConfig

try:  # the PyTorch peer is optional: `pip install -e .[bench]` installs torch
    import torch_envdrop
except ModuleNotFoundError:
    torch_envdrop = None

__all__ = ["PeerTimer", "available_cores", "paired_rows", "peer_config", "torch_envdrop"]


def available_cores() -> int:
    """The CPU cores this process may run on (its affinity mask, else `os.cpu_count()`)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:
        return os.cpu_count() or 1


def peer_config(size: Size, vocab_size: int):
    """The `PeerConfig` of a size's policy (its sizes and dropout rates); needs no torch."""
    policy = PolicyConfig(vocab_size=vocab_size, **size.policy)
    return PeerConfig(
        vocab_size=vocab_size,
        word_dim=policy.word_dim,
        hidden=policy.hidden,
        visual_size=policy.feature_size - policy.angle_size,
        angle_size=policy.angle_size,
        action_embedding=policy.action_embedding,
        dropout=policy.dropout,
        feature_dropout=policy.feature_dropout,
    )


class PeerTimer:
    """The PyTorch peer (`torch_envdrop`) of one paired row, ready to time.

    Built before the lrxr row: the model, its Adam and one random batch of the row's shapes (the
    instruction lengths drawn from the training episodes, `K + 1` from the graphs), then one
    untimed warm-up update. Each call times `iterations` updates and keeps the best.
    """

    def __init__(self, size: Size, *, vocab_size: int, data, candidates: int, threads: int):
        torch_envdrop.torch.set_num_threads(threads)
        self.config = peer_config(size, vocab_size)
        rng = np.random.default_rng(0)
        lengths = np.asarray(data.episodes.token_length)[np.asarray(data.episodes.valid, bool)]
        self.batch = torch_envdrop.random_batch(
            self.config,
            rng.choice(lengths, size.batch),
            steps=MAX_STEPS,
            candidates=candidates,
            tokens=MAX_TOKENS,
        )
        self.model, self.optimizer = torch_envdrop.make_peer(self.config)
        self.threads, self.size = threads, size
        self.loss = torch_envdrop.update(self.model, self.optimizer, self.batch)  # warm-up
        self.best, self.cpu_share, self.load = float("inf"), 0.0, os.getloadavg()[0]

    def __call__(self, iterations: int) -> None:
        wall, cpu = torch_envdrop.time_updates(self.model, self.optimizer, self.batch, iterations)
        if wall / iterations < self.best:
            self.best, self.cpu_share = wall / iterations, cpu / wall


def paired_rows(row: dict, peer: PeerTimer) -> list[dict]:
    """`row` with the peer's time (`paired_s`) and `vs_pytorch = pytorch_s / lrxr_s`, and the
    peer's own row (which stores lrxr's time as its `paired_s`)."""
    lrxr_s = row["s_per_update"]
    episodes_per_s = peer.size.batch / peer.best
    peer_row = {
        "size": f"{row['size']}/pytorch",
        "phase": row["phase"],
        "batch": peer.size.batch,
        "params_m": torch_envdrop.count_parameters(peer.model) / 1e6,
        "s_per_update": peer.best,
        "updates_per_s": 1 / peer.best,
        "episodes_per_s": episodes_per_s,
        "vs_paper": episodes_per_s / PAPER_IL_EPISODES_PER_S,
        "vs_envdrop": ENVDROP_S_PER_UPDATE / peer.best,
        "paired_s": lrxr_s,
        "vs_pytorch": 1.0,
        "load_1m": peer.load,
        "cpu_cores_used": peer.cpu_share,
        "note": f"PyTorch {torch_envdrop.torch.__version__} peer, {peer.threads} threads",
    }
    return [dict(row, paired_s=peer.best, vs_pytorch=peer.best / lrxr_s), peer_row]
