r"""Stability of the out-of-view resolved-rate law (paper Section IV-A and Appendix A).

With ``q`` the true and ``\tilde q`` the read out-of-view joints (paper coordinates, see
:mod:`rcm_control.decomposition`) and ``e_4 = q_4 - \tilde q_4``, the Lyapunov derivative is
negative when the Hessian (eq. 21)

.. math::
   H = \begin{bmatrix} 2 a \cos e_4 & (c - a)\sin e_4 \\ (c - a)\sin e_4 & 2 c \cos e_4
       \end{bmatrix} \oplus 2 I_2,
   \quad a = \frac{q_3\cos q_2}{\tilde q_3 \cos\tilde q_2},\; c = \frac{q_3}{\tilde q_3}

is positive definite. Sylvester's criterion: ``H_11 > 0`` needs ``cos e_4 > 0``; ``det > 0`` needs
``4 a c \cos^2 e_4 > (c - a)^2 \sin^2 e_4``, i.e. with ``r = a / c = \cos q_2 / \cos\tilde q_2``

.. math:: \tan|e_4| < \frac{2\sqrt r}{|1 - r|}.

The right side falls as r moves away from 1, so over pitch readings and true pitches inside
the joint limits the bound is set by the extreme ratio ``r_min = min cos / max cos``:
``tau = atan2(2 sqrt(r_min), 1 - r_min)``. For the Classic PSM (pitch +-53 deg) tau = 75.6 deg,
the paper's 75 deg.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from rcm_control.exceptions import ConfigError, InputError
from rcm_control.kinematics import PsmKinematics
from rcm_control.validation import as_vector

FloatArray = npt.NDArray[np.float64]

#: Index of the pitch joint in the out-of-view chain (yaw, pitch, insertion, roll).
PITCH, INSERTION, ROLL = 1, 2, 3


def hessian(q_true: FloatArray, q_read: FloatArray) -> FloatArray:
    """Eq. 21: the (4, 4) Hessian H of x^T M x, from paper coordinates (4,) of both chains.

    Raises:
        InputError: q3 <= 0 or cos(q2) <= 0 in either chain (outside the analysed set).
    """
    q = as_vector(q_true, 4, "q_true")
    qt = as_vector(q_read, 4, "q_read")
    if q[INSERTION] <= 0.0 or qt[INSERTION] <= 0.0:
        msg = f"RCM-to-link-4 distances must be > 0: q3={q[INSERTION]}, q3_read={qt[INSERTION]}"
        raise InputError(msg)
    if math.cos(q[PITCH]) <= 0.0 or math.cos(qt[PITCH]) <= 0.0:
        raise InputError(f"|pitch| must be < pi/2: q2={q[PITCH]}, q2_read={qt[PITCH]}")
    e4 = q[ROLL] - qt[ROLL]
    c = q[INSERTION] / qt[INSERTION]
    a = c * math.cos(q[PITCH]) / math.cos(qt[PITCH])
    H = np.diag([2 * a * math.cos(e4), 2 * c * math.cos(e4), 2.0, 2.0])
    H[0, 1] = H[1, 0] = (c - a) * math.sin(e4)
    return H


def M_matrix(q_true: FloatArray, q_read: FloatArray) -> FloatArray:
    """Eq. 20: the (4, 4) matrix M of V-dot = -alpha v^T Q~^T M Q~ v."""
    q = as_vector(q_true, 4, "q_true")
    qt = as_vector(q_read, 4, "q_read")
    e4 = q[ROLL] - qt[ROLL]
    c = q[INSERTION] / qt[INSERTION]
    a = c * math.cos(q[PITCH]) / math.cos(qt[PITCH])
    M = np.eye(4)
    M[:2, :2] = [[a * math.cos(e4), c * math.sin(e4)], [-a * math.sin(e4), c * math.cos(e4)]]
    return M


def is_positive_definite(H: FloatArray) -> bool:
    """Sylvester's criterion: every leading principal minor is > 0."""
    return all(np.linalg.det(H[:k, :k]) > 0.0 for k in range(1, H.shape[0] + 1))


def in_stable_set(q_true: FloatArray, q_read: FloatArray) -> bool:
    """Whether a (q, q~) pair (paper coordinates) lies in the set where eq. 13 is stable."""
    try:
        return is_positive_definite(hessian(q_true, q_read))
    except InputError:
        return False


def roll_error_bound(pitch_lower: float, pitch_upper: float) -> float:
    """The bound tau [rad] on |e_4| from the pitch joint limits [rad] (see module docstring).

    Raises:
        ConfigError: limits not ordered or not inside (-pi/2, pi/2).
    """
    lo, hi = float(pitch_lower), float(pitch_upper)
    if not -math.pi / 2 < lo < hi < math.pi / 2:
        raise ConfigError("pitch limits", (lo, hi), "need -pi/2 < lower < upper < pi/2")
    cos_max = 1.0 if lo <= 0.0 <= hi else max(math.cos(lo), math.cos(hi))
    cos_min = min(math.cos(lo), math.cos(hi))
    r_min = cos_min / cos_max
    return math.atan2(2.0 * math.sqrt(r_min), 1.0 - r_min)


def tau_for(kin: PsmKinematics) -> float:
    """Tau [rad] for a kinematic model, from its pitch joint's limits."""
    return roll_error_bound(float(kin.lower[PITCH]), float(kin.upper[PITCH]))


def stable_pair(kin: PsmKinematics, q_true: FloatArray, q_read: FloatArray) -> bool:
    """:func:`in_stable_set` for full dVRK joint vectors (n,) of the true and read chains."""
    return in_stable_set(kin.paper_coordinates(q_true), kin.paper_coordinates(q_read))


def pure_delay_gain_limit(delay_steps: int) -> float:
    """Largest stable gain of ``x_{k+1} = x_k - alpha x_{k-d}``: ``2 sin(pi / (2 (2 d + 1)))``.

    Raises:
        InputError: delay_steps is not an integer >= 0.
    """
    d = _delay(delay_steps)
    return 2.0 * math.sin(math.pi / (2.0 * (2 * d + 1)))


def _delay(delay_steps: int) -> int:
    if isinstance(delay_steps, bool) or not isinstance(delay_steps, int) or delay_steps < 0:
        raise InputError(f"delay_steps must be an integer >= 0, got {delay_steps!r}")
    return delay_steps


def delayed_estimate_radius(mu: complex, alpha: float, delay_steps: int) -> float:
    r"""Spectral radius of ``x_{k+1} = (1 - alpha) x_k - alpha (mu - 1) x_{k-d}``.

    The linearised eq.-13 loop when the lumped estimate is ``d`` steps old and the readings are
    current: the part of the pose seen through the readings is immediate, the part through the
    lumped transform (``M - I``, ``mu`` an eigenvalue of :func:`M_matrix`) is late. The loop is
    stable when the radius is < 1: the roots of
    :math:`z^{d+1} - (1 - \alpha) z^d + \alpha (\mu - 1)`.

    Raises:
        InputError: delay_steps is not an integer >= 0.
    """
    d = _delay(delay_steps)
    coeffs = np.zeros(d + 2, dtype=complex)
    coeffs[0], coeffs[1] = 1.0, -(1.0 - alpha)
    coeffs[-1] += alpha * (mu - 1.0)
    return float(np.max(np.abs(np.roots(coeffs))))


def latency_limit_steps(
    q_true: FloatArray, q_read: FloatArray, alpha: float, max_delay_steps: int
) -> int:
    """Largest delay d <= max_delay_steps with every eigenvalue of M stable (-1: none is).

    ``q_true`` and ``q_read`` are paper coordinates (4,) as for :func:`M_matrix`.
    """
    mus = np.linalg.eigvals(M_matrix(q_true, q_read))
    best = -1
    for d in range(_delay(max_delay_steps) + 1):
        if all(delayed_estimate_radius(complex(m), alpha, d) < 1.0 for m in mus):
            best = d
        else:
            break
    return best


__all__ = [
    "M_matrix",
    "delayed_estimate_radius",
    "hessian",
    "in_stable_set",
    "is_positive_definite",
    "latency_limit_steps",
    "pure_delay_gain_limit",
    "roll_error_bound",
    "stable_pair",
    "tau_for",
]
