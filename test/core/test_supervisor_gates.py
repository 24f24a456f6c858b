"""The supervisor's core gates: tool type, pre-engage names, interruptions, tracker confidence."""

import math

import numpy as np
import pytest

from rcm_control.controllers import ControllerConfig, make_controller
from rcm_control.exceptions import ConfigError, InputError, NonFiniteError, ShapeError
from rcm_control.kinematics import PsmKinematics
from rcm_control.lumped_error import LumpedEstimate
from rcm_control.safety import SafetyLimits
from rcm_control.supervisor import (
    TOOL_NOT_ENGAGED,
    ArmStateGate,
    Confidence,
    ConfidenceConfig,
    ConfidenceGate,
    ControlSupervisor,
    Status,
    SupervisorConfig,
    covariance_stds,
)

KIN = PsmKinematics.from_config("psm_classic", "lnd_400006")
# the shipped supervisor with short timeouts and divergence window: tests step few cycles
SUP_CFG = SupervisorConfig.from_yaml(
    joint_state_timeout_s=0.05,
    tracker_timeout_s=0.2,
    goal_tolerance_rad=0.01,
    divergence_cycles=20,
)
CONF_CFG = ConfidenceConfig(
    confidence_reached_pos_std_m=0.002,
    confidence_reached_rot_std_rad=0.03,
    confidence_hold_pos_std_m=0.01,
    confidence_hold_rot_std_rad=0.1,
    confidence_timeout_s=0.2,
    confidence_before_covariance="report",
)
QS = np.array([0.1, -0.1, 0.12, 0.2, 0.1, -0.1])
FAR = KIN.tip_pose(QS + np.array([0.05, -0.03, 0.01, 0.1, 0.05, 0.05]))
AT = KIN.tip_pose(QS)  # the goal where the tool is: reached on the first step
ENGAGED = tuple(KIN.joint_names)
PRE_ENGAGE = ("yaw", "pitch", "insertion", "disc_1", "disc_2", "disc_3", "disc_4")


def supervisor(confidence=None, require=True):
    ctrl = make_controller("rr", KIN, ControllerConfig.from_yaml(), np.eye(4))
    gate = ArmStateGate(require)
    sup = ControlSupervisor(
        KIN, ctrl, SafetyLimits.from_kinematics(KIN), SUP_CFG, np.eye(4), gate, confidence
    )
    return sup, gate


def tick(sup, t):
    sup.on_joints(QS, t)
    sup.on_estimate(LumpedEstimate.identity(KIN), t)
    return sup.step(t, 0.005)


def ready(gate):
    gate.on_operating_state("ENABLED", True, False)


def cov(pos_std_m, rot_std_rad):
    """A covariance whose largest position/rotation std is the given one (other axes smaller)."""
    d = np.array([pos_std_m, 0.5 * pos_std_m, 0.2 * pos_std_m, rot_std_rad, 0.3 * rot_std_rad, 0])
    Q = np.linalg.qr(np.random.default_rng(3).normal(size=(3, 3)))[0]
    C = np.zeros((6, 6))
    C[:3, :3] = Q @ np.diag(d[:3] ** 2) @ Q.T  # rotated: the std is an eigenvalue, not a diagonal
    C[3:, 3:] = Q.T @ np.diag(d[3:] ** 2) @ Q
    return C


# ---------------------------------------------------------------------- tool type
def test_tool_mismatch_is_refused_by_the_core_gate_and_names_both_tools():
    sup, gate = supervisor()
    ready(gate)
    sup.set_goal(FAR)
    assert tick(sup, 0.0).qdot.any()
    err = gate.on_tool_type("LARGE_NEEDLE_DRIVER:420006[..]", "lnd_400006")
    assert err is not None and "420006" in err and "lnd_400006" in err
    out = tick(sup, 0.005)
    assert out.status is Status.TOOL_MISMATCH and not out.qdot.any()
    assert "lnd_400006" in out.reason and "goal dropped" in out.reason
    assert gate.on_tool_type("PROGRASP_FORCEPS:420093", "lnd_400006") is not None  # unknown
    assert "LARGE_NEEDLE_DRIVER:400006" in tick(sup, 0.01).reason  # the known names are listed
    assert gate.on_tool_type("LARGE_NEEDLE_DRIVER:400006", "config/tool/lnd_400006.yaml") is None
    assert tick(sup, 0.015).status is Status.NO_GOAL  # back, but the goal needs sending again
    sup.set_goal(FAR)
    assert tick(sup, 0.02).status is Status.OK


# ---------------------------------------------------------------------- pre-engage names
def test_pre_engage_disc_names_give_no_command_until_the_tool_is_engaged():
    sup, gate = supervisor()
    ready(gate)
    sup.set_goal(FAR)
    assert not gate.on_joint_names(PRE_ENGAGE)
    out = tick(sup, 0.0)
    assert out.status is Status.ARM_NOT_READY and not out.qdot.any()
    assert out.reason.startswith(TOOL_NOT_ENGAGED)
    assert np.isfinite(out.qdot).all()
    assert not gate.on_joint_names(PRE_ENGAGE)  # repeated names: same answer
    assert gate.on_joint_names(ENGAGED)
    assert tick(sup, 0.005).status is Status.NO_GOAL
    sup.set_goal(FAR)
    assert tick(sup, 0.01).status is Status.OK


# ---------------------------------------------------------------------- interruptions
@pytest.mark.parametrize(
    "away",
    [
        lambda g: g.on_operating_state("DISABLED", True, False),
        lambda g: g.on_operating_state("PAUSED", True, False),
        lambda g: g.on_operating_state("FAULT", True, False),
        lambda g: g.on_operating_state("ENABLED", True, True),
        lambda g: g.on_error("PSM1: tracking error"),
        lambda g: g.on_joint_names(PRE_ENGAGE),
        lambda g: g.on_tool_type("LARGE_NEEDLE_DRIVER:420006", "lnd_400006"),
    ],
)
def test_an_interruption_between_two_steps_still_voids_the_goal(away):
    sup, gate = supervisor()
    ready(gate)
    gate.on_joint_names(ENGAGED)
    gate.on_tool_type("LARGE_NEEDLE_DRIVER:400006", "lnd_400006")
    sup.set_goal(FAR)
    assert tick(sup, 0.0).status is Status.OK
    away(gate)  # the arm goes away ... and comes back before the next step
    ready(gate)
    gate.on_joint_names(ENGAGED)
    gate.on_tool_type("LARGE_NEEDLE_DRIVER:400006", "lnd_400006")
    out = tick(sup, 0.005)
    assert out.status is Status.NO_GOAL and not out.qdot.any()
    assert "goal dropped" in out.reason
    sup.set_goal(FAR)
    assert tick(sup, 0.01).status is Status.OK


# ---------------------------------------------------------------------- confidence
def test_covariance_stds_are_the_largest_eigenvalues_of_the_blocks():
    pos, rot = covariance_stds(cov(0.003, 0.02))
    assert pos == pytest.approx(0.003, rel=1e-9) and rot == pytest.approx(0.02, rel=1e-9)
    assert covariance_stds(np.zeros(36)) == (0.0, 0.0)
    with pytest.raises(ShapeError):
        covariance_stds(np.zeros(35))
    with pytest.raises(NonFiniteError):
        covariance_stds(np.full((6, 6), np.nan))
    bad = np.zeros((6, 6))
    bad[0, 0] = -1e-4
    with pytest.raises(InputError, match="negative variance"):
        covariance_stds(bad)


def test_goal_reached_is_withheld_while_the_tracker_is_unconverged():
    conf = ConfidenceGate(CONF_CFG)
    sup, gate = supervisor(conf)
    ready(gate)
    sup.set_goal(AT)
    conf.on_covariance(cov(0.005, 0.01), 0.0)  # position std 5 mm: above 2 mm, below 10 mm
    out = tick(sup, 0.0)
    assert out.status is Status.OK and out.error_pos_m <= SUP_CFG.goal_tolerance_m
    assert "not reported" in out.reason and "5.000 mm" in out.reason
    conf.on_covariance(cov(0.001, 0.05), 0.005)  # rotation std 0.05 rad > 0.03 rad
    assert tick(sup, 0.005).status is Status.OK
    conf.on_covariance(cov(0.001, 0.01), 0.01)  # converged
    out = tick(sup, 0.01)
    assert out.status is Status.GOAL_REACHED, out.reason


def test_above_the_hold_threshold_the_command_is_zero_and_resumes_without_a_new_goal():
    conf = ConfidenceGate(CONF_CFG)
    sup, gate = supervisor(conf)
    ready(gate)
    sup.set_goal(FAR)
    conf.on_covariance(cov(0.02, 0.01), 0.0)
    out = tick(sup, 0.0)
    assert out.status is Status.TRACKER_UNCONVERGED and not out.qdot.any()
    assert "hold" in out.reason
    conf.on_covariance(cov(0.001, 0.2), 0.005)  # rotation above its hold threshold
    assert tick(sup, 0.005).status is Status.TRACKER_UNCONVERGED
    conf.on_covariance(cov(0.001, 0.01), 0.01)
    out = tick(sup, 0.01)
    assert out.status is Status.OK and out.qdot.any()  # the goal was kept


@pytest.mark.parametrize(
    ("before", "expected"),
    [
        ("report", Status.GOAL_REACHED),
        ("withhold", Status.OK),
        ("hold", Status.TRACKER_UNCONVERGED),
    ],
)
def test_before_any_covariance_the_parameter_decides(before, expected):
    import dataclasses

    conf = ConfidenceGate(dataclasses.replace(CONF_CFG, confidence_before_covariance=before))
    sup, gate = supervisor(conf)
    ready(gate)
    sup.set_goal(AT)
    out = tick(sup, 0.0)
    assert out.status is expected, out.reason
    assert conf.check(0.0)[1] == "no tracker covariance yet"


def test_a_stale_covariance_withholds_goal_reached():
    conf = ConfidenceGate(CONF_CFG)
    sup, gate = supervisor(conf)
    ready(gate)
    sup.set_goal(AT)
    conf.on_covariance(cov(0.001, 0.01), 0.0)
    assert tick(sup, 0.1).status is Status.GOAL_REACHED
    out = tick(sup, 0.25)  # covariance 0.25 s old > 0.2 s
    assert out.status is Status.OK and "covariance age" in out.reason
    assert conf.check(0.25)[0] is Confidence.WITHHOLD


def test_bad_covariances_change_nothing():
    conf = ConfidenceGate(CONF_CFG)
    conf.on_covariance(cov(0.001, 0.01), 1.0)
    for bad in (np.zeros(5), np.full(36, np.inf)):
        with pytest.raises(InputError):
            conf.on_covariance(bad, 2.0)
    with pytest.raises(InputError):  # out of order
        conf.on_covariance(cov(0.05, 0.5), 0.5)
    assert conf.check(1.0)[0] is Confidence.CONVERGED
    assert math.isclose(conf.pos_std_m, 0.001, rel_tol=1e-9)


def test_confidence_config_rejects_a_hold_threshold_below_the_reached_one():
    import dataclasses

    with pytest.raises(ConfigError, match="confidence_hold_pos_std_m"):
        dataclasses.replace(CONF_CFG, confidence_hold_pos_std_m=0.001)
    with pytest.raises(ConfigError, match="confidence_before_covariance"):
        dataclasses.replace(CONF_CFG, confidence_before_covariance="maybe")


# ---------------------------------------------------------------------- fast path = checked path
@pytest.mark.parametrize("name", ["rr", "rr_out_of_view", "ik", "baseline"])
def test_step_valid_gives_the_same_bits_as_the_checked_step(name):
    rng = np.random.default_rng(5)
    a = make_controller(name, KIN, ControllerConfig.from_yaml(), np.eye(4))
    b = make_controller(name, KIN, ControllerConfig.from_yaml(), np.eye(4))
    est = LumpedEstimate.identity(KIN)
    a.reset(QS, est)
    b.reset(QS, est)
    q = QS.copy()
    for _ in range(20):
        goal = KIN.tip_pose(KIN.clip(QS + rng.uniform(-0.05, 0.05, KIN.n)))
        x, y = a.step(q, est, goal, 0.005), b.step_valid(q, est, goal, 0.005)
        assert np.array_equal(x.qdot, y.qdot)
        assert (x.error_pos_m, x.error_rot_rad) == (y.error_pos_m, y.error_rot_rad)
        q = KIN.clip(q + 0.005 * x.qdot)
