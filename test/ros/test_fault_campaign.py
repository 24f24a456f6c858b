"""The fault campaign's CI-sized subset over the real node processes (rcm-fault-campaign).

Three faults, one of each family that must stop the arm (a frozen process, a lost input stream,
a killed controller): every command over the run finite and within limits, the arm stopped within
the campaign's deadline, and the goal reached again after the fault clears.
"""

import json

import pytest

from rcm_control.faults.campaign import main

pytestmark = pytest.mark.slow
SUBSET = ["tracker frozen", "joint states stop", "controller killed"]


def test_ci_subset_of_the_campaign(tmp_path):
    code = main(["--out", str(tmp_path), "--faults", ",".join(SUBSET)])
    summary = json.loads((tmp_path / "campaign.json").read_text())
    rows = {r["fault"]: r for r in summary["rows"]}
    assert sorted(rows) == sorted(SUBSET)
    assert summary["unsafe_commands"] == 0
    for name, r in rows.items():
        assert r["stopped_in_time"], (name, r)
        assert r["recovered"], (name, r, (tmp_path / "campaign.md").read_text())
    assert code == 0
