r"""The one copy of the SE(3)/SO(3) math: pose errors, adjoints, interpolation, pseudo-inverses.

Conventions: a transform ``T_a_b`` (4x4, float64) is the pose of frame b in frame a, so
``T_a_c = T_a_b @ T_b_c``. Twists are ordered ``[v; w]`` (linear first), as in Pinocchio and
the paper. Pinocchio supplies log/exp and adjoints; nothing here re-derives them.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
import pinocchio as pin

FloatArray = npt.NDArray[np.float64]

#: Relative singular-value cut-off of the undamped pseudo-inverse.
PINV_RCOND = 1e-10


def make_transform(R: FloatArray, p: FloatArray) -> FloatArray:
    """Build a 4x4 transform from a 3x3 rotation and a 3-vector [m]."""
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = p
    return T


def inverse(T_a_b: FloatArray) -> FloatArray:
    """Return ``T_b_a`` for a rigid transform ``T_a_b`` (4x4)."""
    R, p = T_a_b[:3, :3], T_a_b[:3, 3]
    return make_transform(R.T, -R.T @ p)


def adjoint(T_a_b: FloatArray) -> FloatArray:
    r"""6x6 adjoint mapping a twist ``[v; w]`` in frame b to frame a (Pinocchio ``SE3.action``)."""
    return np.asarray(pin.SE3(T_a_b).action)


def log3(R: FloatArray) -> FloatArray:
    """Axis-angle vector [rad] (3,) of a rotation matrix."""
    return np.asarray(pin.log3(R))


def exp3(w: FloatArray) -> FloatArray:
    """Rotation matrix of an axis-angle vector [rad]."""
    return np.asarray(pin.exp3(np.asarray(w, dtype=np.float64)))


def log6(T: FloatArray) -> FloatArray:
    """Body twist ``[v; w]`` (6,) with ``exp6(log6(T)) = T``."""
    return np.asarray(pin.log6(T).vector)


def exp6(xi: FloatArray) -> FloatArray:
    """4x4 transform of a twist ``[v; w]`` (Pinocchio ``exp6``)."""
    return np.asarray(pin.exp6(np.asarray(xi, dtype=np.float64)).homogeneous)


def pose_error(T_c_current: FloatArray, T_c_goal: FloatArray) -> FloatArray:
    r"""Displacement from the goal to the current pose, both in frame c (the paper's Delta p, Delta w).

    Returns:
        (6,) ``[p_current - p_goal; log3(R_current R_goal^T)]`` in frame c [m, rad].
    """
    dp = T_c_current[:3, 3] - T_c_goal[:3, 3]
    dw = log3(T_c_current[:3, :3] @ T_c_goal[:3, :3].T)
    return np.concatenate((dp, dw))


def rotation_angle(R: FloatArray) -> float:
    """Angle [rad] of a rotation matrix, in [0, pi]."""
    return float(np.linalg.norm(pin.log3(R)))  # exact near 0, unlike arccos of the trace


def position_orientation_error(T_a: FloatArray, T_b: FloatArray) -> tuple[float, float]:
    """Distance [m] and rotation angle [rad] between two poses."""
    return (
        float(np.linalg.norm(T_a[:3, 3] - T_b[:3, 3])),
        rotation_angle(T_a[:3, :3].T @ T_b[:3, :3]),
    )


def interpolate(T_start: FloatArray, T_end: FloatArray, s: float) -> FloatArray:
    """Pose at fraction ``s`` in [0, 1]: position linear, orientation slerp."""
    p = (1.0 - s) * T_start[:3, 3] + s * T_end[:3, 3]
    R = T_start[:3, :3] @ exp3(s * log3(T_start[:3, :3].T @ T_end[:3, :3]))
    return make_transform(R, p)


def damped_pinv(J: FloatArray, damping: float = 0.0) -> FloatArray:
    r"""Pseudo-inverse of ``J`` (m x n), damped least squares when ``damping`` > 0.

    .. math:: J^{\dagger} = J^T (J J^T + \lambda^2 I)^{-1}

    With ``damping == 0`` the SVD pseudo-inverse with cut-off :data:`PINV_RCOND`.
    """
    if damping <= 0.0:
        return np.linalg.pinv(J, rcond=PINV_RCOND)
    m, n = J.shape
    lam2 = damping * damping
    if m <= n:
        return J.T @ np.linalg.solve(J @ J.T + lam2 * np.eye(m), np.eye(m))
    return np.linalg.solve(J.T @ J + lam2 * np.eye(n), J.T)


def mean_rotation(Rs: FloatArray, weights: FloatArray, iterations: int = 8) -> FloatArray:
    r"""Weighted Karcher mean on SO(3) of rotations ``Rs`` (N, 3, 3) with ``weights`` (N,).

    Gauss-Newton on the tangent space of the current estimate, started at the heaviest member.
    """
    w = np.asarray(weights, dtype=np.float64)
    w = w / w.sum()
    R = Rs[int(np.argmax(w))].copy()
    for _ in range(iterations):
        rel = np.einsum("ji,njk->nik", R, Rs)  # R^T R_n
        tangent = np.array([log3(r) for r in rel])
        step = w @ tangent
        R = R @ exp3(step)
        if np.linalg.norm(step) < 1e-12:
            break
    return R
