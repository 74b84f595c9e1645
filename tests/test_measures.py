"""Measures of a run on hand-built swarm fitness series with known answers."""

import numpy as np
import pytest
from swarmevo.analysis.offline.measures import (
    above_target,
    average_accumulated,
    fixed_budget,
    initial_level,
    run_measures,
    target,
    time_to_target,
    window_start,
)


@pytest.mark.parametrize(("generations", "start"), [(250, 230), (25, 23), (100, 92), (13, 11),
                                                    (2, 1), (1, 0)])
def test_window_starts_at_floor_of_92_percent(generations, start):
    assert window_start(generations) == start


def test_window_needs_a_generation():
    with pytest.raises(ValueError):
        window_start(0)
    with pytest.raises(ValueError):
        average_accumulated([])


def test_fc_and_fb_over_a_study_length_series():
    series = np.arange(250, dtype=float)  # F_s(g) = g; window = generations 230..249
    assert average_accumulated(series) == pytest.approx(239.5)
    assert fixed_budget(series) == 230.0


def test_fc_and_fb_on_a_short_series():
    # G = 13: window starts at floor(0.92 * 13) = 11, so it holds F_s(11) = 12 and F_s(12) = 11.
    series = [4.0, 1.0, 7.0, 3.0, 9.0, 5.0, 2.0, 8.0, 6.0, 10.0, 0.0, 12.0, 11.0]
    assert fixed_budget(series) == 12.0
    assert average_accumulated(series) == 11.5


def test_single_generation_run():
    assert average_accumulated([3.0]) == 3.0
    assert fixed_budget([3.0]) == 3.0


def test_target_is_80_percent_of_the_highest_value_over_all_runs():
    assert target([[1.0, 5.0, 2.0], [3.0, 10.0], [9.0]]) == pytest.approx(8.0)


def test_time_to_target_is_the_first_generation_at_or_above_it():
    series = [1.0, 5.0, 8.0, 9.0, 7.0, 12.0]
    assert time_to_target(series, 8.0) == 2
    assert time_to_target(series, 8.5) == 3
    assert time_to_target(series, 0.0) == 0


def test_accumulated_above_target():
    series = [1.0, 5.0, 9.0, 12.0, 8.0]
    assert above_target(series, 8.0) == pytest.approx(1.0 + 4.0)


def test_a_run_that_never_reaches_the_target():
    series = [1.0, 2.0, 3.0, 2.5]
    assert time_to_target(series, 8.0) == 3  # the last generation (0-based G - 1)
    assert above_target(series, 8.0) == 0.0


def test_run_measures_of_runs_against_a_shared_target():
    strong = [0.0, 4.0, 10.0, 10.0, 10.0, 10.0, 10.0, 10.0, 10.0, 10.0]
    weak = [0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 7.0, 6.0]
    f_t = target([strong, weak])
    assert f_t == pytest.approx(8.0)
    # G = 10: the f_c window starts at 9 (one generation), so f_0 is F_s(0)
    assert run_measures(strong, f_t) == pytest.approx(
        {"f_c": 10.0, "f_b": 10.0, "g_f": 2, "f_a": 8 * 2.0, "f_0": 0.0, "reached": True})
    assert run_measures(weak, f_t) == pytest.approx(
        {"f_c": 6.0, "f_b": 6.0, "g_f": 9, "f_a": 0.0, "f_0": 0.0, "reached": False})


def test_initial_level_spans_as_many_generations_as_the_fc_window():
    series = np.arange(250, dtype=float)  # window 230..249: 20 generations; f_0 = mean of 0..19
    assert initial_level(series) == pytest.approx(9.5)
    assert initial_level([4.0]) == 4.0
