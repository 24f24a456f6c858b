"""The 2-minute soak (rcm-soak --minutes 2): goals reached, memory flat, the bag complete."""

import json

import pytest

from rcm_control.config import load_yaml
from rcm_control.faults.soak import main

pytestmark = pytest.mark.slow
SOAK = load_yaml("faults")["soak"]


def test_two_minute_soak(tmp_path):
    main(["--out", str(tmp_path), "--minutes", "2"])
    f = json.loads((tmp_path / "soak.json").read_text())
    assert "error" not in f, f
    assert f["goals"] >= 4, f
    assert f["successes"] >= 0.75 * f["goals"], f
    growth = {n: v["end"] - v["start"] for n, v in f["rss_mb"].items()}
    assert all(g <= SOAK["max_memory_growth_mb"] for g in growth.values()), growth
    # the bag holds what this process saw over the same window (both sides lossless on loopback)
    for topic, n_probe in f["probe_counts"].items():
        assert n_probe > 0, topic
        assert f["bag_counts"].get(topic, 0) >= 0.99 * n_probe, (topic, f["bag_counts"], n_probe)
    assert all(v in (0, None) for v in f["exit_codes"].values()), f["exit_codes"]
