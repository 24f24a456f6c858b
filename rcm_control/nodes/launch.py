"""Starting nodes as separate processes (the wheels have no ros2 launch): env, start, SIGINT stop.

Every process started here runs with ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` and the given
``ROS_DOMAIN_ID``, so DDS traffic stays on loopback.
"""

from __future__ import annotations

import os
import random
import signal
import subprocess
import sys
import time
from collections.abc import Sequence
from pathlib import Path

#: Domain ids handed out by :func:`fresh_domain_id` (ROS docs: stay within 0-101 on Linux).
DOMAIN_ID_RANGE = (20, 80)


def fresh_domain_id() -> int:
    """A domain id for one run, from ``$ROS_DOMAIN_ID`` if set, else random in :data:`DOMAIN_ID_RANGE`."""
    if os.environ.get("ROS_DOMAIN_ID"):
        return int(os.environ["ROS_DOMAIN_ID"])
    return random.randint(*DOMAIN_ID_RANGE)


def use_loopback_discovery(domain_id: int) -> None:
    """Make this process's own DDS participants loopback-only, on ``domain_id``.

    For a script that calls ``rclpy.init`` itself besides the node processes it starts (those
    get :func:`ros_env`).
    """
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    os.environ["ROS_DOMAIN_ID"] = str(domain_id)


def ros_env(domain_id: int, extra: dict[str, str] | None = None) -> dict[str, str]:
    """A copy of the environment with loopback-only discovery and ``domain_id``."""
    env = dict(os.environ)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env["ROS_DOMAIN_ID"] = str(domain_id)
    env.setdefault("PYTHONUNBUFFERED", "1")
    env.update(extra or {})
    return env


class NodeProcess:
    """One node in its own Python process: ``python -m <module> --ros-args ...``."""

    def __init__(
        self,
        module: str,
        domain_id: int,
        ros_args: Sequence[str] = (),
        log_path: Path | None = None,
        name: str | None = None,
    ) -> None:
        self.module, self.name = module, name or module.rsplit(".", 1)[-1]
        self.cmd = [sys.executable, "-m", module, "--ros-args", *ros_args]
        self.env = ros_env(domain_id)
        self.log_path = log_path
        self.proc: subprocess.Popen[bytes] | None = None

    def start(self) -> NodeProcess:
        out = open(self.log_path, "wb") if self.log_path else subprocess.DEVNULL
        self.proc = subprocess.Popen(self.cmd, env=self.env, stdout=out, stderr=subprocess.STDOUT)
        return self

    @property
    def pid(self) -> int:
        return -1 if self.proc is None else self.proc.pid

    def running(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def stop(self, timeout_s: float = 5.0) -> int | None:
        """SIGINT, wait ``timeout_s``, then SIGKILL; returns the exit code."""
        if self.proc is None:
            return None
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(timeout_s)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout_s)
        return self.proc.returncode


def wait_until(predicate, timeout_s: float, poll_s: float = 0.05) -> bool:
    """Poll ``predicate()`` until true or ``timeout_s`` passes (wall clock; for process orchestration)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(poll_s)
    return bool(predicate())
