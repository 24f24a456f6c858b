"""Plausibility of the controller's inputs: reading jumps, wild estimates, stamps from the future.

While this controller is the arm's only commander, a joint reading cannot change between two
messages by much more than the fastest velocity commanded over the last ``command_window_s``
allows over their stamp difference (the window covers the arm's lag behind its command), and
the tracker's lumped error, which follows from bounded reading errors and the configuration,
changes smoothly. A change beyond either bound is a
glitch (an encoder jump, a tracker locked on a wrong hypothesis): the input is refused with
:class:`~rcm_control.exceptions.ImplausibleInputError`, and the gate *latches*: the supervisor
holds the arm until a new goal comes (the user decides whether the new value is right). The
gate then compares with the first value after the latch, so a persistent new value does not
keep refusing every message. A stamp ahead of the local clock by more than a tolerance (a host
without clock sync) is reported by :meth:`PlausibilityGate.future_stamp`.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from rcm_control.config import param
from rcm_control.exceptions import ImplausibleInputError
from rcm_control.linalg import rotation_angle

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class PlausibilityConfig:
    """Bounds of the plausibility gate (config/controller_node.yaml)."""

    reading_speed_margin: float = param(
        "a reading may move margin x fastest recent command x stamp difference [-]", 1.0, 100.0
    )
    command_window_s: float = param("commands this recent bound a reading's change [s]", 0.0, 10.0)
    reading_slack_rad: float = param("plus this, revolute joints [rad]", 0.0, 1.0)
    reading_slack_m: float = param("plus this, the insertion [m]", 0.0, 0.1)
    estimate_jump_m: float = param("lumped-error translation change per estimate [m]", 0.0, 1.0)
    estimate_speed_m_per_s: float = param("plus this rate x stamp difference [m/s]", 0.0, 10.0)
    estimate_jump_rad: float = param("lumped-error rotation change per estimate [rad]", 0.0, 3.2)
    estimate_speed_rad_per_s: float = param("plus this rate x stamp difference [rad/s]", 0.0, 10.0)
    future_stamp_tolerance_s: float = param(
        "an input stamped this far ahead of the local clock is refused [s]", 0.0, 10.0
    )


class PlausibilityGate:
    """Checks each reading and estimate against the previous one; latches on a violation."""

    def __init__(self, cfg: PlausibilityConfig, prismatic: npt.NDArray[np.bool_]) -> None:
        """``prismatic`` (n,): which joints are in metres."""
        self.cfg = cfg
        self.slack = np.where(prismatic, cfg.reading_slack_m, cfg.reading_slack_rad)
        self._commands: deque[tuple[float, FloatArray]] = deque()
        self.prismatic = np.asarray(prismatic, dtype=bool)
        self._q: FloatArray | None = None
        self._q_stamp = 0.0
        self._T: FloatArray | None = None
        self._T_stamp = 0.0
        #: why the gate holds the arm (None: it does not)
        self.latched: str | None = None

    def on_command(self, qdot: FloatArray, t_s: float) -> None:
        """The (n,) command [rad/s, m/s] sent at ``t_s`` [s] (the supervisor's every step)."""
        self._commands.append((t_s, np.abs(qdot)))
        while self._commands and self._commands[0][0] < t_s - self.cfg.command_window_s:
            self._commands.popleft()

    def _speed(self) -> FloatArray:
        """The fastest |command| per joint over the window (zero before any)."""
        if not self._commands:
            return np.zeros_like(self.slack)
        return np.max([v for _, v in self._commands], axis=0)

    def clear(self) -> None:
        """A new goal: release the latch."""
        self.latched = None

    def _latch(self, err: ImplausibleInputError) -> None:
        self.latched = str(err)

    def check_reading(self, q: FloatArray, stamp_s: float, names: list[str]) -> None:
        """Accept (n,) readings [rad, m] stamped ``stamp_s`` [s] or refuse and latch.

        Raises:
            ImplausibleInputError: a joint moved farther than the recent commands allow.
        """
        prev, self._q, t_prev, self._q_stamp = self._q, q, self._q_stamp, stamp_s
        if prev is None:
            return
        dt = max(stamp_s - t_prev, 0.0)
        allowed = self.cfg.reading_speed_margin * self._speed() * dt + self.slack
        jump = np.abs(q - prev)
        bad = jump > allowed
        if bad.any():
            i = int(np.argmax(jump - allowed))
            unit = "m" if self.prismatic[i] else "rad"
            err = ImplausibleInputError(
                "measured_js", float(jump[i]), float(allowed[i]), unit, f"joint {names[i]}"
            )
            self._latch(err)
            raise err

    def check_estimate(self, T_bminus_bplus: FloatArray, stamp_s: float) -> None:
        """Accept a lumped error (4, 4) stamped ``stamp_s`` [s] or refuse and latch.

        Raises:
            ImplausibleInputError: its translation or rotation jumped.
        """
        prev, self._T, t_prev, self._T_stamp = self._T, T_bminus_bplus, self._T_stamp, stamp_s
        if prev is None:
            return
        c = self.cfg
        dt = max(stamp_s - t_prev, 0.0)
        dp = float(np.linalg.norm(T_bminus_bplus[:3, 3] - prev[:3, 3]))
        dr = rotation_angle(prev[:3, :3].T @ T_bminus_bplus[:3, :3])
        err = None
        if dp > c.estimate_jump_m + c.estimate_speed_m_per_s * dt:
            err = ImplausibleInputError(
                "tracker estimate", dp, c.estimate_jump_m + c.estimate_speed_m_per_s * dt, "m",
                "the lumped error's translation",
            )  # fmt: skip
        elif dr > c.estimate_jump_rad + c.estimate_speed_rad_per_s * dt:
            err = ImplausibleInputError(
                "tracker estimate", dr, c.estimate_jump_rad + c.estimate_speed_rad_per_s * dt,
                "rad", "the lumped error's rotation",
            )  # fmt: skip
        if err is not None:
            self._latch(err)
            raise err

    def future_stamp(self, name: str, stamp_s: float | None, now_s: float) -> str | None:
        """Why an input stamped ``stamp_s`` is ahead of ``now_s`` [s], or None if it is not."""
        if stamp_s is None or stamp_s - now_s <= self.cfg.future_stamp_tolerance_s:
            return None
        return (
            f"{name} stamped {stamp_s - now_s:.3f} s ahead of this host's clock "
            f"(> {self.cfg.future_stamp_tolerance_s} s): are the clocks synchronised?"
        )
