"""Fault scoring: reaction times and unsafe commands from recorded command streams."""

import numpy as np
import pytest

from rcm_control.faults.scoring import ReactionRule, latest_before, reaction_time, unsafe_commands
from rcm_control.safety import SafetyLimits

RULE = ReactionRule(zero_velocity=1e-9, silence_s=0.05)


def _stream(t_stop: float, zero_after: float | None, rate: float = 200.0, t_end: float = 2.0):
    t = np.arange(0.0, t_end, 1.0 / rate)
    t = t[(t < t_stop) | (t > t_stop + 0.5)]  # silence of 0.5 s from t_stop
    v = np.tile([0.1, 0.0, 0.0], (len(t), 1))
    if zero_after is not None:
        v[t >= zero_after] = 0.0
    return t, v


def test_first_zero_command_is_the_reaction() -> None:
    t, v = _stream(t_stop=10.0, zero_after=1.0)
    assert reaction_time(t, v, 0.9, 2.0, RULE) == pytest.approx(0.1, abs=1 / 200 + 1e-9)


def test_a_silence_is_a_withheld_command_dated_at_the_last_command() -> None:
    t, v = _stream(t_stop=1.2, zero_after=None)
    r = reaction_time(t, v, 1.0, 2.0, RULE)
    assert r == pytest.approx(0.2, abs=1 / 200 + 1e-9)


def test_no_command_after_the_fault_reacts_at_once() -> None:
    t, v = _stream(t_stop=0.0, zero_after=None, t_end=0.3)
    assert reaction_time(t[t < 0.0], v[t < 0.0], 0.1, 1.0, RULE) == 0.0


def test_a_stream_that_keeps_moving_never_reacts() -> None:
    t, v = _stream(t_stop=10.0, zero_after=None)
    assert reaction_time(t, v, 0.5, 2.0, RULE) is None


def test_unsafe_commands_are_non_finite_too_fast_or_outward_at_a_limit() -> None:
    limits = SafetyLimits(np.array([1.0, 1.0]), np.array([-1.0, -1.0]), np.array([1.0, 1.0]))
    qdot = np.array(
        [
            [0.5, 0.5],  # fine
            [np.nan, 0.0],  # non-finite
            [1.5, 0.0],  # too fast
            [0.5, 0.0],  # at the upper limit, moving out
            [-0.5, 0.0],  # at the upper limit, moving back in: fine
        ]
    )
    q = np.array([[0.0, 0.0], [0.0, 0.0], [0.0, 0.0], [1.0, 0.0], [1.0, 0.0]])
    assert unsafe_commands(qdot, q, limits).tolist() == [False, True, True, True, False]


def test_latest_before_picks_the_reading_each_command_saw() -> None:
    t_data = np.array([0.0, 1.0, 2.0])
    data = np.array([[0.0], [1.0], [2.0]])
    got = latest_before(np.array([-1.0, 0.5, 1.0, 5.0]), t_data, data)
    assert got[:, 0].tolist() == [0.0, 0.0, 1.0, 2.0]
