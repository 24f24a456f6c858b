"""Hand-eye registration files: the three formats, detection, checks, the live base frame."""

import json
import os
from pathlib import Path

import numpy as np
import pytest

from rcm_control.exceptions import ConfigError, InputError
from rcm_control.linalg import exp3, make_transform
from rcm_control.registration import (
    FLIP_XY,
    RegistrationCheckError,
    RegistrationChecks,
    RegistrationFormatError,
    dvrk_to_opencv,
    live_base_frame,
    load_registration,
    load_registration_params,
)


def _real_file() -> Path:
    """The real registration in ``$RCM_REAL_DVRK_DIR`` or a ``shared/data/real-dvrk`` beside the repo."""
    name = "PSM2_registration_opencv.json"
    if os.environ.get("RCM_REAL_DVRK_DIR"):
        return Path(os.environ["RCM_REAL_DVRK_DIR"]) / name
    for parent in Path(__file__).resolve().parents:
        if (parent / "shared" / "data" / "real-dvrk" / name).is_file():
            return parent / "shared" / "data" / "real-dvrk" / name
    return Path("shared/data/real-dvrk") / name  # absent: the test says so and skips


REAL_FILE = _real_file()
CHECKS = RegistrationChecks.from_yaml()
# PSM base 12 cm in front of the camera, tilted: a plausible T_cam_base
T_CV = make_transform(exp3(np.array([0.4, -1.1, 2.3])), np.array([0.03, -0.05, 0.11]))
T_ECM = make_transform(exp3(np.array([0.1, 0.2, -0.3])), np.array([0.0, 0.01, 0.2]))


def write_opencv(path, T, frame="/left_frame"):
    body = json.dumps({"reference-frame": frame, "transform": np.asarray(T).tolist()})
    path.write_text('{\n"base-frame": ' + body + "\n}\n")  # as the tool writes it
    return path


def write_dvrk_fragment(path, T, frame="/left_frame"):
    body = json.dumps({"reference-frame": frame, "transform": (FLIP_XY @ T).tolist()})
    path.write_text('"base-frame": ' + body + "\n")  # as the tool writes it: a bare fragment
    return path


def test_opencv_and_dvrk_copies_load_to_the_same_transform(tmp_path):
    a = load_registration(write_opencv(tmp_path / "PSM1-registration-open-cv.json", T_CV))
    b = load_registration(write_dvrk_fragment(tmp_path / "PSM1-registration-dVRK.json", T_CV))
    assert (a.fmt, b.fmt) == ("opencv", "dvrk")
    np.testing.assert_allclose(a.T_cam_base, T_CV, atol=1e-12)
    np.testing.assert_allclose(b.T_cam_base, T_CV, atol=1e-12)
    assert a.reference_frame == b.reference_frame == "/left_frame"
    assert a.distance_m == pytest.approx(np.linalg.norm(T_CV[:3, 3]))
    assert "opencv" in a.summary() and "0.1" in a.summary()


def test_wrapped_dvrk_object_named_by_the_caller(tmp_path):
    path = tmp_path / "registration.json"
    # a dVRK transform wrapped in braces has the shape of an opencv file
    write_opencv(path, FLIP_XY @ T_CV)
    with pytest.raises(RegistrationFormatError, match="name the format") as err:
        load_registration(path)
    assert err.value.path == str(path)
    reg = load_registration(path, "dvrk")
    np.testing.assert_allclose(reg.T_cam_base, T_CV, atol=1e-12)
    assert reg.detected_by == "named by the caller"


def test_suj_entry_needs_the_ecm_pose_and_round_trips(tmp_path):
    path = tmp_path / "suj.json"
    path.write_text(json.dumps({"name": "PSM1", "measured_cp": (T_ECM @ FLIP_XY @ T_CV).tolist()}))
    with pytest.raises(RegistrationFormatError, match="ECM"):
        load_registration(path)
    reg = load_registration(path, ecm_local_cp=T_ECM)
    assert (reg.fmt, reg.arm, reg.reference_frame) == ("suj", "PSM1", "ECM")
    np.testing.assert_allclose(reg.T_cam_base, T_CV, atol=1e-12)


def test_node_parameters_give_the_ecm_pose_to_a_suj_entry_only(tmp_path):
    suj = tmp_path / "suj.json"
    suj.write_text(json.dumps({"name": "PSM1", "measured_cp": (T_ECM @ FLIP_XY @ T_CV).tolist()}))
    reg = load_registration_params(suj, "detect", T_ECM.ravel().tolist())
    np.testing.assert_allclose(reg.T_cam_base, T_CV, atol=1e-12)
    with pytest.raises(RegistrationFormatError, match="ECM"):
        load_registration_params(suj, "detect", [0.0] * 16)  # all zero: not given
    with pytest.raises(RegistrationCheckError, match="16 numbers"):
        load_registration_params(suj, "suj", [1.0] * 9)
    # an opencv file ignores the ECM pose
    cv_file = write_opencv(tmp_path / "PSM1-registration-open-cv.json", T_CV)
    reg = load_registration_params(cv_file, "detect", T_ECM.ravel().tolist())
    np.testing.assert_allclose(reg.T_cam_base, T_CV, atol=1e-12)


def test_named_format_must_fit_the_content(tmp_path):
    path = write_opencv(tmp_path / "x_opencv.json", T_CV)
    with pytest.raises(RegistrationFormatError, match="suj"):
        load_registration(path, "suj", ecm_local_cp=np.eye(4))
    with pytest.raises(RegistrationFormatError, match="one of"):
        load_registration(path, "ros")
    with pytest.raises(RegistrationFormatError, match="suj entry"):
        load_registration(path, ecm_local_cp=np.eye(4))


def test_name_and_content_disagree(tmp_path):
    path = write_dvrk_fragment(tmp_path / "PSM1-registration-open-cv.json", T_CV)
    with pytest.raises(RegistrationFormatError, match="fragment"):
        load_registration(path)


def test_unknown_format_and_not_json(tmp_path):
    a = tmp_path / "a.json"
    a.write_text(json.dumps({"rotation": np.eye(3).tolist()}))
    with pytest.raises(RegistrationFormatError, match="unknown format") as err:
        load_registration(a)
    assert err.value.value == ["rotation"]
    b = tmp_path / "b.json"
    b.write_text("base-frame: [1, 2")
    with pytest.raises(RegistrationFormatError, match="not JSON"):
        load_registration(b)
    with pytest.raises(RegistrationFormatError, match="cannot read"):
        load_registration(tmp_path / "missing_opencv.json")


def test_bad_rotation_is_refused_with_the_value(tmp_path):
    bad = T_CV.copy()
    bad[:3, :3] *= 1.01  # a scaled rotation
    with pytest.raises(RegistrationCheckError, match="proper rotation") as err:
        load_registration(write_opencv(tmp_path / "r_opencv.json", bad))
    np.testing.assert_allclose(err.value.value, bad[:3, :3].tolist())
    mirror = T_CV.copy()
    mirror[:3, 0] *= -1.0  # orthonormal but det -1
    with pytest.raises(RegistrationCheckError, match="det -1"):
        load_registration(write_opencv(tmp_path / "m_opencv.json", mirror))
    nan = T_CV.copy()
    nan[0, 3] = np.nan
    with pytest.raises(RegistrationCheckError):
        load_registration(write_opencv(tmp_path / "n_opencv.json", nan))


def test_implausible_distance_is_refused(tmp_path):
    far = T_CV.copy()
    far[:3, 3] = [0.0, 0.0, 2.0]  # 2 m: a registration in mm read as m, or worse
    with pytest.raises(RegistrationCheckError, match="distance") as err:
        load_registration(write_opencv(tmp_path / "f_opencv.json", far))
    assert err.value.value == pytest.approx(2.0)
    near = T_CV.copy()
    near[:3, 3] = [0.0, 0.0, 0.001]
    with pytest.raises(RegistrationCheckError, match="distance"):
        load_registration(write_opencv(tmp_path / "c_opencv.json", near))


def test_checks_config_rejects_an_empty_range():
    with pytest.raises(ConfigError, match="max_distance_m"):
        RegistrationChecks(1e-4, 0.5, 0.1)


def test_real_registration_file_loads():
    if not REAL_FILE.is_file():
        pytest.skip(f"{REAL_FILE} absent: the real dVRK data is not on this machine")
    reg = load_registration(REAL_FILE)
    assert (reg.fmt, reg.reference_frame) == ("opencv", "/decklink_frame")
    assert reg.distance_m == pytest.approx(0.1348, abs=1e-3)  # the tool's own print: 0.135 m
    assert reg.T_cam_base[2, 3] > 0.0  # the RCM is in front of the camera


def test_live_base_frame_recovers_the_base_and_follows_the_ecm():
    rng = np.random.default_rng(3)
    T_base_tip = make_transform(exp3(rng.normal(size=3)), np.array([0.01, -0.02, -0.12]))
    for T_ref_base in (T_ECM, T_ECM @ make_transform(exp3([0.0, 0.05, 0.0]), np.zeros(3))):
        T_ref_tip = T_ref_base @ T_base_tip  # what the console reports as measured_cp
        np.testing.assert_allclose(live_base_frame(T_ref_tip, T_base_tip), T_ref_base, atol=1e-12)
    # reference frame = the dVRK camera: converting gives the OpenCV T_cam_base
    T_dvrkcam_tip = FLIP_XY @ T_CV @ T_base_tip
    np.testing.assert_allclose(
        dvrk_to_opencv(live_base_frame(T_dvrkcam_tip, T_base_tip)), T_CV, atol=1e-12
    )
    with pytest.raises(InputError, match="local/measured_cp"):
        live_base_frame(T_ref_tip, np.diag([1.0, 1.0, 2.0, 1.0]))
