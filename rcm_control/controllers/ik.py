r"""IK controller (the paper's earlier method, Section III-B).

Each step the goal is moved into the imaginary base, ``T_bplus_goal = (T_c_bminus
T_bminus_bplus)^{-1} T_c_goal``, the IK of the *read* chain (nominal FK, in-view joints corrected)
is solved for it, and the command moves the fraction alpha of the way to the solution:
``qdot = (alpha / dt) (q* - q~)``. The IK is re-solved every step because ``T_bminus_bplus``
changes as the robot moves.

Solver (Levenberg-Marquardt, :func:`solve_ik_batch`): residual ``r = [p - p_goal;
rho log3(R R_goal^T)]`` in frame b+ (rho = ``rotation_weight_m_per_rad``), its exact Jacobian
(base-aligned frame Jacobian, rotation rows times the inverse left Jacobian of SO(3)),
step ``dx = -(J^T J + lambda^2 I)^{-1} J^T r`` from the best point so far on the joints not held at
a limit by the gradient (active set), then clipped to the joint limits; a step that does not
lower ``|r|^2`` is rejected and lambda grows by ``damping_factor``, an accepted one shrinks it.
A solve **succeeds** only when the position residual is below ``position_tolerance_m`` and the
orientation residual below ``rotation_tolerance_rad``; it stops unsuccessfully after
``max_iterations`` evaluations, when lambda exceeds ``damping_max``, when
the step is below ``step_tolerance``, or at a local minimum of the residual: the projected
gradient ``|J^T r|`` (components pushing a joint at its limit outwards removed) is below
``stationarity_tolerance |J| |r|``, i.e. the residual is orthogonal to every feasible motion (the
goal is outside the read chain's workspace or beyond its joint limits). On the 4-DoF
out-of-view chain a 6-D goal is generally reachable only by the true chain, so that case is
expected.

Policy for an unsuccessful solve (``on_failure``): ``best_fit`` moves towards the least-squares
best fit found (and reports ``ik_converged = False``); ``hold`` commands zero velocity for that
step. The solver is never loosened: the tolerances hold in both policies. With ``warm_start`` the
solve starts from the previous step's solution (the goal and b+ move little between steps), else
from the current readings.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from rcm_control.controllers.base import BatchOutput, Controller, IkConfig
from rcm_control.controllers.chain import BatchChain
from rcm_control.linalg import (
    inverse_batch,
    left_jacobian_inverse_batch,
    pose_error_batch,
    solve_spd_batch,
)

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]
IntArray = npt.NDArray[np.intp]


def _norm(x: FloatArray) -> FloatArray:
    """Row norms of a (B, k) array (cheaper than np.linalg.norm on small batches)."""
    return np.sqrt(np.add.reduce(x * x, axis=-1))


def solve_ik_batch(
    chain: BatchChain,
    q_fixed: FloatArray,
    x0: FloatArray,
    T_base_goal: FloatArray,
    lower: FloatArray,
    upper: FloatArray,
    config: IkConfig,
    tip: bool,
) -> tuple[FloatArray, BoolArray, IntArray]:
    """Batched LM IK (see the module docstring).

    Args:
        chain: the chain to invert.
        q_fixed: (B, n) joint values; the leading ``m = x0.shape[1]`` are replaced by the unknowns.
        x0: (B, m) initial guess of joints 1..m.
        lower: (m,) lower joint limits of the unknowns.
        upper: (m,) upper joint limits of the unknowns.
        T_base_goal: (B, 4, 4) goal of the frame in the chain's base.
        config: solver settings.
        tip: the frame is the tool tip (m must be n) instead of link m.

    Returns:
        ``(x (B, m), converged (B,), evaluations (B,))``: the best point found per episode.
    """
    B, m = x0.shape
    upto = chain.n if tip else m
    weight = np.array([1.0, 1.0, 1.0, *([config.rotation_weight_m_per_rad] * 3)])
    out_x = np.clip(x0, lower, upper)
    converged = np.zeros(B, dtype=bool)
    evaluations = np.zeros(B, dtype=np.intp)
    # State of the episodes still iterating, compacted as they stop (row i is episode ids[i]):
    # the trial point x, the best point so far and its cost, residual, Jacobian and damping.
    ids = np.arange(B)
    x = out_x.copy()
    q_rest = q_fixed if upto > m else None  # the fixed joints matter only beyond joint m
    goal = T_base_goal
    best_x, best_cost = x.copy(), np.full(B, np.inf)
    best_r, best_J = np.zeros((B, 6)), np.zeros((B, 6, m))
    lam = np.full(B, config.damping_initial)
    eye = np.eye(m)
    for _ in range(config.max_iterations):
        if q_rest is None:
            q = x
        else:
            q = q_rest.copy()
            q[:, :m] = x
        frames = chain.forward(q, upto)
        T = frames.tip if tip else frames.link(m)
        e = pose_error_batch(T, goal)
        r = e * weight
        cost = np.einsum("bi,bi->b", r, r)
        ok = (_norm(e[:, :3]) < config.position_tolerance_m) & (
            _norm(e[:, 3:]) < config.rotation_tolerance_rad
        )
        evaluations[ids] += 1
        better = (cost < best_cost) | ok
        best_x[better], best_cost[better], best_r[better] = x[better], cost[better], r[better]
        J = chain.world_jacobian(frames.select(better), T[better], m)
        Jl = left_jacobian_inverse_batch(e[better, 3:])  # exact d log3 / dq = Jl^-1 J_w
        J[:, 3:] = np.add.reduce(Jl[:, :, :, None] * J[:, None, 3:, :], axis=2)
        best_J[better] = J * weight[:, None]
        lam = np.where(
            better, np.maximum(lam / config.damping_factor, config.damping_min),
            lam * config.damping_factor,
        )  # fmt: skip
        converged[ids[ok]] = True
        go = ~ok & (lam <= config.damping_max)
        g = np.einsum("bji,bj->bi", best_J, best_r)  # gradient of |r|^2 / 2
        # projected gradient: drop components that would push a joint at its limit outwards
        free = ~(((best_x <= lower) & (g > 0.0)) | ((best_x >= upper) & (g < 0.0)))
        g_p = np.where(free, g, 0.0)
        scale = np.sqrt(np.einsum("bij,bij->b", best_J, best_J)) * _norm(best_r)
        go &= _norm(g_p) > config.stationarity_tolerance * scale
        if go.any():
            # LM step on the free joints only (active-set projection of the bound constraints)
            sel = np.flatnonzero(go)
            Jg = best_J[sel] * free[sel, None, :]
            H = np.add.reduce(Jg[:, :, :, None] * Jg[:, :, None, :], axis=1)  # J^T J
            H += (lam[sel] ** 2)[:, None, None] * eye
            dx = -solve_spd_batch(H, g_p[sel])
            xb = best_x[sel]
            x_new = np.clip(xb + dx, lower, upper)
            x[sel] = x_new
            go[sel] = _norm(x_new - xb) >= config.step_tolerance
        stop = ~go
        out_x[ids[stop]] = best_x[stop]
        keep = np.flatnonzero(go)
        if keep.size == 0:
            break
        if keep.size < ids.size:
            ids, x, goal = ids[keep], x[keep], goal[keep]
            best_x, best_cost, best_r, best_J, lam = (
                best_x[keep], best_cost[keep], best_r[keep], best_J[keep], lam[keep]
            )  # fmt: skip
            if q_rest is not None:
                q_rest = q_rest[keep]
    else:
        out_x[ids] = best_x  # max_iterations evaluations: the best points found
    return out_x, converged, evaluations


class IkController(Controller):
    """Re-solved IK on the erroneous chain, moving alpha of the way each step (Section III-B)."""

    name = "ik"

    _x_prev: FloatArray | None = None

    def reset_batch(
        self, q_read: FloatArray, T_bminus_bplus: FloatArray, in_view_correction: FloatArray
    ) -> None:
        """Start B episodes: forget the warm starts."""
        super().reset_batch(q_read, T_bminus_bplus, in_view_correction)
        self._x_prev = None
        self.last_evaluations: IntArray = np.zeros(self._batch or 0, dtype=np.intp)

    def step_batch(
        self,
        q_read: FloatArray,
        T_bminus_bplus: FloatArray,
        in_view_correction: FloatArray,
        T_c_goal: FloatArray,
        dt: float,
    ) -> BatchOutput:
        """One IK solve and command per episode (see :meth:`Controller.step_batch`)."""
        self._check_batch(q_read, T_bminus_bplus, in_view_correction)
        kin, cfg = self.kin, self.config.ik
        chain = self.imaginary_chain(q_read, T_bminus_bplus, in_view_correction)
        T_c_frame = chain.T_c_bplus @ self.controlled_pose(chain)
        e_c = pose_error_batch(T_c_frame, T_c_goal)
        T_bplus_goal = inverse_batch(chain.T_c_bplus) @ T_c_goal
        m = kin.n_out if self.out_of_view else kin.n
        x_prev = self._x_prev
        warm = cfg.warm_start and x_prev is not None and x_prev.shape == (q_read.shape[0], m)
        x0 = x_prev if warm else chain.q[:, :m]
        x, ok, evals = solve_ik_batch(
            self.chain, chain.q, x0, T_bplus_goal, kin.lower[:m], kin.upper[:m], cfg,
            tip=not self.out_of_view,
        )  # fmt: skip
        self._x_prev, self.last_evaluations = x, evals
        qdot = np.zeros((q_read.shape[0], kin.n))
        qdot[:, :m] = (self.config.alpha / dt) * (x - chain.q[:, :m])
        if cfg.on_failure == "hold":
            qdot[~ok] = 0.0
        return BatchOutput(
            qdot, np.linalg.norm(e_c[:, :3], axis=1), np.linalg.norm(e_c[:, 3:], axis=1), ok
        )

    def select(self, keep: IntArray) -> None:
        """Keep the warm starts of the episodes ``keep``."""
        super().select(keep)
        if self._x_prev is not None:
            self._x_prev = self._x_prev[keep]
