r"""Shaft-edge lines: Gaussian blur, Otsu dark-region mask, Canny, Hough -> ``(rho, theta)``.

Lines are ``u cos(theta) + v sin(theta) = rho`` in pixels, normalised to ``rho >= 0`` and
``theta`` in ``(-pi, pi]`` so that each image line has one representation (the same convention
as :func:`rcm_control.tracking.projection.shaft_lines`). Following the UCSD tracker, edges are kept
only near the dark (shaft) region found by Otsu's threshold.
"""

from __future__ import annotations

import math
from typing import Any

import cv2
import numpy as np
import numpy.typing as npt

from rcm_control.tracking.config import DetectionConfig
from rcm_control.tracking.markers import check_image

FloatArray = npt.NDArray[np.float64]


def normalise_lines(lines: FloatArray) -> FloatArray:
    """``(rho, theta)`` rows (L, 2) turned into ``rho >= 0``, ``theta`` in ``(-pi, pi]``."""
    out = np.array(lines, dtype=np.float64).reshape(-1, 2)
    neg = out[:, 0] < 0.0
    out[neg, 0] *= -1.0
    out[neg, 1] += math.pi
    out[:, 1] = np.angle(np.exp(1j * out[:, 1]))
    return out


def detect_shaft_lines(
    img: Any,
    cfg: DetectionConfig,
    theta_window: tuple[float, float] | None = None,
    window: tuple[int, int, int, int] | None = None,
) -> FloatArray:
    """Up to ``line_max_count`` shaft-edge lines (L, 2) ``(rho [px], theta [rad])``, strongest first.

    Args:
        img: (H, W, 3) BGR image.
        cfg: thresholds.
        theta_window: optional ``(lo, hi)`` [rad] of OpenCV's line angle (``theta mod pi``) to
            search, e.g. around the lines a tracker predicts (may cross 0 or pi); None = all.
        window: optional ``(x0, y0, x1, y1)`` [px]: search only there (its corner is rounded
            down to the downscale factor); the lines stay in full-image pixels. None = all.

    Raises:
        ImageError: bad image.
    """
    img = check_image(img, "image")
    if cfg.line_max_count == 0:
        return np.zeros((0, 2))
    f = cfg.line_downscale
    x0 = y0 = 0
    if window is not None:
        x0, y0 = (window[0] // f) * f, (window[1] // f) * f
        img = img[y0 : window[3], x0 : window[2]]
        if min(img.shape[:2]) < 2 * f:
            return np.zeros((0, 2))
    gray = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    if f > 1:  # Hough on a downscaled image, as the UCSD tracker does; rho is scaled back
        gray = cv2.resize(
            gray, (gray.shape[1] // f, gray.shape[0] // f), interpolation=cv2.INTER_AREA
        )
    k = cfg.line_blur_kernel
    blur = cv2.GaussianBlur(gray, (k, k), 0)
    _, dark = cv2.threshold(blur, 0, 255, cv2.THRESH_BINARY_INV + cv2.THRESH_OTSU)
    d = cfg.line_mask_dilate
    dark = cv2.dilate(dark, np.ones((d, d), np.uint8))
    edges = cv2.Canny(blur, cfg.line_canny_low, cfg.line_canny_high, L2gradient=True)
    edges = cv2.bitwise_and(edges, dark)
    lo, hi = (0.0, math.pi) if theta_window is None else theta_window
    # OpenCV searches theta in [0, pi]; a window across 0 (= pi) becomes two searches
    if hi - lo >= math.pi:
        spans = [(0.0, math.pi)]
    elif lo < 0.0:
        spans = [(0.0, hi), (lo + math.pi, math.pi)]
    elif hi > math.pi:
        spans = [(lo, math.pi), (0.0, hi - math.pi)]
    else:
        spans = [(lo, hi)]
    found_all = []
    for a, b in spans:
        hits = cv2.HoughLinesWithAccumulator(
            edges,
            cfg.line_hough_rho,
            cfg.line_hough_theta,
            cfg.line_hough_threshold,
            min_theta=a,
            max_theta=b,
        )
        if hits is not None:
            found_all.append(np.asarray(hits).reshape(-1, 3))
    if not found_all:
        return np.zeros((0, 2))
    votes = np.concatenate(found_all).astype(np.float64)
    found = votes[np.argsort(-votes[:, 2], kind="stable"), :2]  # strongest first
    kept: list[FloatArray] = []
    # pixel centres: full-res u = f * u_small + (f - 1) / 2 + x0, so rho shifts along the normal
    c, s = np.cos(found[:, 1]), np.sin(found[:, 1])
    found[:, 0] = f * found[:, 0] + (0.5 * (f - 1) + x0) * c + (0.5 * (f - 1) + y0) * s
    for rho, theta in normalise_lines(found):
        duplicate = any(
            abs(rho - r) < cfg.line_merge_rho
            and abs(math.remainder(theta - t, 2.0 * math.pi)) < cfg.line_merge_theta
            for r, t in kept
        )
        if not duplicate:
            kept.append(np.array((rho, theta)))
            if len(kept) == cfg.line_max_count:
                break
    return np.array(kept).reshape(-1, 2)
