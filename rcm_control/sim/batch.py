"""Parallel batched runner of the Section V-A protocol (the paper's simulation study).

Work is split into (study, method, chunk of levels) items, each a batched rollout
(:func:`rcm_control.sim.protocol.rollout`), run in worker processes. Episode samples depend only
on (seed, study, level, episode), so the results do not depend on the split or on ``jobs``.
The rows go to :mod:`rcm_control.sim.report`; the command is ``rcm-bench-study``.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from multiprocessing import get_context
from typing import Any

import numpy as np

from rcm_control.controllers import ControllerConfig
from rcm_control.kinematics import PsmKinematics
from rcm_control.safety import SafetyLimits
from rcm_control.sim.protocol import (
    STUDIES,
    CableErrors,
    ProtocolConfig,
    TrackerErrors,
    make_episodes,
    rollout,
)
from rcm_control.sim.report import CSV_FIELDS
from rcm_control.stability import stable_pair

_MIN_TIME_S = 1e-9
#: Row keys of every run; a sweep adds its factors (sorted by them first).
_CSV_CORE = frozenset((*CSV_FIELDS, "stable_at_goal"))


@dataclass(frozen=True)
class WorkItem:
    """One batched rollout: a study, a method, some levels [%], the episode count and seed."""

    study: str
    method: str
    levels_percent: tuple[float, ...]
    episodes: int
    seed: int
    arm: str | None = None
    tool: str | None = None
    tracker: TrackerErrors = dataclasses.field(default_factory=TrackerErrors)
    cable: CableErrors = dataclasses.field(default_factory=CableErrors)
    #: Extra CSV columns of a sweep (factor name -> value), copied into every row.
    factors: tuple[tuple[str, Any], ...] = ()


@dataclass(frozen=True)
class BenchmarkResult:
    """All episode rows plus run statistics."""

    rows: list[dict[str, Any]]
    controller_steps: int
    wall_time_s: float
    jobs: int

    @property
    def steps_per_second(self) -> float:
        """Controller steps per wall-clock second (all processes together)."""
        return self.controller_steps / max(self.wall_time_s, _MIN_TIME_S)


def run_item(item: WorkItem) -> tuple[list[dict[str, Any]], int]:
    """Run one work item (in a worker process); returns its CSV rows and controller steps."""
    kin = PsmKinematics.from_config(item.arm, item.tool)
    proto = dataclasses.replace(ProtocolConfig.from_yaml(), seed=item.seed)
    ctrl = ControllerConfig.from_yaml()
    limits = SafetyLimits.from_yaml(kin)
    episodes = make_episodes(kin, proto, item.study, item.levels_percent, item.episodes)
    res = rollout(
        kin,
        item.study,
        proto.method(item.method),
        episodes,
        proto,
        ctrl,
        limits,
        item.tracker,
        item.cable,
    )
    rows = [
        {
            "study": item.study,
            "controller": item.method,
            "level_percent": round(float(episodes.level_percent[i]), 6),
            "episode": int(episodes.index[i]),
            "final_pos_mm": float(res.final_pos_mm[i]),
            "final_ori_deg": float(res.final_ori_deg[i]),
            "track_pos_mm": float(res.track_pos_mm[i]),
            "track_ori_deg": float(res.track_ori_deg[i]),
            "converged": bool(res.converged[i]),
            "steps": int(res.steps[i]),
            **dict(item.factors),
        }
        for i in range(len(episodes.index))
    ]
    if (
        item.factors
    ):  # sweeps: whether the goal's (true, read) pair lies in the stable set of eq. 21
        for i, r in enumerate(rows):
            r["stable_at_goal"] = stable_pair(
                kin, episodes.q_end[i], episodes.q_end[i] - episodes.bias[i]
            )
    return rows, res.controller_steps


def plan(
    studies: Sequence[str],
    methods: Sequence[str],
    levels_percent: Sequence[float],
    episodes: int,
    seed: int,
    jobs: int,
    min_chunk_episodes: int,
    arm: str | None = None,
    tool: str | None = None,
) -> list[WorkItem]:
    """Split the run into work items.

    Each (study, method) becomes up to ``jobs`` chunks of levels holding at least
    ``min_chunk_episodes`` episodes (big batches amortise numpy overheads).
    """
    n_chunks = max(
        1, min(jobs, len(levels_percent), len(levels_percent) * episodes // min_chunk_episodes)
    )
    chunks = [
        tuple(c.tolist()) for c in np.array_split(np.array(levels_percent, dtype=float), n_chunks)
    ]
    # The IK methods are the expensive ones: start them first so the pool's tail is short.
    order = sorted(methods, key=lambda m: 0 if m.startswith("ik") else 1)
    return [
        WorkItem(s, m, c, episodes, seed, arm, tool)
        for m in order
        for s in studies
        for c in chunks
    ]


def run_benchmark(
    items: list[WorkItem],
    jobs: int = 1,
    progress: Callable[[int], None] | None = None,
) -> BenchmarkResult:
    """Run the work items on ``jobs`` processes (1: in this process); ``progress(n_done_rows)``."""
    t0 = time.perf_counter()
    rows: list[dict[str, Any]] = []
    steps = 0
    if jobs <= 1:
        for item in items:
            r, s = run_item(item)
            rows += r
            steps += s
            if progress:
                progress(len(r))
    else:
        with ProcessPoolExecutor(max_workers=jobs, mp_context=get_context("fork")) as pool:
            for r, s in pool.map(run_item, items):
                rows += r
                steps += s
                if progress:
                    progress(len(r))
    rows.sort(
        key=lambda r: (
            tuple(str(r[k]) for k in sorted(r) if k not in _CSV_CORE),
            STUDIES.index(r["study"]),
            r["controller"],
            r["level_percent"],
            r["episode"],
        )
    )
    return BenchmarkResult(rows, steps, time.perf_counter() - t0, jobs)
