r"""Vectorised forward kinematics and body Jacobians of a :class:`PsmKinematics` chain.

The controllers and the simulator step thousands of episodes at once, so they need FK and
Jacobians over a leading batch axis, which Pinocchio does not offer. :class:`BatchChain` is built
from the same modified-DH rows as the Pinocchio model (``JointSpec.placement``) and is tested
against it to 1e-12. Joint ``i`` (1-based) turns about, or slides along, the z axis of frame
``link<i>``, whose origin lies on that axis, so the body Jacobian column of a frame F is

.. math:: J_i = \begin{bmatrix} R_F^T (z_i \times (p_F - o_i)) \\ R_F^T z_i \end{bmatrix}
   \text{ (revolute)}, \qquad \begin{bmatrix} R_F^T z_i \\ 0 \end{bmatrix} \text{ (prismatic)}.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from rcm_control.exceptions import ConfigError, ShapeError
from rcm_control.kinematics import PsmKinematics

FloatArray = npt.NDArray[np.float64]

_I4 = np.eye(4)

#: Index of the insertion joint and of the roll joint in the out-of-view chain (paper order).
PITCH, INSERTION, ROLL = 1, 2, 3


def _cross(a: FloatArray, b: FloatArray) -> FloatArray:
    """Cross products over the last axis (np.cross is slow on small stacked arrays)."""
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    out[..., 0] = a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1]
    out[..., 1] = a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2]
    out[..., 2] = a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]
    return out


@dataclass(frozen=True)
class ChainFrames:
    """FK of a batch of configurations.

    Attributes:
        links: (B, n + 1, 4, 4) poses of link0..link n in the base frame.
        tip: (B, 4, 4) pose of the tool tip in the base frame.
    """

    links: FloatArray
    tip: FloatArray


class BatchChain:
    """Batched FK/Jacobians for one kinematic model (the read chain or the true chain).

    Args:
        kin: the model; the out-of-view chain must be the paper's yaw, pitch, insertion, roll.

    Raises:
        ConfigError: the out-of-view chain is not (revolute, revolute, prismatic, revolute).
    """

    def __init__(self, kin: PsmKinematics) -> None:
        types = tuple(j.type for j in kin.joints[: kin.n_out])
        if types != ("revolute", "revolute", "prismatic", "revolute"):
            raise ConfigError(
                "kinematics.n_out_of_view",
                kin.n_out,
                f"out-of-view joint types {types} are not "
                "(revolute, revolute, prismatic, revolute) as the paper's decomposition needs",
            )
        self.kin = kin
        self.n, self.n_out, self.n_in = kin.n, kin.n_out, kin.n_in
        self.placements = np.array([j.placement() for j in kin.joints])  # (n, 4, 4)
        self.prismatic = np.array(kin.is_prismatic)
        self._prismatic = tuple(bool(x) for x in kin.is_prismatic)
        # the modified-DH rows: RotX(alpha) TransX(a) RotZ(theta0 [+ q]) TransZ(d0 [+ q])
        rev = [j.type == "revolute" for j in kin.joints]
        self._revolute_col = np.array(rev)[:, None]  # (n, 1)
        self._theta0 = np.array(
            [j.theta + (j.offset if r else 0.0) for j, r in zip(kin.joints, rev, strict=True)]
        )
        self._d0 = tuple(
            j.d + (0.0 if r else j.offset) for j, r in zip(kin.joints, rev, strict=True)
        )
        self._ca = tuple(math.cos(j.alpha) for j in kin.joints)
        self._sa = tuple(math.sin(j.alpha) for j in kin.joints)
        self._has_alpha = tuple(j.alpha != 0.0 for j in kin.joints)
        self._a = tuple(j.a for j in kin.joints)
        self.tooltip = np.array(kin.tooltip_offset)
        self.shaft_offset = kin.shaft_offset

    def check_batch(self, q: FloatArray, name: str = "q") -> FloatArray:
        """Validate a (B, n) batch of joint vectors.

        Raises:
            ShapeError: wrong shape.
        """
        arr = np.asarray(q, dtype=np.float64)
        if arr.ndim != 2 or arr.shape[1] != self.n:
            raise ShapeError(name, (-1, self.n), arr.shape)
        return arr

    def forward(self, q: FloatArray, upto: int | None = None) -> ChainFrames:
        """FK of joints 1..``upto`` (default all) for a batch ``q`` (B, n).

        Closed form of the modified-DH rows on the columns of the link poses: each row
        ``RotX(alpha) TransX(a) RotZ(theta) TransZ(d)`` updates the columns (3, B) of the previous
        pose with elementwise products only, so every episode's bits are independent of the
        batch it is in (no matrix kernels whose blocking depends on B).

        Returns:
            Link poses (B, upto + 1, 4, 4); ``tip`` is only meaningful when ``upto == n``.
        """
        m = self.n if upto is None else upto
        B = q.shape[0]
        # W[i, j]: column j (x, y, z axis, origin) of link i, one (3, B) array per column.
        W = np.empty((m + 1, 4, 3, B))
        W[0] = _I4[:3].T[:, :, None]
        qt = q[:, :m].T  # (m, B)
        angle = np.where(
            self._revolute_col[:m], qt + self._theta0[:m, None], self._theta0[:m, None]
        )
        c_all, s_all = np.cos(angle), np.sin(angle)
        u1 = np.empty((3, B))
        tmp = np.empty((3, B))
        for i in range(m):
            c0, c1, c2, t = W[i]
            n0, n1, n2, nt = W[i + 1]
            ca, sa, a = self._ca[i], self._sa[i], self._a[i]
            if self._has_alpha[i]:  # RotX(alpha): u1 = ca c1 + sa c2, n2 = ca c2 - sa c1
                np.multiply(c1, ca, out=u1)
                np.multiply(c2, sa, out=tmp)
                u1 += tmp
                np.multiply(c2, ca, out=n2)
                np.multiply(c1, sa, out=tmp)
                n2 -= tmp
            else:
                u1[:] = c1
                n2[:] = c2
            if a != 0.0:  # TransX(a)
                np.multiply(c0, a, out=nt)
                nt += t
            else:
                nt[:] = t
            ct, st = c_all[i], s_all[i]  # RotZ(theta): n0 = ct c0 + st u1, n1 = ct u1 - st c0
            np.multiply(c0, ct, out=n0)
            np.multiply(u1, st, out=tmp)
            n0 += tmp
            np.multiply(u1, ct, out=n1)
            np.multiply(c0, st, out=tmp)
            n1 -= tmp
            if self._prismatic[i]:  # TransZ(d0 + q)
                np.multiply(n2, q[:, i] + self._d0[i], out=tmp)
                nt += tmp
            elif self._d0[i] != 0.0:
                np.multiply(n2, self._d0[i], out=tmp)
                nt += tmp
        links = np.empty((B, m + 1, 4, 4))
        links[:, :, :3, :] = W.transpose(3, 0, 2, 1)
        links[:, :, 3, :3] = 0.0
        links[:, :, 3, 3] = 1.0
        tip = np.empty((B, 4, 4))
        X = self.tooltip
        Wm = W[m]
        for j in range(4):
            col = tip[:, :3, j].T  # (3, B) view
            col[:] = 0.0 if j < 3 else Wm[3]
            for k in range(3):
                if X[k, j] != 0.0:
                    np.multiply(Wm[k], X[k, j], out=tmp)
                    col += tmp
        tip[:, 3, :3] = 0.0
        tip[:, 3, 3] = 1.0
        return ChainFrames(links, tip)

    def jacobian(self, links: FloatArray, T_base_frame: FloatArray, joints: int) -> FloatArray:
        """Body Jacobian (B, 6, joints) of a frame w.r.t. joints 1..``joints``.

        Args:
            links: (B, >= joints + 1, 4, 4) link poses from :meth:`forward`.
            T_base_frame: (B, 4, 4) pose of the frame (on the chain after those joints).
            joints: how many leading joints.
        """
        if links.shape[0] == 1:  # the same operations on 2-D views (same bits, less indexing)
            L, T = links[0], T_base_frame[0]
            z1, o1 = L[1 : joints + 1, :3, 2], L[1 : joints + 1, :3, 3]
            prismatic = self.prismatic[:joints, None]
            v1 = np.where(prismatic, z1, _cross(z1, T[None, :3, 3] - o1))
            w1 = np.where(prismatic, 0.0, z1)
            Rt1 = T[:3, :3].T
            J1 = np.empty((1, 6, joints))
            J1[0, :3] = Rt1 @ v1.T
            J1[0, 3:] = Rt1 @ w1.T
            return J1
        z = links[:, 1 : joints + 1, :3, 2]  # (B, k, 3) joint axes in the base frame
        o = links[:, 1 : joints + 1, :3, 3]
        p = T_base_frame[:, None, :3, 3]
        v = np.where(self.prismatic[None, :joints, None], z, _cross(z, p - o))
        w = np.where(self.prismatic[None, :joints, None], 0.0, z)
        Rt = np.swapaxes(T_base_frame[:, :3, :3], -1, -2)
        J = np.empty((links.shape[0], 6, joints))
        J[:, :3] = Rt @ np.swapaxes(v, -1, -2)
        J[:, 3:] = Rt @ np.swapaxes(w, -1, -2)
        return J

    def world_jacobian(
        self, links: FloatArray, T_base_frame: FloatArray, joints: int
    ) -> FloatArray:
        """Base-aligned Jacobian (B, 6, joints) (Pinocchio ``LOCAL_WORLD_ALIGNED``).

        Rows: velocity of the frame origin and angular velocity, both in the base frame.
        """
        z = links[:, 1 : joints + 1, :3, 2]
        o = links[:, 1 : joints + 1, :3, 3]
        p = T_base_frame[:, None, :3, 3]
        v = np.where(self.prismatic[None, :joints, None], z, _cross(z, p - o))
        w = np.where(self.prismatic[None, :joints, None], 0.0, z)
        return np.concatenate((np.swapaxes(v, -1, -2), np.swapaxes(w, -1, -2)), axis=1)

    def paper_coordinates(self, q: FloatArray) -> FloatArray:
        """Batched :meth:`PsmKinematics.paper_coordinates`: (B, 4) with q3 = RCM-to-link-4 [m]."""
        qp = np.array(q[:, : self.n_out])
        qp[:, INSERTION] += self.shaft_offset
        return qp
