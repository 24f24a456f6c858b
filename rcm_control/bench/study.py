"""``rcm-bench-study``: run the paper's Section V-A simulation study and write its report.

Example: ``rcm-bench-study --study both --jobs 2 --out out/study`` writes ``out/study/results.csv``,
``out/study/summary.md`` and ``out/study/error_vs_level.png``; ``--quick`` runs a small version.
``rcm-bench-study --sweep tracker_latency --jobs 2 --out out/tracker_latency`` runs a sweep of
``config/benchmark.yaml`` (:mod:`rcm_control.sim.sweep`).
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
from pathlib import Path

from tqdm import tqdm

from rcm_control.exceptions import RcmError
from rcm_control.sim.batch import plan, run_benchmark
from rcm_control.sim.protocol import STUDIES, ProtocolConfig
from rcm_control.sim.report import (
    ReportConfig,
    plot_error_vs_level,
    read_csv,
    write_csv,
    write_summary,
)
from rcm_control.sim.sweep import load_sweeps, plot_sweep, summarise


def parse_levels(text: str) -> list[float]:
    """``"0,33.3,100"`` -> [0.0, 33.3, 100.0] (percent of e_max, each in [0, 100])."""
    try:
        levels = [float(x) for x in text.split(",") if x.strip()]
    except ValueError as err:
        raise argparse.ArgumentTypeError(
            f"--levels: not a comma-separated list of numbers: {text!r}"
        ) from err
    if not levels or any(not 0.0 <= x <= 100.0 for x in levels):
        raise argparse.ArgumentTypeError(f"--levels: percents must lie in [0, 100]: {text!r}")
    return levels


def build_parser(proto: ProtocolConfig) -> argparse.ArgumentParser:
    """The command-line interface."""
    names = [m.name for m in proto.methods]
    p = argparse.ArgumentParser(prog="rcm-bench-study", description=__doc__.splitlines()[0])
    p.add_argument("--study", choices=[*STUDIES, "both"], default="both")
    p.add_argument(
        "--controllers", default=",".join(names), help=f"comma-separated subset of {names}"
    )
    p.add_argument(
        "--levels",
        type=parse_levels,
        default=None,
        help="percents of e_max (default: the protocol's levels)",
    )
    p.add_argument(
        "--episodes", type=int, default=None, help=f"episodes per level (default {proto.episodes})"
    )
    p.add_argument("--seed", type=int, default=proto.seed)
    p.add_argument("--jobs", type=int, default=1, help="worker processes")
    p.add_argument("--quick", action="store_true", help="few episodes at the table levels only")
    p.add_argument(
        "--tool",
        default=None,
        help="tool config (config/tool/<name>.yaml), default from kinematics.yaml",
    )
    p.add_argument("--out", type=Path, default=Path("out/study"))
    p.add_argument("--no-progress", action="store_true")
    p.add_argument(
        "--sweep",
        default=None,
        help="run a sweep of config/benchmark.yaml (sweeps) instead: writes OUT/results.csv, "
        "OUT/<sweep>.json and OUT/<sweep>.png (--quick: its small variant)",
    )
    p.add_argument(
        "--plot-sweep",
        type=Path,
        default=None,
        metavar="JSON",
        help="redraw a sweep's figure (JSON -> the .png beside it) and exit",
    )
    p.add_argument(
        "--report-only",
        action="store_true",
        help="rewrite summary.md and the figure from OUT/results.csv and OUT/run.json (no rollouts)",
    )
    return p


def write_report(out: Path, proto: ProtocolConfig, rep: ReportConfig, header: list[str]) -> None:
    """summary.md and error_vs_level.png from ``out/results.csv``."""
    rows = read_csv(out / "results.csv")
    write_summary(rows, proto, rep, out / "summary.md", header)
    plot_error_vs_level(rows, proto, out / "error_vs_level.png")


def run_sweep(
    args: argparse.Namespace, argv: list[str] | None, proto: ProtocolConfig, rep: ReportConfig
) -> int:
    """``--sweep NAME``: run it, write the rows, the summary JSON and the figure."""
    try:
        sweeps = load_sweeps()
    except RcmError as err:
        print(f"rcm-bench-study: {err}", file=sys.stderr)
        return 2
    if args.sweep not in sweeps:
        print(
            f"rcm-bench-study: unknown --sweep {args.sweep} (known: {sorted(sweeps)})",
            file=sys.stderr,
        )
        return 2
    sweep = sweeps[args.sweep]
    items = sweep.items(args.seed, args.jobs, rep.min_chunk_episodes, quick=args.quick)
    total = sum(len(it.levels_percent) * it.episodes for it in items)
    bar = tqdm(total=total, unit="ep", disable=args.no_progress, desc=f"sweep {sweep.name}")
    try:
        result = run_benchmark(items, args.jobs, progress=bar.update)
    except RcmError as err:
        print(f"rcm-bench-study: {err}", file=sys.stderr)
        return 2
    finally:
        bar.close()
    args.out.mkdir(parents=True, exist_ok=True)
    write_csv(result.rows, args.out / "results.csv", (sweep.factor, "stable_at_goal"))
    data = summarise(result.rows, sweep, proto)
    data["command"] = "rcm-bench-study " + " ".join(
        shlex.quote(a) for a in (argv if argv is not None else sys.argv[1:])
    )
    data["seed"] = args.seed
    data["episodes"] = len(result.rows)
    data["controller_steps"] = result.controller_steps
    data["jobs"] = args.jobs
    data["wall_time_s"] = round(result.wall_time_s, 1)
    path = args.out / f"{sweep.name}.json"
    path.write_text(json.dumps(data, indent=1) + "\n")
    plot_sweep(data, path.with_suffix(".png"))
    print(
        f"{len(result.rows)} episodes, {result.controller_steps} controller steps "
        f"in {result.wall_time_s:.1f} s: "
        f"{result.steps_per_second:,.0f} controller steps/s -> {path}"
    )
    return 0


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``rcm-bench-study``."""
    try:
        proto = ProtocolConfig.from_yaml()
        rep = ReportConfig.from_yaml()
    except RcmError as err:
        print(f"rcm-bench-study: {err}", file=sys.stderr)
        return 2
    args = build_parser(proto).parse_args(argv)
    if args.plot_sweep is not None:
        try:
            data = json.loads(args.plot_sweep.read_text())
            plot_sweep(data, args.plot_sweep.with_suffix(".png"))
        except (OSError, KeyError, ValueError) as err:
            print(f"rcm-bench-study: cannot plot {args.plot_sweep}: {err}", file=sys.stderr)
            return 2
        print(f"figure -> {args.plot_sweep.with_suffix('.png')}")
        return 0
    if args.sweep is not None:
        return run_sweep(args, argv, proto, rep)
    if args.report_only:
        try:
            header = json.loads((args.out / "run.json").read_text())["header"]
            write_report(args.out, proto, rep, header)
        except (OSError, KeyError, ValueError) as err:
            print(
                f"rcm-bench-study: cannot rebuild the report from {args.out}: {err}",
                file=sys.stderr,
            )
            return 2
        print(f"report rewritten -> {args.out}/summary.md")
        return 0
    methods = [m.strip() for m in args.controllers.split(",") if m.strip()]
    unknown = [m for m in methods if m not in {x.name for x in proto.methods}]
    if unknown or not methods:
        print(
            f"rcm-bench-study: unknown --controllers {unknown or args.controllers}",
            file=sys.stderr,
        )
        return 2
    studies = list(STUDIES) if args.study == "both" else [args.study]
    episodes = (
        args.episodes
        if args.episodes is not None
        else (rep.quick_episodes if args.quick else proto.episodes)
    )
    levels = args.levels or (
        list(rep.quick_levels_percent) if args.quick else list(proto.grid_levels_percent())
    )
    if episodes < 1 or args.jobs < 1:
        print("rcm-bench-study: --episodes and --jobs must be >= 1", file=sys.stderr)
        return 2
    items = plan(
        studies,
        methods,
        levels,
        episodes,
        args.seed,
        args.jobs,
        rep.min_chunk_episodes,
        tool=args.tool,
    )
    total = len(studies) * len(methods) * len(levels) * episodes
    bar = tqdm(total=total, unit="ep", disable=args.no_progress, desc="rcm-bench-study")
    try:
        result = run_benchmark(items, args.jobs, progress=bar.update)
    except RcmError as err:
        print(f"rcm-bench-study: {err}", file=sys.stderr)
        return 2
    finally:
        bar.close()
    args.out.mkdir(parents=True, exist_ok=True)
    write_csv(result.rows, args.out / "results.csv")
    command = "rcm-bench-study " + " ".join(
        shlex.quote(a) for a in (argv if argv is not None else sys.argv[1:])
    )
    header = [
        f"Command: `{command}` (seed {args.seed}, {episodes} episodes per level, {len(levels)} levels, "
        f"studies {', '.join(studies)}, methods {', '.join(methods)}"
        f"{', tool ' + args.tool if args.tool else ''}).",
        "",
        f"Run: {len(result.rows)} episodes, {result.controller_steps} controller steps "
        f"in {result.wall_time_s:.1f} s "
        f"on {args.jobs} process(es): {result.steps_per_second:,.0f} controller steps/s.",
    ]
    if args.tool:
        header += [
            "",
            f"The paper's values (in brackets) are for the LND 400006, not for {args.tool}.",
        ]
    (args.out / "run.json").write_text(json.dumps({"header": header}, indent=1))
    write_report(args.out, proto, rep, header)
    print(
        f"{len(result.rows)} episodes, {result.controller_steps} controller steps "
        f"in {result.wall_time_s:.1f} s: "
        f"{result.steps_per_second:,.0f} controller steps/s -> {args.out}/"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
