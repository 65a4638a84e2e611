"""The paper's Tables 3 and 4: which training pairs help, which RL reward.

    python -m experiments.table3 [--models 7,13,17] [--seeds 3] [--fast | --paper] [--out DIR]
                                 [--data real --data-dir DIR]
                                 [--data r2r-aligned --aligned FILE --data-dir DIR]
                                 [--train.il.iterations 800 --policy.hidden 128 ...]

Models #7 to #13 are trained by imitation learning (student forcing) on Landmark-RxR pairs: sub
pairs (sub-instruction, sub-path), synthesized pairs (consecutive sub pairs concatenated) and
complete pairs, alone and in every combination (#7 sub, #8 syn, #9 co, #10 sub + syn, #11 sub +
co, #12 syn + co, #13 sub + syn + co). Models #14 to #18 continue #13's IL phase (trained once
per seed, then branched) with REINFORCE on one reward each: nDTW (#14), SR (#15), nDTW + SR (#16,
the fidelity reward), the soft focal reward (#17) and the hard focal reward (#18). Every model is
trained with `--seeds` seeds as one vmapped program and evaluated on val_seen and val_unseen:
nDTW, SDTW and SR (Table 3's layout) and the re-initialization metrics SA, SSA and LN, as a
count and a share of the landmarks (Table 4's). `PAPER` is every published cell of both tables
(`lrxr.paper`).

On the synthetic world (the default) the pairs and validation splits are its Landmark-RxR-style
files. On real data (`--data real`) they are `LandmarkRxR/LandmarkRxR_<split>.json`: its train
split gives the three kinds of pairs (co: its complete, en-RxR instructions) and its val_seen /
val_unseen splits are scored with both layouts. Landmark-RxR annotates en-RxR, so the standard
metrics are en-RxR val's on the instructions Landmark-RxR annotates (Table 3) and the
re-initialization metrics those of its sub-paths (Table 4).

On real R2R (`--data r2r-aligned`) the three kinds of pairs come from R2R train's 14,039
instructions cut into sub-instructions and aligned to sub-paths by `lrxr.alignment` (the file
`python -m experiments.align` writes, `--aligned`, by default where it writes it); the complete
pairs are R2R's own instructions and the RL rows' critical points the aligned sub-paths' ends.
The follower is `experiments.r2r`'s (its model, schedule and geometric features: no images,
`r2r_aligned_config`). Validation is R2R val_seen / val_unseen through FG-R2R's files, which
hold R2R's records plus the human sub-paths: the standard metrics are R2R val's (every
instruction FG-R2R annotates: val_unseen's 2,349 of 2,349, val_seen's 1,020 of 1,021) and the
re-initialization metrics those of FG-R2R's human sub-paths, not the aligner's. The paper's
cells beside ours are Landmark-RxR's (en-RxR val): another dataset, so only orders compare.
"""

from __future__ import annotations

import dataclasses
import hashlib
import sys
from pathlib import Path

from experiments.r2r import R2RConfig
from lrxr.config import ConfigError
from lrxr.data import complete_pairs, load_landmark_rxr, sub_pairs, synthesized_pairs
from lrxr.experiment_data import (
    ExperimentData,
    RealDataConfig,
    RealFiles,
    assemble,
    open_real,
    open_world,
)
from lrxr.paper import published
from lrxr.paper.cli import main
from lrxr.paper.tables import DataOption, DataRequest, PaperModel, TableConfig, TableSpec

__all__ = ["ALIGNED_TRAIN", "HYPOTHESES", "MODELS", "PAPER", "TABLE", "load", "r2r_aligned_config"]

IL_MODELS = {
    7: ("sub",),
    8: ("synthesized",),
    9: ("complete",),
    10: ("sub", "synthesized"),
    11: ("sub", "complete"),
    12: ("synthesized", "complete"),
    13: ("sub", "synthesized", "complete"),
}
RL_REWARDS = {14: "ndtw", 15: "sr", 16: "fidelity", 17: "focal_soft", 18: "focal_hard"}
# Not the paper's: each tests why one of its claims did not hold on our runs (issue 23).
HYPOTHESES = {
    19: "the hard focal reward (#18) loses more landmarks than the nDTW and fidelity rewards; "
    "does adding the goal reward's term (#15's), which pays for stopping at the goal, fix it?",
}
MODELS = (
    *(PaperModel(n, pairs) for n, pairs in IL_MODELS.items()),
    *(PaperModel(n, IL_MODELS[13], reward=r, branch=13) for n, r in RL_REWARDS.items()),
    PaperModel(19, IL_MODELS[13], reward="focal_hard+sr", branch=13),
)
PAPER = {
    n: {s: {**row[s], **published("table4")[n][s]} for s in row}
    for n, row in published("table3").items()
}
SPLITS = ("train", "val_seen", "val_unseen")
PURPOSE = {
    "train": "Landmark-RxR train: the sub, syn and co pairs",
    "val_seen": "Landmark-RxR val_seen: Tables 3 and 4's validation",
    "val_unseen": "Landmark-RxR val_unseen: Tables 3 and 4's validation",
}


VALIDATION = SPLITS[1:]
# Where `python -m experiments.align` writes the aligned R2R train file by default.
ALIGNED_TRAIN = Path.home() / ".cache" / "lrxr" / "alignment" / "FGR2R_train.json"


def r2r_aligned_config(base: TableConfig, preset: str) -> TableConfig:
    """The config of `--data r2r-aligned` from a preset's (`"default"`, `"fast"`, `"paper"`):
    `experiments.r2r`'s geometric features and random word embeddings and, for the default,
    its follower, optimisation, schedule (IL 2,000 of student forcing + RL 600), word count
    and token cap, with the table's seeds and validation. `"fast"` keeps the tiny model and
    schedule; `"paper"` the image features, GloVe and the paper's follower."""
    if preset == "paper":
        return dataclasses.replace(base, data="r2r-aligned")
    follower = R2RConfig()
    real = RealDataConfig(
        features="geometric",
        embeddings="random",
        max_range=follower.max_range,
        line_of_sight=follower.line_of_sight,
    )
    config = dataclasses.replace(base, data="r2r-aligned", real=real)
    if preset == "fast":
        return config
    return dataclasses.replace(
        config,
        policy=follower.policy,
        train=dataclasses.replace(follower.train, seeds=base.train.seeds),
        min_word_count=follower.min_word_count,
        token_cap=follower.token_cap,
    )


def _load_r2r_aligned(config: TableConfig, request: DataRequest, log) -> ExperimentData:
    """The aligned R2R train file's pairs and R2R val_seen / val_unseen with FG-R2R's human
    sub-paths (the module docstring)."""
    if request.aligned is None:
        raise ConfigError("--data r2r-aligned reads the aligned R2R train file: give --aligned")
    files = RealFiles(request.data_dir, config.real)
    needed = {("fgr2r", "train"): "R2R train aligned by experiments.align: the sub, syn, co pairs"}
    needed.update(
        {("fgr2r", s): f"FG-R2R {s}: R2R {s} with its human sub-paths" for s in VALIDATION}
    )
    real = open_real(files, needed, log, elsewhere={("fgr2r", "train"): request.aligned})
    train = real.episodes["fgr2r", "train"]
    digest = hashlib.sha256(request.aligned.read_bytes()).hexdigest()
    notes = [
        *real.notes,
        f"aligned R2R train: {request.aligned.name} (sha256 {digest}), {len(train)} "
        f"instructions, {sum(e.has_sub_annotations for e in train)} with sub-paths",
    ]
    validation = {}
    for split in VALIDATION:
        everything = real.episodes["fgr2r", split]
        validation[split] = [e for e in everything if e.sub_paths is not None]
        notes.append(
            f"{split}: the {len(validation[split])} of R2R {split}'s {len(everything)} "
            "instructions FG-R2R annotates; SA, SSA and LN on its human sub-paths"
        )
    return _table_data(config, train, real.graphs, real.features, validation, files, notes, log)


def load(config: TableConfig, request: DataRequest, log) -> ExperimentData:
    """Landmark-RxR train as the three kinds of training pairs and its two validation splits
    (with sub-paths, so re-initialization is scored too); with `--data r2r-aligned`, aligned R2R
    train and R2R val with FG-R2R's sub-paths."""
    if config.data == "r2r-aligned":
        return _load_r2r_aligned(config, request, log)
    if request.data_dir is None:
        _, files, graphs, features = open_world(config.world, log)
        splits = {s: load_landmark_rxr(files.landmark_rxr(s), graphs) for s in SPLITS}
        files, notes = None, []
    else:
        files = RealFiles(request.data_dir, config.real)
        real = open_real(files, {("landmark_rxr", s): PURPOSE[s] for s in SPLITS}, log)
        graphs, features, notes = real.graphs, real.features, real.notes
        splits = {s: real.episodes["landmark_rxr", s] for s in SPLITS}
    validation = {s: splits[s] for s in VALIDATION}
    return _table_data(config, splits["train"], graphs, features, validation, files, notes, log)


def _table_data(config, train, graphs, features, validation, files, notes, log) -> ExperimentData:
    """The sub, synthesized and complete pairs of the annotated `train` episodes with the
    validation splits; the word vectors of the real `files` when they use GloVe."""
    sources = {
        "sub": sub_pairs(train, graphs=graphs),
        "synthesized": synthesized_pairs(train, graphs=graphs),
        "complete": complete_pairs(train),
    }
    return assemble(
        graphs=graphs,
        features=features,
        sources=sources,
        validation=validation,
        instructions=[e.instruction for e in train],
        policy=config.policy,
        angle_repeat=config.train.angle_repeat,
        min_word_count=config.min_word_count,
        token_cap=config.token_cap,
        word_vectors=files.glove if files is not None and files.uses_glove() else None,
        notes=notes,
        log=log,
    )


TABLE = TableSpec(
    name="table3",
    title="Tables 3 and 4: training pairs (#7-#13) and RL rewards (#14-#18)",
    models=MODELS,
    layouts=(
        ("Table 3: standard metrics (%)", ("ndtw", "sdtw", "sr")),
        (
            "Table 4: re-initialization metrics (SA, SSA %, LN count, LN % of landmarks)",
            ("sa", "ssa", "ln", "ln_rate"),
        ),
    ),
    figure_metrics=("sr", "ndtw", "sa", "ln_rate"),
    paper=PAPER,
    load=load,
    hypotheses=HYPOTHESES,
    data_options={
        "r2r-aligned": DataOption(
            preset=r2r_aligned_config,
            paper_label="paper, Landmark-RxR",
            paper_note="The paper's cells are Landmark-RxR's (en-RxR val), another dataset "
            "than ours (R2R val, FG-R2R's sub-paths): compare orders, not values.",
            default_aligned=ALIGNED_TRAIN,
        )
    },
)


if __name__ == "__main__":
    sys.exit(main(TABLE, None, description=__doc__))
