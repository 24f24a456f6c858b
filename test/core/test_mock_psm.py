"""The simulated arm: servos its readings within limits, hides its errors, stops on stale servo_jv."""

import numpy as np
import pytest

from rcm_control.exceptions import ConfigError, NonFiniteError, ShapeError
from rcm_control.kinematics import PsmKinematics
from rcm_control.mock_psm import MockPsm, MockPsmConfig

KIN = PsmKinematics.from_config()
E = (0.0, 0.1, 0.005, 0.3, 0.05, -0.05)


def make(**kw):
    base = dict(
        initial_q=(0.0, 0.0, 0.12, 0.0, 0.0, 0.0),
        initial_jaw=0.3,
        reading_error=E,
        jaw_reading_error=0.02,
        command_timeout_s=0.05,
        max_step_s=0.02,
    )
    base.update(kw)
    return MockPsm(KIN, MockPsmConfig(**base), np.eye(4))


def test_readings_hide_the_error():
    arm = make()
    np.testing.assert_allclose(arm.q_true - arm.q_read, E)
    assert arm.jaw_true - arm.jaw_read == pytest.approx(0.02)
    np.testing.assert_allclose(arm.T_c_tip_true(), KIN.tip_pose(arm.q_true))
    assert np.linalg.norm(arm.T_base_tip_read()[:3, 3] - arm.T_c_tip_true()[:3, 3]) > 1e-3


def test_servo_jv_integrates_then_stops_when_stale():
    arm = make()
    qdot = np.array([0.1, 0.0, 0.01, 0.0, 0.0, 0.0])
    arm.servo_jv(qdot, 0.0)
    for k in range(1, 6):
        arm.step(k * 0.01, 0.01)  # the last two steps are past the 0.05 s timeout
    np.testing.assert_allclose(arm.q_read[:3], [0.1 * 0.05, 0.0, 0.12 + 0.01 * 0.05], atol=1e-12)


def test_a_paused_simulation_does_not_integrate_a_command_over_the_pause():
    arm = make()
    qdot = np.array([0.1, 0.0, 0.01, 0.0, 0.0, 0.0])
    arm.step(0.0, 0.01)
    arm.servo_jv(qdot, 1.0)  # received right after a 1 s stop of the process
    arm.step(1.0, 1.0)
    np.testing.assert_allclose(arm.q_read[:3], [0.1 * 0.02, 0.0, 0.12 + 0.01 * 0.02], atol=1e-12)


def test_servo_jp_respects_velocity_and_joint_limits():
    arm = make()
    goal = KIN.upper + 1.0  # beyond every limit
    arm.servo_jp(goal)
    arm.step(0.01, 0.01)
    assert np.all(np.abs(arm.last_velocity) <= KIN.max_velocity + 1e-12)
    for k in range(2, 2000):
        arm.step(k * 0.01, 0.01)
    np.testing.assert_allclose(arm.q_read, KIN.upper)


def test_jaw_moves_within_limits():
    arm = make()
    arm.jaw_servo_jp(5.0)
    for k in range(1, 200):
        arm.step(k * 0.01, 0.01)
    assert arm.jaw_read == pytest.approx(KIN.jaw.upper)


def test_bad_commands_and_config():
    arm = make()
    with pytest.raises(ShapeError):
        arm.servo_jv(np.zeros(5), 0.0)
    with pytest.raises(NonFiniteError):
        arm.servo_jp([0, 0, np.inf, 0, 0, 0])
    with pytest.raises(ConfigError, match="initial_q"):
        make(initial_q=(0.0, 0.0, 0.5, 0.0, 0.0, 0.0))
