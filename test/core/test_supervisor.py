"""The supervisor: fresh inputs, out-of-order stamps, goal checks, divergence, safe commands."""

import math

import numpy as np
import pytest

from rcm_control.controllers import ControllerConfig, make_controller
from rcm_control.exceptions import (
    NonFiniteError,
    OutOfOrderError,
    ShapeError,
    WorkspaceError,
)
from rcm_control.kinematics import PsmKinematics
from rcm_control.lumped_error import LumpedEstimate
from rcm_control.safety import SafetyLimits
from rcm_control.supervisor import (
    ControlSupervisor,
    DivergenceMonitor,
    Status,
    SupervisorConfig,
    check_workspace,
)

KIN = PsmKinematics.from_config()
# the shipped supervisor with short timeouts and divergence window: tests step few cycles
CFG = SupervisorConfig.from_yaml(
    joint_state_timeout_s=0.05,
    tracker_timeout_s=0.2,
    goal_tolerance_rad=0.01,
    divergence_cycles=20,
)
Q = np.array([0.1, -0.1, 0.12, 0.2, 0.1, -0.1])
DT = 0.005


def supervisor(controller="rr", cfg=CFG):
    ctrl_cfg = ControllerConfig.from_yaml()
    ctrl = make_controller(controller, KIN, ctrl_cfg, np.eye(4))
    return ControlSupervisor(KIN, ctrl, SafetyLimits.from_kinematics(KIN), cfg, np.eye(4))


def goal_from(q):
    return KIN.tip_pose(q)


def ready(sup, t=0.0):
    sup.on_joints(Q, t)
    sup.on_estimate(LumpedEstimate.identity(KIN), t)


def test_waits_for_inputs_and_goal():
    sup = supervisor()
    assert sup.step(0.0, DT).status is Status.WAITING_JOINTS
    sup.on_joints(Q, 0.0)
    assert sup.step(0.0, DT).status is Status.WAITING_TRACKER
    sup.on_estimate(LumpedEstimate.identity(KIN), 0.0)
    out = sup.step(0.0, DT)
    assert out.status is Status.NO_GOAL and not out.qdot.any()


def test_moves_towards_goal_then_reports_reached():
    sup = supervisor()
    ready(sup)
    q_goal = Q + np.array([0.05, -0.03, 0.01, 0.1, 0.05, 0.05])
    sup.set_goal(goal_from(q_goal))
    q, t = Q.copy(), 0.0
    for _ in range(400):
        out = sup.step(t, DT)
        assert np.isfinite(out.qdot).all()
        assert np.all(np.abs(out.qdot) <= KIN.max_velocity + 1e-12)
        q = q + out.qdot * DT
        t += DT
        sup.on_joints(q, t)
        sup.on_estimate(LumpedEstimate.identity(KIN), t)
    assert out.status is Status.GOAL_REACHED
    # reached after ~20 steps; the remaining 380 remove 1/6 of the error each (exact estimate):
    # the reported error is at the rounding floor, far below the 5e-4 m goal tolerance
    assert out.error_pos_m < 1e-9


def test_stale_inputs_give_zero_velocity():
    sup = supervisor()
    ready(sup)
    sup.set_goal(goal_from(Q + 0.05))
    assert sup.step(0.01, DT).qdot.any()
    out = sup.step(0.06, DT)  # joints 0.06 s old > 0.05 s
    assert out.status is Status.STALE_JOINTS and not out.qdot.any()
    sup.on_joints(Q, 0.3)
    out = sup.step(0.3, DT)  # tracker 0.3 s old > 0.2 s
    assert out.status is Status.STALE_TRACKER and not out.qdot.any()
    sup.on_estimate(LumpedEstimate.identity(KIN), 0.3)
    assert sup.step(0.3, DT).status is Status.OK  # recovers


def test_out_of_order_and_malformed_inputs_are_rejected():
    sup = supervisor()
    ready(sup, 1.0)
    with pytest.raises(OutOfOrderError):
        sup.on_joints(Q, 0.5)
    with pytest.raises(NonFiniteError):
        sup.on_joints([0, np.nan, 0.1, 0, 0, 0], 2.0)
    with pytest.raises(ShapeError):
        sup.on_joints(Q[:5], 2.0)
    with pytest.raises(ShapeError):
        sup.on_estimate(LumpedEstimate(np.eye(4), np.zeros(3)), 2.0)
    np.testing.assert_array_equal(sup.q_read, Q)  # the bad messages changed nothing


def test_goal_outside_workspace_is_rejected():
    sup = supervisor()
    ready(sup)
    far = np.eye(4)
    far[:3, 3] = [0.0, 0.0, -0.5]  # 0.5 m below the RCM: beyond the insertion range
    with pytest.raises(WorkspaceError, match="distance from the RCM"):
        sup.set_goal(far)
    side = np.eye(4)
    side[:3, 3] = [0.0, 0.15, -0.05]  # needs a pitch far beyond +-53 deg
    with pytest.raises(WorkspaceError, match="pitch"):
        sup.set_goal(side)
    check_workspace(KIN, goal_from(Q), 0.0)  # a reachable pose passes


def test_divergence_monitor_stops_motion():
    mon = DivergenceMonitor(margin=0.01, cycles=3)
    for e in (0.05, 0.03, 0.035, 0.02):  # noise within the margin is fine
        assert not mon.update(e)
    for e in (0.04, 0.05, 0.06):
        diverged = mon.update(e)
    assert diverged
    mon.reset()
    assert not mon.update(math.inf) and not mon.diverged


def test_diverging_loop_is_stopped():
    """A roll reading error beyond 90 deg makes RR push the wrong way: the supervisor stops it."""
    sup = supervisor("rr_out_of_view")
    e = np.zeros(KIN.n)
    e[3] = math.radians(150.0)
    q_read = Q.copy()
    q_goal = Q + np.array([0.1, 0.1, 0.0, 0.0, 0.0, 0.0])
    from rcm_control.lumped_error import lumped_transform

    T_goal = KIN.nb_pose(q_goal + e)
    t = 0.0
    statuses = []
    for _ in range(400):
        est = LumpedEstimate(lumped_transform(KIN, q_read, q_read + e, np.eye(4)), np.zeros(2))
        sup.on_joints(q_read, t)
        sup.on_estimate(est, t)
        if sup.T_c_goal is None:
            sup.set_goal(T_goal)
        out = sup.step(t, DT)
        statuses.append(out.status)
        q_read = KIN.clip(q_read + out.qdot * DT)
        t += DT
    assert Status.DIVERGED in statuses
    assert not out.qdot.any()


def test_a_new_goal_already_within_tolerance_is_reported_after_a_newer_estimate():
    """goal_reached carries no goal: a new goal the tool already sits at is first reported ok,
    so a user can tell its flag from the last goal's, and reached on the next estimate."""
    sup = supervisor()
    ready(sup)
    sup.set_goal(goal_from(Q))
    out = sup.step(0.0, DT)
    assert out.status is Status.OK
    assert "no tracker estimate since the goal came" in out.reason
    sup.on_estimate(LumpedEstimate.identity(KIN), 0.0)  # the same image again
    assert sup.step(0.0, DT).status is Status.OK
    sup.on_joints(Q, 0.01)
    sup.on_estimate(LumpedEstimate.identity(KIN), 0.01)
    assert sup.step(0.01, DT).status is Status.GOAL_REACHED
    sup.set_goal(goal_from(Q))  # a second goal at the same pose: again withheld until a new one
    assert sup.step(0.01, DT).status is Status.OK
    sup.on_joints(Q, 0.02)
    sup.on_estimate(LumpedEstimate.identity(KIN), 0.02)
    assert sup.step(0.02, DT).status is Status.GOAL_REACHED


def test_goal_reached_waits_for_an_estimate_seen_at_the_current_pose():
    """The arm moved 2 mm since the estimate's image: the goal is within tolerance by the
    estimate but not reported until an estimate of an image at the current pose comes."""
    sup = supervisor()
    q_then = Q.copy()
    sup.on_joints(q_then, 0.0)
    sup.on_estimate(LumpedEstimate.identity(KIN), 0.0)
    q_now = Q + np.array([0.0, 0.0, 0.002, 0.0, 0.0, 0.0])  # 2 mm of insertion
    sup.on_joints(q_now, 0.01)
    sup.set_goal(goal_from(q_now))
    assert sup.moved_since_estimate() == pytest.approx(0.002, rel=1e-6)
    out = sup.step(0.01, DT)
    assert out.status is Status.OK
    assert "moved 2.00 mm since the estimate's image" in out.reason
    sup.on_estimate(LumpedEstimate.identity(KIN), 0.01)
    assert sup.step(0.01, DT).status is Status.GOAL_REACHED
    # an estimate whose image time no kept reading covers counts as seen elsewhere
    sup.on_estimate(LumpedEstimate.identity(KIN), 0.01 + 2 * CFG.joint_state_timeout_s)
    assert sup.moved_since_estimate() == math.inf
