"""One reader for ROS 1 .bag, ROS 2 sqlite3 and MCAP; arm namespaces; rcm-replay on joint streams.

Fixtures are written in tmp_path with rosbags' own writers (bag/dvrk_recording.py), so these
tests need no recorded data.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml
from rosbags.rosbag1 import Writer as Writer1
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from rcm_control.bag import cli, replay_cli
from rcm_control.bag.arm import arm_namespaces, find_arm, retarget
from rcm_control.bag.dvrk_recording import write_recording
from rcm_control.bag.messages import joint_positions, pose_matrix, stamp_ns
from rcm_control.bag.reader import BagReader
from rcm_control.exceptions import BagError, BagNotFoundError
from rcm_control.kinematics import PsmKinematics

N = 60


@pytest.fixture(scope="module")
def kin() -> PsmKinematics:
    return PsmKinematics.from_config()


def _path(tmp: Path, fmt: str) -> Path:
    return tmp / ("rec.bag" if fmt == "rosbag1" else f"rec_{fmt}")


@pytest.mark.parametrize("fmt", ["rosbag1", "sqlite3", "mcap"])
def test_every_format_reads_as_the_same_ros2_messages(tmp_path, kin, fmt):
    rec = write_recording(_path(tmp_path, fmt), kin, fmt=fmt, n=N)
    with BagReader(rec.path) as r:
        assert r.formats == [fmt]
        assert r.message_count == 4 * N
        assert r.topics["/PSM2/measured_js"].msgtype == "sensor_msgs/msg/JointState"
        assert r.topics["/PSM2/measured_cp"].msgtype == "geometry_msgs/msg/PoseStamped"
        assert {t.count for t in r.topics.values()} == {N}
        js = list(r.messages(["/PSM2/measured_js"]))
        cp = list(r.messages(["/PSM2/measured_cp"]))
    assert list(js[0].msg.name)[:2] == ["outer_yaw", "outer_pitch"]
    assert not hasattr(js[0].msg.header, "seq")  # ROS 2 Header whatever the source
    assert [stamp_ns(m.msg.header) for m in js] == list(rec.stamps_ns)
    q = np.array([joint_positions(m.msg, kin) for m in js])
    np.testing.assert_array_equal(q, rec.q)
    T = np.array([pose_matrix(m.msg) for m in cp])
    np.testing.assert_allclose(T, rec.T, atol=1e-12)
    assert {m.msg.header.frame_id for m in cp} == {"ECM"}


def test_sqlite3_bag_reads_as_directory_and_as_file(tmp_path, kin):
    rec = write_recording(tmp_path / "db", kin, fmt="sqlite3", n=N)
    meta = yaml.safe_load((rec.path / "metadata.yaml").read_text())
    assert meta["rosbag2_bagfile_information"]["storage_identifier"] == "sqlite3"
    (db3,) = rec.path.glob("*.db3")
    counts = []
    for p in (rec.path, db3):
        with BagReader(p) as r:
            counts.append([m.t_ns for m in r.raw_messages()])
    assert counts[0] == counts[1] and len(counts[0]) == 4 * N


def test_window_applies_to_ros1_bags(tmp_path, kin):
    rec = write_recording(tmp_path / "w.bag", kin, n=N)
    t0 = rec.stamps_ns[10]
    with BagReader(rec.path) as r:
        got = list(r.messages(["/PSM2/measured_js"], start_ns=t0, stop_ns=rec.stamps_ns[20]))
    assert [stamp_ns(m.msg.header) for m in got] == list(rec.stamps_ns[10:20])


def test_other_files_and_damaged_bags_are_typed_errors(tmp_path, kin):
    txt = tmp_path / "notes.txt"
    txt.write_text("x")
    with pytest.raises(BagNotFoundError, match="not a bag file"):
        BagReader(txt).open()
    rec = write_recording(tmp_path / "cut.bag", kin, n=N)
    data = rec.path.read_bytes()
    rec.path.write_bytes(data[: len(data) // 2])  # a recorder killed mid-write: no index
    with pytest.raises(BagError, match=r"unreadable \.bag"):
        BagReader(rec.path).open()
    with BagReader(rec.path, strict=False) as r:  # lenient: the problem is listed, no exception
        assert r.message_count == 0
        assert any("unreadable .bag" in str(p) for p in r.problems)
    assert cli.main(["info", str(rec.path)]) == 1


def _ros1_bag_with(tmp: Path, raw_of_msg):
    """A ROS 1 bag with a custom type (unknown to the ROS 2 store) and one garbage message."""
    ts = get_typestore(Stores.ROS1_NOETIC)
    ts.register(
        get_types_from_msg("std_msgs/Header header\nfloat64 kp\nstring label", "lab/msg/Gain")
    )
    path = tmp / "custom.bag"
    with Writer1(path) as w:
        c = w.add_connection("/PSM1/gain", "lab/msg/Gain", typestore=ts)
        for k in range(3):
            T = ts.types
            hdr = T["std_msgs/msg/Header"](
                seq=k, stamp=T["builtin_interfaces/msg/Time"](sec=10 + k, nanosec=5), frame_id="f"
            )
            w.write(
                c,
                (10 + k) * 10**9 + 5,
                raw_of_msg(k, ts, T["lab/msg/Gain"](hdr, 0.5 * k, f"g{k}")),
            )
    return path


def test_ros1_custom_types_are_registered_from_the_bag(tmp_path):
    path = _ros1_bag_with(tmp_path, lambda k, ts, m: ts.serialize_ros1(m, "lab/msg/Gain"))
    with BagReader(path) as r:
        msgs = list(r.messages())
    assert [(m.msg.kp, m.msg.label, m.msg.header.stamp.sec) for m in msgs] == [
        (0.0, "g0", 10),
        (0.5, "g1", 11),
        (1.0, "g2", 12),
    ]


def test_undecodable_ros1_message_strict_raises_lenient_skips(tmp_path):
    path = _ros1_bag_with(
        tmp_path,
        lambda k, ts, m: b"\x01\x02" if k == 1 else ts.serialize_ros1(m, "lab/msg/Gain"),
    )
    with BagReader(path) as r, pytest.raises(BagError, match="does not decode"):
        list(r.messages())
    with BagReader(path, strict=False) as r:
        labels = [m.msg.label for m in r.messages()]
        assert labels == ["g0", "g2"]
        assert len(r.problems) == 1


def test_arm_namespace_found_given_or_refused():
    topics = ["/PSM2/measured_js", "/PSM2/measured_cp", "/ECM/measured_cp", "/clock"]
    assert arm_namespaces(topics) == ["PSM2"]
    assert find_arm(topics, None, "b") == "PSM2"
    assert find_arm(topics, "/PSM2", "b") == "PSM2"
    with pytest.raises(BagError, match="no /PSM1/ topics"):
        find_arm(topics, "PSM1", "b")
    with pytest.raises(BagError, match="give one with --arm"):
        find_arm([*topics, "/PSM3/measured_js"], None, "b")
    with pytest.raises(BagError, match=r"\[\]"):
        find_arm(["/clock"], None, "b")
    assert retarget("/PSM1/jaw/measured_js", "PSM3") == "/PSM3/jaw/measured_js"
    assert retarget("/rcm_tracker/lumped_error", "PSM3") == "/rcm_tracker/lumped_error"


def test_info_names_format_and_arm(tmp_path, kin, capsys):
    rec = write_recording(tmp_path / "i.bag", kin, arm="PSM3", n=N)
    assert cli.main(["info", str(rec.path)]) == 0
    out = capsys.readouterr().out
    assert "format:   rosbag1" in out and "arms:     PSM3" in out
    assert f"messages: {4 * N}" in out


def _report(out: Path) -> dict:
    return yaml.safe_load((out / "replay_report.yaml").read_text())


def test_replay_without_images_skips_the_tracker_and_checks(tmp_path, kin, capsys):
    rec = write_recording(tmp_path / "r.bag", kin, n=N)
    assert replay_cli.main(["rcm-replay", str(rec.path), "--output", str(tmp_path / "o")]) == 0
    out = capsys.readouterr().out
    assert "skipped: the tracker (no image topics" in out
    assert f"{4 * N} messages" in out
    assert not (tmp_path / "o").exists()


@pytest.mark.timeout(120)
def test_controller_on_joint_stream_with_window(tmp_path, kin, capsys):
    rec = write_recording(tmp_path / "c.bag", kin, arm="PSM2", n=150)
    out = tmp_path / "c_out"
    argv = ["rcm-replay", str(rec.path), "--controller", "--output", str(out)]
    assert replay_cli.main([*argv, "--start", "0.2", "--duration", "0.5"]) == 0
    rep = _report(out)
    assert rep["joint_topic"] == "/PSM2/measured_js"
    assert rep["joint_messages"] == 50  # 0.5 s at 100 Hz
    assert rep["goal_source"] == "setpoint_js" and rep["goals"] >= 4 and rep["rejected_goals"] == 0
    assert rep["all_finite"] and rep["within_limits"]
    assert rep["stale_stops"] == 0
    assert rep["gap_p99_ms"] == pytest.approx(10.0, abs=1e-6)
    moving = rep["command_status"].get("ok", 0) + rep["command_status"].get("goal_reached", 0)
    assert moving >= 0.9 * rep["commands"]
    with BagReader(out) as r:
        assert set(r.topics) == {"/PSM2/servo_jv"}
        assert r.topics["/PSM2/servo_jv"].count == rep["commands"]
    assert "within the velocity limits: yes" in capsys.readouterr().out


@pytest.mark.timeout(120)
def test_controller_stops_on_a_stalled_stream(tmp_path, kin):
    # 30 readings missing = 0.31 s without measured_js, beyond joint_state_timeout_s (0.1 s)
    rec = write_recording(tmp_path / "g.bag", kin, n=100, gap=(40, 70))
    out = tmp_path / "g_out"
    assert (
        replay_cli.main(["rcm-replay", str(rec.path), "--controller", "--output", str(out)]) == 0
    )
    rep = _report(out)
    assert rep["joint_messages"] == 70
    assert rep["stale_stops"] == 1
    assert rep["command_status"]["stale_joint_states"] > 0
    assert rep["gap_max_ms"] == pytest.approx(310.0, abs=1e-6)
    assert rep["all_finite"] and rep["within_limits"]
