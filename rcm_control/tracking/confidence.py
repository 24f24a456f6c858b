"""How sure the tracker is: the particle cloud's spread about the estimate, and a converged flag.

The covariance (shared_interfaces.md 2) is the weighted second moment of the particles' lumped
transforms ``E_i`` about the estimate ``T_est`` in the estimate's tangent space::

    d_i = log6(T_est^-1 E_i)          # (6,) [m, m, m, rad, rad, rad], linear first
    cov = sum_i w_i d_i d_i^T         # (6, 6), order (x, y, z, rx, ry, rz) [m^2, rad^2]

It is computed from the tracker's public inspection API only (``particles``, ``last``). The
position std is the square root of the largest eigenvalue of the 3x3 position block, the
rotation std likewise for the rotation block; the tracker is *converged* when it is not lost
and both stds are below their thresholds (``config/tracker_node.yaml``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from rcm_control.config import param
from rcm_control.exceptions import InputError
from rcm_control.linalg import inverse, log6
from rcm_control.validation import as_transform

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class ConvergenceThresholds:
    """Below these stds (and not lost) the tracker counts as converged."""

    converged_position_std_m: float = param(
        "converged when the position std is below this [m]", 0.0, 1.0
    )
    converged_rotation_std_rad: float = param(
        "converged when the rotation std is below this [rad]", 0.0, math.pi
    )


@dataclass(frozen=True)
class TrackerConfidence:
    """The spread of the estimate.

    Attributes:
        covariance: (6, 6) row-major, (x, y, z, rx, ry, rz) [m^2, rad^2].
        position_std_m: sqrt of the largest eigenvalue of the position block [m].
        rotation_std_rad: sqrt of the largest eigenvalue of the rotation block [rad].
        converged: not lost and both stds below their thresholds.
    """

    covariance: FloatArray
    position_std_m: float
    rotation_std_rad: float
    converged: bool


def particle_covariance(T_est: Any, E: Any, w: Any) -> FloatArray:
    """(6, 6) weighted spread of the transforms ``E`` (N, 4, 4) about ``T_est`` (4, 4).

    Args:
        T_est: the estimate.
        E: the particles' transforms.
        w: (N,) weights (normalised here).

    Raises:
        InputError: shapes, non-finite values, or weights that do not sum to > 0.
    """
    T = as_transform(T_est, "T_est")
    E = np.asarray(E, dtype=np.float64)
    w = np.asarray(w, dtype=np.float64).reshape(-1)
    if E.ndim != 3 or E.shape[1:] != (4, 4) or E.shape[0] != w.size or w.size == 0:
        raise InputError(f"particles {E.shape} and weights {w.shape} do not match (N, 4, 4), (N,)")
    if not (np.all(np.isfinite(E)) and np.all(np.isfinite(w))) or np.any(w < 0.0):
        raise InputError("particles or weights not finite, or negative weights")
    total = float(w.sum())
    if total <= 0.0:
        raise InputError(f"particle weights sum to {total}")
    T_inv = inverse(T)
    d = np.stack([log6(T_inv @ Ei) for Ei in E])  # (N, 6)
    cov = (w / total * d.T) @ d
    return np.asarray(0.5 * (cov + cov.T))


def block_std(cov: FloatArray, block: slice) -> float:
    """Sqrt of the largest eigenvalue of a 3x3 diagonal block of ``cov``."""
    return math.sqrt(max(float(np.linalg.eigvalsh(cov[block, block])[-1]), 0.0))


def confidence_from(
    T_est: Any, E: Any, w: Any, lost: bool, thresholds: ConvergenceThresholds
) -> TrackerConfidence:
    """The confidence of an estimate ``T_est`` given the particles ``(E, w)``."""
    cov = particle_covariance(T_est, E, w)
    pos, rot = block_std(cov, slice(0, 3)), block_std(cov, slice(3, 6))
    converged = (
        not lost
        and pos < thresholds.converged_position_std_m
        and rot < thresholds.converged_rotation_std_rad
    )
    return TrackerConfidence(cov, pos, rot, bool(converged))


def tracker_confidence(
    tracker: Any, thresholds: ConvergenceThresholds
) -> TrackerConfidence | None:
    """The confidence of a :class:`~rcm_control.tracking.tracker.LumpedErrorTracker`'s last step.

    None before the first step.
    """
    last = tracker.last
    if last is None:
        return None
    E, _, w = tracker.particles
    return confidence_from(last.estimate.T_bminus_bplus, E, w, bool(last.lost), thresholds)
