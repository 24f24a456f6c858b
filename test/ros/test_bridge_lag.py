"""servo_jv bridge against an arm whose setpoint_js lags one 10 ms period (separate processes).

At 8 rad/s on roll and wrist the bridge's command runs ahead of setpoint_js by about 0.1-0.2 rad:
with the speed- and lag-aware threshold it never resyncs and the command only moves forward; with
the fixed threshold (resync_speed_margin 0) it resyncs to the stale setpoint.
"""

import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import rclpy
from sensor_msgs.msg import JointState

from rcm_control.nodes import conversions as cv
from rcm_control.nodes.launch import NodeProcess, ros_env

pytestmark = [pytest.mark.ros, pytest.mark.slow]
NAMES = ["yaw", "pitch", "insertion", "roll", "wrist_pitch", "wrist_yaw"]
Q0 = [0.1, -0.2, 0.12, -3.5, -1.2, -1.2]
FAST = np.array([0.0, 0.0, 0.0, 8.0, 8.0, 8.0])  # [rad/s] roll, wrist pitch, wrist yaw
MOVE_S = 0.25  # wrist -1.2 -> +0.8 rad
ARM = str(Path(__file__).with_name("lagging_arm.py"))


def run_bridge(domain_id, tmp_path, ros_context, executor, spin_until, ros_args=()):
    log = tmp_path / "bridge.log"
    bridge = NodeProcess(
        "rcm_control.nodes.servo_jv_bridge_node", domain_id, list(ros_args), log_path=log
    )
    arm = subprocess.Popen([sys.executable, ARM, ",".join(map(str, Q0))], env=ros_env(domain_id))
    probe = rclpy.create_node("probe_bridge_lag", context=ros_context)
    executor.add_node(probe)
    got = []
    probe.create_subscription(JointState, "/PSM1/servo_jp", got.append, 1000)
    pub = probe.create_publisher(JointState, "/PSM1/servo_jv", 10)
    try:
        bridge.start()
        assert spin_until(executor, lambda: pub.get_subscription_count() > 0 and got, 30), (
            "bridge not up",
            log.read_text() if log.exists() else "",
        )
        n0 = len(got)
        t_end = time.monotonic() + MOVE_S
        while time.monotonic() < t_end:
            t = probe.get_clock().now().nanoseconds * 1e-9
            pub.publish(cv.joint_state(t, NAMES, velocity=FAST))
            executor.spin_once(timeout_sec=0.004)
        spin_until(executor, lambda: False, 0.3)  # servo_jv stale: the bridge holds
    finally:
        bridge.stop()
        arm.send_signal(signal.SIGINT)
        arm.wait(10)
    q = np.array([m.position for m in got[n0:]])
    v = np.array([m.velocity for m in got[n0:]])
    return q, v, log.read_text()


def test_no_resync_at_8_rad_s_against_a_lagging_setpoint(
    domain_id, tmp_path, ros_context, executor, spin_until
):
    q, v, log = run_bridge(domain_id, tmp_path, ros_context, executor, spin_until)
    assert "resynced" not in log, log
    assert np.all(
        np.diff(q[:, 3:], axis=0) >= -1e-12
    )  # forward only, never back to a stale setpoint
    moving = v[:, 3] > 0.0
    np.testing.assert_allclose(v[moving, 3:], 8.0)  # the feed-forward is the command
    travel = q[-1, 3] - Q0[3]
    # 8 rad/s while servo_jv is fresh: MOVE_S + command_timeout_s (0.05 s), + one max_step_s (0.02 s)
    # for the first tick; measured 2.36-2.40 rad
    assert 0.4 < travel <= 8.0 * (MOVE_S + 0.05 + 0.02) + 1e-9, travel


def test_fixed_threshold_resyncs_to_the_stale_setpoint(
    domain_id, tmp_path, ros_context, executor, spin_until
):
    _, _, log = run_bridge(
        domain_id, tmp_path, ros_context, executor, spin_until,
        ros_args=["-p", "resync_speed_margin:=0.0"],
    )  # fmt: skip
    assert "resynced to setpoint_js" in log, log
