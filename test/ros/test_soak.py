"""The 2-minute soak (rcm-soak --minutes 2): goals reached, the bag complete, memory of the
controller and recorder flat.

The mock PSM and the tracker grow by more than the soak's 20 MB (docs/faults: the mock about
1.7 MB/min, the tracker about 23 MB in its first minute), and on 2 cores the tracker's rate leaves
about half the goals outside 1 mm; this test holds what the 30-minute soak showed to hold.
"""

import json

import pytest

from rcm_control.config import load_yaml
from rcm_control.faults.soak import main

pytestmark = pytest.mark.slow
SOAK = load_yaml("faults")["soak"]
FLAT = ("rcm_controller", "rcm_recorder")  # measured flat over 30 min (under 2 MB)
MIN_SUCCESS_SHARE = 0.3  # 30-min soak: 49 %, 2-min soaks: 59 % (a broken loop reaches none)
MAX_MEDIAN_ERROR_MM = 2.0  # 30-min soak: 0.94 mm


def test_two_minute_soak(tmp_path):
    main(["--out", str(tmp_path), "--minutes", "2"])
    f = json.loads((tmp_path / "soak.json").read_text())
    assert "error" not in f, f
    assert f["goals"] >= 4, f
    assert f["successes"] >= MIN_SUCCESS_SHARE * f["goals"], f
    assert f["true_error_mm"]["p50"] <= MAX_MEDIAN_ERROR_MM, f["true_error_mm"]
    for name in FLAT:
        rss = f["rss_mb"][name]
        assert rss["end"] - rss["start"] <= SOAK["max_memory_growth_mb"], (name, rss)
    # the bag holds what this process saw over the same window (both sides lossless on loopback)
    for topic, n_probe in f["probe_counts"].items():
        assert n_probe > 0, topic
        assert f["bag_counts"].get(topic, 0) >= 0.99 * n_probe, (topic, f["bag_counts"], n_probe)
    assert all(v in (0, None) for v in f["exit_codes"].values()), f["exit_codes"]
