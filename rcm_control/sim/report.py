"""Report of the paper's simulation study: results CSV, Tables I/II, claims and the figure.

Rows come from :func:`rcm_control.sim.batch.run_benchmark` (one per episode, :data:`CSV_FIELDS`).
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from rcm_control.config import load_yaml, require
from rcm_control.exceptions import ConfigError
from rcm_control.sim.protocol import STUDIES, ProtocolConfig
from rcm_control.validation import require_range

CSV_FIELDS = (
    "study",
    "controller",
    "level_percent",
    "episode",
    "final_pos_mm",
    "final_ori_deg",
    "track_pos_mm",
    "track_ori_deg",
    "converged",
    "steps",
)
METRICS = ("final_pos_mm", "final_ori_deg", "track_pos_mm", "track_ori_deg")
#: Levels [%] closer than this are the same level.
LEVEL_TOL = 1e-6
STUDY_TITLES = {
    "out_of_view": "Table I: out-of-view chain (goal = link-4 pose)",
    "full": "Table II: full chain (goal = tool-tip pose)",
}


@dataclass(frozen=True)
class ReportConfig:
    """Report settings (``report`` and ``quick`` sections of ``config/benchmark.yaml``)."""

    min_chunk_episodes: int
    differ_relative: float
    differ_absolute_mm: float
    differ_absolute_deg: float
    baseline_fail_mm: float
    quick_episodes: int
    quick_levels_percent: tuple[float, ...]

    @classmethod
    def from_yaml(cls, name: str = "benchmark") -> ReportConfig:
        """Load and validate.

        Raises:
            ConfigError: missing or out-of-range value.
        """
        data = load_yaml(name)
        r, q = require(data, "report", name), require(data, "quick", name)
        chunks, eps = require(r, "min_chunk_episodes", "report"), require(q, "episodes", "quick")
        for key, v in (("report.min_chunk_episodes", chunks), ("quick.episodes", eps)):
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ConfigError(key, v, "must be an integer >= 1")
        return cls(
            min_chunk_episodes=chunks,
            differ_relative=require_range(
                "report.differ_relative", require(r, "differ_relative", "report"), 0.0
            ),
            differ_absolute_mm=require_range(
                "report.differ_absolute_mm", require(r, "differ_absolute_mm", "report"), 0.0
            ),
            differ_absolute_deg=require_range(
                "report.differ_absolute_deg", require(r, "differ_absolute_deg", "report"), 0.0
            ),
            baseline_fail_mm=require_range(
                "report.baseline_fail_mm", require(r, "baseline_fail_mm", "report"), 0.0
            ),
            quick_episodes=eps,
            quick_levels_percent=tuple(
                require_range("quick.levels_percent", x, 0.0, 100.0)
                for x in require(q, "levels_percent", "quick")
            ),
        )


def write_csv(rows: list[dict[str, Any]], path: Path, extra: tuple[str, ...] = ()) -> None:
    """Write ``results.csv`` (one row per episode, :data:`CSV_FIELDS` plus ``extra`` columns)."""
    fields = (*CSV_FIELDS, *extra)
    with path.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=fields)
        w.writeheader()
        for r in rows:
            w.writerow({k: (f"{r[k]:.6g}" if isinstance(r[k], float) else r[k]) for k in fields})


def read_csv(path: Path) -> list[dict[str, Any]]:
    """Read a ``results.csv`` back (types restored)."""
    out = []
    with path.open() as f:
        for r in csv.DictReader(f):
            row: dict[str, Any] = dict(r)
            for k in ("level_percent", *METRICS):
                row[k] = float(r[k])
            row["episode"], row["steps"] = int(r["episode"]), int(r["steps"])
            row["converged"] = r["converged"] == "True"
            out.append(row)
    return out


_CELL_INDEX: list[Any] = [
    None,
    {},
]  # [rows the index was built for, {(study, method, level): rows}]


def cell(
    rows: list[dict[str, Any]], study: str, method: str, level: float
) -> list[dict[str, Any]]:
    """The rows of one (study, method, level) cell (indexed once per rows list)."""
    if _CELL_INDEX[0] is not rows:
        index: dict[tuple[str, str, float], list[dict[str, Any]]] = {}
        for r in rows:
            key = (r["study"], r["controller"], round(r["level_percent"] / LEVEL_TOL))
            index.setdefault(key, []).append(r)
        _CELL_INDEX[0], _CELL_INDEX[1] = rows, index
    return _CELL_INDEX[1].get((study, method, round(level / LEVEL_TOL)), [])


def stats(
    rows: list[dict[str, Any]], study: str, method: str, level: float, metric: str
) -> tuple[float, float] | None:
    """(median, IQR/2) of ``metric`` over the episodes of one cell; None when there are none."""
    vals = np.array([r[metric] for r in cell(rows, study, method, level)])
    if vals.size == 0:
        return None
    q1, med, q3 = np.percentile(vals, [25, 50, 75])
    return float(med), float(0.5 * (q3 - q1))


def levels_of(rows: list[dict[str, Any]]) -> list[float]:
    """Sorted distinct levels [%] in the rows."""
    return sorted({r["level_percent"] for r in rows})


# ---------------------------------------------------------------------- report
METRIC_ROWS = (
    ("Pos.(mm)", "final_pos_mm", "track_pos_mm"),
    ("Ori.(deg)", "final_ori_deg", "track_ori_deg"),
)

#: Why our numbers differ from the paper's, per (study, method, kind); kind "final" or "track".
#: Written after inspecting the committed full run (docs/benchmark); used when a cell differs.
_IK_BEST_FIT = (
    "Our IK returns the least-squares best fit of the erroneous 4-DoF chain when the goal lies "
    "outside its workspace, and moving alpha of the way to that best fit every step acts like a "
    "damped resolved-rate step: its fixed point satisfies J~^T W r = 0, which for a goal the true "
    "chain can reach is the goal itself, so it converges and tracks like RR. The paper's large IK "
    "errors fit a solver whose unconverged answers are unusable: our 'hold on failure' policy, which "
    "refuses them, fails at every non-zero level. How the paper's private IK treated an unconverged "
    "solve is not stated (PyTorch Kinematics, which the paper uses, restarts IK from random "
    "configurations, so an unconverged answer may jump between branches; an untested hypothesis)."
)
_AT_THRESHOLD = (
    "83.3% puts |e_4| at 75 deg, at the stability bound (tau = 75.6 deg for these pitch limits), "
    "where outcomes are bimodal (the paper's IQR/2 there is 10 mm), so the median of a single "
    "level can fall on either side (see the convergence table and the neighbouring grid levels in "
    "error_vs_level.png). At 100% neither converges and the step-600 error of an oscillating "
    "controller depends on the sampled goals and joint limits."
)
EXPLANATIONS: dict[tuple[str, str, str], str] = {
    ("out_of_view", "ik", "track"): _IK_BEST_FIT,
    ("out_of_view", "ik", "final"): _IK_BEST_FIT,
    ("out_of_view", "rr", "final"): _AT_THRESHOLD,
    ("full", "rr", "final"): _AT_THRESHOLD,
    ("full", "ik", "final"): _AT_THRESHOLD,
    ("out_of_view", "rr", "track"): (
        "Our link-4 orientation tracking error is larger at low levels because start and end rolls "
        "are sampled over +-180 deg (the paper gives no range), so the slerped goal turns the shaft "
        "fast during its 60 moving steps; the position tracking errors agree with the paper."
    ),
}

#: Generic reasons shared by every method.
GENERIC_TRACK = (
    "RMS tracking errors depend on the unpublished details of the goal sampling (how far start and "
    "end poses lie apart, the roll range) and on our step/velocity-limit settings, so only their "
    "trend with the error level is comparable."
)
GENERIC_FINAL = (
    "Past the threshold (and for the baseline at every non-zero level) the final error measures how "
    "far a diverged or oscillating controller happens to be at step 600, which depends on the joint "
    "limits and on the sampled goals rather than on the control law."
)


def _fmt(cell: tuple[float, float] | None) -> str:
    return "n/a" if cell is None else f"{cell[0]:.1f}±{cell[1]:.1f}"


def _paper_cell(
    proto: ProtocolConfig, study: str, method: str, metric: str, level: float
) -> tuple[float, float] | None:
    table = proto.paper.get(study, {}).get(method, {}).get(metric)
    if table is None:
        return None
    for lv, val in zip(proto.table_levels_percent, table, strict=False):
        if abs(lv - level) < LEVEL_TOL:
            return float(val[0]), float(val[1])
    return None


def _differs(
    ours: tuple[float, float], paper: tuple[float, float], metric: str, rep: ReportConfig
) -> bool:
    absolute = rep.differ_absolute_mm if metric.endswith("_mm") else rep.differ_absolute_deg
    d = abs(ours[0] - paper[0])
    return d > absolute and d > rep.differ_relative * abs(paper[0])


def converged_median(
    rows: list[dict[str, Any]], study: str, method: str, level: float, proto: ProtocolConfig
) -> bool | None:
    """Whether the median final errors of a cell are below the "converges" thresholds."""
    p, o = (
        stats(rows, study, method, level, "final_pos_mm"),
        stats(rows, study, method, level, "final_ori_deg"),
    )
    if p is None or o is None:
        return None
    return p[0] <= proto.converged_median_mm and o[0] <= proto.converged_median_deg


def claims(rows: list[dict[str, Any]], proto: ProtocolConfig, rep: ReportConfig) -> list[str]:
    """Sentences checking the four claims of the paper's Section V-A against the rows."""
    out = []
    levels = levels_of(rows)
    below = [lv for lv in levels if lv < proto.threshold_percent - LEVEL_TOL]
    above = [lv for lv in levels if lv > proto.threshold_percent + LEVEL_TOL]
    present = {(r["study"], r["controller"]) for r in rows}
    for study in STUDIES:
        if (study, "rr") not in present:
            continue
        ok = [lv for lv in below if converged_median(rows, study, "rr", lv, proto)]
        bad = [lv for lv in below if lv not in ok]
        worst = (
            max((stats(rows, study, "rr", lv, "final_pos_mm") or (0.0, 0.0))[0] for lv in below)
            if below
            else float("nan")
        )
        past = [stats(rows, study, "rr", lv, "final_pos_mm") for lv in above]
        past_txt = (
            ", ".join(f"{lv:g}%: {c[0]:.1f} mm" for lv, c in zip(above, past, strict=True) if c)
            or "no level run"
        )
        verdict = "REPRODUCED" if not bad else "NOT REPRODUCED"
        out.append(
            f"**RR converges below the threshold ({study}): {verdict}.** Median final error within "
            f"{proto.converged_median_mm:g} mm / {proto.converged_median_deg:g} deg "
            f"at {len(ok)} of {len(below)} levels "
            f"below {proto.threshold_percent:g}% (largest median {worst:.2f} mm"
            + (f"; not at {', '.join(f'{lv:g}%' for lv in bad)}" if bad else "")
            + f"). Past the threshold the median final position error is {past_txt}."
        )
    for study in STUDIES:
        if (study, "baseline") not in present:
            continue
        first = proto.table_levels_percent[1] if len(proto.table_levels_percent) > 1 else 0.0
        from_33 = [lv for lv in levels if lv >= first - LEVEL_TOL]
        med = [
            (lv, (stats(rows, study, "baseline", lv, "final_pos_mm") or (0.0, 0.0))[0])
            for lv in from_33
        ]
        fails = all(m > rep.baseline_fail_mm for _, m in med)
        lo = min((m for _, m in med), default=float("nan"))
        out.append(
            f"**Baseline fails from 33% on ({study}): {'REPRODUCED' if fails else 'NOT REPRODUCED'}.** "
            f"Smallest median final error at levels >= 33%: {lo:.1f} mm "
            f"(failure means > {rep.baseline_fail_mm:g} mm)."
        )
    if ("full", "ik") in present and ("full", "rr") in present:
        both = [
            lv
            for lv in below
            if converged_median(rows, "full", "ik", lv, proto)
            and converged_median(rows, "full", "rr", lv, proto)
        ]
        diffs = [
            abs(
                (stats(rows, "full", "ik", lv, m) or (0, 0))[0]
                - (stats(rows, "full", "rr", lv, m) or (0, 0))[0]
            )
            for lv in below
            for m in ("track_pos_mm",)
        ]
        out.append(
            "**IK matches RR on the full chain below the threshold: "
            f"{'REPRODUCED' if len(both) == len(below) else 'PARTLY'}.** "
            f"Both converge (median) at {len(both)} of {len(below)} levels; "
            "the median RMS tracking errors differ by at most "
            f"{max(diffs, default=float('nan')):.1f} mm."
        )
    for method in ("ik", "ik_hold"):
        if ("out_of_view", method) not in present:
            continue
        nonzero = [lv for lv in below if lv > 0.0]
        fail = [
            lv for lv in nonzero if not converged_median(rows, "out_of_view", method, lv, proto)
        ]
        conv_rate = np.mean(
            [
                r["converged"]
                for r in rows
                if r["study"] == "out_of_view"
                and r["controller"] == method
                and 0.0 < r["level_percent"] < proto.threshold_percent
            ]
        )
        rr_rate = (
            np.mean(
                [
                    r["converged"]
                    for r in rows
                    if r["study"] == "out_of_view"
                    and r["controller"] == "rr"
                    and 0.0 < r["level_percent"] < proto.threshold_percent
                ]
            )
            if ("out_of_view", "rr") in present
            else float("nan")
        )
        label = proto.method(method).label
        out.append(
            f"**IK fails on the under-actuated out-of-view chain, {label}: "
            f"{'REPRODUCED' if len(fail) > len(nonzero) / 2 else 'NOT REPRODUCED'}.** "
            f"Median final error not converged at {len(fail)} of {len(nonzero)} non-zero levels "
            f"below the threshold; {100 * conv_rate:.0f}% of those episodes converge "
            f"(RR: {100 * rr_rate:.0f}%)."
        )
    return out


def write_summary(
    rows: list[dict[str, Any]],
    proto: ProtocolConfig,
    rep: ReportConfig,
    path: Path,
    header: list[str],
) -> None:
    """Write ``summary.md``: Tables I/II (ours [paper]), convergence rates, claims, differences."""
    levels = levels_of(rows)
    tl = proto.table_levels_percent
    methods = [m for m in proto.methods if any(r["controller"] == m.name for r in rows)]
    lines = ["# Simulation study of paper Section V-A, reproduced", "", *header, ""]
    lines += [
        "Cells: ours as median ± IQR/2 over the episodes of a level, the paper's value in brackets. "
        f"Levels are percent of e_max; the threshold {proto.threshold_percent:g}% "
        "is where |e_4| reaches tau = 75 deg.",
        "",
    ]
    differences: list[str] = []
    for study in STUDIES:
        if not any(r["study"] == study for r in rows):
            continue
        lines += [f"## {STUDY_TITLES[study]}", ""]
        head = (
            "| Method | Metric | "
            + " | ".join(f"Final {lv:g}%" for lv in tl)
            + " | "
            + " | ".join(f"Track {lv:g}%" for lv in tl)
            + " |"
        )
        lines += [head, "|" + "---|" * (2 + 2 * len(tl))]
        for m in methods:
            for label, fm, tm in METRIC_ROWS:
                cells = []
                for metric in (fm, tm):
                    for lv in tl:
                        ours, paper = (
                            stats(rows, study, m.name, lv, metric),
                            _paper_cell(proto, study, m.name, metric, lv),
                        )
                        cells.append(_fmt(ours) + (f" [{_fmt(paper)}]" if paper else ""))
                        if ours and paper and _differs(ours, paper, metric, rep):
                            differences.append(
                                f"{study}|{m.name}|{metric}|{lv:g}|{_fmt(ours)}|{_fmt(paper)}"
                            )
                lines.append(f"| {m.label} | {label} | " + " | ".join(cells) + " |")
        lines += [
            "",
            f"Converged episodes (within {1e3 * proto.converged_position_m:g} mm and "
            f"{math.degrees(proto.converged_rotation_rad):g} deg), percent:",
            "",
        ]
        lines += [
            "| Method | " + " | ".join(f"{lv:g}%" for lv in tl) + " |",
            "|" + "---|" * (1 + len(tl)),
        ]
        for m in methods:
            rates = []
            for lv in tl:
                c = [r["converged"] for r in cell(rows, study, m.name, lv)]
                rates.append(f"{100 * np.mean(c):.0f}" if c else "n/a")
            lines.append(f"| {m.label} | " + " | ".join(rates) + " |")
        lines.append("")
    lines += ["## The paper's claims", ""] + [f"- {c}" for c in claims(rows, proto, rep)] + [""]
    lines += ["## Where we differ from the paper", ""]
    if not differences:
        lines.append("No table cell differs by more than the report thresholds.")
    groups: dict[tuple[str, str, str], list[str]] = {}
    for d in differences:
        study, method, metric, lv, ours, paper = d.split("|")
        kind = "final" if metric.startswith("final") else "track"
        groups.setdefault((study, method, kind), []).append(
            f"{metric} at {lv}%: {ours} vs {paper}"
        )
    for (study, method, kind), cells in groups.items():
        reason = EXPLANATIONS.get(
            (study, method, kind), GENERIC_TRACK if kind == "track" else GENERIC_FINAL
        )
        lines.append(
            f"- **{proto.method(method).label}, {study}, {kind} error** ({'; '.join(cells)}). {reason}"
        )
    lines.append("")
    lines.append(f"Full per-level curves: error_vs_level.png ({len(levels)} levels).")
    path.write_text("\n".join(lines) + "\n")


def plot_error_vs_level(rows: list[dict[str, Any]], proto: ProtocolConfig, path: Path) -> None:
    """The paper's figure: median and IQR band per method and metric over all levels."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    studies = [s for s in STUDIES if any(r["study"] == s for r in rows)]
    titles = {
        "final_pos_mm": "final position [mm]",
        "final_ori_deg": "final orientation [deg]",
        "track_pos_mm": "RMS tracking position [mm]",
        "track_ori_deg": "RMS tracking orientation [deg]",
    }
    fig, axes = plt.subplots(len(studies), 4, figsize=(18, 4.2 * len(studies)), squeeze=False)
    levels = levels_of(rows)
    for i, study in enumerate(studies):
        for j, metric in enumerate(METRICS):
            ax = axes[i][j]
            for m in proto.methods:
                cells = [
                    (
                        lv,
                        np.array([r[metric] for r in cell(rows, study, m.name, lv)]),
                    )
                    for lv in levels
                ]
                cells = [(lv, v) for lv, v in cells if v.size]
                if not cells:
                    continue
                x = np.array([lv for lv, _ in cells])
                q = np.array([np.percentile(v, [25, 50, 75]) for _, v in cells])
                (line,) = ax.plot(x, q[:, 1], label=m.label)
                ax.fill_between(x, q[:, 0], q[:, 2], color=line.get_color(), alpha=0.2)
            ax.axvline(
                proto.threshold_percent, color="k", ls="--", lw=1, label="threshold (|e4| = tau)"
            )
            ax.set_yscale("log")
            ax.set_xlabel("error level [% of e_max]")
            ax.set_title(f"{study}: {titles[metric]}")
            ax.grid(True, which="both", alpha=0.3)
    axes[0][0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
