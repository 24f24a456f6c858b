"""Recorder node over real DDS: a separate publisher process (30 Hz stereo 640x512 bgr8 + 200 Hz
JointState for 5 s); every message lands in the bag; SIGINT while recording leaves a readable bag."""

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml
from rclpy.parameter import Parameter
from rosbags.rosbag2 import Reader as RosbagsReader

from rcm_control.bag.reader import BagReader, image_array, repair
from rcm_control.nodes.launch import NodeProcess, ros_env, wait_until
from rcm_control.nodes.recorder_node import RecorderNode

pytestmark = pytest.mark.ros
PUBLISHER = str(Path(__file__).with_name("stereo_publisher.py"))
CONFIG = str(Path(__file__).resolve().parents[2] / "config" / "recorder.yaml")
LEFT, RIGHT, JS = "/endoscope/left/image_raw", "/endoscope/right/image_raw", "/PSM1/measured_js"
W, H = 640, 512


def start_publisher(domain_id, duration_s, extra=()):
    return subprocess.Popen(
        [sys.executable, PUBLISHER, str(duration_s), "30", "200", str(W), str(H), *extra],
        env=ros_env(domain_id),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )


def stop(proc, timeout_s=10.0):
    if proc.poll() is None:
        proc.send_signal(2)
        try:
            proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout_s)


@pytest.mark.slow
def test_recorder_keeps_every_message(ros_context, executor, spin_until, domain_id, tmp_path):
    rec = RecorderNode(
        context=ros_context,
        parameter_overrides=[
            Parameter("output_dir", Parameter.Type.STRING, str(tmp_path)),
            Parameter("bag_name", Parameter.Type.STRING, "stereo"),
            Parameter("topics", Parameter.Type.STRING_ARRAY, [LEFT, RIGHT, JS]),
            Parameter("discovery_period_s", Parameter.Type.DOUBLE, 0.1),
            Parameter("max_file_size_mb", Parameter.Type.DOUBLE, 100.0),
        ],
    )
    executor.add_node(rec)
    pub = start_publisher(domain_id, 5.0)
    try:
        assert spin_until(executor, lambda: len(rec.recorded_topics) == 3, 60), rec.counts
        assert spin_until(executor, lambda: pub.poll() is not None, 120), "publisher hung"
        out, err = pub.communicate()
        assert pub.returncode == 0, err.decode()[-2000:]
        sent = json.loads(out.decode().strip().splitlines()[-1])
        # The publisher aims at 5 s x (200 + 2 x 30) messages; a loaded machine sends fewer, and
        # the test needs only enough images for the bag to pass the 100 MiB split: 54 pairs of
        # 640 x 512 x 3 bytes (104.9 MB > 100 MiB = 104.86 MB).
        assert sent[LEFT] == sent[RIGHT] >= 54 and sent[JS] > 0
        assert spin_until(executor, lambda: rec.counts == sent, 30), (rec.counts, sent)
    finally:
        stop(pub)
        rec.close()
    bag = tmp_path / "stereo"
    with BagReader(bag) as r:
        assert {t: i.count for t, i in r.topics.items()} == sent
        assert len(r.files) >= 2  # split at 100 MiB
        n = 0
        for m in r.messages([LEFT], image_encodings={"bgr8"}):
            assert image_array(m.msg).shape == (H, W, 3)
            n += 1
        assert n == sent[LEFT]
        positions = [m.msg.position[0] for m in r.messages([JS])]
        np.testing.assert_allclose(positions, 0.1 * np.arange(sent[JS]))  # none lost, in order
    with RosbagsReader(bag) as r:
        assert r.message_count == sum(sent.values())
        qos = {c.topic: c.ext.offered_qos_profiles for c in r.connections}
        assert all(len(q) == 1 and q[0].reliability.name == "RELIABLE" for q in qos.values())
    shutil.rmtree(bag)  # ~300 MB


@pytest.mark.slow
def test_sigint_while_recording_leaves_readable_bag(domain_id, tmp_path):
    rec = NodeProcess(
        "rcm_control.nodes.recorder_node",
        domain_id,
        [
            "--params-file",
            CONFIG,
            "-p",
            f"output_dir:={tmp_path}",
            "-p",
            "bag_name:=sigint",
            "-p",
            f"topics:=['{JS}', '{LEFT}', '{RIGHT}']",
            "-p",
            "discovery_period_s:=0.1",
        ],
        log_path=tmp_path / "recorder.log",
    ).start()
    pub = start_publisher(domain_id, 20.0)
    meta = tmp_path / "sigint" / "metadata.yaml"

    def recorded():
        if not meta.is_file():
            return 0
        return yaml.safe_load(meta.read_text())["rosbag2_bagfile_information"]["message_count"]

    try:
        assert wait_until(lambda: recorded() > 300, 60), (tmp_path / "recorder.log").read_text()
        seen = recorded()
        # exit code 0 within the stop timeout (then SIGKILL, exit -9): closing writes at most one
        # flush period of data and the summaries; 30 s leaves room for a loaded machine
        assert rec.stop(30.0) == 0, (tmp_path / "recorder.log").read_text()
    finally:
        rec.stop()
        stop(pub)
    bag = tmp_path / "sigint"
    with BagReader(bag) as r:  # strict: complete files, no truncation
        assert r.message_count >= seen
        assert set(r.topics) == {JS, LEFT, RIGHT}
        assert sum(1 for _ in r.messages()) == r.message_count
    with RosbagsReader(bag) as r:
        assert sum(1 for _ in r.messages()) == r.message_count >= seen
    log = (tmp_path / "recorder.log").read_text()
    assert "closed" in log and "Traceback" not in log


@pytest.mark.slow
def test_sigkill_loses_at_most_the_last_flush(domain_id, tmp_path):
    rec = NodeProcess(
        "rcm_control.nodes.recorder_node",
        domain_id,
        [
            "--params-file",
            CONFIG,
            "-p",
            f"output_dir:={tmp_path}",
            "-p",
            "bag_name:=killed",
            "-p",
            f"topics:=['{JS}', '{LEFT}', '{RIGHT}']",
            "-p",
            "discovery_period_s:=0.1",
            "-p",
            "flush_period_s:=0.5",
        ],
        log_path=tmp_path / "recorder.log",
    ).start()
    pub = start_publisher(domain_id, 20.0)
    bag = tmp_path / "killed"

    def recorded():
        meta = bag / "metadata.yaml"
        if not meta.is_file():
            return 0
        return yaml.safe_load(meta.read_text())["rosbag2_bagfile_information"]["message_count"]

    try:
        assert wait_until(lambda: recorded() > 300, 60), (tmp_path / "recorder.log").read_text()
        rec.proc.kill()  # crash: no close, no footer
        rec.proc.wait(10)
        on_disk = recorded()  # written at the last flush, at most flush_period_s before the kill
    finally:
        rec.stop()
        stop(pub)
    with BagReader(bag, strict=False) as r:
        assert len(r.truncated_files) == 1
        assert r.message_count >= on_disk
        js = [m.msg.position[0] for m in r.messages([JS])]
        recovered = r.message_count
    gaps = np.flatnonzero(np.abs(np.diff(js) - 0.1) > 1e-6)
    assert gaps.size == 0, (gaps, len(js), [js[i : i + 2] for i in gaps])  # gapless run
    assert repair(bag).message_count == recovered
    with RosbagsReader(bag) as rr:
        assert sum(1 for _ in rr.messages()) >= on_disk


def test_latched_and_best_effort_topics(ros_context, executor, spin_until, tmp_path):
    from rclpy.node import Node
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import CameraInfo, JointState

    pub_node = Node("latched_publisher", context=ros_context)
    executor.add_node(pub_node)
    latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    info_pub = pub_node.create_publisher(CameraInfo, "/endoscope/left/camera_info", latched)
    info_pub.publish(CameraInfo(width=640, height=512))  # before the recorder exists
    fast = QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT)
    js_pub = pub_node.create_publisher(JointState, JS, fast)
    rec = RecorderNode(
        context=ros_context,
        parameter_overrides=[
            Parameter("output_dir", Parameter.Type.STRING, str(tmp_path)),
            Parameter("bag_name", Parameter.Type.STRING, "latched"),
            Parameter("topics", Parameter.Type.STRING_ARRAY, ["/endoscope/left/camera_info", JS]),
            Parameter("discovery_period_s", Parameter.Type.DOUBLE, 0.05),
        ],
    )
    executor.add_node(rec)
    assert spin_until(executor, lambda: len(rec.recorded_topics) == 2, 10)
    assert spin_until(executor, lambda: js_pub.get_subscription_count() > 0, 10)
    assert spin_until(executor, lambda: rec.counts["/endoscope/left/camera_info"] == 1, 10)
    for i in range(5):
        js_pub.publish(JointState(name=["a"], position=[float(i)]))
    assert spin_until(executor, lambda: rec.counts[JS] >= 1, 10)  # best effort: matched
    rec.close()
    (info,) = [
        m.msg
        for m in BagReader(tmp_path / "latched").open().messages(["/endoscope/left/camera_info"])
    ]
    assert (info.width, info.height) == (640, 512)
