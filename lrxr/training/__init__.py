"""Training: pure IL / REINFORCE updates on the device and the host loop around them.

- `lrxr.training.updates`: `TrainConfig`, `RunnerState`, the losses, `update` and `run_chunk`
  (one jitted `lax.scan` of updates).
- `lrxr.training.loop`: `make_train(config, setup, out_dir)`, the host loop (validation,
  checkpoints, logs, exact resume).
- `lrxr.training.branching`: `branch_seeds` / `rekey`, several seeds branched from one runner
  (an IL checkpoint) with their own keys.
"""

from lrxr.training.branching import branch_keys, branch_seeds, rekey
from lrxr.training.loop import (
    LoopConfig,
    Trainer,
    TrainResult,
    TrainSetup,
    evaluate_split,
    make_train,
)
from lrxr.training.updates import (
    ILConfig,
    RLConfig,
    RunnerState,
    TrainConfig,
    TrainData,
    init_runner,
    run_chunk,
)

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
    "branch_keys",
    "branch_seeds",
    "evaluate_split",
    "init_runner",
    "make_train",
    "rekey",
    "run_chunk",
]
