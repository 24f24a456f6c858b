"""The mock PSM node across processes: switching between servo_jp and servo_jv as a CRTK client does.

Unstamped JointState commands with names, at 100 Hz, as CRTK Python clients send them.
"""

import subprocess
import sys
import time

import numpy as np
import pytest
import rclpy
from crtk_msgs.msg import OperatingState, StringStamped
from rclpy.qos import DurabilityPolicy, QoSProfile
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from sensor_msgs.msg import JointState

from rcm_control.interfaces.build import HERE
from rcm_control.nodes.launch import NodeProcess, ros_env

pytestmark = [pytest.mark.ros, pytest.mark.slow]
NAMES = ["yaw", "pitch", "insertion", "roll", "wrist_pitch", "wrist_yaw"]
MOCK_ARGS = ["-p", "camera_rate_hz:=0.0", "-p", "console_initial_state:=ENABLED"]
MOCK_ARGS += ["-p", "console_initial_homed:=true"]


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


# ---------------------------------------------------------------------- crtk_msgs in the venv
PUBLISHER = """
import sys, rclpy
from rclpy.qos import QoSProfile, DurabilityPolicy
from crtk_msgs.msg import OperatingState
rclpy.init()
n = rclpy.create_node("crtk_pub")
qos = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
pub = n.create_publisher(OperatingState, "/crtk_test/operating_state", qos)
m = OperatingState(state="ENABLED", is_homed=True, is_busy=False)
m.header.frame_id = "PSM1"
m.header.stamp.sec = 42
pub.publish(m)
rclpy.spin(n)
"""


def test_crtk_messages_round_trip_across_processes_with_the_spec_type_hash(
    domain_id, ros_context, executor, spin_until, tmp_path
):
    assert StringStamped(string="enable").string == "enable"
    script = tmp_path / "pub.py"
    script.write_text(PUBLISHER)
    proc = subprocess.Popen([sys.executable, str(script)], env=ros_env(domain_id))
    try:
        node = rclpy.create_node("crtk_sub", context=ros_context)
        executor.add_node(node)
        got = []
        qos = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
        node.create_subscription(OperatingState, "/crtk_test/operating_state", got.append, qos)
        assert spin_until(executor, lambda: got, 30), "no OperatingState from the other process"
        m = got[0]
        assert (m.state, m.is_homed, m.is_busy) == ("ENABLED", True, False)
        assert (m.header.frame_id, m.header.stamp.sec) == ("PSM1", 42)
        info = node.get_publishers_info_by_topic("/crtk_test/operating_state")
        assert info and info[0].topic_type == "crtk_msgs/msg/OperatingState"
        rclpy_hash = str(info[0].topic_type_hash)
    finally:
        proc.terminate()
        proc.wait(10)
    # the hash of the CRTK definition computed independently (rosbags)
    ts = get_typestore(Stores.ROS2_JAZZY)
    for name in ("OperatingState", "StringStamped"):
        text = (HERE / "crtk_msgs" / "msg" / f"{name}.msg").read_text()
        ts.register(get_types_from_msg(text, f"crtk_msgs/msg/{name}"))
    assert rclpy_hash == ts.hash_rihs01("crtk_msgs/msg/OperatingState"), rclpy_hash
