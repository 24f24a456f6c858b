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
from dataclasses import dataclass
from typing import Any

import numpy as np

from rcm_control.bag.messages import NS_PER_S, FloatArray, pose_matrix, stamp_ns
from rcm_control.bag.writer import BagWriter
from rcm_control.config import from_mapping, load_yaml, param
from rcm_control.exceptions import InputError
from rcm_control.kinematics import PsmKinematics
from rcm_control.lumped_error import LumpedEstimate

JOINT_STATE = "sensor_msgs/msg/JointState"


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
