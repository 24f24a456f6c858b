r"""The lumped-error tool tracker of Section III-A (Richter et al. 2021), as a core component.

State of particle i: the lumped transform ``E_i = T_bminus_bplus`` (SE(3)) and the in-view
corrections ``c_i`` (wrist pitch, wrist yaw, jaw). A model point on link k is seen at

.. math:: p^c = T^c_{b-}\, E_i\, FK_{1..n_b}(\tilde q)\, FK_{n_b..k}(\tilde q_{in} + c_i)\, p^k

Motion (random walk): ``E <- E A exp(xi) A^{-1}`` with ``A = FK_{n_b}(q_read)``, i.e. a body
perturbation of the imaginary link n_b, ``xi ~ N(0, diag(sigma_t^2 I, sigma_r^2 I))`` with
``sigma_t = rate sqrt(dt) + gain_t |dq_out|``, ``sigma_r = rate sqrt(dt)``; a motion-driven
rotation about the base origin (the RCM), ``E <- exp([0; w]) E``, ``w ~ N(0, (gain_r |dq_out|)^2 I)``,
because with erroneous readings E drifts by rotations about the RCM as yaw and pitch move; plus
Richter's out-of-view joint noise
``n_j ~ N(0, (factor |dq_j|)^2)`` folded into E through the factor of
:func:`rcm_control.lumped_error.propagate_joint_errors`. Corrections random-walk too.

With the drift model on (:mod:`rcm_control.tracking.drift`), every particle first moves by the
increment of E predicted from the fitted out-of-view joint errors, and the motion-driven noise is
scaled by how well those errors are known.

Observation: painted markers (Hungarian association + gate, sum likelihood, both cameras) and the
two shaft contour lines per camera; weights multiply, systematic resampling when
``N_eff < threshold N``. The estimate is the weighted mean of the particles' link-n_b poses in the
camera (translation mean + Karcher mean on SO(3)) mapped back to E, and the weighted mean of the
corrections.

Initialisation: particles around the calibrated hand-eye (E = I), replaced, when the markers allow
it, by the best of a RANSAC over stereo-triangulated markers (triangles matched to model triangles
by side lengths, Kabsch) or over shaft axes from the contour lines, scored with the likelihood;
the best distinct ones get a short Gauss-Newton refinement on the stereo reprojection error, the
best of those after it the full refinement. The same is retried (at most every ``reinit_after``
seconds) when the confidence stays below ``reinit_confidence`` for ``reinit_after`` seconds, and
at once when the features come back after vanishing; a hypothesis replaces the particles only if
its likelihood beats the current estimate's by ``reinit_margin`` and its confidence reaches
``min_confidence``.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
import numpy.typing as npt

from rcm_control.camera import StereoCamera
from rcm_control.exceptions import ConfigError, InputError, NonFiniteError, OutOfOrderError
from rcm_control.kinematics import PsmKinematics
from rcm_control.linalg import (
    exp6_batch,
    inverse,
    log3_batch,
    log6,
    mean_rotation,
)
from rcm_control.lumped_error import LumpedEstimate, imaginary_poses
from rcm_control.tracking.association import gated_assignment, sum_likelihood
from rcm_control.tracking.config import TrackerConfig
from rcm_control.tracking.drift import DriftModel
from rcm_control.tracking.lines import detect_shaft_lines
from rcm_control.tracking.markers import check_image, detect_markers, merge_touching
from rcm_control.tracking.model import ToolModel
from rcm_control.tracking.particle_filter import (
    effective_sample_size,
    normalized_weights,
    systematic_resample,
)
from rcm_control.tracking.silhouette import (
    EdgeMap,
    covered_outline,
    edge_map,
    jaw_outline,
    outline_window,
    silhouette_distance,
)
from rcm_control.validation import as_transform

__all__ = ["LumpedErrorTracker", "Observation", "TrackerConfig", "TrackerOutput", "shaft_lines"]

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.intp]
#: An image window ``(x0, y0, x1, y1)`` [px], x1 and y1 exclusive.
Window = tuple[int, int, int, int]

#: Finite-difference step of the Gauss-Newton refinement [m, rad].
_FD_STEP = 1e-6
#: Marquardt damping of the Gauss-Newton refinement (relative to the diagonal of J^T J).
_GN_DAMPING = 1e-3
#: Ridge of the Gauss-Newton normal equations (relative to trace(J^T J)).
_GN_RIDGE = 1e-12
#: Fewest matched points for a Gauss-Newton step.
_GN_MIN_POINTS = 4


@dataclass(frozen=True)
class Observation:
    """Features of one stereo frame.

    Marker centroids (K, 2), lines (L, 2) ``(rho, theta)`` and, while tracking, the metal-boundary
    distances around the predicted jaws (:class:`~rcm_control.tracking.silhouette.EdgeMap`).
    """

    markers_left: FloatArray
    markers_right: FloatArray
    lines_left: FloatArray
    lines_right: FloatArray
    edges_left: EdgeMap | None = None
    edges_right: EdgeMap | None = None

    @property
    def n_markers(self) -> int:
        """Detected markers in both images."""
        return len(self.markers_left) + len(self.markers_right)

    @property
    def n_features(self) -> int:
        """Detected markers and lines in both images."""
        return self.n_markers + len(self.lines_left) + len(self.lines_right)


@dataclass(frozen=True)
class _View:
    """States seen from the left camera.

    Holds ``T_c_nb`` (N, 4, 4), marker points and normals (N, M, 3), and the in-view frames
    ``T_nb_link`` of :meth:`ToolModel.in_view_frames`.
    """

    T_c_nb: FloatArray
    points: FloatArray
    normals: FloatArray
    frames: dict[int, FloatArray]


@dataclass(frozen=True)
class TrackerOutput:
    """One tracker step.

    Attributes:
        estimate: lumped transform and in-view corrections.
        T_c_tip: (4, 4) corrected tool-tip pose in the left camera frame.
        T_c_nb: (4, 4) corrected pose of link n_b in the left camera frame.
        confidence: posterior mean of the matched share of the features each particle expects
            (markers in both images and shaft lines), in [0, 1]; 0 when too few are detected.
        lost: True when the features vanished or the estimate explains too few of them.
        n_features: detected markers + lines in both images.
        t: time of the frame [s].
        n_eff: effective sample size after the weight update, before any resampling.
        resampled: whether this step resampled.
        initialised: whether this step (re-)initialised the particles from the markers.
    """

    estimate: LumpedEstimate
    T_c_tip: FloatArray
    T_c_nb: FloatArray
    confidence: float
    lost: bool
    n_features: int
    t: float
    n_eff: float
    resampled: bool
    initialised: bool


def shaft_lines(
    T_c_nb: FloatArray, radius: float, cam: StereoCamera, eye_offset: float = 0.0
) -> tuple[FloatArray, npt.NDArray[np.bool_]]:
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


class LumpedErrorTracker:
    """Particle-filter tracker of the lumped error and the in-view joint corrections.

    Args:
        kin: kinematics (markers and shaft from the tool file).
        cam: the rectified stereo pair.
        cfg: tracker configuration (:meth:`TrackerConfig.from_yaml` by default).
        T_c_bminus: (4, 4) calibrated hand-eye (camera <- base).
        rng: the only source of randomness.
    """

    def __init__(
        self,
        kin: PsmKinematics,
        cam: StereoCamera,
        cfg: TrackerConfig | None,
        T_c_bminus: Any,
        rng: np.random.Generator,
    ) -> None:
        self.kin, self.cam = kin, cam
        self.cfg = cfg if cfg is not None else TrackerConfig.from_yaml()
        self.T_c_bminus = as_transform(T_c_bminus, "T_c_bminus")
        self.rng = rng
        self.model = ToolModel(kin)
        self.n_corr = kin.n_in + 1  # wrist corrections + jaw
        N = self.cfg.num_particles
        self._E = np.tile(np.eye(4), (N, 1, 1))
        self._c = np.zeros((N, self.n_corr))
        self._log_w = np.zeros(N)
        self._q_prev: FloatArray | None = None
        self._t_prev: float | None = None
        self._jaw_prev = 0.0
        self._weak_since: float | None = None  # start of the current low-confidence spell
        self._last_reinit: float | None = None  # time of the last marker re-initialisation try
        self._t_start: float | None = None  # time of the first frame or the last initialisation
        self._was_blind = False  # the previous frame had too few features
        self._estimate = LumpedEstimate.identity(kin)
        # the particles' own mean (E, c) of the last frame: their reset fit starts there, so
        # the output filter never steers the particles it is checked against
        self._pf_mean: tuple[FloatArray, FloatArray] | None = None
        self._last: TrackerOutput | None = None
        # the output filter's state (E, c, covariance (9, 9) of (link-n_b twist, c)), and the
        # last prediction's drift factor and random-walk stds (9,)
        self._kf: tuple[FloatArray, FloatArray, FloatArray] | None = None
        self._kf_drift = np.eye(4)
        self._kf_walk = np.zeros(6 + self.n_corr)
        self._gain_t = self._per_joint(self.cfg.motion_translation_gain, "motion_translation_gain")
        self._gain_r = self._per_joint(self.cfg.motion_rotation_gain, "motion_rotation_gain")
        self.drift = DriftModel(kin, self.cfg.drift_settings()) if self.cfg.drift_model else None
        M = self.model.n_markers
        self._model_triples = np.array(list(itertools.permutations(range(M), 3)), dtype=np.intp)

    # ------------------------------------------------------------------ public API
    @property
    def initialised(self) -> bool:
        """Whether a first frame has been processed."""
        return self._t_prev is not None

    @property
    def particles(self) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Copies of ``(E (N, 4, 4), corrections (N, n_in + 1), normalised weights (N,))``."""
        return self._E.copy(), self._c.copy(), normalized_weights(self._log_w)

    def observe(self, left: Any, right: Any) -> Observation:
        """Validate a stereo pair and detect its markers and shaft lines.

        While tracking (not lost), the Hough search is limited to ``line_theta_window`` around
        the angles of the shaft contours the current estimate predicts.

        Raises:
            ImageError: empty image or not 8-bit BGR. ShapeError: wrong size.
        """
        shape = (self.cam.height, self.cam.width)
        left = check_image(left, "left", shape)
        right = check_image(right, "right", shape)
        cfg = self.cfg
        no_lines = np.zeros((0, 2))
        windows = self._theta_windows() if cfg.use_lines else (None, None)
        marker_windows, jaw_windows, line_windows = self._search_windows()
        edges = [None, None]
        for e, (img, win) in enumerate(zip((left, right), jaw_windows, strict=True)):
            if win is not None and cfg.use_silhouette:
                edges[e] = edge_map(img, win, cfg)
        return Observation(
            detect_markers(left, cfg, marker_windows[0]),
            detect_markers(right, cfg, marker_windows[1]),
            detect_shaft_lines(left, cfg, windows[0], line_windows[0])
            if cfg.use_lines
            else no_lines,
            detect_shaft_lines(right, cfg, windows[1], line_windows[1])
            if cfg.use_lines
            else no_lines,
            edges[0],
            edges[1],
        )

    def _search_windows(
        self,
    ) -> tuple[list[Window | None], list[Window | None], list[Window | None]]:
        """Per eye: the marker, jaw and shaft-line search windows around the last estimate.

        Markers: every model marker of the last estimate (seen or not), grown by
        ``marker_window_margin``; jaws: the jaw outline grown by ``silhouette_window_margin``;
        lines: the shaft's visible part (its contour segments clipped to the image) grown by
        ``line_window_margin``. None (the whole image; no silhouette) when not tracking.
        """
        last = self._last
        if last is None or last.lost or self._q_prev is None:
            return [None, None], [None, None], [None, None]
        cfg, est = self.cfg, last.estimate
        c = np.concatenate((est.in_view_correction, [est.jaw_correction]))[None]
        view = self.markers_in_camera(est.T_bminus_bplus[None], c, self._q_prev, self._jaw_prev)
        outline = None
        if self.kin.jaw is not None:
            outline, _ = jaw_outline(
                self.model, view.T_c_nb, view.frames, cfg.silhouette_fractions
            )
        shaft = self._shaft_segment(view.T_c_nb[0])
        markers: list[Window | None] = []
        jaws: list[Window | None] = []
        lines: list[Window | None] = []
        for offset in (0.0, self.cam.baseline):
            uv = self.cam.project_eye(view.points[0], offset)
            markers.append(outline_window(uv, cfg.marker_window_margin, self.cam))
            if outline is None:
                jaws.append(None)
            else:
                uv = self.cam.project_eye(outline[0].reshape(-1, 3), offset)
                jaws.append(outline_window(uv, cfg.silhouette_window_margin, self.cam))
            lines.append(self._shaft_window(shaft, offset))
        return markers, jaws, lines

    def _shaft_segment(self, T_c_nb: FloatArray) -> FloatArray:
        """The shaft's axis (2, 3) in the left camera, from the clevis back, cut at ``min_depth``."""
        p1 = T_c_nb[:3, :3] @ np.array([0.0, 0.0, self.model.clevis_stop]) + T_c_nb[:3, 3]
        p0 = T_c_nb[:3, :3] @ np.array([0.0, 0.0, self.model.shaft_start]) + T_c_nb[:3, 3]
        near = self.cfg.min_depth
        if p0[2] < near < p1[2]:  # keep the part in front of the camera
            p0 = p1 + (p0 - p1) * (p1[2] - near) / (p1[2] - p0[2])
        return np.stack((p0, p1))

    def _shaft_window(self, axis: FloatArray, offset: float) -> Window | None:
        """Window around the shaft's visible part in one eye (None: not in front of the camera)."""
        if axis[1, 2] <= self.cfg.min_depth:
            return None
        uv = self.cam.project_eye(axis, offset)
        ok, a, b = cv2.clipLine(
            (0, 0, self.cam.width, self.cam.height),
            tuple(int(x) for x in np.rint(np.clip(uv[0], -_CLIP_PX, _CLIP_PX))),
            tuple(int(x) for x in np.rint(np.clip(uv[1], -_CLIP_PX, _CLIP_PX))),
        )
        if not ok:
            return None
        radius_px = self.model.shaft_radius * self.cam.fx / float(axis[1, 2])  # at the clevis
        margin = self.cfg.line_window_margin + min(radius_px, float(self.cam.width))
        return outline_window(np.array([a, b], dtype=np.float64), margin, self.cam)

    def _theta_windows(self) -> tuple[tuple[float, float] | None, tuple[float, float] | None]:
        """Hough angle windows (OpenCV's theta in [0, pi]) around the predicted contours."""
        if self._last is None or self._last.lost or self.cfg.line_theta_window >= math.pi / 2:
            return None, None
        out: list[tuple[float, float] | None] = []
        for offset in (0.0, self.cam.baseline):
            pred, valid = shaft_lines(
                self._last.T_c_nb[None], self.model.shaft_radius, self.cam, offset
            )
            if not valid[0]:
                out.append(None)
                continue
            # angles mod pi, unwrapped around the first one so that a pair across 0 stays close
            th = np.mod(pred[0, :, 1], math.pi)
            th = th[0] + np.angle(np.exp(2j * (th - th[0]))) / 2.0
            w = self.cfg.line_theta_window
            out.append((float(th.min() - w), float(th.max() + w)))
        return out[0], out[1]

    def step(self, left: Any, right: Any, q_read: Any, jaw_read: float, t: float) -> TrackerOutput:
        """Process one stereo frame with the joint readings taken at the same time.

        Args:
            left: (H, W, 3) uint8 BGR rectified left image.
            right: (H, W, 3) uint8 BGR rectified right image.
            q_read: (n,) joint readings.
            jaw_read: jaw reading [rad].
            t: frame time [s], non-decreasing.

        Raises:
            ImageError, ShapeError: bad images. ShapeError, NonFiniteError: bad readings.
            OutOfOrderError: ``t`` before the previous frame.
        """
        q = self.kin.check_q(q_read, "q_read")
        jaw = self._check_scalar(jaw_read, "jaw_read")
        t = self._check_scalar(t, "t")
        if self._t_prev is not None and t < self._t_prev:
            raise OutOfOrderError("t", t, self._t_prev)
        obs = self.observe(left, right)
        return self.update(obs, q, jaw, t)

    def update(self, obs: Observation, q: FloatArray, jaw: float, t: float) -> TrackerOutput:
        """:meth:`step` on already detected features (validated inputs)."""
        cfg = self.cfg
        initialised = False
        if self._t_prev is None:
            self._init_particles(np.eye(4), np.zeros(self.n_corr), q)
            if cfg.init_from_markers:
                initialised = self._init_from_markers(obs, q, jaw)
        else:
            self._predict(q, t)
        enough = obs.n_markers >= cfg.min_features
        resampled = False
        n_eff = effective_sample_size(normalized_weights(self._log_w))
        confidence = 0.0
        if enough:
            N = cfg.num_particles
            prior_level = _log_mean_exp(self._log_w)
            k = round(cfg.reset_fraction * N) if not initialised else 0
            exploring = self._t_start is not None and t - self._t_start < cfg.explore_window
            E_new, c_new = self._reset_candidates(obs, q, jaw, k, exploring)
            # one batched likelihood for the particles and the reset candidates
            log_l, matched, expected = self.log_likelihood(
                np.concatenate((self._E, E_new)), np.concatenate((self._c, c_new)), obs, q, jaw
            )
            self._log_w = self._log_w + cfg.log_likelihood_scale * log_l[:N]
            w = normalized_weights(self._log_w)
            # posterior expectation of the matched share of the expected features
            confidence = float(w @ (matched[:N] / np.maximum(expected[:N], 1)))
            if k > 0:  # sensor resetting: the candidates replace the lightest particles
                idx = np.argsort(self._log_w)[:k]
                self._E[idx], self._c[idx] = E_new, c_new
                self._log_w[idx] = prior_level + cfg.log_likelihood_scale * log_l[N:]
            self._log_w -= self._log_w.max()
            w = normalized_weights(self._log_w)
            n_eff = effective_sample_size(w)
            if n_eff < cfg.resample_threshold * cfg.num_particles:
                idx = systematic_resample(w, self.rng)
                self._E, self._c = self._E[idx], self._c[idx]
                self._log_w = np.zeros(cfg.num_particles)
                resampled = True
        w = normalized_weights(self._log_w)
        E_mean, c_mean = self._mean(w, q)
        self._pf_mean = (E_mean, c_mean)
        if cfg.output_filter:
            E_mean, c_mean = self._filter_step(
                E_mean, c_mean, w, obs, q, jaw, enough and not initialised
            )
        lost = (not enough) or confidence < cfg.min_confidence
        weak = (not enough) or confidence < cfg.reinit_confidence
        self._weak_since = (t if self._weak_since is None else self._weak_since) if weak else None
        if (
            cfg.init_from_markers
            and not initialised
            and enough
            and self._weak_since is not None
            and (self._was_blind or t - self._weak_since >= cfg.reinit_after)
            and (self._last_reinit is None or t - self._last_reinit >= cfg.reinit_after)
        ):
            self._last_reinit = t
            if self._init_from_markers(obs, q, jaw):
                initialised = True
                w = normalized_weights(self._log_w)
                E_mean, c_mean = self._mean(w, q)
                self._pf_mean = (E_mean, c_mean)
                self._kf = None  # the output filter restarts from the new particles
                confidence = self._confidence(E_mean, c_mean, obs, q, jaw)
                lost = confidence < cfg.min_confidence
        self._was_blind = not enough
        self._q_prev, self._t_prev, self._jaw_prev = q.copy(), t, jaw
        if initialised or self._t_start is None:
            self._t_start = t
        if self.drift is not None and not initialised and not weak:
            self.drift.add(t, q, E_mean)
        est = LumpedEstimate(E_mean, c_mean[: self.kin.n_in].copy(), float(c_mean[-1]))
        self._estimate = est
        T_c_nb, T_c_tip = imaginary_poses(self.kin, q, est, self.T_c_bminus)
        self._last = TrackerOutput(
            estimate=est,
            T_c_tip=T_c_tip,
            T_c_nb=T_c_nb,
            confidence=float(confidence),
            lost=bool(lost),
            n_features=obs.n_features,
            t=t,
            n_eff=n_eff,
            resampled=resampled,
            initialised=initialised,
        )
        return self._last

    # ------------------------------------------------------------------ output filter
    def _filter_start(self, E: FloatArray, c: FloatArray) -> None:
        """(Re)start the output filter at ``(E, c)`` with its initial covariance (9, 9)."""
        cfg = self.cfg
        sigma = np.array(
            [cfg.output_filter_sigma_translation] * 3
            + [cfg.output_filter_sigma_rotation] * 3
            + [cfg.correction_prior_sigma] * self.n_corr
        )
        self._kf = (E.copy(), c.copy(), np.diag(sigma**2))

    def _particle_covariance(
        self, w: FloatArray, E: FloatArray, c: FloatArray, q: FloatArray
    ) -> FloatArray:
        """Diagonal covariance (9, 9) of the particles about ``(E, c)``: link-n_b twist, corrections."""
        A = self.kin.nb_pose(q)
        T, T_m = self._E @ A, E @ A
        dp = (T[:, :3, 3] - T_m[:3, 3]) @ T_m[:3, :3]  # in the mean's link-n_b frame
        dw = log3_batch(np.swapaxes(T_m[None, :3, :3], 1, 2) @ T[:, :3, :3])
        d = np.concatenate((dp, dw, self._c - c[None]), axis=1)
        return np.diag(w @ (d * d))

    def _filter_step(
        self,
        E_pf: FloatArray,
        c_pf: FloatArray,
        w: FloatArray,
        obs: Observation,
        q: FloatArray,
        jaw: float,
        usable: bool,
    ) -> tuple[FloatArray, FloatArray]:
        """The output filter's estimate ``(E, c)`` for this frame.

        It is the particles' mean ``(E_pf, c_pf)`` when the filter (re)starts: at an
        initialisation, without features (``usable`` False), after a failed update, or when the
        particles' mean lies beyond ``output_filter_gate`` of it (squared Mahalanobis distance
        under the filter's and the particles' covariance; ``w`` (N,) their weights).
        """
        cfg = self.cfg
        if self._kf is None or not usable:
            self._filter_start(E_pf, c_pf)
            return E_pf, c_pf
        E, c, P = self._kf
        E = E @ self._kf_drift
        P = P + np.diag(self._kf_walk**2)
        gates = np.full(cfg.output_filter_iterations, cfg.refine_gate)
        E_f, c_f, H = self._gauss_newton(
            E,
            c,
            obs,
            q,
            jaw,
            gates,
            prior_information=np.linalg.inv(P),
            use_outline=True,
            cover_margin=cfg.output_filter_cover_margin,
            pixel_sigma=cfg.output_filter_pixel_sigma,
            outline_weight=cfg.output_filter_pixel_sigma / cfg.output_filter_outline_sigma,
            huber=cfg.output_filter_huber,
        )
        if H is None or not (np.all(np.isfinite(E_f)) and np.all(np.isfinite(c_f))):
            self._filter_start(E_pf, c_pf)
            return E_pf, c_pf
        P_f = np.linalg.inv(H)
        P_f = 0.5 * (P_f + P_f.T)
        A = self.kin.nb_pose(q)
        d = np.concatenate((log6(inverse(E_f @ A) @ E_pf @ A), c_pf - c_f))
        S = P_f + self._particle_covariance(w, E_pf, c_pf, q)
        m2 = float(d @ np.linalg.solve(S, d))
        if not (math.isfinite(m2) and m2 <= cfg.output_filter_gate):
            self._filter_start(E_pf, c_pf)
            return E_pf, c_pf
        self._kf = (E_f, c_f, P_f)
        return E_f, c_f

    # ------------------------------------------------------------------ model
    def markers_in_camera(self, E: FloatArray, c: FloatArray, q: FloatArray, jaw: float) -> _View:
        """Link-n_b poses, marker points and normals of states ``(E, c)`` in the left camera."""
        A = self.kin.nb_pose(q)
        T_c_nb = self.T_c_bminus @ E @ A
        q_in = q[self.kin.n_out :][None, :] + c[:, : self.kin.n_in]
        frames = self.model.in_view_frames(q_in, jaw + c[:, -1])
        pts, nrm = self.model.markers_in(T_c_nb, frames)
        return _View(T_c_nb, pts, nrm, frames)

    @staticmethod
    def _facing(view: _View, offset: float) -> FloatArray:
        """Cos (N, M) of the angle between each marker's normal and its ray to the eye."""
        to_eye = np.array([offset, 0.0, 0.0]) - view.points
        return (view.normals * to_eye).sum(axis=2) / np.linalg.norm(to_eye, axis=2)

    def _facing_and_hidden(
        self,
        view: _View,
        eyes: FloatArray,
        parts: list[tuple[FloatArray, FloatArray, float]] | None = None,
        min_cos: float | None = None,
    ) -> tuple[list[FloatArray], npt.NDArray[np.bool_]]:
        """Per eye (rows of ``eyes`` (E, 3)) the facing cos (N, M), and hidden (E, N, M).

        Only markers that face an eye in some state (cos above ``min_cos``, None:
        ``marker_min_cos``) can be expected, so only those get the occlusion test (``parts``:
        the states' :meth:`ToolModel.cylinders`, if computed).
        """
        min_cos = self.cfg.marker_min_cos if min_cos is None else min_cos
        cosv = [self._facing(view, float(eye[0])) for eye in eyes]
        candidates = np.logical_or.reduce([c > min_cos for c in cosv]).any(axis=0)
        if self.cfg.hide_partly_covered_markers:
            hidden = self.model.disc_hidden(
                view.points,
                view.normals,
                self.cfg.marker_radius,
                view.T_c_nb,
                view.frames,
                eyes,
                parts,
                candidates,
            )
        else:
            hidden = self.model.hidden(
                view.points, view.T_c_nb, view.frames, eyes, parts, candidates
            )
        return cosv, hidden

    def expected(
        self,
        view: _View,
        offset: float,
        min_cos: float | None = None,
        hidden: Any = None,
        cosv: FloatArray | None = None,
    ) -> tuple[FloatArray, Any]:
        """Pixels (N, M, 2) and expected-visible mask (N, M) of the markers for one eye.

        Expected: facing the eye (cos above ``min_cos``), inside the image, and not hidden by a
        part of the tool (``hidden`` (N, M) and ``cosv`` (N, M) when already computed for this
        eye; else :meth:`_facing_and_hidden`, which with ``hide_partly_covered_markers`` also
        hides a marker whose disc rim is covered). With ``merge_touching_markers``, markers
        whose discs touch in the image are expected as the one blob the detector finds
        (:func:`merge_touching`).
        """
        min_cos = self.cfg.marker_min_cos if min_cos is None else min_cos
        eye = np.array([offset, 0.0, 0.0])
        P = view.points
        if hidden is None:
            cosv_e, hidden_e = self._facing_and_hidden(view, eye[None], min_cos=min_cos)
            cosv, hidden = cosv_e[0], hidden_e[0]
        cosv = self._facing(view, offset) if cosv is None else cosv
        uv = self.cam.project_eye(P, offset)
        vis = (cosv > min_cos) & self.cam.in_image(uv, self.cfg.image_margin) & ~hidden
        if self.cfg.merge_touching_markers:
            uv, vis = merge_touching(
                uv,
                vis,
                P - eye,
                view.normals,
                cosv,
                self.cfg.marker_radius,
                self.cam.fx,
                self.cfg.marker_merge_margin,
            )
        return uv, vis

    def log_likelihood(
        self, E: FloatArray, c: FloatArray, obs: Observation, q: FloatArray, jaw: float
    ) -> tuple[FloatArray, IntArray, IntArray]:
        """Log-likelihood (N,) of states ``(E (N, 4, 4), c (N, n_in + 1))``, matched and expected counts.

        Points: ``s = gamma * distance``, gate ``gamma * tau``; lines:
        ``s = gamma_rho |d rho| + gamma_theta |d theta|``, gate
        ``gamma_rho rho_th + gamma_theta theta_th``. Both cameras; the product of the sums.
        """
        cfg = self.cfg
        view = self.markers_in_camera(E, c, q, jaw)
        T_c_nb = view.T_c_nb
        N = E.shape[0]
        log_l = np.zeros(N)
        matched = np.zeros(N, dtype=np.intp)
        expected = np.zeros(N, dtype=np.intp)
        point_gate = cfg.point_gamma * cfg.point_gate
        line_gate = (
            cfg.line_gamma_rho * cfg.line_gate_rho + cfg.line_gamma_theta * cfg.line_gate_theta
        )
        eyes = np.array([[0.0, 0.0, 0.0], [self.cam.baseline, 0.0, 0.0]])
        parts = self.model.cylinders(T_c_nb, view.frames)
        cosv, hidden = self._facing_and_hidden(view, eyes, parts)
        outline = None
        has_edges = obs.edges_left is not None or obs.edges_right is not None
        if cfg.silhouette_gamma > 0.0 and has_edges:
            outline, _ = jaw_outline(self.model, T_c_nb, view.frames, cfg.silhouette_fractions)
        for e, (offset, dets, lines) in enumerate(
            (
                (0.0, obs.markers_left, obs.lines_left),
                (self.cam.baseline, obs.markers_right, obs.lines_right),
            )
        ):
            uv, vis = self.expected(view, offset, hidden=hidden[e], cosv=cosv[e])
            du = uv[:, :, None, 0] - dets[None, None, :, 0]
            dv = uv[:, :, None, 1] - dets[None, None, :, 1]
            s = cfg.point_gamma * np.sqrt(du * du + dv * dv)
            s[~vis] = np.inf
            p_sum, kept = sum_likelihood(s, point_gate)
            log_l += np.log(p_sum)
            matched += kept
            expected += vis.sum(axis=1)
            if cfg.use_lines:
                pred, valid = shaft_lines(T_c_nb, self.model.shaft_radius, self.cam, offset)
                end = self.cam.project_eye(T_c_nb[:, None, :3, 3], offset)[:, 0]
                valid &= self.cam.in_image(end)
                d_rho = np.abs(pred[:, :, None, 0] - lines[None, None, :, 0])
                d_theta = np.abs(
                    np.angle(np.exp(1j * (pred[:, :, None, 1] - lines[None, None, :, 1])))
                )
                s_l = cfg.line_gamma_rho * d_rho + cfg.line_gamma_theta * d_theta
                s_l[~valid] = np.inf
                l_sum, l_kept = sum_likelihood(s_l, line_gate)
                log_l += np.log(l_sum)
                matched += l_kept
                expected += 2 * valid
            edges = obs.edges_left if e == 0 else obs.edges_right
            if edges is not None and outline is not None:
                uv_outline = self.cam.project_eye(outline, offset)
                covered = covered_outline(parts, self.cam, uv_outline, offset)
                log_l -= cfg.silhouette_gamma * silhouette_distance(
                    edges.lookup(uv_outline), covered, cfg.silhouette_covered_distance
                )
        return log_l, matched, expected

    def _confidence(
        self, E: FloatArray, c: FloatArray, obs: Observation, q: FloatArray, jaw: float
    ) -> float:
        _, matched, expected = self.log_likelihood(E[None], c[None], obs, q, jaw)
        return float(matched[0]) / float(expected[0]) if expected[0] > 0 else 0.0

    # ------------------------------------------------------------------ filter steps
    def _perturb(self, E: FloatArray, A: FloatArray, xi: FloatArray) -> FloatArray:
        """``E A exp(xi) A^{-1}``: body perturbation (N, 6) of the imaginary link n_b."""
        return E @ A @ exp6_batch(xi) @ inverse(A)

    def _init_particles(self, E0: FloatArray, c0: FloatArray, q: FloatArray) -> None:
        cfg, N = self.cfg, self.cfg.num_particles
        sig = np.array([cfg.init_sigma_translation] * 3 + [cfg.init_sigma_rotation] * 3)
        xi = self.rng.normal(size=(N, 6)) * sig
        self._E = self._perturb(np.broadcast_to(E0, (N, 4, 4)), self.kin.nb_pose(q), xi)
        sig_c = np.array([cfg.init_sigma_joint] * self.kin.n_in + [cfg.init_sigma_jaw])
        self._c = c0[None, :] + self.rng.normal(size=(N, self.n_corr)) * sig_c
        self._log_w = np.zeros(N)

    def _predict(self, q: FloatArray, t: float) -> None:
        cfg, kin, N = self.cfg, self.kin, self.cfg.num_particles
        if self._q_prev is None or self._t_prev is None:
            return
        dt = min(max(t - self._t_prev, 0.0), cfg.max_dt)
        dq = q[: kin.n_out] - self._q_prev[: kin.n_out]
        scale = 1.0
        self._kf_drift = np.eye(4)
        if self.drift is not None:  # predicted drift first; the noise covers what it misses
            self._kf_drift = self.drift.increment(self._q_prev, q)
            self._E = self._E @ self._kf_drift
            scale = self.drift.noise_scale()
        sig_t, sig_r, sig_rcm, sig_c = self.random_walk_stds(dt, dq, scale)
        self._kf_walk = state_walk_stds(sig_t, sig_r, sig_rcm, sig_c)
        if self.drift is None or not self.drift.active:  # the drift is all left to the walk
            self._kf_walk[:6] *= cfg.output_filter_walk_scale
        if not cfg.motion_rotation_about_base:
            sig_r, sig_rcm = sig_r + sig_rcm, 0.0
        xi = self.rng.normal(size=(N, 6)) * np.array([sig_t] * 3 + [sig_r] * 3)
        # motion-driven rotation noise about the base (RCM) origin: the lumped transform drifts
        # by rotations about the RCM when yaw/pitch move with erroneous readings
        if sig_rcm > 0.0:
            w = np.zeros((N, 6))
            w[:, 3:] = self.rng.normal(size=(N, 3)) * sig_rcm
            self._E = exp6_batch(w) @ self._E
        A = kin.nb_pose(q)
        sig_j = cfg.joint_noise_factor * np.abs(dq)
        if np.any(sig_j > 0.0):
            # generators of the out-of-view joint errors as body twists of link n_b: the factor
            # of propagate_joint_errors for e_j alone is exp(e_j S_j), S_j joint j's spatial
            # screw, whose body form Ad(A^-1) S_j is column j of the body Jacobian of link n_b
            gens = kin.out_of_view_jacobian(q).T
            xi += (self.rng.normal(size=(N, kin.n_out)) * sig_j) @ gens
        self._E = self._perturb(self._E, A, xi)
        self._c = self._c + self.rng.normal(size=(N, self.n_corr)) * sig_c

    def random_walk_stds(
        self, dt: float, dq: FloatArray, scale: float = 1.0
    ) -> tuple[float, float, float, FloatArray]:
        """The motion model's stds over ``dt`` [s] with out-of-view joint motion ``dq`` (n_out,).

        Returns:
            ``(translation [m], rotation [rad], rotation about the base from the joint motion
            [rad], corrections (n_in + 1,) [rad])``; ``scale`` multiplies the joint-motion terms
            (the drift model's posterior/prior ratio).
        """
        cfg = self.cfg
        sig_t = cfg.sigma_translation_rate * math.sqrt(dt) + scale * float(
            np.abs(dq) @ self._gain_t
        )
        sig_r = cfg.sigma_rotation_rate * math.sqrt(dt)
        sig_rcm = scale * float(np.abs(dq) @ self._gain_r)
        n_in = self.kin.n_in
        sig_c = math.sqrt(dt) * np.array([cfg.sigma_joint_rate] * n_in + [cfg.sigma_jaw_rate])
        return sig_t, sig_r, sig_rcm, sig_c

    def _reset_candidates(
        self, obs: Observation, q: FloatArray, jaw: float, k: int, exploring: bool = False
    ) -> tuple[FloatArray, FloatArray]:
        """``k`` sensor-resetting candidates (Lenser and Veloso 2000): ``(E (k, 4, 4), c (k, .))``.

        They are drawn around a Gauss-Newton fit of the current features started at the
        particles' previous mean (not the output filter's estimate). :meth:`update` gives them
        the average prior weight times their own likelihood and lets them replace the k
        lightest particles: the filter then follows the lumped transform's drift faster than
        the random walk alone.

        ``exploring`` (the start-up after an initialisation): ``explore_fraction`` of them get
        their corrections spread by ``explore_sigma_joint`` as well. The first frames' markers
        and lines hardly show the wrist yaw and jaw, so the particles' corrections sit at the
        prior; the spread ones let the silhouettes pick the corrections once the jaws show.
        Afterwards the spread would only add noise in the directions the images do not see.
        """
        if k == 0:
            return np.zeros((0, 4, 4)), np.zeros((0, self.n_corr))
        cfg = self.cfg
        if self._pf_mean is not None:  # the particles' previous mean (E does not depend on q)
            E_m, c_m = self._pf_mean
        else:
            E_m = self._estimate.T_bminus_bplus
            c_m = np.concatenate(
                (self._estimate.in_view_correction, [self._estimate.jaw_correction])
            )
        gates = np.full(cfg.reset_iterations, cfg.refine_gate)
        E_r, c_r = self._refine(E_m, c_m, obs, q, jaw, gates, c_prior=c_m)
        xi = self.rng.normal(size=(k, 6)) * np.array(
            [cfg.reset_sigma_translation] * 3 + [cfg.reset_sigma_rotation] * 3
        )
        E_new = self._perturb(np.broadcast_to(E_r, (k, 4, 4)), self.kin.nb_pose(q), xi)
        c_new = c_r[None] + self.rng.normal(size=(k, self.n_corr)) * cfg.reset_sigma_joint
        m = round(cfg.explore_fraction * k) if exploring else 0
        if m > 0 and cfg.explore_sigma_joint > 0.0:
            c_new[:m] += self.rng.normal(size=(m, self.n_corr)) * cfg.explore_sigma_joint
        return E_new, c_new

    def _mean(self, w: FloatArray, q: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Weighted mean state: link-n_b poses averaged (Karcher on SO(3)), mapped back to E."""
        A = self.kin.nb_pose(q)
        T = self._E @ A  # T_bminus_nb of every particle
        T_mean = np.eye(4)
        T_mean[:3, 3] = w @ T[:, :3, 3]
        T_mean[:3, :3] = mean_rotation(T[:, :3, :3], w, _KARCHER_ITERATIONS)
        return T_mean @ inverse(A), w @ self._c

    # ------------------------------------------------------------------ initialisation
    def _stereo_points(self, obs: Observation) -> FloatArray:
        """Triangulated candidate marker positions (P, 3) from row-matched blobs."""
        cfg = self.cfg
        L, R = obs.markers_left, obs.markers_right
        if len(L) == 0 or len(R) == 0:
            return np.zeros((0, 3))
        dv = np.abs(L[:, None, 1] - R[None, :, 1])
        disp = L[:, None, 0] - R[None, :, 0]
        ii, jj = np.nonzero((dv < cfg.stereo_row_tolerance) & (disp > 0.0))
        X = self.cam.triangulate(L[ii], R[jj])
        ok = (X[:, 2] > cfg.min_depth) & (X[:, 2] < cfg.max_depth)
        return X[ok]

    def marker_hypotheses(self, obs: Observation, q: FloatArray, jaw: float) -> FloatArray:
        """Candidate lumped transforms (K, 4, 4) from stereo-triangulated markers (RANSAC-style).

        Every triangle of triangulated points is matched to every ordered model triangle whose
        side lengths agree within ``init_distance_tolerance``; each match gives a pose by Kabsch.
        """
        cfg = self.cfg
        X = self._stereo_points(obs)
        if len(X) < 3:
            return np.zeros((0, 4, 4))
        data_tri = np.array(list(itertools.combinations(range(len(X)), 3)), dtype=np.intp)
        q_in = q[None, self.kin.n_out :]
        pts_nb, _ = self.model.markers_in_nb(q_in, np.array([jaw]))
        Mp = pts_nb[0]

        def sides(P: FloatArray) -> FloatArray:
            return np.stack(
                (
                    np.linalg.norm(P[:, 0] - P[:, 1], axis=1),
                    np.linalg.norm(P[:, 0] - P[:, 2], axis=1),
                    np.linalg.norm(P[:, 1] - P[:, 2], axis=1),
                ),
                axis=1,
            )

        d_data = sides(X[data_tri])
        keep = d_data.min(axis=1) >= cfg.init_min_side
        data_tri, d_data = data_tri[keep], d_data[keep]
        d_model = sides(Mp[self._model_triples])
        diff = np.abs(d_data[:, None, :] - d_model[None, :, :]).max(axis=2)
        ti, mi = np.nonzero(diff < cfg.init_distance_tolerance)
        if ti.size == 0:
            return np.zeros((0, 4, 4))
        order = np.argsort(diff[ti, mi])[: cfg.init_max_hypotheses]
        ti, mi = ti[order], mi[order]
        src = Mp[self._model_triples[mi]]  # (K, 3, 3) model points in frame n_b
        dst = X[data_tri[ti]]  # (K, 3, 3) camera points
        T_c_nb = _kabsch_batch(src, dst)
        A = self.kin.nb_pose(q)
        return inverse(self.T_c_bminus) @ T_c_nb @ inverse(A)

    def shaft_hypotheses(self, obs: Observation, q: FloatArray) -> FloatArray:
        """Candidate lumped transforms (K, 4, 4) from the left shaft contours and the markers.

        The two contour lines and the optical centre span two tangent planes (normals n1, n2);
        the shaft axis is parallel to ``n1 x n2`` and lies in their bisecting plane at distance R
        from both, which fixes it from one image. Its sign points away from the calibrated RCM.
        Roll about the axis and the position along it are then gridded (``init_roll_steps``,
        ``init_shift_step`` around the detected markers' centroid) for the likelihood to score.
        """
        cfg, cam = self.cfg, self.cam
        lines, dets = obs.lines_left, obs.markers_left
        if len(lines) < 2 or len(dets) == 0:
            return np.zeros((0, 4, 4))
        R = self.model.shaft_radius
        out = []
        A_inv = inverse(self.kin.nb_pose(q))
        p_rcm = self.T_c_bminus[:3, 3]
        for i, j in itertools.combinations(range(min(len(lines), cfg.line_max_count)), 2):
            n = []
            for rho, theta in (lines[i], lines[j]):
                c, s_ = math.cos(theta), math.sin(theta)
                v = np.array([cam.fx * c, cam.fy * s_, cam.cx * c + cam.cy * s_ - rho])
                n.append(v / np.linalg.norm(v))
            d = np.cross(n[0], n[1])
            if np.linalg.norm(d) < _MIN_PLANE_ANGLE:
                continue
            d /= np.linalg.norm(d)
            # the bisecting plane whose direction lies between the two half-spaces
            for n2 in (n[1], -n[1]):
                b = np.cross(d, n[0] - n2)
                if np.linalg.norm(b) < _MIN_PLANE_ANGLE:
                    continue
                b /= np.linalg.norm(b)
                if b[2] < 0.0:
                    b = -b
                dist = R / abs(b @ n[0])
                p_axis = dist * b
                if not (cfg.min_depth < p_axis[2] < cfg.max_depth):
                    continue
                dd = d if (p_axis - p_rcm) @ d > 0.0 else -d
                # axis point nearest (in the image) to the markers' centroid
                m = dets.mean(axis=0)
                ray = np.array([(m[0] - cam.cx) / cam.fx, (m[1] - cam.cy) / cam.fy, 1.0])
                # closest points of the axis and the centroid's viewing ray
                w0 = p_axis
                a_, b_, c_ = dd @ dd, dd @ ray, ray @ ray
                d_, e_ = dd @ w0, ray @ w0
                den = a_ * c_ - b_ * b_
                s0 = (b_ * e_ - c_ * d_) / den if abs(den) > _MIN_PLANE_ANGLE**2 else 0.0
                shifts = s0 + cfg.init_shift_step * np.arange(
                    -cfg.init_shift_count, cfg.init_shift_count + 1
                )
                x0 = np.cross(dd, [0.0, 0.0, 1.0])
                x0 /= np.linalg.norm(x0)
                y0 = np.cross(dd, x0)
                for phi in np.linspace(0.0, 2.0 * math.pi, cfg.init_roll_steps, endpoint=False):
                    x = math.cos(phi) * x0 + math.sin(phi) * y0
                    Rm = np.column_stack((x, np.cross(dd, x), dd))
                    for sh in shifts:
                        T = np.eye(4)
                        T[:3, :3] = Rm
                        T[:3, 3] = p_axis + sh * dd
                        out.append(T)
        if not out:
            return np.zeros((0, 4, 4))
        T_c_nb = np.array(out)
        return inverse(self.T_c_bminus) @ T_c_nb @ A_inv

    def _init_from_markers(self, obs: Observation, q: FloatArray, jaw: float) -> bool:
        """Replace the particles by a marker-based hypothesis if one scores better (see class doc)."""
        hyps = np.concatenate(
            (self.marker_hypotheses(obs, q, jaw), self.shaft_hypotheses(obs, q)), axis=0
        )
        if len(hyps) == 0:
            return False
        cfg = self.cfg
        zeros = np.zeros((len(hyps), self.n_corr))
        log_l, _, _ = self.log_likelihood(hyps, zeros, obs, q, jaw)
        # the best distinct hypotheses get a short refinement, the best of those the full one:
        # the raw scores of a coarse grid rank a 5-deg-off right pose below refined-able wrong
        # ones (a roll flip), and without the distinctness the refined ones are copies
        chosen = self._distinct(hyps, np.argsort(-log_l), q, cfg.init_coarse_candidates)
        gates = self._gate_schedule(cfg.init_coarse_iterations)
        coarse = [self._refine(hyps[i], np.zeros(self.n_corr), obs, q, jaw, gates) for i in chosen]
        E_c = np.array([e for e, _ in coarse])
        c_c = np.array([c for _, c in coarse])
        scores, _, _ = self.log_likelihood(E_c, c_c, obs, q, jaw)
        best = np.argsort(-scores)[: cfg.init_final_candidates]
        cands = [self._refine(E_c[i], c_c[i], obs, q, jaw) for i in best]
        E_c = np.array([e for e, _ in cands])
        c_c = np.array([c for _, c in cands])
        scores, matched, expected = self.log_likelihood(E_c, c_c, obs, q, jaw)
        # the sum-form likelihood barely charges expected features that are not seen: a roll
        # flip can outscore the right pose while it explains only half of what it expects, so
        # a candidate that explains enough (as a tracked estimate must) goes first
        explains = matched / np.maximum(expected, 1) >= cfg.reinit_confidence
        k = int(np.argmax(np.where(explains, scores, -np.inf) if explains.any() else scores))
        w = normalized_weights(self._log_w)
        E_now, c_now = self._mean(w, q)
        now, _, _ = self.log_likelihood(E_now[None], c_now[None], obs, q, jaw)
        # keep the current particles unless the markers explain clearly more, and enough
        if scores[k] <= now[0] + self.cfg.reinit_margin:
            return False
        if self._confidence(E_c[k], c_c[k], obs, q, jaw) < self.cfg.min_confidence:
            return False
        self._init_particles(E_c[k], c_c[k], q)
        return True

    def _distinct(self, hyps: FloatArray, order: IntArray, q: FloatArray, k: int) -> list[int]:
        """The first ``k`` of ``hyps[order]`` (K, 4, 4) whose link-n_b poses are pairwise distinct.

        Two poses are distinct when their positions differ by ``init_distinct_translation`` or
        their orientations by ``init_distinct_rotation`` (greedy non-maximum suppression).
        """
        cfg = self.cfg
        T = hyps @ self.kin.nb_pose(q)
        cos_min = math.cos(cfg.init_distinct_rotation)
        chosen: list[int] = []
        for i in order:
            if chosen:
                near = (
                    np.linalg.norm(T[chosen, :3, 3] - T[i, :3, 3], axis=1)
                    < cfg.init_distinct_translation
                )
                # cos of the relative rotation angle: (trace(R_a^T R_b) - 1) / 2
                cos_a = (np.einsum("kij,ij->k", T[chosen, :3, :3], T[i, :3, :3]) - 1.0) / 2.0
                if np.any(near & (cos_a > cos_min)):
                    continue
            chosen.append(int(i))
            if len(chosen) >= k:
                break
        return chosen

    def _gate_schedule(self, iterations: int) -> FloatArray:
        """Association gates (iterations,) [px] shrinking from ``point_gate`` to ``refine_gate``."""
        cfg = self.cfg
        return np.geomspace(cfg.point_gate, min(cfg.refine_gate, cfg.point_gate), iterations)

    def _refine(
        self,
        E: FloatArray,
        c: FloatArray,
        obs: Observation,
        q: FloatArray,
        jaw: float,
        gates: FloatArray | None = None,
        c_prior: FloatArray | None = None,
    ) -> tuple[FloatArray, FloatArray]:
        """:meth:`_gauss_newton` with the correction prior (the initialisation, the reset fit)."""
        E, c, _ = self._gauss_newton(E, c, obs, q, jaw, gates, c_prior)
        return E, c

    def _gauss_newton(
        self,
        E: FloatArray,
        c: FloatArray,
        obs: Observation,
        q: FloatArray,
        jaw: float,
        gates: FloatArray | None = None,
        c_prior: FloatArray | None = None,
        prior_information: FloatArray | None = None,
        use_outline: bool | None = None,
        cover_margin: float = 0.0,
        pixel_sigma: float = 1.0,
        outline_weight: float | None = None,
        huber: float | None = None,
    ) -> tuple[FloatArray, FloatArray, FloatArray | None]:
        """Gauss-Newton on the stereo reprojection error of the associated markers and lines.

        Nine parameters (a body twist of link n_b and the corrections); marker residuals in px,
        line residuals ``(d rho, d theta gamma_theta / gamma_rho) gamma_rho / gamma`` (their
        weight relative to the markers is the likelihood's). With ``silhouette_refine`` and the
        frame's edge maps (only while tracking: the sensor reset, a re-initialisation), also
        the offset [px] of each uncovered jaw-outline point along its outward image normal to
        the nearest metal-to-background crossing within ``silhouette_max_distance``
        (:meth:`EdgeMap.boundary_offset`; a boundary of the other polarity, e.g. the far side
        of a thin jaw, is never taken), weighted ``silhouette_gamma / (points per eye) / gamma``
        as in the likelihood; its Jacobian is the normal times the points' motion. Huber weights on
        all, and a prior of std ``correction_prior_sigma`` on the corrections, centred on
        ``c_prior`` (zero, i.e. the readings, by default).
        The association gate shrinks from ``point_gate`` to ``refine_gate`` over the iterations
        (or follows ``gates`` [px], one per iteration).

        The output filter's update: ``prior_information`` (9, 9) replaces the correction prior
        by a Gaussian about the start ``(E, c)`` (twist of link n_b, then corrections); the
        outline residuals are used when ``use_outline`` (None: ``silhouette_refine``), with
        ``cover_margin`` [px] for the covered test and weight ``outline_weight`` (None: as in
        the likelihood); residuals are divided by ``pixel_sigma``; Huber threshold ``huber``
        [px] (None: ``refine_huber``).

        Returns:
            ``(E, c, H)``: the fit and the information (9, 9) of its last step (None if no step
            was taken).
        """
        cfg = self.cfg
        A = self.kin.nb_pose(q)
        n_par = 6 + self.n_corr
        c0 = np.zeros(self.n_corr) if c_prior is None else c_prior
        steps = np.vstack((np.zeros(n_par), _FD_STEP * np.eye(n_par)))
        theta_w = cfg.line_gamma_theta / cfg.line_gamma_rho if cfg.line_gamma_rho > 0 else 0.0
        line_w = cfg.line_gamma_rho / cfg.point_gamma  # lines weigh as in the likelihood
        line_gate = (
            cfg.line_gamma_rho * cfg.line_gate_rho + cfg.line_gamma_theta * cfg.line_gate_theta
        )
        if gates is None:
            gates = self._gate_schedule(cfg.refine_iterations)
        eyes = np.array([[0.0, 0.0, 0.0], [self.cam.baseline, 0.0, 0.0]])
        use_sil = (
            (cfg.silhouette_refine if use_outline is None else use_outline)
            and self.kin.jaw is not None
            and (obs.edges_left is not None or obs.edges_right is not None)
        )
        # an outline point weighs as in the likelihood: gamma_s / (points per eye) per px, with
        # two contour points per fraction on each of the two jaws
        outline_points = 2 * 2 * len(cfg.silhouette_fractions)
        sil_w = cfg.silhouette_gamma / outline_points / cfg.point_gamma
        if outline_weight is not None:
            sil_w = outline_weight
        huber = cfg.refine_huber if huber is None else huber
        L_prior = None if prior_information is None else np.linalg.cholesky(prior_information).T
        x_start = np.concatenate((np.zeros(6), c))
        xi_moved = np.zeros(6)  # the fit's move of link n_b from the start (first order)
        H: FloatArray | None = None
        for gate in gates:
            E_b = self._perturb(np.broadcast_to(E, (n_par + 1, 4, 4)), A, steps[:, :6])
            c_b = c[None, :] + steps[:, 6:]
            view = self.markers_in_camera(E_b, c_b, q, jaw)
            T_c_nb = view.T_c_nb
            res, jac, norms = [], [], []
            n_points = 0
            parts = self.model.cylinders(T_c_nb, view.frames)
            cosv, hidden = self._facing_and_hidden(view, eyes, parts, cfg.fit_marker_min_cos)
            outline = None
            if use_sil:
                outline, _ = jaw_outline(self.model, T_c_nb, view.frames, cfg.silhouette_fractions)
                nominal = [(p0[:1], p1[:1], r) for p0, p1, r in parts]
                half = outline.shape[2] // 2  # the jaw axis points behind the two contours
                axis_pts = 0.5 * (outline[0, :, :half] + outline[0, :, half:])
                axis_pts = np.concatenate((axis_pts, axis_pts), axis=1)
            for e, (offset, dets, lines) in enumerate(
                (
                    (0.0, obs.markers_left, obs.lines_left),
                    (self.cam.baseline, obs.markers_right, obs.lines_right),
                )
            ):
                uv, vis = self.expected(
                    view, offset, cfg.fit_marker_min_cos, hidden=hidden[e], cosv=cosv[e]
                )
                if len(dets):
                    s = np.linalg.norm(uv[:1, :, None, :] - dets[None, None], axis=3)
                    s[~vis[:1]] = np.inf
                    _, col = gated_assignment(s, gate)
                    rows = np.flatnonzero(col[0] >= 0)
                    n_points += rows.size
                    r_m = uv[0, rows] - dets[col[0, rows]]
                    res.append(r_m.reshape(-1))
                    jac.append(((uv[1:, rows] - uv[:1, rows]) / _FD_STEP).reshape(n_par, -1).T)
                    norms.append(np.repeat(np.linalg.norm(r_m, axis=1), 2))
                edges = obs.edges_left if e == 0 else obs.edges_right
                if outline is not None and edges is not None:
                    uv_o = self.cam.project_eye(outline, offset)  # (n_par + 1, 2, 2 K, 2)
                    keep = ~covered_outline(nominal, self.cam, uv_o[:1], offset, cover_margin)
                    keep = keep[0].reshape(-1)
                    uv0 = uv_o[0].reshape(-1, 2)
                    normal = uv0 - self.cam.project_eye(axis_pts, offset).reshape(-1, 2)
                    normal /= np.maximum(
                        np.linalg.norm(normal, axis=1, keepdims=True), _MIN_NORMAL_PX
                    )
                    t_b = np.full(len(uv0), np.nan)
                    t_b[keep] = edges.boundary_offset(
                        uv0[keep], normal[keep], cfg.silhouette_search_step
                    )
                    ok = np.isfinite(t_b)
                    # point-to-boundary distance along the outline's normal, normal held fixed
                    r_s = -sil_w * t_b[ok]
                    duv = (uv_o[1:].reshape(n_par, -1, 2) - uv0[None])[:, ok] / _FD_STEP
                    res.append(r_s)
                    jac.append(sil_w * np.einsum("pmi,mi->mp", duv, normal[ok]))
                    norms.append(np.abs(r_s))
                if cfg.use_lines and len(lines):
                    pred, valid = shaft_lines(T_c_nb, self.model.shaft_radius, self.cam, offset)
                    if not valid.all():
                        continue
                    d_rho = pred[:, :, None, 0] - lines[None, None, :, 0]
                    d_th = np.angle(np.exp(1j * (pred[:, :, None, 1] - lines[None, None, :, 1])))
                    s_l = cfg.line_gamma_rho * np.abs(d_rho) + cfg.line_gamma_theta * np.abs(d_th)
                    _, col = gated_assignment(s_l[:1], line_gate)
                    rows = np.flatnonzero(col[0] >= 0)
                    for i in rows:
                        j = col[0, i]
                        r_i = line_w * np.array([d_rho[0, i, j], theta_w * d_th[0, i, j]])
                        J_i = (
                            line_w * np.stack((d_rho[1:, i, j], theta_w * d_th[1:, i, j]), axis=1)
                            - r_i[None]
                        ) / _FD_STEP
                        res.append(r_i)
                        jac.append(J_i.T)
                        norms.append(np.repeat(np.linalg.norm(r_i), 2))
            if n_points < _GN_MIN_POINTS:
                break
            r, J = np.concatenate(res), np.vstack(jac)
            # Huber weights per 2-D residual (a marker, or a line's rho/theta pair) and per
            # outline point: a partly hidden marker or a wrong line must not drag the fit (IRLS)
            norm = np.concatenate(norms)
            sw = np.sqrt(np.minimum(1.0, huber / np.maximum(norm, 1e-12)))
            r, J = r * sw / pixel_sigma, J * sw[:, None] / pixel_sigma
            if L_prior is None:
                # prior on the corrections (reading = truth, std correction_prior_sigma) in units
                # of the 1-px residuals: it fixes the directions the markers cannot see (wrist
                # yaw vs jaw when only one jaw's marker is visible)
                r = np.concatenate((r, (c - c0) / cfg.correction_prior_sigma))
                J_prior = np.zeros((self.n_corr, n_par))
                J_prior[:, 6:] = np.eye(self.n_corr) / cfg.correction_prior_sigma
            else:  # the output filter's predicted state
                dx = np.concatenate((xi_moved, c)) - x_start
                r = np.concatenate((r, L_prior @ dx))
                J_prior = L_prior
            J = np.vstack((J, J_prior))
            H = J.T @ J
            # Marquardt (scale-free) damping; the tiny ridge keeps unobserved parameters fixed
            H += _GN_DAMPING * np.diag(np.diag(H)) + _GN_RIDGE * np.trace(H) * np.eye(n_par)
            delta = -np.linalg.solve(H, J.T @ r)
            if not np.all(np.isfinite(delta)):
                break
            E = self._perturb(E[None], A, delta[None, :6])[0]
            c = c + delta[6:]
            xi_moved = xi_moved + delta[:6]
        return E, c, H

    def _per_joint(self, values: tuple[float, ...], name: str) -> FloatArray:
        if len(values) != self.kin.n_out:
            raise ConfigError(f"rcm_tracker.{name}", values, f"needs {self.kin.n_out} values")
        return np.array(values, dtype=np.float64)

    @staticmethod
    def _check_scalar(value: Any, name: str) -> float:
        try:
            x = float(value)
        except (TypeError, ValueError) as err:
            raise InputError(f"{name} must be a number, got {value!r}") from err
        if not math.isfinite(x):
            raise NonFiniteError(name, x)
        return x


#: Gauss-Newton steps of the Karcher mean (the particles are concentrated: the error after k
#: steps falls like spread^(2^k)).
_KARCHER_ITERATIONS = 3
#: An outline point this close [px] to its jaw axis's image has no normal (the search finds
#: no crossing along a zero normal, so the point is dropped).
_MIN_NORMAL_PX = 1e-9
#: Tangent planes closer than this (|n1 x n2|) give no shaft axis.
_MIN_PLANE_ANGLE = 1e-3
#: cv2.clipLine takes integer pixels: far-off projections of the shaft axis are clamped here [px].
_CLIP_PX = 1e6


def state_walk_stds(sig_t: float, sig_r: float, sig_rcm: float, sig_c: FloatArray) -> FloatArray:
    """:meth:`LumpedErrorTracker.random_walk_stds` as stds (9,) of (link-n_b twist, corrections).

    The rotation about the base is taken as a rotation of link n_b (its lever arm is left out).
    """
    return np.concatenate(([sig_t] * 3, [math.hypot(sig_r, sig_rcm)] * 3, sig_c))


def _log_mean_exp(x: FloatArray) -> float:
    """``log(mean(exp(x)))`` without overflow."""
    top = float(np.max(x))
    return top + math.log(float(np.mean(np.exp(x - top))))


def _kabsch_batch(src: FloatArray, dst: FloatArray) -> FloatArray:
    """Rigid transforms (K, 4, 4) with ``dst ~ R src + t`` for point sets (K, m, 3) each."""
    cs, cd = src.mean(axis=1), dst.mean(axis=1)
    H = np.einsum("kmi,kmj->kij", src - cs[:, None], dst - cd[:, None])
    U, _, Vt = np.linalg.svd(H)
    d = np.sign(np.linalg.det(np.einsum("kji,klj->kil", Vt, U)))
    D = np.tile(np.eye(3), (len(src), 1, 1))
    D[:, 2, 2] = d
    R = np.einsum("kji,kjl,klm->kim", Vt, D, np.transpose(U, (0, 2, 1)))
    T = np.tile(np.eye(4), (len(src), 1, 1))
    T[:, :3, :3] = R
    T[:, :3, 3] = cd - np.einsum("kij,kj->ki", R, cs)
    return T
