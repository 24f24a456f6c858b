r"""Painted-marker detection: a two-level HSV threshold, highlights bridged, fragments merged.

As in the UCSD tracker (``segmentColorAndGetKeyPoints``), markers are not identified by colour:
identity comes later from the Hungarian assignment against projected model points. On real
endoscope images a plain threshold fragments specular markers, takes the coloured fringes of
highlights on the metal for paint and misses dim markers in shadow; per image:

1. **Two levels.** A blob is a connected set of *weak* paint pixels
   (``marker_weak_lower``-``marker_hsv_upper``) holding a *strong* one
   (``marker_hsv_lower``-``marker_hsv_upper``), followed up to ``sqrt(marker_max_area)`` beyond
   the strong pixels' bounding box: a marker partly in shadow, below the strong level there, is
   found whole, while the weak level's noise in dark regions seeds nothing. Both masks are
   opened (``marker_open_kernel``); the hue bound stops short of the purple fringes that
   highlights on steel leave.
2. **Highlights inside the paint.** Bright, pale pixels
   (``marker_highlight_lower``-``marker_highlight_upper``) inside the paint's closing by a
   ``2 marker_highlight_reach + 1`` square join its blob, so a specular spot does not cut a
   marker in two; they weigh the blob's mean paint weight in the centroid.
3. **Area.** The blob's paint area counted by coverage (the centroid's weights, below, summed
   over the blob grown by one pixel, over the interior's) within
   ``[marker_min_area, marker_max_area]``.
4. **Fragments.** An accepted blob at most ``marker_fragment_ratio`` of another's area whose
   pixels come within ``marker_fragment_gap`` times the larger blob's equivalent radius
   ``sqrt(area / pi)`` of it is a piece of the same marker (paint split by a groove): merged.

The centroid weighs the pixels of the blob, grown by one pixel, by their paint coverage: their
blueness ``B - max(G, R)`` over the light where they are (the value of the strong paint next to
them, else their own), so that partly covered rim pixels count by their coverage and a shadow's
edge across a marker does not pull the centroid into the lit part.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
import numpy.typing as npt

from rcm_control.exceptions import ImageError, ShapeError
from rcm_control.tracking.config import DetectionConfig

FloatArray = npt.NDArray[np.float64]
Image = npt.NDArray[np.uint8]
Labels = npt.NDArray[np.int32]

#: Growth [px] of a blob for its weighted centroid (covers the anti-aliased rim).
_CENTROID_PAD = 1
#: Side [px] of the window whose strong paint gives the light at a pixel: from the rim grown by
#: ``_CENTROID_PAD`` it reaches the blob's interior.
_LIGHT_WINDOW = 2 * _CENTROID_PAD + 3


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


@dataclass(frozen=True)
class MarkerMasks:
    """The masks (H, W) of one image (255 = set) and its HSV.

    Attributes:
        strong: pixels within the strong HSV bounds, opened.
        weak: pixels within the weak HSV bounds, opened, and the strong ones.
        highlight: bright, pale pixels inside the paint's closing that are not paint.
        hsv: the image in OpenCV's HSV (hue 0-180).
        roi: ``(x0, y0, x1, y1)`` [px] outside which ``weak`` and ``highlight`` are empty (the
            strong pixels' bounding box grown by ``sqrt(marker_max_area)``).
    """

    strong: Image
    weak: Image
    highlight: Image
    hsv: Image
    roi: tuple[int, int, int, int]

    @property
    def slices(self) -> tuple[slice, slice]:
        """Rows and columns of :attr:`roi`."""
        x0, y0, x1, y1 = self.roi
        return slice(y0, y1), slice(x0, x1)


@dataclass(frozen=True)
class MarkerBlobs:
    """Detected markers of one image and the blobs of strong paint rejected for their area.

    Attributes:
        centroids: (K, 2) blueness-weighted centroids [px].
        areas: (K,) paint areas [px^2] by coverage, fragments included.
        fragments: (K,) blobs merged into each marker (1 = one blob).
        rejected: (R, 2) centroids [px] of the rejected blobs (pixel means).
        rejected_areas: (R,) their paint areas [px^2].
        masks: the masks they were found in.
    """

    centroids: FloatArray
    areas: FloatArray
    fragments: npt.NDArray[np.int64]
    rejected: FloatArray
    rejected_areas: FloatArray
    masks: MarkerMasks


def _open(mask: Image, k: int) -> Image:
    if k > 1:
        return cv2.morphologyEx(mask, cv2.MORPH_OPEN, np.ones((k, k), np.uint8))
    return mask


def marker_masks(img: Image, cfg: DetectionConfig) -> MarkerMasks:
    """Strong, weak and highlight masks of a validated BGR image."""
    hsv = cv2.cvtColor(img, cv2.COLOR_BGR2HSV)
    upper = np.array(cfg.marker_hsv_upper)
    k = cfg.marker_open_kernel
    strong = _open(cv2.inRange(hsv, np.array(cfg.marker_hsv_lower), upper), k)
    weak, highlight = np.zeros_like(strong), np.zeros_like(strong)
    x, y, w, h = cv2.boundingRect(strong)
    if w == 0:
        return MarkerMasks(strong, weak, highlight, hsv, (0, 0, 0, 0))
    # the rest only around strong paint (a blob needs a strong pixel; the weak level's noise
    # elsewhere costs nothing): a compact blob no larger than the largest accepted one reaches
    # at most the side of that area beyond its strong pixels; and the centroids' rim
    m = math.ceil(math.sqrt(cfg.marker_max_area)) + _CENTROID_PAD
    H, W = strong.shape
    roi = (max(0, x - m), max(0, y - m), min(W, x + w + m), min(H, y + h + m))
    sl = (slice(roi[1], roi[3]), slice(roi[0], roi[2]))
    sub = hsv[sl]
    weak_sl = _open(cv2.inRange(sub, np.array(cfg.marker_weak_lower), upper), k)
    weak[sl] = cv2.bitwise_or(weak_sl, strong[sl])
    bright = cv2.inRange(
        sub, np.array(cfg.marker_highlight_lower), np.array(cfg.marker_highlight_upper)
    )
    bright = cv2.bitwise_and(bright, cv2.bitwise_not(weak[sl]))
    if cv2.countNonZero(bright):
        # highlights inside the paint's envelope (its closing), not a glint's part beyond it
        d = 2 * cfg.marker_highlight_reach + 1
        envelope = cv2.morphologyEx(weak[sl], cv2.MORPH_CLOSE, np.ones((d, d), np.uint8))
        highlight[sl] = cv2.bitwise_and(bright, envelope)
    return MarkerMasks(strong, weak, highlight, hsv, roi)


def marker_mask(img: Any, cfg: DetectionConfig) -> Image:
    """Binary mask (H, W) of the paint: the weak level (opened) and the strong one.

    Raises:
        ImageError: bad image.
    """
    return marker_masks(check_image(img, "image"), cfg).weak


def find_marker_blobs(img: Any, cfg: DetectionConfig) -> MarkerBlobs:
    """The painted markers of a BGR image and the rejected candidates (module docstring).

    Raises:
        ImageError: bad image.
    """
    img = check_image(img, "image")
    masks = marker_masks(img, cfg)
    sl = masks.slices
    strong, weak, highlight = masks.strong[sl], masks.weak[sl], masks.highlight[sl]
    none, empty = np.zeros(0), np.zeros((0, 2))
    nothing = MarkerBlobs(empty, none, np.zeros(0, np.int64), empty, none, masks)
    if weak.size == 0:
        return nothing
    grown = cv2.bitwise_or(weak, highlight)
    n, labels, stats, means = cv2.connectedComponentsWithStats(grown, connectivity=8)
    if n <= 1:
        return nothing
    seeded = np.bincount(labels[strong > 0], minlength=n) > 0
    seeded[0] = False  # the background
    cand = np.flatnonzero(seeded)
    # the pixels of the seeded blobs (the weak level's unseeded noise dropped here)
    gy, gx = np.nonzero(grown)
    lg = labels[gy, gx]
    keep = seeded[lg]
    gy, gx, lg = gy[keep], gx[keep], lg[keep]
    pixels = _BlobPixels(gy, gx, lg, weak[gy, gx] == 0, strong[gy, gx] > 0)
    floor = float(cfg.marker_weak_lower[2])
    sums, ref = _weighted_sums(
        img[sl], masks.hsv[sl][..., 2], strong, grown, labels, seeded, pixels, floor
    )
    area = sums[cand, 0] / ref[cand]
    ok = (area >= cfg.marker_min_area) & (area <= cfg.marker_max_area)
    blobs = [
        _Blob(*sums[c], area=a, label=int(c)) for c, a in zip(cand[ok], area[ok], strict=True)
    ]
    merged = _merge_fragments(blobs, labels, stats, cfg)
    corner = np.array(masks.roi[:2], dtype=np.float64)
    return MarkerBlobs(
        np.array([(b.wu / b.w, b.wv / b.w) for b in merged]).reshape(-1, 2) + corner,
        np.array([b.area for b in merged], dtype=np.float64),
        np.array([b.count for b in merged], dtype=np.int64),
        means[cand[~ok]].astype(np.float64).reshape(-1, 2) + corner,
        area[~ok],
        masks,
    )


def detect_marker_blobs(img: Any, cfg: DetectionConfig) -> tuple[FloatArray, FloatArray]:
    """Centroids (K, 2) [px] and areas (K,) [px^2] of the painted markers in a BGR image.

    See :func:`find_marker_blobs` (which also gives the rejected candidates and the masks).

    Raises:
        ImageError: bad image.
    """
    found = find_marker_blobs(img, cfg)
    return found.centroids, found.areas


@dataclass(frozen=True)
class _BlobPixels:
    """The pixels (P,) of the seeded blobs: rows, columns, labels, highlight and strong flags."""

    gy: npt.NDArray[np.intp]
    gx: npt.NDArray[np.intp]
    label: npt.NDArray[np.int32]
    is_highlight: npt.NDArray[np.bool_]
    is_strong: npt.NDArray[np.bool_]


def _box_sums(
    integral: npt.NDArray[np.int32], y: npt.NDArray[np.intp], x: npt.NDArray[np.intp], k: int
) -> FloatArray:
    """Sums (P,) over the k x k squares around pixels ``(y, x)``.

    ``integral`` is ``cv2.integral`` of the image padded by ``k // 2`` zeros on every side.
    """
    i = integral
    return (i[y + k, x + k] - i[y, x + k] - i[y + k, x] + i[y, x]).astype(np.float64)


def _weights(
    img: Image,
    value: Image,
    y: npt.NDArray[np.intp],
    x: npt.NDArray[np.intp],
    integrals: tuple[npt.NDArray[np.int32], npt.NDArray[np.int32]],
    value_floor: float,
) -> FloatArray:
    """Paint coverage (P,) of pixels: blueness over the light where they are (``_weighted_sums``)."""
    px = img[y, x].astype(np.float64)
    blueness = np.maximum(px[:, 0] - np.maximum(px[:, 1], px[:, 2]), 0.0)
    count = _box_sums(integrals[1], y, x, _LIGHT_WINDOW)
    total = _box_sums(integrals[0], y, x, _LIGHT_WINDOW)
    light = np.where(count > 0.0, total / np.maximum(count, 1.0), value[y, x])
    return blueness / np.maximum(light, max(value_floor, 1.0))


def _weighted_sums(
    img: Image,
    value: Image,
    strong: Image,
    grown: Image,
    labels: Labels,
    seeded: npt.NDArray[np.bool_],
    p: _BlobPixels,
    value_floor: float,
) -> tuple[FloatArray, FloatArray]:
    """Per label: weighted sums ``(w, w u, w v)`` (n, 3) and interior weights (n,).

    A pixel's weight is its blueness ``B - max(G, R)`` (clipped at 0) over the light where it
    is: the mean value ``max(B, G, R)`` of the strong paint within ``_LIGHT_WINDOW``, else its
    own value, no less than ``value_floor``; its paint coverage. A highlight pixel (it hides the
    paint) weighs its blob's mean paint weight. The sums run over the blob grown by one pixel
    (``_CENTROID_PAD``): rim pixels count by their coverage, not all or nothing. The interior
    weight is the strong pixels' mean weight, weighted by weight (the rim weighs little); the
    sum over it is the blob's paint area [px^2] counted by coverage.
    """
    n = len(seeded)
    h = _LIGHT_WINDOW // 2
    seed = (strong > 0).astype(np.uint8)
    lit = cv2.copyMakeBorder(cv2.bitwise_and(value, strong), h, h, h, h, cv2.BORDER_CONSTANT)
    integrals = (
        cv2.integral(lit),
        cv2.integral(cv2.copyMakeBorder(seed, h, h, h, h, cv2.BORDER_CONSTANT)),
    )
    w = _weights(img, value, p.gy, p.gx, integrals, value_floor)
    lg, paint = p.label, ~p.is_highlight
    count = np.maximum(np.bincount(lg[paint], minlength=n), 1)
    mean = np.bincount(lg[paint], w[paint], minlength=n) / count
    w[p.is_highlight] = mean[lg[p.is_highlight]]
    ws = w[p.is_strong]
    sum_w = np.bincount(lg[p.is_strong], ws, minlength=n)
    ref = np.bincount(lg[p.is_strong], ws * ws, minlength=n) / np.maximum(sum_w, 1e-12)
    # the rim: background pixels next to a seeded blob, each given to its largest neighbour
    k = 2 * _CENTROID_PAD + 1
    own = np.zeros(labels.shape, np.float32)  # exact for labels below 2^24
    own[p.gy, p.gx] = lg
    near = cv2.dilate(own, np.ones((k, k), np.uint8))
    ry, rx = np.nonzero((near > 0) & (grown == 0))
    lr = near[ry, rx].astype(np.intp)
    wr = _weights(img, value, ry, rx, integrals, value_floor)
    out = np.zeros((n, 3))
    for lab, wt, u, v in ((lg, w, p.gx, p.gy), (lr, wr, rx, ry)):
        out[:, 0] += np.bincount(lab, wt, minlength=n)
        out[:, 1] += np.bincount(lab, wt * u, minlength=n)
        out[:, 2] += np.bincount(lab, wt * v, minlength=n)
    out[0] = 0.0  # the background
    # no blueness at all: the pixels' mean, each pixel one
    flat = (out[:, 0] <= 0.0) | (ref <= 0.0)
    if flat.any():
        cnt = np.bincount(lg, minlength=n).astype(np.float64)
        out[flat, 0] = cnt[flat]
        out[flat, 1] = np.bincount(lg, p.gx.astype(np.float64), minlength=n)[flat]
        out[flat, 2] = np.bincount(lg, p.gy.astype(np.float64), minlength=n)[flat]
        ref[flat] = 1.0
    return out, ref


@dataclass
class _Blob:
    """Weighted sums ``(w, w u, w v)`` of an accepted blob, its area [px^2], its label."""

    w: float
    wu: float
    wv: float
    area: float
    label: int
    count: int = 1


def _pixels(labels: Labels, stats: Labels, lab: int) -> FloatArray:
    """Pixels (P, 2) ``(u, v)`` of one label."""
    x, y, w, h = (int(v) for v in stats[lab, :4])
    yy, xx = np.nonzero(labels[y : y + h, x : x + w] == lab)
    return np.stack((xx + x, yy + y), axis=1).astype(np.float64)


def _box_gap(stats: Labels, i: int, j: int) -> float:
    """Distance [px] between the pixel-centre bounding boxes of two labels (0: they overlap)."""
    xi, yi, wi, hi = (int(v) for v in stats[i, :4])
    xj, yj, wj, hj = (int(v) for v in stats[j, :4])
    du = max(xj - (xi + wi - 1), xi - (xj + wj - 1), 0)
    dv = max(yj - (yi + hi - 1), yi - (yj + hj - 1), 0)
    return math.hypot(du, dv)


def _merge_fragments(
    blobs: list[_Blob], labels: Labels, stats: Labels, cfg: DetectionConfig
) -> list[_Blob]:
    """Blobs with their fragments merged into them (module docstring, step 4), in input order."""
    order = sorted(range(len(blobs)), key=lambda k: -blobs[k].area)
    roots: list[int] = []
    parent = list(range(len(blobs)))
    for j in order:
        bj, best, best_d = blobs[j], j, math.inf
        for i in roots:
            bi = blobs[i]
            if bj.area > cfg.marker_fragment_ratio * bi.area:
                continue
            # pixel centres one apart touch: a gap g [px] is a centre distance of g + 1
            reach = cfg.marker_fragment_gap * math.sqrt(bi.area / math.pi) + 1.0
            if _box_gap(stats, bi.label, bj.label) > reach:
                continue
            pi, pj = _pixels(labels, stats, bi.label), _pixels(labels, stats, bj.label)
            d = float(np.sqrt(((pi[:, None, :] - pj[None, :, :]) ** 2).sum(axis=2).min()))
            if d <= reach and d < best_d:
                best, best_d = i, d
        if best == j:
            roots.append(j)
        parent[j] = best
    out = {i: dataclasses.replace(blobs[i]) for i in roots}
    for j, p in enumerate(parent):
        if p != j:
            m, b = out[p], blobs[j]
            m.w, m.wu, m.wv = m.w + b.w, m.wu + b.wu, m.wv + b.wv
            m.area, m.count = m.area + b.area, m.count + 1
    return [out[i] for i in sorted(out)]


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


@functools.lru_cache(maxsize=8)
def _pairs(M: int) -> tuple[npt.NDArray[np.intp], npt.NDArray[np.intp]]:
    """The index pairs ``i < j`` of M markers (``np.triu_indices(M, 1)``, kept per M)."""
    iu, ju = np.triu_indices(M, 1)
    iu.flags.writeable = ju.flags.writeable = False
    return iu, ju


@dataclass(frozen=True)
class ObservedMerge:
    """Merges of nearly touching discs decided by the frame (:func:`merge_touching`).

    Attributes:
        margin: [px] pairs whose ellipses come within this are decided by the detections.
        tolerance: [px] two detections whose offset matches the pair's within this are its discs.
        reach: [px] detections this far from the pair's merged centroid are looked at.
    """

    margin: float
    tolerance: float
    reach: float


def _nearest(detections: FloatArray, uv: FloatArray) -> FloatArray:
    """Distance (N,) [px] from each of ``uv`` (N, 2) to the nearest of ``detections`` (K, 2)."""
    gap = uv[:, None, :] - detections[None, :, :]
    return np.sqrt(np.min((gap * gap).sum(axis=2), axis=1))


def _one_blob(
    detections: FloatArray, centre: FloatArray, offset: FloatArray, seen: ObservedMerge
) -> npt.NDArray[np.bool_]:
    """Per state (N,): the detections near ``centre`` (N, 2) show one blob, not two discs.

    Two discs give two detections whose offset is the pair's ``offset`` (N, 2) [px] (whatever
    the state's own error, which shifts both); a merged pair gives a detection with no partner
    at that offset. No detection near: not one blob.
    """
    gap = detections[None] - centre[:, None]  # (N, K, 2)
    near = (gap * gap).sum(axis=2) < seen.reach**2  # (N, K)
    pair = detections[None, :, :] - detections[:, None, :]  # (K, K, 2): from k to l
    miss = pair[None] - offset[:, None, None]  # (N, K, K, 2)
    two = ((miss * miss).sum(axis=3) < seen.tolerance**2) & near[:, :, None] & near[:, None, :]
    return near.any(axis=1) & ~two.any(axis=(1, 2))


def merge_touching(
    uv: FloatArray,
    vis: npt.NDArray[np.bool_],
    points: FloatArray,
    normals: FloatArray,
    cosv: FloatArray,
    radius: float,
    fx: float,
    margin: float,
    detections: FloatArray | None = None,
    seen: ObservedMerge | None = None,
) -> tuple[FloatArray, npt.NDArray[np.bool_]]:
    """Expected markers whose painted discs touch in the image, as the one blob detected.

    The detector finds one blob where two discs overlap; its centroid lies between them, up
    to a disc radius (~6 px) from either model marker. Each visible pair whose image ellipses
    (semi-axes ``r`` and ``r cos``, ``r = radius fx / z``, the short one along the projected
    normal) come within ``margin`` [px] along the line joining their centres becomes one
    expected marker at the area-weighted centroid (the first index; the second is no longer
    expected). Whether discs a little farther apart come out as one blob depends on blur, the
    paint thresholds and the pixel grid: a pair within ``seen.margin`` merges too when the
    frame shows it: the detection nearest to the merged centroid is nearer to it than the
    nearest to either disc's centre is to that centre (one blob, not one disc seen and the other
    missed), and no two of the ``detections`` within ``seen.reach`` of the centroid are offset
    as the two discs are (within ``seen.tolerance``: a state a few pixels off shifts the pair,
    not its offset, so two separate discs are not taken for one blob).

    Args:
        uv: (N, M, 2) projected marker centres [px] of N states.
        vis: (N, M) expected-visible mask.
        points: (N, M, 3) marker centres in the eye's frame [m].
        normals: (N, M, 3) their unit normals in the same frame.
        cosv: (N, M) cos of the angle between each normal and the ray to the eye.
        radius: disc radius [m].
        fx: focal length [px].
        margin: [px] gap below which two ellipses merge (0: when they touch).
        detections: (K, 2) detected marker centroids of this eye [px]; None: the model alone.
        seen: how the detections decide the pairs beyond ``margin`` (None: they do not).

    Returns:
        ``(uv, vis)``: the merged centres and mask (copies when something merged).
    """
    M = uv.shape[1]
    if M < 2 or radius <= 0.0:
        return uv, vis
    observed = detections is not None and len(detections) > 0 and seen is not None
    widest = max(margin, seen.margin) if observed and seen is not None else margin
    Z = np.maximum(points[..., 2], 1e-9)
    r = radius * fx / Z  # (N, M) long semi-axis [px]
    iu, ju = _pairs(M)
    du = uv[:, ju] - uv[:, iu]  # (N, P, 2): from i to j
    d = np.linalg.norm(du, axis=2)
    # cheap bound first (the long semi-axes): most pairs are far apart in every state
    close = (d < r[:, iu] + r[:, ju] + widest) & vis[:, iu] & vis[:, ju]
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
        both = vis[:, i] & vis[:, j]
        sel = (d[:, p] < hi + hj + margin) & both
        wi, wj = (a[:, ki] * r[:, i])[:, None], (a[:, kj] * r[:, j])[:, None]
        centre = (wi * uv[:, i] + wj * uv[:, j]) / np.maximum(wi + wj, 1e-12)  # (N, 2)
        if observed:
            maybe = ~sel & both & (d[:, p] < hi + hj + widest)
            if maybe.any():
                assert detections is not None and seen is not None
                m_c, m_i, m_j = centre[maybe], uv[maybe, i], uv[maybe, j]
                nearer = _nearest(detections, m_c) < np.minimum(
                    _nearest(detections, m_i), _nearest(detections, m_j)
                )
                sel[maybe] = nearer & _one_blob(detections, m_c, du[maybe, p], seen)
        if not sel.any():
            continue
        uv[sel, i] = centre[sel]
        vis[sel, j] = False
    return uv, vis
