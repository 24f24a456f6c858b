"""``rcm-bench-nodes --json`` with its DDS part: controller processes and the tracker node.

Only the JSON's keys and that every figure was measured (finite, positive) are checked; how fast
the nodes are is the benchmark's figure, not a test result (see ``docs/bench/nodes.json``).
"""

import json
import math

import pytest

pytestmark = [pytest.mark.ros, pytest.mark.slow]


def test_nodes_json_with_dds(tmp_path, domain_id):
    from rcm_control.bench.nodes import RATE_KEYS, RUNS, WARMUP_TICKS, main

    out = tmp_path / "nodes.json"
    argv = ["--ticks", str(WARMUP_TICKS + 10), "--window", "2", "--json", str(out)]
    assert main(argv) == 0
    doc = json.loads(out.read_text())
    assert doc["command"] == "rcm-bench-nodes " + " ".join(argv)
    assert doc["settings"]["dds"] is True and doc["settings"]["window_s"] == 2.0
    assert doc["settings"]["rmw"].startswith("rmw_")
    f = doc["figures"]
    assert set(f) == {"controller_tick", "controller_process", "tracker_node"}
    procs = f["controller_process"]
    assert set(procs) == {key for key, *_ in RUNS}
    for rate, p in procs.items():
        assert set(p) == set(RATE_KEYS)
        for key, v in p.items():
            assert v is not None and math.isfinite(v) and v > 0, (rate, key, v)
    tr = f["tracker_node"]
    assert set(tr) == {"rate_hz", "frames", "features", "confidence", "lost"}
    assert tr["rate_hz"] > 0 and tr["frames"] > 0  # the tracker's diagnostics arrived
    assert isinstance(tr["lost"], bool) and tr["features"] >= 0
