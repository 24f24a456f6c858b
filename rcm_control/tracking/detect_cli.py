r"""rcm-detect: the tracker's marker and shaft-edge detector on any image, with an overlay.

Runs :func:`~rcm_control.tracking.markers.find_marker_blobs` and
:func:`~rcm_control.tracking.lines.detect_shaft_lines` with the ``detection`` settings of a
tracker file on one image or a side-by-side stereo pair, prints what they find and writes an
overlay PNG (paint masks, markers, rejected blobs, shaft lines) to tune the HSV bounds for a
paint and a light::

    rcm-detect frame.png --png out.png
    rcm-detect pair.png --png out.png --set detection.marker_weak_lower=[95,50,30]

With ``--expected FILE`` (``test/data/real_markers.yaml``) it runs on the images that file
names instead and prints their found / expected / false counts as a markdown table (the "Real
images" section of ``docs/tracker/README.md``). OpenCV runs on one thread: the costs are CPU
times of one core (``--repeat N``: the medians of N runs).
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import numpy.typing as npt
import yaml
from scipy.optimize import linear_sum_assignment

from rcm_control.exceptions import ConfigError, InputError
from rcm_control.tracking.config import TrackerConfig
from rcm_control.tracking.lines import detect_shaft_lines
from rcm_control.tracking.markers import Image, MarkerBlobs, find_marker_blobs

FloatArray = npt.NDArray[np.float64]
PROG = "rcm-detect"
#: Width / height at or above which ``--layout auto`` reads an image as a side-by-side pair.
SIDE_BY_SIDE_ASPECT = 2.0
#: Environment variable naming the directory of the real images (else ``shared/data/<name>``
#: beside the expected-detections file or one of its parents, as the real-recording tests do).
ENV_DATA_DIR = "RCM_REAL_DVRK_DIR"
# overlay colours (BGR) and the share of a mask colour blended into the image
_STRONG, _WEAK, _HIGHLIGHT = (0, 0, 255), (0, 255, 255), (255, 0, 255)
_FOUND, _REJECTED, _LINE = (0, 255, 0), (0, 140, 255), (255, 255, 0)
_MASK_ALPHA = 0.6
#: Image width [px] per unit of overlay line thickness.
_PX_PER_STROKE = 640


@dataclass(frozen=True)
class ViewResult:
    """Detections in one view (an image, or one half of a side-by-side pair).

    Attributes:
        name: ``image``, ``left`` or ``right``.
        blobs: the markers, rejected blobs and masks.
        lines: (L, 2) shaft-edge lines ``(rho [px], theta [rad])``, strongest first.
        marker_ms: CPU time [ms] of the marker detection.
        line_ms: CPU time [ms] of the line detection.
    """

    name: str
    blobs: MarkerBlobs
    lines: FloatArray
    marker_ms: float
    line_ms: float


def split_views(img: Image, layout: str) -> list[tuple[str, Image]]:
    """``[(name, view)]``: the image, or the left and right halves of a side-by-side pair.

    Args:
        img: (H, W, 3) BGR image.
        layout: ``single``, ``side-by-side`` or ``auto`` (side-by-side when W / H >=
            ``SIDE_BY_SIDE_ASPECT``).

    Raises:
        ConfigError: an unknown layout, or a side-by-side image of odd width.
    """
    h, w = img.shape[:2]
    if layout not in ("auto", "single", "side-by-side"):
        raise ConfigError("--layout", layout, "must be auto, single or side-by-side")
    if layout == "single" or (layout == "auto" and w < SIDE_BY_SIDE_ASPECT * h):
        return [("image", img)]
    if w % 2:
        raise ConfigError("--layout", layout, f"a side-by-side pair needs an even width, got {w}")
    return [("left", img[:, : w // 2]), ("right", img[:, w // 2 :])]


def detect_view(name: str, img: Image, cfg: TrackerConfig, repeat: int = 1) -> ViewResult:
    """Markers and shaft lines of one view, with the median CPU times of ``repeat`` runs.

    Raises:
        ImageError: bad image.
    """
    marker_s, line_s = [], []
    for _ in range(max(1, repeat)):
        t0 = time.process_time()
        blobs = find_marker_blobs(img, cfg.detection)
        t1 = time.process_time()
        lines = detect_shaft_lines(img, cfg.detection)
        marker_s.append(t1 - t0)
        line_s.append(time.process_time() - t1)
    return ViewResult(name, blobs, lines, 1e3 * _median(marker_s), 1e3 * _median(line_s))


def _median(x: list[float]) -> float:
    return float(np.median(np.array(x)))


def draw_view(img: Image, result: ViewResult) -> Image:
    """Overlay of one view: masks, markers, rejected blobs and shaft lines.

    Strong paint red, weak paint yellow, highlights joined to paint magenta; markers green and
    numbered as printed; blobs rejected for their area orange with their area; lines cyan.
    """
    out = img.copy()
    m = result.blobs.masks
    for mask, colour in ((m.weak, _WEAK), (m.strong, _STRONG), (m.highlight, _HIGHLIGHT)):
        sel = mask > 0
        out[sel] = (
            (1.0 - _MASK_ALPHA) * out[sel] + _MASK_ALPHA * np.array(colour, np.float64)
        ).astype(np.uint8)
    h, w = img.shape[:2]
    t = max(1, round(w / _PX_PER_STROKE))
    font = 0.4 * t
    span = 2 * (h + w)
    for k, (rho, theta) in enumerate(result.lines):
        c, s = math.cos(theta), math.sin(theta)
        x0, y0 = c * rho, s * rho
        cv2.line(
            out,
            (round(x0 - span * s), round(y0 + span * c)),
            (round(x0 + span * s), round(y0 - span * c)),
            _LINE,
            t,
            cv2.LINE_AA,
        )
        anchor = _line_label_point(rho, theta, w, h)
        if anchor is not None:
            cv2.putText(out, f"L{k}", anchor, cv2.FONT_HERSHEY_SIMPLEX, font, _LINE, t)
    b = result.blobs
    for k, ((u, v), area) in enumerate(zip(b.centroids, b.areas, strict=True)):
        r = round(math.sqrt(area / math.pi)) + 2 * t
        cv2.circle(out, (round(u), round(v)), r, _FOUND, t, cv2.LINE_AA)
        cv2.drawMarker(out, (round(u), round(v)), _FOUND, cv2.MARKER_CROSS, 2 * r, t)
        cv2.putText(
            out, str(k), (round(u) + r, round(v) - r), cv2.FONT_HERSHEY_SIMPLEX, font, _FOUND, t
        )
    for (u, v), area in zip(b.rejected, b.rejected_areas, strict=True):
        cv2.drawMarker(out, (round(u), round(v)), _REJECTED, cv2.MARKER_TILTED_CROSS, 8 * t, t)
        cv2.putText(
            out,
            f"{area:.0f}",
            (round(u) + 4 * t, round(v) + 4 * t),
            cv2.FONT_HERSHEY_SIMPLEX,
            font,
            _REJECTED,
            t,
        )
    text = (
        f"{result.name}: {len(b.centroids)} markers, {len(b.rejected)} rejected (area), "
        f"{len(result.lines)} lines"
    )
    cv2.putText(out, text, (8 * t, 20 * t), cv2.FONT_HERSHEY_SIMPLEX, 1.5 * font, _FOUND, t)
    return out


def _line_label_point(rho: float, theta: float, w: int, h: int) -> tuple[int, int] | None:
    """A pixel on the line ``(rho, theta)`` inside the image, a tenth of the way along it."""
    c, s = math.cos(theta), math.sin(theta)
    span = 2 * (h + w)
    p1 = (round(c * rho - span * s), round(s * rho + span * c))
    p2 = (round(c * rho + span * s), round(s * rho - span * c))
    ok, a, b = cv2.clipLine((0, 0, w, h), p1, p2)
    if not ok:
        return None
    return round(0.9 * a[0] + 0.1 * b[0]), round(0.9 * a[1] + 0.1 * b[1])


def format_view(result: ViewResult, shape: tuple[int, ...]) -> str:
    """The detections of one view as text (one row per marker, rejected blob and line)."""
    b = result.blobs
    out = [
        f"{result.name} ({shape[1]} x {shape[0]} px): {len(b.centroids)} markers "
        f"({int(np.sum(b.fragments - 1))} fragments merged), {len(b.rejected)} rejected for "
        f"their area, {len(result.lines)} lines; CPU {result.marker_ms:.1f} ms markers, "
        f"{result.line_ms:.1f} ms lines",
        "  marker    u [px]    v [px]  area [px^2]  blobs",
    ]
    for k, ((u, v), area, n) in enumerate(zip(b.centroids, b.areas, b.fragments, strict=True)):
        out.append(f"  {k:6d}  {u:8.1f}  {v:8.1f}  {area:11.1f}  {n:5d}")
    for (u, v), area in zip(b.rejected, b.rejected_areas, strict=True):
        out.append(f"  reject  {u:8.1f}  {v:8.1f}  {area:11.1f}")
    out.append("  line    rho [px]  theta [rad]")
    for k, (rho, theta) in enumerate(result.lines):
        out.append(f"  L{k:<5d}  {rho:8.1f}  {theta:11.4f}")
    return "\n".join(out)


def _group_key(key: str) -> str:
    """``[GROUP.]KEY`` as ``GROUP__KEY`` (group ``detection`` by default)."""
    group, dot, name = key.strip().rpartition(".")
    return f"{group if dot else 'detection'}__{name}"


def parse_setting(text: str) -> tuple[str, Any]:
    """``[GROUP.]KEY=VALUE`` as ``("[GROUP.]KEY", value)``, the value parsed as YAML.

    Raises:
        ConfigError: no ``=`` or no key.
    """
    key, sep, value = text.partition("=")
    if not sep or not key.strip():
        raise ConfigError("--set", text, "must be [GROUP.]KEY=VALUE")
    return key.strip(), yaml.safe_load(value)


def load_config(name: str, settings: dict[str, Any]) -> TrackerConfig:
    """A tracker file (name or path) with ``{"[GROUP.]KEY": value}`` overrides.

    Raises:
        ConfigError: a missing file, an unknown key or an invalid value.
    """
    cfg = TrackerConfig.from_yaml(name)
    changes = {_group_key(k): v for k, v in settings.items()}
    return cfg.replace(**changes) if changes else cfg


def read_image(path: str | Path) -> Image:
    """A BGR image from a file.

    Raises:
        InputError: the file cannot be read as an image.
    """
    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if img is None:
        raise InputError(f"{path}: not a readable image")
    return np.ascontiguousarray(img)


# ----------------------------------------------------------------- counts against expected ones
@dataclass(frozen=True)
class Expected:
    """What one image shows, by inspection.

    Attributes:
        image: file name.
        markers: (M, 2) marker centres [px].
        edges: (E, 4) shaft edges [px], each as two of its points ``(u1, v1, u2, v2)``.
    """

    image: str
    markers: FloatArray
    edges: FloatArray


@dataclass(frozen=True)
class Counts:
    """Found / expected / false markers and shaft edges of one image."""

    markers_found: int
    markers_expected: int
    markers_false: int
    fragments_merged: int
    edges_found: int
    edges_expected: int
    edges_false: int


def find_data_dir(start: Path, name: str) -> Path | None:
    """The directory of the real images (None if there is none).

    ``$RCM_REAL_DVRK_DIR``, else the first ``shared/data/<name>`` beside ``start`` or one of its
    parents.
    """
    if os.environ.get(ENV_DATA_DIR):
        return Path(os.environ[ENV_DATA_DIR])
    for parent in start.resolve().parents:
        cand = parent / "shared" / "data" / name
        if cand.is_dir():
            return cand
    return None


def load_expected(path: str | Path) -> tuple[str, dict[str, Any], float, float, list[Expected]]:
    """``(data directory name, settings, marker tolerance [px], edge tolerance [px], images)``.

    Raises:
        ConfigError: a missing key or a malformed entry.
    """
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as err:
        raise ConfigError(str(path), None, f"unreadable: {err}") from err
    if not isinstance(data, dict):
        raise ConfigError(str(path), data, "top level must be a mapping")
    for key in ("data", "marker_tolerance", "edge_tolerance", "images"):
        if key not in data:
            raise ConfigError(f"{path}:{key}", None, "missing")
    images = []
    for name, entry in data["images"].items():
        try:
            markers = np.array(entry.get("markers", []), dtype=np.float64).reshape(-1, 2)
            edges = np.array(entry.get("shaft_edges", []), dtype=np.float64).reshape(-1, 4)
        except (AttributeError, ValueError) as err:
            raise ConfigError(f"{path}:images.{name}", entry, f"malformed: {err}") from err
        images.append(Expected(str(name), markers, edges))
    return (
        str(data["data"]),
        dict(data.get("settings") or {}),
        float(data["marker_tolerance"]),
        float(data["edge_tolerance"]),
        images,
    )


def count(result: ViewResult, expected: Expected, marker_tol: float, edge_tol: float) -> Counts:
    """Match detections one to one to the expected ones (Hungarian, gated).

    A marker is found by a detection within ``marker_tol`` [px]; an edge by a line passing
    within ``edge_tol`` [px] of both its points. A detection matched to nothing is false (a
    second blob on one marker too).
    """
    det = result.blobs.centroids
    cost = np.linalg.norm(expected.markers[:, None] - det[None], axis=2)
    m_found = _matched(cost, marker_tol)
    lines = result.lines
    pts = expected.edges.reshape(-1, 2, 2)  # (E, 2 points, (u, v))
    c, s = np.cos(lines[:, 1]), np.sin(lines[:, 1])
    dist = np.abs(pts[:, :, None, 0] * c + pts[:, :, None, 1] * s - lines[:, 0])  # (E, 2, L)
    e_found = _matched(dist.max(axis=1), edge_tol)
    return Counts(
        m_found,
        len(expected.markers),
        len(det) - m_found,
        int(np.sum(result.blobs.fragments - 1)),
        e_found,
        len(expected.edges),
        len(lines) - e_found,
    )


def _matched(cost: FloatArray, gate: float) -> int:
    """Pairs of a gated one-to-one assignment of a cost matrix (R, C)."""
    if cost.size == 0:
        return 0
    rows, cols = linear_sum_assignment(cost)
    return int(np.sum(cost[rows, cols] <= gate))


def counts_table(
    path: str | Path,
    config: str = "tracker",
    settings: dict[str, Any] | None = None,
    data_dir: Path | None = None,
    repeat: int = 1,
) -> str:
    """Markdown table of the counts of every image of an expected-detections file.

    Args:
        path: the file (``test/data/real_markers.yaml``).
        config: tracker file; the file's ``settings``, then ``settings``, override it.
        settings: more ``{"[GROUP.]KEY": value}`` overrides.
        data_dir: directory of the images; None: :func:`find_data_dir`.
        repeat: runs per image; the costs are the medians.

    Raises:
        ConfigError: a bad file or setting.
        InputError: no image directory, or an image cannot be read.
    """
    name, file_settings, marker_tol, edge_tol, images = load_expected(path)
    directory = data_dir or find_data_dir(Path(path), name)
    if directory is None:
        raise InputError(f"no shared/data/{name} beside {path} (set {ENV_DATA_DIR})")
    cfg = load_config(config, {**file_settings, **(settings or {})})
    rows = [
        "| image | markers found / expected / false | fragments merged "
        "| shaft edges found / expected / false | CPU markers [ms] | CPU lines [ms] |",
        "|---|---|---|---|---|---|",
    ]
    for exp in images:
        res = detect_view(exp.image, read_image(directory / exp.image), cfg, repeat)
        n = count(res, exp, marker_tol, edge_tol)
        rows.append(
            f"| `{exp.image}` | {n.markers_found} / {n.markers_expected} / {n.markers_false} "
            f"| {n.fragments_merged} | {n.edges_found} / {n.edges_expected} / {n.edges_false} "
            f"| {res.marker_ms:.1f} | {res.line_ms:.1f} |"
        )
    return "\n".join(rows)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog=PROG, description=__doc__.splitlines()[0])
    ap.add_argument("image", nargs="?", help="image file (one view or a side-by-side pair)")
    ap.add_argument("--png", type=Path, default=None, help="write the overlay PNG here")
    ap.add_argument("--config", default="tracker", help="tracker file (name in config/ or path)")
    ap.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="[GROUP.]KEY=VALUE",
        help="override a setting (YAML value; group detection by default), "
        "e.g. marker_hsv_lower=[95,80,50]",
    )
    ap.add_argument(
        "--layout",
        default="auto",
        choices=("auto", "single", "side-by-side"),
        help=f"side-by-side pair or one view (auto: pair when width >= "
        f"{SIDE_BY_SIDE_ASPECT:g} x height)",
    )
    ap.add_argument(
        "--expected",
        type=Path,
        default=None,
        help="instead: the images of this expected-detections file and their counts table "
        "(--set applies on top of its settings)",
    )
    ap.add_argument(
        "--repeat",
        type=int,
        default=1,
        help="run the detection this often per view and print the median CPU times",
    )
    args = ap.parse_args(argv)
    cv2.setNumThreads(1)
    try:
        settings = dict(parse_setting(t) for t in args.set)
        if args.expected is not None:
            print(counts_table(args.expected, args.config, settings, repeat=args.repeat))
            return 0
        if args.image is None:
            ap.error("an IMAGE or --expected FILE is needed")
        cfg = load_config(args.config, settings)
        img = read_image(args.image)
        views = split_views(img, args.layout)
        results = [detect_view(name, view, cfg, args.repeat) for name, view in views]
        for (_, view), res in zip(views, results, strict=True):
            print(format_view(res, view.shape))
        if args.png is not None:
            out = np.hstack([draw_view(v, r) for (_, v), r in zip(views, results, strict=True)])
            if not cv2.imwrite(str(args.png), out):
                raise ConfigError("--png", str(args.png), "cannot be written")
            print(f"overlay: {args.png}")
    except (ConfigError, InputError) as err:
        print(f"{PROG}: {err}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
