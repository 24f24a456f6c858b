"""The one command safety stage: every joint-velocity command passes through :func:`make_safe`.

Order: (1) finiteness: any NaN/inf in the command or the readings gives a zero command;
(2) joint-limit guard: each joint's velocity is clipped so that ``q + qdot dt`` stays inside
``[lower, upper]`` (a joint already outside may only move back in); (3) velocity limits: if any
``|qdot_i|`` exceeds its limit, the *whole* vector is scaled by one factor, keeping its direction.
Scaling after the guard keeps the guard's bounds (they are intervals containing 0).
"""

from __future__ import annotations

import enum
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from rcm_control.config import load_yaml, require
from rcm_control.controllers.base import check_dt
from rcm_control.exceptions import ConfigError, ShapeError
from rcm_control.kinematics import PsmKinematics
from rcm_control.validation import require_range

FloatArray = npt.NDArray[np.float64]


class SafetyStatus(enum.IntFlag):
    """What the stage did (flags combine: ``LIMITED | SCALED``)."""

    OK = 0
    LIMITED = 1  # the joint-limit guard clipped at least one joint
    SCALED = 2  # the vector was scaled down to the velocity limits
    NON_FINITE = 4  # the command or the readings were not finite: zero command


@dataclass(frozen=True)
class SafetyLimits:
    """Per-joint velocity and position limits of the guard (model order, SI units).

    Attributes:
        max_velocity: (n,) [rad/s, m/s], > 0.
        lower, upper: (n,) position limits [rad, m].
    """

    max_velocity: FloatArray
    lower: FloatArray
    upper: FloatArray

    def __post_init__(self) -> None:
        n = np.shape(self.max_velocity)
        if n != np.shape(self.lower) or n != np.shape(self.upper) or len(n) != 1:
            raise ConfigError(
                "safety", (n, np.shape(self.lower), np.shape(self.upper)), "shapes differ"
            )
        if not np.all(np.isfinite(self.max_velocity)) or np.any(self.max_velocity <= 0.0):
            raise ConfigError("safety.max_velocity", self.max_velocity.tolist(), "must be > 0")
        if np.any(self.lower >= self.upper):
            raise ConfigError("safety.lower", self.lower.tolist(), "must be < upper")

    @classmethod
    def from_kinematics(
        cls, kin: PsmKinematics, velocity_scale: float = 1.0, min_insertion_m: float | None = None
    ) -> SafetyLimits:
        """The model's limits, velocities scaled by ``velocity_scale`` in (0, 1].

        Raises:
            ConfigError: bad scale, or ``min_insertion_m`` outside the insertion range.
        """
        scale = require_range("safety.velocity_scale", velocity_scale, 0.0, 1.0, lo_open=True)
        lower = np.array(kin.lower, dtype=np.float64)
        if min_insertion_m is not None:
            i = kin.insertion_index
            lower[i] = require_range(
                "safety.min_insertion_m", min_insertion_m, float(kin.lower[i]), float(kin.upper[i]),
                hi_open=True,
            )  # fmt: skip
        return cls(scale * np.array(kin.max_velocity), lower, np.array(kin.upper))

    @classmethod
    def from_yaml(cls, kin: PsmKinematics, name: str = "controllers") -> SafetyLimits:
        """Limits from the ``safety`` section of ``config/<name>.yaml``."""
        data = require(load_yaml(name), "safety", name)
        return cls.from_kinematics(
            kin, require(data, "velocity_scale", "safety"), data.get("min_insertion_m")
        )

    @property
    def n(self) -> int:
        """Number of joints."""
        return int(self.max_velocity.shape[0])


@dataclass(frozen=True)
class SafeCommand:
    """The command after the safety stage.

    Attributes:
        qdot: (n,) safe joint velocities.
        status: what the stage changed.
        reason: human-readable explanation ("" when OK).
    """

    qdot: FloatArray
    status: SafetyStatus
    reason: str


def make_safe_batch(
    qdot: FloatArray, q_read: FloatArray, limits: SafetyLimits, dt: float
) -> tuple[FloatArray, npt.NDArray[np.int64]]:
    """The safety stage for a batch: qdot, q_read (B, n) -> (safe qdot (B, n), status flags (B,)).

    Raises:
        ShapeError: shapes differ from (B, n).
        InputError: bad dt.
    """
    dt = check_dt(dt)
    qd = np.array(qdot, dtype=np.float64)
    q = np.asarray(q_read, dtype=np.float64)
    if qd.ndim != 2 or qd.shape[1] != limits.n:
        raise ShapeError("qdot", (-1, limits.n), qd.shape)
    if q.shape != qd.shape:
        raise ShapeError("q_read", qd.shape, q.shape)
    status = np.zeros(qd.shape[0], dtype=np.int64)
    bad = ~(np.isfinite(qd).all(axis=1) & np.isfinite(q).all(axis=1))
    qd[bad] = 0.0
    status[bad] = SafetyStatus.NON_FINITE
    good = ~bad
    lo = np.minimum(0.0, (limits.lower - q[good]) / dt)
    hi = np.maximum(0.0, (limits.upper - q[good]) / dt)
    guarded = np.clip(qd[good], lo, hi)
    limited = np.any(guarded != qd[good], axis=1)
    ratio = np.max(np.abs(guarded) / limits.max_velocity, axis=1)
    scaled = ratio > 1.0
    guarded[scaled] /= ratio[scaled, None]
    qd[good] = guarded
    status[good] |= np.where(limited, int(SafetyStatus.LIMITED), 0)
    status[good] |= np.where(scaled, int(SafetyStatus.SCALED), 0)
    return qd, status


def make_safe(qdot: Any, q_read: Any, limits: SafetyLimits, dt: float) -> SafeCommand:
    """The safety stage for one command (see the module docstring).

    Args:
        qdot: (n,) requested joint velocities [rad/s, m/s] (NaN allowed: gives a zero command).
        q_read: (n,) joint readings [rad, m].
        limits: the limits.
        dt: [s] horizon of the joint-limit guard (the control period), > 0.

    Raises:
        ShapeError: wrong lengths. InputError: bad dt.
    """
    qd = np.asarray(qdot, dtype=np.float64)
    q = np.asarray(q_read, dtype=np.float64)
    if qd.shape != (limits.n,):
        raise ShapeError("qdot", (limits.n,), qd.shape)
    if q.shape != (limits.n,):
        raise ShapeError("q_read", (limits.n,), q.shape)
    # the batch code's arithmetic on one vector (identical results, a fraction of the calls)
    dt = check_dt(dt)
    if not (np.isfinite(qd).all() and np.isfinite(q).all()):
        return SafeCommand(
            np.zeros(limits.n),
            SafetyStatus.NON_FINITE,
            f"non-finite command or readings (qdot={qd.tolist()}, q={q.tolist()})",
        )
    lo = np.minimum(0.0, (limits.lower - q) / dt)
    hi = np.maximum(0.0, (limits.upper - q) / dt)
    guarded = np.minimum(np.maximum(qd, lo), hi)
    st = SafetyStatus.OK
    reasons = []
    if (guarded != qd).any():
        st |= SafetyStatus.LIMITED
        reasons.append("joint-limit guard clipped the command")
    ratio = float((np.abs(guarded) / limits.max_velocity).max())
    if ratio > 1.0:
        guarded /= ratio
        st |= SafetyStatus.SCALED
        reasons.append("scaled the whole vector down to the velocity limits")
    return SafeCommand(guarded, st, "; ".join(reasons))
