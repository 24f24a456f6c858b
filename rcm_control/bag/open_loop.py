"""Open-loop controller replay: the live controller's supervised step, ticked in bag time.

During offline tracking (:func:`rcm_control.bag.offline.track_bag`) the controller of
``config/controller_node.yaml`` is fed the recorded ``measured_js``, the offline tracker's
estimates and the recorded goals, and ticks at ``rate_hz`` on the bag's time line. Its commands
are written to the output bag (on the live ``servo_jv`` topic) but never applied: the readings
stay the recorded ones. This shows what a controller (e.g. another law, or new gains) would have
commanded on a recorded session, and, against the recorded commands, whether the offline run
reproduces the live one.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from rcm_control.bag.messages import NS_PER_S, FloatArray, pose_matrix, stamp_ns
from rcm_control.bag.writer import BagWriter, BagWriterConfig
from rcm_control.config import from_mapping, load_yaml, param
from rcm_control.exceptions import BagError, ConfigError, InputError
from rcm_control.kinematics import PsmKinematics
from rcm_control.lumped_error import LumpedEstimate
from rcm_control.supervisor import Status
from rcm_control.validation import as_transform

JOINT_STATE = "sensor_msgs/msg/JointState"
#: Supervisor status of a stop for stale joint readings.
STALE_JOINTS = Status.STALE_JOINTS.value


@dataclass(frozen=True)
class OpenLoopSettings:
    """The controller node's parameters that matter offline (``config/controller_node.yaml``)."""

    controller: str = param("controller law name")
    camera_config: str = param("config file with the calibrated hand-eye")
    controllers_config: str = param("config file of the controllers and safety limits")
    rate_hz: float = param("control rate [Hz]", 1.0, 10000.0)
    gain_per_s: float = param("error decay rate [1/s]", 0.0, 1000.0)
    camera_frame_id: str = param("the only frame goals may be given in")
    goal_topic: str = param("in: goal PoseStamped (camera frame)")
    servo_jv_topic: str = param("out: servo_jv JointState velocity")

    @classmethod
    def from_config(cls, name: str = "controller_node") -> OpenLoopSettings:
        """Pick the fields out of the ``rcm_controller`` section of ``config/<name>.yaml``."""
        data = load_yaml(name, node="rcm_controller")
        fields = {f.name for f in dataclasses.fields(cls)}
        return from_mapping(cls, {k: v for k, v in data.items() if k in fields}, name)  # type: ignore[no-any-return]


class OpenLoopController:
    """Supervised controller ticking in bag time; commands go to a bag, never to the arm.

    Args:
        kin: kinematic model.
        supervisor: a :class:`rcm_control.supervisor.ControlSupervisor` (or equivalent).
        settings: rate, goal frame, topics.
    """

    def __init__(self, kin: PsmKinematics, supervisor: Any, settings: OpenLoopSettings) -> None:
        self.kin, self.sup, self.s = kin, supervisor, settings
        self.period_ns = round(NS_PER_S / settings.rate_hz)
        self.dt = self.period_ns / NS_PER_S
        self.next_tick_ns: int | None = None
        self.commands: list[tuple[int, FloatArray]] = []
        self.statuses: dict[str, int] = {}
        self.stale_entries = 0  # ticks that entered stale_joints from another status
        self._last_status = ""
        self.rejected_goals: list[str] = []

    def add_topics(self, writer: BagWriter) -> None:
        writer.add_topic(self.s.servo_jv_topic, JOINT_STATE)

    def on_joints(self, q_read: FloatArray, stamp_s: float) -> None:
        self.sup.on_joints(q_read, stamp_s)

    def on_estimate(self, estimate: LumpedEstimate, stamp_s: float) -> None:
        self.sup.on_estimate(estimate, stamp_s)

    def on_goal(self, msg: Any) -> None:
        """A recorded goal (PoseStamped); rejected ones are listed, as the node logs them."""
        try:
            if msg.header.frame_id != self.s.camera_frame_id:
                raise InputError(
                    f"goal in frame {msg.header.frame_id!r}, expected {self.s.camera_frame_id!r}"
                )
            self.sup.set_goal(pose_matrix(msg, "goal"))
        except InputError as err:
            self.rejected_goals.append(f"{stamp_ns(msg.header)}: {err}")

    def advance(self, t_ns: int, writer: BagWriter, typestore: Any) -> None:
        """Run every tick due up to bag time ``t_ns`` (the first call starts the tick grid)."""
        if self.next_tick_ns is None:
            self.next_tick_ns = t_ns
        while self.next_tick_ns <= t_ns:
            t = self.next_tick_ns
            cmd = self.sup.step(t / NS_PER_S, self.dt)
            key = cmd.status.value
            self.statuses[key] = self.statuses.get(key, 0) + 1
            if key == STALE_JOINTS and self._last_status != STALE_JOINTS:
                self.stale_entries += 1
            self._last_status = key
            qdot = np.asarray(cmd.qdot, dtype=np.float64)
            self.commands.append((t, qdot))
            T = typestore.types
            stamp = T["builtin_interfaces/msg/Time"](sec=t // NS_PER_S, nanosec=t % NS_PER_S)
            msg = T[JOINT_STATE](
                header=T["std_msgs/msg/Header"](stamp=stamp, frame_id=""),
                name=list(self.kin.joint_names),
                position=np.zeros(0),
                velocity=qdot,
                effort=np.zeros(0),
            )
            writer.write(self.s.servo_jv_topic, t, typestore.serialize_cdr(msg, JOINT_STATE))
            self.next_tick_ns += self.period_ns


def build_open_loop(kin: PsmKinematics, name: str = "controller_node") -> OpenLoopController:
    """The live controller node's supervised controller, from its config.

    Raises:
        ConfigError: a missing or invalid value.
    """
    from rcm_control.camera import load_hand_eye
    from rcm_control.controllers import ControllerConfig, make_controller
    from rcm_control.safety import SafetyLimits
    from rcm_control.supervisor import ControlSupervisor, SupervisorConfig

    s = OpenLoopSettings.from_config(name)
    data = load_yaml(name, node="rcm_controller")
    sup_fields = {f.name for f in dataclasses.fields(SupervisorConfig)}
    sup_cfg = from_mapping(SupervisorConfig, {k: data[k] for k in sup_fields if k in data}, name)
    _, T_c_bminus = load_hand_eye(s.camera_config)
    cfg = ControllerConfig.from_yaml(s.controllers_config)
    cfg = dataclasses.replace(cfg, alpha=s.gain_per_s / s.rate_hz)
    ctrl = make_controller(s.controller, kin, cfg, T_c_bminus)
    limits = SafetyLimits.from_yaml(kin, s.controllers_config)
    return OpenLoopController(kin, ControlSupervisor(kin, ctrl, limits, sup_cfg, T_c_bminus), s)


@dataclass(frozen=True)
class ControllerReplayConfig:
    """``controller_replay`` of ``config/bag_tools.yaml``: the tracker's stand-in on image-less bags."""

    setpoint_js: str = param("topic under /<arm>/ of the console's setpoints (the goals)")
    estimate_rate_hz: float = param("rate of the constant lumped estimate [Hz]", 0.1, 1000.0)
    goal_period_s: float = param("bag time between goals from setpoint_js [s]", 1e-3, 100.0)
    lumped_error: tuple[tuple[float, ...], ...] = param("constant T_b-_b+ (4x4) [m]")

    @classmethod
    def from_yaml(cls, name: str = "bag_tools") -> ControllerReplayConfig:
        """Read the ``controller_replay`` section of ``config/<name>.yaml``.

        Raises:
            ConfigError: a missing or invalid value (also a lumped error that is no transform).
        """
        data = load_yaml(name)
        section = data.get("controller_replay")
        if not isinstance(section, dict):
            raise ConfigError(f"{name}.controller_replay", section, "missing section")
        cfg = from_mapping(cls, section, f"{name}.controller_replay")
        try:
            as_transform(np.array(cfg.lumped_error, dtype=np.float64), "lumped_error")
        except (InputError, ValueError) as err:
            where = f"{name}.controller_replay.lumped_error"
            raise ConfigError(where, cfg.lumped_error, str(err)) from err
        return cfg  # type: ignore[no-any-return]


@dataclass
class JointStreamReport:
    """What :func:`run_on_joint_stream` found (written as YAML next to the output bag).

    Attributes:
        joint_messages: ``measured_js`` messages read; dropped_inputs: readings the supervisor
        refused (limits, names, order); goals / rejected_goals: goals set and refused;
        goal_source: ``setpoint_js`` or ``hold``; commands: controller ticks;
        command_status: ticks per supervisor status; all_finite: every command finite;
        within_limits: every ``|qdot_i| <= max_velocity_i``; max_velocity_ratio: largest
        ``|qdot_i| / max_velocity_i``; stale_stops: episodes of ``stale_joint_states`` (entries into it);
        gap_*_ms: ``measured_js`` header-stamp gaps [ms]; skipped: what was not run and why.
    """

    bag: str
    output: str
    joint_topic: str
    joint_messages: int = 0
    dropped_inputs: int = 0
    goals: int = 0
    rejected_goals: int = 0
    goal_source: str = ""
    commands: int = 0
    command_status: dict[str, int] = dataclasses.field(default_factory=dict)
    all_finite: bool = True
    within_limits: bool = True
    max_velocity_ratio: float = 0.0
    stale_stops: int = 0
    gap_median_ms: float = 0.0
    gap_p99_ms: float = 0.0
    gap_max_ms: float = 0.0
    first_ns: int = 0
    last_ns: int = 0
    skipped: list[str] = dataclasses.field(default_factory=list)
    problems: list[str] = dataclasses.field(default_factory=list)

    def as_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


def run_on_joint_stream(
    bag: str | os.PathLike[str],
    output: str | os.PathLike[str],
    controller: OpenLoopController,
    joint_topic: str,
    setpoint_topic: str | None,
    cfg: ControllerReplayConfig,
    *,
    window: Any = None,
    strict: bool = True,
    skipped: Sequence[str] = (),
    writer_config: BagWriterConfig | None = None,
) -> JointStreamReport:
    """Run the open-loop controller on a bag's real ``measured_js`` with a constant lumped error.

    For bags without images: the tracker is replaced by ``cfg.lumped_error`` (fed at
    ``cfg.estimate_rate_hz``), goals are the console's ``setpoint_js`` through the model's FK
    into the camera frame (every ``cfg.goal_period_s``; without ``setpoint_topic`` the pose of
    the first reading is held), and the controller ticks on the bag's time line with the
    readings' header stamps, so the supervisor sees the stream's real gaps and jitter.

    Args:
        bag: input bag (any format the reader reads).
        output: new bag directory for the commands; ``output/replay_report.yaml`` the report.
        controller: from :func:`build_open_loop`.
        joint_topic: the arm's ``measured_js``.
        setpoint_topic: the arm's ``setpoint_js`` (None or absent = hold the first pose).
        cfg: stand-in estimate and goal settings.
        window: a :class:`rcm_control.bag.replay.ReplayWindow` (None = all).
        strict: see :class:`BagReader`.
        skipped: what the caller did not run, recorded in the report.
        writer_config: output bag splitting (default ``config/recorder.yaml``).

    Raises:
        BagError: unreadable bag (strict), no ``joint_topic``, existing output.
    """
    from rcm_control.bag.messages import joint_positions
    from rcm_control.bag.reader import BagReader
    from rcm_control.bag.writer import default_typestore

    rep = JointStreamReport(str(bag), str(output), joint_topic, skipped=list(skipped))
    kin = controller.kin
    T_bplus = np.array(cfg.lumped_error, dtype=np.float64)
    est = LumpedEstimate(T_bplus, np.zeros(kin.n_in), 0.0)
    est_period = round(NS_PER_S / cfg.estimate_rate_hz)
    goal_period = round(cfg.goal_period_s * NS_PER_S)
    ts = default_typestore()
    stamps: list[int] = []
    with BagReader(bag, strict=strict) as reader:
        if joint_topic not in reader.topics:
            raise BagError(str(bag), f"no {joint_topic}; topics: {sorted(reader.topics)}")
        use_sp = setpoint_topic is not None and setpoint_topic in reader.topics
        rep.goal_source = "setpoint_js" if use_sp else "hold"
        topics = [joint_topic, *([setpoint_topic] if use_sp and setpoint_topic else [])]
        start, stop = (None, None) if window is None else window.bounds_ns(reader.start_ns)
        next_est: int | None = None
        next_goal: int | None = None
        with BagWriter(
            output, writer_config or BagWriterConfig.from_yaml(), custom_data={"source": str(bag)}
        ) as w:
            controller.add_topics(w)
            for m in reader.messages(topics, start_ns=start, stop_ns=stop):
                controller.advance(m.t_ns, w, ts)
                rep.first_ns = rep.first_ns or m.t_ns
                rep.last_ns = m.t_ns
                try:
                    q = joint_positions(m.msg, kin, m.topic)
                    t = stamp_ns(m.msg.header)
                    if m.topic != joint_topic:
                        if next_goal is None or t >= next_goal:
                            next_goal = t + goal_period
                            _set_goal(controller, T_bplus, q, rep)
                        continue
                    rep.joint_messages += 1
                    stamps.append(t)
                    controller.on_joints(q, t / NS_PER_S)
                    if next_est is None or t >= next_est:
                        next_est = t + est_period
                        controller.on_estimate(est, t / NS_PER_S)
                    if not use_sp and rep.goals == 0:
                        _set_goal(controller, T_bplus, q, rep)
                except InputError as err:
                    rep.dropped_inputs += 1
                    rep.problems.append(f"{m.topic} at {m.t_ns}: {err}")
        rep.problems += [str(p) for p in reader.problems]
    _summarise(rep, controller, stamps)
    (Path(output) / "replay_report.yaml").write_text(
        yaml.safe_dump(rep.as_dict(), sort_keys=False)
    )
    return rep


def _set_goal(
    ctl: OpenLoopController, T_bplus: FloatArray, q: FloatArray, rep: JointStreamReport
) -> None:
    """Goal = the pose of ``q`` seen through the calibrated hand-eye and the lumped error."""
    try:
        ctl.sup.set_goal(ctl.sup.T_c_bminus @ T_bplus @ ctl.kin.tip_pose(q))
        rep.goals += 1
    except InputError as err:
        rep.rejected_goals += 1
        ctl.rejected_goals.append(str(err))


def _summarise(rep: JointStreamReport, ctl: OpenLoopController, stamps: list[int]) -> None:
    rep.commands = len(ctl.commands)
    rep.command_status = dict(ctl.statuses)
    if ctl.commands:
        qd = np.array([v for _, v in ctl.commands])
        rep.all_finite = bool(np.isfinite(qd).all())
        ratio = np.abs(qd) / ctl.kin.max_velocity
        rep.max_velocity_ratio = float(np.nanmax(ratio))
        rep.within_limits = rep.all_finite and bool((ratio <= 1.0 + 1e-9).all())
    rep.stale_stops = ctl.stale_entries
    if len(stamps) > 1:
        gaps = np.diff(np.array(stamps, dtype=np.int64)) / 1e6
        rep.gap_median_ms = float(np.median(gaps))
        rep.gap_p99_ms = float(np.percentile(gaps, 99.0))
        rep.gap_max_ms = float(gaps.max())
