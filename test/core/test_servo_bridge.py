"""servo_jv -> servo_jp integration: integrates, holds on stale commands, resyncs, keeps limits."""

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
