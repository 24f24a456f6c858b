"""Deterministic replay of a bag: offline dispatch to per-topic handlers, and online pacing.

Offline (:func:`replay`): messages are delivered in bag-time order (ties: storage file, then
write order) to a handler per topic, without DDS and without any clock; the same bag gives the
same calls in the same order every time. The handler receives the :class:`BagMessage`, whose
``t_ns`` is the explicit time a core component (tracker, controller) should step with.

Online (:class:`PlaybackSchedule`): the arithmetic the playback nodes
(:mod:`rcm_control.nodes.playback`) use to publish at ``rate`` times real time and to publish
``/clock``; pure, with wall times passed in.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Collection, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from rcm_control.bag.reader import BagMessage, BagReader
from rcm_control.config import load_yaml, require
from rcm_control.exceptions import BagError
from rcm_control.validation import require_range

_NS_PER_S = 1_000_000_000
Handler = Callable[[BagMessage], None]


@dataclass(frozen=True)
class ReplayWindow:
    """Which part of a bag to replay.

    Attributes:
        start_offset_s: skip this much bag time from the first message [s] (>= 0).
        duration_s: replay this much bag time [s]; 0 = to the end.
    """

    start_offset_s: float
    duration_s: float

    def __post_init__(self) -> None:
        require_range("start_offset_s", self.start_offset_s, 0.0)
        require_range("duration_s", self.duration_s, 0.0)

    @classmethod
    def from_params(cls, params: Mapping[str, Any], where: str) -> ReplayWindow:
        """Build from a parameter mapping (``start_offset_s``, ``duration_s``)."""
        return cls(
            start_offset_s=require_range(
                f"{where}.start_offset_s", require(dict(params), "start_offset_s", where), 0.0
            ),
            duration_s=require_range(
                f"{where}.duration_s", require(dict(params), "duration_s", where), 0.0
            ),
        )

    @classmethod
    def from_yaml(cls, name: str = "bag_player", node: str = "rcm_bag_player") -> ReplayWindow:
        """Build from ``config/<name>.yaml``."""
        return cls.from_params(load_yaml(name, node=node), node)

    def bounds_ns(self, bag_start_ns: int) -> tuple[int, int | None]:
        """Return ``(start_ns, stop_ns)`` (stop exclusive, None = to the end) for a bag."""
        start = bag_start_ns + round(self.start_offset_s * _NS_PER_S)
        stop = start + round(self.duration_s * _NS_PER_S) if self.duration_s else None
        return start, stop


@dataclass
class ReplayStats:
    """What a replay delivered.

    Attributes:
        counts: messages per topic.
        first_ns: time of the first delivered message [ns] (0 if none).
        last_ns: time of the last delivered message [ns] (0 if none).
        problems: messages of problems met (non-strict replays).
    """

    counts: dict[str, int] = field(default_factory=dict)
    first_ns: int = 0
    last_ns: int = 0
    problems: list[str] = field(default_factory=list)

    @property
    def messages(self) -> int:
        """Total delivered messages."""
        return sum(self.counts.values())

    @property
    def duration_s(self) -> float:
        """Bag time spanned by the delivered messages [s]."""
        return (self.last_ns - self.first_ns) / _NS_PER_S


def iter_window(
    reader: BagReader,
    topics: Collection[str] | None = None,
    window: ReplayWindow | None = None,
    *,
    decode: bool = True,
    image_encodings: Collection[str] | None = None,
) -> Iterator[BagMessage]:
    """Yield the messages of an open reader inside ``window``, in time order."""
    start, stop = (None, None) if window is None else window.bounds_ns(reader.start_ns)
    if decode:
        yield from reader.messages(
            topics, start_ns=start, stop_ns=stop, image_encodings=image_encodings
        )
    else:
        yield from reader.raw_messages(topics, start_ns=start, stop_ns=stop)


def replay(
    bag: str | os.PathLike[str] | BagReader,
    handlers: Mapping[str, Handler],
    *,
    default: Handler | None = None,
    window: ReplayWindow | None = None,
    strict: bool = True,
    decode: bool = True,
    image_encodings: Collection[str] | None = None,
) -> ReplayStats:
    """Deliver a bag's messages, in time order, to per-topic handlers (offline, deterministic).

    Args:
        bag: bag path, or an open :class:`BagReader`.
        handlers: topic -> callable taking the :class:`BagMessage`. Only these topics are read,
            unless ``default`` is given.
        default: handler for every other topic (all topics are then read).
        window: part of the bag to replay (default: all).
        strict: see :class:`BagReader` (with False, problems are listed in the stats).
        decode: deliver decoded messages (True) or CDR bytes.
        image_encodings: accepted ``sensor_msgs/Image`` encodings (None = no check).

    Returns:
        what was delivered.

    Raises:
        BagError: handlers is empty and no default is given; reader errors (strict).
    """
    if not handlers and default is None:
        raise BagError(str(getattr(bag, "path", bag)), "replay needs at least one handler")
    reader = bag if isinstance(bag, BagReader) else BagReader(Path(bag), strict=strict)
    owns = not isinstance(bag, BagReader)
    stats = ReplayStats()
    try:
        if owns:
            reader.open()
        topics = None if default is not None else list(handlers)
        for m in iter_window(
            reader, topics, window, decode=decode, image_encodings=image_encodings
        ):
            handler = handlers.get(m.topic, default)
            if handler is None:
                continue
            handler(m)
            if not stats.counts:
                stats.first_ns = m.t_ns
            stats.counts[m.topic] = stats.counts.get(m.topic, 0) + 1
            stats.last_ns = m.t_ns
        stats.problems = [str(p) for p in reader.problems]
    finally:
        if owns:
            reader.close()
    return stats


class PlaybackSchedule:
    r"""Bag time <-> wall time for online playback at ``rate`` times real time.

    A message at bag time :math:`t_b` is due at wall time
    :math:`w_0 + (t_b - t_{b,0}) / \text{rate}`; ``/clock`` at wall time :math:`w` shows
    :math:`t_{b,0} + \text{rate}\,(w - w_0)`.

    Args:
        bag_start_ns: bag time at which playback starts [ns].
        wall_start_ns: wall (steady) time at which playback starts [ns].
        rate: playback speed (> 0; 1 = real time).

    Raises:
        ConfigError: rate not positive.
    """

    def __init__(self, bag_start_ns: int, wall_start_ns: int, rate: float) -> None:
        self.rate = require_range("rate", rate, 0.0, lo_open=True)
        self.bag_start_ns, self.wall_start_ns = int(bag_start_ns), int(wall_start_ns)

    def due_wall_ns(self, t_bag_ns: int) -> int:
        """Wall time at which the message of bag time ``t_bag_ns`` is due [ns]."""
        return self.wall_start_ns + round((t_bag_ns - self.bag_start_ns) / self.rate)

    def bag_time_ns(self, wall_ns: int) -> int:
        """Bag time shown by ``/clock`` at wall time ``wall_ns`` [ns] (never before the start)."""
        return self.bag_start_ns + max(0, round((wall_ns - self.wall_start_ns) * self.rate))
