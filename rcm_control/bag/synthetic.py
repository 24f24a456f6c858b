"""Synthetic recordings: what the recorder would write from the mock PSM and its endoscope.

:func:`record_mock_session` steps a :class:`rcm_control.mock_psm.MockPsm` under a constant
``servo_jv`` and writes ``measured_js``, ``jaw/measured_js``, the ground-truth tool pose and
rendered stereo images (bgr8) into a bag, on the topics of :class:`OfflineSettings`. It is the
test and benchmark input of offline tracking; time is explicit and the images come from the
given ``rng``, so a seed fixes the bag.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from rcm_control.bag.messages import NS_PER_S, FloatArray, OutputMessages
from rcm_control.bag.offline import OfflineSettings
from rcm_control.bag.writer import BagWriter, BagWriterConfig, default_typestore
from rcm_control.camera import StereoCamera
from rcm_control.linalg import position_orientation_error
from rcm_control.mock_psm import MockPsm
from rcm_control.tracking.render import StereoRenderer
from rcm_control.validation import as_vector

JOINT_STATE = "sensor_msgs/msg/JointState"
IMAGE = "sensor_msgs/msg/Image"
POSE_STAMPED = "geometry_msgs/msg/PoseStamped"


@dataclass(frozen=True)
class SessionSpec:
    """Timing and motion of a synthetic session.

    Attributes:
        start_ns: time of the first sample [ns].
        steps: number of joint-state samples.
        joint_period_ns: period of the joint states [ns].
        frame_every: one stereo frame every this many joint samples.
        qdot: (n,) constant servo_jv command [rad/s, m/s].
    """

    start_ns: int
    steps: int
    joint_period_ns: int
    frame_every: int
    qdot: tuple[float, ...]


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
) -> FloatArray:
    """Write a synthetic session into a new bag.

    ``extra`` messages ``(topic, msgtype, t_ns, cdr)`` (e.g. recorded goals) are written too.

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

    def header(t: int, frame: str = "") -> Any:
        stamp = T["builtin_interfaces/msg/Time"](sec=t // NS_PER_S, nanosec=t % NS_PER_S)
        return T["std_msgs/msg/Header"](stamp=stamp, frame_id=frame)

    def joints(t: int, names: list[str], pos: Any) -> memoryview:
        m = T[JOINT_STATE](
            header=header(t),
            name=names,
            position=np.asarray(pos, dtype=np.float64),
            velocity=np.zeros(0),
            effort=np.zeros(0),
        )
        return ts.serialize_cdr(m, JOINT_STATE)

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
    errors = []
    with BagWriter(path, writer_config or BagWriterConfig.from_yaml(), typestore=ts) as w:
        for topic, typ in (
            (s.measured_js_topic, JOINT_STATE),
            (s.jaw_measured_js_topic, JOINT_STATE),
            (s.left_image_topic, IMAGE),
            (s.right_image_topic, IMAGE),
            (s.ground_truth_tool_pose_topic, POSE_STAMPED),
        ):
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
            arm.servo_jv(qdot, t / NS_PER_S)
            arm.step(t / NS_PER_S, dt)
            w.write(s.measured_js_topic, t, joints(t, list(kin.joint_names), arm.q_read))
            w.write(s.jaw_measured_js_topic, t, joints(t, ["jaw"], [arm.jaw_read]))
            T_c_tip = arm.T_c_tip_true()
            w.write(s.ground_truth_tool_pose_topic, t, out.pose_stamped(t, left_frame, T_c_tip))
            if i % spec.frame_every == 0:
                left, right = renderer.render(arm.q_true, arm.jaw_true, arm.T_c_b_true, rng)
                w.write(s.left_image_topic, t, image(t, left, left_frame))
                w.write(s.right_image_topic, t, image(t, right, right_frame))
                T_read = T_c_bminus @ kin.tip_pose(arm.q_read)
                errors.append(position_orientation_error(T_read, T_c_tip))
    return np.array(errors, dtype=np.float64).reshape(-1, 2)
