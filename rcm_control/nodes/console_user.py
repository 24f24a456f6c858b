"""The user's side of the dVRK console for the demo, the fault campaign and the soak.

A :class:`ConsoleUser` sends ``enable`` and ``home`` on the arm's ``state_command`` topic, as a
user at the console does, and follows the arm's ``operating_state``. :func:`spin_for` spins an
executor until a predicate holds.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

from crtk_msgs.msg import OperatingState, StringStamped
from rclpy.executors import Executor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile

#: The state in which the console takes servo commands: (state, is_homed, is_busy).
READY = ("ENABLED", True, False)


def spin_for(
    ex: Executor, predicate: Callable[[], bool] | None, timeout_s: float, step_s: float = 0.01
) -> bool:
    """Spin ``ex`` until ``predicate()`` holds or ``timeout_s`` [s] passes (wall clock).

    Without a predicate, spin for ``timeout_s`` and return False.
    """
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        ex.spin_once(timeout_sec=step_s)
        if predicate is not None and predicate():
            return True
    return predicate is not None and bool(predicate())


class ConsoleUser:
    """Enable + home through ``state_command``; the arm's state from ``operating_state``.

    Args:
        node: the node that owns the publisher and the subscription.
        state_command_topic: crtk_msgs/StringStamped commands to the console.
        operating_state_topic: crtk_msgs/OperatingState of the arm (latched).
        retry_s: re-send enable + home this long [s] after the last time while the arm is not
            ready (a restarted console starts DISABLED); ``math.inf`` sends them once.
    """

    def __init__(
        self,
        node: Node,
        state_command_topic: str,
        operating_state_topic: str,
        retry_s: float = math.inf,
    ) -> None:
        self.retry_s = retry_s
        self.arm_state: tuple[str, bool, bool] | None = None
        self._t_sent: float | None = None
        self._pub = node.create_publisher(StringStamped, state_command_topic, 10)
        latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
        node.create_subscription(OperatingState, operating_state_topic, self._on_state, latched)

    def _on_state(self, msg: OperatingState) -> None:
        self.arm_state = (msg.state, msg.is_homed, msg.is_busy)

    def forget(self) -> None:
        """Drop the arm's last state (its console restarted: it is unknown until it speaks)."""
        self.arm_state = None

    def ready(self) -> bool:
        """The arm is enabled, homed and not busy."""
        return self.arm_state == READY

    def enable_and_home(self) -> bool:
        """Send enable + home once the console listens (again after ``retry_s``); True when ready."""
        if self.ready():
            return True
        now = time.monotonic()
        due = self._t_sent is None or now - self._t_sent >= self.retry_s
        if due and self._pub.get_subscription_count() > 0:
            for cmd in ("enable", "home"):
                self._pub.publish(StringStamped(string=cmd))
            self._t_sent = now
        return False
