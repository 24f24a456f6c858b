"""Benchmark: a seeded small run shows the paper's claims; CSV, summary, figure and CLI."""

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


@pytest.fixture(scope="module")
def proto():
    return ProtocolConfig.from_yaml()


@pytest.fixture(scope="module")
def rep():
    return ReportConfig.from_yaml()


@pytest.fixture(scope="module")
def small_run(rep):
    items = plan(
        ["out_of_view", "full"], ["baseline", "rr"], LEVELS, 8, 7, 1, rep.min_chunk_episodes
    )
    items += plan(["full"], ["ik"], BELOW, 8, 7, 1, rep.min_chunk_episodes)
    return run_benchmark(items, jobs=1)


def test_seeded_small_run_shows_the_first_three_claims(small_run, proto, rep):
    rows = small_run.rows
    for study in ("out_of_view", "full"):
        for lv in BELOW:  # below the 83.3 % threshold: RR converges (median)
            assert converged_median(rows, study, "rr", lv, proto), (study, lv)
        assert (
            stats(rows, study, "rr", 100.0, "final_pos_mm")[0] > rep.baseline_fail_mm
        )  # degrades past it
        assert converged_median(rows, study, "baseline", 0.0, proto)
        for lv in LEVELS[1:]:  # the frozen calibration fails from 33 % on
            assert stats(rows, study, "baseline", lv, "final_pos_mm")[0] > rep.baseline_fail_mm
    for lv in BELOW:  # IK matches RR on the full chain
        assert converged_median(rows, "full", "ik", lv, proto)
        ik, rr = (
            stats(rows, "full", "ik", lv, "final_pos_mm"),
            stats(rows, "full", "rr", lv, "final_pos_mm"),
        )
        assert abs(ik[0] - rr[0]) < proto.converged_median_mm
    text = "\n".join(claims(rows, proto, rep))
    assert (
        text.count("REPRODUCED") >= 5
        and "RR converges below the threshold (full): REPRODUCED" in text
    )


def test_results_do_not_depend_on_the_split(rep):
    a = run_benchmark(
        plan(["full"], ["rr"], (0.0, 100.0), 3, 5, 1, rep.min_chunk_episodes), 1
    ).rows
    b = run_benchmark(plan(["full"], ["rr"], (100.0,), 3, 5, 1, rep.min_chunk_episodes), 1).rows
    assert [r for r in a if r["level_percent"] == 100.0] == b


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
