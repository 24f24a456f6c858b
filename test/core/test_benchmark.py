"""Benchmark: a seeded small run shows the paper's claims; CSV, summary, figure and CLI."""

import re

import pytest

from rcm_control.bench import study as cli
from rcm_control.sim.batch import plan, run_benchmark
from rcm_control.sim.protocol import ProtocolConfig
from rcm_control.sim.report import (
    CSV_FIELDS,
    ReportConfig,
    claims,
    converged_median,
    read_csv,
    stats,
    write_csv,
)

LEVELS = (0.0, 33.3, 50.0, 66.7, 100.0)  # five levels, four below the 83.3 % threshold
BELOW = LEVELS[:4]
#: Episodes per cell of the small run: the first 24 episodes of the shipped study (the sampling
#: depends only on the shipped seed, study, level and episode). Below the threshold about 1 in
#: 5 episodes does not converge, and those stop far off (degrees to tens of degrees), not near
#: the tolerance where rounding could tip them. A cell's median converges while 13 of its 24
#: episodes do; the cells hold 15 to 24 over the seeds tried, a margin of several episodes.
EPISODES = 24


@pytest.fixture(scope="module")
def proto():
    return ProtocolConfig.from_yaml()


@pytest.fixture(scope="module")
def rep():
    return ReportConfig.from_yaml()


@pytest.fixture(scope="module")
def small_run(proto, rep):
    items = plan(
        ["out_of_view", "full"],
        ["baseline", "rr"],
        LEVELS,
        EPISODES,
        proto.seed,
        1,
        rep.min_chunk_episodes,
    )
    items += plan(["full"], ["ik"], BELOW, EPISODES, proto.seed, 1, rep.min_chunk_episodes)
    return run_benchmark(items, jobs=1)


@pytest.mark.slow
def test_seeded_small_run_shows_the_first_three_claims(small_run, proto, rep):
    rows = small_run.rows
    for study in ("out_of_view", "full"):
        for lv in BELOW:  # below the 83.3 % threshold: RR converges (median)
            assert converged_median(rows, study, "rr", lv, proto), (study, lv)
        # at 100 % (|e_4| = 90 deg, outside the stable set for every pitch) it does not: no
        # episode converges there, the median would need half of them
        assert not converged_median(rows, study, "rr", 100.0, proto)
        assert converged_median(rows, study, "baseline", 0.0, proto)
        # The frozen calibration fails from 33 % on: the baseline settles where the erroneous
        # chain meets the goal, tens of mm off (30-120 mm medians over the seeds tried), well
        # past the report's 10 mm failure threshold.
        for lv in LEVELS[1:]:
            assert stats(rows, study, "baseline", lv, "final_pos_mm")[0] > rep.baseline_fail_mm
    for lv in BELOW:  # IK matches RR on the full chain
        assert converged_median(rows, "full", "ik", lv, proto), lv
    # the report's own verdicts agree: all five claims this run covers, each one REPRODUCED
    verdicts = [
        re.match(r"\*\*(.*): (REPRODUCED|NOT REPRODUCED|PARTLY)\.\*\*", c)
        for c in claims(rows, proto, rep)
    ]
    assert {v.group(1): v.group(2) for v in verdicts} == {
        "RR converges below the threshold (out_of_view)": "REPRODUCED",
        "RR converges below the threshold (full)": "REPRODUCED",
        "Baseline fails from 33% on (out_of_view)": "REPRODUCED",
        "Baseline fails from 33% on (full)": "REPRODUCED",
        "IK matches RR on the full chain below the threshold": "REPRODUCED",
    }


@pytest.mark.slow
def test_results_do_not_depend_on_the_split(proto, rep):
    seed, chunk = proto.seed, rep.min_chunk_episodes
    a = run_benchmark(plan(["full"], ["rr"], (0.0, 100.0), 3, seed, 1, chunk), 1).rows
    b = run_benchmark(plan(["full"], ["rr"], (100.0,), 3, seed, 1, chunk), 1).rows
    assert [r for r in a if r["level_percent"] == 100.0] == b


@pytest.mark.slow
def test_csv_round_trip(small_run, tmp_path):
    path = tmp_path / "results.csv"
    write_csv(small_run.rows, path)
    header = path.read_text().splitlines()[0].split(",")
    assert tuple(header) == CSV_FIELDS
    back = read_csv(path)
    assert len(back) == len(small_run.rows)
    for r0, r1 in zip(small_run.rows, back, strict=True):
        assert r0["converged"] == r1["converged"] and r0["steps"] == r1["steps"]
        assert r1["final_pos_mm"] == pytest.approx(r0["final_pos_mm"], rel=1e-5)


@pytest.mark.slow
def test_cli_writes_csv_summary_and_figure(tmp_path):
    out = tmp_path / "bench"
    code = cli.main(
        [
            "--study",
            "full",
            "--controllers",
            "rr,baseline",
            "--levels",
            "0,100",
            "--episodes",
            "2",
            "--out",
            str(out),
            "--no-progress",
        ]
    )
    assert code == 0
    rows = read_csv(out / "results.csv")
    assert len(rows) == 2 * 2 * 2 and {r["controller"] for r in rows} == {"rr", "baseline"}
    summary = (out / "summary.md").read_text()
    assert "Table II" in summary and "[0.5±0.2]" in summary and "controller steps/s" in summary
    assert (out / "error_vs_level.png").read_bytes()[:4] == b"\x89PNG"
    (out / "summary.md").unlink()
    assert cli.main(["--report-only", "--out", str(out)]) == 0  # rebuilt from results.csv
    assert (out / "summary.md").read_text() == summary
    assert cli.main(["--report-only", "--out", str(out / "missing")]) == 2


def test_cli_rejects_bad_arguments(tmp_path, capsys):
    assert cli.main(["--controllers", "pid", "--out", str(tmp_path)]) == 2
    with pytest.raises(SystemExit):
        cli.main(["--levels", "0,150"])
    with pytest.raises(SystemExit):
        cli.main(["--levels", "a,b"])
    assert cli.main(["--episodes", "0", "--out", str(tmp_path)]) == 2
    assert cli.main(["--jobs", "0", "--out", str(tmp_path)]) == 2
    assert not (tmp_path / "results.csv").exists()
