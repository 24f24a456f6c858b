"""servo_jv_bridge: integrates servo_jv into servo_jp for a real dVRK console (core: servo_bridge)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from rclpy.node import Node
from sensor_msgs.msg import JointState

from rcm_control.config import param
from rcm_control.exceptions import InputError
from rcm_control.nodes import conversions as cv
from rcm_control.nodes.common import KinematicsParams, now_s, report_dropped, run
from rcm_control.nodes.params import declare_config, shipped_defaults
from rcm_control.servo_bridge import ServoBridgeConfig, ServoJvIntegrator

NODE_NAME = "servo_jv_bridge"


@dataclass(frozen=True)
class BridgeTopics:
    """Rate and topic names of the bridge."""

    rate_hz: float = param("servo_jp publishing rate [Hz]", 1.0, 2000.0)
    servo_jv_topic: str = param("input velocity command topic")
    setpoint_js_topic: str = param("input dVRK setpoint_js topic")
    servo_jp_topic: str = param("output dVRK servo_jp topic")


class ServoJvBridgeNode(Node):
    """Subscribes servo_jv and setpoint_js, publishes servo_jp at a fixed rate."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(NODE_NAME, **kwargs)
        defaults = shipped_defaults("servo_jv_bridge", NODE_NAME)
        self.kin = declare_config(self, KinematicsParams, defaults).build()
        self.topics = declare_config(self, BridgeTopics, defaults)
        self.bridge = ServoJvIntegrator(
            self.kin, declare_config(self, ServoBridgeConfig, defaults)
        )
        self.pub = self.create_publisher(JointState, self.topics.servo_jp_topic, 10)
        self.create_subscription(JointState, self.topics.servo_jv_topic, self._on_jv, 10)
        self.create_subscription(JointState, self.topics.setpoint_js_topic, self._on_setpoint, 10)
        self.dt = 1.0 / self.topics.rate_hz
        self.create_timer(self.dt, self._tick)

    def _on_jv(self, msg: JointState) -> None:
        try:
            self.bridge.on_velocity(
                cv.joint_velocities(msg, self.kin), cv.stamp_to_s(msg.header.stamp)
            )
        except InputError as err:
            report_dropped(self, "servo_jv", err)

    def _on_setpoint(self, msg: JointState) -> None:
        try:
            self.bridge.on_setpoint(
                cv.joint_positions(msg, self.kin, "setpoint_js"), cv.stamp_to_s(msg.header.stamp)
            )
        except InputError as err:
            report_dropped(self, "setpoint_js", err)

    def _tick(self) -> None:
        t = now_s(self)
        cmd = self.bridge.tick(t, self.dt)
        if cmd.position is not None:
            self.pub.publish(cv.joint_state(t, self.kin.joint_names, cmd.position, cmd.velocity))


def main(args: list[str] | None = None) -> int:
    return run(ServoJvBridgeNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
