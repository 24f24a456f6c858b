"""Sweeps of config/benchmark.yaml (rcm_control.sim.sweep, rcm-bench-study --sweep)."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import pytest

from rcm_control.bench import study, tables
from rcm_control.sim.protocol import TrackerErrors
from rcm_control.sim.sweep import load_sweeps, tau_deg


def test_sweeps_load_and_map_their_factor() -> None:
    sweeps = load_sweeps()
    assert set(sweeps) == set(tables.SWEEP_NAMES)
    noise = sweeps["tracker_noise"]
    t = noise.tracker(4.0)
    assert t.position_noise_m == pytest.approx(4 * 0.14e-3)
    assert t.rotation_noise_rad == pytest.approx(4 * math.radians(0.37))
    assert sweeps["tracker_latency"].tracker(3) == TrackerErrors(latency_steps=3)
    assert sweeps["tracker_rate"].tracker(5) == TrackerErrors(period_steps=5)
    arm = sweeps["arm_bound"]
    assert arm.arm_tool("psm_si") == ("psm_si", "lnd_420006")
    assert tau_deg(arm, "psm_si") == pytest.approx(54.6, abs=0.05)
    assert tau_deg(arm, "psm_classic") == pytest.approx(75.6, abs=0.05)
    assert sweeps["tool_5dof"].arm_tool("single_wrist_5dof") == (None, "single_wrist_5dof")
    items = sweeps["tracker_latency"].items(1, 2, 600, quick=True)
    assert {it.factors for it in items} == {(("latency_steps", 0),), (("latency_steps", 16),)}
    assert {it.tracker.latency_steps for it in items} == {0, 16}


@pytest.mark.slow
def test_quick_arm_sweep_writes_rows_summary_figure(tmp_path: Path) -> None:
    out = tmp_path / "arm"
    assert study.main(["--sweep", "arm_bound", "--quick", "--no-progress", "--out", str(out)]) == 0
    rows = list(csv.DictReader((out / "results.csv").open()))
    assert {r["arm"] for r in rows} == {"psm_classic", "psm_si"}
    assert all(r["stable_at_goal"] in ("True", "False") for r in rows)
    data = json.loads((out / "arm_bound.json").read_text())
    assert data["tau_deg"]["psm_si"] == pytest.approx(54.6, abs=0.05)
    by_arm = {c["value"]: c for c in data["cells"]}
    # The same roll error is a larger fraction of the smaller bound.
    assert by_arm["psm_si"]["roll_error_over_tau"] > by_arm["psm_classic"]["roll_error_over_tau"]
    assert (out / "arm_bound.png").stat().st_size > 0
    # The docs' copy and table come from that JSON.
    root = tmp_path / "root"
    dest = tables.condense_sweep(out, root)
    assert dest == root / "docs/benchmark/arm_bound.json"
    assert dest.with_suffix(".png").is_file()
    assert "psm_si 54.6" in tables.render("sweep-arm_bound", root)


def test_unknown_sweep_is_an_error(capsys: pytest.CaptureFixture[str]) -> None:
    assert study.main(["--sweep", "nope", "--no-progress"]) == 2
    assert "unknown --sweep nope" in capsys.readouterr().err
