"""Test helper process: an arm whose setpoint_js lags servo_jp by one publish period, as the dVRK's.

Usage: python lagging_arm.py Q0_CSV [PERIOD_S]
Publishes /PSM1/setpoint_js every PERIOD_S (default 0.01 s): the latest /PSM1/servo_jp position it
had received at its previous publication (Q0 until then), stamped one period before now (the
console stamps data "now minus its age"). Runs until SIGINT.
"""

import sys

import rclpy
from rclpy.duration import Duration
from rclpy.executors import ExternalShutdownException
from sensor_msgs.msg import JointState
from std_msgs.msg import Header

NAMES = ["yaw", "pitch", "insertion", "roll", "wrist_pitch", "wrist_yaw"]


def main() -> int:
    q0 = [float(x) for x in sys.argv[1].split(",")]
    period = float(sys.argv[2]) if len(sys.argv) > 2 else 0.01
    rclpy.init()
    node = rclpy.create_node("lagging_arm")
    clock = node.get_clock()
    state = {"latest": q0, "applied": q0}
    pub = node.create_publisher(JointState, "/PSM1/setpoint_js", 10)

    def on_servo_jp(msg: JointState) -> None:
        state["latest"] = list(msg.position)

    def tick() -> None:
        stamp = clock.now() - Duration(seconds=period)
        q = state["applied"]  # what was received up to one period ago
        pub.publish(JointState(header=Header(stamp=stamp.to_msg()), name=NAMES, position=q))
        state["applied"] = state["latest"]

    node.create_subscription(JointState, "/PSM1/servo_jp", on_servo_jp, 10)
    node.create_timer(period, tick)
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
