"""Kinematic plant: the true joints of the simulated robot and the readings it reports.

Readings are ``q_read = q_true - bias``; the paper's protocol biases only the out-of-view joints
(in-view joints are known through tracking), an optional in-view bias is allowed for later
studies. A step integrates the commanded velocities for ``dt`` and holds the joint limits; the
pose follows by FK of the true joints.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import numpy.typing as npt

from rcm_control.controllers.base import check_dt
from rcm_control.exceptions import InputError, JointLimitError
from rcm_control.kinematics import PsmKinematics
from rcm_control.validation import as_transform, as_vector

FloatArray = npt.NDArray[np.float64]


def integrate_joints(
    q: FloatArray, qdot: FloatArray, dt: float, lower: FloatArray, upper: FloatArray
) -> FloatArray:
    """``clip(q + qdot dt, lower, upper)`` for (n,) or (B, n) arrays (the plant's motion)."""
    return np.clip(q + qdot * dt, lower, upper)


class KinematicPlant:
    """One simulated PSM.

    Args:
        kin: the (true) kinematic model.
        q_true: (n,) initial true joints, inside the limits.
        out_of_view_bias: (n_b,) reading bias of joints 1..n_b [rad, m] (``q_read = q_true - bias``).
        in_view_bias: (n - n_b,) reading bias of the in-view joints (default 0).
        jaw: initial jaw angle [rad], or None for no jaw.
        T_c_b: (4, 4) true base pose in the camera frame (default identity).

    Raises:
        ShapeError, NonFiniteError: malformed arrays. JointLimitError: q_true outside the limits.
    """

    def __init__(
        self,
        kin: PsmKinematics,
        q_true: Any,
        out_of_view_bias: Any,
        in_view_bias: Any | None = None,
        jaw: float | None = None,
        T_c_b: Any | None = None,
    ) -> None:
        self.kin = kin
        self._q = np.array(kin.check_q(q_true, "q_true", check_limits=True))
        bias = np.zeros(kin.n)
        bias[: kin.n_out] = as_vector(out_of_view_bias, kin.n_out, "out_of_view_bias")
        if in_view_bias is not None:
            bias[kin.n_out :] = as_vector(in_view_bias, kin.n_in, "in_view_bias")
        self.bias = bias
        self.T_c_b = np.eye(4) if T_c_b is None else as_transform(T_c_b, "T_c_b")
        self._jaw: float | None = None
        if jaw is not None:
            if kin.jaw is None:
                raise InputError(f"jaw={jaw!r} given but the model {kin.name} has no jaw")
            j = float(as_vector([jaw], 1, "jaw")[0])
            if not kin.jaw.lower <= j <= kin.jaw.upper:
                raise JointLimitError(kin.jaw.name, j, kin.jaw.lower, kin.jaw.upper)
            self._jaw = j
        self.t = 0.0

    @property
    def q_true(self) -> FloatArray:
        """(n,) true joints (a copy)."""
        return self._q.copy()

    @property
    def q_read(self) -> FloatArray:
        """(n,) joint readings ``q_true - bias``."""
        return self._q - self.bias

    @property
    def jaw(self) -> float | None:
        """True jaw angle [rad] (None without a jaw)."""
        return self._jaw

    def step(self, qdot: Any, dt: float, jaw_rate: float = 0.0) -> None:
        """Apply joint velocities (n,) [rad/s, m/s] (and a jaw rate [rad/s]) for ``dt`` [s].

        Joints stop at their limits.

        Raises:
            ShapeError, NonFiniteError: malformed qdot. InputError: bad dt.
        """
        v = as_vector(qdot, self.kin.n, "qdot")
        dt = check_dt(dt)
        self._q = integrate_joints(self._q, v, dt, self.kin.lower, self.kin.upper)
        if self._jaw is not None and self.kin.jaw is not None:
            rate = float(as_vector([jaw_rate], 1, "jaw_rate")[0])
            self._jaw = float(
                np.clip(self._jaw + rate * dt, self.kin.jaw.lower, self.kin.jaw.upper)
            )
        self.t += dt

    def true_pose(self, frame: str = "tool_tip") -> FloatArray:
        """``T_c_frame`` (4, 4) of the true chain in the camera frame."""
        return self.T_c_b @ self.kin.frame_pose(self._q, frame)
