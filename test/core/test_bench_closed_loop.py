"""rcm-bench-closed-loop's summary: first goals apart from later ones, misses, the tolerance."""

from __future__ import annotations

import pytest

from rcm_control.bench.closed_loop import ClosedLoopConfig, markdown, summarise
from rcm_control.config import from_mapping, load_yaml


def _goal(index: int, reached: bool, err_mm: float | None, dt: float | None) -> dict:
    return {"index": index, "reached": reached, "true_error_mm": err_mm, "time_to_reached_s": dt}


GOALS = [
    _goal(0, True, 2.5, 6.0),  # a cold start that ends 2.5 mm off
    _goal(1, True, 0.4, 2.0),
    _goal(2, True, 0.6, 3.0),
    _goal(0, False, None, None),  # a cold start never reached
    _goal(1, True, 1.0, 4.0),  # exactly the tolerance: a success
]


def test_first_goals_are_summarised_apart_and_misses_count_as_goals_not_errors() -> None:
    s = summarise(GOALS, 0.001)
    assert s["first"]["goals"] == 2 and s["first"]["reached"] == 1
    assert s["first"]["within_tolerance"] == 0
    assert s["first"]["true_error_mm"]["p50"] == pytest.approx(2.5)
    assert s["later"]["goals"] == 3 and s["later"]["within_tolerance"] == 3
    assert s["later"]["true_error_mm"]["p50"] == pytest.approx(0.6)
    assert s["later"]["true_error_mm"]["max"] == pytest.approx(1.0)
    assert s["later"]["time_to_reached_s"]["p50"] == pytest.approx(3.0)
    assert s["all"]["goals"] == 5 and s["all"]["reached"] == 4


def test_a_group_without_a_reached_goal_has_no_figures_and_the_table_says_so() -> None:
    s = summarise([_goal(0, False, None, None)], 0.001)
    assert s["first"]["true_error_mm"]["p50"] is None and s["later"]["goals"] == 0
    figures = {
        "summary": s,
        "settle_s": 1.0,
        "estimates": [{"rate_hz": 4.2, "age_ms_p50": None}],
        "command": "rcm-bench-closed-loop",
        "wall_time_s": 10.0,
    }
    table = markdown(figures, 0.001)
    assert "| first goal of a run: 1 | 0 | 0 | - / - / - | - / - |" in table
    assert "4.2" in table


def test_the_config_file_parses() -> None:
    cfg = from_mapping(ClosedLoopConfig, load_yaml("closed_loop")["closed_loop"], "closed_loop")
    lo, hi = cfg.goal_distance_m
    assert 0.0 < lo < hi and cfg.runs * cfg.goals_per_run >= 20
