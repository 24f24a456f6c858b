"""Oracle tracker: the exact lumped transform of the simulated robot (paper eq. 3).

It stands in for the visual tracker: from the true and read joints it returns the exact
``T_bminus_bplus = T_bminus_b FK_nb(q_true) FK_nb(q_read)^-1`` and the exact in-view
corrections ``q_true - q_read`` (joints n_b+1..n). For later studies it can add Gaussian noise
(drawn from an injected Generator), deliver estimates with a latency, and measure at a limited
rate (holding the last estimate in between). All times are explicit arguments.
"""

from __future__ import annotations

import collections
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from rcm_control.controllers.chain import BatchChain
from rcm_control.exceptions import InputError
from rcm_control.kinematics import PsmKinematics
from rcm_control.linalg import exp6, inverse, inverse_batch
from rcm_control.lumped_error import LumpedEstimate, lumped_transform
from rcm_control.validation import as_transform, require_range

FloatArray = npt.NDArray[np.float64]

#: Times [s] closer than this count as equal (rate and latency comparisons).
_TIME_TOL = 1e-12


@dataclass(frozen=True)
class OracleConfig:
    """Imperfections of the oracle (all zero: exact, immediate, every call).

    Attributes:
        position_noise_m: std of the translation noise of T_bminus_bplus [m].
        rotation_noise_rad: std of the rotation noise of T_bminus_bplus (per axis) [rad].
        in_view_noise_rad: std of the in-view correction noise [rad].
        latency_s: delay between a measurement and its delivery [s].
        rate_hz: measurement rate [Hz]; 0 measures at every call.
    """

    position_noise_m: float = 0.0
    rotation_noise_rad: float = 0.0
    in_view_noise_rad: float = 0.0
    latency_s: float = 0.0
    rate_hz: float = 0.0

    def __post_init__(self) -> None:
        for key in (
            "position_noise_m",
            "rotation_noise_rad",
            "in_view_noise_rad",
            "latency_s",
            "rate_hz",
        ):
            require_range(f"oracle.{key}", getattr(self, key), 0.0)


def exact_lumped_batch(
    chain: BatchChain, q_read: FloatArray, q_true: FloatArray, T_bminus_b: FloatArray
) -> FloatArray:
    """Batched exact lumped transform (B, 4, 4) for readings and true joints (B, n)."""
    nb = chain.n_out
    T_b_nb = chain.forward(q_true, nb).link(nb)
    T_bplus_nb = chain.forward(q_read, nb).link(nb)
    return T_bminus_b @ T_b_nb @ inverse_batch(T_bplus_nb)


class OracleTracker:
    """Exact (optionally noisy, late, slow) tracker for one simulated robot.

    Args:
        kin: the kinematic model.
        T_c_bminus: (4, 4) calibrated base pose in the camera frame.
        T_c_b: (4, 4) true base pose in the camera frame.
        config: imperfections.
        rng: the Generator for the noise.
    """

    def __init__(
        self,
        kin: PsmKinematics,
        T_c_bminus: Any,
        T_c_b: Any,
        config: OracleConfig | None = None,
        rng: np.random.Generator | None = None,
    ) -> None:
        self.kin = kin
        self.config = config or OracleConfig()
        noisy = (
            self.config.position_noise_m > 0.0
            or self.config.rotation_noise_rad > 0.0
            or self.config.in_view_noise_rad > 0.0
        )
        if noisy and rng is None:
            raise InputError("a noisy oracle needs an injected numpy Generator (rng)")
        self.rng = rng
        self.T_bminus_b = inverse(as_transform(T_c_bminus, "T_c_bminus")) @ as_transform(
            T_c_b, "T_c_b"
        )
        self._history: collections.deque[tuple[float, LumpedEstimate]] = collections.deque()
        self._last_measure = -math.inf
        self._last_t = -math.inf

    def measure(self, q_true: Any, q_read: Any) -> LumpedEstimate:
        """One measurement now (exact plus noise), without latency or rate handling."""
        qt = self.kin.check_q(q_true, "q_true")
        qr = self.kin.check_q(q_read, "q_read")
        T = lumped_transform(self.kin, qr, qt, self.T_bminus_b)
        corr = qt[self.kin.n_out :] - qr[self.kin.n_out :]
        cfg = self.config
        if self.rng is not None and (cfg.position_noise_m > 0.0 or cfg.rotation_noise_rad > 0.0):
            xi = np.concatenate(
                (
                    self.rng.normal(0.0, cfg.position_noise_m, 3),
                    self.rng.normal(0.0, cfg.rotation_noise_rad, 3),
                )
            )
            T = T @ exp6(xi)
        if self.rng is not None and cfg.in_view_noise_rad > 0.0:
            corr = corr + self.rng.normal(0.0, cfg.in_view_noise_rad, corr.shape)
        return LumpedEstimate(T, corr, 0.0)

    def update(self, t: float, q_true: Any, q_read: Any) -> LumpedEstimate:
        """The estimate available at time ``t`` [s] (non-decreasing between calls).

        Measures when the rate allows, then delivers the newest measurement at least
        ``latency_s`` old (the oldest one while none is that old).

        Raises:
            InputError: ``t`` goes backwards or is not finite.
        """
        t = float(t)
        if not math.isfinite(t) or t < self._last_t:
            raise InputError(
                f"oracle time must be finite and non-decreasing: {t} < {self._last_t}"
            )
        self._last_t = t
        cfg = self.config
        period = 1.0 / cfg.rate_hz if cfg.rate_hz > 0.0 else 0.0
        if t - self._last_measure >= period - _TIME_TOL or not self._history:
            self._history.append((t, self.measure(q_true, q_read)))
            self._last_measure = t
        while len(self._history) > 1 and self._history[1][0] <= t - cfg.latency_s + _TIME_TOL:
            self._history.popleft()
        return self._history[0][1]
