r"""Safety supervision around a controller: fresh inputs, valid goals, divergence, safe commands.

This is the one core step the controller node calls at its fixed rate:

    sup.on_joints(q_read, stamp_s); sup.on_estimate(estimate, stamp_s); sup.set_goal(T_c_goal)
    cmd = sup.step(now_s, dt_s)      # -> SupervisedCommand (qdot always finite and limited)

Any missing, stale or out-of-order input, an unreachable goal, or a diverging error gives a zero
velocity and a status that says why; nothing non-finite or out of limits leaves :meth:`step`
(it goes through :func:`rcm_control.safety.make_safe`).

With an :class:`ArmStateGate` the arm's console state gates motion too: the supervisor streams
only while the arm is ENABLED, homed and not busy, no console error came since, the console's tool
matches the configured one and the joint names are the engaged tool's (not ``disc_*``); otherwise
zero velocity with status ``arm_not_ready`` (``tool_mismatch`` for the tool), and the goal is
dropped, so that motion resumes only after the arm is back *and* a new goal comes (also when the
arm went away and came back between two steps).

With a :class:`~rcm_control.plausibility.PlausibilityGate` a reading that jumps farther than the
joint's velocity limit allows, or a lumped error that jumps, is refused and holds the arm (status
``implausible_input``) until a new goal comes; an input stamped ahead of the local clock stops it
as stale.

``goal_reached`` is only reported on a tracker estimate newer than the one there was when the goal
came (the tracker has seen the tool since: a goal already within tolerance is first reported
``ok``, so a user can tell the new goal's flag from the last one's), and while the tool has not
moved more than ``goal_estimate_motion_m`` since that estimate's image.

With a :class:`ConfidenceGate` the tracker's covariance gates the goal: ``goal_reached`` is
withheld while the tracker's position or rotation std exceeds its threshold, and above a larger
one the command is zero (status ``tracker_unconverged``).
"""

from __future__ import annotations

import enum
import math
from collections import deque
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from rcm_control.config import from_node_yaml, param
from rcm_control.controllers import Controller
from rcm_control.controllers.base import check_dt
from rcm_control.exceptions import (
    ConfigError,
    InputError,
    NonFiniteError,
    OutOfOrderError,
    RcmError,
    ShapeError,
    WorkspaceError,
)
from rcm_control.kinematics import PsmKinematics
from rcm_control.linalg import inverse
from rcm_control.lumped_error import LumpedEstimate
from rcm_control.plausibility import PlausibilityGate
from rcm_control.safety import SafetyLimits, make_safe
from rcm_control.tool_type import check_tool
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
    TOOL_MISMATCH = "tool_mismatch"
    TRACKER_UNCONVERGED = "tracker_unconverged"
    IMPLAUSIBLE_INPUT = "implausible_input"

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
    goal_estimate_motion_m: float = param(
        "goal_reached withheld while the tool tip moved more than this since the estimate's "
        "image [m]",
        0.0,
        1.0,
    )

    @staticmethod
    def from_yaml(**overrides: Any) -> SupervisorConfig:
        """The shipped values (config/controller_node.yaml), some replaced by ``overrides``."""
        return from_node_yaml(SupervisorConfig, "controller_node", "rcm_controller", **overrides)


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

    def check_order(self, stamp_s: float) -> None:
        """Raises OutOfOrderError if ``stamp_s`` is older than the last accepted stamp."""
        if self.stamp_s is not None and stamp_s < self.stamp_s:
            raise OutOfOrderError(self.name, stamp_s, self.stamp_s)

    def accept(self, stamp_s: float) -> None:
        """Record a new stamp.

        Raises:
            OutOfOrderError: ``stamp_s`` is older than the last accepted stamp.
        """
        self.check_order(stamp_s)
        self.stamp_s = stamp_s

    def age(self, now_s: float) -> float:
        return math.inf if self.stamp_s is None else now_s - self.stamp_s

    def fresh(self, now_s: float) -> bool:
        return self.age(now_s) <= self.timeout_s


#: Reason of the arm-state gate while the PSM publishes its pre-engage joint names.
TOOL_NOT_ENGAGED = "tool not engaged (disc_* joint names)"
#: Prefix of the joint names a PSM publishes before its tool is engaged (dvrk-real-rig.md).
DISC_PREFIX = "disc_"


class ArmStateGate:
    """Whether the console lets the arm move: operating_state, error, tool and joint names.

    Ready when the console's tool matches the configured one (:meth:`on_tool_type`), the joint
    names are the engaged tool's (:meth:`on_joint_names`), the last operating_state is ENABLED,
    homed and not busy, and no console error came after it. Before any operating_state: ready only
    if ``require_operating_state`` is False (old consoles and bags publish none).

    :attr:`interruptions` counts the changes from ready to not ready: a goal set before the last
    one is void (the supervisor drops it), even if the arm came back before the next step.
    """

    def __init__(self, require_operating_state: bool) -> None:
        self.require = require_operating_state
        self.state: str | None = None
        self.is_homed = self.is_busy = False
        self.error: str | None = None
        self.tool_error: str | None = None
        self.not_engaged = False
        self.interruptions = 0
        self._names: tuple[str, ...] | None = None
        self._was_ready = self.why_not_ready() is None

    def _changed(self) -> None:
        ready = self.why_not_ready() is None
        if self._was_ready and not ready:
            self.interruptions += 1
        self._was_ready = ready

    def on_operating_state(self, state: str, is_homed: bool, is_busy: bool) -> None:
        self.state, self.is_homed, self.is_busy = state, bool(is_homed), bool(is_busy)
        if self._state_ready():
            self.error = None  # the arm is back: a later operating_state clears an error
        self._changed()

    def on_error(self, text: str) -> None:
        self.error = text
        self._changed()

    def on_tool_type(self, console_name: str, configured_tool: str) -> str | None:
        """Check the console's tool name against the configured tool file.

        Returns:
            None when they match, else the reason (the gate refuses motion until a match).
        """
        try:
            check_tool(console_name, configured_tool)
            self.tool_error = None
        except RcmError as err:  # ToolMismatchError, UnknownToolError, a broken table
            self.tool_error = str(err)
        self._changed()
        return self.tool_error

    def on_joint_names(self, names: tuple[str, ...]) -> bool:
        """Record a measured_js's joint names; False for the pre-engage ``disc_*`` names.

        Cheap on repeated names (one tuple comparison), so it can run on every message.
        """
        if names != self._names:
            self._names = names
            self.not_engaged = any(n.startswith(DISC_PREFIX) for n in names)
            self._changed()
        return not self.not_engaged

    def _state_ready(self) -> bool:
        return self.state == "ENABLED" and self.is_homed and not self.is_busy

    def check(self) -> tuple[Status, str] | None:
        """None when the arm may move, else (status, reason)."""
        if self.tool_error is not None:
            return Status.TOOL_MISMATCH, self.tool_error
        why = self.why_not_ready()
        return None if why is None else (Status.ARM_NOT_READY, why)

    def why_not_ready(self) -> str | None:
        """None when the arm may move, else the reason."""
        if self.tool_error is not None:
            return f"tool mismatch: {self.tool_error}"
        if self.error is not None:
            return f"console error: {self.error}"
        if self.not_engaged:
            return TOOL_NOT_ENGAGED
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


#: What the confidence gate does before any covariance arrived (``before_covariance``).
BEFORE_COVARIANCE = ("report", "withhold", "hold")


@dataclass(frozen=True)
class ConfidenceConfig:
    """Thresholds of the tracker-confidence gate (``confidence_*`` in config/controller_node.yaml)."""

    confidence_reached_pos_std_m: float = param(
        "goal_reached withheld while the tracker's position std exceeds this [m]", 0.0, 1.0
    )
    confidence_reached_rot_std_rad: float = param(
        "goal_reached withheld while the tracker's rotation std exceeds this [rad]", 0.0, math.pi
    )
    confidence_hold_pos_std_m: float = param(
        "zero command while the tracker's position std exceeds this [m]", 0.0, 1.0
    )
    confidence_hold_rot_std_rad: float = param(
        "zero command while the tracker's rotation std exceeds this [rad]", 0.0, math.pi
    )
    confidence_timeout_s: float = param(
        "a covariance older than this counts as unconverged (withhold) [s]", 1e-3, 10.0
    )
    confidence_before_covariance: str = param(
        f"before the first covariance: one of {BEFORE_COVARIANCE}"
    )

    def __post_init__(self) -> None:
        if self.confidence_before_covariance not in BEFORE_COVARIANCE:
            raise ConfigError(
                "confidence_before_covariance",
                self.confidence_before_covariance,
                f"must be one of {BEFORE_COVARIANCE}",
            )
        for kind in ("pos_std_m", "rot_std_rad"):
            reached = getattr(self, f"confidence_reached_{kind}")
            hold = getattr(self, f"confidence_hold_{kind}")
            if hold < reached:
                raise ConfigError(
                    f"confidence_hold_{kind}",
                    hold,
                    f"must be >= confidence_reached_{kind} {reached}",
                )


class Confidence(enum.Enum):
    """The confidence gate's verdict."""

    CONVERGED = "converged"  # goal_reached may be reported
    WITHHOLD = "withhold"  # move, but do not report goal_reached
    HOLD = "hold"  # zero command


def covariance_stds(cov: object) -> tuple[float, float]:
    """(position std [m], rotation std [rad]) of a 6x6 (x, y, z, rx, ry, rz) covariance.

    Each is the square root of the largest eigenvalue of its 3x3 block (shared_interfaces.md 2).

    Raises:
        ShapeError: not 36 values / (6, 6). NonFiniteError. InputError: a clearly negative
        variance (an eigenvalue below -1e-12 of the block's scale).
    """
    C = np.asarray(cov, dtype=np.float64)
    if C.size != 36:
        raise ShapeError("covariance", (6, 6), C.shape)
    C = C.reshape(6, 6)
    if not np.isfinite(C).all():
        raise NonFiniteError("covariance", C.tolist())
    out = []
    for name, block in (("position", C[:3, :3]), ("rotation", C[3:, 3:])):
        ev = np.linalg.eigvalsh(0.5 * (block + block.T))
        if ev[0] < -1e-12 * max(1.0, float(abs(ev[-1]))):
            raise InputError(f"covariance: {name} block has a negative variance {ev[0]:.3g}")
        out.append(math.sqrt(max(0.0, float(ev[-1]))))
    return out[0], out[1]


class ConfidenceGate:
    """The tracker's convergence from its covariance: report the goal, withhold it, or hold."""

    def __init__(self, cfg: ConfidenceConfig) -> None:
        self.cfg = cfg
        self.clock = InputClock("lumped_error_covariance", cfg.confidence_timeout_s)
        self.pos_std_m = self.rot_std_rad = math.nan

    def on_covariance(self, cov: object, stamp_s: float) -> None:
        """Accept a 6x6 covariance [m^2, rad^2] (36 values, row-major) stamped ``stamp_s``.

        Raises:
            ShapeError, NonFiniteError, InputError, OutOfOrderError (nothing is changed).
        """
        pos, rot = covariance_stds(cov)
        self.clock.accept(stamp_s)
        self.pos_std_m, self.rot_std_rad = pos, rot

    def check(self, now_s: float) -> tuple[Confidence, str]:
        """The verdict at ``now_s`` [s] and why."""
        c = self.cfg
        if self.clock.stamp_s is None:
            verdict = {
                "report": Confidence.CONVERGED,
                "withhold": Confidence.WITHHOLD,
                "hold": Confidence.HOLD,
            }[c.confidence_before_covariance]
            return verdict, "no tracker covariance yet"
        if not self.clock.fresh(now_s):
            return Confidence.WITHHOLD, (
                f"tracker covariance age {self.clock.age(now_s):.3f} s > {c.confidence_timeout_s} s"
            )
        pos, rot = self.pos_std_m, self.rot_std_rad
        if pos <= c.confidence_reached_pos_std_m and rot <= c.confidence_reached_rot_std_rad:
            return Confidence.CONVERGED, ""  # the common case: no text to format
        stds = f"tracker std {pos * 1e3:.3f} mm, {math.degrees(rot):.3f} deg"
        if pos > c.confidence_hold_pos_std_m or rot > c.confidence_hold_rot_std_rad:
            return Confidence.HOLD, (
                f"{stds} above the hold thresholds {c.confidence_hold_pos_std_m * 1e3:g} mm, "
                f"{math.degrees(c.confidence_hold_rot_std_rad):g} deg"
            )
        return Confidence.WITHHOLD, (
            f"{stds} above {c.confidence_reached_pos_std_m * 1e3:g} mm, "
            f"{math.degrees(c.confidence_reached_rot_std_rad):g} deg"
        )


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
        confidence: ConfidenceGate | None = None,
        plausibility: PlausibilityGate | None = None,
    ) -> None:
        self.kin, self.controller, self.limits, self.cfg = kin, controller, limits, cfg
        self.arm, self.confidence, self.plausibility = arm, confidence, plausibility
        self._goal_epoch = 0  # arm.interruptions when the goal was set
        self._goal_estimate_stamp: float | None = None  # the estimate's stamp when the goal came
        self._zero = np.zeros(kin.n)
        self._dt_checked: float | None = None
        self.T_c_bminus = as_transform(T_c_bminus, "T_c_bminus")
        self.joints = InputClock("measured_js", cfg.joint_state_timeout_s)
        self.tracker = InputClock("tracker estimate", cfg.tracker_timeout_s)
        self.divergence = DivergenceMonitor(cfg.divergence_margin_m, cfg.divergence_cycles)
        self.q_read: FloatArray | None = None
        # recent readings (stamp [s], q): the reading at an estimate's image time
        self._readings: deque[tuple[float, FloatArray]] = deque()
        #: the tool tip position [m] of the reading at the estimate's stamp (None: unknown)
        self.tip_at_estimate: FloatArray | None = None
        self.estimate: LumpedEstimate | None = None
        self.T_c_goal: FloatArray | None = None
        self._needs_reset = True

    # inputs ----------------------------------------------------------------
    def on_joints(self, q_read: FloatArray, stamp_s: float) -> None:
        """Accept validated joint readings (n,).

        Raises:
            OutOfOrderError, ShapeError, NonFiniteError, ImplausibleInputError (a jump: latches).
        """
        q = self.kin.check_q(q_read, "measured_js")
        self.joints.check_order(stamp_s)
        if self.plausibility is not None:
            self.plausibility.check_reading(q, stamp_s, self.kin.joint_names)
        self.joints.accept(stamp_s)
        self.q_read = q
        self._readings.append((stamp_s, q))
        # an estimate older than the tracker timeout is stale anyway
        while self._readings[0][0] < stamp_s - self.cfg.tracker_timeout_s:
            self._readings.popleft()

    def reading_at(self, stamp_s: float) -> FloatArray | None:
        """The kept reading (n,) nearest ``stamp_s`` [s]; None if none within the joint timeout."""
        if not self._readings:
            return None
        t, q = min(self._readings, key=lambda r: abs(r[0] - stamp_s))
        return q if abs(t - stamp_s) <= self.cfg.joint_state_timeout_s else None

    def on_estimate(self, estimate: LumpedEstimate, stamp_s: float) -> None:
        """Accept a tracker estimate.

        Raises:
            OutOfOrderError, the estimate's validation errors, ImplausibleInputError (a jump:
            latches).
        """
        est = estimate.check(self.kin)
        self.tracker.check_order(stamp_s)
        if self.plausibility is not None:
            self.plausibility.check_estimate(est.T_bminus_bplus, stamp_s)
        self.tracker.accept(stamp_s)
        self.estimate = est
        q_then = self.reading_at(stamp_s)
        self.tip_at_estimate = None if q_then is None else self.kin.tip_pose(q_then)[:3, 3]

    def estimate_since_goal(self) -> bool:
        """Whether an estimate newer than the one there was when the goal came has been accepted."""
        last = self.tracker.stamp_s
        return last is not None and (
            self._goal_estimate_stamp is None or last > self._goal_estimate_stamp
        )

    def moved_since_estimate(self) -> float:
        """How far [m] the tool tip moved from the estimate's image time to the last reading.

        The lumped error moves with the arm (the reading errors turn the true and read chains
        about different axes), so an estimate is only exact at the pose it was seen at; inf when
        the reading at its stamp is unknown.
        """
        if self.tip_at_estimate is None or self.q_read is None:
            return math.inf
        return float(np.linalg.norm(self.kin.tip_pose(self.q_read)[:3, 3] - self.tip_at_estimate))

    def set_goal(self, T_c_goal: FloatArray) -> None:
        """Set a new goal pose (4, 4) in the camera frame.

        Raises:
            ShapeError, NonFiniteError, InputError: malformed pose.
            WorkspaceError: outside the reachable workspace (checked in the calibrated base).
        """
        T = as_transform(T_c_goal, "T_c_goal")
        if self.plausibility is not None:  # the user has seen the hold: the new goal releases it
            self.plausibility.clear()
        T_bplus = np.eye(4) if self.estimate is None else self.estimate.T_bminus_bplus
        check_workspace(
            self.kin, inverse(self.T_c_bminus @ T_bplus) @ T, self.cfg.workspace_margin_m
        )
        self.T_c_goal = T
        self._goal_epoch = 0 if self.arm is None else self.arm.interruptions
        self._goal_estimate_stamp = self.tracker.stamp_s
        self.divergence.reset()

    # the step ----------------------------------------------------------------
    def _drop_goal(self) -> str:
        """Drop the goal (if any); the reason's suffix."""
        if self.T_c_goal is None:
            return ""
        self.T_c_goal = None
        self.restart()
        return "; goal dropped, send a new one when the arm is back"

    def step(self, now_s: float, dt_s: float) -> SupervisedCommand:
        """One control cycle at time ``now_s`` [s] with period ``dt_s`` [s] > 0.

        Raises:
            InputError: a bad ``dt_s`` (checked once per distinct value).
        """
        if dt_s != self._dt_checked:
            self._dt_checked = check_dt(dt_s)
        zero = self._zero.copy()
        if self.arm is not None:
            gate = self.arm.check()
            if gate is not None:
                return SupervisedCommand(zero, gate[0], gate[1] + self._drop_goal())
            if self.T_c_goal is not None and self.arm.interruptions != self._goal_epoch:
                self._drop_goal()
                return SupervisedCommand(
                    zero,
                    Status.NO_GOAL,
                    "goal dropped: the arm was not ready since it was set; send a new one",
                )
        if self.plausibility is not None:
            pg = self.plausibility
            if pg.latched is not None:
                return SupervisedCommand(
                    zero, Status.IMPLAUSIBLE_INPUT, f"{pg.latched}; holding until a new goal"
                )
            ahead = pg.future_stamp("measured_js", self.joints.stamp_s, now_s)
            if ahead is not None:
                return SupervisedCommand(zero, Status.STALE_JOINTS, ahead)
            ahead = pg.future_stamp("tracker estimate", self.tracker.stamp_s, now_s)
            if ahead is not None:
                return SupervisedCommand(zero, Status.STALE_TRACKER, ahead)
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
        confidence, conf_why = (
            (Confidence.CONVERGED, "") if self.confidence is None else self.confidence.check(now_s)
        )
        if confidence is Confidence.HOLD:
            return SupervisedCommand(zero, Status.TRACKER_UNCONVERGED, conf_why)
        if self._needs_reset:
            self.controller.reset(self.q_read, self.estimate)
            self._needs_reset = False
        # q_read, the estimate and the goal were validated when they came in
        out = self.controller.step_valid(self.q_read, self.estimate, self.T_c_goal, dt_s)
        err_p, err_r = out.error_pos_m, out.error_rot_rad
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
        reason = safe.reason
        if reached and confidence is not Confidence.CONVERGED:
            reached = False
            reason = f"goal within tolerance, not reported: {conf_why}" + (
                f"; {reason}" if reason else ""
            )
        if reached and (moved := self.moved_since_estimate()) > self.cfg.goal_estimate_motion_m:
            reached = False
            reason = (
                f"goal within tolerance, not reported: the tool moved {moved * 1e3:.2f} mm since "
                f"the estimate's image (> {self.cfg.goal_estimate_motion_m * 1e3:g} mm)"
            ) + (f"; {reason}" if reason else "")
        if reached and not self.estimate_since_goal():
            reached = False
            reason = (
                "goal within tolerance, not reported: no tracker estimate since the goal came"
                + (f"; {reason}" if reason else "")
            )
        status = Status.GOAL_REACHED if reached else Status.OK
        if self.plausibility is not None:
            self.plausibility.on_command(safe.qdot, now_s)
        return SupervisedCommand(safe.qdot, status, reason, err_p, err_r)

    def restart(self) -> None:
        """Forget the controller's episode state (the baseline re-freezes its calibration)."""
        self._needs_reset = True
