"""The paper's Tables 3 and 4: which training pairs help, which RL reward.

    python -m experiments.table3 [--models 7,13,17] [--seeds 3] [--fast | --paper] [--out DIR]
                                 [--data real --data-dir DIR]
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
"""

from __future__ import annotations

import sys

from lrxr.data import complete_pairs, load_landmark_rxr, sub_pairs, synthesized_pairs
from lrxr.experiment_data import ExperimentData, RealFiles, assemble, open_real, open_world
from lrxr.paper import published
from lrxr.paper.cli import main
from lrxr.paper.tables import DataRequest, PaperModel, TableConfig, TableSpec

__all__ = ["HYPOTHESES", "MODELS", "PAPER", "TABLE", "load"]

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


def load(config: TableConfig, request: DataRequest, log) -> ExperimentData:
    """Landmark-RxR train as the three kinds of training pairs and its two validation splits
    (with sub-paths, so re-initialization is scored too)."""
    if request.data_dir is None:
        _, files, graphs, features = open_world(config.world, log)
        splits = {s: load_landmark_rxr(files.landmark_rxr(s), graphs) for s in SPLITS}
        notes = []
        word_vectors = None
    else:
        files = RealFiles(request.data_dir, config.real)
        real = open_real(files, {("landmark_rxr", s): PURPOSE[s] for s in SPLITS}, log)
        graphs, features, notes = real.graphs, real.features, real.notes
        splits = {s: real.episodes["landmark_rxr", s] for s in SPLITS}
        word_vectors = files.glove if files.uses_glove() else None
    train = splits["train"]
    sources = {
        "sub": sub_pairs(train, graphs=graphs),
        "synthesized": synthesized_pairs(train, graphs=graphs),
        "complete": complete_pairs(train),
    }
    return assemble(
        graphs=graphs,
        features=features,
        sources=sources,
        validation={s: splits[s] for s in SPLITS[1:]},
        instructions=[e.instruction for e in train],
        policy=config.policy,
        angle_repeat=config.train.angle_repeat,
        min_word_count=config.min_word_count,
        token_cap=config.token_cap,
        word_vectors=word_vectors,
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
)


if __name__ == "__main__":
    sys.exit(main(TABLE, None, description=__doc__))
