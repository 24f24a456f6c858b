r"""What a tracker state shows the cameras: markers expected per eye and the shaft's contour lines.

reference/tracking.md 1.1 (the lumped-error formulation) and the predicted features of 1.4
(points) and 1.5 (shaft lines). A state is the lumped transform ``E = T_bminus_bplus`` and the
in-view corrections ``c`` (wrist pitch, wrist yaw, jaw); a model point on link k is seen at

.. math:: p^c = T^c_{b-}\, E\, FK_{1..n_b}(\tilde q)\, FK_{n_b..k}(\tilde q_{in} + c)\, p^k

A marker is expected in an eye when its disc faces the eye (:class:`MarkerGeometry`'s
``marker_min_cos``, or a fit's own threshold), projects inside the image, and neither its centre
nor its rim is hidden by another part of the tool; discs that touch in the image are expected as
the one blob the detector finds (:func:`~rcm_control.tracking.markers.merge_touching`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from rcm_control.camera import MarkerGeometry, StereoCamera
from rcm_control.kinematics import PsmKinematics
from rcm_control.linalg import exp6_batch, inverse, skew_batch
from rcm_control.tracking.markers import ObservedMerge, merge_touching
from rcm_control.tracking.model import ToolModel

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]
IntArray = npt.NDArray[np.intp]


@dataclass(frozen=True)
class View:
    """States seen from the left camera.

    Holds ``T_c_nb`` (N, 4, 4), marker points and normals (N, M, 3), and the in-view frames
    ``T_nb_link`` of :meth:`ToolModel.in_view_frames`.
    """

    T_c_nb: FloatArray
    points: FloatArray
    normals: FloatArray
    frames: dict[int, FloatArray]


def perturb(E: FloatArray, A: FloatArray, xi: FloatArray) -> FloatArray:
    """``E A exp(xi) A^{-1}``: body perturbations ``xi`` (N, 6) of the imaginary link n_b."""
    return E @ A @ exp6_batch(xi) @ inverse(A)


def shaft_lines(
    T_c_nb: FloatArray, radius: float, cam: StereoCamera, eye_offset: float = 0.0
) -> tuple[FloatArray, BoolArray]:
    r"""Image lines ``(rho, theta)`` (N, 2, 2) of the shaft's occluding contours, batched.

    The shaft is the cylinder of ``radius`` about z of link n_b. With axis point p0, direction d
    (in the eye's frame), ``p_perp = p0 - (d.p0) d`` and ``A = |p_perp|^2 - R^2``, the tangent
    planes through the optical centre have normals ``k = (R / sqrt(A)) p_perp -+ p_perp x d``;
    in pixels ``F = k1/fx, G = k2/fy, D = -k3 + F cx + G cy`` (signs flipped so D >= 0),
    ``rho = D / |(F, G)|``, ``theta = atan2(G, F)``: the line ``u cos(theta) + v sin(theta) = rho``.

    Returns:
        ``(lines, valid)``; valid (N,) is False when the camera is inside the cylinder.
    """
    p0 = T_c_nb[:, :3, 3] - np.array([eye_offset, 0.0, 0.0])
    d = T_c_nb[:, :3, 2]
    dp = (p0 * d).sum(axis=1)
    perp = p0 - dp[:, None] * d
    A = (perp * perp).sum(axis=1) - radius * radius
    valid = A > 0.0
    scale = radius / np.sqrt(np.where(valid, A, 1.0))
    cross = np.cross(perp, d)
    sign = np.array([1.0, -1.0])[None, :, None]  # the two contours
    k = scale[:, None, None] * perp[:, None] - sign * cross[:, None]  # (N, 2, 3)
    F, G = k[..., 0] / cam.fx, k[..., 1] / cam.fy
    D = -k[..., 2] + F * cam.cx + G * cam.cy
    flip = np.where(D < 0.0, -1.0, 1.0)
    F, G, D = F * flip, G * flip, D * flip
    out = np.stack((D / np.hypot(F, G), np.arctan2(G, F)), axis=-1)
    return out, valid


def pixel_jacobian(cam: StereoCamera, P_c: FloatArray, eye_offset: float = 0.0) -> FloatArray:
    """Derivatives (..., 2, 3) of :meth:`StereoCamera.project_eye` at points (..., 3) [px/m]."""
    X = P_c[..., 0] - eye_offset
    inv_z = 1.0 / P_c[..., 2]
    J = np.zeros((*P_c.shape[:-1], 2, 3))
    J[..., 0, 0] = cam.fx * inv_z
    J[..., 0, 2] = -cam.fx * X * inv_z * inv_z
    J[..., 1, 1] = cam.fy * inv_z
    J[..., 1, 2] = -cam.fy * P_c[..., 1] * inv_z * inv_z
    return J


def shaft_lines_jacobian(
    T_c_nb: FloatArray, radius: float, cam: StereoCamera, eye_offsets: FloatArray
) -> tuple[FloatArray, BoolArray, FloatArray]:
    """:func:`shaft_lines` of one pose (4, 4) per eye and their derivatives by its body twist.

    The twist ``[v; w]`` moves the pose to ``T_c_nb exp(xi)``: the axis point by ``R v``, the
    axis direction by ``R (w x z)``; the rest is the chain rule through :func:`shaft_lines`.

    Args:
        T_c_nb: (4, 4) link-n_b pose in the left camera.
        radius: shaft radius [m].
        cam: the stereo pair.
        eye_offsets: (E,) x of the eyes in the left camera frame [m].

    Returns:
        ``(lines (E, 2, 2), valid (E,), J (E, 2, 2, 6))``, ``J[e, s, 0]`` = d rho,
        ``J[e, s, 1]`` = d theta of contour s; NaN lines where not valid.
    """
    R = T_c_nb[:3, :3]
    n_eyes = len(eye_offsets)
    p0 = T_c_nb[None, :3, 3] - np.outer(eye_offsets, [1.0, 0.0, 0.0])  # (E, 3)
    d = R[:, 2]
    dp0 = np.zeros((3, 6))
    dp0[:, :3] = R
    dd = np.zeros((3, 6))
    dd[:, 3:] = -R @ skew_batch(np.array([0.0, 0.0, 1.0]))  # R (w x z) = -R [z]x w
    dp = p0 @ d  # (E,)
    perp = p0 - dp[:, None] * d  # (E, 3)
    d_dp = p0 @ dd + d @ dp0  # (E, 6)
    dperp = dp0[None] - d[None, :, None] * d_dp[:, None, :] - dp[:, None, None] * dd[None]
    A = (perp * perp).sum(axis=1) - radius * radius  # (E,)
    valid = A > 0.0
    A = np.where(valid, A, 1.0)
    dA = 2.0 * np.einsum("ei,eip->ep", perp, dperp)
    scale = radius / np.sqrt(A)
    dscale = (-0.5 * scale / A)[:, None] * dA  # (E, 6)
    cross = perp @ skew_batch(d).T  # perp x d
    dcross = np.swapaxes(np.swapaxes(dperp, 1, 2) @ skew_batch(d).T, 1, 2) - skew_batch(perp) @ dd
    sign = np.array([1.0, -1.0])[None, :, None]  # the two contours
    k = scale[:, None, None] * perp[:, None] - sign * cross[:, None]  # (E, 2, 3)
    dk = (
        perp[:, None, :, None] * dscale[:, None, None, :]
        + scale[:, None, None, None] * dperp[:, None]
        - sign[..., None] * dcross[:, None]
    )  # (E, 2, 3, 6)
    F, G = k[..., 0] / cam.fx, k[..., 1] / cam.fy
    dF, dG = dk[..., 0, :] / cam.fx, dk[..., 1, :] / cam.fy
    D = -k[..., 2] + F * cam.cx + G * cam.cy
    dD = -dk[..., 2, :] + dF * cam.cx + dG * cam.cy
    flip = np.where(D < 0.0, -1.0, 1.0)
    F, G, D = F * flip, G * flip, D * flip
    dF, dG, dD = dF * flip[..., None], dG * flip[..., None], dD * flip[..., None]
    h2 = F * F + G * G
    h = np.sqrt(h2)
    lines = np.stack((D / h, np.arctan2(G, F)), axis=-1)
    J = np.stack(
        (
            dD / h[..., None]
            - (D / (h2 * h))[..., None] * (F[..., None] * dF + G[..., None] * dG),
            (F[..., None] * dG - G[..., None] * dF) / h2[..., None],
        ),
        axis=2,
    )
    lines[~valid] = np.nan
    J[~valid] = 0.0
    assert lines.shape == (n_eyes, 2, 2)
    return lines, valid, J


class ToolProjection:
    """The tool model of the tracker, seen by the stereo pair through the calibrated hand-eye.

    Args:
        kin: kinematics (markers and shaft from the tool file).
        cam: the rectified stereo pair.
        T_c_bminus: (4, 4) calibrated hand-eye (camera <- base).
        markers: the marker discs' radius and visibility threshold.
        image_margin: [px] expected markers project this far inside the image.
        merge_margin: [px] two discs' image ellipses this close are expected as one blob.
        observed_merge: how the frame's detections decide the merge of discs a little farther
            apart (:func:`~rcm_control.tracking.markers.merge_touching`; None: they do not).
    """

    def __init__(
        self,
        kin: PsmKinematics,
        cam: StereoCamera,
        T_c_bminus: FloatArray,
        markers: MarkerGeometry,
        image_margin: float,
        merge_margin: float,
        observed_merge: ObservedMerge | None = None,
    ) -> None:
        self.kin, self.cam, self.T_c_bminus = kin, cam, T_c_bminus
        self.markers = markers
        self.image_margin, self.merge_margin = image_margin, merge_margin
        self.observed_merge = observed_merge
        self.model = ToolModel(kin)
        #: Optical centres (2, 3) of the left and right eye in the left camera frame [m].
        self.eyes = np.array([[0.0, 0.0, 0.0], [cam.baseline, 0.0, 0.0]])

    def view(self, E: FloatArray, c: FloatArray, q: FloatArray, jaw: float) -> View:
        """Link-n_b poses, marker points and normals of states ``(E (N, 4, 4), c (N, .))``."""
        A = self.kin.nb_pose(q)
        T_c_nb = self.T_c_bminus @ E @ A
        q_in = q[self.kin.n_out :][None, :] + c[:, : self.kin.n_in]
        frames = self.model.in_view_frames(q_in, jaw + c[:, -1])
        pts, nrm = self.model.markers_in(T_c_nb, frames)
        return View(T_c_nb, pts, nrm, frames)

    @staticmethod
    def facing(view: View, offset: float) -> FloatArray:
        """Cos (N, M) of the angle between each marker's normal and its ray to the eye."""
        to_eye = np.array([offset, 0.0, 0.0]) - view.points
        return (view.normals * to_eye).sum(axis=2) / np.linalg.norm(to_eye, axis=2)

    def facing_and_hidden(
        self,
        view: View,
        eyes: FloatArray,
        parts: list[tuple[FloatArray, FloatArray, float]] | None = None,
        min_cos: float | None = None,
    ) -> tuple[list[FloatArray], BoolArray]:
        """Per eye (rows of ``eyes`` (E, 3)) the facing cos (N, M), and hidden (E, N, M).

        Only markers that face an eye in some state (cos above ``min_cos``, None:
        ``marker_min_cos``) get the occlusion test (``parts``: the states'
        :meth:`ToolModel.cylinders`, if computed). A marker is hidden when its centre or a rim
        point of its disc is (:meth:`ToolModel.disc_hidden`).
        """
        min_cos = self.markers.marker_min_cos if min_cos is None else min_cos
        cosv = [self.facing(view, float(eye[0])) for eye in eyes]
        candidates = np.logical_or.reduce([c > min_cos for c in cosv]).any(axis=0)
        hidden = self.model.disc_hidden(
            view.points,
            view.normals,
            self.markers.marker_radius,
            view.T_c_nb,
            view.frames,
            eyes,
            parts,
            candidates,
        )
        return cosv, hidden

    def expected(
        self,
        view: View,
        offset: float,
        min_cos: float | None = None,
        hidden: Any = None,
        cosv: FloatArray | None = None,
        detections: FloatArray | None = None,
    ) -> tuple[FloatArray, BoolArray]:
        """Pixels (N, M, 2) and expected-visible mask (N, M) of the markers for one eye.

        Expected: facing the eye (cos above ``min_cos``, None: ``marker_min_cos``), inside the
        image, and not hidden (``hidden`` (N, M) and ``cosv`` (N, M) when already computed for
        this eye). Touching discs are merged into the one blob detected (:meth:`merged`, with
        this eye's ``detections`` (K, 2) when given).
        """
        uv, vis, cosv = self.visible(view, offset, min_cos, hidden, cosv)
        return self.merged(uv, vis, view.points, view.normals, cosv, offset, detections)

    def visible(
        self,
        view: View,
        offset: float,
        min_cos: float | None = None,
        hidden: Any = None,
        cosv: FloatArray | None = None,
    ) -> tuple[FloatArray, BoolArray, FloatArray]:
        """:meth:`expected` before the merge of touching discs: pixels, mask, facing cos (N, M)."""
        min_cos = self.markers.marker_min_cos if min_cos is None else min_cos
        if hidden is None:
            eye = np.array([[offset, 0.0, 0.0]])
            cosv_e, hidden_e = self.facing_and_hidden(view, eye, min_cos=min_cos)
            cosv, hidden = cosv_e[0], hidden_e[0]
        cosv = self.facing(view, offset) if cosv is None else cosv
        uv = self.cam.project_eye(view.points, offset)
        vis = (cosv > min_cos) & self.cam.in_image(uv, self.image_margin) & ~hidden
        return uv, vis, cosv

    def merged(
        self,
        uv: FloatArray,
        vis: BoolArray,
        points: FloatArray,
        normals: FloatArray,
        cosv: FloatArray,
        offset: float,
        detections: FloatArray | None = None,
    ) -> tuple[FloatArray, BoolArray]:
        """:func:`~rcm_control.tracking.markers.merge_touching` of :meth:`visible`'s markers.

        ``points`` and ``normals`` (N, M, 3) in the left camera frame, ``cosv`` (N, M) for the
        eye at ``offset`` [m]; ``detections`` (K, 2) that eye's detected markers (None: the
        model's merges only).
        """
        rel = points - np.array([offset, 0.0, 0.0])
        radius, fx, margin = self.markers.marker_radius, self.cam.fx, self.merge_margin
        observed = self.observed_merge
        seen = max(margin, observed.margin) if observed and detections is not None else margin
        extra = (detections, observed)
        if uv.shape[0] == 1:  # one state: merge_touching's own bound is the candidates' test
            return merge_touching(uv, vis, rel, normals, cosv, radius, fx, margin, *extra)
        sub = self._merge_candidates(uv, vis, rel, radius * fx, seen)
        if sub is None:
            return merge_touching(uv, vis, rel, normals, cosv, radius, fx, margin, *extra)
        if sub.size < 2:
            return uv, vis
        uv_s, vis_s = merge_touching(
            uv[:, sub], vis[:, sub], rel[:, sub], normals[:, sub], cosv[:, sub], radius, fx,
            margin, *extra,
        )  # fmt: skip
        if vis_s is vis[:, sub] or np.array_equal(vis_s, vis[:, sub]):
            return uv, vis
        uv, vis = uv.copy(), vis.copy()
        uv[:, sub], vis[:, sub] = uv_s, vis_s
        return uv, vis

    @staticmethod
    def _merge_candidates(
        uv: FloatArray, vis: BoolArray, rel: FloatArray, radius_px_m: float, margin: float
    ) -> IntArray | None:
        """Markers (K,) that may touch another one in some state (None: not decided, use all).

        Two discs touch only where their centres come within the sum of their image radii
        (``radius fx / z``) plus ``margin``; over N states their distance is at least the one
        at the states' mean less both spreads (the farthest state from the mean), so the pairs
        beyond that bound merge in no state, and the merge of the rest is unchanged.
        """
        seen = vis.any(axis=0)
        if seen.sum() < 2:
            return np.flatnonzero(seen)
        idx = np.flatnonzero(seen)
        u = uv[:, idx]
        z = rel[:, idx, 2]
        if not (np.isfinite(u).all() and (z > 0.0).all()):
            return None
        ref = u.mean(axis=0)  # (K, 2)
        du = u - ref
        spread = np.sqrt((du * du).sum(axis=2).max(axis=0))  # (K,)
        r_max = radius_px_m / z.min(axis=0)
        gap = ref[:, None, :] - ref[None, :, :]
        dist = np.sqrt((gap * gap).sum(axis=2))
        reach = r_max[:, None] + r_max[None, :] + margin + spread[:, None] + spread[None, :]
        near = dist < reach
        np.fill_diagonal(near, False)
        return idx[near.any(axis=1)]

    def shaft_lines(self, T_c_nb: FloatArray, offset: float) -> tuple[FloatArray, BoolArray]:
        """:func:`shaft_lines` of the tool's shaft for the eye at ``offset`` [m]."""
        return shaft_lines(T_c_nb, self.model.shaft_radius, self.cam, offset)
