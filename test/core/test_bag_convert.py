"""rcm-bag convert: any bag -> ROS 2 MCAP, read back by an independent reader (mcap + mcap_ros2)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.rosbag1 import Writer as Writer1
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from rcm_control.bag import cli
from rcm_control.bag.convert import convert
from rcm_control.bag.dvrk_recording import write_recording
from rcm_control.bag.reader import BagReader
from rcm_control.exceptions import BagError, BagTopicError
from rcm_control.kinematics import PsmKinematics

N = 40


@pytest.fixture(scope="module")
def kin() -> PsmKinematics:
    return PsmKinematics.from_config()


def read_independently(bag_dir: Path) -> list[tuple[str, str, int, object]]:
    """(topic, schema name, log time, decoded message) of every message, with mcap + mcap_ros2."""
    out = []
    for f in sorted(bag_dir.glob("*.mcap")):
        with f.open("rb") as fh:
            reader = make_reader(fh, decoder_factories=[DecoderFactory()])
            for schema, channel, record, msg in reader.iter_decoded_messages():
                out.append((channel.topic, schema.name, record.log_time, msg))
    return out


@pytest.mark.parametrize("fmt", ["rosbag1", "sqlite3"])
def test_converted_bag_decodes_with_mcap_ros2(tmp_path, kin, fmt):
    src = tmp_path / ("in.bag" if fmt == "rosbag1" else "in")
    rec = write_recording(src, kin, fmt=fmt, n=N)
    with BagReader(src) as r:
        source = [(m.topic, m.msgtype, m.t_ns) for m in r.raw_messages()]
    out = tmp_path / "out"
    rep = convert(src, out)
    assert rep.message_count == 4 * N and rep.source_formats == (fmt,)
    got = read_independently(out)
    assert [(t, s, lt) for t, s, lt, _ in got] == source  # every message, log times kept
    js = [m for t, _, _, m in got if t == "/PSM2/measured_js"]
    assert [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for m in js] == list(rec.stamps_ns)
    assert js[0].name[:3] == ["outer_yaw", "outer_pitch", "outer_insertion"]
    np.testing.assert_array_equal(np.array([m.position for m in js]), rec.q)
    cp = [m for t, _, _, m in got if t == "/PSM2/measured_cp"]
    np.testing.assert_allclose([m.pose.position.z for m in cp], rec.T[:, 2, 3], atol=1e-15)
    assert {m.header.frame_id for m in cp} == {"ECM"}


def test_ros1_custom_type_converted_with_its_schema(tmp_path):
    ts = get_typestore(Stores.ROS1_NOETIC)
    ts.register(get_types_from_msg("std_msgs/Header header\nfloat64[] gains", "lab/msg/Gains"))
    src = tmp_path / "custom.bag"
    with Writer1(src) as w:
        c = w.add_connection("/lab/gains", "lab/msg/Gains", typestore=ts)
        T = ts.types
        for k in range(3):
            hdr = T["std_msgs/msg/Header"](
                seq=k, stamp=T["builtin_interfaces/msg/Time"](sec=k, nanosec=7), frame_id=""
            )
            msg = T["lab/msg/Gains"](hdr, np.arange(k + 1, dtype=np.float64))
            w.write(c, k * 10**9 + 7, ts.serialize_ros1(msg, "lab/msg/Gains"))
    out = tmp_path / "out"
    convert(src, out)
    got = read_independently(out)
    assert [s for _, s, _, _ in got] == ["lab/msg/Gains"] * 3
    assert [list(m.gains) for *_, m in got] == [[0.0], [0.0, 1.0], [0.0, 1.0, 2.0]]
    assert [m.header.stamp.nanosec for *_, m in got] == [7, 7, 7]


def test_convert_topics_subset_and_refusals(tmp_path, kin, capsys):
    rec = write_recording(tmp_path / "in.bag", kin, n=N)
    out = tmp_path / "js"
    rep = convert(rec.path, out, topics=["/PSM2/measured_js"])
    assert rep.topics == {"/PSM2/measured_js": "sensor_msgs/msg/JointState"}
    assert {t for t, *_ in read_independently(out)} == {"/PSM2/measured_js"}
    with pytest.raises(BagError, match="exists already"):
        convert(rec.path, out)
    with pytest.raises(BagTopicError, match="/PSM1/measured_js"):
        convert(rec.path, tmp_path / "none", topics=["/PSM1/measured_js"])
    assert cli.main(["convert", str(rec.path), "--output", str(out)]) == 1
    assert "exists already" in capsys.readouterr().err
    assert cli.main(["convert", str(rec.path), "--output", str(tmp_path / "all")]) == 0
    assert f"{4 * N} messages from rosbag1" in capsys.readouterr().out
