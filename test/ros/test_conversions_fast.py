"""The controller's per-message conversions: cached joint order, prebuilt command, covariance."""

import numpy as np
import pytest
from geometry_msgs.msg import PoseWithCovarianceStamped
from sensor_msgs.msg import JointState

from rcm_control.exceptions import JointNameError, NonFiniteError, ShapeError
from rcm_control.kinematics import PsmKinematics
from rcm_control.nodes import conversions as cv

KIN = PsmKinematics.from_config()
NAMES = list(KIN.joint_names)


def test_the_cached_decoder_equals_joint_positions_for_any_order():
    decode = cv.JointPositionDecoder(KIN)
    rng = np.random.default_rng(2)
    for _ in range(50):
        order = rng.permutation(KIN.n) if rng.random() < 0.3 else np.arange(KIN.n)
        q = rng.uniform(-0.5, 0.5, KIN.n)
        msg = JointState(name=[NAMES[i] for i in order], position=q[order].tolist())
        assert np.array_equal(decode(msg), cv.joint_positions(msg, KIN))
    assert np.array_equal(decode(JointState(position=q.tolist())), q)  # no names: model order


@pytest.mark.parametrize(
    ("msg", "error"),
    [
        (JointState(name=NAMES, position=[0.0] * 5), JointNameError),
        (JointState(name=[*NAMES[:-1], "bogus"], position=[0.0] * 6), JointNameError),
        (JointState(name=NAMES, position=[0.0] * 5 + [float("nan")]), NonFiniteError),
        (JointState(position=[0.0] * 4), ShapeError),
    ],
)
def test_the_cached_decoder_refuses_what_joint_positions_refuses(msg, error):
    decode = cv.JointPositionDecoder(KIN)
    decode(JointState(name=NAMES, position=[0.0] * 6))  # a cached order first
    with pytest.raises(error):
        decode(msg)
    with pytest.raises(error):
        cv.joint_positions(msg, KIN)


def test_the_prebuilt_command_carries_stamp_names_and_values():
    out = cv.JointCommandMessage(KIN.joint_names)
    v = np.array([0.1, -0.2, 0.003, 0.4, -0.5, 0.6])
    msg = out.fill(12.345678901, velocity=v)
    ref = cv.joint_state(12.345678901, NAMES, velocity=v)
    assert msg.header.stamp == ref.header.stamp and list(msg.name) == NAMES
    assert np.array_equal(np.array(msg.velocity), v) and len(msg.position) == 0
    msg = out.fill(13.0, position=-v, velocity=2 * v)  # the same message, refilled
    assert msg.header.stamp.sec == 13 and msg.header.stamp.nanosec == 0
    assert np.array_equal(np.array(msg.position), -v)
    assert np.array_equal(np.array(msg.velocity), 2 * v)


def test_covariance_from_msg():
    msg = PoseWithCovarianceStamped()
    C = np.arange(36.0).reshape(6, 6)
    msg.pose.covariance = C.reshape(36).tolist()
    assert np.array_equal(cv.covariance_from_msg(msg), C)
    msg.pose.covariance[7] = float("inf")
    with pytest.raises(NonFiniteError):
        cv.covariance_from_msg(msg)
