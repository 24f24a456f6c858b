"""The fault relay as a process: transparent when off; delays, re-stamps, freezes and stops when on."""

import os

import numpy as np
import pytest
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from rcm_control.nodes import conversions as cv
from rcm_control.nodes.launch import NodeProcess

pytestmark = pytest.mark.ros
NAMES = ["yaw", "pitch", "insertion", "roll", "wrist_pitch", "wrist_yaw"]
DELAY_S = 0.2
OFFSET_S = -0.5
IDLE_S = 2.0
IDLE_CPU_SHARE = 0.3  # an idle relay sleeps; a timer polling its queue burnt a whole core


def cpu_seconds(pid: int) -> float:
    """User + system CPU time of a process [s] (Linux /proc)."""
    fields = open(f"/proc/{pid}/stat").read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def test_relay_process_applies_its_fault_only_while_active(
    ros_context, executor, spin_until, domain_id, tmp_path
):
    import rclpy

    relay = NodeProcess(
        "rcm_control.nodes.relay_node",
        domain_id,
        ros_args=[
            "-p",
            "topic_in:=/relay_test/in",
            "-p",
            "topic_out:=/relay_test/out",
            "-p",
            "control_topic:=/relay_test/control",
        ],
        log_path=tmp_path / "relay.log",
    ).start()
    try:
        probe = rclpy.create_node("relay_probe", context=ros_context)
        executor.add_node(probe)
        got: list[tuple[float, JointState]] = []

        def now() -> float:
            return probe.get_clock().now().nanoseconds * 1e-9

        probe.create_subscription(
            JointState, "/relay_test/out", lambda m: got.append((now(), m)), 50
        )
        pub = probe.create_publisher(JointState, "/relay_test/in", 50)
        control = probe.create_publisher(String, "/relay_test/control", 10)
        assert spin_until(
            executor,
            lambda: pub.get_subscription_count() > 0 and control.get_subscription_count() > 0,
            20,
        ), (tmp_path / "relay.log").read_text()
        assert relay.proc is not None
        cpu0 = cpu_seconds(relay.proc.pid)
        spin_until(executor, lambda: False, IDLE_S)
        idle_share = (cpu_seconds(relay.proc.pid) - cpu0) / IDLE_S
        assert idle_share < IDLE_CPU_SHARE, f"idle relay used {idle_share:.0%} of a core"
        sent: dict[float, float] = {}  # position[0] -> send time

        def send(i: int) -> None:
            t = now()
            sent[float(i)] = t
            pub.publish(cv.joint_state(t, NAMES, np.full(6, float(i))))

        # off: every message through, in order, stamps unchanged (latency is load-dependent here)
        for i in range(10):
            send(i)
            executor.spin_once(timeout_sec=0.02)
        assert spin_until(executor, lambda: len(got) >= 10, 10)
        off = got[:10]
        assert [m.position[0] for _, m in off] == list(range(10))
        for _, m in off:
            assert cv.stamp_to_s(m.header.stamp) == pytest.approx(sent[m.position[0]], abs=1e-6)
        # on: delayed by DELAY_S, stamps moved by OFFSET_S
        control.publish(String(data="not json"))  # ignored, logged
        control.publish(String(data=f'{{"delay_s": {DELAY_S}, "stamp_offset_s": {OFFSET_S}}}'))
        spin_until(executor, lambda: False, 0.5)
        for i in range(100, 110):
            send(i)
            executor.spin_once(timeout_sec=0.02)
        assert spin_until(executor, lambda: len(got) >= 20, 10)
        for t_rx, m in got[10:20]:
            assert m.position[0] >= 100
            assert t_rx - sent[m.position[0]] >= DELAY_S - 0.01
            stamp = cv.stamp_to_s(m.header.stamp)
            assert stamp == pytest.approx(sent[m.position[0]] + OFFSET_S, abs=1e-6)
    finally:
        assert relay.stop() == 0
