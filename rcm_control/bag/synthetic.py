"""Synthetic recordings: what the recorder would write from the mock PSM and its endoscope.

:func:`record_mock_session` steps a :class:`rcm_control.mock_psm.MockPsm` under a constant
``servo_jv`` and writes ``measured_js``, ``jaw/measured_js``, the ground-truth tool pose and
rendered stereo images (bgr8) into a bag, on the topics of :class:`OfflineSettings`. It is the
test and benchmark input of offline tracking; time is explicit and the images come from the
given ``rng``, so a seed fixes the bag. :class:`RecordingOptions` adds what a recording of the
mock PSM node also holds (JPEG-compressed images on ``<topic>/compressed``, camera_info, the
servo_jv commands, the true joints).
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from rcm_control.bag.images import (
    COMPRESSED_IMAGE_MSGTYPE,
    JPEG_QUALITY_RANGE,
    compressed_topic,
    encode_jpeg,
    jpeg_format,
)
from rcm_control.bag.messages import NS_PER_S, FloatArray, OutputMessages
from rcm_control.bag.offline import OfflineSettings
from rcm_control.bag.writer import BagWriter, BagWriterConfig, default_typestore
from rcm_control.camera import StereoCamera
from rcm_control.exceptions import ConfigError
from rcm_control.linalg import position_orientation_error
from rcm_control.mock_psm import MockPsm
from rcm_control.tracking.render import StereoRenderer
from rcm_control.validation import as_vector

JOINT_STATE = "sensor_msgs/msg/JointState"
IMAGE = "sensor_msgs/msg/Image"
POSE_STAMPED = "geometry_msgs/msg/PoseStamped"
CAMERA_INFO = "sensor_msgs/msg/CameraInfo"


@dataclass(frozen=True)
class SessionSpec:
    """Timing and motion of a synthetic session.

    Attributes:
        start_ns: time of the first sample [ns].
        steps: number of joint-state samples.
        joint_period_ns: period of the joint states [ns].
        frame_every: one stereo frame every this many joint samples.
        qdot: (n,) servo_jv command amplitude [rad/s, m/s].
        qdot_period_s: 0 = constant ``qdot``; otherwise the command is
            ``qdot cos(2 pi t / qdot_period_s)`` (t from the start), so the arm oscillates about
            its initial pose and is back there after whole periods [s].
    """

    start_ns: int
    steps: int
    joint_period_ns: int
    frame_every: int
    qdot: tuple[float, ...]
    qdot_period_s: float = 0.0

    def command(self, qdot: FloatArray, t_ns: int) -> FloatArray:
        """The servo_jv command at bag time ``t_ns`` (n,)."""
        if self.qdot_period_s <= 0.0:
            return qdot
        t = (t_ns - self.start_ns) / NS_PER_S
        return qdot * math.cos(2.0 * math.pi * t / self.qdot_period_s)


@dataclass(frozen=True)
class RecordingOptions:
    """Optional content of a synthetic session (defaults: the minimal tracker input).

    Attributes:
        jpeg_quality: 0 = raw bgr8 images on the image topics; 1-100 = JPEG
            ``sensor_msgs/CompressedImage`` of that quality on ``<image topic>/compressed``.
        camera_info: also write ``camera_info`` next to each image topic (same stamps).
        servo_jv_topic: also write the commands applied to the arm here ("" = no).
        ground_truth_js_topic: also write the true joints + jaw here ("" = no).
    """

    jpeg_quality: int = 0
    camera_info: bool = False
    servo_jv_topic: str = ""
    ground_truth_js_topic: str = ""

    def __post_init__(self) -> None:
        lo, hi = JPEG_QUALITY_RANGE
        q = self.jpeg_quality
        if isinstance(q, bool) or not isinstance(q, int) or not (q == 0 or lo <= q <= hi):
            raise ConfigError("jpeg_quality", q, f"must be 0 (raw) or an int in [{lo}, {hi}]")


def record_mock_session(
    path: str | os.PathLike[str],
    arm: MockPsm,
    renderer: StereoRenderer,
    cam: StereoCamera,
    T_c_bminus: FloatArray,
    settings: OfflineSettings,
    spec: SessionSpec,
    rng: np.random.Generator,
    *,
    writer_config: BagWriterConfig | None = None,
    extra: Sequence[tuple[str, str, int, bytes | memoryview]] = (),
    options: RecordingOptions | None = None,
    custom_data: dict[str, str] | None = None,
) -> FloatArray:
    """Write a synthetic session into a new bag.

    ``extra`` messages ``(topic, msgtype, t_ns, cdr)`` (e.g. recorded goals) are written too;
    ``options`` adds compressed images, camera_info, commands, true joints;
    ``custom_data`` goes into ``metadata.yaml``.

    Returns:
        (frames, 2): per stereo frame, the position [m] and rotation [rad] error of the
        uncorrected tool pose ``T_c_bminus FK(q_read)`` against the ground truth.
    """
    ts = default_typestore()
    T = ts.types
    out = OutputMessages(ts)
    kin = arm.kin
    qdot = as_vector(spec.qdot, kin.n, "qdot")
    left_frame, right_frame = cam.frame_id("left"), cam.frame_id("right")
    names = list(kin.joint_names)

    def header(t: int, frame: str = "") -> Any:
        stamp = T["builtin_interfaces/msg/Time"](sec=t // NS_PER_S, nanosec=t % NS_PER_S)
        return T["std_msgs/msg/Header"](stamp=stamp, frame_id=frame)

    def joints(t: int, names: list[str], pos: Any, vel: Any = ()) -> memoryview:
        m = T[JOINT_STATE](
            header=header(t),
            name=names,
            position=np.asarray(pos, dtype=np.float64),
            velocity=np.asarray(vel, dtype=np.float64),
            effort=np.zeros(0),
        )
        return ts.serialize_cdr(m, JOINT_STATE)

    def compressed(t: int, a: Any, frame: str) -> memoryview:
        m = T[COMPRESSED_IMAGE_MSGTYPE](
            header=header(t, frame),
            format=jpeg_format("bgr8"),
            data=np.frombuffer(encode_jpeg(a, opt.jpeg_quality), dtype=np.uint8),
        )
        return ts.serialize_cdr(m, COMPRESSED_IMAGE_MSGTYPE)

    def info(t: int, eye: str) -> memoryview:
        m = T[CAMERA_INFO](
            header=header(t, cam.frame_id(eye)),
            height=cam.height,
            width=cam.width,
            distortion_model="plumb_bob",
            d=np.asarray(cam.D, dtype=np.float64).reshape(-1),
            k=np.asarray(cam.K, dtype=np.float64).reshape(9),
            r=np.asarray(cam.R, dtype=np.float64).reshape(9),
            p=np.asarray(cam.P(eye), dtype=np.float64).reshape(12),
            binning_x=0,
            binning_y=0,
            roi=T["sensor_msgs/msg/RegionOfInterest"](
                x_offset=0, y_offset=0, height=0, width=0, do_rectify=False
            ),
        )
        return ts.serialize_cdr(m, CAMERA_INFO)

    def image(t: int, a: Any, frame: str) -> memoryview:
        m = T[IMAGE](
            header=header(t, frame),
            height=a.shape[0],
            width=a.shape[1],
            encoding="bgr8",
            is_bigendian=0,
            step=3 * a.shape[1],
            data=np.ascontiguousarray(a).reshape(-1),
        )
        return ts.serialize_cdr(m, IMAGE)

    s = settings
    opt = options or RecordingOptions()
    if opt.jpeg_quality:
        img_topics = {
            e: compressed_topic(t)
            for e, t in (("left", s.left_image_topic), ("right", s.right_image_topic))
        }
        img_type, make_image = COMPRESSED_IMAGE_MSGTYPE, compressed
    else:
        img_topics = {"left": s.left_image_topic, "right": s.right_image_topic}
        img_type, make_image = IMAGE, image
    info_topics = {
        e: t.rstrip("/").rsplit("/", 1)[0] + "/camera_info"
        for e, t in (("left", s.left_image_topic), ("right", s.right_image_topic))
    }
    topics = [
        (s.measured_js_topic, JOINT_STATE),
        (s.jaw_measured_js_topic, JOINT_STATE),
        (img_topics["left"], img_type),
        (img_topics["right"], img_type),
        (s.ground_truth_tool_pose_topic, POSE_STAMPED),
    ]
    if opt.camera_info:
        topics += [(info_topics["left"], CAMERA_INFO), (info_topics["right"], CAMERA_INFO)]
    if opt.servo_jv_topic:
        topics.append((opt.servo_jv_topic, JOINT_STATE))
    if opt.ground_truth_js_topic:
        topics.append((opt.ground_truth_js_topic, JOINT_STATE))
    errors = []
    with BagWriter(
        path,
        writer_config or BagWriterConfig.from_yaml(),
        typestore=ts,
        custom_data=custom_data or {},
    ) as w:
        for topic, typ in topics:
            w.add_topic(topic, typ)
        for topic, typ in dict((e[0], e[1]) for e in extra).items():
            w.add_topic(topic, typ)
        pending = sorted(extra, key=lambda e: e[2])
        dt = spec.joint_period_ns / NS_PER_S
        for i in range(spec.steps):
            t = spec.start_ns + i * spec.joint_period_ns
            while pending and pending[0][2] <= t:
                topic, _, t_extra, data = pending.pop(0)
                w.write(topic, t_extra, data)
            command = spec.command(qdot, t)
            if opt.servo_jv_topic:
                w.write(opt.servo_jv_topic, t, joints(t, names, np.zeros(0), command))
            arm.servo_jv(command, t / NS_PER_S)
            arm.step(t / NS_PER_S, dt)
            w.write(s.measured_js_topic, t, joints(t, names, arm.q_read, arm.last_velocity))
            w.write(s.jaw_measured_js_topic, t, joints(t, ["jaw"], [arm.jaw_read]))
            if opt.ground_truth_js_topic:
                w.write(
                    opt.ground_truth_js_topic,
                    t,
                    joints(t, [*names, "jaw"], [*arm.q_true, arm.jaw_true]),
                )
            T_c_tip = arm.T_c_tip_true()
            w.write(s.ground_truth_tool_pose_topic, t, out.pose_stamped(t, left_frame, T_c_tip))
            if i % spec.frame_every == 0:
                left, right = renderer.render(arm.q_true, arm.jaw_true, arm.T_c_b_true, rng)
                w.write(img_topics["left"], t, make_image(t, left, left_frame))
                w.write(img_topics["right"], t, make_image(t, right, right_frame))
                if opt.camera_info:
                    w.write(info_topics["left"], t, info(t, "left"))
                    w.write(info_topics["right"], t, info(t, "right"))
                T_read = T_c_bminus @ kin.tip_pose(arm.q_read)
                errors.append(position_orientation_error(T_read, T_c_tip))
    return np.array(errors, dtype=np.float64).reshape(-1, 2)
