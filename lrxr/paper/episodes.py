"""Per-episode results of a table model: the `episodes.json` beside its `result.json`.

A model's validation is a mean (or a pooled ratio) over episodes, so comparing two models
scored on the same episodes needs each episode's numbers (`lrxr.stats` resamples them). The
file holds, per validation split, the instruction ids once and, per seed, one list per field:

    {"model": 7, "step": 420, "seeds": [0, 1, 2],
     "splits": {"val_unseen": {
         "instruction_ids": ["12_0", ...],                      [E]
         "landmarks": [3, 2, ...],                              [E] (splits with sub-paths)
         "per_seed": {"sr": [[1, 0, ...], ...],                 [S][E]
                      "spl", "ndtw", "sdtw",                    standard evaluation
                      "sub_ndtw_sum", "sub_sdtw_sum", "failures"}}}}   re-initialization

`EPISODE_FIELDS` and `LANDMARKS` name them; floats are rounded to 6 decimals (float32 carries
about 7 digits). `SplitEpisodes.metric` turns a split's fields into the `lrxr.stats.Pooled` of
any table metric: SR, SPL, nDTW, SDTW are means, SA and SSA ratios of sums over the
sub-trajectories, LN the failure count of the split and LN % failures per landmark.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from lrxr.stats import Pooled

__all__ = [
    "EPISODE_FIELDS",
    "LANDMARKS",
    "ModelEpisodes",
    "SplitEpisodes",
    "episode_record",
    "format_record",
    "read_episodes",
]

STANDARD_FIELDS = ("sr", "spl", "ndtw", "sdtw")
REINIT_FIELDS = ("sub_ndtw_sum", "sub_sdtw_sum", "failures")
EPISODE_FIELDS = STANDARD_FIELDS + REINIT_FIELDS
LANDMARKS = "landmarks"
_COUNTS = ("failures", LANDMARKS)  # stored as integers
_DIGITS = 6


def _listed(values, field: str) -> list:
    values = np.asarray(values)
    if field in _COUNTS:
        return [int(v) for v in values]
    return [round(float(v), _DIGITS) for v in values]


def episode_record(model: int | str, seeds: Sequence[int], step: int, splits: Mapping) -> dict:
    """The `episodes.json` content of a model from its validation.

    Args:
      model: the paper's model number (or another run's name, e.g. `experiments.r2r`'s agent).
      seeds: the training seeds, in the order of the results.
      step: the iterations done at the validation.
      splits: per split, `lrxr.training.validation.evaluate_split`'s `(values, standard, reinit)`;
        `standard` / `reinit` are `EvalResult`s, or lists of one per seed (reinit may be None).
    """
    out = {}
    for split, (_, standard, reinit) in splits.items():
        standards = standard if isinstance(standard, list) else [standard]
        reinits = reinit if isinstance(reinit, list) or reinit is None else [reinit]
        per_seed = {f: [_listed(r.per_episode[f], f) for r in standards] for f in STANDARD_FIELDS}
        record = {"instruction_ids": list(standards[0].instruction_ids)}
        if reinits is not None:
            if list(reinits[0].instruction_ids) != record["instruction_ids"]:
                raise ValueError(f"{split}: standard and re-initialization episodes differ")
            record[LANDMARKS] = _listed(reinits[0].per_episode[LANDMARKS], LANDMARKS)
            per_seed.update(
                {f: [_listed(r.per_episode[f], f) for r in reinits] for f in REINIT_FIELDS}
            )
        out[split] = {**record, "per_seed": per_seed}
    return {"model": model, "step": step, "seeds": list(seeds), "splits": out}


def format_record(record: Mapping) -> str:
    """JSON with one line per list (a diff shows which seed and field changed)."""

    def layout(value, indent: str) -> str:
        inner = indent + "  "
        if isinstance(value, Mapping):
            items = [f"{inner}{json.dumps(k)}: {layout(v, inner)}" for k, v in value.items()]
            return "{\n" + ",\n".join(items) + f"\n{indent}}}"
        if isinstance(value, list) and value and isinstance(value[0], list):
            rows = [inner + json.dumps(v, separators=(",", ":")) for v in value]
            return "[\n" + ",\n".join(rows) + f"\n{indent}]"
        return json.dumps(value, separators=(",", ":"))

    return layout(record, "") + "\n"


@dataclasses.dataclass(frozen=True)
class SplitEpisodes:
    """One split of a model's `episodes.json` as arrays.

    Attributes:
      path: the file (named by errors).
      split: the split's name.
      instruction_ids: the episodes, in order.
      landmarks: [E] each episode's landmarks (= sub-trajectories), None without sub-paths.
      per_seed: field name -> [S, E].
    """

    path: Path
    split: str
    instruction_ids: tuple[str, ...]
    landmarks: np.ndarray | None
    per_seed: Mapping[str, np.ndarray]

    def field(self, name: str) -> np.ndarray:
        if name not in self.per_seed:
            raise KeyError(f"{self.path}: split {self.split!r} has no per-episode {name!r}")
        return self.per_seed[name]

    def _per_landmark(self, name: str) -> Pooled:
        if self.landmarks is None:
            raise KeyError(f"{self.path}: split {self.split!r} has no {LANDMARKS!r}")
        return Pooled(self.field(name), self.landmarks.astype(float))

    def metric(self, name: str) -> Pooled:
        """The table metric `name` (`sr`, `spl`, `ndtw`, `sdtw`, `sa`, `ssa`, `ln`, `ln_rate`)
        as ratios of per-episode sums: what `result.json` holds, recomputable on a resample."""
        if name in STANDARD_FIELDS:
            return Pooled.mean(self.field(name))
        if name in ("sa", "ssa"):
            return self._per_landmark("sub_ndtw_sum" if name == "sa" else "sub_sdtw_sum")
        if name == "ln":  # a count: the mean failures per episode times the split's episodes
            failures = self.field("failures")
            return Pooled.mean(failures, scale=failures.shape[-1])
        if name == "ln_rate":
            return self._per_landmark("failures")
        raise KeyError(f"{self.path}: no per-episode metric {name!r}")


@dataclasses.dataclass(frozen=True)
class ModelEpisodes:
    """A model's `episodes.json`: its number (or name), step, seeds and `SplitEpisodes` by
    split."""

    path: Path
    model: int | str
    step: int
    seeds: tuple[int, ...]
    splits: Mapping[str, SplitEpisodes]

    def split(self, name: str) -> SplitEpisodes:
        if name not in self.splits:
            raise KeyError(f"{self.path}: no split {name!r} (it has {sorted(self.splits)})")
        return self.splits[name]


def read_episodes(path: str | Path) -> ModelEpisodes:
    """Reads a model's `episodes.json`.

    Raises:
      FileNotFoundError: no such file.
      ValueError: a field whose lists do not have one entry per seed and episode (named).
    """
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"{path}: no per-episode results (the table runner writes them)")
    record = json.loads(path.read_text())
    seeds = tuple(record["seeds"])
    splits = {}
    for split, saved in record["splits"].items():
        ids = tuple(saved["instruction_ids"])
        per_seed = {}
        for name, rows in saved["per_seed"].items():
            values = np.asarray(rows, dtype=float)
            if values.shape != (len(seeds), len(ids)):
                raise ValueError(
                    f"{path}: {split}/{name} has shape {values.shape}, expected "
                    f"{(len(seeds), len(ids))} (seeds, episodes)"
                )
            per_seed[name] = values
        landmarks = saved.get(LANDMARKS)
        splits[split] = SplitEpisodes(
            path, split, ids, None if landmarks is None else np.asarray(landmarks), per_seed
        )
    model = record["model"]
    model = model if isinstance(model, str) else int(model)
    return ModelEpisodes(path, model, int(record["step"]), seeds, splits)
