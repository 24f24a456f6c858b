"""rcm-rig-check's checklist on synthetic observations: a good rig passes, each fault names itself."""

import dataclasses
import json
import os
from pathlib import Path

import numpy as np
import pytest

from rcm_control.camera import StereoCamera
from rcm_control.kinematics import PsmKinematics
from rcm_control.linalg import exp3, make_transform
from rcm_control.rig_check import (
    RigCheckConfig,
    RigObservation,
    TopicRecord,
    listening_done,
    report,
    run_checks,
)

CFG = RigCheckConfig.from_yaml()
# the real registration in $RCM_REAL_DVRK_DIR or a shared/data/real-dvrk beside the repo
_NAME = "PSM2_registration_opencv.json"
_DIRS = [Path(os.environ["RCM_REAL_DVRK_DIR"])] if os.environ.get("RCM_REAL_DVRK_DIR") else []
_DIRS += [p / "shared" / "data" / "real-dvrk" for p in Path(__file__).resolve().parents]
REAL_FILE = next((d / _NAME for d in _DIRS if (d / _NAME).is_file()), Path(_NAME))
T_CV = make_transform(exp3(np.array([0.4, -1.1, 2.3])), np.array([0.03, -0.05, 0.11]))


def write_opencv(path, T):
    body = json.dumps({"reference-frame": "/left_frame", "transform": np.asarray(T).tolist()})
    path.write_text('{"base-frame": ' + body + "}")
    return path


KIN = PsmKinematics.from_config(CFG.arm, CFG.tool)
CAM = StereoCamera.from_config("camera")


def info_fields(eye, P=None):
    return {
        "width": CAM.width,
        "height": CAM.height,
        "k": [870.0, 0, 318, 0, 872, 258, 0, 0, 1],  # raw K != P
        "d": [-0.1, 0.05, 0.0, 0.0, 0.0],
        "r": list(np.eye(3).ravel()),
        "p": list((CAM.P(eye) if P is None else P).ravel()),
        "distortion_model": "plumb_bob",
        "frame_id": f"/endoscope/{eye}_frame",
    }


def good_rig(t0=1000.0, skew=0.004, age=0.01):
    """Observations of a rig that meets the shipped expectations, listened to for listen_s."""
    obs = RigObservation()
    n_arm = int(CFG.listen_s * CFG.arm_rate_hz)
    for name in CFG.arm_topics:
        rec = obs.topics.setdefault(CFG.arm_topic(name), TopicRecord())
        for i in range(n_arm):
            t = t0 + i / CFG.arm_rate_hz
            last = (
                {"name": list(KIN.joint_names), "n_position": 6} if name.endswith("js") else None
            )
            rec.add(t + age, t, last)
    obs.topics[CFG.arm_topic("operating_state")] = TopicRecord(
        [t0], [t0], {"state": "ENABLED", "is_homed": True, "is_busy": False}
    )
    obs.topics[CFG.arm_topic("tool_type")] = TopicRecord(
        [t0], [None], {"data": "LARGE_NEEDLE_DRIVER:400006"}
    )
    n_img = int(CFG.listen_s * CFG.camera_rate_hz)
    for eye, dt in (("left", 0.0), ("right", skew)):
        img = obs.topics.setdefault(CFG.image_topic(eye), TopicRecord())
        info = obs.topics.setdefault(CFG.info_topic(eye), TopicRecord())
        for i in range(n_img):
            t = t0 + i / CFG.camera_rate_hz + dt
            img.add(t + age, t, {"size": (CAM.width, CAM.height), "encoding": "rgb8"})
            info.add(t + age, t, info_fields(eye))
    return obs


def lines_of(obs, cfg=CFG):
    lines = run_checks(obs, cfg, KIN)
    return {line.item: line for line in lines}, report(lines)


def test_a_good_rig_passes():
    by_item, (text, code) = lines_of(good_rig())
    assert code == 0, text
    assert all(line.ok for line in by_item.values())
    assert "baseline 5.500 mm" in by_item["stereo camera model"].detail
    assert text.endswith("all checks passed")


def test_disc_joint_names_say_the_tool_is_not_engaged():
    obs = good_rig()
    names = ["yaw", "pitch", "insertion", "disc_1", "disc_2", "disc_3", "disc_4"]
    obs.topics[CFG.arm_topic("measured_js")].last = {"name": names, "n_position": 7}
    by_item, (_, code) = lines_of(obs)
    assert code == 1
    assert "tool not engaged (disc_* joint names)" in by_item["joint names"].detail
    assert sum(not line.ok for line in by_item.values()) == 1


@pytest.mark.parametrize(
    ("state", "words"),
    [
        ({"state": "DISABLED", "is_homed": False, "is_busy": False}, "DISABLED"),
        ({"state": "ENABLED", "is_homed": False, "is_busy": False}, "home the arm"),
        ({"state": "ENABLED", "is_homed": True, "is_busy": True}, "busy"),
        ({"state": "FAULT", "is_homed": True, "is_busy": False}, "FAULT"),
    ],
)
def test_operating_state_problems(state, words):
    obs = good_rig()
    obs.topics[CFG.arm_topic("operating_state")].last = state
    by_item, (_, code) = lines_of(obs)
    assert code == 1 and not by_item["operating state"].ok
    assert words in by_item["operating state"].detail


def test_wrong_tool_names_both():
    obs = good_rig()
    obs.topics[CFG.arm_topic("tool_type")].last = {"data": "LARGE_NEEDLE_DRIVER:420006"}
    by_item, _ = lines_of(obs)
    d = by_item["tool type"].detail
    assert not by_item["tool type"].ok and "420006" in d and "lnd_400006" in d


def test_a_stopped_camera_and_a_slow_arm_topic():
    obs = good_rig()
    del obs.topics[CFG.image_topic("right")]
    obs.topics[CFG.arm_topic("setpoint_js")].receive_s[:] = [
        1000.0 + 0.1 * i for i in range(len(obs.topics[CFG.arm_topic("setpoint_js")].receive_s))
    ]  # 10 Hz
    by_item, _ = lines_of(obs)
    assert "no message" in by_item[CFG.image_topic("right")].detail
    assert "10.0 Hz" in by_item[CFG.arm_topic("setpoint_js")].detail
    assert not by_item["left/right stamp skew"].ok
    assert by_item[CFG.image_topic("left")].ok


def test_camera_info_problems_name_the_value():
    obs = good_rig()
    bad = CAM.P("right")
    bad[0, 3] = -bad[0, 3]
    obs.topics[CFG.info_topic("right")].last = info_fields("right", bad)
    by_item, _ = lines_of(obs)
    assert "P[0,3]" in by_item["stereo camera model"].detail
    obs = good_rig()
    obs.topics[CFG.image_topic("left")].last = {"size": (1920, 1080), "encoding": "rgb8"}
    by_item, _ = lines_of(obs)
    assert "640x512 != image 1920x1080" in by_item[CFG.info_topic("left")].detail


def test_skew_and_stamp_age():
    by_item, _ = lines_of(good_rig(skew=0.012))
    assert (
        not by_item["left/right stamp skew"].ok
        and "12.0 ms" in by_item["left/right stamp skew"].detail
    )
    by_item, _ = lines_of(good_rig(age=-0.5))
    assert "clocks not synchronised" in by_item["stamp age vs local clock"].detail
    obs = good_rig()
    obs.topics[CFG.arm_topic("measured_js")].stamp_s[3] = 0.0
    by_item, _ = lines_of(obs)
    assert "zero stamp" in by_item["stamp age vs local clock"].detail


def test_registration_line(tmp_path):
    path = write_opencv(tmp_path / "PSM1-registration-open-cv.json", T_CV)
    cfg = dataclasses.replace(CFG, registration_file=str(path), require_registration=True)
    by_item, _ = lines_of(good_rig(), cfg)
    assert by_item["registration"].ok and "0.1" in by_item["registration"].detail
    far = T_CV.copy()
    far[:3, 3] *= 5.0  # 0.64 m: implausible
    path = write_opencv(tmp_path / "far-open-cv.json", far)
    by_item, _ = lines_of(good_rig(), dataclasses.replace(cfg, registration_file=str(path)))
    assert not by_item["registration"].ok and "distance" in by_item["registration"].detail
    by_item, _ = lines_of(good_rig(), dataclasses.replace(cfg, registration_file=NONE))
    assert not by_item["registration"].ok  # required on a real rig


NONE = "none"


def test_the_real_registration_file_passes():
    if not REAL_FILE.is_file():
        pytest.skip(f"{REAL_FILE} not present (../shared/data/real-dvrk)")
    cfg = dataclasses.replace(CFG, registration_file=str(REAL_FILE), require_registration=True)
    by_item, _ = lines_of(good_rig(), cfg)
    assert by_item["registration"].ok, by_item["registration"].detail
    assert "0.1348 m" in by_item["registration"].detail
    assert (
        json.loads(REAL_FILE.read_text())["base-frame"]["reference-frame"]
        in by_item["registration"].detail
    )


def test_listening_starts_at_the_first_message_and_waits_for_the_latched_topics():
    t0 = 1000.0
    obs = RigObservation()
    start = t0 - 2.5  # discovery took 2.5 s
    assert not listening_done(obs, CFG, start, t0)  # nothing yet
    rec = obs.topics.setdefault(CFG.arm_topic("measured_js"), TopicRecord())
    rec.add(t0, t0, None)
    # listen_s from the first message, not from the start
    assert not listening_done(obs, CFG, start, start + CFG.listen_s + 0.1)
    # listen_s after the first message, but the latched topics have not answered
    assert not listening_done(obs, CFG, start, t0 + CFG.listen_s + 0.1)
    operating_state, tool_type = CFG.latched_topics()
    obs.topics[operating_state] = TopicRecord([t0 + 1.0], [t0], {"state": "ENABLED"})
    assert not listening_done(obs, CFG, start, t0 + CFG.listen_s + 0.1)
    obs.topics[tool_type] = TopicRecord([t0 + 4.0], [None], {"data": "LARGE_NEEDLE_DRIVER:400006"})
    assert listening_done(obs, CFG, start, t0 + CFG.listen_s + 0.1)


def test_listening_ends_at_the_discovery_timeout_on_a_silent_rig():
    start = 1000.0
    limit = start + CFG.listen_s + CFG.discovery_timeout_s
    obs = RigObservation()
    assert not listening_done(obs, CFG, start, limit - 0.01)
    assert listening_done(obs, CFG, start, limit)
    # a console without tool_type (dVRK < 2.2) is waited for no longer either
    obs.topics[CFG.arm_topic("measured_js")] = TopicRecord([start + 0.2], [start], None)
    assert not listening_done(obs, CFG, start, limit - 0.01)
    assert listening_done(obs, CFG, start, limit)
