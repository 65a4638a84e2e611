"""Training: pure IL / REINFORCE updates on the device and the host loop around them.

- `lrxr.training.updates`: `TrainConfig`, `RunnerState`, the losses, `update` and `run_chunk`
  (one jitted `lax.scan` of updates).
- `lrxr.training.setup`: `TrainSetup` (the data, vocabulary and model a run reads) and
  `LoopConfig` (how often the host loop validates, saves and logs).
- `lrxr.training.loop`: `make_train(config, setup, out_dir)`, the host loop (validation,
  checkpoints, logs, exact resume).
- `lrxr.training.validation`: `validate` / `evaluate_split`, the scoring of the validation
  splits at a step (what the loop runs, and what scores a restored checkpoint identically).
- `lrxr.training.branching`: `branch_seeds` / `rekey`, several seeds branched from one runner
  (an IL checkpoint) with their own keys.
"""

from lrxr.training.branching import branch_keys, branch_seeds, rekey
from lrxr.training.loop import Trainer, TrainResult, make_train
from lrxr.training.setup import LoopConfig, TrainSetup
from lrxr.training.updates import (
    ILConfig,
    RLConfig,
    RunnerState,
    TrainConfig,
    TrainData,
    init_runner,
    run_chunk,
)
from lrxr.training.validation import Validation, evaluate_split, validate

__all__ = [
    "ILConfig",
    "LoopConfig",
    "RLConfig",
    "RunnerState",
    "TrainConfig",
    "TrainData",
    "TrainResult",
    "TrainSetup",
    "Trainer",
    "Validation",
    "branch_keys",
    "branch_seeds",
    "evaluate_split",
    "init_runner",
    "make_train",
    "rekey",
    "run_chunk",
    "validate",
]
