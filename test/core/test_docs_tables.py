"""The generated tables of README.md and docs/ (rcm_control.bench.tables, ``rcm-bench-tables``)."""

from __future__ import annotations

import csv
import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from rcm_control.bench import tables
from rcm_control.bench.tables import REPO, MarkerError, TableSourceError
from rcm_control.sim.report import CSV_FIELDS


def _copy_docs(tmp_path: Path) -> Path:
    """A copy of README.md and docs/ (without pictures) to edit."""
    shutil.copy(REPO / "README.md", tmp_path / "README.md")
    shutil.copytree(REPO / "docs", tmp_path / "docs", ignore=shutil.ignore_patterns("*.png"))
    return tmp_path


def _write_seeds(root: Path, n: int = 3) -> dict:
    """A seeds file made of the committed seed-1 bench, seed k with its tip error scaled by k."""
    one = json.loads((REPO / tables.SOURCES["tracker"]).read_text())
    runs = []
    for k in range(1, n + 1):
        d = json.loads(json.dumps(one))
        d["seed"] = k
        d["tip_position_error_mm"]["median"] = one["tip_position_error_mm"]["median"] * k
        runs.append(d)
    path = root / tables.SOURCES["tracker_seeds"]
    path.write_text(json.dumps({"settings": {}, "runs": runs}))
    return one


def _edit_json(root: Path, source: str, edit) -> None:
    path = root / tables.SOURCES[source]
    data = json.loads(path.read_text())
    edit(data)
    path.write_text(json.dumps(data))


def test_committed_tables_are_current() -> None:
    """Every marked table whose result files are committed equals what the generator draws."""
    out = tables.update(REPO, write=False)
    assert out.stale == [], f"stale tables (run rcm-bench-tables): {out.stale}"
    # the three result files this repository commits beside the docs are read, not skipped
    for name in ("study", "demo", "demo-sample"):
        assert name not in [n for n, _ in out.missing + out.skipped]


def test_edited_json_makes_its_table_stale(tmp_path, capsys) -> None:
    root = _copy_docs(tmp_path)
    _write_seeds(root)
    assert tables.main(["--root", str(root)]) == 0
    assert tables.main(["--check", "--root", str(root)]) == 0

    def other_successes(d: dict) -> None:  # always a different count, whatever the report says
        rr = d["summary"]["rr"]
        rr["successes"] = (rr["successes"] + 1) % (rr["goals"] + 1)

    _edit_json(root, "demo", other_successes)
    out = tables.update(root, write=False)
    assert ("README.md", "demo") in out.stale
    assert tables.main(["--check", "--root", str(root)]) == 1
    assert "stale: table demo in README.md" in capsys.readouterr().err
    # rewriting brings the docs back in line and puts the edited figure in the table
    assert tables.main(["--root", str(root)]) == 0
    assert tables.main(["--check", "--root", str(root)]) == 0
    rr = json.loads((root / tables.SOURCES["demo"]).read_text())["summary"]["rr"]
    row = next(
        r for r in (root / "README.md").read_text().splitlines() if r.startswith("| success")
    )
    assert (
        row.rstrip(" |").split("|")[-1].strip() == f"{rr['successes']}/{rr['goals']}"
    )  # rr: last


def test_tracker_table_from_the_seeds_file(tmp_path) -> None:
    root = _copy_docs(tmp_path)
    one = _write_seeds(root, n=3)
    md = tables.render("tracker", root)
    med = one["tip_position_error_mm"]["median"]
    assert "seeds 1-3" in md
    row = next(line for line in md.splitlines() if line.startswith("| tip position error"))
    # seed 1 column: the committed bench; seeds column: the range from seed 1 to seed 3 (3 x)
    assert f"| {med:.2f} / " in row
    assert f"{med:.2f}-{3 * med:.2f} / " in row
    assert tables.main(["--root", str(root)]) == 0
    assert row in (root / "README.md").read_text()


def test_missing_key_raises_an_error_naming_file_and_key(tmp_path) -> None:
    root = _copy_docs(tmp_path)
    _edit_json(root, "demo", lambda d: d.pop("summary"))
    with pytest.raises(TableSourceError) as e:
        tables.render("demo", root)
    assert e.value.path == "docs/demo/report.json"
    assert e.value.key == "summary"
    assert "docs/demo/report.json" in str(e.value) and "'summary'" in str(e.value)

    _write_seeds(root)
    _edit_json(root, "tracker", lambda d: d["tip_position_error_mm"].pop("p95"))
    with pytest.raises(TableSourceError) as e:
        tables.render("tracker", root)
    assert e.value.key == "tip_position_error_mm.p95"
    # a missing key fails the command too, naming it
    assert tables.main(["--check", "--root", str(root)]) == 1


def test_missing_key_in_a_seed_names_the_seed(tmp_path) -> None:
    root = _copy_docs(tmp_path)
    _write_seeds(root)

    def drop(d: dict) -> None:
        d["runs"][1].pop("tracker_cpu_rate_hz")

    _edit_json(root, "tracker_seeds", drop)
    with pytest.raises(TableSourceError) as e:
        tables.render("tracker", root)
    assert e.value.key == "runs.1.tracker_cpu_rate_hz"


def test_missing_required_file_fails_check(tmp_path, capsys) -> None:
    root = _copy_docs(tmp_path)
    (root / tables.SOURCES["tracker_seeds"]).unlink(missing_ok=True)
    assert tables.main(["--check", "--root", str(root)]) == 1
    assert "docs/tracker/bench_seeds.json: file missing" in capsys.readouterr().err


def test_missing_optional_file_only_warns(tmp_path, capsys) -> None:
    root = _copy_docs(tmp_path)
    _write_seeds(root)
    assert tables.main(["--root", str(root)]) == 0
    for name in ("kinematics", "nodes"):
        (root / tables.SOURCES[name]).unlink(missing_ok=True)
    assert tables.main(["--check", "--root", str(root)]) == 0
    err = capsys.readouterr().err
    assert "warning: table kinematics left as it is" in err
    assert "warning: table nodes left as it is" in err
    # a file that is there but broken is an error, optional or not
    broken = root / tables.SOURCES["kinematics"]
    broken.parent.mkdir(parents=True, exist_ok=True)
    broken.write_text("{not json")
    assert tables.main(["--check", "--root", str(root)]) == 1
    assert "docs/bench/kinematics.json: not JSON" in capsys.readouterr().err


def test_benchmark_json_becomes_a_table(tmp_path) -> None:
    root = _copy_docs(tmp_path)
    path = root / tables.SOURCES["kinematics"]
    path.parent.mkdir(parents=True, exist_ok=True)
    bench = {
        "command": "rcm-bench-kinematics --json docs/bench/kinematics.json",
        "machine": {"cpu_count": 2},
        "figures": {"fk_tool_tip_us": 4.71, "tick": {"rr": {"p50_us": 615.0}}, "lost": None},
        "labels": {"fk_tool_tip_us": "FK tool tip"},
    }
    path.write_text(json.dumps(bench))
    md = tables.render("kinematics", root)
    assert "| FK tool tip (`fk_tool_tip_us`) | 4.71 |" in md
    assert "| `tick.rr.p50_us` | 615 |" in md
    assert "| `lost` | - |" in md
    assert "| command | `rcm-bench-kinematics --json docs/bench/kinematics.json` |" in md
    assert "| machine | cpu_count 2 |" in md
    bench.pop("figures")
    path.write_text(json.dumps(bench))
    with pytest.raises(TableSourceError) as e:
        tables.render("kinematics", root)
    assert e.value.key == "figures"


def test_marker_without_end_and_unknown_table(tmp_path) -> None:
    root = _copy_docs(tmp_path)
    readme = root / "README.md"
    text = readme.read_text()
    readme.write_text(text.replace("<!-- /table:demo -->", ""))
    with pytest.raises(MarkerError) as e:
        tables.update(root, write=False)
    assert e.value.name == "demo" and e.value.path == "README.md"
    readme.write_text(text + "\n<!-- table:no_such -->\n<!-- /table:no_such -->\n")
    with pytest.raises(MarkerError) as e:
        tables.update(root, write=False)
    assert e.value.name == "no_such"


def test_condense_study_keeps_the_medians(tmp_path) -> None:
    """study.json holds the per-level median and IQR/2 of the run's episodes."""
    out = tmp_path / "run"
    out.mkdir()
    rng = np.random.default_rng(0)
    rows = []
    for study in ("out_of_view", "full"):
        for level in (0.0, 50.0):
            for ep in range(5):
                rows.append(
                    {
                        "study": study,
                        "controller": "rr",
                        "level_percent": level,
                        "episode": ep,
                        "final_pos_mm": float(rng.uniform(0, 10)),
                        "final_ori_deg": float(rng.uniform(0, 1)),
                        "track_pos_mm": float(rng.uniform(0, 10)),
                        "track_ori_deg": float(rng.uniform(0, 1)),
                        "converged": ep < 2,
                        "steps": 100 + ep,
                    }
                )
    with (out / "results.csv").open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=CSV_FIELDS)
        w.writeheader()
        w.writerows(rows)
    header = [
        "Command: `rcm-bench-study --out run` (seed 1).",
        "Run: 20 episodes in 12.5 s on 2 process(es).",
    ]
    (out / "run.json").write_text(json.dumps({"header": header}))
    root = tmp_path / "repo"
    dest = tables.condense_study(out, root)
    data = json.loads(dest.read_text())
    assert data["episodes"] == 20 and data["levels"] == 2 and data["episodes_per_level"] == 5
    assert data["wall_time_s"] == 12.5 and data["jobs"] == 2
    assert data["command"] == "rcm-bench-study --out run"
    assert data["controller_steps"] == sum(r["steps"] for r in rows)
    assert list(data["methods"]) == ["rr"]
    cell = data["cells"]["full"]["rr"][1]
    mine = np.array(
        [r["final_pos_mm"] for r in rows if r["study"] == "full" and r["level_percent"] == 50.0]
    )
    q1, med, q3 = np.percentile(np.array([float(f"{x:.6g}") for x in mine]), [25, 50, 75])
    assert cell["level_percent"] == 50.0 and cell["n"] == 5
    assert cell["final_pos_mm"] == pytest.approx([med, 0.5 * (q3 - q1)])
    assert cell["converged_percent"] == 40.0


def test_condense_study_needs_the_run_line(tmp_path) -> None:
    out = tmp_path / "run"
    out.mkdir()
    (out / "results.csv").write_text(",".join(CSV_FIELDS) + "\n")
    (out / "run.json").write_text(json.dumps({"header": ["no figures here"]}))
    with pytest.raises(TableSourceError) as e:
        tables.condense_study(out, tmp_path / "repo")
    assert e.value.key == "header"
