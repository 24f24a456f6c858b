"""The marker detector's real-image front end (rcm_control.tracking.markers) and ``rcm-detect``.

Synthetic scenes drawn with OpenCV: specular highlights on steel, a marker cut by a highlight, a
marker split by a groove, dim markers in shadow, noise in a dark region. Each test also checks
its premise: what a plain one-level threshold (the strong level alone, no bridging, no
fragments, the former hue bound 130) makes of the same scene. The real stereo pair of
``shared/data/real-dvrk`` is checked against ``test/data/real_markers.yaml`` where it exists.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import cv2
import numpy as np
import pytest

from rcm_control.exceptions import ConfigError
from rcm_control.tracking import detect_cli
from rcm_control.tracking.config import DetectionConfig, TrackerConfig
from rcm_control.tracking.markers import detect_marker_blobs, find_marker_blobs

EXPECTED = Path(__file__).resolve().parents[1] / "data" / "real_markers.yaml"
#: BGR of the scenes: steel, the blue paint (the renderer's), a white highlight, the purple
#: fringe a highlight leaves on steel (hue ~122, saturation ~118, value 130), the dark shaft.
STEEL = (150, 152, 156)
PAINT = (215, 110, 20)
WHITE = (250, 248, 252)
FRINGE = (130, 70, 75)
SHAFT = (40, 40, 44)
RADIUS = 10  # [px] marker radius in the scenes


@pytest.fixture(scope="module")
def cfg() -> DetectionConfig:
    return TrackerConfig.from_yaml().detection


def plain(cfg: DetectionConfig) -> DetectionConfig:
    """A one-level threshold: the strong level alone (and the former hue bound 130), no
    highlight bridging, no fragments."""
    return dataclasses.replace(
        cfg,
        marker_hsv_lower=(90, *cfg.marker_hsv_lower[1:]),
        marker_weak_lower=(90, *cfg.marker_hsv_lower[1:]),
        marker_hsv_upper=(130, *cfg.marker_hsv_upper[1:]),
        marker_highlight_reach=0,
        marker_fragment_ratio=0.0,
    )


def scene(background=STEEL, shape=(120, 160)) -> np.ndarray:
    img = np.zeros((*shape, 3), np.uint8)
    img[:] = background
    return img


def noisy(img: np.ndarray, seed: int = 0, sigma: float = 3.0) -> np.ndarray:
    n = np.random.default_rng(seed).normal(0.0, sigma, img.shape)
    return np.clip(img + n, 0, 255).astype(np.uint8)


def test_highlights_on_steel_are_not_markers(cfg):
    """A glint (white stripe) on steel with its purple fringe, and a bluish-white one: no
    marker. The plain threshold takes the fringe for paint."""
    img = scene()
    cv2.line(img, (40, 40), (120, 55), FRINGE, 11, cv2.LINE_AA)
    cv2.line(img, (40, 40), (120, 55), WHITE, 3, cv2.LINE_AA)
    cv2.ellipse(img, (80, 95), (25, 6), 10, 0, 360, (255, 235, 225), -1, cv2.LINE_AA)
    img = noisy(img)
    assert len(detect_marker_blobs(img, cfg)[0]) == 0
    assert len(detect_marker_blobs(img, plain(cfg))[0]) >= 1  # the premise


def test_a_marker_cut_by_a_highlight_is_found_once_at_its_centre(cfg):
    """A disc with a specular stripe across it: one marker within 0.5 px of the disc's centre,
    the highlight inside it counted as paint (area near the disc's). The plain threshold
    finds two halves."""
    img = scene()
    centre = (80, 60)
    cv2.circle(img, centre, RADIUS, PAINT, -1, cv2.LINE_AA)
    cv2.line(img, (60, 58), (100, 62), WHITE, 5, cv2.LINE_AA)
    img = noisy(img)
    found = find_marker_blobs(img, cfg)
    assert len(found.centroids) == 1
    assert np.linalg.norm(found.centroids[0] - centre) < 0.5, found.centroids
    assert abs(found.areas[0] / (np.pi * RADIUS**2) - 1.0) < 0.15, found.areas
    assert len(detect_marker_blobs(img, plain(cfg))[0]) == 2  # the premise


def test_a_marker_split_by_a_groove_is_one_marker(cfg):
    """A disc and a small piece of its paint beyond a 3 px groove: one marker (two blobs
    merged); two equal discs at the same gap stay two."""
    img = scene()
    cv2.circle(img, (70, 60), RADIUS, PAINT, -1, cv2.LINE_AA)
    cv2.rectangle(img, (83, 57), (86, 63), PAINT, -1)  # 3 px beyond the disc's rim
    pair = scene()
    cv2.circle(pair, (60, 60), RADIUS, PAINT, -1, cv2.LINE_AA)
    cv2.circle(pair, (60 + 2 * RADIUS + 4, 60), RADIUS, PAINT, -1, cv2.LINE_AA)
    img, pair = noisy(img), noisy(pair, 1)
    found = find_marker_blobs(img, cfg)
    assert len(found.centroids) == 1 and found.fragments.tolist() == [2]
    assert len(detect_marker_blobs(img, plain(cfg))[0]) == 2  # the premise
    assert len(detect_marker_blobs(pair, cfg)[0]) == 2


def test_a_marker_half_in_shadow_is_found_at_its_centre(cfg):
    """A marker half in the shadow of the wrist (paint at a fifth of its light, below the strong
    level there) is found whole, at its centre (within 0.5 px, its area near the disc's); the
    plain threshold sees its lit half only, 2 px or more off."""
    img = scene()
    centre = (80, 60)
    cv2.circle(img, centre, RADIUS, PAINT, -1, cv2.LINE_AA)
    shade = np.ones(img.shape[:2], np.float64)
    shade[:, centre[0] :] = 0.2  # the shadow's edge through the disc's centre
    img = noisy((img * shade[..., None]).astype(np.uint8))
    found = find_marker_blobs(img, cfg)
    assert len(found.centroids) == 1, found.centroids
    assert np.linalg.norm(found.centroids[0] - centre) < 0.5, found.centroids
    assert abs(found.areas[0] / (np.pi * (RADIUS + 0.5) ** 2) - 1.0) < 0.15, found.areas
    plain_uv = detect_marker_blobs(img, plain(cfg))[0]
    assert len(plain_uv) == 1 and np.linalg.norm(plain_uv[0] - centre) > 2.0  # the premise


def test_noise_in_a_dark_region_seeds_no_marker(cfg):
    """Sensor noise on the dark shaft (value ~40) is bluish in places: no marker."""
    img = noisy(scene(SHAFT, (240, 320)), sigma=8.0)
    assert len(detect_marker_blobs(img, cfg)[0]) == 0


def test_weak_bound_above_the_strong_one_is_a_config_error():
    base = TrackerConfig.from_yaml()
    with pytest.raises(ConfigError) as err:
        base.replace(detection__marker_weak_lower=[95, 120, 30])
    assert err.value.key.endswith("detection.marker_weak_lower")
    with pytest.raises(ConfigError) as err:
        base.replace(detection__marker_highlight_lower=[0, 100, 210])
    assert err.value.key.endswith("detection.marker_highlight_lower")


# ------------------------------------------------------------------------------- rcm-detect
def test_cli_splits_a_side_by_side_pair_and_writes_the_overlay(tmp_path, capsys):
    left = scene()
    cv2.circle(left, (80, 60), RADIUS, PAINT, -1, cv2.LINE_AA)
    right = scene()
    cv2.circle(right, (70, 60), RADIUS, PAINT, -1, cv2.LINE_AA)
    cv2.circle(right, (120, 60), RADIUS, PAINT, -1, cv2.LINE_AA)
    path, png = tmp_path / "pair.png", tmp_path / "out.png"
    cv2.imwrite(str(path), np.hstack((left, right)))
    assert detect_cli.main([str(path), "--png", str(png)]) == 0
    out = capsys.readouterr().out
    assert "left (160 x 120 px): 1 markers" in out
    assert "right (160 x 120 px): 2 markers" in out
    overlay = cv2.imread(str(png))
    assert overlay.shape == (120, 320, 3)
    # one view only: the two halves' three markers in one image
    assert detect_cli.main([str(path), "--layout", "single"]) == 0
    assert "image (320 x 120 px): 3 markers" in capsys.readouterr().out


def test_cli_settings_change_the_detection(tmp_path, capsys):
    img = scene()
    cv2.circle(img, (80, 60), RADIUS, PAINT, -1, cv2.LINE_AA)
    path = tmp_path / "one.png"
    cv2.imwrite(str(path), img)
    assert detect_cli.main([str(path), "--set", "marker_min_area=1000"]) == 0
    out = capsys.readouterr().out
    assert "0 markers" in out and "1 rejected" in out


def test_cli_bad_input_is_a_clear_error(tmp_path, capsys):
    bad = tmp_path / "not_an_image.png"
    bad.write_text("text")
    assert detect_cli.main([str(bad)]) == 2
    assert "not a readable image" in capsys.readouterr().err
    img = tmp_path / "one.png"
    cv2.imwrite(str(img), scene())
    assert detect_cli.main([str(img), "--set", "marker_min_area"]) == 2
    assert "[GROUP.]KEY=VALUE" in capsys.readouterr().err
    assert detect_cli.main([str(img), "--set", "detection.no_such_key=1"]) == 2
    assert "no_such_key" in capsys.readouterr().err


def test_counts_match_one_to_one():
    """A second blob on one marker is a false detection; a line far from an edge finds none."""
    exp = detect_cli.Expected(
        "x", np.array([[10.0, 10.0], [50.0, 10.0]]), np.array([[0.0, 20.0, 100.0, 20.0]])
    )
    blobs = dataclasses.replace(
        find_marker_blobs(scene(), TrackerConfig.from_yaml().detection),
        centroids=np.array([[11.0, 10.0], [12.0, 11.0], [90.0, 90.0]]),
        fragments=np.array([1, 1, 1]),
    )
    lines = np.array([[20.0, np.pi / 2], [40.0, np.pi / 2]])  # v = 20 and v = 40
    n = detect_cli.count(detect_cli.ViewResult("x", blobs, lines, 0.0, 0.0), exp, 5.0, 3.0)
    assert (n.markers_found, n.markers_expected, n.markers_false) == (1, 2, 2)
    assert (n.edges_found, n.edges_expected, n.edges_false) == (1, 1, 1)


def test_cli_counts_table_of_an_expected_file(tmp_path, capsys, monkeypatch):
    """``--expected``: the images of the file, found beside it under ``shared/data/<data>``;
    one marker found, one expected marker missed, a false line, in the table's row."""
    monkeypatch.delenv(detect_cli.ENV_DATA_DIR, raising=False)
    data = tmp_path / "shared" / "data" / "fake"
    data.mkdir(parents=True)
    img = scene()
    cv2.circle(img, (80, 60), RADIUS, PAINT, -1, cv2.LINE_AA)
    cv2.imwrite(str(data / "one.png"), img)
    expected = tmp_path / "repo" / "test" / "data" / "expected.yaml"
    expected.parent.mkdir(parents=True)
    expected.write_text(
        "data: fake\nmarker_tolerance: 3.0\nedge_tolerance: 3.0\n"
        "settings: {line_max_count: 0}\n"
        "images:\n  one.png:\n    markers: [[80, 60], [20, 20]]\n"
        "    shaft_edges: [[0, 100, 150, 100]]\n"
    )
    assert detect_cli.main(["--expected", str(expected)]) == 0
    row = [r for r in capsys.readouterr().out.splitlines() if "one.png" in r]
    assert row and "| 1 / 2 / 0 | 0 | 0 / 1 / 0 |" in row[0], row
    # no image directory: a clear error
    monkeypatch.setenv(detect_cli.ENV_DATA_DIR, str(tmp_path / "missing"))
    assert detect_cli.main(["--expected", str(expected)]) == 2
    assert "not a readable image" in capsys.readouterr().err


# ------------------------------------------------------------------------------ real images
REAL = detect_cli.find_data_dir(EXPECTED, detect_cli.load_expected(EXPECTED)[0])


@pytest.mark.skipif(
    REAL is None or not (REAL / "stereo_lnd_markers_left.png").is_file(),
    reason="real stereo pair not found (set RCM_REAL_DVRK_DIR or provide ../shared/data/real-dvrk)",
)
def test_real_pair_every_marker_once_and_both_shaft_edges():
    """Each image of the real pair: every visible marker of test/data/real_markers.yaml found
    once, no false marker, both shaft edges and no other line (with the file's settings)."""
    assert REAL is not None
    _, settings, marker_tol, edge_tol, images = detect_cli.load_expected(EXPECTED)
    cfg = detect_cli.load_config("tracker", settings)
    assert len(images) == 2
    for exp in images:
        img = detect_cli.read_image(REAL / exp.image)
        res = detect_cli.detect_view(exp.image, img, cfg)
        n = detect_cli.count(res, exp, marker_tol, edge_tol)
        assert n.markers_found == n.markers_expected == 7, (exp.image, n)
        assert n.markers_false == 0, (exp.image, n, res.blobs.centroids)
        assert n.edges_found == n.edges_expected == 2, (exp.image, n, res.lines)
        assert n.edges_false == 0, (exp.image, n)
        # the counter can fail: the same detections against markers moved by 3 tolerances
        moved = dataclasses.replace(exp, markers=exp.markers + 3.0 * marker_tol)
        assert detect_cli.count(res, moved, marker_tol, edge_tol).markers_found == 0
