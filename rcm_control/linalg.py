r"""The one copy of the SE(3)/SO(3) math: pose errors, adjoints, interpolation, pseudo-inverses.

Conventions: a transform ``T_a_b`` (4x4, float64) is the pose of frame b in frame a, so
``T_a_c = T_a_b @ T_b_c``. Twists are ordered ``[v; w]`` (linear first), as in Pinocchio and
the paper. Pinocchio supplies log/exp and adjoints; nothing here re-derives them.
"""

from __future__ import annotations

from collections.abc import Callable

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


def mean_rotation(Rs: FloatArray, weights: FloatArray, iterations: int = 8) -> FloatArray:
    r"""Weighted Karcher mean on SO(3) of rotations ``Rs`` (N, 3, 3) with ``weights`` (N,).

    Gauss-Newton on the tangent space of the current estimate, started at the heaviest member.
    """
    w = np.asarray(weights, dtype=np.float64)
    w = w / w.sum()
    R = Rs[int(np.argmax(w))].copy()
    for _ in range(iterations):
        rel = np.einsum("ji,njk->nik", R, Rs)  # R^T R_n
        tangent = log3_batch(rel)
        step = w @ tangent
        R = R @ exp3(step)
        if np.linalg.norm(step) < 1e-12:
            break
    return R


def quat_to_matrix(q_xyzw: FloatArray) -> FloatArray:
    """Rotation matrix of a unit quaternion given as (x, y, z, w) (the ROS field order)."""
    x, y, z, w = (float(c) for c in q_xyzw)
    return np.asarray(pin.Quaternion(w, x, y, z).toRotationMatrix())


def matrix_to_quat(R: FloatArray) -> tuple[float, float, float, float]:
    """Unit quaternion (x, y, z, w) of a rotation matrix.

    The matrix goes to Pinocchio in column-major (Fortran) order: its ``Quaternion(R)`` constructor
    (eigenpy 3.13) leaks the column-major copy it makes of a row-major array, about 80 bytes a
    call, which at the mock PSM's 400 poses/s was its whole memory growth (1.8 MB/min).
    """
    q = pin.Quaternion(np.asfortranarray(R, dtype=np.float64))
    q.normalize()
    return float(q.x), float(q.y), float(q.z), float(q.w)


# ---------------------------------------------------------------------- batched (leading axes)
# Stacked versions of the functions above for arrays of shape (..., 4, 4) / (..., 3, 3), used by
# the vectorised simulator and controllers (Pinocchio has no batched SO(3) API). Each one is
# tested against its single-pose counterpart above.

#: Below this angle [rad] log3/exp3 use their Taylor series.
_SMALL_ANGLE = 1e-6
#: Within this distance [rad] of pi, log3 takes the axis from the symmetric part of R.
_NEAR_PI = 1e-3


def skew_batch(w: FloatArray) -> FloatArray:
    """Skew-symmetric matrices (..., 3, 3) of vectors (..., 3)."""
    S = np.zeros((*w.shape[:-1], 3, 3))
    S[..., 0, 1], S[..., 0, 2] = -w[..., 2], w[..., 1]
    S[..., 1, 0], S[..., 1, 2] = w[..., 2], -w[..., 0]
    S[..., 2, 0], S[..., 2, 1] = -w[..., 1], w[..., 0]
    return S


def inverse_batch(T_a_b: FloatArray) -> FloatArray:
    """Stacked :func:`inverse`: ``T_b_a`` (..., 4, 4)."""
    Rt = np.swapaxes(T_a_b[..., :3, :3], -1, -2)
    out = np.zeros_like(T_a_b)
    out[..., :3, :3] = Rt
    out[..., :3, 3] = -np.einsum("...ij,...j->...i", Rt, T_a_b[..., :3, 3])
    out[..., 3, 3] = 1.0
    return out


def adjoint_batch(T_a_b: FloatArray) -> FloatArray:
    """Stacked :func:`adjoint` (..., 6, 6): ``[[R, [p]x R], [0, R]]`` for twists ``[v; w]``."""
    R, p = T_a_b[..., :3, :3], T_a_b[..., :3, 3]
    Ad = np.zeros((*T_a_b.shape[:-2], 6, 6))
    Ad[..., :3, :3] = R
    Ad[..., 3:, 3:] = R
    Ad[..., :3, 3:] = skew_batch(p) @ R
    return Ad


def log3_batch(R: FloatArray) -> FloatArray:
    """Stacked :func:`log3`: axis-angle vectors (..., 3) [rad] of rotations (..., 3, 3).

    One rotation (1, 3, 3), the controller node's case, goes to :func:`log3` (Pinocchio, equal
    to 1e-12, tested): one call instead of the two dozen small-array ones below.
    """
    if R.shape[:-2] == (1,):
        return log3(R[0])[None]
    s = np.empty((*R.shape[:-2], 3))
    s[..., 0] = R[..., 2, 1] - R[..., 1, 2]
    s[..., 1] = R[..., 0, 2] - R[..., 2, 0]
    s[..., 2] = R[..., 1, 0] - R[..., 0, 1]
    s *= 0.5  # sin(theta) * axis
    tr = R[..., 0, 0] + R[..., 1, 1] + R[..., 2, 2]
    return _log3_from(s, tr, lambda near: R[near])


def _log3_from(
    s: FloatArray, tr: FloatArray, rotations: Callable[[npt.NDArray[np.bool_]], FloatArray]
) -> FloatArray:
    """log3 from ``s = sin(theta) axis`` (..., 3) and the trace (...) of R.

    ``rotations(mask)`` returns the rotations (k, 3, 3) of the entries within ``_NEAR_PI`` of pi,
    whose axis comes from the symmetric part of R.
    """
    c = np.clip(0.5 * (tr - 1.0), -1.0, 1.0)
    sin_t = np.sqrt(np.add.reduce(s * s, axis=-1))
    theta = np.arctan2(sin_t, c)
    small = theta < _SMALL_ANGLE
    scale = np.where(small, 1.0 + theta**2 / 6.0, theta / np.where(small, 1.0, np.sin(theta)))
    w = scale[..., None] * s
    near_pi = theta > np.pi - _NEAR_PI
    if np.any(near_pi):
        Rn, cn, sn, tn = rotations(near_pi), c[near_pi], s[near_pi], theta[near_pi]
        B = 0.5 * (Rn + np.swapaxes(Rn, -1, -2)) - cn[:, None, None] * np.eye(3)  # (1-c) u u^T
        k = np.argmax(np.diagonal(B, axis1=-2, axis2=-1), axis=-1)
        col = B[np.arange(len(k)), :, k]
        u = col / np.linalg.norm(col, axis=-1, keepdims=True)
        sign = np.where(np.einsum("ni,ni->n", u, sn) < 0.0, -1.0, 1.0)
        w[near_pi] = (sign * tn)[:, None] * u
    return w


def rotation_times_transpose_batch(Ra: FloatArray, Rb: FloatArray) -> FloatArray:
    """``Ra @ Rb^T`` (..., 3, 3) as one broadcast product and one sum.

    Faster than a stacked matmul of 3x3 matrices, and each entry's bits do not depend on the batch.
    """
    return np.add.reduce(Ra[..., :, None, :] * Rb[..., None, :, :], axis=-1)


def exp3_batch(w: FloatArray) -> FloatArray:
    """Stacked :func:`exp3` (Rodrigues): rotations (..., 3, 3) of axis-angle vectors (..., 3)."""
    theta = np.linalg.norm(w, axis=-1)
    small = theta < _SMALL_ANGLE
    ts = np.where(small, 1.0, theta)
    a = np.where(small, 1.0 - theta**2 / 6.0, np.sin(ts) / ts)
    b = np.where(small, 0.5 - theta**2 / 24.0, (1.0 - np.cos(ts)) / ts**2)
    K = skew_batch(w)
    return np.eye(3) + a[..., None, None] * K + b[..., None, None] * (K @ K)


def pose_error_batch(T_c_current: FloatArray, T_c_goal: FloatArray) -> FloatArray:
    """Stacked :func:`pose_error`: (..., 6) ``[p - p_goal; log3(R R_goal^T)]`` in frame c."""
    e = np.empty((*np.broadcast_shapes(T_c_current.shape, T_c_goal.shape)[:-2], 6))
    np.subtract(T_c_current[..., :3, 3], T_c_goal[..., :3, 3], out=e[..., :3])
    e[..., 3:] = log3_batch(
        rotation_times_transpose_batch(T_c_current[..., :3, :3], T_c_goal[..., :3, :3])
    )
    return e


def position_orientation_error_batch(
    T_a: FloatArray, T_b: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Stacked :func:`position_orientation_error`: distances [m] and angles [rad], shape (...)."""
    e = pose_error_batch(T_a, T_b)
    return _row_norm(e[..., :3]), _row_norm(e[..., 3:])


def _row_norm(x: FloatArray) -> FloatArray:
    """Norms over the last axis (cheaper than np.linalg.norm on small stacked vectors)."""
    return np.sqrt(np.add.reduce(x * x, axis=-1))


def interpolate_batch(T_start: FloatArray, T_end: FloatArray, s: FloatArray | float) -> FloatArray:
    """Stacked :func:`interpolate`: position linear, orientation slerp, ``s`` broadcast (...)."""
    s = np.asarray(s, dtype=np.float64)
    R0 = T_start[..., :3, :3]
    rel = log3_batch(np.swapaxes(R0, -1, -2) @ T_end[..., :3, :3])
    out = np.zeros(np.broadcast_shapes(T_start.shape, T_end.shape, (*s.shape, 4, 4)))
    out[..., :3, :3] = R0 @ exp3_batch(s[..., None] * rel)
    out[..., :3, 3] = (1.0 - s[..., None]) * T_start[..., :3, 3] + s[..., None] * T_end[..., :3, 3]
    out[..., 3, 3] = 1.0
    return out


def pinv_batch(J: FloatArray, rcond: float = PINV_RCOND) -> FloatArray:
    """Stacked undamped SVD pseudo-inverse (..., n, m) of ``J`` (..., m, n), cut-off ``rcond``.

    ``np.linalg.pinv``'s arithmetic (the same bits, tested) in a third of its calls: on the
    controller's 6 x 4 matrices its wrapper, not the SVD, is most of the cost.
    """
    if J.shape[-1] == 0 or J.shape[-2] == 0:
        return np.linalg.pinv(J, rcond=rcond)
    u, s, vt = np.linalg.svd(J, full_matrices=False)
    large = s > rcond * s[..., :1]  # LAPACK sorts s in descending order: s[..., 0] is the max
    inv_s = np.divide(1.0, s, where=large, out=np.zeros_like(s))
    return np.swapaxes(vt, -1, -2) @ (inv_s[..., None] * np.swapaxes(u, -1, -2))


def exp6_batch(xi: FloatArray) -> FloatArray:
    r"""Transforms (N, 4, 4) of twists ``[v; w]`` (N, 6): the batched :func:`exp6`.

    .. math:: \exp(\xi) = \begin{bmatrix} R(w) & V(w) v \\ 0 & 1 \end{bmatrix},\quad
        R = I + A [w] + B [w]^2,\; V = I + B [w] + C [w]^2

    with ``A = sin t / t``, ``B = (1 - cos t) / t^2``, ``C = (t - sin t) / t^3``, ``t = |w|``.
    """
    v, w = xi[:, :3], xi[:, 3:]
    t = np.linalg.norm(w, axis=1)
    small = t < _SMALL_ANGLE
    ts = np.where(small, 1.0, t)
    t2 = t * t
    A = np.where(small, 1.0 - t2 / 6.0, np.sin(ts) / ts)
    B = np.where(small, 0.5 - t2 / 24.0, (1.0 - np.cos(ts)) / ts**2)
    C = np.where(small, 1.0 / 6.0 - t2 / 120.0, (ts - np.sin(ts)) / ts**3)
    W = skew_batch(w)
    W2 = W @ W
    eye = np.eye(3)[None]
    T = np.zeros((xi.shape[0], 4, 4))
    T[:, :3, :3] = eye + A[:, None, None] * W + B[:, None, None] * W2
    V = eye + B[:, None, None] * W + C[:, None, None] * W2
    T[:, :3, 3] = np.einsum("nij,nj->ni", V, v)
    T[:, 3, 3] = 1.0
    return T


def left_jacobian_inverse_batch(w: FloatArray) -> FloatArray:
    r"""Inverse left Jacobian of SO(3) (..., 3, 3) at axis-angle vectors (..., 3).

    ``d log3(exp([d]x) R) = J_l^{-1}(log3 R) d``, with

    .. math:: J_l^{-1}(w) = I - \tfrac12 [w]_\times + \Big(\frac{1}{\theta^2}
       - \frac{1 + \cos\theta}{2\theta\sin\theta}\Big) [w]_\times^2 .
    """
    theta = np.linalg.norm(w, axis=-1)
    small = theta < _SMALL_ANGLE
    ts = np.where(small, 1.0, theta)
    c = np.where(small, 1.0 / 12.0, 1.0 / ts**2 - (1.0 + np.cos(ts)) / (2.0 * ts * np.sin(ts)))
    # [w]x^2 = w w^T - theta^2 I
    out = c[..., None, None] * (w[..., :, None] * w[..., None, :])
    diag = 1.0 - c * theta**2
    for i in range(3):
        out[..., i, i] += diag
    half = 0.5 * w
    out[..., 0, 1] += half[..., 2]
    out[..., 0, 2] -= half[..., 1]
    out[..., 1, 0] -= half[..., 2]
    out[..., 1, 2] += half[..., 0]
    out[..., 2, 0] += half[..., 1]
    out[..., 2, 1] -= half[..., 0]
    return out


def solve_spd_batch(H: FloatArray, b: FloatArray) -> FloatArray:
    """Solve ``H x = b`` for symmetric positive-definite H (B, m, m) and b (B, m): x (B, m).

    Cholesky ``H = L L^T`` and two triangular solves written with elementwise operations over
    the batch: for the small m of the IK (4 to 6) far fewer operations than one LAPACK call per
    matrix, and each row's bits do not depend on the batch. H must be positive definite (the
    damped normal equations ``J^T J + lambda^2 I`` are); a non-positive pivot gives NaN.
    """
    m = b.shape[-1]
    L = np.zeros_like(H)
    for j in range(m):
        Lj = L[:, j, :j]
        ljj = np.sqrt(H[:, j, j] - np.add.reduce(Lj * Lj, axis=-1))
        L[:, j, j] = ljj
        if j + 1 < m:
            below = H[:, j + 1 :, j] - np.add.reduce(L[:, j + 1 :, :j] * Lj[:, None, :], axis=-1)
            L[:, j + 1 :, j] = below / ljj[:, None]
    y = np.empty_like(b)
    for i in range(m):  # L y = b
        y[:, i] = (b[:, i] - np.add.reduce(L[:, i, :i] * y[:, :i], axis=-1)) / L[:, i, i]
    x = np.empty_like(b)
    for i in reversed(range(m)):  # L^T x = y
        x[:, i] = (y[:, i] - np.add.reduce(L[:, i + 1 :, i] * x[:, i + 1 :], axis=-1)) / L[:, i, i]
    return x
