"""Is a faster training program the same in distribution? Quickstart runs before and after a
change, scored on the same episodes, compared by a paired bootstrap over episodes and seeds.

    python benchmarks/equivalence.py --before RUN [RUN ...] --after RUN [RUN ...]
        [--split val_unseen] [--json PATH] [--markdown PATH]

Each `RUN` is a finished `python -m experiments.quickstart --out RUN --train.seed S` folder
(the before runs trained by the program before the change, e.g. from a checkout of it, the
after runs by this checkout, with the same seeds). Every run's final parameters (what its own
`metrics.json` scored) are restored from its checkpoints with its saved `config.json` and scored
here by this checkout's evaluation on the whole split, so both sides meet one evaluator and the
same episodes; the per-episode SR, nDTW and re-initialization SA sums become `lrxr.stats.Pooled`
metrics of `[seeds, episodes]`, and `lrxr.stats.paired_difference` gives after minus before with
its 95% interval (episodes resampled jointly, seeds apart). A change is equivalent in
distribution here when every interval contains 0 or lies above it (`verdict`). Each run's own
`metrics.json` value is printed beside its rescoring as a check of the restore.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import jax
import numpy as np

from experiments import quickstart
from lrxr.checkpoint import read_config
from lrxr.config import from_dict
from lrxr.stats import Pooled, paired_difference
from lrxr.tables import format_table
from lrxr.training.loop import evaluate_split, make_train

METRICS = ("sr", "ndtw", "sa")


def score_run(run: Path, split: str) -> dict:
    """`{"seed", "metrics_json", "sr", "ndtw", "sub_ndtw_sum", "landmarks"}` of one run: its
    final parameters rescored on `split` (per-episode arrays) and its own `metrics.json` value."""
    saved = read_config(run / "checkpoints")
    if saved is None:
        raise SystemExit(f"{run}: no checkpoints/config.json (is it a quickstart run folder?)")
    summary_path = run / "metrics.json"
    if not summary_path.exists():
        raise SystemExit(f"{run}: no metrics.json: the run has not finished")
    config = from_dict(quickstart.QuickstartConfig, saved)
    config, setup, _, splits = quickstart.training_setup(config, log=lambda message: None)
    trainer = make_train(config.train, setup, run, loop=config.loop, run_config=config)
    result = trainer(resume=True)  # a finished run restores and trains nothing
    key = jax.random.key(config.train.seed + 100)  # the quickstart's evaluation key
    _, standard, reinit = evaluate_split(
        key,
        trainer.eval_policy,
        result.runner.params,
        setup,
        config.loop,
        config.train,
        splits[split],
    )
    own = json.loads(summary_path.read_text())["results"][split]["lrxr (IL+RL)"]
    return {
        "run": str(run),
        "seed": config.train.seed,
        "metrics_json": {m: own[m] for m in METRICS},
        "instruction_ids": list(standard.instruction_ids),
        "sr": standard.per_episode["sr"],
        "ndtw": standard.per_episode["ndtw"],
        "sub_ndtw_sum": reinit.per_episode["sub_ndtw_sum"],
        "landmarks": reinit.per_episode["landmarks"],
    }


def pooled(scores: list[dict], metric: str) -> Pooled:
    """`metric` of a side's runs as `Pooled` `[seeds, episodes]`."""
    if metric == "sa":
        landmarks = np.asarray(scores[0]["landmarks"], float)
        return Pooled(np.stack([s["sub_ndtw_sum"] for s in scores]), landmarks)
    return Pooled.mean(np.stack([s[metric] for s in scores]))


def compare(before: list[dict], after: list[dict], *, draws: int = 4000) -> list[dict]:
    """One row per metric: each side's value, after minus before and its interval."""
    for scores in (before, after):
        if any(s["instruction_ids"] != before[0]["instruction_ids"] for s in scores):
            raise SystemExit("the runs were not scored on the same episodes (another world?)")
    rows = []
    for metric in METRICS:
        a, b = pooled(after, metric), pooled(before, metric)
        interval = paired_difference(a, b, draws=draws)
        rows.append(
            {
                "metric": metric,
                "before": b.value(),
                "after": a.value(),
                "after_minus_before": interval.estimate,
                "low": interval.low,
                "high": interval.high,
                "equivalent_or_better": bool(interval.high >= 0.0),
                "before_per_seed": b.per_seed().tolist(),
                "after_per_seed": a.per_seed().tolist(),
            }
        )
    return rows


def markdown(rows: list[dict], before: list[dict], split: str) -> str:
    table = format_table(
        [
            {
                "metric": r["metric"].upper(),
                "before": 100 * r["before"],
                "after": 100 * r["after"],
                "after - before": 100 * r["after_minus_before"],
                "95% interval": f"[{100 * r['low']:+.1f}, {100 * r['high']:+.1f}]",
                "0 or above in it": "yes" if r["equivalent_or_better"] else "no",
            }
            for r in rows
        ],
        ["metric", "before", "after", "after - before", "95% interval", "0 or above in it"],
    )
    seeds = ", ".join(str(s["seed"]) for s in before)
    episodes = len(before[0]["instruction_ids"])
    return (
        f"{split}, {episodes} episodes, seeds {seeds} on each side (paired bootstrap over "
        f"episodes and seeds, `lrxr.stats.paired_difference`, 4,000 draws; values in points).\n\n"
        f"{table}\n"
    )


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--before", type=Path, nargs="+", required=True)
    parser.add_argument("--after", type=Path, nargs="+", required=True)
    parser.add_argument("--split", default="val_unseen", choices=("val_seen", "val_unseen"))
    parser.add_argument("--json", type=Path)
    parser.add_argument("--markdown", type=Path)
    args = parser.parse_args(argv)
    sides = {
        name: [score_run(run, args.split) for run in getattr(args, name)]
        for name in ("before", "after")
    }
    for name, scores in sides.items():
        for s in scores:
            rescored = {m: float(pooled([s], m).value()) for m in METRICS}
            print(
                f"{name} seed {s['seed']}: rescored {rescored}, "
                f"its metrics.json {s['metrics_json']}"
            )
    rows = compare(sides["before"], sides["after"])
    text = markdown(rows, sides["before"], args.split)
    print(text)
    if args.markdown:
        args.markdown.write_text(text)
    if args.json:
        runs = {
            name: [{k: s[k] for k in ("run", "seed", "metrics_json")} for s in scores]
            for name, scores in sides.items()
        }
        args.json.write_text(
            json.dumps({"split": args.split, "rows": rows, "runs": runs}, indent=2)
        )
    return 0 if all(r["equivalent_or_better"] for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
