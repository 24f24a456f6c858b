"""rcm_tracker: lumped-error tracking from the stereo endoscope (core: tracking.tracker).

Publishes, per processed stereo pair (stamped with the images' time):
- the lumped transform ``T_bminus_bplus`` as TransformStamped (header.frame_id = b-, the base
  where the calibrated hand-eye puts it; child_frame_id = b+, the imaginary base);
- the in-view corrections as JointState (names wrist_pitch, wrist_yaw, jaw; position = error
  estimates to add to the readings) [rad];
- the corrected tool pose as PoseStamped in the left camera frame;
- diagnostics (rate, features used, lost flag, the drift model's fitted out-of-view reading
  errors [rad, rad, m, rad]).
"""

from __future__ import annotations

import collections
from dataclasses import dataclass
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped, TransformStamped
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import CameraInfo, Image, JointState

from rcm_control.camera import MarkerGeometry, StereoCamera, check_camera_info, load_hand_eye
from rcm_control.config import param
from rcm_control.exceptions import InputError, RcmError
from rcm_control.nodes import conversions as cv
from rcm_control.nodes.common import KinematicsParams, now_s, report_dropped, run
from rcm_control.nodes.params import declare_config, shipped_defaults
from rcm_control.supervisor import InputClock
from rcm_control.tracking.config import TRACKER_NODE, TrackerConfig
from rcm_control.tracking.tracker import LumpedErrorTracker

NODE_NAME = "rcm_tracker"
#: Unpaired images kept while waiting for the other eye.
PAIR_BUFFER = 4


@dataclass(frozen=True)
class TrackerNodeParams:
    """Config files, synchronisation and topics of the tracker node."""

    camera_config: str = param("config file with the cameras and the calibrated hand-eye")
    tracker_config: str = param("config file of the particle filter")
    seed: int = param("seed of the filter's random generator [-]", 0, 2**31 - 1)
    sync_slop_s: float = param("max left/right stamp difference of a stereo pair [s]", 0.0, 0.1)
    joint_state_buffer: int = param("joint states kept to match image stamps [messages]", 1, 10000)
    joint_state_timeout_s: float = param(
        "max age of measured_js used with an image [s]", 1e-3, 5.0
    )
    camera_info_tolerance_px: float = param(
        "received camera_info K/P may differ from camera_config by this much [px]", 0.0, 100.0
    )
    left_image_topic: str = param("in: left image")
    right_image_topic: str = param("in: right image")
    measured_js_topic: str = param("in: measured_js")
    jaw_measured_js_topic: str = param("in: jaw/measured_js")
    lumped_error_topic: str = param("out: lumped error")
    in_view_correction_topic: str = param("out: in-view corrections")
    tool_pose_topic: str = param("out: corrected tool pose")
    diagnostics_topic: str = param("out: diagnostics")
    base_minus_frame_id: str = param("frame id of b-")
    base_plus_frame_id: str = param("frame id of b+")


class TrackerNode(Node):
    """Pairs stereo images with the latest readings and runs one tracker step per pair."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(NODE_NAME, **kwargs)
        defaults = shipped_defaults("tracker_node", NODE_NAME)
        self.kin = declare_config(self, KinematicsParams, defaults).build()
        p = self.p = declare_config(self, TrackerNodeParams, defaults)
        self.cam = StereoCamera.from_config(p.camera_config)
        _, T_c_bminus = load_hand_eye(p.camera_config)
        # the tracker's groups as parameters <group>.<key>, defaults from tracker_config
        tracker_cfg = declare_config(
            self, TrackerConfig, shipped_defaults(p.tracker_config, TRACKER_NODE)
        )
        self.tracker = LumpedErrorTracker(
            self.kin,
            self.cam,
            tracker_cfg,
            T_c_bminus,
            np.random.default_rng(p.seed),
            MarkerGeometry.from_config(p.camera_config),
        )
        self.jaw_read = 0.0
        self.js_clock = InputClock("measured_js", p.joint_state_timeout_s)
        self.js_history: collections.deque[tuple[float, np.ndarray]] = collections.deque(
            maxlen=p.joint_state_buffer
        )
        self.pending: tuple[float, Image, Image] | None = None
        self.left: collections.deque[tuple[float, Image]] = collections.deque(maxlen=PAIR_BUFFER)
        self.right: collections.deque[tuple[float, Image]] = collections.deque(maxlen=PAIR_BUFFER)
        self.frames = 0
        self.t_first: float | None = None
        self.last_out = None
        # images: keep only the newest so a slow filter drops frames instead of lagging
        img_qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE)
        self.create_subscription(
            Image, p.left_image_topic, lambda m: self._on_image(m, True), img_qos
        )
        self.create_subscription(
            Image, p.right_image_topic, lambda m: self._on_image(m, False), img_qos
        )
        # camera_info beside each image topic (.../image_raw -> .../camera_info) must match the
        # calibration the filter projects with; until a mismatch clears, stereo pairs are dropped
        self.camera_mismatch: dict[str, str] = {}
        for eye, topic in (("left", p.left_image_topic), ("right", p.right_image_topic)):
            info_topic = topic.rsplit("/", 1)[0] + "/camera_info"
            self.create_subscription(
                CameraInfo, info_topic, lambda m, e=eye: self._on_camera_info(m, e), 2
            )
        self.create_subscription(JointState, p.measured_js_topic, self._on_js, 10)
        self.create_subscription(JointState, p.jaw_measured_js_topic, self._on_jaw, 10)
        self.pub_lumped = self.create_publisher(TransformStamped, p.lumped_error_topic, 10)
        self.pub_corr = self.create_publisher(JointState, p.in_view_correction_topic, 10)
        self.pub_pose = self.create_publisher(PoseStamped, p.tool_pose_topic, 10)
        self.pub_diag = self.create_publisher(DiagnosticArray, p.diagnostics_topic, 10)
        self.create_timer(1.0, self._diagnostics)

    def _on_js(self, msg: JointState) -> None:
        try:
            q = cv.joint_positions(msg, self.kin)
            t = cv.stamp_to_s(msg.header.stamp)
            self.js_clock.accept(t)
        except InputError as err:
            report_dropped(self, "measured_js", err)
            return
        self.js_history.append((t, q))
        if self.pending is not None and t >= self.pending[0]:
            pending, self.pending = self.pending, None
            self._process(*pending)

    def _readings_at(self, t: float) -> np.ndarray | None:
        """The buffered reading closest to ``t``, if within the joint-state timeout."""
        if not self.js_history:
            return None
        t_js, q = min(self.js_history, key=lambda item: abs(item[0] - t))
        return q if abs(t_js - t) <= self.p.joint_state_timeout_s else None

    def _on_jaw(self, msg: JointState) -> None:
        try:
            self.jaw_read = cv.scalar_joint(msg, "jaw")
        except InputError as err:
            report_dropped(self, "jaw/measured_js", err)

    def _on_camera_info(self, msg: CameraInfo, eye: str) -> None:
        try:
            check_camera_info(
                self.cam, eye, msg.width, msg.height, msg.k, msg.p, self.p.camera_info_tolerance_px
            )
            self.camera_mismatch.pop(eye, None)
        except InputError as err:
            self.camera_mismatch[eye] = str(err)
            report_dropped(self, f"{eye} camera_info", err)

    def _on_image(self, msg: Image, left: bool) -> None:
        t = cv.stamp_to_s(msg.header.stamp)
        (self.left if left else self.right).append((t, msg))
        other = self.right if left else self.left
        match = next((m for (tt, m) in other if abs(tt - t) <= self.p.sync_slop_s), None)
        if match is None:
            return
        pair = (msg, match) if left else (match, msg)
        self.left.clear()
        self.right.clear()
        if self.js_clock.stamp_s is not None and self.js_clock.stamp_s >= t:
            self._process(t, *pair)
        else:  # wait for the reading taken at the image time (it may still be in the queue)
            self.pending = (t, *pair)

    def _process(self, t: float, left: Image, right: Image) -> None:
        if self.camera_mismatch:
            report_dropped(
                self, "stereo pair", InputError("; ".join(self.camera_mismatch.values()))
            )
            return
        q_read = self._readings_at(t)
        if q_read is None:
            report_dropped(
                self,
                "stereo pair",
                InputError(
                    f"no measured_js within {self.p.joint_state_timeout_s} s of the images"
                ),
            )
            return
        try:
            out = self.tracker.step(
                cv.image_to_array(left, "left"),
                cv.image_to_array(right, "right"),
                q_read,
                self.jaw_read,
                t,
            )
        except RcmError as err:
            report_dropped(self, "stereo pair", err)
            return
        self.last_out = out
        self.frames += 1
        self.t_first = self.t_first if self.t_first is not None else now_s(self)
        if out.lost:
            return  # no estimate: the controller's tracker timeout stops the arm
        est = out.estimate
        self.pub_corr.publish(
            cv.corrections_to_msg(t, self.kin, est.in_view_correction, est.jaw_correction)
        )
        self.pub_lumped.publish(
            cv.transform_stamped(
                t, self.p.base_minus_frame_id, self.p.base_plus_frame_id, est.T_bminus_bplus
            )
        )
        self.pub_pose.publish(cv.pose_stamped(t, self.cam.frame_id("left"), out.T_c_tip))

    def _diagnostics(self) -> None:
        elapsed = 0.0 if self.t_first is None else now_s(self) - self.t_first
        rate = self.frames / elapsed if elapsed > 0 else 0.0
        out = self.last_out
        lost = True if out is None else bool(out.lost)
        st = DiagnosticStatus(
            level=DiagnosticStatus.WARN if lost else DiagnosticStatus.OK,
            name=NODE_NAME,
            message="lost" if lost else "tracking",
            hardware_id=self.kin.name,
        )
        st.values = [
            KeyValue(key="rate_hz", value=f"{rate:.2f}"),
            KeyValue(key="frames", value=str(self.frames)),
            KeyValue(key="features", value=str(0 if out is None else out.n_features)),
            KeyValue(key="confidence", value=f"{0.0 if out is None else out.confidence:.3f}"),
            KeyValue(key="lost", value=str(lost)),
        ]
        drift = self.tracker.drift
        if drift is not None:  # fitted out-of-view reading errors [rad, rad, m, rad]
            st.values.append(KeyValue(key="drift_active", value=str(drift.active)))
            st.values.append(
                KeyValue(
                    key="out_of_view_error_estimate",
                    value=" ".join(f"{x:.4f}" for x in drift.e_hat),
                )
            )
        self.pub_diag.publish(DiagnosticArray(header=cv.header(now_s(self)), status=[st]))


def main(args: list[str] | None = None) -> int:
    return run(TrackerNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
