r"""Jaw silhouettes: a feature that separates the wrist yaw from the jaw opening.

Each jaw carries one painted marker on its outer side face, so a camera sees at most one of them
and the markers mostly observe ``yaw -+ jaw / 2`` of that jaw only. The outlines of both jaws
fix both angles. Detection: the metal parts (low chroma, not dark; the paint counts as
metal) are segmented in a window around the predicted jaws, and the distance [px] of every
pixel of the window to the mask's boundary is computed (``cv2.distanceTransform``). Model: each
jaw is a cylinder of radius R along y of its frame; at the axis points ``P_k = o + f_k L y``
(fractions ``f_k`` of the jaw length L) its occluding contour seen from an eye at ``c`` lies at
``P_k -+ R s_k`` with ``s_k = y x (P_k - c) / |y x (P_k - c)|`` (f_k = 1: the corners of its
tip). The likelihood of a state is ``-gamma * mean_k min(d_k, d_max)`` per eye, with ``d_k`` the
boundary distance at the projected outline points. Points that a state puts inside the image of
another part (the other jaw, the wrist) lie on no boundary: they count a fixed
distance instead, the same for every state.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
import numpy.typing as npt

from rcm_control.camera import StereoCamera
from rcm_control.tracking.config import DetectionConfig
from rcm_control.tracking.model import JAW_RADIUS, ToolModel

FloatArray = npt.NDArray[np.float64]
Image = npt.NDArray[np.uint8]

#: A contour direction shorter than this (looking down the jaw's axis) is replaced by x.
_AXIS_EPS = 1e-12


@dataclass(frozen=True)
class EdgeMap:
    """Distance [px] to the nearest metal-boundary pixel in the window ``[x0, x0 + w) x [y0, y0 + h)``.

    Attributes:
        distance: (h, w) float32 distances, clipped to ``max_distance``.
        x0, y0: top-left pixel of the window in the full image.
        max_distance: value of every pixel outside the window [px].
        metal: (h, w) float32 :func:`metalness` of the window (1 = metal), for the
            polarity-aware boundary search :meth:`boundary_offset`; None: not kept.
    """

    distance: npt.NDArray[np.float32]
    x0: int
    y0: int
    max_distance: float
    metal: npt.NDArray[np.float32] | None = None

    def lookup(self, uv: FloatArray) -> FloatArray:
        """Distances (...) at pixels (..., 2) (nearest pixel; outside or NaN: ``max_distance``)."""
        h, w = self.distance.shape
        u = np.nan_to_num(uv[..., 0], nan=-1.0) - self.x0
        v = np.nan_to_num(uv[..., 1], nan=-1.0) - self.y0
        iu, iv = np.rint(u).astype(np.intp), np.rint(v).astype(np.intp)
        inside = (iu >= 0) & (iu < w) & (iv >= 0) & (iv < h)
        out = np.full(u.shape, self.max_distance)
        out[inside] = self.distance[iv[inside], iu[inside]]
        return out

    def boundary_offset(self, uv: FloatArray, normal: FloatArray, step: float) -> FloatArray:
        """Signed offsets [px] (M,) along unit ``normal`` (M, 2) to the nearest mask crossing.

        From pixels (M, 2), the nearest metal-to-background crossing of the 1/2 level (metal
        behind, background ahead), searched within ``+-max_distance`` at ``step`` [px] on the
        bilinear :attr:`metal` field; NaN
        where there is none. Unlike :attr:`distance`, this finds only a boundary of the
        outline's own polarity: a point is never pulled onto the far side of a thin jaw.
        """
        M = len(uv)
        out = np.full(M, np.nan)
        if self.metal is None or M == 0 or self.metal.size == 0:
            return out
        t = np.arange(-self.max_distance, self.max_distance + 0.5 * step, step)
        pts = uv[:, None, :] + t[None, :, None] * normal[:, None, :]  # (M, S, 2)
        m = bilinear(self.metal, pts[..., 0] - self.x0, pts[..., 1] - self.y0, np.nan)
        a, b = m[:, :-1], m[:, 1:]
        cross = (a >= 0.5) & (b < 0.5)  # NaN (outside the window) compares False
        if not cross.any():
            return out
        frac = np.where(cross, (a - 0.5) / np.where(cross, a - b, 1.0), 0.0)
        t_c = np.where(cross, t[None, :-1] + step * frac, np.inf)
        rows = np.arange(M)
        best = np.argmin(np.abs(t_c), axis=1)
        t_best = t_c[rows, best]
        found = np.isfinite(t_best)
        out[found] = t_best[found]
        return out


def bilinear(grid: FloatArray, u: FloatArray, v: FloatArray, fill: float) -> FloatArray:
    """Bilinear values of ``grid`` (h, w) at (...) positions ``u, v`` [px].

    Pixel centres are at integers; ``fill`` outside the grid (including its last row and
    column) or at NaN and infinity.
    """
    h, w = grid.shape
    u = np.where(np.isfinite(u), u, -2.0)
    v = np.where(np.isfinite(v), v, -2.0)
    iu, iv = np.floor(u).astype(np.intp), np.floor(v).astype(np.intp)
    inside = (iu >= 0) & (iu < w - 1) & (iv >= 0) & (iv < h - 1)
    out = np.full(u.shape, fill)
    a, b = u[inside] - iu[inside], v[inside] - iv[inside]
    i, j = iv[inside], iu[inside]
    g00, g01, g10, g11 = grid[i, j], grid[i, j + 1], grid[i + 1, j], grid[i + 1, j + 1]
    out[inside] = (1.0 - b) * ((1.0 - a) * g00 + a * g01) + b * ((1.0 - a) * g10 + a * g11)
    return out


def metal_mask(img: Image, cfg: DetectionConfig) -> Image:
    """Binary mask (H, W) of the metal parts and the paint (:func:`metalness` >= 1/2), opened."""
    return _opened_mask(metalness(img, cfg), cfg)


def _opened_mask(metal: npt.NDArray[np.float32], cfg: DetectionConfig) -> Image:
    mask = np.where(metal >= 0.5, np.uint8(255), np.uint8(0))
    k = cfg.silhouette_open_kernel
    if k > 1:
        mask = cv2.morphologyEx(mask, cv2.MORPH_OPEN, np.ones((k, k), np.uint8))
    return mask


def metalness(img: Image, cfg: DetectionConfig) -> npt.NDArray[np.float32]:
    """Continuous metal field (H, W) in [0, 1] of a BGR image.

    ``min(ramp(chroma), ramp(value))`` with chroma = max - min and value = max of B, G, R, each
    ramp linear between the ``metal_chroma_ramp`` / ``metal_value_ramp`` ends; the paint counts
    as metal (1). Its 1/2 level (the mask of :func:`metal_mask`, the crossing of
    :meth:`EdgeMap.boundary_offset`) lies half-way between steel and tissue, where a symmetric
    blur leaves an edge. The chroma, unlike the saturation (chroma / value), is not magnified on
    the dark rim of a shaded jaw, where JPEG's 4:2:0 subsampling spreads tissue chroma into it.
    """
    b, g, r = cv2.split(img)  # OpenCV's per-pixel max / min: numpy's over a length-3 axis is slow
    hi = cv2.max(cv2.max(b, g), r)
    chroma = cv2.subtract(hi, cv2.min(cv2.min(b, g), r)).astype(np.float32)
    c0, c1 = cfg.metal_chroma_ramp
    v0, v1 = cfg.metal_value_ramp
    m = np.minimum((c1 - chroma) / (c1 - c0), (hi.astype(np.float32) - v0) / (v1 - v0))
    np.clip(m, 0.0, 1.0, out=m)
    hsv = cv2.cvtColor(img, cv2.COLOR_BGR2HSV)
    paint = cv2.inRange(hsv, np.array(cfg.marker_hsv_lower), np.array(cfg.marker_hsv_upper))
    m[paint > 0] = 1.0
    return m


def edge_map(img: Image, window: tuple[int, int, int, int], cfg: DetectionConfig) -> EdgeMap:
    """:class:`EdgeMap` of a validated BGR image in ``window = (x0, y0, x1, y1)`` (clipped to it).

    The boundary is the morphological gradient (3 x 3) of :func:`metal_mask`: the pixels on
    either side of the mask's edge.
    """
    H, W = img.shape[:2]
    x0, y0 = max(0, window[0]), max(0, window[1])
    x1, y1 = min(W, window[2]), min(H, window[3])
    d_max = cfg.silhouette_max_distance
    if x1 - x0 < 2 or y1 - y0 < 2:
        return EdgeMap(np.full((0, 0), d_max, np.float32), 0, 0, d_max)
    metal = metalness(img[y0:y1, x0:x1], cfg)
    mask = _opened_mask(metal, cfg)
    edge = cv2.morphologyEx(mask, cv2.MORPH_GRADIENT, np.ones((3, 3), np.uint8))
    if not edge.any():
        return EdgeMap(np.full(edge.shape, d_max, np.float32), x0, y0, d_max)
    dist = cv2.distanceTransform(cv2.bitwise_not(edge), cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    return EdgeMap(np.minimum(dist, np.float32(d_max)), x0, y0, d_max, metal)


def jaw_outline(
    model: ToolModel,
    T_c_nb: FloatArray,
    frames: dict[int, FloatArray],
    fractions: tuple[float, ...],
) -> tuple[FloatArray, FloatArray]:
    """Outline points of both jaws in the left camera frame, and the jaw axes.

    Per jaw: the two contour points at each of the K axis fractions (1 = the tip's corners). The
    contour direction is taken for the left eye and used for both: the baseline turns it by
    about baseline / depth (~3 deg), which moves a point by ~R/600.

    Args:
        model: the tool model (jaw length from its kinematics).
        T_c_nb: (N, 4, 4) link-n_b poses in the left camera.
        frames: :meth:`ToolModel.in_view_frames` of the N states.
        fractions: K positions along the jaw, as fractions of its length.

    Returns:
        ``(points (N, 2, 2 K, 3), axes (N, 2, 2, 3))``: per jaw its outline points, and its
        axis from the pivot to the tip.
    """
    kin = model.kin
    length = kin.jaw.length if kin.jaw is not None else 0.0
    f = length * np.asarray(fractions, dtype=np.float64)
    T = T_c_nb[:, None] @ np.stack((frames[kin.n + 1], frames[kin.n + 2]), axis=1)  # (N, 2, 4, 4)
    o, y = T[..., :3, 3], T[..., :3, 1]  # (N, 2, 3)
    P = o[:, :, None, :] + f[None, None, :, None] * y[:, :, None, :]  # (N, 2, K, 3)
    yk = y[:, :, None, :]
    # s = y x P (the left eye's contour direction), written out: np.cross is slow on small axes
    s = np.stack(
        (
            yk[..., 1] * P[..., 2] - yk[..., 2] * P[..., 1],
            yk[..., 2] * P[..., 0] - yk[..., 0] * P[..., 2],
            yk[..., 0] * P[..., 1] - yk[..., 1] * P[..., 0],
        ),
        axis=-1,
    )
    norm = np.sqrt((s * s).sum(axis=-1, keepdims=True))
    s = np.where(norm > _AXIS_EPS, s / np.maximum(norm, _AXIS_EPS), T[:, :, None, :3, 0])
    points = np.concatenate((P + JAW_RADIUS * s, P - JAW_RADIUS * s), axis=2)
    axes = np.stack((o, o + length * y), axis=2)
    return points, axes


def covered_outline(
    parts: list[tuple[FloatArray, FloatArray, float]],
    cam: StereoCamera,
    uv: FloatArray,
    eye_offset: float,
    margin_px: float = 0.0,
) -> npt.NDArray[np.bool_]:
    """Which outline pixels (N, 2, Q, 2) lie inside the image of another part of the tool.

    Inside: within the part's projected radius of its projected axis (the other jaw, the wrist
    link and pin). Such a point lies on no boundary of the metal mask. The shaft is not a
    cover: a jaw in front of it still has a boundary (metal on the dark shaft), and one behind
    it is rare (the wrist bent back). NaN pixels count as covered.

    Args:
        parts: :meth:`ToolModel.cylinders` of the N states in the left camera (shaft with
            clevis first, the two jaws last).
        cam: the stereo pair.
        uv: (N, 2, Q, 2) the outline's pixels in this eye.
        eye_offset: x of the eye in the left camera frame [m].
        margin_px: a point counts as covered only this far [px] inside a part's projected
            radius (the output filter's fit: a jaw emerging from behind the other one).

    Returns:
        (N, 2, Q) boolean.
    """
    covers = parts[1:]  # wrist pin, wrist link (if any), jaw, jaw
    n_cov = len(covers)
    N, _, Q, _ = uv.shape
    p0 = np.stack([p[0] for p in covers], axis=1)  # (N, C, 3)
    p1 = np.stack([p[1] for p in covers], axis=1)
    radii = np.array([p[2] for p in covers])
    a, b = cam.project_eye(p0, eye_offset), cam.project_eye(p1, eye_offset)  # (N, C, 2)
    radius_px = radii * cam.fx / np.maximum(np.minimum(p0[..., 2], p1[..., 2]), _AXIS_EPS)
    ba = b - a
    inv_len2 = 1.0 / np.maximum(ba[..., 0] ** 2 + ba[..., 1] ** 2, _AXIS_EPS)
    pts = uv.reshape(N, 1, 2 * Q, 2)
    du = pts[..., 0] - a[:, :, None, 0]  # (N, C, 2 Q)
    dv = pts[..., 1] - a[:, :, None, 1]
    bu, bv = ba[:, :, None, 0], ba[:, :, None, 1]
    t = np.clip((du * bu + dv * bv) * inv_len2[:, :, None], 0.0, 1.0)
    ru, rv = du - t * bu, dv - t * bv
    r_in = np.maximum(radius_px - margin_px, 0.0)
    inside = (ru * ru + rv * rv) < (r_in * r_in)[:, :, None]
    # a jaw does not cover itself: cover n_cov - 2 + j against the points of jaw j
    inside[:, n_cov - 2, :Q] = False
    inside[:, n_cov - 1, Q:] = False
    covered = inside.any(axis=1) | ~np.isfinite(pts[:, 0]).all(axis=-1)
    return covered.reshape(N, 2, Q)


def silhouette_distance(
    d: FloatArray, covered: npt.NDArray[np.bool_], covered_distance: float
) -> FloatArray:
    """Mean boundary distance [px] (N,) of outline points (N, ...) with the covered ones replaced.

    A covered point counts ``covered_distance``, the same for every state, so a state gains
    little by hiding its outline behind another part.
    """
    n = len(d)
    return np.where(covered, covered_distance, d).reshape(n, -1).mean(axis=1)


def outline_window(
    uv: FloatArray, margin: float, cam: StereoCamera
) -> tuple[int, int, int, int] | None:
    """Window ``(x0, y0, x1, y1)`` around pixels (P, 2) grown by ``margin`` [px]; None if none is finite."""
    ok = np.isfinite(uv).all(axis=1)
    if not ok.any():
        return None
    lo = np.floor(uv[ok].min(axis=0) - margin).astype(int)
    hi = np.ceil(uv[ok].max(axis=0) + margin).astype(int) + 1
    x0, y0 = max(0, int(lo[0])), max(0, int(lo[1]))
    x1, y1 = min(cam.width, int(hi[0])), min(cam.height, int(hi[1]))
    if x1 <= x0 or y1 <= y0:
        return None
    return x0, y0, x1, y1
