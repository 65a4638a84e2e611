"""The runs behind `tests/test_sharding.py`, each in a fresh process (JAX fixes its devices and
its process group at start-up, and the rest of the suite must keep one device).

    python tests/sharding_worker.py devices WORLD OUT [PROCESS_RUN]
    python tests/sharding_worker.py process WORLD OUT   # with LRXR_COORDINATOR_ADDRESS,
                                                        # LRXR_NUM_PROCESSES, LRXR_PROCESS_ID

`devices` (4 CPU devices, one process) trains the tiny synthetic world on 1 and on 4 devices,
evaluates one set of parameters on both, restores each run's checkpoint on the other device
count, and (given `PROCESS_RUN`, the folder of a `process` run) compares the parameters of the
2-process run with its own 4-device ones and restores that run's checkpoint on 1 device; it
writes what it found to `OUT/report.json`. `process` (2 CPU devices per process) trains the same
run with `LoopConfig.distributed`: process 1 alone sends itself SIGTERM during the first chunk,
both write where they stopped to `OUT/stop_<id>.json`, then both resume to the end and save
their final parameters as `OUT/params_<id>.npz`.
"""

from __future__ import annotations

import dataclasses
import json
import os
import signal
import sys
from pathlib import Path

import jax

MODE = sys.argv[1]
jax.config.update("jax_num_cpu_devices", 4 if MODE == "devices" else 2)

import numpy as np  # noqa: E402
import tiny_world  # noqa: E402  (tests/, this script's folder)

from lrxr import faults, sharding  # noqa: E402
from lrxr.checkpoint import Checkpointer  # noqa: E402
from lrxr.data.batching import make_batch  # noqa: E402
from lrxr.training import loop as train_loop  # noqa: E402
from lrxr.training import updates as train_lib  # noqa: E402
from lrxr.training.loop import LoopConfig, TrainSetup, evaluate_split, make_train  # noqa: E402
from lrxr.training.updates import ILConfig, RLConfig  # noqa: E402

# A few updates of each phase; RL's focal_soft reward runs the DTW kernel (its CPU callback).
CONFIG = dataclasses.replace(
    tiny_world.TRAIN,
    max_steps=6,
    chunk=3,
    il=ILConfig(iterations=3),
    rl=RLConfig(iterations=3, reward="focal_soft"),
)
LOOP = LoopConfig(eval_every=1000, eval_batch_size=8, progress=False, summary=False)


def leaves(tree) -> list[np.ndarray]:
    return [np.asarray(x) for x in jax.tree.leaves(sharding.to_host(tree))]


def max_difference(a, b) -> float:
    return max(float(np.max(np.abs(x - y))) for x, y in zip(leaves(a), leaves(b), strict=True))


def same(a, b) -> bool:
    return all(np.array_equal(x, y) for x, y in zip(leaves(a), leaves(b), strict=True))


def device_counts(tree) -> list[int]:
    return sorted({len(x.sharding.device_set) for x in jax.tree.leaves(tree)})


def restore(directory: Path, template):
    checkpointer = Checkpointer(directory)
    try:
        return checkpointer.restore_latest(template).state
    finally:
        checkpointer.close()


def runner_without_key(runner):
    return (runner.params, runner.opt_state, runner.step)


def devices_run(setup: TrainSetup, out: Path, process_run: Path | None) -> dict:
    runs, trainers = {}, {}
    for n in (1, 4):
        trainers[n] = make_train(
            CONFIG, setup, out / f"d{n}", loop=dataclasses.replace(LOOP, devices=n)
        )
        runs[n] = trainers[n](resume=False).runner
    report = {
        "param_max_abs_difference": max_difference(runs[1].params, runs[4].params),
        "params_bitwise_equal": same(runs[1].params, runs[4].params),
        "param_devices": {n: device_counts(runs[n].params) for n in runs},
        "steps": {n: int(runs[n].step) for n in runs},
    }
    # The update's batch is constrained to the data axis (lowering only: no compile).
    mesh = sharding.make_mesh(4)
    data = sharding.replicate(
        train_lib.make_train_data(
            make_batch(setup.sources["complete"], setup.graphs, setup.vocab, setup.budget)
        ),
        mesh,
    )
    graphs, features = sharding.replicate((setup.graphs, setup.features), mesh)
    with sharding.use_mesh(mesh):
        lowered = train_lib.run_chunk.lower(
            runs[4],
            np.int32(1),
            phase="rl",
            policy=trainers[4].eval_policy,
            graphs=graphs,
            features=features,
            data=data,
            config=CONFIG,
        )
    text = lowered.as_text()  # Shardy (`sdy`) or GSPMD (`mhlo.sharding`) annotations
    report["batch_sharded_in_update"] = '{"data"}' in text or "devices=[4" in text
    # The same parameters score the same on 1 and on 4 devices.
    values = {}
    for n in (1, 4):
        agent = (jax.random.key(3), trainers[1].eval_policy, runs[1].params)
        loop = dataclasses.replace(LOOP, devices=n)
        values[n], _, _ = evaluate_split(
            *agent, setup, loop, CONFIG, setup.validation["val_unseen"]
        )
    report["eval_identical"] = values[1] == values[4]
    report["eval_metrics"] = {n: values[n] for n in values}
    # Checkpoints written on 4 devices restore on 1, and the other way round.
    # Templates need only the structure and placement (`initial_params` were donated to
    # `run_chunk`): the 1-device final runner, and a replicated copy of it.
    template = {1: runs[1]}
    template[4] = sharding.replicate(template[1], mesh)
    from_four = restore(out / "d4" / "checkpoints", template[1])
    from_one = restore(out / "d1" / "checkpoints", template[4])
    report["restore_4_on_1"] = same(runner_without_key(from_four), runner_without_key(runs[4]))
    report["restore_4_on_1_devices"] = device_counts(from_four.params)
    report["restore_1_on_4"] = same(runner_without_key(from_one), runner_without_key(runs[1]))
    report["restore_1_on_4_devices"] = device_counts(from_one.params)
    # A batch the mesh cannot split evenly is refused, naming the option.
    try:
        make_train(
            dataclasses.replace(CONFIG, batch_size=6),
            setup,
            None,
            loop=dataclasses.replace(LOOP, devices=4),
        )
    except ValueError as err:
        report["indivisible_batch_error"] = str(err)
    if process_run is not None:
        found = [dict(np.load(process_run / f"params_{p}.npz")) for p in (0, 1)]
        ours = leaves(runs[4].params)
        report["processes_agree"] = all(np.array_equal(found[0][k], found[1][k]) for k in found[0])
        theirs = [found[0][str(i)] for i in range(len(ours))]
        report["processes_vs_4_devices_max_abs"] = max(
            float(np.max(np.abs(x - y))) for x, y in zip(ours, theirs, strict=True)
        )
        report["processes_vs_1_device_max_abs"] = max(
            float(np.max(np.abs(x - y)))
            for x, y in zip(leaves(runs[1].params), theirs, strict=True)
        )
        restored = restore(process_run / "run" / "checkpoints", template[1])
        report["process_checkpoint_on_1_device"] = all(
            np.array_equal(x, y) for x, y in zip(leaves(restored.params), theirs, strict=True)
        )
    return report


def sigterm_to_process_1_after_the_first_chunk(run_chunk):
    """`run_chunk` that, on process 1 only, sends this process SIGTERM after its first call."""
    calls = []

    def run(*args, **kwargs):
        result = run_chunk(*args, **kwargs)
        if not calls and jax.process_index() == 1:
            os.kill(os.getpid(), signal.SIGTERM)
        calls.append(1)
        return result

    return run


def process_run(setup: TrainSetup, out: Path) -> None:
    loop = dataclasses.replace(LOOP, distributed=True)
    train_loop.run_chunk = sigterm_to_process_1_after_the_first_chunk(train_loop.run_chunk)
    trainer = make_train(CONFIG, setup, out / "run", loop=loop)
    try:
        trainer(resume=False)
        stop = {"stopped": False}
    except faults.Stopped as stopped:
        saved = faults.last_complete_step(out / "run" / "checkpoints")
        stop = {"step": stopped.step, "signal": stopped.signal.name, "saved": saved}
    (out / f"stop_{jax.process_index()}.json").write_text(json.dumps(stop))
    result = trainer(resume=True)
    params = leaves(result.runner.params)
    np.savez(out / f"params_{jax.process_index()}.npz", **{str(i): x for i, x in enumerate(params)})
    print(f"process {jax.process_index()} of {jax.process_count()}: {len(params)} arrays")


def main() -> None:
    world, out = Path(sys.argv[2]), Path(sys.argv[3])
    out.mkdir(parents=True, exist_ok=True)
    if MODE == "devices":
        extra = Path(sys.argv[4]) if len(sys.argv) > 4 else None
        report = devices_run(tiny_world.tiny_setup(world), out, extra)
        (out / "report.json").write_text(json.dumps(report, indent=2))
    else:
        # `make_train` starts `jax.distributed`; the data is loaded on the host before that.
        process_run(tiny_world.tiny_setup(world), out)


if __name__ == "__main__":
    main()
