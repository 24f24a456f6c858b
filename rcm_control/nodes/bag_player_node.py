"""rcm_bag_player and the ``rcm-replay`` command.

``rcm-replay BAG --rate R`` (online) republishes the bag's topics paced at ``R`` times real time,
with ``/clock`` (rosgraph_msgs/Clock) carrying bag time, so nodes started with
``use_sim_time:=true`` run on the recorded time line. Messages go out as the recorded CDR bytes
(no re-serialization). Pacing runs on the steady clock; the schedule arithmetic is
:class:`rcm_control.bag.replay.PlaybackSchedule`.

``rcm-replay BAG`` (no ``--rate``) is the offline mode, deterministic and without DDS: the
tracker of ``config/tracker_node.yaml`` runs over the bag (:func:`rcm_control.bag.offline.track_bag`),
its outputs go to a new bag ``BAG_replay`` with a report against the ground truth and the
recorded tracker outputs; ``--controller`` also runs the controller node's supervised controller
open loop on the recorded goals (:mod:`rcm_control.bag.open_loop`). ``--check`` only decodes the
bag and prints counts and throughput.

Parameters: config/bag_player.yaml (``rcm_bag_player: ros__parameters:``); extra ``--ros-args``
after the command are passed on.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import rclpy
from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.utilities import remove_ros_args
from rosgraph_msgs.msg import Clock as ClockMsg

from rcm_control.bag.offline import (
    REPORT_FILE,
    ErrorStats,
    OfflineSettings,
    build_tracker,
    track_bag,
)
from rcm_control.bag.open_loop import build_open_loop
from rcm_control.bag.reader import BagMessage, BagReader
from rcm_control.bag.replay import PlaybackSchedule, ReplayWindow, iter_window, replay
from rcm_control.config import param
from rcm_control.exceptions import BagError, RcmError
from rcm_control.nodes.common import run
from rcm_control.nodes.params import declare_config, shipped_defaults
from rcm_control.nodes.recorder_node import msg_class

NODE_NAME = "rcm_bag_player"
_NS_PER_S = 1_000_000_000
#: Wall time given to reliable publishers to deliver their last messages before shutdown [s].
_ACK_TIMEOUT_S = 2.0


@dataclass(frozen=True)
class PlayerParams:
    """Parameters of the bag player (config/bag_player.yaml)."""

    bag: str = param("bag directory or .mcap file")
    rate: float = param("playback speed, multiple of real time", 1e-3, 1e3)
    all_topics: bool = param("republish every topic of the bag")
    topics: tuple[str, ...] = param("topics to republish when all_topics is false")
    start_offset_s: float = param("skip this much bag time [s]", 0.0, 1e9)
    duration_s: float = param("play this much bag time [s]; 0 = to the end", 0.0, 1e9)
    loop: bool = param("restart when done")
    clock_rate_hz: float = param("/clock publishing rate [Hz]; 0 = none", 0.0, 1e4)
    clock_topic: str = param("clock topic")
    tick_period_s: float = param("pacing timer period [s]", 1e-4, 1.0)
    qos_depth: int = param("publisher KEEP_LAST depth [messages]", 1, 100000)
    wait_for_subscribers_s: float = param(
        "wait this long for subscribers on every topic [s]", 0, 600
    )
    exit_when_done: bool = param("shut down after the last message (unless loop)")
    strict: bool = param("refuse truncated or damaged bags")


class BagPlayerNode(Node):
    """Republishes a bag's messages at ``rate`` with ``/clock``."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(NODE_NAME, **kwargs)
        p = self.params = declare_config(
            self, PlayerParams, shipped_defaults("bag_player", NODE_NAME)
        )
        self.window = ReplayWindow(p.start_offset_s, p.duration_s)
        self.reader = BagReader(p.bag, strict=p.strict).open()
        available = self.reader.topics
        names = list(available) if p.all_topics else list(p.topics)
        missing = [t for t in names if t not in available]
        if missing and p.strict:
            self.reader.close()
            raise BagError(p.bag, f"missing topics {missing}; bag has {sorted(available)}")
        qos = QoSProfile(depth=p.qos_depth, reliability=ReliabilityPolicy.RELIABLE)
        self.pubs: dict[str, Any] = {}
        for topic in (t for t in names if t in available):
            try:
                cls = msg_class(available[topic].msgtype)
            except (ImportError, AttributeError, ValueError):
                self.get_logger().error(f"not playing {topic}: no {available[topic].msgtype}")
                continue
            self.pubs[topic] = self.create_publisher(cls, topic, qos)
        self.clock_pub = (
            self.create_publisher(ClockMsg, p.clock_topic, 10) if p.clock_rate_hz > 0 else None
        )
        self.steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.created_ns = self.steady.now().nanoseconds
        self.counts: dict[str, int] = dict.fromkeys(self.pubs, 0)
        self.loops = 0
        self.done = False
        self._schedule: PlaybackSchedule | None = None
        self._it: Any = None
        self._pending: BagMessage | None = None
        self.create_timer(p.tick_period_s, self._tick, clock=self.steady)
        if self.clock_pub is not None:
            self.create_timer(1.0 / p.clock_rate_hz, self._publish_clock, clock=self.steady)
        self.get_logger().info(
            f"playing {len(self.pubs)} topics of {p.bag} at rate {p.rate} "
            f"({self.reader.message_count} messages)"
        )

    def _subscribers_ready(self, now_ns: int) -> bool:
        wait_ns = self.params.wait_for_subscribers_s * _NS_PER_S
        if now_ns - self.created_ns >= wait_ns:
            return True
        return all(pub.get_subscription_count() > 0 for pub in self.pubs.values())

    def _start(self, now_ns: int) -> None:
        start_ns, _ = self.window.bounds_ns(self.reader.start_ns)
        self._it = iter_window(self.reader, list(self.pubs), self.window, decode=False)
        self._pending = next(self._it, None)
        self._schedule = PlaybackSchedule(start_ns, now_ns, self.params.rate)

    def _tick(self) -> None:
        if self.done:
            return
        now = self.steady.now().nanoseconds
        if self._schedule is None:
            if not self._subscribers_ready(now):
                return
            self._start(now)
        sched = self._schedule
        if sched is None:
            return
        while self._pending is not None and sched.due_wall_ns(self._pending.t_ns) <= now:
            m = self._pending
            self.pubs[m.topic].publish(bytes(m.msg))
            self.counts[m.topic] += 1
            self._pending = next(self._it, None)
        if self._pending is None:
            self._finish(now)

    def _finish(self, now_ns: int) -> None:
        if self.params.loop:
            self.loops += 1
            self._start(now_ns)
            return
        self.done = True
        total = sum(self.counts.values())
        self.get_logger().info(f"done: {total} messages republished")
        if self.params.exit_when_done:
            for pub in self.pubs.values():
                pub.wait_for_all_acked(Duration(seconds=_ACK_TIMEOUT_S))
            rclpy.try_shutdown(context=self.context)

    def _publish_clock(self) -> None:
        if self._schedule is None:
            t_ns, _ = self.window.bounds_ns(self.reader.start_ns)
        else:
            t_ns = self._schedule.bag_time_ns(self.steady.now().nanoseconds)
        msg = ClockMsg()
        msg.clock.sec, msg.clock.nanosec = divmod(t_ns, _NS_PER_S)
        self.clock_pub.publish(msg)  # type: ignore[union-attr]

    def close(self) -> None:
        """Close the bag (called by the node runner on shutdown)."""
        self.reader.close()


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="rcm-replay",
        description="Replay a bag offline (deterministic, no DDS) or online with --rate and /clock.",
    )
    ap.add_argument("bag", help="bag directory or .mcap file")
    ap.add_argument(
        "--rate", type=float, help="online mode: republish at this multiple of real time"
    )
    ap.add_argument("--topics", nargs="+", help="topics to replay (default: all)")
    ap.add_argument("--start", type=float, help="skip this much bag time [s]")
    ap.add_argument("--duration", type=float, help="replay this much bag time [s]")
    ap.add_argument("--loop", action="store_true", help="online: loop forever")
    ap.add_argument("--lenient", action="store_true", help="read truncated/damaged bags")
    ap.add_argument("--check", action="store_true", help="offline: decode only, no tracker")
    ap.add_argument("--output", help="offline: output bag (default BAG_replay)")
    ap.add_argument(
        "--tracker-config", default="tracker_node", help="offline: tracker node config file"
    )
    ap.add_argument(
        "--controller", action="store_true", help="offline: also run the controller, open loop"
    )
    ap.add_argument(
        "--controller-config",
        default="controller_node",
        help="offline: controller node config file",
    )
    return ap


def check(args: argparse.Namespace) -> int:
    """Offline pass without the tracker: decode every selected message, print counts and speed."""
    window = ReplayWindow.from_yaml()
    if args.start is not None or args.duration is not None:
        window = ReplayWindow(args.start or 0.0, args.duration or 0.0)
    handlers = dict.fromkeys(args.topics, lambda m: None) if args.topics else {}
    t0 = time.perf_counter()
    try:
        stats = replay(
            args.bag,
            handlers,
            default=None if args.topics else (lambda m: None),
            window=window,
            strict=not args.lenient,
        )
    except RcmError as err:
        print(f"rcm-replay: {err}", file=sys.stderr)
        return 1
    wall = time.perf_counter() - t0
    for topic, n in sorted(stats.counts.items()):
        print(f"{topic:45s} {n:8d}")
    speed = stats.duration_s / wall if wall > 0 else float("inf")
    print(f"{stats.messages} messages, {stats.duration_s:.3f} s of bag time in {wall:.3f} s")
    print(f"({stats.messages / wall:.0f} msg/s, {speed:.1f}x real time)")
    for p in stats.problems:
        print(f"problem: {p}", file=sys.stderr)
    return 0


def _print_errors(label: str, e: ErrorStats | None) -> None:
    if e is None:
        print(f"{label}: no reference in the bag")
        return
    print(
        f"{label} ({e.matched} poses): position mean {e.position_mean_m * 1e3:.2f} mm, "
        f"median {e.position_median_m * 1e3:.2f} mm, p95 {e.position_p95_m * 1e3:.2f} mm; "
        f"rotation mean {math.degrees(e.rotation_mean_rad):.2f} deg, "
        f"p95 {math.degrees(e.rotation_p95_rad):.2f} deg"
    )


def track(args: argparse.Namespace) -> int:
    """Offline tracking: run the tracker over the bag, write the output bag and the report."""
    out = Path(args.output) if args.output else Path(str(Path(args.bag)).rstrip("/") + "_replay")
    t0 = time.perf_counter()
    try:
        kin, tracker, frame = build_tracker(args.tracker_config)
        settings = OfflineSettings.from_config(args.tracker_config)
        ctl = build_open_loop(kin, args.controller_config) if args.controller else None
        rep = track_bag(
            args.bag, out, kin, tracker, settings, frame, strict=not args.lenient, controller=ctl
        )
    except RcmError as err:
        print(f"rcm-replay: {err}", file=sys.stderr)
        return 1
    wall = time.perf_counter() - t0
    span = (rep.last_ns - rep.first_ns) / 1e9
    print(f"{out}: {rep.tracked} tracked, {rep.lost} lost of {rep.frames} stereo pairs")
    print(f"skipped (no fresh measured_js): {rep.skipped_no_joint_state}, errors: {rep.errors}")
    _print_errors("vs ground truth", rep.vs_ground_truth)
    _print_errors("vs recorded tracker", rep.vs_recorded)
    if ctl is not None:
        status = ", ".join(f"{k} {v}" for k, v in sorted(rep.command_status.items()))
        print(f"open-loop commands: {rep.commands} ({status})")
        vs = rep.vs_recorded_commands
        if vs is not None:
            print(f"  vs recorded servo_jv ({vs.matched}): rms {vs.rms:.4g}, max {vs.max:.4g}")
    speed = span / wall if wall > 0 else float("inf")
    print(f"{span:.2f} s of bag time in {wall:.2f} s ({speed:.2f}x real time)")
    print(f"report: {out / REPORT_FILE}")
    return 0


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv if argv is None else argv)
    args = _parser().parse_args(remove_ros_args(argv)[1:])
    if args.rate is None:
        return check(args) if args.check else track(args)
    overrides = [
        Parameter("bag", Parameter.Type.STRING, args.bag),
        Parameter("rate", Parameter.Type.DOUBLE, float(args.rate)),
        Parameter("strict", Parameter.Type.BOOL, not args.lenient),
    ]
    if args.topics:
        overrides += [
            Parameter("all_topics", Parameter.Type.BOOL, False),
            Parameter("topics", Parameter.Type.STRING_ARRAY, list(args.topics)),
        ]
    if args.start is not None:
        overrides.append(Parameter("start_offset_s", Parameter.Type.DOUBLE, float(args.start)))
    if args.duration is not None:
        overrides.append(Parameter("duration_s", Parameter.Type.DOUBLE, float(args.duration)))
    if args.loop:
        overrides.append(Parameter("loop", Parameter.Type.BOOL, True))
    ros_args = argv[argv.index("--ros-args") :] if "--ros-args" in argv else []
    return run(BagPlayerNode, [argv[0], *ros_args], parameter_overrides=overrides)


def node_main(args: list[str] | None = None) -> int:
    """Entry point running only the player node with its parameters (``python -m``)."""
    return run(BagPlayerNode, args)


if __name__ == "__main__":
    raise SystemExit(node_main())
