"""rcm_bag_source over real rclpy: the live tracker node runs on the served sample bag (decoded
JPEG stereo, wall-clock stamps) and publishes lumped errors that match the served ground truth;
recorded stamps + /clock, raw pass-through and generated camera_info on a small bag; bad bags."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest
from geometry_msgs.msg import PoseStamped, TransformStamped
from rclpy.node import Node
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import CameraInfo, Image, JointState

from rcm_control.bag.images import encode_jpeg, jpeg_format
from rcm_control.bag.reader import BagReader
from rcm_control.bag.writer import BagWriter, BagWriterConfig, default_typestore
from rcm_control.camera import StereoCamera
from rcm_control.config import load_yaml
from rcm_control.exceptions import BagError
from rcm_control.linalg import position_orientation_error
from rcm_control.nodes import conversions as cv
from rcm_control.nodes.bag_source_node import BagSourceNode
from rcm_control.nodes.launch import NodeProcess

pytestmark = pytest.mark.ros
SAMPLE = Path(__file__).resolve().parents[2] / "bags" / "sample"
SERVED_S = 8.0  # [s] of the sample bag served (10 Hz stereo, 100 Hz joints)
RATE = 0.5  # [-] half real time: a stereo pair every 0.2 s of wall time
# The tracker node's first frame takes seconds (3.6 s measured on 2 cores shared with other
# jobs, load ~5), then it kept up with 5 pairs/s; when it cannot, it drops pairs (image queue
# depth 1). Serving 16 s of wall time leaves 8 tracked frames to a tracker up to 3 times slower
# than that measurement.
MIN_TRACKED_FRAMES = 8  # of the 80 served stereo pairs
# The uncorrected tool pose of the sample is ~8.5 mm off; the offline tracker reaches ~0.6 mm
# median. The live one starts from the uncorrected pose and converges within its first frames
# (errors 1.4, 3.2, 2.5 mm, then below 1 mm); its median over the frames it tracked must stay
# well below the uncorrected error.
MAX_MEDIAN_POSITION_M = 0.003
TRACKER = load_yaml("tracker_node", node="rcm_tracker")
TS = default_typestore()
#: What the source serves: the mock's image topics (the sample bag holds .../image_raw/compressed).
LEFT, RIGHT = "/endoscope/left/image_rect_color", "/endoscope/right/image_rect_color"
T = TS.types
T0 = 1_700_000_000 * 10**9


def ns(stamp):
    return stamp.sec * 10**9 + stamp.nanosec


def source(ctx, bag, **params):
    kinds = {bool: Parameter.Type.BOOL, float: Parameter.Type.DOUBLE, str: Parameter.Type.STRING}
    values = {"bag": str(bag), "exit_when_done": False, "wait_for_subscribers_s": 10.0, **params}
    overrides = [Parameter(k, kinds[type(v)], v) for k, v in values.items()]
    return BagSourceNode(context=ctx, parameter_overrides=overrides)


def collect(node, topics):
    got = {t: [] for t in topics}
    for topic, cls in topics.items():
        node.create_subscription(cls, topic, got[topic].append, 500)
    return got


@pytest.mark.slow
def test_live_tracker_runs_on_the_served_sample(
    ros_context, executor, spin_until, domain_id, tmp_path
):
    """The tracker node runs in its own process (as deployed); source and probe in this one."""
    probe = Node("probe_source", context=ros_context)
    got = collect(
        probe,
        {
            "/rcm_tracker/lumped_error": TransformStamped,
            "/rcm_tracker/tool_pose": PoseStamped,
            "/ground_truth/PSM1/tool_pose": PoseStamped,
            "/endoscope/left/camera_info": CameraInfo,
            "/PSM1/measured_js": JointState,
        },
    )
    images = []
    probe.create_subscription(Image, RIGHT, lambda m: images.append((m.encoding, m.height)), 50)
    log = tmp_path / "tracker.log"
    # the source serves the mock's image names, the tracker's defaults
    tracker = NodeProcess("rcm_control.nodes.tracker_node", domain_id, [], log_path=log).start()
    try:
        # the source starts once the tracker subscribes to the left images
        src = source(
            ros_context,
            SAMPLE,
            duration_s=SERVED_S,
            rate=RATE,
            stamps="wall",
            wait_for_subscribers_s=60.0,
        )
        for n in (probe, src):
            executor.add_node(n)
        assert spin_until(executor, lambda: src.done, 180), log.read_text()
        frames = round(SERVED_S * 10)
        spin_until(executor, lambda: len(got["/rcm_tracker/tool_pose"]) >= frames, 3)
    finally:
        assert tracker.stop() == 0, log.read_text()
    assert spin_until(executor, lambda: len(got["/PSM1/measured_js"]) == 10 * frames, 5)
    assert src.counts[LEFT] == src.counts[RIGHT] == frames
    assert len(images) == frames and set(images) == {("bgr8", 512)}
    assert len(got["/endoscope/left/camera_info"]) == frames
    lumped = got["/rcm_tracker/lumped_error"]
    assert len(lumped) >= MIN_TRACKED_FRAMES
    assert {m.header.frame_id for m in lumped} == {TRACKER["base_minus_frame_id"]}
    # wall stamps: the data is stamped on the node clock (now), not in 2023 (the bag's time)
    now = src.get_clock().now().nanoseconds
    assert all(0 <= now - ns(m.header.stamp) < 60 * 10**9 for m in lumped)
    stamps = [ns(m.header.stamp) for m in got["/PSM1/measured_js"]]
    assert np.all(np.diff(stamps) == round(10_000_000 / RATE))  # recorded 10 ms, scaled by rate
    # the lumped errors correct the pose: tracker tool pose vs the served ground truth
    # (the tracker node carries stamps as float seconds: match within 1 us)
    gt = got["/ground_truth/PSM1/tool_pose"]
    gt_ns = np.array([ns(m.header.stamp) for m in gt])
    errs = []
    for m in got["/rcm_tracker/tool_pose"]:
        i = int(np.argmin(np.abs(gt_ns - ns(m.header.stamp))))
        assert abs(gt_ns[i] - ns(m.header.stamp)) < 1_000
        T_true = cv.pose_to_matrix(gt[i].pose)
        errs.append(position_orientation_error(cv.pose_to_matrix(m.pose), T_true)[0])
    assert len(errs) >= MIN_TRACKED_FRAMES
    assert np.median(errs) < MAX_MEDIAN_POSITION_M


@pytest.fixture(scope="module")
def small_bag(tmp_path_factory):
    """0.5 s: joints at 50 Hz, left raw bgr8, right JPEG, images at 10 Hz, no camera_info."""
    path = tmp_path_factory.mktemp("source") / "b"
    v, u = np.mgrid[0:32, 0:40]
    img = np.stack([4 * u, 6 * v, u + v], axis=2).astype(np.uint8)
    with BagWriter(path, BagWriterConfig.from_yaml()) as w:
        w.add_topic("/PSM1/measured_js", "sensor_msgs/msg/JointState")
        w.add_topic("/endoscope/left/image_raw", "sensor_msgs/msg/Image")
        w.add_topic("/endoscope/right/image_raw/compressed", "sensor_msgs/msg/CompressedImage")
        for i in range(25):
            t = T0 + i * 20_000_000
            stamp = T["builtin_interfaces/msg/Time"](sec=t // 10**9, nanosec=t % 10**9)
            hdr = T["std_msgs/msg/Header"](stamp=stamp, frame_id="cam")
            js = T["sensor_msgs/msg/JointState"](
                header=hdr,
                name=["a"],
                position=np.array([float(i)]),
                velocity=np.zeros(0),
                effort=np.zeros(0),
            )
            w.write("/PSM1/measured_js", t, TS.serialize_cdr(js, js.__msgtype__))
            if i % 5 == 0:
                raw = T["sensor_msgs/msg/Image"](
                    header=hdr,
                    height=32,
                    width=40,
                    encoding="bgr8",
                    is_bigendian=0,
                    step=120,
                    data=img.reshape(-1),
                )
                jpg = T["sensor_msgs/msg/CompressedImage"](
                    header=hdr,
                    format=jpeg_format(),
                    data=np.frombuffer(encode_jpeg(img, 95), np.uint8),
                )
                w.write("/endoscope/left/image_raw", t, TS.serialize_cdr(raw, raw.__msgtype__))
                topic = "/endoscope/right/image_raw/compressed"
                w.write(topic, t, TS.serialize_cdr(jpg, jpg.__msgtype__))
    return path, img


def test_bag_stamps_clock_and_generated_camera_info(ros_context, executor, spin_until, small_bag):
    path, img = small_bag
    probe = Node("probe_small", context=ros_context)
    sim = Node(
        "sim_timed_source",
        context=ros_context,
        parameter_overrides=[Parameter("use_sim_time", Parameter.Type.BOOL, True)],
    )
    got = collect(
        probe,
        {
            LEFT: Image,
            RIGHT: Image,
            "/endoscope/right/camera_info": CameraInfo,
            "/PSM1/measured_js": JointState,
            "/clock": Clock,
        },
    )
    t_created = time.monotonic()
    src = source(ros_context, path, rate=2.0, stamps="bag")
    for n in (probe, sim, src):
        executor.add_node(n)
    assert spin_until(executor, lambda: src.done, 20)
    assert spin_until(executor, lambda: len(got["/PSM1/measured_js"]) == 25, 5)
    spin_until(executor, lambda: len(got["/endoscope/right/camera_info"]) == 5, 2)
    js = got["/PSM1/measured_js"]
    assert [m.position[0] for m in js] == list(range(25))
    assert [ns(m.header.stamp) for m in js] == [T0 + i * 20_000_000 for i in range(25)]
    for topic in (LEFT, RIGHT):
        ims = got[topic]
        assert [ns(m.header.stamp) for m in ims] == [T0 + i * 100_000_000 for i in range(5)]
        out = cv.image_to_array(ims[0])
        assert ims[0].encoding == "bgr8" and ims[0].header.frame_id == "cam"
        assert np.abs(out.astype(int) - img.astype(int)).mean() < 4.0  # JPEG: nearly equal
    np.testing.assert_array_equal(cv.image_to_array(got[LEFT][0]), img)
    infos = got["/endoscope/right/camera_info"]
    cam = StereoCamera.from_config("camera")
    assert [ns(m.header.stamp) for m in infos] == [T0 + i * 100_000_000 for i in range(5)]
    np.testing.assert_allclose(np.reshape(infos[0].p, (3, 4)), cam.P("right"))
    assert spin_until(executor, lambda: len(got["/clock"]) > 5, 10)
    now = sim.get_clock().now().nanoseconds
    # bag time from the bag's start, advancing at most `rate` times the wall time since the
    # source was created (it keeps running after the last message)
    latest = T0 + 2.0 * (time.monotonic() - t_created) * 1e9
    clock = [ns(c.clock) for c in got["/clock"]]
    assert clock == sorted(clock)
    assert T0 <= clock[0] and clock[-1] <= latest
    assert T0 <= now <= latest


def test_bad_bags_are_refused(ros_context, tmp_path, small_bag):
    with pytest.raises(BagError, match="does not exist"):
        source(ros_context, tmp_path / "missing")
    path = tmp_path / "no_images"
    with BagWriter(path, BagWriterConfig.from_yaml()) as w:
        w.add_topic("/PSM1/measured_js", "sensor_msgs/msg/JointState")
    with pytest.raises(BagError, match=r"no left images: none of .*image_rect_color.*image_raw"):
        source(ros_context, path)


def test_undecodable_messages_are_dropped_and_the_rest_served(
    ros_context, executor, spin_until, small_bag, tmp_path
):
    path, _ = small_bag
    bad = tmp_path / "bad"
    with BagReader(path) as r, BagWriter(bad, BagWriterConfig.from_yaml()) as w:
        for t in r.topics.values():
            w.add_topic(t.topic, t.msgtype)
        for i, m in enumerate(r.raw_messages()):
            garbage = m.topic == "/PSM1/measured_js" and i == 3
            w.write(m.topic, m.t_ns, b"\x00\x01\x00\x00\xff\xff\xff\x7f" if garbage else m.msg)
    src = source(ros_context, bad, rate=10.0, wait_for_subscribers_s=0.0)
    executor.add_node(src)
    assert spin_until(executor, lambda: src.done, 20)
    assert src.counts["/PSM1/measured_js"] == 24
    assert src.counts[RIGHT] == 5
