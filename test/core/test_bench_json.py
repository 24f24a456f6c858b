"""``--json PATH`` of the benchmarks and of ``rcm-replay``: every key, finite figures, the command.

The keys checked here are the ones the docs' table generator reads from ``docs/bench/*.json``.
Speeds are benchmark figures, not test results: nothing here asserts how fast a call is.
"""

import json
import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from rcm_control.bench import record

REPO = Path(__file__).resolve().parents[2]
SAMPLE_BAG = REPO / "bags" / "sample"
MACHINE_KEYS = {"cpu_model", "cpu_count", "load_avg_1min", "python", "numpy", "pinocchio"}
KINEMATICS_KEYS = {
    "fk_link_poses_us",
    "fk_tool_tip_us",
    "link4_body_jacobian_us",
    "tool_body_jacobian_us",
    "fk_and_jacobians_us",
    "lumped_transform_us",
    "imaginary_chain_poses_us",
}
CONTROLLERS = {"rr", "rr_out_of_view", "ik", "baseline"}
BAG_RATE_KEYS = {"msg_per_s", "mib_per_s", "real_time_x"}
TRACKER_PASS_KEYS = {
    "stereo_frames_rendered",
    "render_s",
    "frames_per_s",
    "real_time_x",
    "tracked",
    "frames",
    "tip_position_median_mm",
    "tip_position_median_uncorrected_mm",
    "tip_rotation_median_deg",
    "tip_rotation_median_uncorrected_deg",
}


def leaves(tree, path=()):
    """(path, value) of every non-container value of a JSON tree."""
    if isinstance(tree, dict):
        for k, v in tree.items():
            yield from leaves(v, (*path, k))
    elif isinstance(tree, list):
        for i, v in enumerate(tree):
            yield from leaves(v, (*path, i))
    else:
        yield path, tree


def assert_positive_figures(figures):
    values = list(leaves(figures))
    assert values
    for path, v in values:
        assert isinstance(v, int | float) and not isinstance(v, bool), (path, v)
        assert math.isfinite(v) and v > 0, (path, v)


def load(path, command):
    """The JSON written at ``path``; checks the parts every benchmark JSON has."""
    doc = json.loads(Path(path).read_text())
    assert {"command", "machine", "settings", "figures"} <= set(doc)
    assert doc["command"] == command
    assert set(doc["machine"]) == MACHINE_KEYS
    assert doc["machine"]["cpu_count"] >= 1 and doc["machine"]["cpu_model"]
    assert doc["machine"]["numpy"] == np.__version__
    return doc


# --- the writer ------------------------------------------------------------------------------


def test_tidy_keeps_significant_digits_and_writes_nan_as_null():
    out = record.tidy(
        {"a": 1234.56789, "b": float("nan"), "c": [np.float32(0.5), np.int64(3)], "d": np.bool_(1)}
    )
    assert out == {"a": 1234.57, "b": None, "c": [0.5, 3], "d": True}
    assert type(out["c"][1]) is int and type(out["d"]) is bool
    assert record.tidy(-0.000123456789) == -0.000123457
    assert record.tidy(float("inf")) is None and record.tidy(0.0) == 0.0


def test_cpu_model_from_cpuinfo_and_fallback(tmp_path):
    info = tmp_path / "cpuinfo"
    info.write_text("processor\t: 0\nvendor_id\t: X\nmodel name\t: Example CPU 9000\n")
    assert record.cpu_model(info) == "Example CPU 9000"
    assert record.cpu_model(tmp_path / "missing")  # platform's answer, never empty


def test_write_json_records_the_quoted_command(tmp_path):
    doc = record.write_json(
        tmp_path / "sub" / "x.json", "rcm-bench-x", ["--n", "a b"], {"n": 1}, {"t_s": float("nan")}
    )
    assert doc["command"] == "rcm-bench-x --n 'a b'"
    assert json.loads((tmp_path / "sub" / "x.json").read_text()) == doc
    assert doc["figures"] == {"t_s": None}
    assert "labels" not in doc


# --- the benchmarks at their smallest settings -----------------------------------------------


def test_kinematics_json(tmp_path, capsys):
    from rcm_control.bench.kinematics import main

    out = tmp_path / "kinematics.json"
    argv = ["--number", "3", "--json", str(out)]
    assert main(argv) == 0
    printed = capsys.readouterr().out
    doc = load(out, "rcm-bench-kinematics " + " ".join(argv))
    assert set(doc["figures"]) == KINEMATICS_KEYS
    assert_positive_figures(doc["figures"])
    assert set(doc["labels"]) == KINEMATICS_KEYS
    for key, label in doc["labels"].items():  # each figure is the one printed on its label's row
        row = next(line for line in printed.splitlines() if line.startswith(label))
        assert float(row.split()[-1]) == pytest.approx(doc["figures"][key], abs=0.006)
    assert doc["settings"] == {"calls_per_repeat": 3, "repeats": 5}


def test_kinematics_rejects_zero_calls(tmp_path):
    from rcm_control.bench.kinematics import main

    with pytest.raises(SystemExit):
        main(["--number", "0", "--json", str(tmp_path / "k.json")])
    assert not (tmp_path / "k.json").exists()


@pytest.mark.slow
def test_nodes_json_in_process_part(tmp_path):
    from rcm_control.bench.nodes import WARMUP_TICKS, main

    out = tmp_path / "nodes.json"
    argv = ["--ticks", str(WARMUP_TICKS + 20), "--skip-dds", "--json", str(out)]
    assert main(argv) == 0
    doc = load(out, "rcm-bench-nodes " + " ".join(argv))
    assert set(doc["figures"]) == {"controller_tick"}  # the DDS part was skipped
    ticks = doc["figures"]["controller_tick"]
    assert set(ticks) == CONTROLLERS
    for name in CONTROLLERS:
        assert set(ticks[name]) == {"p50_us", "p99_us", "law_p50_us", "rest_p50_us"}
        assert ticks[name]["p50_us"] <= ticks[name]["p99_us"]
        assert ticks[name]["law_p50_us"] < ticks[name]["p99_us"]  # the law is part of the step
    assert_positive_figures(ticks)
    assert doc["settings"]["dds"] is False and doc["settings"]["ticks"] == WARMUP_TICKS + 20


def test_nodes_rejects_ticks_within_the_warm_up():
    from rcm_control.bench.nodes import WARMUP_TICKS, main

    with pytest.raises(SystemExit):
        main(["--ticks", str(WARMUP_TICKS), "--skip-dds"])


def test_bags_json(tmp_path):
    from rcm_control.bench.bags import main

    out = tmp_path / "bags.json"
    argv = ["--duration", "0.1", "--json", str(out)]
    assert main(argv) == 0
    doc = load(out, "rcm-bench-bags " + " ".join(argv))
    f = doc["figures"]
    assert set(f) == {"bag", "raw_cdr", "decoded"}
    assert set(f["bag"]) == {"messages", "duration_s", "size_mib", "write_s"}
    assert set(f["raw_cdr"]) == set(f["decoded"]) == BAG_RATE_KEYS
    assert_positive_figures(f)
    # 0.1 s at 200 Hz on two joint topics and 30 Hz on two image topics
    assert f["bag"]["messages"] == 2 * 20 + 2 * 3 and f["bag"]["duration_s"] == 0.1
    assert doc["settings"]["duration_s"] == 0.1 and doc["settings"]["tracker"] is False


@pytest.mark.slow
def test_bags_json_with_tracker(tmp_path):
    from rcm_control.bench.bags import main

    out = tmp_path / "bags.json"
    argv = ["--duration", "0.1", "--tracker", "--tracker-duration", "0.3", "--json", str(out)]
    assert main(argv) == 0
    doc = load(out, "rcm-bench-bags " + " ".join(argv))
    tr = doc["figures"]["tracker"]
    assert set(tr) == TRACKER_PASS_KEYS
    assert_positive_figures(tr)
    assert tr["tracked"] <= tr["frames"] == tr["stereo_frames_rendered"]


# --- rcm-replay --json on the shipped sample bag ---------------------------------------------


def test_replay_check_json(tmp_path):
    from rcm_control.bag.replay_cli import main

    out = tmp_path / "check.json"
    assert main(["rcm-replay", str(SAMPLE_BAG), "--check", "--json", str(out)]) == 0
    doc = load(out, f"rcm-replay {SAMPLE_BAG} --check --json {out}")
    f = doc["figures"]
    meta = yaml.safe_load((SAMPLE_BAG / "metadata.yaml").read_text())
    meta = meta["rosbag2_bagfile_information"]
    assert f["messages"] == meta["message_count"] == sum(f["counts"].values())
    assert f["problems"] == []
    timing = ("bag_time_s", "wall_s", "msg_per_s", "real_time_x")
    assert_positive_figures({k: f[k] for k in timing})


@pytest.mark.slow
def test_replay_track_json_matches_its_report(tmp_path):
    from rcm_control.bag.offline import REPORT_FILE
    from rcm_control.bag.replay_cli import main

    before = {p.name: p.stat().st_mtime_ns for p in SAMPLE_BAG.iterdir()}
    bag_out, out = tmp_path / "replay", tmp_path / "replay.json"
    argv = ["rcm-replay", str(SAMPLE_BAG), "--output", str(bag_out), "--json", str(out)]
    assert main(argv) == 0
    doc = load(out, " ".join(argv))
    f = doc["figures"]
    report = yaml.safe_load((bag_out / REPORT_FILE).read_text())
    for key in ("frames", "tracked", "lost", "errors", "first_ns", "last_ns"):
        assert f[key] == report[key]
    for key, v in report["vs_ground_truth"].items():
        assert f["vs_ground_truth"][key] == pytest.approx(v, rel=1e-5)
    assert doc["settings"]["bag"] == str(SAMPLE_BAG) and doc["settings"]["mode"] == "tracker"
    assert f["frames"] > 0 and f["tracked"] > 0
    assert_positive_figures({k: f[k] for k in ("bag_time_s", "wall_s", "real_time_x")})
    assert_positive_figures(f["vs_ground_truth"])
    assert {p.name: p.stat().st_mtime_ns for p in SAMPLE_BAG.iterdir()} == before
