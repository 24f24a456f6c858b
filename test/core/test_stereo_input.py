"""Stereo camera input: camera_info checks and the model from P, rectification, Bayer, sync, readings."""

import cv2
import numpy as np
import pytest

from rcm_control.camera import StereoCamera
from rcm_control.exceptions import ConfigError, InputError, OutOfOrderError, StaleInputError
from rcm_control.linalg import exp3
from rcm_control.stereo_input import (
    CameraInfoData,
    CameraInfoError,
    ReadingHistory,
    Rectifier,
    StereoChecks,
    StereoSync,
    debayer,
    default_slop_s,
    stereo_model,
)

CHECKS = StereoChecks(stereo_tolerance_px=0.5, min_baseline_m=0.001, max_baseline_m=0.02)
CAM = StereoCamera.from_config("camera")
K_RAW = np.array([[868.0, 0.0, 314.0], [0.0, 871.0, 259.0], [0.0, 0.0, 1.0]])
D_RAW = np.array([-0.11, 0.06, 0.0008, -0.0006, 0.0])
R_RECT = exp3(np.array([0.003, -0.004, 0.002]))


def info(eye, P=None, width=None, height=None, K=K_RAW, D=D_RAW, R=R_RECT, model="plumb_bob"):
    P = CAM.P(eye) if P is None else P
    return CameraInfoData.from_fields(
        eye,
        CAM.width if width is None else width,
        CAM.height if height is None else height,
        np.asarray(K).reshape(9),
        D,
        np.asarray(R).reshape(9),
        np.asarray(P).reshape(12),
        model,
        f"/endoscope/{eye}_frame",
    )


def right_P(changes=None):
    P = CAM.P("right")
    for (i, j), v in (changes or {}).items():
        P[i, j] = v
    return P


# ---------------------------------------------------------------------- the model from P
def test_model_from_calibrated_style_camera_info_uses_P_not_K():
    cam = stereo_model(info("left"), info("right"), CHECKS)
    assert (cam.fx, cam.fy, cam.cx, cam.cy) == (CAM.fx, CAM.fy, CAM.cx, CAM.cy)
    assert cam.baseline == pytest.approx(CAM.baseline, rel=1e-12)
    assert (cam.width, cam.height) == (CAM.width, CAM.height)
    assert cam.frame_id("left") == "/endoscope/left_frame"
    assert info("left").distorted  # K != P and D != 0: a calibrated rig's camera_info
    assert not info("left", K=CAM.K, D=np.zeros(5), R=np.eye(3)).distorted


@pytest.mark.parametrize(
    ("left", "right", "field", "value"),
    [
        ({}, {"width": 800}, "width x height", "800x512"),
        ({}, {"P": right_P({(1, 1): 890.0})}, "P[1,1] (fy)", 890.0),
        ({}, {"P": right_P({(0, 0): 870.0})}, "P[0,0] (fx)", 870.0),
        ({}, {"P": right_P({(1, 2): 250.0})}, "P[1,2] (cy)", 250.0),
        ({}, {"P": right_P({(0, 2): 330.0})}, "P[0,2] (cx)", 330.0),
        ({}, {"P": right_P({(0, 3): 4.84})}, "P[0,3]", 4.84),  # sign: eyes swapped
        ({}, {"P": right_P({(0, 3): -0.0055})}, "P[0,3]", -0.0055),  # metres, not px * m
        ({}, {"P": right_P({(1, 3): -4.84})}, "P[1,3]", -4.84),  # vertical stereo
        ({"P": right_P()}, {}, "P[0,3]", pytest.approx(-4.84)),  # the left one is the right P
    ],
)
def test_inconsistent_pairs_name_the_field_and_value(left, right, field, value):
    with pytest.raises(CameraInfoError) as e:
        stereo_model(info("left", **left), info("right", **right), CHECKS)
    assert e.value.field == field and e.value.value == value
    assert field in str(e.value)


def test_malformed_camera_info_is_refused():
    with pytest.raises(CameraInfoError, match="P"):
        CameraInfoData.from_fields("left", 640, 512, np.eye(3).ravel(), [], np.eye(3).ravel(),
                                   np.zeros(12), "plumb_bob", "f")  # fmt: skip
    with pytest.raises(CameraInfoError, match="12 entries"):
        CameraInfoData.from_fields("left", 640, 512, np.eye(3).ravel(), [], np.eye(3).ravel(),
                                   np.ones(9), "plumb_bob", "f")  # fmt: skip
    with pytest.raises(CameraInfoError, match="not finite"):
        info("left", D=[np.nan, 0, 0, 0, 0])
    with pytest.raises(CameraInfoError, match="empty"):
        info("left", width=0)


def test_stereo_checks_config_is_checked():
    with pytest.raises(ConfigError):
        StereoChecks(stereo_tolerance_px=0.5, min_baseline_m=0.02, max_baseline_m=0.01)


# ---------------------------------------------------------------------- rectification
def _scene(h, w):
    """A textured rectified image (checkerboard + gradient)."""
    v, u = np.mgrid[0:h, 0:w]
    board = (((u // 24) + (v // 24)) % 2 * 150 + 50).astype(np.uint8)
    img = np.stack((board, (u * 255 // w).astype(np.uint8), (v * 255 // h).astype(np.uint8)), 2)
    return np.ascontiguousarray(img)


def _distort(rect, ci):
    """The raw image whose rectification (K, D, R -> P) is ``rect``."""
    h, w = rect.shape[:2]
    u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
    pts = np.stack((u.ravel(), v.ravel()), 1).reshape(-1, 1, 2)
    m = cv2.undistortPoints(pts, ci.K, ci.D, R=ci.R, P=ci.P[:, :3]).reshape(h, w, 2)
    return cv2.remap(rect, m[..., 0].astype(np.float32), m[..., 1].astype(np.float32),
                     cv2.INTER_LINEAR)  # fmt: skip


def test_rectifier_undoes_the_distortion_and_builds_its_maps_once():
    ci = info("left")
    rect = _scene(ci.height, ci.width)
    raw = _distort(rect, ci)
    r = Rectifier("left")
    out = r.rectify(raw, ci)
    inner = np.s_[60:-60, 60:-60]
    err_raw = np.abs(raw[inner].astype(float) - rect[inner]).mean()
    err_out = np.abs(out[inner].astype(float) - rect[inner]).mean()
    assert err_raw > 10.0 and err_out < 0.2 * err_raw, (err_raw, err_out)
    for _ in range(3):
        r.rectify(raw, ci)
    assert r.builds == 1
    r.rectify(raw, info("left", D=D_RAW * 0.5))  # a new calibration: new maps
    assert r.builds == 2


def test_rectifier_refuses_a_size_mismatch_and_an_unknown_model():
    with pytest.raises(InputError, match="640x512"):
        Rectifier("left").rectify(np.zeros((100, 100, 3), np.uint8), info("left"))
    with pytest.raises(CameraInfoError, match="distortion_model"):
        Rectifier("left").rectify(np.zeros((512, 640, 3), np.uint8), info("left", model="weird"))


def test_debayer_recovers_a_flat_colour():
    bgr = (40, 120, 200)
    mosaic = np.zeros((32, 32), np.uint8)
    mosaic[0::2, 0::2] = bgr[2]  # R of rggb
    mosaic[0::2, 1::2] = bgr[1]
    mosaic[1::2, 0::2] = bgr[1]
    mosaic[1::2, 1::2] = bgr[0]  # B
    out = debayer("bayer_rggb8", mosaic)
    assert out.shape == (32, 32, 3)
    np.testing.assert_array_equal(out[4:-4, 4:-4].reshape(-1, 3).min(0), bgr)
    np.testing.assert_array_equal(out[4:-4, 4:-4].reshape(-1, 3).max(0), bgr)
    with pytest.raises(InputError, match="bayer_xyz8"):
        debayer("bayer_xyz8", mosaic)


# ---------------------------------------------------------------------- sync
def test_slop_defaults_to_half_a_frame():
    assert default_slop_s(0.0, 30.0) == pytest.approx(1 / 60)
    assert default_slop_s(0.004, 30.0) == 0.004


def test_sync_pairs_within_the_slop_and_the_newest_pair_wins():
    s = StereoSync(0.010, 4)
    assert s.add("left", 1.000, "L1") is None
    assert s.add("right", 1.004, "R1") == (1.000, "L1", "R1")
    assert s.last_skew_s == pytest.approx(0.004)
    assert s.add("left", 1.100, "L2") is None
    assert s.add("right", 1.120, "R2") is None  # 20 ms apart: not a pair
    assert s.add("left", 1.127, "L3") == (1.127, "L3", "R2")  # the closest partner
    # L2 was dropped with the pair: a late right image of 1.10 cannot pair with it
    with pytest.raises(OutOfOrderError):
        s.add("right", 1.110, "R-late")  # also older than the previous right image


def test_sync_refuses_out_of_order_stamps_per_eye():
    s = StereoSync(0.010, 4)
    s.add("left", 2.0, "a")
    with pytest.raises(OutOfOrderError, match="left image"):
        s.add("left", 1.9, "b")
    with pytest.raises(ConfigError):
        StereoSync(0.0, 4)


# ---------------------------------------------------------------------- readings at image time
def test_readings_are_interpolated_at_the_query_time():
    h = ReadingHistory("measured_js", 10, 0.05)
    h.add(1.00, [0.0, 1.0])
    h.add(1.01, [0.1, 1.0])
    h.add(1.02, [0.3, 2.0])
    np.testing.assert_allclose(h.at(1.015), [0.2, 1.5])
    np.testing.assert_allclose(h.at(1.01), [0.1, 1.0])
    np.testing.assert_allclose(h.at(1.005), [0.05, 1.0])
    np.testing.assert_allclose(h.at(1.03), [0.3, 2.0])  # after the newest, within the gap
    assert h.newest_s == 1.02


def test_readings_stale_and_out_of_order_are_refused():
    h = ReadingHistory("measured_js", 10, 0.05)
    with pytest.raises(StaleInputError, match="none received"):
        h.at(1.0)
    h.add(1.0, [0.0])
    h.add(1.2, [1.0])  # a 200 ms hole
    with pytest.raises(StaleInputError, match="gap"):
        h.at(1.1)
    with pytest.raises(StaleInputError):
        h.at(1.3)  # 100 ms after the newest
    with pytest.raises(StaleInputError, match="oldest"):
        h.at(0.9)
    with pytest.raises(OutOfOrderError):
        h.add(1.1, [0.5])
