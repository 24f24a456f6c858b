"""The mock PSM node's camera across processes: topics, camera_info, stamps, its render process.

Also the pre-engage joint names (``console_disc_names_until_homed``).
"""

import os
import signal
import time
from pathlib import Path

import numpy as np
import pytest
import rclpy
from crtk_msgs.msg import StringStamped
from sensor_msgs.msg import CameraInfo, CompressedImage, Image, JointState

from rcm_control.bag.images import decode_compressed
from rcm_control.camera import StereoCamera
from rcm_control.nodes import conversions as cv
from rcm_control.nodes.launch import NodeProcess

pytestmark = [pytest.mark.ros, pytest.mark.slow]
RIG = "/endoscope"
EYES = ("left", "right")
#: [s] generous: the node and its render process start on a loaded 2-core machine.
STARTUP_S = 60.0


def children(pid):
    """PIDs of the direct children of ``pid`` (Linux /proc)."""
    out = []
    for task in Path(f"/proc/{pid}/task").glob("*"):
        try:
            out += [int(x) for x in (task / "children").read_text().split()]
        except OSError:
            pass
    return out


def alive(pid):
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return Path(f"/proc/{pid}").exists() and "Z" not in _state(pid)


def _state(pid):
    try:
        return Path(f"/proc/{pid}/stat").read_text().split(")")[-1].split()[0]
    except OSError:
        return "Z"


def wait_gone(pid, timeout_s=30.0):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and alive(pid):
        time.sleep(0.05)
    return not alive(pid)


@pytest.fixture
def camera_mock(domain_id, tmp_path):
    args = ["-p", "camera_rate_hz:=10.0", "-p", "publish_compressed:=true"]
    proc = NodeProcess(
        "rcm_control.nodes.mock_psm_node", domain_id, args, tmp_path / "mock.log"
    ).start()
    yield proc
    proc.stop()


def test_images_camera_info_and_stamps_follow_the_shared_interface(
    camera_mock, ros_context, executor, spin_until
):
    node = rclpy.create_node("probe_camera", context=ros_context)
    executor.add_node(node)
    got = {k: [] for k in ("js", "gt", *EYES, "info_left", "info_right", "jpeg")}
    node.create_subscription(JointState, "/PSM1/measured_js", got["js"].append, 500)
    node.create_subscription(JointState, "/ground_truth/PSM1/measured_js", got["gt"].append, 500)
    for e in EYES:
        node.create_subscription(Image, f"{RIG}/{e}/image_rect_color", got[e].append, 50)
        node.create_subscription(CameraInfo, f"{RIG}/{e}/camera_info", got[f"info_{e}"].append, 50)
    node.create_subscription(
        CompressedImage, f"{RIG}/left/image_rect_color/compressed", got["jpeg"].append, 50
    )
    assert spin_until(executor, lambda: len(got["left"]) >= 5 and len(got["jpeg"]) >= 5, STARTUP_S)
    spin_until(executor, lambda: False, 0.5)
    cam = StereoCamera.from_config("camera")
    for e in EYES:
        img = got[e][-1]
        assert (img.encoding, img.width, img.height) == ("rgb8", cam.width, cam.height)
        assert img.header.frame_id == f"{RIG}/{e}_frame"
        info = got[f"info_{e}"][-1]
        assert info.header.frame_id == f"{RIG}/{e}_frame"
        P = np.reshape(info.p, (3, 4))
        np.testing.assert_array_equal(np.reshape(info.k, (3, 3)), P[:, :3])  # rectified
        assert not np.any(info.d)
        np.testing.assert_allclose(P, cam.P(e))
    assert np.reshape(got["info_right"][-1].p, (3, 4))[0, 3] == pytest.approx(
        -cam.fx * cam.baseline
    )
    # every image shows one physics step: stamped with that step's measured_js stamp, and the
    # left and right images of a pair carry the same stamp
    js_stamps = {cv.stamp_to_s(m.header.stamp) for m in got["js"]}
    stamps = [cv.stamp_to_s(m.header.stamp) for m in got["left"]]
    inside = [t for t in stamps if min(js_stamps) <= t <= max(js_stamps)]
    assert inside and all(t in js_stamps for t in inside), (inside[:3], sorted(js_stamps)[:3])
    right = {cv.stamp_to_s(m.header.stamp) for m in got["right"]}
    assert set(stamps[1:-1]) <= right
    # RGB really: the blue markers and pink tissue come out in the right channels
    rgb = np.frombuffer(bytes(got["left"][-1].data), np.uint8).reshape(cam.height, cam.width, 3)
    mean = rgb.reshape(-1, 3).mean(axis=0)
    assert mean[0] > mean[2], f"tissue should be red-dominant in RGB, channel means {mean}"
    jpeg = got["jpeg"][-1]
    assert "jpeg" in jpeg.format and jpeg.header.frame_id == f"{RIG}/left_frame"
    bgr = decode_compressed(jpeg)
    assert bgr.shape == (cam.height, cam.width, 3)
    assert camera_mock.running()


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_sigint_and_sigterm_stop_the_node_and_its_render_process(sig, domain_id, tmp_path):
    log = tmp_path / "mock.log"
    proc = NodeProcess(
        "rcm_control.nodes.mock_psm_node", domain_id, ["-p", "camera_rate_hz:=10.0"], log
    ).start()
    try:
        deadline = time.monotonic() + STARTUP_S
        kids = []
        while time.monotonic() < deadline and not kids:
            kids = [c for c in children(proc.pid) if "render_worker" in _cmdline(c)]
            time.sleep(0.1)
        assert kids, f"no render process under the node {proc.pid}: {log.read_text()}"
        time.sleep(1.0)
        proc.proc.send_signal(sig)
        code = proc.proc.wait(30)
    finally:
        proc.stop()
    assert code == 0, log.read_text()
    assert all(wait_gone(k) for k in kids), f"render process {kids} outlived the node"
    assert "Traceback" not in log.read_text(), log.read_text()


def test_a_dead_render_process_stops_the_camera_not_the_arm(
    domain_id, ros_context, executor, tmp_path
):
    log = tmp_path / "mock.log"
    proc = NodeProcess(
        "rcm_control.nodes.mock_psm_node", domain_id, ["-p", "camera_rate_hz:=10.0"], log
    ).start()
    try:
        node = rclpy.create_node("probe_dead_worker", context=ros_context)
        executor.add_node(node)
        js, info = [], []
        node.create_subscription(JointState, "/PSM1/measured_js", js.append, 500)
        node.create_subscription(CameraInfo, f"{RIG}/left/camera_info", info.append, 50)
        end = time.monotonic() + STARTUP_S
        while time.monotonic() < end and len(info) < 3:
            executor.spin_once(timeout_sec=0.05)
        assert len(info) >= 3, log.read_text()
        kids = [c for c in children(proc.pid) if "render_worker" in _cmdline(c)]
        os.kill(kids[0], signal.SIGKILL)
        end = time.monotonic() + STARTUP_S
        while time.monotonic() < end and "camera stopped" not in log.read_text():
            executor.spin_once(timeout_sec=0.05)
        # seen either on the next request (broken pipe) or on the next poll (exited)
        text = log.read_text()
        assert "camera stopped: render worker" in text and "exit code -9" in text, text
        n_js, n_info = len(js), len(info)
        end = time.monotonic() + STARTUP_S
        while time.monotonic() < end and len(js) < n_js + 100:  # 1 s at 100 Hz, unloaded
            executor.spin_once(timeout_sec=0.05)
        assert len(js) >= n_js + 100, "measured_js stopped with the camera"
        assert len(info) == n_info
        assert proc.running()
    finally:
        assert proc.stop() == 0, log.read_text()


def _cmdline(pid):
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()
    except OSError:
        return ""


def test_pre_engage_disc_names_until_homing_completes(domain_id, ros_context, executor, tmp_path):
    args = ["-p", "camera_rate_hz:=0.0", "-p", "console_disc_names_until_homed:=true"]
    proc = NodeProcess(
        "rcm_control.nodes.mock_psm_node", domain_id, args, tmp_path / "mock.log"
    ).start()
    try:
        node = rclpy.create_node("probe_discs", context=ros_context)
        executor.add_node(node)
        names = []
        node.create_subscription(
            JointState, "/PSM1/measured_js", lambda m: names.append(tuple(m.name)), 100
        )
        pub = node.create_publisher(StringStamped, "/PSM1/state_command", 10)
        end = time.monotonic() + STARTUP_S
        while time.monotonic() < end and not (names and pub.get_subscription_count()):
            executor.spin_once(timeout_sec=0.05)
        assert names and names[-1] == (
            "yaw",
            "pitch",
            "insertion",
            "disc_1",
            "disc_2",
            "disc_3",
            "disc_4",
        )
        for c in ("enable", "home"):
            pub.publish(StringStamped(string=c))
        full = ("yaw", "pitch", "insertion", "roll", "wrist_pitch", "wrist_yaw")
        end = time.monotonic() + STARTUP_S
        while time.monotonic() < end and names[-1] != full:
            executor.spin_once(timeout_sec=0.05)
        assert names[-1] == full
    finally:
        assert proc.stop() == 0
