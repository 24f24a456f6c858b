"""Jaw silhouettes (rcm_control.tracking.silhouette) and the search windows of the tracker."""

import dataclasses

import cv2
import numpy as np
import pytest

from rcm_control.bench.tracker import BenchConfig, true_joints
from rcm_control.camera import StereoCamera, load_hand_eye
from rcm_control.exceptions import ConfigError
from rcm_control.kinematics import PsmKinematics
from rcm_control.linalg import inverse
from rcm_control.lumped_error import lumped_transform
from rcm_control.tracking.config import TrackerConfig
from rcm_control.tracking.features import SearchWindows
from rcm_control.tracking.lines import detect_shaft_lines
from rcm_control.tracking.markers import detect_markers
from rcm_control.tracking.model import ToolModel
from rcm_control.tracking.render import StereoRenderer
from rcm_control.tracking.silhouette import (
    EdgeMap,
    bilinear,
    covered_outline,
    edge_map,
    jaw_outline,
    metal_mask,
    metalness,
    outline_window,
    silhouette_distance,
)
from rcm_control.tracking.tracker import LumpedErrorTracker

#: Frames of the bench sequence [s] with the jaws seen from different sides.
TIMES = (3.0, 6.0, 12.0, 15.0)


@pytest.fixture(scope="module")
def world():
    kin = PsmKinematics.from_config()
    cam = StereoCamera.from_config()
    T_c_b, T_c_bminus = load_hand_eye()
    return kin, cam, T_c_b, T_c_bminus, StereoRenderer(kin, cam), BenchConfig.from_yaml()


def outline_distance(world, image, q, jaw, c, eye=0):
    """Silhouette score (mean truncated boundary distance [px]) of true-pose states with
    in-view corrections ``c`` (S, 3) added to the true joints, in eye 0 (left) or 1."""
    kin, cam, T_c_b, *_ = world
    cfg = TrackerConfig.from_yaml()
    model = ToolModel(kin)
    offset = (0.0, cam.baseline)[eye]
    S = len(c)
    T_c_nb = np.repeat((T_c_b @ kin.nb_pose(q))[None], S, axis=0)
    frames = model.in_view_frames(q[None, kin.n_out :] + c[:, :2], jaw + c[:, 2])
    P, _ = jaw_outline(model, T_c_nb, frames, cfg.likelihood.silhouette_fractions)
    uv = cam.project_eye(P, offset)
    covered = covered_outline(model.cylinders(T_c_nb, frames), cam, uv, offset)
    edges = edge_map(image, (0, 0, cam.width, cam.height), cfg.detection)
    return silhouette_distance(
        edges.lookup(uv), covered, cfg.likelihood.silhouette_covered_distance
    )


def test_true_jaw_outline_lies_on_the_rendered_silhouette(world):
    """Uncovered outline points of the true state are within a pixel of the metal boundary."""
    kin, cam, T_c_b, _T, ren, bench = world
    cfg = TrackerConfig.from_yaml()
    model = ToolModel(kin)
    d_true = []
    for t in TIMES:
        q, jaw = true_joints(bench, t)
        left, right = ren.render(q, jaw, T_c_b, np.random.default_rng(3))
        T_c_nb = (T_c_b @ kin.nb_pose(q))[None]
        frames = model.in_view_frames(q[None, kin.n_out :], np.array([jaw]))
        P, _ = jaw_outline(model, T_c_nb, frames, cfg.likelihood.silhouette_fractions)
        for img, offset in ((left, 0.0), (right, cam.baseline)):
            uv = cam.project_eye(P, offset)
            covered = covered_outline(model.cylinders(T_c_nb, frames), cam, uv, offset)
            d = edge_map(img, (0, 0, cam.width, cam.height), cfg.detection).lookup(uv)
            assert (~covered).sum() >= 4
            d_true.extend(d[~covered].tolist())
    assert np.median(d_true) <= 0.5
    assert np.percentile(d_true, 90) <= 1.5


def test_silhouette_separates_wrist_yaw_from_the_jaw(world):
    """The direction one jaw marker cannot see (yaw + d, jaw - 2 d keeps one jaw still) costs
    outline distance in both senses, at every test frame."""
    *_, T_c_b, _T, ren, bench = world
    d = np.radians(2.0)
    for t in TIMES:
        q, jaw = true_joints(bench, t)
        left, _right = ren.render(q, jaw, T_c_b, np.random.default_rng(4))
        c = np.array([[0.0, 0.0, 0.0], [0.0, d, -2 * d], [0.0, -d, 2 * d], [0.0, 0.0, 2 * d]])
        score = outline_distance(world, left, q, jaw, c)
        assert (score[1:] > score[0] + 0.1).all(), (t, score)


def test_covered_outline_points(world):
    """A point on the other jaw's axis is covered, one far away is not, a jaw never covers
    itself, and NaN pixels count as covered."""
    kin, cam, T_c_b, _T, _ren, bench = world
    model = ToolModel(kin)
    q, jaw = true_joints(bench, 6.0)
    T_c_nb = (T_c_b @ kin.nb_pose(q))[None]
    frames = model.in_view_frames(q[None, kin.n_out :], np.array([jaw]))
    parts = model.cylinders(T_c_nb, frames)
    P, axes = jaw_outline(model, T_c_nb, frames, (0.5, 1.0))
    uv = cam.project_eye(P, 0.0).copy()  # (1, 2, 4, 2)
    mid = cam.project_eye(axes[0, :, :, :].mean(axis=1), 0.0)  # (2, 2) jaw axis midpoints
    uv[0, 0, 0] = mid[1]  # jaw 0's first point on jaw 1's axis: covered
    uv[0, 0, 1] = mid[0]  # ... on its own axis: not covered (by itself)
    uv[0, 0, 2] = (5.0, 5.0)  # far corner: not covered
    uv[0, 0, 3] = np.nan
    covered = covered_outline(parts, cam, uv, 0.0)
    assert covered.shape == (1, 2, 4)
    assert covered[0, 0].tolist() == [True, False, False, True]


def test_edge_map_lookup_and_window(world):
    _kin, cam, T_c_b, _T, ren, bench = world
    cfg = TrackerConfig.from_yaml()
    q, jaw = true_joints(bench, 6.0)
    left, _ = ren.render(q, jaw, T_c_b, np.random.default_rng(5))
    full = edge_map(left, (0, 0, cam.width, cam.height), cfg.detection)
    win = edge_map(left, (-50, -50, 200, 200), cfg.detection)  # clipped to the image
    assert (win.x0, win.y0, win.distance.shape) == (0, 0, (200, 200))
    uv = np.array([[100.0, 100.0], [300.0, 300.0], [np.nan, 1.0], [-3.0, 7.0]])
    d = win.lookup(uv)
    assert d[1] == d[2] == d[3] == cfg.detection.silhouette_max_distance
    assert (full.distance <= cfg.detection.silhouette_max_distance).all()
    assert (full.distance == 0.0).any()  # the tool's boundary is in the image
    tiny = edge_map(left, (10, 10, 11, 11), cfg.detection)
    assert tiny.lookup(uv).tolist() == [cfg.detection.silhouette_max_distance] * 4
    blank = EdgeMap(np.zeros((4, 4), np.float32), 2, 3, 6.0)
    assert blank.lookup(np.array([[2.0, 3.0], [5.4, 6.4], [6.0, 3.0]])).tolist() == [0, 0, 6]
    assert outline_window(np.array([[np.nan, np.nan]]), 5.0, cam) is None
    assert outline_window(np.array([[10.0, 20.0], [30.0, 25.0]]), 5.0, cam) == (5, 15, 36, 31)


def test_bilinear_lookup_is_exact_on_a_ramp():
    """Grid values at pixel centres, linear in between (the outline fit's sub-pixel crossings),
    and the fill value outside the grid (including its last row and column) or at NaN."""
    ramp = np.add.outer(2.0 * np.arange(4), np.arange(5)).astype(np.float32)  # 2 v + u
    uv = np.array([[0.0, 0.0], [2.0, 1.0], [1.25, 1.5], [3.9, 2.9]])
    expected = 2.0 * uv[:, 1] + uv[:, 0]
    assert np.allclose(bilinear(ramp, uv[:, 0], uv[:, 1], 6.0), expected)
    off = np.array([[-0.1, 0.0], [4.0, 1.0], [1.0, 3.0], [np.nan, 1.0]])
    assert bilinear(ramp, off[:, 0], off[:, 1], 6.0).tolist() == [6.0] * 4
    assert bilinear(ramp, uv[:, 0].reshape(2, 2), uv[:, 1].reshape(2, 2), 6.0).shape == (2, 2)


def test_boundary_offset_finds_only_a_crossing_of_the_outlines_own_polarity():
    """Along each normal, the metal-to-background crossing nearest the point, sub-pixel on the
    bilinear mask; a background-to-metal crossing (the far side of a thin jaw) is never taken,
    and NaN where the search range holds none."""
    metal = np.zeros((40, 60), np.float32)
    metal[:, 20:26] = 1.0  # a 6 px wide vertical bar: pixel centres 20-25, crossings at 25.5, 19.5
    em = EdgeMap(np.zeros_like(metal), 100, 50, 6.0, metal)
    right, left = np.array([1.0, 0.0]), np.array([-1.0, 0.0])
    uv = np.array([[124.0, 60.0], [127.2, 60.0], [121.0, 60.0], [121.0, 60.0], [140.0, 60.0]])
    n = np.array([right, right, left, right, right])
    t = em.boundary_offset(uv, n, 0.5)
    assert np.allclose(t[:4], [1.5, -1.7, 1.5, 4.5])  # 4th: the left edge is of the wrong side
    assert np.isnan(t[4])  # 14 px beyond the bar
    assert np.isnan(EdgeMap(em.distance, 100, 50, 6.0).boundary_offset(uv, n, 0.5)).all()


@pytest.mark.slow
def test_windowed_detection_matches_the_whole_image(world):
    """While tracking, markers and lines are searched in windows: same features as the full
    image (markers to 0.01 px, lines to Hough's cells)."""
    kin, cam, T_c_b, T_c_bminus, ren, bench = world
    cfg = TrackerConfig.from_yaml()
    e = np.zeros(kin.n)
    e[: kin.n_out] = bench.error_fraction * np.array(bench.e_max)
    trk = LumpedErrorTracker(kin, cam, cfg, T_c_bminus, np.random.default_rng(0))
    rng = np.random.default_rng(6)
    for k in range(5):
        q, jaw = true_joints(bench, k / 30)
        left, right = ren.render(q, jaw, T_c_b, rng)
        out = trk.step(left, right, q - e, jaw, k / 30)
    assert not out.lost
    windows = trk.search_windows()
    markers, jaws, lines = windows.markers, windows.jaws, windows.lines
    assert all(w is not None for w in markers + jaws + lines)
    cfg = cfg.detection
    for img, mw, lw, eye in ((left, markers[0], lines[0], 0), (right, markers[1], lines[1], 1)):
        np.testing.assert_allclose(
            np.sort(detect_markers(img, cfg, mw), axis=0),
            np.sort(detect_markers(img, cfg), axis=0),
            atol=0.01,
        )
        theta = windows.theta[eye]
        full = detect_shaft_lines(img, cfg, theta)
        windowed = detect_shaft_lines(img, cfg, theta, lw)
        full, windowed = full[np.argsort(full[:, 0])], windowed[np.argsort(windowed[:, 0])]
        assert len(full) == len(windowed) == 2
        # the same lines up to Hough's quantisation: two angle cells, and one offset cell at
        # the window's centre (votes split between neighbouring cells differ with the window)
        np.testing.assert_allclose(windowed[:, 1], full[:, 1], atol=2 * cfg.line_hough_theta)
        centre = 0.5 * np.array([lw[0] + lw[2], lw[1] + lw[3]])

        def offset(lines, centre=centre):
            return centre[0] * np.cos(lines[:, 1]) + centre[1] * np.sin(lines[:, 1]) - lines[:, 0]

        cell = cfg.line_downscale * cfg.line_hough_rho
        np.testing.assert_allclose(offset(windowed), offset(full), atol=cell)
        assert (lw[2] - lw[0]) * (lw[3] - lw[1]) < 0.6 * cam.width * cam.height
    obs = trk.observe(left, right)
    assert obs.edges_left is not None and obs.edges_right is not None
    # lost (the tool gone): whole images, no silhouette
    q, jaw = true_joints(bench, 5 / 30)
    out = trk.step(*ren.render(q, jaw, T_c_b, rng, tool_visible=False), q - e, jaw, 5 / 30)
    assert out.lost
    assert trk.search_windows() == SearchWindows()
    obs = trk.observe(left, right)
    assert obs.edges_left is None and obs.edges_right is None


def test_silhouette_likelihood_prefers_the_true_jaw(world):
    """In the tracker's likelihood, the silhouette term ranks the truth above the yaw/jaw
    trade-off the markers cannot see."""
    kin, cam, T_c_b, T_c_bminus, ren, bench = world
    e = np.zeros(kin.n)
    e[: kin.n_out] = bench.error_fraction * np.array(bench.e_max)
    e[kin.n_out :] = bench.in_view_error
    d = np.radians(2.0)
    for t in TIMES:
        q_true, jaw_true = true_joints(bench, t)
        q_read, jaw_read = q_true - e, jaw_true - bench.jaw_error
        E = lumped_transform(kin, q_read, q_true, inverse(T_c_bminus) @ T_c_b)
        c = np.concatenate((e[kin.n_out :], [bench.jaw_error]))
        cs = c + np.array([[0.0, 0.0, 0.0], [0.0, d, -2 * d], [0.0, -d, 2 * d]])
        Es = np.repeat(E[None], 3, axis=0)
        trk = LumpedErrorTracker(
            kin, cam, TrackerConfig.from_yaml(), T_c_bminus, np.random.default_rng(0)
        )
        left, right = ren.render(q_true, jaw_true, T_c_b, np.random.default_rng(7))
        plain = trk.observe(left, right)  # no estimate yet: markers and lines only
        full = (0, 0, cam.width, cam.height)
        det = trk.cfg.detection
        with_edges = dataclasses.replace(
            plain, edges_left=edge_map(left, full, det), edges_right=edge_map(right, full, det)
        )
        gain = {}
        for sil, obs in ((True, with_edges), (False, plain)):
            log_l, _, _ = trk.likelihood(Es, cs, obs, q_read, jaw_read)
            gain[sil] = log_l[0] - log_l[1:]
        assert (gain[True] - gain[False] > 0.1).all(), (t, gain)


def jpeg_420(img, quality=90):
    """The image through OpenCV's JPEG codec (its default 4:2:0 chroma subsampling)."""
    ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, quality])
    assert ok
    return cv2.imdecode(buf, cv2.IMREAD_COLOR)


def true_outline_offsets(world, field):
    """Boundary offsets [px] along the outward normals of the uncovered true outline points,
    both eyes, at 20 bench frames, on raw and on JPEG images; ``field(img)`` is the metal field
    the search runs on."""
    kin, cam, T_c_b, _T, ren, bench = world
    cfg = TrackerConfig.from_yaml()
    model = ToolModel(kin)
    found = {"raw": [], "jpeg": []}
    for t in np.arange(0.5, 20.0, 1.0):
        q, jaw = true_joints(bench, t)
        images = ren.render(q, jaw, T_c_b, np.random.default_rng(5))
        T_c_nb = (T_c_b @ kin.nb_pose(q))[None]
        frames = model.in_view_frames(q[None, kin.n_out :], np.array([jaw]))
        P, _ = jaw_outline(model, T_c_nb, frames, cfg.likelihood.silhouette_fractions)
        half = P.shape[2] // 2
        axis = 0.5 * (P[:, :, :half] + P[:, :, half:])
        axis = np.concatenate((axis, axis), axis=2)
        for img, offset in zip(images, (0.0, cam.baseline), strict=True):
            uv = cam.project_eye(P, offset)
            keep = ~covered_outline(model.cylinders(T_c_nb, frames), cam, uv, offset)[0]
            normal = uv[0] - cam.project_eye(axis, offset)[0]
            normal /= np.linalg.norm(normal, axis=-1, keepdims=True)
            for name, im in (("raw", img), ("jpeg", jpeg_420(img))):
                em = EdgeMap(
                    np.zeros(im.shape[:2], np.float32), 0, 0, 6.0, field(im, cfg.detection)
                )
                found[name].extend(em.boundary_offset(uv[0][keep], normal[keep], 0.25))
    return {k: np.asarray(v) for k, v in found.items()}


@pytest.mark.slow
def test_metalness_boundary_survives_jpeg_chroma_subsampling(world):
    """On the true outline, the 1/2 crossing of :func:`metalness` lies within 0.35 px of the
    model on raw and on JPEG (4:2:0) images (medians, measured -0.07 / -0.27 px; the outline
    sits within half a pixel of the mask's boundary), and JPEG moves it by under 0.3 px (0.20).
    The likelihood's mask (metalness >= 1/2, opened: -0.10 / -0.25 px) moves under 0.3 px too."""
    m = true_outline_offsets(world, metalness)
    opened = true_outline_offsets(
        world, lambda im, cfg: (metal_mask(im, cfg) > 0).astype(np.float32)
    )
    med = {k: float(np.nanmedian(v)) for k, v in m.items()}
    assert np.isfinite(m["raw"]).sum() >= 40, m
    assert abs(med["raw"]) <= 0.35 and abs(med["jpeg"]) <= 0.35, med
    assert abs(med["jpeg"] - med["raw"]) < 0.3, med
    # the likelihood's mask is metalness >= 1/2, opened: its crossing moves as little
    med_o = {k: float(np.nanmedian(v)) for k, v in opened.items()}
    assert abs(med_o["jpeg"] - med_o["raw"]) < 0.3, med_o


def test_bad_silhouette_settings_raise_config_errors():
    base = TrackerConfig.from_yaml().detection
    with pytest.raises(ConfigError, match="marker_hsv_lower"):
        dataclasses.replace(base, marker_hsv_lower=(0, 100, 48), marker_hsv_upper=(180, 60, 255))
    with pytest.raises(ConfigError, match="marker_hsv_upper"):
        dataclasses.replace(base, marker_hsv_upper=(180, 60))
    with pytest.raises(ConfigError, match="silhouette_fractions"):
        dataclasses.replace(TrackerConfig.from_yaml().likelihood, silhouette_fractions=())
    with pytest.raises(ConfigError, match="metal_chroma_ramp"):
        dataclasses.replace(base, metal_chroma_ramp=(90.0, 5.0))
    with pytest.raises(ConfigError, match="metal_value_ramp"):
        dataclasses.replace(base, metal_value_ramp=(30.0,))
    with pytest.raises(ConfigError, match="silhouette_open_kernel"):
        dataclasses.replace(base, silhouette_open_kernel=4)


@pytest.mark.slow
def test_tracker_bench_cli_writes_its_figures(tmp_path, capsys):
    """rcm-bench-tracker on a 1 s sequence with another seed: JSON with the figures, a PNG."""
    import json

    from rcm_control.bench.tracker import main

    out, png = tmp_path / "bench.json", tmp_path / "overlay.png"
    args = ["--duration", "1.5", "--particles", "60", "--seed", "3"]
    assert main([*args, "--json", str(out), "--png", str(png)]) == 0
    figures = json.loads(out.read_text())
    assert figures["seed"] == 3 and figures["frames"] == 45 and figures["particles"] == 60
    assert figures["tip_position_error_mm"]["median"] < 3.0
    assert figures["tracker_cpu_rate_hz"] > 0.0
    assert png.stat().st_size > 0
    # no steady-state frame left: a clear error naming the value, exit code 2
    assert main(["--duration", "0.5", "--json", str(out), "--png", str(png)]) == 2
    assert "rcm_tracker_bench.duration" in capsys.readouterr().err


@pytest.mark.slow
def test_startup_sweep_times_cold_starts_along_the_trajectory():
    """Cold starts at two trajectory times: per-start times within the run, consistent counts."""
    import json

    from rcm_control.bench.tracker import startup_sweep

    bench = dataclasses.replace(
        BenchConfig.from_yaml(), startup_starts=(2.0, 10.0), startup_duration=1.5, seed=1
    )
    tcfg = TrackerConfig.from_yaml().replace(particle_filter__num_particles=150)
    sweep = startup_sweep(bench, tcfg)
    assert sweep["starts_s"] == [2.0, 10.0] and sweep["seeds"] == [1, 2]
    limit = bench.startup_duration - bench.converged_hold
    for c in sweep["converged_position_after_s"]:
        assert c is not None and 0.0 <= c <= min(limit, 1.0)
    both = sweep["converged_position_and_orientation_after_s"]
    assert all(c is None or 0.0 <= c <= limit for c in both)
    known = [c for c in both if c is not None]
    assert sweep["within_target"] == sum(c <= bench.startup_target for c in known)
    assert sweep["not_converged"] == both.count(None)
    # nothing converges (a 0 mm criterion): no median, and the figures stay strict JSON
    never = dataclasses.replace(
        bench, startup_starts=(2.0,), startup_duration=0.8, converged_position=0.0
    )
    sweep = startup_sweep(never, tcfg.replace(particle_filter__num_particles=30))
    assert sweep["median_s"] is None and sweep["not_converged"] == 1
    assert sweep["within_target"] == 0
    json.dumps(sweep, allow_nan=False)
