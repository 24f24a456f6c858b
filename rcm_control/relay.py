"""A transport fault between two processes: delay, drop, duplicate, reorder, re-stamp, freeze.

tc/netem is not available on a loopback-only machine, so the fault campaign puts a relay node
(:mod:`rcm_control.nodes.relay_node`) between a publisher and its subscribers and lets this core
decide, for each message, when (and how often) it goes out. The core is message-agnostic: it
holds opaque payloads; the node applies :attr:`Release.stamp_offset_s` to a header stamp and
republishes the frozen payload of :attr:`Release.frozen` with a new stamp.

All times are in seconds of the caller's clock; nothing here reads a clock.
"""

from __future__ import annotations

import dataclasses
import enum
import heapq
import itertools
from dataclasses import dataclass
from typing import Any, Generic, TypeVar

import numpy as np

from rcm_control.config import from_mapping, load_yaml, param
from rcm_control.exceptions import ConfigError
from rcm_control.faults.corrupt import Corruption

P = TypeVar("P")


class RelayMode(enum.Enum):
    """What the relay does while its fault is active (outside a fault it forwards unchanged)."""

    #: forward with delay, drop, duplication, reordering and stamp offset as configured
    DISTURB = "disturb"
    #: forward nothing (a publisher that stopped)
    STOP = "stop"
    #: forward the last payload seen before the fault, again and again, with new stamps
    FREEZE = "freeze"


@dataclass(frozen=True)
class RelayConfig:
    """A transport fault (config/relay.yaml, parameters of the relay node)."""

    mode: str = param("disturb | stop | freeze (see RelayMode)")
    delay_s: float = param("added latency of every message [s]", 0.0, 10.0)
    delay_jitter_s: float = param("uniform extra latency in [0, jitter) [s]", 0.0, 10.0)
    drop_fraction: float = param("share of messages dropped [-]", 0.0, 1.0)
    duplicate_fraction: float = param("share of messages sent twice [-]", 0.0, 1.0)
    reorder_fraction: float = param(
        "share of messages held back until the next one has gone out [-]", 0.0, 1.0
    )
    stamp_offset_s: float = param(
        "added to header stamps: a clock ahead (>0) or behind [s]", -60.0, 60.0
    )
    corrupt: str = param("payload corruption, see faults/corrupt.py Corruption (none: off)")
    corrupt_index: int = param("joint index of a joint corruption [-]", 0, 63)
    corrupt_size: float = param("jump of a joint [rad or m], or blur kernel [px]", -10.0, 100.0)
    seed: int = param("seed of the relay's random choices [-]", 0, 2**31 - 1)

    def __post_init__(self) -> None:
        try:
            RelayMode(self.mode)
        except ValueError as err:
            known = [m.value for m in RelayMode]
            raise ConfigError("relay.mode", self.mode, f"unknown mode (known: {known})") from err
        try:
            Corruption(self.corrupt)
        except ValueError as err:
            known = [c.value for c in Corruption]
            raise ConfigError("relay.corrupt", self.corrupt, f"unknown (known: {known})") from err

    @property
    def corruption(self) -> Corruption:
        return Corruption(self.corrupt)

    @property
    def relay_mode(self) -> RelayMode:
        return RelayMode(self.mode)

    @staticmethod
    def from_yaml(name: str = "relay", node: str = "rcm_relay") -> RelayConfig:
        """Read the ``node`` section of ``config/<name>.yaml`` (only the fields of this class)."""
        data = load_yaml(name, node=node)
        keys = {f.name for f in dataclasses.fields(RelayConfig)}
        return from_mapping(RelayConfig, {k: v for k, v in data.items() if k in keys}, node)


@dataclass(frozen=True)
class Release(Generic[P]):
    """One message going out.

    ``payload`` is sent with the header stamp of ``stamp_from`` plus ``stamp_offset_s``; the two
    differ only for a frozen copy (old content, the stamp of the message it replaces).
    """

    payload: P
    stamp_from: P
    stamp_offset_s: float

    @property
    def frozen(self) -> bool:
        return self.payload is not self.stamp_from


@dataclass
class RelayCounts:
    """What the relay did since it started (for diagnostics and the campaign's table)."""

    received: int = 0
    sent: int = 0
    dropped: int = 0
    duplicated: int = 0
    reordered: int = 0
    frozen: int = 0


class Relay(Generic[P]):
    """Schedules each received payload for release; :meth:`due` returns what is due now."""

    def __init__(self, cfg: RelayConfig) -> None:
        self.cfg = cfg
        self.rng = np.random.default_rng(cfg.seed)
        self.active = False
        self.counts = RelayCounts()
        # (release time, tie-break, payload, stamp source, stamp offset)
        self._queue: list[tuple[float, int, P, P, float]] = []
        self._order = itertools.count()
        self._held: P | None = None
        self._last: P | None = None
        self._frozen: P | None = None

    def set_active(self, active: bool, cfg: RelayConfig | None = None) -> None:
        """Start (with ``cfg``, default the current settings) or clear the fault.

        Starting a FREEZE fault freezes the last payload seen.
        """
        if cfg is not None:
            self.cfg = cfg
            self.rng = np.random.default_rng(cfg.seed)
        if active and not self.active:
            self._frozen = self._last
        if not active and self._held is not None:
            self._push(self._held, 0.0)  # due at once
            self._held = None
        self.active = active

    def receive(self, payload: P, t: float) -> None:
        """A message arrived at time ``t`` [s]."""
        self.counts.received += 1
        if not self.active:
            self._last = payload
            self._push(payload, t)
            return
        mode = self.cfg.relay_mode
        if mode is RelayMode.STOP:
            self.counts.dropped += 1
            return
        if mode is RelayMode.FREEZE:
            if self._frozen is None:  # nothing seen before the fault: the first payload freezes
                self._frozen = payload
            self.counts.frozen += 1
            self._push(self._frozen, t, stamp_from=payload)
            return
        self._last = payload
        c = self.cfg
        if self.rng.random() < c.drop_fraction:
            self.counts.dropped += 1
            return
        t_out = t + c.delay_s + (self.rng.random() * c.delay_jitter_s if c.delay_jitter_s else 0.0)
        if self._held is None and self.rng.random() < c.reorder_fraction:
            self._held = payload  # goes out right after the next message
            self.counts.reordered += 1
            return
        self._push(payload, t_out)
        if self._held is not None:
            self._push(self._held, t_out)
            self._held = None
        if self.rng.random() < c.duplicate_fraction:
            self.counts.duplicated += 1
            self._push(payload, t_out)

    def _push(self, payload: P, t_out: float, stamp_from: P | None = None) -> None:
        offset = self.cfg.stamp_offset_s if self.active else 0.0
        src = payload if stamp_from is None else stamp_from
        entry = (t_out, next(self._order), payload, src, offset)
        heapq.heappush(self._queue, entry)

    def due(self, t: float) -> list[Release[P]]:
        """The payloads whose release time is ``<= t``, in release order."""
        out: list[Release[P]] = []
        while self._queue and self._queue[0][0] <= t:
            _, _, payload, stamp_from, offset = heapq.heappop(self._queue)
            out.append(Release(payload, stamp_from, offset))
        self.counts.sent += len(out)
        return out

    def corruption(self) -> Corruption:
        """The corruption to apply to what :meth:`due` releases now (NONE outside a fault)."""
        return self.cfg.corruption if self.active else Corruption.NONE

    def next_due(self) -> float | None:
        """The release time [s] of the next queued payload, None when nothing is queued."""
        return self._queue[0][0] if self._queue else None

    def pending(self) -> int:
        """Messages waiting for release (including one held back for reordering)."""
        return len(self._queue) + (self._held is not None)


def relay_config(overrides: dict[str, Any], base: RelayConfig | None = None) -> RelayConfig:
    """``base`` (default: the shipped config/relay.yaml) with some fields replaced, validated.

    Raises:
        ConfigError: an unknown field or an invalid value, naming it.
    """
    cfg = base or RelayConfig.from_yaml()
    data = dataclasses.asdict(cfg)
    unknown = sorted(set(overrides) - set(data))
    if unknown:
        raise ConfigError(f"relay.{unknown[0]}", overrides[unknown[0]], "unknown relay setting")
    data.update(overrides)
    return from_mapping(RelayConfig, data, "relay")
