"""The demo's real-time figures: joint-state gaps, command latency, tracker rate and drops."""

import json

import numpy as np
import pytest

from rcm_control.demo.thread_trial import GoalResult, TrialReport
from rcm_control.demo.timing import gap_figures, latency_figures, tracker_figures


def test_gaps_show_a_stall_in_p99_and_max():
    t = list(np.arange(0.0, 10.0, 0.01))  # 100 Hz for 10 s
    even = gap_figures(t)
    assert even["gap_p50_ms"] == pytest.approx(10.0) and even["gap_max_ms"] == pytest.approx(10.0)
    stalled = [x for x in t if not 5.0 < x < 8.5]  # 3.5 s without measured_js
    f = gap_figures(stalled[::-1])  # order does not matter
    assert f["gap_max_ms"] == pytest.approx(3500.0, abs=10.0)
    assert f["gap_p50_ms"] == pytest.approx(10.0)
    assert gap_figures([1.0]) == {"gap_p50_ms": None, "gap_p99_ms": None, "gap_max_ms": None}


def test_latency_is_measured_from_the_newest_earlier_joint_state():
    js = np.arange(0.0, 1.0, 0.01)
    jv = js + 0.0008  # event-driven: 0.8 ms after each measured_js
    f = latency_figures(js, np.append(jv, -1.0))  # a command before any joint state: left out
    assert f["latency_p50_ms"] == pytest.approx(0.8) and f["latency_p99_ms"] == pytest.approx(0.8)
    timer = latency_figures(js, np.arange(0.0025, 1.0, 0.005))  # 200 Hz timer, offset 2.5 ms
    assert timer["latency_p50_ms"] == pytest.approx(5.0, abs=2.6)
    assert timer["latency_p99_ms"] <= 10.0
    assert latency_figures([5.0], [1.0]) == {"latency_p50_ms": None, "latency_p99_ms": None}


def test_tracker_rate_and_drops_over_the_window():
    start, end = {"frames": "100", "rate_hz": "20"}, {"frames": "700", "rate_hz": "25"}
    f = tracker_figures(start, end, camera_frames=900, window_s=30.0)
    assert f["frames"] == 600 and f["rate_hz"] == pytest.approx(20.0)
    assert f["frames_dropped"] == 300 and f["dropped_source"].startswith("camera")
    own = tracker_figures(
        {**start, "frames_dropped": "10"}, {**end, "frames_dropped": "42"}, 900, 30.0
    )
    assert own["frames_dropped"] == 32 and "frames_dropped" in own["dropped_source"]
    none = tracker_figures({}, {}, None, 30.0)
    assert none["rate_hz"] is None and none["frames_dropped"] is None


def test_report_has_the_real_time_table(tmp_path):
    r = TrialReport(results=[GoalResult("rr", 0, True, 0.3, True, True, 2.0, "goal_reached")])
    r.timing["rr"] = {
        "tracker": tracker_figures({"frames": "0"}, {"frames": "870"}, 900, 30.0),
        "measured_js": gap_figures(np.arange(0.0, 10.0, 0.01)),
        "controller": latency_figures([0.0, 0.01], [0.0009, 0.0108]),
    }
    r.write(tmp_path, ("rr",), 0.00177)
    md = (tmp_path / "report.md").read_text()
    assert "## Real time" in md
    assert "| Tracker processed frames [Hz] | 29.0 |" in md
    assert "| Tracker frames dropped | 30 |" in md
    assert "| measured_js gap p99 [ms] | 10.0 |" in md
    assert "| measured_js -> servo_jv p50 [ms] | 0.85 |" in md
    data = json.loads((tmp_path / "report.json").read_text())
    assert data["timing"]["rr"]["tracker"]["frames_dropped"] == 30
    empty = TrialReport()
    empty.write(tmp_path / "e", ("rr",), 0.00177)
    assert "Real time" not in (tmp_path / "e" / "report.md").read_text()
