"""The claims of the paper's section 6.2 as data, and their verdicts on our table runs.

`CLAIMS` lists each claim as comparisons "model a beats model b on a val_unseen metric" (or
"a is no better than b"), with the paper's difference for each from its tables and, in `CITED`,
the one its text states; `HYPOTHESES` are claims of our own about hypothesis rows (no paper
numbers); `ORDERINGS` are the groups of models whose order Kendall's tau compares. `compute`
reads the tables' per-episode results and gives every comparison a 95% paired bootstrap
interval and a verdict (`lrxr.stats`). `experiments.claims` is the command line that writes
`CLAIMS.md`; its docstring spells out the verdict rules.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Literal, get_args

from lrxr import stats
from lrxr.config import ConfigError
from lrxr.paper import published
from lrxr.paper.episodes import ModelEpisodes, read_episodes
from lrxr.paper.spec import EPISODES_FILE

__all__ = [
    "CITED",
    "CLAIMS",
    "COUNTS",
    "EVERY_METRIC",
    "HYPOTHESES",
    "NO_BETTER_MARGIN",
    "ORDERINGS",
    "SPLIT",
    "TABLES",
    "Claim",
    "Comparison",
    "claim_verdict",
    "compute",
    "data_to_decide",
    "format_data_to_decide",
    "paper_difference",
    "paper_value",
    "table_flag",
]

SPLIT = "val_unseen"
LOWER_IS_BETTER = frozenset({"ln", "ln_rate"})
COUNTS = frozenset({"ln"})  # differences in counts; the other metrics in percentage points
NO_BETTER_MARGIN = 2.0  # percentage points
MIN_PARTIAL_MODELS = 3  # Kendall's tau over fewer models than this says nothing
# "table3_sub4": Tables 3 + 4 rerun on a world with about 4 sub-instructions per instruction (a
# hypothesis run: `experiments/results/table3_il3000_rl1500_sub4/COMMAND.md`).
TableName = Literal["table2", "table3", "table3_sub4"]
TABLES: tuple[TableName, ...] = get_args(TableName)


def table_flag(table: TableName) -> str:
    """The command-line flag that names a table's results folder (`--table3-sub4`)."""
    return "--" + table.replace("_", "-")


@dataclasses.dataclass(frozen=True)
class Comparison:
    """Model `a` against model `b` on one val_unseen metric."""

    a: int
    b: int
    metric: str


@dataclasses.dataclass(frozen=True)
class Claim:
    """One claim of section 6.2.

    Attributes:
      name: a short identifier.
      table: whose models it compares (Table 3 also stands for Table 4: the same rows).
      statement: what the paper claims, in our words.
      comparisons: the comparisons the claim is the conjunction of.
      relation: "beats" (a better than b on each) or "no_better" (a not better than b by more
        than `NO_BETTER_MARGIN`).
    """

    name: str
    table: TableName
    statement: str
    comparisons: tuple[Comparison, ...]
    relation: Literal["beats", "no_better"] = "beats"

    def paper_differences(self) -> dict[Comparison, float]:
        """Each comparison's `a - b` in the paper's tables (`paper_difference`)."""
        return {c: paper_difference(self.table, c) for c in self.comparisons}


EVERY_METRIC = ("ndtw", "sdtw", "sr", "sa", "ssa", "ln")


def _beats(a: int, others: Sequence[int], metrics: Sequence[str]) -> tuple[Comparison, ...]:
    return tuple(Comparison(a, b, m) for b in others for m in metrics)


CLAIMS: tuple[Claim, ...] = (
    Claim(
        "co-pairs-on-r2r",
        "table2",
        "#4 (R2R + co) is no better than #1 (R2R) on val_unseen SR: complete en-RxR pairs "
        "do not carry over to R2R's instruction domain",
        (Comparison(4, 1, "sr"),),
        relation="no_better",
    ),
    Claim(
        "sub-pairs-on-r2r",
        "table2",
        "#6 (R2R + sub) beats #1 (R2R) on val_unseen SR: sub pairs generalise across "
        "instruction domains",
        (Comparison(6, 1, "sr"),),
    ),
    Claim(
        "synthesized-pairs",
        "table3",
        "#8 (syn) beats #7 (sub), #9 (co) and #12 (syn + co) on every val_unseen metric",
        _beats(8, (7, 9, 12), EVERY_METRIC),
    ),
    Claim(
        "sub-and-complete",
        "table3",
        "#11 (sub + co) beats #9 (co) on val_unseen SR, SSA and LN",
        _beats(11, (9,), ("sr", "ssa", "ln")),
    ),
    Claim(
        "joint-granularity",
        "table3",
        "#13 (sub + syn + co) beats each of #7-#12 on every val_unseen metric",
        _beats(13, range(7, 13), EVERY_METRIC),
    ),
    Claim(
        "ndtw-reward",
        "table3",
        "#14 (nDTW reward) has the highest val_unseen nDTW of #14-#18, and the lowest SR and "
        "the most losses",
        (
            *_beats(14, range(15, 19), ("ndtw",)),
            *(Comparison(b, 14, m) for b in range(15, 19) for m in ("sr", "ln")),
        ),
    ),
    Claim(
        "soft-focal-reward",
        "table3",
        "#17 (soft focal) beats #14 (nDTW) on val_unseen SR, SSA and LN, and #16 (fidelity) "
        "on SSA and LN",
        (*_beats(17, (14,), ("sr", "ssa", "ln")), *_beats(17, (16,), ("ssa", "ln"))),
    ),
    Claim(
        "hard-focal-reward",
        "table3",
        "#18 (hard focal) beats #15 (goal) and #16 (fidelity) on val_unseen SR and LN",
        _beats(18, (15, 16), ("sr", "ln")),
    ),
)

# Not the paper's claims: hypotheses for why one of them did not hold on our runs, each over a
# hypothesis row of the tables (`experiments.table3.HYPOTHESES`); no paper numbers.
HYPOTHESES: tuple[Claim, ...] = (
    Claim(
        "goal-term-for-hard-focal",
        "table3",
        "#19 (hard focal + goal) beats #18 (hard focal) on val_unseen LN and SR: the hard focal "
        "reward pays for passing the critical points but not for stopping at the goal, and the "
        "goal term adds that",
        _beats(19, (18,), ("ln", "sr")),
    ),
    Claim(
        "synthesized-pairs-with-four-sub-instructions",
        "table3_sub4",
        "on a world whose instructions have about 4 sub-instructions (Landmark-RxR's count; the "
        "default world has 2.8, and an instruction of 2 gives no synthesized pair), #8 (syn) "
        "beats #9 (co) on every val_unseen metric, as the paper's synthesized-pairs claim says",
        _beats(8, (9,), EVERY_METRIC),
    ),
)

# The differences the text of section 6.2 states (a - b), where it states one.
CITED: Mapping[Comparison, float] = {
    Comparison(6, 1, "sr"): 7.1,
    Comparison(11, 9, "sr"): 5.5,
    Comparison(11, 9, "ssa"): 3.5,  # Table 4: 47.1 - 43.8 = 3.3
    Comparison(11, 9, "ln"): -700.0,
    Comparison(17, 14, "sr"): 33.7 - 29.3,
    Comparison(17, 14, "ssa"): 53.3 - 52.6,
    Comparison(17, 14, "ln"): 5173.0 - 5500.0,
    Comparison(17, 16, "ssa"): 53.3 - 52.5,
    Comparison(17, 16, "ln"): 5173.0 - 5309.0,
    Comparison(18, 15, "sr"): 34.9 - 32.7,
    Comparison(18, 15, "ln"): -416.0,
    Comparison(18, 16, "sr"): 1.3,
    Comparison(18, 16, "ln"): -358.0,
}

# Kendall's tau between the paper's order and ours: (table, models, metrics).
ORDERINGS: tuple[tuple[TableName, tuple[int, ...], tuple[str, ...]], ...] = (
    ("table2", tuple(range(1, 7)), ("sr", "ndtw")),
    ("table3", tuple(range(7, 14)), ("sr", "ndtw", "sa", "ln")),
    ("table3", tuple(range(14, 19)), ("sr", "ndtw", "sa", "ln")),
)


def paper_value(table: TableName, model: int, metric: str) -> float:
    """The paper's val_unseen value (Table 3's rows also carry Table 4's metrics)."""
    if table == "table2":
        return published("table2")[model][SPLIT][metric]
    return {**published("table3")[model][SPLIT], **published("table4")[model][SPLIT]}[metric]


def paper_difference(table: TableName, comparison: Comparison) -> float:
    """`a - b` in the paper's tables (percentage points; LN a count)."""
    a = paper_value(table, comparison.a, comparison.metric)
    return round(a - paper_value(table, comparison.b, comparison.metric), 6)


def _side(claim: Claim, metric: str) -> tuple[Literal["above", "below"], float]:
    """Where the claim puts the difference a - b (`lrxr.stats.verdict`'s side and threshold)."""
    lower = metric in LOWER_IS_BETTER
    if claim.relation == "beats":
        return ("below" if lower else "above"), 0.0
    return ("above", -NO_BETTER_MARGIN) if lower else ("below", NO_BETTER_MARGIN)


# ----------------------------------------------------------------------------- computing


class _Runs:
    """The `episodes.json` of each table model, read once; a missing file is remembered."""

    def __init__(self, folders: Mapping[TableName, Path | None]):
        self.folders = folders
        self.read: dict[tuple[str, int], ModelEpisodes | None] = {}

    def path(self, table: TableName, model: int) -> Path | None:
        folder = self.folders.get(table)
        return None if folder is None else folder / f"model{model}" / EPISODES_FILE

    def missing(self, table: TableName, models: Sequence[int]) -> list[str]:
        """What is missing for `models`: the files, or the table folder."""
        if self.folders.get(table) is None:
            return [f"no {table_flag(table)} folder given"]
        return [str(self.path(table, m)) for m in models if self.get(table, m) is None]

    def ran(self, table: TableName, models: Sequence[int]) -> list[int]:
        """The `models` whose episodes exist (none when the table folder is not given)."""
        if self.folders.get(table) is None:
            return []
        return [m for m in models if self.get(table, m) is not None]

    def get(self, table: TableName, model: int) -> ModelEpisodes | None:
        if (table, model) not in self.read:
            path = self.path(table, model)
            found = read_episodes(path) if path is not None and path.exists() else None
            if found is not None and found.model != model:
                raise ConfigError(f"{path}: holds model #{found.model}, not #{model}")
            self.read[table, model] = found
        return self.read[table, model]

    def metrics(self, table: TableName, models: Sequence[int], metric: str) -> list:
        """The models' `lrxr.stats.Pooled` val_unseen `metric`, checked to share episodes."""
        splits = [self.get(table, m).split(SPLIT) for m in models]
        for other in splits[1:]:
            if other.instruction_ids != splits[0].instruction_ids:
                raise ConfigError(
                    f"{other.path} and {splits[0].path}: {SPLIT} scored on different episodes"
                )
        return [s.metric(metric) for s in splits]


def _units(metric: str) -> float:
    return 1.0 if metric in COUNTS else 100.0


def _scaled(interval: stats.Interval, factor: float) -> stats.Interval:
    return dataclasses.replace(
        interval,
        estimate=factor * interval.estimate,
        low=factor * interval.low,
        high=factor * interval.high,
    )


def claim_verdict(verdicts: Sequence[str]) -> str:
    """A claim's verdict from its comparisons': reversed if any is, holds if all do."""
    if "reversed" in verdicts:
        return "reversed"
    return "holds" if all(v == "holds" for v in verdicts) else "inconclusive"


def compute(folders: Mapping[TableName, Path | None], *, draws: int = 4000, seed: int = 0) -> dict:
    """Every claim's and ordering's result over the table folders (`{"table2": DIR, ...}`),
    as the JSON `claims.json` holds. Every bootstrap uses `seed`: deterministic."""
    runs = _Runs(folders)
    options = dict(draws=draws, seed=seed)
    orderings = []
    for table, models, metrics in ORDERINGS:
        missing = runs.missing(table, models)
        for metric in metrics:
            row = {"table": table, "models": list(models), "metric": metric, "missing": missing}
            if not missing:
                row["tau"] = _tau(table, models, metric, runs, options)
            else:
                ran = runs.ran(table, models)
                if len(ran) >= MIN_PARTIAL_MODELS:
                    row["partial"] = {
                        "models": ran,
                        "tau": _tau(table, ran, metric, runs, options),
                    }
            orderings.append(row)
    claims = [_claim_record(claim, runs, options, paper=True) for claim in CLAIMS]
    hypotheses = [_claim_record(claim, runs, options, paper=False) for claim in HYPOTHESES]
    return {
        "split": SPLIT,
        "draws": draws,
        "seed": seed,
        "orderings": orderings,
        "claims": claims,
        "hypotheses": hypotheses,
    }


def _claim_record(claim: Claim, runs: _Runs, options: Mapping, *, paper: bool) -> dict:
    """One claim's comparisons and verdict (the paper's differences beside ours with `paper`)."""
    models = sorted({n for c in claim.comparisons for n in (c.a, c.b)})
    missing = runs.missing(claim.table, models)
    record = {
        "name": claim.name,
        "table": claim.table,
        "statement": claim.statement,
        "relation": claim.relation,
        "missing": missing,
        "verdict": "not run",
        "comparisons": [],
    }
    differences = claim.paper_differences() if paper else {}
    for comparison in claim.comparisons:
        side, threshold = _side(claim, comparison.metric)
        row = {
            **dataclasses.asdict(comparison),
            "paper": differences.get(comparison),
            "cited": CITED.get(comparison),
            "side": side,
            "threshold": threshold,
        }
        if set(runs.ran(claim.table, (comparison.a, comparison.b))) == {comparison.a, comparison.b}:
            a, b = runs.metrics(claim.table, (comparison.a, comparison.b), comparison.metric)
            found = _scaled(stats.paired_difference(a, b, **options), _units(comparison.metric))
            row["ours"] = dataclasses.asdict(found)
            row["verdict"] = stats.verdict(found, side, threshold)
            if row["verdict"] == "inconclusive":
                row["data_to_decide"] = data_to_decide(found, threshold)
        record["comparisons"].append(row)
    verdicts = [c["verdict"] for c in record["comparisons"] if "verdict" in c]
    if not missing:
        record["verdict"] = claim_verdict(verdicts)
    elif verdicts:
        # A partial campaign: what the comparisons whose two models ran say, never the claim's
        # verdict (which needs them all).
        record["partial"] = {"verdict": claim_verdict(verdicts), "run": len(verdicts)}
    return record


def _tau(table: TableName, models: Sequence[int], metric: str, runs: _Runs, options) -> dict:
    reference = [paper_value(table, m, metric) for m in models]
    tau = stats.tau_interval(reference, runs.metrics(table, models, metric), **options)
    # NaN (every value tied, as with identical models) is null in JSON.
    return {k: None if v != v else v for k, v in dataclasses.asdict(tau).items()}


def data_to_decide(interval: stats.Interval, threshold: float) -> float | None:
    """How many times the data (episodes and seeds together) an inconclusive comparison needs
    before its interval leaves `threshold`, if the estimate stayed where it is and the
    interval shrank as one over the square root of the data; None for an estimate at the
    threshold (no amount decides it)."""
    gap = interval.estimate - threshold
    if gap == 0:
        return None
    reach = interval.estimate - interval.low if gap > 0 else interval.high - interval.estimate
    return max(1.0, (reach / abs(gap)) ** 2)


def format_data_to_decide(comparison: Mapping) -> str:
    """A comparison record's `data_to_decide` as a table cell (`4.0x`); blank for a decided
    comparison, or a record written before the estimate existed."""
    if comparison.get("verdict") != "inconclusive" or "data_to_decide" not in comparison:
        return ""
    factor = comparison["data_to_decide"]
    if factor is None:
        return "never (estimate at the threshold)"
    return "> 100x" if factor > 100 else f"{factor:.1f}x"
