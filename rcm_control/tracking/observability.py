r"""How much a start-up's images tell about the in-view corrections: Fisher information.

The tracker's orientation error after a cold start is mostly that of its wrist pitch, wrist yaw
and jaw corrections ``c`` (3,). This module asks what *any* estimator could know about them from
the features of the first frames, at the true state:

- the painted markers the renderer draws, pixel std ``marker_px`` per coordinate and eye;
- the two shaft contour lines per eye, ``(rho, theta)`` with stds ``line_rho_px`` and
  ``line_theta_rad``;
- the jaw outline points (:func:`~rcm_control.tracking.silhouette.jaw_outline`) that no other
  part covers, displaced normal to their projected jaw axis, std ``outline_px``.

Per frame the features ``f(xi, c)`` (``xi`` (6,) the body perturbation of link n_b of the lumped
transform) give the information ``F = J^T S^{-1} J`` (9, 9) with ``J`` by central differences.
Over frames it is accumulated two ways: ``known_E`` adds the correction block of F (the lumped
transform known exactly: the most an estimator can learn), ``free_E`` adds its Schur complement
(the lumped transform unknown in every frame). With the prior ``N(0, sigma_c^2 I)`` of the
tracker's refinement, ``P = (Lambda_0 + I)^{-1}``; the MAP estimate of the true ``c`` is off by
the bias ``-P Lambda_0 c`` plus noise of covariance ``P I P``. Mapped through the tip rotation's
Jacobian ``R_c`` (3, 3), that is the RMS tip-orientation error the corrections alone cause.
It is a reference, not a strict bound: the Bayes-optimal (linearised MAP) estimate with the
tracker's prior, for the bench's true errors. It leaves out the lumped transform's own error,
and it treats the noise as independent across frames, so a tracker using these features and
this prior is expected to do no better, but a lucky run (noise that happens to push towards
the truth) can. :class:`FilteredReference` keeps the lumped transform's error: a linearised
Kalman filter on the same per-frame information whose lumped transform walks as the
tracker's motion model says.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from rcm_control.exceptions import ConfigError
from rcm_control.linalg import log3_batch
from rcm_control.tracking.projection import perturb, shaft_lines
from rcm_control.tracking.render import StereoRenderer
from rcm_control.tracking.silhouette import covered_outline, jaw_outline
from rcm_control.tracking.tracker import LumpedErrorTracker

FloatArray = npt.NDArray[np.float64]

#: Central-difference step of the feature Jacobians [m or rad]: features are smooth, double
#: precision leaves ~1e-10 relative error at this step.
_FD_STEP = 1e-6
#: Unknowns per frame: 6 of the lumped transform, then the corrections.
_N_POSE = 6
#: A projected jaw axis shorter than this [px] (seen end-on) gives no outline direction.
_MIN_PX = 1e-12


@dataclass(frozen=True)
class FeatureNoise:
    """Std of each feature (see the module docstring)."""

    marker_px: float
    line_rho_px: float
    line_theta_rad: float
    outline_px: float

    def __post_init__(self) -> None:
        for name in ("marker_px", "line_rho_px", "line_theta_rad", "outline_px"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0.0):
                raise ConfigError(f"FeatureNoise.{name}", value, "must be a positive number")


class CorrectionInformation:
    """Fisher information of the in-view corrections, accumulated over the frames of a start.

    Args:
        tracker: supplies the model (markers, parts, shaft, hand-eye guess, corrections prior).
        renderer: decides which markers the images show (its own visibility rule).
        noise: feature stds.
    """

    def __init__(
        self, tracker: LumpedErrorTracker, renderer: StereoRenderer, noise: FeatureNoise
    ) -> None:
        self.tracker, self.renderer, self.noise = tracker, renderer, noise
        n_c = tracker.n_corr
        self.prior = np.eye(n_c) / tracker.cfg.fit.correction_prior_sigma**2
        self.known_E = np.zeros((n_c, n_c))
        self.free_E = np.zeros((n_c, n_c))
        self.frames = 0

    # ------------------------------------------------------------------ features
    def features(
        self,
        E: FloatArray,
        c: FloatArray,
        q_read: FloatArray,
        jaw_read: float,
        drawn: npt.NDArray[np.bool_],
        outline: list[tuple[npt.NDArray[np.intp], FloatArray]],
        theta_ref: FloatArray,
    ) -> FloatArray:
        """Whitened feature vectors (N, F) of N states.

        Args:
            E: (N, 4, 4) lumped transforms.
            c: (N, 3) corrections (wrist pitch, wrist yaw, jaw) [rad].
            q_read: (n,) joint readings.
            jaw_read: jaw reading [rad].
            drawn: (2, M) markers drawn in the left / right image.
            outline: per eye, the flat indices of the uncovered outline points and their unit
                image normals (P, 2).
            theta_ref: (2, 2) shaft-line angles [rad] per eye the angles are taken relative to
                (wrapped to (-pi, pi]).
        """
        trk = self.tracker
        view = trk.projection.view(E, c, q_read, jaw_read)
        out, _ = jaw_outline(
            trk.model, view.T_c_nb, view.frames, trk.cfg.likelihood.silhouette_fractions
        )
        N = len(E)
        cols = []
        for eye, offset in enumerate((0.0, trk.cam.baseline)):
            uv = trk.cam.project_eye(view.points[:, drawn[eye]], offset)
            cols.append(uv.reshape(N, -1) / self.noise.marker_px)
            lines, _ = shaft_lines(view.T_c_nb, trk.model.shaft_radius, trk.cam, offset)
            cols.append(lines[:, :, 0] / self.noise.line_rho_px)
            dtheta = np.angle(np.exp(1j * (lines[:, :, 1] - theta_ref[eye])))
            cols.append(dtheta / self.noise.line_theta_rad)
            idx, normal = outline[eye]
            pts = trk.cam.project_eye(out, offset).reshape(N, -1, 2)[:, idx]
            cols.append((pts * normal[None]).sum(axis=-1) / self.noise.outline_px)
        return np.concatenate(cols, axis=1)

    def line_angles(self, E: FloatArray, q_read: FloatArray) -> FloatArray:
        """Shaft-line angles (2, 2) [rad] per eye of the state ``E`` (4, 4)."""
        trk = self.tracker
        T_c_nb = (trk.T_c_bminus @ E @ trk.kin.nb_pose(q_read))[None]
        return np.array(
            [
                shaft_lines(T_c_nb, trk.model.shaft_radius, trk.cam, offset)[0][0, :, 1]
                for offset in (0.0, trk.cam.baseline)
            ]
        )

    def outline_normals(
        self, E: FloatArray, c: FloatArray, q_read: FloatArray, jaw_read: float
    ) -> list[tuple[npt.NDArray[np.intp], FloatArray]]:
        """Per eye: the uncovered outline points inside the image, and their image normals.

        Returns:
            Per eye ``(flat indices (P,), unit normals (P, 2))``: the points the state leaves
            uncovered, and the normal of their projected jaw axis.
        """
        trk = self.tracker
        view = trk.projection.view(E[None], c[None], q_read, jaw_read)
        out, axes = jaw_outline(
            trk.model, view.T_c_nb, view.frames, trk.cfg.likelihood.silhouette_fractions
        )
        parts = trk.model.cylinders(view.T_c_nb, view.frames)
        result = []
        for offset in (0.0, trk.cam.baseline):
            uv = trk.cam.project_eye(out, offset)  # (1, 2, Q, 2)
            covered = covered_outline(parts, trk.cam, uv, offset)[0]  # (2, Q)
            ax = trk.cam.project_eye(axes, offset)[0]  # (2, 2, 2): jaw, pivot/tip, uv
            direction = ax[:, 1] - ax[:, 0]
            direction /= np.maximum(np.linalg.norm(direction, axis=1, keepdims=True), _MIN_PX)
            normal = np.stack((-direction[:, 1], direction[:, 0]), axis=1)  # (2, 2)
            normals = np.broadcast_to(normal[:, None], (*covered.shape, 2))
            ok = ~covered & trk.cam.in_image(uv[0], trk.cfg.likelihood.image_margin)
            result.append((np.flatnonzero(ok.reshape(-1)), normals.reshape(-1, 2)[ok.reshape(-1)]))
        return result

    def drawn_markers(
        self, q_true: FloatArray, jaw_true: float, T_c_b_true: FloatArray
    ) -> npt.NDArray[np.bool_]:
        """(2, M): the markers the renderer draws inside the left / right image."""
        trk = self.tracker
        eyes = []
        for eye, offset in enumerate((0.0, trk.cam.baseline)):
            vm = self.renderer.visible_markers(q_true, jaw_true, T_c_b_true, eye)
            uv = trk.cam.project_eye(vm[:, :3], offset)
            eyes.append((vm[:, 3] > 0.5) & trk.cam.in_image(uv, trk.cfg.likelihood.image_margin))
        return np.array(eyes)

    # ------------------------------------------------------------------ information
    def frame_information(
        self,
        E: FloatArray,
        c: FloatArray,
        q_read: FloatArray,
        jaw_read: float,
        q_true: FloatArray,
        jaw_true: float,
        T_c_b_true: FloatArray,
    ) -> FloatArray:
        """Information (9, 9) of one stereo frame about ``(xi, c)`` at the state ``(E, c)``.

        ``E`` (4, 4) and ``c`` (3,) should be the true state (readings ``q_read``,
        ``jaw_read``); the true joints and base pose give the renderer's drawn markers.
        """
        trk = self.tracker
        drawn = self.drawn_markers(q_true, jaw_true, T_c_b_true)
        outline = self.outline_normals(E, c, q_read, jaw_read)
        theta_ref = self.line_angles(E, q_read)
        n = _N_POSE + trk.n_corr
        steps = _FD_STEP * np.vstack((np.eye(n), -np.eye(n)))
        Es = perturb(
            np.broadcast_to(E, (2 * n, 4, 4)), trk.kin.nb_pose(q_read), steps[:, :_N_POSE]
        )
        f = self.features(
            Es, c[None] + steps[:, _N_POSE:], q_read, jaw_read, drawn, outline, theta_ref
        )
        J = (f[:n] - f[n:]).T / (2.0 * _FD_STEP)  # (F, 9), whitened
        return J.T @ J

    def add(self, F: FloatArray) -> None:
        """Accumulate one frame's information (9, 9)."""
        Fxx, Fxc, Fcc = F[:_N_POSE, :_N_POSE], F[:_N_POSE, _N_POSE:], F[_N_POSE:, _N_POSE:]
        self.known_E += Fcc
        self.free_E += Fcc - Fxc.T @ np.linalg.pinv(Fxx) @ Fxc
        self.frames += 1

    def posterior(self, known_E: bool = True) -> FloatArray:
        """Posterior covariance (3, 3) of the corrections with the tracker's prior."""
        info = self.known_E if known_E else self.free_E
        return np.linalg.inv(self.prior + info)

    def expected_error(self, c_true: FloatArray, known_E: bool = True) -> FloatArray:
        """Mean (3,) and covariance (3, 3) of the MAP estimate's error for the true ``c``."""
        info = self.known_E if known_E else self.free_E
        P = self.posterior(known_E)
        return -P @ self.prior @ c_true, P @ info @ P

    def tip_rotation_jacobian(self, q_read: FloatArray, c: FloatArray) -> FloatArray:
        """Jacobian (3, 3) of the tip's rotation [rad] with respect to the corrections."""
        kin = self.tracker.kin
        n_in = kin.n_in
        base = q_read.copy()
        base[kin.n_out :] += c[:n_in]
        R0 = kin.tip_pose(base)[:3, :3]
        J = np.zeros((3, len(c)))
        for i in range(n_in):  # the jaw does not turn the tip frame
            for sign in (1.0, -1.0):
                q = base.copy()
                q[kin.n_out + i] += sign * _FD_STEP
                J[:, i] += sign * log3_batch((R0.T @ kin.tip_pose(q)[:3, :3])[None])[0]
        return J / (2.0 * _FD_STEP)

    def orientation_rms(
        self, q_read: FloatArray, c_true: FloatArray, known_E: bool = True
    ) -> float:
        """RMS tip-orientation error [rad] of the MAP corrections (see the module docstring)."""
        R_c = self.tip_rotation_jacobian(q_read, c_true)
        bias, cov = self.expected_error(c_true, known_E)
        b = R_c @ bias
        return float(np.sqrt(b @ b + np.trace(R_c @ cov @ R_c.T)))


@dataclass(frozen=True)
class TrueFrame:
    """The truth of one frame: readings, exact state, true joints and base pose."""

    t: float
    E: FloatArray  # (4, 4) exact lumped transform
    c: FloatArray  # (3,) true corrections
    q_read: FloatArray
    jaw_read: float
    q_true: FloatArray
    jaw_true: float
    T_c_b: FloatArray  # (4, 4) true base pose in the left camera


class FilteredReference:
    """A linearised Kalman filter about the true state, with the tracker's own random walk.

    State ``x = (xi, c)`` (9,): the body perturbation of link n_b of the lumped transform and
    the corrections. Unlike :class:`CorrectionInformation` it keeps the lumped transform's error
    (its roll about the shaft turns the tip as much as the corrections do) and lets it move
    between frames as the tracker's motion model says (:meth:`step`'s ``sigma``: per frame, the
    tracker's ``_predict`` stds without the drift model), with the truth held at ``xi = 0``
    (the drift itself assumed predicted). Started from ``N((0, 0), diag(sigma_0^2))`` with the
    true ``c``: the correction prior's bias propagates as ``b <- S L_pred b`` and the noise as
    ``N <- S L_pred N L_pred S + S F S`` (``S`` the posterior covariance, ``L_pred`` the
    predicted information). The RMS tip-orientation error is that of ``b b^T + N`` through the
    tip rotation's Jacobian with respect to ``(xi, c)``.

    Args:
        info: supplies the features' information and the tip Jacobian.
        sigma_0: (9,) prior stds [m, rad]: the lumped transform's initial uncertainty, then
            the corrections' prior.
        c_true: (3,) the true corrections.
    """

    def __init__(
        self, info: CorrectionInformation, sigma_0: FloatArray, c_true: FloatArray
    ) -> None:
        self.info = info
        n = _N_POSE + info.tracker.n_corr
        self.L = np.diag(1.0 / np.asarray(sigma_0, dtype=np.float64) ** 2)
        self.b = np.concatenate((np.zeros(_N_POSE), -np.asarray(c_true, dtype=np.float64)))
        self.N = np.zeros((n, n))

    def step(self, F: FloatArray, sigma: FloatArray | None) -> None:
        """Predict with random-walk stds ``sigma`` (9,) (None: the first frame), add ``F`` (9, 9)."""
        L_pred = self.L
        if sigma is not None:
            L_pred = np.linalg.inv(np.linalg.inv(self.L) + np.diag(np.asarray(sigma) ** 2))
        self.L = L_pred + F
        S = np.linalg.inv(self.L)
        M = S @ L_pred
        self.b = M @ self.b
        self.N = M @ self.N @ M.T + S @ F @ S

    def orientation_rms(self, q_read: FloatArray, c_true: FloatArray) -> float:
        """RMS tip-orientation error [rad] of the filter's estimate at the readings ``q_read``."""
        kin = self.info.tracker.kin
        q = q_read.copy()
        q[kin.n_out :] += c_true[: kin.n_in]
        # a body rotation w of link n_b turns the tip by R_nb_tip^T w; translation does not
        R_nb_tip = kin.nb_pose(q)[:3, :3].T @ kin.tip_pose(q)[:3, :3]
        J = np.zeros((3, len(self.b)))
        J[:, 3:_N_POSE] = R_nb_tip.T
        J[:, _N_POSE:] = self.info.tip_rotation_jacobian(q_read, c_true)
        mse = np.outer(self.b, self.b) + self.N
        return float(np.sqrt(np.trace(J @ mse @ J.T)))


def information_curve(
    info: CorrectionInformation,
    frames: list[TrueFrame],
    tracked: tuple[FloatArray, list[FloatArray | None]] | None = None,
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Accumulate ``frames`` into ``info``; the MAP tip-orientation RMS error after each.

    ``tracked``: ``(sigma_0 (9,), per-frame random-walk stds (9,) or None)`` of a
    :class:`FilteredReference` run on the same frames' information; None: not run.

    Returns:
        ``(t (K,), known_E (K,), free_E (K,), tracked_E (K,))``: times [s] and RMS errors [rad]
        with the lumped transform known, unknown per frame, and tracked by the filter (NaN
        when not run).
    """
    t, known, free, filt = [], [], [], []
    ref = FilteredReference(info, tracked[0], frames[0].c) if tracked and frames else None
    for k, f in enumerate(frames):
        F = info.frame_information(f.E, f.c, f.q_read, f.jaw_read, f.q_true, f.jaw_true, f.T_c_b)
        info.add(F)
        t.append(f.t)
        known.append(info.orientation_rms(f.q_read, f.c, known_E=True))
        free.append(info.orientation_rms(f.q_read, f.c, known_E=False))
        if ref is not None and tracked is not None:
            ref.step(F, tracked[1][k])
            filt.append(ref.orientation_rms(f.q_read, f.c))
        else:
            filt.append(float("nan"))
    return np.array(t), np.array(known), np.array(free), np.array(filt)
