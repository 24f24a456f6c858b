"""One stereo frame's features, and the image windows they are searched in while tracking.

reference/tracking.md 1.4 and 1.5 (the detected points and shaft lines), plus the jaw-outline
distance maps of :mod:`rcm_control.tracking.silhouette`. While the tracker is not lost, markers,
shaft lines and jaw silhouettes are looked for only around what the last estimate predicts
(:func:`search_windows`); lost, the markers and lines are searched in the whole image and the
silhouettes not at all.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass

import cv2
import numpy as np
import numpy.typing as npt

from rcm_control.tracking.config import DetectionConfig
from rcm_control.tracking.lines import detect_shaft_lines
from rcm_control.tracking.markers import Image, detect_markers
from rcm_control.tracking.projection import ToolProjection
from rcm_control.tracking.silhouette import EdgeMap, edge_map, jaw_outline, outline_window

FloatArray = npt.NDArray[np.float64]
#: An image window ``(x0, y0, x1, y1)`` [px], x1 and y1 exclusive.
Window = tuple[int, int, int, int]
#: cv2.clipLine takes integer pixels: far-off projections of the shaft axis are clamped here [px].
_CLIP_PX = 1e6


@dataclass(frozen=True)
class Observation:
    """Features of one stereo frame.

    Marker centroids (K, 2), lines (L, 2) ``(rho, theta)`` and, while tracking, the metal-boundary
    distances around the predicted jaws (:class:`~rcm_control.tracking.silhouette.EdgeMap`).
    """

    markers_left: FloatArray
    markers_right: FloatArray
    lines_left: FloatArray
    lines_right: FloatArray
    edges_left: EdgeMap | None = None
    edges_right: EdgeMap | None = None

    @property
    def n_markers(self) -> int:
        """Detected markers in both images."""
        return len(self.markers_left) + len(self.markers_right)

    @property
    def n_features(self) -> int:
        """Detected markers and lines in both images."""
        return self.n_markers + len(self.lines_left) + len(self.lines_right)

    @property
    def has_edges(self) -> bool:
        """Whether some eye has a jaw-silhouette distance map."""
        return self.edges_left is not None or self.edges_right is not None

    def per_eye(
        self, baseline: float
    ) -> Iterator[tuple[float, FloatArray, FloatArray, EdgeMap | None]]:
        """``(eye offset [m], markers, lines, edges)`` of the left, then the right eye."""
        yield 0.0, self.markers_left, self.lines_left, self.edges_left
        yield baseline, self.markers_right, self.lines_right, self.edges_right


@dataclass(frozen=True)
class SearchWindows:
    """Per eye (left, right): marker, jaw and shaft-line windows, and Hough angle windows.

    None means the whole image (markers, lines, angles) or no silhouette (jaws).
    """

    markers: tuple[Window | None, Window | None] = (None, None)
    jaws: tuple[Window | None, Window | None] = (None, None)
    lines: tuple[Window | None, Window | None] = (None, None)
    theta: tuple[tuple[float, float] | None, tuple[float, float] | None] = (None, None)


def detect(
    left: Image,
    right: Image,
    cfg: DetectionConfig,
    windows: SearchWindows,
    silhouettes: bool,
) -> Observation:
    """Markers, shaft lines and (with ``silhouettes``, where a jaw window exists) edge maps."""
    edges: list[EdgeMap | None] = [None, None]
    for e, (img, win) in enumerate(zip((left, right), windows.jaws, strict=True)):
        if win is not None and silhouettes:
            edges[e] = edge_map(img, win, cfg)
    return Observation(
        detect_markers(left, cfg, windows.markers[0]),
        detect_markers(right, cfg, windows.markers[1]),
        detect_shaft_lines(left, cfg, windows.theta[0], windows.lines[0]),
        detect_shaft_lines(right, cfg, windows.theta[1], windows.lines[1]),
        edges[0],
        edges[1],
    )


def search_windows(
    projection: ToolProjection,
    cfg: DetectionConfig,
    fractions: tuple[float, ...],
    min_depth: float,
    E: FloatArray,
    c: FloatArray,
    q: FloatArray,
    jaw: float,
    T_c_nb: FloatArray,
) -> SearchWindows:
    """The windows around the estimate ``(E, c)`` at readings ``(q, jaw)``.

    Markers: every model marker (seen or not), grown by ``marker_window_margin``; jaws: the jaw
    outline (at ``fractions``) grown by ``silhouette_window_margin``; lines: the shaft's visible
    part (the axis from the clevis back, cut at ``min_depth`` [m]) grown by
    ``line_window_margin`` beyond the shaft's image radius; angles: ``line_theta_window`` around
    the contours predicted for the link-n_b pose ``T_c_nb`` (4, 4).
    """
    cam, model = projection.cam, projection.model
    view = projection.view(E[None], c[None], q, jaw)
    outline = None
    if projection.kin.jaw is not None:
        outline, _ = jaw_outline(model, view.T_c_nb, view.frames, fractions)
    shaft = _shaft_segment(projection, view.T_c_nb[0], min_depth)
    markers: list[Window | None] = []
    jaws: list[Window | None] = []
    lines: list[Window | None] = []
    for offset in (0.0, cam.baseline):
        uv = cam.project_eye(view.points[0], offset)
        markers.append(outline_window(uv, cfg.marker_window_margin, cam))
        if outline is None:
            jaws.append(None)
        else:
            uv = cam.project_eye(outline[0].reshape(-1, 3), offset)
            jaws.append(outline_window(uv, cfg.silhouette_window_margin, cam))
        lines.append(_shaft_window(projection, cfg, shaft, offset, min_depth))
    return SearchWindows(
        (markers[0], markers[1]),
        (jaws[0], jaws[1]),
        (lines[0], lines[1]),
        _theta_windows(projection, cfg, T_c_nb),
    )


def _shaft_segment(projection: ToolProjection, T_c_nb: FloatArray, near: float) -> FloatArray:
    """The shaft's axis (2, 3) in the left camera, from the clevis back, cut at depth ``near``."""
    model = projection.model
    p1 = T_c_nb[:3, :3] @ np.array([0.0, 0.0, model.clevis_stop]) + T_c_nb[:3, 3]
    p0 = T_c_nb[:3, :3] @ np.array([0.0, 0.0, model.shaft_start]) + T_c_nb[:3, 3]
    if p0[2] < near < p1[2]:  # keep the part in front of the camera
        p0 = p1 + (p0 - p1) * (p1[2] - near) / (p1[2] - p0[2])
    return np.stack((p0, p1))


def _shaft_window(
    projection: ToolProjection,
    cfg: DetectionConfig,
    axis: FloatArray,
    offset: float,
    near: float,
) -> Window | None:
    """Window around the shaft's visible part in one eye (None: not in front of the camera)."""
    cam = projection.cam
    if axis[1, 2] <= near:
        return None
    uv = cam.project_eye(axis, offset)
    ok, a, b = cv2.clipLine(
        (0, 0, cam.width, cam.height),
        tuple(int(x) for x in np.rint(np.clip(uv[0], -_CLIP_PX, _CLIP_PX))),
        tuple(int(x) for x in np.rint(np.clip(uv[1], -_CLIP_PX, _CLIP_PX))),
    )
    if not ok:
        return None
    radius_px = projection.model.shaft_radius * cam.fx / float(axis[1, 2])  # at the clevis
    margin = cfg.line_window_margin + min(radius_px, float(cam.width))
    return outline_window(np.array([a, b], dtype=np.float64), margin, cam)


def _theta_windows(
    projection: ToolProjection, cfg: DetectionConfig, T_c_nb: FloatArray
) -> tuple[tuple[float, float] | None, tuple[float, float] | None]:
    """Hough angle windows (OpenCV's theta in [0, pi]) around the predicted contours."""
    if cfg.line_theta_window >= math.pi / 2:
        return None, None
    out: list[tuple[float, float] | None] = []
    for offset in (0.0, projection.cam.baseline):
        pred, valid = projection.shaft_lines(T_c_nb[None], offset)
        if not valid[0]:
            out.append(None)
            continue
        # angles mod pi, unwrapped around the first one so that a pair across 0 stays close
        th = np.mod(pred[0, :, 1], math.pi)
        th = th[0] + np.angle(np.exp(2j * (th - th[0]))) / 2.0
        w = cfg.line_theta_window
        out.append((float(th.min() - w), float(th.max() + w)))
    return out[0], out[1]
