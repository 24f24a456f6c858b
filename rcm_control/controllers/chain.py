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

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import pinocchio as pin

from rcm_control.exceptions import ConfigError, ShapeError
from rcm_control.kinematics import PsmKinematics

FloatArray = npt.NDArray[np.float64]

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
        tip_jacobian: (B, 6, n) body Jacobian of the tool tip when the FK pass gave it (B = 1),
            else None (:meth:`BatchChain.tip_jacobian` computes it).
    """

    links: FloatArray
    tip: FloatArray
    tip_jacobian: FloatArray | None = None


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

        Returns:
            Link poses (B, upto + 1, 4, 4); ``tip`` is only meaningful when ``upto == n``.
        """
        m = self.n if upto is None else upto
        B = q.shape[0]
        if B == 1:
            return self._forward_one(q, m)
        links = np.empty((B, m + 1, 4, 4))
        links[:, 0] = np.eye(4)
        for i in range(m):
            P = links[:, i] @ self.placements[i]  # constant part, then the joint motion
            out = links[:, i + 1]
            if self.prismatic[i]:
                out[:] = P
                out[:, :, 3] += q[:, i, None] * P[:, :, 2]
            else:
                c, s = np.cos(q[:, i])[:, None], np.sin(q[:, i])[:, None]
                out[:, :, 0] = c * P[:, :, 0] + s * P[:, :, 1]
                out[:, :, 1] = c * P[:, :, 1] - s * P[:, :, 0]
                out[:, :, 2:] = P[:, :, 2:]
        tip = links[:, m] @ self.tooltip
        return ChainFrames(links, tip)

    def _forward_one(self, q: FloatArray, m: int) -> ChainFrames:
        """:meth:`forward` for B = 1 (the controller node's case): one Pinocchio pass.

        The same model as the batch code (equal to 1e-12, tested), at a tenth of the cost; it
        also gives the tool tip's body Jacobian (``tip_jacobian``, when ``m == n``).
        """
        model, data = self._model, self._data
        pin.computeJointJacobians(model, data, q[0])  # FK and the joint Jacobians
        pin.updateFramePlacements(model, data)
        oMf = data.oMf
        links = np.array([[oMf[f].homogeneous for f in self._link_fids[: m + 1]]])
        if m < self.n:  # only the links are meaningful (as in the batch code)
            return ChainFrames(links, links[:, m] @ self.tooltip)
        tip = oMf[self._tip_fid].homogeneous[None]
        J = pin.getFrameJacobian(model, data, self._tip_fid, pin.ReferenceFrame.LOCAL)[None]
        return ChainFrames(links, tip, J)

    def tip_jacobian(self, frames: ChainFrames) -> FloatArray:
        """Body Jacobian (B, 6, n) of the tool tip of ``frames`` (from :meth:`forward` with all joints).

        The one the FK pass gave when it gave one, else :meth:`jacobian`.
        """
        if frames.tip_jacobian is not None:
            return frames.tip_jacobian
        return self.jacobian(frames.links, frames.tip, self.n)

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
