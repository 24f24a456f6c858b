"""The paper's controllers (Section IV) and the calibration baseline, behind one factory.

>>> ctrl = make_controller("rr", kin, ControllerConfig.from_yaml(), T_c_bminus)
>>> ctrl.reset(q_read, estimate)
>>> out = ctrl.step(q_read, estimate, T_c_goal, dt)   # out.qdot (n,)

Names: ``rr`` (bilevel on the full chain, or eq. 13 when ``config.chain == "out_of_view"``),
``rr_out_of_view`` (eq. 13 whatever the config says), ``ik`` (Section III-B), ``baseline``
(RR on a calibration frozen at reset).
"""

from __future__ import annotations

from typing import Any

from rcm_control.controllers.base import (
    BatchOutput,
    Controller,
    ControllerConfig,
    ControlOutput,
    IkConfig,
    check_dt,
    goal_in_camera,
)
from rcm_control.controllers.baseline import CalibrationBaseline
from rcm_control.controllers.bilevel import OutOfViewController, ResolvedRateController
from rcm_control.controllers.ik import IkController
from rcm_control.exceptions import ConfigError
from rcm_control.kinematics import PsmKinematics

CONTROLLER_NAMES = ("rr", "rr_out_of_view", "ik", "baseline")

_CLASSES: dict[str, type[Controller]] = {
    "rr": ResolvedRateController,
    "rr_out_of_view": OutOfViewController,
    "ik": IkController,
    "baseline": CalibrationBaseline,
}


def make_controller(
    name: str, kin: PsmKinematics, config: ControllerConfig | None, T_c_bminus: Any
) -> Controller:
    """Build a controller by name.

    Args:
        name: one of :data:`CONTROLLER_NAMES`.
        kin: the kinematic model.
        config: shared settings; ``None`` loads ``config/controllers.yaml``.
        T_c_bminus: (4, 4) calibrated base-to-camera transform.

    Raises:
        ConfigError: unknown name or invalid config.
        ShapeError, NonFiniteError, InputError: malformed ``T_c_bminus``.
    """
    cls = _CLASSES.get(name)
    if cls is None:
        raise ConfigError("controller.name", name, f"must be one of {CONTROLLER_NAMES}")
    return cls(kin, ControllerConfig.from_yaml() if config is None else config, T_c_bminus)


__all__ = [
    "CONTROLLER_NAMES",
    "BatchOutput",
    "CalibrationBaseline",
    "ControlOutput",
    "Controller",
    "ControllerConfig",
    "IkConfig",
    "IkController",
    "OutOfViewController",
    "ResolvedRateController",
    "check_dt",
    "goal_in_camera",
    "make_controller",
]
