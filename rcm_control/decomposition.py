r"""The paper's closed-form out-of-view Jacobian and its factors (eqs. 4-9).

All functions take the paper's out-of-view coordinates ``q = (q1, q2, q3, q4)``: yaw [rad],
pitch [rad], RCM-to-link-4 distance [m] (dVRK insertion plus
:attr:`~rcm_control.kinematics.PsmKinematics.shaft_offset`) and roll [rad]; see
:meth:`~rcm_control.kinematics.PsmKinematics.paper_coordinates`.

.. math:: J_{n_b} = D\,Q\,W\,S

The 4-D "linear + roll" space is ``[v_x, v_y, v_z, w_z]`` of link n_b; ``D`` (6x4) lifts it to a
6-D body twist.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from rcm_control.validation import as_vector

FloatArray = npt.NDArray[np.float64]

#: Rows of a 6-D twist kept by the paper's projection P_{p,w3}: v_x, v_y, v_z, w_z.
LINEAR_ROLL_ROWS = (0, 1, 2, 5)


def _q(q: FloatArray) -> tuple[float, float, float, float]:
    v = as_vector(q, 4, "q_paper")
    return float(v[0]), float(v[1]), float(v[2]), float(v[3])


def jacobian_closed_form(q: FloatArray) -> FloatArray:
    """Eq. 4: body Jacobian (6, 4) of link 4 w.r.t. yaw, pitch, insertion, roll."""
    _, q2, q3, q4 = _q(q)
    c2, s2, c4, s4 = math.cos(q2), math.sin(q2), math.cos(q4), math.sin(q4)
    return np.array(
        [
            [-q3 * c2 * s4, q3 * c4, 0.0, 0.0],
            [-q3 * c2 * c4, -q3 * s4, 0.0, 0.0],
            [0.0, 0.0, 1.0, 0.0],
            [c2 * c4, s4, 0.0, 0.0],
            [-c2 * s4, c4, 0.0, 0.0],
            [s2, 0.0, 0.0, 1.0],
        ]
    )


def D_matrix(q: FloatArray) -> FloatArray:
    """Eq. 5: (6, 4) lift from the linear+roll space to a body twist."""
    q3 = _q(q)[2]
    D = np.zeros((6, 4))
    D[0, 0] = D[1, 1] = D[2, 2] = D[5, 3] = 1.0
    D[3, 1] = -1.0 / q3
    D[4, 0] = 1.0 / q3
    return D


def Q_matrix(q: FloatArray) -> FloatArray:
    """Eq. 6: (4, 4) roll rotation of the linear+roll space."""
    q4 = _q(q)[3]
    c4, s4 = math.cos(q4), math.sin(q4)
    return np.array(
        [[-s4, c4, 0.0, 0.0], [-c4, -s4, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]]
    )


def W_matrix(q: FloatArray) -> FloatArray:
    """Eq. 7: (4, 4) lever-arm scaling diag(q3 cos q2, q3, 1, 1)."""
    _, q2, q3, _ = _q(q)
    return np.diag([q3 * math.cos(q2), q3, 1.0, 1.0])


def S_matrix(q: FloatArray) -> FloatArray:
    """Eq. 8: (4, 4) yaw-to-roll coupling (the term the controller neglects)."""
    q2 = _q(q)[1]
    S = np.eye(4)
    S[3, 0] = math.sin(q2)
    return S


def QW(q: FloatArray) -> FloatArray:
    """The product Q W (4, 4) used by the out-of-view control law (eq. 13)."""
    return Q_matrix(q) @ W_matrix(q)
