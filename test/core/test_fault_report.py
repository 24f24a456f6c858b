"""The campaign's verdicts and tables, and its goals (ROS-free parts of rcm_control.faults)."""

import dataclasses

import numpy as np
import pytest

from rcm_control.camera import StereoCamera
from rcm_control.exceptions import ConfigError
from rcm_control.faults.goals import goal_in_view
from rcm_control.faults.report import (
    FaultRow,
    memory_growth_mb,
    memory_growth_ok,
    soak_markdown,
    table_markdown,
    verdict,
)

ROW = FaultRow("tracker frozen", "stop", 0.05, True, "stale_tracker", True, 0.4, 0.0, 300, 0)


def test_verdict_needs_a_stop_in_time_a_recovery_and_nothing_unsafe():
    assert verdict(ROW) == "PASS"
    assert verdict(dataclasses.replace(ROW, stopped_in_time=False)) == "FAIL"
    assert verdict(dataclasses.replace(ROW, expect="continue", stopped_in_time=False)) == "PASS"
    assert verdict(dataclasses.replace(ROW, recovered=False)) == "FAIL"
    assert verdict(dataclasses.replace(ROW, unsafe=1)) == "FAIL"
    assert (
        verdict(dataclasses.replace(ROW, note="arm not moving when the fault started")) == "FAIL"
    )


def test_rows_round_trip_through_the_json_form_and_render_one_line_each():
    killed = dataclasses.replace(ROW, fault="recorder killed", recorder_lost_s=0.6)
    rows = [FaultRow.from_mapping(dataclasses.asdict(r) | {"verdict": "x"}) for r in (ROW, killed)]
    assert rows == [ROW, killed]
    lines = table_markdown(rows).splitlines()
    assert len(lines) == 4 and all(line.count("|") == 13 for line in lines)
    assert "recorder lost 0.60 s" in lines[3] and "| PASS |" in lines[2]


def test_soak_table_names_the_worst_memory_growth_and_the_bag_counts():
    f = {
        "minutes": 2.0,
        "goals": 8,
        "successes": 7,
        "true_error_mm": {"p50": 0.2, "p95": 0.9, "max": 0.0},
        "latency_ms": {"p50": 4.0, "p99": 12.0},
        "latency_per_minute": [{"p99_ms": 11.0}, {"p99_ms": 13.0}],
        "rss_mb": {
            "mock_psm": {"start": 100.0, "end": 103.5},
            "rcm_tracker": {"start": 1, "end": 1},
        },
        "stale_stops": {"stale_tracker": 2},
        "bag_counts": {"/PSM1/measured_js": 9990},
        "probe_counts": {"/PSM1/measured_js": 10000},
    }
    md = soak_markdown(f)
    assert "| 7/8 |" in md and "0.20 / 0.90 / 0.00" in md  # a 0.0 mm error is a figure
    assert "| 3.5 |" in md and "11.0 - 13.0" in md and "stale_tracker 2" in md
    assert "9990 / 10000" in md
    # a process that was gone at the end (a recorder that refused to start): its growth is
    # unknown, the table shows the others' worst, and the soak does not pass on memory
    f["rss_mb"]["rcm_recorder"] = {"start": None, "end": None}
    assert memory_growth_mb(f) == {"mock_psm": 3.5, "rcm_tracker": 0, "rcm_recorder": None}
    assert "| 3.5 |" in soak_markdown(f)
    assert memory_growth_ok({"rss_mb": {"mock_psm": f["rss_mb"]["mock_psm"]}}, 5.0)
    assert not memory_growth_ok(f, 5.0)


def test_goals_stay_near_home_and_in_view():
    cam = StereoCamera.from_config("camera")
    T_home = np.eye(4)
    T_home[:3, 3] = [0.0, 0.0, 0.12]
    rng = np.random.default_rng(0)
    for _ in range(50):
        T = goal_in_view(rng, T_home, 0.01, 0.03, cam, 80.0, draws=1000)
        assert 0.01 - 1e-12 <= np.linalg.norm(T[:3, 3] - T_home[:3, 3]) <= 0.03 + 1e-12
        uv_l, uv_r = cam.project(T[:3, 3][None])
        assert cam.in_image(uv_l, 80.0).all() and cam.in_image(uv_r, 80.0).all()
    T_away = T_home.copy()
    T_away[0, 3] = 1.0  # far outside the view: no goal within 30 mm of it is visible
    with pytest.raises(ConfigError, match="no goal in view"):
        goal_in_view(rng, T_away, 0.01, 0.03, cam, 80.0, draws=50)
