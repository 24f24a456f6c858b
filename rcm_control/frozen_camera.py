"""A camera that keeps sending the same image while the arm moves (a frozen grabber).

A stalled capture card or video pipeline can repeat its last frame with new stamps. The tracker
would fit the old image to the new joint readings and push the lumped error to absorb the arm's
motion. :class:`FrozenCameraDetector` keeps a small grey thumbnail of each eye's last image and
the joint readings when it last changed; when an eye's thumbnail stays unchanged while the
readings move by more than ``min_motion``, that eye is frozen until its image changes again.
Sensor noise changes every pixel of a live camera from frame to frame; the mock renders
noise-free images, so an unchanged image alone is no fault: only with motion is it one.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
import numpy.typing as npt

from rcm_control.config import param
from rcm_control.exceptions import InputError

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class FrozenCameraConfig:
    """``frozen_camera_*`` of config/tracker_node.yaml."""

    frozen_camera_thumbnail_px: int = param(
        "thumbnail side the images are compared at [px]", 4, 256
    )
    frozen_camera_tolerance: float = param(
        "largest thumbnail change [grey levels] that still counts as the same image", 0.0, 255.0
    )
    frozen_camera_min_motion: tuple[float, ...] = param(
        "joint motion [rad or m per joint] since the image last changed that makes it frozen",
        0.0,
        10.0,
    )


class FrozenCameraError(InputError):
    """An eye's image did not change while the joints moved."""

    def __init__(self, eye: str, motion: FloatArray, seconds: float) -> None:
        self.eye, self.motion, self.seconds = eye, motion, seconds
        joint = int(np.argmax(motion))
        super().__init__(
            f"{eye} camera frozen: image unchanged for {seconds:.2f} s while joint {joint} "
            f"moved {motion[joint]:.4f} (rad or m)"
        )


class FrozenCameraDetector:
    """Per eye: the last distinct thumbnail, when it came, and the readings then."""

    def __init__(self, cfg: FrozenCameraConfig, n_joints: int) -> None:
        if len(cfg.frozen_camera_min_motion) != n_joints:
            raise InputError(
                f"frozen_camera_min_motion has {len(cfg.frozen_camera_min_motion)} values "
                f"for {n_joints} joints"
            )
        self.cfg = cfg
        self.min_motion = np.asarray(cfg.frozen_camera_min_motion, dtype=float)
        self._last: dict[str, tuple[npt.NDArray[np.float32], float, FloatArray]] = {}

    def thumbnail(self, image: npt.NDArray[np.uint8]) -> npt.NDArray[np.float32]:
        """(s, s) grey thumbnail of an (h, w) or (h, w, 3) uint8 image (area average)."""
        grey = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_RGB2GRAY)
        s = self.cfg.frozen_camera_thumbnail_px
        return cv2.resize(grey, (s, s), interpolation=cv2.INTER_AREA).astype(np.float32)

    def check(self, eye: str, image: npt.NDArray[np.uint8], t: float, q: FloatArray) -> None:
        """Record ``eye``'s image at time ``t`` [s] with readings ``q`` (n,).

        Raises:
            FrozenCameraError: the image is the one of a time since which ``q`` moved more than
                ``min_motion`` on some joint.
        """
        thumb = self.thumbnail(image)
        last = self._last.get(eye)
        if last is not None and last[0].shape == thumb.shape:
            same = float(np.max(np.abs(thumb - last[0]))) <= self.cfg.frozen_camera_tolerance
            if same:
                motion = np.abs(np.asarray(q, dtype=float) - last[2])
                if np.any(motion > self.min_motion):
                    raise FrozenCameraError(eye, motion, t - last[1])
                return  # the same image, the arm still: keep the older reference
        self._last[eye] = (thumb, t, np.array(q, dtype=float))
