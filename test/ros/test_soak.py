"""The 2-minute soak (rcm-soak --minutes 2): goals reached within 1 mm, the bag complete, every
process's memory within the soak's allowance.

Wide margins on what the 30-minute soak measured (docs/faults: 879/882 goals within 1 mm, median
0.08 mm, memory growth at most 3.7 MB): a broken loop, a biased tracker or a leak fails them, a
loaded machine does not.
"""

import json

import pytest

from rcm_control.config import load_yaml
from rcm_control.faults.soak import main

pytestmark = pytest.mark.slow
SOAK = load_yaml("faults")["soak"]
MIN_SUCCESS_SHARE = (
    0.8  # 30-min soaks: 99.4-99.7 %; 1-min soaks: 100 % (a broken loop reaches none)
)
MAX_MEDIAN_ERROR_MM = 0.5  # 30-min soak: 0.08 mm; 1-min soaks 0.06-0.08 mm


def test_two_minute_soak(tmp_path):
    main(["--out", str(tmp_path), "--minutes", "2"])
    f = json.loads((tmp_path / "soak.json").read_text())
    assert "error" not in f, f
    assert f["goals"] >= 4, f
    assert f["successes"] >= MIN_SUCCESS_SHARE * f["goals"], f
    assert f["true_error_mm"]["p50"] <= MAX_MEDIAN_ERROR_MM, f["true_error_mm"]
    for name, rss in f["rss_mb"].items():
        assert rss["end"] - rss["start"] <= SOAK["max_memory_growth_mb"], (name, rss)
    # the bag holds what this process saw over the same window (both sides lossless on loopback)
    for topic, n_probe in f["probe_counts"].items():
        assert n_probe > 0, topic
        assert f["bag_counts"].get(topic, 0) >= 0.99 * n_probe, (topic, f["bag_counts"], n_probe)
    assert all(v in (0, None) for v in f["exit_codes"].values()), f["exit_codes"]
