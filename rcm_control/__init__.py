"""rcm_control: stable tracking-in-the-loop control of the dVRK PSM under erroneous joint readings.

The core (everything outside ``rcm_control.nodes``) never imports rclpy.
"""

from rcm_control.exceptions import (
    ConfigError,
    FrameError,
    InputError,
    JointLimitError,
    JointNameError,
    NonFiniteError,
    RcmError,
    ShapeError,
    StaleInputError,
    TrackingError,
)
from rcm_control.kinematics import KinematicState, PsmKinematics
from rcm_control.lumped_error import LumpedEstimate

__all__ = [
    "ConfigError",
    "FrameError",
    "InputError",
    "JointLimitError",
    "JointNameError",
    "KinematicState",
    "LumpedEstimate",
    "NonFiniteError",
    "PsmKinematics",
    "RcmError",
    "ShapeError",
    "StaleInputError",
    "TrackingError",
]
