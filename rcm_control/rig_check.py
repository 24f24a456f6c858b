"""rcm-rig-check: a preflight checklist of a live dVRK console and its stereo video (the core).

The rclpy part (:mod:`rcm_control.nodes.rig_check_node`) listens to the rig until
:func:`listening_done` (``listen_s`` from the first message, and on until the latched topics have
answered, at most ``discovery_timeout_s`` longer) and fills a :class:`RigObservation` (per topic:
receive times, header stamps, the last message's decoded fields); :func:`run_checks` turns it
into one :class:`CheckLine` per item, OK or PROBLEM, and :func:`report` prints them. Items: the
arm topics and their rates, the joint names and count (``disc_*`` = tool not engaged), the CRTK
operating state, the console's tool vs the configured tool, both cameras' image and camera_info
topics and rates, camera_info (size, P, baseline, stereo consistency), the left/right stamp skew,
the registration file (loaded, RCM distance), and the age of the stamps against the local clock
(clock sync across hosts). Every limit comes from ``config/rig_check.yaml``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from rcm_control.config import from_mapping, load_yaml, param
from rcm_control.exceptions import ConfigError, InputError, JointNameError, RcmError
from rcm_control.kinematics import PsmKinematics
from rcm_control.registration import RegistrationChecks, load_registration_params
from rcm_control.stereo_input import EYES, CameraInfoData, StereoChecks, describe, stereo_model
from rcm_control.tool_type import check_tool

NODE_NAME = "rcm_rig_check"
#: ``registration_file`` value: no registration configured.
NO_REGISTRATION = "none"
#: Joint names of a PSM before its tool is engaged (shared_interfaces.md 3).
DISC_PREFIX = "disc_"


@dataclass(frozen=True)
class RigCheckConfig:
    """What to expect of the rig (``config/rig_check.yaml``, or a ``config/rigs/`` file)."""

    arm_namespace: str = param("the console's arm namespace (/PSM1)")
    arm: str = param("arm file in config/arm (the joint names expected)")
    tool: str = param("configured tool file in config/tool (vs the console's tool_type)")
    arm_topics: tuple[str, ...] = param("topics under the arm namespace checked for their rate")
    arm_rate_hz: float = param("expected rate of the arm topics [Hz]", 1.0, 10000.0)
    rig: str = param("namespace of the stereo topics")
    image: str = param("image topic name under {rig}/{left,right}/")
    transport: str = param("raw or compressed")
    image_qos: str = param("reliable or best_effort")
    camera_rate_hz: float = param("expected camera frame rate [Hz]", 0.1, 1000.0)
    min_rate_fraction: float = param(
        "a rate below this share of the expected is a problem [-]", 0, 1
    )
    max_rate_fraction: float = param(
        "a rate above this multiple of the expected is a problem [-]", 1, 100
    )
    listen_s: float = param("how long to listen from the first message received [s]", 0.5, 600.0)
    discovery_timeout_s: float = param(
        "longest extra wait for the first message and the latched topics [s]", 0.0, 600.0
    )
    max_stereo_skew_s: float = param("max median |right - left| image stamp [s]", 0.0, 1.0)
    max_stamp_age_s: float = param("max |local clock - stamp| on receipt [s]", 0.0, 60.0)
    stereo_tolerance_px: float = param("left/right fx, fy, cx, cy agreement [px]", 0.0, 100.0)
    min_baseline_m: float = param("smallest plausible baseline [m]", 0.0, 1.0)
    max_baseline_m: float = param("largest plausible baseline [m]", 0.0, 1.0)
    registration_file: str = param("registration JSON (none = not used)")
    registration_format: str = param("detect, opencv, dvrk or suj")
    registration_ecm_local_cp: tuple[float, ...] = param(
        "suj entry: the ECM's local/measured_cp at registration, 16 numbers row-major [m] (0: none)"
    )
    require_registration: bool = param("a missing registration file is a problem")
    require_tool_type: bool = param("a console that publishes no tool_type is a problem")
    min_rcm_distance_m: float = param("smallest plausible RCM-to-camera distance [m]", 0.0, 10.0)
    max_rcm_distance_m: float = param("largest plausible RCM-to-camera distance [m]", 0.0, 10.0)

    def __post_init__(self) -> None:
        if self.transport not in ("raw", "compressed"):
            raise ConfigError(f"{NODE_NAME}.transport", self.transport, "raw or compressed")
        if self.image_qos not in ("reliable", "best_effort"):
            raise ConfigError(f"{NODE_NAME}.image_qos", self.image_qos, "reliable or best_effort")

    @classmethod
    def from_yaml(cls, name: str = "rig_check") -> RigCheckConfig:
        return from_mapping(cls, load_yaml(name, node=NODE_NAME), NODE_NAME)  # type: ignore[no-any-return]

    def arm_topic(self, name: str) -> str:
        return f"{self.arm_namespace.rstrip('/')}/{name}"

    def image_topic(self, eye: str) -> str:
        base = f"{self.rig.rstrip('/')}/{eye}/{self.image}"
        return base + "/compressed" if self.transport == "compressed" else base

    def info_topic(self, eye: str) -> str:
        return f"{self.rig.rstrip('/')}/{eye}/camera_info"

    def latched_topics(self) -> tuple[str, ...]:
        """The console's transient-local topics: one sample each, sent once a reader matches."""
        return self.arm_topic("operating_state"), self.arm_topic("tool_type")


@dataclass
class TopicRecord:
    """What was received on one topic.

    Attributes:
        receive_s: local clock at each receipt [s].
        stamp_s: header stamp of each message [s] (None for messages without a header).
        last: the last message's decoded fields (see the node), or None.
    """

    receive_s: list[float] = field(default_factory=list)
    stamp_s: list[float | None] = field(default_factory=list)
    last: Any = None

    def add(self, receive_s: float, stamp_s: float | None, last: Any) -> None:
        self.receive_s.append(receive_s)
        self.stamp_s.append(stamp_s)
        self.last = last

    @property
    def count(self) -> int:
        return len(self.receive_s)

    def rate_hz(self) -> float:
        """Mean receive rate over the messages received [Hz] (nan with fewer than 2)."""
        if self.count < 2 or self.receive_s[-1] <= self.receive_s[0]:
            return math.nan
        return (self.count - 1) / (self.receive_s[-1] - self.receive_s[0])


@dataclass(frozen=True)
class CheckLine:
    """One checklist item."""

    item: str
    ok: bool
    detail: str

    def __str__(self) -> str:
        return f"{'OK     ' if self.ok else 'PROBLEM'}  {self.item}: {self.detail}"


@dataclass
class RigObservation:
    """Everything the rclpy part received, by topic name."""

    topics: dict[str, TopicRecord] = field(default_factory=dict)

    def get(self, topic: str) -> TopicRecord:
        return self.topics.get(topic) or TopicRecord()

    def first_receive_s(self) -> float | None:
        """Local clock at the first message on any topic [s] (None before any)."""
        firsts = [rec.receive_s[0] for rec in self.topics.values() if rec.count]
        return min(firsts) if firsts else None


def listening_done(obs: RigObservation, cfg: RigCheckConfig, start_s: float, now_s: float) -> bool:
    """Whether the rclpy part has listened long enough (local clock, [s]).

    Discovery takes 0.1-3 s on a loaded host and each topic matches on its own, so the window
    starts at the first message received, and listening goes on until every latched topic
    (:meth:`RigCheckConfig.latched_topics`) has delivered its one sample; never beyond
    ``listen_s + discovery_timeout_s`` after ``start_s``.
    """
    if now_s - start_s >= cfg.listen_s + cfg.discovery_timeout_s:
        return True
    first = obs.first_receive_s()
    if first is None or now_s - first < cfg.listen_s:
        return False
    return all(obs.get(topic).count for topic in cfg.latched_topics())


def _rate_line(item: str, rec: TopicRecord, expected_hz: float, cfg: RigCheckConfig) -> CheckLine:
    if rec.count == 0:
        return CheckLine(item, False, "no message while listening (not published?)")
    rate = rec.rate_hz()
    lo, hi = cfg.min_rate_fraction * expected_hz, cfg.max_rate_fraction * expected_hz
    text = f"{rec.count} messages, {rate:.1f} Hz (expected {expected_hz:g} Hz)"
    if not math.isfinite(rate) or not lo <= rate <= hi:
        return CheckLine(item, False, f"{text}, outside [{lo:.1f}, {hi:.1f}] Hz")
    return CheckLine(item, True, text)


def check_joint_names(names: list[str] | None, kin: PsmKinematics) -> CheckLine:
    """The last measured_js names against the model (``disc_*``: the tool is not engaged)."""
    item = "joint names"
    if names is None:
        return CheckLine(item, False, "no measured_js received")
    if any(n.startswith(DISC_PREFIX) for n in names):
        return CheckLine(
            item, False,
            f"tool not engaged (disc_* joint names): {names}; insert the tool and let the console "
            "engage it",
        )  # fmt: skip
    try:
        kin.order_from_names(names)
    except JointNameError as err:
        return CheckLine(item, False, str(err))
    return CheckLine(item, True, f"{len(names)} joints {list(names)}")


def check_operating_state(state: dict[str, Any] | None) -> CheckLine:
    """ENABLED, homed and not busy (crtk_msgs/OperatingState as a dict)."""
    item = "operating state"
    if state is None:
        return CheckLine(
            item, False, "no operating_state received (console not running, or dVRK < 2.3?)"
        )
    s, homed, busy = state["state"], bool(state["is_homed"]), bool(state["is_busy"])
    text = f"{s}, homed {homed}, busy {busy}"
    if s != "ENABLED":
        hint = {
            "DISABLED": "power and enable the arm (state_command enable), then home",
            "PAUSED": "resume (state_command resume)",
            "FAULT": "see the console's error; disable, then enable and home",
        }.get(s, "unknown state")
        return CheckLine(item, False, f"{text}: {hint}")
    if not homed:
        return CheckLine(item, False, f"{text}: home the arm (state_command home)")
    if busy:
        return CheckLine(item, False, f"{text}: the console is busy (homing or engaging the tool)")
    return CheckLine(item, True, text)


def check_tool_type(console_name: str | None, cfg: RigCheckConfig) -> CheckLine:
    item = "tool type"
    if console_name is None:
        return CheckLine(
            item, not cfg.require_tool_type,
            f"no tool_type received; configured tool {cfg.tool!r} not checked",
        )  # fmt: skip
    try:
        check_tool(console_name, cfg.tool)
    except RcmError as err:
        return CheckLine(item, False, str(err))
    return CheckLine(item, True, f"console {console_name!r} = configured {cfg.tool!r}")


def check_stereo(infos: dict[str, CameraInfoData | None], cfg: RigCheckConfig) -> CheckLine:
    item = "stereo camera model"
    missing = [e for e in EYES if infos.get(e) is None]
    if missing:
        return CheckLine(item, False, f"no usable camera_info from {missing}")
    checks = StereoChecks(cfg.stereo_tolerance_px, cfg.min_baseline_m, cfg.max_baseline_m)
    left, right = infos["left"], infos["right"]
    assert left is not None and right is not None
    try:
        cam = stereo_model(left, right, checks)
    except InputError as err:
        return CheckLine(item, False, str(err))
    return CheckLine(item, True, describe(cam))


def check_skew(left: TopicRecord, right: TopicRecord, cfg: RigCheckConfig) -> CheckLine:
    """Median |right - left| over each left stamp's nearest right stamp.

    Without the image content a skew beyond half a frame period cannot be told from a smaller
    one of the other sign (it aliases), so the limit should stay well below half a frame.
    """
    item = "left/right stamp skew"
    ls = np.array([s for s in left.stamp_s if s is not None])
    rs = np.array([s for s in right.stamp_s if s is not None])
    if ls.size == 0 or rs.size == 0:
        return CheckLine(item, False, "needs images from both cameras")
    skew = np.array([rs[np.argmin(np.abs(rs - t))] - t for t in ls])
    med = float(np.median(np.abs(skew)))
    text = (
        f"median {med * 1e3:.1f} ms, max {np.abs(skew).max() * 1e3:.1f} ms over {ls.size} images"
    )
    if med > cfg.max_stereo_skew_s:
        return CheckLine(item, False, f"{text} > {cfg.max_stereo_skew_s * 1e3:g} ms")
    return CheckLine(item, True, text)


def check_registration(cfg: RigCheckConfig) -> CheckLine:
    item = "registration"
    if cfg.registration_file == NO_REGISTRATION:
        return CheckLine(
            item, not cfg.require_registration,
            "none configured (the tracker uses camera_config's hand-eye)",
        )  # fmt: skip
    base = RegistrationChecks.from_yaml()
    checks = RegistrationChecks(
        base.rotation_tolerance, cfg.min_rcm_distance_m, cfg.max_rcm_distance_m
    )
    try:
        reg = load_registration_params(
            cfg.registration_file,
            cfg.registration_format,
            cfg.registration_ecm_local_cp,
            checks=checks,
        )
    except RcmError as err:
        return CheckLine(item, False, str(err))
    return CheckLine(item, True, reg.summary())


def check_stamp_ages(obs: RigObservation, topics: list[str], cfg: RigCheckConfig) -> CheckLine:
    """Worst |receipt - stamp| over the topics' messages (zero stamps are invalid data)."""
    item = "stamp age vs local clock"
    worst: tuple[float, str] | None = None
    for topic in topics:
        rec = obs.get(topic)
        for rx, st in zip(rec.receive_s, rec.stamp_s, strict=True):
            if st is None:
                continue
            if st == 0.0:
                return CheckLine(item, False, f"{topic}: zero stamp (invalid data)")
            age = rx - st
            if worst is None or abs(age) > abs(worst[0]):
                worst = (age, topic)
    if worst is None:
        return CheckLine(item, False, "no stamped message received")
    age, topic = worst
    text = f"worst {age * 1e3:+.1f} ms ({topic})"
    if abs(age) > cfg.max_stamp_age_s:
        why = (
            "stamp in the future: clocks not synchronised"
            if age < 0
            else "old data or clock offset"
        )
        return CheckLine(item, False, f"{text}, |age| > {cfg.max_stamp_age_s:g} s: {why}")
    return CheckLine(item, True, text)


def run_checks(obs: RigObservation, cfg: RigCheckConfig, kin: PsmKinematics) -> list[CheckLine]:
    """The checklist, in order."""
    lines = []
    arm = [cfg.arm_topic(t) for t in cfg.arm_topics]
    for topic in arm:
        lines.append(_rate_line(topic, obs.get(topic), cfg.arm_rate_hz, cfg))
    js = obs.get(cfg.arm_topic("measured_js")).last
    lines.append(check_joint_names(None if js is None else list(js["name"]), kin))
    lines.append(check_operating_state(obs.get(cfg.arm_topic("operating_state")).last))
    tool = obs.get(cfg.arm_topic("tool_type")).last
    lines.append(check_tool_type(None if tool is None else str(tool["data"]), cfg))
    infos: dict[str, CameraInfoData | None] = {}
    for eye in EYES:
        img = obs.get(cfg.image_topic(eye))
        lines.append(_rate_line(cfg.image_topic(eye), img, cfg.camera_rate_hz, cfg))
        rec = obs.get(cfg.info_topic(eye))
        line = _rate_line(cfg.info_topic(eye), rec, cfg.camera_rate_hz, cfg)
        infos[eye] = None
        if rec.last is not None:
            try:
                ci = CameraInfoData.from_fields(eye, **rec.last)
                infos[eye] = ci
                size = img.last.get("size") if isinstance(img.last, dict) else None
                if size is not None and tuple(size) != (ci.width, ci.height):
                    line = CheckLine(
                        line.item, False,
                        f"camera_info {ci.width}x{ci.height} != image {size[0]}x{size[1]}",
                    )  # fmt: skip
                elif line.ok:
                    line = CheckLine(
                        line.item, True,
                        f"{line.detail}; {ci.width}x{ci.height}, P fx {ci.P[0, 0]:.1f} "
                        f"P[0,3] {ci.P[0, 3]:.3f}, "
                        f"{'raw K/D differ from P' if ci.distorted else 'K = P, D = 0'}",
                    )  # fmt: skip
            except InputError as err:
                line = CheckLine(line.item, False, str(err))
        lines.append(line)
    lines.append(check_stereo(infos, cfg))
    lines.append(
        check_skew(obs.get(cfg.image_topic("left")), obs.get(cfg.image_topic("right")), cfg)
    )
    lines.append(check_registration(cfg))
    stamped = [*arm, cfg.image_topic("left"), cfg.image_topic("right")]
    lines.append(check_stamp_ages(obs, stamped, cfg))
    return lines


def report(lines: list[CheckLine]) -> tuple[str, int]:
    """The printed checklist and the exit code (0: all OK, 1: any problem)."""
    problems = sum(not line.ok for line in lines)
    text = "\n".join(str(line) for line in lines)
    summary = "all checks passed" if problems == 0 else f"{problems} problem(s)"
    return f"{text}\n{summary}", int(problems > 0)
