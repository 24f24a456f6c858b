"""Checks at public entry points: shapes, finiteness, ranges. Never ``assert``."""

from __future__ import annotations

from typing import Any

import numpy as np
import numpy.typing as npt

from rcm_control.exceptions import ConfigError, InputError, NonFiniteError, ShapeError

FloatArray = npt.NDArray[np.float64]

#: Tolerances of :func:`as_transform`: last row, and orthonormality of the rotation block.
_TRANSFORM_TOL = 1e-9
_ROTATION_TOL = 1e-6
_LAST_ROW = np.array([0.0, 0.0, 0.0, 1.0])
_I3 = np.eye(3)


def as_array(value: Any, shape: tuple[int, ...], name: str) -> FloatArray:
    """Return ``value`` as a finite float64 array of ``shape``.

    Args:
        value: anything numpy can turn into an array.
        shape: the required shape.
        name: the argument's name, used in the error message.

    Raises:
        ShapeError: wrong shape (or not numeric).
        NonFiniteError: NaN or infinity inside.
    """
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise ShapeError(name, shape, ()) from err
    if arr.shape != shape:
        raise ShapeError(name, shape, arr.shape)
    if not np.isfinite(arr).all():
        raise NonFiniteError(name, arr.tolist())
    return arr


def as_vector(value: Any, n: int, name: str) -> FloatArray:
    """Return ``value`` as a finite float64 vector of length ``n`` (see :func:`as_array`)."""
    return as_array(value, (n,), name)


def as_transform(value: Any, name: str) -> FloatArray:
    """Return ``value`` as a finite 4x4 homogeneous transform with an orthonormal rotation.

    Raises:
        ShapeError, NonFiniteError: as :func:`as_array`.
        InputError: the last row is not [0 0 0 1] or the rotation is not proper.
    """
    T = as_array(value, (4, 4), name)
    R = T[:3, :3]
    if np.abs(T[3] - _LAST_ROW).max() > _TRANSFORM_TOL:
        raise InputError(f"{name}: last row must be [0 0 0 1], got {T[3].tolist()}")
    if np.abs(R.T @ R - _I3).max() > _ROTATION_TOL or np.linalg.det(R) <= 0.0:
        raise InputError(f"{name}: rotation part is not a proper rotation: {R.tolist()}")
    return T


def require_range(
    key: str,
    value: Any,
    lo: float | None = None,
    hi: float | None = None,
    *,
    lo_open: bool = False,
    hi_open: bool = False,
) -> float:
    """Return ``value`` as a finite float inside ``[lo, hi]`` (open ends on request).

    Raises:
        ConfigError: missing, not a number, not finite, or out of range.
    """
    if value is None or isinstance(value, bool):
        raise ConfigError(key, value, "must be a number")
    try:
        x = float(value)
    except (TypeError, ValueError) as err:
        raise ConfigError(key, value, "must be a number") from err
    if not np.isfinite(x):
        raise ConfigError(key, value, "must be finite")
    if lo is not None and (x < lo or (lo_open and x == lo)):
        raise ConfigError(key, value, f"must be {'>' if lo_open else '>='} {lo}")
    if hi is not None and (x > hi or (hi_open and x == hi)):
        raise ConfigError(key, value, f"must be {'<' if hi_open else '<='} {hi}")
    return x
