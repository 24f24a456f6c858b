r"""servo_jv -> servo_jp integration for a real dVRK, which has no velocity servo (dvrk.md 3).

The bridge keeps its own commanded position, started from the arm's ``setpoint_js``, and adds
``qdot * dt`` every tick; it sends that position with ``qdot`` as velocity feed-forward (the dVRK
copies ``JointState.velocity`` into its feed-forward since 2.2). A stale or missing velocity
command holds the position with zero feed-forward. Joint limits and velocity limits always hold.

Resync: if the arm's setpoint is further from the bridge's position than expected (another client
moved it, or the arm clipped the goal), the bridge restarts from the setpoint. ``setpoint_js``
lags the command (the console publishes at 100 Hz what it received up to a period before), so
while moving a gap of ``speed x lag`` is normal; a fixed threshold would resync to a stale setpoint
above about 2 rad/s and jump back. The allowed gap of joint ``i`` is therefore

    resync_i + resync_speed_margin * w * max |v_i|,   w = setpoint_lag_s + dt + age of setpoint_js,

with ``max |v_i|`` the largest commanded speed over the ticks of the last ``w`` seconds.

The same integrator serves the controller publishing ``servo_jp`` itself (no bridge process):
feed it the controller's joint velocities with :meth:`ServoJvIntegrator.on_velocity`.
"""

from __future__ import annotations

import math
from collections import deque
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
    setpoint_lag_s: float = param("setpoint_js lags the command by up to this [s]", 0.0, 1.0)
    max_step_s: float = param(
        "longest time one tick integrates: a late tick moves by at most qdot x this [s]", 1e-4, 1.0
    )
    resync_speed_margin: float = param(
        "factor on the speed x lag gap allowed before a resync (0: fixed threshold) [-]", 0.0, 10.0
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
        self._speeds: deque[FloatArray] = deque(
            maxlen=256
        )  # |v_ff| of the last ticks, newest last
        self.resyncs = 0
        self._last_tick_s: float | None = None

    def allowed_gap(self, now_s: float, dt_s: float) -> FloatArray:
        """(n,) the setpoint-to-command gap beyond which the bridge resyncs (module docstring)."""
        age = max(0.0, self.setpoint.age(now_s)) if self.setpoint.stamp_s is not None else 0.0
        window = self.cfg.setpoint_lag_s + dt_s + age
        if not self._speeds or self.cfg.resync_speed_margin == 0.0 or dt_s <= 0.0:
            return self._resync
        ticks = min(len(self._speeds), math.ceil(window / dt_s) + 1)
        speed = np.max(np.array(list(self._speeds)[-ticks:]), axis=0)
        return self._resync + self.cfg.resync_speed_margin * window * speed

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

    def tick(self, now_s: float, period_s: float) -> ServoJpCommand:
        """:meth:`step` over the time since the last tick, at most ``max_step_s``.

        ``period_s`` is the first tick's step. A late timer neither slows the motion down (the
        step is the elapsed time) nor makes it jump (the cap).
        """
        last, self._last_tick_s = self._last_tick_s, now_s
        dt = period_s if last is None else min(max(now_s - last, 0.0), self.cfg.max_step_s)
        return self.step(now_s, dt)

    def step(self, now_s: float, dt_s: float) -> ServoJpCommand:
        """One tick: the servo_jp to send now (or none while the arm's setpoint is unknown/stale)."""
        if self.q_setpoint is None or not self.setpoint.fresh(now_s):
            self.q_cmd = None
            self._speeds.clear()
            return ServoJpCommand(None, None, "waiting for a fresh setpoint_js")
        resync = ""
        if self.q_cmd is None:
            self.q_cmd = self.q_setpoint.copy()
        else:
            gap = np.abs(self.q_cmd - self.q_setpoint)
            allowed = self.allowed_gap(now_s, dt_s)
            if np.any(gap > allowed):
                i = int(np.argmax(gap - allowed))
                resync = (
                    f" (resynced to setpoint_js: {self.kin.joint_names[i]} gap {gap[i]:.4g} > "
                    f"{allowed[i]:.4g})"
                )
                self.resyncs += 1
                self.q_cmd = self.q_setpoint.copy()  # (speeds kept: the lag stays)
        qdot = self.qdot if self.command.fresh(now_s) else np.zeros(self.kin.n)
        status = ("servo" if self.command.fresh(now_s) else "hold: servo_jv stale") + resync
        q_next = self.kin.clip(self.q_cmd + qdot * dt_s)
        # feed-forward that matches the clipped motion (zero where a limit stopped the joint)
        v_ff = (q_next - self.q_cmd) / dt_s if dt_s > 0.0 else np.zeros(self.kin.n)
        self.q_cmd = q_next
        self._speeds.append(np.abs(v_ff))
        return ServoJpCommand(q_next.copy(), v_ff, status)
