"""The IL and RL update of this checkout against another one, timed alternately.

    python benchmarks/paired.py --baseline-checkout DIR [--size quickstart|r2r]
        [--phases il,rl] [--iterations 5] [--rounds 4] [--json PATH]

`DIR` is a checkout of the program to compare with, e.g. today's main:
`git worktree add --detach ../baseline 6b1cf34`. Each side runs in its own worker process (this
file with `--worker`, `PYTHONPATH` set to its checkout, so `import lrxr` and `experiments` are that
checkout's) that builds the `--size` row's data, model and config: `quickstart`, the quickstart's
and the tables' (`_quickstart.quickstart_data`: 368k parameters, batch 64, 14 steps), or `r2r`,
the R2R follower's (`_r2r.r2r_data`: `experiments.r2r`'s model, 1.19M parameters, R2R train with
its geometric features, batch 64, 20 steps); it compiles `run_chunk` for each phase with `chunk =
--iterations` from the same initial parameters and key, and then times one chunk whenever asked.
The main process asks them in turn, `--rounds` times per phase (the order flips every round), so
both see the same machine load; `s_per_update` is each side's best, `speedup` = baseline /
candidate of the best chunks (per round: `round_speedups`, their `median_speedup` and
`speedup_range`); `cpu_speedup` is the same ratio of the process CPU
seconds (steadier than wall time when other work shares the cores). Each worker counts its
update's matmul FLOPs from the jaxpr (`_flops`) and measures the float32 matmul rate at its
three largest dot shapes and at 1024^3 in its own process: `gflops` achieved,
`fraction_of_peak` against the 1024^3 rate, `fraction_of_shape_rate` against the rate at the
row's shapes. `load_1m` is the load average.
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import json
import os
import statistics
import subprocess
import sys
import time
import warnings
from pathlib import Path

HERE = Path(__file__).resolve().parent
SIZES = ("quickstart", "r2r")


def build(size: str):
    """`(config, graphs, features, data, policy_config)` of the `size` row (see the docstring)."""
    if size == "quickstart":
        from _quickstart import quickstart_data

        return quickstart_data()
    if size == "r2r":
        from _common import data_dir
        from _r2r import r2r_data

        return r2r_data(data_dir())
    raise ValueError(f"unknown size {size!r}; choose from {SIZES}")


def worker(iterations: int, phases: list[str], size: str) -> None:
    """Builds, compiles and answers `{"phase": ...}` lines on stdin with one timed chunk each."""
    import jax
    import numpy as np
    from _flops import PEAK_SHAPE, measured_rate, throughput
    from _quickstart import init_params

    import lrxr
    from lrxr.policy import count_parameters, make_policy
    from lrxr.training import updates as train_lib

    warnings.filterwarnings("ignore", message="Some donated buffers were not usable")
    config, graphs, features, data, policy_config = build(size)
    train_config = dataclasses.replace(config.train, chunk=iterations)
    graphdef, params = init_params(jax.random.key(0), policy_config)
    policy = make_policy(graphdef, train=True)
    inputs = dict(graphs=graphs, features=features, data=data)
    remaining = np.int32(iterations)
    programs, runners, info = {}, {}, {}
    for phase in phases:
        fresh = jax.tree.map(lambda x: x.copy(), params)  # the chunk donates its runner
        runner = train_lib.init_runner(jax.random.key(1), fresh, train_config)
        static = dict(phase=phase, policy=policy, config=train_config)
        chunk = functools.partial(train_lib.run_chunk, **static)
        # FLOPs and the matmul rates; the main process divides by the best time.
        info[phase] = throughput(chunk, runner, remaining, updates=iterations, seconds=1, **inputs)
        start = time.perf_counter()
        programs[phase] = train_lib.run_chunk.lower(runner, remaining, **inputs, **static).compile()
        info[phase]["compile_s"] = time.perf_counter() - start
        runners[phase] = runner
    info["peak_gflops"] = measured_rate(PEAK_SHAPE)
    info["params"] = count_parameters(params)
    info["lrxr"] = str(Path(lrxr.__file__).resolve().parent)
    print(json.dumps(info), flush=True)
    for line in sys.stdin:
        phase = json.loads(line)["phase"]
        start, start_cpu = time.perf_counter(), time.process_time()
        runner, metrics = programs[phase](runners[phase], remaining, **inputs)
        jax.block_until_ready((runner, metrics))
        seconds, cpu = time.perf_counter() - start, time.process_time() - start_cpu
        runners[phase] = runner  # the chunk donates its input runner
        loss = float(np.mean(np.asarray(metrics["loss"])))
        print(json.dumps({"seconds": seconds, "cpu": cpu, "loss": loss}), flush=True)


class Worker:
    """One side's worker process (`PYTHONPATH` = its checkout)."""

    def __init__(
        self, checkout: Path, iterations: int, phases: list[str], size: str, xla_flags=None
    ):
        env = dict(os.environ, PYTHONPATH=str(checkout))
        if xla_flags is not None:
            env["XLA_FLAGS"] = f"{env.get('XLA_FLAGS', '')} {xla_flags}".strip()
        command = [sys.executable, str(HERE / "paired.py"), "--worker", "--size", size]
        command += ["--iterations", str(iterations), "--phases", ",".join(phases)]
        self.process = subprocess.Popen(
            command, cwd=checkout, env=env, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True
        )
        self.checkout = checkout

    def ready(self) -> dict:
        return self._read()

    def time(self, phase: str) -> dict:
        self.process.stdin.write(json.dumps({"phase": phase}) + "\n")
        self.process.stdin.flush()
        return self._read()

    def _read(self) -> dict:
        line = self.process.stdout.readline()
        if not line:
            raise RuntimeError(f"the worker in {self.checkout} exited ({self.process.wait()})")
        return json.loads(line)

    def close(self) -> None:
        self.process.stdin.close()
        self.process.wait()


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--baseline-checkout", type=Path, help="the checkout to compare with")
    parser.add_argument(
        "--candidate-checkout",
        type=Path,
        default=HERE.parent,
        help="the checkout to measure (default: this one)",
    )
    parser.add_argument("--phases", default="il,rl")
    parser.add_argument("--iterations", type=int, default=5, help="updates per timed chunk")
    parser.add_argument("--rounds", type=int, default=4, help="timed chunks per side and phase")
    parser.add_argument("--json", help="write the rows here")
    parser.add_argument("--size", choices=SIZES, default="quickstart", help="the model and data")
    parser.add_argument(
        "--candidate-xla-flags",
        help="XLA_FLAGS added for the candidate's worker only (e.g. with the baseline the same "
        "checkout: what a flag alone does)",
    )
    parser.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args()
    phases = [p for p in args.phases.split(",") if p]
    if args.worker:
        worker(args.iterations, phases, args.size)
        return
    sys.path.insert(0, str(HERE))
    from _common import print_table, write_json

    sides = {"candidate": args.candidate_checkout.resolve()}
    if args.baseline_checkout is not None:
        sides = {"baseline": args.baseline_checkout.resolve(), **sides}
    flags = {"candidate": args.candidate_xla_flags}
    workers = {
        name: Worker(path, args.iterations, phases, args.size, flags.get(name))
        for name, path in sides.items()
    }
    ready = {name: w.ready() for name, w in workers.items()}
    load = os.getloadavg()[0]
    times = {(name, p): [] for name in sides for p in phases}
    cpu = {(name, p): [] for name in sides for p in phases}
    losses = {}
    for round_ in range(args.rounds):
        for phase in phases:
            order = list(sides) if round_ % 2 == 0 else list(reversed(sides))
            for name in order:
                result = workers[name].time(phase)
                times[name, phase].append(result["seconds"])
                cpu[name, phase].append(result["cpu"])
                losses[name, phase] = result["loss"]
    for w in workers.values():
        w.close()
    rows = []
    for phase in phases:
        for name in sides:
            best = min(times[name, phase]) / args.iterations
            side = ready[name][phase]
            gflops = side["gflop_per_update"] / best
            row = {
                "size": args.size,
                "phase": phase,
                "side": name,
                "s_per_update": best,
                "cpu_s_per_update": min(cpu[name, phase]) / args.iterations,
                "episodes_per_s": 64 / best,
                "gflop_per_update": side["gflop_per_update"],
                "gflops": gflops,
                "shape_gflops": side["shape_gflops"],
                "peak_gflops": ready[name]["peak_gflops"],
                "fraction_of_peak": gflops / ready[name]["peak_gflops"],
                "fraction_of_shape_rate": gflops / side["shape_gflops"],
                "loss": losses[name, phase],
                "params": ready[name]["params"],
                "load_1m": load,
                "lrxr": ready[name]["lrxr"],
                "top_shapes": side["top_shapes"],
            }
            if "baseline" in sides:
                base = times["baseline", phase]
                row["speedup"] = min(base) / min(times[name, phase])
                row["cpu_speedup"] = min(cpu["baseline", phase]) / min(cpu[name, phase])
                rounds = [b / c for b, c in zip(base, times[name, phase], strict=True)]
                row["round_speedups"] = rounds
                row["median_speedup"] = statistics.median(rounds)
                row["speedup_range"] = [min(rounds), max(rounds)]
            rows.append(row)
    columns = ["size", "phase", "side", "s_per_update", "episodes_per_s", "gflop_per_update"]
    columns += ["gflops"]
    columns += ["shape_gflops", "peak_gflops", "fraction_of_peak", "fraction_of_shape_rate"]
    columns += ["speedup", "median_speedup", "cpu_speedup"] if "baseline" in sides else []
    print_table(rows, [*columns, "loss", "load_1m"])
    loads = " ".join(f"{x:.2f}" for x in os.getloadavg())
    print(f"load {loads}; {args.iterations} updates per chunk, best of {args.rounds} rounds")
    write_json(args.json, rows)


if __name__ == "__main__":
    main()
