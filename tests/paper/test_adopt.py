"""Which learning-curve runs a table row may adopt (`lrxr.paper.adopt`); that an adopted row
equals a trained one is checked end to end in `tests/experiments/test_paper_tables.py`."""

from __future__ import annotations

import dataclasses

import pytest

from experiments import table3
from lrxr.config import to_dict
from lrxr.paper.adopt import curve_mismatch, curve_name
from lrxr.paper.tables import TableConfig


def _config(il: int, rl: int, **train) -> dict:
    base = TableConfig()
    schedule = dataclasses.replace(
        base.train,
        il=dataclasses.replace(base.train.il, iterations=il),
        rl=dataclasses.replace(base.train.rl, iterations=rl),
        **train,
    )
    return to_dict(dataclasses.replace(base, train=schedule))


def _curve(il: int, rl: int, **train) -> dict:
    return {"curve": "il13", **_config(il, rl, **train)}


def _row(il: int, rl: int, **train) -> dict:
    return {"table": "table3", "model": {"number": 13}, **_config(il, rl, **train)}


def test_a_curve_of_the_same_config_trains_every_prefix_of_its_schedule():
    assert curve_mismatch(_curve(3000, 0), _row(3000, 0)) is None
    assert curve_mismatch(_curve(3000, 0), _row(2000, 0)) is None
    assert curve_mismatch(_curve(3000, 1500), _row(3000, 1000)) is None


def test_the_loop_only_says_when_to_validate_and_is_not_compared():
    curve = _curve(3000, 0)
    curve["loop"] = {**curve["loop"], "eval_every": 250, "keep_last": 10**6}
    assert curve_mismatch(curve, _row(3000, 0)) is None


@pytest.mark.parametrize(
    ("curve", "row", "why"),
    [
        (_curve(2000, 0), _row(3000, 0), "shorter than the row's"),
        (_curve(3000, 500), _row(3000, 1000), "shorter than the row's"),
        (_curve(3000, 1500), _row(2000, 1000), "branches to RL at step 3000, the row at 2000"),
        (_curve(3000, 0, seeds=2), _row(3000, 0), "differs in seeds"),
        (_curve(3000, 0, batch_size=16), _row(3000, 0), "differs in batch_size"),
        (_curve(3000, 0, learning_rate=1e-4), _row(3000, 0), "differs in learning_rate"),
    ],
)
def test_a_curve_that_trained_something_else_is_refused_with_the_reason(curve, row, why):
    assert why in curve_mismatch(curve, row)


def test_a_changed_world_or_policy_is_refused():
    row = _row(3000, 0)
    for section, field in (("world", "seed"), ("policy", "hidden")):
        curve = _curve(3000, 0)
        curve[section] = {**curve[section], field: curve[section][field] + 1}
        assert curve_mismatch(curve, row) == f"its {section!r} config differs"


def test_rl_hyperparameters_beside_the_schedule_are_compared():
    curve = _curve(3000, 1500)
    curve["train"]["rl"] = {**curve["train"]["rl"], "il_weight": 0.0}
    assert "differs in rl" in curve_mismatch(curve, _row(3000, 1500))


def test_curve_names_are_the_ones_experiments_curves_writes():
    rows = {m.number: m for m in table3.TABLE.models}
    assert curve_name(rows[9]) == "il9" and curve_name(rows[13]) == "il13"
    assert curve_name(rows[17]) == "rl13_focal_soft" and curve_name(rows[15]) == "rl13_sr"
