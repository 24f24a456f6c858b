"""The plausibility gate: reading jumps and wild estimates hold the arm until a new goal.

Stamps from the future stop it (not latched).
"""

import dataclasses
import math

import numpy as np
import pytest

from rcm_control.config import from_node_yaml
from rcm_control.controllers import ControllerConfig, make_controller
from rcm_control.exceptions import ImplausibleInputError
from rcm_control.kinematics import PsmKinematics
from rcm_control.linalg import exp3
from rcm_control.lumped_error import LumpedEstimate
from rcm_control.plausibility import PlausibilityConfig, PlausibilityGate
from rcm_control.safety import SafetyLimits
from rcm_control.supervisor import ControlSupervisor, Status, SupervisorConfig

KIN = PsmKinematics.from_config("psm_classic", "lnd_400006")
# the shipped supervisor with short timeouts and divergence window: tests step few cycles
SUP_CFG = SupervisorConfig.from_yaml(
    joint_state_timeout_s=0.05,
    tracker_timeout_s=0.2,
    goal_tolerance_rad=0.01,
    divergence_cycles=20,
)
CFG = from_node_yaml(PlausibilityConfig, "controller_node", "rcm_controller")
QS = np.array([0.1, -0.1, 0.12, 0.2, 0.1, -0.1])
DT = 0.01  # 100 Hz readings


def supervisor():
    ctrl = make_controller("rr", KIN, ControllerConfig.from_yaml(), np.eye(4))
    prismatic = np.arange(KIN.n) == KIN.insertion_index
    gate = PlausibilityGate(CFG, prismatic)
    sup = ControlSupervisor(
        KIN, ctrl, SafetyLimits.from_kinematics(KIN), SUP_CFG, np.eye(4), plausibility=gate
    )
    return sup, gate


def estimate(dp=(0.0, 0.0, 0.0), rot=(0.0, 0.0, 0.0)):
    T = np.eye(4)
    T[:3, :3] = exp3(np.array(rot, dtype=float))
    T[:3, 3] = dp
    return dataclasses.replace(LumpedEstimate.identity(KIN), T_bminus_bplus=T)


def moving_start():
    """A supervisor streaming towards a goal 5 mm away at t = 0.1 s."""
    sup, gate = supervisor()
    sup.on_joints(QS, 0.0)
    sup.on_estimate(estimate(), 0.0)
    goal = KIN.tip_pose(QS)
    goal[:3, 3] += [0.005, 0.0, 0.0]
    sup.set_goal(goal)
    return sup, gate, goal


def test_readings_that_follow_the_commands_pass_and_a_jump_latches_until_a_new_goal():
    sup, gate, goal = moving_start()
    q, t = QS.copy(), 0.0
    for _ in range(20):  # the arm moves at 1.9 x the command (margin 2): plausible
        sup.on_joints(q, t)
        sup.on_estimate(estimate(), t)
        cmd = sup.step(t, DT)
        assert cmd.status.moving, cmd.reason
        t += DT
        q = q + 0.95 * CFG.reading_speed_margin * cmd.qdot * DT
    assert gate.latched is None
    jumped = q.copy()
    jumped[3] += 0.0873  # the roll reading jumps 5 deg in one 10 ms message
    with pytest.raises(ImplausibleInputError, match="roll") as err:
        sup.on_joints(jumped, t + DT)
    assert err.value.change > 0.08
    sup.on_estimate(estimate(), t + DT)
    cmd = sup.step(t + DT, 0.005)
    assert cmd.status is Status.IMPLAUSIBLE_INPUT and not cmd.qdot.any()
    assert "new goal" in cmd.reason
    # the new value persists: accepted now (compared with the refused one), still held
    sup.on_joints(jumped, t + 2 * DT)
    sup.on_estimate(estimate(), t + 2 * DT)
    assert sup.step(t + 2 * DT, 0.005).status is Status.IMPLAUSIBLE_INPUT
    sup.set_goal(goal)  # the user decides
    assert sup.step(t + 2 * DT, 0.005).status.moving


@pytest.mark.parametrize(
    ("dp", "rot", "what"),
    [
        ((0.05, 0.0, 0.0), (0.0, 0.0, 0.0), "translation"),
        ((0.0, 0.0, 0.0), (0.0, 0.0, math.radians(30)), "rotation"),
    ],
)  # fmt: skip
def test_a_wild_estimate_is_refused_and_holds_the_arm(dp, rot, what):
    sup, _, _ = moving_start()
    sup.on_joints(QS, 0.03)
    sup.on_estimate(estimate((0.001, 0.0, 0.0)), 0.033)  # 1 mm in 33 ms: plausible
    assert sup.step(0.033, 0.005).status.moving
    with pytest.raises(ImplausibleInputError, match=what):
        sup.on_estimate(estimate(dp, rot), 0.066)
    cmd = sup.step(0.066, 0.005)
    assert cmd.status is Status.IMPLAUSIBLE_INPUT and not cmd.qdot.any()
    # the refused estimate was not used
    assert np.allclose(sup.estimate.T_bminus_bplus[:3, 3], [0.001, 0.0, 0.0])


def test_slow_estimate_drift_is_plausible():
    sup, gate, _ = moving_start()
    t = 0.0
    for k in range(1, 60):  # 10 mm/s and 0.2 rad/s at 30 Hz: within the configured rates
        t = k / 30.0
        sup.on_estimate(estimate((0.01 * t, 0.0, 0.0), (0.0, 0.2 * t, 0.0)), t)
    assert gate.latched is None


def test_stamps_from_the_future_stop_the_arm_naming_the_clock():
    sup, gate, _ = moving_start()
    ahead = 0.5
    sup.on_joints(QS, 1.0 + ahead)
    sup.on_estimate(estimate(), 1.0)
    cmd = sup.step(1.0, 0.005)
    assert cmd.status is Status.STALE_JOINTS and not cmd.qdot.any()
    assert "ahead" in cmd.reason and "synchronised" in cmd.reason
    assert gate.latched is None  # not latched: it ends when the clocks agree
