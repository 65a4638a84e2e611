"""An experiment's data set, synthetic or real, loaded in one place (host side).

The quickstart, `experiments.r2r` and the paper tables all load through here: `open_world`
(the synthetic world) or `open_real` (the real files under one data folder, laid out as
`lrxr.experiment_data.real` documents, checked by `require` before anything is read), then
`assemble`, which derives the vocabulary, the padding budget, the policy's data-decided sizes
(`data_policy`) and optional GloVe embeddings into one `ExperimentData`.
"""

from lrxr.experiment_data.assemble import DATA_FIELDS, ExperimentData, assemble, data_policy
from lrxr.experiment_data.real import (
    RealDataConfig,
    RealFiles,
    RealSet,
    en_rxr,
    load_features,
    open_real,
    require,
)
from lrxr.experiment_data.synthetic import open_world

__all__ = [
    "DATA_FIELDS",
    "ExperimentData",
    "RealDataConfig",
    "RealFiles",
    "RealSet",
    "assemble",
    "data_policy",
    "en_rxr",
    "load_features",
    "open_real",
    "open_world",
    "require",
]
