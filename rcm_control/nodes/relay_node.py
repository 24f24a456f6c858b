"""rcm_relay: a transport fault on one topic between two processes (core: relay).

Subscribes ``topic_in`` and republishes on ``topic_out`` what :class:`rcm_control.relay.Relay`
releases: delayed, dropped, duplicated, reordered, re-stamped or frozen while the fault is active
(``control_topic``), unchanged otherwise.

Control messages (std_msgs/String): an empty string clears the fault; otherwise a JSON mapping of
:class:`~rcm_control.relay.RelayConfig` settings (``{"mode": "stop"}``, ``{"delay_s": 0.05}``) starts
it, the unnamed settings taken from the node's parameters. A malformed message is logged naming
the bad value and changes nothing. The fault campaign remaps a publisher's
topic to ``topic_in`` and lets the relay publish the name the subscribers use.
"""

from __future__ import annotations

import copy
import dataclasses
import importlib
import json
from dataclasses import dataclass
from typing import Any

import numpy as np
from builtin_interfaces.msg import Time
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Image, JointState
from std_msgs.msg import String

from rcm_control.config import param
from rcm_control.exceptions import ConfigError
from rcm_control.faults.corrupt import Corruption, corrupt_image, corrupt_joints
from rcm_control.nodes.common import now_s, run
from rcm_control.nodes.params import declare_config, shipped_defaults
from rcm_control.relay import Relay, RelayConfig, RelayCounts, relay_config

NODE_NAME = "rcm_relay"
_NS_PER_S = 1_000_000_000


@dataclass(frozen=True)
class RelayNodeParams:
    """Topics, type and QoS of the relay node."""

    topic_in: str = param("in: the publisher's topic")
    topic_out: str = param("out: the subscribers' topic")
    message_type: str = param("<package>/msg/<Type>")
    qos_depth: int = param("history depth of both sides [messages]", 1, 1000)
    best_effort: bool = param("best-effort QoS on both sides (else reliable)")
    control_topic: str = param("in: std_msgs/String, JSON fault settings, empty: off")
    active_at_start: bool = param("fault active before any message on active_topic")
    release_resolution_s: float = param("shortest wait of the release timer [s]", 1e-4, 1.0)


def message_class(name: str) -> type:
    """The Python class of ``<package>/msg/<Type>``.

    Raises:
        ConfigError: malformed name or no such message.
    """
    parts = name.split("/")
    if len(parts) != 3 or parts[1] != "msg" or not all(parts):
        raise ConfigError("message_type", name, "must be <package>/msg/<Type>")
    try:
        return getattr(importlib.import_module(f"{parts[0]}.msg"), parts[2])
    except (ImportError, AttributeError) as err:
        raise ConfigError("message_type", name, f"no such message type ({err})") from err


def shifted(stamp: Time, offset_s: float) -> Time:
    """``stamp`` + ``offset_s`` [s], clamped at zero."""
    ns = max(0, stamp.sec * _NS_PER_S + stamp.nanosec + round(offset_s * _NS_PER_S))
    return Time(sec=ns // _NS_PER_S, nanosec=ns % _NS_PER_S)


class RelayNode(Node):
    """One topic through :class:`Relay`."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(NODE_NAME, **kwargs)
        defaults = shipped_defaults("relay", NODE_NAME)
        p = self.p = declare_config(self, RelayNodeParams, defaults)
        self.base_cfg = declare_config(self, RelayConfig, defaults)
        self.relay: Relay[Any] = Relay(self.base_cfg)
        self.relay.set_active(p.active_at_start)
        msg_type = message_class(p.message_type)
        reliability = (
            ReliabilityPolicy.BEST_EFFORT if p.best_effort else ReliabilityPolicy.RELIABLE
        )
        qos = QoSProfile(depth=p.qos_depth, reliability=reliability)
        self.pub = self.create_publisher(msg_type, p.topic_out, qos)
        self.create_subscription(msg_type, p.topic_in, self._on_msg, qos)
        self.create_subscription(String, p.control_topic, self._on_control, 10)
        # armed only while something is queued, for the next release time: an idle relay costs
        # no CPU, a delayed topic one callback per due message
        self.timer = self.create_timer(p.release_resolution_s, self._release)
        self.timer.cancel()

    def _on_msg(self, msg: Any) -> None:
        self.relay.receive(msg, now_s(self))
        self._release()

    def _on_control(self, msg: String) -> None:
        if not msg.data.strip():
            self.relay.set_active(False)
            self.get_logger().info(f"fault off on {self.p.topic_out}")
            return
        try:
            overrides = json.loads(msg.data)
            if not isinstance(overrides, dict):
                raise ConfigError("relay control", msg.data, "must be a JSON mapping")
            cfg = relay_config(overrides, self.base_cfg)
        except (ValueError, ConfigError) as err:  # json.JSONDecodeError is a ValueError
            self.get_logger().error(f"ignored control message {msg.data!r}: {err}")
            return
        self.relay.set_active(True, cfg)
        self.get_logger().info(f"fault on on {self.p.topic_out}: {cfg}")

    def _release(self) -> None:
        corruption = self.relay.corruption()
        for r in self.relay.due(now_s(self)):
            msg = r.payload if corruption is Corruption.NONE else self._corrupted(r.payload)
            header = getattr(msg, "header", None)
            if header is not None and (r.frozen or r.stamp_offset_s):
                header.stamp = shifted(r.stamp_from.header.stamp, r.stamp_offset_s)
            self.pub.publish(msg)
        self._arm_timer()

    def _arm_timer(self) -> None:
        t_next = self.relay.next_due()
        if t_next is None:
            self.timer.cancel()
            return
        wait = max(t_next - now_s(self), self.p.release_resolution_s)
        self.timer.timer_period_ns = int(wait * _NS_PER_S)
        self.timer.reset()

    def _corrupted(self, msg: Any) -> Any:
        """A corrupted copy of an Image or JointState (other types pass unchanged)."""
        cfg = self.relay.cfg
        kind = cfg.corruption
        out = copy.deepcopy(msg)
        if isinstance(msg, Image) and kind.for_images:
            pixels = np.frombuffer(bytes(msg.data), dtype=np.uint8)
            shape = (msg.height, msg.width, -1)
            out.data = corrupt_image(pixels.reshape(shape), kind, cfg.corrupt_size).tobytes()
        elif isinstance(msg, JointState) and not kind.for_images:
            names, q = corrupt_joints(
                list(msg.name), np.array(msg.position), kind, cfg.corrupt_index, cfg.corrupt_size
            )
            out.name, out.position = names, q.tolist()
            if kind is Corruption.SHORT:
                out.velocity, out.effort = list(msg.velocity)[:-1], list(msg.effort)[:-1]
        return out

    def counts(self) -> RelayCounts:
        return dataclasses.replace(self.relay.counts)


def main(args: list[str] | None = None) -> int:
    return run(RelayNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
