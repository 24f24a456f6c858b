"""The fault catalogue: the shipped one loads; malformed entries are refused naming the bad value."""

import pytest

from rcm_control.exceptions import ConfigError
from rcm_control.faults.catalog import Expect, FaultKind, load_campaign, parse_fault

PROCESSES = frozenset({"mock_psm", "rcm_tracker", "rcm_controller", "rcm_recorder"})
RELAYED = {"measured_js": ["/PSM1/measured_js", "sensor_msgs/msg/JointState", "mock_psm"]}


def test_shipped_catalogue_covers_each_kind_and_both_expectations() -> None:
    cfg, faults = load_campaign(processes=PROCESSES)
    assert {f.kind for f in faults} == set(FaultKind)
    assert {f.expect for f in faults} == set(Expect)
    assert all(f.relay is not None for f in faults if f.kind is FaultKind.RELAY)
    assert cfg.goal_distance_m[0] < cfg.goal_distance_m[1]


@pytest.mark.parametrize(
    ("entry", "bad"),
    [
        ({"name": "x", "kind": "explode", "expect": "stop"}, "explode"),
        ({"name": "x", "kind": "signal", "expect": "stop", "target": "rcm_nope", "duration_s": 1},
         "rcm_nope"),
        ({"name": "x", "kind": "signal", "expect": "stop", "target": "mock_psm"}, "duration_s"),
        ({"name": "x", "kind": "relay", "expect": "stop", "topics": "images", "duration_s": 1,
          "relay": {}}, "images"),
        ({"name": "x", "kind": "relay", "expect": "stop", "topics": ["measured_js"], "duration_s": 1,
          "relay": {"drop_fraction": 2.0}}, "drop_fraction"),
        ({"name": "x", "kind": "load", "expect": "continue", "duration_s": 1, "colour": "red"}, "colour"),
        ({"name": "x", "kind": "hide_tool", "expect": "stop"}, "duration_s"),
    ],
)  # fmt: skip
def test_bad_fault_entries_are_refused_naming_the_value(entry: dict, bad: str) -> None:
    with pytest.raises(ConfigError, match=bad):
        parse_fault(entry, RELAYED, set(PROCESSES))
