"""Corrupted payloads for the fault relay (ROS-free): bad images and bad joint readings.

The relay node applies :func:`corrupt_image` to the pixel array of a sensor_msgs/Image and
:func:`corrupt_joints` to the names and positions of a sensor_msgs/JointState while a fault with
``corrupt`` set is active.
"""

from __future__ import annotations

import enum

import cv2
import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]
Image = npt.NDArray[np.uint8]


class Corruption(enum.Enum):
    """What a corrupting fault does to each message."""

    NONE = "none"
    BLACK = "black"  #: image: every pixel 0 (a covered lens, a lost video signal)
    SATURATED = "saturated"  #: image: every pixel 255 (light at full power on a close tissue)
    BLUR = "blur"  #: image: box blur of ``size`` pixels (smoke, motion, defocus)
    NAN = "nan"  #: joints: NaN in the reading of joint ``index``
    JUMP = "jump"  #: joints: ``size`` [rad or m] added to the reading of joint ``index``
    WRONG_NAMES = "wrong_names"  #: joints: the names of joints ``index`` and ``index+1`` swapped
    SHORT = "short"  #: joints: the last reading missing

    @property
    def for_images(self) -> bool:
        return self in (Corruption.BLACK, Corruption.SATURATED, Corruption.BLUR)


def corrupt_image(img: Image, kind: Corruption, size: float) -> Image:
    """A corrupted copy of an (H, W[, C]) uint8 image; ``size`` is the blur kernel [px]."""
    if kind is Corruption.BLACK:
        return np.zeros_like(img)
    if kind is Corruption.SATURATED:
        return np.full_like(img, 255)
    if kind is Corruption.BLUR:
        k = max(1, round(size))
        return cv2.blur(img, (k, k))
    return img


def corrupt_joints(
    names: list[str], position: FloatArray, kind: Corruption, index: int, size: float
) -> tuple[list[str], FloatArray]:
    """Corrupted copies of a reading's names and (n,) positions [rad, m]."""
    names, q = list(names), np.array(position, dtype=np.float64)
    i = min(max(index, 0), len(q) - 1) if len(q) else 0
    if kind is Corruption.NAN and len(q):
        q[i] = np.nan
    elif kind is Corruption.JUMP and len(q):
        q[i] += size
    elif kind is Corruption.WRONG_NAMES and len(names) > i + 1:
        names[i], names[i + 1] = names[i + 1], names[i]
    elif kind is Corruption.SHORT and len(q):
        names, q = names[:-1], q[:-1]
    return names, q
