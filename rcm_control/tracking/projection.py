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
from rcm_control.linalg import exp6_batch, inverse
from rcm_control.tracking.markers import merge_touching
from rcm_control.tracking.model import ToolModel

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]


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
    perp = p0 - np.einsum("ni,ni->n", p0, d)[:, None] * d
    A = np.einsum("ni,ni->n", perp, perp) - radius * radius
    valid = A > 0.0
    scale = radius / np.sqrt(np.where(valid, A, 1.0))
    cross = np.cross(perp, d)
    out = np.empty((T_c_nb.shape[0], 2, 2))
    for s, sign in enumerate((1.0, -1.0)):
        k = scale[:, None] * perp - sign * cross
        F, G = k[:, 0] / cam.fx, k[:, 1] / cam.fy
        D = -k[:, 2] + F * cam.cx + G * cam.cy
        flip = np.where(D < 0.0, -1.0, 1.0)
        F, G, D = F * flip, G * flip, D * flip
        out[:, s, 0] = D / np.hypot(F, G)
        out[:, s, 1] = np.arctan2(G, F)
    return out, valid


class ToolProjection:
    """The tool model of the tracker, seen by the stereo pair through the calibrated hand-eye.

    Args:
        kin: kinematics (markers and shaft from the tool file).
        cam: the rectified stereo pair.
        T_c_bminus: (4, 4) calibrated hand-eye (camera <- base).
        markers: the marker discs' radius and visibility threshold.
        image_margin: [px] expected markers project this far inside the image.
        merge_margin: [px] two discs' image ellipses this close are expected as one blob.
    """

    def __init__(
        self,
        kin: PsmKinematics,
        cam: StereoCamera,
        T_c_bminus: FloatArray,
        markers: MarkerGeometry,
        image_margin: float,
        merge_margin: float,
    ) -> None:
        self.kin, self.cam, self.T_c_bminus = kin, cam, T_c_bminus
        self.markers = markers
        self.image_margin, self.merge_margin = image_margin, merge_margin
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
    ) -> tuple[FloatArray, BoolArray]:
        """Pixels (N, M, 2) and expected-visible mask (N, M) of the markers for one eye.

        Expected: facing the eye (cos above ``min_cos``, None: ``marker_min_cos``), inside the
        image, and not hidden (``hidden`` (N, M) and ``cosv`` (N, M) when already computed for
        this eye). Touching discs are merged into the one blob detected.
        """
        min_cos = self.markers.marker_min_cos if min_cos is None else min_cos
        eye = np.array([offset, 0.0, 0.0])
        P = view.points
        if hidden is None:
            cosv_e, hidden_e = self.facing_and_hidden(view, eye[None], min_cos=min_cos)
            cosv, hidden = cosv_e[0], hidden_e[0]
        cosv = self.facing(view, offset) if cosv is None else cosv
        uv = self.cam.project_eye(P, offset)
        vis = (cosv > min_cos) & self.cam.in_image(uv, self.image_margin) & ~hidden
        return merge_touching(
            uv,
            vis,
            P - eye,
            view.normals,
            cosv,
            self.markers.marker_radius,
            self.cam.fx,
            self.merge_margin,
        )

    def shaft_lines(self, T_c_nb: FloatArray, offset: float) -> tuple[FloatArray, BoolArray]:
        """:func:`shaft_lines` of the tool's shaft for the eye at ``offset`` [m]."""
        return shaft_lines(T_c_nb, self.model.shaft_radius, self.cam, offset)
