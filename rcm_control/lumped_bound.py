r"""Which lumped-error transforms the arm can produce: the physical bound on ``T_bminus_bplus``.

The lumped transform (eq. 3, :func:`rcm_control.lumped_error.lumped_transform`) is

.. math:: E = H \, FK_{n_b}(\tilde q + e)\, FK_{n_b}(\tilde q)^{-1}

with ``e`` the out-of-view joint-reading errors (yaw, pitch, insertion, roll; each within
``joint_error_max``) and ``H = T_bminus_b`` the hand-eye calibration's error, whose log
``(v [m], w [rad])`` lies in the ellipsoid ``|v / t_max|^2 + |w / r_max|^2 <= 1``. At readings
``q`` an estimate ``E`` is *plausible* when some ``e`` in the box leaves an ``H`` in that
ellipsoid. :meth:`LumpedBound.check` finds the ``e`` in the box that makes ``H`` smallest in
the ellipsoid's norm (a bounded least-squares problem in ``n_out`` unknowns with Pinocchio's
``log6``, its Jacobian ``Jlog6`` and the link-n_b Jacobian) and compares that norm with 1.

A tool turned half a turn about its shaft needs a roll error of ``e4 +- pi``: outside any
roll bound below ``pi - |e4|``. The tracker never outputs an implausible estimate
(:class:`rcm_control.tracking.tracker.LumpedErrorTracker`) and its initialisation discards
implausible candidates.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt
import pinocchio as pin
from scipy.optimize import least_squares

from rcm_control.config import param
from rcm_control.exceptions import ConfigError
from rcm_control.kinematics import PsmKinematics
from rcm_control.validation import as_transform

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class LumpedBoundConfig:
    """How wrong the readings and the hand-eye can be (group ``lumped_bound`` of the tracker)."""

    joint_error_max: tuple[float, ...] = param(
        "[rad or m] largest out-of-view reading error per joint (yaw, pitch, insertion, roll)",
        1e-9,
        math.pi,
    )
    hand_eye_translation_max: float = param(
        "[m] semi-axis of the hand-eye error ellipsoid, translation (log of T_bminus_b)", 1e-6, 1.0
    )
    hand_eye_rotation_max: float = param(
        "[rad] semi-axis of the hand-eye error ellipsoid, rotation", 1e-6, math.pi
    )
    solver_tolerance: float = param(
        "[-] relative tolerance of the bounded least-squares solve", 1e-15, 1e-2
    )
    max_evaluations: int = param("[-] most residual evaluations of that solve", 1, 10000)


@dataclass(frozen=True)
class BoundCheck:
    """One :meth:`LumpedBound.check`.

    Attributes:
        plausible: ``violation <= 1``: some reading error in the box explains ``E``.
        violation: the smallest hand-eye error's norm in the ellipsoid's units (1 = on it).
        joint_error: (n_out,) the reading errors of that explanation [rad or m].
        hand_eye_log: (6,) the log ``(v [m], w [rad])`` of the remaining hand-eye error.
    """

    plausible: bool
    violation: float
    joint_error: FloatArray
    hand_eye_log: FloatArray


class LumpedBound:
    """The set of plausible lumped transforms of one arm and tool.

    Args:
        kin: kinematics (link n_b and the out-of-view joints).
        cfg: the bounds; ``joint_error_max`` has one entry per out-of-view joint.

    Raises:
        ConfigError: ``joint_error_max`` of the wrong length.
    """

    def __init__(self, kin: PsmKinematics, cfg: LumpedBoundConfig) -> None:
        if len(cfg.joint_error_max) != kin.n_out:
            raise ConfigError(
                "lumped_bound.joint_error_max",
                list(cfg.joint_error_max),
                f"needs one entry per out-of-view joint ({kin.n_out})",
            )
        self.kin, self.cfg = kin, cfg
        self.e_max = np.array(cfg.joint_error_max, dtype=np.float64)
        t, r = cfg.hand_eye_translation_max, cfg.hand_eye_rotation_max
        self._w = np.array([1 / t] * 3 + [1 / r] * 3)  # whitening of log6 (v, w)
        self._model = kin.model
        self._data = kin.model.createData()
        self._fid = kin.frame_ids[f"link{kin.n_out}"]

    def _pose_and_jacobian(self, q: FloatArray) -> tuple[pin.SE3, FloatArray]:
        model, data = self._model, self._data
        pin.computeJointJacobians(model, data, q)
        pin.updateFramePlacements(model, data)
        J = pin.getFrameJacobian(model, data, self._fid, pin.WORLD)[:, : self.kin.n_out]
        return data.oMf[self._fid], J

    def hand_eye_residual(
        self, M: pin.SE3, q: FloatArray, e: FloatArray
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """The whitened hand-eye error of reading error ``e`` and its Jacobian.

        Args:
            M: ``E FK_{n_b}(q)`` as an SE3.
            q: (n,) readings (validated).
            e: (n_out,) out-of-view reading errors [rad or m].

        Returns:
            ``(r (6,), J (6, n_out), log6 (6,))``: ``r = W log6(H)`` with
            ``H = M FK_{n_b}(q + e)^-1`` and ``W`` the ellipsoid's whitening, ``J = dr/de``,
            and the unwhitened ``log6(H)`` ``(v [m], w [rad])``.
        """
        q_e = q.copy()
        q_e[: self.kin.n_out] += e
        A, J_w = self._pose_and_jacobian(q_e)
        H = M * A.inverse()
        log = pin.log6(H).vector
        # A(q + e + d) = exp(J_w d) A(q + e)  =>  H(d) = H exp(-J_w d)
        return self._w * log, -self._w[:, None] * (pin.Jlog6(H) @ J_w), log

    def check(self, E: Any, q: Any, start: FloatArray | None = None) -> BoundCheck:
        """Whether ``E`` (4, 4) ``T_bminus_bplus`` is plausible at the readings ``q`` (n,).

        ``start`` (n_out,): the solve's first reading error, e.g. the previous check's
        ``joint_error`` (clipped to the box; None: zero). The solve is local: a start that ends
        implausible is tried again from zero (the roll enters periodically, and a start half a
        turn away can stop on the box's edge).

        Raises:
            ShapeError, NonFiniteError: a bad transform or readings.
        """
        E = as_transform(E, "T_bminus_bplus")
        q = self.kin.check_q(q, "q_read")
        zero = np.zeros(self.kin.n_out)
        M = pin.SE3(E) * self._pose_and_jacobian(q)[0]
        if start is None:
            return self._solve(M, q, zero)
        warm = self._solve(M, q, np.clip(start, -self.e_max, self.e_max))
        return warm if warm.plausible else self._solve(M, q, zero)

    def _solve(self, M: pin.SE3, q: FloatArray, e0: FloatArray) -> BoundCheck:
        """The bounded least-squares solve for ``M = E FK_{n_b}(q)`` from ``e0`` (n_out,)."""
        last: dict[bytes, tuple[FloatArray, FloatArray, FloatArray]] = {}

        def at(e: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
            key = e.tobytes()
            if key not in last:  # the solver asks for r and J at the same e
                last.clear()
                last[key] = self.hand_eye_residual(M, q, e)
            return last[key]

        tol = self.cfg.solver_tolerance
        sol = least_squares(
            lambda e: at(e)[0],
            e0,
            jac=lambda e: at(e)[1],
            bounds=(-self.e_max, self.e_max),
            method="trf",
            xtol=tol,
            ftol=tol,
            gtol=tol,
            max_nfev=self.cfg.max_evaluations,
        )
        r, _, log = at(sol.x)
        violation = float(np.linalg.norm(r))
        return BoundCheck(violation <= 1.0, violation, sol.x.copy(), log)
