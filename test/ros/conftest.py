"""ROS test fixtures: a fresh rclpy Context per test module on this run's loopback-only domain.

Both discovery variables are set here, at import, before rclpy is imported and before any test
starts a process: the rclpy Contexts of this process and every child (they inherit the
environment, and :func:`rcm_control.nodes.launch.ros_env` sets both again) stay on loopback and
on one domain. Every test collected under test/ros carries the ``ros`` marker.
"""

import os
import time
from pathlib import Path

import pytest

from rcm_control.nodes.launch import fresh_domain_id

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ["ROS_DOMAIN_ID"] = str(fresh_domain_id())  # $ROS_DOMAIN_ID if set, else a random one

# a missing rclpy is a collection error here, not a skipped directory
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor

_HERE = Path(__file__).resolve().parent


def pytest_collection_modifyitems(config, items):
    for item in items:
        if _HERE in Path(item.fspath).resolve().parents:
            item.add_marker(pytest.mark.ros)


@pytest.fixture(scope="module")
def domain_id():
    return int(os.environ["ROS_DOMAIN_ID"])


@pytest.fixture(scope="module")
def ros_context(domain_id):
    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain_id)
    yield ctx
    rclpy.try_shutdown(context=ctx)


@pytest.fixture
def executor(ros_context):
    ex = SingleThreadedExecutor(context=ros_context)
    yield ex
    for node in list(ex.get_nodes()):
        ex.remove_node(node)
        node.destroy_node()
    ex.shutdown()


@pytest.fixture
def spin_until():
    """``spin_until(executor, predicate, timeout_s)``: spin until the predicate holds or time is up."""
    return _spin_until


def _spin_until(executor, predicate, timeout_s=10.0):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        executor.spin_once(timeout_sec=0.02)
    return bool(predicate())
