"""servo_jv bridge node over real rclpy: servo_jv + setpoint_js in, servo_jp out; bad messages dropped."""

import numpy as np
import pytest
from rclpy.exceptions import InvalidParameterValueException
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState

from rcm_control.nodes import conversions as cv
from rcm_control.nodes.servo_jv_bridge_node import ServoJvBridgeNode

pytestmark = pytest.mark.ros
Q0 = np.array([0.1, -0.2, 0.12, 0.3, 0.1, -0.1])
NAMES = ["yaw", "pitch", "insertion", "roll", "wrist_pitch", "wrist_yaw"]


def test_bridge_integrates_and_drops_bad_messages(ros_context, executor, spin_until):
    bridge = ServoJvBridgeNode(context=ros_context)
    probe = rclpy_node(ros_context)
    executor.add_node(bridge)
    executor.add_node(probe)
    got = []
    probe.create_subscription(JointState, "/PSM1/servo_jp", got.append, 10)
    pub_sp = probe.create_publisher(JointState, "/PSM1/setpoint_js", 10)
    pub_jv = probe.create_publisher(JointState, "/PSM1/servo_jv", 10)
    assert spin_until(executor, lambda: pub_jv.get_subscription_count() > 0, 10)
    qdot = np.array([0.0, 0.0, 0.01, 0.0, 0.0, 0.0])

    def t():
        return probe.get_clock().now().nanoseconds * 1e-9

    pub_sp.publish(cv.joint_state(t(), NAMES, Q0))
    bad = cv.joint_state(t(), NAMES, velocity=[0.0, 0.0, float("nan"), 0.0, 0.0, 0.0])
    for _ in range(20):
        pub_jv.publish(bad)  # NaN: dropped, never integrated
        pub_jv.publish(cv.joint_state(t(), NAMES[:5], velocity=qdot[:5]))  # wrong length
        executor.spin_once(timeout_sec=0.01)
    assert spin_until(executor, lambda: len(got) > 5, 5)
    assert all(np.allclose(m.position, Q0) for m in got[-3:])  # held: no valid command yet
    t_start = t()
    while t() - t_start < 0.5:  # the arm echoes the bridge's command as its setpoint
        pub_jv.publish(cv.joint_state(t(), NAMES, velocity=qdot))
        pub_sp.publish(cv.joint_state(t(), NAMES, got[-1].position))
        for _ in range(5):
            executor.spin_once(timeout_sec=0.002)
    last = np.array(got[-1].position)
    assert np.isfinite(last).all()
    assert last[2] > Q0[2] + 0.5 * 0.01 * 0.5  # insertion moved forward at about 0.01 m/s
    np.testing.assert_allclose(last[[0, 1, 3, 4, 5]], Q0[[0, 1, 3, 4, 5]], atol=1e-12)
    assert np.allclose(got[-1].velocity, qdot)


def test_out_of_range_parameter_fails_startup(ros_context):
    with pytest.raises(InvalidParameterValueException):
        ServoJvBridgeNode(
            context=ros_context,
            parameter_overrides=[Parameter("rate_hz", Parameter.Type.DOUBLE, -5.0)],
        )


def rclpy_node(ctx):
    import rclpy

    return rclpy.create_node("probe_bridge", context=ctx)


def test_integer_for_float_parameter_is_accepted(ros_context):
    node = ServoJvBridgeNode(
        context=ros_context,
        parameter_overrides=[Parameter("rate_hz", Parameter.Type.INTEGER, 250)],
    )
    assert node.topics.rate_hz == 250.0
    node.destroy_node()


def test_malformed_parameter_fails_startup_with_config_error(ros_context):
    from rcm_control.exceptions import ConfigError

    with pytest.raises(ConfigError, match="rate_hz"):
        ServoJvBridgeNode(
            context=ros_context,
            parameter_overrides=[Parameter("rate_hz", Parameter.Type.STRING, "fast")],
        )


def test_bridge_drives_the_mock_psm_servo_jp_path(ros_context, executor, spin_until):
    """servo_jv -> bridge -> servo_jp -> mock PSM (its own servo_jv input moved out of the way)."""
    import rclpy

    from rcm_control.nodes.mock_psm_node import MockPsmNode

    mock = MockPsmNode(
        context=ros_context,
        parameter_overrides=[
            Parameter("camera_rate_hz", Parameter.Type.DOUBLE, 0.0),
            Parameter("servo_jv_topic", Parameter.Type.STRING, "/unused/servo_jv"),
            Parameter("console_initial_state", Parameter.Type.STRING, "ENABLED"),
            Parameter("console_initial_homed", Parameter.Type.BOOL, True),
        ],
    )
    bridge = ServoJvBridgeNode(
        context=ros_context,
        parameter_overrides=[
            Parameter("servo_jv_topic", Parameter.Type.STRING, "/bridge/servo_jv"),
        ],
    )
    probe = rclpy.create_node("probe_bridge_mock", context=ros_context)
    for n in (mock, bridge, probe):
        executor.add_node(n)
    pub = probe.create_publisher(JointState, "/bridge/servo_jv", 10)
    assert spin_until(executor, lambda: pub.get_subscription_count() > 0, 10)
    q0 = mock.arm.q_read.copy()
    qdot = np.array([0.05, -0.05, 0.01, 0.2, 0.1, -0.1])
    t0 = probe.get_clock().now().nanoseconds * 1e-9

    def publish_and_check():
        t = probe.get_clock().now().nanoseconds * 1e-9
        pub.publish(cv.joint_state(t, NAMES, velocity=qdot))
        return t - t0 > 1.0

    assert spin_until(executor, publish_and_check, 10)
    moved = mock.arm.q_read - q0
    # about one second of qdot went through servo_jp (allow for start-up and executor jitter)
    assert np.all(np.sign(moved) == np.sign(qdot))
    np.testing.assert_allclose(moved, qdot * 1.0, rtol=0.35)
    assert mock.arm.mode == "servo_jp"
