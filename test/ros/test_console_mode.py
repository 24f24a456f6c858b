"""The mock PSM node across processes: switching between servo_jp and servo_jv as a CRTK client does.

Unstamped JointState commands with names, at 100 Hz, as CRTK Python clients send them.
"""

import time

import numpy as np
import pytest
import rclpy
from sensor_msgs.msg import JointState

from rcm_control.nodes.launch import NodeProcess

pytestmark = [pytest.mark.ros, pytest.mark.slow]
NAMES = ["yaw", "pitch", "insertion", "roll", "wrist_pitch", "wrist_yaw"]
MOCK_ARGS = ["-p", "camera_rate_hz:=0.0"]


@pytest.fixture
def mock(domain_id, tmp_path):
    proc = NodeProcess(
        "rcm_control.nodes.mock_psm_node", domain_id, MOCK_ARGS, tmp_path / "mock.log"
    ).start()
    yield proc
    proc.stop()


class Client:
    """A CRTK-style client: latest measured_js, servo_jp / servo_jv streamed at a fixed rate."""

    def __init__(self, ctx, executor):
        self.node = rclpy.create_node("console_mode_client", context=ctx)
        self.ex = executor
        executor.add_node(self.node)
        self.q = None
        self.node.create_subscription(JointState, "/PSM1/measured_js", self._on_js, 10)
        self.jp = self.node.create_publisher(JointState, "/PSM1/servo_jp", 10)
        self.jv = self.node.create_publisher(JointState, "/PSM1/servo_jv", 10)

    def _on_js(self, msg):
        self.q = np.array(msg.position)

    def spin_for(self, seconds, publish=None, rate_hz=100.0):
        t_next, end = time.monotonic(), time.monotonic() + seconds
        while time.monotonic() < end:
            if publish and time.monotonic() >= t_next:
                publish()
                t_next += 1.0 / rate_hz
            self.ex.spin_once(timeout_sec=max(0.0, min(0.002, t_next - time.monotonic())))

    def ready(self, timeout_s=30.0):
        end = time.monotonic() + timeout_s
        while time.monotonic() < end and not (
            self.q is not None
            and self.jp.get_subscription_count() > 0
            and self.jv.get_subscription_count() > 0
        ):
            self.ex.spin_once(timeout_sec=0.05)
        return self.q is not None

    def servo_jp(self, q):
        return lambda: self.jp.publish(JointState(name=NAMES, position=[float(x) for x in q]))

    def servo_jv(self, v):
        return lambda: self.jv.publish(JointState(name=NAMES, velocity=[float(x) for x in v]))


def test_servo_jp_then_servo_jv_then_servo_jp(mock, ros_context, executor):
    c = Client(ros_context, executor)
    assert c.ready(), "no measured_js from the mock"
    q0 = c.q.copy()
    c.spin_for(3.0, c.servo_jp(q0))
    y0 = c.q[0]
    c.spin_for(1.0, c.servo_jv([0.05, 0, 0, 0, 0, 0]))
    c.spin_for(0.1)
    moved = c.q[0] - y0
    # 0.05 rad expected; the load of a shared 2-core machine can stall a few commands past the
    # 0.05 s command timeout, a lost mode switch moves nothing
    assert 0.03 < moved < 0.07, f"yaw moved {moved:.4f} rad under 1 s of 0.05 rad/s"
    goal = c.q.copy()
    goal[0] -= 0.03
    c.spin_for(1.0, c.servo_jp(goal))
    c.spin_for(0.1)
    np.testing.assert_allclose(c.q, goal, atol=1e-6)
    assert mock.running()
