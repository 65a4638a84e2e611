"""Every results table of the README and the docs, rendered from the committed results files.

    python -m experiments.report            # rewrite every marked region
    python -m experiments.report --check    # exit 1 naming each region that differs

A page asks for a table with a marked region,

    <!-- report:NAME -->
    ...
    <!-- /report:NAME -->

and this command replaces what lies between the two markers with `TABLES[NAME]` rendered from
`experiments/results/` (`result.json`, `table3.json`, `claims.json`, `r2r.json`,
`speaker.json`, ...). Nothing in a region is typed by hand, so a new run that changes a results
file changes the pages with it, and `--check` (run by `tests/experiments/test_report.py`) fails
while a page still shows the old numbers. The pages are `README.md` and `docs/**/*.md`.

Units: the synthetic-world tables (the paper's Tables 2-5) are in percent, mean ± std over
seeds, with LN a count of lost landmarks; the R2R tables are fractions, as the evaluator
prints them.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

from lrxr import paper
from lrxr.paper.claims import claim_verdict, format_data_to_decide
from lrxr.paper.tables import METRIC_NAMES
from lrxr.stats import Interval, verdict
from lrxr.tables import format_table

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "experiments" / "results"
# A marker starts its line: an indented one (as in a code example) is text.
REGION = re.compile(
    r"^(?P<open><!-- report:(?P<name>[\w-]+) -->\n)(?P<body>.*?)"
    r"^(?P<close><!-- /report:(?P=name) -->)",
    re.DOTALL | re.MULTILINE,
)
MARKER = re.compile(r"^<!-- /?report:([\w-]+) -->", re.MULTILINE)

__all__ = ["TABLES", "ReportError", "check", "main", "pages", "render_page"]


class ReportError(ValueError):
    """A results file that is missing or lacks a field, or a page with a bad region."""


def _read(results: Path, name: str) -> dict[str, Any]:
    path = results / name
    try:
        return json.loads(path.read_text())
    except FileNotFoundError:
        raise ReportError(f"{path}: results file not found") from None
    except json.JSONDecodeError as e:
        raise ReportError(f"{path}: not JSON ({e})") from None


def _field(record: Mapping, *keys: str, file: str) -> Any:
    """`record[k1][k2]...`, or a `ReportError` naming the file and the missing field."""
    value = record
    for i, key in enumerate(keys):
        if not isinstance(value, Mapping) or key not in value:
            raise ReportError(f"{file}: no field {'/'.join(keys[: i + 1])!r}")
        value = value[key]
    return value


# ---------------------------------------------------------------------------------------------
# Cells


def _pct(stats: Mapping, metric: str) -> str:
    """A synthetic-world cell: percent, mean ± std over seeds."""
    mean, std = stats["mean"][metric], stats["std"][metric]
    return f"{100 * mean:.1f} ± {100 * std:.1f}"


def _count(stats: Mapping, metric: str) -> str:
    mean, std = stats["mean"][metric], stats["std"][metric]
    return f"{mean:.0f} ± {std:.0f}"


def _frac(value: float | None) -> str:
    return "" if value is None else f"{value:.3f}"


# A cell that is a formatted number: `0.463`, `61.2 ± 4.2`, `+3.6 [-3.0, +10.4]`, `2147 of 8481`.
_NUMERIC = re.compile(r"^[-+−]?[\d,.]+( ± [\d.]+| \[[-+\d., ]+\]| of [\d,]+)?$")


def _table(rows: Sequence[Mapping[str, Any]], columns: Sequence[str]) -> str:
    """A pipe table whose columns of formatted numbers (and blanks) are right-aligned."""
    right = [
        c
        for c in columns
        if any(str(row.get(c, "")).strip() for row in rows)
        and all(_NUMERIC.match(str(row.get(c, ""))) or row.get(c) in ("", None) for row in rows)
    ]
    return format_table(rows, columns, right=right)


# ---------------------------------------------------------------------------------------------
# The paper's tables on the synthetic world (Tables 2-5)

TABLE3_MAIN = "table3_il3000_rl1500"
TABLE2_MAIN = "table2_il3000"
# Tables 3 and 4 on real R2R (issue 36's campaign) and its claims beside the synthetic world's.
TABLE3_R2R = "table3_r2r"
CLAIMS_R2R = "claims_r2r"
# Issue 36's follow-up: the same checkpoints rescored on the aligner's val sub-paths.
TABLE3_R2R_ALIGNED = "table3_r2r_aligned_val"
CLAIMS_R2R_ALIGNED = "claims_r2r_aligned_val"
CLAIMS_COLUMNS = {
    "synthetic world": "claims_il3000_rl1500",
    "synthetic, 1,000 unseen": "claims_il3000_rl1500_unseen1000",
    "real R2R": CLAIMS_R2R,
    "real R2R, aligned val sub-paths": CLAIMS_R2R_ALIGNED,
}
README_COLUMNS = {k: CLAIMS_COLUMNS[k] for k in ("synthetic world", "real R2R")}
REINIT = (("sa", "SA"), ("ssa", "SSA"))


def _models(folder: str, table: str, results: Path) -> tuple[dict, dict]:
    data = _read(results, f"{folder}/{table}.json")
    return _field(data, "results", file=f"{folder}/{table}.json"), data.get("paper", {})


def _model_label(number: str, table: str) -> str:
    """`#N`, marked when the row is not one of the paper's (`TableSpec.hypotheses`)."""
    return f"#{number}" if int(number) in paper.published(table) else f"#{number} (hypothesis)"


def table3_rows(folder: str, results: Path) -> str:
    """Tables 3 + 4 on val_unseen: standard metrics and re-initialization, mean ± std."""
    found, _ = _models(folder, "table3", results)
    rows = []
    for number, record in found.items():
        stats = _field(record, "splits", "val_unseen", file=f"{folder}/table3.json")
        rows.append(
            {
                "#": _model_label(number, "table3"),
                "pairs": record["label"],
                "RL reward": record["reward"] or "-",
                "nDTW": _pct(stats, "ndtw"),
                "SDTW": _pct(stats, "sdtw"),
                "SR": _pct(stats, "sr"),
                **{name: _pct(stats, key) for key, name in REINIT},
                "LN": _count(stats, "ln"),
            }
        )
    return _table(rows, ["#", "pairs", "RL reward", "nDTW", "SDTW", "SR", "SA", "SSA", "LN"])


def reinit_readings(human: str, aligned: str, results: Path) -> str:
    """The same checkpoints' Table 4 metrics on val_unseen under two sets of sub-paths: the
    human ones (`human`'s `table3.json`) and the aligner's (`aligned`'s, a `--rescore` of
    it), mean ± std over seeds."""
    found, _ = _models(human, "table3", results)
    other, _ = _models(aligned, "table3", results)
    rows = []
    for number, record in found.items():
        if number not in other:
            continue
        a = _field(record, "splits", "val_unseen", file=f"{human}/table3.json")
        b = _field(other[number], "splits", "val_unseen", file=f"{aligned}/table3.json")
        row = {"#": _model_label(number, "table3"), "pairs": record["label"]}
        for key, name in (*REINIT, ("ln", "LN")):
            cell = _count if key == "ln" else _pct
            row[f"{name} human"], row[f"{name} aligned"] = cell(a, key), cell(b, key)
        rows.append(row)
    return _table(rows, list(rows[0]))


def table3_with_paper(folder: str, results: Path) -> str:
    """Table 3's val_unseen SR and Table 4's SA beside the paper's published values."""
    found, _ = _models(folder, "table3", results)
    published = paper.published("table3")
    published4 = paper.published("table4")
    rows = []
    for number, record in found.items():
        if int(number) not in published:
            continue
        stats = record["splits"]["val_unseen"]
        rows.append(
            {
                "#": f"#{number}",
                "pairs": record["label"],
                "RL reward": record["reward"] or "-",
                "SR": _pct(stats, "sr"),
                "paper SR": f"{published[int(number)]['val_unseen']['sr']:.1f}",
                "SA": _pct(stats, "sa"),
                "paper SA": f"{published4[int(number)]['val_unseen']['sa']:.1f}",
            }
        )
    return _table(rows, ["#", "pairs", "RL reward", "SR", "paper SR", "SA", "paper SA"])


def table2_rows(folder: str, results: Path) -> str:
    """Table 2 on the R2R-style val_unseen, mean ± std, with the paper's SR."""
    found, paper_rows = _models(folder, "table2", results)
    rows = []
    for number, record in found.items():
        stats = _field(record, "splits", "val_unseen", file=f"{folder}/table2.json")
        published = paper_rows.get(number, {}).get("val_unseen", {}).get("sr")
        rows.append(
            {
                "#": f"#{number}",
                "pairs": record["label"],
                "nDTW": _pct(stats, "ndtw"),
                "SDTW": _pct(stats, "sdtw"),
                "SR": _pct(stats, "sr"),
                "SPL": _pct(stats, "spl"),
                "paper SR": "n/a" if published is None else f"{published:.1f}",
            }
        )
    return _table(rows, ["#", "pairs", "nDTW", "SDTW", "SR", "SPL", "paper SR"])


def table2_real(results: Path) -> str:
    """Table 2 #1 on real R2R (one seed, geometric features) beside the paper's #1."""
    found, paper_rows = _models("table2_real", "table2", results)
    rows = []
    for number, record in found.items():
        for split in ("val_seen", "val_unseen"):
            mean = record["splits"][split]["mean"]
            published = paper_rows[number][split]
            rows.append(
                {
                    "#": f"#{number} {record['label']}",
                    "split": split,
                    **{k: f"{100 * mean[m]:.1f}" for m, k in _R2R_METRICS},
                    **{f"paper {k}": f"{published[m]:.1f}" for m, k in _R2R_METRICS},
                }
            )
    names = [k for _, k in _R2R_METRICS]
    return _table(rows, ["#", "split", *names, *[f"paper {k}" for k in names]])


_R2R_METRICS = (("ndtw", "nDTW"), ("sdtw", "SDTW"), ("sr", "SR"))


def table5(results: Path) -> str:
    """Table 5 (en-RxR val unseen) beside the lrxr rows it compares, on the synthetic world."""
    found, _ = _models(TABLE3_MAIN, "table3", results)
    rows = [
        {
            "model": f"{_TABLE5_NAMES.get(name, name)} (paper, Table 5)",
            **{k: f"{cells[m]:.1f}" for m, k in _R2R_METRICS},
        }
        for name, cells in paper.TABLE5.items()
    ]
    for number in (17, 18):
        stats = found[str(number)]["splits"]["val_unseen"]["mean"]
        rows.append(
            {
                "model": f"lrxr #{number}, {found[str(number)]['reward']} (synthetic world)",
                **{k: f"{100 * stats[m]:.1f}" for m, k in _R2R_METRICS},
            }
        )
    return _table(rows, ["model", "nDTW", "SDTW", "SR"])


# The transcription's row names, as the paper prints them.
_TABLE5_NAMES = {
    "RCM_rxr": "RCM^rxr",
    "ours_soft (#17)": "#17, soft focal",
    "ours_hard (#18)": "#18, hard focal",
}


# ---------------------------------------------------------------------------------------------
# Claims


def _interval(ours: Mapping, digits: int = 1) -> str:
    return f"{ours['estimate']:+.{digits}f} [{ours['low']:+.{digits}f}, {ours['high']:+.{digits}f}]"


def claims(folder: str, results: Path, *, hypotheses: bool = False) -> str:
    """Each claim's paired comparisons on val_unseen: the paper's difference beside ours with
    its 95% paired bootstrap interval, and the verdict."""
    data = _read(results, f"{folder}/claims.json")
    rows = []
    for claim in _field(
        data, "hypotheses" if hypotheses else "claims", file=f"{folder}/claims.json"
    ):
        for comparison in claim["comparisons"]:
            if comparison.get("ours") is None:  # a model the run did not have
                continue
            rows.append(
                {
                    "claim": claim["name"],
                    "comparison": f"#{comparison['a']} − #{comparison['b']}",
                    "metric": METRIC_NAMES[comparison["metric"]],
                    "paper": "" if comparison["paper"] is None else f"{comparison['paper']:+.1f}",
                    "ours [95% CI]": _interval(comparison["ours"]),
                    "verdict": comparison["verdict"],
                    "data to decide": format_data_to_decide(comparison),
                }
            )
    columns = ["claim", "comparison", "metric", "paper", "ours [95% CI]", "verdict"]
    return _table(rows, [*columns, "data to decide"])


def claim_verdicts(folder: str, results: Path, *, statements: bool = False) -> str:
    """One line per claim: its table and verdict (and, with `statements`, what it says)."""
    data = _read(results, f"{folder}/claims.json")
    rows = [
        {
            "claim": c["name"],
            "table": c["table"],
            "statement": c["statement"],
            "verdict": c["verdict"],
        }
        for c in _field(data, "claims", file=f"{folder}/claims.json")
    ]
    columns = ["claim", "table", *(["statement"] if statements else []), "verdict"]
    return _table(rows, columns)


def orderings(folder: str, results: Path) -> str:
    """Kendall's tau between the paper's order of the models and ours, with its interval."""
    data = _read(results, f"{folder}/claims.json")
    rows = [
        {
            "table": o["table"],
            "models": f"#{o['models'][0]}-#{o['models'][-1]}",
            "metric": METRIC_NAMES[o["metric"]],
            "tau [95% CI]": _interval(o["tau"], 2),
        }
        for o in _field(data, "orderings", file=f"{folder}/claims.json")
        if o.get("tau") is not None  # an ordering with a model the run did not have
    ]
    return _table(rows, ["table", "models", "metric", "tau [95% CI]"])


_VERDICT_COUNTS = ("holds", "reversed", "inconclusive")


def _verdict_cell(claim: Mapping) -> str:
    """`reversed (6 / 11 / 1)`: the claim's verdict and its comparisons' holds / reversed /
    inconclusive counts; for a claim with a model missing, what the comparisons that ran say."""
    verdicts = [c["verdict"] for c in claim["comparisons"] if "verdict" in c]
    counts = " / ".join(str(verdicts.count(v)) for v in _VERDICT_COUNTS)
    if not claim["missing"]:
        return f"{claim['verdict']} ({counts})"
    if "partial" not in claim:
        return "not run"
    n = len(claim["comparisons"])
    return f"not run; {len(verdicts)} of {n} ran: {claim['partial']['verdict']} ({counts})"


def _paper_cell(claim: Mapping) -> str:
    """What the paper's own table differences say of the claim, with the same rules."""
    verdicts = []
    for c in claim["comparisons"]:
        # The paper's difference as an interval of one point: the rules claims use.
        point = Interval(c["paper"], c["paper"], c["paper"], level=1.0, draws=0)
        verdicts.append(verdict(point, c["side"], c["threshold"]))
    counts = " / ".join(str(verdicts.count(v)) for v in _VERDICT_COUNTS)
    return f"{claim_verdict(verdicts)} ({counts})"


def claims_side_by_side(columns: Mapping[str, str], results: Path) -> str:
    """One line per claim of the paper: its verdict on the paper's own tables and on each run
    of `columns` (`{heading: claims folder}`), with the holds / reversed / inconclusive counts
    of its comparisons."""
    found = {
        heading: _field(
            _read(results, f"{folder}/claims.json"), "claims", file=f"{folder}/claims.json"
        )
        for heading, folder in columns.items()
    }
    first = next(iter(found.values()))
    rows = []
    for i, claim in enumerate(first):
        row = {"claim": claim["name"], "paper (its tables)": _paper_cell(claim)}
        for heading, claims_of in found.items():
            if claims_of[i]["name"] != claim["name"]:
                raise ReportError(f"{columns[heading]}/claims.json: claims in another order")
            row[heading] = _verdict_cell(claims_of[i])
        rows.append(row)
    return _table(rows, list(rows[0]))


def _tau_cell(ordering: Mapping) -> str:
    if ordering.get("tau") is not None:
        return _interval(ordering["tau"], 2)
    if "partial" in ordering and ordering["partial"]["tau"]["estimate"] is not None:
        models = ", ".join(f"#{m}" for m in ordering["partial"]["models"])
        return f"{_interval(ordering['partial']['tau'], 2)} over {models}"
    return "not run"


def orderings_side_by_side(columns: Mapping[str, str], results: Path) -> str:
    """Kendall's tau against the paper's order per group of models and metric, for each run
    of `columns` (over the models that ran where some did not)."""
    found = {
        heading: _field(
            _read(results, f"{folder}/claims.json"), "orderings", file=f"{folder}/claims.json"
        )
        for heading, folder in columns.items()
    }
    rows = []
    for i, ordering in enumerate(next(iter(found.values()))):
        row = {
            "models": f"#{ordering['models'][0]}-#{ordering['models'][-1]}",
            "metric": METRIC_NAMES[ordering["metric"]],
        }
        for heading, orderings_of in found.items():
            row[heading] = _tau_cell(orderings_of[i])
        rows.append(row)
    return _table(rows, list(rows[0]))


def curves(results: Path, folder: str = "curves") -> str:
    """Each learning curve: its phase, its last step, its final seed-mean val_seen SR and the
    gain over the plateau rule's window."""
    data = _read(results, f"{folder}/curves.json")
    rule = _field(data, "rule", file=f"{folder}/curves.json")
    metric = rule["metric"]
    rows = []
    for name, curve in data["curves"].items():
        records = curve["records"]
        last = records[-1]
        before = [r for r in records if r["step"] <= last["step"] - curve["window"]]
        gain = last[metric] - before[-1][metric] if before else None
        rows.append(
            {
                "curve": name,
                "last step": last["step"],
                "cap": curve["cap"],
                "stopped": "no (cap)" if curve["stop"] is None else f"at {curve['stop']}",
                f"{metric} (%)": f"{100 * last[metric]:.1f}",
                f"gain over the last {curve['window']} (points)": (
                    "" if gain is None else f"{100 * gain:+.1f}"
                ),
            }
        )
    return _table(rows, list(rows[0]))


# ---------------------------------------------------------------------------------------------
# Real data: R2R, the speaker, augmentation

R2R_RUNS = (
    "r2r_il2000_rl3000",
    "r2r_il2000_rl1500",
    "r2r_h512",
    "r2r_augmented",
    "r2r_augmented_rl3000",
)
FOLLOWER = "lrxr (geometric, IL+RL)"
FOLLOWER_COLUMN = "lrxr follower (geometric features)"
_R2R_COLUMNS = ("sr", "spl", "ndtw")


def _run_label(config: Mapping) -> str:
    train = config["train"]
    label = f"lrxr, IL {train['il']['iterations']} + RL {train['rl']['iterations']}"
    if config["policy"]["hidden"] != 256:
        label += f", LSTM hidden {config['policy']['hidden']}"
    if config.get("augmented"):
        label += f", + speaker-augmented pairs (share {config['augmented_share']})"
    return label


def _short(split: str) -> str:
    """`val_unseen` as a column header: `unseen` (the tables say they are the val splits)."""
    return split.removeprefix("val_")


def _r2r_row(agent: str, splits: Mapping[str, Mapping], *, name: str = "agent") -> dict:
    row = {name: agent}
    for split in ("val_seen", "val_unseen"):
        for metric in _R2R_COLUMNS:
            value = splits.get(split, {}).get(metric)
            row[f"{_short(split)} {METRIC_NAMES[metric]}"] = _frac(value)
    row["TL (m)"] = f"{splits['val_unseen']['tl']:.1f}" if "tl" in splits["val_unseen"] else ""
    return row


def _history_splits(record: Mapping) -> dict[str, dict]:
    splits: dict[str, dict] = {}
    for key, value in record.items():
        if "/" in key:
            split, metric = key.split("/", 1)
            splits.setdefault(split, {})[metric] = value
    return splits


def r2r_follower(results: Path) -> str:
    """The R2R follower runs on geometric features, whole val splits (the IL phase's end on a
    prefix of each)."""
    rows = []
    for run in R2R_RUNS:
        data = _read(results, f"{run}/r2r.json")
        follower = _field(data, "r2r", FOLLOWER, file=f"{run}/r2r.json")
        label = _run_label(data["config"]).removeprefix("lrxr, ")
        rows.append(_r2r_row(label, follower, name=FOLLOWER_COLUMN))
    # The IL phase's end, validated on a prefix of each split during training.
    data = _read(results, "r2r_il2000_rl1500/r2r.json")
    after_il = data["after_il"]
    if after_il is not None:
        prefix = data["config"]["loop"]["eval_max_episodes"]
        label = f"after IL {after_il['step']} (first {prefix} of each split)"
        rows.append(_r2r_row(label, _history_splits(after_il), name=FOLLOWER_COLUMN))
    return _table(rows, list(rows[0]))


def r2r_baselines(results: Path) -> str:
    """The learning-free baselines (whole val splits) and the published agents the results
    files quote, with the features each sees."""
    data = _read(results, f"{R2R_RUNS[0]}/r2r.json")
    rows = [
        {"agent": agent, "features": data["features"][agent], **_r2r_row(agent, splits)}
        for agent, splits in _field(data, "r2r", file=f"{R2R_RUNS[0]}/r2r.json").items()
        if agent != FOLLOWER
    ]
    for anchor in data["anchors"]:
        splits = {
            "val_seen": {"sr": anchor["val_seen_sr"]},
            "val_unseen": {"sr": anchor["val_unseen_sr"]},
        }
        for key, value in anchor["other"].items():
            split, metric = key.split("/")
            splits[split][metric] = value
        agent = f"{anchor['agent']} ({anchor['source']})"
        rows.append({"agent": agent, "features": anchor["features"], **_r2r_row(agent, splits)})
    return _table(rows, list(rows[0]))


def r2r_summary(results: Path) -> str:
    """The front page's R2R table: each follower run's val_unseen SR, SPL and nDTW."""
    rows = []
    for run in R2R_RUNS:
        data = _read(results, f"{run}/r2r.json")
        unseen = _field(data, "r2r", FOLLOWER, "val_unseen", file=f"{run}/r2r.json")
        rows.append(
            {
                FOLLOWER_COLUMN: _run_label(data["config"]).removeprefix("lrxr, "),
                **{f"val_unseen {METRIC_NAMES[m]}": _frac(unseen[m]) for m in _R2R_COLUMNS},
            }
        )
    return _table(rows, list(rows[0]))


def r2r_reinit(results: Path, run: str = "r2r_il2000_rl3000") -> str:
    """FG-R2R val_unseen with re-initialization: SA, SSA and the landmarks lost."""
    data = _read(results, f"{run}/r2r.json")
    rows = []
    for agent, splits in _field(data, "fgr2r", file=f"{run}/r2r.json").items():
        s = splits["val_unseen"]
        rows.append(
            {
                "agent": agent,
                "SA": _frac(s["sa"]),
                "SSA": _frac(s["ssa"]),
                "LN": f"{s['ln']:.0f} of {s['landmarks']:.0f}",
                "LN %": f"{100 * s['ln_rate']:.1f}",
            }
        )
    return _table(rows, ["agent", "SA", "SSA", "LN", "LN %"])


def r2r_rewards(results: Path) -> str:
    """The RL rewards from one IL checkpoint, mean ± std over seeds."""
    data = _read(results, "r2r_rewards/rewards.json")

    def cells(splits: Mapping, *, spread: bool = True) -> dict:
        row = {}
        for split, metrics in (("val_unseen", _R2R_COLUMNS), ("val_seen", ("sr",))):
            for metric in metrics:
                mean, std = splits[split]["mean"][metric], splits[split]["std"][metric]
                text = f"{mean:.3f} ± {std:.3f}" if spread else f"{mean:.3f}"
                row[f"{_short(split)} {METRIC_NAMES[metric]}"] = text
        return row

    # The IL start is one checkpoint that every seed branches from: one value, no spread.
    il = data["il"]
    rows = [{"RL reward": f"IL start (step {il['step']})", **cells(il["splits"], spread=False)}]
    for name, stage in _field(data, "rewards", file="r2r_rewards/rewards.json").items():
        rows.append({"RL reward": f"{name} ({data['rl_iterations']} RL)", **cells(stage["splits"])})
    return _table(rows, list(rows[0]))


def speaker(results: Path) -> str:
    """The speaker's corpus BLEU-4 and the human instructions' perplexity."""
    data = _read(results, "speaker/speaker.json")
    rows = [
        {
            "split": split,
            "paths": s["paths"],
            "BLEU-4": f"{s['bleu4']:.1f}",
            "perplexity": f"{s['perplexity']:.2f}",
        }
        for split, s in _field(data, "speaker", file="speaker/speaker.json").items()
    ]
    return _table(rows, ["split", "paths", "BLEU-4", "perplexity"])


def speaker_follower(results: Path) -> str:
    """An IL follower's SR on the speaker's instructions beside its SR on the human ones."""
    data = _read(results, "speaker/speaker.json")
    follower = _field(data, "follower", file="speaker/speaker.json")
    rows = []
    for split, by in follower["splits"].items():
        for source in ("human", "speaker"):
            rows.append(
                {
                    "split": split,
                    "instructions": f"{source} ({by[source]['instructions']})",
                    "SR": _frac(by[source]["sr"]),
                    "SPL": _frac(by[source]["spl"]),
                    "nDTW": _frac(by[source]["ndtw"]),
                }
            )
    return _table(rows, ["split", "instructions", "SR", "SPL", "nDTW"])


def table1(results: Path) -> str:
    """The paper's Table 1 statistics of the real R2R and FG-R2R splits."""
    rows = []
    for r in _read(results, "table1/statistics.json"):
        instructions = f"{r['instructions']:,}"
        if r["sub_instructions"]:
            instructions += f" ({r['sub_instructions']:,} sub-instructions)"
        rows.append(
            {
                "split": r["split"],
                "instructions": instructions,
                "trajectories": f"{r['trajectories']:,}",
                "edges / trajectory": (
                    "(start only)" if r["avg_edges"] is None else f"{r['avg_edges']:.2f}"
                ),
                "words / instruction": f"{r['avg_words']:.2f}",
            }
        )
    return _table(rows, list(rows[0]))


# ---------------------------------------------------------------------------------------------
# The quickstart


def quickstart(results: Path, *, splits: Sequence[str] = ("val_seen", "val_unseen")) -> str:
    """The quickstart's default run beside the teacher and a random agent."""
    data = _read(results, "quickstart/metrics.json")
    rows = []
    for split in splits:
        for agent, m in _field(data, "results", split, file="quickstart/metrics.json").items():
            rows.append(
                {
                    "split": split,
                    "agent": agent,
                    **{k: f"{m[key]:.3f}" for key, k in _QUICKSTART},
                    "LN": f"{m['ln']:.0f}",
                }
            )
    return _table(rows, ["split", "agent", *[k for _, k in _QUICKSTART], "LN"])


_QUICKSTART = (
    ("sr", "SR"),
    ("ndtw", "nDTW"),
    ("sdtw", "SDTW"),
    ("spl", "SPL"),
    ("sa", "SA"),
    ("ssa", "SSA"),
)


# ---------------------------------------------------------------------------------------------
# Training throughput (issue 34): paired benchmark rows and the equivalence checks

THROUGHPUT = "throughput"
# (file stem, the lever it measures, its baseline, kept on main)
LEVERS = (
    (
        "dropout_quickstart",
        "hash dropout instead of threefry (`kernels.dropout`)",
        "1af63f5",
        "yes",
    ),
    (
        "encoder_quickstart",
        "length-grouped batch encoder (`bda8fea`)",
        "the dropout commit (0835a6a)",
        "no",
    ),
)


def _paired(results: Path, stem: str) -> list[dict]:
    """The candidate rows of one `benchmarks/paired.py --json` file, by phase."""
    rows = _read(results, f"{THROUGHPUT}/{stem}.json")
    return [r for r in rows if r["side"] == "candidate"]


def _ratio(row: Mapping) -> str:
    low, high = row["speedup_range"]
    return f"{row['median_speedup']:.2f} [{low:.2f}, {high:.2f}]"


def throughput_levers(results: Path) -> str:
    """Each lever's paired ratio on the quickstart's update: the median of the alternating
    rounds' baseline / candidate seconds with their range, and the same of CPU seconds."""
    rows = []
    for stem, lever, baseline, kept in LEVERS:
        for row in _paired(results, stem):
            rows.append(
                {
                    "lever": lever,
                    "phase": row["phase"].upper(),
                    "against": baseline,
                    "speedup (median [range])": _ratio(row),
                    "CPU speedup": f"{row['cpu_speedup']:.2f}",
                    "load": f"{row['load_1m']:.1f}",
                    "kept": kept,
                }
            )
    return _table(rows, list(rows[0]))


def throughput_final(results: Path) -> str:
    """Episodes per second of the final update against the starting main, at both sizes."""
    rows = []
    for stem, size in (
        ("dropout_quickstart", "quickstart / tables (368k)"),
        ("final_r2r", "R2R follower (1.19M)"),
    ):
        every = _read(results, f"{THROUGHPUT}/{stem}.json")
        for row in (r for r in every if r["side"] == "candidate"):
            base = next(r for r in every if r["side"] == "baseline" and r["phase"] == row["phase"])
            rows.append(
                {
                    "size": size,
                    "phase": row["phase"].upper(),
                    "episodes/s before": f"{base['episodes_per_s']:.1f}",
                    "episodes/s after": f"{row['episodes_per_s']:.1f}",
                    "speedup (median [range])": _ratio(row),
                    "CPU speedup": f"{row['cpu_speedup']:.2f}",
                    "load": f"{row['load_1m']:.1f}",
                }
            )
    return _table(rows, list(rows[0]))


def equivalence(results: Path) -> str:
    """The quickstart's default run before and after, 3 seeds each: after minus before."""
    data = _read(results, f"{THROUGHPUT}/equivalence.json")
    rows = [
        {
            "metric": r["metric"].upper(),
            "before (per seed)": ", ".join(f"{100 * v:.1f}" for v in r["before_per_seed"]),
            "after (per seed)": ", ".join(f"{100 * v:.1f}" for v in r["after_per_seed"]),
            "after - before [95%]": _points(r["after_minus_before"], r["low"], r["high"]),
            "0 or above in it": "yes" if r["equivalent_or_better"] else "no",
        }
        for r in _field(data, "rows", file=f"{THROUGHPUT}/equivalence.json")
    ]
    return _table(rows, list(rows[0]))


def _points(estimate: float, low: float, high: float) -> str:
    return f"{100 * estimate:+.1f} [{100 * low:+.1f}, {100 * high:+.1f}]"


def r2r_equivalence(results: Path) -> str:
    """The R2R follower at IL 2,000 + RL 1,500 before (committed) and after the change."""
    rows = []
    runs = (
        ("before (1af63f5)", "r2r_il2000_rl1500"),
        ("after (issue 34)", "r2r_il2000_rl1500_issue34"),
    )
    values = {}
    for label, folder in runs:
        data = _read(results, f"{folder}/r2r.json")
        agent = "lrxr (geometric, IL+RL)"
        values[label] = _field(data, "r2r", agent, "val_unseen", file=f"{folder}/r2r.json")
    for metric in ("sr", "spl", "ndtw"):
        before, after = (values[label][metric] for label, _ in runs)
        rows.append(
            {
                "val_unseen": metric.upper() if metric != "ndtw" else "nDTW",
                "before": f"{before:.3f}",
                "after": f"{after:.3f}",
                "after - before": f"{after - before:+.3f}",
                "within 2 points or above": "yes" if after - before >= -0.02 else "no",
            }
        )
    return _table(rows, list(rows[0]))


# ---------------------------------------------------------------------------------------------
# The tables pages ask for, by region name

TABLES: dict[str, Callable[[Path], str]] = {
    "quickstart": quickstart,
    "quickstart-unseen": lambda r: quickstart(r, splits=("val_unseen",)),
    "table3": lambda r: table3_rows(TABLE3_MAIN, r),
    "table3-paper": lambda r: table3_with_paper(TABLE3_MAIN, r),
    "table3-unseen1000": lambda r: table3_rows("table3_il3000_rl1500_unseen1000", r),
    "table3-sub4": lambda r: table3_rows("table3_il3000_rl1500_sub4", r),
    "table3-sub4-unseen1000": lambda r: table3_rows("table3_il3000_rl1500_sub4_unseen1000", r),
    "table2": lambda r: table2_rows(TABLE2_MAIN, r),
    "table2-real": table2_real,
    "table5": table5,
    "claims": lambda r: claims("claims_il3000_rl1500", r),
    "claims-hypotheses": lambda r: claims("claims_il3000_rl1500", r, hypotheses=True),
    "claims-unseen1000": lambda r: claims("claims_il3000_rl1500_unseen1000", r),
    "claims-unseen1000-hypotheses": lambda r: claims(
        "claims_il3000_rl1500_unseen1000", r, hypotheses=True
    ),
    "claim-verdicts": lambda r: claims_side_by_side(README_COLUMNS, r),
    "claim-statements": lambda r: claim_verdicts("claims_il3000_rl1500", r, statements=True),
    "orderings": lambda r: orderings("claims_il3000_rl1500", r),
    "orderings-unseen1000": lambda r: orderings("claims_il3000_rl1500_unseen1000", r),
    "curves": curves,
    "curves-r2r": lambda r: curves(r, "curves_r2r"),
    "table3-r2r": lambda r: table3_rows(TABLE3_R2R, r),
    "table3-r2r-paper": lambda r: table3_with_paper(TABLE3_R2R, r),
    "table3-r2r-reinit-readings": lambda r: reinit_readings(TABLE3_R2R, TABLE3_R2R_ALIGNED, r),
    "claims-r2r": lambda r: claims(CLAIMS_R2R, r),
    "claims-r2r-side-by-side": lambda r: claims_side_by_side(CLAIMS_COLUMNS, r),
    "orderings-r2r-side-by-side": lambda r: orderings_side_by_side(CLAIMS_COLUMNS, r),
    "table1": table1,
    "throughput-levers": throughput_levers,
    "throughput-final": throughput_final,
    "equivalence": equivalence,
    "r2r-equivalence": r2r_equivalence,
    "r2r": r2r_follower,
    "r2r-baselines": r2r_baselines,
    "r2r-summary": r2r_summary,
    "r2r-reinit": r2r_reinit,
    "r2r-rewards": r2r_rewards,
    "speaker": speaker,
    "speaker-follower": speaker_follower,
    "archive-table3": lambda r: table3_rows("archive/table3_il400_rl200", r),
    "archive-table2": lambda r: table2_rows("archive/table2_il300", r),
}


# ---------------------------------------------------------------------------------------------
# Pages


def pages(root: Path = ROOT) -> list[Path]:
    """The pages that may hold regions: the README and every Markdown page under `docs/`."""
    return [root / "README.md", *sorted((root / "docs").rglob("*.md"))]


def render_page(text: str, results: Path, *, page: str = "page") -> str:
    """`text` with every region's body replaced by its table (a blank line either side)."""
    opened = MARKER.findall(text)
    spans = REGION.findall(text)
    if len(opened) != 2 * len(spans):
        raise ReportError(f"{page}: a report marker without its pair")

    def replace(match: re.Match) -> str:
        name = match["name"]
        if name not in TABLES:
            line = text.count("\n", 0, match.start()) + 1
            raise ReportError(
                f"{page}:{line}: unknown table {name!r} (known: {', '.join(sorted(TABLES))})"
            )
        try:
            body = TABLES[name](results)
        except (KeyError, IndexError, TypeError) as e:
            raise ReportError(
                f"{page}: table {name!r}: a results file lacks what it needs ({e!r})"
            ) from None
        return f"{match['open']}\n{body}\n\n{match['close']}"

    return REGION.sub(replace, text)


def check(root: Path = ROOT, results: Path = RESULTS) -> list[str]:
    """The regions whose text differs from what the results files give, as `page: NAME`."""
    stale = []
    for path in pages(root):
        text = path.read_text()
        rendered = render_page(text, results, page=str(path.relative_to(root)))
        if rendered != text:
            old = dict((m["name"], m["body"]) for m in REGION.finditer(text))
            for m in REGION.finditer(rendered):
                if old.get(m["name"]) != m["body"]:
                    stale.append(f"{path.relative_to(root)}: {m['name']}")
    return stale


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m experiments.report", description=__doc__)
    parser.add_argument(
        "--check", action="store_true", help="change nothing; exit 1 if a region is stale"
    )
    args = parser.parse_args(argv)
    try:
        if args.check:
            stale = check(ROOT, RESULTS)
            for line in stale:
                print(f"stale: {line} (run `python -m experiments.report`)", file=sys.stderr)
            return 1 if stale else 0
        for path in pages(ROOT):
            text = path.read_text()
            rendered = render_page(text, RESULTS, page=str(path.relative_to(ROOT)))
            if rendered != text:
                path.write_text(rendered)
                print(f"rendered {path.relative_to(ROOT)}")
    except ReportError as e:
        print(f"report.py: error: {e}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
