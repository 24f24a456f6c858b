"""``rcm-soak``: the node processes at their defaults for minutes, goals cycling in the workspace.

Mock PSM, tracker, controller and recorder run as in the fault campaign (no relays, no faults);
this process sends goals within ``soak.goal_radius_m`` of the tool's start pose one after the other
and records, per goal, whether it was reached and the true error (the mock's ground truth)
``settle_s`` later. Also: the command latency (probe receive time of each ``servo_jv`` minus that of
the mock's last ``measured_js`` before it, both seen by this process) per minute, every
process's resident memory at start and end, the controller's stale stops, and the recorder's bag
read back against what this process received (message counts per topic over the same window).
Writes ``soak.json`` (with the ``worst_goals_listed`` reached goals of largest true error),
``goals.json`` (every goal: reach time, true error at goal_reached and ``settle_s`` later, the
tracker's tip estimate against the truth, the controller statuses seen) and ``soak.md`` to
``--out``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rcm_control.bag.reader import BagReader
from rcm_control.config import from_mapping, load_yaml, param
from rcm_control.faults.campaign import NODES, Campaign
from rcm_control.faults.catalog import load_campaign
from rcm_control.faults.goals import goal_in_view
from rcm_control.faults.report import memory_growth_ok, soak_markdown

_KIB = 1024


@dataclass(frozen=True)
class SoakConfig:
    """config/faults.yaml ``soak``."""

    minutes: float = param("duration [min]", 0.1, 1440.0)
    goal_radius_m: float = param("goals within this distance of the start pose [m]", 0.0, 0.1)
    reach_timeout_s: float = param("a goal not reached within this is a miss [s]", 1.0, 600.0)
    success_tolerance_m: float = param("true error below this is a success [m]", 0.0, 0.1)
    max_memory_growth_mb: float = param(
        "allowed resident memory growth per process [MB]", 0.0, 1e4
    )
    checked_topics: tuple[str, ...] = param("topics whose bag counts are checked")
    bag_margin_s: float = param(
        "the bag counts skip this much of the start and end of the run [s]", 0.0, 600.0
    )
    worst_goals_listed: int = param("reached goals with the largest true error listed", 0, 1000)


def rss_mb(pid: int) -> float | None:
    """Resident memory of a process [MB] from /proc, None if it is gone."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) * _KIB / 1e6
    except OSError:
        return None
    return None


def percentile_ms(x: list[float], q: float) -> float | None:
    return float(np.percentile(x, q) * 1e3) if x else None


def run_soak(cfg: SoakConfig, out: Path) -> dict:
    """Run the soak; its figures as a JSON-able dict."""
    campaign_cfg, _ = load_campaign(processes=frozenset(NODES))
    campaign_cfg = dataclasses.replace(campaign_cfg, relayed={})
    c = Campaign(campaign_cfg, out)
    p = c.probe
    figures: dict = {"minutes": cfg.minutes}
    try:
        c.system.start_all()
        if not c.ready(campaign_cfg.startup_timeout_s):
            figures["error"] = f"not ready (arm {p.arm_state}, dead {c.system.dead()})"
            return figures
        pids = {n: pr.pid for n, pr in c.system.procs.items()}
        rss_start = {n: rss_mb(pid) for n, pid in pids.items()}
        T_start = np.array(p.tip())
        t0 = p.now()
        t_stop = t0 + cfg.minutes * 60.0
        goals: list[dict] = []
        n_status = len(p.status_log)
        rss_minutes: list[dict] = []  # every process's resident memory once a minute [MB]
        while p.now() < t_stop:
            if len(rss_minutes) <= (p.now() - t0) // 60.0:
                rss_minutes.append({n: rss_mb(pid) for n, pid in pids.items()})
            T_goal = goal_in_view(
                c.rng,
                T_start,
                0.0,
                cfg.goal_radius_m,
                c.camera,
                campaign_cfg.goal_image_margin_px,
                campaign_cfg.goal_draws,
            )
            n_goal_status = len(p.status_log)
            p.send_goal(T_goal)
            t_goal = p.now()
            reached = c.spin(cfg.reach_timeout_s, lambda n=n_goal_status: p.reached_after(n))
            t_reached = p.now()
            at_reached = tip_errors_mm(p.tip(), p.tracked_tip, T_goal)
            if reached:  # the true error settle_s after goal_reached, as in the campaign
                c.spin(campaign_cfg.settle_s)
            true_mm, tracked_mm = tip_errors_mm(p.tip(), p.tracked_tip, T_goal)
            goals.append(
                {
                    "t_s": t_goal - t0,
                    "reached": reached,
                    "reach_s": t_reached - t_goal if reached else None,
                    "goal_distance_mm": float(np.linalg.norm(T_goal[:3, 3] - T_start[:3, 3]))
                    * 1e3,
                    "true_error_at_reached_mm": at_reached[0],
                    "true_error_mm": true_mm,
                    "tracker_tip_error_mm": tracked_mm,
                    "statuses": sorted({s for _, s in p.status_log[n_goal_status:]}),
                }
            )
        t_end = p.now()
        rss_end = {n: rss_mb(pid) for n, pid in pids.items()}
        # latency: servo_jv receive minus the last measured_js receive before it (this process)
        t_cmd, t_js = np.array(p.cmd_t), np.array(p.js_t)
        keep = (t_cmd > t0) & (t_cmd < t_end)
        idx = np.searchsorted(t_js, t_cmd[keep], side="right") - 1
        ok = idx >= 0
        lat = t_cmd[keep][ok] - t_js[idx[ok]]
        minute = ((t_cmd[keep][ok] - t0) // 60.0).astype(int)
        per_minute = [
            {
                "minute": int(m),
                "p50_ms": percentile_ms(list(lat[minute == m]), 50),
                "p99_ms": percentile_ms(list(lat[minute == m]), 99),
            }
            for m in np.unique(minute)
        ]
        stale = Counter(
            s.split(":")[0] for t, s in p.status_log[n_status:] if s.startswith("stale")
        )
        errors = [
            g["true_error_mm"] for g in goals if g["reached"] and g["true_error_mm"] is not None
        ]
        codes = c.close()
        t_a, t_b = t0 + cfg.bag_margin_s, t_end - cfg.bag_margin_s
        counts = bag_counts(c.system.recorder_bag(), cfg.checked_topics, t_a, t_b)
        seen = {
            p.js_topic: int(((t_js > t_a) & (t_js < t_b)).sum()),
            p.cmd_topic: int(((t_cmd > t_a) & (t_cmd < t_b)).sum()),
        }
        n_ok = sum(1 for g in goals if succeeded(g, cfg.success_tolerance_m))
        worst = sorted(
            (g for g in goals if g["reached"] and g["true_error_mm"] is not None),
            key=lambda g: -g["true_error_mm"],
        )
        out.mkdir(parents=True, exist_ok=True)
        (out / "goals.json").write_text(json.dumps(goals, indent=1) + "\n")
        figures.update(
            goals=len(goals),
            worst_goals=worst[: cfg.worst_goals_listed],
            successes=n_ok,
            true_error_mm={
                "p50": float(np.percentile(errors, 50)) if errors else None,
                "p95": float(np.percentile(errors, 95)) if errors else None,
                "max": float(max(errors)) if errors else None,
            },
            latency_per_minute=per_minute,
            latency_ms={"p50": percentile_ms(list(lat), 50), "p99": percentile_ms(list(lat), 99)},
            rss_mb={n: {"start": rss_start[n], "end": rss_end[n]} for n in pids},
            rss_per_minute_mb=rss_minutes,
            stale_stops=dict(stale),
            bag_counts=counts,
            probe_counts=seen,
            exit_codes=codes,
        )
    finally:
        if "exit_codes" not in figures:
            figures["exit_codes"] = c.close()
    return figures


def tip_errors_mm(
    T_true: np.ndarray | None, T_tracked: np.ndarray | None, T_goal: np.ndarray
) -> tuple[float | None, float | None]:
    """(true tip to goal, tracked tip to true tip) distances [mm]; None where a pose is missing."""
    if T_true is None:
        return None, None
    true_mm = float(np.linalg.norm(T_true[:3, 3] - T_goal[:3, 3])) * 1e3
    if T_tracked is None:
        return true_mm, None
    return true_mm, float(np.linalg.norm(T_tracked[:3, 3] - T_true[:3, 3])) * 1e3


def succeeded(goal: dict, tolerance_m: float) -> bool:
    """A goal reached with a true error [mm] within ``tolerance_m`` [m] (a 0.0 mm error counts)."""
    err = goal["true_error_mm"]
    return bool(goal["reached"]) and err is not None and err <= tolerance_m * 1e3


def bag_counts(bag: Path, topics: tuple[str, ...], t_a: float, t_b: float) -> dict[str, int]:
    """Messages per topic recorded with a receive time in [t_a, t_b] [s]."""
    counts: Counter[str] = Counter()
    reader = BagReader(bag, strict=False)
    with reader:
        for m in reader.raw_messages(topics, start_ns=int(t_a * 1e9), stop_ns=int(t_b * 1e9)):
            counts[m.topic] += 1
    return dict(counts)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="rcm-soak", description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("out/soak"))
    ap.add_argument("--minutes", type=float, default=None, help="override soak.minutes")
    ap.add_argument("--json", type=Path, default=None, help="also write soak.json here")
    args = ap.parse_args(argv)
    data = load_yaml("faults")["soak"]
    if args.minutes is not None:
        data = {**data, "minutes": args.minutes}
    cfg = from_mapping(SoakConfig, data, "soak")
    t0 = time.monotonic()
    figures = run_soak(cfg, args.out)
    figures["wall_time_s"] = time.monotonic() - t0
    args.out.mkdir(parents=True, exist_ok=True)
    for path in [args.out / "soak.json", *([args.json] if args.json else [])]:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(figures, indent=2) + "\n")
    if "error" not in figures:
        (args.out / "soak.md").write_text(soak_markdown(figures) + "\n")
        print(soak_markdown(figures))
    else:
        print(json.dumps(figures, indent=2))
    ok = "error" not in figures and memory_growth_ok(figures, cfg.max_memory_growth_mb)
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
