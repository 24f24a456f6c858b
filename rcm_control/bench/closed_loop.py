"""``rcm-bench-closed-loop``: the true tool-tip error after ``goal_reached``, from the first goal on.

The mock PSM (its camera at the node default rate), the tracker and the controller run at their
node defaults as separate processes on loopback DDS (the fault campaign's :class:`System`, no
relays, no recorder). This process is the user: it enables and homes the arm, sends the run's
first tool-tip goal ``first_goal_after_s`` after the processes start, whether or not the tracker
has converged by then, and then ``goals_per_run - 1`` more, each ``goal_distance_m`` from the
tool's pose at the first one, in view of both cameras. Per goal: whether ``goal_reached`` came
within ``reach_timeout_s``, how long it took, and the true error (the mock's ground truth)
``settle_s`` after it. Every run starts every process afresh, so each run's first goal is a cold
start. Settings: ``config/closed_loop.yaml``. Writes JSON and a markdown table.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from rcm_control.config import from_mapping, load_yaml, param
from rcm_control.exceptions import RcmError
from rcm_control.faults.campaign import NODES, Campaign
from rcm_control.faults.catalog import load_campaign
from rcm_control.faults.goals import goal_in_view

#: The processes of the loop (the campaign's names); no recorder.
PROCESSES = ("mock_psm", "rcm_tracker", "rcm_controller")


@dataclass(frozen=True)
class ClosedLoopConfig:
    """config/closed_loop.yaml ``closed_loop``."""

    seed: int = param("seed of the goals [-]", 0, 2**31 - 1)
    runs: int = param("fresh starts of every process [-]", 1, 1000)
    goals_per_run: int = param("goals per run [-]", 1, 1000)
    first_goal_after_s: float = param("first goal this long after the start [s]", 0.0, 600.0)
    goal_distance_m: tuple[float, ...] = param(
        "goal distance range from the tool tip [m]", 0.0, 0.1
    )
    goal_image_margin_px: float = param("goals this far inside both images [px]", 0.0, 1000.0)
    goal_draws: int = param("draws of a goal in view [-]", 1, 10**6)
    ready_timeout_s: float = param("arm enabled and homed within [s]", 1.0, 600.0)
    reach_timeout_s: float = param("goal_reached within [s]", 1.0, 600.0)
    settle_s: float = param("true error read this long after goal_reached [s]", 0.0, 60.0)
    tolerance_m: float = param("target true error [m]", 0.0, 0.1)


def summarise(goals: list[dict[str, Any]], tolerance_m: float) -> dict[str, Any]:
    """Figures of the goals: the first goal of each run, the later ones, and all.

    Each goal is a dict with ``index``, ``reached``, ``time_to_reached_s``, ``true_error_mm``; a
    goal succeeds when it was reached and its true error is within ``tolerance_m`` [m].
    """

    def group(rows: list[dict[str, Any]]) -> dict[str, Any]:
        reached = [g for g in rows if g["reached"] and g["true_error_mm"] is not None]
        err = np.array([g["true_error_mm"] for g in reached], dtype=np.float64)
        dt = np.array([g["time_to_reached_s"] for g in reached], dtype=np.float64)

        def pct(x: np.ndarray, q: float) -> float | None:
            return float(np.percentile(x, q)) if x.size else None

        return {
            "goals": len(rows),
            "reached": len(reached),
            "within_tolerance": int((err <= tolerance_m * 1e3).sum()),
            "true_error_mm": {"p50": pct(err, 50), "p90": pct(err, 90), "max": pct(err, 100)},
            "time_to_reached_s": {"p50": pct(dt, 50), "max": pct(dt, 100)},
        }

    return {
        "first": group([g for g in goals if g["index"] == 0]),
        "later": group([g for g in goals if g["index"] > 0]),
        "all": group(goals),
    }


def markdown(figures: dict[str, Any], tolerance_m: float) -> str:
    """The summary as a markdown table (first goal of each run, later goals, all)."""

    def mm(x: float | None) -> str:
        return "-" if x is None else f"{x:.2f}"

    s = figures["summary"]
    lines = [
        f"| goals | reached | true error <= {tolerance_m * 1e3:g} mm {figures['settle_s']:g} s after "
        "goal_reached | true error p50 / p90 / max [mm] | time to goal_reached p50 / max [s] |",
        "|---|---|---|---|---|",
    ]
    for key, label in (("first", "first goal of a run"), ("later", "later goals"), ("all", "all")):
        g = s[key]
        e, t = g["true_error_mm"], g["time_to_reached_s"]
        lines.append(
            f"| {label}: {g['goals']} | {g['reached']} | {g['within_tolerance']} | "
            f"{mm(e['p50'])} / {mm(e['p90'])} / {mm(e['max'])} | {mm(t['p50'])} / {mm(t['max'])} |"
        )
    est = figures["estimates"]
    rates = ", ".join(f"{e['rate_hz']:.1f}" for e in est)
    ages = ", ".join(mm(e["age_ms_p50"]) for e in est)
    lines.append(
        f"\nTracker estimates received per run [Hz]: {rates}; their age on arrival (now minus "
        f"the image stamp), p50 [ms]: {ages}.\n\n`{figures['command']}`; wall time "
        f"{figures['wall_time_s']:.0f} s."
    )
    return "\n".join(lines)


def run_once(cfg: ClosedLoopConfig, out: Path, run: int, rng: np.random.Generator) -> dict:
    """One fresh start of the processes: its goals, and the rate and age of the estimates."""
    campaign_cfg, _ = load_campaign(processes=frozenset(NODES))
    mock = load_yaml("mock_psm", node="mock_psm")
    campaign_cfg = dataclasses.replace(
        campaign_cfg, relayed={}, camera_rate_hz=float(mock["camera_rate_hz"])
    )
    c = Campaign(campaign_cfg, out / f"run_{run}")
    p = c.probe
    goals: list[dict] = []
    try:
        t_start = p.now()
        for name in PROCESSES:
            c.system.start(name)

        def armed() -> bool:
            return p.console.enable_and_home() and p.tip() is not None and not c.system.dead()

        if not c.spin(cfg.ready_timeout_s, armed):
            raise RcmError(f"run {run}: arm not ready in {cfg.ready_timeout_s} s: {p.arm_state}")
        c.spin(max(0.0, t_start + cfg.first_goal_after_s - p.now()))
        T_ref = np.array(p.tip())
        lo, hi = cfg.goal_distance_m
        for index in range(cfg.goals_per_run):
            T_goal = goal_in_view(
                rng, T_ref, lo, hi, c.camera, cfg.goal_image_margin_px, cfg.goal_draws
            )
            n_status = len(p.status_log)
            p.send_goal(T_goal)
            t_goal = p.now()

            ok = c.spin(cfg.reach_timeout_s, lambda n_status=n_status: p.reached_after(n_status))
            t_reached = p.reached_since if ok else None
            if ok:
                c.spin(cfg.settle_s)
            tip = p.tip()
            err = None if tip is None else float(np.linalg.norm(tip[:3, 3] - T_goal[:3, 3]))
            goals.append(
                {
                    "run": run,
                    "index": index,
                    "sent_after_start_s": t_goal - t_start,
                    "reached": ok,
                    "time_to_reached_s": None if t_reached is None else t_reached - t_goal,
                    "true_error_mm": None if err is None or not ok else err * 1e3,
                    "status": p.status,
                }
            )
            print(json.dumps(goals[-1]), flush=True)
        t_end = p.now()
    finally:
        c.close()
    log = np.array([x for x in p.lumped_log if x[0] >= t_start], dtype=np.float64).reshape(-1, 2)
    estimates = {
        "rate_hz": float(len(log) / (t_end - t_start)) if len(log) else 0.0,
        "age_ms_p50": float(np.median(log[:, 0] - log[:, 1]) * 1e3) if len(log) else None,
        "age_ms_p90": float(np.percentile(log[:, 0] - log[:, 1], 90) * 1e3) if len(log) else None,
    }
    return {"run": run, "goals": goals, "estimates": estimates}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="rcm-bench-closed-loop", description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("out/closed_loop"), help="logs per run")
    ap.add_argument("--json", type=Path, default=None, help="write the figures here")
    ap.add_argument("--md", type=Path, default=None, help="write the markdown table here")
    ap.add_argument("--runs", type=int, default=None, help="override closed_loop.runs")
    argv = sys.argv[1:] if argv is None else argv
    args = ap.parse_args(argv)
    data = load_yaml("closed_loop")["closed_loop"]
    if args.runs is not None:
        data = {**data, "runs": args.runs}
    cfg = from_mapping(ClosedLoopConfig, data, "closed_loop")
    rng = np.random.default_rng(cfg.seed)
    t0 = time.monotonic()
    runs = [run_once(cfg, args.out, run, rng) for run in range(cfg.runs)]
    goals = [g for r in runs for g in r["goals"]]
    figures = {
        "command": " ".join(["rcm-bench-closed-loop", *argv]),
        "settle_s": cfg.settle_s,
        "tolerance_m": cfg.tolerance_m,
        "goals": goals,
        "estimates": [r["estimates"] for r in runs],
        "summary": summarise(goals, cfg.tolerance_m),
        "wall_time_s": time.monotonic() - t0,
    }
    table = markdown(figures, cfg.tolerance_m)
    print(table)
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(figures, indent=2) + "\n")
    if args.md is not None:
        args.md.parent.mkdir(parents=True, exist_ok=True)
        args.md.write_text(table + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
