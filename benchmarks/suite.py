"""The benchmark suite in one command: train steps, the environment and DTW, one JSON.

    python -m benchmarks.suite --json OUT [--set accelerator|cpu]

On an accelerator (the default when JAX's first device is not a CPU): `train_step.py` at the
paper's size and EnvDrop's (IL and RL, 5 updates per chunk, best of 2) with the seeds rows (1, 2
and 4 seeds at the quickstart's sizes), `env.py` and `dtw.py` at their default batches. On a
CPU-only machine the same command runs a reduced set that finishes in a few minutes: the
quickstart-size IL and RL update (`paired.py` without a baseline: its world, model and batch,
with FLOPs and the matmul rates; the R2R-sized rows take minutes per update on a CPU), the
environment at batches 64 and 1024 and DTW at 256 and 4096. Each script runs as its own
process (`--json` into a temporary file); `OUT` holds the device, the set, the load average
before and after, and per script its command, wall seconds and rows. The goals it is read
against (`docs/benchmarks.md`): >= 1,000 IL and >= 100 RL episodes/s at the paper's size,
>= 10^7 env agent-steps/s.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent

SETS = {
    "accelerator": {
        "train_step": [
            "--sizes", "default,envdrop", "--phases", "il,rl", "--iterations", "5",
            "--repeats", "2", "--seeds", "1,2,4", "--no-pytorch",
        ],
        "env": [],
        "dtw": [],
    },
    "cpu": {
        "paired": ["--iterations", "2", "--rounds", "2"],
        "env": [
            "--batches", "64,1024", "--feature-batches", "1024", "--python-agents", "64",
            "--rounds", "1",
        ],
        "dtw": ["--batches", "256,4096", "--python-pairs", "50", "--dtai-pairs", "500"],
    },
}  # fmt: skip


def plan(which: str) -> list[tuple[str, list[str]]]:
    """`[(script, arguments)]` of a set, `--json` left to the runner."""
    return [(name, list(arguments)) for name, arguments in SETS[which].items()]


def run(which: str, out: Path) -> dict:
    import jax

    device = jax.devices()[0]
    result = {
        "device": f"{device.platform} {device.device_kind}",
        "devices": jax.device_count(),
        "cpus": os.cpu_count(),
        "set": which,
        "load_before": os.getloadavg(),
        "scripts": {},
    }
    env = dict(
        os.environ, PYTHONPATH=os.pathsep.join([str(HERE.parent), os.environ.get("PYTHONPATH", "")])
    )
    started = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        for name, arguments in plan(which):
            rows_path = Path(tmp) / f"{name}.json"
            command = [
                sys.executable,
                str(HERE / f"{name}.py"),
                *arguments,
                "--json",
                str(rows_path),
            ]
            print(f"suite: {' '.join(command[1:])}", flush=True)
            start = time.perf_counter()
            subprocess.run(command, check=True, env=env, cwd=HERE.parent)
            result["scripts"][name] = {
                "command": " ".join(["python", f"benchmarks/{name}.py", *arguments]),
                "wall_s": time.perf_counter() - start,
                "rows": json.loads(rows_path.read_text()),
            }
    result["wall_s"] = time.perf_counter() - started
    result["load_after"] = os.getloadavg()
    out.write_text(json.dumps(result, indent=2))
    print(f"suite: {which} set on {result['device']} in {result['wall_s']:.0f} s; wrote {out}")
    return result


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--json", type=Path, required=True, help="the suite's JSON")
    parser.add_argument("--set", choices=sorted(SETS), help="default: by the first device")
    args = parser.parse_args()
    which = args.set
    if which is None:
        import jax

        which = "cpu" if jax.devices()[0].platform == "cpu" else "accelerator"
    run(which, args.json)


if __name__ == "__main__":
    main()
