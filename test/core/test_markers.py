"""Marker and shaft-line detection on rendered frames (rcm_control.tracking.markers / lines)."""

import dataclasses

import numpy as np
import pytest
from scipy.optimize import linear_sum_assignment

from rcm_control.bench.tracker import BenchConfig, true_joints
from rcm_control.camera import StereoCamera, load_hand_eye
from rcm_control.config import load_yaml
from rcm_control.exceptions import ImageError, InputError, ShapeError
from rcm_control.kinematics import PsmKinematics
from rcm_control.tracking.config import TrackerConfig
from rcm_control.tracking.lines import detect_shaft_lines, normalise_lines
from rcm_control.tracking.markers import check_image, detect_marker_blobs
from rcm_control.tracking.model import ToolModel
from rcm_control.tracking.projection import shaft_lines
from rcm_control.tracking.render import StereoRenderer
from rcm_control.tracking.tracker import LumpedErrorTracker

#: [px] how far OpenCV's anti-aliased disc drawing reaches beyond the ellipse's semi-axes.
_AA_RIM = 0.5


@pytest.fixture(scope="module")
def setup():
    kin = PsmKinematics.from_config()
    cam = StereoCamera.from_config()
    T_c_b, _ = load_hand_eye()
    ren = StereoRenderer(kin, cam)
    return kin, cam, T_c_b, ren, TrackerConfig.from_yaml(), BenchConfig.from_yaml()


def test_detector_finds_unoccluded_markers_within_half_a_pixel(setup):
    """Markers whose blob has its full drawn area (not overlapped by a nearer part) are found
    within 0.5 px of their projections (95 %; the rest, slivers hidden at the rim, within 1 px)."""
    kin, cam, T_c_b, ren, cfg, bench = setup
    rng = np.random.default_rng(0)
    errors, full, drawn = [], 0, 0
    for t in np.linspace(0.0, 20.0, 12):
        q, jaw = true_joints(bench, t)
        left, right = ren.render(q, jaw, T_c_b, rng)
        vm = ren.visible_markers(q, jaw, T_c_b)
        P = vm[vm[:, 3] > 0, :3]
        normals = _normals_in_camera(kin, T_c_b, q, jaw)[vm[:, 3] > 0]
        for img, uv in zip((left, right), cam.project(P), strict=True):
            det, area = detect_marker_blobs(img, cfg.detection)
            drawn += len(uv)
            C = np.linalg.norm(uv[:, None] - det[None], axis=2)
            rows, cols = linear_sum_assignment(C)
            r_px = ren.cfg.marker_radius * cam.fx / P[rows, 2]
            cosv = np.abs(np.einsum("mi,mi->m", normals[rows], -P[rows])) / np.linalg.norm(
                P[rows], axis=1
            )
            # the detector counts paint by coverage; OpenCV's anti-aliased fill reaches half a
            # pixel beyond the ellipse's semi-axes (r, r cos)
            expected = np.pi * (r_px + _AA_RIM) * (r_px * cosv + _AA_RIM)
            clean = np.abs(area[cols] / expected - 1.0) < 0.1
            full += int(clean.sum())
            errors.extend(C[rows, cols][clean])
    errors = np.array(errors)
    assert full >= 0.5 * drawn  # most markers are not overlapped by another part
    assert np.mean(errors < 0.5) >= 0.95, errors
    assert np.median(errors) < 0.15
    assert errors.max() < 1.0


def _normals_in_camera(kin, T_c_b, q, jaw):
    model = ToolModel(kin)
    T_c_nb = (T_c_b @ kin.nb_pose(q))[None]
    _, n = model.markers_in(T_c_nb, model.in_view_frames(q[None, kin.n_out :], np.array([jaw])))
    return n[0]


def test_shaft_lines_match_the_projected_contours(setup):
    kin, cam, T_c_b, ren, cfg, bench = setup
    rng = np.random.default_rng(1)
    for t in (0.0, 5.0, 12.0):
        q, jaw = true_joints(bench, t)
        left, right = ren.render(q, jaw, T_c_b, rng)
        T_c_nb = (T_c_b @ kin.nb_pose(q))[None]
        for img, offset in ((left, 0.0), (right, cam.baseline)):
            pred, valid = shaft_lines(T_c_nb, kin.shaft.radius, cam, offset)
            assert valid[0]
            det = detect_shaft_lines(img, cfg.detection)
            for rho, theta in pred[0]:  # each contour has a detected line close to it
                d_rho = np.abs(det[:, 0] - rho)
                d_theta = np.abs(np.angle(np.exp(1j * (det[:, 1] - theta))))
                assert np.any((d_rho < 3.0) & (d_theta < 0.02)), (rho, theta, det)


def test_line_normalisation_is_unique():
    out = normalise_lines(np.array([[-10.0, 0.5], [10.0, 0.5 + np.pi], [5.0, 4.0]]))
    assert (out[:, 0] >= 0).all() and (np.abs(out[:, 1]) <= np.pi).all()
    np.testing.assert_allclose(out[0], out[1])
    np.testing.assert_allclose(out[2], [5.0, 4.0 - 2 * np.pi])


def test_bad_images_raise_typed_errors(setup):
    cfg = setup[4]
    with pytest.raises(ImageError):
        detect_marker_blobs(np.zeros((0, 0, 3), np.uint8), cfg.detection)
    with pytest.raises(ImageError):
        detect_marker_blobs(np.zeros((10, 10, 3), np.float32), cfg.detection)
    with pytest.raises(ImageError):
        detect_shaft_lines(np.zeros((10, 10), np.uint8), cfg.detection)
    with pytest.raises(ImageError):
        check_image([[1, 2, 3]], "img")
    with pytest.raises(ShapeError):
        check_image(np.zeros((10, 10, 3), np.uint8), "img", (20, 10))
    assert issubclass(ImageError, InputError)


def test_empty_scene_has_no_markers(setup):
    _kin, _cam, T_c_b, ren, cfg, _bench = setup
    left, _ = ren.render(
        np.array([0.0, 0.0, 0.13, 0, 0, 0]),
        0.3,
        T_c_b,
        np.random.default_rng(0),
        tool_visible=False,
    )
    assert len(detect_marker_blobs(left, cfg.detection)[0]) == 0
    tight = dataclasses.replace(cfg.detection, line_max_count=0)
    assert detect_shaft_lines(left, tight).shape == (0, 2)


def _true_view(setup, q, jaw):
    """A tracker and its view of the true state (exact hand-eye, no corrections) at true
    joints ``q``, ``jaw``."""
    kin, cam, T_c_b, _ren, cfg, _bench = setup
    trk = LumpedErrorTracker(kin, cam, cfg, T_c_b, np.random.default_rng(0))
    return trk, trk.projection.view(np.eye(4)[None], np.zeros((1, kin.n_in + 1)), q, jaw)


def test_touching_discs_are_expected_as_the_one_blob_detected(setup):
    """At the bench's start (t = 0.2 s) the roll_2 and pitch_1 front discs touch in both eyes:
    the detector finds one blob, more than 3 px from either disc's centre. The tracker expects
    the two as one marker, and every detection lies within 0.5 px of an expected marker."""
    _kin, cam, T_c_b, ren, cfg, bench = setup
    q, jaw = true_joints(bench, 0.2)
    left, right = ren.render(q, jaw, T_c_b, np.random.default_rng(0))
    trk, view = _true_view(setup, q, jaw)
    for img, offset in ((left, 0.0), (right, cam.baseline)):
        det, _ = detect_marker_blobs(img, cfg.detection)
        uv, vis = trk.projection.expected(view, offset)
        uv = uv[0][vis[0]]
        nearest = np.linalg.norm(det[:, None] - uv[None], axis=2).min(axis=1)
        assert nearest.max() < 0.5, nearest
        centres = cam.project_eye(view.points[0], offset)
        apart = np.linalg.norm(det[:, None] - centres[None], axis=2).min(axis=1)
        assert apart.max() > 3.0, apart  # the premise: a blob between two disc centres


def _mock_home(kin):
    """True joints and jaw of the mock PSM at its start (config/mock_psm.yaml)."""
    mock = load_yaml("mock_psm", node="mock_psm")
    q = np.array(mock["initial_q"]) + np.array(mock["reading_error"])
    return q, mock["initial_jaw"] + mock["jaw_reading_error"]


def test_nearly_touching_discs_follow_the_blob_the_frame_shows(setup):
    """At the mock PSM's start two wrist discs' model ellipses lie 1-2.5 px apart (beyond
    ``marker_merge_margin``), and the detector finds one blob between them (the drawn rims
    meet). From the model alone the tracker expects two markers, the nearest over 2 px from
    that blob; with the frame's detections it expects one, within 0.5 px of it."""
    kin, _cam, T_c_b, ren, cfg, _bench = setup
    q, jaw = _mock_home(kin)
    left, _ = ren.render(q, jaw, T_c_b, np.random.default_rng(0))
    det, _ = detect_marker_blobs(left, cfg.detection)
    trk, view = _true_view(setup, q, jaw)
    proj = trk.projection
    uv_v, vis_v, _ = proj.visible(view, 0.0)
    centres = uv_v[0][vis_v[0]]
    model_uv, model_vis = proj.expected(view, 0.0)
    seen_uv, seen_vis = proj.expected(view, 0.0, detections=det)
    model_uv, seen_uv = model_uv[0][model_vis[0]], seen_uv[0][seen_vis[0]]
    # the blob that lies between two disc centres (over 2 px from every centre)
    off = np.linalg.norm(det[:, None] - centres[None], axis=2).min(axis=1)
    assert (off > 2.0).sum() == 1, off
    blob = det[np.argmax(off)]
    assert np.linalg.norm(model_uv - blob, axis=1).min() > 2.0
    assert np.linalg.norm(seen_uv - blob, axis=1).min() < 0.5
    assert len(seen_uv) == len(model_uv) - 1
    # every detection within 0.5 px of an expected marker
    nearest = np.linalg.norm(det[:, None] - seen_uv[None], axis=2).min(axis=1)
    assert nearest.max() < 0.5, nearest


def test_partly_covered_discs_are_not_expected(setup):
    """At 0.93 s of the bench the yaw_2 jaw marker's centre is still in view of the right eye,
    but its rim is covered: the blob is a sliver (6 of 24 px^2) more than 1 px off its centre.
    The tracker does not expect it."""
    kin, cam, T_c_b, ren, cfg, bench = setup
    t = 28.0 / 30.0
    q, jaw = true_joints(bench, t)
    _, right = ren.render(q, jaw, T_c_b, np.random.default_rng(0))
    det, _ = detect_marker_blobs(right, cfg.detection)
    yaw_2 = [m.name for m in kin.markers].index("yaw_2")
    trk, view = _true_view(setup, q, jaw)
    _, vis = trk.projection.expected(view, cam.baseline)
    assert not vis[0, yaw_2]
    # the premise: its centre is not hidden, and the sliver lies off it
    eye = trk.projection.eyes[1:]
    centre_hidden = trk.model.hidden(view.points, view.T_c_nb, view.frames, eye)
    assert not centre_hidden[0, 0, yaw_2]
    centre = cam.project_eye(view.points[0, yaw_2], cam.baseline)
    assert np.linalg.norm(det - centre, axis=1).min() > 1.0
