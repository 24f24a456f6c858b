"""rcm_controller: the chosen controller behind the safety supervisor, streaming servo_jv or servo_jp.

Inputs: measured_js, jaw/measured_js, the tracker's lumped error, in-view corrections and
covariance, a goal PoseStamped in the camera frame and a jaw goal, the console's operating_state,
error and tool_type. Each step is one ``ControlSupervisor.step``: with ``mode: event`` on every
measured_js (the timer is a watchdog that steps when measured_js stops, so stale inputs give a
zero command), with ``mode: timer`` at ``rate_hz``. The core gates (rcm_control.supervisor) decide
whether the arm may move (ArmStateGate: ENABLED, homed, not busy, no error, the configured tool,
no ``disc_*`` names) and whether a reached goal is reported (ConfidenceGate: the tracker's
covariance); the node only feeds them and reports. ``output: servo_jp`` publishes positions
integrated from the command with the velocity set (rcm_control.servo_bridge, resynced to
setpoint_js), as the dVRK console takes them; ``servo_jv`` publishes the velocities. With
``enable_on_start`` it sends ``enable`` and ``home`` on state_command once the console listens, as
dVRK Python clients do, and waits.
"""

from __future__ import annotations

import dataclasses
import time
from collections import deque
from dataclasses import dataclass
from typing import Any

import numpy as np
from crtk_msgs.msg import OperatingState, StringStamped
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped, PoseWithCovarianceStamped, TransformStamped
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool, Float64MultiArray, String

from rcm_control.camera import load_hand_eye
from rcm_control.config import param
from rcm_control.controllers import (
    CONTROLLER_NAMES,
    ControllerConfig,
    goal_in_camera,
    make_controller,
)
from rcm_control.exceptions import ConfigError, InputError
from rcm_control.lumped_error import LumpedEstimate
from rcm_control.nodes import conversions as cv
from rcm_control.nodes.common import KinematicsParams, now_s, report_dropped, run
from rcm_control.nodes.params import declare_config, shipped_defaults
from rcm_control.nodes.servo_jv_bridge_node import servo_jp_output
from rcm_control.plausibility import PlausibilityConfig, PlausibilityGate
from rcm_control.rate_limit import RateLimiter
from rcm_control.safety import SafetyLimits
from rcm_control.supervisor import (
    ArmStateGate,
    ConfidenceConfig,
    ConfidenceGate,
    ControlSupervisor,
    Status,
    SupervisedCommand,
    SupervisorConfig,
)

NODE_NAME = "rcm_controller"
#: Step modes and command outputs of the node.
MODES = ("event", "timer")
OUTPUTS = ("servo_jv", "servo_jp")
#: Steps whose wall time the diagnostics summarise (p50, p99).
STEP_TIMES_KEPT = 1000


@dataclass(frozen=True)
class ControllerNodeParams:
    """Rate, controller choice, frames and topics of the controller node."""

    camera_config: str = param("config file with the calibrated hand-eye")
    controllers_config: str = param("config file with the controllers' settings")
    controller: str = param(f"controller: one of {CONTROLLER_NAMES}")
    rate_hz: float = param("control rate [Hz]", 1.0, 2000.0)
    gain_per_s: float = param("error decay rate [1/s]", 0.01, 100.0)
    camera_frame_id: str = param("frame id goals must be expressed in")
    measured_js_topic: str = param("in: measured_js")
    jaw_measured_js_topic: str = param("in: jaw/measured_js")
    lumped_error_topic: str = param("in: tracker lumped error (TransformStamped)")
    in_view_correction_topic: str = param("in: tracker in-view corrections (JointState)")
    goal_topic: str = param("in: goal PoseStamped in the camera frame")
    jaw_goal_topic: str = param("in: jaw goal JointState [rad]")
    tool_type_topic: str = param("in: the console's tool name (std_msgs/String, latched)")
    servo_jv_topic: str = param("out: joint velocity command")
    jaw_servo_jp_topic: str = param("out: jaw position command")
    status_topic: str = param("out: status string")
    goal_reached_topic: str = param("out: goal reached flag")
    error_topic: str = param("out: estimated goal error [m, rad]")
    diagnostics_topic: str = param("out: diagnostics")
    diagnostics_period_s: float = param("diagnostics period [s]", 0.01, 60.0)
    status_period_s: float = param(
        "status/goal_reached/error period, and on change [s]", 0.0, 10.0
    )
    operating_state_topic: str = param("in: the console's operating_state (crtk_msgs)")
    arm_error_topic: str = param("in: the console's error messages (std_msgs/String)")
    state_command_topic: str = param("out: state_command (crtk_msgs/StringStamped)")
    require_operating_state: bool = param("no motion before an operating_state arrives")
    enable_on_start: bool = param("send enable and home on state_command at start-up")
    enable_timeout_s: float = param("report a failed enable/home after this [s]", 0.1, 600.0)
    mode: str = param(f"when to step: one of {MODES}")
    watchdog_timeout_s: float = param(
        "event mode: the timer steps when no measured_js came for this long [s]", 1e-3, 10.0
    )
    output: str = param(f"command output: one of {OUTPUTS}")
    servo_jp_topic: str = param("out (output servo_jp): position + velocity command")
    setpoint_js_topic: str = param("in (output servo_jp): the console's setpoint_js")
    covariance_topic: str = param("in: the tracker's lumped error covariance")

    def __post_init__(self) -> None:
        for key, value, allowed in (("mode", self.mode, MODES), ("output", self.output, OUTPUTS)):
            if value not in allowed:
                raise ConfigError(f"{NODE_NAME}.{key}", value, f"must be one of {allowed}")
        if self.controller not in CONTROLLER_NAMES:
            raise ConfigError(
                f"{NODE_NAME}.controller", self.controller, f"must be one of {CONTROLLER_NAMES}"
            )
        if self.gain_per_s / self.rate_hz > 1.0:
            raise ConfigError(
                f"{NODE_NAME}.gain_per_s",
                self.gain_per_s,
                f"gain_per_s / rate_hz must be <= 1 (rate_hz={self.rate_hz})",
            )


class ControllerNode(Node):
    """Parameters -> config, messages -> arrays, one supervisor step per tick, command out."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(NODE_NAME, **kwargs)
        defaults = shipped_defaults("controller_node", NODE_NAME)
        self.kin = declare_config(self, KinematicsParams, defaults).build()
        p = self.p = declare_config(self, ControllerNodeParams, defaults)
        sup_cfg = declare_config(self, SupervisorConfig, defaults)
        self.dt = 1.0 / p.rate_hz
        _, T_c_bminus = load_hand_eye(p.camera_config)
        cfg = ControllerConfig.from_yaml(p.controllers_config)
        cfg = dataclasses.replace(cfg, alpha=p.gain_per_s * self.dt)
        ctrl = make_controller(p.controller, self.kin, cfg, T_c_bminus)
        self.arm = ArmStateGate(p.require_operating_state)
        self.confidence = ConfidenceGate(declare_config(self, ConfidenceConfig, defaults))
        limits = SafetyLimits.from_yaml(self.kin, p.controllers_config)
        prismatic = np.arange(self.kin.n) == self.kin.insertion_index
        self.plausibility = PlausibilityGate(
            declare_config(self, PlausibilityConfig, defaults), prismatic
        )
        self.sup = ControlSupervisor(
            self.kin,
            ctrl,
            limits,
            sup_cfg,
            T_c_bminus,
            self.arm,
            self.confidence,
            self.plausibility,
        )
        self.known_frames = {p.camera_frame_id: np.eye(4)}
        self.jaw_goal: float | None = None
        self.jaw_correction = 0.0
        self.in_view_correction = None
        self.last: SupervisedCommand | None = None
        self.decode_js = cv.JointPositionDecoder(self.kin, "measured_js")
        self.event = p.mode == "event"
        self._last_step_s = -np.inf
        self.step_us: deque[float] = deque(maxlen=STEP_TIMES_KEPT)
        self.servo_jp = None
        if p.output == "servo_jp":
            self.servo_jp = servo_jp_output(self, self.kin, p.setpoint_js_topic, p.servo_jp_topic)
            self.pub_jv = None
        else:
            self.pub_jv = self.create_publisher(JointState, p.servo_jv_topic, 10)
        self.jv_msg = cv.JointCommandMessage(self.kin.joint_names)
        self.pub_jaw = self.create_publisher(JointState, p.jaw_servo_jp_topic, 10)
        self.pub_status = self.create_publisher(String, p.status_topic, 10)
        self.pub_reached = self.create_publisher(Bool, p.goal_reached_topic, 10)
        self.pub_error = self.create_publisher(Float64MultiArray, p.error_topic, 10)
        self.pub_diag = self.create_publisher(DiagnosticArray, p.diagnostics_topic, 10)
        # event mode: depth 1, a late step answers the newest reading, not a backlog (as the dVRK's
        # own subscribers); timer mode keeps 10
        self.create_subscription(
            JointState, p.measured_js_topic, self._on_js, 1 if self.event else 10
        )
        self.create_subscription(TransformStamped, p.lumped_error_topic, self._on_lumped, 10)
        self.create_subscription(JointState, p.in_view_correction_topic, self._on_correction, 10)
        self.create_subscription(
            PoseWithCovarianceStamped, p.covariance_topic, self._on_covariance, 10
        )
        self.create_subscription(PoseStamped, p.goal_topic, self._on_goal, 10)
        self.create_subscription(JointState, p.jaw_goal_topic, self._on_jaw_goal, 10)
        # jaw goals ramp at the jaw's velocity limit from its reading (the console does not
        # interpolate jaw/servo_jp; a step can trip its tracking-error fault)
        self.jaw_limiter = RateLimiter.for_jaw(self.kin) if self.kin.jaw is not None else None
        self.jaw_commanding = False
        self.create_subscription(JointState, p.jaw_measured_js_topic, self._on_jaw_js, 10)
        # the console's tool name: the core gate refuses motion on a mismatch
        self.tool = str(self.get_parameter("tool").value)
        latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.create_subscription(String, p.tool_type_topic, self._on_tool_type, latched)
        self.create_subscription(
            OperatingState, p.operating_state_topic, self._on_operating_state, latched
        )
        self.create_subscription(String, p.arm_error_topic, self._on_arm_error, latched)
        self.pub_state_cmd = self.create_publisher(StringStamped, p.state_command_topic, 10)
        self._enable_sent_at: float | None = None
        self._enable_reported = False
        if p.enable_on_start:
            self._enable_timer = self.create_timer(0.1, self._enable_and_home)
        # timer mode: the control rate; event mode: the watchdog, checked twice per timeout
        self.create_timer(p.watchdog_timeout_s / 2.0 if self.event else self.dt, self._tick)
        self.create_timer(p.diagnostics_period_s, self._diagnostics)
        self.ticks = 0
        self.last_status: Status | None = None
        self.status_every = max(1, round(p.status_period_s * p.rate_hz))

    # inputs -------------------------------------------------------------------
    def _on_js(self, msg: JointState) -> None:
        names = tuple(msg.name)
        if self.arm.on_joint_names(names):  # False for the pre-engage disc_* names
            try:
                stamp = msg.header.stamp
                self.sup.on_joints(self.decode_js(msg, names), stamp.sec + stamp.nanosec * 1e-9)
            except InputError as err:
                report_dropped(self, "measured_js", err)
        if self.event:
            self._step(now_s(self))

    def _on_covariance(self, msg: PoseWithCovarianceStamped) -> None:
        try:
            self.confidence.on_covariance(
                cv.covariance_from_msg(msg), cv.stamp_to_s(msg.header.stamp)
            )
        except InputError as err:
            report_dropped(self, "lumped_error_covariance", err)

    def _on_correction(self, msg: JointState) -> None:
        try:
            self.in_view_correction, self.jaw_correction = cv.corrections_from_msg(msg, self.kin)
        except InputError as err:
            report_dropped(self, "in_view_correction", err)

    def _on_lumped(self, msg: TransformStamped) -> None:
        try:
            if self.in_view_correction is None:
                raise InputError("lumped error before any in-view correction")
            est = LumpedEstimate(
                cv.transform_to_matrix(msg, "lumped_error"),
                self.in_view_correction,
                self.jaw_correction,
            )
            self.sup.on_estimate(est, cv.stamp_to_s(msg.header.stamp))
        except InputError as err:
            report_dropped(self, "lumped_error", err)

    def _on_goal(self, msg: PoseStamped) -> None:
        try:
            T = goal_in_camera(
                cv.pose_to_matrix(msg.pose, "goal"), msg.header.frame_id, self.known_frames
            )
            self.sup.set_goal(T)
            self.get_logger().info(f"new goal at {T[:3, 3].round(4).tolist()} m")
        except InputError as err:
            self.get_logger().error(f"goal rejected: {err}")
            self.pub_status.publish(String(data=f"goal_rejected: {err}"))

    def _on_jaw_js(self, msg: JointState) -> None:
        try:
            if self.jaw_limiter is not None and not self.jaw_commanding:
                jaw = cv.scalar_joint(msg, "jaw", what="jaw/measured_js")
                self.jaw_limiter.reset(jaw, now_s(self))  # ramps start from the reading
        except InputError as err:
            report_dropped(self, "jaw/measured_js", err)

    def _command_jaw(self, t: float, moving: bool) -> None:
        """Every tick while moving: the rate-limited jaw set point (in reading coordinates)."""
        lim = self.jaw_limiter
        if not moving or self.jaw_goal is None or lim is None or lim.value is None:
            self.jaw_commanding = False
            return
        if not self.jaw_commanding:
            lim.reset(lim.value, t)  # start the ramp now, from the last reading
        self.jaw_commanding = True
        try:
            # the arm servos its reading: command the reading that puts the true jaw at the goal;
            # at most two ticks' motion per tick, never a jump over a pause
            jaw = lim.update(self.jaw_goal - self.jaw_correction, t, 2.0 * self.dt)
            self.pub_jaw.publish(cv.joint_state(t, ["jaw"], jaw))
        except InputError as err:
            report_dropped(self, "jaw goal", err)

    def _on_operating_state(self, msg: OperatingState) -> None:
        before = self.arm.why_not_ready()
        self.arm.on_operating_state(msg.state, msg.is_homed, msg.is_busy)
        if self.arm.why_not_ready() != before:
            self.get_logger().info(
                f"arm {msg.state}, homed {msg.is_homed}, busy {msg.is_busy}: "
                + ("ready" if self.arm.why_not_ready() is None else "not ready")
            )

    def _on_arm_error(self, msg: String) -> None:
        self.arm.on_error(msg.data)
        self.get_logger().error(f"console error, stopping: {msg.data}")

    def _enable_and_home(self) -> None:
        """Start-up: enable + home once the console listens; report if the arm is not ready."""
        t = now_s(self)
        if self._enable_sent_at is None:
            if self.pub_state_cmd.get_subscription_count() == 0:
                return
            if self.arm.state is not None and self.arm.why_not_ready() is None:
                self._enable_timer.cancel()
                return
            for cmd in ("enable", "home"):
                self.pub_state_cmd.publish(StringStamped(header=cv.header(t), string=cmd))
            self._enable_sent_at = t
            self.get_logger().info("sent enable and home on state_command")
            return
        why = self.arm.why_not_ready()
        if why is None:
            self.get_logger().info(f"arm ready {t - self._enable_sent_at:.2f} s after enable+home")
            self._enable_timer.cancel()
        elif t - self._enable_sent_at > self.p.enable_timeout_s and not self._enable_reported:
            self._enable_reported = True
            self.get_logger().error(
                f"arm not ready {self.p.enable_timeout_s} s after enable+home: {why}"
            )

    def _on_jaw_goal(self, msg: JointState) -> None:
        try:
            self.jaw_goal = cv.scalar_joint(msg, "jaw", what="jaw_goal")
        except InputError as err:
            report_dropped(self, "jaw_goal", err)

    def _on_tool_type(self, msg: String) -> None:
        err = self.arm.on_tool_type(msg.data, self.tool)  # the core gate decides; we report
        if err is None:
            self.get_logger().info(f"console tool {msg.data!r} matches the configured tool")
        else:
            self.get_logger().error(f"refusing to command: {err}")

    # the step -----------------------------------------------------------------
    def _tick(self) -> None:
        """Timer: every step in timer mode; in event mode only when measured_js stopped."""
        t = now_s(self)
        if not self.event or t - self._last_step_s >= self.p.watchdog_timeout_s:
            self._step(t)

    def _step(self, t: float) -> None:
        """One supervisor step at node time ``t`` [s]; publish the command."""
        t0 = time.perf_counter()
        self._last_step_s = t
        cmd = self.sup.step(t, self.dt)
        self.last = cmd
        self.ticks += 1
        moving = cmd.status.moving
        if self.servo_jp is None:
            self.pub_jv.publish(self.jv_msg.fill(t, velocity=cmd.qdot))
        elif moving:
            self.servo_jp.send(t, cmd.qdot, self.dt)
        else:  # the console holds its last set point; restart from setpoint_js when moving again
            self.servo_jp.integrator.q_cmd = None
        self._command_jaw(t, moving)
        self.step_us.append((time.perf_counter() - t0) * 1e6)
        if cmd.status is not self.last_status or self.ticks % self.status_every == 0:
            self._publish_status(t, cmd)

    def _publish_status(self, t: float, cmd: SupervisedCommand) -> None:
        """Status, goal-reached flag and error: on change and every status period."""
        self.last_status = cmd.status
        self.pub_status.publish(String(data=f"{cmd.status.value}: {cmd.reason}"))
        self.pub_reached.publish(Bool(data=cmd.status is Status.GOAL_REACHED))
        self.pub_error.publish(Float64MultiArray(data=[cmd.error_pos_m, cmd.error_rot_rad]))

    def _diagnostics(self) -> None:
        if self.last is None:
            return
        level = DiagnosticStatus.OK if self.last.status.moving else DiagnosticStatus.WARN
        st = DiagnosticStatus(
            level=level,
            name=f"{NODE_NAME}: {self.p.controller}",
            message=f"{self.last.status.value}: {self.last.reason}",
            hardware_id=self.kin.name,
        )
        steps = np.array(self.step_us) if self.step_us else np.full(1, np.nan)
        confidence, why = self.confidence.check(now_s(self))
        st.values = [
            KeyValue(key="ticks", value=str(self.ticks)),
            KeyValue(key="mode", value=self.p.mode),
            KeyValue(key="output", value=self.p.output),
            KeyValue(key="arm_state", value=str(self.arm.state)),
            KeyValue(key="arm_ready", value=str(self.arm.why_not_ready() or "yes")),
            KeyValue(key="error_pos_m", value=f"{self.last.error_pos_m:.6f}"),
            KeyValue(key="error_rot_rad", value=f"{self.last.error_rot_rad:.6f}"),
            KeyValue(key="tracker_confidence", value=f"{confidence.value}: {why}"),
            KeyValue(key="tracker_pos_std_m", value=f"{self.confidence.pos_std_m:.6f}"),
            KeyValue(key="tracker_rot_std_rad", value=f"{self.confidence.rot_std_rad:.6f}"),
            KeyValue(key="step_us_p50", value=f"{np.percentile(steps, 50):.1f}"),
            KeyValue(key="step_us_p99", value=f"{np.percentile(steps, 99):.1f}"),
        ]
        self.pub_diag.publish(DiagnosticArray(header=cv.header(now_s(self)), status=[st]))


def main(args: list[str] | None = None) -> int:
    return run(ControllerNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
