"""Pieces every node shares: the Jazzy main(), kinematics parameters, error reporting."""

from __future__ import annotations

import signal
import sys
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import rclpy
from rclpy._rclpy_pybind11 import RCLError
from rclpy.exceptions import InvalidParameterValueException, ParameterException
from rclpy.executors import (
    ExternalShutdownException,
    MultiThreadedExecutor,
    SingleThreadedExecutor,
)
from rclpy.node import Node

from rcm_control.config import param
from rcm_control.exceptions import RcmError
from rcm_control.kinematics import PsmKinematics

#: Exit code of a node whose parameters are invalid.
EXIT_BAD_CONFIG = 2
#: Seconds between two identical error logs of a callback that keeps receiving bad messages.
LOG_THROTTLE_S = 1.0


@dataclass(frozen=True)
class KinematicsParams:
    """Which arm and tool YAML files (config/arm, config/tool) build the kinematic model."""

    arm: str = param("arm file in config/arm (e.g. psm_classic)")
    tool: str = param("tool file in config/tool (e.g. lnd_400006)")

    def build(self) -> PsmKinematics:
        return PsmKinematics.from_config(self.arm, self.tool)


def report_dropped(node: Node, what: str, err: Exception) -> None:
    """Log a dropped message once per :data:`LOG_THROTTLE_S` per input."""
    node.get_logger().error(f"dropped {what}: {err}", throttle_duration_sec=LOG_THROTTLE_S)


def now_s(node: Node) -> float:
    """The node clock (sim time when use_sim_time is set) in seconds."""
    return node.get_clock().now().nanoseconds * 1e-9


def _ignore_signal(signum: int, frame: object) -> None:
    """Python-level SIGINT/SIGTERM handler: nothing to do, rclpy's handler stops the executor."""


def run(
    factory: Callable[..., Node], args: list[str] | None = None, threads: int = 1, **kwargs: Any
) -> int:
    """Create the node and spin it until SIGINT/SIGTERM; invalid parameters exit with code 2.

    ``threads > 1`` spins a MultiThreadedExecutor, for nodes whose callback groups must not block
    each other (the mock PSM's physics and camera).
    """
    # rclpy's own handler shuts the context down and the executor stops *between* callbacks. The
    # Python handler it chains to must not raise KeyboardInterrupt, which could land in the middle
    # of a callback (e.g. between writing a message to a bag and counting it).
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, _ignore_signal)
    rclpy.init(args=args)
    node: Node | None = None
    try:
        try:
            node = factory(**kwargs)
        except (RcmError, InvalidParameterValueException, ParameterException) as err:
            print(
                f"[{getattr(factory, '__name__', 'node')}] invalid configuration: {err}",
                file=sys.stderr,
            )
            return EXIT_BAD_CONFIG
        executor = (
            SingleThreadedExecutor()
            if threads <= 1
            else MultiThreadedExecutor(num_threads=threads)
        )
        executor.add_node(node)
        try:
            executor.spin()
        except (KeyboardInterrupt, ExternalShutdownException):
            pass
        except RCLError:
            if rclpy.ok():  # a real failure, not the context shut down by SIGINT mid-wait
                raise
        return 0
    finally:
        if node is not None:
            close = getattr(node, "close", None)
            if callable(close):
                close()
            node.destroy_node()
        rclpy.try_shutdown()
