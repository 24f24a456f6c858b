"""Offline replay core: deterministic order across split files, windows, handlers, pacing math."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from rcm_control.bag.reader import BagReader
from rcm_control.bag.replay import PlaybackSchedule, ReplayWindow, replay
from rcm_control.bag.writer import BagWriter, BagWriterConfig, default_typestore
from rcm_control.exceptions import BagError, BagTopicError, ConfigError

TS = default_typestore()
T = TS.types
T0 = 1_700_000_000 * 10**9
JS = "sensor_msgs/msg/JointState"


def js(t: int, x: float) -> memoryview:
    m = T[JS](
        header=T["std_msgs/msg/Header"](
            stamp=T["builtin_interfaces/msg/Time"](sec=t // 10**9, nanosec=t % 10**9), frame_id=""
        ),
        name=["a"],
        position=np.array([x]),
        velocity=np.zeros(0),
        effort=np.zeros(0),
    )
    return TS.serialize_cdr(m, JS)


@pytest.fixture(scope="module")
def bag(tmp_path_factory):
    """2 s: /fast at 100 Hz, /slow at 10 Hz with equal stamps every 100 ms; split into files."""
    path = tmp_path_factory.mktemp("replay") / "b"
    cfg = dataclasses.replace(
        BagWriterConfig.from_yaml(), max_file_size_bytes=0, max_file_duration_s=0.5
    )
    with BagWriter(path, cfg) as w:
        w.add_topic("/fast", JS)
        w.add_topic("/slow", JS)
        for i in range(200):
            t = T0 + i * 10_000_000
            w.write("/fast", t, js(t, float(i)))
            if i % 10 == 0:
                w.write("/slow", t, js(t, -float(i)))  # same stamp as a /fast message
    return path


def record(bag, **kw):
    calls = []
    stats = replay(
        bag,
        {"/fast": lambda m: calls.append(("f", m.t_ns, m.msg.position[0]))},
        default=lambda m: calls.append(("d", m.t_ns, m.msg.position[0])),
        **kw,
    )
    return calls, stats


def test_replay_is_deterministic_and_time_ordered(bag):
    assert len(BagReader(bag).open().files) == 4
    calls1, stats = record(bag)
    calls2, _ = record(bag)
    assert calls1 == calls2
    assert [c[1] for c in calls1] == sorted(c[1] for c in calls1)
    assert stats.counts == {"/fast": 200, "/slow": 20}
    assert stats.first_ns == T0 and stats.last_ns == T0 + 199 * 10_000_000
    assert stats.duration_s == pytest.approx(1.99)
    # ties (same stamp) come in write order: /fast before /slow
    i = calls1.index(("d", T0 + 100_000_000, -10.0))
    assert calls1[i - 1] == ("f", T0 + 100_000_000, 10.0)


def test_handlers_select_topics_and_window(bag):
    got = []
    stats = replay(
        bag, {"/slow": got.append}, window=ReplayWindow(start_offset_s=0.5, duration_s=1.0)
    )
    assert stats.counts == {"/slow": 10}
    assert [m.t_ns for m in got] == [T0 + k * 100_000_000 for k in range(5, 15)]
    assert ReplayWindow(0.25, 0.0).bounds_ns(T0) == (T0 + 250_000_000, None)
    raw = []
    replay(bag, {"/fast": raw.append}, decode=False)
    assert all(isinstance(m.msg, bytes | memoryview) for m in raw) and len(raw) == 200


def test_replay_errors(bag):
    with pytest.raises(BagError, match="handler"):
        replay(bag, {})
    with pytest.raises(BagTopicError):
        replay(bag, {"/nope": print})
    stats = replay(bag, {"/nope": print, "/slow": lambda m: None}, strict=False)
    assert stats.counts == {"/slow": 20} and "/nope" in stats.problems[0]
    with pytest.raises(ConfigError, match="start_offset_s"):
        ReplayWindow(-1.0, 0.0)


@pytest.mark.parametrize("rate", [0.5, 1.0, 3.0])
def test_playback_schedule(rate):
    s = PlaybackSchedule(T0, 5_000, rate)
    assert s.due_wall_ns(T0) == 5_000
    assert s.due_wall_ns(T0 + 3 * 10**9) == 5_000 + round(3e9 / rate)
    for w in (5_000, 5_000 + 123_456_789, 5_000 + 7 * 10**9):
        assert abs(s.due_wall_ns(s.bag_time_ns(w)) - w) <= 1
    assert s.bag_time_ns(0) == T0  # the clock never shows time before the start
    with pytest.raises(ConfigError, match="rate"):
        PlaybackSchedule(T0, 0, 0.0)
