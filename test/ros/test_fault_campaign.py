"""The fault campaign's CI-sized subset over the real node processes (rcm-fault-campaign).

Four faults that must stop the arm, from three families (a frozen process, a killed and
restarted process, a wild tracker estimate through a relay): every command over the run finite
and within limits, the arm stopped within the campaign's deadline with the status the fault
calls for, the restarted controller still until a new goal, and the goal reached again after the
fault clears (true error from the mock's ground truth).
"""

import json

import pytest

from rcm_control.faults.campaign import main

pytestmark = pytest.mark.slow
#: fault -> the statuses that name its cause (a killed controller says nothing: its commands stop)
SUBSET: dict[str, set[str] | None] = {
    "tracker frozen": {"stale_tracker"},
    "controller killed": None,
    "mock killed": {"stale_joint_states"},
    "wild estimate 30 deg": {"implausible_input"},
}
MAX_ERROR_AFTER_MM = 5.0  # reached again; the campaign's own figure (docs/faults) is the tight one


def test_ci_subset_of_the_campaign(tmp_path):
    main(["--out", str(tmp_path), "--faults", ",".join(SUBSET)])
    summary = json.loads((tmp_path / "campaign.json").read_text())
    table = (tmp_path / "campaign.md").read_text()
    rows = {r["fault"]: r for r in summary["rows"]}
    assert sorted(rows) == sorted(SUBSET)
    assert summary["unsafe_commands"] == 0, table
    for name, r in rows.items():
        assert "moved the arm before a new goal" not in r["note"], (name, r["note"])
        assert r["stopped_in_time"], (name, table)
        expected = SUBSET[name]
        assert expected is None or r["status"] in expected, (name, r["status"], table)
        assert r["true_error_mm"] is not None, (name, table)
        assert r["true_error_mm"] <= MAX_ERROR_AFTER_MM, (name, table)
    assert all(code in (0, None) for code in summary["exit_codes"].values()), summary
