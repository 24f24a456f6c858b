"""mock_psm: stands in for the dVRK arm and its stereo endoscope (core: mock_psm, render_worker).

Subscribes servo_jv (the bridge topic), servo_jp (position, optional velocity feed-forward),
jaw/servo_jp and state_command (crtk_msgs/StringStamped); publishes measured_js (the erroneous
readings; optionally the pre-engage names until homed), setpoint_js (one publish period behind,
as the console's), jaw/measured_js, measured_cp and local/measured_cp (FK of the readings, as the
dVRK does), operating_state (crtk_msgs/OperatingState), warning, error and tool_type (latched
std_msgs/String), rectified stereo images ``<rig>/{left,right}/image_rect_color`` (rgb8, optional
JPEG on ``.../compressed``) with their camera_info, and ground truth in a separate namespace. The
console's state machine is rcm_control.mock_psm.MockConsole: servo commands move the arm only
when ENABLED and homed.

The images are rendered in a separate process (rcm_control.render_worker) from the state of one
physics step and stamped with that step's time, the stamp of the measured_js that reports it:
rendering never delays the arm's topics. ``render_process: false`` renders in this process
instead (the camera timer's own callback group and thread), for comparison.
"""

from __future__ import annotations

import array
from dataclasses import dataclass
from typing import Any

import numpy as np
from crtk_msgs.msg import OperatingState, StringStamped
from geometry_msgs.msg import PoseStamped
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile
from sensor_msgs.msg import CameraInfo, CompressedImage, Image, JointState
from std_msgs.msg import Bool, String

from rcm_control.camera import StereoCamera, load_hand_eye
from rcm_control.config import param
from rcm_control.exceptions import InputError
from rcm_control.linalg import matrix_to_quat
from rcm_control.mock_psm import ConsoleConfig, MockConsole, MockPsm, MockPsmConfig
from rcm_control.nodes import conversions as cv
from rcm_control.nodes.common import KinematicsParams, now_s, report_dropped, run
from rcm_control.nodes.params import declare_config, shipped_defaults
from rcm_control.render_worker import (
    JPEG_FORMAT_RGB8,
    Frame,
    RenderJob,
    RenderWorker,
    RenderWorkerError,
)

NODE_NAME = "mock_psm"


@dataclass(frozen=True)
class MockPsmNodeParams:
    """Rates and topics of the mock PSM node."""

    camera_config: str = param("config file with cameras, hand-eye and renderer look")
    seed: int = param("renderer noise seed [-]", 0, 2**31 - 1)
    joint_rate_hz: float = param("joint state rate [Hz]", 1.0, 1000.0)
    camera_rate_hz: float = param("stereo image rate [Hz] (0 = no camera)", 0.0, 120.0)
    render_process: bool = param("render in a separate process (false: in this one)")
    render_wait_s: float = param("longest wait of the camera timer for a frame [s]", 0.0, 1.0)
    publish_compressed: bool = param("also publish JPEG on <image topic>/compressed")
    jpeg_quality: int = param("JPEG quality of the compressed images [-]", 1, 100)
    measured_js_topic: str = param("out: measured_js")
    setpoint_js_topic: str = param("out: setpoint_js")
    jaw_measured_js_topic: str = param("out: jaw/measured_js")
    measured_cp_topic: str = param("out: measured_cp")
    local_measured_cp_topic: str = param("out: local/measured_cp")
    servo_jv_topic: str = param("in: servo_jv")
    servo_jp_topic: str = param("in: servo_jp")
    jaw_servo_jp_topic: str = param("in: jaw/servo_jp")
    command_queue_depth: int = param("queue depth of the command subscriptions [-]", 1, 100)
    state_command_topic: str = param("in: state_command (crtk_msgs/StringStamped)")
    operating_state_topic: str = param("out: operating_state (crtk_msgs/OperatingState, latched)")
    warning_topic: str = param("out: console warnings (std_msgs/String, latched)")
    error_topic: str = param("out: console errors (std_msgs/String, latched)")
    tool_type_topic: str = param("out: tool_type (std_msgs/String, latched)")
    arm_name: str = param("the arm's name in console messages")
    setpoint_lag: bool = param("setpoint_js one publish period behind, as the console's")
    base_frame_id: str = param("frame id of measured_cp")
    local_frame_id: str = param("frame id of local/measured_cp")
    stereo_rig: str = param("namespace of the stereo camera topics")
    stereo_image: str = param("image topic name under <rig>/<eye>/")
    ground_truth_js_topic: str = param("out: true joints (evaluation only)")
    ground_truth_tool_pose_topic: str = param(
        "out: true tool pose in the camera (evaluation only)"
    )
    ground_truth_jaw_tip_topic: str = param("out: true jaw tip in the camera (evaluation only)")
    tool_visible_topic: str = param("in: false hides the tool from the camera (tests, faults)")


class MockPsmNode(Node):
    """One simulated arm: a physics timer at joint_rate_hz and a camera timer at camera_rate_hz."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(NODE_NAME, **kwargs)
        defaults = shipped_defaults("mock_psm", NODE_NAME)
        self.kin_params = declare_config(self, KinematicsParams, defaults)
        kin = self.kin = self.kin_params.build()
        p = self.p = declare_config(self, MockPsmNodeParams, defaults)
        T_c_b_true, _ = load_hand_eye(p.camera_config)
        self.arm = MockPsm(kin, declare_config(self, MockPsmConfig, defaults), T_c_b_true)
        self.console = MockConsole(
            self.arm, declare_config(self, ConsoleConfig, defaults), p.arm_name
        )
        self.names = list(kin.joint_names)
        pub = self._publisher
        self.pub_js = pub(JointState, p.measured_js_topic, 10)
        self.pub_sp = pub(JointState, p.setpoint_js_topic, 10)
        self.pub_jaw = pub(JointState, p.jaw_measured_js_topic, 10)
        self.pub_cp = pub(PoseStamped, p.measured_cp_topic, 10)
        self.pub_local_cp = pub(PoseStamped, p.local_measured_cp_topic, 10)
        self.pub_gt_js = pub(JointState, p.ground_truth_js_topic, 10)
        self.pub_gt_tip = pub(PoseStamped, p.ground_truth_tool_pose_topic, 10)
        self.pub_gt_jaw = pub(PoseStamped, p.ground_truth_jaw_tip_topic, 10)
        latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.pub_state = pub(OperatingState, p.operating_state_topic, latched)
        self.pub_console = {
            "warning": pub(String, p.warning_topic, latched),
            "error": pub(String, p.error_topic, latched),
        }
        pub(String, p.tool_type_topic, latched).publish(
            String(data=self.console.cfg.console_tool_type)
        )
        self._setpoint = self.arm.q_read.copy()
        self.cam = StereoCamera.from_config(p.camera_config)
        rig = p.stereo_rig.rstrip("/")
        self.frame_ids = {e: f"{rig}/{e}_frame" for e in ("left", "right")}
        self.out_cp, self.out_local_cp = PoseOut(p.base_frame_id), PoseOut(p.local_frame_id)
        self.out_gt_tip, self.out_gt_jaw = (
            PoseOut(self.frame_ids["left"]),
            PoseOut(self.frame_ids["left"]),
        )
        # (time, true joints, true jaw) of the last physics step: what the camera shows
        self._shown = (now_s(self), self.arm.q_true, self.arm.jaw_true)
        # physics and commands in one group, the camera in another: with the two-thread executor
        # of main() the camera's wait for its render process (or, with render_process false, the
        # render itself) never blocks the physics timer's thread
        arm_group, camera_group = (
            MutuallyExclusiveCallbackGroup(),
            MutuallyExclusiveCallbackGroup(),
        )
        depth = p.command_queue_depth
        for topic, callback in (
            (p.servo_jv_topic, self._on_servo_jv),
            (p.servo_jp_topic, self._on_servo_jp),
            (p.jaw_servo_jp_topic, self._on_jaw),
        ):
            self._subscription(JointState, topic, callback, depth, callback_group=arm_group)
        self._subscription(
            StringStamped,
            p.state_command_topic,
            self._on_state_command,
            10,
            callback_group=arm_group,
        )
        #: False while the tool is out of the camera's view (tool_visible_topic)
        self.tool_visible = True
        self._subscription(
            Bool, p.tool_visible_topic, self._on_tool_visible, 10, callback_group=camera_group
        )
        self.t_last = now_s(self)
        self.create_timer(1.0 / p.joint_rate_hz, self._physics, callback_group=arm_group)
        self.worker: RenderWorker | None = None
        self.renderer: Any = None
        if p.camera_rate_hz > 0.0:
            self._start_camera(rig, camera_group)

    def _start_camera(self, rig: str, group: MutuallyExclusiveCallbackGroup) -> None:
        p, cam, pub = self.p, self.cam, self._publisher
        eyes = ("left", "right")
        image = {e: f"{rig}/{e}/{p.stereo_image}" for e in eyes}
        self.pub_img = {e: pub(Image, image[e], 2) for e in eyes}
        self.pub_info = {e: pub(CameraInfo, f"{rig}/{e}/camera_info", 2) for e in eyes}
        self.pub_jpeg = (
            {e: pub(CompressedImage, f"{image[e]}/compressed", 2) for e in eyes}
            if p.publish_compressed
            else {}
        )
        # rectified images: K = P[:, :3] of each eye, no distortion, R = I
        self.info = {
            e: cv.camera_info(
                0.0, self.frame_ids[e], cam.width, cam.height, cam.P(e)[:, :3], cam.P(e)
            )
            for e in eyes
        }
        job = RenderJob(
            arm=self.kin_params.arm,
            tool=self.kin_params.tool,
            camera_config=p.camera_config,
            seed=p.seed,
            width=cam.width,
            height=cam.height,
            jpeg_quality=p.jpeg_quality if p.publish_compressed else 0,
        )
        if p.render_process:
            self.worker = RenderWorker(job)
        else:
            from rcm_control.tracking.render import RenderConfig, StereoRenderer

            self.renderer = StereoRenderer(self.kin, cam, RenderConfig.from_yaml(p.camera_config))
            self.rng = np.random.default_rng(p.seed)
            self.jpeg_quality = job.jpeg_quality
        self.camera_timer = self.create_timer(
            1.0 / p.camera_rate_hz, self._camera, callback_group=group
        )

    # Without the default QoS-event handlers (incompatible QoS / type warnings): each is a
    # waitable the executor adds to every wait set, two per publisher and subscription, and the
    # 100 Hz physics loop paid for them at each wake-up.
    def _publisher(self, cls: Any, topic: str, qos: Any) -> Any:
        return self.create_publisher(
            cls, topic, qos, event_callbacks=PublisherEventCallbacks(use_default_callbacks=False)
        )

    def _subscription(self, cls: Any, topic: str, callback: Any, qos: Any, **kw: Any) -> Any:
        events = SubscriptionEventCallbacks(use_default_callbacks=False)
        return self.create_subscription(cls, topic, callback, qos, event_callbacks=events, **kw)

    def _on_tool_visible(self, msg: Bool) -> None:
        if bool(msg.data) != self.tool_visible:
            self.get_logger().warning(f"tool {'back in' if msg.data else 'out of'} the view")
        self.tool_visible = bool(msg.data)

    # commands -----------------------------------------------------------------
    # The send time orders servo_jv against servo_jp (see rcm_control.mock_psm): the DDS source
    # timestamp, present for unstamped messages too; the header stamp is not used, a zero stamp
    # is what CRTK clients send.
    def _on_servo_jv(self, msg: JointState, info: dict[str, int]) -> None:
        try:
            sent = cv.source_time_s(info)
            self._say(self.console.servo_jv(cv.joint_velocities(msg, self.kin), now_s(self), sent))
        except InputError as err:
            report_dropped(self, "servo_jv", err)

    def _on_servo_jp(self, msg: JointState, info: dict[str, int]) -> None:
        try:
            sent = cv.source_time_s(info)
            self._say(self.console.servo_jp(cv.joint_positions(msg, self.kin, "servo_jp"), sent))
        except InputError as err:
            report_dropped(self, "servo_jp", err)

    def _on_jaw(self, msg: JointState) -> None:
        try:
            self._say(self.console.jaw_servo_jp(cv.scalar_joint(msg, "jaw", what="jaw/servo_jp")))
        except InputError as err:
            report_dropped(self, "jaw/servo_jp", err)

    def _on_state_command(self, msg: StringStamped) -> None:
        self.console.changed = True  # the console answers every state command with its state
        self._say(self.console.command(msg.string, now_s(self)))

    def _say(self, messages: list[tuple[str, str]]) -> None:
        for level, text in messages:
            self.pub_console[level].publish(String(data=text))
            if level == "error":  # one severity per call site (rclpy's logger)
                self.get_logger().error(text)
            else:
                self.get_logger().warning(text)
        self._publish_state()

    def _publish_state(self) -> None:
        c = self.console
        if not c.changed:
            return
        c.changed = False
        msg = OperatingState(state=c.state, is_homed=c.is_homed, is_busy=c.is_busy)
        msg.header = cv.header(now_s(self))
        self.pub_state.publish(msg)

    # timers -------------------------------------------------------------------
    def _physics(self) -> None:
        t = now_s(self)
        dt = t - self.t_last
        if dt <= 0.0:
            return
        self.t_last = t
        arm = self.arm
        self.console.step(t, dt)
        self._shown = (t, arm.q_true, arm.jaw_true)  # one assignment: the camera thread reads it
        self._publish_state()
        names, position, velocity = self.console.joint_state()
        self.pub_js.publish(cv.joint_state(t, names, position, velocity))
        # the console's setpoint_js lags the command by up to one publish period
        if not self.p.setpoint_lag:
            self._setpoint = position
        lagged = self._setpoint if len(self._setpoint) == len(names) else position
        self.pub_sp.publish(cv.joint_state(t, names, lagged))
        self._setpoint = np.array(position, copy=True)
        self.pub_jaw.publish(cv.joint_state(t, ["jaw"], [arm.jaw_read]))
        stamp = cv.s_to_stamp(t)
        T_base_tip = arm.T_base_tip_read()
        self.pub_cp.publish(self.out_cp.fill(stamp, T_base_tip))
        self.pub_local_cp.publish(self.out_local_cp.fill(stamp, T_base_tip))
        self.pub_gt_js.publish(
            cv.joint_state(t, [*self.names, "jaw"], [*arm.q_true, arm.jaw_true])
        )
        self.pub_gt_tip.publish(self.out_gt_tip.fill(stamp, arm.T_c_tip_true()))
        if self.kin.jaw is not None:
            self.pub_gt_jaw.publish(self.out_gt_jaw.fill(stamp, arm.T_c_jaw_tip_true()))

    def _camera(self) -> None:
        """Publish the last finished frame, then ask for the newest pose (one frame in flight)."""
        t, q_true, jaw_true = self._shown
        T_c_b = self.arm.T_c_b_true
        w = self.worker
        if w is None:
            self._render_here(t, q_true, jaw_true, T_c_b)
            return
        try:
            if w.busy or not w.ready:
                self._publish_frame(w.poll(0.0))
            if w.submit(t, q_true, jaw_true, T_c_b, self.tool_visible):
                self._publish_frame(w.poll(self.p.render_wait_s))
        except RenderWorkerError as err:
            self.get_logger().error(f"camera stopped: {err}")
            self.camera_timer.cancel()
            return
        if w.last_error:
            report_dropped(self, "stereo frame", InputError(w.last_error))
            w.last_error = ""

    def _render_here(self, t: float, q_true: Any, jaw_true: float, T_c_b: Any) -> None:
        from rcm_control.bag.images import encode_jpeg

        left, right = self.renderer.render(
            q_true, jaw_true, T_c_b, self.rng, tool_visible=self.tool_visible
        )
        jpeg = None
        if self.jpeg_quality:
            jpeg = (encode_jpeg(left, self.jpeg_quality), encode_jpeg(right, self.jpeg_quality))
        self._publish_frame(Frame(t, left[:, :, ::-1], right[:, :, ::-1], jpeg, 0.0))

    def _publish_frame(self, frame: Frame | None) -> None:
        """Images and camera_info stamped with the time of the pose the frame shows."""
        if frame is None:
            return
        stamp = cv.s_to_stamp(frame.t)
        for k, (eye, img) in enumerate((("left", frame.left), ("right", frame.right))):
            frame_id = self.frame_ids[eye]
            self.pub_img[eye].publish(rgb8_image(stamp, frame_id, img))
            if frame.jpeg is not None and self.pub_jpeg:
                msg = CompressedImage(format=JPEG_FORMAT_RGB8)
                msg.header.stamp, msg.header.frame_id = stamp, frame_id
                msg.data = array.array("B", frame.jpeg[k])
                self.pub_jpeg[eye].publish(msg)
            info = self.info[eye]
            info.header.stamp = stamp
            self.pub_info[eye].publish(info)

    def close(self) -> None:
        """Stop the render process (called by ``run`` on shutdown and by ``destroy_node``)."""
        if self.worker is not None:
            self.worker.close()
            self.worker = None

    def destroy_node(self) -> None:
        self.close()
        super().destroy_node()


class PoseOut:
    """One prebuilt PoseStamped of a 100 Hz stream, filled in place; publish before the next fill.

    The poses are the mock's own FK, valid transforms by construction: no per-message check.
    """

    def __init__(self, frame_id: str) -> None:
        self.msg = PoseStamped()
        self.msg.header.frame_id = frame_id

    def fill(self, stamp: Any, T: Any) -> PoseStamped:
        m = self.msg
        m.header.stamp = stamp
        p, o = m.pose.position, m.pose.orientation
        p.x, p.y, p.z = float(T[0, 3]), float(T[1, 3]), float(T[2, 3])
        o.x, o.y, o.z, o.w = matrix_to_quat(T[:3, :3])
        return m


def rgb8_image(stamp: Any, frame_id: str, img: Any) -> Image:
    """(H, W, 3) RGB uint8 -> sensor_msgs/Image rgb8 (one copy of the pixels)."""
    msg = Image(height=img.shape[0], width=img.shape[1], encoding="rgb8", step=img.shape[1] * 3)
    msg.header.stamp, msg.header.frame_id = stamp, frame_id
    data = array.array("B")
    data.frombytes(np.ascontiguousarray(img).reshape(-1).data)
    msg.data = data
    return msg


def main(args: list[str] | None = None) -> int:
    return run(MockPsmNode, args, threads=2)


if __name__ == "__main__":
    raise SystemExit(main())
