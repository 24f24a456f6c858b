"""Calibration baseline (paper Section V-A): the RR law on a calibration frozen at reset.

At :meth:`~rcm_control.controllers.base.Controller.reset` the controller takes the tracker's
estimate once (the base-to-camera calibration ``T_c_bminus T_bminus_bplus`` and the in-view
corrections) and never updates it: every later step runs the same resolved-rate law as
:class:`~rcm_control.controllers.bilevel.ResolvedRateController` on the chain built from the
readings and that frozen calibration, ignoring the estimates it is passed.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from rcm_control.controllers.base import BatchOutput
from rcm_control.controllers.bilevel import ResolvedRateController, rr_step
from rcm_control.exceptions import InputError

FloatArray = npt.NDArray[np.float64]


class CalibrationBaseline(ResolvedRateController):
    """RR on a calibration frozen at reset (``chain`` as in the config)."""

    name = "baseline"

    def reset_batch(
        self, q_read: FloatArray, T_bminus_bplus: FloatArray, in_view_correction: FloatArray
    ) -> None:
        """Freeze the calibration of every episode (shapes as in the base class)."""
        super().reset_batch(q_read, T_bminus_bplus, in_view_correction)
        self._T_bminus_bplus = np.array(T_bminus_bplus, dtype=np.float64)
        self._correction = np.array(in_view_correction, dtype=np.float64)

    def step_batch(
        self,
        q_read: FloatArray,
        T_bminus_bplus: FloatArray,
        in_view_correction: FloatArray,
        T_c_goal: FloatArray,
        dt: float,
    ) -> BatchOutput:
        """RR command on the frozen calibration; the passed estimate is ignored.

        Raises:
            InputError: the batch size differs from the one given at reset.
        """
        B = self._check_batch(q_read, T_bminus_bplus, in_view_correction)
        if self._batch != B:
            raise InputError(f"baseline was reset for {self._batch} episodes, stepped with {B}")
        chain = self.imaginary_chain(q_read, self._T_bminus_bplus, self._correction)
        return rr_step(self, chain, T_c_goal, dt)

    def select(self, keep: npt.NDArray[np.intp]) -> None:
        """Keep the frozen calibrations of the episodes ``keep``."""
        super().select(keep)
        self._T_bminus_bplus = self._T_bminus_bplus[keep]
        self._correction = self._correction[keep]
