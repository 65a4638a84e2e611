"""The untrained start of a run, for the learning checks of the end-to-end tests: every trainer
a module's `make_train` builds is recorded, and its initial parameters are validated as the
loop validates (same episodes, keys and compiled programs), so a test compares a trained row
with the follower it started from."""

from __future__ import annotations

import dataclasses
from typing import Any

from lrxr.training import loop as loop_module
from lrxr.training.validation import validate


@dataclasses.dataclass
class Built:
    """One `make_train` call: its trainer and the arguments it was built with."""

    trainer: Any
    config: Any  # TrainConfig
    setup: Any  # TrainSetup
    loop: Any  # LoopConfig

    def untrained(self) -> dict[str, float]:
        """`"split/metric"` values of the initial parameters (seed means with several seeds)."""
        found = validate(
            0, self.trainer.eval_policy, self.trainer.initial_params, self.setup, self.loop,
            self.config,
        )  # fmt: skip
        return found.values()


def record_trainers(monkeypatch, module) -> list[Built]:
    """Wraps `module.make_train` (as the module imported it) so that each call is recorded."""
    built: list[Built] = []
    make_train = getattr(module, "make_train", loop_module.make_train)

    def recording(config, setup, *args, loop=None, **kwargs):
        loop = loop_module.LoopConfig() if loop is None else loop
        trainer = make_train(config, setup, *args, loop=loop, **kwargs)
        built.append(Built(trainer, config, setup, loop))
        return trainer

    monkeypatch.setattr(module, "make_train", recording)
    return built
