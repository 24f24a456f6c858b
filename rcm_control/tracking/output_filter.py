"""The output filter: an iterated Kalman filter beside the particles whose state is the estimate.

An addition to the estimate of reference/tracking.md 1.7 (the particles' weighted mean).
Richter's sum likelihood is robust but weak, and the particles need several frames to move to
a feature that has just appeared. The output filter's state is the link-n_b twist and the
corrections (9 unknowns). It predicts with the particles' drift increment and random walk
(:class:`~rcm_control.tracking.motion.MotionModel`; the lumped walk times ``walk_scale`` while
the drift model predicts nothing), and its update is the fit
(:class:`~rcm_control.tracking.fit.Fitter`: markers, shaft lines, jaw-outline offsets) with the
predicted state as a :class:`~rcm_control.tracking.fit.StatePrior`. The covariance is the
inverse of the last step's information. It (re)starts from the particles' mean at an
initialisation and without features (the estimate is then that mean), and after a failed update
or whenever the particles' mean lies beyond ``gate`` (squared Mahalanobis distance under both
covariances) from its update. Then the restart is updated on the same frame (from the particles'
mean with the start's wide prior; the mean itself if that update fails), and the frame's
likelihood decides between it and the filter's update: a diverged filter does not explain the
frame, while at frame rates below about 10 Hz it is the particles' mean that lags by millimetres.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import numpy.typing as npt

from rcm_control.linalg import inverse, log6
from rcm_control.tracking.config import FitConfig, OutputFilterConfig
from rcm_control.tracking.features import Observation
from rcm_control.tracking.fit import FitOptions, Fitter, OutlineTerm, StatePrior

FloatArray = npt.NDArray[np.float64]


class OutputFilter:
    """See the module doc.

    Args:
        cfg: its settings.
        fit: the fit's gate and correction prior (its initial correction std).
        fitter: the update's Gauss-Newton fit.
    """

    def __init__(self, cfg: OutputFilterConfig, fit: FitConfig, fitter: Fitter) -> None:
        self.cfg, self.fit_cfg, self.fitter = cfg, fit, fitter
        n = 6 + fitter.n_corr
        self._state: tuple[FloatArray, FloatArray, FloatArray] | None = None
        self._drift = np.eye(4)
        self._walk = np.zeros(n)
        self._options = FitOptions(
            gates=np.full(cfg.iterations, fit.gate),
            huber=cfg.huber,
            prior=StatePrior(np.eye(n)),  # replaced by each update's prediction
            pixel_sigma=cfg.pixel_sigma,
            outline=OutlineTerm(
                cfg.pixel_sigma / cfg.outline_sigma, cfg.cover_margin, cfg.search_step
            ),
        )
        if cfg.enabled:  # the reset fit's linearisation then serves this filter's update too
            fitter.shared_outline = self._options.outline

    @property
    def state(self) -> tuple[FloatArray, FloatArray, FloatArray] | None:
        """Copies of ``(E (4, 4), c, covariance (9, 9))``, None before its first start."""
        if self._state is None:
            return None
        return tuple(x.copy() for x in self._state)  # type: ignore[return-value]

    def set_state(self, E: FloatArray, c: FloatArray, P: FloatArray) -> None:
        """Replace the state (e.g. to test the gate)."""
        self._state = (np.array(E, dtype=np.float64), np.array(c, dtype=np.float64), np.array(P))

    @property
    def walk(self) -> FloatArray:
        """The last prediction's random-walk stds (9,) of (link-n_b twist, corrections)."""
        return self._walk.copy()

    def clear(self) -> None:
        """Forget the state: the next :meth:`step` restarts from the particles."""
        self._state = None

    def predict(self, drift: FloatArray, walk: FloatArray, drift_active: bool) -> None:
        """Store the drift factor (4, 4) and walk stds (9,) of the next update.

        While the drift model is inactive the lumped part of the walk is ``walk_scale`` wider.
        """
        self._drift = drift
        self._walk = walk.copy()
        if not drift_active:
            self._walk[:6] *= self.cfg.walk_scale

    def _start(self, E: FloatArray, c: FloatArray) -> None:
        sigma = np.array(
            [self.cfg.sigma_translation] * 3
            + [self.cfg.sigma_rotation] * 3
            + [self.fit_cfg.correction_prior_sigma] * len(c)
        )
        self._state = (E.copy(), c.copy(), np.diag(sigma**2))

    def step(
        self,
        E_pf: FloatArray,
        c_pf: FloatArray,
        particle_cov: Callable[[], FloatArray],
        score: Callable[[FloatArray, FloatArray], FloatArray],
        obs: Observation,
        q: FloatArray,
        jaw: float,
        A: FloatArray,
        usable: bool,
    ) -> tuple[FloatArray, FloatArray]:
        """The estimate ``(E, c)`` of this frame from the particles' mean ``(E_pf, c_pf)``.

        ``particle_cov()`` gives the particles' covariance (9, 9) about their mean (called only
        for the gate); ``score(E (K, 4, 4), c (K, n_c))`` their log-likelihoods (K,) on this
        frame (called only when the gate fails); ``A`` (4, 4) is the link-n_b pose of ``q``;
        ``usable`` False (no features, or an initialisation) restarts the filter.
        """
        if self._state is None or not usable:
            self._start(E_pf, c_pf)
            return E_pf, c_pf
        E, c, P = self._state
        updated = self._update(E @ self._drift, c, P + np.diag(self._walk**2), obs, q, jaw)
        if updated is not None:
            E_f, c_f, P_f = updated
            d = np.concatenate((log6(inverse(E_f @ A) @ E_pf @ A), c_pf - c_f))
            m2 = float(d @ np.linalg.solve(P_f + particle_cov(), d))
            if math.isfinite(m2) and m2 <= self.cfg.gate:
                self._state = updated
                return E_f, c_f
        # far from the particles (or a failed update): a restart at their mean, updated on this
        # frame's features with the start's wide prior (the mean itself if that update fails);
        # the frame's likelihood decides between it and the filter's update (the particles' mean
        # lags at low frame rates, a diverged filter does not explain the frame)
        self._start(E_pf, c_pf)
        assert self._state is not None
        restart = self._update(*self._state, obs, q, jaw) or self._state
        if updated is not None:
            s_kept, s_restart = score(
                np.stack((updated[0], restart[0])), np.stack((updated[1], restart[1]))
            )
            if s_kept >= s_restart:
                self._state = updated
                return updated[0], updated[1]
        self._state = restart
        return restart[0], restart[1]

    def _update(
        self,
        E: FloatArray,
        c: FloatArray,
        P: FloatArray,
        obs: Observation,
        q: FloatArray,
        jaw: float,
    ) -> tuple[FloatArray, FloatArray, FloatArray] | None:
        """The fit from the prior ``(E, c, P)``: ``(E, c, covariance)``, None if it failed."""
        options = FitOptions(
            self._options.gates,
            self._options.huber,
            StatePrior(np.linalg.inv(P)),
            self._options.pixel_sigma,
            self._options.outline,
        )
        fit = self.fitter.fit(E, c, obs, q, jaw, options)
        E_f, c_f, H = fit.E, fit.c, fit.information
        if H is None or not (np.all(np.isfinite(E_f)) and np.all(np.isfinite(c_f))):
            return None
        P_f = np.linalg.inv(H)
        return E_f, c_f, 0.5 * (P_f + P_f.T)
