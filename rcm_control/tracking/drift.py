r"""Drift of the lumped transform predicted from estimated out-of-view joint errors.

With constant reading errors ``e`` of the out-of-view joints (``q_true = q_read + e``) and a
constant hand-eye error ``H``, the lumped transform is not constant: it is

.. math:: E(\tilde q) = H\, A(\tilde q + e)\, A(\tilde q)^{-1}, \qquad A = FK_{1..n_b},

so it moves as yaw, pitch and insertion move (roll motion leaves it unchanged). Richter's
random-walk filter follows that motion with a lag. :class:`DriftModel` fits ``H`` and ``e`` by
robust Gauss-Newton to a sliding window of the tracker's own confident estimates (link-n_b poses
``E A``) and predicts the increment of E between two readings,

.. math:: E_{k+1} = E_k\, A(\tilde q_k) A(\tilde q_k + \hat e)^{-1} A(\tilde q_{k+1} + \hat e)
    A(\tilde q_{k+1})^{-1},

which the filter applies to every particle before its random walk. A yaw error is not estimated
(prior std 0): the first joint turns about the base z axis, so its error is a constant factor of
``H`` and leaves E constant. The fit also gives the posterior std of ``e``; :meth:`noise_scale`
is its ratio to the prior std, by which the tracker scales its motion-driven noise (1 while
nothing is identified, towards ``noise_floor`` as ``e`` becomes known).
"""

from __future__ import annotations

import collections

import numpy as np
import numpy.typing as npt

from rcm_control.controllers.chain import BatchChain
from rcm_control.exceptions import ConfigError
from rcm_control.kinematics import PsmKinematics
from rcm_control.linalg import exp6, inverse, pose_error_batch
from rcm_control.tracking.config import DriftConfig

__all__ = ["DriftModel"]

FloatArray = npt.NDArray[np.float64]

#: Finite-difference step of the joint-error columns [rad or m].
_FD_STEP = 1e-5
#: Ridge of the normal equations (relative to their trace) for a step and for the covariance.
_STEP_RIDGE = 1e-9
_COV_RIDGE = 1e-12
#: Smallest residual norm dividing the Huber threshold (avoids 0 / 0).
_TINY = 1e-12


class DriftModel:
    """Estimate ``(H, e)`` from past lumped estimates; predict E's increment between readings.

    Args:
        kin: kinematics (n_out out-of-view joints).
        settings: the ``drift`` group of ``config/tracker.yaml`` (``enabled`` is the caller's).

    Raises:
        ConfigError: ``prior_sigma`` of the wrong length or negative.
    """

    def __init__(self, kin: PsmKinematics, settings: DriftConfig) -> None:
        sig = np.asarray(settings.prior_sigma, dtype=np.float64)
        if sig.shape != (kin.n_out,) or np.any(sig < 0.0) or not np.all(np.isfinite(sig)):
            raise ConfigError(
                "rcm_tracker.drift.prior_sigma",
                settings.prior_sigma,
                f"must be {kin.n_out} finite values >= 0",
            )
        self.kin, self.s = kin, settings
        self._chain = BatchChain(kin)
        self._free = np.flatnonzero(sig > 0.0)
        self._prior_sigma = sig[self._free]
        self._samples: collections.deque[tuple[float, FloatArray, FloatArray]] = (
            collections.deque()
        )
        self._t_fit: float | None = None
        self.clear()

    def clear(self) -> None:
        """Forget the samples and the estimate."""
        self._samples.clear()
        self._t_fit = None
        self.e_hat = np.zeros(self.kin.n_out)  #: (n_out,) estimated joint errors [rad or m]
        self.e_std = self._prior_sigma.copy()  #: posterior std of the estimated ones
        self.H = np.eye(4)  #: estimated hand-eye error factor of E

    @property
    def n_samples(self) -> int:
        """Samples in the window."""
        return len(self._samples)

    @property
    def active(self) -> bool:
        """Whether :meth:`increment` predicts (enough samples and something to estimate)."""
        return self._t_fit is not None

    def add(self, t: float, q: FloatArray, E: FloatArray) -> None:
        """Offer a confident estimate ``E`` (4, 4) at readings ``q`` (n,) and time ``t`` [s]."""
        s = self.s
        if self._samples and t - self._samples[-1][0] < s.sample_period:
            return
        self._samples.append((t, q[: self.kin.n_out].copy(), E @ self.kin.nb_pose(q)))
        while self._samples and t - self._samples[0][0] > s.window:
            self._samples.popleft()
        due = self._t_fit is None or t - self._t_fit >= s.refit_period
        if due and len(self._samples) >= s.min_samples and self._free.size > 0:
            self._fit()
            self._t_fit = t

    def increment(self, q_prev: FloatArray, q: FloatArray) -> FloatArray:
        """(4, 4) factor ``D`` with ``E(q) = E(q_prev) D`` (identity when not active)."""
        if not self.active:
            return np.eye(4)
        e = self._padded(self.e_hat)
        A0, A1 = self.kin.nb_pose(q_prev), self.kin.nb_pose(q)
        return A0 @ inverse(self.kin.nb_pose(q_prev + e)) @ self.kin.nb_pose(q + e) @ inverse(A1)

    def noise_scale(self) -> float:
        """Posterior / prior std of the estimated joint errors (max over joints), >= noise_floor."""
        if not self.active:
            return 1.0
        ratio = float(np.max(self.e_std / self._prior_sigma))
        return float(np.clip(ratio, self.s.noise_floor, 1.0))

    # ------------------------------------------------------------------ fit
    def _padded(self, e_out: FloatArray) -> FloatArray:
        e = np.zeros(self.kin.n)
        e[: self.kin.n_out] = e_out
        return e

    def _poses(self, Q: FloatArray, E_out: FloatArray) -> FloatArray:
        """``A(q_k + e_j)`` (J, K, 4, 4) of the window's readings Q (K, n_out), errors (J, n_out)."""
        K, n_out = Q.shape
        q = np.zeros((E_out.shape[0] * K, self.kin.n))
        q[:, :n_out] = (Q[None] + E_out[:, None]).reshape(-1, n_out)
        links = self._chain.forward(q, upto=n_out).links
        return links[:, n_out].reshape(E_out.shape[0], K, 4, 4)

    def _residual(self, H: FloatArray, A_e: FloatArray, T_meas: FloatArray) -> FloatArray:
        """Whitened residuals (K * 6,) of the model poses ``H A(q_k + e)`` against the samples."""
        r = pose_error_batch(H @ A_e, T_meas)
        w = np.array([1.0 / self.s.sigma_translation] * 3 + [1.0 / self.s.sigma_rotation] * 3)
        return (r * w).ravel()

    def _fit(self) -> None:
        """Robust Gauss-Newton on ``(H, e_free)`` with a Gaussian prior on ``e_free``."""
        Q = np.array([s[1] for s in self._samples])
        T_meas = np.array([s[2] for s in self._samples])
        e = self.e_hat.copy()
        free = self._free
        m = free.size
        H = self.H
        if self._t_fit is None:  # first fit: H from the latest sample, H A(q + e) = E A(q)
            H = T_meas[-1] @ inverse(self._poses(Q[-1:], e[None])[0, 0])
        prior_info = 1.0 / self._prior_sigma**2
        info = np.diag(np.concatenate((np.zeros(6), prior_info)))
        for _ in range(self.s.iterations):
            # A(q + e) and the finite-difference perturbations of the free joint errors at once
            E_d = np.repeat(e[None], m + 1, axis=0)
            E_d[np.arange(1, m + 1), free] += _FD_STEP
            A_all = self._poses(Q, E_d)
            A_e = A_all[0]
            r0 = self._residual(H, A_e, T_meas)
            J = np.empty((r0.size, 6 + m))
            for i in range(6):
                d = np.zeros(6)
                d[i] = _FD_STEP
                J[:, i] = (self._residual(exp6(d) @ H, A_e, T_meas) - r0) / _FD_STEP
            for i in range(m):
                J[:, 6 + i] = (self._residual(H, A_all[1 + i], T_meas) - r0) / _FD_STEP
            # Huber weights on the whitened residual norm of each sample
            norms = np.linalg.norm(r0.reshape(-1, 6), axis=1)
            wk = np.where(norms <= self.s.huber, 1.0, self.s.huber / np.maximum(norms, _TINY))
            W = np.repeat(wk, 6)
            JtW = J.T * W
            A = JtW @ J
            A[6:, 6:] += np.diag(prior_info)
            g = JtW @ r0
            g[6:] += prior_info * e[free]
            step = np.linalg.solve(A + _STEP_RIDGE * np.trace(A) * np.eye(6 + m), -g)
            H = exp6(step[:6]) @ H
            e[free] += step[6:]
            info = A
        cov = np.linalg.inv(info + _COV_RIDGE * np.trace(info) * np.eye(6 + m))
        self.H, self.e_hat = H, e
        self.e_std = np.sqrt(np.diag(cov)[6:])
