"""The tracker node on a calibrated-style rig (K != P, D != 0, R != I in camera_info), left and
right stamps a few ms apart: rectified images, compressed images, raw distorted images with
``rectify: true``; an inconsistent camera_info stops it with the named error; a wrong console tool.

The images come from test/ros/calibrated_stereo_publisher.py (its own process); the tracker node
runs in its own process as deployed.
"""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped, PoseWithCovarianceStamped, TransformStamped
from rclpy.qos import DurabilityPolicy, QoSProfile
from std_msgs.msg import String

from rcm_control.camera import load_hand_eye
from rcm_control.config import load_yaml
from rcm_control.kinematics import PsmKinematics
from rcm_control.linalg import position_orientation_error
from rcm_control.nodes import conversions as cv
from rcm_control.nodes.launch import NodeProcess, ros_env

pytestmark = [pytest.mark.ros, pytest.mark.slow]
PUBLISHER = str(Path(__file__).with_name("calibrated_stereo_publisher.py"))
MOCK = load_yaml("mock_psm", node="mock_psm")
# 10 Hz stereo for 20 s of wall time (10 s where nothing must come out). The tracker's first
# frame takes seconds on a loaded 2-core machine (3.6 s measured in test_bag_source), later ones
# a few hundred ms; it drops the pairs it cannot keep up with (image queue depth 1). Six tracked
# frames leave a wide margin.
DURATION_S = 20.0
NEGATIVE_DURATION_S = 10.0
#: [s] the wrong-tool test's wait for the console's tool_type (the whole negative run)
TOOL_TYPE_WAIT_S = 30.0
MIN_POSES = 6
# The uncorrected (calibrated-chain) tool pose of this scene is 8.5 mm off (hand-eye error 10 mm /
# 3 deg plus the mock's reading errors). Measured here: rectified input 0.9 mm, bayer over best
# effort 1.4 mm, compressed and raw + rectify 1.7 mm (interpolation and JPEG blur), steady after
# the first frames; the same raw images without rectification drifted from 0.7 to 2.2 mm. A
# tracker that works stays below 4 mm and below 40 % of the uncorrected error.
MAX_MEDIAN_POSITION_M = 0.004
MAX_SHARE_OF_UNCORRECTED = 0.4
LEFT_FRAME = "/endoscope/left_frame"


def uncorrected_error_m() -> float:
    kin = PsmKinematics.from_config(MOCK["arm"], MOCK["tool"])
    T_c_b, T_c_bminus = load_hand_eye("camera")
    q_read = np.array(MOCK["initial_q"], float)
    q_true = q_read + np.array(MOCK["reading_error"], float)
    return position_orientation_error(
        T_c_bminus @ kin.tip_pose(q_read), T_c_b @ kin.tip_pose(q_true)
    )[0]


def run(
    mode, params, executor, spin_until, ros_context, domain_id, tmp_path, tool_type=None,
    duration_s=DURATION_S, pub_args=(),
):  # fmt: skip
    """Publisher + tracker processes; the probe collects the tracker's outputs."""
    import rclpy

    probe = rclpy.create_node("probe", context=ros_context)
    executor.add_node(probe)
    got = {"pose": [], "lumped": [], "cov": [], "gt": [], "diag": [], "lag_s": []}

    def on_lumped(m):
        got["lumped"].append(m)
        got["lag_s"].append(
            probe.get_clock().now().nanoseconds * 1e-9 - cv.stamp_to_s(m.header.stamp)
        )

    probe.create_subscription(PoseStamped, "/rcm_tracker/tool_pose", got["pose"].append, 100)
    probe.create_subscription(TransformStamped, "/rcm_tracker/lumped_error", on_lumped, 100)
    probe.create_subscription(
        PoseWithCovarianceStamped, "/rcm_tracker/lumped_error_covariance", got["cov"].append, 100
    )
    probe.create_subscription(PoseStamped, "/ground_truth/PSM1/tool_pose", got["gt"].append, 100)
    probe.create_subscription(DiagnosticArray, "/diagnostics", got["diag"].append, 100)
    if tool_type is not None:
        latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
        probe.create_publisher(String, "/PSM1/tool_type", latched).publish(String(data=tool_type))
    args = []
    for k, v in params.items():
        args += ["-p", f"{k}:={str(v).lower() if isinstance(v, bool) else v}"]
    log = tmp_path / f"tracker_{mode}.log"
    tracker = NodeProcess("rcm_control.nodes.tracker_node", domain_id, args, log_path=log).start()
    pub = subprocess.Popen(
        [sys.executable, PUBLISHER, mode, str(duration_s), *pub_args],
        env=ros_env(domain_id),
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
    )
    try:
        deadline = time.monotonic() + duration_s + 90.0
        while pub.poll() is None and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        spin_until(executor, lambda: False, 1.0)  # the last outputs
    finally:
        if pub.poll() is None:
            pub.kill()
        out = pub.communicate(timeout=10)[0].decode()
        code = tracker.stop()
    assert pub.returncode == 0, out
    assert code == 0, log.read_text()
    return got, log.read_text()


def check_tracks(got, log):
    assert len(got["pose"]) >= MIN_POSES, log
    assert {m.header.frame_id for m in got["pose"]} == {LEFT_FRAME}  # camera_info's frame id
    gt = cv.pose_to_matrix(got["gt"][-1].pose)
    err = [position_orientation_error(cv.pose_to_matrix(m.pose), gt)[0] for m in got["pose"]]
    late = err[len(err) // 2 :]
    assert np.median(late) < MAX_MEDIAN_POSITION_M, (err, log)
    assert np.median(late) < MAX_SHARE_OF_UNCORRECTED * uncorrected_error_m(), err
    # the covariance comes with every lumped error, same header, a positive semi-definite 6x6
    assert [c.header.stamp for c in got["cov"]] == [m.header.stamp for m in got["lumped"]]
    assert {c.header.frame_id for c in got["cov"]} == {m.header.frame_id for m in got["lumped"]}
    C = np.array(got["cov"][-1].pose.covariance).reshape(6, 6)
    assert np.all(np.linalg.eigvalsh(C) > -1e-12) and np.trace(C) > 0.0
    keys = {kv.key: kv.value for kv in got["diag"][-1].status[0].values}
    assert {"converged", "position_std_m", "rotation_std_rad"} <= set(keys)
    assert float(keys["position_std_m"]) > 0.0
    print(f"poses {len(err)}, errors [mm] {np.round(np.array(err) * 1e3, 2).tolist()}, {keys}")
    return err


def test_tracks_on_rectified_calibrated_style_input(
    executor, spin_until, ros_context, domain_id, tmp_path
):
    got, log = run("rect", {}, executor, spin_until, ros_context, domain_id, tmp_path)
    check_tracks(got, log)
    assert "baseline 5.500 mm" in log  # the stereo model from camera_info P


def test_tracks_on_compressed_images(executor, spin_until, ros_context, domain_id, tmp_path):
    params = {"transport": "compressed"}
    got, log = run("compressed", params, executor, spin_until, ros_context, domain_id, tmp_path)
    check_tracks(got, log)


def test_tracks_on_raw_distorted_images_with_rectify(
    executor, spin_until, ros_context, domain_id, tmp_path
):
    params = {"image": "image_raw", "rectify": True}
    got, log = run("raw", params, executor, spin_until, ros_context, domain_id, tmp_path)
    check_tracks(got, log)


def test_tracks_on_bayer_images_over_best_effort_qos(
    executor, spin_until, ros_context, domain_id, tmp_path
):
    params = {"image_qos": "best_effort"}
    got, log = run("bayer", params, executor, spin_until, ros_context, domain_id, tmp_path)
    check_tracks(got, log)


def test_inconsistent_camera_info_stops_the_tracker_with_the_named_error(
    executor, spin_until, ros_context, domain_id, tmp_path
):
    got, _log = run(
        "bad_baseline", {}, executor, spin_until, ros_context, domain_id, tmp_path,
        duration_s=NEGATIVE_DURATION_S,
    )  # fmt: skip
    assert got["pose"] == []
    msg = got["diag"][-1].status[0].message
    assert "right camera_info P[0,3]" in msg and "baseline" in msg and "<= 0" in msg, msg


def test_wrong_console_tool_stops_the_tracker_naming_both(
    executor, spin_until, ros_context, domain_id, tmp_path
):
    # the tracker waits for the console's tool_type longer than discovery can take on a loaded
    # machine (at the default 2 s a pair could pass before the latched message arrived)
    got, _log = run(
        "rect", {"tool_type_wait_s": TOOL_TYPE_WAIT_S}, executor, spin_until, ros_context,
        domain_id, tmp_path,
        tool_type="LARGE_NEEDLE_DRIVER:420006", duration_s=NEGATIVE_DURATION_S,
    )  # fmt: skip
    assert got["pose"] == []
    msg = got["diag"][-1].status[0].message
    assert "420006" in msg and "lnd_400006" in msg, msg


# 40 Hz stereo is more than the filter processes next to its publisher on 2 cores: a queue of pairs
# would make its outputs lag by seconds by the end of the run (about 0.7 x 20 s); newest-pair-wins
# keeps the lag at one processing time.
FAST_RATE_HZ = 40.0
MAX_LAG_S = 2.0


def test_a_slow_tracker_drops_stale_pairs_instead_of_queueing_them(
    executor, spin_until, ros_context, domain_id, tmp_path
):
    got, log = run(
        "rect", {}, executor, spin_until, ros_context, domain_id, tmp_path,
        pub_args=("--rate-hz", str(FAST_RATE_HZ)),
    )  # fmt: skip
    assert len(got["lumped"]) >= MIN_POSES, log
    late = got["lag_s"][len(got["lag_s"]) // 2 :]
    assert max(late) < MAX_LAG_S, (np.round(got["lag_s"], 3).tolist(), log)
    keys = {kv.key: kv.value for kv in got["diag"][-1].status[0].values}
    frames = int(keys["frames"])
    published = FAST_RATE_HZ * DURATION_S
    assert frames < 0.5 * published, keys  # most pairs skipped, and (lag above) none queued
    print(f"processed {frames} of {published:.0f}, late lags [s] {np.round(late, 3).tolist()}")
