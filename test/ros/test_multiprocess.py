"""Separate processes over real DDS: mock PSM, tracker and controller keep the tool on target.

Also: SIGINT shuts every node down cleanly (exit code 0), and an out-of-range parameter fails
start-up with exit code 2 and a message naming the parameter.
"""

import os
import subprocess
import sys

import numpy as np
import pytest
import rclpy
from geometry_msgs.msg import PoseStamped
from std_msgs.msg import String

from rcm_control.camera import load_hand_eye
from rcm_control.kinematics import PsmKinematics
from rcm_control.mock_psm import MockPsmConfig
from rcm_control.nodes import conversions as cv
from rcm_control.nodes.common import EXIT_BAD_CONFIG
from rcm_control.nodes.launch import NodeProcess, ros_env, use_loopback_discovery
from rcm_control.nodes.params import shipped_defaults

pytestmark = [pytest.mark.ros, pytest.mark.slow]
NODES = ("mock_psm_node", "tracker_node", "controller_node")


@pytest.fixture
def processes(domain_id, tmp_path):
    procs = [
        NodeProcess(
            f"rcm_control.nodes.{m}",
            domain_id,
            ["-p", "enable_on_start:=true"] if m == "controller_node" else [],
            log_path=tmp_path / f"{m}.log",
        )
        for m in NODES
    ]
    for p in procs:
        p.start()
    yield procs
    for p in procs:
        p.stop()


def test_tracker_in_the_loop_reaches_goal_then_sigint_stops_all(
    processes, ros_context, executor, spin_until, tmp_path
):
    probe = rclpy.create_node("probe_multiprocess", context=ros_context)
    executor.add_node(probe)
    status, truth = [], {}
    probe.create_subscription(
        String, "/rcm_controller/status", lambda m: status.append(m.data), 10
    )
    probe.create_subscription(
        PoseStamped,
        "/ground_truth/PSM1/tool_pose",
        lambda m: truth.__setitem__("T", cv.pose_to_matrix(m.pose)),
        10,
    )
    pub_goal = probe.create_publisher(PoseStamped, "/rcm_controller/goal", 10)
    assert spin_until(executor, lambda: status and status[-1].startswith("no_goal"), 60), (
        status[-1:],
        [p.name for p in processes if not p.running()],
    )
    # a reachable goal: the true tool pose of a nearby true configuration
    kin = PsmKinematics.from_config()
    cfg = shipped_defaults("mock_psm", "mock_psm")
    mock = MockPsmConfig(**{k: cfg[k] for k in MockPsmConfig.__dataclass_fields__})
    T_c_b, _ = load_hand_eye()
    q_goal = (
        np.array(mock.initial_q)
        + np.array(mock.reading_error)
        + [0.05, -0.04, 0.01, 0.2, 0.1, -0.1]
    )
    T_c_goal = T_c_b @ kin.tip_pose(q_goal)
    pub_goal.publish(cv.pose_stamped(0.0, "/endoscope/left_frame", T_c_goal))

    def err():
        return np.linalg.norm(truth["T"][:3, 3] - T_c_goal[:3, 3]) if "T" in truth else np.inf

    # true error = the controller's estimated error (goal reached below 0.5 mm) plus the
    # tracker's error (0.1-0.6 mm median on the mock's images): 2 mm leaves a factor 2 or more,
    # and stays far below the uncorrected ~8.5 mm

    ok = spin_until(executor, lambda: err() < 2e-3 and status[-1].startswith("goal_reached"), 90)
    assert ok, f"true error {err() * 1e3:.2f} mm, status {status[-1]}"
    assert all(p.running() for p in processes)
    codes = [p.stop(10.0) for p in processes]
    assert codes == [0, 0, 0], codes


def test_out_of_range_parameter_fails_startup(domain_id):
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "rcm_control.nodes.controller_node",
            "--ros-args",
            "-p",
            "rate_hz:=-5.0",
        ],
        env=ros_env(domain_id),
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert out.returncode == EXIT_BAD_CONFIG
    assert "rate_hz" in out.stderr and "invalid configuration" in out.stderr


def test_scripts_own_participants_are_loopback_only(monkeypatch):
    """A script that calls rclpy.init itself (the demo, the node benchmark) first sets both
    variables in its own environment, not only in its children's."""
    monkeypatch.delenv("ROS_AUTOMATIC_DISCOVERY_RANGE", raising=False)
    monkeypatch.setenv("ROS_DOMAIN_ID", "1")
    use_loopback_discovery(57)
    assert os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
    assert os.environ["ROS_DOMAIN_ID"] == "57"
