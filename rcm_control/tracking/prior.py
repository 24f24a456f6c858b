r"""The physically possible lumped transforms: a prior from the joint-error and hand-eye bounds.

The lumped transform (:func:`rcm_control.lumped_error.lumped_transform`) is

.. math:: E = T^{b-}_{b}\, FK_{n_b}(\tilde q + e)\, FK_{n_b}(\tilde q)^{-1}

with the out-of-view reading errors ``|e_j| <= joint_error_bound_j`` and the hand-eye error
``T_b_bminus = [R | t]`` within ``|t| <= hand_eye_translation_bound``, ``angle(R) <=
hand_eye_rotation_bound``. So a state ``E`` is possible at the readings ``q`` when some ``e``
in the box leaves a hand-eye residual ``G = FK_nb(q + e) (E FK_nb(q))^{-1}`` (= ``T_b_bminus``
at the true ``e``) inside the hand-eye bound. :meth:`LumpedPrior.solve` finds that ``e`` by a
box-projected Gauss-Newton on ``G``'s translation and rotation vector, each scaled by its bound,
batched over particles; :meth:`LumpedPrior.project` moves a state outside onto the bound (``e``
clamped into the box, ``G``'s translation and rotation shortened to their bounds), and keeps a
state inside as it is. A half turn about the shaft with a roll bound of 90 deg needs a hand-eye
rotation of 90 deg or more: far outside.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from rcm_control.exceptions import ConfigError
from rcm_control.kinematics import PsmKinematics
from rcm_control.linalg import (
    exp3_batch,
    inverse,
    inverse_batch,
    left_jacobian_inverse_batch,
    log3_batch,
)
from rcm_control.tracking.config import TRACKER_NODE, PriorConfig

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]


@dataclass(frozen=True)
class PriorSolution:
    """What :meth:`LumpedPrior.solve` found for states ``E`` (N, 4, 4).

    Attributes:
        e: (N, n_b) out-of-view reading errors in the box [rad or m].
        G: (N, 4, 4) hand-eye residual ``T_b_bminus`` that ``e`` leaves.
        translation: (N,) ``|t|`` of ``G`` [m].
        rotation: (N,) rotation angle of ``G`` [rad].
        excess: (N,) ``max(|t| / t_bound, angle / r_bound)``: <= 1 inside the bound.
    """

    e: FloatArray
    G: FloatArray
    translation: FloatArray
    rotation: FloatArray
    excess: FloatArray

    @property
    def inside(self) -> BoolArray:
        """(N,) whether each state is possible (within a round-off tolerance)."""
        return self.excess <= 1.0 + _INSIDE_TOLERANCE


#: Relative slack of the inside test (round-off of the projection's own output).
_INSIDE_TOLERANCE = 1e-6


def joint_motion_batch(x: FloatArray, prismatic: bool) -> FloatArray:
    """Joint motions (N, 4, 4) of values ``x`` (N,): RotZ(x) [rad] or TransZ(x) [m]."""
    Z = np.tile(np.eye(4), (len(x), 1, 1))
    if prismatic:
        Z[:, 2, 3] = x
    else:
        c, s = np.cos(x), np.sin(x)
        Z[:, 0, 0], Z[:, 0, 1], Z[:, 1, 0], Z[:, 1, 1] = c, -s, s, c
    return Z


class LumpedPrior:
    """The set of possible lumped transforms at given readings (see the module doc).

    Args:
        kin: kinematics (its first n_b modified-DH rows).
        cfg: the bounds and the solver's steps.

    Raises:
        ConfigError: a joint bound without one value per out-of-view joint.
    """

    def __init__(self, kin: PsmKinematics, cfg: PriorConfig) -> None:
        if len(cfg.joint_error_bound) != kin.n_out:
            raise ConfigError(
                f"{TRACKER_NODE}.prior.joint_error_bound",
                cfg.joint_error_bound,
                f"needs {kin.n_out} values (one per out-of-view joint)",
            )
        self.kin, self.cfg = kin, cfg
        self.bound = np.array(cfg.joint_error_bound, dtype=np.float64)
        self._free = self.bound > 0.0
        joints = kin.joints[: kin.n_out]
        self._placements = np.array([j.placement() for j in joints])
        self._prismatic = np.array([j.type == "prismatic" for j in joints])
        self._hint: FloatArray | None = None  # the last reference state's errors (1, n_b)

    @property
    def enabled(self) -> bool:
        """Whether the tracker applies the prior."""
        return bool(self.cfg.enabled)

    # ------------------------------------------------------------------ kinematics
    def link_poses(self, q_out: FloatArray) -> FloatArray:
        """Poses (N, n_b, 4, 4) of links 1..n_b in the base frame for joints ``q_out`` (N, n_b)."""
        N, n = q_out.shape
        P = np.broadcast_to(np.eye(4), (N, 4, 4))
        out = np.empty((N, n, 4, 4))
        for k in range(n):
            P = P @ self._placements[k] @ joint_motion_batch(q_out[:, k], bool(self._prismatic[k]))
            out[:, k] = P
        return out

    def _screws(self, poses: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Spatial screws ``(v, w)`` (N, n_b, 3) of the joints at ``poses`` (base frame)."""
        z, p = poses[..., :3, 2], poses[..., :3, 3]
        w = np.where(self._prismatic[None, :, None], 0.0, z)
        v = np.where(self._prismatic[None, :, None], z, np.cross(p, z))
        return v, w

    # ------------------------------------------------------------------ the bound
    def solve(self, E: FloatArray, q: FloatArray) -> PriorSolution:
        """The errors in the box that explain states ``E`` (N, 4, 4) at readings ``q`` (n,) best.

        Gauss-Newton on ``r(e) = [t_G / t_bound; log3(R_G) / r_bound]``, ``e`` clamped into the
        box after each step, from ``e = 0`` (``prior.iterations`` steps). A cloud (N > 1) is
        solved around one of its states (the one nearest its mean position): the others take
        one step from that state's ``e`` with its Jacobian (``prior.warm_start``), those still
        outside then ``refine_iterations`` steps of their own. That state (and a single state)
        starts from the last such solution (``refine_iterations``), or from zero when that ends
        outside.
        """
        E = np.asarray(E, dtype=np.float64).reshape(-1, 4, 4)
        N, n = E.shape[0], self.kin.n_out
        q_out = np.asarray(q, dtype=np.float64)[:n]
        T_inv = inverse_batch(E @ self.kin.nb_pose(q))  # (T_bminus_nb)^-1 of each state
        cfg = self.cfg
        if N == 1 and cfg.warm_start:
            return self._reference(T_inv, q_out)
        if not cfg.warm_start:
            return self._solve(T_inv, q_out, np.zeros((N, n)), cfg.iterations)
        # the state nearest the cloud's mean position (T_inv's translation is -R^T p)
        p = np.einsum("nji,nj->ni", T_inv[:, :3, :3], -T_inv[:, :3, 3])
        ref = int(np.argmin(np.linalg.norm(p - p.mean(axis=0), axis=1)))
        e_ref = self._reference(T_inv[ref : ref + 1], q_out).e
        poses = self.link_poses(q_out[None] + e_ref)  # (1, n, 4, 4)
        G = poses[:, -1] @ T_inv
        r = self._residual(G)
        J = self._jacobian(poses, G[ref : ref + 1])[0]  # (6, n_free), the reference's
        JtJ = J.T @ J + cfg.damping * np.eye(J.shape[1])
        e = np.repeat(e_ref, N, axis=0)
        e[:, self._free] += np.linalg.solve(JtJ, -J.T @ r.T).T
        e[:, self._free] = np.clip(
            e[:, self._free], -self.bound[self._free], self.bound[self._free]
        )
        sol = self._evaluate(T_inv, q_out, e)
        out = ~sol.inside
        if out.any():  # their own Gauss-Newton steps from there
            own = self._solve(T_inv[out], q_out, e[out], cfg.refine_iterations)
            better = own.excess < sol.excess[out]
            idx = np.flatnonzero(out)[better]
            for mine, theirs in (
                (sol.e, own.e),
                (sol.G, own.G),
                (sol.translation, own.translation),
                (sol.rotation, own.rotation),
                (sol.excess, own.excess),
            ):
                mine[idx] = theirs[better]
        return sol

    def _reference(self, T_inv: FloatArray, q_out: FloatArray) -> PriorSolution:
        """The solution of one state.

        ``refine_iterations`` from the last such solution when that ends inside the bound, else
        ``iterations`` from zero.
        """
        cfg = self.cfg
        if self._hint is not None:
            sol = self._solve(T_inv, q_out, self._hint, cfg.refine_iterations)
            if sol.inside[0]:
                self._hint = sol.e
                return sol
        sol = self._solve(T_inv, q_out, np.zeros((1, self.kin.n_out)), cfg.iterations)
        self._hint = sol.e
        return sol

    def _residual(self, G: FloatArray) -> FloatArray:
        """(N, 6) ``[t_G / t_bound; log3(R_G) / r_bound]`` of residuals ``G`` (N, 4, 4)."""
        cfg = self.cfg
        return np.concatenate(
            (
                G[:, :3, 3] / cfg.hand_eye_translation_bound,
                log3_batch(G[:, :3, :3]) / cfg.hand_eye_rotation_bound,
            ),
            axis=1,
        )

    def _jacobian(self, poses: FloatArray, G: FloatArray) -> FloatArray:
        """(N, 6, n_free) derivative of :meth:`_residual` w.r.t. the free errors.

        Left perturbation ``FK(q + e + d_k) = exp(d_k S_k) FK(q + e)`` by the spatial screw
        ``S_k = (v_k, w_k)`` at ``poses`` (N, n_b, 4, 4): ``d t = w_k x t + v_k``,
        ``d log3(R) = J_l^-1(log3 R) w_k``.
        """
        cfg = self.cfg
        t, w = G[:, :3, 3], log3_batch(G[:, :3, :3])
        v_s, w_s = self._screws(poses)
        J_t = (np.cross(w_s, t[:, None, :]) + v_s) / cfg.hand_eye_translation_bound
        J_w = np.einsum("nij,nkj->nki", left_jacobian_inverse_batch(w), w_s)
        J = np.concatenate((J_t, J_w / cfg.hand_eye_rotation_bound), axis=2)
        return np.swapaxes(J, 1, 2)[:, :, self._free]

    def _evaluate(self, T_inv: FloatArray, q_out: FloatArray, e: FloatArray) -> PriorSolution:
        """The residual ``G`` and its size for errors ``e`` (N, n_b)."""
        cfg = self.cfg
        G = self.link_poses(q_out[None] + e)[:, -1] @ T_inv
        trans = np.linalg.norm(G[:, :3, 3], axis=1)
        rot = np.linalg.norm(log3_batch(G[:, :3, :3]), axis=1)
        excess = np.maximum(
            trans / cfg.hand_eye_translation_bound, rot / cfg.hand_eye_rotation_bound
        )
        return PriorSolution(e, G, trans, rot, excess)

    def _solve(
        self, T_inv: FloatArray, q_out: FloatArray, e: FloatArray, iterations: int
    ) -> PriorSolution:
        """:meth:`solve`'s Gauss-Newton for ``(T_bminus_nb)^-1`` (N, 4, 4) from ``e`` (N, n_b)."""
        cfg = self.cfg
        e = e.copy()
        eye = cfg.damping * np.eye(int(self._free.sum()))[None]
        lo, hi = -self.bound[self._free], self.bound[self._free]
        for _ in range(iterations):
            poses = self.link_poses(q_out[None] + e)
            G = poses[:, -1] @ T_inv
            J = self._jacobian(poses, G)
            r = self._residual(G)
            JtJ = np.swapaxes(J, 1, 2) @ J + eye
            step = np.linalg.solve(JtJ, -np.einsum("nji,nj->ni", J, r)[..., None])[..., 0]
            e[:, self._free] = np.clip(e[:, self._free] + step, lo, hi)
        return self._evaluate(T_inv, q_out, e)

    def inside(self, E: FloatArray, q: FloatArray) -> BoolArray:
        """(N,) whether each state ``E`` (N, 4, 4) is possible at readings ``q``."""
        return self.solve(E, q).inside

    def project(self, E: FloatArray, q: FloatArray) -> tuple[FloatArray, BoolArray]:
        """States ``E`` (N, 4, 4) moved onto the bound; ``(E', moved (N,))``; inside ones kept."""
        E = np.array(E, dtype=np.float64).reshape(-1, 4, 4)
        sol = self.solve(E, q)
        moved = ~sol.inside
        if not moved.any():
            return E, moved
        cfg = self.cfg
        G = sol.G[moved]
        t, w = G[:, :3, 3], log3_batch(G[:, :3, :3])
        t = (
            t
            * np.minimum(
                1.0, cfg.hand_eye_translation_bound / np.maximum(sol.translation[moved], 1e-300)
            )[:, None]
        )
        w = (
            w
            * np.minimum(
                1.0, cfg.hand_eye_rotation_bound / np.maximum(sol.rotation[moved], 1e-300)
            )[:, None]
        )
        G_b = np.tile(np.eye(4), (len(G), 1, 1))
        G_b[:, :3, :3] = exp3_batch(w)
        G_b[:, :3, 3] = t
        q_out = np.asarray(q, dtype=np.float64)[: self.kin.n_out]
        T_nb = self.link_poses(q_out[None] + sol.e[moved])[:, -1]
        # T_bminus_nb = G^-1 FK(q + e): the state whose residual is the shortened G
        E[moved] = inverse_batch(G_b) @ T_nb @ inverse(self.kin.nb_pose(q))
        return E, moved
