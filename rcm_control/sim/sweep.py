"""Sweeps beyond the paper: the Section V-A protocol with one more factor (``rcm-bench-study --sweep``).

A sweep (``sweeps`` in ``config/benchmark.yaml``) runs one study over error levels for some
methods and, for each value of its factor, degrades one thing: the lumped-error estimate
(``noise_scale``: noise in multiples of the tracker bench's figures; ``latency_steps``;
``period_steps``), the out-of-view readings (``cable_scale``: hysteresis and drift) or the robot
(``arm``: another arm and its tool; ``tool``: another tool on the
default arm). The episode samples are those of
the protocol (seeded by seed, study, level, episode), so the factor is the only difference
between the values. :func:`summarise` condenses the rows into the JSON behind the docs' table
and figure.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from rcm_control.config import load_yaml, require
from rcm_control.exceptions import ConfigError
from rcm_control.kinematics import PsmKinematics
from rcm_control.sim.batch import WorkItem, plan
from rcm_control.sim.protocol import STUDIES, CableErrors, ProtocolConfig, TrackerErrors
from rcm_control.stability import tau_for
from rcm_control.validation import require_range

FACTORS = ("noise_scale", "latency_steps", "period_steps", "arm", "tool", "cable_scale")
_INT_FACTORS = ("latency_steps", "period_steps")


@dataclass(frozen=True)
class Sweep:
    """One sweep of ``config/benchmark.yaml`` (units in the field names)."""

    name: str
    title: str
    study: str
    methods: tuple[str, ...]
    levels_percent: tuple[float, ...]
    episodes: int
    factor: str
    values: tuple[Any, ...]
    quick_values: tuple[Any, ...]
    quick_levels_percent: tuple[float, ...]
    quick_episodes: int
    position_noise_m: float = 0.0
    rotation_noise_rad: float = 0.0
    tools: tuple[tuple[str, str], ...] = ()
    cable_1: CableErrors = field(default_factory=CableErrors)

    def cable(self, value: Any) -> CableErrors:
        """The joint-reading errors at one factor value (``cable_scale``: multiples of cable_1)."""
        if self.factor != "cable_scale":
            return CableErrors()
        v = float(value)
        return CableErrors(
            tuple(v * x for x in self.cable_1.hysteresis),
            tuple(v * x for x in self.cable_1.drift_per_s),
        )

    def tracker(self, value: Any) -> TrackerErrors:
        """The estimate's imperfections at one factor value."""
        if self.factor == "noise_scale":
            return TrackerErrors(
                position_noise_m=float(value) * self.position_noise_m,
                rotation_noise_rad=float(value) * self.rotation_noise_rad,
            )
        if self.factor == "latency_steps":
            return TrackerErrors(latency_steps=int(value))
        if self.factor == "period_steps":
            return TrackerErrors(period_steps=int(value))
        return TrackerErrors()

    def arm_tool(self, value: Any) -> tuple[str | None, str | None]:
        """The arm and tool at one factor value (None: config/kinematics.yaml)."""
        if self.factor == "tool":
            return None, str(value)
        if self.factor != "arm":
            return None, None
        return str(value), dict(self.tools)[str(value)]

    def items(
        self, seed: int, jobs: int, min_chunk_episodes: int, quick: bool = False
    ) -> list[WorkItem]:
        """The work items of every factor value (``quick``: the small variant)."""
        values = self.quick_values if quick else self.values
        levels = self.quick_levels_percent if quick else self.levels_percent
        episodes = self.quick_episodes if quick else self.episodes
        out: list[WorkItem] = []
        for v in values:
            arm, tool = self.arm_tool(v)
            for it in plan(
                [self.study], self.methods, levels, episodes, seed, jobs, min_chunk_episodes
            ):
                out.append(
                    WorkItem(
                        it.study,
                        it.method,
                        it.levels_percent,
                        it.episodes,
                        it.seed,
                        arm,
                        tool,
                        self.tracker(v),
                        self.cable(v),
                        ((self.factor, v),),
                    )
                )
        return out


def load_sweeps(name: str = "benchmark") -> dict[str, Sweep]:
    """The ``sweeps`` section of ``config/<name>.yaml``.

    Raises:
        ConfigError: a value is missing or out of range.
    """
    data = load_yaml(name)
    proto = ProtocolConfig.from_yaml(name)
    known = {m.name for m in proto.methods}
    out = {}
    for sname, d in require(data, "sweeps", name).items():
        where = f"sweeps.{sname}"
        study = str(require(d, "study", where))
        if study not in STUDIES:
            raise ConfigError(f"{where}.study", study, f"must be one of {STUDIES}")
        factor = str(require(d, "factor", where))
        if factor not in FACTORS:
            raise ConfigError(f"{where}.factor", factor, f"must be one of {FACTORS}")
        methods = tuple(str(m) for m in require(d, "methods", where))
        if not methods or any(m not in known for m in methods):
            raise ConfigError(f"{where}.methods", methods, f"must be a subset of {sorted(known)}")

        def vals(
            key: str, where: str = where, factor: str = factor, d: Any = d
        ) -> tuple[Any, ...]:
            v = tuple(require(d, key, where))
            if not v:
                raise ConfigError(f"{where}.{key}", v, "must not be empty")
            if factor in _INT_FACTORS and any(
                isinstance(x, bool) or not isinstance(x, int) or x < 0 for x in v
            ):
                raise ConfigError(f"{where}.{key}", v, "must be integers >= 0")
            if factor in ("noise_scale", "cable_scale"):
                v = tuple(require_range(f"{where}.{key}", x, 0.0) for x in v)
            return v

        def levels(key: str, where: str = where, d: Any = d) -> tuple[float, ...]:
            return tuple(
                require_range(f"{where}.{key}", x, 0.0, 100.0) for x in require(d, key, where)
            )

        def count(key: str, where: str = where, d: Any = d) -> int:
            v = require(d, key, where)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ConfigError(f"{where}.{key}", v, "must be an integer >= 1")
            return v

        tools = tuple((str(k), str(v)) for k, v in (d.get("tools") or {}).items())
        values, quick_values = vals("values"), vals("quick_values")
        if factor == "arm":
            missing = [v for v in (*values, *quick_values) if str(v) not in dict(tools)]
            if missing:
                raise ConfigError(f"{where}.tools", missing, "every arm needs its tool")
        noise = d.get("noise_scale_1") or {}
        cab = d.get("cable_scale_1") or {}

        def per_joint(
            key: str, suffix: str, where: str = where, cab: Any = cab
        ) -> tuple[float, ...]:
            """yaw/pitch/roll in deg, insertion in mm (``suffix``: "" or "_per_s") -> rad, m."""
            part = cab.get(key) or {}
            out = []
            for j in ("yaw", "pitch", "insertion", "roll"):
                name = f"{j}_{'mm' if j == 'insertion' else 'deg'}{suffix}"
                x = require_range(f"{where}.cable_scale_1.{key}.{name}", part.get(name, 0.0), 0.0)
                out.append(1e-3 * x if j == "insertion" else math.radians(x))
            return tuple(out)

        out[str(sname)] = Sweep(
            name=str(sname),
            title=str(require(d, "title", where)),
            study=study,
            methods=methods,
            levels_percent=levels("levels_percent"),
            episodes=count("episodes"),
            factor=factor,
            values=values,
            quick_values=quick_values,
            quick_levels_percent=levels("quick_levels_percent"),
            quick_episodes=count("quick_episodes"),
            position_noise_m=1e-3
            * require_range(
                f"{where}.noise_scale_1.position_mm", noise.get("position_mm", 0.0), 0.0
            ),
            rotation_noise_rad=math.radians(
                require_range(
                    f"{where}.noise_scale_1.rotation_deg", noise.get("rotation_deg", 0.0), 0.0
                )
            ),
            tools=tools,
            cable_1=CableErrors(per_joint("hysteresis", ""), per_joint("drift", "_per_s")),
        )
    return out


def tau_deg(sweep: Sweep, value: Any) -> float:
    """Tau [deg] of the arm at one factor value."""
    arm, tool = sweep.arm_tool(value)
    return math.degrees(tau_for(PsmKinematics.from_config(arm, tool)))


def summarise(
    rows: Sequence[dict[str, Any]], sweep: Sweep, proto: ProtocolConfig
) -> dict[str, Any]:
    """Per (factor value, method, level): medians of the final errors, converged share, |e4|/tau.

    ``stable_at_goal_percent``: the share of episodes whose goal (true, read) pair lies in the set
    where eq. 13 is proven stable (:func:`rcm_control.stability.stable_pair`).
    """
    roll_max_deg = math.degrees(proto.e_max[3])
    cells = []
    values = sorted({r[sweep.factor] for r in rows}, key=lambda v: (str(type(v)), v))
    taus = {str(v): tau_deg(sweep, v) for v in values}
    for v in values:
        for m in sweep.methods:
            for lv in sorted({r["level_percent"] for r in rows}):
                mine = [
                    r
                    for r in rows
                    if r[sweep.factor] == v and r["controller"] == m and r["level_percent"] == lv
                ]
                if not mine:
                    continue
                e4 = lv / 100.0 * roll_max_deg
                cells.append(
                    {
                        "value": v,
                        "method": m,
                        "level_percent": lv,
                        "roll_error_deg": round(e4, 4),
                        "roll_error_over_tau": round(e4 / taus[str(v)], 4),
                        "n": len(mine),
                        "final_pos_mm": float(np.median([r["final_pos_mm"] for r in mine])),
                        "final_ori_deg": float(np.median([r["final_ori_deg"] for r in mine])),
                        "converged_percent": round(
                            100.0 * sum(bool(r["converged"]) for r in mine) / len(mine), 2
                        ),
                        "median_steps": float(np.median([r["steps"] for r in mine])),
                        "stable_at_goal_percent": round(
                            100.0
                            * sum(r["stable_at_goal"] in (True, "True") for r in mine)
                            / len(mine),
                            2,
                        ),
                    }
                )
    return {
        "sweep": sweep.name,
        "title": sweep.title,
        "study": sweep.study,
        "factor": sweep.factor,
        "methods": {m.name: m.label for m in proto.methods if m.name in sweep.methods},
        "tau_deg": {k: round(t, 3) for k, t in taus.items()},
        "threshold_percent": proto.threshold_percent,
        "cells": cells,
    }


def plot_sweep(data: dict[str, Any], path: Path) -> None:
    """Converged share and median final position error vs |e4|/tau, one line per factor value."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    methods = list(data["methods"])
    fig, axes = plt.subplots(2, len(methods), figsize=(5 * len(methods), 6.5), squeeze=False)
    values = []
    for c in data["cells"]:
        if c["value"] not in values:
            values.append(c["value"])
    for j, m in enumerate(methods):
        for v in values:
            cs = [c for c in data["cells"] if c["method"] == m and c["value"] == v]
            x = [c["roll_error_over_tau"] for c in cs]
            axes[0, j].plot(x, [c["converged_percent"] for c in cs], marker="o", label=str(v))
            axes[1, j].semilogy(
                x, [max(c["final_pos_mm"], 1e-3) for c in cs], marker="o", label=str(v)
            )
        for i in range(2):
            axes[i, j].axvline(1.0, color="k", ls="--", lw=0.8)
            axes[i, j].grid(alpha=0.3)
        axes[0, j].set_title(f"{data['methods'][m]}")
        axes[0, j].set_ylabel("converged episodes [%]")
        axes[1, j].set_ylabel("median final position error [mm]")
        axes[1, j].set_xlabel("|e4| / tau (dashed: the bound)")
    axes[0, 0].legend(title=data["factor"], fontsize=8)
    fig.suptitle(data["title"])
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    plt.close(fig)
