"""``rcm-replay BAG``: offline replay of a bag, deterministic and without DDS.

BAG is any bag the reader reads (ROS 1 ``.bag``, ROS 2 ``.db3`` or MCAP). The tracker of
``config/tracker_node.yaml`` runs over the bag (:func:`rcm_control.bag.offline.track_bag`); its
outputs go to a new bag ``BAG_replay`` with a report against the ground truth and the recorded
tracker outputs. ``--controller`` also runs the controller node's supervised controller open
loop on the recorded goals (:mod:`rcm_control.bag.open_loop`). A bag without images (a real
console's joint recording) skips the tracker and says so; with ``--controller`` the controller
then runs on the real ``measured_js`` with a constant lumped error and the console's
``setpoint_js`` as goals (``config/bag_tools.yaml``), and the report says whether every command
was finite and within the velocity limits, how often stale readings stopped it, and the p99
gap of the stream. The configs' ``/PSM1/`` topics are moved to the bag's arm (found from the
topics, or ``--arm``). ``--start``/``--duration`` select a part of the bag in every mode.
``--check`` only decodes the bag and prints counts and throughput. ``--json PATH`` also writes
the figures printed, with the command and the machine (:mod:`rcm_control.bench.record`). The
online replay with ``/clock`` is the ``rcm_bag_player`` node.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
import time
from pathlib import Path

from rcm_control.bag.arm import find_arm, retarget
from rcm_control.bag.offline import (
    REPORT_FILE,
    ErrorStats,
    OfflineSettings,
    build_tracker,
    resolve_image_topics,
    track_bag,
)
from rcm_control.bag.open_loop import (
    ControllerReplayConfig,
    JointStreamReport,
    OpenLoopController,
    build_open_loop,
    run_on_joint_stream,
)
from rcm_control.bag.reader import STORAGE_SUFFIXES, BagReader
from rcm_control.bag.replay import ReplayWindow, replay
from rcm_control.bench.record import write_json
from rcm_control.exceptions import RcmError

PROG = "rcm-replay"


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog=PROG,
        description="Replay a bag offline: the tracker (and controller) over it, or --check.",
    )
    ap.add_argument("bag", help="bag directory, .mcap, .db3 or ROS 1 .bag file")
    ap.add_argument("--lenient", action="store_true", help="read truncated/damaged bags")
    ap.add_argument("--check", action="store_true", help="decode only, no tracker")
    ap.add_argument("--topics", nargs="+", help="--check: topics to decode (default: all)")
    ap.add_argument("--start", type=float, help="skip this much bag time [s]")
    ap.add_argument(
        "--duration", type=float, help="replay this much bag time [s] (0 = to the end)"
    )
    ap.add_argument("--arm", help="PSM namespace of the bag, e.g. PSM2 (default: from the topics)")
    ap.add_argument("--output", help="output bag (default BAG_replay)")
    ap.add_argument("--tracker-config", default="tracker_node", help="tracker node config file")
    ap.add_argument("--controller", action="store_true", help="also run the controller, open loop")
    ap.add_argument(
        "--controller-config", default="controller_node", help="controller node config file"
    )
    ap.add_argument("--json", metavar="PATH", help="also write the figures to this JSON file")
    return ap


def check(args: argparse.Namespace, argv: list[str]) -> int:
    """Decode every selected message without the tracker; print counts and speed."""
    window = ReplayWindow.from_yaml()
    if args.start is not None or args.duration is not None:
        window = ReplayWindow(args.start or 0.0, args.duration or 0.0)
    handlers = dict.fromkeys(args.topics, lambda m: None) if args.topics else {}
    t0 = time.perf_counter()
    try:
        stats = replay(
            args.bag,
            handlers,
            default=None if args.topics else (lambda m: None),
            window=window,
            strict=not args.lenient,
        )
    except RcmError as err:
        print(f"{PROG}: {err}", file=sys.stderr)
        return 1
    wall = time.perf_counter() - t0
    for topic, n in sorted(stats.counts.items()):
        print(f"{topic:45s} {n:8d}")
    speed = stats.duration_s / wall if wall > 0 else float("inf")
    print(f"{stats.messages} messages, {stats.duration_s:.3f} s of bag time in {wall:.3f} s")
    print(f"({stats.messages / wall:.0f} msg/s, {speed:.1f}x real time)")
    for p in stats.problems:
        print(f"problem: {p}", file=sys.stderr)
    if args.json:
        settings = {
            "bag": args.bag,
            "mode": "check",
            "topics": args.topics,
            "window_start_offset_s": window.start_offset_s,
            "window_duration_s": window.duration_s,
            "lenient": args.lenient,
        }
        figures = {
            "counts": dict(sorted(stats.counts.items())),
            "messages": stats.messages,
            "bag_time_s": stats.duration_s,
            "wall_s": wall,
            "msg_per_s": stats.messages / wall if wall > 0 else None,
            "real_time_x": speed,
            "problems": list(stats.problems),
        }
        write_json(args.json, PROG, argv, settings, figures)
    return 0


def _print_errors(label: str, e: ErrorStats | None) -> None:
    if e is None:
        print(f"{label}: no reference in the bag")
        return
    print(
        f"{label} ({e.matched} poses): position mean {e.position_mean_m * 1e3:.2f} mm, "
        f"median {e.position_median_m * 1e3:.2f} mm, p95 {e.position_p95_m * 1e3:.2f} mm; "
        f"rotation mean {math.degrees(e.rotation_mean_rad):.2f} deg, "
        f"p95 {math.degrees(e.rotation_p95_rad):.2f} deg"
    )


def _default_output(bag: str) -> Path:
    p = Path(bag.rstrip("/"))
    if p.suffix in STORAGE_SUFFIXES and p.is_file():
        p = p.with_suffix("")
    return p.with_name(p.name + "_replay")


def _window(args: argparse.Namespace) -> ReplayWindow | None:
    if args.start is None and args.duration is None:
        return None
    return ReplayWindow(args.start or 0.0, args.duration or 0.0)


def _on_arm(settings: OfflineSettings, arm: str) -> OfflineSettings:
    """The tracker's topics moved from the configs' arm to the bag's."""
    return dataclasses.replace(
        settings,
        measured_js_topic=retarget(settings.measured_js_topic, arm),
        jaw_measured_js_topic=retarget(settings.jaw_measured_js_topic, arm),
    )


def _ctl_on_arm(ctl: OpenLoopController, arm: str) -> OpenLoopController:
    ctl.s = dataclasses.replace(ctl.s, servo_jv_topic=retarget(ctl.s.servo_jv_topic, arm))
    return ctl


def joints_only(
    args: argparse.Namespace, argv: list[str], arm: str, out: Path, skipped: list[str]
) -> int:
    """A bag without images: the controller on the real measured_js, or only the decode check."""
    for line in skipped:
        print(f"skipped: {line}")
    if not args.controller:
        print("no image topics: decoding only (add --controller to run the controller open loop)")
        return check(args, argv)
    t0 = time.perf_counter()
    try:
        kin, _, _ = build_tracker(args.tracker_config)
        settings = _on_arm(OfflineSettings.from_config(args.tracker_config), arm)
        ctl = _ctl_on_arm(build_open_loop(kin, args.controller_config), arm)
        cfg = ControllerReplayConfig.from_yaml()
        rep = run_on_joint_stream(
            args.bag,
            out,
            ctl,
            settings.measured_js_topic,
            f"/{arm}/{cfg.setpoint_js}",
            cfg,
            window=_window(args),
            strict=not args.lenient,
            skipped=skipped,
        )
    except RcmError as err:
        print(f"{PROG}: {err}", file=sys.stderr)
        return 1
    wall = time.perf_counter() - t0
    _print_joint_stream(rep, out)
    span = (rep.last_ns - rep.first_ns) / 1e9
    print(f"{span:.2f} s of bag time in {wall:.2f} s")
    if args.json:
        figures = rep.as_dict()
        settings_out = {
            "bag": figures.pop("bag"),
            "output": figures.pop("output"),
            "mode": "controller on measured_js (no images)",
            "arm": arm,
            "controller_config": args.controller_config,
            "lenient": args.lenient,
        }
        figures.update({"bag_time_s": span, "wall_s": wall})
        write_json(args.json, PROG, argv, settings_out, figures)
    return 0


def _print_joint_stream(rep: JointStreamReport, out: Path) -> None:
    status = ", ".join(f"{k} {v}" for k, v in sorted(rep.command_status.items()))
    print(
        f"{out}: {rep.commands} open-loop commands on {rep.joint_messages} {rep.joint_topic} "
        f"readings ({status})"
    )
    print(
        f"goals from {rep.goal_source}: {rep.goals} set, {rep.rejected_goals} rejected; "
        f"dropped readings: {rep.dropped_inputs}"
    )
    print(
        f"every command finite: {'yes' if rep.all_finite else 'NO'}; within the velocity limits: "
        f"{'yes' if rep.within_limits else 'NO'} (max |qdot|/limit {rep.max_velocity_ratio:.3f})"
    )
    print(
        f"stale-input stops: {rep.stale_stops}; measured_js gap median {rep.gap_median_ms:.2f} ms, "
        f"p99 {rep.gap_p99_ms:.2f} ms, max {rep.gap_max_ms:.2f} ms"
    )
    print(f"report: {out / REPORT_FILE}")


def track(args: argparse.Namespace, argv: list[str]) -> int:
    """Run the tracker over the bag, write the output bag and the report."""
    out = Path(args.output) if args.output else _default_output(args.bag)
    t0 = time.perf_counter()
    try:
        with BagReader(args.bag, strict=not args.lenient) as reader:
            available = dict(reader.topics)
        arm = find_arm(available, args.arm, args.bag)
        settings = _on_arm(OfflineSettings.from_config(args.tracker_config), arm)
        s = resolve_image_topics(settings, available)
        absent = [t for t in (s.left_image_topic, s.right_image_topic) if t not in available]
        if absent:
            skipped = [f"the tracker (no image topics {absent} in the bag)"]
            return joints_only(args, argv, arm, out, skipped)
        kin, tracker, frame = build_tracker(args.tracker_config)
        ctl = build_open_loop(kin, args.controller_config) if args.controller else None
        if ctl is not None:
            ctl = _ctl_on_arm(ctl, arm)
        rep = track_bag(
            args.bag,
            out,
            kin,
            tracker,
            settings,
            frame,
            strict=not args.lenient,
            controller=ctl,
            window=_window(args),
        )
    except RcmError as err:
        print(f"{PROG}: {err}", file=sys.stderr)
        return 1
    wall = time.perf_counter() - t0
    span = (rep.last_ns - rep.first_ns) / 1e9
    print(f"{out}: {rep.tracked} tracked, {rep.lost} lost of {rep.frames} stereo pairs")
    print(f"skipped (no fresh measured_js): {rep.skipped_no_joint_state}, errors: {rep.errors}")
    _print_errors("vs ground truth", rep.vs_ground_truth)
    _print_errors("vs recorded tracker", rep.vs_recorded)
    if ctl is not None:
        status = ", ".join(f"{k} {v}" for k, v in sorted(rep.command_status.items()))
        print(f"open-loop commands: {rep.commands} ({status})")
        vs = rep.vs_recorded_commands
        if vs is not None:
            print(f"  vs recorded servo_jv ({vs.matched}): rms {vs.rms:.4g}, max {vs.max:.4g}")
    speed = span / wall if wall > 0 else float("inf")
    print(f"{span:.2f} s of bag time in {wall:.2f} s ({speed:.2f}x real time)")
    print(f"report: {out / REPORT_FILE}")
    if args.json:
        figures = rep.as_dict()
        settings = {
            "bag": figures.pop("bag"),
            "output": figures.pop("output"),
            "mode": "tracker + controller" if ctl is not None else "tracker",
            "tracker_config": args.tracker_config,
            "controller_config": args.controller_config if ctl is not None else None,
            "lenient": args.lenient,
            "image_topics": figures.pop("image_topics"),
        }
        figures.update({"bag_time_s": span, "wall_s": wall, "real_time_x": speed})
        write_json(args.json, PROG, argv, settings, figures)
    return 0


def main(argv: list[str] | None = None) -> int:
    """``argv`` includes the program name (``sys.argv`` by default)."""
    argv = list(sys.argv if argv is None else argv)
    args = _parser().parse_args(argv[1:])
    return check(args, argv[1:]) if args.check else track(args, argv[1:])


if __name__ == "__main__":
    raise SystemExit(main())
