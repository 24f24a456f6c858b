"""Painted-marker detection: HSV threshold, morphological opening, contour centroids.

As in the UCSD tracker (``segmentColorAndGetKeyPoints``), markers are not identified by colour:
identity comes later from the Hungarian assignment against projected model points.
"""

from __future__ import annotations

from typing import Any

import cv2
import numpy as np
import numpy.typing as npt

from rcm_control.exceptions import ImageError, ShapeError
from rcm_control.tracking.config import DetectionConfig

FloatArray = npt.NDArray[np.float64]
Image = npt.NDArray[np.uint8]

#: Growth [px] of a blob for its weighted centroid (covers the anti-aliased rim).
_CENTROID_PAD = 1


def check_image(img: Any, name: str, shape: tuple[int, int] | None = None) -> Image:
    """Validate an 8-bit 3-channel BGR image, optionally of size ``shape = (height, width)``.

    Raises:
        ImageError: not an array, empty, wrong dtype or channel count.
        ShapeError: wrong height or width.
    """
    if not isinstance(img, np.ndarray):
        raise ImageError(name, f"must be a numpy array, got {type(img).__name__}")
    if img.size == 0:
        raise ImageError(name, f"is empty (shape {img.shape})")
    if img.dtype != np.uint8:
        raise ImageError(name, f"must be uint8 (bgr8), got {img.dtype}")
    if img.ndim != 3 or img.shape[2] != 3:
        raise ImageError(name, f"must be (H, W, 3) BGR, got shape {img.shape}")
    if shape is not None and img.shape[:2] != tuple(shape):
        raise ShapeError(name, (*shape, 3), img.shape)
    return img


def marker_mask(img: Image, cfg: DetectionConfig) -> Image:
    """Binary mask (H, W) of the paint colour after a morphological opening."""
    hsv = cv2.cvtColor(img, cv2.COLOR_BGR2HSV)
    mask = cv2.inRange(hsv, np.array(cfg.marker_hsv_lower), np.array(cfg.marker_hsv_upper))
    k = cfg.marker_open_kernel
    if k > 1:
        mask = cv2.morphologyEx(mask, cv2.MORPH_OPEN, np.ones((k, k), np.uint8))
    return mask


def detect_marker_blobs(img: Any, cfg: DetectionConfig) -> tuple[FloatArray, FloatArray]:
    """Centroids (K, 2) [px] and areas (K,) [px^2] of the painted-marker blobs in a BGR image.

    Contours of the thresholded mask whose area lies in [marker_min_area, marker_max_area]; the
    centroid weighs the pixels of the blob (grown by one pixel) by their blueness
    ``B - max(G, R)``, so that partly covered rim pixels count by their coverage.

    Raises:
        ImageError: bad image.
    """
    img = check_image(img, "image")
    mask = marker_mask(img, cfg)
    contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    out, areas = [], []
    H, W = mask.shape
    pad = _CENTROID_PAD
    for c in contours:
        area = cv2.contourArea(c)
        if not (cfg.marker_min_area <= area <= cfg.marker_max_area and area > 0.0):
            continue
        x, y, w, h = cv2.boundingRect(c)
        x0, y0 = max(0, x - pad), max(0, y - pad)
        x1, y1 = min(W, x + w + pad), min(H, y + h + pad)
        # blueness-weighted centroid over the blob grown by `pad`: anti-aliased edge pixels
        # count by their coverage instead of all-or-nothing
        patch = img[y0:y1, x0:x1].astype(np.int16)
        blue = np.clip(patch[..., 0] - np.maximum(patch[..., 1], patch[..., 2]), 0, None)
        blob = np.zeros((y1 - y0, x1 - x0), np.uint8)
        cv2.drawContours(blob, [c - np.array([x0, y0])], -1, 255, -1)
        blob = cv2.dilate(blob, np.ones((2 * pad + 1, 2 * pad + 1), np.uint8))
        wgt = blue.astype(np.float64) * (blob > 0)
        total = wgt.sum()
        if total <= 0.0:
            continue
        yy, xx = np.mgrid[y0:y1, x0:x1]
        out.append(((wgt * xx).sum() / total, (wgt * yy).sum() / total))
        areas.append(area)
    return np.array(out, dtype=np.float64).reshape(-1, 2), np.array(areas, dtype=np.float64)


def detect_markers(
    img: Any, cfg: DetectionConfig, window: tuple[int, int, int, int] | None = None
) -> FloatArray:
    """Centroids (K, 2) [px] of the painted markers (see :func:`detect_marker_blobs`).

    Args:
        img: (H, W, 3) BGR image.
        cfg: thresholds.
        window: ``(x0, y0, x1, y1)`` [px]: search only there (centroids stay in full-image
            pixels); None: the whole image.

    Raises:
        ImageError: bad image.
    """
    if window is None:
        return detect_marker_blobs(img, cfg)[0]
    img = check_image(img, "image")
    x0, y0, x1, y1 = window
    return detect_marker_blobs(img[y0:y1, x0:x1], cfg)[0] + np.array([x0, y0], dtype=np.float64)


def merge_touching(
    uv: FloatArray,
    vis: npt.NDArray[np.bool_],
    points: FloatArray,
    normals: FloatArray,
    cosv: FloatArray,
    radius: float,
    fx: float,
    margin: float,
) -> tuple[FloatArray, npt.NDArray[np.bool_]]:
    """Expected markers whose painted discs touch in the image, as the one blob detected.

    The detector finds one blob where two discs overlap; its centroid lies between them, up
    to a disc radius (~6 px) from either model marker. Each visible pair whose image ellipses
    (semi-axes ``r`` and ``r cos``, ``r = radius fx / z``, the short one along the projected
    normal) come within ``margin`` [px] along the line joining their centres becomes one
    expected marker at the area-weighted centroid (the first index; the second is no longer
    expected).

    Args:
        uv: (N, M, 2) projected marker centres [px] of N states.
        vis: (N, M) expected-visible mask.
        points: (N, M, 3) marker centres in the eye's frame [m].
        normals: (N, M, 3) their unit normals in the same frame.
        cosv: (N, M) cos of the angle between each normal and the ray to the eye.
        radius: disc radius [m].
        fx: focal length [px].
        margin: [px] gap below which two ellipses merge (0: when they touch).

    Returns:
        ``(uv, vis)``: the merged centres and mask (copies when something merged).
    """
    M = uv.shape[1]
    if M < 2 or radius <= 0.0:
        return uv, vis
    Z = np.maximum(points[..., 2], 1e-9)
    r = radius * fx / Z  # (N, M) long semi-axis [px]
    iu, ju = np.triu_indices(M, 1)
    du = uv[:, ju] - uv[:, iu]  # (N, P, 2): from i to j
    d = np.linalg.norm(du, axis=2)
    # cheap bound first (the long semi-axes): most pairs are far apart in every state
    close = (d < r[:, iu] + r[:, ju] + margin) & vis[:, iu] & vis[:, ju]
    pairs = np.flatnonzero(close.any(axis=0))
    if pairs.size == 0:
        return uv, vis
    # ellipses of the markers of those pairs only: short semi-axis a along the normal's image
    # direction n (the renderer's), long semi-axis r
    m = np.unique(np.concatenate((iu[pairs], ju[pairs])))
    P, n, Zm = points[:, m], normals[:, m], Z[:, m, None]
    a = r[:, m] * np.clip(cosv[:, m], 0.0, 1.0)
    n_img = n[..., :2] - n[..., 2:] * P[..., :2] / Zm
    n_img = n_img / np.maximum(np.linalg.norm(n_img, axis=2, keepdims=True), 1e-12)
    col = {k: i for i, k in enumerate(m.tolist())}
    uv, vis = uv.copy(), vis.copy()
    for p in pairs:
        i, j = iu[p], ju[p]
        ki, kj = col[int(i)], col[int(j)]
        u = du[:, p] / np.maximum(d[:, p], 1e-12)[:, None]
        # support of each ellipse along u: sqrt((a cos)^2 + (r sin)^2), cos to its short axis
        ci = np.clip((u * n_img[:, ki]).sum(axis=1), -1.0, 1.0)
        cj = np.clip((u * n_img[:, kj]).sum(axis=1), -1.0, 1.0)
        hi = np.sqrt((a[:, ki] * ci) ** 2 + r[:, i] ** 2 * (1.0 - ci**2))
        hj = np.sqrt((a[:, kj] * cj) ** 2 + r[:, j] ** 2 * (1.0 - cj**2))
        sel = (d[:, p] < hi + hj + margin) & vis[:, i] & vis[:, j]
        if not sel.any():
            continue
        wi, wj = (a[sel, ki] * r[sel, i])[:, None], (a[sel, kj] * r[sel, j])[:, None]
        uv[sel, i] = (wi * uv[sel, i] + wj * uv[sel, j]) / np.maximum(wi + wj, 1e-12)
        vis[sel, j] = False
    return uv, vis
