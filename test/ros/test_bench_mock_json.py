"""``rcm-bench-mock --json``: mock PSM, tracker and controller processes, the mock's joint-state gaps.

Only the JSON's keys and that the figures were measured are checked; how regular the mock's
``measured_js`` is under load is the benchmark's figure (``docs/bench/mock.json``).
"""

import json
import math

import pytest

pytestmark = [pytest.mark.ros, pytest.mark.slow]


def test_mock_json_with_both_render_modes(tmp_path, domain_id):
    from rcm_control.bench.mock import main

    out = tmp_path / "mock.json"
    argv = ["--duration", "3", "--compare", "--json", str(out)]
    assert main(argv) == 0  # every node came up and exited with 0
    doc = json.loads(out.read_text())
    assert doc["command"] == "rcm-bench-mock " + " ".join(argv)
    assert doc["settings"]["duration_s"] == 3.0 and doc["settings"]["camera_rate_hz"] == 30.0
    f = doc["figures"]
    assert set(f) == {"render_in_node", "render_process"}
    for mode, run in f.items():
        js = run["measured_js"]
        for kind in ("stamp", "arrival"):
            assert set(js[kind]) == {"gap_p50_ms", "gap_p99_ms", "gap_max_ms"}
            assert all(v is not None and math.isfinite(v) and v > 0 for v in js[kind].values())
        assert js["rate_hz"] > 0 and run["camera"]["rate_hz"] > 0, (mode, run)
        assert run["controller_servo_jv_rate_hz"] > 0 and run["goals_sent"] >= 1
        assert set(run["tracker"]) == {"rate_hz", "frames"}
        assert run["tracker"]["frames"] > 0  # ready means the tracker processed a frame
        assert set(run["cpu_cores"]) == {"mock_psm", "rcm_tracker", "rcm_controller"}
        assert all(v > 0 for v in run["cpu_cores"].values()), run["cpu_cores"]
        assert run["load_avg_1min_start"] >= 0


#: [MB/min] allowed slope of the mock's resident memory: generous (the leak fixed in
#: rcm_control.linalg.matrix_to_quat was 1.8 MB/min; the soak allows 20 MB over 30 min).
MEMORY_SLOPE_MB_PER_MIN = 0.6


def test_mock_memory_stays_flat_over_90_s(tmp_path, domain_id):
    from rcm_control.bench.mock import main

    out = tmp_path / "memory.json"
    argv = ["--memory", "--duration", "90", "--json", str(out)]
    assert main(argv) == 0  # the mock ran throughout and exited with 0
    doc = json.loads(out.read_text())
    m = doc["figures"]["memory"]
    assert m["samples"] >= 9
    for name in ("mock_psm", "render_worker"):
        assert set(m[name]) == {
            "start_mb",
            "end_mb",
            "growth_mb",
            "slope_mb_per_min",
            "soak_projection_mb",
        }, name
        slope = m[name]["slope_mb_per_min"]
        assert slope < MEMORY_SLOPE_MB_PER_MIN, (
            f"{name}: resident memory grows {slope:.2f} MB/min over 90 s "
            f"({m[name]['start_mb']:.1f} -> {m[name]['end_mb']:.1f} MB), "
            f"allowed {MEMORY_SLOPE_MB_PER_MIN} MB/min"
        )
