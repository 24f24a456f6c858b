r"""Out-of-view resolved-rate control (paper eqs. 12-13).

With the readings' paper coordinates :math:`\tilde q` (q3 = RCM-to-link-4 distance),

.. math:: \dot q_{1:n_b} = -\frac{\alpha}{dt} (\tilde Q \tilde W)^{\dagger} v_{n_b}, \qquad
   v_{n_b} = P_{p,w_3} \,\mathrm{diag}(R^c_{n_b}, R^c_{n_b})^T [\Delta p; \Delta w],

where :math:`\Delta p, \Delta w` are the displacement from the goal to link n_b of the imaginary
chain (eq. 3), in the camera frame. :math:`\tilde Q` is orthogonal, so
:math:`(\tilde Q \tilde W)^{\dagger} = \tilde W^{\dagger} \tilde Q^T` exactly, with the diagonal
:math:`\tilde W^{\dagger}` zeroing lever arms below ``min_lever_m``.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from rcm_control.controllers.base import BatchOutput, Controller, ImaginaryChain
from rcm_control.controllers.chain import INSERTION, PITCH, ROLL
from rcm_control.decomposition import LINEAR_ROLL_ROWS
from rcm_control.linalg import pose_error_batch

FloatArray = npt.NDArray[np.float64]


def _safe_reciprocal(x: FloatArray, min_abs: float) -> FloatArray:
    small = np.abs(x) < min_abs
    return np.where(small, 0.0, 1.0 / np.where(small, 1.0, x))


def qw_pinv(q_paper: FloatArray, min_lever_m: float) -> FloatArray:
    """``(Q W)^+ = W^+ Q^T`` (B, 4, 4) of eqs. 6-7 at paper coordinates (B, 4)."""
    c2 = np.cos(q_paper[:, PITCH])
    q3 = q_paper[:, INSERTION]
    c4, s4 = np.cos(q_paper[:, ROLL]), np.sin(q_paper[:, ROLL])
    w0, w1 = _safe_reciprocal(q3 * c2, min_lever_m), _safe_reciprocal(q3, min_lever_m)
    out = np.zeros((q_paper.shape[0], 4, 4))
    # Q^T rows: [-s4, -c4], [c4, -s4]; scaled by the diagonal of W^+.
    out[:, 0, 0], out[:, 0, 1] = -s4 * w0, -c4 * w0
    out[:, 1, 0], out[:, 1, 1] = c4 * w1, -s4 * w1
    out[:, 2, 2] = out[:, 3, 3] = 1.0
    return out


def d_matrix(q_paper: FloatArray, min_lever_m: float) -> FloatArray:
    """Eq. 5: the (B, 6, 4) lift from the linear+roll space to a body twist of link n_b."""
    inv_q3 = _safe_reciprocal(q_paper[:, INSERTION], min_lever_m)
    D = np.zeros((q_paper.shape[0], 6, 4))
    D[:, 0, 0] = D[:, 1, 1] = D[:, 2, 2] = D[:, 5, 3] = 1.0
    D[:, 3, 1] = -inv_q3
    D[:, 4, 0] = inv_q3
    return D


def body_error(T_c_frame: FloatArray, T_c_goal: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Goal-to-frame displacement rotated into the frame (eqs. 12 and 14 before projection).

    Returns:
        ``(v, e_c)``: v (B, 6) = ``diag(R, R)^T [dp; dw]`` and the camera-frame error e_c (B, 6).
    """
    e_c = pose_error_batch(T_c_frame, T_c_goal)
    Rt = np.swapaxes(T_c_frame[:, :3, :3], -1, -2)
    v = np.concatenate(
        (np.einsum("bij,bj->bi", Rt, e_c[:, :3]), np.einsum("bij,bj->bi", Rt, e_c[:, 3:])), axis=1
    )
    return v, e_c


def out_of_view_rates(
    q_paper: FloatArray, v_nb: FloatArray, gain: float, min_lever_m: float
) -> FloatArray:
    """Eq. 13: ``qdot_{1:n_b} = -gain (Q~ W~)^+ v_nb`` (B, 4); gain = alpha / dt [1/s]."""
    return -gain * np.einsum("bij,bj->bi", qw_pinv(q_paper, min_lever_m), v_nb)


def out_of_view_step(
    ctrl: Controller, chain: ImaginaryChain, T_c_goal: FloatArray, dt: float
) -> BatchOutput:
    """Eq. 13 on link n_b of ``chain`` for goals T_c_goal (B, 4, 4); in-view rates are zero."""
    T_c_nb = chain.T_c_bplus @ chain.frames.link(ctrl.kin.n_out)
    v, e_c = body_error(T_c_nb, T_c_goal)
    qdot = np.zeros((v.shape[0], ctrl.kin.n))
    qdot[:, : ctrl.kin.n_out] = out_of_view_rates(
        ctrl.chain.paper_coordinates(chain.q),
        v[:, list(LINEAR_ROLL_ROWS)],
        ctrl.config.alpha / dt,
        ctrl.config.min_lever_m,
    )
    return BatchOutput(
        qdot, np.linalg.norm(e_c[:, :3], axis=1), np.linalg.norm(e_c[:, 3:], axis=1)
    )
