"""The faults of the campaign and its settings, read from ``config/faults.yaml`` (ROS-free)."""

from __future__ import annotations

import dataclasses
import enum
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from rcm_control.config import from_mapping, load_yaml, param
from rcm_control.exceptions import ConfigError
from rcm_control.relay import RelayConfig, relay_config


class FaultKind(enum.Enum):
    """How a fault is injected."""

    SIGNAL = "signal"  #: SIGSTOP the target for duration_s, then SIGCONT
    KILL = "kill"  #: SIGKILL the target, restart it after the campaign's restart_wait_s
    RELAY = "relay"  #: the relayed topic's relay applies ``relay`` settings for duration_s
    LOAD = "load"  #: CPU-bound processes for duration_s
    WILD_ESTIMATE = "wild_estimate"  #: the tracker's estimate replaced by a jumped one
    HIDE_TOOL = "hide_tool"  #: the mock's camera sees no tool for duration_s (it left the view)


class Expect(enum.Enum):
    """What the system must do during the fault."""

    STOP = "stop"  #: a zero or withheld command within the campaign's stop_deadline_s
    CONTINUE = "continue"  #: keep moving (or finish the goal) through the fault


@dataclass(frozen=True)
class CampaignConfig:
    """The campaign's settings (config/faults.yaml ``campaign``)."""

    seed: int = param("seed of the goals' random directions [-]", 0, 2**31 - 1)
    startup_timeout_s: float = param(
        "nodes up, arm ready, tracker publishing within [s]", 1.0, 600.0
    )
    goal_distance_m: tuple[float, ...] = param(
        "goal distance range from the tool tip [m]", 0.0, 0.1
    )
    moving_timeout_s: float = param(
        "the fault starts at the first moving command, waited for up to [s]", 0.0, 60.0
    )
    goal_image_margin_px: float = param(
        "goals project into both images this far from the border [px]", 0.0, 1000.0
    )
    goal_draws: int = param("a goal out of view is drawn again up to this often [-]", 1, 10**6)
    inject_after_s: float = param("the fault starts at least this long after the goal [s]", 0, 10)
    recover_timeout_s: float = param(
        "time to reach the goal after the fault clears [s]", 1.0, 600.0
    )
    settle_s: float = param("true error read this long after goal_reached [s]", 0.0, 10.0)
    success_tolerance_m: float = param("recovered: true error after the fault below [m]", 0.0, 0.1)
    restart_wait_s: float = param("a killed process restarts after this pause [s]", 0.0, 60.0)
    goal_resends: int = param("the goal is re-sent up to this often after a fault [-]", 0, 100)
    resend_wait_s: float = param("... each time the status is not moving this long [s]", 0.0, 60.0)
    zero_velocity: float = param("|qdot_i| below this for all i is a stop [rad/s, m/s]", 0.0, 1.0)
    status_after_clear_s: float = param(
        "statuses this long after the fault clears count as the fault's [s]", 0.0, 10.0
    )
    silence_s: float = param("no command for this long is a withheld command [s]", 1e-3, 10.0)
    stop_deadline_s: float = param("a stop fault must stop the arm within [s]", 0.0, 10.0)
    load_processes: int = param("busy-loop processes of a load fault [-]", 1, 64)
    camera_rate_hz: float = param("the mock's stereo camera rate [Hz]", 1.0, 120.0)
    enable_retry_s: float = param(
        "enable + home re-sent this often while not ready [s]", 0.1, 60.0
    )
    estimate_fresh_s: float = param("ready: the last lumped error is younger than [s]", 0.01, 10.0)
    wild_estimate_rate_hz: float = param("a wild tracker publishes this often [Hz]", 1.0, 1000.0)
    spin_step_s: float = param("the probe's executor wait per spin [s]", 1e-4, 1.0)
    recorded_topics: tuple[str, ...] = param("the recorder's topics during the campaign")
    relayed: Mapping[str, Any] = param("relayed topics: <name>: [topic, message type, publisher]")

    def __post_init__(self) -> None:
        if len(self.goal_distance_m) != 2 or self.goal_distance_m[0] > self.goal_distance_m[1]:
            raise ConfigError(
                "campaign.goal_distance_m", self.goal_distance_m, "must be [min, max]"
            )
        for name, entry in self.relayed.items():
            if not (isinstance(entry, list | tuple) and len(entry) == 3):
                raise ConfigError(
                    f"campaign.relayed.{name}", entry, "must be [topic, message type, publisher]"
                )


@dataclass(frozen=True)
class Fault:
    """One fault of the catalogue."""

    name: str
    kind: FaultKind
    expect: Expect
    duration_s: float = 0.0
    target: str = ""  #: process name (signal, kill)
    topics: tuple[str, ...] = ()  #: relayed topic names (relay)
    relay: RelayConfig | None = None  #: relay settings (relay, wild_estimate)
    jump_m: float = 0.0  #: wild_estimate translation jump [m]
    jump_rad: float = 0.0  #: wild_estimate rotation jump [rad]


_FAULT_KEYS = {
    "name",
    "kind",
    "expect",
    "duration_s",
    "target",
    "topics",
    "relay",
    "jump_m",
    "jump_rad",
}


def parse_fault(data: dict[str, Any], relayed: dict[str, Any], processes: set[str]) -> Fault:
    """One ``faults`` entry, validated.

    Raises:
        ConfigError: unknown key, kind, target or topic, or a bad value, naming it.
    """
    where = f"faults.{data.get('name', '?')}"
    unknown = sorted(set(data) - _FAULT_KEYS)
    if unknown:
        raise ConfigError(f"{where}.{unknown[0]}", data[unknown[0]], "unknown key")
    try:
        kind, expect = FaultKind(data.get("kind")), Expect(data.get("expect"))
    except ValueError as err:
        raise ConfigError(where, data, f"bad kind or expect ({err})") from err
    duration = float(data.get("duration_s", 0.0))
    if duration < 0.0 or (
        kind
        in (
            FaultKind.SIGNAL,
            FaultKind.RELAY,
            FaultKind.LOAD,
            FaultKind.WILD_ESTIMATE,
            FaultKind.HIDE_TOOL,
        )
        and duration <= 0
    ):
        raise ConfigError(f"{where}.duration_s", duration, "must be > 0 for this kind")
    target = str(data.get("target", ""))
    topics = data.get("topics", [])
    topics = (topics,) if isinstance(topics, str) else tuple(topics)
    if kind in (FaultKind.SIGNAL, FaultKind.KILL) and target not in processes:
        raise ConfigError(
            f"{where}.target", target, f"unknown process (known: {sorted(processes)})"
        )
    if kind is FaultKind.RELAY:
        bad = [t for t in topics if t not in relayed] or ([] if topics else ["(none)"])
        if bad:
            raise ConfigError(f"{where}.topics", bad[0], f"not relayed (known: {sorted(relayed)})")
    relay = None
    if kind is FaultKind.RELAY:
        settings = data.get("relay")
        if not isinstance(settings, dict):
            raise ConfigError(f"{where}.relay", settings, "must be a mapping of relay settings")
        relay = relay_config(settings)
    return Fault(
        name=str(data["name"]),
        kind=kind,
        expect=expect,
        duration_s=duration,
        target=target,
        topics=topics,
        relay=relay,
        jump_m=float(data.get("jump_m", 0.0)),
        jump_rad=float(data.get("jump_rad", 0.0)),
    )


def relay_overrides(cfg: RelayConfig) -> dict[str, Any]:
    """The settings of ``cfg`` as the JSON mapping a relay's control topic takes."""
    return dataclasses.asdict(cfg)


def load_campaign(
    name: str = "faults", processes: frozenset[str] = frozenset()
) -> tuple[CampaignConfig, list[Fault]]:
    """The campaign settings and the fault catalogue of ``config/<name>.yaml``.

    Raises:
        ConfigError: as :func:`parse_fault`, or a bad ``campaign`` section.
    """
    data = load_yaml(name)
    section = data.get("campaign")
    if not isinstance(section, dict):
        raise ConfigError("campaign", section, "must be a mapping")
    cfg = from_mapping(CampaignConfig, section, "campaign")
    entries = data.get("faults")
    if not isinstance(entries, list) or not entries:
        raise ConfigError("faults", entries, "must be a non-empty list")
    faults = [parse_fault(e, cfg.relayed, set(processes)) for e in entries]
    names = [f.name for f in faults]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise ConfigError("faults.name", dup[0], "appears twice")
    return cfg, faults
