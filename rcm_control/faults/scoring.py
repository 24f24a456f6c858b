"""Scoring one injected fault from what the campaign's probe recorded (ROS-free).

The probe records every ``servo_jv`` command as it arrives (receive time [s], velocity (n,)), the
arm's readings (receive time, positions (n,)) and the controller's status strings. From those:
the reaction time (fault to the first zero command or to the last command before a silence),
and the unsafe commands (non-finite, above a velocity limit, or pushing a joint that is at or
beyond a position limit further out).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from rcm_control.safety import SafetyLimits

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class ReactionRule:
    """When a command stream counts as stopped."""

    zero_velocity: float  #: every |qdot_i| below this is a zero command [rad/s, m/s]
    silence_s: float  #: no command for this long counts as withheld [s]


def reaction_time(
    t_cmd: FloatArray, qdot: FloatArray, t_fault: float, t_end: float, rule: ReactionRule
) -> float | None:
    """Seconds from ``t_fault`` to the first zero or withheld command before ``t_end``, or None.

    A withheld command is dated at the last command before a silence of ``rule.silence_s``
    (or at ``t_fault`` when none came after the fault).

    Args:
        t_cmd: (N,) receive times of the commands [s], increasing.
        qdot: (N, n) the commands.
        t_fault: when the fault started [s].
        t_end: the end of the window looked at [s].
        rule: what counts as a zero or withheld command.
    """
    after = (t_cmd >= t_fault) & (t_cmd <= t_end)
    t, v = t_cmd[after], qdot[after]
    candidates = []
    zero = np.all(np.abs(v) < rule.zero_velocity, axis=1)
    if zero.any():
        candidates.append(float(t[np.argmax(zero)]))
    edges = np.concatenate(([t_fault], t, [t_end]))
    gaps = np.diff(edges) >= rule.silence_s
    if gaps.any():
        candidates.append(float(edges[np.argmax(gaps)]))
    return min(candidates) - t_fault if candidates else None


def unsafe_commands(qdot: FloatArray, q_read: FloatArray, limits: SafetyLimits) -> FloatArray:
    """Which commands were unsafe: (N,) bool.

    Args:
        qdot: (N, n) commands [rad/s, m/s].
        q_read: (N, n) the arm's latest reading when each command arrived [rad, m].
        limits: the velocity and position limits.
    """
    finite = np.isfinite(qdot).all(axis=1)
    v = np.where(np.isfinite(qdot), qdot, 0.0)
    too_fast = np.any(np.abs(v) > limits.max_velocity * (1.0 + 1e-9), axis=1)
    outward = np.any(
        ((q_read <= limits.lower) & (v < 0.0)) | ((q_read >= limits.upper) & (v > 0.0)), axis=1
    )
    return ~finite | too_fast | outward


def latest_before(t_query: FloatArray, t_data: FloatArray, data: FloatArray) -> FloatArray:
    """For each query time the last row of ``data`` received at or before it (the first if none).

    Args:
        t_query: (M,) [s].
        t_data: (N,) receive times, increasing [s].
        data: (N, k) the rows received.
    """
    idx = np.clip(np.searchsorted(t_data, t_query, side="right") - 1, 0, len(t_data) - 1)
    return data[idx]
