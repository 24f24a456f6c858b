"""Typed errors of rcm_control. Every error carries the offending value as attributes."""

from __future__ import annotations

from typing import Any


class RcmError(Exception):
    """Root of every error raised by rcm_control."""


class ConfigError(RcmError):
    """A configuration value is missing, of the wrong type or out of range.

    Attributes:
        key: dotted name of the value (e.g. ``controller.gain``).
        value: the offending value (``None`` when missing).
        reason: what is wrong with it.
    """

    def __init__(self, key: str, value: Any, reason: str) -> None:
        self.key, self.value, self.reason = key, value, reason
        super().__init__(f"config value {key}={value!r}: {reason}")


class InputError(RcmError):
    """A run-time input (array, message, frame) is malformed."""


class ShapeError(InputError):
    """An array has the wrong shape."""

    def __init__(self, name: str, expected: tuple[int, ...], got: tuple[int, ...]) -> None:
        self.name, self.expected, self.got = name, expected, got
        super().__init__(f"{name}: expected shape {expected} but got {got}")


class NonFiniteError(InputError):
    """An array holds NaN or infinity."""

    def __init__(self, name: str, value: Any) -> None:
        self.name, self.value = name, value
        super().__init__(f"{name} is not finite: {value!r}")


class JointNameError(InputError):
    """Joint names do not match the kinematic model."""

    def __init__(self, names: list[str], expected: list[str], reason: str) -> None:
        self.names, self.expected = list(names), list(expected)
        super().__init__(f"joint names {self.names}: {reason} (model joints {self.expected})")


class FrameError(InputError):
    """A pose or goal is expressed in a frame this component does not know."""

    def __init__(self, frame: str, known: list[str]) -> None:
        self.frame, self.known = frame, list(known)
        super().__init__(f"unknown frame {frame!r}; known frames: {self.known}")


class JointLimitError(InputError):
    """A joint value lies outside its limits."""

    def __init__(self, joint: str, value: float, lower: float, upper: float) -> None:
        self.joint, self.value, self.lower, self.upper = joint, value, lower, upper
        super().__init__(f"joint {joint} = {value:.6g} outside limits [{lower:.6g}, {upper:.6g}]")


class StaleInputError(InputError):
    """An input is older than its timeout, or its stamp goes backwards."""

    def __init__(self, name: str, age_s: float, timeout_s: float) -> None:
        self.name, self.age_s, self.timeout_s = name, age_s, timeout_s
        super().__init__(f"{name} is stale: age {age_s:.4g} s, timeout {timeout_s:.4g} s")


class OutOfOrderError(InputError):
    """A message stamp is older than the last accepted one on the same input."""

    def __init__(self, name: str, stamp_s: float, last_s: float) -> None:
        self.name, self.stamp_s, self.last_s = name, stamp_s, last_s
        super().__init__(f"{name}: stamp {stamp_s:.6f} s is before the last one {last_s:.6f} s")


class ImplausibleInputError(InputError):
    """An input changed faster than the physics allows (a reading jump, a wild estimate)."""

    def __init__(self, name: str, change: float, allowed: float, unit: str, detail: str) -> None:
        self.name, self.change, self.allowed = name, change, allowed
        super().__init__(
            f"{name}: {detail} changed by {change:.4g} {unit} in one message, "
            f"at most {allowed:.4g} {unit} is plausible"
        )


class WorkspaceError(InputError):
    """A goal lies outside the arm's reachable workspace."""

    def __init__(self, what: str, value: object, reason: str) -> None:
        self.what, self.value = what, value
        super().__init__(f"{what} {value!r} outside the workspace: {reason}")


class ImageError(InputError):
    """An image is empty, of the wrong size, or not 8-bit BGR.

    Attributes:
        name: which image.
        reason: what is wrong with it.
    """

    def __init__(self, name: str, reason: str) -> None:
        self.name, self.reason = name, reason
        super().__init__(f"{name}: {reason}")


class TrackingError(RcmError):
    """The tracker cannot produce an estimate."""


class BagError(InputError):
    """A ROS 2 bag cannot be written or read as asked.

    Attributes:
        path: the bag directory or storage file concerned.
    """

    def __init__(self, path: str, reason: str) -> None:
        self.path, self.reason = str(path), reason
        super().__init__(f"bag {self.path}: {reason}")


class BagNotFoundError(BagError):
    """The bag path does not exist, or holds no storage file."""

    def __init__(self, path: str, reason: str = "does not exist") -> None:
        super().__init__(path, reason)


class BagTruncatedError(BagError):
    """A storage file ends without its MCAP footer (a crash while recording), or mid-record.

    Attributes:
        recovered: number of messages that could still be read from the file.
    """

    def __init__(self, path: str, recovered: int, detail: str) -> None:
        self.recovered, self.detail = recovered, detail
        super().__init__(
            path,
            f"truncated file ({detail}); {recovered} messages recoverable "
            "(read with strict=False, or run `rcm-bag repair`)",
        )


class BagTopicError(BagError):
    """Requested topics are not in the bag.

    Attributes:
        missing: the requested topics that the bag lacks.
        available: the topics the bag holds.
    """

    def __init__(self, path: str, missing: list[str], available: list[str]) -> None:
        self.missing, self.available = sorted(missing), sorted(available)
        super().__init__(path, f"missing topics {self.missing}; bag has {self.available}")


class BagMessageTypeError(BagError):
    """A message type is neither known to the type store nor defined inside the bag."""

    def __init__(self, path: str, topic: str, msgtype: str, reason: str) -> None:
        self.topic, self.msgtype = topic, msgtype
        super().__init__(path, f"topic {topic!r} has message type {msgtype!r}: {reason}")


class ImageEncodingError(BagError):
    """An image message has an unsupported encoding or a size that does not match it."""

    def __init__(self, path: str, topic: str, encoding: str, reason: str) -> None:
        self.topic, self.encoding = topic, encoding
        super().__init__(path, f"image on {topic!r} with encoding {encoding!r}: {reason}")
