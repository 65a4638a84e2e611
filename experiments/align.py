"""Fine-grained pairs for R2R: split its instructions, align them to sub-paths, check both
against FG-R2R's human annotation, and write FG-R2R-format files.

    python -m experiments.align [--data DIR] [--out DIR] [--train-file PATH] [--seed S]
                                [--docs PATH]

On FG-R2R val_seen and val_unseen (`lrxr.data.load_fgr2r`) it measures, against the human
`chunk_view` (`lrxr.alignment.agreement`): with FG-R2R's own sub-instructions, the aligner
(`lrxr.alignment.align_sub_paths`, weights fitted on val_seen), the proportional cut and a
random monotone cut (`--seed`); with `split_instruction`'s sub-instructions, the aligner and
the proportional cut (boundaries matched by word position), and the splitter itself. It refits
the aligner's weights on val_seen and records whether the refit gives the committed ones.

It then splits and aligns every instruction of R2R train, val_seen and val_unseen
(`lrxr.alignment.aligned_record`), writes `FGR2R_<split>.json` (val splits to `--out`, train to
`--train-file`), reads each back with `load_fgr2r` and its path checks, and writes to `--out`
`alignment.json`, `ALIGNMENT.md` (rendered from it) and `COMMAND.md` (the command, commit,
wall times, the train file's SHA-256 and statistics). `--docs PATH` rewrites the tables between
the `<!-- alignment:start -->` / `<!-- alignment:end -->` lines of that page from the JSON.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import platform
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from lrxr import alignment
from lrxr.alignment import agreement
from lrxr.config import ConfigError, cli, usage_error, writable_dir
from lrxr.data import load_fgr2r
from lrxr.data.location import NO_DATA_MESSAGE, find_data_dir
from lrxr.graphs import load_graphs
from lrxr.tables import format_table

SPLITS = ("train", "val_seen", "val_unseen")
HUMAN_SPLITS = ("val_seen", "val_unseen")
FOLDS = 5
GOAL = {"exact": 0.70, "within_one": 0.95}
MARKERS = ("<!-- alignment:start -->", "<!-- alignment:end -->")


@dataclasses.dataclass(frozen=True)
class Args:
    """The command line of `experiments.align`."""

    data: Path | None = None
    """The data folder (`connectivity/`, `R2R/`, `FGR2R/`); default `$LRXR_DATA_DIR` or
    ../shared/data."""
    out: Path = Path("experiments/results/alignment")
    """Results folder: the JSON, the Markdown and the aligned val files."""
    train_file: Path = Path.home() / ".cache" / "lrxr" / "alignment" / "FGR2R_train.json"
    """Where the aligned R2R train file goes (large: not committed)."""
    seed: int = 0
    """Seed of the random monotone cut."""
    docs: Path | None = None
    """A Markdown page whose marked tables are rewritten from the JSON."""


def parse(argv: list[str] | None = None) -> Args:
    """The arguments, `data` resolved; a one-line error (status 2) naming a bad option."""
    args = cli(Args, argv, description=__doc__, prog="python -m experiments.align")
    data = args.data or find_data_dir()
    if data is None:
        usage_error(f"--data: {NO_DATA_MESSAGE}")
    args = dataclasses.replace(args, data=data)
    needed = [data / "R2R" / f"R2R_{s}.json" for s in SPLITS]
    needed += [data / "FGR2R" / f"FGR2R_{s}.json" for s in HUMAN_SPLITS]
    for path in needed:
        if not path.is_file():
            usage_error(f"--data: no {path.name} under {path.parent}")
    if args.train_file.name != "FGR2R_train.json":
        usage_error(f"--train-file: must be named FGR2R_train.json, got {args.train_file.name}")
    for option, folder in (("--out", args.out), ("--train-file", args.train_file.parent)):
        try:
            writable_dir(folder)
        except ConfigError as err:
            usage_error(f"{option}: {err}")
    if args.docs is not None and not args.docs.is_file():
        usage_error(f"--docs: no file {args.docs}")
    return args


def _cuts(episodes, graphs, rng) -> dict[str, agreement.Agreement]:
    """Agreement of each method with the human cuts of annotated FG-R2R episodes."""
    totals = {
        name: agreement.NO_AGREEMENT
        for name in ("aligner", "proportional", "random", "split_aligner", "split_proportional")
    }
    splitter = agreement.NO_SPLIT_AGREEMENT
    for episode in episodes:
        human = alignment.human_chunks(episode)
        n = len(episode.path)
        positions = alignment.path_positions(graphs, episode.scan, episode.path)
        subs = episode.sub_instructions
        words = [alignment.sentence_words(t) for t in subs]
        same = {
            "aligner": alignment.align_sub_paths(subs, positions, episode.heading),
            "proportional": agreement.proportional_chunks([len(w) for w in words], n),
            "random": agreement.random_chunks(rng, len(subs), n),
        }
        split = alignment.split_instruction(episode.instruction)
        split_words = [alignment.sentence_words(t) for t in split]
        other = {
            "split_aligner": alignment.align_sub_paths(split, positions, episode.heading),
            "split_proportional": agreement.proportional_chunks([len(w) for w in split_words], n),
        }
        for name, chunks in same.items():
            totals[name] += agreement.same_subs_agreement(chunks, human)
        for name, chunks in other.items():
            totals[name] += agreement.word_matched_agreement(split_words, chunks, words, human)
        splitter += agreement.split_agreement(split_words, words)
    return {name: total.summary() for name, total in totals.items()} | {
        "splitter": splitter.summary()
    }


def _cross_validated(episodes, graphs) -> dict:
    """The aligner's agreement on val_seen when each fold of paths (`path_id % FOLDS`) is cut
    with weights fitted on the other folds: a val_seen figure not measured on its own fit."""
    total = agreement.NO_AGREEMENT
    for fold in range(FOLDS):
        train = [e for e in episodes if e.path_id % FOLDS != fold]
        held_out = [e for e in episodes if e.path_id % FOLDS == fold]
        if not train or not held_out:  # a tiny data set: nothing to fit on or to score
            continue
        weights = alignment.fit_fgr2r_weights(train, graphs)
        for episode in held_out:
            positions = alignment.path_positions(graphs, episode.scan, episode.path)
            chunks = alignment.align_sub_paths(
                episode.sub_instructions, positions, episode.heading, weights=weights
            )
            total += agreement.same_subs_agreement(chunks, alignment.human_chunks(episode))
    return total.summary() | {"folds": FOLDS}


def _align_split(args: Args, split: str, graphs) -> dict:
    """Writes the aligned FG-R2R file of one R2R split, reads it back, returns its record."""
    started = time.perf_counter()
    records = json.loads((args.data / "R2R" / f"R2R_{split}.json").read_text())
    aligned = [
        alignment.aligned_record(r, alignment.path_positions(graphs, r["scan"], r["path"]))
        for r in records
    ]
    seconds = time.perf_counter() - started
    path = args.train_file if split == "train" else args.out / f"FGR2R_{split}.json"
    path.write_text(json.dumps(aligned))
    episodes = load_fgr2r(path, graphs)
    return {
        "file": str(path),
        "bytes": path.stat().st_size,
        "sha256": hashlib.sha256(path.read_bytes()).hexdigest(),
        "align_seconds": seconds,
        "statistics": alignment.cut_statistics(episodes),
    }


def run(args: Args) -> dict:
    """Everything the command measures and writes, as the JSON it stores."""
    started = time.perf_counter()
    graphs = load_graphs(args.data / "connectivity")
    human = {
        s: [
            e
            for e in load_fgr2r(args.data / "FGR2R" / f"FGR2R_{s}.json", graphs)
            if e.sub_paths is not None
        ]
        for s in HUMAN_SPLITS
    }
    refit = alignment.fit_fgr2r_weights(human["val_seen"], graphs)
    committed = alignment.weight_vector()
    rng = np.random.default_rng(args.seed)
    results = {
        "seed": args.seed,
        "weights": dict(zip(alignment.FEATURES, committed.tolist(), strict=True)),
        "refit_matches_committed": bool(np.array_equal(np.round(refit, 4), committed)),
        "agreement": {s: _cuts(episodes, graphs, rng) for s, episodes in human.items()},
        "val_seen_cross_validated": _cross_validated(human["val_seen"], graphs),
        "human_statistics": {s: alignment.cut_statistics(e) for s, e in human.items()},
        "aligned": {s: _align_split(args, s, graphs) for s in SPLITS},
    }
    results["wall_seconds"] = time.perf_counter() - started
    return results


METHODS = {
    "aligner": ("FG-R2R's", "aligner (weights fitted on val_seen)"),
    "proportional": ("FG-R2R's", "proportional cut (words)"),
    "random": ("FG-R2R's", "random monotone cut"),
    "split_aligner": ("split_instruction's", "aligner (weights fitted on val_seen)"),
    "split_proportional": ("split_instruction's", "proportional cut (words)"),
}


def _agreement_row(split: str, subs: str, method: str, summary: dict) -> dict:
    return {
        "split": split,
        "sub-instructions": subs,
        "cut": method,
        "boundaries": summary["boundaries"],
        "exact": summary["exact"],
        "within one": summary["within_one"],
        "mean IoU": summary["iou"],
    }


def _points(share: float) -> str:
    return f"{100 * share:.1f} points"


def render_tables(results: dict) -> str:
    """The agreement, splitter and statistics tables (Markdown) of a results JSON."""
    rows = []
    for split in HUMAN_SPLITS:
        for name, (subs, method) in METHODS.items():
            if split == "val_seen" and name == "aligner":
                folds = results["val_seen_cross_validated"]
                rows.append(
                    _agreement_row(
                        f"val_seen ({folds['folds']}-fold cross-validated)",
                        subs,
                        "aligner (weights fitted on the other folds)",
                        folds,
                    )
                )
            tuned = split == "val_seen" and name.endswith("aligner")
            label = split + (" (tuned on)" if tuned else "")
            rows.append(_agreement_row(label, subs, method, results["agreement"][split][name]))
    splitter = [
        {"split": s + (" (rules written on)" if s == "val_seen" else "")}
        | {k: results["agreement"][s]["splitter"][k] for k in ("instructions", "same_count")}
        | {k: results["agreement"][s]["splitter"][k] for k in ("precision", "recall", "f1")}
        for s in HUMAN_SPLITS
    ]
    stats = [
        {"file": f"FG-R2R {s} (human)"} | results["human_statistics"][s] for s in HUMAN_SPLITS
    ] + [{"file": f"aligned R2R {s}"} | results["aligned"][s]["statistics"] for s in SPLITS]
    headers = {
        "instructions": "instructions",
        "sub_instructions_mean": "sub-instr. / instr.",
        "sub_instructions_max": "max",
        "words_per_sub_mean": "words / sub-instr.",
        "sub_path_edges_mean": "edges / sub-path",
        "single_viewpoint_share": "one-viewpoint sub-paths",
    }
    unseen, seen = results["agreement"]["val_unseen"], results["agreement"]["val_seen"]
    ours, floor = unseen["aligner"], unseen["proportional"]
    goal = (
        f"Goal (issue 35): {GOAL['exact']:.0%} exact and {GOAL['within_one']:.0%} within one "
        f"viewpoint on val_unseen with FG-R2R's sub-instructions. The aligner: "
        f"{ours['exact']:.1%} exact ({_points(GOAL['exact'] - ours['exact'])} short) and "
        f"{ours['within_one']:.1%} within one ({_points(GOAL['within_one'] - ours['within_one'])}"
        f" short), {_points(ours['exact'] - floor['exact'])} and "
        f"{_points(ours['within_one'] - floor['within_one'])} above the proportional cut; on "
        f"val_seen {seen['aligner']['exact']:.1%} exact on its own fit, "
        f"{results['val_seen_cross_validated']['exact']:.1%} cross-validated. The whole "
        f"command ran in {results['wall_seconds']:.0f} s."
    )
    return "\n\n".join(
        [
            goal,
            "Agreement with FG-R2R's human sub-paths (shares of the human boundaries):\n\n"
            + format_table(rows),
            "The splitter against FG-R2R's sub-instructions (boundaries at the same word "
            "position):\n\n" + format_table(splitter, headers={"same_count": "same count"}),
            "Sub-instructions and sub-paths, human and aligned:\n\n"
            + format_table(stats, ["file", *headers], headers=headers, float_format=".2f"),
        ]
    )


def _commit() -> str:
    try:
        return subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, check=True
        ).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def _command_md(results: dict, argv: list[str]) -> str:
    train = results["aligned"]["train"]
    times = ", ".join(f"{s} {results['aligned'][s]['align_seconds']:.0f} s" for s in SPLITS)
    return (
        "# Sub-instructions and sub-paths for R2R (issue 35)\n\n"
        f"    python -m experiments.align {' '.join(argv)}\n\n"
        f"At commit {_commit()} on {platform.machine()} ({platform.node() or 'unknown host'}), "
        f"{results['wall_seconds']:.0f} s wall in all (splitting and aligning: {times}).\n\n"
        "`alignment.json` holds every figure, `ALIGNMENT.md` the tables rendered from it; "
        "`FGR2R_val_seen.json` and `FGR2R_val_unseen.json` are the aligned R2R val files.\n\n"
        "## The train file (not committed)\n\n"
        f"`FGR2R_train.json`: {train['bytes']:,} bytes, "
        f"`sha256 {train['sha256']}`, {train['statistics']['instructions']:,} instructions "
        f"({train['statistics']['sub_instructions_mean']:.2f} sub-instructions each, "
        f"{train['statistics']['sub_path_edges_mean']:.2f} edges per sub-path); made by the "
        "command above (`--train-file` says where), read back by `lrxr.data.load_fgr2r`.\n"
    )


def write_docs(page: Path, tables: str) -> None:
    """Replaces the text between the `MARKERS` lines of `page` with `tables`."""
    text = page.read_text()
    start, end = (text.find(m) for m in MARKERS)
    if start < 0 or end < start:
        raise ValueError(f"{page}: no {MARKERS[0]} ... {MARKERS[1]} block to rewrite")
    page.write_text(text[: start + len(MARKERS[0])] + "\n\n" + tables + "\n\n" + text[end:])


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    args = parse(argv)
    results = run(args)
    (args.out / "alignment.json").write_text(json.dumps(results, indent=2) + "\n")
    tables = render_tables(results)
    (args.out / "ALIGNMENT.md").write_text(
        "# Sub-paths aligned to sub-instructions, against FG-R2R's human annotation\n\n"
        + tables
        + "\n"
    )
    (args.out / "COMMAND.md").write_text(_command_md(results, argv))
    if args.docs is not None:
        write_docs(args.docs, tables)
    print(tables)
    print(
        f"wall time {results['wall_seconds']:.0f} s; refit matches the committed weights: "
        f"{results['refit_matches_committed']}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
