"""Stereo camera model and hand-eye calibration (rcm_control.camera)."""

import dataclasses

import numpy as np
import pytest

from rcm_control.camera import (
    CameraConfig,
    MarkerGeometry,
    StereoCamera,
    calibrated_hand_eye,
    camera_section,
    load_hand_eye,
    look_at,
    pick,
)
from rcm_control.config import from_mapping
from rcm_control.exceptions import ConfigError, NonFiniteError, ShapeError
from rcm_control.linalg import inverse, rotation_angle


@pytest.fixture(scope="module")
def cam():
    return StereoCamera.from_config()


def test_config_is_dvrk_like(cam):
    assert (cam.width, cam.height) == (640, 512)
    assert 600.0 < cam.fx < 1200.0
    assert 0.003 < cam.baseline < 0.008


def test_projection_matches_camera_info_matrices(cam):
    rng = np.random.default_rng(0)
    P = rng.uniform([-0.03, -0.03, 0.05], [0.03, 0.03, 0.2], size=(20, 3))
    uv_l, uv_r = cam.project(P)
    for uv, eye in ((uv_l, "left"), (uv_r, "right")):
        h = (cam.P(eye) @ np.column_stack((P, np.ones(len(P)))).T).T
        np.testing.assert_allclose(uv, h[:, :2] / h[:, 2:], atol=1e-9)
    # rectified: same rows, disparity fx * B / Z
    np.testing.assert_allclose(uv_l[:, 1], uv_r[:, 1], atol=1e-9)
    np.testing.assert_allclose(uv_l[:, 0] - uv_r[:, 0], cam.fx * cam.baseline / P[:, 2])
    np.testing.assert_allclose(cam.triangulate(uv_l, uv_r), P, atol=1e-12)
    assert cam.D.shape == (5,) and not cam.D.any()
    np.testing.assert_array_equal(cam.R, np.eye(3))


def test_points_behind_the_camera_project_to_nan(cam):
    uv_l, uv_r = cam.project([[0.0, 0.0, -0.1], [0.0, 0.0, 0.1]])
    assert np.isnan(uv_l[0]).all() and np.isnan(uv_r[0]).all()
    assert np.isfinite(uv_l[1]).all()


def test_bad_points_raise_typed_errors(cam):
    with pytest.raises(ShapeError):
        cam.project(np.zeros((4, 2)))
    with pytest.raises(ShapeError):
        cam.project(np.zeros(3))
    with pytest.raises(NonFiniteError):
        cam.project([[0.0, np.nan, 0.1]])
    with pytest.raises(ConfigError):
        cam.P("middle")


def test_look_at_puts_the_target_on_the_optical_axis_and_up_to_the_top(cam):
    eye, target, up = (
        np.array([0.07, 0.02, -0.02]),
        np.array([0.0, 0.0, -0.125]),
        np.array([0, 0, 1.0]),
    )
    T_c_b = look_at(eye, target, up)
    p = T_c_b[:3, :3] @ target + T_c_b[:3, 3]
    assert p[0] == pytest.approx(0.0, abs=1e-12) and p[1] == pytest.approx(0.0, abs=1e-12)
    assert p[2] == pytest.approx(np.linalg.norm(target - eye))
    above = T_c_b[:3, :3] @ (target + 0.01 * up) + T_c_b[:3, 3]
    assert above[1] < 0.0  # y points down in the image
    np.testing.assert_allclose(inverse(T_c_b)[:3, 3], eye, atol=1e-12)
    with pytest.raises(ConfigError):
        look_at(eye, eye, up)
    with pytest.raises(ConfigError):
        look_at(np.zeros(3), np.array([0.0, 0.0, 1.0]), np.array([0.0, 0.0, 2.0]))


def test_hand_eye_error_has_the_configured_size():
    T_c_b, T_c_bminus = load_hand_eye()
    T_b_bminus = inverse(T_c_b) @ T_c_bminus
    assert np.linalg.norm(T_b_bminus[:3, 3]) == pytest.approx(0.010, rel=1e-3)
    assert np.degrees(rotation_angle(T_b_bminus[:3, :3])) == pytest.approx(3.0, rel=1e-2)
    T = calibrated_hand_eye(T_c_b, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0])
    np.testing.assert_allclose(T, T_c_b)
    with pytest.raises(ShapeError):
        calibrated_hand_eye(T_c_b, [0.0, 0.0], [0.0, 0.0, 0.0])


def test_bad_camera_config_names_key_and_value():
    data = pick(CameraConfig, camera_section())
    with pytest.raises(ConfigError, match="width"):
        from_mapping(CameraConfig, {**data, "width": 0}, "rcm_endoscope")
    with pytest.raises(ConfigError, match="baseline"):
        from_mapping(CameraConfig, {**data, "baseline": -1.0}, "rcm_endoscope")
    cfg = from_mapping(CameraConfig, data, "rcm_endoscope")
    assert dataclasses.replace(cfg, fx=500.0).fx == 500.0


def test_marker_geometry_has_one_source(tmp_path):
    """The marker discs' radius and visibility angle live in config/camera.yaml only: the
    renderer and the tracker's model read the same values, and the tracker's file has none."""
    import yaml

    from rcm_control.config import load_yaml
    from rcm_control.tracking.render import RenderConfig

    geo = MarkerGeometry.from_config()
    look = RenderConfig.from_yaml()
    assert (geo.marker_radius, geo.marker_min_cos) == (look.marker_radius, look.marker_min_cos)
    groups = load_yaml("tracker", node="rcm_tracker")
    keys = {(g, k) for g, section in groups.items() for k in section}
    assert not any(k == "marker_radius" for _, k in keys)
    # the fits' own, lower threshold is a tracker setting (fit.marker_min_cos), not the paint's
    assert [g for g, k in keys if k == "marker_min_cos"] == ["fit"]
    bad = tmp_path / "camera.yaml"
    section = {**camera_section(), "marker_radius": -1.0}
    bad.write_text(yaml.safe_dump({"rcm_endoscope": {"ros__parameters": section}}))
    with pytest.raises(ConfigError) as err:
        MarkerGeometry.from_config(bad)
    assert err.value.key == "rcm_endoscope.marker_radius"
