"""Paced playback of a bag on ROS topics: the piece the bag player and the bag source share.

:class:`PlaybackNode` opens the bag, and once the subclass has made its publishers and called
:meth:`PlaybackNode.start_playback`:

- start: when every publisher named ready has a subscriber, or ``wait_for_subscribers_s`` has
  passed since the node was created;
- tick: every ``tick_period_s`` on the steady clock, each message whose due time
  (:class:`rcm_control.bag.replay.PlaybackSchedule`, ``rate`` times real time) has passed goes to
  the subclass's :meth:`PlaybackNode.serve`, in bag-time order;
- finish: after the last message of the window, start again (``loop``) or stop; with
  ``exit_when_done`` wait (at most :data:`ACK_TIMEOUT_S`) for the reliable publishers to deliver,
  then shut the context down;
- ``/clock`` (rosgraph_msgs/Clock) at ``clock_rate_hz`` with the bag time of the schedule;
- close: the bag, from the node runner on shutdown.
"""

from __future__ import annotations

from collections.abc import Collection, Mapping
from dataclasses import dataclass
from typing import Any

import rclpy
from builtin_interfaces.msg import Time
from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.publisher import Publisher
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock as ClockMsg

from rcm_control.bag.reader import BagMessage, BagReader
from rcm_control.bag.replay import PlaybackSchedule, ReplayWindow, iter_window
from rcm_control.config import param

NS_PER_S = 1_000_000_000
#: Wall time given to reliable publishers to deliver their last messages before shutdown [s].
ACK_TIMEOUT_S = 2.0


@dataclass(frozen=True)
class PlaybackParams:
    """Parameters every playback node has (its ``config/<node>.yaml``)."""

    bag: str = param("bag directory or .mcap file")
    rate: float = param("playback speed, multiple of real time", 1e-3, 1e3)
    start_offset_s: float = param("skip this much bag time [s]", 0.0, 1e9)
    duration_s: float = param("play this much bag time [s]; 0 = to the end", 0.0, 1e9)
    loop: bool = param("restart when done")
    clock_rate_hz: float = param("/clock publishing rate [Hz]; 0 = none", 0.0, 1e4)
    clock_topic: str = param("clock topic")
    tick_period_s: float = param("pacing timer period [s]", 1e-4, 1.0)
    qos_depth: int = param("publisher KEEP_LAST depth [messages]", 1, 100000)
    wait_for_subscribers_s: float = param(
        "wait this long for a subscriber on every ready topic [s]", 0.0, 600.0
    )
    exit_when_done: bool = param("shut down after the last message (unless loop)")
    strict: bool = param("refuse truncated or damaged bags")


def stamp_msg(t_ns: int) -> Time:
    """builtin_interfaces/Time of a time in nanoseconds."""
    sec, nanosec = divmod(int(t_ns), NS_PER_S)
    return Time(sec=sec, nanosec=nanosec)


class PlaybackNode(Node):
    """A node serving a window of a bag at ``rate`` times real time (see the module doc).

    Subclasses set :attr:`params` (a :class:`PlaybackParams`), call :meth:`open_bag`, make their
    publishers, call :meth:`start_playback` and implement :meth:`serve`.

    Attributes:
        counts: messages published per output topic.
        loops: completed passes when looping.
        done: the last message has been served (never with ``loop``).
        schedule: the current pass's schedule (None before the start).
        started_node_ns: node-clock time of the current pass's start [ns].
    """

    params: PlaybackParams
    reader: BagReader

    def open_bag(self, params: PlaybackParams) -> BagReader:
        """Open ``params.bag`` and set up the window and the clocks."""
        self.params = params
        self.window = ReplayWindow(params.start_offset_s, params.duration_s)
        self.steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.created_ns = self.steady.now().nanoseconds
        self.reader = BagReader(params.bag, strict=params.strict).open()
        return self.reader

    def reliable_qos(self) -> QoSProfile:
        """The QoS of every playback publisher: reliable, KEEP_LAST ``qos_depth``."""
        return QoSProfile(depth=self.params.qos_depth, reliability=ReliabilityPolicy.RELIABLE)

    def start_playback(
        self,
        pubs: Mapping[str, Publisher],
        bag_topics: Collection[str],
        ready: Collection[str] | None = None,
        clock: bool = True,
    ) -> None:
        """Arm the pacing (and ``/clock``) timers.

        Args:
            pubs: output topic -> publisher (counted in :attr:`counts`).
            bag_topics: bag topics to read.
            ready: output topics that need a subscriber before the start (None = all of pubs).
            clock: publish ``/clock`` (when ``clock_rate_hz`` > 0).
        """
        p = self.params
        self.pubs = dict(pubs)
        self.counts: dict[str, int] = dict.fromkeys(self.pubs, 0)
        self._bag_topics = list(bag_topics)
        self._ready = [self.pubs[t] for t in (self.pubs if ready is None else ready)]
        self.loops = 0
        self.done = False
        self.schedule: PlaybackSchedule | None = None
        self.started_node_ns = 0
        self._it: Any = None
        self._pending: BagMessage | None = None
        self.create_timer(p.tick_period_s, self._tick, clock=self.steady)
        self.clock_pub = None
        if clock and p.clock_rate_hz > 0:
            self.clock_pub = self.create_publisher(ClockMsg, p.clock_topic, 10)
            self.create_timer(1.0 / p.clock_rate_hz, self._publish_clock, clock=self.steady)

    def serve(self, m: BagMessage) -> None:
        """Publish one due message (raw CDR bytes in ``m.msg``)."""
        raise NotImplementedError

    def publish(self, topic: str, msg: Any) -> None:
        """Publish on an output topic and count it."""
        self.pubs[topic].publish(msg)
        self.counts[topic] += 1

    def _subscribers_ready(self, now_ns: int) -> bool:
        if now_ns - self.created_ns >= self.params.wait_for_subscribers_s * NS_PER_S:
            return True
        return all(pub.get_subscription_count() > 0 for pub in self._ready)

    def _start(self, now_ns: int) -> None:
        start_ns, _ = self.window.bounds_ns(self.reader.start_ns)
        self._it = iter_window(self.reader, self._bag_topics, self.window, decode=False)
        self._pending = next(self._it, None)
        self.schedule = PlaybackSchedule(start_ns, now_ns, self.params.rate)
        self.started_node_ns = self.get_clock().now().nanoseconds

    def _tick(self) -> None:
        if self.done:
            return
        now = self.steady.now().nanoseconds
        if self.schedule is None:
            if not self._subscribers_ready(now):
                return
            self._start(now)
        sched = self.schedule
        if sched is None:
            return
        while self._pending is not None and sched.due_wall_ns(self._pending.t_ns) <= now:
            self.serve(self._pending)
            self._pending = next(self._it, None)
        if self._pending is None:
            self._finish(now)

    def _finish(self, now_ns: int) -> None:
        if self.params.loop:
            self.loops += 1
            self._start(now_ns)
            return
        self.done = True
        self.get_logger().info(f"done: {sum(self.counts.values())} messages published")
        if self.params.exit_when_done:
            for pub in self.pubs.values():
                pub.wait_for_all_acked(Duration(seconds=ACK_TIMEOUT_S))
            rclpy.try_shutdown(context=self.context)

    def _publish_clock(self) -> None:
        if self.schedule is None:
            t_ns, _ = self.window.bounds_ns(self.reader.start_ns)
        else:
            t_ns = self.schedule.bag_time_ns(self.steady.now().nanoseconds)
        msg = ClockMsg()
        msg.clock = stamp_msg(t_ns)
        self.clock_pub.publish(msg)  # type: ignore[union-attr]

    def close(self) -> None:
        """Close the bag (called by the node runner on shutdown)."""
        self.reader.close()
