"""servo_jv -> servo_jp integration: integrates, holds on stale commands, resyncs, keeps limits;
a setpoint_js lagging one console period does not resync at 8 rad/s, a real divergence does."""

import dataclasses

import numpy as np
import pytest

from rcm_control.exceptions import NonFiniteError, OutOfOrderError, ShapeError
from rcm_control.kinematics import PsmKinematics
from rcm_control.servo_bridge import ServoBridgeConfig, ServoJvIntegrator

CFG = ServoBridgeConfig(
    command_timeout_s=0.05,
    setpoint_timeout_s=0.1,
    resync_revolute_rad=0.01,
    resync_prismatic_m=0.001,
    max_step_s=0.02,
    setpoint_lag_s=0.01,
    resync_speed_margin=1.5,
)


@pytest.fixture
def bridge():
    return ServoJvIntegrator(PsmKinematics.from_config(), CFG)


Q0 = np.array([0.1, -0.2, 0.12, 0.3, 0.1, -0.1])


def test_waits_for_setpoint_then_integrates(bridge):
    assert bridge.step(0.0, 0.005).position is None
    bridge.on_setpoint(Q0, 0.0)
    qdot = np.array([0.1, 0.0, 0.01, -0.2, 0.0, 0.3])
    t = 0.0
    for _ in range(10):
        bridge.on_velocity(qdot, t)
        bridge.on_setpoint(bridge.q_cmd if bridge.q_cmd is not None else Q0, t)
        cmd = bridge.step(t, 0.005)
        t += 0.005
    np.testing.assert_allclose(cmd.position, Q0 + 10 * 0.005 * qdot, atol=1e-12)
    np.testing.assert_allclose(cmd.velocity, qdot, atol=1e-12)


def test_stale_velocity_holds_position(bridge):
    bridge.on_setpoint(Q0, 0.0)
    bridge.on_velocity(np.full(6, 0.1), 0.0)
    bridge.step(0.0, 0.005)
    bridge.on_setpoint(bridge.q_cmd, 0.2)
    cmd = bridge.step(0.2, 0.005)  # command is 0.2 s old > 0.05 s
    assert cmd.status.startswith("hold")
    np.testing.assert_array_equal(cmd.velocity, np.zeros(6))


def test_resyncs_when_setpoint_moves_away(bridge):
    bridge.on_setpoint(Q0, 0.0)
    bridge.step(0.0, 0.005)
    moved = Q0 + np.array([0.0, 0.05, 0.0, 0.0, 0.0, 0.0])
    bridge.on_setpoint(moved, 0.01)
    cmd = bridge.step(0.01, 0.005)
    np.testing.assert_allclose(cmd.position, moved)


def test_limits_hold(bridge):
    kin = bridge.kin
    q = kin.upper - 1e-4
    bridge.on_setpoint(q, 0.0)
    bridge.on_velocity(kin.max_velocity * 5.0, 0.0)  # too fast, towards the upper limits
    cmd = bridge.step(0.0, 0.01)
    assert np.all(cmd.position <= kin.upper)
    assert np.all(np.abs(cmd.velocity) <= kin.max_velocity + 1e-12)


def test_bad_input_raises(bridge):
    with pytest.raises(ShapeError):
        bridge.on_velocity(np.zeros(5), 0.0)
    with pytest.raises(NonFiniteError):
        bridge.on_velocity([0, 0, np.nan, 0, 0, 0], 0.0)
    bridge.on_setpoint(Q0, 1.0)
    with pytest.raises(OutOfOrderError):
        bridge.on_setpoint(Q0, 0.5)


def run_lagging_console(bridge, qdot, duration_s, jump=None):
    """Bridge at 200 Hz; a console at 100 Hz whose setpoint_js is the command it received one
    publish period earlier (the dVRK's lag). ``jump``: (time, offset) when another client commands
    the arm ``offset`` away from where it is (without lag). Returns the servo_jp positions sent."""
    dt, period = 0.005, 0.01
    sent, arm = [], [(0.0, Q_WRIST)]  # (time the console uses it from, position)
    bridge.on_setpoint(Q_WRIST, 0.0)
    t, next_pub = 0.0, period
    while t < duration_s:
        bridge.on_velocity(qdot, t)
        cmd = bridge.step(t, dt)
        sent.append(cmd.position)
        arm.append((t + period, cmd.position))
        t = round(t + dt, 9)
        if jump is not None and jump[0] <= t < jump[0] + dt:
            current = max((e for e in arm if e[0] <= t), key=lambda e: e[0])[1]
            arm.append((t, current + jump[1]))
        if t >= next_pub - 1e-9:  # publishes the latest command in effect
            bridge.on_setpoint(max((e for e in arm if e[0] <= t), key=lambda e: e[0])[1], t)
            next_pub += period
    return np.array(sent)


Q_WRIST = np.array([0.1, -0.2, 0.12, -3.5, -1.2, -1.2])
FAST = np.array([0.0, 0.0, 0.0, 8.0, 8.0, 8.0])  # roll, wrist pitch and yaw at 8 rad/s


def test_lagging_setpoint_at_8_rad_s_does_not_resync():
    kin = PsmKinematics.from_config()
    bridge = ServoJvIntegrator(kin, CFG)
    sent = run_lagging_console(bridge, FAST, 0.25)  # wrist: -1.2 -> +0.8 rad
    assert bridge.resyncs == 0
    assert np.all(np.diff(sent[:, 3:], axis=0) > 0.0)  # every tick forward, never a jump back
    np.testing.assert_allclose(sent[-1, 3:], Q_WRIST[3:] + 8.0 * 0.005 * len(sent))


def test_fixed_threshold_resyncs_and_jumps_back_at_8_rad_s():
    """The threshold without the speed term (margin 0) is what the dVRK lag defeats."""
    kin = PsmKinematics.from_config()
    bridge = ServoJvIntegrator(kin, dataclasses.replace(CFG, resync_speed_margin=0.0))
    sent = run_lagging_console(bridge, FAST, 0.25)
    assert bridge.resyncs > 5
    # each resync goes back to a setpoint two ticks old: the wrist moves at half the speed
    travel = sent[-1, 5] - Q_WRIST[5]
    assert travel < 0.75 * 8.0 * 0.005 * len(sent)


def test_real_divergence_at_speed_still_resyncs():
    kin = PsmKinematics.from_config()
    bridge = ServoJvIntegrator(kin, CFG)
    jump = np.array([0.0, 0.0, 0.0, 0.0, 0.0, -0.5])  # another client moves wrist yaw 0.5 rad
    sent = run_lagging_console(bridge, FAST, 0.2, jump=(0.1, jump))
    assert bridge.resyncs == 1
    k = int(0.1 / 0.005)
    # at the first setpoint after the move the command follows the moved arm
    assert np.min(np.diff(sent[k - 1 : k + 4, 5])) < -0.4
    np.testing.assert_allclose(np.diff(sent[-5:, 3]), 8.0 * 0.005)  # and goes on at speed


def test_allowed_gap_grows_with_speed_and_setpoint_age():
    kin = PsmKinematics.from_config()
    bridge = ServoJvIntegrator(kin, CFG)
    bridge.on_setpoint(Q0, 0.0)
    np.testing.assert_allclose(bridge.allowed_gap(0.0, 0.005)[5], 0.01)  # at rest: fixed
    bridge.on_velocity(FAST, 0.0)
    bridge.step(0.0, 0.005)
    gap = bridge.allowed_gap(0.0, 0.005)
    np.testing.assert_allclose(gap[5], 0.01 + 1.5 * (0.01 + 0.005) * 8.0)
    np.testing.assert_allclose(gap[:3], [0.01, 0.01, 0.001])  # joints at rest keep the fixed gap
    assert bridge.allowed_gap(0.02, 0.005)[5] > gap[5]  # an older setpoint lags more


def test_late_ticks_integrate_the_elapsed_time_up_to_max_step(bridge):
    bridge.on_setpoint(Q0, 0.0)
    qdot = np.array([0.0, 0.0, 0.0, 1.0, 0.0, 0.0])
    bridge.on_velocity(qdot, 0.0)
    first = bridge.tick(0.0, 0.005).position[3]  # first tick: the nominal period
    np.testing.assert_allclose(first, Q0[3] + 0.005)
    bridge.on_velocity(qdot, 0.012)
    np.testing.assert_allclose(bridge.tick(0.012, 0.005).position[3], first + 0.012)  # 12 ms late
    bridge.on_velocity(qdot, 0.040)
    bridge.on_setpoint(bridge.q_cmd, 0.040)
    np.testing.assert_allclose(bridge.tick(0.040, 0.005).position[3], first + 0.012 + 0.02)  # cap
