r"""Full-chain bilevel resolved-rate control (paper eqs. 14-18).

High level: with the tool-tip error :math:`v_n` (eq. 14, body frame of the tip),
:math:`A = [Ad^n_{n_b}] \tilde D` (6 x 4: the tip twist produced by a linear+roll twist of link
n_b, eq. 15), the true in-view Jacobian :math:`J = J^{n_b}_n` (6 x (n - n_b)) and the projector
:math:`N = I - J J^{\dagger}` onto the directions the in-view chain cannot produce, eq. 17 reads

.. math:: \hat v_{n_b} = \arg\min_{x} \| v_n - A x - J J^{\dagger} (v_n - A x) \|
   = \arg\min_x \| N v_n - N A x \|.

Its minimum-norm solution is :math:`\hat v_{n_b} = (N A)^{\dagger} N v_n = (N A)^{\dagger} v_n`
(N is a symmetric idempotent whose range contains that of N A, so
:math:`(NA)^{\dagger} N = (NA)^{\dagger}`). Special cases: no in-view joints gives
:math:`A^{\dagger} v_n`; a 6-DoF in-view chain gives N = 0 and :math:`\hat v_{n_b} = 0`. Then eq.
15 gives the in-view objective :math:`\hat v^{n_b}_n = v_n - A \hat v_{n_b}`, the out-of-view law
(eq. 13) runs on :math:`\hat v_{n_b}` and the in-view law (eq. 16) is
:math:`\dot q_{n_b+1:n} = -\frac{\alpha}{dt} J^{\dagger} \hat v^{n_b}_n`. Their predicted tip
twists add up to :math:`-\frac{\alpha}{dt}` times the part of :math:`v_n` the whole chain can
produce, so under-actuated in-view chains (a 5-DoF tool) work unchanged.

When :math:`M = [A\; J]` has full column rank the law is the least-squares solution of
:math:`M [x; y] = v_n`: for fixed x the best y is :math:`J^{\dagger}(v_n - A x)`, leaving the
residual :math:`N (v_n - A x)`, so :math:`x = \hat v_{n_b}` and :math:`y = J^{\dagger} \hat
v^{n_b}_n`. With the 6-DoF LND (4 + 2 joints) M is square and :func:`bilevel_solve` takes one LU
solve per episode instead of two SVDs, wherever a determinant bound proves every singular value
of M above ``rcond`` times the largest (then the pseudo-inverses cut nothing); other rows and
chains take :func:`bilevel_split`.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from rcm_control.controllers.base import BatchOutput, Controller, ControllerConfig, ImaginaryChain
from rcm_control.controllers.resolved_rate import (
    body_error,
    d_matrix,
    out_of_view_rates,
    out_of_view_step,
)
from rcm_control.kinematics import PsmKinematics
from rcm_control.linalg import adjoint_batch, inverse_batch, pinv_batch

FloatArray = npt.NDArray[np.float64]
_I6 = np.eye(6)
#: Dimension of a twist: [A J] with this many columns is square.
_TWIST = 6


def bilevel_split(
    A: FloatArray, J_in: FloatArray, v_n: FloatArray, rcond: float
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Eqs. 15 and 17 in closed form (see the module docstring).

    Args:
        A: (B, 6, 4) ``Ad^n_{n_b} D~``.
        J_in: (B, 6, m) in-view body Jacobian of the tip (m may be 0).
        v_n: (B, 6) tip error twist.
        rcond: relative singular-value cut-off of the pseudo-inverses.

    Returns:
        ``(v_hat_nb (B, 4), v_hat_in (B, 6), J_in_pinv (B, m, 6))``.
    """
    B = v_n.shape[0]
    J_pinv = pinv_batch(J_in, rcond) if J_in.shape[2] else np.zeros((B, 0, 6))
    N = _I6 - J_in @ J_pinv
    v_hat = np.einsum("bij,bj->bi", pinv_batch(N @ A, rcond), v_n)
    v_in = v_n - np.einsum("bij,bj->bi", A, v_hat)
    return v_hat, v_in, J_pinv


def bilevel_solve(
    A: FloatArray, J_in: FloatArray, v_n: FloatArray, rcond: float
) -> tuple[FloatArray, FloatArray]:
    """``(v_hat_nb (B, 4), J_in^+ v_hat_in (B, m))`` of eqs. 15 and 17 (see the module docstring).

    Shapes as :func:`bilevel_split`. Rows whose ``M = [A J]`` is square with every singular value
    provably above ``rcond * sigma_max`` are solved by LU: ``|det M| / (|M|_F^2 / (k - 1))^((k -
    1) / 2)`` bounds sigma_min from below and ``|M|_F`` bounds sigma_max from above (k = 6
    columns). The others take the pseudo-inverses of :func:`bilevel_split`.
    """
    B, _, k_out = A.shape
    m = J_in.shape[2]
    x = np.empty((B, k_out + m))
    todo = np.ones(B, dtype=bool)
    if k_out + m == _TWIST:
        M = np.concatenate((A, J_in), axis=2)
        fro2 = np.einsum("bij,bij->b", M, M)
        sign, logdet = np.linalg.slogdet(M)
        # log sigma_min >= logdet - (k-1)/2 log(|M|_F^2 / (k-1));  log sigma_max <= log |M|_F / 2
        k1 = _TWIST - 1
        bound = logdet - 0.5 * k1 * np.log(fro2 / k1) - 0.5 * np.log(fro2)
        ok = (sign != 0.0) & (bound > math.log(rcond))
        if ok.any():
            x[ok] = np.linalg.solve(M[ok], v_n[ok, :, None])[..., 0]
            todo = ~ok
    if todo.any():
        v_hat, v_in, J_pinv = bilevel_split(A[todo], J_in[todo], v_n[todo], rcond)
        x[todo, :k_out] = v_hat
        x[todo, k_out:] = np.einsum("bij,bj->bi", J_pinv, v_in)
    return x[:, :k_out], x[:, k_out:]


def bilevel_rates(
    ctrl: Controller, chain: ImaginaryChain, q_paper: FloatArray, v_n: FloatArray, gain: float
) -> FloatArray:
    """Joint rates (B, n) of the bilevel law for tip errors ``v_n`` (B, 6); gain = alpha/dt."""
    kin, frames = ctrl.kin, chain.frames
    T_bplus_nb, T_bplus_tip = frames.link(kin.n_out), frames.tip
    T_tip_nb = inverse_batch(T_bplus_tip) @ T_bplus_nb
    A = adjoint_batch(T_tip_nb) @ d_matrix(q_paper, ctrl.config.min_lever_m)
    J_in = ctrl.chain.tip_jacobian(frames)[:, :, kin.n_out :]
    v_hat, y = bilevel_solve(A, J_in, v_n, ctrl.config.pinv_rcond)
    qdot = np.empty((v_n.shape[0], kin.n))
    qdot[:, : kin.n_out] = out_of_view_rates(q_paper, v_hat, gain, ctrl.config.min_lever_m)
    qdot[:, kin.n_out :] = -gain * y
    return qdot


class ResolvedRateController(Controller):
    """The paper's RR controller on the tracked imaginary chain.

    Bilevel on the tool tip (``chain="full"``) or eq. 13 on link n_b (``chain="out_of_view"``).
    """

    name = "rr"

    def step_batch(
        self,
        q_read: FloatArray,
        T_bminus_bplus: FloatArray,
        in_view_correction: FloatArray,
        T_c_goal: FloatArray,
        dt: float,
    ) -> BatchOutput:
        """One command per episode (see :meth:`Controller.step_batch`)."""
        chain = self.imaginary_chain(q_read, T_bminus_bplus, in_view_correction)
        return rr_step(self, chain, T_c_goal, dt)


def rr_step(
    ctrl: Controller, chain: ImaginaryChain, T_c_goal: FloatArray, dt: float
) -> BatchOutput:
    """Resolved-rate command of ``ctrl``: eq. 13 (out-of-view chain) or the bilevel law (full)."""
    if ctrl.out_of_view:
        return out_of_view_step(ctrl, chain, T_c_goal, dt)
    T_c_tip = chain.T_c_bplus @ chain.frames.tip
    v_n, e_c = body_error(T_c_tip, T_c_goal)
    qdot = bilevel_rates(
        ctrl, chain, ctrl.chain.paper_coordinates(chain.q), v_n, ctrl.config.alpha / dt
    )
    return BatchOutput(
        qdot, np.linalg.norm(e_c[:, :3], axis=1), np.linalg.norm(e_c[:, 3:], axis=1)
    )


class OutOfViewController(ResolvedRateController):
    """Eq. 13 on link n_b (joints 1..n_b; in-view joints get zero velocity).

    ``make_controller("rr_out_of_view", ...)`` builds it whatever ``config.chain`` says: it is the
    resolved-rate controller with the chain forced to ``out_of_view``.
    """

    name = "rr_out_of_view"

    def __init__(
        self, kin: PsmKinematics, config: ControllerConfig, T_c_bminus: FloatArray
    ) -> None:
        super().__init__(kin, config.with_chain("out_of_view"), T_c_bminus)
