r"""Hungarian association with gating, and the Richter sum likelihood, batched over particles.

For one particle and one camera with predicted features i and detections j at scaled cost
``s_ij`` (already multiplied by gamma) and gate ``g``:

.. math:: P = \sum_{(i,j)\ \mathrm{kept}} e^{-s_{ij}} + (R - N_\mathrm{kept})\, e^{-g}

where the kept pairs are those of the optimal assignment of the gated costs ``min(s, g)`` with
``s < g``. If every row's cheapest detection under the gate is distinct, taking those row minima
is already an optimal assignment (it reaches the lower bound sum of row minima), so
``scipy.optimize.linear_sum_assignment`` only runs for the particles with a conflict.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
from scipy.optimize import linear_sum_assignment

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.intp]


def gated_assignment(s: FloatArray, gate: float) -> tuple[FloatArray, IntArray]:
    """Optimal gated assignment per particle.

    Args:
        s: (N, R, D) scaled costs; rows that cannot match (invisible features) hold ``inf``.
        gate: scaled gate ``g``.

    Returns:
        ``(cost, col)``, each (N, R): the kept pair's cost (``inf`` when the row is unmatched)
        and its detection index (-1 when unmatched).
    """
    N, R, D = s.shape
    cost = np.full((N, R), np.inf)
    col = np.full((N, R), -1, dtype=np.intp)
    if D == 0 or R == 0:
        return cost, col
    if N == 1:  # one state (the fits): the Hungarian directly is cheaper than the test below
        g = np.minimum(s[0], gate)
        rows, cols = linear_sum_assignment(g)
        keep = g[rows, cols] < gate
        cost[0, rows[keep]] = g[rows[keep], cols[keep]]
        col[0, rows[keep]] = cols[keep]
        return cost, col
    j = np.argmin(s, axis=2)
    m = np.take_along_axis(s, j[..., None], axis=2)[..., 0]
    kept = m < gate
    key = np.where(kept, j + D * np.arange(N)[:, None], -1 - np.arange(N * R).reshape(N, R))
    flat = np.sort(key, axis=None)
    dup_keys = flat[1:][(flat[1:] == flat[:-1]) & (flat[1:] >= 0)]
    conflicted = np.zeros(N, dtype=bool)
    conflicted[np.unique(dup_keys // D)] = True
    ok = kept & ~conflicted[:, None]
    cost[ok], col[ok] = m[ok], j[ok]
    for i in np.flatnonzero(conflicted):
        g = np.minimum(s[i], gate)
        rows, cols = linear_sum_assignment(g)
        keep = g[rows, cols] < gate
        cost[i, rows[keep]] = g[rows[keep], cols[keep]]
        col[i, rows[keep]] = cols[keep]
    return cost, col


def sum_likelihood(s: FloatArray, gate: float) -> tuple[FloatArray, IntArray]:
    """Richter's sum likelihood ``P`` (N,) and the number of kept pairs (N,)."""
    cost, _ = gated_assignment(s, gate)
    kept = np.isfinite(cost)
    R = s.shape[1]
    P = np.where(kept, np.exp(-np.where(kept, cost, 0.0)), 0.0).sum(axis=1)
    n_kept = kept.sum(axis=1)
    return P + (R - n_kept) * np.exp(-gate), n_kept
