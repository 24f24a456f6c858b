"""The 2-minute soak (rcm-soak --minutes 2): goals reached, memory flat, the bag complete."""

import json

import pytest

from rcm_control.faults.soak import main

pytestmark = pytest.mark.slow


def test_two_minute_soak(tmp_path):
    code = main(["--out", str(tmp_path), "--minutes", "2"])
    f = json.loads((tmp_path / "soak.json").read_text())
    assert "error" not in f, f
    assert f["goals"] >= 4
    assert f["successes"] >= f["goals"] - 1, f  # at most one miss in two minutes
    assert all(v["end"] - v["start"] <= 20.0 for v in f["rss_mb"].values()), f["rss_mb"]
    # the bag holds what this process saw over the same window (both sides lossless on loopback)
    for topic, n_probe in f["probe_counts"].items():
        assert f["bag_counts"].get(topic, 0) >= 0.99 * n_probe, (topic, f["bag_counts"], n_probe)
    assert all(v == 0 for v in f["exit_codes"].values()), f["exit_codes"]
    assert code == 0
