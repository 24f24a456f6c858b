"""The controller process: the confidence gate on a published covariance, servo_jp output to the mock.

This process plays the tracker (an exact, identity lumped estimate) and, for the confidence test,
the arm; the tracker node's own covariance is another node's work, so a covariance is published
here.
"""

import time

import numpy as np
import pytest
import rclpy
from crtk_msgs.msg import OperatingState
from geometry_msgs.msg import PoseStamped, PoseWithCovarianceStamped, TransformStamped
from rclpy.qos import DurabilityPolicy, QoSProfile
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool, String

from rcm_control.camera import load_hand_eye
from rcm_control.kinematics import PsmKinematics
from rcm_control.nodes import conversions as cv
from rcm_control.nodes.launch import NodeProcess

pytestmark = [pytest.mark.ros, pytest.mark.slow]
KIN = PsmKinematics.from_config()
T_C_B = load_hand_eye()[1]  # the calibrated hand-eye: goals and estimates in the camera frame
#: Timeouts wide enough for a loaded 2-core machine (a stall of this process is not the test's subject).
WIDE_TIMEOUTS = ["-p", "joint_state_timeout_s:=2.0", "-p", "tracker_timeout_s:=2.0"]
WIDE_TIMEOUTS += ["-p", "confidence_timeout_s:=2.0"]
SERVO_JP_ARGS = ["-p", "output:=servo_jp", "-p", "mode:=event", "-p", "enable_on_start:=true"]
LATCHED = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)


class Probe:
    """Tracker stand-in (identity estimate, optional covariance) and listener."""

    def __init__(self, ctx, executor, name):
        n = self.node = rclpy.create_node(name, context=ctx)
        self.ex = executor
        executor.add_node(n)
        self.q = None
        self.status, self.reached, self.jp, self.jv, self.errors = "", [], [], [], []
        self.state = None
        n.create_subscription(JointState, "/PSM1/measured_js", self._on_js, 10)
        n.create_subscription(String, "/rcm_controller/status", self._on_status, 50)
        n.create_subscription(Bool, "/rcm_controller/goal_reached", self._on_reached, 50)
        n.create_subscription(JointState, "/PSM1/servo_jp", self.jp.append, 100)
        n.create_subscription(JointState, "/PSM1/servo_jv", self.jv.append, 100)
        n.create_subscription(String, "/PSM1/error", lambda m: self.errors.append(m.data), LATCHED)
        n.create_subscription(OperatingState, "/PSM1/operating_state", self._on_state, LATCHED)
        self.pub_goal = n.create_publisher(PoseStamped, "/rcm_controller/goal", 10)
        self.pub_js = n.create_publisher(JointState, "/PSM1/measured_js", 10)
        self.pub_lumped = n.create_publisher(TransformStamped, "/rcm_tracker/lumped_error", 10)
        self.pub_corr = n.create_publisher(JointState, "/rcm_tracker/in_view_correction", 10)
        self.pub_cov = n.create_publisher(
            PoseWithCovarianceStamped, "/rcm_tracker/lumped_error_covariance", 10
        )
        self.cov_std = None  # (position std [m], rotation std [rad]) to publish, or None
        self.statuses = []

    def _on_js(self, m):
        self.q = np.array(m.position)

    def _on_status(self, m):
        self.status = m.data
        self.statuses.append(m.data)

    def _on_reached(self, m):
        self.reached.append(m.data)

    def _on_state(self, m):
        self.state = (m.state, m.is_homed, m.is_busy)

    def estimate(self):
        t = time.time()
        self.pub_lumped.publish(cv.transform_stamped(t, "b-", "b+", np.eye(4)))
        self.pub_corr.publish(cv.corrections_to_msg(t, KIN, np.zeros(KIN.n_in), 0.0))
        if self.cov_std is not None:
            msg = PoseWithCovarianceStamped(header=cv.header(t, "b-"))
            pos, rot = self.cov_std
            msg.pose.covariance = np.diag([pos**2] * 3 + [rot**2] * 3).reshape(36).tolist()
            self.pub_cov.publish(msg)

    def spin(self, seconds=None, until=None, timeout=30.0, every=None):
        """Spin; ``every()`` at 100 Hz; the tracker estimate at 50 Hz."""
        end = time.monotonic() + (seconds if seconds is not None else timeout)
        next_fast = next_est = time.monotonic()
        while time.monotonic() < end:
            if until is not None and until():
                return True
            now = time.monotonic()
            if now >= next_est:
                self.estimate()
                next_est = now + 0.02
            if every is not None and now >= next_fast:
                every()
                next_fast = now + 0.01
            self.ex.spin_once(timeout_sec=0.002)
        return until() if until is not None else True

    def goal_at(self, q):
        self.pub_goal.publish(
            cv.pose_stamped(0.0, "/endoscope/left_frame", T_C_B @ KIN.tip_pose(q))
        )


def test_goal_reached_waits_for_a_converged_covariance(domain_id, ros_context, executor, tmp_path):
    ctrl = NodeProcess(
        "rcm_control.nodes.controller_node",
        domain_id,
        ["-p", "require_operating_state:=false", "-p", "mode:=event", *WIDE_TIMEOUTS],
        tmp_path / "ctrl.log",
    ).start()
    try:
        p = Probe(ros_context, executor, "confidence_probe")
        q = np.array([0.05, -0.05, 0.12, 0.1, 0.05, -0.05])

        def arm():
            p.pub_js.publish(cv.joint_state(time.time(), list(KIN.joint_names), q))

        assert p.spin(until=lambda: p.status.startswith("no_goal"), timeout=60, every=arm), (
            p.status
        )
        assert p.pub_goal.get_subscription_count() > 0
        p.cov_std = (
            0.005,
            0.01,
        )  # position std 5 mm: above the 2 mm of config/controller_node.yaml
        p.spin(0.3, every=arm)
        p.goal_at(q)  # where the tool already is: within tolerance from the first step
        assert p.spin(until=lambda: "not reported" in p.status, timeout=10, every=arm), p.status
        p.reached.clear()
        p.statuses.clear()
        p.spin(1.5, every=arm)
        assert p.reached and not any(p.reached), "goal_reached while the tracker is unconverged"
        assert all(not s.startswith("goal_reached") for s in p.statuses), p.statuses
        assert any(s.startswith("ok") and "5.000 mm" in s for s in p.statuses), p.statuses
        p.cov_std = (0.0005, 0.005)  # converged
        assert p.spin(until=lambda: p.reached and p.reached[-1], timeout=10, every=arm), p.status
        assert p.status.startswith("goal_reached"), p.status
        p.cov_std = (0.05, 0.01)  # 50 mm: above the hold threshold, zero command
        assert p.spin(
            until=lambda: p.status.startswith("tracker_unconverged"), timeout=10, every=arm
        ), p.status
        n = len(p.jv)
        p.spin(0.3, every=arm)
        assert len(p.jv) > n and not any(np.any(m.velocity) for m in p.jv[n:])
        assert ctrl.running()
    finally:
        ctrl.stop()


def test_servo_jp_output_moves_the_mock_after_enable_and_home(
    domain_id, ros_context, executor, tmp_path
):
    procs = [
        NodeProcess(
            "rcm_control.nodes.mock_psm_node",
            domain_id,
            ["-p", "camera_rate_hz:=0.0"],  # console DISABLED, not homed, as at power-on
            tmp_path / "mock.log",
        ),
        NodeProcess(
            "rcm_control.nodes.controller_node",
            domain_id,
            [*SERVO_JP_ARGS, *WIDE_TIMEOUTS],
            tmp_path / "ctrl.log",
        ),
    ]
    for proc in procs:
        proc.start()
    try:
        p = Probe(ros_context, executor, "servo_jp_probe")
        assert p.spin(
            until=lambda: p.q is not None and p.state == ("ENABLED", True, False), timeout=60
        ), (p.state, p.status)
        assert not p.jp, "servo_jp before the arm was ready"
        assert p.spin(until=lambda: p.status.startswith("no_goal"), timeout=10), p.status
        q0 = p.q.copy()
        dq = np.array([0.1, -0.08, 0.01, 0.3, 0.2, -0.2])
        p.goal_at(q0 + dq)
        assert p.spin(until=lambda: float(np.abs(p.q - q0).max()) > 0.05, timeout=15), (
            p.status,
            p.q - q0,
        )
        p.spin(1.0)
        assert p.jp and not p.jv, "servo_jp output must not publish servo_jv"
        last = p.jp[-1]
        assert len(last.position) == KIN.n and len(last.velocity) == KIN.n
        assert any(np.any(m.velocity) for m in p.jp), "servo_jp carries the velocity"
        v = np.array([m.velocity for m in p.jp])
        assert np.all(np.abs(v) <= np.array(KIN.max_velocity) + 1e-9)  # rate limited
        pos = np.array([m.position for m in p.jp])
        assert np.all((pos >= KIN.lower - 1e-12) & (pos <= KIN.upper + 1e-12))
        assert not p.errors, p.errors  # no tracking-error FAULT
        assert p.state[0] == "ENABLED"
        moved = np.abs(p.q - q0)
        assert np.dot(p.q - q0, dq) > 0 and moved.max() > 0.05, moved  # toward the goal
        assert all(proc.running() for proc in procs)
    finally:
        for proc in procs:
            proc.stop()


def test_event_mode_steps_on_each_measured_js_and_the_watchdog_stops_on_silence(
    ros_context, executor, spin_until
):
    """In-process: one servo_jv per measured_js; silence -> zero commands; disc_* names refused."""
    from rclpy.parameter import Parameter

    from rcm_control.nodes.controller_node import ControllerNode

    ctrl = ControllerNode(
        context=ros_context,
        parameter_overrides=[
            Parameter("require_operating_state", Parameter.Type.BOOL, False),
            Parameter("mode", Parameter.Type.STRING, "event"),
            Parameter("tracker_timeout_s", Parameter.Type.DOUBLE, 5.0),
            Parameter("rate_hz", Parameter.Type.DOUBLE, 200.0),
            # wide: a stall of this loaded process is not stale joints
            Parameter("joint_state_timeout_s", Parameter.Type.DOUBLE, 0.5),
        ],
    )
    p = Probe(ros_context, executor, "event_probe")
    executor.add_node(ctrl)
    q = np.array([0.05, -0.05, 0.12, 0.1, 0.05, -0.05])
    names = list(KIN.joint_names)
    assert p.spin(until=lambda: p.pub_goal.get_subscription_count() > 0, timeout=10)
    p.spin(0.2)  # a tracker estimate in
    p.goal_at(q + np.array([0.05, 0.0, 0.0, 0.0, 0.0, 0.0]))
    sent = 0

    def arm():
        nonlocal sent
        p.pub_js.publish(cv.joint_state(time.time(), names, q))
        sent += 1

    assert p.spin(until=lambda: p.status.startswith("ok"), timeout=10, every=arm), p.status
    n0, sent0 = len(p.jv), sent
    p.statuses.clear()
    p.spin(1.0, every=arm)
    got, readings = len(p.jv[n0:]), sent - sent0
    # about one command per reading (a timer at rate_hz would send 200 whatever the readings;
    # the watchdog adds a few when this loaded process leaves a gap over 20 ms)
    assert 0.5 * readings <= got <= 1.5 * readings + 5, (got, readings)
    assert sum(1 for m in p.jv[n0:] if np.any(m.velocity)) >= 0.9 * got, set(p.statuses)
    p.jv.clear()
    p.spin(1.5)  # silence: the watchdog steps, stale_joint_states, zero commands
    assert p.status.startswith("stale_joint_states"), p.status
    assert len(p.jv) > 10 and not any(np.any(m.velocity) for m in p.jv[-10:])
    disc = ["yaw", "pitch", "insertion", "disc_1", "disc_2", "disc_3", "disc_4"]
    p.spin(0.5, every=lambda: p.pub_js.publish(cv.joint_state(time.time(), disc, np.zeros(7))))
    assert p.status.startswith("arm_not_ready: tool not engaged (disc_* joint names)"), p.status
    assert not any(np.any(m.velocity) for m in p.jv[-10:])
