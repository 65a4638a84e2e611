"""The learning-curve stop rule of `experiments.curves` on curves with a known answer."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from experiments import table3
from experiments.curves import Curve, CurvesCommand, plateau, schedule_of
from experiments.r2r import R2RConfig
from lrxr.paper.cli import start_config

EVERY = 250


def _steps(n):
    return [EVERY * (i + 1) for i in range(n)]


def test_a_rising_curve_never_stops():
    values = [0.01 * i for i in range(20)]  # +1 point per validation, 4 per window
    assert plateau(_steps(20), values, window=1000, min_gain=0.01) is None


def test_a_flat_curve_stops_one_window_after_its_peak():
    values = [0.1, 0.2, 0.3, 0.4, 0.4, 0.4, 0.4, 0.4, 0.4]
    # Best 0.4 from step 1000; step 2000 is the first whose window gained nothing.
    assert plateau(_steps(len(values)), values, window=1000, min_gain=0.01) == 2000


def test_gains_below_the_threshold_count_as_flat():
    values = [0.3, 0.5] + [0.5 + 0.002 * i for i in range(1, 10)]
    stop = plateau(_steps(len(values)), values, window=1000, min_gain=0.01)
    assert stop == 1500  # 0.5 at 500 and 0.508 at 1500: under a point


def test_the_first_window_never_stops_and_the_start_is_not_a_best():
    steps = [0, 250, 500, 750, 1000]
    values = [-np.inf, 0.2, 0.2, 0.2, 0.2]
    assert plateau(steps, values, window=1000, min_gain=0.01) is None
    assert plateau([*steps, 1250], [*values, 0.2], window=1000, min_gain=0.01) == 1250


@given(st.lists(st.floats(0, 1), min_size=1, max_size=30), st.integers(1, 6))
def test_the_stop_is_the_first_step_whose_window_gained_too_little(values, window_validations):
    steps = _steps(len(values))
    window = window_validations * EVERY
    stop = plateau(steps, values, window=window, min_gain=0.01)
    best = np.maximum.accumulate(values)
    expected = None
    for i in range(window_validations, len(values)):
        if best[i] - best[i - window_validations] < 0.01:
            expected = steps[i]
            break
    assert stop == expected


def _curve(start, stop, cap, window=1000):
    return Curve("c", start, (), stop, cap, window, 0.0)


def test_the_schedule_is_the_stop_less_the_window_or_the_cap():
    assert _curve(0, 3000, 5000).schedule == 2000
    assert _curve(0, None, 5000).schedule == 5000
    assert _curve(2000, 3500, 3500).schedule == 500  # RL: counted from its start
    assert schedule_of([_curve(0, 3000, 5000), _curve(0, 2500, 5000)]) == 2000


@pytest.mark.parametrize("stop", [None, 2000])
def test_a_curve_round_trips_through_json(stop):
    import json

    curve = Curve("il9", 0, ({"step": 250, "val_seen/sr": 0.1},), stop, 3000, 1000, 12.5)
    saved = json.loads(json.dumps(curve.to_json()))
    assert saved["schedule"] == curve.schedule
    assert Curve.from_json(saved) == curve


@pytest.mark.parametrize("fast", [False, True])
def test_curves_on_aligned_r2r_train_the_config_table3_adopts_them_with(fast, tmp_path):
    command = CurvesCommand(data="r2r-aligned", fast=fast, data_dir=tmp_path)
    preset = ["--fast"] if fast else []
    expected = start_config(table3.TABLE, [*preset, "--data", "r2r-aligned"])
    assert command.table_config() == expected
    assert expected.data == "r2r-aligned" and expected.real.features == "geometric"
    if not fast:  # experiments.r2r's follower and schedule, the table's 3 seeds
        follower = R2RConfig()
        assert expected.policy == follower.policy and expected.token_cap == follower.token_cap
        assert expected.train == dataclasses.replace(follower.train, seeds=3)
    request = command.request(frozenset({"sub"}))
    assert request.data_dir == tmp_path and request.aligned == table3.ALIGNED_TRAIN
    assert CurvesCommand().request(frozenset()).data_dir is None
