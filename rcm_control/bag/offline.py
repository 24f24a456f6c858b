"""Offline tracking of a recorded bag: deterministic, no DDS, bag time as the only clock.

:func:`track_bag` feeds a bag's stereo images and joint readings, in bag-time order, to a tracker
(``step(left_bgr, right_bgr, q_read, jaw_read, t) -> TrackerOutput``, the interface of
:class:`rcm_control.tracking.tracker.LumpedErrorTracker`), pairing left/right images and gating
on the age of ``measured_js`` as the live tracker node does. It writes a new bag with the
tracker outputs (lumped error, in-view corrections, corrected tool pose), stamped with the image
time, and a report comparing the tool pose with the ground truth and with the tracker outputs
recorded live, when the bag holds them.

With a tracker seeded from the config, the same bag gives the same outputs every time.
"""

from __future__ import annotations

import collections
import dataclasses
import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import yaml

from rcm_control.bag.images import image_topic_candidates
from rcm_control.bag.messages import (
    NS_PER_S,
    FloatArray,
    OutputMessages,
    bgr_image,
    joint_positions,
    pose_matrix,
    scalar_joint,
    stamp_ns,
)
from rcm_control.bag.open_loop import OpenLoopController
from rcm_control.bag.reader import BagMessage, BagReader, TopicInfo
from rcm_control.bag.replay import ReplayWindow
from rcm_control.bag.writer import BagWriter, BagWriterConfig, default_typestore
from rcm_control.config import from_mapping, load_yaml, param
from rcm_control.exceptions import BagError, InputError, RcmError
from rcm_control.kinematics import PsmKinematics
from rcm_control.linalg import position_orientation_error

#: File written next to the output bag's metadata.yaml.
REPORT_FILE = "replay_report.yaml"


@dataclass(frozen=True)
class OfflineSettings:
    """Topics, synchronisation and evaluation of an offline tracking run.

    The topic and synchronisation fields have the names of the tracker node's parameters
    (``config/tracker_node.yaml``), so the live and the offline tracker read one config.
    """

    left_image_topic: str = param("in: left image")
    right_image_topic: str = param("in: right image")
    measured_js_topic: str = param("in: measured_js")
    jaw_measured_js_topic: str = param("in: jaw/measured_js")
    lumped_error_topic: str = param("out: lumped error (TransformStamped)")
    in_view_correction_topic: str = param("out: in-view corrections (JointState)")
    tool_pose_topic: str = param("out: corrected tool pose (PoseStamped)")
    base_minus_frame_id: str = param("frame id of b-")
    base_plus_frame_id: str = param("frame id of b+")
    sync_slop_s: float = param("max left/right stamp difference of a stereo pair [s]", 0.0, 0.1)
    joint_state_timeout_s: float = param("max age of measured_js used with an image [s]", 1e-3, 5)
    pair_buffer: int = param("unpaired images kept per eye [-]", 1, 1000)
    ground_truth_tool_pose_topic: str = param("reference: true tool pose, camera frame")
    match_slop_s: float = param("max stamp difference of an output and a reference [s]", 0, 1)

    @classmethod
    def from_mapping(cls, data: Mapping[str, Any], where: str) -> OfflineSettings:
        """Pick this class's fields out of a larger mapping (extra keys are ignored)."""
        names = {f.name for f in dataclasses.fields(cls)}
        return from_mapping(cls, {k: v for k, v in data.items() if k in names}, where)  # type: ignore[no-any-return]

    @classmethod
    def from_config(
        cls, tracker_node: str = "tracker_node", offline: str = "bag_player"
    ) -> OfflineSettings:
        """Merge the tracker node's parameters and the offline section of the player config.

        Raises:
            ConfigError: a file, section or value is missing or invalid.
        """
        merged = dict(load_yaml(tracker_node, node="rcm_tracker"))
        merged.update(load_yaml(offline, node="rcm_replay_offline"))
        return cls.from_mapping(merged, "rcm_replay_offline")


class Tracker(Protocol):
    """What :func:`track_bag` needs from a tracker."""

    def step(self, left: Any, right: Any, q_read: Any, jaw_read: float, t: float) -> Any: ...


@dataclass
class ErrorStats:
    """Position [m] and rotation [rad] error statistics over matched poses."""

    matched: int
    position_mean_m: float
    position_median_m: float
    position_p95_m: float
    position_max_m: float
    rotation_mean_rad: float
    rotation_median_rad: float
    rotation_p95_rad: float
    rotation_max_rad: float

    @classmethod
    def of(cls, pos: FloatArray, rot: FloatArray) -> ErrorStats | None:
        if pos.size == 0:
            return None
        return cls(
            int(pos.size),
            *(float(f(pos)) for f in (np.mean, np.median, _p95, np.max)),
            *(float(f(rot)) for f in (np.mean, np.median, _p95, np.max)),
        )


@dataclass
class CommandStats:
    """Offline open-loop commands against the recorded ones (nearest stamp within the slop).

    Attributes:
        matched: compared command pairs.
        rms: root mean square of the per-joint velocity differences [rad/s or m/s].
        max: largest absolute per-joint difference [rad/s or m/s].
    """

    matched: int
    rms: float
    max: float


def _match_commands(
    out: list[tuple[int, FloatArray]], ref: list[tuple[int, FloatArray]], slop_ns: int
) -> CommandStats | None:
    if not out or not ref:
        return None
    ref_t = np.array([t for t, _ in ref])
    order = np.argsort(ref_t, kind="stable")
    ref_t = ref_t[order]
    diffs = []
    for t, v in out:
        k = int(np.searchsorted(ref_t, t))
        cands = [i for i in (k - 1, k) if 0 <= i < ref_t.size]
        i = min(cands, key=lambda i: abs(int(ref_t[i]) - t))
        if abs(int(ref_t[i]) - t) <= slop_ns:
            diffs.append(v - ref[order[i]][1])
    if not diffs:
        return None
    d = np.array(diffs)
    return CommandStats(len(diffs), float(np.sqrt(np.mean(d**2))), float(np.abs(d).max()))


def _p95(x: FloatArray) -> float:
    return float(np.percentile(x, 95.0))


@dataclass
class OfflineReport:
    """Counts and accuracy of an offline tracking run (written as YAML)."""

    bag: str
    output: str
    frames: int = 0
    tracked: int = 0
    lost: int = 0
    skipped_no_joint_state: int = 0
    dropped_inputs: int = 0
    errors: int = 0
    first_ns: int = 0
    last_ns: int = 0
    vs_ground_truth: ErrorStats | None = None
    vs_recorded: ErrorStats | None = None
    image_topics: list[str] = dataclasses.field(default_factory=list)
    commands: int = 0
    command_status: dict[str, int] = dataclasses.field(default_factory=dict)
    vs_recorded_commands: CommandStats | None = None
    problems: list[str] = dataclasses.field(default_factory=list)

    def as_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


def _match(
    out: list[tuple[int, FloatArray]], ref: list[tuple[int, FloatArray]], slop_ns: int
) -> ErrorStats | None:
    """Errors between each output pose and the reference pose nearest in time (within slop)."""
    if not out or not ref:
        return None
    ref_t = np.array([t for t, _ in ref])
    order = np.argsort(ref_t, kind="stable")
    ref_t = ref_t[order]
    pos, rot = [], []
    for t, T in out:
        k = int(np.searchsorted(ref_t, t))
        cands = [i for i in (k - 1, k) if 0 <= i < ref_t.size]
        i = min(cands, key=lambda i: abs(int(ref_t[i]) - t))
        if abs(int(ref_t[i]) - t) <= slop_ns:
            dp, dr = position_orientation_error(T, ref[order[i]][1])
            pos.append(dp)
            rot.append(dr)
    return ErrorStats.of(np.array(pos), np.array(rot))


class _Run:
    """State of one offline run (pairing, latest readings, outputs)."""

    def __init__(
        self,
        kin: PsmKinematics,
        tracker: Tracker,
        s: OfflineSettings,
        writer: BagWriter,
        report: OfflineReport,
        camera_frame_id: str,
        controller: OpenLoopController | None,
    ) -> None:
        self.kin, self.tracker, self.s, self.w, self.report = kin, tracker, s, writer, report
        self.camera_frame_id = camera_frame_id
        self.controller = controller
        self.ts = default_typestore()
        self.recorded_commands: list[tuple[int, FloatArray]] = []
        self.out = OutputMessages(self.ts)
        self.q_read: FloatArray | None = None
        self.js_ns: int | None = None
        self.jaw_read = 0.0
        self.left: collections.deque[tuple[int, Any]] = collections.deque(maxlen=s.pair_buffer)
        self.right: collections.deque[tuple[int, Any]] = collections.deque(maxlen=s.pair_buffer)
        self.poses: list[tuple[int, FloatArray]] = []
        self.ground_truth: list[tuple[int, FloatArray]] = []
        self.recorded: list[tuple[int, FloatArray]] = []

    def on_message(self, m: BagMessage) -> None:
        s, ctl = self.s, self.controller
        if ctl is not None:
            ctl.advance(m.t_ns, self.w, self.ts)
        try:
            if m.topic == s.measured_js_topic:
                t = stamp_ns(m.msg.header)
                if self.js_ns is not None and t < self.js_ns:
                    raise InputError(f"measured_js stamp {t} older than {self.js_ns}")
                self.q_read, self.js_ns = joint_positions(m.msg, self.kin), t
                if ctl is not None:
                    ctl.on_joints(self.q_read, t / NS_PER_S)
            elif ctl is not None and m.topic == ctl.s.goal_topic:
                ctl.on_goal(m.msg)
            elif ctl is not None and m.topic == ctl.s.servo_jv_topic:
                v = np.asarray(m.msg.velocity, dtype=np.float64)
                v = v[self.kin.order_from_names(list(m.msg.name))] if len(m.msg.name) else v
                self.recorded_commands.append((stamp_ns(m.msg.header), v))
            elif m.topic == s.jaw_measured_js_topic:
                self.jaw_read = scalar_joint(m.msg, "jaw")
            elif m.topic in (s.left_image_topic, s.right_image_topic):
                self._on_image(m)
            elif m.topic == s.ground_truth_tool_pose_topic:
                self.ground_truth.append((stamp_ns(m.msg.header), pose_matrix(m.msg)))
            elif m.topic == s.tool_pose_topic:
                self.recorded.append((stamp_ns(m.msg.header), pose_matrix(m.msg)))
        except InputError as err:
            self.report.dropped_inputs += 1
            self._note(f"{m.topic} at {m.t_ns}: {err}")

    def _note(self, text: str) -> None:
        self.report.problems.append(text)

    def _on_image(self, m: BagMessage) -> None:
        left = m.topic == self.s.left_image_topic
        t = stamp_ns(m.msg.header)
        (self.left if left else self.right).append((t, m.msg))
        other = self.right if left else self.left
        slop = round(self.s.sync_slop_s * NS_PER_S)
        match = next((msg for (tt, msg) in other if abs(tt - t) <= slop), None)
        if match is None:
            return
        pair = (m.msg, match) if left else (match, m.msg)
        self.left.clear()
        self.right.clear()
        self._process(t, *pair)

    def _process(self, t_ns: int, left: Any, right: Any) -> None:
        r, s = self.report, self.s
        r.frames += 1
        r.first_ns = r.first_ns or t_ns
        r.last_ns = t_ns
        timeout_ns = s.joint_state_timeout_s * NS_PER_S
        if self.q_read is None or self.js_ns is None or t_ns - self.js_ns > timeout_ns:
            r.skipped_no_joint_state += 1
            return
        t = t_ns / NS_PER_S
        try:
            out = self.tracker.step(
                bgr_image(left, s.left_image_topic),
                bgr_image(right, s.right_image_topic),
                self.q_read,
                self.jaw_read,
                t,
            )
        except RcmError as err:
            r.errors += 1
            self._note(f"tracker step at {t_ns}: {err}")
            return
        if out.lost:
            r.lost += 1
            return
        r.tracked += 1
        est = out.estimate
        if self.controller is not None:
            self.controller.on_estimate(est, t)
        self.w.write(
            s.lumped_error_topic,
            t_ns,
            self.out.transform_stamped(
                t_ns, s.base_minus_frame_id, s.base_plus_frame_id, est.T_bminus_bplus
            ),
        )
        self.w.write(
            s.in_view_correction_topic,
            t_ns,
            self.out.corrections(t_ns, self.kin, est.in_view_correction, est.jaw_correction),
        )
        self.w.write(
            s.tool_pose_topic, t_ns, self.out.pose_stamped(t_ns, self.camera_frame_id, out.T_c_tip)
        )
        self.poses.append((t_ns, np.asarray(out.T_c_tip, dtype=np.float64)))


def resolve_image_topics(
    settings: OfflineSettings, available: Mapping[str, TopicInfo]
) -> OfflineSettings:
    """For an eye whose image topic is absent, the first of its candidates the bag holds.

    Candidates (:func:`rcm_control.bag.images.image_topic_candidates`): ``<image topic>/compressed``
    (image_transport), then the rig's other image name (``image_raw`` for ``image_rect_color``
    and back) and its ``/compressed``.

    Returns:
        ``settings`` with the image topics the bag holds (unchanged if it has the configured ones).
    """
    s = settings

    def pick(topic: str) -> str:
        return next((t for t in image_topic_candidates(topic) if t in available), topic)

    return dataclasses.replace(
        s, left_image_topic=pick(s.left_image_topic), right_image_topic=pick(s.right_image_topic)
    )


def track_bag(
    bag: str | os.PathLike[str],
    output: str | os.PathLike[str],
    kin: PsmKinematics,
    tracker: Tracker,
    settings: OfflineSettings,
    camera_frame_id: str,
    *,
    writer_config: BagWriterConfig | None = None,
    strict: bool = True,
    controller: OpenLoopController | None = None,
    window: ReplayWindow | None = None,
) -> OfflineReport:
    """Run ``tracker`` over a recorded bag and write its outputs and a report.

    Args:
        bag: input bag (directory or ``.mcap``).
        output: new bag directory for the outputs; ``output/replay_report.yaml`` gets the report.
        kin: kinematic model (joint order of ``measured_js``, correction names).
        tracker: object with the tracker's ``step`` (seeded for determinism).
        settings: topics, synchronisation, evaluation.
        camera_frame_id: frame id of the output tool poses (the left camera's optical frame).
        writer_config: output bag splitting (default ``config/recorder.yaml``).
        strict: see :class:`BagReader`.
        controller: optional open-loop controller fed with the readings, the estimates and the
            recorded goals; its commands go to the output bag (never to an arm).
        window: part of the bag to track (default: all).

    Images are read from the settings' image topics, or from ``<topic>/compressed``
    (``sensor_msgs/CompressedImage``, JPEG or PNG) when the bag has only those.

    Returns:
        the report (also written as YAML).

    Raises:
        BagError: unreadable bag (strict), missing image or joint topics, existing output.
    """
    report = OfflineReport(bag=str(bag), output=str(output))
    with BagReader(bag, strict=strict) as reader:
        available = reader.topics
        s = resolve_image_topics(settings, available)
        report.image_topics = [s.left_image_topic, s.right_image_topic]
        needed = [s.left_image_topic, s.right_image_topic, s.measured_js_topic]
        missing = [t for t in needed if t not in available]
        if missing:
            raise BagError(str(bag), f"offline tracking needs topics {missing}")
        optional = [
            s.jaw_measured_js_topic,
            s.ground_truth_tool_pose_topic,
            s.tool_pose_topic,
        ]
        if controller is not None:
            optional += [controller.s.goal_topic, controller.s.servo_jv_topic]
        topics = needed + [t for t in optional if t in available]
        with BagWriter(
            output, writer_config or BagWriterConfig.from_yaml(), custom_data={"source": str(bag)}
        ) as w:
            w.add_topic(s.lumped_error_topic, OutputMessages.TRANSFORM_STAMPED)
            w.add_topic(s.in_view_correction_topic, OutputMessages.JOINT_STATE)
            w.add_topic(s.tool_pose_topic, OutputMessages.POSE_STAMPED)
            if controller is not None:
                controller.add_topics(w)
            run = _Run(kin, tracker, s, w, report, camera_frame_id, controller)
            start, stop = (None, None) if window is None else window.bounds_ns(reader.start_ns)
            for m in reader.messages(topics, start_ns=start, stop_ns=stop):
                run.on_message(m)
        report.problems += [str(p) for p in reader.problems]
    slop_ns = round(s.match_slop_s * NS_PER_S)
    report.vs_ground_truth = _match(run.poses, run.ground_truth, slop_ns)
    report.vs_recorded = _match(run.poses, run.recorded, slop_ns)
    if controller is not None:
        report.commands = len(controller.commands)
        report.command_status = dict(controller.statuses)
        report.problems += [f"goal rejected: {g}" for g in controller.rejected_goals]
        report.vs_recorded_commands = _match_commands(
            controller.commands, run.recorded_commands, slop_ns
        )
    (Path(output) / REPORT_FILE).write_text(yaml.safe_dump(report.as_dict(), sort_keys=False))
    return report


def build_tracker(tracker_node: str = "tracker_node") -> tuple[PsmKinematics, Tracker, str]:
    """The live tracker's setup from its node config: kinematics, seeded tracker, camera frame.

    Returns:
        ``(kin, tracker, left_camera_frame_id)``.

    Raises:
        ConfigError: a missing or invalid value in the configs it names.
    """
    from rcm_control.camera import MarkerGeometry, StereoCamera, load_hand_eye
    from rcm_control.config import require
    from rcm_control.tracking.config import TrackerConfig
    from rcm_control.tracking.tracker import LumpedErrorTracker

    where = f"{tracker_node}.rcm_tracker"
    p = load_yaml(tracker_node, node="rcm_tracker")
    kin = PsmKinematics.from_config(require(p, "arm", where), require(p, "tool", where))
    camera = require(p, "camera_config", where)
    cam = StereoCamera.from_config(camera)
    _, T_c_bminus = load_hand_eye(camera)
    tracker = LumpedErrorTracker(
        kin,
        cam,
        TrackerConfig.from_yaml(require(p, "tracker_config", where)),
        T_c_bminus,
        np.random.default_rng(int(require(p, "seed", where))),
        MarkerGeometry.from_config(camera),
    )
    return kin, tracker, cam.frame_id("left")
