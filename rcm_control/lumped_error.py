r"""Lumped-error chain (paper Section III-A; Richter et al. 2021, eq. 11).

Frames: ``c`` camera; ``b`` the true robot base (RCM); ``b-`` the base as the calibrated hand-eye
``T_c_bminus`` places it; ``b+`` the imaginary base made by the lumped transform
``T_bminus_bplus``. Joint readings ``q_read`` differ from the true joints by ``e``:
``q_true = q_read + e``.

True chain (eq. 2): ``T_c_tip = T_c_bminus T_bminus_b FK(q_read + e)``.
Imaginary chain (eq. 3): ``T_c_tip = T_c_bminus T_bminus_bplus FK_{1..nb}(q_read)
FK_{nb+1..n}(q_read + e)``. It makes link n_b and the tool exact while joints 1..n_b stay wrong.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from rcm_control.kinematics import PsmKinematics
from rcm_control.linalg import inverse
from rcm_control.validation import as_transform, as_vector

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class LumpedEstimate:
    """What the tracker estimates (and what the controllers consume).

    Attributes:
        T_bminus_bplus: (4, 4) lumped transform on the base.
        in_view_correction: (n - n_b,) added to the in-view joint readings [rad].
        jaw_correction: added to the jaw reading [rad].
    """

    T_bminus_bplus: FloatArray
    in_view_correction: FloatArray
    jaw_correction: float = 0.0

    @staticmethod
    def identity(kin: PsmKinematics) -> LumpedEstimate:
        """No correction: the calibrated chain."""
        return LumpedEstimate(np.eye(4), np.zeros(kin.n_in), 0.0)

    def check(self, kin: PsmKinematics) -> LumpedEstimate:
        """Validated copy (shapes, finiteness, proper rotation).

        Raises:
            ShapeError, NonFiniteError, InputError.
        """
        return LumpedEstimate(
            as_transform(self.T_bminus_bplus, "T_bminus_bplus"),
            as_vector(self.in_view_correction, kin.n_in, "in_view_correction"),
            float(as_vector([self.jaw_correction], 1, "jaw_correction")[0]),
        )

    def corrected_q(self, kin: PsmKinematics, q_read: FloatArray) -> FloatArray:
        """Readings with the in-view corrections applied (out-of-view joints left as read)."""
        q = np.array(kin.check_q(q_read, "q_read"))
        q[kin.n_out :] += self.in_view_correction
        return q


def true_tip_pose(
    kin: PsmKinematics,
    q_read: FloatArray,
    e: FloatArray,
    T_c_bminus: FloatArray,
    T_bminus_b: FloatArray,
) -> FloatArray:
    """Eq. 2: the true tool pose ``T_c_tip`` from readings, joint errors and calibration error."""
    q_true = kin.check_q(q_read, "q_read") + as_vector(e, kin.n, "e")
    return (
        as_transform(T_c_bminus, "T_c_bminus")
        @ as_transform(T_bminus_b, "T_bminus_b")
        @ kin.tip_pose(q_true)
    )


def lumped_transform(
    kin: PsmKinematics, q_read: FloatArray, q_true: FloatArray, T_bminus_b: FloatArray
) -> FloatArray:
    r"""The exact lumped transform ``T_bminus_bplus`` (eq. 3) for given readings and true joints.

    .. math:: T^{b-}_{b+} = T^{b-}_{b}\, FK_{n_b}(q)\, FK_{n_b}(\tilde q)^{-1}

    It depends on ``q_read`` even when the errors are constant.
    """
    T_b_nb_true = kin.nb_pose(kin.check_q(q_true, "q_true"))
    T_bplus_nb = kin.nb_pose(kin.check_q(q_read, "q_read"))
    return as_transform(T_bminus_b, "T_bminus_b") @ T_b_nb_true @ inverse(T_bplus_nb)


def imaginary_poses(
    kin: PsmKinematics, q_read: FloatArray, estimate: LumpedEstimate, T_c_bminus: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Eq. 3: ``(T_c_nb, T_c_tip)`` of the imaginary chain (readings + tracker estimate)."""
    q = estimate.corrected_q(kin, q_read)
    T_c_bplus = as_transform(T_c_bminus, "T_c_bminus") @ estimate.T_bminus_bplus
    return T_c_bplus @ kin.nb_pose(q), T_c_bplus @ kin.tip_pose(q)


def propagate_joint_errors(
    kin: PsmKinematics, q_read: FloatArray, e_out: FloatArray
) -> FloatArray:
    r"""Left factor X (4, 4) with ``FK_nb(q_read + e) = X FK_nb(q_read)`` (Richter eq. 11).

    With modified DH, ``A_i(q + e) = E_i A_i(q)``, ``E_i = M_i Z(e_i) M_i^{-1}`` (M_i the row's
    constant placement, Z the joint motion), so

    .. math:: X = \prod_{k=1}^{n_b} P_{k-1} E_k P_{k-1}^{-1}, \quad P_k = \prod_{i \le k} A_i(\tilde q)

    (every k, including k = 1 with P_0 = I: the public port's ``idx > 1`` bug is not copied).
    """
    q = kin.check_q(q_read, "q_read")
    e = as_vector(e_out, kin.n_out, "e_out")
    poses = kin.link_poses(q)  # poses[k] = P_k
    X = np.eye(4)
    for k in range(kin.n_out):
        joint = kin.joints[k]
        M = joint.placement()
        Z = np.eye(4)
        if joint.type == "revolute":
            c, s = np.cos(e[k]), np.sin(e[k])
            Z[:2, :2] = [[c, -s], [s, c]]
        else:
            Z[2, 3] = e[k]
        P = poses[k]
        X = X @ (P @ M @ Z @ inverse(M) @ inverse(P))
    return X
