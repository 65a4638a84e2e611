"""A tiny training run in its own process, for the signal tests of `tests/test_training.py`.

    python tests/training_worker.py WORLD OUT

Trains `tiny_world.TRAIN` on the tiny world at WORLD into OUT, resuming what is there, as the
experiments do. After its first chunk it writes OUT/chunk_done and waits (up to 10 minutes)
until the loop has caught a signal (the handler then restores the default actions): the test
signals it in that window, so the signal arrives mid-training however loaded the machine is.
"""

from __future__ import annotations

import signal
import sys
import time
from pathlib import Path

import jax
import tiny_world  # tests/, this script's folder

from lrxr.training import loop

RESUME = "python tests/training_worker.py WORLD OUT"


def pause_after_first_chunk(run_chunk, marker: Path):
    """`run_chunk` that, once its first call is done, writes `marker` and waits for a signal."""
    calls = []

    def run(*args, **kwargs):
        result = run_chunk(*args, **kwargs)
        if not calls:
            calls.append(1)
            jax.block_until_ready(result)
            marker.touch()
            deadline = time.monotonic() + 600
            while signal.getsignal(signal.SIGTERM) != signal.SIG_DFL:
                if time.monotonic() > deadline:
                    raise TimeoutError("no signal came")
                time.sleep(0.01)
        return result

    return run


def main() -> None:
    world, out = Path(sys.argv[1]), Path(sys.argv[2])
    loop.run_chunk = pause_after_first_chunk(loop.run_chunk, out / "chunk_done")
    setup = tiny_world.tiny_setup(world, dropout=0.1)
    trainer = loop.make_train(
        tiny_world.TRAIN, setup, out, loop=tiny_world.LOOP, resume_command=RESUME
    )
    trainer(resume=True)


if __name__ == "__main__":
    main()
