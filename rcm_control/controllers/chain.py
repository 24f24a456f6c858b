r"""Vectorised forward kinematics and body Jacobians of a :class:`PsmKinematics` chain.

The controllers and the simulator step thousands of episodes at once, so they need FK and
Jacobians over a leading batch axis, which Pinocchio does not offer. :class:`BatchChain` is built
from the same modified-DH rows as the Pinocchio model (``JointSpec.placement``) and is tested
against it to 1e-12; one configuration (B = 1, the controller node's case) goes to that Pinocchio
model itself, whose FK and tip Jacobian cost a few microseconds where the batch code's small-array
numpy calls cost hundreds. Joint ``i`` (1-based) turns about, or slides along, the z axis of frame
``link<i>``, whose origin lies on that axis, so the body Jacobian column of a frame F is

.. math:: J_i = \begin{bmatrix} R_F^T (z_i \times (p_F - o_i)) \\ R_F^T z_i \end{bmatrix}
   \text{ (revolute)}, \qquad \begin{bmatrix} R_F^T z_i \\ 0 \end{bmatrix} \text{ (prismatic)}.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt
import pinocchio as pin

from rcm_control.exceptions import ConfigError, ShapeError
from rcm_control.kinematics import PsmKinematics

FloatArray = npt.NDArray[np.float64]

_I4 = np.eye(4)

#: Index of the insertion joint and of the roll joint in the out-of-view chain (paper order).
PITCH, INSERTION, ROLL = 1, 2, 3


def _pose_from_columns(C: FloatArray) -> FloatArray:
    """(B, 4, 4) poses from their columns (4, 3, B) (x, y, z axes and origin)."""
    T = np.empty((C.shape[2], 4, 4))
    T[:, :3, :] = C.transpose(2, 1, 0)
    T[:, 3, :3] = 0.0
    T[:, 3, 3] = 1.0
    return T


class ChainFrames:
    """FK of a batch of configurations, kept as the columns of the link poses.

    Args:
        columns: (m + 1, 4, 3, B) x, y, z axes and origin of link0..link m in the base frame.
        tooltip: (4, 4) tool-tip offset after link m.

    Attributes (computed on first use):
        links: (B, m + 1, 4, 4) poses of link0..link m in the base frame.
        tip: (B, 4, 4) pose of the tool tip in the base frame.
        tip_jacobian: (B, 6, n) body Jacobian of the tool tip when the FK pass gave it (B = 1),
            else None (:meth:`BatchChain.tip_jacobian` computes it).
    """

    def __init__(
        self,
        columns: FloatArray,
        tooltip: FloatArray,
        tip: FloatArray | None = None,
        tip_jacobian: FloatArray | None = None,
    ) -> None:
        self.columns = columns
        self.tooltip = tooltip
        self.tip_jacobian = tip_jacobian
        self._links: FloatArray | None = None
        self._tip: FloatArray | None = tip
        self._link: dict[int, FloatArray] = {}

    @property
    def links(self) -> FloatArray:
        """(B, m + 1, 4, 4) link poses."""
        if self._links is None:
            C = self.columns
            L = np.empty((C.shape[3], C.shape[0], 4, 4))
            L[:, :, :3, :] = C.transpose(3, 0, 2, 1)
            L[:, :, 3, :3] = 0.0
            L[:, :, 3, 3] = 1.0
            self._links = L
        return self._links

    def link(self, k: int) -> FloatArray:
        """(B, 4, 4) pose of link k (without building every link pose)."""
        if self._links is not None:
            return self._links[:, k]
        if k not in self._link:
            self._link[k] = _pose_from_columns(self.columns[k])
        return self._link[k]

    @property
    def tip(self) -> FloatArray:
        """(B, 4, 4) tool-tip pose: the last link times the tool-tip offset."""
        if self._tip is None:
            Wm, X = self.columns[-1], self.tooltip
            C = np.zeros((4, 3, Wm.shape[2]))
            C[3] = Wm[3]
            tmp = np.empty_like(Wm[0])
            for j in range(4):
                for k in range(3):
                    if X[k, j] != 0.0:
                        np.multiply(Wm[k], X[k, j], out=tmp)
                        C[j] += tmp
            self._tip = _pose_from_columns(C)
        return self._tip

    def select(self, keep: npt.NDArray[np.intp] | npt.NDArray[np.bool_]) -> ChainFrames:
        """The frames of the configurations ``keep`` (indices or a mask over B)."""
        return ChainFrames(self.columns[..., keep], self.tooltip)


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
        # B = 1: the Pinocchio model, with data of its own (kin.data stays the model's)
        self._model, self._data = kin.model, kin.model.createData()
        self._link_fids = tuple(kin.frame_ids[f"link{i}"] for i in range(kin.n + 1))
        self._tip_fid = kin.frame_ids["tool_tip"]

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
        batch it is in (no matrix kernels whose blocking depends on B). One configuration (B = 1,
        the controller node's case) takes one Pinocchio pass instead (:meth:`_forward_one`).

        Returns:
            Link poses (B, upto + 1, 4, 4); ``tip`` is only meaningful when ``upto == n``.
        """
        m = self.n if upto is None else upto
        B = q.shape[0]
        if B == 1:
            return self._forward_one(q, m)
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
        return ChainFrames(W, self.tooltip)

    def _forward_one(self, q: FloatArray, m: int) -> ChainFrames:
        """:meth:`forward` for B = 1 (the controller node's case): one Pinocchio pass.

        The same model as the batch code (equal to 1e-12, tested), at a tenth of the cost; it
        also gives the tool tip's body Jacobian (``tip_jacobian``, when ``m == n``).
        """
        model, data = self._model, self._data
        q_full = np.zeros(self.n)  # joints after m do not move links 0..m
        q_full[: q.shape[1]] = q[0]
        pin.computeJointJacobians(model, data, q_full)  # FK and the joint Jacobians
        pin.updateFramePlacements(model, data)
        oMf = data.oMf
        W = np.empty((m + 1, 4, 3, 1))
        for i, f in enumerate(self._link_fids[: m + 1]):
            W[i, :, :, 0] = oMf[f].homogeneous[:3, :].T
        if m < self.n:  # only the links are meaningful (as in the batch code)
            return ChainFrames(W, self.tooltip)
        tip = oMf[self._tip_fid].homogeneous[None]
        J = pin.getFrameJacobian(model, data, self._tip_fid, pin.ReferenceFrame.LOCAL)[None]
        return ChainFrames(W, self.tooltip, tip, J)

    def tip_jacobian(self, frames: ChainFrames) -> FloatArray:
        """Body Jacobian (B, 6, n) of the tool tip of ``frames`` (from :meth:`forward` with all joints).

        The one the FK pass gave when it gave one, else :meth:`jacobian`.
        """
        if frames.tip_jacobian is not None:
            return frames.tip_jacobian
        return self.jacobian(frames, frames.tip, self.n)

    def _axes(self, links: FloatArray | ChainFrames, joints: int) -> tuple[FloatArray, FloatArray]:
        """Joint axes z_i and origins o_i (joints, 3, B) of links 1..``joints``."""
        if isinstance(links, ChainFrames):
            C = links.columns[1 : joints + 1]
            return C[:, 2], C[:, 3]
        L = links[:, 1 : joints + 1, :3]
        return L[..., 2].transpose(1, 2, 0), L[..., 3].transpose(1, 2, 0)

    def _linear_columns(
        self, links: FloatArray | ChainFrames, T_base_frame: FloatArray, joints: int
    ) -> tuple[FloatArray, FloatArray]:
        """Per joint the frame-origin velocity v and angular velocity w (joints, 3, B), base frame."""
        z, o = self._axes(links, joints)
        r = T_base_frame[:, :3, 3].T - o  # (joints, 3, B): joint origin to frame origin
        v = np.empty_like(z)
        v[:, 0] = z[:, 1] * r[:, 2] - z[:, 2] * r[:, 1]
        v[:, 1] = z[:, 2] * r[:, 0] - z[:, 0] * r[:, 2]
        v[:, 2] = z[:, 0] * r[:, 1] - z[:, 1] * r[:, 0]
        w = np.array(z)
        pri = self.prismatic[:joints]
        v[pri] = z[pri]
        w[pri] = 0.0
        return v, w

    def jacobian(
        self, links: FloatArray | ChainFrames, T_base_frame: FloatArray, joints: int
    ) -> FloatArray:
        """Body Jacobian (B, 6, joints) of a frame w.r.t. joints 1..``joints``.

        Args:
            links: :meth:`forward`'s frames, or their link poses (B, >= joints + 1, 4, 4).
            T_base_frame: (B, 4, 4) pose of the frame (on the chain after those joints).
            joints: how many leading joints.
        """
        v, w = self._linear_columns(links, T_base_frame, joints)
        R = T_base_frame[:, :3, :3]
        J = np.empty((T_base_frame.shape[0], 6, joints))
        for i in range(3):  # row i of R^T x = column i of R dotted with x
            r0, r1, r2 = R[:, 0, i], R[:, 1, i], R[:, 2, i]
            J[:, i] = (r0 * v[:, 0] + r1 * v[:, 1] + r2 * v[:, 2]).T
            J[:, 3 + i] = (r0 * w[:, 0] + r1 * w[:, 1] + r2 * w[:, 2]).T
        return J

    def world_jacobian(
        self, links: FloatArray | ChainFrames, T_base_frame: FloatArray, joints: int
    ) -> FloatArray:
        """Base-aligned Jacobian (B, 6, joints) (Pinocchio ``LOCAL_WORLD_ALIGNED``).

        Rows: velocity of the frame origin and angular velocity, both in the base frame.
        """
        v, w = self._linear_columns(links, T_base_frame, joints)
        J = np.empty((T_base_frame.shape[0], 6, joints))
        J[:, :3] = v.transpose(2, 1, 0)
        J[:, 3:] = w.transpose(2, 1, 0)
        return J

    def paper_coordinates(self, q: FloatArray) -> FloatArray:
        """Batched :meth:`PsmKinematics.paper_coordinates`: (B, 4) with q3 = RCM-to-link-4 [m]."""
        qp = np.array(q[:, : self.n_out])
        qp[:, INSERTION] += self.shaft_offset
        return qp
