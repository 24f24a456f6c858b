"""The particle set of the tracker: weights, N_eff, systematic resampling, the weighted mean.

reference/tracking.md 1.2 (the state: lumped transform E and in-view corrections c per
particle) and 1.7 (resampling when ``N_eff < threshold * N``, the estimate as the weighted
mean). Randomness comes only from the numpy Generator passed in. The resampling test is the
intended ``N_eff < threshold * N`` (the public Python port compares ``0.5 > N_eff`` and never
resamples; reference/tracking.md 1.8, bug 1). The sensor reset's redraw (an addition, Lenser
and Veloso 2000) is :meth:`ParticleSet.redraw`.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from rcm_control.exceptions import InputError
from rcm_control.linalg import inverse, log3_batch, mean_rotation
from rcm_control.tracking.config import ParticleFilterConfig
from rcm_control.tracking.projection import perturb

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.intp]

#: Gauss-Newton steps of the Karcher mean (the particles are concentrated: the error after k
#: steps falls like spread^(2^k)).
_KARCHER_ITERATIONS = 3


def normalized_weights(log_w: FloatArray) -> FloatArray:
    """Weights (N,) summing to one from log-weights (N,) (max-shifted, so no underflow to all-zero).

    Raises:
        InputError: empty input, or every log-weight is -inf or NaN.
    """
    log_w = np.asarray(log_w, dtype=np.float64)
    if log_w.size == 0:
        raise InputError("log_w: no particles")
    top = np.max(log_w)
    if not np.isfinite(top):
        raise InputError(f"log_w: no finite log-weight (max {top})")
    w = np.exp(log_w - top)
    w[~np.isfinite(w)] = 0.0
    return w / w.sum()


def effective_sample_size(w: FloatArray) -> float:
    """``N_eff = 1 / sum(w^2)`` of normalised weights (between 1 and N)."""
    return float(1.0 / np.sum(np.square(w)))


def needs_resampling(w: FloatArray, threshold: float) -> bool:
    """True when ``N_eff < threshold * N``."""
    return effective_sample_size(w) < threshold * w.shape[0]


def systematic_resample(w: FloatArray, rng: np.random.Generator) -> IntArray:
    """Indices (N,) of the survivors: one uniform offset, N evenly spaced pointers into the CDF."""
    n = w.shape[0]
    positions = (rng.uniform() + np.arange(n)) / n
    cdf = np.cumsum(w)
    cdf[-1] = 1.0  # guard against round-off
    return np.searchsorted(cdf, positions, side="right").clip(0, n - 1)


class ParticleSet:
    """Particles ``E`` (N, 4, 4), corrections ``c`` (N, n_c) and log-weights (N,).

    Args:
        cfg: count, initial and redraw spreads.
        n_corr: corrections per particle (wrist + jaw).
    """

    def __init__(self, cfg: ParticleFilterConfig, n_corr: int) -> None:
        self.cfg, self.n_corr = cfg, n_corr
        N = cfg.num_particles
        self.E = np.tile(np.eye(4), (N, 1, 1))
        self.c = np.zeros((N, n_corr))
        self.log_w = np.zeros(N)

    def weights(self) -> FloatArray:
        """Normalised weights (N,)."""
        return normalized_weights(self.log_w)

    def spread_around(
        self, E0: FloatArray, c0: FloatArray, A: FloatArray, rng: np.random.Generator
    ) -> None:
        """Equal-weight particles around ``(E0, c0)`` with the ``init_sigma_*`` spreads."""
        cfg, N = self.cfg, self.cfg.num_particles
        sig = np.array([cfg.init_sigma_translation] * 3 + [cfg.init_sigma_rotation] * 3)
        xi = rng.normal(size=(N, 6)) * sig
        self.E = perturb(np.broadcast_to(E0, (N, 4, 4)), A, xi)
        sig_c = np.array([cfg.init_sigma_joint] * (self.n_corr - 1) + [cfg.init_sigma_jaw])
        self.c = c0[None, :] + rng.normal(size=(N, self.n_corr)) * sig_c
        self.log_w = np.zeros(N)

    def redraw(
        self,
        E_r: FloatArray,
        c_r: FloatArray,
        k: int,
        A: FloatArray,
        rng: np.random.Generator,
        exploring: bool,
    ) -> tuple[FloatArray, FloatArray]:
        """``k`` sensor-reset candidates ``(E (k, 4, 4), c (k, .))`` around the fit ``(E_r, c_r)``.

        Spreads ``reset_sigma_*``; ``exploring`` (the start-up after an initialisation):
        ``explore_fraction`` of them get their corrections spread by ``explore_sigma_joint``
        as well, so that the silhouettes can pick the corrections once the jaws show.
        """
        cfg = self.cfg
        xi = rng.normal(size=(k, 6)) * np.array(
            [cfg.reset_sigma_translation] * 3 + [cfg.reset_sigma_rotation] * 3
        )
        E_new = perturb(np.broadcast_to(E_r, (k, 4, 4)), A, xi)
        c_new = c_r[None] + rng.normal(size=(k, self.n_corr)) * cfg.reset_sigma_joint
        m = round(cfg.explore_fraction * k) if exploring else 0
        if m > 0 and cfg.explore_sigma_joint > 0.0:
            c_new[:m] += rng.normal(size=(m, self.n_corr)) * cfg.explore_sigma_joint
        return E_new, c_new

    def resample(self, w: FloatArray, rng: np.random.Generator) -> None:
        """Systematic resampling by the weights ``w`` (N,); equal weights after."""
        idx = systematic_resample(w, rng)
        self.E, self.c = self.E[idx], self.c[idx]
        self.log_w = np.zeros(self.cfg.num_particles)

    def mean(self, w: FloatArray, A: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Weighted mean state: link-n_b poses averaged (Karcher on SO(3)), mapped back to E."""
        T = self.E @ A  # T_bminus_nb of every particle
        T_mean = np.eye(4)
        T_mean[:3, 3] = w @ T[:, :3, 3]
        T_mean[:3, :3] = mean_rotation(T[:, :3, :3], w, _KARCHER_ITERATIONS)
        return T_mean @ inverse(A), w @ self.c

    def covariance(self, w: FloatArray, E: FloatArray, c: FloatArray, A: FloatArray) -> FloatArray:
        """Diagonal covariance (9, 9) about ``(E, c)``: link-n_b twist, corrections."""
        T, T_m = self.E @ A, E @ A
        dp = (T[:, :3, 3] - T_m[:3, 3]) @ T_m[:3, :3]  # in the mean's link-n_b frame
        dw = log3_batch(np.swapaxes(T_m[None, :3, :3], 1, 2) @ T[:, :3, :3])
        d = np.concatenate((dp, dw, self.c - c[None]), axis=1)
        return np.diag(w @ (d * d))
