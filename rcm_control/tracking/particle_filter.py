"""Generic particle-filter pieces: log-weight normalisation, N_eff, systematic resampling.

Randomness comes only from the numpy Generator passed in. The resampling test is the intended
``N_eff < threshold * N`` (the public Python port compares ``0.5 > N_eff`` and never resamples;
reference/tracking.md 1.8, bug 1).
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from rcm_control.exceptions import InputError

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.intp]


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
