"""rcm_recorder: records topics into an MCAP ROS 2 bag from raw (CDR) subscriptions.

Topics come from the ``topics`` parameter (or every topic with ``all_topics``); their message
types come from the ROS graph (``get_topic_names_and_types``) unless given as ``/topic=pkg/msg/T``.
A timer re-scans the graph, so topics that appear later are picked up. Messages are stamped with
the node clock at reception (sim time with ``use_sim_time``), as ``ros2 bag record`` does, and
written through :class:`rcm_control.bag.writer.BagWriter` (splitting, 1 s crash safety).

Run: ``rcm_recorder --ros-args --params-file config/recorder.yaml -p bag_name:=run1``.
SIGINT/SIGTERM close the bag (footer and final metadata.yaml).
"""

from __future__ import annotations

import dataclasses
import importlib
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path
from typing import Any

from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    QoSProfile,
    ReliabilityPolicy,
)
from rosbags.interfaces import (
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)

from rcm_control.bag.messages import with_crtk_types
from rcm_control.bag.writer import BagWriter, BagWriterConfig, default_typestore, parse_topic_list
from rcm_control.config import param
from rcm_control.exceptions import BagError, ConfigError
from rcm_control.nodes.common import report_dropped, run
from rcm_control.nodes.params import declare_config, shipped_defaults

NODE_NAME = "rcm_recorder"
AUTO_NAME = "auto"
_RELIABILITIES = ("auto", "reliable", "best_effort")
_NS_PER_S = 1_000_000_000


@dataclass(frozen=True)
class RecorderParams:
    """Parameters of the recorder (config/recorder.yaml)."""

    output_dir: str = param("directory in which the bag directory is created")
    bag_name: str = param("bag directory name; 'auto' = rcm_<date-time>")
    topics: tuple[str, ...] = param("topics to record, '/topic' or '/topic=pkg/msg/Type'")
    all_topics: bool = param("record every topic seen in the graph")
    discovery_period_s: float = param("period of the graph scan [s]", 0.01, 60.0)
    qos_depth: int = param("KEEP_LAST depth of each subscription [messages]", 1, 100000)
    qos_reliability: str = param("reliable, best_effort or auto")
    max_file_size_mb: float = param("split size [MiB]; 0 = never", 0.0, 1.0e7)
    max_file_duration_s: float = param("split duration [s]; 0 = never", 0.0, 1.0e7)
    flush_period_s: float = param("flush period, bounds crash loss [s]", 0.01, 60.0)

    def __post_init__(self) -> None:
        if self.qos_reliability not in _RELIABILITIES:
            raise ConfigError("qos_reliability", self.qos_reliability, f"one of {_RELIABILITIES}")


def msg_class(msgtype: str) -> Any:
    """The rclpy message class of ``pkg/msg/Name`` (ImportError/AttributeError if absent)."""
    pkg, _, name = msgtype.split("/")
    return getattr(importlib.import_module(f"{pkg}.msg"), name)


def _qos_time(d: Duration) -> QosTime:
    ns = d.nanoseconds
    return QosTime(sec=ns // _NS_PER_S, nsec=ns % _NS_PER_S)


def to_bag_qos(q: QoSProfile) -> Qos:
    """Convert an rclpy QoS profile to a rosbags Qos (same enum values as rmw, stored in metadata.yaml)."""
    return Qos(
        history=QosHistory(int(q.history)),
        depth=int(q.depth),
        reliability=QosReliability(int(q.reliability)),
        durability=QosDurability(int(q.durability)),
        deadline=_qos_time(q.deadline),
        lifespan=_qos_time(q.lifespan),
        liveliness=QosLiveliness(int(q.liveliness)),
        liveliness_lease_duration=_qos_time(q.liveliness_lease_duration),
        avoid_ros_namespace_conventions=bool(q.avoid_ros_namespace_conventions),
    )


class RecorderNode(Node):
    """Subscribes (raw) to the selected topics and writes every message into a bag."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(NODE_NAME, **kwargs)
        self.params = declare_config(self, RecorderParams, shipped_defaults("recorder", NODE_NAME))
        p = self.params
        self.wanted = parse_topic_list(p.topics, f"{NODE_NAME}.topics")
        name = p.bag_name
        if name == AUTO_NAME:
            name = "rcm_" + datetime.now().strftime("%Y_%m_%d-%H_%M_%S")
        cfg = BagWriterConfig.from_params(dataclasses.asdict(p), NODE_NAME)
        self.bag = BagWriter(
            Path(p.output_dir) / name,
            cfg,
            custom_data={"recorder": NODE_NAME},
            typestore=with_crtk_types(default_typestore()),
        )
        self.counts: dict[str, int] = {}
        self._failed: set[str] = set()
        self._subs: dict[str, Any] = {}
        self._closed = False
        self.create_timer(p.discovery_period_s, self._discover)
        self.create_timer(p.flush_period_s, self._flush)
        self._discover()
        self.get_logger().info(f"recording into {self.bag.path}")

    @property
    def recorded_topics(self) -> list[str]:
        """Topics subscribed so far."""
        return sorted(self._subs)

    def _discover(self) -> None:
        graph = dict(self.get_topic_names_and_types())
        candidates = graph if self.params.all_topics else self.wanted
        for topic in candidates:
            if topic in self._subs or topic in self._failed:
                continue
            msgtype = self.wanted.get(topic) or (graph.get(topic) or [None])[0]
            if msgtype is not None:
                self._subscribe(topic, msgtype)

    def _subscribe(self, topic: str, msgtype: str) -> None:
        try:
            cls = msg_class(msgtype)
        except (ImportError, AttributeError, ValueError) as err:
            self._failed.add(topic)
            self.get_logger().error(f"not recording {topic}: no message type {msgtype} ({err})")
            return
        infos = self.get_publishers_info_by_topic(topic)
        offered = [to_bag_qos(i.qos_profile) for i in infos]
        try:
            self.bag.add_topic(topic, msgtype, offered_qos=offered)
        except BagError as err:
            self._failed.add(topic)
            self.get_logger().error(f"not recording {topic}: {err}")
            return
        mode = self.params.qos_reliability
        best_effort = mode == "best_effort" or (
            mode == "auto"
            and any(i.qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT for i in infos)
        )
        # latched topics (every publisher transient-local): subscribe so, to get their history
        latched = bool(infos) and all(
            i.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for i in infos
        )
        reliability = ReliabilityPolicy.BEST_EFFORT if best_effort else ReliabilityPolicy.RELIABLE
        durability = DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE
        qos = QoSProfile(
            history=HistoryPolicy.KEEP_LAST,
            depth=self.params.qos_depth,
            reliability=reliability,
            durability=durability,
        )
        self.counts[topic] = 0
        self._subs[topic] = self.create_subscription(
            cls, topic, lambda raw, t=topic: self._on_message(t, raw), qos, raw=True
        )
        self.get_logger().info(f"recording {topic} [{msgtype}]")

    def _on_message(self, topic: str, raw: bytes) -> None:
        if self._closed:
            return
        try:
            self.bag.write(topic, self.get_clock().now().nanoseconds, raw)
            self.counts[topic] += 1
        except BagError as err:
            report_dropped(self, topic, err)

    def _flush(self) -> None:
        if not self._closed:
            self.bag.flush()

    def close(self) -> None:
        """Close the bag (called by the node runner on shutdown; idempotent)."""
        if self._closed:
            return
        self._closed = True
        files = self.bag.close()
        total = sum(f.message_count for f in files)
        self.get_logger().info(f"closed {self.bag.path}: {total} messages in {len(files)} file(s)")


def main(args: list[str] | None = None) -> int:
    return run(RecorderNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
