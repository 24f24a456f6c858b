"""The fault campaign's rows and the campaign and soak tables (ROS-free: docs tables use it)."""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from rcm_control.faults.catalog import Expect


@dataclass
class FaultRow:
    """One line of the campaign table."""

    fault: str
    expect: str
    reaction_s: float | None  #: fault start to the first zero or withheld command [s]
    stopped_in_time: bool
    status: str  #: the controller's most frequent non-ok status during the fault
    recovered: bool  #: goal reached again after the fault, true error within tolerance
    true_error_mm: float | None  #: true tool tip to goal after recovery (mock ground truth)
    error_growth_mm: float  #: how much further from the goal the tool got during the fault
    commands: int
    unsafe: int  #: non-finite or out-of-limit commands
    note: str = ""
    recorder_lost_s: float | None = None  #: a killed recorder: kill time - last recorded message
    #: the controller's status changes from the goal on: (time after the fault [s], status)
    timeline: list[tuple[float, str]] = dataclasses.field(default_factory=list)
    tracker_status: str = "tracking"  #: the tracker's most frequent diagnostics message then

    @staticmethod
    def from_mapping(data: Mapping[str, Any]) -> FaultRow:
        """A row as ``campaign.json`` stores it (its ``verdict`` is recomputed)."""
        names = {f.name for f in dataclasses.fields(FaultRow)}
        return FaultRow(**{k: v for k, v in data.items() if k in names})


def verdict(row: FaultRow) -> str:
    """PASS when the reaction matches the expectation, the arm recovered and nothing was unsafe."""
    ok = row.unsafe == 0 and row.recovered and not row.note
    if row.expect == Expect.STOP.value:
        ok = ok and row.stopped_in_time
    return "PASS" if ok else "FAIL"


def table_markdown(rows: list[FaultRow]) -> str:
    """The campaign table, one row per fault."""
    lines = [
        "| fault | expected | reaction [s] | status seen | tracker says | recovered "
        "| true error after [mm] "
        "| error growth [mm] | commands | unsafe | verdict | note |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        react = "-" if r.reaction_s is None else f"{r.reaction_s:.3f}"
        err = "-" if r.true_error_mm is None else f"{r.true_error_mm:.2f}"
        note = r.note
        if r.recorder_lost_s is not None:
            note = "; ".join(x for x in (note, f"recorder lost {r.recorder_lost_s:.2f} s") if x)
        lines.append(
            f"| {r.fault} | {r.expect} | {react} | {r.status} | {_short(r.tracker_status)} "
            f"| {'yes' if r.recovered else 'no'} "
            f"| {err} | {r.error_growth_mm:.1f} | {r.commands} | {r.unsafe} | {verdict(r)} "
            f"| {note or '-'} |"
        )
    return "\n".join(lines)


def _short(message: str, n: int = 60) -> str:
    """A diagnostics message cut to ``n`` characters for a table cell."""
    message = message.replace("|", "/")
    return message if len(message) <= n else message[: n - 3] + "..."


def _ms(x: Any) -> str:
    return "-" if x is None else f"{float(x):.1f}"


def _mm(x: Any) -> str:
    return "-" if x is None else f"{float(x):.2f}"


def memory_growth_mb(f: Mapping[str, Any]) -> dict[str, float | None]:
    """Each process's resident memory growth [MB] over the soak (``soak.json``'s ``rss_mb``).

    None where its start or end is unknown (the process was gone).
    """
    return {
        name: None if v["start"] is None or v["end"] is None else v["end"] - v["start"]
        for name, v in f.get("rss_mb", {}).items()
    }


def memory_growth_ok(f: Mapping[str, Any], limit_mb: float) -> bool:
    """Every process's :func:`memory_growth_mb` known and within ``limit_mb`` [MB]."""
    return all(g is not None and g <= limit_mb for g in memory_growth_mb(f).values())


def worst_growth_mb(f: Mapping[str, Any]) -> float | None:
    """The largest known :func:`memory_growth_mb` [MB], None if none is known."""
    return max((g for g in memory_growth_mb(f).values() if g is not None), default=None)


def _worst_goal(worst: list[Mapping[str, Any]]) -> str:
    if not worst:
        return "-"
    g = worst[0]
    keys = ("true_error_at_reached_mm", "true_error_mm", "tracker_tip_error_mm")
    return " / ".join(_mm(g.get(k)) for k in keys)


def soak_markdown(f: Mapping[str, Any]) -> str:
    """The soak's figures (``soak.json``) as a two-column table."""
    err = f.get("true_error_mm", {})
    lat = f.get("latency_ms", {})
    per_min = f.get("latency_per_minute", [])
    p99s = [m["p99_ms"] for m in per_min if m.get("p99_ms") is not None]
    rows = [
        ("duration [min]", f"{float(f['minutes']):g}"),
        ("goals reached within tolerance", f"{f['successes']}/{f['goals']}"),
        (
            "true error of the reached goals, p50 / p95 / max [mm]",
            " / ".join(_mm(err.get(k)) for k in ("p50", "p95", "max")),
        ),
        ("command latency p50 / p99 [ms]", f"{_ms(lat.get('p50'))} / {_ms(lat.get('p99'))}"),
        (
            "command latency p99 per minute, min - max [ms]",
            f"{_ms(min(p99s))} - {_ms(max(p99s))}" if p99s else "-",
        ),
        (
            "largest true error: at goal_reached / settle_s later / tracker tip error then [mm]",
            _worst_goal(f.get("worst_goals", [])),
        ),
        ("resident memory growth, worst process [MB]", _ms(worst_growth_mb(f))),
        (
            "stale stops (controller status)",
            ", ".join(f"{k} {v}" for k, v in sorted(f.get("stale_stops", {}).items())) or "0",
        ),
    ]
    for topic, n in sorted(f.get("probe_counts", {}).items()):
        rows.append(
            (f"bag count {topic} / seen by the probe", f"{f['bag_counts'].get(topic, 0)} / {n}")
        )
    body = "\n".join(f"| {k} | {v} |" for k, v in rows)
    return "| soak | |\n|---|---|\n" + body
