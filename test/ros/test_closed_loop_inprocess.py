"""Mock PSM + controller node on one executor, with an exact lumped estimate from the mock's truth.

Covers: convergence to a goal despite out-of-view errors and a hand-eye error, a stale tracker
giving zero velocity from the first cycle past the timeout and recovery, malformed messages
dropped, goals in unknown frames or outside the workspace rejected.
"""

import numpy as np
import pytest
from geometry_msgs.msg import PoseStamped, TransformStamped
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from rcm_control.camera import load_hand_eye
from rcm_control.linalg import inverse
from rcm_control.lumped_error import lumped_transform
from rcm_control.nodes import conversions as cv
from rcm_control.nodes.controller_node import ControllerNode
from rcm_control.nodes.mock_psm_node import MockPsmNode

pytestmark = pytest.mark.ros


class Oracle:
    """Publishes the exact lumped estimate of the mock's hidden errors while ``enabled``."""

    def __init__(self, probe, mock):
        self.mock, self.enabled = mock, True
        self.last_stamp_s = None  # stamp of the last estimate published
        T_c_b, T_c_bminus = load_hand_eye()
        self.T_bminus_b = inverse(T_c_bminus) @ T_c_b
        self.pub_l = probe.create_publisher(TransformStamped, "/rcm_tracker/lumped_error", 10)
        self.pub_c = probe.create_publisher(JointState, "/rcm_tracker/in_view_correction", 10)
        probe.create_timer(1.0 / 30.0, self.tick)
        self.probe = probe

    def tick(self):
        if not self.enabled:
            return
        arm, kin = self.mock.arm, self.mock.kin
        t = self.probe.get_clock().now().nanoseconds * 1e-9
        L = lumped_transform(kin, arm.q_read, arm.q_true, self.T_bminus_b)
        self.pub_c.publish(
            cv.corrections_to_msg(t, kin, arm.e[kin.n_out :], arm.cfg.jaw_reading_error)
        )
        self.pub_l.publish(cv.transform_stamped(t, "b_minus", "b_plus", L))
        self.last_stamp_s = t


@pytest.fixture
def loop(ros_context, executor):
    import rclpy

    mock = MockPsmNode(
        context=ros_context,
        parameter_overrides=[
            Parameter("camera_rate_hz", Parameter.Type.DOUBLE, 0.0),
            Parameter("console_initial_state", Parameter.Type.STRING, "ENABLED"),
            Parameter("console_initial_homed", Parameter.Type.BOOL, True),
        ],
    )
    ctrl = ControllerNode(context=ros_context)
    probe = rclpy.create_node("probe_loop", context=ros_context)
    oracle = Oracle(probe, mock)
    got = {"jv": [], "status": []}
    probe.create_subscription(JointState, "/PSM1/servo_jv", got["jv"].append, 50)
    probe.create_subscription(
        String, "/rcm_controller/status", lambda m: got["status"].append(m.data), 50
    )
    pub_goal = probe.create_publisher(PoseStamped, "/rcm_controller/goal", 10)
    pub_js = probe.create_publisher(JointState, "/PSM1/measured_js", 10)
    for n in (mock, ctrl, probe):
        executor.add_node(n)
    return mock, ctrl, probe, oracle, got, pub_goal, pub_js


def goal_msg(probe, T, frame="/endoscope/left_frame"):
    return cv.pose_stamped(probe.get_clock().now().nanoseconds * 1e-9, frame, T)


def test_converges_despite_joint_and_hand_eye_errors(loop, executor, spin_until):
    mock, _, probe, _, got, pub_goal, _ = loop
    kin, arm = mock.kin, mock.arm
    assert spin_until(executor, lambda: any(s.startswith("no_goal") for s in got["status"]), 10)
    q_goal_true = arm.q_true + np.array([0.08, -0.06, 0.015, 0.3, 0.2, -0.2])
    T_c_goal = arm.T_c_b_true @ kin.tip_pose(q_goal_true)
    pub_goal.publish(goal_msg(probe, T_c_goal))

    def error():
        return np.linalg.norm(arm.T_c_tip_true()[:3, 3] - T_c_goal[:3, 3])

    e0 = error()
    assert spin_until(executor, lambda: error() < 5e-4, 60), f"error {error()} m from {e0} m"
    # the readings stayed wrong by the hidden errors: the lumped estimate did the correcting
    assert np.linalg.norm(kin.tip_pose(arm.q_read)[:3, 3] - kin.tip_pose(arm.q_true)[:3, 3]) > 5e-3
    assert all(np.isfinite(m.velocity).all() for m in got["jv"])


def test_stale_tracker_stops_from_the_first_stale_cycle_and_recovers(loop, executor, spin_until):
    mock, ctrl, probe, oracle, got, pub_goal, _ = loop
    arm, kin = mock.arm, mock.kin
    assert spin_until(executor, lambda: any(s.startswith("no_goal") for s in got["status"]), 10)
    T_c_goal = arm.T_c_b_true @ kin.tip_pose(arm.q_true + np.array([0.2, 0.2, 0.05, 0, 0, 0]))
    pub_goal.publish(goal_msg(probe, T_c_goal))
    assert spin_until(executor, lambda: got["jv"] and np.abs(got["jv"][-1].velocity).max() > 0, 5)
    oracle.enabled = False
    timeout = ctrl.sup.cfg.tracker_timeout_s
    assert spin_until(executor, lambda: got["status"][-1].startswith("stale_tracker"), 10)
    # Judged on the stamps, not on the wall clock (a loaded machine delays cycles, not stamps):
    # every cycle stamped past the last estimate + the timeout commands zero velocity, so the
    # first stale cycle already stops the arm.
    stale_from = oracle.last_stamp_s + timeout
    n = len(got["jv"])
    assert spin_until(executor, lambda: len(got["jv"]) > n + 5, 10)
    late = [m for m in got["jv"] if cv.stamp_to_s(m.header.stamp) > stale_from]
    assert len(late) > 5 and all(not np.any(m.velocity) for m in late)
    oracle.enabled = True
    assert spin_until(executor, lambda: got["status"][-1].startswith(("ok", "goal_reached")), 10)
    assert spin_until(executor, lambda: np.abs(got["jv"][-1].velocity).max() > 0, 10)


def test_bad_messages_and_goals_are_rejected(loop, executor, spin_until):
    mock, ctrl, probe, _, got, pub_goal, pub_js = loop
    assert spin_until(executor, lambda: any(s.startswith("no_goal") for s in got["status"]), 10)
    t = probe.get_clock().now().nanoseconds * 1e-9
    names = list(mock.kin.joint_names)
    for msg in (
        cv.joint_state(t, names, [0.0, np.nan, 0.1, 0, 0, 0]),
        cv.joint_state(t, names[:5], [0.0] * 5),
        cv.joint_state(t, [*names[:5], "elbow"], [0.0] * 6),
    ):
        pub_js.publish(msg)
    spin_until(executor, lambda: False, 0.3)
    assert np.isfinite(ctrl.sup.q_read).all()
    np.testing.assert_allclose(ctrl.sup.q_read, mock.arm.q_read, atol=0.05)
    pub_goal.publish(goal_msg(probe, np.eye(4), frame="world"))
    assert spin_until(
        executor, lambda: any("unknown frame 'world'" in s for s in got["status"]), 3
    )
    far = np.eye(4)
    far[:3, 3] = [0.0, 0.0, 1.0]
    pub_goal.publish(goal_msg(probe, far))
    assert spin_until(
        executor, lambda: any("outside the workspace" in s for s in got["status"]), 3
    )
    assert got["status"][-1].startswith(("no_goal", "goal_rejected"))
    assert all(np.isfinite(m.velocity).all() and not np.any(m.velocity) for m in got["jv"])


@pytest.mark.slow
def test_tracker_drops_images_while_camera_info_disagrees(
    ros_context, executor, spin_until, tmp_path
):
    """A camera whose camera_info differs from camera_config stops the tracker (no wrong poses)."""
    import yaml

    from rcm_control.config import resolve
    from rcm_control.nodes.tracker_node import TrackerNode

    data = yaml.safe_load(resolve("camera").read_text())
    data["rcm_endoscope"]["ros__parameters"]["fx"] += 20.0  # a focal length 20 px off
    other = tmp_path / "other_camera.yaml"
    other.write_text(yaml.safe_dump(data))
    mock = MockPsmNode(
        context=ros_context,
        parameter_overrides=[
            Parameter("camera_rate_hz", Parameter.Type.DOUBLE, 15.0),
            Parameter("camera_config", Parameter.Type.STRING, str(other)),
        ],
    )
    # camera_config mode (camera_info P checked against the file), on the mock's image topic
    image = mock.pub_img["left"].topic_name.rsplit("/", 1)[-1]
    tracker = TrackerNode(
        context=ros_context,
        parameter_overrides=[
            Parameter("camera_model", Parameter.Type.STRING, "camera_config"),
            Parameter("image", Parameter.Type.STRING, image),
        ],
    )
    for n in (mock, tracker):
        executor.add_node(n)
    assert spin_until(executor, lambda: "left" in tracker.camera_mismatch, 30)
    assert "P" in tracker.camera_mismatch["left"]
    # stereo pairs that reached the tracker's processing step: waited for, not slept
    assert spin_until(executor, lambda: tracker.processed >= 10, 60)
    assert tracker.frames == 0  # every pair dropped while the calibration disagrees
