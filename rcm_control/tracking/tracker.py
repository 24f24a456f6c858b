"""The lumped-error tool tracker of Section III-A (Richter et al. 2021): the parts composed.

reference/tracking.md 1.2-1.7. Each frame: detect the features in windows around the last
estimate (:mod:`~rcm_control.tracking.features`); move the particles by the drift model's
increment (:mod:`~rcm_control.tracking.drift`) and the motion model
(:mod:`~rcm_control.tracking.motion`); redraw the lightest share around a fit started at the
particles' previous mean (sensor resetting, :mod:`~rcm_control.tracking.fit`); weight all by
the likelihood (:mod:`~rcm_control.tracking.likelihood`) and resample when ``N_eff`` is low
(:mod:`~rcm_control.tracking.particle_filter`); the estimate is the output filter's state
(:mod:`~rcm_control.tracking.output_filter`) or the particles' mean. The first frame, a
weak spell of ``reinit_after`` seconds, and features coming back after none were seen try a
marker initialisation (:mod:`~rcm_control.tracking.initialisation`); its candidate replaces the
particles only if its likelihood beats the current estimate's by ``reinit_margin`` and its
confidence reaches ``min_confidence``.
"""

from __future__ import annotations

import math
from collections.abc import Generator
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from rcm_control.camera import MarkerGeometry, StereoCamera
from rcm_control.exceptions import InputError, NonFiniteError, OutOfOrderError
from rcm_control.kinematics import PsmKinematics
from rcm_control.linalg import exp3, inverse
from rcm_control.lumped_bound import LumpedBound
from rcm_control.lumped_error import LumpedEstimate, imaginary_poses
from rcm_control.tracking.config import TrackerConfig
from rcm_control.tracking.drift import DriftModel
from rcm_control.tracking.features import Observation, SearchWindows, detect, search_windows
from rcm_control.tracking.fit import CorrectionPrior, FitOptions, Fitter
from rcm_control.tracking.initialisation import Initialiser
from rcm_control.tracking.likelihood import Likelihood
from rcm_control.tracking.markers import ObservedMerge, check_image
from rcm_control.tracking.motion import MotionModel, state_walk_stds
from rcm_control.tracking.output_filter import OutputFilter
from rcm_control.tracking.particle_filter import ParticleSet, effective_sample_size
from rcm_control.tracking.projection import ToolProjection
from rcm_control.validation import as_transform

__all__ = ["LumpedErrorTracker", "Observation", "TrackerConfig", "TrackerOutput"]

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class TrackerOutput:
    """One tracker step.

    Attributes:
        estimate: lumped transform and in-view corrections.
        T_c_tip: (4, 4) corrected tool-tip pose in the left camera frame.
        T_c_nb: (4, 4) corrected pose of link n_b in the left camera frame.
        confidence: posterior mean of the matched share of the features each particle expects
            (markers in both images and shaft lines), in [0, 1]; 0 when too few are detected.
        lost: True when the features vanished, the estimate explains too few of them, or it is
            implausible.
        n_features: detected markers + lines in both images.
        t: time of the frame [s].
        n_eff: effective sample size after the weight update, before any resampling.
        resampled: whether this step resampled.
        initialised: whether this step (re-)initialised the particles from the markers.
        plausible: whether some reading error within the bounds explains the estimate
            (:class:`rcm_control.lumped_bound.LumpedBound`); False makes it lost.
        bound_violation: the bound check's violation (<= 1 plausible).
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
    plausible: bool
    bound_violation: float


def _log_mean_exp(x: FloatArray) -> float:
    """``log(mean(exp(x)))`` without overflow."""
    top = float(np.max(x))
    return top + math.log(float(np.mean(np.exp(x - top))))


class LumpedErrorTracker:
    """Particle-filter tracker of the lumped error and the in-view joint corrections.

    Args:
        kin: kinematics (markers and shaft from the tool file).
        cam: the rectified stereo pair.
        cfg: tracker configuration (:meth:`TrackerConfig.from_yaml` by default).
        T_c_bminus: (4, 4) calibrated hand-eye (camera <- base).
        rng: the only source of randomness.
        markers: the marker discs (:meth:`MarkerGeometry.from_config` by default).

    Its parts are public for inspection: :attr:`projection`, :attr:`likelihood`,
    :attr:`fitter`, :attr:`motion`, :attr:`initialiser`, :attr:`output_filter`, :attr:`drift`
    (None when off), :attr:`bound`.
    """

    def __init__(
        self,
        kin: PsmKinematics,
        cam: StereoCamera,
        cfg: TrackerConfig | None,
        T_c_bminus: Any,
        rng: np.random.Generator,
        markers: MarkerGeometry | None = None,
    ) -> None:
        self.kin, self.cam = kin, cam
        self.cfg = cfg if cfg is not None else TrackerConfig.from_yaml()
        self.T_c_bminus = as_transform(T_c_bminus, "T_c_bminus")
        self.rng = rng
        c = self.cfg
        self.projection = ToolProjection(
            kin,
            cam,
            self.T_c_bminus,
            markers if markers is not None else MarkerGeometry.from_config(),
            c.likelihood.image_margin,
            c.likelihood.marker_merge_margin,
            ObservedMerge(
                c.likelihood.marker_merge_margin_observed,
                c.likelihood.marker_merge_tolerance,
                c.likelihood.point_gate,
            ),
        )
        self.model = self.projection.model
        self.n_corr = kin.n_in + 1  # wrist corrections + jaw
        self.likelihood = Likelihood(self.projection, c.likelihood)
        self.fitter = Fitter(self.projection, c.likelihood, c.fit)
        self.motion = MotionModel(kin, c.particle_filter)
        self.bound = LumpedBound(kin, c.lumped_bound)
        self.initialiser = Initialiser(
            self.projection, self.likelihood, self.fitter, c.initialisation, c.recovery, self.bound
        )
        self.output_filter = OutputFilter(c.output_filter, c.fit, self.fitter)
        self.drift = DriftModel(kin, c.drift) if c.drift.enabled else None
        self._particles = ParticleSet(c.particle_filter, self.n_corr)
        self._q_prev: FloatArray | None = None
        self._t_prev: float | None = None
        self._jaw_prev = 0.0
        self._weak_since: float | None = None  # start of the current low-confidence spell
        self._last_reinit: float | None = None  # time of the last marker re-initialisation try
        # a re-initialisation search spread over frames (while the estimate is only weak)
        self._search: Generator[None, None, tuple[FloatArray, FloatArray, float] | None] | None
        self._search = None
        self._search_start: tuple[FloatArray, FloatArray] | None = None
        self.reinit_attempts = 0  #: re-initialisations tried (shaft twins and searches)
        self.reinits = 0  #: ... whose candidate replaced the particles (the first one not counted)
        self._t_start: float | None = None  # time of the first frame or the last initialisation
        self._was_blind = False  # the previous frame had too few features
        # the particles' own mean (E, c) of the last frame: their reset fit starts there, so
        # the output filter never steers the particles it is checked against
        self._pf_mean: tuple[FloatArray, FloatArray] | None = None
        self._last: TrackerOutput | None = None
        # the last bound check's reading error: the next check starts its solve there
        self._bound_start: FloatArray | None = None

    # ------------------------------------------------------------------ inspection
    @property
    def initialised(self) -> bool:
        """Whether a first frame has been processed."""
        return self._t_prev is not None

    @property
    def particles(self) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Copies of ``(E (N, 4, 4), corrections (N, n_in + 1), normalised weights (N,))``."""
        p = self._particles
        return p.E.copy(), p.c.copy(), p.weights()

    def set_particles(self, E: Any, c: Any) -> None:
        """Replace the particles by ``(E (N, 4, 4), c (N, n_in + 1))`` with equal weights.

        Their mean becomes the start of the next sensor-reset fit (as after a frame).

        Raises:
            InputError: shapes that do not match the particle count.
        """
        N = self.cfg.particle_filter.num_particles
        E = np.array(E, dtype=np.float64)
        c = np.array(c, dtype=np.float64)
        if E.shape != (N, 4, 4) or c.shape != (N, self.n_corr):
            raise InputError(
                f"particles must be ({N}, 4, 4) and ({N}, {self.n_corr}), "
                f"got {E.shape} and {c.shape}"
            )
        p = self._particles
        p.E, p.c, p.log_w = E, c, np.zeros(N)
        if self._q_prev is not None:
            self._pf_mean = p.mean(p.weights(), self.kin.nb_pose(self._q_prev))

    @property
    def last(self) -> TrackerOutput | None:
        """The last step's output (None before the first frame)."""
        return self._last

    def search_windows(self) -> SearchWindows:
        """Where the next frame's features are searched: around the last estimate, unless lost."""
        last = self._last
        if last is None or last.lost or self._q_prev is None:
            return SearchWindows()
        c = self.cfg
        est = last.estimate
        corr = np.concatenate((est.in_view_correction, [est.jaw_correction]))
        return search_windows(
            self.projection,
            c.detection,
            c.likelihood.silhouette_fractions,
            c.initialisation.min_depth,
            est.T_bminus_bplus,
            corr,
            self._q_prev,
            self._jaw_prev,
            last.T_c_nb,
        )

    # ------------------------------------------------------------------ steps
    def observe(self, left: Any, right: Any) -> Observation:
        """Validate a stereo pair and detect its features in :meth:`search_windows`.

        Raises:
            ImageError: empty image or not 8-bit BGR. ShapeError: wrong size.
        """
        shape = (self.cam.height, self.cam.width)
        left = check_image(left, "left", shape)
        right = check_image(right, "right", shape)
        return detect(
            left,
            right,
            self.cfg.detection,
            self.search_windows(),
            self.cfg.likelihood.use_silhouette,
        )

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
        cfg, pf = self.cfg, self._particles
        A = self.kin.nb_pose(q)
        initialised = False
        if self._t_prev is None:
            pf.spread_around(np.eye(4), np.zeros(self.n_corr), A, self.rng)
            initialised = self._adopt(self.initialiser.best(obs, q, jaw), obs, q, jaw, A)
        else:
            self._predict(q, t)
        enough = obs.n_markers >= cfg.recovery.min_features
        resampled = False
        n_eff = effective_sample_size(pf.weights())
        confidence = 0.0
        if enough:
            N = cfg.particle_filter.num_particles
            scale = cfg.likelihood.log_likelihood_scale
            prior_level = _log_mean_exp(pf.log_w)
            k = round(cfg.particle_filter.reset_fraction * N) if not initialised else 0
            E_new, c_new = self._reset_candidates(obs, q, jaw, k, t)
            # one batched likelihood for the particles and the reset candidates
            log_l, matched, expected = self.likelihood(
                np.concatenate((pf.E, E_new)),
                np.concatenate((pf.c, c_new)),
                obs,
                q,
                jaw,
                self._pf_mean,
            )
            pf.log_w = pf.log_w + scale * log_l[:N]
            w = pf.weights()
            # posterior expectation of the matched share of the expected features
            confidence = float(w @ (matched[:N] / np.maximum(expected[:N], 1)))
            if k > 0:  # sensor resetting: the candidates replace the lightest particles
                idx = np.argsort(pf.log_w)[:k]
                pf.E[idx], pf.c[idx] = E_new, c_new
                pf.log_w[idx] = prior_level + scale * log_l[N:]
            pf.log_w -= pf.log_w.max()
            w = pf.weights()
            n_eff = effective_sample_size(w)
            if n_eff < cfg.particle_filter.resample_threshold * N:
                pf.resample(w, self.rng)
                resampled = True
        w = pf.weights()
        E_mean, c_mean = pf.mean(w, A)
        self._pf_mean = (E_mean, c_mean)
        if cfg.output_filter.enabled:
            E_pf, c_pf = E_mean, c_mean
            E_mean, c_mean = self.output_filter.step(
                E_pf,
                c_pf,
                lambda: pf.covariance(w, E_pf, c_pf, A),
                lambda E, c: self.likelihood(E, c, obs, q, jaw)[0],
                obs,
                q,
                jaw,
                A,
                enough and not initialised,
            )
        rec = cfg.recovery
        check = self.bound.check(E_mean, q, self._bound_start)
        # an estimate no reading error within the bounds explains is lost, and searched at once
        implausible = not check.plausible
        lost = (not enough) or confidence < rec.min_confidence or implausible
        weak = (not enough) or confidence < rec.reinit_confidence or implausible
        self._weak_since = (t if self._weak_since is None else self._weak_since) if weak else None
        if initialised or not enough:
            self._search = None  # a new start, or no features to score a candidate on
        due = (
            not initialised
            and enough
            and self._weak_since is not None
            and (self._was_blind or implausible or t - self._weak_since >= rec.reinit_after)
            and (self._last_reinit is None or t - self._last_reinit >= rec.reinit_after)
        )
        best: tuple[FloatArray, FloatArray, float] | None = None
        searched = False
        if implausible and enough and not initialised:
            # the markers' near symmetry first: the estimate turned about its shaft
            self.reinit_attempts += 1
            best = self._plausible_twin(E_mean, c_mean, obs, q, jaw, A)
            searched = best is not None
            if searched:
                self._search = None
        if not searched and due and (lost or self._was_blind):  # nothing to keep: search now
            self._search = None
            self._last_reinit = t
            self.reinit_attempts += 1
            best, searched = self.initialiser.best(obs, q, jaw), True
        elif not searched and due and self._search is None:  # weak only: over the next frames
            self._last_reinit = t
            self.reinit_attempts += 1
            self._search = self.initialiser.search(obs, q, jaw)
            # the particles' link n_b and A at its frame: its candidate is carried forward from them
            self._search_start = (self._pf_mean[0] @ A, A)
        if not searched and self._search is not None:
            best, searched = self._advance_search(rec.reinit_units_per_frame)
            if searched:
                self._last_reinit = t
                if best is not None:
                    best = self._carried_forward(best, obs, q, jaw, A)
        if searched and self._adopt(best, obs, q, jaw, A, implausible):
            initialised = True
            self.reinits += 1
            E_mean, c_mean = pf.mean(pf.weights(), A)
            self._pf_mean = (E_mean, c_mean)
            self.output_filter.clear()  # it restarts from the new particles
            confidence = self.likelihood.confidence(E_mean, c_mean, obs, q, jaw)
            check = self.bound.check(E_mean, q)  # a new estimate: the solve starts at zero
            lost = confidence < rec.min_confidence or not check.plausible
        self._was_blind = not enough
        self._bound_start = check.joint_error
        self._q_prev, self._t_prev, self._jaw_prev = q.copy(), t, jaw
        if initialised or self._t_start is None:
            self._t_start = t
        if self.drift is not None and not initialised and not weak:
            self.drift.add(t, q, E_mean)
        est = LumpedEstimate(E_mean, c_mean[: self.kin.n_in].copy(), float(c_mean[-1]))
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
            plausible=check.plausible,
            bound_violation=check.violation,
        )
        return self._last

    # ------------------------------------------------------------------ parts of a step
    def _advance_search(
        self, units: int
    ) -> tuple[tuple[FloatArray, FloatArray, float] | None, bool]:
        """Run up to ``units`` units of the running search: ``(candidate, finished)``."""
        assert self._search is not None
        for _ in range(units):
            try:
                next(self._search)
            except StopIteration as done:
                self._search = None
                return done.value, True
        return None, False

    def _plausible_twin(
        self,
        E: FloatArray,
        c: FloatArray,
        obs: Observation,
        q: FloatArray,
        jaw: float,
        A: FloatArray,
    ) -> tuple[FloatArray, FloatArray, float] | None:
        """The best plausible turn of an implausible estimate about its shaft, or None.

        Each of ``recovery.twin_turns`` turns ``E`` about z of its link n_b (``A``: the link's
        pose at ``q``), gets the initialisation's short refinement on this frame, and is kept
        when the bound finds it plausible; the best-scoring one is the candidate.
        """
        short = self.fitter.refinement(self.cfg.initialisation.coarse_iterations)
        fits = []
        for angle in self.cfg.recovery.twin_turns:
            turn = np.eye(4)
            turn[:3, :3] = exp3(np.array([0.0, 0.0, angle]))
            fit = self.fitter.fit(E @ A @ turn @ inverse(A), c, obs, q, jaw, short)
            if self.bound.check(fit.E, q).plausible:
                fits.append(fit)
        if not fits:
            return None
        scores, _, _ = self.likelihood(
            np.array([f.E for f in fits]), np.array([f.c for f in fits]), obs, q, jaw
        )
        k = int(np.argmax(scores))
        return fits[k].E, fits[k].c, float(scores[k])

    def _carried_forward(
        self,
        best: tuple[FloatArray, FloatArray, float],
        obs: Observation,
        q: FloatArray,
        jaw: float,
        A: FloatArray,
    ) -> tuple[FloatArray, FloatArray, float]:
        """A search's candidate from an earlier frame, moved to this one and refined on it.

        The lumped transform moves with the arm, and the candidate's offset from the particles
        (e.g. half a turn about the shaft) holds in link n_b: it is applied to the particles'
        mean of this frame, then refined (a full refinement) on this frame's features.
        """
        assert self._pf_mean is not None and self._search_start is not None
        E_k, c_k, score = best
        P_s, A_s = self._search_start
        offset = inverse(P_s) @ E_k @ A_s
        E_now = self._pf_mean[0] @ A @ offset @ inverse(A)
        full = self.fitter.refinement(self.cfg.fit.iterations)
        fit = self.fitter.fit(E_now, c_k, obs, q, jaw, full)
        return fit.E, fit.c, score

    def _adopt(
        self,
        best: tuple[FloatArray, FloatArray, float] | None,
        obs: Observation,
        q: FloatArray,
        jaw: float,
        A: FloatArray,
        implausible: bool = False,
    ) -> bool:
        """Spread the particles around candidate ``best`` if it explains this frame clearly better.

        ``A`` (4, 4) is the link-n_b pose of ``q``. The candidate may come from a search over
        earlier frames: it is scored on this one. When the current estimate is ``implausible``,
        a plausible candidate that explains the frame (``min_confidence``) is enough.
        """
        if best is None or not self.bound.check(best[0], q).plausible:
            return False
        E_k, c_k, _ = best
        pf = self._particles
        E_now, c_now = pf.mean(pf.weights(), A)
        scores, matched, expected = self.likelihood(
            np.stack((E_now, E_k)), np.stack((c_now, c_k)), obs, q, jaw
        )
        share = matched / np.maximum(expected, 1)
        rec = self.cfg.recovery
        if share[1] < rec.min_confidence:
            return False
        # the markers explained clearly better, or (as the initialiser's choice) the candidate
        # explains what it expects and the current state does not: the sum likelihood barely
        # charges expected features that are not seen, and a half turn can outscore the truth
        explains = share[1] >= rec.reinit_confidence > share[0]
        if not (scores[1] > scores[0] + rec.reinit_margin or explains or implausible):
            return False
        pf.spread_around(E_k, c_k, A, self.rng)
        return True

    def _predict(self, q: FloatArray, t: float) -> None:
        """Move the particles (drift increment, then the motion model); prepare the filter's."""
        if self._q_prev is None or self._t_prev is None:
            return
        pf, kin = self._particles, self.kin
        dt = min(max(t - self._t_prev, 0.0), self.cfg.particle_filter.max_dt)
        dq = q[: kin.n_out] - self._q_prev[: kin.n_out]
        scale = 1.0
        drift = np.eye(4)
        if self.drift is not None:  # predicted drift first; the noise covers what it misses
            drift = self.drift.increment(self._q_prev, q)
            pf.E = pf.E @ drift
            scale = self.drift.noise_scale()
        stds = self.motion.walk_stds(dt, dq, scale)
        active = self.drift is not None and self.drift.active
        self.output_filter.predict(drift, state_walk_stds(*stds), active)
        pf.E, pf.c = self.motion.move(pf.E, pf.c, q, dq, stds, self.rng)

    def _reset_candidates(
        self, obs: Observation, q: FloatArray, jaw: float, k: int, t: float
    ) -> tuple[FloatArray, FloatArray]:
        """``k`` sensor-reset candidates around a fit started at the particles' previous mean.

        Not the output filter's estimate: the filter is checked against the particles. During
        the start-up exploration (``explore_window`` after an initialisation) some get their
        corrections spread wide (:meth:`ParticleSet.redraw`).
        """
        if k == 0:
            return np.zeros((0, 4, 4)), np.zeros((0, self.n_corr))
        pfc = self.cfg.particle_filter
        if self._pf_mean is not None:  # the particles' previous mean (E does not depend on q)
            E_m, c_m = self._pf_mean
        else:
            E_m, c_m = np.eye(4), np.zeros(self.n_corr)
        fc = self.cfg.fit
        options = FitOptions(
            np.full(pfc.reset_iterations, fc.gate),
            fc.huber,
            CorrectionPrior(c_m, fc.correction_prior_sigma),
        )
        fit = self.fitter.fit(E_m, c_m, obs, q, jaw, options)
        exploring = self._t_start is not None and t - self._t_start < pfc.explore_window
        return self._particles.redraw(fit.E, fit.c, k, self.kin.nb_pose(q), self.rng, exploring)

    @staticmethod
    def _check_scalar(value: Any, name: str) -> float:
        try:
            x = float(value)
        except (TypeError, ValueError) as err:
            raise InputError(f"{name} must be a number, got {value!r}") from err
        if not math.isfinite(x):
            raise NonFiniteError(name, x)
        return x
