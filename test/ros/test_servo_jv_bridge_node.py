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

    def bad_only():  # the arm's setpoint stays fresh; every velocity command is malformed
        pub_sp.publish(cv.joint_state(t(), NAMES, Q0))
        nan = [0.0, 0.0, float("nan"), 0.0, 0.0, 0.0]
        pub_jv.publish(cv.joint_state(t(), NAMES, velocity=nan))  # NaN: dropped
        pub_jv.publish(cv.joint_state(t(), NAMES[:5], velocity=qdot[:5]))  # wrong length
        return len(got) > 20

    assert spin_until(executor, bad_only, 20)
    assert all(np.allclose(m.position, Q0) for m in got[-3:])  # held: no valid command yet
    # The arm echoes the bridge's command as its setpoint, until the insertion has moved 2.5 mm
    # (0.25 s of commands at 0.01 m/s): an event, not a wall-clock window, so a slow machine only
    # takes longer (the bridge holds while a command is older than its timeout).
    n_held = len(got)

    def step_and_moved():
        pub_jv.publish(cv.joint_state(t(), NAMES, velocity=qdot))
        pub_sp.publish(cv.joint_state(t(), NAMES, got[-1].position))
        return got[-1].position[2] >= Q0[2] + 0.0025

    assert spin_until(executor, step_and_moved, 30)
    last = np.array(got[-1].position)
    assert np.isfinite(last).all()
    np.testing.assert_allclose(last[[0, 1, 3, 4, 5]], Q0[[0, 1, 3, 4, 5]], atol=1e-12)
    # every command since is either the integrated qdot (its feed-forward) or a hold (zero)
    ff = [np.array(m.velocity) for m in got[n_held:]]
    assert all(np.allclose(v, qdot) or not v.any() for v in ff)
    assert any(np.allclose(v, qdot) for v in ff)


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

    def publish_and_moved():
        t = probe.get_clock().now().nanoseconds * 1e-9
        pub.publish(cv.joint_state(t, NAMES, velocity=qdot))
        return mock.arm.q_read[2] - q0[2] >= 0.005  # 0.5 s of qdot reached the arm

    assert spin_until(executor, publish_and_moved, 30)
    moved = mock.arm.q_read - q0
    assert mock.arm.mode == "servo_jp"
    assert np.all(np.sign(moved) == np.sign(qdot))
    # Every servo_jp set-point lies on the ray q0 + s * qdot, and the arm reaches each within a
    # step unless a velocity limit clips it (only after a stall of 20 arm steps: the limits are
    # at least 20 x qdot), so the motion keeps the commanded direction.
    cos = moved @ qdot / (np.linalg.norm(moved) * np.linalg.norm(qdot))
    assert cos > 0.999, moved
