"""servo_jv_bridge: integrates servo_jv into servo_jp for a real dVRK console (core: servo_bridge).

:class:`ServoJpOutput` is the servo_jp side on any node: the bridge feeds it the servo_jv it
receives; a node that computes joint velocities itself (the controller) can feed it those and
publish servo_jp with velocity feed-forward directly, without a bridge process (the controller
node with ``output: servo_jp``; :func:`servo_jp_output` declares its parameters).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from rclpy.node import Node
from sensor_msgs.msg import JointState

from rcm_control.config import param
from rcm_control.exceptions import InputError
from rcm_control.kinematics import PsmKinematics
from rcm_control.nodes import conversions as cv
from rcm_control.nodes.common import KinematicsParams, now_s, report_dropped, run
from rcm_control.nodes.params import declare_config, shipped_defaults
from rcm_control.servo_bridge import (
    FloatArray,
    ServoBridgeConfig,
    ServoJpCommand,
    ServoJvIntegrator,
)

NODE_NAME = "servo_jv_bridge"


@dataclass(frozen=True)
class BridgeTopics:
    """Rate and topic names of the bridge."""

    rate_hz: float = param("servo_jp publishing rate [Hz]", 1.0, 2000.0)
    servo_jv_topic: str = param("input velocity command topic")
    setpoint_js_topic: str = param("input dVRK setpoint_js topic")
    servo_jp_topic: str = param("output dVRK servo_jp topic")


class ServoJpOutput:
    """Joint velocities in, servo_jp (position + velocity feed-forward) out, on ``node``.

    Subscribes ``setpoint_js_topic`` (the integrator starts and resyncs from it) and publishes on
    ``servo_jp_topic``. Call :meth:`on_velocity` with each new command and :meth:`publish` once per
    tick (or :meth:`send` for both).
    """

    def __init__(
        self,
        node: Node,
        kin: PsmKinematics,
        cfg: ServoBridgeConfig,
        setpoint_js_topic: str,
        servo_jp_topic: str,
    ) -> None:
        self.node, self.kin = node, kin
        self.integrator = ServoJvIntegrator(kin, cfg)
        self.pub = node.create_publisher(JointState, servo_jp_topic, 10)
        node.create_subscription(JointState, setpoint_js_topic, self._on_setpoint, 10)

    def _on_setpoint(self, msg: JointState) -> None:
        try:
            self.integrator.on_setpoint(
                cv.joint_positions(msg, self.kin, "setpoint_js"), cv.stamp_to_s(msg.header.stamp)
            )
        except InputError as err:
            report_dropped(self.node, "setpoint_js", err)

    def on_velocity(self, qdot: FloatArray, stamp_s: float) -> None:
        """A new joint velocity command (n,) [rad/s, m/s].

        Raises:
            InputError: wrong shape or not finite (the previous command stays).
        """
        self.integrator.on_velocity(qdot, stamp_s)

    def publish(self, t: float, period_s: float) -> ServoJpCommand:
        """One tick: integrate since the last one and publish servo_jp (nothing while waiting)."""
        cmd = self.integrator.tick(t, period_s)
        if cmd.position is not None:
            self.pub.publish(cv.joint_state(t, self.kin.joint_names, cmd.position, cmd.velocity))
        return cmd

    def send(self, t: float, qdot: FloatArray, period_s: float) -> ServoJpCommand:
        """:meth:`on_velocity` then :meth:`publish`: for a node that computes ``qdot`` each tick."""
        self.on_velocity(qdot, t)
        return self.publish(t, period_s)


def servo_jp_output(
    node: Node, kin: PsmKinematics, setpoint_js_topic: str, servo_jp_topic: str
) -> ServoJpOutput:
    """Declare the bridge's parameters on ``node`` and build its servo_jp output.

    The parameters are :class:`ServoBridgeConfig`'s, defaults from ``config/servo_jv_bridge.yaml``.

    The controller node (``output: servo_jp``) builds one and calls ``send(t, qdot, dt)`` on each
    step that moves the arm, in place of publishing servo_jv.
    """
    defaults = shipped_defaults("servo_jv_bridge", NODE_NAME)
    cfg = declare_config(node, ServoBridgeConfig, defaults)
    return ServoJpOutput(node, kin, cfg, setpoint_js_topic, servo_jp_topic)


class ServoJvBridgeNode(Node):
    """Subscribes servo_jv and setpoint_js, publishes servo_jp at a fixed rate."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(NODE_NAME, **kwargs)
        defaults = shipped_defaults("servo_jv_bridge", NODE_NAME)
        self.kin = declare_config(self, KinematicsParams, defaults).build()
        self.topics = declare_config(self, BridgeTopics, defaults)
        self.output = servo_jp_output(
            self, self.kin, self.topics.setpoint_js_topic, self.topics.servo_jp_topic
        )
        self.bridge = self.output.integrator
        self.create_subscription(JointState, self.topics.servo_jv_topic, self._on_jv, 10)
        self.dt = 1.0 / self.topics.rate_hz
        self.create_timer(self.dt, self._tick)

    def _on_jv(self, msg: JointState) -> None:
        try:
            self.output.on_velocity(
                cv.joint_velocities(msg, self.kin), cv.stamp_to_s(msg.header.stamp)
            )
        except InputError as err:
            report_dropped(self, "servo_jv", err)

    def _tick(self) -> None:
        cmd = self.output.publish(now_s(self), self.dt)
        if "resynced" in cmd.status:
            self.get_logger().warning(cmd.status, throttle_duration_sec=1.0)


def main(args: list[str] | None = None) -> int:
    return run(ServoJvBridgeNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
