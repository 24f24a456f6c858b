"""Stereo endoscope input: camera_info -> the stereo model, rectification, sync, readings at image time.

The ROS-free core of the tracker node's camera input (the node turns messages into these types):

- :class:`CameraInfoData`: one ``sensor_msgs/CameraInfo`` as arrays (K (3, 3) raw intrinsics,
  D distortion, R (3, 3) rectification rotation, P (3, 4) rectified projection).
- :func:`stereo_model`: the rectified pair the tracker projects with, from the two P matrices
  (``fx, fy, cx, cy`` of the left P, baseline ``-P_right[0, 3] / fx``), checked for a consistent
  horizontal zero-disparity pair (same size, same fx, fy, cx, cy, positive plausible baseline):
  :class:`CameraInfoError` names the eye, the field and the bad value.
- :class:`Rectifier`: raw (distorted) images -> rectified ones with OpenCV's
  ``initUndistortRectifyMap`` / ``remap`` from K, D, R, P; maps built once per camera_info.
- :class:`StereoSync`: approximate left/right pairing within a slop, the newest pair wins.
- :class:`ReadingHistory`: joint readings interpolated at an image stamp minus the video latency.

Frames: the camera frame is the LEFT rectified optical frame (x right, y down, z forward), as in
:mod:`rcm_control.camera`; the right eye is at ``[baseline, 0, 0]``. Like ``camera.py`` this module
uses OpenCV (rectification, Bayer conversion).
"""

from __future__ import annotations

import collections
import math
from dataclasses import dataclass
from typing import Any, Generic, TypeVar

import cv2
import numpy as np
import numpy.typing as npt

from rcm_control.camera import CameraConfig, StereoCamera
from rcm_control.config import from_mapping, param
from rcm_control.exceptions import ConfigError, InputError, OutOfOrderError, StaleInputError

FloatArray = npt.NDArray[np.float64]
Image8 = npt.NDArray[np.uint8]
T = TypeVar("T")

EYES = ("left", "right")
#: The last row of a projection matrix must be [0 0 1 0] to within this [-].
P_ROW_TOLERANCE = 1e-9
#: Decimals of the camera_info values compared to decide whether the maps must be rebuilt.
KEY_DECIMALS = 9
#: Distortion models OpenCV can undo: camera_info name -> OpenCV family.
DISTORTION_MODELS = {
    "plumb_bob": "pinhole",
    "rational_polynomial": "pinhole",
    "equidistant": "fisheye",
}
#: ROS Bayer encodings -> OpenCV conversion codes (the cv_bridge mapping; OpenCV names the
#: pattern by the second row).
BAYER_CODES = {
    "bayer_rggb8": cv2.COLOR_BayerBG2BGR,
    "bayer_bggr8": cv2.COLOR_BayerRG2BGR,
    "bayer_gbrg8": cv2.COLOR_BayerGR2BGR,
    "bayer_grbg8": cv2.COLOR_BayerGB2BGR,
}


class CameraInfoError(InputError):
    """A camera_info is malformed or the two eyes do not form a usable rectified pair.

    Attributes:
        eye: "left", "right" or "stereo".
        field: the camera_info field (``P[0,3]``, ``width``, ...).
        value: the bad value.
        reason: what is wrong with it.
    """

    def __init__(self, eye: str, field: str, value: Any, reason: str) -> None:
        self.eye, self.field, self.value, self.reason = eye, field, value, reason
        super().__init__(f"{eye} camera_info {field} = {value!r}: {reason}")


@dataclass(frozen=True)
class StereoChecks:
    """Consistency limits of a stereo pair's camera_info (tracker_node.yaml, rig_check.yaml)."""

    stereo_tolerance_px: float = param(
        "left and right fx, fy, cx, cy must agree within this [px]", 0.0, 100.0
    )
    min_baseline_m: float = param("smallest plausible stereo baseline [m]", 0.0, 1.0)
    max_baseline_m: float = param("largest plausible stereo baseline [m]", 0.0, 1.0)

    def __post_init__(self) -> None:
        if self.min_baseline_m >= self.max_baseline_m:
            raise ConfigError("min_baseline_m", self.min_baseline_m, "must be < max_baseline_m")

    @classmethod
    def pick_from(cls, data: dict[str, Any], where: str) -> StereoChecks:
        """The three fields picked from a node's parameters."""
        names = ("stereo_tolerance_px", "min_baseline_m", "max_baseline_m")
        return from_mapping(cls, {k: data[k] for k in names if k in data}, where)  # type: ignore[no-any-return]


@dataclass(frozen=True)
class CameraInfoData:
    """One camera_info as arrays.

    Attributes:
        width, height: image size [px].
        K: (3, 3) raw intrinsics [px]. D: (n,) distortion coefficients.
        R: (3, 3) rectification rotation. P: (3, 4) rectified projection [px].
        distortion_model: "plumb_bob", "rational_polynomial", "equidistant" (or "" when D = 0).
        frame_id: optical frame of the images.
        eye: "left" or "right".
    """

    width: int
    height: int
    K: FloatArray
    D: FloatArray
    R: FloatArray
    P: FloatArray
    distortion_model: str
    frame_id: str
    eye: str

    @classmethod
    def from_fields(
        cls,
        eye: str,
        width: int,
        height: int,
        k: Any,
        d: Any,
        r: Any,
        p: Any,
        distortion_model: str,
        frame_id: str,
    ) -> CameraInfoData:
        """Validate the raw fields of a camera_info (flat k (9,), r (9,), p (12,)).

        Raises:
            CameraInfoError: zero size, wrong lengths, non-finite values, or a P with fx <= 0.
        """
        if int(width) <= 0 or int(height) <= 0:
            raise CameraInfoError(eye, "width x height", f"{width}x{height}", "empty image size")
        arrays = {}
        for name, value, n in (("K", k, 9), ("R", r, 9), ("P", p, 12)):
            a = np.asarray(value, dtype=np.float64).reshape(-1)
            if a.size != n:
                raise CameraInfoError(eye, name, a.tolist(), f"must have {n} entries")
            if not np.all(np.isfinite(a)):
                raise CameraInfoError(eye, name, a.tolist(), "not finite")
            arrays[name] = a
        D = np.asarray(d, dtype=np.float64).reshape(-1)
        if not np.all(np.isfinite(D)):
            raise CameraInfoError(eye, "D", D.tolist(), "not finite")
        P = arrays["P"].reshape(3, 4)
        if P[0, 0] <= 0.0 or P[1, 1] <= 0.0:
            raise CameraInfoError(
                eye, "P", P.tolist(), "fx = P[0,0] and fy = P[1,1] must be > 0 (uncalibrated?)"
            )
        return cls(
            int(width),
            int(height),
            arrays["K"].reshape(3, 3),
            D,
            arrays["R"].reshape(3, 3),
            P,
            str(distortion_model),
            str(frame_id),
            eye,
        )

    def key(self) -> tuple[Any, ...]:
        """A hashable identity of the calibration (maps are rebuilt when it changes)."""
        return (
            self.width,
            self.height,
            self.distortion_model,
            *(
                tuple(np.round(a, KEY_DECIMALS).reshape(-1))
                for a in (self.K, self.D, self.R, self.P)
            ),
        )

    @property
    def distorted(self) -> bool:
        """Whether the raw image differs from the rectified one (D != 0, R != I or K != P)."""
        return bool(
            np.any(self.D != 0.0)
            or not np.allclose(self.R, np.eye(3))
            or not np.allclose(self.K, self.P[:, :3])
        )


def stereo_model(
    left: CameraInfoData, right: CameraInfoData, checks: StereoChecks
) -> StereoCamera:
    """The rectified pair from the two P matrices (ROS convention, right ``P[0,3] = -fx * B``).

    Args:
        left: the left camera_info.
        right: the right camera_info.
        checks: tolerances and the plausible baseline range.

    Returns:
        the tracker's :class:`~rcm_control.camera.StereoCamera` (frame ids from the headers).

    Raises:
        CameraInfoError: naming the eye, field and value of the first inconsistency.
    """
    if (left.width, left.height) != (right.width, right.height):
        raise CameraInfoError(
            "right", "width x height", f"{right.width}x{right.height}",
            f"differs from the left {left.width}x{left.height}",
        )  # fmt: skip
    tol = checks.stereo_tolerance_px
    for info in (left, right):
        P = info.P
        if abs(P[0, 1]) > tol:
            raise CameraInfoError(info.eye, "P[0,1]", float(P[0, 1]), "skew must be 0")
        if np.abs(P[2] - [0.0, 0.0, 1.0, 0.0]).max() > P_ROW_TOLERANCE:
            raise CameraInfoError(info.eye, "P[2,:]", P[2].tolist(), "must be [0 0 1 0]")
        if abs(P[1, 3]) > tol:
            raise CameraInfoError(
                info.eye, "P[1,3]", float(P[1, 3]), "must be 0 (horizontal stereo only)"
            )
    if abs(left.P[0, 3]) > tol:
        raise CameraInfoError(
            "left", "P[0,3]", float(left.P[0, 3]), "must be 0: the left eye is the reference"
        )
    for field, (i, j) in (("fx", (0, 0)), ("fy", (1, 1)), ("cx", (0, 2)), ("cy", (1, 2))):
        lv, rv = float(left.P[i, j]), float(right.P[i, j])
        if abs(lv - rv) > tol:
            raise CameraInfoError(
                "right", f"P[{i},{j}] ({field})", rv,
                f"differs from the left {lv} by more than {tol} px (not one rectified pair; "
                "zero-disparity rectification is required)",
            )  # fmt: skip
    fx = float(left.P[0, 0])
    baseline = -float(right.P[0, 3]) / fx
    if baseline <= 0.0:
        raise CameraInfoError(
            "right", "P[0,3]", float(right.P[0, 3]),
            f"gives baseline {baseline:.6g} m <= 0: must be -fx * baseline < 0 "
            "(left and right swapped?)",
        )  # fmt: skip
    if not checks.min_baseline_m <= baseline <= checks.max_baseline_m:
        raise CameraInfoError(
            "right", "P[0,3]", float(right.P[0, 3]),
            f"gives baseline {baseline:.6g} m outside [{checks.min_baseline_m}, "
            f"{checks.max_baseline_m}] m (P[0,3] must be in pixels times metres)",
        )  # fmt: skip
    values = {
        "width": left.width,
        "height": left.height,
        "fx": fx,
        "fy": float(left.P[1, 1]),
        "cx": float(left.P[0, 2]),
        "cy": float(left.P[1, 2]),
        "baseline": baseline,
        "left_frame_id": left.frame_id,
        "right_frame_id": right.frame_id,
    }
    try:
        cfg = from_mapping(CameraConfig, values, "camera_info")
    except ConfigError as err:
        raise CameraInfoError("stereo", err.key, err.value, err.reason) from err
    return StereoCamera(cfg)


def describe(cam: StereoCamera) -> str:
    """One log line of a stereo model."""
    return (
        f"{cam.width}x{cam.height} px, fx {cam.fx:.2f} fy {cam.fy:.2f} cx {cam.cx:.2f} "
        f"cy {cam.cy:.2f} px, baseline {cam.baseline * 1e3:.3f} mm, frames "
        f"{cam.frame_id('left')!r}/{cam.frame_id('right')!r}"
    )


class Rectifier:
    """Raw (distorted) images of one eye -> rectified images matching its P.

    The maps are built by ``cv2.initUndistortRectifyMap`` (``cv2.fisheye`` for "equidistant")
    once per calibration (:meth:`CameraInfoData.key`) and applied with ``cv2.remap``.
    """

    def __init__(self, eye: str) -> None:
        self.eye = eye
        self._key: tuple[Any, ...] | None = None
        self._maps: tuple[Any, Any] | None = None
        self.builds = 0  # how many times the maps were built (tests, diagnostics)

    def _build(self, info: CameraInfoData) -> None:
        model = info.distortion_model or "plumb_bob"
        family = DISTORTION_MODELS.get(model)
        if family is None and np.any(info.D != 0.0):
            raise CameraInfoError(
                self.eye,
                "distortion_model",
                model,
                f"cannot rectify; known {sorted(DISTORTION_MODELS)}",
            )
        size = (info.width, info.height)
        newK = info.P[:, :3]
        if family == "fisheye":
            if info.D.size != 4:
                raise CameraInfoError(
                    self.eye, "D", info.D.tolist(), "equidistant needs 4 entries"
                )
            m1, m2 = cv2.fisheye.initUndistortRectifyMap(
                info.K, info.D, info.R, newK, size, cv2.CV_16SC2
            )
        else:
            m1, m2 = cv2.initUndistortRectifyMap(info.K, info.D, info.R, newK, size, cv2.CV_16SC2)
        self._maps, self._key = (m1, m2), info.key()
        self.builds += 1

    def rectify(self, img: Image8, info: CameraInfoData) -> Image8:
        """The rectified (H, W, 3) image of a raw one of ``info``'s size.

        Raises:
            CameraInfoError: an unknown distortion model. InputError: the image size differs.
        """
        if img.shape[:2] != (info.height, info.width):
            raise InputError(
                f"{self.eye} image {img.shape[1]}x{img.shape[0]} != camera_info "
                f"{info.width}x{info.height}"
            )
        if self._key != info.key():
            self._build(info)
        assert self._maps is not None
        return cv2.remap(img, self._maps[0], self._maps[1], cv2.INTER_LINEAR)


def debayer(encoding: str, raw: Image8) -> Image8:
    """(H, W) Bayer mosaic of a ROS ``bayer_*8`` encoding -> (H, W, 3) BGR.

    Raises:
        InputError: not a known Bayer encoding.
    """
    code = BAYER_CODES.get(encoding)
    if code is None:
        raise InputError(f"unsupported Bayer encoding {encoding!r} (known {sorted(BAYER_CODES)})")
    return np.asarray(cv2.cvtColor(raw, code), dtype=np.uint8)


def default_slop_s(sync_slop_s: float, nominal_frame_rate_hz: float) -> float:
    """The configured slop, or half a nominal frame period when it is 0 [s]."""
    return sync_slop_s if sync_slop_s > 0.0 else 0.5 / nominal_frame_rate_hz


class StereoSync(Generic[T]):
    """Approximate left/right pairing: stamps within ``slop_s`` form a pair; the newest pair wins.

    Each eye keeps its last ``buffer`` images. On each arrival the closest partner in the other
    eye within the slop makes the pair; everything up to that pair is then dropped, so an older
    pair can never follow a newer one. The pair's stamp is the left image's.
    """

    def __init__(self, slop_s: float, buffer: int) -> None:
        if not slop_s > 0.0 or not math.isfinite(slop_s):
            raise ConfigError("sync_slop_s", slop_s, "must be > 0")
        self.slop_s = slop_s
        self._buf: dict[str, collections.deque[tuple[float, T]]] = {
            e: collections.deque(maxlen=buffer) for e in EYES
        }
        self._last: dict[str, float | None] = dict.fromkeys(EYES)
        self.last_pair_s: float | None = None
        self.last_skew_s = math.nan  # right stamp - left stamp of the last pair [s]

    def add(self, eye: str, t: float, item: T) -> tuple[float, T, T] | None:
        """Add an image; ``(t_left, left, right)`` when it completes a pair.

        Raises:
            OutOfOrderError: the stamp is older than this eye's previous one, or than the last pair.
        """
        last = self._last[eye]
        if last is not None and t < last:
            raise OutOfOrderError(f"{eye} image", t, last)
        if self.last_pair_s is not None and t < self.last_pair_s - self.slop_s:
            raise OutOfOrderError(f"{eye} image", t, self.last_pair_s)
        self._last[eye] = t
        other = "right" if eye == "left" else "left"
        cands = [(abs(tt - t), tt, m) for tt, m in self._buf[other] if abs(tt - t) <= self.slop_s]
        if not cands:
            self._buf[eye].append((t, item))
            return None
        _, t_other, match = min(cands, key=lambda c: c[0])
        t_l, t_r = (t, t_other) if eye == "left" else (t_other, t)
        left, right = (item, match) if eye == "left" else (match, item)
        for e in EYES:
            self._buf[e].clear()  # this pair is the newest: older partners can never pair
        self.last_pair_s, self.last_skew_s = t_l, t_r - t_l
        return t_l, left, right


class ReadingHistory:
    """Time-stamped readings (joint states, jaw) interpolated at a query time.

    Args:
        name: the input's name for errors ("measured_js").
        size: readings kept.
        max_gap_s: the two readings around a query time must be at most this far apart, and a
            query before the oldest reading at most this far from it [s].
    """

    def __init__(self, name: str, size: int, max_gap_s: float) -> None:
        self.name, self.max_gap_s = name, max_gap_s
        self._t: collections.deque[float] = collections.deque(maxlen=size)
        self._q: collections.deque[FloatArray] = collections.deque(maxlen=size)

    @property
    def newest_s(self) -> float | None:
        """Stamp of the newest reading (None before the first)."""
        return self._t[-1] if self._t else None

    def add(self, t: float, q: Any) -> None:
        """Record a reading; an equal stamp replaces the previous reading.

        Raises:
            OutOfOrderError: ``t`` older than the newest reading.
        """
        q = np.asarray(q, dtype=np.float64).reshape(-1).copy()
        if self._t and t < self._t[-1]:
            raise OutOfOrderError(self.name, t, self._t[-1])
        if self._t and t == self._t[-1]:
            self._q[-1] = q
            return
        self._t.append(t)
        self._q.append(q)

    def at(self, t: float) -> FloatArray:
        """The reading at ``t``, linear between the two nearest readings around it.

        Raises:
            StaleInputError: no reading yet, ``t`` after the newest or before the oldest by more
                than ``max_gap_s``, or the readings around ``t`` more than ``max_gap_s`` apart.
        """
        if not self._t:
            raise StaleInputError(f"{self.name} (none received)", math.inf, self.max_gap_s)
        ts = np.fromiter(self._t, dtype=np.float64, count=len(self._t))
        if t >= ts[-1]:
            if t - ts[-1] > self.max_gap_s:
                raise StaleInputError(f"{self.name} at the image time", t - ts[-1], self.max_gap_s)
            return self._q[-1].copy()
        if t <= ts[0]:
            if ts[0] - t > self.max_gap_s:
                raise StaleInputError(
                    f"{self.name}: image older than the oldest buffered reading", ts[0] - t,
                    self.max_gap_s,
                )  # fmt: skip
            return self._q[0].copy()
        i = int(np.searchsorted(ts, t, side="right"))  # ts[i-1] <= t < ts[i]
        t0, t1 = ts[i - 1], ts[i]
        if t1 - t0 > self.max_gap_s:
            raise StaleInputError(
                f"{self.name}: gap around the image time", t1 - t0, self.max_gap_s
            )
        s = (t - t0) / (t1 - t0)
        return (1.0 - s) * self._q[i - 1] + s * self._q[i]
