"""mock_psm: stands in for the dVRK arm and its stereo endoscope (core: mock_psm, tracking.render).

Subscribes servo_jv (the bridge topic), servo_jp (position, optional velocity feed-forward),
jaw/servo_jp and state_command (crtk_msgs/StringStamped); publishes measured_js (the erroneous
readings), setpoint_js (one publish period behind, as the console's), jaw/measured_js,
measured_cp and local/measured_cp (FK of the readings, as the dVRK does), operating_state
(crtk_msgs/OperatingState), warning, error and tool_type (latched std_msgs/String), stereo images
and camera_info, and ground truth in a separate namespace. The console's state machine is
rcm_control.mock_psm.MockConsole: servo commands move the arm only when ENABLED and homed.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from crtk_msgs.msg import OperatingState, StringStamped
from geometry_msgs.msg import PoseStamped
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile
from sensor_msgs.msg import CameraInfo, Image, JointState
from std_msgs.msg import String

from rcm_control.camera import StereoCamera, load_hand_eye
from rcm_control.config import param
from rcm_control.exceptions import InputError
from rcm_control.mock_psm import ConsoleConfig, MockConsole, MockPsm, MockPsmConfig
from rcm_control.nodes import conversions as cv
from rcm_control.nodes.common import KinematicsParams, now_s, report_dropped, run
from rcm_control.nodes.params import declare_config, shipped_defaults
from rcm_control.tracking.render import RenderConfig, StereoRenderer

NODE_NAME = "mock_psm"


@dataclass(frozen=True)
class MockPsmNodeParams:
    """Rates and topics of the mock PSM node."""

    camera_config: str = param("config file with cameras, hand-eye and renderer look")
    seed: int = param("renderer noise seed [-]", 0, 2**31 - 1)
    joint_rate_hz: float = param("joint state rate [Hz]", 1.0, 1000.0)
    camera_rate_hz: float = param("stereo image rate [Hz] (0 = no camera)", 0.0, 120.0)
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
    ground_truth_js_topic: str = param("out: true joints (evaluation only)")
    ground_truth_tool_pose_topic: str = param(
        "out: true tool pose in the camera (evaluation only)"
    )
    ground_truth_jaw_tip_topic: str = param("out: true jaw tip in the camera (evaluation only)")


class MockPsmNode(Node):
    """One simulated arm: a physics timer at joint_rate_hz and a camera timer at camera_rate_hz."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(NODE_NAME, **kwargs)
        defaults = shipped_defaults("mock_psm", NODE_NAME)
        kin = self.kin = declare_config(self, KinematicsParams, defaults).build()
        p = self.p = declare_config(self, MockPsmNodeParams, defaults)
        T_c_b_true, _ = load_hand_eye(p.camera_config)
        self.arm = MockPsm(kin, declare_config(self, MockPsmConfig, defaults), T_c_b_true)
        self.console = MockConsole(
            self.arm, declare_config(self, ConsoleConfig, defaults), p.arm_name
        )
        self.rng = np.random.default_rng(p.seed)
        self.names = list(kin.joint_names)
        pub = self.create_publisher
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
        # physics and commands in one group, the camera in another: with the two-thread executor
        # of main() a slow render never delays measured_js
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
            self.create_subscription(JointState, topic, callback, depth, callback_group=arm_group)
        self.create_subscription(
            StringStamped,
            p.state_command_topic,
            self._on_state_command,
            10,
            callback_group=arm_group,
        )
        self.cam = StereoCamera.from_config(p.camera_config)
        self.t_last = now_s(self)
        self.create_timer(1.0 / p.joint_rate_hz, self._physics, callback_group=arm_group)
        if p.camera_rate_hz > 0.0:
            self.renderer = StereoRenderer(kin, self.cam, RenderConfig.from_yaml(p.camera_config))
            rig = p.stereo_rig.rstrip("/")
            self.pub_img = {e: pub(Image, f"{rig}/{e}/image_raw", 2) for e in ("left", "right")}
            self.pub_info = {
                e: pub(CameraInfo, f"{rig}/{e}/camera_info", 2) for e in ("left", "right")
            }
            self.create_timer(1.0 / p.camera_rate_hz, self._camera, callback_group=camera_group)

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
        self._publish_state()
        self.pub_js.publish(cv.joint_state(t, self.names, arm.q_read, arm.last_velocity))
        # the console's setpoint_js lags the command by up to one publish period
        if not self.p.setpoint_lag:
            self._setpoint = arm.q_read
        self.pub_sp.publish(cv.joint_state(t, self.names, self._setpoint))
        self._setpoint = arm.q_read.copy()
        self.pub_jaw.publish(cv.joint_state(t, ["jaw"], [arm.jaw_read]))
        T_base_tip = arm.T_base_tip_read()
        self.pub_cp.publish(cv.pose_stamped(t, self.p.base_frame_id, T_base_tip))
        self.pub_local_cp.publish(cv.pose_stamped(t, self.p.local_frame_id, T_base_tip))
        self.pub_gt_js.publish(
            cv.joint_state(t, [*self.names, "jaw"], [*arm.q_true, arm.jaw_true])
        )
        cam_frame = self.cam.frame_id("left")
        self.pub_gt_tip.publish(cv.pose_stamped(t, cam_frame, arm.T_c_tip_true()))
        if self.kin.jaw is not None:
            self.pub_gt_jaw.publish(cv.pose_stamped(t, cam_frame, arm.T_c_jaw_tip_true()))

    def _camera(self) -> None:
        t = now_s(self)
        left, right = self.renderer.render(
            self.arm.q_true, self.arm.jaw_true, self.arm.T_c_b_true, self.rng
        )
        for eye, img in (("left", left), ("right", right)):
            frame = self.cam.frame_id(eye)
            self.pub_img[eye].publish(cv.array_to_image(t, frame, img))
            self.pub_info[eye].publish(
                cv.camera_info(
                    t,
                    frame,
                    self.cam.width,
                    self.cam.height,
                    self.cam.K,
                    self.cam.P(eye),
                    self.cam.D,
                    self.cam.R,
                )
            )


def main(args: list[str] | None = None) -> int:
    return run(MockPsmNode, args, threads=2)


if __name__ == "__main__":
    raise SystemExit(main())
