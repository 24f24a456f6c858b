r"""A simulated dVRK PSM with hidden joint-reading errors: the core of the mock PSM node.

Like the real arm, the mock servos its *readings*: commands move ``q_read`` (what ``measured_js``
reports, inside the joint limits and velocity limits) and the hidden true joints are
``q_true = q_read + e`` with a constant reading error ``e`` (n,) and ``jaw_true = jaw_read +
e_jaw``. Three command paths, as the dVRK (plus the bridge topic): ``servo_jv`` velocities
(held for ``command_timeout_s``, then zero), ``servo_jp`` positions (approached at the velocity
limits, optional velocity feed-forward ignored, as a kinematic arm has no use for it) and
``jaw/servo_jp``. Time is explicit: :meth:`MockPsm.step` advances the arm by ``dt``.

The last servo command *sent* sets the mode, as on the console, whatever order the two paths
deliver them in: a command carries its send time ``sent`` (the node passes the DDS source
timestamp, which unstamped messages have too), and one sent before the latest accepted servo
command is stale and ignored (counted in ``stale_commands``). Without it a ``servo_jp`` still
queued when a client switches to ``servo_jv`` arrives after the first velocities and drives the
arm back to its old goal. Send times of publishers on different hosts compare only as well as the
hosts' clocks agree.

:class:`MockConsole` adds the console's arm state machine (CRTK operating states) around it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from rcm_control.config import param
from rcm_control.exceptions import ConfigError
from rcm_control.kinematics import PsmKinematics
from rcm_control.validation import as_transform, as_vector

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class MockPsmConfig:
    """The simulated arm's initial state and hidden errors (``mock_psm`` section of its YAML)."""

    initial_q: tuple[float, ...] = param("initial joint readings [rad, rad, m, rad, rad, rad]")
    initial_jaw: float = param("initial jaw reading [rad]")
    reading_error: tuple[float, ...] = param(
        "hidden e = q_true - q_read per joint [rad or m]", -2.0, 2.0
    )
    jaw_reading_error: float = param("hidden jaw_true - jaw_read [rad]", -1.0, 1.0)
    command_timeout_s: float = param("a servo_jv older than this stops the arm [s]", 1e-3, 5.0)
    max_step_s: float = param(
        "a longer step (the process was stopped) advances the arm by this only [s]", 1e-4, 1.0
    )


class MockPsm:
    """Simulated arm state; see the module docstring."""

    def __init__(self, kin: PsmKinematics, cfg: MockPsmConfig, T_c_b_true: FloatArray) -> None:
        self.kin, self.cfg = kin, cfg
        q0 = as_vector(cfg.initial_q, kin.n, "mock_psm.initial_q")
        self.e = as_vector(cfg.reading_error, kin.n, "mock_psm.reading_error")
        bad = np.flatnonzero((q0 < kin.lower) | (q0 > kin.upper))
        if bad.size:
            i = int(bad[0])
            raise ConfigError(
                f"mock_psm.initial_q[{i}]",
                float(q0[i]),
                f"outside [{kin.lower[i]}, {kin.upper[i]}] ({kin.joint_names[i]})",
            )
        self.T_c_b_true = as_transform(T_c_b_true, "T_c_b_true")
        self.q_read = q0.copy()
        self.jaw_read = float(cfg.initial_jaw)
        self.mode = "hold"
        self._qdot = np.zeros(kin.n)
        self._qdot_stamp = -np.inf
        self._q_goal = q0.copy()
        self._jaw_goal = self.jaw_read
        self.last_velocity = np.zeros(kin.n)
        self._last_sent = -np.inf
        self.stale_commands = 0

    # commands ---------------------------------------------------------------
    def _fresh(self, sent: float | None) -> bool:
        """Whether a servo command sent at ``sent`` is not older than the latest accepted one."""
        if sent is None:
            return True
        if sent < self._last_sent:
            self.stale_commands += 1
            return False
        self._last_sent = sent
        return True

    def servo_jv(self, qdot: FloatArray, t: float, sent: float | None = None) -> bool:
        """Velocity command (n,) received at ``t``, sent at ``sent``: scaled into the velocity limits.

        Returns False (and changes nothing) when the command is stale, see the module docstring.
        """
        v = np.array(self.kin.check_q(qdot, "servo_jv"))
        if not self._fresh(sent):
            return False
        scale = float(np.max(np.abs(v) / self.kin.max_velocity))
        self._qdot = v / scale if scale > 1.0 else v
        self._qdot_stamp = t
        self.mode = "servo_jv"
        return True

    def servo_jp(self, q_goal: FloatArray, sent: float | None = None) -> bool:
        """Position command (n,): approached at the velocity limits, clipped into the limits.

        Returns False (and changes nothing) when the command is stale, see the module docstring.
        """
        goal = self.kin.clip(self.kin.check_q(q_goal, "servo_jp"))
        if not self._fresh(sent):
            return False
        self._q_goal = goal
        self.mode = "servo_jp"
        return True

    def jaw_servo_jp(self, jaw_goal: float) -> None:
        jaw = self.kin.jaw
        g = float(as_vector([jaw_goal], 1, "jaw/servo_jp")[0])
        self._jaw_goal = g if jaw is None else float(np.clip(g, jaw.lower, jaw.upper))

    # time -------------------------------------------------------------------
    def step(self, t: float, dt: float) -> None:
        """Advance the arm from ``t - dt`` to ``t``.

        A step longer than ``max_step_s`` (the simulation was paused, e.g. its process stopped)
        moves the arm as one of ``max_step_s``: the simulated world stood still meanwhile, and a
        command received after the pause does not act over all of it.
        """
        dt = min(dt, self.cfg.max_step_s)
        if self.mode == "servo_jv":
            fresh = t - self._qdot_stamp <= self.cfg.command_timeout_s
            v = self._qdot if fresh else np.zeros(self.kin.n)
        elif self.mode == "servo_jp":
            v = np.clip(
                (self._q_goal - self.q_read) / dt, -self.kin.max_velocity, self.kin.max_velocity
            )
        else:
            v = np.zeros(self.kin.n)
        q_next = self.kin.clip(self.q_read + v * dt)
        self.last_velocity = (q_next - self.q_read) / dt
        self.q_read = q_next
        if self.kin.jaw is not None:
            step = self.kin.jaw.max_velocity * dt
            self.jaw_read += float(np.clip(self._jaw_goal - self.jaw_read, -step, step))

    # state ------------------------------------------------------------------
    @property
    def q_true(self) -> FloatArray:
        return self.q_read + self.e

    @property
    def jaw_true(self) -> float:
        return self.jaw_read + self.cfg.jaw_reading_error

    def T_c_tip_true(self) -> FloatArray:
        """Ground-truth tool-tip pose in the camera frame."""
        return self.T_c_b_true @ self.kin.tip_pose(self.q_true)

    def T_c_jaw_tip_true(self) -> FloatArray:
        """Ground-truth jaw-tip pose in the camera frame (the grasp point of the demo)."""
        return self.T_c_b_true @ self.kin.frame_pose(self.q_true, "jaw_tip")

    def T_base_tip_read(self) -> FloatArray:
        """What the dVRK reports as ``local/measured_cp``: FK of the readings."""
        return self.kin.tip_pose(self.q_read)


# ---------------------------------------------------------------------- the console's arm state
#: CRTK operating states (crtk_msgs/OperatingState.state).
DISABLED, ENABLED, PAUSED, FAULT = "DISABLED", "ENABLED", "PAUSED", "FAULT"
STATES = (DISABLED, ENABLED, PAUSED, FAULT)
#: CRTK state commands (crtk_msgs/StringStamped.string on state_command).
COMMANDS = ("enable", "disable", "home", "unhome", "pause", "resume")
#: ``measured_js`` names of a PSM whose tool is not engaged yet (the four sterile-adapter discs).
PRE_ENGAGE_NAMES = ("yaw", "pitch", "insertion", "disc_1", "disc_2", "disc_3", "disc_4")


@dataclass(frozen=True)
class ConsoleConfig:
    """The mock console's state machine (``console_*`` keys of the mock's YAML)."""

    console_initial_state: str = param("operating state at start (DISABLED or ENABLED)")
    console_initial_homed: bool = param("homed at start")
    console_homing_time_s: float = param("time the home command keeps the arm busy [s]", 0.0, 60.0)
    console_tracking_error_tolerance: tuple[float, ...] = param(
        "FAULT when a servo_jp asks a joint farther than this from its reading [rad or m]",
        1e-4,
        10.0,
    )
    console_tool_type: str = param("published on tool_type (console name:serial)")
    console_disc_names_until_homed: bool = param(
        "measured_js with the pre-engage names yaw, pitch, insertion, disc_1..disc_4 until homed"
    )

    def __post_init__(self) -> None:
        if self.console_initial_state not in (DISABLED, ENABLED):
            raise ConfigError(
                "console_initial_state", self.console_initial_state, "DISABLED or ENABLED"
            )


class MockConsole:
    """The dVRK console's arm state machine around a :class:`MockPsm` (pure, explicit time).

    ``enable``/``disable``, ``home`` (ENABLED and busy for ``console_homing_time_s``, then homed;
    from DISABLED it enables first, as the console does), ``unhome``, ``pause``/``resume``. Servo
    commands are refused with a warning unless ENABLED, homed and not busy (one warning per state
    change, not per command); a ``servo_jp`` farther than the tracking-error tolerance from the
    readings puts the arm in FAULT with an error. Outside ENABLED the arm holds still. Methods
    return the ``(level, text)`` messages the console would publish (``warning``/``error``).
    """

    def __init__(self, arm: MockPsm, cfg: ConsoleConfig, name: str = "PSM1") -> None:
        self.arm, self.cfg, self.name = arm, cfg, name
        self.tol = as_vector(
            cfg.console_tracking_error_tolerance, arm.kin.n, "console_tracking_error_tolerance"
        )
        self.state = cfg.console_initial_state
        self.is_homed = bool(cfg.console_initial_homed)
        self._homing_until: float | None = None
        self._warned = False
        self.changed = True  # operating_state must be (re)published
        self.refused_commands = 0
        # the tool counts as engaged once the arm has been homed (and stays so)
        self.tool_engaged = self.is_homed or not cfg.console_disc_names_until_homed

    @property
    def is_busy(self) -> bool:
        return self._homing_until is not None

    @property
    def ready(self) -> bool:
        return self.state == ENABLED and self.is_homed and not self.is_busy

    def joint_state(self) -> tuple[tuple[str, ...], FloatArray, FloatArray]:
        """``(names, position, velocity)`` of ``measured_js``.

        The model's joints once the tool is engaged; before, :data:`PRE_ENGAGE_NAMES` with 7
        values: yaw, pitch, insertion, then the four discs, here stand-ins taken from roll,
        wrist pitch, wrist yaw and the jaw reading [rad, rad, m, rad x 4].
        """
        arm = self.arm
        if self.tool_engaged:
            return arm.kin.joint_names, arm.q_read, arm.last_velocity
        return (
            PRE_ENGAGE_NAMES,
            np.append(arm.q_read, arm.jaw_read),
            np.append(arm.last_velocity, 0.0),
        )

    def _set(self, state: str | None = None, homed: bool | None = None) -> None:
        if state is not None and state != self.state:
            self.state, self.changed = state, True
            if state != ENABLED:
                self.arm.mode = "hold"
                self._homing_until = None
        if homed is not None and homed != self.is_homed:
            self.is_homed, self.changed = homed, True
        if self.changed:
            self._warned = False

    def command(self, cmd: str, t: float) -> list[tuple[str, str]]:
        """A ``state_command`` at time ``t``."""
        s = self.state
        if cmd == "enable":
            self._set(ENABLED)
        elif cmd == "disable":
            self._set(DISABLED)
        elif cmd == "home":
            if s in (DISABLED, ENABLED):
                self._set(ENABLED)
                self.arm.mode = "hold"
                self._homing_until = t + self.cfg.console_homing_time_s
                self.changed = True
            else:
                return [("warning", f"{self.name}: home refused in state {s}")]
        elif cmd == "unhome":
            self._set(homed=False)
        elif cmd == "pause":
            if s != ENABLED:
                return [("warning", f"{self.name}: pause refused in state {s}")]
            self._set(PAUSED)
        elif cmd == "resume":
            if s != PAUSED:
                return [("warning", f"{self.name}: resume refused in state {s}")]
            self._set(ENABLED)
        else:
            return [
                ("warning", f"{self.name}: unknown state command {cmd!r}, expected {COMMANDS}")
            ]
        return []

    def _refuse(self, what: str) -> list[tuple[str, str]]:
        self.refused_commands += 1
        if self._warned:
            return []
        self._warned = True
        why = f"state {self.state}" + ("" if self.is_homed else ", not homed")
        why += ", busy" if self.is_busy else ""
        return [("warning", f"{self.name}: {what} refused, arm not ready ({why})")]

    def servo_jv(
        self, qdot: FloatArray, t: float, sent: float | None = None
    ) -> list[tuple[str, str]]:
        if not self.ready:
            return self._refuse("servo_jv")
        self.arm.servo_jv(qdot, t, sent)
        return []

    def servo_jp(self, q_goal: FloatArray, sent: float | None = None) -> list[tuple[str, str]]:
        if not self.ready:
            return self._refuse("servo_jp")
        goal = self.arm.kin.check_q(q_goal, "servo_jp")
        gap = np.abs(goal - self.arm.q_read)
        bad = np.flatnonzero(gap > self.tol)
        if bad.size:
            i = int(bad[0])
            self._set(FAULT)
            name = self.arm.kin.joint_names[i]
            return [
                (
                    "error",
                    f"{self.name}: tracking error on {name}: servo_jp asks {gap[i]:.4g} from the "
                    f"reading, tolerance {self.tol[i]:.4g}; arm in FAULT",
                )
            ]
        self.arm.servo_jp(goal, sent)
        return []

    def jaw_servo_jp(self, jaw_goal: float) -> list[tuple[str, str]]:
        if not self.ready:
            return self._refuse("jaw/servo_jp")
        self.arm.jaw_servo_jp(jaw_goal)
        return []

    def step(self, t: float, dt: float) -> None:
        """Advance homing and the arm from ``t - dt`` to ``t``."""
        if self._homing_until is not None and t >= self._homing_until:
            self._homing_until = None
            self.is_homed = self.changed = self.tool_engaged = True
            self._warned = False
        if self.state != ENABLED:
            self.arm.mode = "hold"
        self.arm.step(t, dt)
