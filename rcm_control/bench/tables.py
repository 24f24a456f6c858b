"""``rcm-bench-tables``: the markdown tables of README.md and docs/ regenerated from committed JSON.

A generated table sits between two marker comments in a markdown file::

    <!-- table:NAME -->
    | ... |
    <!-- /table:NAME -->

``rcm-bench-tables`` rewrites every such block in ``README.md`` and ``docs/**/*.md`` from the
committed result files (:data:`SOURCES`); ``--check`` rewrites nothing and exits 1 naming every
stale block and every missing source. The kinematics, node and bag benchmark files are optional:
while one is absent its tables are left as they are, with a warning.

``--from-study OUT`` first condenses a study run (``OUT/results.csv`` and ``OUT/run.json`` of
``rcm-bench-study``) into ``docs/benchmark/study.json`` (per-level medians, IQR/2 and converged
fractions) and copies its figure, so that the raw per-episode CSV need not be committed.
"""

from __future__ import annotations

import argparse
import json
import math
import re
import shutil
import sys
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from rcm_control.exceptions import RcmError

REPO = Path(__file__).resolve().parents[2]

#: Sweeps of ``config/benchmark.yaml`` with a committed summary (``rcm-bench-tables --from-sweep``).
SWEEP_NAMES = (
    "tracker_noise",
    "tracker_latency",
    "tracker_rate",
    "cable",
    "arm_bound",
    "tool_5dof",
)
#: Result files the tables come from, relative to the repository root.
SOURCES: dict[str, str] = {
    "study": "docs/benchmark/study.json",
    "tracker": "docs/tracker/bench.json",
    "tracker_seeds": "docs/tracker/bench_seeds.json",
    "tracker_untuned": "docs/tracker/bench_seeds_untuned.json",
    "tracker_mismatch": "docs/tracker/mismatch_before.json",
    "demo": "docs/demo/report.json",
    "kinematics": "docs/bench/kinematics.json",
    "nodes": "docs/bench/nodes.json",
    "bags": "docs/bench/bags.json",
    "sample_replay": "docs/bench/sample_replay.json",
    "faults": "docs/faults/campaign.json",
    "soak": "docs/faults/soak.json",
    **{f"sweep_{n}": f"docs/benchmark/{n}.json" for n in SWEEP_NAMES},
}
#: Sources whose absence leaves their tables as they are (with a warning) instead of failing.
OPTIONAL_SOURCES = frozenset({"kinematics", "nodes", "bags", "sample_replay"})

#: Methods of the README's short study table (docs/benchmark has every method).
README_METHODS = ("baseline", "ik", "rr")
STUDY_NAMES = {"out_of_view": "out-of-view chain", "full": "full chain"}
_MARKER = re.compile(
    r"<!-- table:(?P<name>[A-Za-z0-9_-]+) -->\n(?P<body>.*?)<!-- /table:(?P=name) -->", re.DOTALL
)
MISSING = "file missing"
_START = re.compile(r"<!-- table:([A-Za-z0-9_-]+) -->")
_RUN_LINE = re.compile(r"in (?P<wall>[0-9.]+) s on (?P<jobs>[0-9]+) process")
_WALL_TIME = re.compile(r"wall time ([0-9.]+) s")
_COMMAND = re.compile(r"Command: `(?P<cmd>[^`]+)`")


class TableSourceError(RcmError):
    """A result file behind a generated table is missing, unreadable or lacks a value.

    Attributes:
        path: the file (repository-relative when it lies in the repository).
        key: dotted name of the missing or bad value (``None`` for the whole file).
        reason: what is wrong.
    """

    def __init__(self, path: str, key: str | None, reason: str) -> None:
        self.path, self.key, self.reason = path, key, reason
        where = path if key is None else f"{path}: {key!r}"
        super().__init__(f"{where}: {reason}")


class MarkerError(RcmError):
    """A markdown file has a table marker without its end, or names an unknown table.

    Attributes:
        path: the markdown file.
        name: the table name of the marker.
        reason: what is wrong.
    """

    def __init__(self, path: str, name: str, reason: str) -> None:
        self.path, self.name, self.reason = path, name, reason
        super().__init__(f"{path}: table {name!r}: {reason}")


# ---------------------------------------------------------------------- reading
@dataclass(frozen=True)
class Source:
    """One loaded result file (or a part of one): its repository-relative path and its JSON.

    ``prefix`` is the dotted key of the part within the file, so errors name the full key.
    """

    path: str
    data: Any
    prefix: str = ""
    file: Path | None = None

    def _key(self, key: str) -> str:
        return f"{self.prefix}.{key}" if self.prefix else key

    def get(self, key: str) -> Any:
        """The value at a dotted ``key`` (``a.b.0`` indexes lists); raises on a missing one.

        Raises:
            TableSourceError: a part of the key is missing.
        """
        value = self.data
        for part in key.split("."):
            if isinstance(value, Mapping) and part in value:
                value = value[part]
            elif isinstance(value, list) and part.isdigit() and int(part) < len(value):
                value = value[int(part)]
            else:
                raise TableSourceError(self.path, self._key(key), "missing")
        return value

    def number(self, key: str) -> float:
        """The finite number at ``key``.

        Raises:
            TableSourceError: missing, not a number or not finite.
        """
        value = self.get(key)
        if (
            isinstance(value, bool)
            or not isinstance(value, int | float)
            or not math.isfinite(value)
        ):
            raise TableSourceError(self.path, self._key(key), f"not a finite number: {value!r}")
        return float(value)

    def sub(self, key: str) -> Source:
        """The part at ``key`` as a source of its own."""
        return Source(self.path, self.get(key), self._key(key), self.file)


def load_source(name: str, root: Path = REPO) -> Source:
    """Read the result file ``name`` of :data:`SOURCES`.

    Raises:
        TableSourceError: the file is missing or not JSON.
    """
    rel = SOURCES[name]
    path = root / rel
    if not path.is_file():
        raise TableSourceError(rel, None, MISSING)
    try:
        return Source(rel, json.loads(path.read_text()), file=path)
    except json.JSONDecodeError as e:
        raise TableSourceError(rel, None, f"not JSON: {e}") from None


# ---------------------------------------------------------------------- formatting
def _table(head: list[str], rows: Iterable[list[str]]) -> str:
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines) + "\n"


def _f(x: float, digits: int = 2) -> str:
    return f"{x:.{digits}f}"


def _range(values: list[float], digits: int = 2) -> str:
    lo, hi = min(values), max(values)
    return (
        _f(lo, digits)
        if _f(lo, digits) == _f(hi, digits)
        else f"{_f(lo, digits)}-{_f(hi, digits)}"
    )


def _level(lv: float) -> str:
    return f"{lv:g} %"


# ---------------------------------------------------------------------- simulation study
def _study_cells(src: Source, study: str, method: str) -> list[Source]:
    cells = src.get(f"cells.{study}.{method}")
    return [Source(src.path, c, f"cells.{study}.{method}.{i}") for i, c in enumerate(cells)]


def _study_cell(src: Source, study: str, method: str, level: float) -> Source:
    for c in _study_cells(src, study, method):
        if abs(c.number("level_percent") - level) < 1e-6:
            return c
    raise TableSourceError(src.path, f"cells.{study}.{method}", f"no cell at level {level:g} %")


def _pm(cell: Source, metric: str) -> str:
    return f"{cell.number(f'{metric}.0'):.1f}±{cell.number(f'{metric}.1'):.1f}"


def _methods(src: Source) -> dict[str, str]:
    methods = src.get("methods")
    if not isinstance(methods, Mapping) or not methods:
        raise TableSourceError(src.path, "methods", "must map method names to labels")
    return {str(k): str(v) for k, v in methods.items()}


def table_study(s: dict[str, Source]) -> str:
    """README: median final position error and converged episodes per method and level."""
    src = s["study"]
    levels = [float(x) for x in src.get("table_levels_percent")]
    rows = []
    for study in STUDY_NAMES:
        for method, label in _methods(src).items():
            if method not in README_METHODS:
                continue
            cells = []
            for lv in levels:
                c = _study_cell(src, study, method, lv)
                cells.append(
                    f"{c.number('final_pos_mm.0'):.1f} ({c.number('converged_percent'):.0f} %)"
                )
            rows.append([STUDY_NAMES[study], label, *cells])
    return _table(["chain", "method", *(_level(lv) for lv in levels)], rows)


def _study_full_table(s: dict[str, Source], study: str) -> str:
    src = s["study"]
    levels = [float(x) for x in src.get("table_levels_percent")]
    paper = src.get("paper")
    head = [
        "method",
        "metric",
        *(f"final {_level(lv)}" for lv in levels),
        *(f"track {_level(lv)}" for lv in levels),
    ]
    rows = []
    for method, label in _methods(src).items():
        for name, final, track in (
            ("pos. [mm]", "final_pos_mm", "track_pos_mm"),
            ("ori. [deg]", "final_ori_deg", "track_ori_deg"),
        ):
            cells = []
            for metric in (final, track):
                theirs = paper.get(study, {}).get(method, {}).get(metric)
                for i, lv in enumerate(levels):
                    cell = _pm(_study_cell(src, study, method, lv), metric)
                    if theirs is not None:
                        p = Source(src.path, theirs, f"paper.{study}.{method}.{metric}")
                        cell += f" [{p.number(f'{i}.0'):.1f}±{p.number(f'{i}.1'):.1f}]"
                    cells.append(cell)
            rows.append([label, name, *cells])
    return _table(head, rows)


def _study_converged(s: dict[str, Source], study: str) -> str:
    src = s["study"]
    levels = [float(x) for x in src.get("table_levels_percent")]
    rows = [
        [
            label,
            *(
                f"{_study_cell(src, study, method, lv).number('converged_percent'):.0f}"
                for lv in levels
            ),
        ]
        for method, label in _methods(src).items()
    ]
    return _table(["method", *(_level(lv) for lv in levels)], rows)


def table_study_below_threshold(s: dict[str, Source]) -> str:
    """Per method and chain: how the levels below the stability threshold end."""
    src = s["study"]
    thr = src.number("threshold_percent")
    mm, deg = src.number("converged_median.mm"), src.number("converged_median.deg")
    rows = []
    for study in STUDY_NAMES:
        for method, label in _methods(src).items():
            below = [
                c for c in _study_cells(src, study, method) if c.number("level_percent") < thr
            ]
            if not below:
                raise TableSourceError(
                    src.path, f"cells.{study}.{method}", "no level below threshold"
                )
            ok = sum(
                c.number("final_pos_mm.0") <= mm and c.number("final_ori_deg.0") <= deg
                for c in below
            )
            n = sum(c.number("n") for c in below)
            conv = sum(c.number("n") * c.number("converged_percent") for c in below) / n
            rows.append(
                [
                    STUDY_NAMES[study],
                    label,
                    f"{ok} of {len(below)}",
                    f"{max(c.number('final_pos_mm.0') for c in below):.2f}",
                    f"{conv:.0f}",
                ]
            )
    return _table(
        [
            "chain",
            "method",
            f"levels < {thr:g} % with median final error <= {mm:g} mm and {deg:g} deg",
            "largest median final position error there [mm]",
            "converged episodes there [%]",
        ],
        rows,
    )


def table_study_run(s: dict[str, Source]) -> str:
    """The study run: size and wall time."""
    src = s["study"]
    wall = src.number("wall_time_s")
    steps = src.number("controller_steps")
    rows = [
        ["levels", f"{src.number('levels'):.0f}"],
        ["episodes per level", f"{src.number('episodes_per_level'):.0f}"],
        ["episodes", f"{src.number('episodes'):.0f}"],
        ["controller steps", f"{steps:,.0f}"],
        ["worker processes", f"{src.number('jobs'):.0f}"],
        ["wall time [s]", f"{wall:.0f}"],
        ["controller steps per second", f"{steps / wall:,.0f}"],
    ]
    return _table(["figure", "value"], rows)


# ---------------------------------------------------------------------- tracker
#: README tracker rows: label, the bench keys shown in it (joined by " / "), decimals.
_TRACKER_ROWS: tuple[tuple[str, tuple[str, ...], int], ...] = (
    (
        "tip position error, median / p95 [mm]",
        ("tip_position_error_mm.median", "tip_position_error_mm.p95"),
        2,
    ),
    ("tip orientation error, median [deg]", ("tip_orientation_error_deg.median",), 2),
    (
        "wrist pitch / yaw / jaw correction error, median [deg]",
        (
            "in_view_correction_error_deg.median.0",
            "in_view_correction_error_deg.median.1",
            "in_view_correction_error_deg.jaw_median",
        ),
        2,
    ),
    (
        "position and orientation converged after [s]",
        ("converged_position_and_orientation_after_s",),
        2,
    ),
    (
        "recovered after the occlusion [s]",
        ("recovered_position_and_orientation_after_occlusion_s",),
        2,
    ),
    ("rate, one core's CPU time [Hz]", ("tracker_cpu_rate_hz",), 1),
)


def _maybe(src: Source, key: str) -> float | None:
    """A number, or None where the bench writes null (did not converge)."""
    return None if src.get(key) is None else src.number(key)


def table_tracker(s: dict[str, Source]) -> str:
    """README: the tracker bench, seed 1 and the range over the seeds file."""
    one, seeds_src = s["tracker"], s["tracker_seeds"]
    runs = seeds_src.get("runs")
    if not isinstance(runs, list) or not runs:
        raise TableSourceError(seeds_src.path, "runs", "must list one bench result per seed")
    per_seed = [seeds_src.sub(f"runs.{i}") for i in range(len(runs))]
    names = sorted(int(p.number("seed")) for p in per_seed)
    head = ["figure", f"seed {one.number('seed'):.0f}", f"seeds {names[0]}-{names[-1]}"]
    rows = []
    for label, keys, digits in _TRACKER_ROWS:
        firsts, ranges = [], []
        for key in keys:
            v1 = _maybe(one, key)
            firsts.append("never" if v1 is None else _f(v1, digits))
            vals = [_maybe(p, key) for p in per_seed]
            done = [v for v in vals if v is not None]
            cell = _range(done, digits) if done else "-"
            if len(done) < len(vals):
                cell += f" ({len(vals) - len(done)} of {len(vals)} never)"
            ranges.append(cell)
        rows.append([label, " / ".join(firsts), " / ".join(ranges)])
    sweep = one.sub("startup_sweep")
    rows.append(
        [
            f"cold starts converged within {sweep.number('target_s'):g} s",
            f"{sweep.number('within_target'):.0f} of {len(sweep.get('starts_s'))}",
            "-",
        ]
    )
    return _table(head, rows)


def _file(src: Source) -> Path:
    return src.file if src.file is not None else REPO / src.path


def table_tracker_bench(s: dict[str, Source]) -> str:
    """docs/tracker: seed 1's row, drawn by the tracker bench's own ``seed_table``."""
    from rcm_control.bench.tracker import seed_table

    return seed_table(_file(s["tracker"]))


def table_tracker_seeds(s: dict[str, Source]) -> str:
    """docs/tracker: the per-seed table, drawn by the tracker bench's own ``seed_table``."""
    from rcm_control.bench.tracker import seed_table

    return seed_table(_file(s["tracker_seeds"]))


def table_tracker_untuned(s: dict[str, Source]) -> str:
    """docs/tracker: the seeds no setting was tuned on, drawn like the per-seed table."""
    from rcm_control.bench.tracker import seed_table

    return seed_table(_file(s["tracker_untuned"]))


def table_tracker_rates(s: dict[str, Source]) -> str:
    """docs/tracker: the bench at 10, 6 and 5 Hz (``rate_*hz.json``), the bench's ``rate_table``."""
    from rcm_control.bench.tracker import RATE_RUNS, rate_table

    return rate_table([_file(s["tracker_seeds"]).with_name(f"{stem}.json") for stem in RATE_RUNS])


def table_tracker_mismatch(s: dict[str, Source]) -> str:
    """docs/tracker: the model-mismatch runs (``mismatch_*.json``), the bench's ``mismatch_table``."""
    from rcm_control.bench.tracker import mismatch_table

    return mismatch_table(_file(s["tracker_mismatch"]))


def table_tracker_options(s: dict[str, Source]) -> str:
    """docs/tracker: the defaults' seed 1, then each ``option_*.json`` beside the seeds file."""
    from rcm_control.bench.tracker import options_table

    seeds = _file(s["tracker_seeds"])
    return options_table([seeds, *sorted(seeds.parent.glob("option_*.json"))])


# ---------------------------------------------------------------------- closed loop
def table_demo(s: dict[str, Source]) -> str:
    """README: the thread-grasp trial of ``rcm-demo``."""
    src = s["demo"]
    summary = src.get("summary")
    if not isinstance(summary, Mapping) or not summary:
        raise TableSourceError(src.path, "summary", "must map controllers to successes and goals")
    results = src.get("results")
    controllers = list(summary)
    success, median, misses = [], [], []
    for c in controllers:
        k, n = src.number(f"summary.{c}.successes"), src.number(f"summary.{c}.goals")
        success.append(f"{k:.0f}/{n:.0f}")
        mine = [
            Source(src.path, r, f"results.{i}")
            for i, r in enumerate(results)
            if isinstance(r, Mapping) and r.get("controller") == c
        ]
        if not mine:
            raise TableSourceError(src.path, "results", f"no result of controller {c!r}")
        median.append(f"{np.median([r.number('grasp_error_mm') for r in mine]):.2f}")
        counts: dict[str, int] = {}
        for r in mine:
            if not r.get("success"):
                status = str(r.get("final_status"))
                counts[status] = counts.get(status, 0) + 1
        misses.append(", ".join(f"{st} {n}" for st, n in sorted(counts.items())) or "-")
    tol = src.number("success_tolerance_mm")
    notes = " ".join(str(n) for n in src.get("notes"))
    wall = _WALL_TIME.search(notes)
    if wall is None:
        raise TableSourceError(src.path, "notes", "no 'wall time N s' note")
    return _table(
        ["", *controllers],
        [
            [f"success (true jaw tip within {tol:g} mm)", *success],
            ["median true grasp error [mm]", *median],
            ["final status of the misses", *misses],
            [
                "wall time of the whole run [s]",
                f"{float(wall.group(1)):.0f}",
                *[""] * (len(controllers) - 1),
            ],
        ],
    )


def table_faults(s: dict[str, Source]) -> str:
    """docs/faults and README: the fault campaign's table (``rcm-fault-campaign``)."""
    from rcm_control.faults.report import FaultRow, table_markdown, verdict

    src = s["faults"]
    raw = src.get("rows")
    if not isinstance(raw, list) or not raw:
        raise TableSourceError(src.path, "rows", "must be a non-empty list")
    rows = [FaultRow.from_mapping(r) for r in raw]
    unsafe = src.number("unsafe_commands")
    wall = src.number("wall_time_s")
    passed = sum(verdict(r) == "PASS" for r in rows)
    return (
        table_markdown(rows)
        + f"\n\n{passed}/{len(rows)} PASS; unsafe commands over the campaign: {unsafe:.0f}; "
        f"wall time {wall:.0f} s.\n"
    )


def table_faults_summary(s: dict[str, Source]) -> str:
    """README: the campaign and the soak in a few lines (the whole tables are in docs/faults)."""
    from rcm_control.faults.report import FaultRow, verdict, worst_growth_mb

    src, soak = s["faults"], s["soak"]
    rows = [FaultRow.from_mapping(r) for r in src.get("rows")]
    stops = [r for r in rows if r.expect == "stop"]
    reactions = [r.reaction_s for r in stops if r.reaction_s is not None]
    lost = [r.recorder_lost_s for r in rows if r.recorder_lost_s is not None]
    lat = soak.get("latency_ms")
    err = soak.get("true_error_mm")
    cells = [
        ("faults PASS (stopped in time if it must, recovered, nothing unsafe)",
         f"{sum(verdict(r) == 'PASS' for r in rows)}/{len(rows)}"),
        ("stop faults stopped within the deadline; slowest reaction [s]",
         f"{sum(r.stopped_in_time for r in stops)}/{len(stops)}; {max(reactions):.3f}"),
        ("goal reached again within 2 mm after the fault", f"{sum(r.recovered for r in rows)}/{len(rows)}"),
        ("non-finite or out-of-limit commands, whole campaign", f"{src.number('unsafe_commands'):.0f}"),
        ("data lost by a SIGKILLed recorder [s]", ", ".join(f"{x:.2f}" for x in lost) or "-"),
        (f"soak, {soak.number('minutes'):g} min: goals reached within 1 mm",
         f"{soak.number('successes'):.0f}/{soak.number('goals'):.0f}"),
        ("soak: true error p50 / p95 [mm]", f"{err['p50']:.2f} / {err['p95']:.2f}"),
        ("soak: command latency p50 / p99 [ms]", f"{lat['p50']:.1f} / {lat['p99']:.1f}"),
        ("soak: memory growth, worst process [MB]", f"{worst_growth_mb(soak.data):.1f}"),
    ]  # fmt: skip
    return _table(["", ""], [list(c) for c in cells])


def table_soak(s: dict[str, Source]) -> str:
    """docs/faults and README: the soak's figures (``rcm-soak``)."""
    from rcm_control.faults.report import soak_markdown

    src = s["soak"]
    src.number("minutes")
    return soak_markdown(src.data) + "\n"


def table_demo_sample(s: dict[str, Source]) -> str:
    """README: the first per-goal rows of the last controller, as ``report.md`` lists them."""
    src = s["demo"]
    results = src.get("results")
    if not isinstance(results, list) or not results:
        raise TableSourceError(src.path, "results", "must be a non-empty list")
    last = results[-1].get("controller") if isinstance(results[-1], Mapping) else None
    mine = [
        i for i, r in enumerate(results) if isinstance(r, Mapping) and r.get("controller") == last
    ]
    rows = []
    for i in mine[:3]:
        r = src.sub(f"results.{i}")
        rows.append(
            [
                str(r.get("controller")),
                f"{r.number('index'):.0f}",
                "yes" if r.get("success") else "no",
                f"{r.number('grasp_error_mm'):.2f}",
                f"{r.number('time_s'):.2f}",
                str(r.get("final_status")),
            ]
        )
    head = ["controller", "goal", "success", "grasp error [mm]", "time [s]", "final status"]
    return _table(head, rows)


# ---------------------------------------------------------------------- flat benchmark files
def _flatten(value: Any, prefix: str = "") -> list[tuple[str, Any]]:
    if isinstance(value, Mapping):
        out: list[tuple[str, Any]] = []
        for k, v in value.items():
            out += _flatten(v, f"{prefix}.{k}" if prefix else str(k))
        return out
    return [(prefix, value)]


def _value(v: Any) -> str:
    if v is None:
        return "-"
    if isinstance(v, bool):
        return str(v)
    if isinstance(v, int):
        return f"{v}"
    if isinstance(v, float):
        return f"{v:.3g}" if abs(v) < 100 else f"{v:.0f}"
    if isinstance(v, list):
        return ", ".join(_value(x) for x in v)
    return f"`{v}`".replace("|", "\\|")


def bench_table(name: str) -> Callable[[dict[str, Source]], str]:
    """The table of a benchmark's ``--json`` file (``command``, ``machine``, ``figures``, ``labels``).

    One row per figure (nested figures flattened to dotted keys; the key's last part is the unit),
    labelled with ``labels`` where the file has them, then the command and the machine.
    """

    def render(s: dict[str, Source]) -> str:
        src = s[name]
        figures = src.get("figures")
        if not isinstance(figures, Mapping) or not figures:
            raise TableSourceError(src.path, "figures", "must be a non-empty JSON object")
        labels = src.data.get("labels") or {}
        rows = []
        for key, v in _flatten(figures):
            if isinstance(v, list | Mapping) and not v:
                continue
            label = labels.get(key) if isinstance(labels, Mapping) else None
            rows.append([f"{label} (`{key}`)" if label else f"`{key}`", _value(v)])
        rows.append(["command", _value(src.get("command"))])
        machine = src.data.get("machine")
        if isinstance(machine, Mapping):
            rows.append(["machine", ", ".join(f"{k} {_value(v)}" for k, v in machine.items())])
        return _table(["figure", "value"], rows)

    return render


def table_sweep(name: str) -> Callable[[dict[str, Source]], str]:
    """A sweep's table from its committed summary JSON.

    Per (method, factor value) and level: converged episodes [%] and, in brackets, the median final
    position error [mm]; then per arm (or once) the episodes whose goal pair lies in the stable
    set of eq. 21 [%]; tau per arm; the run.
    """

    def render(s: dict[str, Source]) -> str:
        src = s[f"sweep_{name}"]
        cells = src.get("cells")
        if not isinstance(cells, list) or not cells:
            raise TableSourceError(src.path, "cells", "must be a non-empty list")
        levels = sorted({float(c["level_percent"]) for c in cells})
        keys: list[tuple[str, Any]] = []
        for c in cells:
            if (c["method"], c["value"]) not in keys:
                keys.append((c["method"], c["value"]))
        methods, factor = src.get("methods"), str(src.get("factor"))
        pad = [""] * (len(levels) - 1)

        def by_level(key: tuple[str, Any]) -> dict[float, dict[str, Any]]:
            return {
                float(c["level_percent"]): c for c in cells if (c["method"], c["value"]) == key
            }

        def show(c: dict[str, Any] | None, fmt: Callable[[dict[str, Any]], str]) -> str:
            return "-" if c is None else fmt(c)

        rows = []
        for key in keys:
            cl = by_level(key)
            rows.append(
                [str(methods.get(key[0], key[0])), str(key[1])]
                + [
                    show(
                        cl.get(lv),
                        lambda c: (
                            f"{c['converged_percent']:.0f} ({_f(float(c['final_pos_mm']), 1)})"
                        ),
                    )
                    for lv in levels
                ]
            )
        per_robot = factor in ("arm", "tool")
        for key in [k for k in keys if k[0] == keys[0][0]] if per_robot else keys[:1]:
            cl = by_level(key)
            rows.append(
                ["goal pair in the stable set [%]", str(key[1]) if per_robot else "all"]
                + [
                    show(cl.get(lv), lambda c: f"{c['stable_at_goal_percent']:.0f}")
                    for lv in levels
                ]
            )
        if factor == "arm":
            taus = ", ".join(f"{k} {_f(float(t), 1)}" for k, t in src.get("tau_deg").items())
            rows.append(["tau [deg]", taus, *pad, ""])
        run = (
            f"`{src.get('command')}`: {src.number('episodes'):.0f} episodes, "
            f"{src.number('wall_time_s'):.1f} s on {src.number('jobs'):.0f} processes"
        )
        rows.append(["run", run, *pad, ""])
        return _table(["method", factor, *[_level(lv) for lv in levels]], rows)

    return render


def condense_sweep(out_dir: Path, root: Path = REPO) -> Path:
    """Copy a sweep run's ``<name>.json`` and ``<name>.png`` from ``out_dir`` into docs/benchmark.

    Raises:
        TableSourceError: no known sweep's JSON in ``out_dir``.
    """
    for name in SWEEP_NAMES:
        src = out_dir / f"{name}.json"
        if src.is_file():
            dest = root / SOURCES[f"sweep_{name}"]
            dest.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(src, dest)
            if src.with_suffix(".png").is_file():
                shutil.copyfile(src.with_suffix(".png"), dest.with_suffix(".png"))
            return dest
    raise TableSourceError(str(out_dir), None, f"no sweep JSON ({', '.join(SWEEP_NAMES)})")


# ---------------------------------------------------------------------- registry
@dataclass(frozen=True)
class Table:
    """A generated table: the result files it reads and how it is drawn from them."""

    sources: tuple[str, ...]
    render: Callable[[dict[str, Source]], str]


TABLES: dict[str, Table] = {
    "study": Table(("study",), table_study),
    "study-run": Table(("study",), table_study_run),
    "study-below-threshold": Table(("study",), table_study_below_threshold),
    **{
        f"study-{study}": Table(("study",), lambda s, st=study: _study_full_table(s, st))
        for study in STUDY_NAMES
    },
    **{
        f"study-converged-{study}": Table(("study",), lambda s, st=study: _study_converged(s, st))
        for study in STUDY_NAMES
    },
    "tracker": Table(("tracker", "tracker_seeds"), table_tracker),
    "tracker-bench": Table(("tracker",), table_tracker_bench),
    "tracker-seeds": Table(("tracker_seeds",), table_tracker_seeds),
    "tracker-untuned": Table(("tracker_untuned",), table_tracker_untuned),
    "tracker-options": Table(("tracker_seeds",), table_tracker_options),
    "tracker-mismatch": Table(("tracker_mismatch",), table_tracker_mismatch),
    "tracker-rates": Table(("tracker_seeds",), table_tracker_rates),
    "demo": Table(("demo",), table_demo),
    "demo-sample": Table(("demo",), table_demo_sample),
    "kinematics": Table(("kinematics",), bench_table("kinematics")),
    "nodes": Table(("nodes",), bench_table("nodes")),
    "bags": Table(("bags",), bench_table("bags")),
    "sample-replay": Table(("sample_replay",), bench_table("sample_replay")),
    "faults": Table(("faults",), table_faults),
    "soak": Table(("soak",), table_soak),
    "faults-summary": Table(("faults", "soak"), table_faults_summary),
    **{f"sweep-{n}": Table((f"sweep_{n}",), table_sweep(n)) for n in SWEEP_NAMES},
}


def render(name: str, root: Path = REPO) -> str:
    """The markdown of table ``name`` from the committed result files under ``root``.

    Raises:
        MarkerError: unknown table name.
        TableSourceError: a result file is missing or lacks a value.
    """
    if name not in TABLES:
        raise MarkerError("-", name, f"unknown table; known: {sorted(TABLES)}")
    table = TABLES[name]
    return table.render({src: load_source(src, root) for src in table.sources})


def doc_files(root: Path = REPO) -> list[Path]:
    """The markdown files that may hold generated tables: README.md and docs/**/*.md."""
    files = [root / "README.md", *sorted((root / "docs").glob("**/*.md"))]
    return [f for f in files if f.is_file()]


@dataclass
class Outcome:
    """What a pass over the docs found."""

    stale: list[tuple[str, str]]  # (file, table)
    missing: list[tuple[str, str]]  # (table, reason) for required sources
    skipped: list[tuple[str, str]]  # (table, reason) for optional sources


def update(root: Path = REPO, write: bool = True) -> Outcome:
    """Regenerate every marked table under ``root``; with ``write`` rewrite the files.

    Raises:
        MarkerError: a marker without its end or with an unknown table name.
        TableSourceError: a present result file is not JSON or lacks a value.
    """
    out = Outcome([], [], [])
    cache: dict[str, str | None] = {}
    for path in doc_files(root):
        rel = str(path.relative_to(root))
        text = path.read_text()
        starts = _START.findall(text)
        blocks = list(_MARKER.finditer(text))
        if len(starts) != len(blocks):
            closed = {m.group("name") for m in blocks}
            bad = next((n for n in starts if n not in closed or starts.count(n) > 1), starts[0])
            raise MarkerError(rel, bad, "start marker without its end marker")

        def replace(m: re.Match[str], rel: str = rel) -> str:
            name = m.group("name")
            if name not in TABLES:
                raise MarkerError(rel, name, f"unknown table; known: {sorted(TABLES)}")
            if name not in cache:
                try:
                    cache[name] = render(name, root)
                except TableSourceError as e:
                    if e.key is not None or e.reason != MISSING:
                        raise
                    optional = all(src in OPTIONAL_SOURCES for src in TABLES[name].sources)
                    (out.skipped if optional else out.missing).append((name, str(e)))
                    cache[name] = None
            new = cache[name]
            if new is None:
                return m.group(0)
            if m.group("body") != new:
                out.stale.append((rel, name))
            return f"<!-- table:{name} -->\n{new}<!-- /table:{name} -->"

        new_text = _MARKER.sub(replace, text)
        if write and new_text != text:
            path.write_text(new_text)
    return out


# ---------------------------------------------------------------------- study condensation
def condense_study(out_dir: Path, root: Path = REPO) -> Path:
    """Write ``docs/benchmark/study.json`` from a study run's ``results.csv`` and ``run.json``.

    Also copies the run's ``error_vs_level.png`` beside it when the run wrote one.

    Raises:
        TableSourceError: a file of the run is missing or its header lacks the run's figures.
    """
    from rcm_control.sim.protocol import ProtocolConfig
    from rcm_control.sim.report import cell, read_csv, stats

    for name in ("results.csv", "run.json"):
        if not (out_dir / name).is_file():
            raise TableSourceError(str(out_dir / name), None, "file missing")
    rows = read_csv(out_dir / "results.csv")
    header = json.loads((out_dir / "run.json").read_text()).get("header", [])
    text = " ".join(header)
    run, cmd = _RUN_LINE.search(text), _COMMAND.search(text)
    if run is None or cmd is None:
        raise TableSourceError(str(out_dir / "run.json"), "header", "no command or run line")
    proto = ProtocolConfig.from_yaml()
    present = {(r["study"], r["controller"]) for r in rows}
    methods = {m.name: m.label for m in proto.methods if any(m.name == c for _, c in present)}
    levels = sorted({r["level_percent"] for r in rows})
    cells: dict[str, dict[str, list[dict[str, Any]]]] = {}
    for study in STUDY_NAMES:
        for method in methods:
            if (study, method) not in present:
                continue
            entries = []
            for lv in levels:
                mine = cell(rows, study, method, lv)
                entry: dict[str, Any] = {"level_percent": round(lv, 4), "n": len(mine)}
                for metric in ("final_pos_mm", "final_ori_deg", "track_pos_mm", "track_ori_deg"):
                    med_iqr = stats(rows, study, method, lv, metric)
                    if med_iqr is None:
                        raise TableSourceError(str(out_dir / "results.csv"), metric, "empty cell")
                    entry[metric] = [med_iqr[0], med_iqr[1]]
                entry["converged_percent"] = round(
                    100.0 * sum(r["converged"] for r in mine) / len(mine), 2
                )
                entries.append(entry)
            cells.setdefault(study, {})[method] = entries
    data = {
        "command": cmd.group("cmd"),
        "header": header,
        "seed": proto.seed,
        "levels": len(levels),
        "episodes_per_level": max(e["n"] for m in cells.values() for c in m.values() for e in c),
        "episodes": len(rows),
        "controller_steps": sum(r["steps"] for r in rows),
        "jobs": int(run.group("jobs")),
        "wall_time_s": float(run.group("wall")),
        "threshold_percent": proto.threshold_percent,
        "table_levels_percent": list(proto.table_levels_percent),
        "converged_median": {"mm": proto.converged_median_mm, "deg": proto.converged_median_deg},
        "methods": methods,
        "paper": proto.paper,
        "cells": cells,
    }
    dest = root / SOURCES["study"]
    dest.parent.mkdir(parents=True, exist_ok=True)
    dest.write_text(json.dumps(data, indent=1) + "\n")
    png = out_dir / "error_vs_level.png"
    if png.is_file():
        shutil.copyfile(png, dest.parent / png.name)
    return dest


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="rcm-bench-tables", description=__doc__.split("\n")[0])
    ap.add_argument("--check", action="store_true", help="rewrite nothing; exit 1 if stale")
    ap.add_argument(
        "--from-study",
        type=Path,
        metavar="OUT",
        help="first condense the study run in OUT into docs/benchmark/study.json",
    )
    ap.add_argument(
        "--from-sweep",
        type=Path,
        metavar="OUT",
        action="append",
        default=[],
        help="first copy the sweep run in OUT (rcm-bench-study --sweep) into docs/benchmark",
    )
    ap.add_argument("--root", type=Path, default=REPO, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    try:
        if args.from_study is not None:
            print(f"wrote {condense_study(args.from_study, args.root)}")
        for out_dir in args.from_sweep:
            print(f"wrote {condense_sweep(out_dir, args.root)}")
        out = update(args.root, write=not args.check)
    except (TableSourceError, MarkerError) as e:
        print(f"rcm-bench-tables: {e}", file=sys.stderr)
        return 1
    for name, reason in out.skipped:
        print(f"warning: table {name} left as it is: {reason}", file=sys.stderr)
    for name, reason in out.missing:
        print(f"table {name}: {reason}", file=sys.stderr)
    verb = "stale" if args.check else "rewritten"
    for rel, name in out.stale:
        print(f"{verb}: table {name} in {rel}", file=sys.stderr if args.check else sys.stdout)
    if out.missing or (args.check and out.stale):
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
