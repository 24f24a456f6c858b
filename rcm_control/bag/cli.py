"""``rcm-bag``: inspect, repair and generate MCAP bags without ROS (no ``ros2 bag`` in the wheels).

``rcm-bag info BAG`` prints files, topics, counts and time span (``--lenient`` also for crashed
bags); ``rcm-bag repair BAG [-o OUT]`` makes a crashed bag complete again (in place, keeping the
truncated originals as ``*.mcap.truncated``, or as a new bag ``OUT``); ``rcm-bag make-sample``
writes the sample bag (:mod:`rcm_control.bag.make_sample`; only when asked, never over an
existing bag without ``--force``).
"""

from __future__ import annotations

import argparse
import sys

from rcm_control.bag.reader import BagReader, repair
from rcm_control.exceptions import RcmError

_NS_PER_S = 1e9


def info(path: str, lenient: bool) -> int:
    with BagReader(path, strict=not lenient) as r:
        span = (r.end_ns - r.start_ns) / _NS_PER_S if r.message_count else 0.0
        print(f"bag:      {r.path}")
        print(f"files:    {', '.join(p.name for p in r.files)}")
        print(f"messages: {r.message_count}")
        print(f"start:    {r.start_ns / _NS_PER_S:.9f} s   duration: {span:.3f} s")
        for name, t in sorted(r.topics.items()):
            print(f"  {name:45s} {t.msgtype:40s} {t.count:8d}")
        for p in r.problems:
            print(f"problem: {p}")
    return 0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="rcm-bag", description="Inspect, repair and generate MCAP bags without ROS."
    )
    sub = ap.add_subparsers(dest="cmd", required=True)
    p_info = sub.add_parser("info", help="files, topics, counts, time span")
    p_info.add_argument("bag")
    p_info.add_argument("--lenient", action="store_true", help="read truncated bags too")
    p_rep = sub.add_parser("repair", help="rewrite truncated files of a crashed bag")
    p_rep.add_argument("bag")
    p_rep.add_argument("-o", "--output", help="write a new bag here instead of in place")
    p_make = sub.add_parser("make-sample", help="write the sample bag (config/sample_bag.yaml)")
    p_make.add_argument("-o", "--output", help="bag directory (default: the config's output)")
    p_make.add_argument("--seed", type=int, help="renderer noise seed")
    p_make.add_argument("--duration", type=float, help="bag time [s]")
    p_make.add_argument("--config", default="sample_bag", help="config file name in config/")
    p_make.add_argument("--force", action="store_true", help="replace an existing bag")
    args = ap.parse_args(argv)
    if args.cmd == "make-sample":
        from rcm_control.bag import make_sample  # pulls in the tracker: only for this command

        return make_sample.run(args)
    try:
        if args.cmd == "info":
            return info(args.bag, args.lenient)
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
