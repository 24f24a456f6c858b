"""``rcm-bag``: inspect, convert, check, repair and generate bags without ROS (no ``ros2 bag``).

Bags are ROS 1 ``.bag`` files, ROS 2 sqlite3 (``.db3``) or MCAP bags (:mod:`rcm_control.bag.reader`).

``rcm-bag info BAG`` prints files, format, PSM namespaces, topics, counts and time span
(``--lenient`` also for crashed bags); ``rcm-bag convert IN --output OUT`` writes a ROS 2 MCAP
bag (:mod:`rcm_control.bag.convert`); ``rcm-bag kinematics BAG|CSV [--arm PSM2] [--tool T]``
checks the project's forward kinematics against the console's ``measured_cp``
(:mod:`rcm_control.bag.kinematics_check`); ``rcm-bag repair BAG [-o OUT]`` makes a crashed bag
complete again (in place, keeping the truncated originals as ``*.mcap.truncated``, or as a new
bag ``OUT``); ``rcm-bag make-sample`` writes the sample bag (:mod:`rcm_control.bag.make_sample`;
only when asked, never over an existing bag without ``--force``).
"""

from __future__ import annotations

import argparse
import sys

from rcm_control.bag.arm import arm_namespaces
from rcm_control.bag.reader import BagReader, repair
from rcm_control.exceptions import RcmError

_NS_PER_S = 1e9


def info(path: str, lenient: bool) -> int:
    with BagReader(path, strict=not lenient) as r:
        span = (r.end_ns - r.start_ns) / _NS_PER_S if r.message_count else 0.0
        print(f"bag:      {r.path}")
        print(f"files:    {', '.join(p.name for p in r.files)}")
        print(f"format:   {', '.join(sorted(set(r.formats)))}")
        print(f"arms:     {', '.join(arm_namespaces(r.topics)) or '(no /PSMn/ topics)'}")
        print(f"messages: {r.message_count}")
        start_s, start_ns = divmod(r.start_ns, 1_000_000_000)
        print(f"start:    {start_s}.{start_ns:09d} s   duration: {span:.3f} s")
        for name, t in sorted(r.topics.items()):
            print(f"  {name:45s} {t.msgtype:40s} {t.count:8d}")
        for p in r.problems:
            print(f"problem: {p}")
    return 0


def convert(args: argparse.Namespace) -> int:
    from rcm_control.bag.convert import convert as run

    rep = run(args.bag, args.output, topics=args.topics, strict=not args.lenient)
    print(f"{rep.output}: {rep.message_count} messages from {', '.join(rep.source_formats)}")
    for topic, msgtype in rep.topics.items():
        print(f"  {topic:45s} {msgtype}")
    for p in rep.problems:
        print(f"problem: {p}")
    return 0


def kinematics(args: argparse.Namespace, argv: list[str]) -> int:
    from rcm_control.bag.kinematics_check import format_report, run_check

    rep = run_check(
        args.source, arm=args.arm, arm_file=args.arm_file, tool=args.tool, strict=not args.lenient
    )
    for line in format_report(rep):
        print(line)
    if args.json:
        from rcm_control.bench.record import write_json

        settings = {"source": args.source, "arm": args.arm, "arm_file": args.arm_file}
        settings["tool"] = args.tool
        write_json(args.json, "rcm-bag kinematics", argv, settings, rep.as_dict())
    return 0


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="rcm-bag",
        description="Inspect, convert, check, repair and generate bags (.bag, .db3, MCAP).",
    )
    sub = ap.add_subparsers(dest="cmd", required=True)
    p_info = sub.add_parser("info", help="files, format, arms, topics, counts, time span")
    p_info.add_argument("bag")
    p_info.add_argument("--lenient", action="store_true", help="read truncated bags too")
    p_conv = sub.add_parser("convert", help="write a ROS 2 MCAP bag from any bag")
    p_conv.add_argument("bag", help="ROS 1 .bag, ROS 2 .db3 / MCAP file or bag directory")
    p_conv.add_argument("-o", "--output", required=True, help="new bag directory")
    p_conv.add_argument("--topics", nargs="+", help="topics to copy (default: all)")
    p_conv.add_argument("--lenient", action="store_true", help="copy what a damaged bag holds")
    p_kin = sub.add_parser(
        "kinematics", help="FK of measured_js against the console's measured_cp"
    )
    p_kin.add_argument("source", help="bag, or .csv of measured_q1..qN, x, y, z, rx, ry, rz")
    p_kin.add_argument("--arm", help="PSM namespace, e.g. PSM2 (default: the only one)")
    p_kin.add_argument("--arm-file", help="config/arm file (default: config/kinematics.yaml)")
    p_kin.add_argument("--tool", help="config/tool file (default: config/kinematics.yaml)")
    p_kin.add_argument("--lenient", action="store_true", help="read damaged bags too")
    p_kin.add_argument("--json", metavar="PATH", help="also write the figures to this JSON file")
    p_rep = sub.add_parser("repair", help="rewrite truncated files of a crashed bag")
    p_rep.add_argument("bag")
    p_rep.add_argument("-o", "--output", help="write a new bag here instead of in place")
    p_make = sub.add_parser("make-sample", help="write the sample bag (config/sample_bag.yaml)")
    p_make.add_argument("-o", "--output", help="bag directory (default: the config's output)")
    p_make.add_argument("--seed", type=int, help="renderer noise seed")
    p_make.add_argument("--duration", type=float, help="bag time [s]")
    p_make.add_argument("--config", default="sample_bag", help="config file name in config/")
    p_make.add_argument("--force", action="store_true", help="replace an existing bag")
    return ap


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    args = _parser().parse_args(argv)
    if args.cmd == "make-sample":
        from rcm_control.bag import make_sample  # pulls in the tracker: only for this command

        return make_sample.run(args)
    try:
        if args.cmd == "info":
            return info(args.bag, args.lenient)
        if args.cmd == "convert":
            return convert(args)
        if args.cmd == "kinematics":
            return kinematics(args, argv)
        report = repair(args.bag, args.output)
    except RcmError as err:
        print(f"rcm-bag: {err}", file=sys.stderr)
        return 1
    print(f"{report.path}: {report.message_count} messages")
    for f in report.repaired_files:
        print(f"  repaired {f.name}")
    for b in report.backups:
        print(f"  original kept as {b.name}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
