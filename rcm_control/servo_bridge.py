r"""servo_jv -> servo_jp integration for a real dVRK, which has no velocity servo (dvrk.md 3).

The bridge keeps its own commanded position, started from the arm's ``setpoint_js``, and adds
``qdot * dt`` every tick; it sends that position with ``qdot`` as velocity feed-forward (the dVRK
copies ``JointState.velocity`` into its feed-forward since 2.2). If the arm's setpoint drifts away
from the bridge's position by more than ``resync_*`` (another client moved it, or the arm clipped
the goal), the bridge restarts from the setpoint. A stale or missing velocity command holds the
position with zero feed-forward. Joint limits and velocity limits always hold.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from rcm_control.config import param
from rcm_control.kinematics import PsmKinematics
from rcm_control.supervisor import InputClock

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class ServoBridgeConfig:
    """Parameters of the servo_jv bridge (``servo_jv_bridge`` section of the node YAML)."""

    command_timeout_s: float = param("servo_jv older than this holds position [s]", 1e-3, 5.0)
    setpoint_timeout_s: float = param(
        "setpoint_js older than this stops the bridge [s]", 1e-3, 5.0
    )
    resync_revolute_rad: float = param(
        "resync to setpoint_js beyond this revolute gap [rad]", 1e-4, 1.0
    )
    resync_prismatic_m: float = param(
        "resync to setpoint_js beyond this prismatic gap [m]", 1e-5, 0.1
    )


@dataclass(frozen=True)
class ServoJpCommand:
    """What to publish on ``servo_jp``: position (n,) and velocity feed-forward (n,), or nothing."""

    position: FloatArray | None
    velocity: FloatArray | None
    status: str


class ServoJvIntegrator:
    """Integrates joint velocities into position set-points (see module docstring)."""

    def __init__(self, kin: PsmKinematics, cfg: ServoBridgeConfig) -> None:
        self.kin, self.cfg = kin, cfg
        self.setpoint = InputClock("setpoint_js", cfg.setpoint_timeout_s)
        self.command = InputClock("servo_jv", cfg.command_timeout_s)
        self.q_setpoint: FloatArray | None = None
        self.q_cmd: FloatArray | None = None
        self.qdot = np.zeros(kin.n)
        self._resync = np.where(kin.is_prismatic, cfg.resync_prismatic_m, cfg.resync_revolute_rad)

    def on_setpoint(self, q_setpoint: FloatArray, stamp_s: float) -> None:
        q = self.kin.check_q(q_setpoint, "setpoint_js")
        self.setpoint.accept(stamp_s)
        self.q_setpoint = q

    def on_velocity(self, qdot: FloatArray, stamp_s: float) -> None:
        """Accept a servo_jv command (n,); velocities beyond the joint limits are scaled down."""
        v = np.array(self.kin.check_q(qdot, "servo_jv"))
        scale = float(np.max(np.abs(v) / self.kin.max_velocity))
        if scale > 1.0:
            v /= scale
        self.command.accept(stamp_s)
        self.qdot = v

    def step(self, now_s: float, dt_s: float) -> ServoJpCommand:
        """One tick: the servo_jp to send now (or none while the arm's setpoint is unknown/stale)."""
        if self.q_setpoint is None or not self.setpoint.fresh(now_s):
            self.q_cmd = None
            return ServoJpCommand(None, None, "waiting for a fresh setpoint_js")
        if self.q_cmd is None or np.any(np.abs(self.q_cmd - self.q_setpoint) > self._resync):
            self.q_cmd = self.q_setpoint.copy()
        qdot = self.qdot if self.command.fresh(now_s) else np.zeros(self.kin.n)
        status = "servo" if self.command.fresh(now_s) else "hold: servo_jv stale"
        q_next = self.kin.clip(self.q_cmd + qdot * dt_s)
        # feed-forward that matches the clipped motion (zero where a limit stopped the joint)
        v_ff = (q_next - self.q_cmd) / dt_s if dt_s > 0.0 else np.zeros(self.kin.n)
        self.q_cmd = q_next
        return ServoJpCommand(q_next.copy(), v_ff, status)
