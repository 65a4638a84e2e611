"""The paper's Table 2: R2R, Landmark sub and complete en-RxR ("co") pairs in multitask
mixtures, evaluated on R2R val.

    python -m experiments.table2 [--models 1,4,6] [--seeds 3] [--fast | --paper] [--out DIR]
                                 [--data real --data-dir DIR]

Models #1 to #6 are trained by imitation learning on R2R complete pairs ("R2R"), Landmark sub
pairs ("sub") and complete RxR pairs ("co") and their mixtures, and evaluated on R2R val_seen and
val_unseen with nDTW, SDTW and SR. Rows as in the paper: #1 R2R, #2 sub, #3 co, #4 R2R + co,
#5 R2R + sub + co, #6 R2R + sub. Row #6 is marked R2R + sub + co in the paper's table, but its
text describes #6 as #4 with the complete pairs replaced by sub pairs; this module reads #6 as
R2R + sub (its published SR 40.1 is #1's 33.0 plus the 7.1 the text credits to the sub pairs).
`PAPER` is every published cell (`lrxr.paper`).

On the synthetic world (the default), the R2R pairs are its `R2R_<split>.json` in a second
instruction domain (terser, other templates; see `lrxr.synthetic`), sub and co come from its
Landmark-RxR-style train split, and validation is its R2R-style val splits. On real data
(`--data real`), R2R is `R2R/R2R_<split>.json`, sub the sub pairs of
`LandmarkRxR/LandmarkRxR_train.json`, co the English records of `RxR/rxr_train_guide.jsonl.gz`;
only the files the chosen models need are read (#1 needs only R2R and the graphs), and without
image features the follower sees the graphs' geometric features, as in `experiments.r2r`.
"""

from __future__ import annotations

import sys

from lrxr.data import complete_pairs, load_landmark_rxr, load_r2r, sub_pairs
from lrxr.experiment_data import ExperimentData, RealFiles, assemble, open_real, open_world
from lrxr.paper import published
from lrxr.paper.cli import main
from lrxr.paper.tables import DataRequest, PaperModel, TableConfig, TableSpec

__all__ = ["MODELS", "PAPER", "TABLE", "load"]

MODELS = (
    PaperModel(1, ("r2r",)),
    PaperModel(2, ("sub",)),
    PaperModel(3, ("complete",)),
    PaperModel(4, ("r2r", "complete")),
    PaperModel(5, ("r2r", "sub", "complete")),
    PaperModel(6, ("r2r", "sub")),  # the text's reading (see the module docstring)
)
PAPER = published("table2")
VALIDATION = ("val_seen", "val_unseen")
# What each real training file is for, by the source it feeds.
REAL_TRAIN = {
    "r2r": (("r2r", "train"), "R2R train: the R2R pairs of #1, #4, #5, #6"),
    "sub": (("landmark_rxr", "train"), "Landmark-RxR train: the sub pairs of #2, #5, #6"),
    "complete": (("rxr", "train"), "en-RxR train guide annotations: the co pairs of #3, #4, #5"),
}


def _sources(pairs, landmark, r2r_train, rxr_train, graphs) -> dict:
    sources = {
        "r2r": r2r_train,
        "sub": None if landmark is None else sub_pairs(landmark, graphs=graphs),
        "complete": rxr_train,
    }
    return {name: episodes for name, episodes in sources.items() if name in pairs}


def load(config: TableConfig, request: DataRequest, log) -> ExperimentData:
    """The training sources the request's models need and R2R val_seen / val_unseen."""
    options = dict(
        policy=config.policy,
        angle_repeat=config.train.angle_repeat,
        min_word_count=config.min_word_count,
        token_cap=config.token_cap,
        log=log,
    )
    if request.data_dir is None:
        _, files, graphs, features = open_world(config.world, log)
        landmark = load_landmark_rxr(files.landmark_rxr("train"), graphs)
        r2r = {s: load_r2r(files.r2r(s), graphs) for s in ("train", *VALIDATION)}
        sources = _sources(request.pairs, landmark, r2r["train"], complete_pairs(landmark), graphs)
        # Both instruction families: R2R-style words ("halt", "hang") are not in the Landmark ones.
        instructions = [e.instruction for e in (*r2r["train"], *landmark)]
        return assemble(
            graphs=graphs,
            features=features,
            sources=sources,
            validation={s: r2r[s] for s in VALIDATION},
            instructions=instructions,
            **options,
        )
    files = RealFiles(request.data_dir, config.real)
    needed = {("r2r", s): f"R2R {s}: Table 2's validation" for s in VALIDATION}
    needed.update(dict(REAL_TRAIN[p] for p in sorted(request.pairs)))
    real = open_real(files, needed, log)
    episodes = real.episodes
    landmark = episodes.get(("landmark_rxr", "train"))
    sources = _sources(
        request.pairs,
        landmark,
        episodes.get(("r2r", "train")),
        episodes.get(("rxr", "train")),
        real.graphs,
    )
    instructions = [e.instruction for group in sources.values() for e in group]
    return assemble(
        graphs=real.graphs,
        features=real.features,
        sources=sources,
        validation={s: episodes["r2r", s] for s in VALIDATION},
        instructions=instructions,
        word_vectors=files.glove if files.uses_glove() else None,
        notes=real.notes,
        **options,
    )


TABLE = TableSpec(
    name="table2",
    title="Table 2: multitask mixtures of R2R, sub and co pairs, evaluated on R2R val",
    models=MODELS,
    layouts=(("Table 2: R2R validation (%)", ("ndtw", "sdtw", "sr")),),
    figure_metrics=("sr", "ndtw"),
    paper=PAPER,
    load=load,
)


if __name__ == "__main__":
    sys.exit(main(TABLE, None, description=__doc__))
