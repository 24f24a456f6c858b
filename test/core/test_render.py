"""Synthetic stereo renderer and the batched tool model (rcm_control.tracking.render / model)."""

import dataclasses

import numpy as np
import pytest

from rcm_control.camera import StereoCamera, load_hand_eye
from rcm_control.exceptions import ConfigError, ShapeError
from rcm_control.kinematics import PsmKinematics
from rcm_control.linalg import inverse
from rcm_control.tracking.config import TrackerConfig
from rcm_control.tracking.markers import marker_mask
from rcm_control.tracking.model import ToolModel, hidden_by_cylinders
from rcm_control.tracking.render import RenderConfig, StereoRenderer, draw_overlay

Q = np.array([0.05, 0.05, 0.13, 0.4, 0.3, -0.2])


@pytest.fixture(scope="module")
def setup():
    kin = PsmKinematics.from_config()
    cam = StereoCamera.from_config()
    T_c_b, _ = load_hand_eye()
    return kin, cam, T_c_b, StereoRenderer(kin, cam)


def test_frames_are_bgr_and_deterministic_per_seed(setup):
    _kin, cam, T_c_b, ren = setup
    a = ren.render(Q, 0.4, T_c_b, np.random.default_rng(3))
    b = ren.render(Q, 0.4, T_c_b, np.random.default_rng(3))
    c = ren.render(Q, 0.4, T_c_b, np.random.default_rng(4))
    for img in a:
        assert img.shape == (cam.height, cam.width, 3) and img.dtype == np.uint8
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])
    assert np.abs(a[0].astype(int) - c[0].astype(int)).mean() > 0.5  # noise and light differ


def test_tool_hidden_frames_have_no_paint(setup):
    _kin, _cam, T_c_b, ren = setup
    cfg = TrackerConfig.from_yaml().detection
    left, right = ren.render(Q, 0.4, T_c_b, np.random.default_rng(0))
    assert marker_mask(left, cfg).sum() > 0 and marker_mask(right, cfg).sum() > 0
    left, right = ren.render(Q, 0.4, T_c_b, np.random.default_rng(0), tool_visible=False)
    assert marker_mask(left, cfg).sum() == 0 and marker_mask(right, cfg).sum() == 0


def test_shaft_is_dark_against_the_tissue(setup):
    kin, cam, T_c_b, ren = setup
    left, _ = ren.render(Q, 0.4, T_c_b, np.random.default_rng(0))
    # a point on the shaft axis 3 cm behind the wrist
    T_c_nb = T_c_b @ kin.nb_pose(Q)
    p = T_c_nb[:3, :3] @ np.array([0.0, 0.0, -0.03]) + T_c_nb[:3, 3]
    u, v = (round(float(x)) for x in cam.project(p[None])[0][0])
    shaft = left[v - 2 : v + 3, u - 2 : u + 3].mean()
    assert shaft < 0.6 * left.mean()


def test_optional_blur_and_occluders_change_the_frame(setup):
    kin, cam, T_c_b, ren = setup
    base = ren.render(Q, 0.4, T_c_b, np.random.default_rng(1))[0]
    look = dataclasses.replace(ren.cfg, blur_sigma=2.0, occluder_count=3, occluder_radius=60.0)
    other = StereoRenderer(kin, cam, look).render(Q, 0.4, T_c_b, np.random.default_rng(1))[0]
    assert np.abs(base.astype(int) - other.astype(int)).mean() > 1.0


def test_bad_inputs_raise(setup):
    _kin, _cam, T_c_b, ren = setup
    with pytest.raises(ShapeError):
        ren.render(Q[:4], 0.4, T_c_b, np.random.default_rng(0))
    with pytest.raises(ConfigError):
        ren.render(Q, float("nan"), T_c_b, np.random.default_rng(0))
    with pytest.raises(ConfigError, match="tissue_bgr"):
        dataclasses.replace(RenderConfig.from_yaml(), tissue_bgr=(1.0, 2.0))


def test_overlay_draws_on_a_copy(setup):
    _kin, _cam, T_c_b, ren = setup
    img = ren.render(Q, 0.4, T_c_b, np.random.default_rng(0))[0]
    out = draw_overlay(
        img, np.array([[100.0, 100.0]]), np.array([[200.0, 200.0]]), np.array([[300.0, 0.1]])
    )
    assert out.shape == img.shape and (out != img).any()


def test_batched_in_view_chain_matches_pinocchio(setup):
    kin = setup[0]
    model = ToolModel(kin)
    rng = np.random.default_rng(5)
    qs = rng.uniform(kin.lower, kin.upper, size=(4, kin.n))
    jaws = rng.uniform(0.0, 1.0, size=4)
    frames = model.in_view_frames(qs[:, kin.n_out :], jaws)
    for i, q in enumerate(qs):
        P = kin.link_poses(q)
        T_nb_base = inverse(P[kin.n_out])
        for link in range(kin.n_out, kin.n + 1):
            np.testing.assert_allclose(frames[link][i], T_nb_base @ P[link], atol=1e-12)
        j1, j2 = kin.jaw_poses(q, jaws[i])
        np.testing.assert_allclose(frames[kin.n + 1][i], T_nb_base @ j1, atol=1e-12)
        np.testing.assert_allclose(frames[kin.n + 2][i], T_nb_base @ j2, atol=1e-12)


def test_marker_normals_are_unit_and_point_away_from_the_body_axis(setup):
    model = ToolModel(setup[0])
    np.testing.assert_allclose(np.linalg.norm(model.marker_normals, axis=1), 1.0)
    # front/back pairs face opposite ways
    names = list(model.marker_names)
    for a, b in (("roll_1_front", "roll_1_back"), ("pitch_3_front", "pitch_3_back")):
        na, nb = model.marker_normals[names.index(a)], model.marker_normals[names.index(b)]
        assert na @ nb == pytest.approx(-1.0)


def test_cylinder_occlusion():
    # cylinder along x at depth 0.1 m, radius 5 mm, from x=-0.02 to 0.02
    p0 = np.array([[[-0.02, 0.0, 0.1]]])
    p1 = np.array([[[0.02, 0.0, 0.1]]])
    P = np.array(
        [
            [
                [0.0, 0.0, 0.12],
                [0.0, 0.0, 0.08],
                [0.0, 0.02, 0.12],
                [0.05, 0.0, 0.12],
                [0.0, 0.0, 0.1 - 0.005],
            ]
        ]
    )
    hidden = hidden_by_cylinders(P, p0, p1, np.array([0.005]))[0]
    # behind: hidden; in front, beside, beyond the end, and on the surface: visible
    assert hidden.tolist() == [True, False, False, False, False]
