"""Named configs that several experiments start from: the quickstart's world, follower and
optimisation, sized for a 2-core CPU (the quickstart and the paper tables share them)."""

from __future__ import annotations

from lrxr.experiment_data import DATA_FIELDS
from lrxr.policy import PolicyConfig
from lrxr.synthetic import WorldConfig
from lrxr.training.updates import ILConfig, RLConfig, TrainConfig

__all__ = ["CPU_POLICY", "CPU_TRAIN", "CPU_WORLD"]

# More training houses than the world's default, so the agent generalises to new houses.
CPU_WORLD = WorldConfig(train_houses=40, train_instructions=5000)

CPU_POLICY = PolicyConfig(word_dim=64, hidden=128, visual_hidden=64, dropout=0.2, **DATA_FIELDS)
"""The paper's architecture at CPU-sized widths (368k parameters on the quickstart's world);
`vocab_size`, `feature_size` and `angle_size` are filled from the data."""

# RL keeps half the IL loss and a lower learning rate: with a few hundred updates of pure
# REINFORCE (the paper's il_weight 0) the SR of this small model drops instead of rising.
CPU_TRAIN = TrainConfig(
    batch_size=64,
    learning_rate=1.5e-3,
    max_steps=14,
    chunk=25,
    angle_repeat=8,
    il=ILConfig(iterations=1000, forcing="student"),
    rl=RLConfig(iterations=400, reward="focal_soft", learning_rate=2e-4, il_weight=0.5),
)
"""The quickstart's optimisation: 1,000 IL (student forcing) + 400 RL (soft focal) updates."""
