"""The claims of the paper's section 6.2 as data, and their verdicts on our table runs.

    python -m experiments.claims --table2 experiments/results/table2_il3000 \\
        --table3 experiments/results/table3_il3000_rl1500 [--table3-sub4 DIR] --out DIR \\
        [--draws 4000] [--seed 0]

Each `Claim` is a set of comparisons "model a beats model b on a val_unseen metric" (or, for
Table 2's #4, "a is no better than b") with the paper's difference for each, computed from its
tables (`lrxr.paper.published`) and, where the text states one, the number it cites. Over the
per-episode results the table runner writes (`<folder>/model<N>/episodes.json`), every
comparison gets our difference with a 95% paired bootstrap interval (`lrxr.stats`: episodes
resampled together for both models, seeds per model, pooled metrics recomputed per draw) and a
verdict read from the interval:

- "a beats b": *holds* when the interval is entirely on the paper's side of zero (above for
  nDTW, SDTW, SR, SA, SSA; below for LN, where fewer is better), *reversed* when it is
  entirely on the other side, *inconclusive* when it contains zero;
- "a is no better than b" (the paper: "equivalent", +0.1 SR): *holds* when the whole interval
  is below `NO_BETTER_MARGIN` points (a's gain, if any, is small next to the 7.1 points the sub
  pairs bring), *reversed* when the whole interval is above it, else *inconclusive*. Plain "the
  interval contains zero" would make a claim of no effect hold for any run too small to see one.

A claim (a conjunction of its comparisons) holds when every comparison holds, is reversed when
any is reversed, and is inconclusive otherwise. A claim whose models have no `episodes.json`
(or whose table folder is not given) is listed as *not run* with the missing files named, so a
partial campaign still gives the claims it can; beside a claim not run, the comparisons whose two
models did run are shown with what they say together (`partial`), and an ordering with models
missing gets Kendall's tau over the models that ran (at least 3). An inconclusive comparison says
how many times the data would decide it (`lrxr.paper.claims.data_to_decide`). A file that
exists but is malformed, or two models scored on different episodes, is an error naming the file.

At the top of `CLAIMS.md`: Kendall's tau-b between the paper's val_unseen values and ours, per
metric, over Table 2's #1-#6 (SR, nDTW) and Table 3's #7-#13 and #14-#18 (SR, nDTW, SA, LN),
with its bootstrap interval. Differences are in percentage points; LN differences are failure
counts, the paper's on the 19,547 sub-trajectories of Landmark-RxR val unseen and ours on the
landmarks of the split we ran, so only their signs compare.

The paper's text against its tables (`CITED` holds the text's numbers): +7.1 SR (#6 - #1),
+5.5 SR and 700 fewer losses (#11 - #9), 29.3 -> 33.7 SR, 52.6 -> 53.3 SSA, 5500 -> 5173 LN
(#17 - #14), 52.5 -> 53.3 SSA and 5309 -> 5173 LN (#17 - #16), 32.7 -> 34.9 SR and 416 fewer
losses (#18 - #15), +1.3 SR and 358 fewer (#18 - #16) all equal the tables' differences. The
text's "SSA improving 3.5%" for #11 over #9 does not: Table 4 gives 47.1 - 43.8 = 3.3 (both
are shown). Its shares of the 19,547 sub-trajectories are rounded up: 416 is 2.1% (text 2.2%),
358 is 1.8% (text 1.9%).
"""

from __future__ import annotations

import dataclasses
import json
import shlex
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path

from lrxr import faults
from lrxr.config import ConfigError, cli, usage_error, writable_dir
from lrxr.paper.claims import (
    CITED,
    CLAIMS,
    COUNTS,
    EVERY_METRIC,
    HYPOTHESES,
    NO_BETTER_MARGIN,
    ORDERINGS,
    SPLIT,
    TABLES,
    Claim,
    Comparison,
    compute,
    data_to_decide,
    format_data_to_decide,
    paper_difference,
    paper_value,
    table_flag,
)
from lrxr.paper.tables import METRIC_NAMES
from lrxr.tables import format_table

__all__ = [
    "CITED",
    "CLAIMS",
    "EVERY_METRIC",
    "HYPOTHESES",
    "NO_BETTER_MARGIN",
    "ORDERINGS",
    "SPLIT",
    "Args",
    "Claim",
    "Comparison",
    "compute",
    "data_to_decide",
    "main",
    "paper_difference",
    "paper_value",
    "render",
]


# ----------------------------------------------------------------------------- CLAIMS.md


def _signed(value: float, metric: str) -> str:
    return f"{value:+.0f}" if metric in COUNTS else f"{value:+.1f}"


def _ci(interval: Mapping, metric: str) -> str:
    return f"[{_signed(interval['low'], metric)}, {_signed(interval['high'], metric)}]"


def _orderings_table(orderings: Sequence[Mapping]) -> str:
    rows = []
    for row in orderings:
        models = f"#{row['models'][0]}-#{row['models'][-1]}"
        tau = row.get("tau")
        if tau is None and "partial" in row:
            # Over the models that ran: a weaker test of the paper's order, said so.
            models = "#" + ", #".join(str(m) for m in row["partial"]["models"])
            models += f" ({len(row['partial']['models'])} of {len(row['models'])})"
            tau = row["partial"]["tau"]
        if tau is None:
            missing = row["missing"]
            files = f"{len(missing)} of {len(row['models'])} episodes.json missing"
            shown, ci = "not run", missing[0] if missing[0].startswith("no --") else files
        elif tau["estimate"] is None:
            shown, ci = "undefined (all tied)", ""
        else:
            shown = f"{tau['estimate']:+.2f}"
            ci = "" if tau["low"] is None else f"[{tau['low']:+.2f}, {tau['high']:+.2f}]"
        rows.append(
            {"models": models, "metric": METRIC_NAMES[row["metric"]], "tau": shown, "95% CI": ci}
        )
    return format_table(rows, ["models", "metric", "tau", "95% CI"])


def _counts(claim: Mapping) -> str:
    """`"3 holds, 1 reversed, 2 inconclusive"` of a claim's comparisons ("" when not run)."""
    verdicts = [c["verdict"] for c in claim["comparisons"] if "verdict" in c]
    if not verdicts:
        return ""
    counts = ", ".join(f"{verdicts.count(v)} {v}" for v in ("holds", "reversed", "inconclusive"))
    if claim["missing"]:
        counts += f" of the {len(verdicts)} of {len(claim['comparisons'])} run"
    return counts


def _claim_section(claim: Mapping) -> list[str]:
    parts = [f"### {claim['name']}: {claim['statement']}", ""]
    if claim["missing"]:
        missing = claim["missing"]
        what = missing[0] if missing[0].startswith("no --") else "missing " + "; ".join(missing)
        parts.append(f"**not run**: {what}")
        if "partial" not in claim:
            return [*parts, ""]
        parts += [
            "",
            f"The comparisons whose two models ran ({_counts(claim)}) say "
            f"**{claim['partial']['verdict']}**; the claim needs them all.",
        ]
    else:
        n = len(claim["comparisons"])
        counts = f"{n} comparison{'s' if n > 1 else ''}: {_counts(claim)}"
        parts.append(f"**{claim['verdict']}** ({counts})")
    parts.append("")
    rows = []
    for c in claim["comparisons"]:
        if "verdict" not in c:
            continue
        metric, cited = c["metric"], c["cited"]
        rows.append(
            {
                "a - b": f"#{c['a']} - #{c['b']}",
                "metric": METRIC_NAMES[metric],
                "claimed": f"{'>' if c['side'] == 'above' else '<'} {c['threshold']:g}",
                "paper": "" if c["paper"] is None else _signed(c["paper"], metric),
                "text": "" if cited is None else _signed(cited, metric),
                "ours": _signed(c["ours"]["estimate"], metric),
                "95% CI": _ci(c["ours"], metric),
                "verdict": c["verdict"],
                "to decide": format_data_to_decide(c),
            }
        )
    return [*parts, format_table(rows), ""]


def render(result: Mapping, command: str) -> str:
    """`CLAIMS.md` from `compute`'s result."""
    claims = result["claims"]
    summary = [
        {
            "claim": c["name"],
            "table": c["table"],
            "verdict": c["verdict"],
            "comparisons": _counts(c),
        }
        for c in claims
    ]
    about = (
        f"All on {result['split']}. A difference is model a minus model b in percentage points "
        "(LN: in failures, the paper's on the 19,547 sub-trajectories of Landmark-RxR val unseen "
        "and ours on the landmarks of the split we ran, so only their signs compare), with a 95% "
        f"paired bootstrap interval ({result['draws']} draws, seed {result['seed']}: the "
        "episodes resampled together for both models, the seeds of each model apart). A "
        "comparison *holds* when its interval lies entirely on the claimed side of its "
        f'threshold (0, or {NO_BETTER_MARGIN:g} points for "no better than"), is *reversed* '
        "when it lies entirely on the other side and is *inconclusive* otherwise; a claim holds "
        "when all its comparisons hold and is reversed when any is reversed. `paper` is the "
        "difference in the paper's tables, `text` the one its text states where it states one. "
        "`to decide`: for an inconclusive comparison, how many times the data (episodes and "
        "seeds together) would put its interval off the threshold if the estimate stayed and "
        "the interval shrank as one over the square root of the data. A claim with a model "
        "missing gets no verdict; the comparisons whose two models ran are shown beside it, "
        "and Kendall's tau of a group with models missing is over the models that ran."
    )
    lines = [
        "# The paper's section 6.2 claims on our runs",
        "",
        f"Generated by `{command}` from the models' per-episode results; do not edit by hand.",
        "",
        about,
        "",
        "## How well the paper's order is reproduced",
        "",
        "Kendall's tau-b between the paper's values and ours over each group of models, with "
        "its 95% bootstrap interval:",
        "",
        _orderings_table(result["orderings"]),
        "",
        "## The claims",
        "",
        format_table(summary, ["claim", "table", "verdict", "comparisons"]),
        "",
    ]
    for claim in claims:
        lines += _claim_section(claim)
    hypotheses = result.get("hypotheses", [])
    if hypotheses:
        lines += [
            "## Hypotheses (not the paper's claims)",
            "",
            "Each tests, on a hypothesis row of the tables (not one of the paper's) or on the "
            "paper's rows rerun on another world, why a claim above does not hold here; the "
            "same statistics, no paper numbers.",
            "",
        ]
        for claim in hypotheses:
            lines += _claim_section(claim)
    return "\n".join(lines)


# ----------------------------------------------------------------------------- command line


@dataclasses.dataclass(frozen=True)
class Args:
    """The command line of `experiments.claims`."""

    out: Path
    """Where `CLAIMS.md` and `claims.json` go."""
    table2: Path | None = None
    """Table 2's run folder (`python -m experiments.table2 --out`); without it its claims
    are "not run"."""
    table3: Path | None = None
    """Tables 3 and 4's run folder (`python -m experiments.table3 --out`)."""
    table3_sub4: Path | None = None
    """Tables 3 and 4's hypothesis run on a world with about 4 sub-instructions per
    instruction (`--world.sub-paths 4 5 --world.rooms-on-path 3 5`), for the hypothesis
    `synthesized-pairs-with-four-sub-instructions` (its #8 and #9)."""
    draws: int = 4000
    """Bootstrap draws per comparison."""
    seed: int = 0
    """The bootstrap's seed (the same draws for every comparison)."""


def main(argv: Sequence[str] | None = None) -> int:
    args_list = list(sys.argv[1:] if argv is None else argv)
    args = cli(Args, args_list, description=__doc__, prog="python -m experiments.claims")
    if args.draws < 100:
        usage_error(f"--draws must be at least 100, got {args.draws}")
    folders = {table: getattr(args, table) for table in TABLES}
    for table, folder in folders.items():
        if folder is not None and not folder.is_dir():
            usage_error(f"{table_flag(table)} {folder}: no such folder")
    try:
        writable_dir(args.out)
        result = compute(folders, draws=args.draws, seed=args.seed)
    except (ConfigError, FileNotFoundError, KeyError, ValueError) as err:
        usage_error(str(err).strip("'\""))
    command = shlex.join(["python", "-m", "experiments.claims", *args_list])
    with faults.exit_on_fault():
        faults.write_atomic(
            args.out / "claims.json", json.dumps(result, indent=2) + "\n", what="the claims"
        )
        markdown = render(result, command)
        faults.write_atomic(args.out / "CLAIMS.md", markdown, what="the claims' Markdown")
    print(markdown)
    return 0


if __name__ == "__main__":
    sys.exit(main())
