"""Rectified stereo pinhole camera (the synthetic dVRK endoscope) and its hand-eye calibration.

Frames: the camera frame ``c`` is the LEFT camera optical frame (z forward, x right, y down); the
right optical centre is at ``[baseline, 0, 0]`` in ``c`` with the same orientation (rectified
pair). ``T_c_b`` is the true pose of the PSM base (RCM) in ``c``; ``T_c_bminus`` the calibrated
one, ``T_c_bminus = T_c_b T_b_bminus`` with a configured error ``T_b_bminus``.
"""

from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from rcm_control.config import from_mapping, load_yaml, param
from rcm_control.exceptions import ConfigError, InputError
from rcm_control.linalg import exp3, inverse, make_transform
from rcm_control.validation import as_array, as_transform

FloatArray = npt.NDArray[np.float64]

#: Node section of ``config/camera.yaml``.
CAMERA_NODE = "rcm_endoscope"
#: Points closer than this to the image plane [m] project to NaN (behind or at the camera).
MIN_DEPTH = 1e-6


def camera_section(path: str | os.PathLike[str] = "camera") -> dict[str, Any]:
    """The ``rcm_endoscope`` parameters of ``config/camera.yaml`` (or another file)."""
    return load_yaml(path, node=CAMERA_NODE)


def pick(cls: type, data: dict[str, Any]) -> dict[str, Any]:
    """The entries of ``data`` that are fields of the dataclass ``cls``."""
    names = {f.name for f in dataclasses.fields(cls)}
    return {k: v for k, v in data.items() if k in names}


@dataclass(frozen=True)
class CameraConfig:
    """Intrinsics of the rectified pair (both eyes share K)."""

    width: int = param("[px] image width per eye", 16, 8192)
    height: int = param("[px] image height per eye", 16, 8192)
    fx: float = param("[px] focal length x", 1.0, 1e5)
    fy: float = param("[px] focal length y", 1.0, 1e5)
    cx: float = param("[px] principal point x", 0.0, 8192.0)
    cy: float = param("[px] principal point y", 0.0, 8192.0)
    baseline: float = param("[m] distance between the optical centres", 1e-4, 1.0)
    left_frame_id: str = param("frame id of the left optical frame")
    right_frame_id: str = param("frame id of the right optical frame")


@dataclass(frozen=True)
class HandEyeConfig:
    """True hand-eye as a look-at, and the calibration error."""

    eye_in_base: tuple[float, ...] = param("[m] left optical centre in the PSM base frame")
    target_in_base: tuple[float, ...] = param("[m] point on the optical axis, base frame")
    up_in_base: tuple[float, ...] = param("[-] direction towards the image top, base frame")
    hand_eye_error_translation: tuple[float, ...] = param("[m] translation of T_b_bminus")
    hand_eye_error_rotation: tuple[float, ...] = param("[rad] axis-angle of T_b_bminus")

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if len(value) != 3:
                raise ConfigError(f"{CAMERA_NODE}.{f.name}", value, "must have 3 elements")


@dataclass(frozen=True)
class MarkerGeometry:
    """The painted marker discs as the cameras see them: one source for renderer and tracker."""

    marker_radius: float = param("[m] radius of the painted discs", 1e-5, 0.01)
    marker_min_cos: float = param(
        "[-] a disc is seen when cos(normal, ray to the eye) exceeds this", 0.0, 1.0
    )

    @classmethod
    def from_config(cls, path: str | os.PathLike[str] = "camera") -> MarkerGeometry:
        """Load ``marker_radius`` and ``marker_min_cos`` from ``config/camera.yaml``.

        Raises:
            ConfigError: a missing or invalid value.
        """
        return from_mapping(cls, pick(cls, camera_section(path)), CAMERA_NODE)


class StereoCamera:
    """A rectified stereo pinhole pair.

    Attributes:
        K: (3, 3) intrinsics of both rectified eyes.
        width, height: image size [px].
        baseline: [m].
    """

    def __init__(self, cfg: CameraConfig) -> None:
        self.cfg = cfg
        self.width, self.height = cfg.width, cfg.height
        self.fx, self.fy, self.cx, self.cy = cfg.fx, cfg.fy, cfg.cx, cfg.cy
        self.baseline = cfg.baseline
        self.K = np.array([[cfg.fx, 0.0, cfg.cx], [0.0, cfg.fy, cfg.cy], [0.0, 0.0, 1.0]])
        self.K.setflags(write=False)

    @classmethod
    def from_config(cls, path: str | os.PathLike[str] = "camera") -> StereoCamera:
        """Load the intrinsics from ``config/camera.yaml`` (or another file).

        Raises:
            ConfigError: a missing or invalid value.
        """
        data = camera_section(path)
        return cls(from_mapping(CameraConfig, pick(CameraConfig, data), CAMERA_NODE))

    # ------------------------------------------------------------------ camera_info fields
    @property
    def D(self) -> FloatArray:
        """(5,) plumb-bob distortion of the rectified images (zero)."""
        return np.zeros(5)

    @property
    def R(self) -> FloatArray:
        """(3, 3) rectification rotation (identity: the images are already rectified)."""
        return np.eye(3)

    def P(self, eye: str) -> FloatArray:
        """(3, 4) projection matrix of ``eye`` ("left" or "right"), ROS CameraInfo convention.

        The right one has ``P[0, 3] = -fx * baseline``.
        """
        P = np.zeros((3, 4))
        P[:, :3] = self.K
        if eye == "right":
            P[0, 3] = -self.fx * self.baseline
        elif eye != "left":
            raise ConfigError("eye", eye, "must be 'left' or 'right'")
        return P

    def frame_id(self, eye: str) -> str:
        """Optical frame id of ``eye``."""
        return self.cfg.left_frame_id if eye == "left" else self.cfg.right_frame_id

    # ------------------------------------------------------------------ projection
    def project_eye(self, P_c: FloatArray, eye_offset: float = 0.0) -> FloatArray:
        """Pixels (..., 2) of points (..., 3) in the left frame seen by an eye at ``[eye_offset, 0, 0]``.

        Points with depth <= 0 give NaN. No validation (the batched inner loop of the tracker).
        """
        Z = P_c[..., 2]
        inv_z = 1.0 / np.where(Z > MIN_DEPTH, Z, np.nan)
        uv = np.empty((*P_c.shape[:-1], 2))
        uv[..., 0] = self.fx * (P_c[..., 0] - eye_offset) * inv_z + self.cx
        uv[..., 1] = self.fy * P_c[..., 1] * inv_z + self.cy
        return uv

    def project(self, P_c: Any) -> tuple[FloatArray, FloatArray]:
        """Project points given in the LEFT camera frame into both rectified images.

        Args:
            P_c: (N, 3) points [m] in the left optical frame.

        Returns:
            ``(uv_left, uv_right)``, each (N, 2) [px]; NaN for points at or behind the camera.

        Raises:
            ShapeError, NonFiniteError: bad input.
        """
        arr = np.asarray(P_c, dtype=np.float64)
        pts = as_array(arr, (arr.shape[0] if arr.ndim == 2 else -1, 3), "P_c")
        return self.project_eye(pts), self.project_eye(pts, self.baseline)

    def triangulate(self, uv_left: FloatArray, uv_right: FloatArray) -> FloatArray:
        """Points (N, 3) in the left frame from matched rectified pixels (N, 2) each.

        Uses the disparity ``u_l - u_r`` and the mean row; non-positive disparity gives NaN.
        """
        d = uv_left[:, 0] - uv_right[:, 0]
        Z = np.where(d > 0.0, self.fx * self.baseline / np.where(d > 0.0, d, 1.0), np.nan)
        v = 0.5 * (uv_left[:, 1] + uv_right[:, 1])
        return np.stack(
            ((uv_left[:, 0] - self.cx) * Z / self.fx, (v - self.cy) * Z / self.fy, Z), axis=1
        )

    def in_image(self, uv: FloatArray, margin: float = 0.0) -> npt.NDArray[np.bool_]:
        """Which pixels (..., 2) fall inside the image, ``margin`` [px] from its border."""
        u, v = uv[..., 0], uv[..., 1]
        return (
            (u >= margin)
            & (u <= self.width - 1 - margin)
            & (v >= margin)
            & (v <= self.height - 1 - margin)
        )


def look_at(eye: FloatArray, target: FloatArray, up: FloatArray) -> FloatArray:
    """``T_c_b`` of an optical frame at ``eye`` looking at ``target`` (both in frame b).

    z points at the target, y (down in the image) is opposite to ``up`` projected on the image
    plane, x = y cross z.

    Raises:
        ConfigError: eye == target, or ``up`` parallel to the viewing direction.
    """
    z = np.asarray(target, float) - np.asarray(eye, float)
    if np.linalg.norm(z) < MIN_DEPTH:
        raise ConfigError("target_in_base", list(target), "must differ from eye_in_base")
    z /= np.linalg.norm(z)
    y = -(np.asarray(up, float) - (np.asarray(up, float) @ z) * z)
    if np.linalg.norm(y) < MIN_DEPTH:
        raise ConfigError("up_in_base", list(up), "must not be parallel to the optical axis")
    y /= np.linalg.norm(y)
    x = np.cross(y, z)
    R_b_c = np.column_stack((x, y, z))
    return inverse(make_transform(R_b_c, np.asarray(eye, float)))


def calibrated_hand_eye(T_c_b: Any, translation_error: Any, rotation_error: Any) -> FloatArray:
    """``T_c_bminus = T_c_b [R(w) | t]``: the true hand-eye with a calibration error.

    Args:
        T_c_b: (4, 4) true hand-eye.
        translation_error: (3,) t [m], expressed in the base frame.
        rotation_error: (3,) axis-angle w [rad], in the base frame.
    """
    T = as_transform(T_c_b, "T_c_b")
    t = as_array(translation_error, (3,), "translation_error")
    w = as_array(rotation_error, (3,), "rotation_error")
    T_b_bminus = make_transform(exp3(w), t)  # rotation about b's origin, then translation t
    return T @ T_b_bminus


def load_hand_eye(path: str | os.PathLike[str] = "camera") -> tuple[FloatArray, FloatArray]:
    """``(T_c_b, T_c_bminus)``: the true and the calibrated hand-eye from ``config/camera.yaml``.

    Raises:
        ConfigError: a missing or invalid value.
    """
    cfg = from_mapping(HandEyeConfig, pick(HandEyeConfig, camera_section(path)), CAMERA_NODE)
    T_c_b = look_at(
        np.array(cfg.eye_in_base), np.array(cfg.target_in_base), np.array(cfg.up_in_base)
    )
    return T_c_b, calibrated_hand_eye(
        T_c_b, cfg.hand_eye_error_translation, cfg.hand_eye_error_rotation
    )


def check_camera_info(
    cam: StereoCamera, eye: str, width: int, height: int, P: Any, tol_px: float
) -> None:
    """Check a received camera_info's rectified projection against the configured pair.

    Only P (the rectified projection, with the baseline in the right ``P[0,3]``) is compared: K
    and D describe the raw camera and differ from P on a calibrated rig.

    Args:
        cam: the configured stereo pair.
        eye: "left" or "right".
        width: image width [px].
        height: image height [px].
        P: (12,) or (3, 4) projection matrix [px].
        tol_px: allowed difference of every P entry [px] (``P[0,3]``: [px m] scaled alike).

    Raises:
        InputError: naming the field that differs and both values.
    """
    if (int(width), int(height)) != (cam.width, cam.height):
        msg = f"{eye} camera_info size {width}x{height} != configured {cam.width}x{cam.height}"
        raise InputError(msg)
    want = cam.P(eye)
    got = np.asarray(P, dtype=np.float64).reshape(3, 4)
    if not np.all(np.abs(got - want) <= tol_px):
        raise InputError(
            f"{eye} camera_info P {got.round(3).tolist()} differs from the configured "
            f"{want.round(3).tolist()} by more than {tol_px} px"
        )
