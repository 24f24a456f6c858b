"""Compressed images in bags: ``sensor_msgs/CompressedImage`` (JPEG/PNG) <-> BGR arrays.

The bag-side image helpers that need OpenCV live here (the dependency rule lets only this
module, ``camera.py`` and the ``tracking`` detectors/renderer import ``cv2``). Conventions are
those of ``image_transport``'s ``compressed`` plugin: the topic is ``<image topic>/compressed``
and ``format`` reads ``"<encoding>; jpeg compressed <encoding>"`` (a bare ``"jpeg"`` or
``"png"`` is accepted as well).
"""

from __future__ import annotations

from typing import Any

import cv2
import numpy as np
import numpy.typing as npt

from rcm_control.exceptions import ConfigError, ImageEncodingError

COMPRESSED_IMAGE_MSGTYPE = "sensor_msgs/msg/CompressedImage"
#: Suffix of a compressed image topic (image_transport).
COMPRESSED_SUFFIX = "/compressed"
#: Codecs understood by :func:`decode_compressed`.
CODECS = ("jpeg", "png")
#: Valid JPEG quality range of OpenCV's encoder [-].
JPEG_QUALITY_RANGE = (1, 100)

Image8 = npt.NDArray[np.uint8]


def compressed_topic(image_topic: str) -> str:
    """``/endoscope/left/image_raw`` -> ``/endoscope/left/image_raw/compressed``."""
    return image_topic.rstrip("/") + COMPRESSED_SUFFIX


#: Image names of a stereo rig's eye namespace, newest convention first: the rectified images
#: (image_proc, what the mock publishes) and the camera driver's raw ones (older recordings).
STEREO_IMAGE_NAMES = ("image_rect_color", "image_raw")


def image_topic_candidates(image_topic: str) -> list[str]:
    """Where a bag may hold an eye's images, in order of preference.

    The topic, its ``/compressed``, then the same for the other :data:`STEREO_IMAGE_NAMES` of its
    namespace: ``/endoscope/left/image_rect_color`` -> ``.../image_rect_color``,
    ``.../image_rect_color/compressed``, ``.../image_raw``, ``.../image_raw/compressed``.
    """
    topic = image_topic.rstrip("/")
    ns, _, name = topic.rpartition("/")
    names = [name] + [n for n in STEREO_IMAGE_NAMES if n != name and name in STEREO_IMAGE_NAMES]
    return [t for n in names for t in (f"{ns}/{n}", compressed_topic(f"{ns}/{n}"))]


def jpeg_format(encoding: str = "bgr8") -> str:
    """The ``format`` string image_transport writes for a JPEG of an ``encoding`` image."""
    return f"{encoding}; jpeg compressed {encoding}"


def _codec(fmt: str) -> str | None:
    """The codec named in a ``format`` string (None if none of :data:`CODECS`)."""
    words = fmt.replace(";", " ").lower().split()
    return next((c for c in CODECS if c in words or (c == "jpeg" and "jpg" in words)), None)


def encode_jpeg(img: Any, quality: int) -> bytes:
    """(H, W, 3) BGR uint8 -> JPEG bytes.

    Raises:
        ConfigError: quality outside :data:`JPEG_QUALITY_RANGE`.
        ImageEncodingError: not an (H, W, 3) uint8 array, or the encoder failed.
    """
    lo, hi = JPEG_QUALITY_RANGE
    if isinstance(quality, bool) or not isinstance(quality, int) or not lo <= quality <= hi:
        raise ConfigError("jpeg_quality", quality, f"must be an int in [{lo}, {hi}]")
    a = np.asarray(img)
    if a.dtype != np.uint8 or a.ndim != 3 or a.shape[2] != 3:
        raise ImageEncodingError("", "", "bgr8", f"expected (H, W, 3) uint8, got {a.shape}")
    ok, buf = cv2.imencode(".jpg", np.ascontiguousarray(a), [cv2.IMWRITE_JPEG_QUALITY, quality])
    if not ok:
        raise ImageEncodingError("", "", "bgr8", "OpenCV could not encode the JPEG")
    return bytes(buf.reshape(-1))


def decode_compressed(msg: Any, topic: str = "", path: str = "") -> Image8:
    """``sensor_msgs/CompressedImage`` (rosbags or rclpy message) -> (H, W, 3) BGR uint8.

    Colour images are returned as BGR whatever the recorded encoding said (OpenCV decodes to
    BGR); grey images are expanded to three channels.

    Raises:
        ImageEncodingError: unknown format, empty or undecodable data.
    """
    fmt = str(msg.format)
    if _codec(fmt) is None:
        raise ImageEncodingError(path, topic, fmt, f"compressed format must name one of {CODECS}")
    data = np.frombuffer(bytes(msg.data), dtype=np.uint8)
    if data.size == 0:
        raise ImageEncodingError(path, topic, fmt, "no compressed data")
    img = cv2.imdecode(data, cv2.IMREAD_COLOR)
    if img is None or img.ndim != 3 or img.shape[2] != 3:
        raise ImageEncodingError(path, topic, fmt, f"{data.size} bytes do not decode as an image")
    return img
