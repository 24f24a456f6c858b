"""rcm_tracker: lumped-error tracking from the stereo endoscope (core: tracking.tracker).

Inputs (``rig`` = ``/endoscope`` by default, shared_interfaces.md 1):
``{rig}/{left,right}/{image}`` (``sensor_msgs/Image`` rgb8, bgr8, mono8, bayer_*8; or
``.../compressed`` jpeg/png with ``transport: compressed``) with ``{rig}/{left,right}/camera_info``;
``measured_js``, ``jaw/measured_js``, the console's ``tool_type``; with ``live_base_frame``
``measured_cp`` and ``local/measured_cp``. The camera core is :mod:`rcm_control.stereo_input`:
the stereo model comes from the two camera_info P matrices (``camera_model: camera_info``) or
from ``camera_config`` (then camera_info P must match it); ``rectify: true`` rectifies raw images
with K, D, R, P. Left/right images pair within ``sync_slop_s`` (0 = half a nominal frame period),
the newest pair wins; the readings used with a pair are interpolated at the left stamp minus
``video_latency_s``. The hand-eye ``T_c_bminus`` comes from a registration file
(:mod:`rcm_control.registration`) or ``camera_config``.

Publishes, per processed stereo pair (stamped with the left image's time):
- the lumped transform ``T_bminus_bplus`` as TransformStamped (header.frame_id = b-, child b+);
- its covariance as PoseWithCovarianceStamped (same header; :mod:`rcm_control.tracking.confidence`);
- the in-view corrections as JointState (wrist_pitch, wrist_yaw, jaw) [rad];
- the corrected tool pose as PoseStamped in the left camera frame (camera_info's frame_id);
- diagnostics (rate, features, lost, converged, position/rotation std, camera model, sync skew,
  registration, the drift model's fitted out-of-view reading errors [rad, rad, m, rad]).
A console tool other than the configured one (``tool_type``) stops all output, with an error
naming both.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped, PoseWithCovarianceStamped, TransformStamped
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import CameraInfo, CompressedImage, Image, JointState
from std_msgs.msg import String

from rcm_control.bag.images import decode_compressed
from rcm_control.camera import MarkerGeometry, StereoCamera, check_camera_info, load_hand_eye
from rcm_control.config import param
from rcm_control.exceptions import ConfigError, InputError, RcmError
from rcm_control.frozen_camera import (
    FrozenCameraConfig,
    FrozenCameraDetector,
    FrozenCameraError,
)
from rcm_control.linalg import position_orientation_error
from rcm_control.nodes import conversions as cv
from rcm_control.nodes.common import LOG_THROTTLE_S, KinematicsParams, now_s, report_dropped, run
from rcm_control.nodes.params import declare_config, shipped_defaults
from rcm_control.registration import dvrk_to_opencv, live_base_frame, load_registration_params
from rcm_control.stereo_input import (
    EYES,
    CameraInfoData,
    ReadingHistory,
    Rectifier,
    StereoChecks,
    StereoSync,
    debayer,
    default_slop_s,
    describe,
    stereo_model,
)
from rcm_control.tool_type import ToolMismatchError, UnknownToolError, check_tool
from rcm_control.tracking.confidence import ConvergenceThresholds, tracker_confidence
from rcm_control.tracking.config import TRACKER_NODE, TrackerConfig
from rcm_control.tracking.tracker import LumpedErrorTracker, TrackerOutput

NODE_NAME = "rcm_tracker"
#: Unpaired images kept per eye while waiting for the other eye.
PAIR_BUFFER = 4
#: ``registration_file`` value for the hand-eye of ``camera_config``.
NO_REGISTRATION = "none"
CHOICES = {
    "transport": ("raw", "compressed"),
    "image_qos": ("reliable", "best_effort"),
    "camera_model": ("camera_info", "camera_config"),
    "registration_format": ("detect", "opencv", "dvrk", "suj"),
}


def _status(out: TrackerOutput | None) -> str:
    """The diagnostics message of a tracker step: tracking, lost or implausible."""
    if out is None or (out.lost and out.plausible):
        return "lost"
    if not out.plausible:
        return (
            f"implausible lumped error (bound violation {out.bound_violation:.2f} > 1): "
            "not published, re-initialising"
        )
    return "tracking"


@dataclass(frozen=True)
class TrackerNodeParams:
    """Config files, camera input, synchronisation, hand-eye and topics of the tracker node."""

    camera_config: str = param("config file with the cameras and the calibrated hand-eye")
    tracker_config: str = param("config file of the particle filter")
    seed: int = param("seed of the filter's random generator [-]", 0, 2**31 - 1)
    rig: str = param("namespace of the stereo topics")
    image: str = param("image topic name under {rig}/{left,right}/")
    transport: str = param("raw (sensor_msgs/Image) or compressed (.../compressed)")
    image_qos: str = param("reliable or best_effort")
    image_queue_depth: int = param("image subscription depth [messages]", 1, 100)
    rectify: bool = param("rectify raw images with K, D, R, P of camera_info")
    camera_model: str = param("camera_info (from P) or camera_config (P checked against it)")
    nominal_frame_rate_hz: float = param("nominal camera frame rate [Hz]", 1.0, 1000.0)
    sync_slop_s: float = param("max left/right stamp difference [s] (0: half a frame)", 0.0, 1.0)
    video_latency_s: float = param("images lag the joint readings by this [s]", 0.0, 1.0)
    joint_state_buffer: int = param("readings kept to match image stamps [messages]", 2, 10000)
    joint_state_timeout_s: float = param(
        "max gap between the readings around an image time [s]", 1e-3, 5.0
    )
    camera_info_tolerance_px: float = param(
        "camera_config mode: camera_info P may differ from camera_config by this [px]", 0.0, 100.0
    )
    stereo_tolerance_px: float = param("left/right fx, fy, cx, cy agreement [px]", 0.0, 100.0)
    min_baseline_m: float = param("smallest plausible baseline [m]", 0.0, 1.0)
    max_baseline_m: float = param("largest plausible baseline [m]", 0.0, 1.0)
    registration_file: str = param("hand-eye registration JSON (none = camera_config's hand-eye)")
    registration_format: str = param("detect, opencv, dvrk or suj (detect: never guessed)")
    registration_ecm_local_cp: tuple[float, ...] = param(
        "suj entry: the ECM's local/measured_cp at registration, 16 numbers row-major [m] (0: none)"
    )
    live_base_frame: bool = param("hand-eye from measured_cp * inverse(local/measured_cp)")
    live_base_tolerance_m: float = param(
        "live base: rebuild the tracker when the hand-eye moves more than this [m]", 1e-5, 1.0
    )
    live_base_tolerance_rad: float = param(
        "live base: or rotates more than this [rad]", 1e-5, math.pi
    )
    converged_position_std_m: float = param("converged below this position std [m]", 0.0, 1.0)
    converged_rotation_std_rad: float = param(
        "converged below this rotation std [rad]", 0.0, math.pi
    )
    measured_js_topic: str = param("in: measured_js")
    jaw_measured_js_topic: str = param("in: jaw/measured_js")
    tool_type_topic: str = param("in: the console's tool name (std_msgs/String, latched)")
    tool_type_wait_s: float = param(
        "no output until tool_type arrives or this long after start-up [s]", 0.0, 60.0
    )
    measured_cp_topic: str = param("in (live base): measured_cp")
    local_measured_cp_topic: str = param("in (live base): local/measured_cp")
    lumped_error_topic: str = param("out: lumped error")
    lumped_error_covariance_topic: str = param("out: lumped error covariance")
    in_view_correction_topic: str = param("out: in-view corrections")
    tool_pose_topic: str = param("out: corrected tool pose")
    diagnostics_topic: str = param("out: diagnostics")
    base_minus_frame_id: str = param("frame id of b-")
    base_plus_frame_id: str = param("frame id of b+")

    def __post_init__(self) -> None:
        for key, allowed in CHOICES.items():
            if getattr(self, key) not in allowed:
                raise ConfigError(f"{NODE_NAME}.{key}", getattr(self, key), f"one of {allowed}")

    def image_topic(self, eye: str) -> str:
        base = f"{self.rig.rstrip('/')}/{eye}/{self.image}"
        return base + "/compressed" if self.transport == "compressed" else base

    def info_topic(self, eye: str) -> str:
        return f"{self.rig.rstrip('/')}/{eye}/camera_info"


class TrackerNode(Node):
    """Pairs stereo images with the readings at their time and runs one tracker step per pair."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(NODE_NAME, **kwargs)
        defaults = shipped_defaults("tracker_node", NODE_NAME)
        self.kin_params = declare_config(self, KinematicsParams, defaults)
        self.kin = self.kin_params.build()
        p = self.p = declare_config(self, TrackerNodeParams, defaults)
        self.stereo_checks = StereoChecks.pick_from(vars(p), NODE_NAME)
        self.frozen = FrozenCameraDetector(
            declare_config(self, FrozenCameraConfig, defaults), self.kin.n
        )
        self.frozen_problem: str | None = None  # on diagnostics while a camera is frozen
        self.thresholds = ConvergenceThresholds(
            p.converged_position_std_m, p.converged_rotation_std_rad
        )
        # the tracker's groups as parameters <group>.<key>, defaults from tracker_config
        self.tracker_cfg = declare_config(
            self, TrackerConfig, shipped_defaults(p.tracker_config, TRACKER_NODE)
        )
        self.markers = MarkerGeometry.from_config(p.camera_config)
        self.T_c_bminus = self._hand_eye()
        self.cam: StereoCamera | None = None
        self.tracker: LumpedErrorTracker | None = None
        # the filter runs in the executor's thread: a worker thread measured 34 % slower (6.4 vs
        # 9.6 pairs/s next to the mock, the GIL handed to the executor at every message); the
        # readings queue in DDS meanwhile (subscriptions as deep as their buffer) and a slow step
        # skips to the newest pair (image queue depth 1)
        self.processed = 0
        self.builds = 0
        if p.camera_model == "camera_config":
            self._build(StereoCamera.from_config(p.camera_config), "camera_config")
        self.info: dict[str, CameraInfoData] = {}
        self.camera_mismatch: dict[str, str] = {}  # eye or "stereo" -> why pairs are dropped
        self.rectifiers = {e: Rectifier(e) for e in EYES}
        self.slop_s = default_slop_s(p.sync_slop_s, p.nominal_frame_rate_hz)
        self.sync: StereoSync[Any] = StereoSync(self.slop_s, PAIR_BUFFER)
        self.js = ReadingHistory("measured_js", p.joint_state_buffer, p.joint_state_timeout_s)
        self.jaw = ReadingHistory("jaw/measured_js", p.joint_state_buffer, p.joint_state_timeout_s)
        self.pending: tuple[float, Any, Any] | None = None
        self.pending_replaced = 0
        self.pairs_received = 0
        self.tool_error: str | None = None
        self.tool_name: str | None = None
        self.t_start = now_s(self)
        self.cp: dict[str, tuple[float, np.ndarray]] = {}
        self.frames = 0
        self.t_first: float | None = None
        self.last_out = None
        self.last_conf = None
        reliability = (
            ReliabilityPolicy.RELIABLE
            if p.image_qos == "reliable"
            else ReliabilityPolicy.BEST_EFFORT
        )
        # images: a short queue, so a slow filter drops frames instead of lagging
        img_qos = QoSProfile(depth=p.image_queue_depth, reliability=reliability)
        msg_type = CompressedImage if p.transport == "compressed" else Image
        for eye in EYES:
            self.create_subscription(
                msg_type, p.image_topic(eye), lambda m, e=eye: self._on_image(m, e), img_qos
            )
            self.create_subscription(
                CameraInfo,
                p.info_topic(eye),
                lambda m, e=eye: self._on_camera_info(m, e),
                QoSProfile(depth=2, reliability=reliability),
            )
        # readings: as deep as the buffer, so that none is lost while the executor is starved
        depth = p.joint_state_buffer
        self.create_subscription(JointState, p.measured_js_topic, self._on_js, depth)
        self.create_subscription(JointState, p.jaw_measured_js_topic, self._on_jaw, depth)
        latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.create_subscription(String, p.tool_type_topic, self._on_tool_type, latched)
        if p.live_base_frame:
            for key, topic in (("cp", p.measured_cp_topic), ("local", p.local_measured_cp_topic)):
                self.create_subscription(
                    PoseStamped, topic, lambda m, k=key: self._on_cp(m, k), 10
                )
        self.pub_lumped = self.create_publisher(TransformStamped, p.lumped_error_topic, 10)
        self.pub_cov = self.create_publisher(
            PoseWithCovarianceStamped, p.lumped_error_covariance_topic, 10
        )
        self.pub_corr = self.create_publisher(JointState, p.in_view_correction_topic, 10)
        self.pub_pose = self.create_publisher(PoseStamped, p.tool_pose_topic, 10)
        self.pub_diag = self.create_publisher(DiagnosticArray, p.diagnostics_topic, 10)
        self.create_timer(1.0, self._diagnostics)
        self.get_logger().info(
            f"images {p.image_topic('left')}, {p.image_topic('right')} ({p.image_qos}, "
            f"rectify {p.rectify}), camera model from {p.camera_model}, sync slop "
            f"{self.slop_s * 1e3:.1f} ms, video latency {p.video_latency_s * 1e3:.1f} ms"
        )

    # ------------------------------------------------------------------ set-up
    def _hand_eye(self) -> np.ndarray:
        p = self.p
        if p.registration_file == NO_REGISTRATION:
            self.registration_summary = f"camera_config {p.camera_config}"
            return load_hand_eye(p.camera_config)[1]
        reg = load_registration_params(
            p.registration_file, p.registration_format, p.registration_ecm_local_cp
        )
        self.registration_summary = reg.summary()
        self.get_logger().info(reg.summary())
        return reg.T_cam_base

    def _build(self, cam: StereoCamera, why: str) -> None:
        """(Re)build the tracker for a camera model and the current hand-eye."""
        tracker = LumpedErrorTracker(
            self.kin,
            cam,
            self.tracker_cfg,
            self.T_c_bminus,
            np.random.default_rng(self.p.seed),
            self.markers,
        )
        self.cam, self.tracker = cam, tracker
        self.builds += 1
        self.get_logger().info(f"tracker built ({why}): camera {describe(cam)}")

    # ------------------------------------------------------------------ inputs
    def _on_tool_type(self, msg: String) -> None:
        self.tool_name = msg.data
        try:
            check_tool(msg.data, self.kin_params.tool)
            self.tool_error = None
            self.get_logger().info(f"console tool {msg.data!r} matches the configured tool")
        except (ToolMismatchError, UnknownToolError) as err:
            self.tool_error = f"tool_mismatch: {err}"
            self.get_logger().error(f"refusing to track: {err}")

    def _on_js(self, msg: JointState) -> None:
        try:
            q = cv.joint_positions(msg, self.kin)
            self.js.add(cv.stamp_to_s(msg.header.stamp), q)
        except InputError as err:
            report_dropped(self, "measured_js", err)
            return
        self._try_pending()

    def _on_jaw(self, msg: JointState) -> None:
        try:
            self.jaw.add(cv.stamp_to_s(msg.header.stamp), [cv.scalar_joint(msg, "jaw")])
        except InputError as err:
            report_dropped(self, "jaw/measured_js", err)

    def _on_cp(self, msg: PoseStamped, key: str) -> None:
        """Live base frame from a measured_cp / local/measured_cp pair of equal stamps."""
        try:
            self.cp[key] = (cv.stamp_to_s(msg.header.stamp), cv.pose_to_matrix(msg.pose))
            if len(self.cp) < 2 or self.cp["cp"][0] != self.cp["local"][0]:
                return
            T = dvrk_to_opencv(live_base_frame(self.cp["cp"][1], self.cp["local"][1]))
        except InputError as err:
            report_dropped(self, "measured_cp", err)
            return
        dp, dr = position_orientation_error(T, self.T_c_bminus)
        if dp > self.p.live_base_tolerance_m or dr > self.p.live_base_tolerance_rad:
            self.T_c_bminus = T
            self.registration_summary = f"live base frame, {np.linalg.norm(T[:3, 3]):.4f} m"
            if self.cam is not None:
                self._build(self.cam, f"live base frame moved {dp * 1e3:.1f} mm, {dr:.3f} rad")

    def _on_camera_info(self, msg: CameraInfo, eye: str) -> None:
        p = self.p
        try:
            info = CameraInfoData.from_fields(
                eye, msg.width, msg.height, msg.k, msg.d, msg.r, msg.p,
                msg.distortion_model, msg.header.frame_id,
            )  # fmt: skip
            self.info[eye] = info
            if p.camera_model == "camera_config":
                assert self.cam is not None
                check_camera_info(
                    self.cam, eye, msg.width, msg.height, msg.p, p.camera_info_tolerance_px
                )
            self.camera_mismatch.pop(eye, None)
        except InputError as err:
            self.camera_mismatch[eye] = str(err)
            report_dropped(self, f"{eye} camera_info", err)
            return
        if p.camera_model != "camera_info" or len(self.info) < 2:
            return
        try:
            cam = stereo_model(self.info["left"], self.info["right"], self.stereo_checks)
        except InputError as err:
            self.camera_mismatch["stereo"] = str(err)
            report_dropped(self, "stereo camera_info", err)
            return
        self.camera_mismatch.pop("stereo", None)
        if self.cam is None or cam.cfg != self.cam.cfg:
            self._build(cam, "camera_info" if self.cam is None else "camera_info changed")

    def _on_image(self, msg: Any, eye: str) -> None:
        t = cv.stamp_to_s(msg.header.stamp)
        if t == 0.0:
            report_dropped(self, f"{eye} image", InputError("zero stamp (invalid data)"))
            return
        try:
            pair = self.sync.add(eye, t, msg)
        except InputError as err:
            report_dropped(self, f"{eye} image", err)
            return
        if pair is not None:
            self.pairs_received += 1
            self.pending_replaced += self.pending is not None
            self.pending = pair  # the newest pair replaces one still waiting for its readings
            self._try_pending()

    def _try_pending(self) -> None:
        """Process the waiting pair once a reading at (or after) its time has arrived."""
        if self.pending is None:
            return
        t_read = self.pending[0] - self.p.video_latency_s
        newest = self.js.newest_s
        if newest is None or newest < t_read:
            return  # the reading taken at the image time may still be in the queue
        (t, left, right), self.pending = self.pending, None
        try:  # the readings at the image time
            q_read = self.js.at(t_read)
            jaw_read = float(self.jaw.at(t_read)[0]) if self.jaw.newest_s is not None else None
        except RcmError as err:
            report_dropped(self, "stereo pair", err)
            return
        self._process((t, left, right, q_read, jaw_read))

    # ------------------------------------------------------------------ one pair
    def _image(self, msg: Any, eye: str) -> np.ndarray:
        if self.p.transport == "compressed":
            img = decode_compressed(msg, self.p.image_topic(eye))
        elif msg.encoding.startswith("bayer_"):
            raw = np.frombuffer(bytes(msg.data), dtype=np.uint8)
            if msg.step != msg.width or raw.size != msg.height * msg.width:
                raise InputError(f"{eye}: {raw.size} bytes do not match {msg.width}x{msg.height}")
            img = debayer(msg.encoding, raw.reshape(msg.height, msg.width))
        else:
            img = cv.image_to_array(msg, eye)
        if self.p.rectify:
            if eye not in self.info:
                raise InputError(f"rectify: no {eye} camera_info received yet")
            img = self.rectifiers[eye].rectify(img, self.info[eye])
        return img

    def _process(self, work: tuple[float, Any, Any, np.ndarray, float | None]) -> None:
        """One stereo pair with the readings at its time."""
        self.processed += 1
        t, left, right, q_read, jaw = work
        problems = [self.tool_error] if self.tool_error else []
        if self.tool_name is None and now_s(self) - self.t_start < self.p.tool_type_wait_s:
            problems.append(
                f"waiting up to {self.p.tool_type_wait_s} s for the console's tool_type"
            )
        problems += list(self.camera_mismatch.values())
        if self.tracker is None and not problems:
            problems.append("no camera model yet (waiting for both camera_info)")
        if problems:
            report_dropped(self, "stereo pair", InputError("; ".join(problems)))
            return
        try:
            images = self._image(left, "left"), self._image(right, "right")
            try:
                for eye, img in zip(EYES, images, strict=True):
                    self.frozen.check(eye, img, t, q_read)
            except FrozenCameraError as err:
                self.frozen_problem = str(err)
                raise
            self.frozen_problem = None
            tracker = self.tracker
            if tracker is None:
                return
            out = tracker.step(*images, q_read, 0.0 if jaw is None else jaw, t)
            conf = tracker_confidence(tracker, self.thresholds)
        except RcmError as err:
            report_dropped(self, "stereo pair", err)
            return
        if jaw is None:
            self.get_logger().warning(
                "no jaw/measured_js received: jaw reading 0 rad assumed",
                throttle_duration_sec=LOG_THROTTLE_S,
            )
        self.last_out, self.last_conf = out, conf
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
        if conf is not None:
            cov = PoseWithCovarianceStamped(header=cv.header(t, self.p.base_minus_frame_id))
            cov.pose.pose = cv.matrix_to_pose(est.T_bminus_bplus)
            cov.pose.covariance = [float(x) for x in conf.covariance.reshape(36)]
            self.pub_cov.publish(cov)
        self.pub_pose.publish(cv.pose_stamped(t, self.camera_frame(), out.T_c_tip))

    def camera_frame(self) -> str:
        """The left camera_info's frame id (the configured one before any camera_info)."""
        info = self.info.get("left")
        if info is not None and info.frame_id:
            return info.frame_id
        return self.cam.frame_id("left") if self.cam is not None else ""

    # ------------------------------------------------------------------ diagnostics
    def _diagnostics(self) -> None:
        elapsed = 0.0 if self.t_first is None else now_s(self) - self.t_first
        rate = self.frames / elapsed if elapsed > 0 else 0.0
        out, conf = self.last_out, self.last_conf
        lost = True if out is None else bool(out.lost)
        problems = ([self.tool_error] if self.tool_error else []) + list(
            self.camera_mismatch.values()
        )
        if self.frozen_problem:
            problems.append(self.frozen_problem)
        level = (
            DiagnosticStatus.ERROR
            if problems
            else DiagnosticStatus.WARN
            if lost
            else DiagnosticStatus.OK
        )
        st = DiagnosticStatus(
            level=level,
            name=NODE_NAME,
            message="; ".join(problems) if problems else _status(out),
            hardware_id=self.kin.name,
        )
        nan = float("nan")
        st.values = [
            KeyValue(key="rate_hz", value=f"{rate:.2f}"),
            KeyValue(key="frames", value=str(self.frames)),
            # pairs the node formed but did not process (a slow step or missing readings); frames
            # the image queue (depth 1) replaced before the node saw them are not counted here
            KeyValue(key="frames_dropped", value=str(self.pairs_received - self.processed)),
            KeyValue(key="features", value=str(0 if out is None else out.n_features)),
            KeyValue(key="confidence", value=f"{0.0 if out is None else out.confidence:.3f}"),
            KeyValue(key="lost", value=str(lost)),
            # the lumped-bound check of the estimate (<= 1: some reading error within the
            # configured bounds explains it; above, it is not published)
            KeyValue(
                key="lumped_bound_violation",
                value=f"{nan if out is None else out.bound_violation:.3f}",
            ),
            KeyValue(key="converged", value=str(conf is not None and conf.converged)),
            KeyValue(
                key="position_std_m", value=f"{nan if conf is None else conf.position_std_m:.6f}"
            ),
            KeyValue(
                key="rotation_std_rad",
                value=f"{nan if conf is None else conf.rotation_std_rad:.6f}",
            ),
            KeyValue(key="camera_model", value="none" if self.cam is None else describe(self.cam)),
            KeyValue(key="camera_frame", value=self.camera_frame()),
            KeyValue(key="stereo_skew_s", value=f"{self.sync.last_skew_s:.4f}"),
            # re-initialisation searches started, and those whose candidate replaced the particles
            KeyValue(
                key="reinit_attempts", value=str(getattr(self.tracker, "reinit_attempts", 0))
            ),
            KeyValue(key="reinits", value=str(getattr(self.tracker, "reinits", 0))),
            KeyValue(key="hand_eye", value=self.registration_summary),
        ]
        drift = None if self.tracker is None else self.tracker.drift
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
