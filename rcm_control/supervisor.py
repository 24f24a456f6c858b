r"""Safety supervision around a controller: fresh inputs, valid goals, divergence, safe commands.

This is the one core step the controller node calls at its fixed rate:

    sup.on_joints(q_read, stamp_s); sup.on_estimate(estimate, stamp_s); sup.set_goal(T_c_goal)
    cmd = sup.step(now_s, dt_s)      # -> SupervisedCommand (qdot always finite and limited)

Any missing, stale or out-of-order input, an unreachable goal, or a diverging error gives a zero
velocity and a status that says why; nothing non-finite or out of limits leaves :meth:`step`
(it goes through :func:`rcm_control.safety.make_safe`).

With an :class:`ArmStateGate` the arm's console state gates motion too: the supervisor streams
only while the arm is ENABLED, homed and not busy and no console error came since; otherwise
zero velocity with status ``arm_not_ready``, and the goal is dropped, so that motion resumes only
after the arm is back *and* a new goal comes.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from rcm_control.config import from_mapping, load_yaml, param
from rcm_control.controllers import Controller
from rcm_control.exceptions import OutOfOrderError, WorkspaceError
from rcm_control.kinematics import PsmKinematics
from rcm_control.linalg import inverse
from rcm_control.lumped_error import LumpedEstimate
from rcm_control.safety import SafetyLimits, make_safe
from rcm_control.validation import as_transform

FloatArray = npt.NDArray[np.float64]


class Status(enum.Enum):
    """Why the last command is what it is."""

    OK = "ok"
    GOAL_REACHED = "goal_reached"
    NO_GOAL = "no_goal"
    WAITING_JOINTS = "waiting_for_joint_states"
    WAITING_TRACKER = "waiting_for_tracker"
    STALE_JOINTS = "stale_joint_states"
    STALE_TRACKER = "stale_tracker"
    DIVERGED = "diverged"
    UNSAFE = "unsafe_command"
    ARM_NOT_READY = "arm_not_ready"

    @property
    def moving(self) -> bool:
        return self in (Status.OK, Status.GOAL_REACHED)


@dataclass(frozen=True)
class SupervisorConfig:
    """Timeouts and thresholds of the supervisor (config/supervisor.yaml)."""

    joint_state_timeout_s: float = param("max age of measured_js before stopping [s]", 1e-3, 10.0)
    tracker_timeout_s: float = param(
        "max age of the tracker estimate before stopping [s]", 1e-3, 10.0
    )
    goal_tolerance_m: float = param("goal reached below this position error [m]", 0.0, 0.1)
    goal_tolerance_rad: float = param(
        "goal reached below this orientation error [rad]", 0.0, math.pi
    )
    divergence_margin_m: float = param(
        "divergence: position error above its best since the goal by this much [m]", 1e-4, 1.0
    )
    divergence_cycles: int = param(
        "divergence: for this many consecutive control cycles [-]", 1, 100000
    )
    workspace_margin_m: float = param(
        "extra reach allowed around the joint-limit workspace [m]", 0.0, 0.1
    )

    @staticmethod
    def from_yaml(name: str = "supervisor") -> SupervisorConfig:
        return from_mapping(SupervisorConfig, load_yaml(name), name)


@dataclass(frozen=True)
class SupervisedCommand:
    """Output of one supervised step.

    Attributes:
        qdot: (n,) safe joint velocities [rad/s, m/s].
        status: why.
        reason: human-readable detail.
        error_pos_m, error_rot_rad: estimated goal error of the controlled frame (nan if unknown).
    """

    qdot: FloatArray
    status: Status
    reason: str
    error_pos_m: float = math.nan
    error_rot_rad: float = math.nan


class InputClock:
    """Latest stamp of one input: rejects out-of-order stamps, reports age."""

    def __init__(self, name: str, timeout_s: float) -> None:
        self.name, self.timeout_s = name, timeout_s
        self.stamp_s: float | None = None

    def accept(self, stamp_s: float) -> None:
        """Record a new stamp.

        Raises:
            OutOfOrderError: ``stamp_s`` is older than the last accepted stamp.
        """
        if self.stamp_s is not None and stamp_s < self.stamp_s:
            raise OutOfOrderError(self.name, stamp_s, self.stamp_s)
        self.stamp_s = stamp_s

    def age(self, now_s: float) -> float:
        return math.inf if self.stamp_s is None else now_s - self.stamp_s

    def fresh(self, now_s: float) -> bool:
        return self.age(now_s) <= self.timeout_s


class ArmStateGate:
    """Whether the console lets the arm move: its CRTK ``operating_state`` and ``error`` messages.

    Ready when the last operating_state is ENABLED, homed and not busy, and no console error came
    after it. Before any operating_state: ready only if ``require_operating_state`` is False (old
    consoles and bags publish none).
    """

    def __init__(self, require_operating_state: bool) -> None:
        self.require = require_operating_state
        self.state: str | None = None
        self.is_homed = self.is_busy = False
        self.error: str | None = None

    def on_operating_state(self, state: str, is_homed: bool, is_busy: bool) -> None:
        self.state, self.is_homed, self.is_busy = state, bool(is_homed), bool(is_busy)
        if self._state_ready():
            self.error = None  # the arm is back: a later operating_state clears an error

    def on_error(self, text: str) -> None:
        self.error = text

    def _state_ready(self) -> bool:
        return self.state == "ENABLED" and self.is_homed and not self.is_busy

    def why_not_ready(self) -> str | None:
        """None when the arm may move, else the reason."""
        if self.error is not None:
            return f"console error: {self.error}"
        if self.state is None:
            return "no operating_state from the console yet" if self.require else None
        if self._state_ready():
            return None
        parts = [f"arm {self.state}"]
        if not self.is_homed:
            parts.append("not homed")
        if self.is_busy:
            parts.append("busy")
        return ", ".join(parts)


class DivergenceMonitor:
    """Flags an error that stays ``margin`` above its best value for ``cycles`` consecutive cycles."""

    def __init__(self, margin: float, cycles: int) -> None:
        self.margin, self.cycles = margin, cycles
        self.reset()

    def reset(self) -> None:
        self.best = math.inf
        self.count = 0
        self.diverged = False

    def update(self, error: float) -> bool:
        if not math.isfinite(error):
            self.count += 1
        else:
            self.best = min(self.best, error)
            self.count = self.count + 1 if error > self.best + self.margin else 0
        self.diverged = self.diverged or self.count >= self.cycles
        return self.diverged


def check_workspace(kin: PsmKinematics, T_base_goal: FloatArray, margin_m: float) -> None:
    """Reject a goal the out-of-view chain cannot bring the tool near (joint-limit workspace).

    The tool tip is within ``reach`` of link n_b, whose origin lies on a ray from the RCM with
    yaw/pitch inside their limits and distance inside the insertion range.

    Raises:
        WorkspaceError: naming the goal position and the violated bound.
    """
    p = T_base_goal[:3, 3]
    r = float(np.linalg.norm(p))
    ins = kin.insertion_index
    T_nb_tip = kin.in_view_pose(np.clip(np.zeros(kin.n), kin.lower, kin.upper))
    reach = float(np.linalg.norm(T_nb_tip[:3, 3])) + margin_m
    if kin.jaw is not None:
        reach += kin.jaw.length
    r_min = kin.lower[ins] + kin.shaft_offset - reach
    r_max = kin.upper[ins] + kin.shaft_offset + reach
    if not r_min <= r <= r_max:
        raise WorkspaceError(
            "goal position [m]",
            p.round(4).tolist(),
            f"distance from the RCM {r:.4f} m not in [{r_min:.4f}, {r_max:.4f}]",
        )
    if r > reach:
        # link-n_b origin direction: p4 = d [sin q1 cos q2, -sin q2, -cos q1 cos q2]
        u = p / r
        slack = math.asin(min(1.0, reach / r))
        pitch = -math.asin(float(np.clip(u[1], -1.0, 1.0)))
        yaw = math.atan2(u[0], -u[2])
        for name, value, i in (("pitch", pitch, 1), ("yaw", yaw, 0)):
            if not kin.lower[i] - slack <= value <= kin.upper[i] + slack:
                raise WorkspaceError(
                    "goal position [m]",
                    p.round(4).tolist(),
                    f"needs {name} {value:.3f} rad outside "
                    f"[{kin.lower[i]:.3f}, {kin.upper[i]:.3f}] (+-{slack:.3f})",
                )


class ControlSupervisor:
    """Wraps one controller with the freshness, goal, divergence and command-safety checks."""

    def __init__(
        self,
        kin: PsmKinematics,
        controller: Controller,
        limits: SafetyLimits,
        cfg: SupervisorConfig,
        T_c_bminus: FloatArray,
        arm: ArmStateGate | None = None,
    ) -> None:
        self.kin, self.controller, self.limits, self.cfg = kin, controller, limits, cfg
        self.arm = arm
        self.T_c_bminus = as_transform(T_c_bminus, "T_c_bminus")
        self.joints = InputClock("measured_js", cfg.joint_state_timeout_s)
        self.tracker = InputClock("tracker estimate", cfg.tracker_timeout_s)
        self.divergence = DivergenceMonitor(cfg.divergence_margin_m, cfg.divergence_cycles)
        self.q_read: FloatArray | None = None
        self.estimate: LumpedEstimate | None = None
        self.T_c_goal: FloatArray | None = None
        self._needs_reset = True

    # inputs ----------------------------------------------------------------
    def on_joints(self, q_read: FloatArray, stamp_s: float) -> None:
        """Accept validated joint readings (n,). Raises OutOfOrderError, ShapeError, NonFiniteError."""
        q = self.kin.check_q(q_read, "measured_js")
        self.joints.accept(stamp_s)
        self.q_read = q

    def on_estimate(self, estimate: LumpedEstimate, stamp_s: float) -> None:
        """Accept a tracker estimate. Raises OutOfOrderError and the estimate's validation errors."""
        est = estimate.check(self.kin)
        self.tracker.accept(stamp_s)
        self.estimate = est

    def set_goal(self, T_c_goal: FloatArray) -> None:
        """Set a new goal pose (4, 4) in the camera frame.

        Raises:
            ShapeError, NonFiniteError, InputError: malformed pose.
            WorkspaceError: outside the reachable workspace (checked in the calibrated base).
        """
        T = as_transform(T_c_goal, "T_c_goal")
        T_bplus = np.eye(4) if self.estimate is None else self.estimate.T_bminus_bplus
        check_workspace(
            self.kin, inverse(self.T_c_bminus @ T_bplus) @ T, self.cfg.workspace_margin_m
        )
        self.T_c_goal = T
        self.divergence.reset()

    # the step ----------------------------------------------------------------
    def step(self, now_s: float, dt_s: float) -> SupervisedCommand:
        """One control cycle at time ``now_s`` [s] with period ``dt_s`` [s]."""
        zero = np.zeros(self.kin.n)
        why = None if self.arm is None else self.arm.why_not_ready()
        if why is not None:
            dropped = self.T_c_goal is not None
            if dropped:
                self.T_c_goal = None
                self.restart()
            more = "; goal dropped, send a new one when the arm is back" if dropped else ""
            return SupervisedCommand(zero, Status.ARM_NOT_READY, why + more)
        if self.q_read is None:
            return SupervisedCommand(zero, Status.WAITING_JOINTS, "no measured_js yet")
        if not self.joints.fresh(now_s):
            return SupervisedCommand(
                zero,
                Status.STALE_JOINTS,
                f"measured_js age {self.joints.age(now_s):.3f} s > {self.joints.timeout_s:.3f} s",
            )
        if self.estimate is None:
            return SupervisedCommand(zero, Status.WAITING_TRACKER, "no tracker estimate yet")
        if not self.tracker.fresh(now_s):
            return SupervisedCommand(
                zero,
                Status.STALE_TRACKER,
                f"tracker age {self.tracker.age(now_s):.3f} s > {self.tracker.timeout_s:.3f} s",
            )
        if self.T_c_goal is None:
            return SupervisedCommand(zero, Status.NO_GOAL, "no goal")
        if self.divergence.diverged:
            return SupervisedCommand(
                zero,
                Status.DIVERGED,
                f"error grew for {self.cfg.divergence_cycles} cycles; set a new goal",
            )
        if self._needs_reset:
            self.controller.reset(self.q_read, self.estimate)
            self._needs_reset = False
        out = self.controller.step(self.q_read, self.estimate, self.T_c_goal, dt_s)
        err_p, err_r = float(out.error_pos_m), float(out.error_rot_rad)
        if self.divergence.update(err_p):
            return SupervisedCommand(
                zero,
                Status.DIVERGED,
                f"position error {err_p:.4f} m above its best "
                f"{self.divergence.best:.4f} m for "
                f"{self.cfg.divergence_cycles} cycles",
                err_p,
                err_r,
            )
        safe = make_safe(out.qdot, self.q_read, self.limits, dt_s)
        if not np.isfinite(safe.qdot).all():  # make_safe guarantees this; never publish otherwise
            return SupervisedCommand(zero, Status.UNSAFE, "non-finite command", err_p, err_r)
        reached = err_p <= self.cfg.goal_tolerance_m and err_r <= self.cfg.goal_tolerance_rad
        status = Status.GOAL_REACHED if reached else Status.OK
        return SupervisedCommand(safe.qdot, status, str(safe.reason), err_p, err_r)

    def restart(self) -> None:
        """Forget the controller's episode state (the baseline re-freezes its calibration)."""
        self._needs_reset = True
