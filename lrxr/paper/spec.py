"""What a paper table is: its shared config (`TableConfig`, with the `paper_config` and
`fast_config` presets), its numbered rows (`PaperModel`), what its data loader is asked for
(`DataRequest`) and the table itself (`TableSpec`); `parse_models` reads a `--models` value.
`lrxr.paper.tables` runs them, `lrxr.paper.cli` is their command line."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Literal

from lrxr.config import ConfigError
from lrxr.experiment_data import DATA_FIELDS, ExperimentData, RealDataConfig
from lrxr.policy import PolicyConfig
from lrxr.presets import CPU_POLICY, CPU_TRAIN, CPU_WORLD
from lrxr.synthetic import WorldConfig
from lrxr.training.loop import (
    LoopConfig,
)
from lrxr.training.updates import ILConfig, RLConfig, TrainConfig

__all__ = [
    "DataOption",
    "DataRequest",
    "EPISODES_FILE",
    "PAIR_NAMES",
    "PaperModel",
    "TableConfig",
    "TableSpec",
    "fast_config",
    "paper_config",
    "parse_models",
]


@dataclasses.dataclass(frozen=True)
class TableConfig:
    """What every model of a table shares (saved in each model's `config.json`)."""

    data: Literal["synthetic", "real", "r2r-aligned"] = "synthetic"
    """The synthetic world (`world`), the real files under `--data-dir` (`real`), or a data
    set a table adds (`TableSpec.data_options`: Table 3's `r2r-aligned`)."""
    # The quickstart's world: 40 training houses, so that unseen houses can be generalised to.
    world: WorldConfig = CPU_WORLD
    real: RealDataConfig = RealDataConfig()
    # The quickstart's follower; `vocab_size`, `feature_size`, `angle_size` come from the data.
    policy: PolicyConfig = CPU_POLICY
    # The quickstart's optimisation at a schedule that fits the 2-hour budget of Tables 3 + 4
    # with 3 seeds on a 2-core CPU (why: experiments/results/archive/table3_il400_rl200/COMMAND.md;
    # the committed tables ran at the learning curves' schedule, docs/paper/tables.md).
    train: TrainConfig = dataclasses.replace(
        CPU_TRAIN,
        seeds=3,
        il=dataclasses.replace(CPU_TRAIN.il, iterations=400),
        rl=dataclasses.replace(CPU_TRAIN.rl, iterations=200),
    )
    # Validation only at phase ends (the results), checkpoints every 200 updates (resume). A
    # row reports its last validation; the "best" checkpoint is kept by val_seen SR, so that
    # val_unseen chooses nothing (the paper's test-like split stays unseen).
    loop: LoopConfig = LoopConfig(
        eval_every=10**9,
        save_every=200,
        keep_last=1,
        best_metric="val_seen/sr",
        eval_batch_size=100,
        summary=False,
    )
    min_word_count: int = 2
    token_cap: int | None = None
    """Instructions are cut to this many tokens (R2R code uses 80); None: the longest fits."""


def paper_config() -> TableConfig:
    """The paper's settings (He et al. 2021, section 4 and the supplement) on real data: image
    features and GloVe-300 embeddings required, the paper-size follower (`PolicyConfig`'s
    defaults: word 300, hidden 512, visual 1024, dropout 0.5), batch 100, learning rate 1e-4,
    100,000 IL iterations of student forcing then 20,000 of pure REINFORCE (il_weight 0),
    the soft focal reward's lambda = 10 and 2 critical points, and at most 10 steps per
    sub-trajectory in re-initialization. One seed. Not named by the paper: 35 steps per
    episode (R2R-EnvDrop's limit; en-RxR paths are longer than R2R's), word count >= 2."""
    return TableConfig(
        data="real",
        real=RealDataConfig(features="image", embeddings="glove"),
        policy=PolicyConfig(**DATA_FIELDS),
        train=TrainConfig(
            seeds=1,
            batch_size=100,
            learning_rate=1e-4,
            max_steps=35,
            il=ILConfig(iterations=100_000, forcing="student"),
            rl=RLConfig(iterations=20_000, focal_weight=10.0, critical_points=2, il_weight=0.0),
        ),
        loop=LoopConfig(
            eval_every=10_000,
            save_every=1_000,
            keep_last=2,
            best_metric="val_seen/sr",
            eval_batch_size=100,
            reinit_patience=10,
            summary=False,
        ),
    )


def fast_config() -> TableConfig:
    """A smoke run of a whole table in a few minutes: a tiny world, model and schedule."""
    base = TableConfig()
    schedule = dict(
        il=ILConfig(iterations=20), rl=dataclasses.replace(base.train.rl, iterations=10)
    )
    return TableConfig(
        world=WorldConfig.tiny(train_instructions=40),
        policy=dataclasses.replace(base.policy, word_dim=16, hidden=32, visual_hidden=16),
        train=dataclasses.replace(
            base.train, batch_size=8, max_steps=8, chunk=10, seeds=2, **schedule
        ),
        loop=dataclasses.replace(base.loop, eval_batch_size=16, eval_max_episodes=16),
        min_word_count=1,
    )


EPISODES_FILE = "episodes.json"  # beside result.json in each model's folder

# How the tables name the training sources.
PAIR_NAMES = {"sub": "sub", "synthesized": "syn", "complete": "co", "r2r": "R2R", "rxr": "RxR"}


@dataclasses.dataclass(frozen=True)
class PaperModel:
    """One numbered row of a paper table.

    Attributes:
      number: the paper's model number (`#7`).
      pairs: the training sources it mixes (keys of `ExperimentData.sources`), equally weighted.
      reward: the RL reward (`lrxr.training.updates.RLConfig.reward`); None: IL only.
      branch: the IL-only model whose IL phase this RL model continues (its `pairs` are used).
    """

    number: int
    pairs: tuple[str, ...]
    reward: str | None = None
    branch: int | None = None

    @property
    def label(self) -> str:
        return " + ".join(PAIR_NAMES.get(p, p) for p in self.pairs)


@dataclasses.dataclass(frozen=True)
class DataRequest:
    """What a table's `load` is asked for.

    Attributes:
      data_dir: the real data folder (`--data-dir`); None: the synthetic world.
      pairs: the training sources the chosen models train on (their IL branch's for RL rows);
        only these are loaded, so a model whose files are missing is named by them.
      aligned: the aligned training file of a `DataOption` that reads one (`--aligned`).
    """

    data_dir: Path | None
    pairs: frozenset[str]
    aligned: Path | None = None


@dataclasses.dataclass(frozen=True)
class DataOption:
    """A `--data` value a table adds to `synthetic` and `real` (real files under `--data-dir`).

    Attributes:
      preset: `preset(config, name)` is the config the option's runs start from, given the
        preset's (`name`: `"default"`, `"fast"` or `"paper"`); the other flags apply on top.
      paper_label: what the table calls the paper's columns (say, which dataset they are of).
      paper_note: a line under the table saying how its published numbers compare with ours.
      default_aligned: the `--aligned` file when none is given; None: it reads none.
    """

    preset: Callable[[TableConfig, str], TableConfig]
    paper_label: str
    paper_note: str
    default_aligned: Path | None = None


@dataclasses.dataclass(frozen=True)
class TableSpec:
    """A paper table: its models, metrics, paper numbers and how to load its data.

    Attributes:
      name: file stem (`table3`).
      title: the Markdown heading.
      models: the rows, in the paper's order.
      layouts: column groups, each `(heading, metrics)`, e.g. `("Table 3", ("ndtw", ...))`;
        one Markdown table per layout.
      figure_metrics: the val_unseen metrics drawn in the figure.
      paper: the paper's published numbers, `{model: {split: {metric: percent}}}`
        (`lrxr.paper`; what is not there is printed as "n/a").
      load: `load(config, DataRequest, log) -> ExperimentData`.
      hypotheses: rows that are not the paper's, each with what it tests: run only when
        `--models` names them, marked in the table, never compared with the paper's numbers.
      data_options: the `--data` values beyond `synthetic` and `real` its `load` reads.
    """

    name: str
    title: str
    models: tuple[PaperModel, ...]
    layouts: tuple[tuple[str, tuple[str, ...]], ...]
    figure_metrics: tuple[str, ...]
    paper: Mapping[int, Mapping[str, Mapping[str, float]]]
    load: Callable[[TableConfig, DataRequest, Callable[[str], None]], ExperimentData]
    hypotheses: Mapping[int, str] = dataclasses.field(default_factory=dict)
    data_options: Mapping[str, DataOption] = dataclasses.field(default_factory=dict)

    @property
    def rl_rewards(self) -> tuple[str, ...]:
        """The RL reward terms of the table's models (a `+`-joined reward gives each of its
        terms), in order."""
        terms = (t for m in self.models if m.reward for t in m.reward.split("+"))
        return tuple(dict.fromkeys(terms))

    def model(self, number: int) -> PaperModel:
        return {m.number: m for m in self.models}[number]


def parse_models(spec: TableSpec, text: str | None) -> list[int]:
    """The model numbers of a `--models 7,13,17` value (all the paper's when None: hypothesis
    rows only when named), each RL model's IL branch added in front of it.

    Raises:
      ConfigError: a number that is not a model of the table (the message lists them).
    """
    valid = [m.number for m in spec.models]
    if text is None or text.strip() in ("", "all"):
        chosen = [n for n in valid if n not in spec.hypotheses]
    else:
        try:
            chosen = [int(part) for part in text.split(",") if part.strip()]
        except ValueError:
            chosen = []
        unknown = [n for n in chosen if n not in valid]
        if not chosen or unknown:
            raise ConfigError(
                f"--models {text!r}: {spec.name} has models {','.join(map(str, valid))}"
            )
    needed = set(chosen) | {spec.model(n).branch for n in chosen if spec.model(n).branch}
    return [n for n in valid if n in needed]
