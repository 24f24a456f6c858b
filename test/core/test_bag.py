"""MCAP bag writer/reader/repair: round trips (rosbags and mcap+mcap_ros2), splits, crashes, bad bags."""

from __future__ import annotations

import dataclasses
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
import yaml
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.rosbag2 import Reader as RosbagsReader

from rcm_control.bag.reader import BagReader, image_array, read_messages, repair, storage_files
from rcm_control.bag.writer import BagWriter, BagWriterConfig, default_typestore
from rcm_control.exceptions import (
    BagError,
    BagMessageTypeError,
    BagNotFoundError,
    BagTopicError,
    BagTruncatedError,
    ConfigError,
    ImageEncodingError,
)

TS = default_typestore()
T = TS.types
T0 = 1_700_000_000 * 10**9
JS_T, IMG_T, TFS_T = (
    "sensor_msgs/msg/JointState",
    "sensor_msgs/msg/Image",
    ("geometry_msgs/msg/TransformStamped"),
)
POSE_T = "geometry_msgs/msg/PoseStamped"


def cfg(**kw) -> BagWriterConfig:
    base = BagWriterConfig.from_yaml()
    return dataclasses.replace(base, **kw)


def header(t: int, frame: str = ""):
    return T["std_msgs/msg/Header"](
        stamp=T["builtin_interfaces/msg/Time"](sec=t // 10**9, nanosec=t % 10**9), frame_id=frame
    )


def js_cdr(t: int, q: np.ndarray) -> memoryview:
    m = T[JS_T](
        header=header(t),
        name=[f"j{i}" for i in range(q.size)],
        position=q,
        velocity=np.zeros(0),
        effort=np.zeros(0),
    )
    return TS.serialize_cdr(m, JS_T)


def img_cdr(t: int, img: np.ndarray, enc: str = "bgr8", step: int | None = None) -> memoryview:
    data = img.reshape(img.shape[0], -1).view(np.uint8)
    if step is not None:
        pad = np.zeros((img.shape[0], step - data.shape[1]), np.uint8)
        data = np.hstack([data, pad])
    m = T[IMG_T](
        header=header(t, "cam"),
        height=img.shape[0],
        width=img.shape[1],
        encoding=enc,
        is_bigendian=0,
        step=data.shape[1],
        data=np.ascontiguousarray(data).reshape(-1),
    )
    return TS.serialize_cdr(m, IMG_T)


def tfs_cdr(t: int, p: np.ndarray) -> memoryview:
    tr = T["geometry_msgs/msg/Transform"](
        translation=T["geometry_msgs/msg/Vector3"](x=p[0], y=p[1], z=p[2]),
        rotation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
    )
    return TS.serialize_cdr(
        T[TFS_T](header=header(t, "c"), child_frame_id="b", transform=tr), TFS_T
    )


def write_sample(path: Path, config: BagWriterConfig, n_js: int = 200, n_img: int = 20, seed=0):
    """A bag with 200 Hz joint states, 20 Hz images and poses; returns what was written."""
    rng = np.random.default_rng(seed)
    truth: dict[str, list] = {"/js": [], "/img": [], "/tf": []}
    with BagWriter(path, config) as w:
        w.add_topic("/js", JS_T)
        w.add_topic("/img", IMG_T)
        w.add_topic("/tf", TFS_T)
        events = [(T0 + i * 5_000_000, "/js") for i in range(n_js)]
        events += [(T0 + i * 50_000_000 + 1, "/img") for i in range(n_img)]
        events += [(T0 + i * 50_000_000 + 2, "/tf") for i in range(n_img)]
        for t, topic in sorted(events):
            if topic == "/js":
                q = rng.normal(size=6)
                w.write(topic, t, js_cdr(t, q))
                truth[topic].append((t, q))
            elif topic == "/img":
                img = rng.integers(0, 256, (12, 16, 3), dtype=np.uint8)
                w.write(topic, t, img_cdr(t, img))
                truth[topic].append((t, img))
            else:
                p = rng.normal(size=3)
                w.write(topic, t, tfs_cdr(t, p))
                truth[topic].append((t, p))
    return truth


def test_config_from_yaml_and_validation():
    c = BagWriterConfig.from_yaml()
    assert c.flush_period_s > 0.0
    with pytest.raises(ConfigError, match="flush_period_s"):
        dataclasses.replace(c, flush_period_s=0.0)
    with pytest.raises(ConfigError, match="max_file_size_bytes"):
        dataclasses.replace(c, max_file_size_bytes=-1)
    with pytest.raises(ConfigError, match="max_file_size_mb"):
        BagWriterConfig.from_params({"max_file_duration_s": 0.0, "flush_period_s": 1.0})


def test_round_trip_rosbags_and_mcap(tmp_path):
    bag = tmp_path / "rt"
    truth = write_sample(bag, cfg(max_file_size_bytes=0, max_file_duration_s=0.0))
    # Our reader: time ordered, every field back.
    got = list(read_messages(bag, image_encodings={"bgr8"}))
    assert [m.t_ns for m in got] == sorted(m.t_ns for m in got)
    assert len(got) == sum(len(v) for v in truth.values())
    by_topic = {k: [m for m in got if m.topic == k] for k in truth}
    for (t, q), m in zip(truth["/js"], by_topic["/js"], strict=True):
        assert m.t_ns == t and m.msgtype == JS_T
        np.testing.assert_array_equal(m.msg.position, q)
        assert list(m.msg.name) == [f"j{i}" for i in range(6)]
    for (t, img), m in zip(truth["/img"], by_topic["/img"], strict=True):
        np.testing.assert_array_equal(image_array(m.msg), img)
        assert m.msg.header.stamp.nanosec == t % 10**9
    for (_, p), m in zip(truth["/tf"], by_topic["/tf"], strict=True):
        tr = m.msg.transform.translation
        np.testing.assert_array_equal([tr.x, tr.y, tr.z], p)
    # rosbags on the directory (metadata.yaml) agrees on counts and types.
    with RosbagsReader(bag) as r:
        assert r.message_count == len(got)
        assert {c.topic: c.msgtype for c in r.connections} == {
            "/js": JS_T,
            "/img": IMG_T,
            "/tf": TFS_T,
        }
    # Independent decoder: mcap + mcap_ros2 from the schemas embedded in the file.
    (mcap_file,) = storage_files(bag)
    with mcap_file.open("rb") as f:
        rd = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = rd.get_summary()
        assert summary is not None and summary.statistics.message_count == len(got)
        assert rd.get_header().profile == "ros2"
        decoded = list(rd.iter_decoded_messages(log_time_order=True))
    assert len(decoded) == len(got)
    js_i = img_i = tf_i = 0
    for _, channel, msg, dec in decoded:
        if channel.topic == "/js":
            t, q = truth["/js"][js_i]
            js_i += 1
            assert msg.log_time == t
            np.testing.assert_array_equal(np.asarray(dec.position), q)
        elif channel.topic == "/img":
            _, img = truth["/img"][img_i]
            img_i += 1
            assert (dec.height, dec.width, dec.encoding) == (12, 16, "bgr8")
            np.testing.assert_array_equal(np.frombuffer(bytes(dec.data), np.uint8), img.ravel())
        else:
            _, p = truth["/tf"][tf_i]
            tf_i += 1
            assert dec.child_frame_id == "b"
            assert dec.transform.translation.z == p[2]
    assert (js_i, img_i, tf_i) == (200, 20, 20)


def test_metadata_yaml_is_rosbag2_v9(tmp_path):
    bag = tmp_path / "meta"
    write_sample(bag, cfg(max_file_size_bytes=0, max_file_duration_s=0.0))
    info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert info["version"] == 9 and info["storage_identifier"] == "mcap"
    assert info["relative_file_paths"] == ["meta_0.mcap"]
    assert info["message_count"] == 240
    assert info["starting_time"]["nanoseconds_since_epoch"] == T0
    assert info["duration"]["nanoseconds"] == 199 * 5_000_000
    counts = {
        t["topic_metadata"]["name"]: t["message_count"] for t in info["topics_with_message_count"]
    }
    assert counts == {"/js": 200, "/img": 20, "/tf": 20}
    for t in info["topics_with_message_count"]:
        assert t["topic_metadata"]["type_description_hash"].startswith("RIHS01_")
        assert t["topic_metadata"]["serialization_format"] == "cdr"
    assert info["files"][0]["message_count"] == 240
    assert set(info) >= {"compression_format", "compression_mode", "custom_data", "ros_distro"}
    assert sorted(p.name for p in bag.iterdir()) == ["meta_0.mcap", "metadata.yaml"]


@pytest.mark.parametrize(
    ("size", "duration_s"), [(12_000, 0.0), (0, 0.25), (15_000, 0.3)], ids=["size", "time", "both"]
)
def test_split(tmp_path, size, duration_s):
    bag = tmp_path / "split"
    truth = write_sample(bag, cfg(max_file_size_bytes=size, max_file_duration_s=duration_s))
    files = storage_files(bag)
    assert len(files) >= 3
    assert [f.name for f in files] == [f"split_{i}.mcap" for i in range(len(files))]
    info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert info["relative_file_paths"] == [f.name for f in files]
    assert sum(f["message_count"] for f in info["files"]) == info["message_count"] == 240
    for f, meta in zip(files, info["files"], strict=True):
        with f.open("rb") as fh:  # every split is a complete MCAP file on its own
            stats = make_reader(fh).get_summary().statistics
        assert stats.message_count == meta["message_count"]
        if duration_s:
            assert meta["duration"]["nanoseconds"] < duration_s * 1e9
        if size:  # split happens at the first message past the limit (at most one chunk over)
            assert f.stat().st_size < size + 2**13  # + summary (schemas, indexes)
    got = list(read_messages(bag, ["/js"]))
    np.testing.assert_array_equal(
        np.array([m.msg.position for m in got]), np.array([q for _, q in truth["/js"]])
    )
    with RosbagsReader(bag) as r:
        assert sum(1 for _ in r.messages()) == 240


def test_time_order_topic_filter_and_window(tmp_path):
    bag = tmp_path / "order"
    with BagWriter(bag, cfg(max_file_size_bytes=0, max_file_duration_s=0.0)) as w:
        w.add_topic("/a", JS_T)
        w.add_topic("/b", JS_T)
        rng = np.random.default_rng(3)
        times = rng.permutation(300) * 1_000_000 + T0  # written out of order
        for i, t in enumerate(times):
            w.write("/a" if i % 2 else "/b", int(t), js_cdr(int(t), np.array([float(t - T0)])))
    with BagReader(bag) as r:
        all_t = [m.t_ns for m in r.messages()]
        assert all_t == sorted(times.tolist())
        only_a = list(r.messages(["/a"]))
        assert {m.topic for m in only_a} == {"/a"} and len(only_a) == 150
        win = list(r.messages(start_ns=T0 + 100_000_000, stop_ns=T0 + 200_000_000))
        assert [m.t_ns for m in win] == list(range(T0 + 100_000_000, T0 + 200_000_000, 1_000_000))
        assert all(m.msg.position[0] == m.t_ns - T0 for m in win)


def test_replay_order_is_deterministic(tmp_path):
    bag = tmp_path / "det"
    write_sample(bag, cfg(max_file_size_bytes=30_000, max_file_duration_s=0.0))

    def digest():
        return [(m.topic, m.t_ns, bytes(m.msg)) for m in BagReader(bag).open().raw_messages()]

    assert digest() == digest()


CRASH_SCRIPT = textwrap.dedent(
    """
    import os, signal, sys
    import numpy as np
    from rcm_control.bag.writer import BagWriter, BagWriterConfig, default_typestore
    ts = default_typestore(); T = ts.types
    cfg = BagWriterConfig(max_file_size_bytes={size}, max_file_duration_s=0.0, flush_period_s={flush})
    w = BagWriter(sys.argv[1], cfg)
    w.add_topic('/js', 'sensor_msgs/msg/JointState')
    for i in range({n}):
        t = {t0} + i * 5_000_000
        m = T['sensor_msgs/msg/JointState'](
            header=T['std_msgs/msg/Header'](
                stamp=T['builtin_interfaces/msg/Time'](sec=t // 10**9, nanosec=t % 10**9),
                frame_id=''),
            name=['a'], position=np.array([float(i)]), velocity=np.zeros(0), effort=np.zeros(0))
        w.write('/js', t, ts.serialize_cdr(m, 'sensor_msgs/msg/JointState'))
    os.kill(os.getpid(), signal.SIGKILL)  # crash: no close, no footer
    """
)


@pytest.mark.parametrize("size", [0, 30_000], ids=["one_file", "split"])
@pytest.mark.slow
def test_crash_loses_at_most_one_flush_period_and_repairs(tmp_path, size):
    bag = tmp_path / "crash"
    n, flush_s, rate_hz = 1000, 0.5, 200.0
    code = CRASH_SCRIPT.format(size=size, flush=flush_s, n=n, t0=T0)
    proc = subprocess.run([sys.executable, "-c", code, str(bag)], capture_output=True, timeout=60)
    assert proc.returncode == -9, proc.stderr.decode()
    assert (bag / "metadata.yaml").is_file()
    with pytest.raises(BagTruncatedError) as ei:
        BagReader(bag).open()
    assert ei.value.recovered > 0 or size  # a fresh split may crash before its first flush
    with BagReader(bag, strict=False) as r:
        got = list(r.messages())
        assert len(r.truncated_files) == 1 and isinstance(r.problems[0], BagTruncatedError)
    positions = [m.msg.position[0] for m in got]
    assert positions == list(range(len(got)))  # a gapless prefix of what was written
    assert n - len(got) <= flush_s * rate_hz + 1  # at most one flush period lost
    copy = repair(bag, tmp_path / "copy", config=cfg())
    assert copy.message_count == len(got)
    report = repair(bag)
    assert report.message_count == len(got) and len(report.backups) == 1
    for path in (bag, tmp_path / "copy"):
        with RosbagsReader(path) as r:
            assert r.message_count == len(got)
            assert sum(1 for _ in r.messages()) == len(got)
        assert [m.msg.position[0] for m in read_messages(path)] == positions
    for f in storage_files(bag):
        with f.open("rb") as fh:
            assert make_reader(fh).get_summary() is not None


def test_truncated_mid_chunk_keeps_complete_chunks(tmp_path):
    bag = tmp_path / "cut"
    truth = write_sample(
        bag, cfg(max_file_size_bytes=0, max_file_duration_s=0.0, flush_period_s=0.1)
    )
    (f,) = storage_files(bag)
    data = f.read_bytes()
    f.write_bytes(data[: len(data) * 2 // 3])  # cut inside the data section
    with pytest.raises(BagTruncatedError):
        list(read_messages(bag))
    got = list(read_messages(bag, strict=False))
    assert 0 < len(got) < 240
    expected = [(t, q) for t, q in truth["/js"] if t <= got[-1].t_ns]
    js = [m for m in got if m.topic == "/js"]
    assert [m.t_ns for m in js] == [t for t, _ in expected]
    for (_, q), m in zip(expected, js, strict=True):
        np.testing.assert_array_equal(m.msg.position, q)


def test_bad_bags(tmp_path):
    with pytest.raises(BagNotFoundError):
        BagReader(tmp_path / "nope").open()
    (tmp_path / "empty").mkdir()
    with pytest.raises(BagNotFoundError, match=r"no \.mcap"):
        BagReader(tmp_path / "empty").open()
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"not an mcap file at all")
    with pytest.raises(BagError, match="bad magic"):
        BagReader(junk).open()
    bag = tmp_path / "b"
    write_sample(bag, cfg(max_file_size_bytes=0, max_file_duration_s=0.0))
    with BagReader(bag) as r, pytest.raises(BagTopicError) as ei:
        list(r.messages(["/js", "/missing"]))
    assert ei.value.missing == ["/missing"] and "/js" in ei.value.available
    with BagReader(bag, strict=False) as r:  # keeps what it can: the topic that exists
        assert len(list(r.messages(["/js", "/missing"]))) == 200
        assert isinstance(r.problems[0], BagTopicError)
    # metadata naming a file that is gone: strict error, lenient read of the rest.
    meta = bag / "metadata.yaml"
    info = yaml.safe_load(meta.read_text())
    info["rosbag2_bagfile_information"]["relative_file_paths"].append("gone_1.mcap")
    meta.write_text(yaml.safe_dump(info))
    with pytest.raises(BagError, match="missing"):
        BagReader(bag).open()
    assert sum(1 for _ in read_messages(bag, strict=False)) == 240


def test_unknown_and_custom_message_types(tmp_path):
    bag = tmp_path / "types"
    custom = "rcm_test_msgs/msg/Sample"
    msgdef = "float64 x\nstring label\n"
    store = default_typestore()
    from rosbags.typesys import get_types_from_msg

    store.register(get_types_from_msg(msgdef, custom))
    Sample = store.types[custom]
    with BagWriter(bag, cfg(), typestore=store) as w:
        with pytest.raises(BagMessageTypeError):
            w.add_topic("/nodef", "nope_msgs/msg/Nope")
        w.add_topic("/custom", custom)
        w.add_topic("/undefined", "nope_msgs/msg/Nope", msgdef="", rihs01="RIHS01_00")
        w.write("/custom", T0, store.serialize_cdr(Sample(x=2.5, label="ok"), custom))
        w.write("/undefined", T0 + 1, b"\x00\x01\x00\x00\x00\x00\x00\x00")
    # A fresh Jazzy store learns the custom type from the definition embedded in the bag.
    (m,) = read_messages(bag, ["/custom"])
    assert (m.msg.x, m.msg.label, m.msgtype) == (2.5, "ok", custom)
    with pytest.raises(BagMessageTypeError) as ei:
        list(read_messages(bag))
    assert ei.value.msgtype == "nope_msgs/msg/Nope" and ei.value.topic == "/undefined"
    with BagReader(bag, strict=False) as r:
        got = list(r.messages())
        assert [g.topic for g in got] == ["/custom"]
        assert isinstance(r.problems[0], BagMessageTypeError)


def test_images_encodings_and_sizes(tmp_path):
    rng = np.random.default_rng(7)
    bag = tmp_path / "img"
    mono16 = rng.integers(0, 2**16, (5, 7), dtype=np.uint16)
    bgr = rng.integers(0, 256, (6, 9, 3), dtype=np.uint8)
    with BagWriter(bag, cfg()) as w:
        w.add_topic("/img", IMG_T)
        w.write("/img", T0, img_cdr(T0, bgr, "bgr8", step=32))  # padded rows
        w.write("/img", T0 + 1, img_cdr(T0 + 1, mono16, "mono16"))
        w.write("/img", T0 + 2, img_cdr(T0 + 2, bgr, "yuv422"))
        bad = T["sensor_msgs/msg/Image"](
            header=header(T0 + 3),
            height=10,
            width=10,
            encoding="bgr8",
            is_bigendian=0,
            step=30,
            data=np.zeros(50, np.uint8),
        )
        w.write("/img", T0 + 3, TS.serialize_cdr(bad, IMG_T))
    msgs = [m.msg for m in read_messages(bag)]
    np.testing.assert_array_equal(image_array(msgs[0]), bgr)
    np.testing.assert_array_equal(image_array(msgs[1]), mono16)
    with pytest.raises(ImageEncodingError, match="yuv422"):
        image_array(msgs[2])
    with pytest.raises(ImageEncodingError, match="does not fit"):
        image_array(msgs[3])
    with pytest.raises(ImageEncodingError) as ei:
        list(read_messages(bag, image_encodings={"bgr8"}))
    assert ei.value.encoding == "mono16"
    with BagReader(bag, strict=False) as r:
        kept = list(r.messages(image_encodings={"bgr8", "mono16"}))
        assert [m.t_ns for m in kept] == [T0, T0 + 1]
        assert [type(p) for p in r.problems] == [ImageEncodingError, ImageEncodingError]


def test_writer_rejects_bad_input(tmp_path):
    bag = tmp_path / "w"
    w = BagWriter(bag, cfg())
    with pytest.raises(BagError, match="exists already"):
        BagWriter(bag, cfg())
    with pytest.raises(BagError, match="not added"):
        w.write("/x", T0, b"1234")
    w.add_topic("/js", JS_T)
    with pytest.raises(BagError, match="already added"):
        w.add_topic("/js", IMG_T)
    with pytest.raises(BagError, match="absolute"):
        w.add_topic("rel", JS_T)
    for bad_t in (-1, 1.5, 2**63, True):
        with pytest.raises(BagError, match="timestamp"):
            w.write("/js", bad_t, b"1234")
    with pytest.raises(BagError, match="empty"):
        w.write("/js", T0, b"")
    w.close()
    w.close()  # idempotent
    with pytest.raises(BagError, match="closed"):
        w.write("/js", T0, js_cdr(T0, np.zeros(1)))
    assert sorted(os.listdir(bag)) == ["metadata.yaml", "w_0.mcap"]


def test_parse_topic_list():
    from rcm_control.bag.writer import parse_topic_list

    got = parse_topic_list(["/PSM1/measured_js", " /a/b = std_msgs/msg/String "])
    assert got == {"/PSM1/measured_js": None, "/a/b": "std_msgs/msg/String"}
    for bad in (["rel"], ["/a=std_msgs/String"], ["/a", "/a"], ["/a b"]):
        with pytest.raises(ConfigError, match=r"topics\["):
            parse_topic_list(bad)


def test_rcm_bag_cli_info_and_repair(tmp_path, capsys):
    from rcm_control.bag.cli import main

    bag = tmp_path / "cli"
    write_sample(bag, cfg(max_file_size_bytes=0, max_file_duration_s=0.0))
    assert main(["info", str(bag)]) == 0
    out = capsys.readouterr().out
    assert "messages: 240" in out and "/img" in out and "sensor_msgs/msg/Image" in out
    f = bag / "cli_0.mcap"
    f.write_bytes(f.read_bytes()[:-5000])
    assert main(["info", str(bag)]) == 1
    assert "truncated" in capsys.readouterr().err
    assert main(["info", str(bag), "--lenient"]) == 0
    assert main(["repair", str(bag)]) == 0
    assert "repaired cli_0.mcap" in capsys.readouterr().out
    assert main(["info", str(bag)]) == 0
    assert main(["info", str(tmp_path / "none")]) == 1
