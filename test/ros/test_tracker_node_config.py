"""The tracker node's hand-eye: registration files (both conventions, the real sample), refused
implausible ones, the live base frame; the real-rig parameter set names only known parameters."""

from __future__ import annotations

import dataclasses
import json
import os
from pathlib import Path

import numpy as np
import pytest
import yaml
from geometry_msgs.msg import PoseStamped
from rclpy.parameter import Parameter

from rcm_control.config import resolve
from rcm_control.linalg import exp3, inverse, make_transform
from rcm_control.nodes import conversions as cv
from rcm_control.nodes.common import KinematicsParams
from rcm_control.nodes.tracker_node import TrackerNode, TrackerNodeParams
from rcm_control.registration import FLIP_XY, RegistrationCheckError, RegistrationFormatError
from rcm_control.rig_check import RigCheckConfig

T_CV = make_transform(exp3(np.array([0.4, -1.1, 2.3])), np.array([0.03, -0.05, 0.11]))
_NAME = "PSM2_registration_opencv.json"
_DIRS = [Path(os.environ["RCM_REAL_DVRK_DIR"])] if os.environ.get("RCM_REAL_DVRK_DIR") else []
_DIRS += [p / "shared" / "data" / "real-dvrk" for p in Path(__file__).resolve().parents]
REAL_FILE = next((d / _NAME for d in _DIRS if (d / _NAME).is_file()), None)


def tracker(ctx, **params):
    kinds = {bool: Parameter.Type.BOOL, str: Parameter.Type.STRING, float: Parameter.Type.DOUBLE}
    overrides = [Parameter(k, kinds[type(v)], v) for k, v in params.items()]
    return TrackerNode(context=ctx, parameter_overrides=overrides)


def write(path, T, fragment=False):
    body = json.dumps({"reference-frame": "/jhu_daVinci/left_frame", "transform": T.tolist()})
    path.write_text(('"base-frame": ' + body) if fragment else ('{"base-frame": ' + body + "}"))
    return str(path)


def test_registration_files_of_both_conventions_give_the_hand_eye(ros_context, tmp_path):
    a = tracker(
        ros_context, registration_file=write(tmp_path / "PSM1-registration-open-cv.json", T_CV)
    )
    b = tracker(
        ros_context,
        registration_file=write(tmp_path / "PSM1-registration-dVRK.json", FLIP_XY @ T_CV, True),
    )
    try:
        np.testing.assert_allclose(a.T_c_bminus, T_CV, atol=1e-12)
        np.testing.assert_allclose(b.T_c_bminus, T_CV, atol=1e-12)
        assert "format opencv" in a.registration_summary
        assert "format dvrk" in b.registration_summary
    finally:
        a.destroy_node()
        b.destroy_node()


def test_a_suj_entry_loads_with_the_ecm_pose_parameter(ros_context, tmp_path):
    T_ecm = make_transform(exp3(np.array([0.1, 0.2, -0.3])), np.array([0.0, 0.01, 0.2]))
    path = tmp_path / "suj-fixed.json"
    path.write_text(json.dumps({"name": "PSM1", "measured_cp": (T_ecm @ FLIP_XY @ T_CV).tolist()}))
    with pytest.raises(RegistrationFormatError, match="ECM"):
        tracker(ros_context, registration_file=str(path)).destroy_node()
    flat = Parameter(
        "registration_ecm_local_cp", Parameter.Type.DOUBLE_ARRAY, T_ecm.ravel().tolist()
    )
    node = TrackerNode(
        context=ros_context,
        parameter_overrides=[
            Parameter("registration_file", Parameter.Type.STRING, str(path)),
            flat,
        ],
    )
    try:
        np.testing.assert_allclose(node.T_c_bminus, T_CV, atol=1e-12)
        assert "format suj" in node.registration_summary
    finally:
        node.destroy_node()


def test_the_real_registration_file_loads(ros_context):
    if REAL_FILE is None:
        pytest.skip(f"{_NAME} not present (../shared/data/real-dvrk)")
    node = tracker(ros_context, registration_file=str(REAL_FILE))
    try:
        assert "RCM-to-camera 0.1348 m" in node.registration_summary
        T = np.array(json.loads(REAL_FILE.read_text())["base-frame"]["transform"])
        np.testing.assert_allclose(node.T_c_bminus, T)
    finally:
        node.destroy_node()


def test_an_implausible_registration_refuses_start_up(ros_context, tmp_path):
    far = T_CV.copy()
    far[:3, 3] *= 10.0  # 1.3 m from the camera
    with pytest.raises(RegistrationCheckError, match="distance"):
        tracker(ros_context, registration_file=write(tmp_path / "far-open-cv.json", far))
    with pytest.raises(RegistrationCheckError):  # rows swapped: not a rotation
        tracker(
            ros_context,
            registration_file=write(tmp_path / "x.json", T_CV[[1, 0, 2, 3]]),
            registration_format="opencv",
        )


def test_live_base_frame_follows_measured_cp(ros_context, executor, spin_until):
    import rclpy

    node = tracker(ros_context, live_base_frame=True, camera_model="camera_config")
    probe = rclpy.create_node("probe", context=ros_context)
    for n in (node, probe):
        executor.add_node(n)
    builds = node.builds
    T_ref_base = FLIP_XY @ T_CV  # the console's base-frame: the camera, dVRK convention
    T_base_tip = make_transform(exp3(np.array([0.1, 0.2, 0.3])), np.array([0.01, 0.0, -0.1]))
    pub_cp = probe.create_publisher(PoseStamped, "/PSM1/measured_cp", 10)
    pub_local = probe.create_publisher(PoseStamped, "/PSM1/local/measured_cp", 10)
    for _ in range(50):
        if np.allclose(node.T_c_bminus, T_CV, atol=1e-6):
            break
        pub_cp.publish(cv.pose_stamped(5.0, "ECM", T_ref_base @ T_base_tip))
        pub_local.publish(cv.pose_stamped(5.0, "PSM1_base", T_base_tip))
        spin_until(executor, lambda: False, 0.1)
    np.testing.assert_allclose(node.T_c_bminus, T_CV, atol=1e-6)
    assert node.builds == builds + 1  # the tracker restarted with the new hand-eye
    np.testing.assert_allclose(inverse(node.tracker.T_c_bminus), inverse(T_CV), atol=1e-6)


def test_the_real_rig_parameter_set_names_known_parameters():
    data = yaml.safe_load(resolve("rigs/dvrk_psm1.yaml").read_text())
    known = {f.name for f in dataclasses.fields(TrackerNodeParams)}
    known |= {f.name for f in dataclasses.fields(KinematicsParams)}
    assert set(data["rcm_tracker"]["ros__parameters"]) <= known
    rig = data["rcm_rig_check"]["ros__parameters"]
    assert set(rig) <= {f.name for f in dataclasses.fields(RigCheckConfig)}
    base = dataclasses.asdict(RigCheckConfig.from_yaml())
    cfg = RigCheckConfig(**{**base, **rig})
    assert cfg.require_registration and cfg.rig == data["rcm_tracker"]["ros__parameters"]["rig"]
