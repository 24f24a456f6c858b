"""rcm-rig-check against the mock console (separate processes): passes after enable + home; the
matching line says so when the arm is disabled, the tool is wrong or the camera is stopped."""

from __future__ import annotations

import subprocess
import sys
import time

import pytest
from crtk_msgs.msg import OperatingState, StringStamped
from rclpy.qos import DurabilityPolicy, QoSProfile

from rcm_control.nodes.launch import NodeProcess, ros_env

pytestmark = [pytest.mark.ros, pytest.mark.slow]
CAMERA_HZ = 10.0  # [Hz] the mock renders on a shared 2-core machine: keep it light
# Wide margins: on a loaded 2-core machine the mock's 100 Hz came out at 42-51 Hz and its
# rendered frames ~0.5 s late (measured by hand with load average 13); these tests check that
# each line reports its fault, not the machine's speed.
LENIENT = ["-p", "min_rate_fraction:=0.2", "-p", "max_stamp_age_s:=3.0", "-p", "listen_s:=4.0"]


def rig_check(domain_id, *params):
    out = subprocess.run(
        [sys.executable, "-m", "rcm_control.nodes.rig_check_node", "--ros-args", *LENIENT,
         "-p", f"camera_rate_hz:={CAMERA_HZ}", *params],
        env=ros_env(domain_id), capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    lines = {}
    for line in out.stdout.splitlines():
        if line.startswith(("OK", "PROBLEM")):
            status, rest = line.split(None, 1)
            item, detail = rest.split(": ", 1)
            lines[item] = (status, detail)
    return out.returncode, lines, out.stdout + out.stderr


def image_name(node, executor, timeout_s=30.0):
    """The image topic name the mock publishes under /endoscope/left/ (image_rect_color)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.1)
        for name, types in node.get_topic_names_and_types():
            if name.startswith("/endoscope/left/") and "sensor_msgs/msg/Image" in types:
                return name.rsplit("/", 1)[-1]
    raise AssertionError("the mock publishes no left image")


def test_rig_check_on_the_mock_disabled_then_enabled_and_homed(
    ros_context, executor, spin_until, domain_id, tmp_path
):
    import rclpy

    log = tmp_path / "mock.log"
    mock = NodeProcess(
        "rcm_control.nodes.mock_psm_node", domain_id,
        ["-p", f"camera_rate_hz:={CAMERA_HZ}"], log_path=log,
    ).start()  # fmt: skip
    try:
        probe = rclpy.create_node("probe", context=ros_context)
        executor.add_node(probe)
        image = image_name(probe, executor)
        states = []
        latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
        probe.create_subscription(OperatingState, "/PSM1/operating_state", states.append, latched)
        assert spin_until(executor, lambda: bool(states), 20), log.read_text()
        assert states[-1].state == "DISABLED"  # the console starts disabled

        code, lines, out = rig_check(domain_id, "-p", f"image:={image}")
        assert code == 1, out
        status, detail = lines["operating state"]
        assert status == "PROBLEM" and "DISABLED" in detail and "enable" in detail, out
        assert [k for k, (s, _) in lines.items() if s == "PROBLEM"] == ["operating state"], out

        pub = probe.create_publisher(StringStamped, "/PSM1/state_command", 10)
        for command in ("enable", "home"):
            pub.publish(StringStamped(string=command))
            spin_until(executor, lambda: False, 0.3)
        assert spin_until(executor, lambda: states[-1].is_homed and not states[-1].is_busy, 20), (
            states[-1]
        )
        code, lines, out = rig_check(domain_id, "-p", f"image:={image}")
        assert code == 0, out
        assert "all checks passed" in out
        assert lines["operating state"] == ("OK", "ENABLED, homed True, busy False")
        assert "baseline 5.500 mm" in lines["stereo camera model"][1]
        print(out)
    finally:
        assert mock.stop() == 0, log.read_text()


def test_rig_check_names_a_wrong_tool_and_a_stopped_camera(domain_id, tmp_path):
    log = tmp_path / "mock.log"
    mock = NodeProcess(
        "rcm_control.nodes.mock_psm_node", domain_id,
        ["-p", "camera_rate_hz:=0.0", "-p", "console_tool_type:=LARGE_NEEDLE_DRIVER:420006",
         "-p", "console_initial_state:=ENABLED", "-p", "console_initial_homed:=true"],
        log_path=log,
    ).start()  # fmt: skip
    try:
        time.sleep(3.0)  # the mock's start-up (its topics are then checked for a rate)
        code, lines, out = rig_check(domain_id)
        assert code == 1, out
        status, detail = lines["tool type"]
        assert status == "PROBLEM" and "420006" in detail and "lnd_400006" in detail, out
        for eye in ("left", "right"):
            status, detail = lines[f"/endoscope/{eye}/image_rect_color"]
            assert status == "PROBLEM" and "no message" in detail, out
        assert lines["/PSM1/measured_js"][0] == "OK", out
        assert lines["operating state"][0] == "OK", out
        print(out)
    finally:
        assert mock.stop() == 0, log.read_text()
