"""The campaign's probe, as the soak and the closed-loop bench use it: a goal_reached flag left over
from the last goal, arriving after a new goal was sent, does not count as the new goal reached."""

from __future__ import annotations

import numpy as np
import pytest
from std_msgs.msg import Bool, String

from rcm_control.faults.campaign import NODES, Probe
from rcm_control.faults.catalog import load_campaign

pytestmark = pytest.mark.ros


@pytest.fixture
def probe(ros_context):
    cfg, _ = load_campaign(processes=frozenset(NODES))
    node = Probe(ros_context, cfg)
    yield node
    node.destroy_node()


def reached(probe, flag):
    probe._on_reached(Bool(data=flag))


def status(probe, text):
    probe._on_status(String(data=text))


def test_the_last_goals_flag_arriving_late_is_not_the_new_goal_reached(probe):
    status(probe, "goal_reached: ")
    reached(probe, True)
    n = len(probe.status_log)
    probe.send_goal(np.eye(4))
    reached(probe, True)  # published before the controller took the new goal
    assert probe.reached_since is not None  # a wait on reached_since alone would stop here
    assert not probe.reached_after(n)
    status(probe, "ok: ")  # the controller took the goal
    reached(probe, False)
    assert not probe.reached_after(n)
    status(probe, "goal_reached: ")
    reached(probe, True)
    assert probe.reached_after(n)


def test_a_goal_reached_without_any_other_status_since_the_goal_does_not_count(probe):
    n = len(probe.status_log)
    probe.send_goal(np.eye(4))
    status(probe, "goal_reached: ")
    reached(probe, True)
    assert not probe.reached_after(n)
