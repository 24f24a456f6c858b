"""Controller node over real rclpy: jaw goals ramp at the jaw's velocity limit; a console tool that
is not the configured one stops all commands with a status naming both tools."""

import numpy as np
import pytest
import rclpy
from geometry_msgs.msg import PoseStamped, TransformStamped
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from rcm_control.camera import load_hand_eye
from rcm_control.linalg import inverse
from rcm_control.lumped_error import lumped_transform
from rcm_control.nodes import conversions as cv
from rcm_control.nodes.controller_node import ControllerNode
from rcm_control.nodes.mock_psm_node import MockPsmNode

pytestmark = pytest.mark.ros
LATCHED = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)


def test_jaw_goal_step_is_sent_as_a_ramp(ros_context, executor, spin_until):
    mock = MockPsmNode(
        context=ros_context,
        parameter_overrides=[
            Parameter("camera_rate_hz", Parameter.Type.DOUBLE, 0.0),
            # the console's arm already enabled and homed: this test is about the jaw
            Parameter("console_initial_state", Parameter.Type.STRING, "ENABLED"),
            Parameter("console_initial_homed", Parameter.Type.BOOL, True),
        ],
    )
    ctrl = ControllerNode(context=ros_context)
    probe = rclpy.create_node("probe_jaw", context=ros_context)
    for n in (mock, ctrl, probe):
        executor.add_node(n)
    arm, kin = mock.arm, mock.kin
    _, T_c_bminus = load_hand_eye()
    T_bminus_b = inverse(T_c_bminus) @ arm.T_c_b_true
    pub_l = probe.create_publisher(TransformStamped, "/rcm_tracker/lumped_error", 10)
    pub_c = probe.create_publisher(JointState, "/rcm_tracker/in_view_correction", 10)

    def oracle():  # the exact estimate of the mock's hidden errors, as a perfect tracker
        t = probe.get_clock().now().nanoseconds * 1e-9
        pub_c.publish(cv.corrections_to_msg(t, kin, arm.e[kin.n_out :], arm.cfg.jaw_reading_error))
        L = lumped_transform(kin, arm.q_read, arm.q_true, T_bminus_b)
        pub_l.publish(cv.transform_stamped(t, "b_minus", "b_plus", L))

    probe.create_timer(1.0 / 30.0, oracle)
    jaw_cmds, status, jaw_read = [], [], []
    probe.create_subscription(JointState, "/PSM1/jaw/servo_jp", jaw_cmds.append, 100)
    probe.create_subscription(
        String, "/rcm_controller/status", lambda m: status.append(m.data), 50
    )
    probe.create_subscription(
        JointState, "/PSM1/jaw/measured_js", lambda m: jaw_read.append(m.position[0]), 50
    )
    pub_goal = probe.create_publisher(PoseStamped, "/rcm_controller/goal", 10)
    pub_jaw = probe.create_publisher(JointState, "/rcm_controller/jaw_goal", 10)
    assert spin_until(executor, lambda: status and status[-1].startswith("no_goal"), 10), status
    T_goal = arm.T_c_b_true @ kin.tip_pose(arm.q_true)  # hold the pose: only the jaw moves
    pub_goal.publish(cv.pose_stamped(0.0, "/endoscope/left_frame", T_goal))
    assert spin_until(executor, lambda: status[-1].startswith(("ok", "goal_reached")), 10)
    assert spin_until(executor, lambda: len(jaw_read) > 3, 5)
    start = jaw_read[-1]
    goal = start + 1.0  # a 1 rad step of the goal
    pub_jaw.publish(cv.joint_state(0.0, ["jaw"], [goal]))
    target = goal - arm.cfg.jaw_reading_error  # in reading coordinates
    assert spin_until(
        executor, lambda: jaw_cmds and abs(jaw_cmds[-1].position[0] - target) < 1e-9, 10
    ), [m.position[0] for m in jaw_cmds[-5:]]
    q = np.array([m.position[0] for m in jaw_cmds])
    t = np.array([cv.stamp_to_s(m.header.stamp) for m in jaw_cmds])
    rate = kin.jaw.max_velocity
    assert abs(q[0] - start) < 0.1  # starts at the reading, not at the goal
    assert np.all(
        np.abs(np.diff(q)) <= rate * np.diff(t) + 1e-5
    )  # never faster than the limit (stamps: ns)
    assert np.abs(np.diff(q)).max() <= rate * 2.0 * ctrl.dt + 1e-12  # two ticks' worth at most
    assert len(q) >= 1.0 / (rate * 2.0 * ctrl.dt)  # 1 rad in >= 12 steps of <= 0.08 rad, not one
    assert np.all(np.diff(q) >= -1e-12)  # monotonic: no overshoot


def test_tool_mismatch_stops_commands_and_says_why(ros_context, executor, spin_until):
    ctrl = ControllerNode(context=ros_context)
    probe = rclpy.create_node("probe_tool", context=ros_context)
    for n in (ctrl, probe):
        executor.add_node(n)
    status, jv = [], []
    probe.create_subscription(
        String, "/rcm_controller/status", lambda m: status.append(m.data), 50
    )
    probe.create_subscription(JointState, "/PSM1/servo_jv", jv.append, 50)
    pub = probe.create_publisher(String, "/PSM1/tool_type", LATCHED)
    pub.publish(String(data="LARGE_NEEDLE_DRIVER:420006[..]"))  # the configured tool is lnd_400006
    assert spin_until(executor, lambda: status and status[-1].startswith("tool_mismatch"), 10)
    assert "LARGE_NEEDLE_DRIVER:420006" in status[-1] and "lnd_400006" in status[-1]
    n = len(jv)
    assert spin_until(executor, lambda: len(jv) > n + 5, 5)
    assert all(not np.any(m.velocity) for m in jv[n:])
    pub.publish(String(data="PROGRASP_FORCEPS:420093"))  # unknown: refused too, known names listed
    assert spin_until(executor, lambda: "PROGRASP_FORCEPS" in status[-1], 5)
    assert status[-1].startswith("tool_mismatch") and "LARGE_NEEDLE_DRIVER:400006" in status[-1]
    pub.publish(String(data="LARGE_NEEDLE_DRIVER:400006"))
    assert spin_until(executor, lambda: not status[-1].startswith("tool_mismatch"), 5), status[-1]
