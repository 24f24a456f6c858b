"""The mock console: the last servo command sent sets the mode whatever order they arrive in."""

import numpy as np
import pytest

from rcm_control.kinematics import PsmKinematics
from rcm_control.mock_psm import MockPsm, MockPsmConfig

KIN = PsmKinematics.from_config()
Q0 = (0.0, 0.0, 0.12, 0.0, 0.0, 0.0)
DT = 0.01
YAW_V = np.array([0.05, 0.0, 0.0, 0.0, 0.0, 0.0])


def make_arm():
    cfg = MockPsmConfig(
        initial_q=Q0,
        initial_jaw=0.3,
        reading_error=(0.0,) * 6,
        jaw_reading_error=0.0,
        command_timeout_s=0.05,
    )
    return MockPsm(KIN, cfg, np.eye(4))


def stream_jp(arm, goal, t0, seconds):
    """servo_jp at 100 Hz, sent and received at the same time; returns the end time."""
    t = t0
    for _ in range(round(seconds / DT)):
        t += DT
        assert arm.servo_jp(goal, sent=t)
        arm.step(t, DT)
    return t


def test_servo_jp_then_servo_jv_with_late_servo_jp_moves_at_the_velocity():
    """The reported case: a servo_jp queued behind the switch arrives after the first servo_jv."""
    arm = make_arm()
    t = stream_jp(arm, Q0, 0.0, 3.0)
    last_jp_sent = t
    for k in range(100):
        t += DT
        assert arm.servo_jv(YAW_V, t, sent=t)
        if k < 5:  # the backlog of servo_jp, sent before the switch, delivered after it
            assert not arm.servo_jp(Q0, sent=last_jp_sent - DT * (4 - k))
        arm.step(t, DT)
    assert arm.mode == "servo_jv"
    assert arm.q_read[0] == pytest.approx(0.05, abs=1e-9)
    assert arm.stale_commands == 5


def test_without_send_times_the_late_servo_jp_undoes_the_velocity():
    """Why the send time is needed: the same deliveries without it pin the arm at the old goal."""
    arm = make_arm()
    t = stream_jp(arm, Q0, 0.0, 3.0)
    for _ in range(100):
        t += DT
        arm.servo_jv(YAW_V, t)
        arm.servo_jp(Q0)  # stale, but nothing says so
        arm.step(t, DT)
    assert arm.q_read[0] == pytest.approx(0.0, abs=1e-12)


def test_servo_jv_then_servo_jp_reaches_the_position_with_late_servo_jv_ignored():
    arm = make_arm()
    t = 0.0
    for _ in range(50):
        t += DT
        arm.servo_jv(YAW_V, t, sent=t)
        arm.step(t, DT)
    last_jv_sent = t
    goal = np.array([-0.02, 0.01, 0.12, 0.0, 0.0, 0.0])
    for k in range(100):
        t += DT
        assert arm.servo_jp(goal, sent=t)
        if k < 3:
            assert not arm.servo_jv(YAW_V, t, sent=last_jv_sent - DT * k)
        arm.step(t, DT)
    assert arm.mode == "servo_jp"
    np.testing.assert_allclose(arm.q_read, goal, atol=1e-12)
    # and back to velocities: the arm leaves the position goal at once
    y = arm.q_read[0]
    for _ in range(20):
        t += DT
        assert arm.servo_jv(YAW_V, t, sent=t)
        arm.step(t, DT)
    assert arm.q_read[0] - y == pytest.approx(0.05 * 0.2, abs=1e-9)


def test_equal_send_times_are_not_stale():
    """Two commands in the same clock tick (coarse clocks) are both taken, in arrival order."""
    arm = make_arm()
    assert arm.servo_jp(Q0, sent=1.0)
    assert arm.servo_jv(YAW_V, 1.0, sent=1.0)
    assert arm.mode == "servo_jv"
