"""Position command rate limiter: a goal step becomes a ramp at each joint's velocity limit.

The dVRK console does not interpolate position commands such as ``jaw/servo_jp``: a step in the
goal reaches the PID at once and can trip its tracking-error fault. :class:`RateLimiter` moves its
output towards the goal by at most ``max_rate * dt`` per element, ``dt`` from explicit time stamps,
and never emits a non-finite value: a non-finite goal or time is refused with a typed error and the
last safe output is held.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import numpy.typing as npt

from rcm_control.exceptions import ConfigError, NonFiniteError, OutOfOrderError, ShapeError
from rcm_control.kinematics import PsmKinematics

FloatArray = npt.NDArray[np.float64]


class RateLimiter:
    """Rate-limits an (n,) position command; start it with :meth:`reset` from the reading.

    Args:
        max_rate: (n,) per-element limit [rad/s, m/s], finite and > 0.
        name: what is limited (in error messages).
    """

    def __init__(self, max_rate: Any, name: str) -> None:
        rate = np.atleast_1d(np.asarray(max_rate, dtype=np.float64))
        if rate.ndim != 1 or not np.all(np.isfinite(rate)) or np.any(rate <= 0.0):
            raise ConfigError(f"{name}.max_rate", rate.tolist(), "must be finite and > 0")
        self.max_rate, self.name = rate, name
        self.value: FloatArray | None = None
        self.t_s: float | None = None

    @classmethod
    def for_jaw(cls, kin: PsmKinematics) -> RateLimiter:
        """The jaw at its velocity limit (``jaw.max_velocity`` of the tool YAML).

        Raises:
            ConfigError: the tool has no jaw.
        """
        if kin.jaw is None:
            raise ConfigError(f"{kin.name}.jaw", None, "the tool has no jaw to rate-limit")
        return cls([kin.jaw.max_velocity], "jaw")

    @classmethod
    def for_joints(cls, kin: PsmKinematics) -> RateLimiter:
        """The arm and tool joints at their velocity limits (``max_velocity`` of the YAML files)."""
        return cls(kin.max_velocity, "joints")

    def _check(self, x: Any, what: str) -> FloatArray:
        v = np.atleast_1d(np.asarray(x, dtype=np.float64))
        if v.shape != self.max_rate.shape:
            raise ShapeError(f"{self.name}.{what}", self.max_rate.shape, v.shape)
        if not np.all(np.isfinite(v)):
            raise NonFiniteError(f"{self.name}.{what}", v.tolist())
        return v

    @staticmethod
    def _check_time(t_s: float, name: str) -> float:
        t = float(t_s)
        if not math.isfinite(t):
            raise NonFiniteError(f"{name}.t_s", t)
        return t

    def reset(self, value: Any, t_s: float) -> None:
        """Start (or restart) from ``value`` at time ``t_s`` [s], e.g. the measured position.

        Raises:
            ShapeError, NonFiniteError: a bad value or time (the state is unchanged).
        """
        v, t = self._check(value, "reset"), self._check_time(t_s, self.name)
        self.value, self.t_s = v, t

    def update(self, goal: Any, t_s: float, max_dt_s: float | None = None) -> FloatArray:
        """The output at ``t_s``: towards ``goal`` by at most ``max_rate * (t_s - last t)``.

        ``max_dt_s`` caps the time step: after a pause (a late tick, commands held elsewhere) the
        output moves at most ``max_rate * max_dt_s`` instead of jumping by the whole pause.

        Raises:
            RuntimeError: before the first :meth:`reset`.
            ShapeError, NonFiniteError: a bad goal or time; the last output is held.
            OutOfOrderError: ``t_s`` before the last time; the last output is held.
        """
        if self.value is None or self.t_s is None:
            raise RuntimeError(f"{self.name}: rate limiter used before reset()")
        g, t = self._check(goal, "goal"), self._check_time(t_s, self.name)
        if t < self.t_s:
            raise OutOfOrderError(f"{self.name}.t_s", t, self.t_s)
        dt = t - self.t_s if max_dt_s is None else min(t - self.t_s, max_dt_s)
        step = self.max_rate * dt
        self.value = self.value + np.clip(g - self.value, -step, step)
        self.t_s = t
        return self.value.copy()
